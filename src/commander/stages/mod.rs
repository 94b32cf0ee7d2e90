//! The flight sequence as stages: each stage of `quadform fly` is its own small unit with an
//! entry and a tick, and the sequence here only chooses which one runs.
//!
//! The shape is PX4's flight tasks (`activate(last_setpoint)` takes over from whatever ran
//! before; `update()` runs once per loop) and mini-redis's one-file-per-command: every stage
//! implements [`StageTask`] — [`StageTask::activate`] once, when the sequence enters it,
//! [`StageTask::update`] once per tick, answering with a [`Next`] — and reading this folder tells
//! what the sequence does. A stage changes the commander's state (its vehicles' sessions, the
//! mission clock) but never the stage itself: it says where to go, and [`Commander::go`] goes
//! there, records the phase, and activates the next one. Which stage follows which depends on the
//! autopilot's [`Dialect`] (PX4 streams setpoints before OFFBOARD and flies off the ground in
//! it; ArduCopter takes off with NAV_TAKEOFF in GUIDED first) and on `--resume`
//! ([`Commander::after`]).
//!
//! The control core's tick is not a stage: it runs beside the stages that stream setpoints
//! ([`Commander::streams`]), in `flight.rs`.
//!
//! | stage | file | entry | tick |
//! |---|---|---|---|
//! | preflight | [`preflight`] | — | every heartbeat; health; one autopilot |
//! | parameters | [`parameters`] | message intervals, GPS_GLOBAL_ORIGIN | the exchange; frames aligned, start positions checked ([`placement`]) |
//! | stream | [`stream`] | — | setpoints for `stream_lead_s` (PX4 wants a live stream) |
//! | offboard | [`offboard`] | DO_SET_MODE OFFBOARD/GUIDED | the ACKs |
//! | arm | [`arm`] | COMPONENT_ARM_DISARM | the ACKs (the on-ground idle streamed until the last) |
//! | takeoff | [`takeoff`] | NAV_TAKEOFF (ArduPilot) | the climb |
//! | formation | [`formation`] | the mission clock | its end; a vehicle disarmed in flight |
//! | land | [`land`] | from the formation: the brake; else NAV_LAND | NAV_LAND once stopped; each held on its stopped slot until it reports landing, NAV_LAND resent; every vehicle down and disarmed |

pub mod arm;
pub mod formation;
pub mod land;
pub mod offboard;
pub mod parameters;
pub mod placement;
pub mod preflight;
pub mod stream;
pub mod takeoff;

use mavlink::dialects::common::MavSeverity;

use super::dialect::{Dialect, Takeoff};
use super::flight::Commander;
use super::session::{CommandResult, VehicleSession};
use crate::record::summary::Phase;

/// What the commander uses to name a peer (a link and an address): stored and compared, and
/// asked which MAVLink network it is on (a vehicle is known by its network and system id).
pub trait Peer: Copy + PartialEq + std::fmt::Debug {
    /// The MAVLink network the peer is on (0, the first, for every peer of a one-network flight).
    fn network(&self) -> u16;
}
/// In-process runs (one network): a vehicle's index.
impl Peer for usize {
    fn network(&self) -> u16 {
        0
    }
}
/// A link and an address, of the one network.
impl Peer for super::link::Peer {
    fn network(&self) -> u16 {
        0
    }
}
/// A link and an address on a given network (`quadform fly` over several networks).
impl Peer for super::link::NetPeer {
    fn network(&self) -> u16 {
        self.network
    }
}

/// Where the sequence is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Waiting for every vehicle's heartbeat and checking its health.
    Preflight,
    /// Reading the hover throttle, writing the attitude gains and the failsafe parameters.
    Parameters,
    /// Streaming setpoints before OFFBOARD.
    Stream,
    /// DO_SET_MODE to OFFBOARD (PX4) or GUIDED (ArduPilot) sent, waiting for the ACKs.
    Offboard,
    /// COMPONENT_ARM_DISARM sent, waiting for the ACKs.
    Arm,
    /// MAV_CMD_NAV_TAKEOFF sent (ArduPilot), waiting for the climb.
    Takeoff,
    /// The mission clock runs.
    Formation,
    /// Braking the formation (from it), then NAV_LAND, each vehicle held until it reports that
    /// it lands; waiting for every vehicle to disarm.
    Land,
}

impl Stage {
    /// Every vehicle is still on the ground and disarmed: up to the OFFBOARD (GUIDED) request,
    /// before anything is armed.
    pub fn on_the_ground(self) -> bool {
        matches!(self, Stage::Preflight | Stage::Parameters | Stage::Stream | Stage::Offboard)
    }

    /// The phase name in summary.json and the status.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Preflight => "preflight",
            Stage::Parameters => "parameters",
            Stage::Stream => "stream",
            Stage::Offboard => "offboard",
            Stage::Arm => "arm",
            Stage::Takeoff => "takeoff",
            Stage::Formation => "formation",
            Stage::Land => "land",
        }
    }
}

/// What a stage's tick says.
#[derive(Clone, Debug, PartialEq)]
pub enum Next {
    /// Keep running this stage.
    Stay,
    /// Done: on to the stage that follows ([`Commander::after`]).
    Done,
    /// Give up before anything flies: the flight ends with this failure.
    Refuse(String),
    /// Give up once vehicles may be airborne: land every one, and fail with this.
    Abort(String),
    /// The last stage is over: the flight ends (with this failure, if one, which outranks
    /// any before it).
    Finish(Option<String>),
}

/// One stage: its entry and its tick (PX4's flight tasks' `activate` and `update`).
pub trait StageTask {
    /// The stage this is.
    const STAGE: Stage;

    /// Entered at `now_s`: what is sent once (a command, a request).
    fn activate<P: Peer>(_c: &mut Commander<P>, _now_s: f64) {}

    /// One tick at `now_s`, `elapsed_s` into the stage.
    fn update<P: Peer>(c: &mut Commander<P>, now_s: f64, elapsed_s: f64) -> Next;
}

/// Why `session`'s last command was refused, for the error: what was asked (`what`), how it
/// was refused, and the vehicle's newest warning if it said one (PX4 says why it will not arm).
pub fn refusal(session: &VehicleSession, what: &str, result: &CommandResult) -> String {
    let mut why = format!("vehicle {} refused {what}: {}", session.system_id, result.describe());
    let serious =
        session.status_texts.iter().rev().find(|(sev, _)| (*sev as u8) <= (MavSeverity::MAV_SEVERITY_WARNING as u8));
    if let Some((_, text)) = serious {
        why += &format!(" (it said \"{text}\")");
    }
    why
}

impl<P: Peer> Commander<P> {
    /// The stage that follows `stage`, for this flight's autopilot and configuration.
    pub fn after(&self, stage: Stage) -> Stage {
        let takes_off = self.dialect.takeoff();
        match stage {
            Stage::Preflight => Stage::Parameters,
            // ArduCopter needs no stream before GUIDED; a take-over streams from the vehicles'
            // own states on either (the fade starts there).
            Stage::Parameters if takes_off == Takeoff::Command && !self.config.resume => Stage::Offboard,
            Stage::Parameters => Stage::Stream,
            Stage::Stream => Stage::Offboard,
            Stage::Offboard if self.config.resume => Stage::Formation,
            Stage::Offboard => Stage::Arm,
            Stage::Arm if takes_off == Takeoff::Command => Stage::Takeoff,
            Stage::Arm | Stage::Takeoff => Stage::Formation,
            Stage::Formation | Stage::Land => Stage::Land,
        }
    }

    /// Whether the control core runs (and streams setpoints) in the stage now: in the
    /// formation, and before it wherever setpoints fly the vehicle off the ground or keep it as
    /// found (PX4; a take-over). ArduCopter is streamed nothing while it takes off: an attitude
    /// target in GUIDED would end its take-off.
    pub fn streams(&self) -> bool {
        let early = self.dialect.takeoff() == Takeoff::InOffboard || self.config.resume;
        match self.stage {
            Stage::Formation => true,
            // Landing a formation: every vehicle held until it reports that it lands.
            Stage::Land => self.land_hold.is_some(),
            Stage::Stream | Stage::Offboard | Stage::Arm => early,
            _ => false,
        }
    }

    /// The autopilot this flight speaks to (decided in preflight; PX4 until then).
    pub fn dialect(&self) -> Dialect {
        self.dialect
    }

    /// Run the stage now for one tick, and go where it says.
    pub(super) fn run_stage(&mut self, now_s: f64) {
        let elapsed_s = now_s - self.stage_start_s;
        let next = match self.stage {
            Stage::Preflight => preflight::Preflight::update(self, now_s, elapsed_s),
            Stage::Parameters => parameters::Parameters::update(self, now_s, elapsed_s),
            Stage::Stream => stream::Stream::update(self, now_s, elapsed_s),
            Stage::Offboard => offboard::Offboard::update(self, now_s, elapsed_s),
            Stage::Arm => arm::Arm::update(self, now_s, elapsed_s),
            Stage::Takeoff => takeoff::TakeOff::update(self, now_s, elapsed_s),
            Stage::Formation => formation::Formation::update(self, now_s, elapsed_s),
            Stage::Land => land::Land::update(self, now_s, elapsed_s),
        };
        self.go(next, now_s);
    }

    /// Act on what a stage said.
    pub(super) fn go(&mut self, next: Next, now_s: f64) {
        match next {
            Next::Stay => {}
            Next::Done => {
                let to = self.after(self.stage);
                if to == Stage::Land {
                    self.land_all(now_s);
                } else {
                    self.enter(to, now_s);
                }
            }
            Next::Refuse(why) => self.refuse(now_s, why),
            Next::Abort(why) => self.abort(now_s, why),
            Next::Finish(failure) => {
                if let Some(f) = failure {
                    self.failure = Some(f);
                }
                self.close_phase(now_s);
                self.finished = true;
            }
        }
    }

    /// Enter stage `next` at `now_s`: the phase so far is recorded, the stage's entry runs.
    pub(super) fn enter(&mut self, next: Stage, now_s: f64) {
        self.close_phase(now_s);
        tracing::info!(stage = next.name(), t_s = now_s, "flight");
        if self.stage == Stage::Formation {
            self.formation_end_s = Some(now_s);
        }
        self.stage = next;
        self.stage_start_s = now_s;
        match next {
            Stage::Preflight => preflight::Preflight::activate(self, now_s),
            Stage::Parameters => parameters::Parameters::activate(self, now_s),
            Stage::Stream => stream::Stream::activate(self, now_s),
            Stage::Offboard => offboard::Offboard::activate(self, now_s),
            Stage::Arm => arm::Arm::activate(self, now_s),
            Stage::Takeoff => takeoff::TakeOff::activate(self, now_s),
            Stage::Formation => formation::Formation::activate(self, now_s),
            Stage::Land => land::Land::activate(self, now_s),
        }
    }

    /// The phase now, from its start to `now_s`, into the record.
    fn close_phase(&mut self, now_s: f64) {
        self.phases.push(Phase { name: self.stage.name().to_string(), start_s: self.stage_start_s, end_s: now_s });
    }

    /// Give up before anything flies: the flight ends with `why`.
    pub(super) fn refuse(&mut self, now_s: f64, why: String) {
        self.failure.get_or_insert(why);
        self.close_phase(now_s);
        self.finished = true;
    }

    /// Abort once vehicles may be airborne: land every one, and end with `why`.
    pub(super) fn abort(&mut self, now_s: f64, why: String) {
        tracing::info!("{why}: landing every vehicle");
        self.failure.get_or_insert(why);
        self.land_all(now_s);
    }

    /// Land every vehicle of ours: into the land stage (its entry sends NAV_LAND), or, in it
    /// already, NAV_LAND again to any that has not had it.
    pub(super) fn land_all(&mut self, now_s: f64) {
        if self.stage != Stage::Land {
            self.enter(Stage::Land, now_s);
        } else {
            land::Land::activate(self, now_s);
        }
    }
}

#[cfg(test)]
mod tests;
