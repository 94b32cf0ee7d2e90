//! Land: every vehicle of ours kept commanded until it reports that it lands, then the flight
//! waits for every vehicle still heard to be down and disarmed. Vehicles that went silent are
//! their failsafe's to land.
//!
//! From the formation (vehicles flying our setpoints) landing is two steps. First the formation
//! **brakes**: the mission clock slows down to a stop ([`LandHold::warp`]), so the leader's
//! reference comes to rest along its own path with no jump in its acceleration; the slots
//! freeze, and the control core keeps streaming, so the vehicles stop together, in formation,
//! on our setpoints. Once every vehicle flown is slower than [`STOPPED_MPS`] (after [`BRAKE_MIN_S`], at most [`BRAKE_MAX_S`]), NAV_LAND goes to every
//! vehicle (both autopilots take it; ArduCopter switches to LAND), and each descends on the
//! spot. A vehicle is streamed its hold setpoint — its slot of the stopped formation — until it
//! **reports** that it lands: its NAV_LAND acknowledged, a landing mode in its heartbeat (PX4
//! AUTO.LAND, ArduCopter LAND), `MAV_LANDED_STATE_LANDING` or on the ground, or disarmed. Until
//! then a NAV_LAND lost on the way is resent by the session (0.5 s, eight attempts) and, should
//! every attempt go unanswered or be refused, asked again every [`LAND_RETRY_S`]: a vehicle is
//! never left flying its last formation setpoint. (Before, every setpoint stopped at NAV_LAND:
//! a vehicle whose NAV_LAND was lost flew its last circle setpoint until its offboard-loss
//! failsafe while the others braked, 0.135–0.274 m from them within a second.)
//!
//! Entered before the formation (an abort on the ground, a Ctrl-C), NAV_LAND goes out at once
//! and nothing is streamed (ArduCopter's take-off must not see an attitude target).

use mavlink::dialects::common::MavLandedState;

use super::{Next, Peer, Stage, StageTask};
use crate::commander::dialect::ModeClass;
use crate::commander::flight::{Commander, Slot};
use crate::commander::session::CommandResult;
use crate::control::FormationFrame;
use crate::trajectory::TrajectorySample;

/// The formation's reference brakes at this deceleration along its velocity, m/s².
pub const LAND_BRAKE_MPS2: f64 = 2.0;
/// Every vehicle flown is stopped once slower than this, m/s (measured).
pub const STOPPED_MPS: f64 = 0.1;
/// The brake lasts at least this long, s.
pub const BRAKE_MIN_S: f64 = 0.5;
/// ... and at most this long: NAV_LAND then goes out whatever the speeds, s.
pub const BRAKE_MAX_S: f64 = 6.0;
/// A vehicle whose NAV_LAND went unanswered after every attempt, or was refused, is asked again
/// this long after, s (and kept on its hold setpoint meanwhile).
pub const LAND_RETRY_S: f64 = 1.0;

/// The landing of a formation that flew our setpoints: the braking reference its vehicles fly,
/// then hold, until each reports that it lands.
#[derive(Clone, Copy, Debug)]
pub struct LandHold {
    /// The leader's reference when the brake began.
    pub from: TrajectorySample,
    /// The mission time when the brake began, s; None for a reference the commander cannot
    /// slow down (an external leader's, a take-over's fade), which brakes on a straight line.
    pub mission_t_s: Option<f64>,
    /// How long the brake's time warp takes, s.
    pub brake_s: f64,
    /// When the brake began, s.
    pub since_s: f64,
    /// When NAV_LAND went to every vehicle (the brake is over), s.
    pub asked_s: Option<f64>,
}

impl LandHold {
    /// A brake from the leader's reference `from` at mission time `mission_t_s`, at `now_s`:
    /// long enough that slowing the trajectory's clock down asks at most about
    /// [`LAND_BRAKE_MPS2`] along the path.
    pub fn new(from: TrajectorySample, mission_t_s: Option<f64>, now_s: f64) -> Self {
        let speed = from.velocity_mps.norm();
        let brake_s = if speed.is_finite() { (1.5 * speed / LAND_BRAKE_MPS2).max(1.0) } else { 1.0 };
        Self { from, mission_t_s, brake_s, since_s: now_s, asked_s: None }
    }

    /// The brake as a time warp of the mission clock at `now_s`: the mission time `s` the
    /// reference is at, and its first three derivatives. The clock's rate falls from 1 to 0
    /// along a smoothstep over [`LandHold::brake_s`], so the reference's acceleration changes
    /// without a jump. (A reference that jumped to rest left the leader to brake on its
    /// feedback alone, and the followers, told nothing of it, overran it: to 3.3 cm over a lossy
    /// link; one that braked on a straight line cut the circle's centripetal acceleration at
    /// once, the vehicles slid out of it and two came within 0.17 m.)
    pub fn warp(&self, now_s: f64) -> Option<[f64; 4]> {
        let t0 = self.mission_t_s?;
        let b = self.brake_s;
        let u = ((now_s - self.since_s) / b).clamp(0.0, 1.0);
        let s = t0 + b * (u - u.powi(3) + 0.5 * u.powi(4));
        let rate = 1.0 - (3.0 * u * u - 2.0 * u.powi(3));
        let (d2, d3) = if u < 1.0 { (-(6.0 * u - 6.0 * u * u) / b, -(6.0 - 12.0 * u) / (b * b)) } else { (0.0, 0.0) };
        Some([s, rate, d2, d3])
    }

    /// The leader's reference at `now_s`, given the mission's reference `at(s)` at mission
    /// time `s`: slowed down to rest along its own path ([`LandHold::warp`]); or, for one that
    /// cannot be slowed down, straight on along its velocity, decelerating at
    /// [`LAND_BRAKE_MPS2`] until at rest.
    pub fn reference(&self, now_s: f64, at: impl Fn(f64) -> TrajectorySample) -> TrajectorySample {
        if let Some([s, d1, d2, d3]) = self.warp(now_s) {
            let r = at(s);
            return TrajectorySample {
                position_m: r.position_m,
                velocity_mps: r.velocity_mps * d1,
                accel_mps2: r.accel_mps2 * (d1 * d1) + r.velocity_mps * d2,
                jerk_mps3: r.jerk_mps3 * d1.powi(3) + r.accel_mps2 * (3.0 * d1 * d2) + r.velocity_mps * d3,
            };
        }
        let (p0, v0) = (self.from.position_m, self.from.velocity_mps);
        let speed = v0.norm();
        let rest = TrajectorySample { position_m: p0, ..TrajectorySample::default() };
        if !(speed.is_finite() && speed > 1e-6) {
            return rest;
        }
        let dir = v0 / speed;
        let stop_s = speed / LAND_BRAKE_MPS2;
        let tau = (now_s - self.since_s).clamp(0.0, stop_s);
        let position_m = p0 + v0 * tau - 0.5 * LAND_BRAKE_MPS2 * tau * tau * dir;
        if tau >= stop_s {
            return TrajectorySample { position_m, ..rest };
        }
        TrajectorySample {
            position_m,
            velocity_mps: v0 - LAND_BRAKE_MPS2 * tau * dir,
            accel_mps2: -LAND_BRAKE_MPS2 * dir,
            ..rest
        }
    }
}

/// Whether the vehicle says it lands (or is down): a landing mode in its heartbeat, its landed
/// state, or disarmed. (An acknowledged NAV_LAND is the other report: [`Land::update`].)
fn reports_landing<P>(s: &Slot<P>) -> bool {
    let landing_mode = s.session.mode().is_some_and(|m| m.class == ModeClass::Landing);
    let landed = matches!(
        s.session.landed_state,
        Some(MavLandedState::MAV_LANDED_STATE_LANDING | MavLandedState::MAV_LANDED_STATE_ON_GROUND)
    );
    landing_mode || landed || (s.session.heartbeat.is_some() && !s.session.armed())
}

/// The land stage.
pub struct Land;

impl Land {
    /// NAV_LAND to every vehicle of ours that does not land yet and has no command in flight.
    fn ask<P: Peer>(c: &mut Commander<P>, now_s: f64) {
        let (command, params) = c.dialect.land_command();
        for s in c.slots.iter_mut().filter(|s| s.ours && !s.landing) {
            if s.session.send_command(now_s, command, params).is_ok() {
                s.land_asked_s = Some(now_s);
            } else if s.land_asked_s.is_none() {
                // After the command in flight (a Hold, say): still asked.
                s.session.queue_command(command, params);
                s.land_asked_s = Some(now_s);
            }
        }
    }
}

impl StageTask for Land {
    const STAGE: Stage = Stage::Land;

    fn activate<P: Peer>(c: &mut Commander<P>, now_s: f64) {
        if c.land_hold.is_some() {
            // In the land stage already (an abort while landing): NAV_LAND is or will be asked.
            if c.land_hold.is_some_and(|h| h.asked_s.is_some()) {
                Self::ask(c, now_s);
            }
            return;
        }
        // From the formation, the vehicles fly our setpoints: they brake together first.
        if c.formation_end_s.is_some() && c.stage == Stage::Land {
            // The mission's own reference slowed down to rest; an external leader's or a
            // take-over's fade cannot be, and brakes on a straight line.
            let warped = !c.mission.trajectory.is_external() && c.handover.is_none();
            let mission_t_s = c.mission_t0_s.map(|t0| (now_s - t0).max(0.0)).filter(|_| warped);
            c.land_hold = Some(LandHold::new(c.last_leader_ref, mission_t_s, now_s));
            if c.controller.spec().frame == FormationFrame::Fixed {
                // The slots as flown now, still: a shape change or a fade stops where it is.
                let mut frozen = c.controller.offsets().to_vec();
                for o in &mut frozen {
                    *o = crate::control::Offset::fixed(o.position_m);
                }
                c.controller.set_offsets(&frozen);
            }
            return;
        }
        Self::ask(c, now_s);
    }

    fn update<P: Peer>(c: &mut Commander<P>, now_s: f64, elapsed_s: f64) -> Next {
        if let Some(mut hold) = c.land_hold.filter(|h| h.asked_s.is_none()) {
            let flown = c.slots.iter().filter(|s| s.ours && s.present && !s.landing);
            let mut speeds = flown.map(|s| s.session.track.measured_velocity().map_or(f64::INFINITY, |v| v.norm()));
            let stopped = speeds.all(|v| v <= STOPPED_MPS);
            if (elapsed_s >= BRAKE_MIN_S && stopped) || elapsed_s >= BRAKE_MAX_S {
                hold.asked_s = Some(now_s);
                c.land_hold = Some(hold);
                // In the log, not the events: the landing is what a flight always does.
                tracing::info!(brake_s = elapsed_s, stopped, "formation braked: NAV_LAND to every vehicle");
                Self::ask(c, now_s);
            }
        }
        let asked = c.land_hold.is_none_or(|h| h.asked_s.is_some());
        let mut events = Vec::new();
        let (command, params) = c.dialect.land_command();
        for s in c.slots.iter_mut().filter(|s| s.ours) {
            let answer = s.session.take_result();
            if s.landing {
                continue;
            }
            let id = s.session.system_id;
            match answer {
                Some((cmd, CommandResult::Accepted)) if cmd == command => s.landing = true,
                Some((cmd, r)) if cmd == command => {
                    events.push((id, format!("NAV_LAND not taken ({}): held, asked again", r.describe())));
                }
                _ => {}
            }
            if !s.landing && asked && reports_landing(s) {
                s.landing = true;
            }
            // Unanswered after every attempt, or refused: asked again (the vehicle holds).
            let due = s.land_asked_s.is_none_or(|t| now_s - t >= LAND_RETRY_S);
            let heard = s.session.last_message_s.is_some_and(|t| now_s - t < 3.0);
            let ask = asked && !s.landing && !s.session.busy() && due && heard;
            if ask && s.session.send_command(now_s, command, params).is_ok() {
                s.land_asked_s = Some(now_s);
            }
        }
        for (id, text) in events {
            c.event(now_s, Some(id), text);
        }
        // Vehicles that went silent are theirs to land (their failsafe); wait for the rest.
        let waiting = c.slots.iter().filter(|s| s.ours).any(|s| {
            let heard = s.session.last_message_s.is_some_and(|t| now_s - t < 3.0);
            heard && (s.session.armed() || s.session.busy())
        });
        if !waiting {
            return Next::Finish(None);
        }
        if elapsed_s > c.config.land_timeout_s {
            let armed: Vec<String> = c
                .slots
                .iter()
                .filter(|s| s.session.armed() && s.ours)
                .map(|s| s.session.system_id.to_string())
                .collect();
            // This outranks a Ctrl-C: the user must know a vehicle did not land.
            return Next::Finish(Some(format!(
                "vehicle(s) {} did not land and disarm within {} s",
                armed.join(", "),
                c.config.land_timeout_s
            )));
        }
        Next::Stay
    }
}
