//! Preflight: a heartbeat from every vehicle the commander hears, each healthy, disarmed and
//! on the ground as the mission starts it (or, with `--resume`, armed and in the air, and not
//! in a pilot's hands), and one autopilot for the flight.
//!
//! The autopilot is recognised per vehicle from its heartbeat ([`super::super::dialect`]); a
//! flight speaks one dialect, so vehicles that run different autopilots are refused here, before
//! anything is asked of them.

use mavlink::dialects::common::{MavLandedState, MavState};

use super::{Next, Peer, Stage, StageTask};
use crate::commander::dialect::{Dialect, ModeClass};
use crate::commander::flight::Commander;
use crate::control::FormationFrame;

/// The preflight stage.
pub struct Preflight;

impl StageTask for Preflight {
    const STAGE: Stage = Stage::Preflight;

    fn update<P: Peer>(c: &mut Commander<P>, now_s: f64, elapsed_s: f64) -> Next {
        let heard = c.slots.iter().filter(|s| s.observed).all(|s| s.session.heartbeat.is_some() && s.peer.is_some());
        if heard && c.config.resume && c.controller.spec().frame != FormationFrame::Fixed {
            // The fade is in NED; a velocity frame turns its slots (not planned for).
            return Next::Refuse(
                "--resume needs a fixed formation frame (this mission's turns with the leader)".to_string(),
            );
        }
        if heard && c.config.resume {
            // A take-over needs to know each vehicle is in the air: its EXTENDED_SYS_STATE can
            // come after its first heartbeat (5 Hz against 1 Hz, from wherever the link starts).
            if let Some(id) = landed_state_unknown(c) {
                if elapsed_s <= c.config.preflight_timeout_s {
                    return Next::Stay;
                }
                return Next::Refuse(format!(
                    "vehicle {id} sent no EXTENDED_SYS_STATE after {} s: --resume takes over vehicles it knows are in the air",
                    c.config.preflight_timeout_s
                ));
            }
        }
        if heard {
            if let Some(why) = health(c) {
                return Next::Refuse(why);
            }
            match one_dialect(c) {
                Ok(d) => c.dialect = d,
                Err(why) => return Next::Refuse(why),
            }
            return Next::Done;
        }
        if elapsed_s > c.config.preflight_timeout_s {
            return Next::Refuse(missing(c));
        }
        let _ = now_s;
        Next::Stay
    }
}

/// The first vehicle of ours heard without a landed state yet (EXTENDED_SYS_STATE), if any.
fn landed_state_unknown<P: Peer>(c: &Commander<P>) -> Option<u8> {
    let external = c.external_leader();
    c.slots
        .iter()
        .enumerate()
        .filter(|(i, s)| s.ours && Some(*i) != external && s.session.heartbeat.is_some())
        .find(|(_, s)| s.session.landed_state.is_none())
        .map(|(_, s)| s.session.system_id)
}

/// Why a vehicle may not fly (not armed already, not in a critical state, landed as the
/// mission expects; with `--resume`, flying and not a pilot's), if one may not.
fn health<P: Peer>(c: &Commander<P>) -> Option<String> {
    let ground = c.mission.ground.map(|g| g.z_m);
    let external = c.external_leader();
    for (i, (s, v)) in c.slots.iter().zip(&c.mission.vehicles).enumerate() {
        let id = s.session.system_id;
        let Some(hb) = s.session.heartbeat else { continue };
        if Some(i) == external {
            // Someone else's vehicle: armed and airborne is how it may well be.
            if matches!(hb.system_status, MavState::MAV_STATE_CRITICAL | MavState::MAV_STATE_EMERGENCY) {
                return Some(format!("the external leader (vehicle {id}) reports {:?}", hb.system_status));
            }
            continue;
        }
        if !s.ours {
            // An agent's neighbour: its own agent checks it.
            continue;
        }
        let in_air = s.session.landed_state.is_some_and(|l| {
            !matches!(l, MavLandedState::MAV_LANDED_STATE_ON_GROUND | MavLandedState::MAV_LANDED_STATE_UNDEFINED)
        });
        if c.config.resume {
            // A take-over: every vehicle flying. A failsafe (PX4: CRITICAL) is what a
            // commander that stopped leaves behind; an emergency is not taken over.
            if !(s.session.armed() && in_air) {
                return Some(format!(
                    "vehicle {id} is not flying ({}, {}): --resume takes over vehicles that are armed and in the air",
                    if s.session.armed() { "armed" } else { "disarmed" },
                    if in_air { "in the air" } else { "on the ground" },
                ));
            }
            if hb.system_status == MavState::MAV_STATE_EMERGENCY {
                return Some(format!("vehicle {id} reports an emergency; not taking it over"));
            }
            // A failsafe's fallback (Position, Hold, Loiter, Brake; Land, RTL) is taken over; a
            // vehicle a pilot flies is not taken from the pilot.
            if s.session.mode().is_some_and(|m| m.class == ModeClass::Pilot) {
                return Some(format!(
                    "vehicle {id} flies {}, a pilot's mode: --resume does not take a vehicle from its pilot",
                    s.session.mode_name()
                ));
            }
            continue;
        }
        if s.session.armed() {
            return Some(format!(
                "vehicle {id} is already armed; quadform fly starts from disarmed vehicles{}",
                if in_air {
                    " (to take over vehicles left flying by a commander that stopped, pass --resume)"
                } else {
                    ""
                }
            ));
        }
        if matches!(hb.system_status, MavState::MAV_STATE_CRITICAL | MavState::MAV_STATE_EMERGENCY) {
            return Some(format!("vehicle {id} reports {:?}; fix it before flying", hb.system_status));
        }
        let on_ground_expected = ground.is_some_and(|z| v.initial_state.position_m.z >= z - 0.05);
        if s.session.landed_state == Some(MavLandedState::MAV_LANDED_STATE_IN_AIR) && on_ground_expected {
            return Some(format!("vehicle {id} is in the air, but the mission starts it on the ground"));
        }
    }
    None
}

/// The one autopilot the vehicles of ours run, by their heartbeats (PX4 when none says one the
/// commander knows); an error naming who runs what when they differ, or when they run another
/// dialect than the mission's `[vehicles] autopilot` says (its model of their attitude loop and
/// their take-off would be wrong).
fn one_dialect<P: Peer>(c: &Commander<P>) -> Result<Dialect, String> {
    let mut found: Vec<(Dialect, Vec<String>)> = Vec::new();
    for s in c.slots.iter().filter(|s| s.ours) {
        let d = s.session.dialect();
        let id = s.session.system_id.to_string();
        match found.iter_mut().find(|(k, _)| *k == d) {
            Some((_, ids)) => ids.push(id),
            None => found.push((d, vec![id])),
        }
    }
    match found.as_slice() {
        [] => Ok(Dialect::default()),
        [(d, ids)] => {
            let expected = Dialect::for_stack(c.mission.autopilot);
            if *d != expected {
                return Err(format!(
                    "vehicle(s) {} run {}, but the mission assumes {} ([vehicles] autopilot = \"{}\"); set autopilot = \"{}\" in the mission or fly with --autopilot {}",
                    ids.join(", "),
                    d.name(),
                    expected.name(),
                    c.mission.autopilot,
                    if *d == Dialect::ArduPilot { "ardupilot" } else { "px4" },
                    if *d == Dialect::ArduPilot { "ardupilot" } else { "px4" }
                ));
            }
            Ok(*d)
        }
        _ => {
            let who: Vec<String> =
                found.iter().map(|(d, ids)| format!("vehicle(s) {} run {}", ids.join(", "), d.name())).collect();
            Err(format!("{}: one flight flies one autopilot", who.join(", ")))
        }
    }
}

/// The preflight error when not every vehicle was heard: who is missing, what was heard
/// instead, and whose frames were refused for their signature.
fn missing<P: Peer>(c: &Commander<P>) -> String {
    let missing: Vec<String> = c
        .slots
        .iter()
        .filter(|s| s.observed && s.session.heartbeat.is_none())
        .map(|s| s.session.system_id.to_string())
        .collect();
    let mut why = format!(
        "no heartbeat from vehicle(s) {} after {} s; are they running and sending to this commander?",
        missing.join(", "),
        c.config.preflight_timeout_s
    );
    if !c.unknown_systems.is_empty() {
        let heard: Vec<String> = c.unknown_systems.iter().map(u32::to_string).collect();
        why += &format!(" (heard system id(s) {} that the mission does not have)", heard.join(", "));
    }
    if !c.unsigned_systems.is_empty() {
        let refused: Vec<String> = c.unsigned_systems.iter().map(u32::to_string).collect();
        why += &format!(
            "; refused frames from system id(s) {} that were not signed with this commander's key \
             (unsigned, another key, or replayed): give the vehicles the same --signing-key",
            refused.join(", ")
        );
    }
    why
}
