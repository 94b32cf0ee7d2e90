//! `summary.json`: the figures a run is judged by.
//!
//! Keys: `mission`, `leader` (id), `offsets` (`{"id": [x, y, z]}`), the formation error at
//! t = 0.5, 1, 2, 5 s and at the end, the largest error from 1, 2 and 4 s on, the settling
//! time to 5 cm, the centroid-to-leader distance, and per vehicle the peak thrust, tilt,
//! body rates and torques next to its limits.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::lockstep::RunResult;
use crate::mission::Mission;

/// Times (s) at which the formation error is reported.
pub const REPORT_TIMES_S: [f64; 4] = [0.5, 1.0, 2.0, 5.0];

/// Per-vehicle peaks and whether they stayed within the limits.
#[derive(Debug, Serialize)]
pub struct VehicleSummary {
    pub peak_thrust_n: f64,
    pub peak_tilt_deg: f64,
    pub peak_body_rate_dps: [f64; 3],
    pub peak_torque_nm: [f64; 3],
    pub within_limits: bool,
}

/// A phase of a flight (`quadform fly`) and when it ran, s of commander time.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Phase {
    pub name: String,
    pub start_s: f64,
    pub end_s: f64,
}

/// The vehicle limits the peaks are compared with (null = unlimited).
#[derive(Debug, Serialize)]
pub struct Limits {
    pub thrust_max_n: Option<f64>,
    pub tilt_max_deg: Option<f64>,
    pub body_rate_max_dps: Option<[f64; 3]>,
    pub torque_max_nm: Option<[f64; 3]>,
    /// How a torque past `torque_max_nm` is cut (`[profile] torque_saturation`: `"axis"` or
    /// `"mixer"`); null when the torque is unlimited.
    pub torque_saturation: Option<&'static str>,
}

impl Limits {
    /// The limits of `p` as summary.json reports them.
    pub fn of(p: &quadform_sim::Profile) -> Self {
        let rate_max = p.body_rate_max_radps;
        Limits {
            thrust_max_n: finite_or_none(p.thrust_max_n),
            tilt_max_deg: finite_or_none(p.tilt_max_rad.to_degrees()),
            body_rate_max_dps: rate_max
                .iter()
                .all(|x| x.is_finite())
                .then(|| [rate_max.x.to_degrees(), rate_max.y.to_degrees(), rate_max.z.to_degrees()]),
            torque_max_nm: p
                .torque_max_nm
                .iter()
                .all(|x| x.is_finite())
                .then(|| [p.torque_max_nm.x, p.torque_max_nm.y, p.torque_max_nm.z]),
            torque_saturation: p.torque_max_nm.iter().all(|x| x.is_finite()).then_some(match p.torque_saturation {
                quadform_sim::profile::TorqueSaturation::PerAxis => "axis",
                quadform_sim::profile::TorqueSaturation::Mixer => "mixer",
            }),
        }
    }
}

/// summary.json.
#[derive(Debug, Serialize)]
pub struct Summary {
    pub mission: String,
    pub vehicles: usize,
    pub leader: u32,
    /// On a mission of several MAVLink networks (docs/missions.md, "Networks"): each
    /// vehicle's `[network, system id]` by its mission id, the key of every per-vehicle map
    /// here. Absent for a mission that fits one network (its ids are its system ids).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub addresses: Option<BTreeMap<String, [u32; 2]>>,
    pub offsets: BTreeMap<String, [f64; 3]>,
    pub duration_s: f64,
    pub control_rate_hz: f64,
    pub physics_dt_s: f64,
    pub vehicle_steps: u64,
    /// Largest follower formation error at the report times and at the end, m.
    pub formation_error_m: BTreeMap<String, f64>,
    /// Largest follower formation error from the given time to the end, m.
    pub max_formation_error_since_m: BTreeMap<String, f64>,
    /// First time after which the formation error stays ≤ 5 cm, s (null if never).
    pub settling_time_5cm_s: Option<f64>,
    /// Distance from the formation centroid to the leader at the end, m.
    pub centroid_to_leader_end_m: f64,
    pub limits: Limits,
    pub per_vehicle: BTreeMap<String, VehicleSummary>,
    pub within_limits: bool,
    pub min_pairwise_distance_m: f64,
    /// The closest two vehicles came: ids, distance, time (null for a single vehicle).
    pub closest_approach: Option<ClosestApproachSummary>,
    /// The mission's `[limits] min_separation_m` (null: none, and no separation filter).
    pub min_separation_m: Option<f64>,
    /// True when two vehicles came closer than `min_separation_m`.
    pub below_min_separation: bool,
    /// Vehicles (by id) the separation filter held off their slots for at least
    /// `lockstep::BLOCKED_AFTER_S`, with when that began, s.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub blocked_since_s: BTreeMap<String, f64>,
    pub wall_time_s: f64,
    /// The flight's phases (`fly` only).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub phases: Vec<Phase>,
    /// The commander's own figures (`fly` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub commander: Option<CommanderSummary>,
    /// The embedded simulator's figures (`fly` on the embedded simulator only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub simulator: Option<SimulatorSummary>,
}

/// What the embedded simulator of a `fly` did (`quadform sim` prints the same figures).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SimulatorSummary {
    /// Physics ticks run (1 kHz).
    pub physics_ticks: u64,
    /// Of them, those that finished within their wall-clock slot, %.
    pub on_time_percent: f64,
    /// The latest a tick finished after its slot, ms.
    pub worst_late_ms: f64,
    /// Frames and datagrams sent (several frames to a datagram where a vehicle's frames of one
    /// step go to one place).
    pub frames_sent: u64,
    pub datagrams_sent: u64,
    /// Datagrams sent per second of wall time.
    pub datagrams_per_s: f64,
    /// Streamed frames the sending thread dropped for being more than 50 ms late.
    pub frames_shed: u64,
    /// Streamed frames withheld from a default remote that refused them (nobody listening:
    /// the ground-station port, in a `fly` without a ground station); its heartbeat still went.
    pub frames_withheld: u64,
    /// Datagrams the OS refused.
    pub send_errors: u64,
}

impl SimulatorSummary {
    /// From the simulator's report.
    pub fn new(r: &quadform_sim::fleet::FleetReport) -> Self {
        Self {
            physics_ticks: r.ticks,
            on_time_percent: 100.0 * r.on_time_fraction(),
            worst_late_ms: r.worst_lateness_s * 1e3,
            frames_sent: r.frames_out,
            datagrams_sent: r.datagrams_out,
            datagrams_per_s: if r.wall_time_s > 0.0 { r.datagrams_out as f64 / r.wall_time_s } else { 0.0 },
            frames_shed: r.shed_frames,
            frames_withheld: r.withheld_frames,
            send_errors: r.send_errors,
        }
    }
}

/// The closest approach of a flight, for summary.json.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClosestApproachSummary {
    /// The two vehicles' ids.
    pub pair: [u32; 2],
    pub distance_m: f64,
    pub t_s: f64,
}

/// Percentiles of a duration, µs.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Percentiles {
    pub count: usize,
    pub p50: f64,
    pub p95: f64,
    pub p99: f64,
    pub max: f64,
}

impl Percentiles {
    /// Nearest-rank percentiles of `values_s`, in µs (zeros when empty).
    pub fn of_seconds(values_s: &[f64]) -> Self {
        let mut v: Vec<f64> = values_s.iter().copied().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        if v.is_empty() {
            return Self::default();
        }
        let at = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1] * 1e6;
        Self { count: v.len(), p50: at(0.50), p95: at(0.95), p99: at(0.99), max: at(1.0) }
    }
}

/// What `quadform fly` measured of itself: the control tick's wall time during the formation
/// phase and the setpoint rate each vehicle got.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CommanderSummary {
    /// Wall time of one control tick (receive, sequence, control core, encode, send), µs.
    pub tick_us: Percentiles,
    /// The CPU time of the tick's own thread in that tick, µs: its work without the time it
    /// waited for a socket or was preempted (on a busy machine `tick_us` is mostly the latter).
    pub tick_cpu_us: Percentiles,
    /// Ticks that started more than two periods after the previous one.
    pub late_ticks: u64,
    /// Whether the tick ran under real-time scheduling (SCHED_FIFO; docs/performance.md).
    pub realtime: bool,
    /// The configured command rate, Hz.
    pub control_rate_hz: f64,
    /// SET_ATTITUDE_TARGET per second of formation flight, per vehicle id.
    pub setpoint_rate_hz: BTreeMap<String, f64>,
    pub setpoint_rate_hz_mean: f64,
    pub setpoint_rate_hz_min: f64,
    /// Each vehicle's link round trip by TIMESYNC at the end, ms (null: no estimate).
    pub round_trip_ms: BTreeMap<String, Option<f64>>,
    pub datagrams_received: u64,
    pub datagrams_sent: u64,
    pub datagrams_dropped: u64,
    /// Frames of telemetry refused: for their signature (signing on) and for who sent them.
    pub frames_refused: FramesRefused,
    /// What happened along the way (warnings, vehicles lost).
    pub events: Vec<crate::commander::flight::Event>,
    /// What the link impairment did (`--link-*`; absent without it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub link: Option<LinkSummary>,
}

/// What `--link-*` did to the datagrams, each way (summed over the vehicles).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LinkSummary {
    /// The impairment, as `quadform sim` prints it.
    pub config: String,
    /// To the vehicles.
    pub uplink: LinkCounts,
    /// From the vehicles.
    pub downlink: LinkCounts,
}

/// One direction's counts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LinkCounts {
    pub submitted: u64,
    pub lost: u64,
    pub duplicated: u64,
    pub reordered: u64,
    pub delivered: u64,
}

impl LinkSummary {
    /// `stats` of the impairment `link`.
    pub fn new(
        link: &quadform_sim::link::impair::LinkImpairment,
        stats: &quadform_sim::link::impair::LinkStats,
    ) -> Self {
        let counts = |s: &quadform_sim::link::impair::ImpairStats| LinkCounts {
            submitted: s.submitted,
            lost: s.lost,
            duplicated: s.duplicated,
            reordered: s.reordered,
            delivered: s.delivered,
        };
        Self {
            config: crate::commands::sim::describe_link(link),
            uplink: counts(&stats.uplink),
            downlink: counts(&stats.downlink),
        }
    }
}

/// Telemetry frames the commander refused, by why.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct FramesRefused {
    /// Unsigned, while signing is required.
    pub unsigned: u64,
    /// Signed with another key, or damaged.
    pub bad_signature: u64,
    /// Replayed: a signing timestamp not newer than its stream's.
    pub replay: u64,
    /// A new signing stream more than a minute in the past.
    pub old_stream: u64,
    /// From a system id the mission does not have.
    pub unknown_system: u64,
    /// From a vehicle's system id on another link or address than it was first heard on.
    pub other_peer: u64,
    /// From a vehicle's system id but not its autopilot component.
    pub other_component: u64,
}

impl CommanderSummary {
    /// The figures of `flight` and the shell's `stats`.
    pub fn new(
        flight: &crate::commander::flight::Flight,
        stats: &crate::commander::shell::ShellStats,
        control_rate_hz: f64,
    ) -> Self {
        // Over the vehicles it flew: an external leader, or an agent's neighbours, get none.
        let flown = |i: &usize| flight.flown.get(*i).copied().unwrap_or(true);
        let rates: Vec<f64> = (0..flight.setpoints_sent.len())
            .filter(flown)
            .map(|i| {
                let k = flight.setpoints_sent[i];
                if flight.formation_s > 0.0 {
                    k as f64 / flight.formation_s
                } else {
                    0.0
                }
            })
            .collect();
        let ids = (0..flight.vehicle_ids.len()).filter(flown).map(|i| flight.vehicle_ids[i].to_string());
        Self {
            tick_us: Percentiles::of_seconds(&stats.tick_s),
            tick_cpu_us: Percentiles::of_seconds(&stats.tick_cpu_s),
            late_ticks: stats.late_ticks,
            realtime: stats.realtime,
            control_rate_hz,
            setpoint_rate_hz: ids.zip(rates.iter().copied()).collect(),
            setpoint_rate_hz_mean: rates.iter().sum::<f64>() / rates.len().max(1) as f64,
            setpoint_rate_hz_min: rates.iter().copied().fold(f64::INFINITY, f64::min).min(f64::MAX),
            round_trip_ms: flight
                .vehicle_ids
                .iter()
                .zip(&flight.round_trip_s)
                .map(|(id, r)| (id.to_string(), r.map(|r| r * 1e3)))
                .collect(),
            datagrams_received: stats.received,
            datagrams_dropped: stats.dropped,
            datagrams_sent: stats.sent,
            frames_refused: FramesRefused {
                unsigned: stats.signing_refused.unsigned,
                bad_signature: stats.signing_refused.bad_signature,
                replay: stats.signing_refused.replay,
                old_stream: stats.signing_refused.old_stream,
                unknown_system: flight.rejected.unknown_system,
                other_peer: flight.rejected.other_peer,
                other_component: flight.rejected.other_component,
            },
            events: flight.events.clone(),
            link: None,
        }
    }
}

fn key(t: f64) -> String {
    let s = format!("{t}");
    s
}

fn finite_or_none(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

impl Summary {
    /// Build the summary of `result`, a run of `mission` that took `wall_time_s`.
    pub fn new(mission: &Mission, result: &RunResult, wall_time_s: f64) -> Self {
        let p = &mission.profile;
        let rate_max = p.body_rate_max_radps;
        let limits = Limits::of(p);
        let mut per_vehicle = BTreeMap::new();
        let mut all_within = true;
        for (v, pk) in mission.vehicles.iter().zip(&result.peaks) {
            let within = pk.thrust_n <= p.thrust_max_n * (1.0 + 1e-9)
                && pk.tilt_rad <= p.tilt_max_rad + 1e-9
                && (0..3).all(|k| {
                    pk.body_rate_radps[k] <= rate_max[k] * (1.0 + 1e-9)
                        && pk.torque_nm[k] <= p.torque_max_nm[k] * (1.0 + 1e-9)
                });
            all_within &= within;
            per_vehicle.insert(
                v.id.to_string(),
                VehicleSummary {
                    peak_thrust_n: pk.thrust_n,
                    peak_tilt_deg: pk.tilt_rad.to_degrees(),
                    peak_body_rate_dps: [
                        pk.body_rate_radps.x.to_degrees(),
                        pk.body_rate_radps.y.to_degrees(),
                        pk.body_rate_radps.z.to_degrees(),
                    ],
                    peak_torque_nm: [pk.torque_nm.x, pk.torque_nm.y, pk.torque_nm.z],
                    within_limits: within,
                },
            );
        }
        let mut formation_error_m = BTreeMap::new();
        for t in REPORT_TIMES_S.iter().filter(|&&t| t <= mission.duration_s) {
            formation_error_m.insert(key(*t), result.at(*t).formation_error_m);
        }
        let end = result.ticks.last().map_or(0.0, |m| m.formation_error_m);
        formation_error_m.insert("end".to_string(), end);
        let mut since = BTreeMap::new();
        for t in [1.0, 2.0, 4.0].iter().filter(|&&t| t <= mission.duration_s) {
            since.insert(key(*t), result.max_error_since(*t));
        }
        let min_pair = min_pairwise(result);
        Summary {
            mission: mission.name.clone(),
            vehicles: mission.vehicle_count(),
            leader: mission.vehicles[mission.leader].id,
            addresses: (!mission.fits_one_network()).then(|| {
                mission
                    .vehicles
                    .iter()
                    .map(|v| (v.id.to_string(), [u32::from(v.network), u32::from(v.system_id)]))
                    .collect()
            }),
            offsets: mission
                .vehicles
                .iter()
                .map(|v| (v.id.to_string(), [v.offset_m.x, v.offset_m.y, v.offset_m.z]))
                .collect(),
            duration_s: mission.duration_s,
            control_rate_hz: mission.control_rate_hz,
            physics_dt_s: mission.physics_dt_s,
            vehicle_steps: result.vehicle_steps,
            formation_error_m,
            max_formation_error_since_m: since,
            settling_time_5cm_s: result.settling_time(0.05),
            centroid_to_leader_end_m: result.ticks.last().map_or(0.0, |m| m.centroid_to_leader_m),
            limits,
            per_vehicle,
            within_limits: all_within,
            min_pairwise_distance_m: min_pair,
            closest_approach: result.closest.map(|c| ClosestApproachSummary {
                pair: [mission.vehicles[c.pair.0].id, mission.vehicles[c.pair.1].id],
                distance_m: c.distance_m,
                t_s: c.t_s,
            }),
            min_separation_m: mission.limits.min_separation_m,
            below_min_separation: match (mission.limits.min_separation_m, result.closest) {
                (Some(d), Some(c)) => c.distance_m < d,
                _ => false,
            },
            blocked_since_s: result
                .separation
                .iter()
                .enumerate()
                .filter_map(|(i, s)| Some((mission.vehicles[i].id.to_string(), s.blocked_since_s?)))
                .collect(),
            wall_time_s,
            phases: Vec::new(),
            commander: None,
            simulator: None,
        }
    }
}

impl Summary {
    /// The terminal warning for a flight whose closest approach came below the mission's
    /// `min_separation_m` (`below_min_separation`), or `None`: the pair by id, the distance,
    /// the time. `simulate` and `fly` print it on stderr and still exit 0 (docs/separation.md).
    pub fn separation_warning(&self) -> Option<String> {
        separation_warning(self.min_separation_m, self.closest_approach.as_ref())
    }
}

/// The warning for a closest approach `closest` below `min_separation_m` (see
/// [`Summary::separation_warning`]).
pub fn separation_warning(min_separation_m: Option<f64>, closest: Option<&ClosestApproachSummary>) -> Option<String> {
    let (d_min, c) = (min_separation_m?, closest?);
    // The same test as `below_min_separation`.
    (c.distance_m < d_min).then(|| {
        format!(
            "warning: vehicles {} and {} came {:.3} m apart at t = {:.2} s, closer than min_separation_m = {d_min} m \
         (summary.json: below_min_separation = true)",
            c.pair[0], c.pair[1], c.distance_m, c.t_s
        )
    })
}

/// Smallest distance between two vehicles over the recorded samples, m.
fn min_pairwise(result: &RunResult) -> f64 {
    let n = result.final_states.len();
    if n < 2 || result.samples.is_empty() {
        return crate::metrics::min_pairwise_distance(
            &result.final_states.iter().map(|s| s.position_m).collect::<Vec<_>>(),
        );
    }
    result
        .samples
        .chunks(n)
        .map(|c| crate::metrics::min_pairwise_distance(&c.iter().map(|s| s.state.position_m).collect::<Vec<_>>()))
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flight_closer_than_the_limit_is_a_warning_naming_the_pair() {
        let c = ClosestApproachSummary { pair: [3, 5], distance_m: 0.712_4, t_s: 4.256 };
        let w = separation_warning(Some(0.8), Some(&c)).expect("below");
        assert!(w.starts_with("warning: vehicles 3 and 5 came 0.712 m apart at t = 4.26 s"), "{w}");
        assert!(w.contains("min_separation_m = 0.8 m"), "{w}");
        // At or above the limit, without a limit, or without a pair: nothing.
        let at = ClosestApproachSummary { distance_m: 0.8, ..c.clone() };
        assert_eq!(separation_warning(Some(0.8), Some(&at)), None);
        assert_eq!(separation_warning(None, Some(&c)), None);
        assert_eq!(separation_warning(Some(0.8), None), None);
    }

    #[test]
    fn the_limits_say_how_the_torque_is_cut() {
        use quadform_sim::profile::TorqueSaturation;
        let realistic = quadform_sim::Profile::realistic(&quadform_sim::Airframe::paper(), 2.5);
        assert_eq!(Limits::of(&realistic).torque_saturation, Some("axis"));
        let mixer = quadform_sim::Profile { torque_saturation: TorqueSaturation::Mixer, ..realistic };
        assert_eq!(Limits::of(&mixer).torque_saturation, Some("mixer"));
        assert_eq!(Limits::of(&quadform_sim::Profile::ideal()).torque_saturation, None);
    }

    #[test]
    fn the_simulator_block_gives_the_share_on_time_and_the_rate() {
        let r = quadform_sim::fleet::FleetReport {
            ticks: 60_000,
            ticks_on_time: 59_946,
            worst_lateness_s: 0.0123,
            wall_time_s: 62.5,
            frames_out: 9_000_000,
            datagrams_out: 4_375_000,
            shed_frames: 12,
            ..Default::default()
        };
        let s = SimulatorSummary::new(&r);
        assert!((s.on_time_percent - 99.91).abs() < 1e-9, "{}", s.on_time_percent);
        assert!((s.worst_late_ms - 12.3).abs() < 1e-9);
        assert!((s.datagrams_per_s - 70_000.0).abs() < 1e-9);
        assert_eq!((s.physics_ticks, s.frames_sent, s.frames_shed), (60_000, 9_000_000, 12));
        let json = serde_json::to_value(&s).unwrap_or_default();
        assert_eq!(json["on_time_percent"], serde_json::json!(s.on_time_percent));
    }
}
