//! The flight sequence of `quadform fly`, without sockets or clocks: a state machine that
//! takes MAVLink messages in and gives MAVLink messages out.
//!
//! [`Commander`] owns one [`VehicleSession`] per mission vehicle and the control core
//! ([`FormationController`], the same as `simulate`). The shell (`shell.rs`) feeds it what
//! arrived ([`Commander::on_message`]) and calls [`Commander::step`] once per control tick with
//! the time; `step` advances the sequence and pushes what to send, each message with the peer it
//! goes to. Because nothing here reads a clock or touches a socket, the whole sequence — the
//! refusals, the lost vehicles, Ctrl-C — runs in tests against in-process simulated vehicles
//! as exactly as over UDP. `P` is whatever the shell uses to name a peer (a link and an
//! address); the commander only stores and compares it.
//!
//! The sequence: **preflight** (a heartbeat from every vehicle; healthy, disarmed, landed if
//! the mission starts it on the ground) → **parameters** (MPC_THR_HOVER for the thrust
//! scale; the mission's attitude gains written to vehicles that have `QF_ATT_K3`/`QF_ATT_K4`,
//! and read back) → **stream** (setpoints before anything else: PX4 needs a live stream to
//! accept OFFBOARD) → **offboard** → **arm** → **formation** (the mission clock runs) →
//! **land** (NAV_LAND, then every vehicle disarmed). A refusal aborts: every vehicle is told to
//! land. A vehicle whose telemetry goes stale in flight leaves the consensus and is sent to
//! Hold; the others fly on. An external leader (`kind = "external"`) is never commanded: its
//! telemetry is the reference, and when it goes stale the followers hold and the flight fails.

use std::collections::BTreeSet;

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use nalgebra::Vector3;
use quadform_sim::RigidBodyState;
use serde::Serialize;

use super::session::{CommandResult, ParamWriteResult, VehicleSession};
use super::timesync::TimeSync;
use super::track::{Freshness, TrackLimits};
use super::wire::{set_attitude_target, ThrustScale};
use crate::control::FormationController;
use crate::lockstep::{Peaks, RunResult, Sample, TickMetrics};
use crate::metrics::formation_centroid;
use crate::mission::timeline::TimelineRunner;
use crate::mission::Mission;
use crate::record::summary::Phase;
use crate::trajectory::TrajectorySample;

/// The failure of a flight stopped by the user (Ctrl-C) that landed as asked.
pub const STOPPED: &str = "stopped by Ctrl-C";

/// DO_SET_MODE to PX4 AUTO.LOITER (Hold): base mode CUSTOM, main mode 4, sub mode 3.
const HOLD: [f32; 7] = [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0];

/// The attitude-gain parameters of quadform's simulated vehicle (PX4 has no such law).
pub const GAIN_PARAMS: [&str; 2] = ["QF_ATT_K3", "QF_ATT_K4"];

/// Timeouts and rates of the sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct CommanderConfig {
    /// Wait this long for a heartbeat from every vehicle, s.
    pub preflight_timeout_s: f64,
    /// Wait this long for the parameters, s.
    pub parameters_timeout_s: f64,
    /// Stream setpoints this long before OFFBOARD, s (PX4 wants a live stream first).
    pub stream_lead_s: f64,
    /// Wait this long for every vehicle to land and disarm, s.
    pub land_timeout_s: f64,
    /// Interval asked for LOCAL_POSITION_NED and ATTITUDE_QUATERNION, µs.
    pub telemetry_interval_us: f32,
    /// When telemetry counts as predicted, and when as lost.
    pub track: TrackLimits,
    /// Turn off, on the commander's link, the streams it does not read (large swarms).
    pub trim_streams: bool,
}

impl Default for CommanderConfig {
    fn default() -> Self {
        Self {
            preflight_timeout_s: 15.0,
            parameters_timeout_s: 10.0,
            stream_lead_s: 1.2,
            land_timeout_s: 90.0,
            telemetry_interval_us: 10_000.0,
            track: TrackLimits::default(),
            trim_streams: false,
        }
    }
}

impl CommanderConfig {
    /// The defaults, with the telemetry rate fitted to `mission`: 100 Hz (two samples per
    /// 50 Hz tick, so the prediction spans little) for up to [`FULL_RATE_VEHICLES`] vehicles;
    /// beyond, one sample per control tick and the streams it does not read trimmed, so that a
    /// 255-vehicle swarm's telemetry (and the simulator sending it) stays within one machine's
    /// means.
    pub fn for_mission(mission: &Mission) -> Self {
        let mut c = Self::default();
        if mission.vehicle_count() > FULL_RATE_VEHICLES {
            c.telemetry_interval_us = (1e6 / mission.control_rate_hz).max(c.telemetry_interval_us as f64) as f32;
            c.trim_streams = true;
        }
        c
    }
}

/// Up to this many vehicles, telemetry is asked for at 100 Hz.
pub const FULL_RATE_VEHICLES: usize = 32;

/// Where the sequence is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Waiting for every vehicle's heartbeat and checking its health.
    Preflight,
    /// Reading the hover throttle, writing the attitude gains.
    Parameters,
    /// Streaming setpoints before OFFBOARD.
    Stream,
    /// DO_SET_MODE OFFBOARD sent, waiting for the ACKs.
    Offboard,
    /// COMPONENT_ARM_DISARM sent, waiting for the ACKs.
    Arm,
    /// The mission clock runs.
    Formation,
    /// NAV_LAND sent, waiting for every vehicle to disarm.
    Land,
}

impl Stage {
    /// The phase name in summary.json and the status.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Preflight => "preflight",
            Stage::Parameters => "parameters",
            Stage::Stream => "stream",
            Stage::Offboard => "offboard",
            Stage::Arm => "arm",
            Stage::Formation => "formation",
            Stage::Land => "land",
        }
    }
}

/// Something worth telling the user, with when it happened (s of commander time).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Event {
    /// Commander time, s.
    pub t_s: f64,
    /// The vehicle it is about, if one.
    pub vehicle: Option<u8>,
    /// What happened.
    pub text: String,
}

/// What `step` says about the flight.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Step {
    /// Keep ticking.
    Continue,
    /// The sequence is over (landed, or given up): call [`Commander::finish`].
    Finished,
}

/// One vehicle in the status.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleStatus {
    /// System id.
    pub id: u8,
    /// PX4 mode name, e.g. "OFFBOARD".
    pub mode: String,
    /// Armed, by its heartbeat.
    pub armed: bool,
    /// Age of the last message from it, s.
    pub link_age_s: Option<f64>,
    /// Its own formation error, m (formation phase only).
    pub error_m: Option<f64>,
    /// Still in the formation (not dropped for a stale link).
    pub present: bool,
    /// The link's round trip by TIMESYNC, s.
    pub round_trip_s: Option<f64>,
}

/// A snapshot for the terminal.
#[derive(Clone, Debug, PartialEq)]
pub struct Status {
    /// Stage now.
    pub stage: Stage,
    /// Mission time, s (formation and after).
    pub mission_t_s: Option<f64>,
    /// The mission's duration, s.
    pub duration_s: f64,
    /// The largest follower formation error at the last tick, m.
    pub formation_error_m: Option<f64>,
    /// Every vehicle, in mission order.
    pub vehicles: Vec<VehicleStatus>,
}

/// What a flight recorded.
#[derive(Clone, Debug)]
pub struct Flight {
    /// Samples, metrics and peaks built from telemetry, as `simulate` builds them from states.
    pub result: RunResult,
    /// The flight's phases.
    pub phases: Vec<Phase>,
    /// What happened along the way (warnings, lost vehicles).
    pub events: Vec<Event>,
    /// The vehicles' system ids, in mission order.
    pub vehicle_ids: Vec<u8>,
    /// SET_ATTITUDE_TARGET sent to each vehicle during the formation phase.
    pub setpoints_sent: Vec<u64>,
    /// Each vehicle's round trip by TIMESYNC at the end, s.
    pub round_trip_s: Vec<Option<f64>>,
    /// How long the formation phase ran, s.
    pub formation_s: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Gains {
    Unknown,
    Writing,
    Done,
}

#[derive(Clone)]
struct Slot<P> {
    session: VehicleSession,
    peer: Option<P>,
    scale: Option<ThrustScale>,
    gains: Gains,
    present: bool,
    last_accel: Vector3<f64>,
    setpoints: u64,
    reads_sent: u8,
    last_read_s: f64,
    error_m: Option<f64>,
    timesync: TimeSync,
    /// Its local frame's origin in the commander's frame (the first vehicle's local frame), m.
    frame_shift_m: Vector3<f64>,
    /// TIMESYNC answers owed to the vehicle's own requests.
    replies: Vec<TIMESYNC_DATA>,
}

/// The flight sequence over every mission vehicle. Clone: a fuzz target flies once to the
/// formation and starts every input from a copy.
#[derive(Clone)]
pub struct Commander<P> {
    mission: Mission,
    config: CommanderConfig,
    slots: Vec<Slot<P>>,
    /// Slot index by system id.
    by_system_id: Vec<Option<usize>>,
    hello: Vec<P>,
    controller: FormationController,
    offsets: Vec<Vector3<f64>>,
    states: Vec<RigidBodyState>,
    /// The mission's timeline (shape changes, hold, land), run on the measured error.
    timeline: TimelineRunner,
    /// The offsets the timeline says to fly now.
    flown: Vec<crate::control::Offset>,
    /// The present vehicles' positions and slots at the last tick (buffers kept across ticks).
    present_positions: Vec<Vector3<f64>>,
    present_offsets: Vec<Vector3<f64>>,
    /// The last tick's commands (a buffer kept across ticks).
    commands: Vec<crate::control::VehicleCommand>,
    stage: Stage,
    stage_start_s: f64,
    phases: Vec<Phase>,
    events: Vec<Event>,
    mission_t0_s: Option<f64>,
    formation_end_s: Option<f64>,
    last_heartbeat_s: f64,
    last_timesync_s: f64,
    present_mask: Vec<bool>,
    unknown_systems: BTreeSet<u32>,
    failure: Option<String>,
    finished: bool,
    samples: Vec<Sample>,
    ticks: Vec<TickMetrics>,
    peaks: Vec<Peaks>,
    next_sample_s: f64,
    scratch: Vec<MavMessage>,
}

impl<P: Copy + PartialEq + std::fmt::Debug> Commander<P> {
    /// A commander for `mission`; `hello` are peers to greet with the ground-station heartbeat
    /// before anything was heard from them (links with a fixed far end: udpout, tcp, serial).
    pub fn new(mission: &Mission, config: CommanderConfig, hello: Vec<P>) -> Self {
        let n = mission.vehicle_count();
        let slots = mission
            .vehicles
            .iter()
            .map(|v| Slot {
                session: VehicleSession::new(v.id),
                peer: None,
                scale: None,
                gains: Gains::Unknown,
                present: true,
                last_accel: Vector3::zeros(),
                setpoints: 0,
                reads_sent: 0,
                last_read_s: f64::NEG_INFINITY,
                error_m: None,
                timesync: TimeSync::new(),
                frame_shift_m: Vector3::zeros(),
                replies: Vec::new(),
            })
            .collect();
        let mut by_system_id = vec![None; 256];
        for (i, v) in mission.vehicles.iter().enumerate() {
            by_system_id[usize::from(v.id)] = Some(i);
        }
        Self {
            mission: mission.clone(),
            config,
            slots,
            by_system_id,
            hello,
            controller: crate::lockstep::controller_for(mission),
            offsets: mission.vehicles.iter().map(|v| v.offset_m).collect(),
            states: mission.vehicles.iter().map(|v| v.initial_state).collect(),
            commands: Vec::with_capacity(n),
            present_positions: Vec::with_capacity(n),
            present_offsets: Vec::with_capacity(n),
            timeline: TimelineRunner::new(
                &mission.timeline,
                &mission.vehicles.iter().map(|v| v.offset_m).collect::<Vec<_>>(),
            ),
            flown: vec![crate::control::Offset::default(); n],
            stage: Stage::Preflight,
            stage_start_s: 0.0,
            phases: Vec::new(),
            events: Vec::new(),
            mission_t0_s: None,
            formation_end_s: None,
            last_heartbeat_s: f64::NEG_INFINITY,
            last_timesync_s: f64::NEG_INFINITY,
            present_mask: vec![true; n],
            unknown_systems: BTreeSet::new(),
            failure: None,
            finished: false,
            samples: Vec::new(),
            ticks: Vec::new(),
            peaks: vec![Peaks::new(); n],
            next_sample_s: 0.0,
            scratch: Vec::new(),
        }
    }

    /// The stage now.
    pub fn stage(&self) -> Stage {
        self.stage
    }

    /// The vehicles' sessions, in mission order.
    pub fn sessions(&self) -> impl Iterator<Item = &VehicleSession> {
        self.slots.iter().map(|s| &s.session)
    }

    /// Events so far.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// A message from `from` arrived at `now_s`. Frames from a system id that is not in the
    /// mission are noted (for the preflight error) and dropped; so are a known system id's
    /// frames from a peer other than the one it was first heard on.
    pub fn on_message(&mut self, now_s: f64, from: P, header: &MavHeader, message: &MavMessage) {
        let index = usize::try_from(header.system_id).ok().and_then(|id| self.by_system_id.get(id)).copied().flatten();
        let Some(slot) = index.and_then(|i| self.slots.get_mut(i)) else {
            if header.system_id != 0 && self.unknown_systems.len() < 64 {
                self.unknown_systems.insert(header.system_id);
            }
            return;
        };
        if header.component_id != 1 {
            return;
        }
        match slot.peer {
            None => slot.peer = Some(from),
            Some(p) if p != from => {
                tracing::debug!(system = header.system_id, ?from, known = ?p, "frame from another peer, dropped");
                return;
            }
            Some(_) => {}
        }
        if let MavMessage::TIMESYNC(t) = message {
            if let Some(reply) = slot.timesync.on_timesync(now_s, t) {
                if slot.replies.len() < 8 {
                    slot.replies.push(reply);
                }
            }
        }
        slot.session.on_message(now_s, header, message);
    }

    fn event(&mut self, now_s: f64, vehicle: Option<u8>, text: String) {
        // The live status shows events; the log has them at info level for RUST_LOG=info.
        match vehicle {
            Some(id) => tracing::info!(vehicle = id, "{text}"),
            None => tracing::info!("{text}"),
        }
        self.events.push(Event { t_s: now_s, vehicle, text });
    }

    fn advance(&mut self, next: Stage, now_s: f64) {
        self.phases.push(Phase { name: self.stage.name().to_string(), start_s: self.stage_start_s, end_s: now_s });
        tracing::info!(stage = next.name(), t_s = now_s, "flight");
        if self.stage == Stage::Formation {
            self.formation_end_s = Some(now_s);
        }
        self.stage = next;
        self.stage_start_s = now_s;
    }

    /// The external leader's slot (`[leader_trajectory] kind = "external"`): flown by someone
    /// else, never sent a setpoint or a command.
    fn external_leader(&self) -> Option<usize> {
        self.mission.trajectory.is_external().then_some(self.mission.leader)
    }

    /// Give up before anything flies: the flight ends with `why`.
    fn refuse(&mut self, now_s: f64, why: String) {
        self.failure.get_or_insert(why);
        self.phases.push(Phase { name: self.stage.name().to_string(), start_s: self.stage_start_s, end_s: now_s });
        self.finished = true;
    }

    /// Abort once vehicles may be airborne: land every one, and end with `why`.
    fn abort(&mut self, now_s: f64, why: String) {
        tracing::info!("{why}: landing every vehicle");
        self.failure.get_or_insert(why);
        self.land_all(now_s);
    }

    fn land_all(&mut self, now_s: f64) {
        let external = self.external_leader();
        for (i, s) in self.slots.iter_mut().enumerate() {
            if Some(i) == external {
                continue;
            }
            if s.session.send_command(now_s, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]).is_err() {
                s.session.queue_command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
            }
        }
        if self.stage != Stage::Land {
            self.advance(Stage::Land, now_s);
        }
    }

    /// One control tick at `now_s`: advance the sequence, run the control core, and push what
    /// to send into `out`. `stop` asks for a landing (Ctrl-C).
    pub fn step(&mut self, now_s: f64, stop: bool, out: &mut Vec<(P, MavMessage)>) -> Step {
        if self.finished {
            return Step::Finished;
        }
        if now_s - self.last_heartbeat_s >= 1.0 {
            self.last_heartbeat_s = now_s;
            let hb = gcs_heartbeat();
            let known: Vec<P> = self.slots.iter().filter_map(|s| s.peer).collect();
            for p in &known {
                out.push((*p, hb.clone()));
            }
            for p in &self.hello {
                if !known.contains(p) {
                    out.push((*p, hb.clone()));
                }
            }
        }
        // TIMESYNC: 10 Hz until the formation flies (a first estimate quickly), then 2 Hz.
        let timesync_period_s = if matches!(self.stage, Stage::Formation | Stage::Land) { 0.5 } else { 0.1 };
        let timesync_due = now_s - self.last_timesync_s >= timesync_period_s && now_s > 0.0;
        if timesync_due {
            self.last_timesync_s = now_s;
        }
        for s in &mut self.slots {
            let Some(p) = s.peer else { continue };
            out.extend(s.replies.drain(..).map(|r| (p, MavMessage::TIMESYNC(r))));
            if timesync_due {
                out.push((p, MavMessage::TIMESYNC(s.timesync.request(now_s))));
            }
        }
        if stop && self.stage != Stage::Land {
            self.failure.get_or_insert_with(|| STOPPED.to_string());
            if matches!(self.stage, Stage::Preflight | Stage::Parameters) {
                self.refuse(now_s, STOPPED.to_string());
                return Step::Finished;
            }
            self.land_all(now_s);
        }
        let elapsed = now_s - self.stage_start_s;
        match self.stage {
            Stage::Preflight => self.preflight(now_s, elapsed),
            Stage::Parameters => self.parameters(now_s, elapsed),
            Stage::Stream => {
                if elapsed >= self.config.stream_lead_s {
                    let external = self.external_leader();
                    for (_, s) in self.slots.iter_mut().enumerate().filter(|(i, _)| Some(*i) != external) {
                        // base mode CUSTOM, PX4 main mode OFFBOARD (6).
                        let _ = s.session.send_command(
                            now_s,
                            MavCmd::MAV_CMD_DO_SET_MODE,
                            [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                        );
                    }
                    self.advance(Stage::Offboard, now_s);
                }
            }
            Stage::Offboard | Stage::Arm => self.acknowledged(now_s),
            Stage::Formation => {
                if self.mission_t0_s.is_some_and(|t0| now_s - t0 >= self.mission.duration_s) {
                    self.land_all(now_s);
                } else if elapsed > 2.0 {
                    let external = self.external_leader();
                    if let Some(id) = self
                        .slots
                        .iter()
                        .enumerate()
                        .find(|(i, s)| s.present && !s.session.armed() && Some(*i) != external)
                        .map(|(_, s)| s.session.system_id)
                    {
                        self.abort(now_s, format!("vehicle {id} disarmed in flight"));
                    }
                }
            }
            Stage::Land => {
                // Vehicles that went silent are theirs to land (their failsafe); wait for the rest.
                let external = self.external_leader();
                let waiting = self.slots.iter().enumerate().filter(|(i, _)| Some(*i) != external).any(|(_, s)| {
                    let heard = s.session.last_message_s.is_some_and(|t| now_s - t < 3.0);
                    heard && (s.session.armed() || s.session.busy())
                });
                if !waiting {
                    self.phases.push(Phase {
                        name: self.stage.name().to_string(),
                        start_s: self.stage_start_s,
                        end_s: now_s,
                    });
                    self.finished = true;
                } else if elapsed > self.config.land_timeout_s {
                    let armed: Vec<String> = self
                        .slots
                        .iter()
                        .enumerate()
                        .filter(|(i, s)| s.session.armed() && Some(*i) != external)
                        .map(|(_, s)| s.session.system_id.to_string())
                        .collect();
                    // This outranks a Ctrl-C: the user must know a vehicle did not land.
                    self.failure = Some(format!(
                        "vehicle(s) {} did not land and disarm within {} s",
                        armed.join(", "),
                        self.config.land_timeout_s
                    ));
                    self.phases.push(Phase {
                        name: self.stage.name().to_string(),
                        start_s: self.stage_start_s,
                        end_s: now_s,
                    });
                    self.finished = true;
                }
            }
        }
        if matches!(self.stage, Stage::Stream | Stage::Offboard | Stage::Arm | Stage::Formation) && !self.finished {
            self.control(now_s, out);
        }
        for s in &mut self.slots {
            self.scratch.clear();
            s.session.poll(now_s, &mut self.scratch);
            if let Some(p) = s.peer {
                out.extend(self.scratch.drain(..).map(|m| (p, m)));
            }
        }
        if self.finished {
            Step::Finished
        } else {
            Step::Continue
        }
    }

    fn preflight(&mut self, now_s: f64, elapsed: f64) {
        let heard = self.slots.iter().all(|s| s.session.heartbeat.is_some() && s.peer.is_some());
        if heard {
            // Health: not armed already, not in a critical state, landed as the mission expects.
            let ground = self.mission.ground.map(|g| g.z_m);
            let external = self.external_leader();
            for (i, (s, v)) in self.slots.iter().zip(&self.mission.vehicles).enumerate() {
                let id = s.session.system_id;
                let Some(hb) = s.session.heartbeat else { continue };
                if Some(i) == external {
                    // Someone else's vehicle: armed and airborne is how it may well be.
                    if matches!(hb.system_status, MavState::MAV_STATE_CRITICAL | MavState::MAV_STATE_EMERGENCY) {
                        let why = format!("the external leader (vehicle {id}) reports {:?}", hb.system_status);
                        self.refuse(now_s, why);
                        return;
                    }
                    continue;
                }
                if s.session.armed() {
                    let why = format!("vehicle {id} is already armed; quadform fly starts from disarmed vehicles");
                    self.refuse(now_s, why);
                    return;
                }
                if matches!(hb.system_status, MavState::MAV_STATE_CRITICAL | MavState::MAV_STATE_EMERGENCY) {
                    let why = format!("vehicle {id} reports {:?}; fix it before flying", hb.system_status);
                    self.refuse(now_s, why);
                    return;
                }
                let on_ground_expected = ground.is_some_and(|z| v.initial_state.position_m.z >= z - 0.05);
                if let Some(l) = s.session.landed_state {
                    let in_air = matches!(l, MavLandedState::MAV_LANDED_STATE_IN_AIR);
                    if on_ground_expected && in_air {
                        let why = format!("vehicle {id} is in the air, but the mission starts it on the ground");
                        self.refuse(now_s, why);
                        return;
                    }
                }
            }
            for (_, s) in self.slots.iter_mut().enumerate().filter(|(i, _)| Some(*i) != external) {
                // The control tick needs fresh states: position and attitude at the asked rate.
                // (An external leader's streams are left as its owner set them.)
                let mut intervals =
                    vec![(32.0, self.config.telemetry_interval_us), (31.0, self.config.telemetry_interval_us)];
                if self.config.trim_streams {
                    // What the commander does not read, on its own link only: ATTITUDE (30, PX4
                    // onboard: 100 Hz; ATTITUDE_QUATERNION carries it) off, GLOBAL_POSITION_INT
                    // (33, 50 Hz) down to 2 Hz.
                    intervals.extend([(30.0, -1.0), (33.0, 500_000.0)]);
                }
                for (id, us) in intervals {
                    s.session.queue_command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [id, us, 0.0, 0.0, 0.0, 0.0, 0.0]);
                }
                // Where its local frame is (PX4: where its estimator started), to put every
                // vehicle in one frame.
                s.session.queue_command(MavCmd::MAV_CMD_REQUEST_MESSAGE, [49.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
            }
            self.advance(Stage::Parameters, now_s);
        } else if elapsed > self.config.preflight_timeout_s {
            let missing: Vec<String> = self
                .slots
                .iter()
                .filter(|s| s.session.heartbeat.is_none())
                .map(|s| s.session.system_id.to_string())
                .collect();
            let mut why = format!(
                "no heartbeat from vehicle(s) {} after {} s; are they running and sending to this commander?",
                missing.join(", "),
                self.config.preflight_timeout_s
            );
            if !self.unknown_systems.is_empty() {
                let heard: Vec<String> = self.unknown_systems.iter().map(u32::to_string).collect();
                why += &format!(" (heard system id(s) {} that the mission does not have)", heard.join(", "));
            }
            self.refuse(now_s, why);
        }
    }

    fn parameters(&mut self, now_s: f64, elapsed: f64) {
        let weight_n = self.mission.airframe.weight_n();
        let gains = [self.mission.attitude_gains.k3 as f32, self.mission.attitude_gains.k4 as f32];
        let mut problems = Vec::new();
        let mut notes = Vec::new();
        let external = self.external_leader();
        for (i, s) in self.slots.iter_mut().enumerate() {
            let id = s.session.system_id;
            if Some(i) == external {
                // Not ours: no parameter is read or written (no setpoint needs its thrust scale).
                s.scale.get_or_insert(ThrustScale { weight_n, hover_throttle: 0.5 });
                s.gains = Gains::Done;
                continue;
            }
            if s.scale.is_none() {
                if let Some(h) = s.session.parameter("MPC_THR_HOVER") {
                    let scale = ThrustScale { weight_n, hover_throttle: f64::from(h) };
                    if scale.normalise(weight_n).is_none() {
                        problems.push(format!("vehicle {id} reports MPC_THR_HOVER = {h}, outside (0, 1]"));
                    }
                    s.scale = Some(scale);
                }
            }
            match s.gains {
                Gains::Unknown => {
                    let have = GAIN_PARAMS.map(|n| s.session.parameter(n));
                    if let [Some(k3), Some(k4)] = have {
                        if (k3 - gains[0]).abs() > 1e-4 * gains[0].abs()
                            || (k4 - gains[1]).abs() > 1e-4 * gains[1].abs()
                        {
                            for (name, value) in GAIN_PARAMS.iter().zip(gains) {
                                s.session.write_parameter(now_s, name, value);
                            }
                            s.gains = Gains::Writing;
                        } else {
                            s.gains = Gains::Done;
                        }
                    } else if s.reads_sent >= 4 && now_s - s.last_read_s >= 0.5 {
                        notes.push((id, "has no QF_ATT_K3/QF_ATT_K4 (not a quadform vehicle): its own attitude controller flies, the mission's k3/k4 are not applied".to_string()));
                        s.gains = Gains::Done;
                    }
                }
                Gains::Writing => {
                    let results = GAIN_PARAMS.map(|n| s.session.parameter_write(n));
                    if results.iter().all(|r| *r == Some(ParamWriteResult::Applied)) {
                        tracing::info!(vehicle = id, k3 = gains[0], k4 = gains[1], "attitude gains applied");
                        s.gains = Gains::Done;
                    }
                    for (name, r) in GAIN_PARAMS.iter().zip(results) {
                        match r {
                            Some(ParamWriteResult::Refused { value }) => {
                                problems.push(format!("vehicle {id} refused {name} (kept {value}); check the mission's k3/k4 against the vehicle's limits"));
                            }
                            Some(ParamWriteResult::TimedOut) => {
                                problems.push(format!("vehicle {id} did not confirm {name}"));
                            }
                            _ => {}
                        }
                    }
                }
                Gains::Done => {}
            }
            // Ask by name (fast even on PX4's ~1,000 parameters); resend while something is missing.
            let missing: Vec<&str> = std::iter::once("MPC_THR_HOVER")
                .filter(|_| s.scale.is_none())
                .chain(
                    GAIN_PARAMS.into_iter().filter(|n| s.gains == Gains::Unknown && s.session.parameter(n).is_none()),
                )
                .collect();
            if !missing.is_empty() && now_s - s.last_read_s >= 0.5 && s.reads_sent < 4 {
                s.last_read_s = now_s;
                s.reads_sent += 1;
                for name in missing {
                    s.session.queue_read(name);
                }
            }
        }
        for (id, text) in notes {
            self.event(now_s, Some(id), text);
        }
        if let Some(p) = problems.into_iter().next() {
            self.refuse(now_s, p);
            return;
        }
        let ready = self.slots.iter().all(|s| {
            s.scale.is_some() && s.gains == Gains::Done && !s.session.busy() && !s.session.writing_parameters()
        }) && (elapsed > 1.0 || self.slots.iter().all(|s| s.session.origin.is_some()));
        if ready {
            self.align_frames(now_s);
            self.advance(Stage::Stream, now_s);
        } else if elapsed > self.config.parameters_timeout_s {
            let slow: Vec<String> =
                self.slots.iter().filter(|s| s.scale.is_none()).map(|s| s.session.system_id.to_string()).collect();
            let why = if slow.is_empty() {
                format!(
                    "the vehicles did not finish the parameter exchange within {} s",
                    self.config.parameters_timeout_s
                )
            } else {
                format!(
                    "vehicle(s) {} did not report MPC_THR_HOVER within {} s",
                    slow.join(", "),
                    self.config.parameters_timeout_s
                )
            };
            self.refuse(now_s, why);
        }
    }

    /// Put every vehicle's local frame into the first one's: PX4 vehicles each start their
    /// local NED frame where their estimator started, so two vehicles' `x = 0` are not the same
    /// place. Each frame's shift comes from its GPS_GLOBAL_ORIGIN (flat earth: fine over a
    /// formation's extent); a vehicle that did not send one is taken to share the first frame.
    fn align_frames(&mut self, now_s: f64) {
        let Some(reference) = self.slots.iter().find_map(|s| s.session.origin) else { return };
        let mut missing = Vec::new();
        for s in &mut self.slots {
            match s.session.origin {
                Some(o) => s.frame_shift_m = origin_shift_m(&reference, &o),
                None => missing.push(s.session.system_id.to_string()),
            }
        }
        if !missing.is_empty() {
            let text = format!(
                "vehicle(s) {} sent no GPS_GLOBAL_ORIGIN: their local frames are taken to be the first vehicle's",
                missing.join(", ")
            );
            self.event(now_s, None, text);
        }
        for s in &self.slots {
            if s.frame_shift_m.norm() > 1e-3 {
                tracing::info!(vehicle = s.session.system_id, shift_m = ?s.frame_shift_m, "local frame shifted");
            }
        }
    }

    fn acknowledged(&mut self, now_s: f64) {
        let mut all_done = true;
        let mut refusal = None;
        for s in &mut self.slots {
            match s.session.take_result() {
                Some((_, CommandResult::Accepted)) => {}
                Some((cmd, r)) => {
                    let what = match cmd {
                        MavCmd::MAV_CMD_DO_SET_MODE => "OFFBOARD",
                        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => "arming",
                        _ => "a command",
                    };
                    let how = match r {
                        CommandResult::Refused(res) => format!("{res:?}"),
                        _ => "no COMMAND_ACK after 4 attempts".to_string(),
                    };
                    let mut why = format!("vehicle {} refused {what}: {how}", s.session.system_id);
                    let serious = s
                        .session
                        .status_texts
                        .iter()
                        .rev()
                        .find(|(sev, _)| (*sev as u8) <= (MavSeverity::MAV_SEVERITY_WARNING as u8));
                    if let Some((_, text)) = serious {
                        why += &format!(" (it said \"{text}\")");
                    }
                    refusal.get_or_insert(why);
                }
                None => {}
            }
            all_done &= !s.session.busy();
        }
        if let Some(why) = refusal {
            self.abort(now_s, why);
        } else if all_done {
            if self.stage == Stage::Offboard {
                let external = self.external_leader();
                for (_, s) in self.slots.iter_mut().enumerate().filter(|(i, _)| Some(*i) != external) {
                    let _ = s.session.send_command(
                        now_s,
                        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    );
                }
                self.advance(Stage::Arm, now_s);
            } else {
                self.mission_t0_s = Some(now_s);
                self.advance(Stage::Formation, now_s);
            }
        }
    }

    /// The control core on the freshest telemetry; setpoints to every vehicle still flying.
    fn control(&mut self, now_s: f64, out: &mut Vec<(P, MavMessage)>) {
        let limits = self.config.track;
        let mut lost = Vec::new();
        for (i, s) in self.slots.iter().enumerate() {
            if !s.present {
                continue;
            }
            // Latency compensation: the state when this setpoint will arrive — the newest
            // sample advanced by its age here, its delay on the way in, and the way back out.
            let one_way_s = s.timesync.one_way_s().unwrap_or(0.0).clamp(0.0, limits.stale_after_s);
            let now_ms = s.session.vehicle_now_ms(now_s, 2.0 * one_way_s);
            match now_ms.and_then(|t| s.session.track.state_at(t, Some(s.last_accel), &limits)) {
                Some((mut state, f)) if f != Freshness::Stale => {
                    state.position_m += s.frame_shift_m;
                    self.states[i] = state;
                }
                _ => lost.push(i),
            }
        }
        if !lost.is_empty() {
            if self.stage != Stage::Formation {
                let ids: Vec<String> = lost.iter().map(|&i| self.slots[i].session.system_id.to_string()).collect();
                self.abort(now_s, format!("lost the telemetry of vehicle(s) {} before take-off", ids.join(", ")));
                return;
            }
            if let Some(l) = self.external_leader().filter(|l| lost.contains(l)) {
                // Nothing to follow: every follower holds, and the flight ends here.
                let id = self.slots[l].session.system_id;
                for (i, s) in self.slots.iter_mut().enumerate() {
                    if i != l && s.present {
                        s.present = false;
                        if s.session.send_command(now_s, MavCmd::MAV_CMD_DO_SET_MODE, HOLD).is_err() {
                            s.session.queue_command(MavCmd::MAV_CMD_DO_SET_MODE, HOLD);
                        }
                    }
                }
                self.slots[l].present = false;
                let why = format!(
                    "lost the telemetry of the external leader (vehicle {id}): the followers were sent to Hold"
                );
                self.event(now_s, Some(id), why.clone());
                self.failure.get_or_insert(why);
                self.phases.push(Phase {
                    name: self.stage.name().to_string(),
                    start_s: self.stage_start_s,
                    end_s: now_s,
                });
                self.finished = true;
                return;
            }
            for i in lost {
                let s = &mut self.slots[i];
                s.present = false;
                // PX4 AUTO.LOITER (Hold): main mode 4, sub mode 3.
                s.session.queue_command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0]);
                let (id, age) = (s.session.system_id, s.session.last_message_s.map_or(f64::NAN, |t| now_s - t));
                self.event(now_s, Some(id), format!("no telemetry for {age:.2} s: left the formation, sent to Hold"));
            }
            if self.slots.iter().all(|s| !s.present) {
                self.abort(now_s, "lost every vehicle".to_string());
                return;
            }
        }
        for (m, s) in self.present_mask.iter_mut().zip(&self.slots) {
            *m = s.present;
        }
        if self.controller.present() != self.present_mask.as_slice() {
            self.controller.set_present(&self.present_mask);
            // Followers that no longer hear the leader through anyone cannot keep the
            // formation: they hold too.
            let cut = self.controller.cut_off_followers();
            if !cut.is_empty() {
                for &i in &cut {
                    let s = &mut self.slots[i];
                    s.present = false;
                    s.session.queue_command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0]);
                    self.present_mask[i] = false;
                }
                let ids: Vec<String> = cut.iter().map(|&i| self.slots[i].session.system_id.to_string()).collect();
                self.event(
                    now_s,
                    None,
                    format!("vehicle(s) {} no longer hear the leader: sent to Hold", ids.join(", ")),
                );
                self.controller.set_present(&self.present_mask);
            }
        }
        let t = self.mission_t0_s.map_or(0.0, |t0| now_s - t0);
        let timed = !self.mission.timeline.phases.is_empty();
        let external = self.external_leader();
        let leader_ref = if timed {
            self.timeline.offsets(t, &mut self.flown);
            self.controller.set_offsets(&self.flown);
            self.timeline.reference(t, &self.mission.trajectory)
        } else {
            self.mission.trajectory.sample(t)
        };
        // An external leader's reference is where it is: its latest state (latency-compensated
        // above), with zero acceleration and jerk (no feedforward from a differentiated noisy
        // estimate).
        let leader_ref = match external {
            Some(l) => TrajectorySample {
                position_m: self.states[l].position_m,
                velocity_mps: self.states[l].velocity_mps,
                ..TrajectorySample::default()
            },
            None => leader_ref,
        };
        let mut commands = std::mem::take(&mut self.commands);
        commands.clear();
        commands.extend_from_slice(self.controller.tick(&self.states, &leader_ref, self.mission.yaw_rad));
        let formation = self.stage == Stage::Formation;
        for (i, (s, c)) in self.slots.iter_mut().zip(&commands).enumerate() {
            s.last_accel = c.accel_cmd_mps2;
            if Some(i) == external {
                continue;
            }
            let (Some(scale), Some(peer), true) = (&s.scale, s.peer, s.present && c.present) else { continue };
            let one_way_s = s.timesync.one_way_s().unwrap_or(0.0);
            let stamp = s.session.vehicle_now_ms(now_s, one_way_s).unwrap_or(0);
            if let Some(m) = set_attitude_target(&c.setpoint, scale, s.session.system_id, stamp) {
                out.push((peer, MavMessage::SET_ATTITUDE_TARGET(m)));
                if formation {
                    s.setpoints += 1;
                }
            }
        }
        if !formation {
            self.commands = commands;
            return;
        }
        // The figures, over the vehicles still in the formation, against the slots this tick
        // flew (a formation frame that turns with the leader moves them).
        for (o, flown) in self.offsets.iter_mut().zip(self.controller.offsets()) {
            *o = flown.position_m;
        }
        // Buffers kept across ticks: the figures allocate nothing per tick.
        self.present_positions.clear();
        self.present_offsets.clear();
        for (i, s) in self.slots.iter().enumerate() {
            if s.present {
                self.present_positions.push(self.states[i].position_m);
                self.present_offsets.push(self.offsets[i]);
            }
        }
        let c = formation_centroid(&self.present_positions, &self.present_offsets);
        let leader = self.mission.leader;
        let mut worst: f64 = 0.0;
        for i in 0..self.slots.len() {
            self.slots[i].error_m = None;
            if !self.slots[i].present {
                continue;
            }
            let (p, o) = (&self.states[i].position_m, &self.offsets[i]);
            let e = (p - c - o).norm();
            if i == leader {
                // The leader's own error is how far it is from its trajectory.
                self.slots[i].error_m = Some((p - leader_ref.position_m).norm());
            } else {
                self.slots[i].error_m = Some(e);
                worst = if e.is_nan() { f64::NAN } else { worst.max(e) };
            }
        }
        let lead_pos = if self.slots[leader].present { self.states[leader].position_m } else { leader_ref.position_m };
        self.ticks.push(TickMetrics { t_s: t, formation_error_m: worst, centroid_to_leader_m: (c - lead_pos).norm() });
        if timed {
            let fired = self.timeline.events().len();
            self.timeline.observe(t, worst, &leader_ref);
            if let Some(e) = self.timeline.events().get(fired).copied() {
                let what = self.timeline_phase_text(e.phase);
                self.event(now_s, None, format!("phase {} at mission time {:.2} s: {what}", e.phase + 1, e.t_s));
            }
            if self.timeline.landed() && self.stage == Stage::Formation {
                self.land_all(now_s);
            }
        }
        for (i, (st, c)) in self.states.iter().zip(&commands).enumerate() {
            let pk = &mut self.peaks[i];
            pk.thrust_n = pk.thrust_n.max(c.setpoint.thrust_n);
            pk.tilt_rad = pk.tilt_rad.max(quadform_sim::frame::tilt_rad(&st.attitude));
            pk.body_rate_radps = pk.body_rate_radps.sup(&st.body_rate_radps.abs());
        }
        if t + 1e-9 >= self.next_sample_s {
            self.next_sample_s += 1.0 / self.mission.sample_rate_hz;
            for (i, (st, c)) in self.states.iter().zip(&commands).enumerate() {
                self.samples.push(Sample {
                    t_s: t,
                    index: i,
                    state: *st,
                    thrust_n: c.setpoint.thrust_n,
                    reference_m: c.reference_position_m,
                });
            }
        }
        self.commands = commands;
    }

    /// What timeline phase `k` does, for the status.
    fn timeline_phase_text(&self, k: usize) -> String {
        let Some(p) = self.mission.timeline.phases.get(k) else { return String::new() };
        let mut parts = Vec::new();
        if let Some(c) = &p.change {
            parts.push(format!("change shape over {:.1} s", c.blend.duration_s));
        }
        if p.hold {
            parts.push("hold".to_string());
        }
        if p.land {
            parts.push("land".to_string());
        }
        parts.join(", ")
    }

    /// A snapshot for the terminal at `now_s`.
    pub fn status(&self, now_s: f64) -> Status {
        Status {
            stage: self.stage,
            mission_t_s: self.mission_t0_s.map(|t0| now_s - t0),
            duration_s: self.mission.duration_s,
            formation_error_m: self.ticks.last().map(|t| t.formation_error_m),
            vehicles: self
                .slots
                .iter()
                .map(|s| VehicleStatus {
                    id: s.session.system_id,
                    mode: s.session.heartbeat.map_or("-".to_string(), |h| px4_mode_name(h.base_mode, h.custom_mode)),
                    armed: s.session.armed(),
                    link_age_s: s.session.last_message_s.map(|t| now_s - t),
                    error_m: s.error_m,
                    present: s.present,
                    round_trip_s: s.timesync.round_trip_s(),
                })
                .collect(),
        }
    }

    /// The record of the flight, or why it failed (what was recorded moves out: call it once,
    /// when `step` said [`Step::Finished`]).
    pub fn finish(&mut self, now_s: f64) -> (Flight, Option<String>) {
        let formation_s = match (self.mission_t0_s, self.formation_end_s) {
            (Some(a), Some(b)) => b - a,
            (Some(a), None) => now_s - a,
            _ => 0.0,
        };
        let flight = Flight {
            result: RunResult {
                samples: std::mem::take(&mut self.samples),
                ticks: std::mem::take(&mut self.ticks),
                peaks: std::mem::take(&mut self.peaks),
                vehicle_steps: 0,
                final_states: self.states.clone(),
                diverged: None,
                timeline_events: Vec::new(),
            },
            phases: std::mem::take(&mut self.phases),
            events: std::mem::take(&mut self.events),
            vehicle_ids: self.slots.iter().map(|s| s.session.system_id).collect(),
            setpoints_sent: self.slots.iter().map(|s| s.setpoints).collect(),
            round_trip_s: self.slots.iter().map(|s| s.timesync.round_trip_s()).collect(),
            formation_s,
        };
        (flight, self.failure.take())
    }
}

/// Where the local NED frame with origin `origin` puts its own origin in the frame with origin
/// `reference` (latitude, longitude in degrees, altitude in m), m: flat earth (an error of
/// centimetres over a kilometre).
pub fn origin_shift_m(reference: &[f64; 3], origin: &[f64; 3]) -> Vector3<f64> {
    const EARTH_RADIUS_M: f64 = 6_371_000.0;
    let north = (origin[0] - reference[0]).to_radians() * EARTH_RADIUS_M;
    let east = (origin[1] - reference[1]).to_radians() * EARTH_RADIUS_M * reference[0].to_radians().cos();
    Vector3::new(north, east, -(origin[2] - reference[2]))
}

/// The ground station's heartbeat (MAV_TYPE_GCS).
pub fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// The name PX4 and QGroundControl give a heartbeat's mode.
pub fn px4_mode_name(base_mode: MavModeFlag, custom_mode: u32) -> String {
    if !base_mode.contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) {
        return "-".to_string();
    }
    let main = (custom_mode >> 16) & 0xff;
    let sub = (custom_mode >> 24) & 0xff;
    let name = match (main, sub) {
        (1, _) => "MANUAL",
        (2, _) => "ALTCTL",
        (3, 0) => "POSCTL",
        (3, 1) => "ORBIT",
        (4, 1) => "READY",
        (4, 2) => "TAKEOFF",
        (4, 3) => "HOLD",
        (4, 4) => "MISSION",
        (4, 5) => "RTL",
        (4, 6) => "LAND",
        (4, 8) => "FOLLOW",
        (4, 9) => "PRECLAND",
        (5, _) => "ACRO",
        (6, _) => "OFFBOARD",
        (7, _) => "STABILIZED",
        (8, _) => "RATTITUDE",
        _ => return format!("{main}.{sub}"),
    };
    name.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn origins_a_metre_apart_shift_by_a_metre() {
        let r = [47.397742, 8.545594, 488.0];
        // 1 m north is 1/111,195 of a degree of latitude; 2 m east, up 3 m.
        let deg_per_m = 1.0 / (6_371_000.0_f64.to_radians());
        let o = [r[0] + deg_per_m, r[1] + 2.0 * deg_per_m / r[0].to_radians().cos(), r[2] + 3.0];
        let d = origin_shift_m(&r, &o);
        assert!((d - Vector3::new(1.0, 2.0, -3.0)).norm() < 1e-6, "{d:?}");
        assert_eq!(origin_shift_m(&r, &r), Vector3::zeros());
    }

    #[test]
    fn px4_mode_names() {
        let custom = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        assert_eq!(px4_mode_name(custom, 6 << 16), "OFFBOARD");
        assert_eq!(px4_mode_name(custom, (4 << 16) | (3 << 24)), "HOLD");
        assert_eq!(px4_mode_name(custom, (4 << 16) | (6 << 24)), "LAND");
        assert_eq!(px4_mode_name(custom, 42 << 16), "42.0");
        assert_eq!(px4_mode_name(MavModeFlag::empty(), 6 << 16), "-");
    }
}
