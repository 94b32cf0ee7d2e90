//! A flight to replay, from what quadform wrote: a .tlog (`fly --log`) or an output folder
//! (`simulate`/`fly --out`: trajectory.csv and summary.json), as the view's frames at a steady
//! [`REPLAY_RATE_HZ`].
//!
//! Pure: bytes and text in, a [`Replay`] or a [`ReplayError`] out; the command reads the files.
//! Each error says what is wrong with the input in words a user can act on. A .tlog that stops
//! early (torn or followed by something that is not a record) still replays up to where it
//! stops, with a warning: the log of a commander that was killed is the one most worth seeing.
//!
//! What each source can show: a .tlog has what went over the wire — positions and attitudes as
//! the vehicles reported them, modes and arming from their heartbeats, their STATUSTEXTs, and
//! when a vehicle fell silent — but no mission: no slots, no links, no phases. An output folder
//! has the slots (the reference each vehicle tracked), thrust and, from summary.json, the phases
//! and events; its clock is mission time.

use std::collections::BTreeMap;

use mavlink::dialects::common::{MavMessage, MavModeFlag};
use nalgebra::{UnitQuaternion, Vector3};
use quadform_sim::link::codec::{decode_datagram, Inbound};

use super::model::{self, Closest, EventLine, Frame, PhaseSpan, Replay, Scene, VehicleFrame};
use crate::commander::dialect::Dialect;
use crate::record::tlog::{read_records, TlogStop};

/// Frames per second of a replay.
pub const REPLAY_RATE_HZ: f64 = 20.0;

/// A vehicle silent for longer than this is shown as out of the formation (the commander's
/// own limit, `TrackLimits::stale_after_s`), s.
pub const SILENT_AFTER_S: f64 = 0.5;

/// Why a replay cannot be made.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ReplayError {
    /// The bytes are not a .tlog at all (nor anything else quadform reads).
    NotATlog(String),
    /// A .tlog without a single vehicle position in it.
    NoPositions(String),
    /// trajectory.csv is not quadform's.
    BadCsv(String),
}

impl std::fmt::Display for ReplayError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReplayError::NotATlog(s) | ReplayError::NoPositions(s) | ReplayError::BadCsv(s) => f.write_str(s),
        }
    }
}

/// What one vehicle last said, as a .tlog is read in order.
#[derive(Clone, Debug, Default)]
struct Heard {
    last_s: Option<f64>,
    position: Option<(f64, u32, [f64; 3])>,
    tilt_deg: Option<f64>,
    mode: Option<String>,
    armed: bool,
}

/// Replay `bytes`, a .tlog named `name`.
pub fn from_tlog(name: &str, bytes: &[u8]) -> Result<Replay, ReplayError> {
    let read = read_records(bytes);
    let mut decoded = Vec::new();
    let mut frames = Vec::new();
    for &(unix_us, frame) in &read.records {
        frames.clear();
        decode_datagram(frame, &mut frames);
        for f in frames.drain(..) {
            if let Inbound::Message { header, message, .. } = f {
                decoded.push((unix_us, header.system_id, header.component_id, *message));
            }
        }
    }
    if decoded.is_empty() {
        return Err(ReplayError::NotATlog(format!(
            "{name} is not a .tlog (no MAVLink record at its start) nor an output folder: \
             quadform view replays a `fly --log FILE.tlog` or a `simulate`/`fly --out DIR` folder"
        )));
    }
    let t0_us = decoded.iter().map(|d| d.0).min().unwrap_or(0);
    let at_s = |us: u64| us.saturating_sub(t0_us) as f64 * 1e-6;
    // The vehicles: every sender of a position, component 1 (the autopilot), by system id.
    let mut ids: Vec<u8> = decoded
        .iter()
        .filter(|(_, _, c, m)| *c == 1 && matches!(m, MavMessage::LOCAL_POSITION_NED(_)))
        .filter_map(|(_, s, _, _)| u8::try_from(*s).ok())
        .collect();
    ids.sort_unstable();
    ids.dedup();
    if ids.is_empty() {
        return Err(ReplayError::NoPositions(format!(
            "{name}: {} MAVLink frames, but no vehicle position (LOCAL_POSITION_NED) among them: nothing to show",
            decoded.len()
        )));
    }
    let end_s = decoded.iter().map(|d| at_s(d.0)).fold(0.0, f64::max);
    let index: BTreeMap<u8, usize> = ids.iter().enumerate().map(|(k, id)| (*id, k)).collect();
    let mut heard = vec![Heard::default(); ids.len()];
    let mut events: Vec<EventLine> = Vec::new();
    let mut event = |t_s: f64, vehicle: Option<u8>, text: String| {
        let seq = events.len();
        events.push(EventLine { seq, t_s, vehicle, text });
    };
    let mut out = Vec::new();
    let mut closest: Option<Closest> = None;
    let mut next = 0;
    let steps = (end_s * REPLAY_RATE_HZ).floor() as usize;
    for k in 0..=steps {
        let t_s = k as f64 / REPLAY_RATE_HZ;
        while let Some((us, sys, comp, m)) = decoded.get(next).filter(|d| at_s(d.0) <= t_s + 1e-9) {
            next += 1;
            let Some(&i) = u8::try_from(*sys).ok().and_then(|s| index.get(&s)).filter(|_| *comp == 1) else { continue };
            let (h, id, s) = (&mut heard[i], ids[i], at_s(*us));
            if let Some(last) = h.last_s.filter(|l| s - l > SILENT_AFTER_S) {
                event(s, Some(id), format!("heard again after {:.2} s of silence", s - last));
            }
            h.last_s = Some(s);
            match m {
                MavMessage::LOCAL_POSITION_NED(p) => {
                    h.position = Some((s, p.time_boot_ms, [f64::from(p.x), f64::from(p.y), f64::from(p.z)]));
                }
                MavMessage::ATTITUDE_QUATERNION(a) => {
                    let q = nalgebra::Quaternion::new(a.q1, a.q2, a.q3, a.q4).cast::<f64>();
                    if q.coords.iter().all(|x| x.is_finite()) && q.norm() > 0.5 {
                        let q = UnitQuaternion::new_normalize(q);
                        h.tilt_deg = Some(quadform_sim::frame::tilt_rad(&q).to_degrees());
                    }
                }
                MavMessage::HEARTBEAT(hb) => {
                    let mode =
                        Dialect::recognise(hb.autopilot).unwrap_or_default().mode_name(hb.base_mode, hb.custom_mode);
                    let armed = hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                    if h.mode.as_ref().is_some_and(|m| *m != mode) {
                        event(s, Some(id), format!("mode {mode}"));
                    }
                    if h.mode.is_some() && armed != h.armed {
                        event(s, Some(id), if armed { "armed".to_string() } else { "disarmed".to_string() });
                    }
                    h.mode = Some(mode);
                    h.armed = armed;
                }
                MavMessage::STATUSTEXT(st) => {
                    let text = String::from_utf8_lossy(&st.text.to_vec()).trim_end_matches('\0').trim().to_string();
                    if !text.is_empty() {
                        event(s, Some(id), text);
                    }
                }
                _ => {}
            }
        }
        // Silences, noted when they pass the limit.
        for (i, h) in heard.iter().enumerate() {
            if let Some(last) = h.last_s {
                let silent = t_s - last;
                if silent > SILENT_AFTER_S && silent <= SILENT_AFTER_S + 1.0 / REPLAY_RATE_HZ {
                    event(last + SILENT_AFTER_S, Some(ids[i]), format!("no telemetry for {SILENT_AFTER_S:.1} s"));
                }
            }
        }
        let vehicles: Vec<VehicleFrame> = ids
            .iter()
            .zip(&heard)
            .map(|(id, h)| {
                let age = h.last_s.map(|l| t_s - l);
                VehicleFrame {
                    id: *id,
                    position_m: h.position.map(|p| p.2),
                    telemetry_ms: h.position.map(|p| p.1),
                    slot_m: None,
                    mode: h.mode.clone().unwrap_or_else(|| "-".to_string()),
                    armed: h.armed,
                    link_age_s: age,
                    error_m: None,
                    present: age.is_some_and(|a| a <= SILENT_AFTER_S),
                    thrust_n: None,
                    tilt_deg: h.tilt_deg,
                }
            })
            .collect();
        closest = model::closest_so_far(closest, t_s, &vehicles);
        out.push(Frame { t_s, stage: "replay".to_string(), closest, vehicles, ..Frame::default() });
    }
    let warning = read.stop.map(|(at, why)| {
        let what = match why {
            TlogStop::Torn => format!("is truncated: its last record, at byte {at}, is cut short"),
            TlogStop::NotARecord => format!("stops being a .tlog at byte {at} (no MAVLink record there)"),
        };
        format!("{name} {what}; replaying the {end_s:.1} s up to there")
    });
    Ok(Replay {
        scene: Scene {
            mode: "replay",
            name: name.to_string(),
            source: format!("{name} (.tlog: {} vehicles, {:.1} s)", ids.len(), end_s),
            duration_s: end_s,
            vehicle_ids: ids,
            ..Scene::default()
        },
        frames: out,
        phases: Vec::new(),
        events,
        warning,
    })
}

/// Replay an output folder named `name`: its trajectory.csv text, and its summary.json text if
/// it has one (phases, events and the mission's name).
pub fn from_output(name: &str, csv: &str, summary: Option<&str>) -> Result<Replay, ReplayError> {
    let mut lines = csv.lines();
    if lines.next().map(str::trim) != Some(crate::record::csv::HEADER) {
        return Err(ReplayError::BadCsv(format!(
            "{name}/trajectory.csv does not start with quadform's header ({})",
            crate::record::csv::HEADER
        )));
    }
    // (t, id) → one row's numbers.
    let mut rows: Vec<(f64, u8, Vec<f64>)> = Vec::new();
    for (k, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let cols: Result<Vec<f64>, _> = line.split(',').map(|c| c.trim().parse::<f64>()).collect();
        match cols {
            Ok(c) if c.len() == 19 && c.iter().all(|x| x.is_finite()) && (1.0..=255.0).contains(&c[1]) => {
                rows.push((c[0], c[1] as u8, c));
            }
            _ => {
                return Err(ReplayError::BadCsv(format!(
                    "{name}/trajectory.csv line {}: not 19 numbers (t, id, position, velocity, attitude, rates, thrust, reference)",
                    k + 2
                )))
            }
        }
    }
    if rows.is_empty() {
        return Err(ReplayError::BadCsv(format!("{name}/trajectory.csv has no samples")));
    }
    let mut ids: Vec<u8> = rows.iter().map(|r| r.1).collect();
    ids.sort_unstable();
    ids.dedup();
    let summary: Option<serde_json::Value> = summary.and_then(|s| serde_json::from_str(s).ok());
    // The commander's clock of the phases and events, against the csv's mission time: the
    // formation phase starts at mission time 0.
    let phase_list = summary.as_ref().and_then(|s| s["phases"].as_array().cloned()).unwrap_or_default();
    let t0 = phase_list
        .iter()
        .find(|p| p["name"].as_str() == Some("formation"))
        .and_then(|p| p["start_s"].as_f64())
        .unwrap_or(0.0);
    let phases: Vec<PhaseSpan> = phase_list
        .iter()
        .filter_map(|p| {
            Some(PhaseSpan {
                name: p["name"].as_str()?.to_string(),
                start_s: p["start_s"].as_f64()? - t0,
                end_s: p["end_s"].as_f64().map(|e| e - t0),
            })
        })
        .collect();
    let events: Vec<EventLine> = summary
        .as_ref()
        .and_then(|s| s["commander"]["events"].as_array().cloned())
        .unwrap_or_default()
        .iter()
        .enumerate()
        .filter_map(|(seq, e)| {
            Some(EventLine {
                seq,
                t_s: e["t_s"].as_f64()? - t0,
                vehicle: e["vehicle"].as_u64().and_then(|v| u8::try_from(v).ok()),
                text: e["text"].as_str()?.to_string(),
            })
        })
        .collect();
    let mission_name = summary.as_ref().and_then(|s| s["mission"].as_str().map(str::to_string));
    // Group the rows by sample time, keeping one frame per 1/REPLAY_RATE_HZ.
    let mut frames: Vec<Frame> = Vec::new();
    let mut closest = None;
    let mut k = 0;
    // The next frame is the first sample at or after the next tick of a REPLAY_RATE_HZ grid.
    let first_t = rows[0].0;
    let mut tick = 0u32;
    while k < rows.len() {
        let t = rows[k].0;
        let end = rows[k..].iter().position(|r| r.0 != t).map_or(rows.len(), |n| k + n);
        let due = t + 1e-6 >= first_t + f64::from(tick) / REPLAY_RATE_HZ;
        if due {
            while first_t + f64::from(tick) / REPLAY_RATE_HZ <= t + 1e-6 {
                tick += 1;
            }
            let vehicles: Vec<VehicleFrame> = ids
                .iter()
                .map(|id| {
                    let row = rows[k..end].iter().find(|r| r.1 == *id);
                    let Some((_, _, c)) = row else {
                        return VehicleFrame { id: *id, mode: "-".into(), ..VehicleFrame::default() };
                    };
                    let q = UnitQuaternion::new_normalize(nalgebra::Quaternion::new(c[8], c[9], c[10], c[11]));
                    let (p, r) = ([c[2], c[3], c[4]], [c[16], c[17], c[18]]);
                    VehicleFrame {
                        id: *id,
                        position_m: Some(p),
                        telemetry_ms: None,
                        slot_m: Some(r),
                        mode: "-".into(),
                        armed: true,
                        link_age_s: None,
                        error_m: Some((Vector3::from(p) - Vector3::from(r)).norm()),
                        present: true,
                        thrust_n: Some(c[15]),
                        tilt_deg: Some(quadform_sim::frame::tilt_rad(&q).to_degrees()),
                    }
                })
                .collect();
            closest = model::closest_so_far(closest, t, &vehicles);
            let stage = phases
                .iter()
                .rev()
                .find(|p| p.start_s <= t + 1e-9)
                .map_or_else(|| "formation".to_string(), |p| p.name.clone());
            frames.push(Frame { t_s: t, mission_t_s: Some(t), stage, closest, vehicles, ..Frame::default() });
        }
        k = end;
    }
    let first = frames.first().map_or(0.0, |f| f.t_s);
    let last = frames.last().map_or(0.0, |f| f.t_s);
    Ok(Replay {
        scene: Scene {
            mode: "replay",
            name: mission_name.unwrap_or_else(|| name.to_string()),
            source: format!("{name} (output folder: {} vehicles, {:.1} s)", ids.len(), last - first),
            duration_s: last,
            vehicle_ids: ids,
            ..Scene::default()
        },
        frames,
        phases,
        events,
        warning: if summary.is_none() {
            Some(format!("{name} has no readable summary.json: no phases or events"))
        } else {
            None
        },
    })
}

/// `replay` drawn with its `mission`'s scene: the topology's links, the leader and the limits,
/// the vehicles in the mission's order (one the log never heard from is shown without a
/// position). Err: a vehicle in the log that the mission does not have (the wrong mission).
pub fn with_mission(mut replay: Replay, mission: &crate::mission::Mission) -> Result<Replay, ReplayError> {
    let ids: Vec<u8> = mission.vehicles.iter().map(|v| v.system_id).collect();
    if let Some(stranger) = replay.scene.vehicle_ids.iter().find(|id| !ids.contains(id)) {
        return Err(ReplayError::NotATlog(format!(
            "{}: vehicle {stranger} is in it but not in the mission {} (its ids: {ids:?}): is it the flight's mission?",
            replay.scene.name, mission.name
        )));
    }
    let mut scene = Scene::for_mission(mission, "replay", replay.scene.source.clone());
    scene.duration_s = replay.scene.duration_s;
    for f in &mut replay.frames {
        let mut heard = std::mem::take(&mut f.vehicles);
        f.vehicles = ids
            .iter()
            .map(|id| match heard.iter().position(|v| v.id == *id) {
                Some(k) => heard.swap_remove(k),
                None => VehicleFrame { id: *id, mode: "-".into(), ..VehicleFrame::default() },
            })
            .collect();
    }
    replay.scene = scene;
    Ok(replay)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::*;
    use mavlink::MavHeader;
    use quadform_sim::link::codec::encode;

    fn record(log: &mut Vec<u8>, unix_us: u64, sys: u8, m: &MavMessage) {
        let mut w = crate::record::tlog::TlogWriter::new(Vec::new());
        let mut bytes = Vec::new();
        encode(MavHeader { system_id: u32::from(sys), component_id: 1, sequence: 0 }, m, &mut bytes);
        let _ = w.record_frame(unix_us, &bytes);
        log.extend(w.into_inner().unwrap_or_default());
    }

    fn position(ms: u32, x: f32) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: ms,
            x,
            y: 1.0,
            z: -2.0,
            ..Default::default()
        })
    }

    /// Two vehicles for 2 s at 20 Hz; vehicle 2 silent from 1.0 s.
    fn log() -> Vec<u8> {
        let mut log = Vec::new();
        for k in 0..=40u32 {
            let us = 1_700_000_000_000_000 + u64::from(k) * 50_000;
            record(&mut log, us, 1, &position(k * 50, k as f32 * 0.1));
            if k <= 20 {
                record(&mut log, us, 2, &position(k * 50, 5.0));
            }
        }
        log
    }

    #[test]
    fn a_tlog_replays_each_vehicle_where_it_last_reported_at_each_frame() {
        let r = from_tlog("t.tlog", &log()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.scene.vehicle_ids, [1, 2]);
        assert_eq!(r.frames.len(), 41);
        let f = &r.frames[10];
        assert!((f.t_s - 0.5).abs() < 1e-9);
        assert_eq!(f.vehicles[0].telemetry_ms, Some(500));
        let p = f.vehicles[0].position_m.unwrap_or_default();
        assert!((p[0] - 1.0).abs() < 1e-6 && (p[2] + 2.0).abs() < 1e-6, "{p:?}");
        assert!(r.warning.is_none());
        // Vehicle 2 goes silent at 1.0 s: out from 1.5 s, and an event says so.
        assert!(r.frames[30].vehicles[1].present);
        assert!(!r.frames[31].vehicles[1].present);
        assert!(r.events.iter().any(|e| e.vehicle == Some(2) && e.text.contains("no telemetry")), "{:?}", r.events);
        let c = r.frames[0].closest.unwrap_or_else(|| panic!("no closest pair"));
        assert_eq!(c.ids, [1, 2]);
    }

    #[test]
    fn with_its_mission_a_tlog_has_the_missions_links_limits_and_order() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("mission/demo.toml");
        let mission = crate::mission::Mission::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let r = from_tlog("t.tlog", &log()).unwrap_or_else(|e| panic!("{e}"));
        let r = with_mission(r, &mission).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.scene.links.len(), 10);
        assert!(r.scene.thrust_max_n.is_some());
        assert_eq!(r.frames[10].vehicles.iter().map(|v| v.id).collect::<Vec<_>>(), [1, 2, 3, 4, 5]);
        assert!(r.frames[10].vehicles[2].position_m.is_none(), "vehicle 3 is not in the log");
        assert!(r.frames[10].vehicles[1].position_m.is_some());
        let mut one = mission.clone();
        one.vehicles.truncate(1);
        assert!(with_mission(from_tlog("t.tlog", &log()).unwrap_or_default(), &one)
            .is_err_and(|e| e.to_string().contains("vehicle 2")));
    }

    #[test]
    fn a_truncated_tlog_replays_up_to_its_last_record_and_says_so() {
        let whole = log();
        let cut = &whole[..whole.len() - 7];
        let r = from_tlog("cut.tlog", cut).unwrap_or_else(|e| panic!("{e}"));
        assert!(r.warning.as_deref().is_some_and(|w| w.contains("truncated")), "{:?}", r.warning);
        assert!(r.frames.len() >= 40, "{} frames", r.frames.len());
    }

    #[test]
    fn bad_inputs_are_named() {
        let e = from_tlog("x.txt", b"hello, this is a text file and not a log").err();
        assert!(matches!(&e, Some(ReplayError::NotATlog(m)) if m.contains("not a .tlog")), "{e:?}");
        let mut hb_only = Vec::new();
        record(&mut hb_only, 1, 1, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        assert!(matches!(from_tlog("h.tlog", &hb_only), Err(ReplayError::NoPositions(_))));
        assert!(matches!(from_output("d", "a,b\n1,2\n", None), Err(ReplayError::BadCsv(_))));
        let csv = format!("{}\n0.0,1,oops\n", crate::record::csv::HEADER);
        assert!(matches!(from_output("d", &csv, None), Err(ReplayError::BadCsv(m)) if m.contains("line 2")));
    }

    #[test]
    fn an_output_folder_replays_at_20_hz_on_mission_time_with_its_phases() {
        let mut csv = format!("{}\n", crate::record::csv::HEADER);
        for k in 0..=100 {
            let t = f64::from(k) * 0.02;
            for id in 1..=2 {
                csv +=
                    &format!("{t:.4},{id},{},0,-1,0,0,0,1,0,0,0,0,0,0,6.0,{},0,-1\n", f64::from(id) + t, f64::from(id));
            }
        }
        let summary = r#"{"mission":"m","phases":[{"name":"takeoff","start_s":1.0,"end_s":3.0},
            {"name":"formation","start_s":3.0,"end_s":5.0}],"commander":{"events":[{"t_s":4.0,"vehicle":2,"text":"x"}]}}"#;
        let r = from_output("out", &csv, Some(summary)).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.scene.name, "m");
        assert_eq!(r.frames.len(), 41, "2 s at 20 Hz");
        let f = &r.frames[20];
        assert!((f.t_s - 1.0).abs() < 1e-9);
        assert!((f.vehicles[1].error_m.unwrap_or(0.0) - 1.0).abs() < 1e-6);
        assert_eq!(r.phases[0].start_s, -2.0, "phases on mission time");
        assert_eq!(r.events[0].t_s, 1.0);
        assert_eq!(f.stage, "formation");
    }
}
