//! What the view shows, as plain data: a [`Scene`] (what does not change during a flight: the
//! vehicles, the topology's links, the limits) and a [`Frame`] per moment (where each vehicle
//! is, its slot, mode, link age, error, thrust and tilt; the formation centre; the stage and the
//! phases; the closest pair; the events so far).
//!
//! Pure and serialisable, so that one model serves both sources: the live commander fills a
//! [`Frame`] from its own status (`commander::viewtap`), and a replay builds the same frames
//! from a .tlog or an output folder (`view::replay`). The page (`assets/view.js`) draws
//! whatever frames it is given and knows nothing of where they came from.
//!
//! Positions are world NED in metres, as everywhere in quadform; the page draws north up, east
//! right and altitude (−down) out of the ground.

use serde::Serialize;

/// How many of the latest events a live frame carries (the page keeps them all by `seq`; a
/// frame dropped as stale loses none unless more than this many happen between two frames).
pub const LIVE_EVENTS: usize = 64;

/// The fastest a live view publishes frames, Hz (the page's "≥ 20 Hz" with a margin; the
/// commander's tick is usually 50 Hz).
pub const LIVE_RATE_HZ: f64 = 25.0;

/// What does not change during a flight.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Scene {
    /// "live" or "replay".
    pub mode: &'static str,
    /// The mission's name, or the replayed file's.
    pub name: String,
    /// Where the data comes from, for the page's title line.
    pub source: String,
    /// The mission's duration (mission time), s; a replay's length (log time), s.
    pub duration_s: f64,
    /// The vehicles' system ids, in mission order (the frames' vehicles are in this order).
    pub vehicle_ids: Vec<u8>,
    /// The leader's index, if known.
    pub leader: Option<usize>,
    /// The topology's links, as index pairs `[a, b]` with `a < b` (a link heard either way).
    pub links: Vec<[usize; 2]>,
    /// The vehicles' collective thrust limit, N (None: unlimited or unknown).
    pub thrust_max_n: Option<f64>,
    /// The vehicles' tilt limit, deg (None: unlimited or unknown).
    pub tilt_max_deg: Option<f64>,
    /// The mission's separation, m, if it has one.
    pub min_separation_m: Option<f64>,
}

/// One vehicle at one moment.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct VehicleFrame {
    /// System id.
    pub id: u8,
    /// Where its telemetry last put it (world NED), m.
    pub position_m: Option<[f64; 3]>,
    /// The vehicle time of that telemetry (`LOCAL_POSITION_NED.time_boot_ms`), ms.
    pub telemetry_ms: Option<u32>,
    /// Its slot: the position it was told to track (centre + offset; the leader's trajectory), m.
    pub slot_m: Option<[f64; 3]>,
    /// Mode name as its ground station shows it.
    pub mode: String,
    /// Armed, by its heartbeat.
    pub armed: bool,
    /// Age of the last message from it, s.
    pub link_age_s: Option<f64>,
    /// Its formation error, m.
    pub error_m: Option<f64>,
    /// In the formation.
    pub present: bool,
    /// Collective thrust commanded, N.
    pub thrust_n: Option<f64>,
    /// Tilt as reported, deg.
    pub tilt_deg: Option<f64>,
}

/// A phase of the flight: a stage of the sequence, from when to when (the current one has no end).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PhaseSpan {
    pub name: String,
    pub start_s: f64,
    pub end_s: Option<f64>,
}

/// Something that happened, numbered in the order it happened.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EventLine {
    /// Its place among the flight's events (0, 1, …).
    pub seq: usize,
    /// When, s (the frames' clock).
    pub t_s: f64,
    pub vehicle: Option<u8>,
    pub text: String,
}

/// The closest two vehicles have come.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Closest {
    pub ids: [u8; 2],
    pub distance_m: f64,
    /// When, s (mission time live; log time in a replay).
    pub t_s: f64,
}

/// The view at one moment.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Frame {
    /// The frame's clock: commander time live, log time in a replay, s.
    pub t_s: f64,
    /// Mission time, s, once the mission clock runs.
    pub mission_t_s: Option<f64>,
    /// The stage of the sequence now ("formation"), or "replay" for a log without stages.
    pub stage: String,
    /// The largest follower formation error, m.
    pub formation_error_m: Option<f64>,
    /// The formation centre (the leader's reference: the slots are centre + offset), m.
    pub centre_m: Option<[f64; 3]>,
    /// The closest pair so far.
    pub closest: Option<Closest>,
    /// Every vehicle, in the scene's order.
    pub vehicles: Vec<VehicleFrame>,
    /// The phases so far, the current one last (live); every phase (a replay's first frame).
    pub phases: Vec<PhaseSpan>,
    /// The latest events (live: at most [`LIVE_EVENTS`]); a replay keeps them in [`Replay`].
    pub events: Vec<EventLine>,
}

/// A whole flight to replay: the scene, frames at a steady rate, and every event.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Replay {
    pub scene: Scene,
    pub frames: Vec<Frame>,
    /// Every phase, with its end.
    pub phases: Vec<PhaseSpan>,
    pub events: Vec<EventLine>,
    /// What is wrong with the input, if anything (a truncated log): the page shows it too.
    pub warning: Option<String>,
}

impl Scene {
    /// The scene of `mission`, live or replayed.
    pub fn for_mission(mission: &crate::mission::Mission, mode: &'static str, source: String) -> Self {
        let n = mission.vehicle_count();
        let mut links = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                if mission.topology.hears(a, b) || mission.topology.hears(b, a) {
                    links.push([a, b]);
                }
            }
        }
        let finite = |x: f64| Some(x).filter(|x| x.is_finite());
        Self {
            mode,
            name: mission.name.clone(),
            source,
            duration_s: mission.duration_s,
            vehicle_ids: mission.vehicles.iter().map(|v| v.system_id).collect(),
            leader: Some(mission.leader),
            links,
            thrust_max_n: finite(mission.profile.thrust_max_n),
            tilt_max_deg: finite(mission.profile.tilt_max_rad.to_degrees()),
            min_separation_m: mission.limits.min_separation_m,
        }
    }
}

/// The last `keep` of `events` as numbered lines.
pub fn latest_events(events: &[crate::commander::flight::Event], keep: usize) -> Vec<EventLine> {
    let first = events.len().saturating_sub(keep);
    events[first..]
        .iter()
        .enumerate()
        .map(|(k, e)| EventLine { seq: first + k, t_s: e.t_s, vehicle: e.vehicle, text: e.text.clone() })
        .collect()
}

/// Decides when a live frame is due: at most [`LIVE_RATE_HZ`], and at once when something the
/// page must not miss changed (the stage, a new event).
#[derive(Clone, Debug, Default)]
pub struct Pacer {
    last_s: Option<f64>,
    stage: String,
    events: usize,
}

impl Pacer {
    /// Whether to publish a frame at `now_s`, given the stage and the number of events so far.
    pub fn due(&mut self, now_s: f64, stage: &str, events: usize) -> bool {
        let changed = self.stage != stage || self.events != events;
        // Half a tick of slack: a 50 Hz tick publishes every other tick, steadily.
        let period_s = 1.0 / LIVE_RATE_HZ - 0.005;
        let due = changed || self.last_s.is_none_or(|t| now_s - t >= period_s);
        if due {
            self.last_s = Some(now_s);
            self.stage.clear();
            self.stage.push_str(stage);
            self.events = events;
        }
        due
    }
}

/// The closest pair of the positioned vehicles of one frame at `t_s`, if closer than `best`
/// (a replay's frames and the simulator's live ones keep the closest so far this way).
pub fn closest_so_far(best: Option<Closest>, t_s: f64, vehicles: &[VehicleFrame]) -> Option<Closest> {
    let placed: Vec<(u8, nalgebra::Vector3<f64>)> =
        vehicles.iter().filter_map(|v| v.position_m.map(|p| (v.id, nalgebra::Vector3::from(p)))).collect();
    let points: Vec<nalgebra::Vector3<f64>> = placed.iter().map(|p| p.1).collect();
    let (i, j, d) = crate::metrics::closest_pair_of(&points)?;
    match best {
        Some(b) if b.distance_m <= d => Some(b),
        _ => Some(Closest { ids: [placed[i].0, placed[j].0], distance_m: d, t_s }),
    }
}

/// Three components of a vector as an array.
pub fn xyz(v: &nalgebra::Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::commander::flight::Event;

    #[test]
    fn the_pacer_publishes_at_25_hz_on_a_50_hz_tick_and_at_once_on_news() {
        let mut p = Pacer::default();
        let ticks: Vec<bool> = (0..10).map(|k| p.due(f64::from(k) * 0.02, "formation", 0)).collect();
        assert_eq!(ticks, [true, false, true, false, true, false, true, false, true, false]);
        assert!(p.due(0.201, "formation", 1), "a new event is published at once");
        assert!(p.due(0.202, "land", 1), "so is a new stage");
        assert!(!p.due(0.203, "land", 1));
    }

    #[test]
    fn only_the_latest_events_are_kept_numbered_from_the_flights_start() {
        let events: Vec<Event> =
            (0..70).map(|k| Event { t_s: f64::from(k), vehicle: Some(2), text: format!("e{k}") }).collect();
        let lines = latest_events(&events, LIVE_EVENTS);
        assert_eq!(lines.len(), LIVE_EVENTS);
        assert_eq!(lines[0].seq, 6);
        assert_eq!(lines[0].text, "e6");
        assert_eq!(lines.last().map(|l| l.seq), Some(69));
        assert!(latest_events(&events[..3], LIVE_EVENTS).iter().map(|l| l.seq).eq(0..3));
    }

    #[test]
    fn the_demo_scene_has_every_link_of_its_complete_topology_and_its_limits() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("mission/demo.toml");
        let mission = crate::mission::Mission::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let s = Scene::for_mission(&mission, "live", "test".into());
        assert_eq!(s.vehicle_ids, [1, 2, 3, 4, 5]);
        assert_eq!(s.links.len(), 10, "5 vehicles, complete: 10 links");
        assert!(s.links.iter().all(|[a, b]| a < b));
        assert_eq!(s.leader, Some(0));
        let t = s.thrust_max_n.unwrap_or(f64::NAN);
        assert!((t - 2.5 * 0.6 * 9.81).abs() < 0.05, "thrust limit {t} N");
        let json = serde_json::to_string(&s).unwrap_or_default();
        assert!(json.contains("\"thrust_max_n\":") && json.contains("\"mode\":\"live\""), "{json}");
    }
}
