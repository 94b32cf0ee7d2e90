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
//! the mission starts it on the ground; one autopilot) → **parameters** (the hover throttle for
//! the thrust scale, the failsafe parameters, the mission's attitude gains written to vehicles
//! that have `QF_ATT_K3`/`QF_ATT_K4`, each read back; the frames aligned and the start positions
//! checked) → **stream** (setpoints before anything else: PX4 needs a live stream to accept
//! OFFBOARD) → **offboard** (OFFBOARD or GUIDED) → **arm** → **takeoff** (ArduPilot:
//! NAV_TAKEOFF) → **formation** (the mission clock runs) → **land** (NAV_LAND, then every vehicle
//! disarmed). Each stage is its own unit in `stages/` (an entry and a tick, [`StageTask`]); what
//! differs between PX4 and ArduPilot is in `dialect/` ([`Dialect`]). This file keeps the
//! commander's state, its public face, and the control core's tick ([`Commander::step`] runs
//! the stage, then the control tick where the stage streams setpoints). A refusal aborts: every
//! vehicle is told to land. A vehicle whose telemetry goes stale in flight leaves the consensus
//! and is sent to Hold; the others fly on; heard again for [`REJOIN_AFTER_S`], armed and holding
//! (a failsafe's fallback: Hold, Position, Loiter, Brake — not a pilot's mode), it is taken back
//! ([`CommanderConfig::rejoin_after_s`], [`Rejoin`]). Before the stream starts, every vehicle
//! must stand within `[limits] start_tolerance_m` of its mission start. An external leader
//! (`kind = "external"`) is never commanded: its telemetry is the reference, and when it goes
//! stale the followers hold and the flight fails.
//!
//! [`StageTask`]: super::stages::StageTask
//! [`Dialect`]: super::dialect::Dialect
//!
//! With [`CommanderConfig::resume`] (`fly --resume`) the sequence takes over vehicles already in
//! the air: preflight wants them armed and flying, arming is skipped, and every reference starts
//! at the vehicle's own state and fades onto the mission's ([`Handover`]), so the first setpoint
//! after OFFBOARD is the one the vehicle is already flying.
//!
//! With [`CommanderConfig::agent`] (`quadform agent`) it is one vehicle's agent of a
//! decentralised formation: it commands only that vehicle (`Slot::ours`), hears its topology
//! neighbours (`Slot::observed`; the rest are stand-ins at their nominal slots), starts the
//! mission clock at the agreed instant, drops a neighbour whose agent falls silent or whose
//! vehicle leaves OFFBOARD, and holds its vehicle when it hears no neighbour at all
//! (docs/agents.md). The control core is the same tick.

use std::collections::{BTreeSet, VecDeque};

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use nalgebra::Vector3;
use quadform_sim::link::codec::frame_source;
use quadform_sim::link::signing::{Refusals, Signing, Verdict};
use quadform_sim::RigidBodyState;
use serde::Serialize;

use super::dialect::{ModeClass, ModeRequest};
use super::session::{CommandResult, VehicleSession};
use super::timesync::TimeSync;
use super::track::{Freshness, TrackLimits};
use super::wire::{set_attitude_target, shaped_attitude_target, ThrustScale};
use crate::control::adapter::VehicleAdapter;
use crate::control::attitude_reference;
use crate::control::handover::{self, Approach, Handover, Rejoin};
use crate::control::inner_loop::link_latency_s;
use crate::control::{FormationController, FormationFrame};
use crate::lockstep::{Peaks, RunResult, Sample, TickMetrics};
use crate::metrics::formation_centroid;
use crate::mission::timeline::TimelineRunner;
use crate::mission::Mission;
use crate::record::summary::Phase;
use crate::trajectory::TrajectorySample;

/// The failure of a flight stopped by the user (Ctrl-C) that landed as asked.
pub const STOPPED: &str = "stopped by Ctrl-C";

pub use super::stages::Stage;

/// PX4's offboard-loss timeout, written from the mission's `[limits] offboard_loss_timeout_s`
/// (ArduPilot's are GUID_TIMEOUT and FS_GCS_TIMEOUT: [`super::dialect::Dialect::parameters`]).
pub const LOSS_TIMEOUT_PARAM: &str = super::dialect::px4::LOSS_TIMEOUT_PARAM;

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
    /// Take over vehicles already flying (`--resume`): preflight wants them armed and in the
    /// air instead of on the ground, arming is skipped, and the references fade from the
    /// formation as found onto the mission's ([`Handover`]).
    pub resume: bool,
    /// Run as one vehicle's agent (`quadform agent`): command only that vehicle, on what it
    /// hears of its neighbours.
    pub agent: Option<AgentRole>,
    /// How the state is predicted over the link's delay (latency compensation).
    pub prediction: Prediction,
    /// A follower that left the formation for its link (or was cut off from the leader) comes
    /// back once its telemetry has been fresh this long, s, if it is armed and holding (or, for
    /// an agent's neighbour, flying OFFBOARD for its own agent): its slot fades from where it is
    /// onto its own ([`Rejoin`]). None: it stays out (`fly --no-rejoin`).
    pub rejoin_after_s: Option<f64>,
}

/// Latency compensation: how each vehicle's state is predicted to the instant its setpoint
/// will reach it. Anything but the default is for measuring what compensation is worth.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Prediction {
    /// Over the sample's age and the TIMESYNC one-way delay both ways, with every acceleration
    /// commanded since the sample was taken (a Smith predictor).
    #[default]
    Commanded,
    /// As `Commanded`, but with only the last acceleration commanded, held over the horizon.
    LastCommand,
    /// No delay estimate and no acceleration: the sample advanced by its velocity over the
    /// time since it arrived (what a commander without TIMESYNC can do).
    Off,
}

/// One agent's part in a decentralised formation: which mission slot it commands, and when the
/// mission clock starts (agreed by every agent beforehand: a time-based schedule).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AgentRole {
    /// Its vehicle's mission index.
    pub own: usize,
    /// When the mission clock reads 0, s of this commander's clock.
    pub start_at_s: f64,
}

/// An agent's own heartbeat on the swarm network: MAV_COMP_ID_ONBOARD_COMPUTER of its vehicle's
/// system id, this often, s. Its neighbours drop its vehicle once it has been silent for
/// [`AGENT_SILENT_AFTER_S`]: the vehicle of a dead agent flies its last setpoint until its own
/// failsafe, and must not lead its neighbours astray meanwhile.
pub const AGENT_HEARTBEAT_PERIOD_S: f64 = 0.1;

/// See [`AGENT_HEARTBEAT_PERIOD_S`], s.
pub const AGENT_SILENT_AFTER_S: f64 = 0.35;

/// The component id an agent speaks as (MAV_COMP_ID_ONBOARD_COMPUTER).
pub const AGENT_COMPONENT: u8 = 191;

/// An agent asks for OFFBOARD and arming this long before the agreed start: both are
/// acknowledged within a few ticks, and its vehicle idles on the ground until the start.
pub const AGENT_ARM_LEAD_S: f64 = 0.5;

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
            resume: false,
            agent: None,
            prediction: Prediction::default(),
            rejoin_after_s: Some(REJOIN_AFTER_S),
        }
    }
}

/// MAV_CMD_REQUEST_MESSAGE for GPS_GLOBAL_ORIGIN (message 49).
pub(super) const ORIGIN_REQUEST: [f32; 7] = [49.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];

/// GPS_GLOBAL_ORIGIN is asked for this many times at most, this far apart (s), until it comes.
pub const ORIGIN_REQUESTS: u8 = 6;

/// See [`ORIGIN_REQUESTS`], s.
pub const ORIGIN_RETRY_S: f64 = 0.5;

/// How long a vehicle that left the formation must be heard again before it is taken back, s:
/// long enough that a link which flickers does not take a vehicle in and out, and that its
/// heartbeat (1 Hz) shows how it flies now.
pub const REJOIN_AFTER_S: f64 = 2.0;

/// A rejoining slot's fade asks at most this acceleration, m/s², and takes at least
/// [`REJOIN_FADE_MIN_S`] (as a take-over's).
pub const REJOIN_FADE_ACCEL_MPS2: f64 = 1.0;

/// See [`REJOIN_FADE_ACCEL_MPS2`], s.
pub const REJOIN_FADE_MIN_S: f64 = 3.0;

impl CommanderConfig {
    /// The defaults, with the telemetry rate fitted to `mission`: 100 Hz (two samples per
    /// 50 Hz tick, so the prediction spans little) for up to [`FULL_RATE_VEHICLES`] vehicles;
    /// beyond, one sample per control tick and the streams it does not read trimmed, so that a
    /// 255-vehicle swarm's telemetry (and the simulator sending it) stays within one machine's
    /// means; beyond one network ([`HALF_RATE_VEHICLES`]), one sample every second tick.
    pub fn for_mission(mission: &Mission) -> Self {
        let mut c = Self::default();
        if mission.vehicle_count() > FULL_RATE_VEHICLES {
            let ticks = if mission.vehicle_count() > HALF_RATE_VEHICLES { 2.0 } else { 1.0 };
            c.telemetry_interval_us =
                (ticks * 1e6 / mission.control_rate_hz).max(c.telemetry_interval_us as f64) as f32;
            c.trim_streams = true;
        }
        c
    }
}

/// A take-over's fade asks no more than this acceleration of any reference, m/s².
pub const RESUME_FADE_ACCEL_MPS2: f64 = 1.0;

/// ... and lasts at least this long, s.
pub const RESUME_FADE_MIN_S: f64 = 3.0;
/// How much of the commanded accelerations is kept for prediction, s: more than the longest
/// horizon (a stale sample, 0.5 s, plus a round trip clamped at 1 s).
const COMMAND_HISTORY_S: f64 = 2.0;

/// How long a vehicle still on the ground (preflight to the OFFBOARD request, nothing armed)
/// may go without fresh telemetry before the flight is refused, s. The sequence waits for it
/// meanwhile (the stream stage does not end while one is stale). A swarm's links are busiest
/// in the first second, every vehicle at its stack's default rates until the parameter stage
/// trims them: at 1,000 vehicles on two cores a vehicle's samples can stop for longer than
/// [`TrackLimits::stale_after_s`] then, which is no danger on the ground. PX4's own data-link
/// loss timeout (`COM_DL_LOSS_T`) is 10 s.
pub const GROUND_SILENCE_S: f64 = 3.0;

/// TIMESYNC exchanges before the vehicle's clock is read from its offset.
const CLOCK_SAMPLES: usize = 4;

/// Up to this many vehicles, telemetry is asked for at 100 Hz.
pub const FULL_RATE_VEHICLES: usize = 32;

/// Beyond this many vehicles (more than one MAVLink network holds), telemetry is asked for at
/// half the control rate: at 1,000 vehicles on two cores the datagrams are the budget (each
/// costs its sender and its receiver 5–10 µs through loopback: docs/performance.md), and the
/// latency compensation carries a sample over two ticks (a 50 Hz formation gets 25 Hz
/// samples, 40 ms apart).
pub const HALF_RATE_VEHICLES: usize = 255;

/// Time beyond the mission's duration that [`sample_capacity`] makes room for: the stages
/// before the mission clock starts and the landing after it, s.
const SAMPLE_RESERVE_EXTRA_S: f64 = 30.0;
/// The most samples reserved ahead (1.2 GB): a longer flight grows its buffer as it goes.
const SAMPLE_RESERVE_MAX: usize = 8 << 20;

/// Room for the samples of a whole flight of `vehicles`, reserved at the start. A `Vec` that
/// doubles mid-flight copies everything so far in one tick: at 1,000 vehicles and 5 Hz the
/// 54 MB copy (and the fresh pages it writes) took one tick 60 ms, three periods (`fly
/// mission/swarm-1000.toml`, docs/performance.md). Reserved pages cost nothing until written.
fn sample_capacity(mission: &Mission, vehicles: usize) -> usize {
    let seconds = mission.duration_s.max(0.0) + SAMPLE_RESERVE_EXTRA_S;
    let per_vehicle = (seconds * mission.sample_rate_hz.max(0.0)).ceil();
    if !per_vehicle.is_finite() {
        return 0;
    }
    (per_vehicle as usize).saturating_mul(vehicles).min(SAMPLE_RESERVE_MAX)
}

/// The accelerations commanded to every vehicle, one row per control tick (`rows[k][i]`:
/// vehicle `i` at tick `sent_s[k]`), oldest first, over the last [`COMMAND_HISTORY_S`] and the
/// newest row before it (the one in force when the window opens).
///
/// Every vehicle is commanded at the same ticks, so the rows share one time axis, and the
/// prediction's few newest rows are read vehicle after vehicle, in order: a per-vehicle ring
/// on the heap was a cache miss for every vehicle, a quarter of a 1,000-vehicle control step.
/// Rows are trimmed half a window at a time and their buffers reused.
#[derive(Clone, Debug, Default)]
pub(super) struct CommandHistory {
    sent_s: VecDeque<f64>,
    rows: VecDeque<Vec<Vector3<f64>>>,
    spare: Vec<Vec<Vector3<f64>>>,
}

impl CommandHistory {
    /// An empty row for the tick at `now_s`, to be filled vehicle by vehicle and handed to
    /// [`CommandHistory::finish_row`]; the window is trimmed first.
    pub(super) fn start_row(&mut self, now_s: f64) -> Vec<Vector3<f64>> {
        let window = self.sent_s.iter().rev().take_while(|&&t| now_s - t <= COMMAND_HISTORY_S).count();
        if self.sent_s.len() > window + window / 2 + 1 {
            while self.sent_s.get(1).is_some_and(|&t| t < now_s - COMMAND_HISTORY_S) {
                self.sent_s.pop_front();
                if let Some(r) = self.rows.pop_front() {
                    self.spare.push(r);
                }
            }
        }
        let mut row = self.spare.pop().unwrap_or_default();
        row.clear();
        row
    }

    /// The row of the tick at `now_s`.
    pub(super) fn finish_row(&mut self, now_s: f64, row: Vec<Vector3<f64>>) {
        self.sent_s.push_back(now_s);
        self.rows.push_back(row);
    }

    /// Vehicle `i`'s newest command.
    pub(super) fn newest(&self, i: usize) -> Option<Vector3<f64>> {
        self.rows.back().and_then(|r| r.get(i)).copied()
    }

    /// Vehicle `i`'s commands that a prediction over `horizon_s` at `now_s` reaches, as
    /// `(age_s, accel)` into `out`: those younger than the horizon and the newest older one (in
    /// force when the horizon begins), oldest first. The whole history gives the same
    /// prediction, bit for bit ([`super::track::VehicleTrack::state_at`]).
    pub(super) fn reach(&self, i: usize, now_s: f64, horizon_s: f64, out: &mut Vec<(f64, Vector3<f64>)>) {
        let from = self.sent_s.iter().rposition(|&t| now_s - t >= horizon_s).unwrap_or(0);
        for (t, row) in self.sent_s.range(from..).zip(self.rows.range(from..)) {
            if let Some(a) = row.get(i) {
                out.push((now_s - t, *a));
            }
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
    /// Mode name as its autopilot's ground station shows it, e.g. "OFFBOARD", "GUIDED".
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
    /// The closest two vehicles have come so far: their ids, the distance (m), when (s).
    pub closest: Option<([u8; 2], f64, f64)>,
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
    /// The vehicles' mission ids, in mission order (what summary.json keys them by; on a
    /// mission that fits one network, their system ids unless a table says otherwise).
    pub vehicle_ids: Vec<u32>,
    /// SET_ATTITUDE_TARGET sent to each vehicle during the formation phase.
    pub setpoints_sent: Vec<u64>,
    /// Which vehicles this commander flew (not an external leader; an agent's own only).
    pub flown: Vec<bool>,
    /// Each vehicle's round trip by TIMESYNC at the end, s.
    pub round_trip_s: Vec<Option<f64>>,
    /// How long the formation phase ran, s.
    pub formation_s: f64,
    /// Frames dropped for who sent them.
    pub rejected: Rejected,
}

/// Frames the commander dropped for who sent them (spoofing and strays), by kind.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Rejected {
    /// From a system id the mission does not have.
    pub unknown_system: u64,
    /// From a mission vehicle's system id, but another link or address than the one it was
    /// first heard on (a spoofer, or a second vehicle with the same id).
    pub other_peer: u64,
    /// From a mission vehicle's system id, but not its autopilot (component 1).
    pub other_component: u64,
}

/// One mission vehicle as the sequence keeps it: its session, what this commander does with
/// it, and the sequence's and the control core's bookkeeping.
#[derive(Clone)]
pub(super) struct Slot<P> {
    pub(super) session: VehicleSession,
    /// This commander sends it setpoints and commands (not an external leader; an agent's own).
    pub(super) ours: bool,
    /// This commander hears it (every vehicle, or an agent's own and its neighbours). The state
    /// of one it does not hear is taken as its nominal place in the formation.
    pub(super) observed: bool,
    pub(super) peer: Option<P>,
    pub(super) scale: Option<ThrustScale>,
    /// The tick's setpoints shaped and scaled for this vehicle's autopilot (set with `scale`).
    pub(super) adapter: Option<VehicleAdapter>,
    /// The vehicle time (ms) of the last position sample fed to the adapter.
    pub(super) adapter_fed_ms: Option<u32>,
    /// The parameter exchange (the parameters stage).
    pub(super) exchange: super::stages::parameters::Exchange,
    /// Take-off (ArduPilot): the local `z` it climbs from and the height it climbs to, m.
    pub(super) climb: Option<(f64, f64)>,
    pub(super) present: bool,
    /// The telemetry filter (`[control] telemetry_*`), as lockstep runs it.
    pub(super) filter: Option<crate::control::estimator::StateFilter>,
    pub(super) setpoints: u64,
    pub(super) error_m: Option<f64>,
    pub(super) timesync: TimeSync,
    /// Its local frame's origin in the commander's frame (the first vehicle's local frame), m.
    pub(super) frame_shift_m: Vector3<f64>,
    /// TIMESYNC answers owed to the vehicle's own requests.
    pub(super) replies: Vec<TIMESYNC_DATA>,
    /// When its agent's heartbeat last arrived (decentralised formations), s.
    pub(super) agent_heard_s: Option<f64>,
    /// Out of the formation, since when its telemetry has been fresh again, s.
    pub(super) fresh_since_s: Option<f64>,
    /// Since when its telemetry has been too old to fly on (None: fresh), s.
    pub(super) stale_since_s: Option<f64>,
    /// Coming back into the formation.
    pub(super) rejoin: Option<Rejoining>,
    /// It was taken back once and would not fly OFFBOARD: it is left alone.
    pub(super) rejoin_refused: bool,
    /// GPS_GLOBAL_ORIGIN requests sent, and when the last was, s.
    pub(super) origin_requests: u8,
    pub(super) origin_asked_s: f64,
    /// In the land stage: it reports that it lands (or it went silent), and is streamed
    /// nothing more; in the consensus it stands at its slot of the stopped formation.
    pub(super) landing: bool,
    /// When NAV_LAND was last asked of it, s.
    pub(super) land_asked_s: Option<f64>,
}

/// A vehicle coming back into the formation ([`CommanderConfig::rejoin_after_s`]).
#[derive(Clone, Copy, Debug)]
pub(super) struct Rejoining {
    /// When it was taken back, s.
    since_s: f64,
    /// When OFFBOARD was asked for (our own vehicles), s.
    asked_s: Option<f64>,
    /// It flies our setpoints (OFFBOARD acknowledged; a neighbour's at once): its slot's fade
    /// runs. Before, the fade is anchored on it afresh every tick, so its reference is where it
    /// is.
    flying: bool,
    /// Its slot's fade onto its own.
    fade: Rejoin,
}

/// The flight sequence over every mission vehicle. Clone: a fuzz target flies once to the
/// formation and starts every input from a copy.
#[derive(Clone)]
pub struct Commander<P> {
    pub(super) mission: Mission,
    pub(super) config: CommanderConfig,
    pub(super) slots: Vec<Slot<P>>,
    /// The networks of the mission's vehicles, ascending (`[0]` for a mission on one network).
    pub(super) networks: Vec<u16>,
    /// Slot index by address: 256 entries (system ids 0–255) per network of `networks`, in order.
    pub(super) by_system_id: Vec<Option<usize>>,
    pub(super) hello: Vec<P>,
    pub(super) controller: FormationController,
    pub(super) offsets: Vec<Vector3<f64>>,
    pub(super) states: Vec<RigidBodyState>,
    /// The mission's timeline (shape changes, hold, land), run on the measured error.
    pub(super) timeline: TimelineRunner,
    /// The offsets the timeline says to fly now.
    pub(super) flown: Vec<crate::control::Offset>,
    /// A take-over in progress (`resume`): fixed when OFFBOARD is asked for, until it is done.
    pub(super) handover: Option<Handover>,
    /// Buffers of the take-over: the vehicles as found, and the faded slots.
    pub(super) found: Vec<handover::Found>,
    pub(super) faded: Vec<crate::control::Offset>,
    /// The slots flown with the fades of vehicles coming back, and whether the controller has
    /// them (buffers of [`Commander::rejoins`]).
    pub(super) rejoin_slots: Vec<crate::control::Offset>,
    pub(super) rejoin_faded: bool,
    /// The present vehicles' positions and slots at the last tick (buffers kept across ticks).
    pub(super) present_positions: Vec<Vector3<f64>>,
    pub(super) present_offsets: Vec<Vector3<f64>>,
    /// The last tick's commands (a buffer kept across ticks).
    pub(super) commands: Vec<crate::control::VehicleCommand>,
    /// Scratch: one vehicle's commanded accelerations as `(ago_s, accel)` for its prediction.
    pub(super) scratch_accel: Vec<(f64, Vector3<f64>)>,
    /// The accelerations commanded to every vehicle, tick by tick, over the last
    /// [`COMMAND_HISTORY_S`].
    pub(super) history: CommandHistory,
    /// The autopilot the flight speaks to (decided in preflight).
    pub(super) dialect: super::dialect::Dialect,
    pub(super) stage: Stage,
    pub(super) stage_start_s: f64,
    pub(super) phases: Vec<Phase>,
    pub(super) events: Vec<Event>,
    pub(super) mission_t0_s: Option<f64>,
    pub(super) formation_end_s: Option<f64>,
    pub(super) last_heartbeat_s: f64,
    pub(super) last_agent_heartbeat_s: f64,
    pub(super) last_timesync_s: f64,
    /// The position gains were fitted to the measured link (at the formation's first tick).
    pub(super) gains_fitted: bool,
    pub(super) present_mask: Vec<bool>,
    pub(super) unknown_systems: BTreeSet<u32>,
    /// System ids whose frames the shell refused for their signature (signing on), for the
    /// preflight error.
    pub(super) unsigned_systems: BTreeSet<u32>,
    pub(super) rejected: Rejected,
    pub(super) failure: Option<String>,
    pub(super) finished: bool,
    pub(super) samples: Vec<Sample>,
    /// The closest approach over the samples so far (for the status line).
    closest: Option<crate::metrics::ClosestApproach>,
    pub(super) ticks: Vec<TickMetrics>,
    pub(super) peaks: Vec<Peaks>,
    pub(super) next_sample_s: f64,
    pub(super) scratch: Vec<MavMessage>,
    /// The leader's reference at the last tick before the land stage (the brake stops it).
    pub(super) last_leader_ref: TrajectorySample,
    /// Landing a formation that flew our setpoints: the stopped reference it holds.
    pub(super) land_hold: Option<super::stages::land::LandHold>,
}

impl<P: super::stages::Peer> Commander<P> {
    /// A commander for `mission`; `hello` are peers to greet with the ground-station heartbeat
    /// before anything was heard from them (links with a fixed far end: udpout, tcp, serial).
    pub fn new(mission: &Mission, config: CommanderConfig, hello: Vec<P>) -> Self {
        let n = mission.vehicle_count();
        let mut controller = crate::lockstep::controller_for(mission);
        let mut filters = crate::lockstep::filters_for(mission);
        let slots: Vec<Slot<P>> = mission
            .vehicles
            .iter()
            .enumerate()
            .map(|(i, v)| Slot {
                session: VehicleSession::new(v.system_id),
                ours: match config.agent {
                    None => !(mission.trajectory.is_external() && i == mission.leader),
                    Some(a) => i == a.own && !(mission.trajectory.is_external() && i == mission.leader),
                },
                observed: match config.agent {
                    None => true,
                    Some(a) => i == a.own || controller.spec().topology.hears(a.own, i),
                },
                peer: None,
                scale: None,
                adapter: None,
                adapter_fed_ms: None,
                exchange: Default::default(),
                climb: None,
                present: true,
                filter: filters.get_mut(i).and_then(Option::take),
                setpoints: 0,
                error_m: None,
                timesync: TimeSync::new(),
                frame_shift_m: Vector3::zeros(),
                replies: Vec::new(),
                agent_heard_s: None,
                fresh_since_s: None,
                stale_since_s: None,
                rejoin: None,
                rejoin_refused: false,
                origin_requests: 0,
                origin_asked_s: f64::NEG_INFINITY,
                landing: false,
                land_asked_s: None,
            })
            .collect();
        // The separation filter reads only what this commander hears: an agent's stand-ins for
        // the vehicles it does not hear must not push its own vehicle around.
        let observed: Vec<bool> = slots.iter().map(|s| s.observed).collect();
        controller.set_separation_known(&observed);
        let mut networks: Vec<u16> = mission.vehicles.iter().map(|v| v.network).collect();
        networks.sort_unstable();
        networks.dedup();
        let mut by_system_id = vec![None; 256 * networks.len().max(1)];
        for (i, v) in mission.vehicles.iter().enumerate() {
            let k = networks.binary_search(&v.network).unwrap_or(0);
            by_system_id[256 * k + usize::from(v.system_id)] = Some(i);
        }
        Self {
            mission: mission.clone(),
            config,
            slots,
            networks,
            by_system_id,
            hello,
            controller,
            offsets: mission.vehicles.iter().map(|v| v.offset_m).collect(),
            states: mission.vehicles.iter().map(|v| v.initial_state).collect(),
            commands: Vec::with_capacity(n),
            scratch_accel: Vec::new(),
            history: CommandHistory::default(),
            present_positions: Vec::with_capacity(n),
            present_offsets: Vec::with_capacity(n),
            timeline: TimelineRunner::new(
                &mission.timeline,
                &mission.vehicles.iter().map(|v| v.offset_m).collect::<Vec<_>>(),
            ),
            flown: mission.vehicles.iter().map(|v| crate::control::Offset::fixed(v.offset_m)).collect(),
            handover: None,
            found: Vec::with_capacity(n),
            faded: Vec::with_capacity(n),
            rejoin_slots: Vec::with_capacity(n),
            rejoin_faded: false,
            dialect: super::dialect::Dialect::default(),
            stage: Stage::Preflight,
            // Set by the first step: a commander may start at any time of its shell's clock.
            stage_start_s: f64::NAN,
            phases: Vec::new(),
            events: Vec::new(),
            mission_t0_s: None,
            formation_end_s: None,
            last_heartbeat_s: f64::NEG_INFINITY,
            last_agent_heartbeat_s: f64::NEG_INFINITY,
            last_timesync_s: f64::NEG_INFINITY,
            gains_fitted: false,
            present_mask: vec![true; n],
            unknown_systems: BTreeSet::new(),
            unsigned_systems: BTreeSet::new(),
            rejected: Rejected::default(),
            failure: None,
            finished: false,
            samples: Vec::with_capacity(sample_capacity(mission, mission.vehicles.len())),
            closest: None,
            ticks: Vec::new(),
            peaks: vec![Peaks::new(); n],
            next_sample_s: 0.0,
            scratch: Vec::new(),
            last_leader_ref: mission.trajectory.sample(0.0),
            land_hold: None,
        }
    }

    /// An agent's own heartbeat for the swarm network, when one is due (every
    /// [`AGENT_HEARTBEAT_PERIOD_S`]); None for a central commander. The shell sends it as
    /// system id [`Commander::agent_system_id`], component [`AGENT_COMPONENT`], to every peer
    /// on the swarm network.
    pub fn agent_heartbeat(&mut self, now_s: f64) -> Option<MavMessage> {
        self.config.agent?;
        if now_s - self.last_agent_heartbeat_s < AGENT_HEARTBEAT_PERIOD_S - 1e-9 || self.finished {
            return None;
        }
        self.last_agent_heartbeat_s = now_s;
        Some(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }))
    }

    /// The system id an agent speaks as on the swarm network: its vehicle's.
    pub fn agent_system_id(&self) -> Option<u8> {
        self.config.agent.and_then(|a| self.slots.get(a.own)).map(|s| s.session.system_id)
    }

    /// The stage now.
    pub fn stage(&self) -> Stage {
        self.stage
    }

    /// The vehicles' sessions, in mission order.
    pub fn sessions(&self) -> impl Iterator<Item = &VehicleSession> {
        self.slots.iter().map(|s| &s.session)
    }

    /// The states the control core flew on at the last tick (each vehicle's telemetry, predicted
    /// to when its setpoint arrives, and filtered), in mission order: what the separation
    /// filter saw, for measuring it against the vehicles' true states.
    pub fn control_states(&self) -> &[RigidBodyState] {
        &self.states
    }

    /// Which vehicles the separation filter changed at the last tick (all false without it).
    pub fn separating(&self) -> &[bool] {
        self.controller.separating()
    }

    /// Events so far.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// Frames dropped for who sent them, so far.
    pub fn rejected(&self) -> Rejected {
        self.rejected
    }

    /// Whether a frame from `from` claiming `system_id`/`component_id` could be taken at all (a
    /// mission vehicle's autopilot, on the peer it was first heard on, or not heard yet). A
    /// frame that could not is not worth a signature check: [`Commander::on_message`] drops and
    /// counts it, and it never touches the signing state (a key holder on another address
    /// cannot push a vehicle's signing stream ahead and so have its real telemetry refused).
    pub fn could_take(&self, from: P, system_id: u32, component_id: u8) -> bool {
        let index = self.slot_at(from.network(), system_id);
        let slot = index.and_then(|i| self.slots.get(i));
        component_id == 1 && slot.is_some_and(|s| s.peer.is_none_or(|p| p == from))
    }

    /// The slot of the vehicle at `(network, system_id)`, if the mission has one: system ids
    /// that collide across networks never mix.
    fn slot_at(&self, network: u16, system_id: u32) -> Option<usize> {
        let k = match self.networks.as_slice() {
            [only] => (*only == network).then_some(0)?,
            all => all.binary_search(&network).ok()?,
        };
        let id = usize::try_from(system_id).ok().filter(|&id| id < 256)?;
        self.by_system_id.get(256 * k + id).copied().flatten()
    }

    /// The signature check for one frame from `from` that arrived when the signing clock read
    /// `now`: true to decode it. Frames the commander could not take anyway pass unchecked (see
    /// [`Commander::could_take`]); the others must carry a good, new signature, and a refusal
    /// is counted in `refused` and noted for the preflight error.
    pub fn admit(
        &mut self,
        signing: Option<&mut Signing>,
        refused: &mut Refusals,
        from: P,
        now: u64,
        frame: &[u8],
    ) -> bool {
        let Some(s) = signing else { return true };
        let Some((system, component)) = frame_source(frame) else { return true };
        if !self.could_take(from, u32::from(system), component) {
            return true;
        }
        let verdict = s.verify(now, frame);
        refused.count(verdict);
        if verdict != Verdict::Accepted {
            self.on_refused(u32::from(system));
        }
        verdict == Verdict::Accepted
    }

    /// The shell refused a frame claiming system id `system_id` for its signature (unsigned,
    /// wrong key, replayed): noted for the preflight error, nothing else.
    pub fn on_refused(&mut self, system_id: u32) {
        if self.unsigned_systems.len() < 64 {
            self.unsigned_systems.insert(system_id);
        }
    }

    /// A message from `from` arrived at `now_s`. Frames from a system id that is not in the
    /// mission are noted (for the preflight error) and dropped; so are a known system id's
    /// frames from a peer other than the one it was first heard on, and from a component
    /// other than its autopilot. Each is counted ([`Commander::rejected`]).
    pub fn on_message(&mut self, now_s: f64, from: P, header: &MavHeader, message: &MavMessage) {
        let index = self.slot_at(from.network(), header.system_id);
        let Some(slot) = index.and_then(|i| self.slots.get_mut(i)) else {
            self.rejected.unknown_system += 1;
            if header.system_id != 0 && self.unknown_systems.len() < 64 {
                self.unknown_systems.insert(header.system_id);
            }
            return;
        };
        if header.component_id == AGENT_COMPONENT && self.config.agent.is_some() {
            // A neighbour's agent, alive (its peer is checked as the vehicle's is).
            if matches!(message, MavMessage::HEARTBEAT(_)) && slot.peer.is_none_or(|p| p == from) {
                slot.agent_heard_s = Some(now_s);
            }
            return;
        }
        if header.component_id != 1 {
            self.rejected.other_component += 1;
            return;
        }
        match slot.peer {
            None => slot.peer = Some(from),
            Some(p) if p != from => {
                self.rejected.other_peer += 1;
                if self.rejected.other_peer.is_power_of_two() {
                    tracing::warn!(
                        system = header.system_id,
                        ?from,
                        known = ?p,
                        dropped = self.rejected.other_peer,
                        "frames claiming a vehicle's system id from another address than it was first heard on: dropped"
                    );
                }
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

    /// Once, as the formation takes off: the position gains lowered (never raised) until the
    /// loop keeps its margin over the link measured so far, a slow one-way delay and the
    /// loss of the vehicles this commander flies (TIMESYNC; [`link_latency_s`]). A clean link
    /// leaves the mission's gains as they are; lockstep has no link and never comes here.
    fn fit_gains_to_link(&mut self, now_s: f64) {
        let (mut slow_s, mut loss) = (0.0f64, 0.0f64);
        for s in self.slots.iter().filter(|s| s.ours && s.present) {
            slow_s = slow_s.max(s.timesync.slow_one_way_s().unwrap_or(0.0));
            loss = loss.max(s.timesync.loss_fraction());
        }
        let dt_s = 1.0 / self.mission.control_rate_hz;
        let latency_s = link_latency_s(slow_s, loss, dt_s);
        let flown = self.controller.position_gains();
        let fitted = self.mission.inner_loop_model().position_gains(self.mission.position_gains, dt_s, latency_s);
        if fitted.k1 < flown.k1 && fitted.k2 < flown.k2 {
            self.controller.set_position_gains(fitted);
            let text = format!(
                "position gains k1 {:.2} -> {:.2}, k2 {:.2} -> {:.2} for the link (slow one-way {:.0} ms, loss {:.0} %)",
                flown.k1,
                fitted.k1,
                flown.k2,
                fitted.k2,
                slow_s * 1e3,
                loss * 100.0
            );
            self.event(now_s, None, text);
        }
    }

    pub(super) fn event(&mut self, now_s: f64, vehicle: Option<u8>, text: String) {
        // The live status shows events; the log has them at info level for RUST_LOG=info.
        match vehicle {
            Some(id) => tracing::info!(vehicle = id, "{text}"),
            None => tracing::info!("{text}"),
        }
        self.events.push(Event { t_s: now_s, vehicle, text });
    }

    /// The external leader's slot (`[leader_trajectory] kind = "external"`): flown by someone
    /// else, never sent a setpoint or a command.
    pub(super) fn external_leader(&self) -> Option<usize> {
        self.mission.trajectory.is_external().then_some(self.mission.leader)
    }

    /// End the flight here with `why`, about vehicle `id`, leaving the vehicles as they are (sent
    /// to Hold already): for when landing them is not this commander's to do.
    fn end_in_flight(&mut self, now_s: f64, id: u8, why: String) {
        self.event(now_s, Some(id), why.clone());
        self.failure.get_or_insert(why);
        self.phases.push(Phase { name: self.stage.name().to_string(), start_s: self.stage_start_s, end_s: now_s });
        self.finished = true;
    }

    /// One control tick at `now_s`: advance the sequence, run the control core, and push what
    /// to send into `out`. `stop` asks for a landing (Ctrl-C).
    pub fn step(&mut self, now_s: f64, stop: bool, out: &mut Vec<(P, MavMessage)>) -> Step {
        if self.finished {
            return Step::Finished;
        }
        if self.stage_start_s.is_nan() {
            self.stage_start_s = now_s;
        }
        if now_s - self.last_heartbeat_s >= 1.0 {
            self.last_heartbeat_s = now_s;
            let hb = gcs_heartbeat();
            // An agent greets only its own vehicle: its neighbours are other agents' to talk to.
            let agent = self.config.agent.is_some();
            let known: Vec<P> = self.slots.iter().filter(|s| !agent || s.ours).filter_map(|s| s.peer).collect();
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
        // Beyond one network, 2 Hz throughout: 10 Hz to 1,000 vehicles and their answers were
        // 20,000 datagrams a second on top of the setpoints, in the flight's busiest seconds.
        let big = self.slots.len() > HALF_RATE_VEHICLES;
        let timesync_period_s = if big || matches!(self.stage, Stage::Formation | Stage::Land) { 0.5 } else { 0.1 };
        let timesync_due = now_s - self.last_timesync_s >= timesync_period_s && now_s > 0.0;
        if timesync_due {
            self.last_timesync_s = now_s;
        }
        let agent = self.config.agent.is_some();
        for s in &mut self.slots {
            let Some(p) = s.peer else { continue };
            if agent && !s.ours {
                s.replies.clear();
                continue;
            }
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
        // The sequence: the stage now runs its tick and says where to go (stages/).
        self.run_stage(now_s);
        if self.streams() && !self.finished {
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

    /// Vehicle `i`'s state when a setpoint sent now will reach it, in the commander's frame:
    /// its newest telemetry, latency-compensated; None when that is stale (or there is none).
    fn predict(&mut self, i: usize, now_s: f64) -> Option<RigidBodyState> {
        let limits = self.config.track;
        let s = &self.slots[i];
        // Latency compensation: the state when this setpoint will arrive — the newest
        // sample advanced by its age here, its delay on the way in, and the way back out.
        let prediction = self.config.prediction;
        let one_way_s = match prediction {
            Prediction::Off => 0.0,
            _ => s.timesync.one_way_s().unwrap_or(0.0).clamp(0.0, limits.stale_after_s),
        };
        // The vehicle's clock from TIMESYNC once it rests on a few exchanges (the newest
        // stamp's arrival jitters with the link), advanced by the way out.
        let offset_s = s.timesync.vehicle_clock_offset_s().filter(|_| s.timesync.samples() >= CLOCK_SAMPLES);
        // The two readings differ by the link's jitter; by more than a stale sample's age,
        // the offset is the one that is wrong (a rebooted vehicle, before TIMESYNC notices).
        let by_arrival = s.session.vehicle_now_ms(now_s, 2.0 * one_way_s);
        let now_ms = match (prediction, offset_s) {
            (Prediction::Off, _) | (_, None) => by_arrival,
            (_, Some(offset_s)) => s
                .session
                .vehicle_now_ms_by_offset(now_s, offset_s, one_way_s)
                .filter(|&t| by_arrival.is_some_and(|a| f64::from(t.abs_diff(a)) * 1e-3 <= limits.stale_after_s))
                .or(by_arrival),
        };
        self.scratch_accel.clear();
        match prediction {
            Prediction::Commanded => {
                // Only what the prediction reaches: `state_at` looks back over its horizon (the
                // newest sample's age, at most `stale_after_s`), and of the commands older than
                // that only the newest, the one in force when the horizon begins, acts. The same
                // result as the whole history, bit for bit, from two or three of its hundred
                // entries (at 1,000 vehicles copying them all was half the control tick).
                let horizon_s =
                    now_ms.and_then(|t| s.session.track.position_horizon_s(t, &limits)).unwrap_or(limits.stale_after_s);
                self.history.reach(i, now_s, horizon_s, &mut self.scratch_accel);
            }
            Prediction::LastCommand => {
                self.scratch_accel.extend(self.history.newest(i).map(|a| (f64::INFINITY, a)));
            }
            Prediction::Off => {}
        }
        match now_ms.and_then(|t| s.session.track.state_at(t, &self.scratch_accel, &limits)) {
            Some((mut state, f)) if f != Freshness::Stale => {
                state.position_m += s.frame_shift_m;
                Some(state)
            }
            _ => None,
        }
    }

    /// The control core on the freshest telemetry; setpoints to every vehicle still flying.
    fn control(&mut self, now_s: f64, out: &mut Vec<(P, MavMessage)>) {
        let mut lost = Vec::new();
        for i in 0..self.slots.len() {
            let s = &self.slots[i];
            // One that left may come back (`rejoin_after_s`): its telemetry is watched too.
            let returning = !s.present && self.may_rejoin(i);
            // One that lands (the land stage) stands in at its stopped slot.
            if !s.observed || !(s.present || returning) || s.landing {
                continue;
            }
            let predicted = self.predict(i, now_s);
            let s = &mut self.slots[i];
            s.stale_since_s = if predicted.is_some() { None } else { Some(s.stale_since_s.unwrap_or(now_s)) };
            match predicted {
                Some(state) => {
                    let accel = self.history.newest(i).unwrap_or_else(Vector3::zeros);
                    // One on its way back starts its filter afresh when it rejoins.
                    self.states[i] = match &mut s.filter {
                        Some(f) if returning => {
                            f.reset();
                            state
                        }
                        Some(f) => f.update(&state, &accel),
                        None => state,
                    };
                    if returning {
                        self.slots[i].fresh_since_s.get_or_insert(now_s);
                    }
                }
                None if returning => self.slots[i].fresh_since_s = None,
                None => {
                    if let Some(f) = &mut self.slots[i].filter {
                        f.reset();
                    }
                    lost.push(i)
                }
            }
        }
        // (A vehicle's heartbeat comes once a second: 2.5 s in, every neighbour's shows how it
        // flies now.)
        if self.config.agent.is_some() && self.stage == Stage::Formation {
            // A neighbour whose agent gave it up (Hold, landing, disarmed) no longer flies the
            // formation: it leaves this agent's consensus too. This is how a cut in the swarm
            // network spreads to the vehicles beyond it (docs/agents.md).
            let mut gave_up = Vec::new();
            for (i, s) in self.slots.iter().enumerate() {
                // Its agent fell silent: the vehicle flies its last setpoint until its failsafe.
                let agent_silent = s.agent_heard_s.is_some_and(|t| now_s - t > AGENT_SILENT_AFTER_S);
                if s.present && s.observed && !s.ours && agent_silent {
                    let silent_s = now_s - s.agent_heard_s.unwrap_or(now_s);
                    gave_up.push((i, format!("its agent is silent for {silent_s:.2} s")));
                    continue;
                }
                let Some(h) = s.session.heartbeat else { continue };
                let (mode, offboard) = (s.session.mode_name(), s.session.offboard());
                let armed = h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                let settled = now_s - self.stage_start_s >= 2.5;
                if settled && s.present && s.observed && !s.ours && !(armed && offboard) && !lost.contains(&i) {
                    gave_up.push((i, format!("it flies {}", if armed { mode } else { "disarmed".to_string() })));
                }
            }
            for (i, mode) in gave_up {
                self.slots[i].present = false;
                let id = self.slots[i].session.system_id;
                self.event(now_s, Some(id), format!("left the formation: {mode}"));
            }
        }
        if !lost.is_empty() && self.stage == Stage::Land {
            // Landing, a vehicle that falls silent is its failsafe's to land: nothing more is
            // streamed to it, and the others hold their slots of the stopped formation.
            for i in std::mem::take(&mut lost) {
                let s = &mut self.slots[i];
                s.landing = true;
                let id = s.session.system_id;
                self.event(now_s, Some(id), "no telemetry while landing: left to its failsafe".to_string());
            }
        }
        if self.stage.on_the_ground() {
            // Nothing flies yet: a gap is waited for, up to GROUND_SILENCE_S.
            lost.retain(|&i| self.slots[i].stale_since_s.is_some_and(|t| now_s - t >= GROUND_SILENCE_S));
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
                        if !s.ours {
                            continue;
                        }
                        s.hold(now_s);
                    }
                }
                self.slots[l].present = false;
                let why = format!(
                    "lost the telemetry of the external leader (vehicle {id}): the followers were sent to Hold"
                );
                self.end_in_flight(now_s, id, why);
                return;
            }
            for i in lost {
                let s = &mut self.slots[i];
                s.present = false;
                let (id, age) = (s.session.system_id, s.session.last_message_s.map_or(f64::NAN, |t| now_s - t));
                if s.ours {
                    // PX4 AUTO.LOITER (Hold): main mode 4, sub mode 3.
                    s.queue_hold();
                    self.event(
                        now_s,
                        Some(id),
                        format!("no telemetry for {age:.2} s: left the formation, sent to Hold"),
                    );
                } else {
                    self.event(now_s, Some(id), format!("no telemetry for {age:.2} s: left the formation"));
                }
            }
            if self.slots.iter().all(|s| !s.present) {
                self.abort(now_s, "lost every vehicle".to_string());
                return;
            }
            if let Some(own) = self.config.agent.map(|a| a.own).filter(|&o| !self.slots[o].present) {
                let id = self.slots[own].session.system_id;
                self.abort(now_s, format!("lost the telemetry of its own vehicle {id}"));
                return;
            }
        }
        if let Some(own) = self.config.agent.map(|a| a.own).filter(|_| self.stage == Stage::Formation) {
            // An agent that hears none of its neighbours any more has nothing to keep formation
            // with: it holds its vehicle where it is, and leaves it to its pilot or failsafe.
            let neighbours = || self.slots.iter().enumerate().filter(|(i, s)| *i != own && s.observed);
            if neighbours().count() > 0 && neighbours().all(|(_, s)| !s.present) {
                let s = &mut self.slots[own];
                s.hold(now_s);
                s.present = false;
                let id = s.session.system_id;
                self.end_in_flight(now_s, id, format!("vehicle {id}'s agent lost every neighbour: sent to Hold"));
                return;
            }
        }
        self.copy_presence();
        if self.controller.present() != self.present_mask.as_slice() {
            self.controller.set_present(&self.present_mask);
            // Followers that no longer hear the leader through anyone cannot keep the
            // formation: they hold too.
            let cut = self.controller.cut_off_followers();
            if !cut.is_empty() {
                for &i in &cut {
                    let s = &mut self.slots[i];
                    s.present = false;
                    if s.ours {
                        s.queue_hold();
                    }
                    self.present_mask[i] = false;
                }
                let ids: Vec<String> = cut.iter().map(|&i| self.slots[i].session.system_id.to_string()).collect();
                self.event(
                    now_s,
                    None,
                    format!("vehicle(s) {} no longer hear the leader: sent to Hold", ids.join(", ")),
                );
                self.controller.set_present(&self.present_mask);
                if let Some(own) = self.config.agent.map(|a| a.own).filter(|o| cut.contains(o)) {
                    // An agent whose neighbours are gone holds its vehicle; nothing else to do.
                    let id = self.slots[own].session.system_id;
                    let why = format!("vehicle {id} no longer hears the leader through its neighbours: sent to Hold");
                    self.end_in_flight(now_s, id, why);
                    return;
                }
            }
        }
        // Before an agent's agreed start the clock reads 0 (its vehicle idles on the ground).
        let t = self.mission_t0_s.map_or(0.0, |t0| (now_s - t0).max(0.0));
        let timed = !self.mission.timeline.phases.is_empty();
        let external = self.external_leader();
        // Landing a formation: its reference stopped, its slots frozen (stages/land.rs).
        let (timeline, trajectory) = (&self.timeline, &self.mission.trajectory);
        let at = |s: f64| if timed { timeline.reference(s, trajectory) } else { trajectory.sample(s) };
        let hold = self.land_hold.filter(|_| self.stage == Stage::Land).map(|h| h.reference(now_s, at));
        let mut leader_ref = if let Some(stopped) = hold {
            stopped
        } else if timed {
            self.timeline.offsets(t, &mut self.flown);
            self.controller.set_offsets(&self.flown);
            self.timeline.reference(t, &self.mission.trajectory)
        } else {
            self.mission.trajectory.sample(t)
        };
        if self.config.resume && hold.is_none() {
            leader_ref = self.fade(t, &leader_ref);
        }

        // An external leader's reference is where it is: its latest state (latency-compensated
        // above), with zero acceleration and jerk (no feedforward from a differentiated noisy
        // estimate).
        let leader_ref = match external.filter(|_| hold.is_none()) {
            Some(l) => TrajectorySample {
                position_m: self.states[l].position_m,
                velocity_mps: self.states[l].velocity_mps,
                ..TrajectorySample::default()
            },
            None => leader_ref,
        };
        if self.stage == Stage::Formation {
            self.rejoins(now_s, t, &leader_ref);
        }
        if hold.is_none() {
            self.last_leader_ref = leader_ref;
        }
        // What an agent does not hear is taken as where the formation puts it: its own command
        // reads only its neighbours' states (eq. 21–23), and these stand-ins share exactly the
        // formation's centre.
        for (i, s) in self.slots.iter().enumerate() {
            // Landing: one that lands, and an external leader, stand in at their stopped slots.
            let stand_in = hold.is_some() && (s.landing || external == Some(i));
            if !s.observed || stand_in {
                let o =
                    if i == self.mission.leader { Vector3::zeros() } else { self.controller.offsets()[i].position_m };
                let ov =
                    if i == self.mission.leader { Vector3::zeros() } else { self.controller.offsets()[i].velocity_mps };
                let mut nominal = RigidBodyState::at_rest(leader_ref.position_m + o);
                nominal.velocity_mps = leader_ref.velocity_mps + ov;
                self.states[i] = nominal;
            }
        }
        // Before the agreed start an agent's vehicle idles, armed, on the ground; so does every
        // vehicle until the formation starts (PX4 arms in OFFBOARD on these setpoints): none
        // leaves the ground while another, whose arming was lost on the way, is still on it.
        let waiting = !self.config.resume && matches!(self.stage, Stage::Stream | Stage::Offboard | Stage::Arm);
        let idle = waiting || self.config.agent.is_some_and(|a| now_s < a.start_at_s);
        if self.stage == Stage::Formation && !self.gains_fitted {
            self.gains_fitted = true;
            self.fit_gains_to_link(now_s);
        }
        let mut commands = std::mem::take(&mut self.commands);
        commands.clear();
        commands.extend_from_slice(self.controller.tick(&self.states, &leader_ref, self.mission.yaw_rad));
        let formation = self.stage == Stage::Formation;
        let mut row = self.history.start_row(now_s);
        for (i, (s, c)) in self.slots.iter_mut().zip(&commands).enumerate() {
            // An idle vehicle (before an agent's start) is commanded nothing, nor is one out of
            // the formation or not yet flying our setpoints on its way back (its own autopilot
            // flies it: its prediction carries its velocity).
            let flies = s.present && c.present && !s.landing && s.rejoin.is_none_or(|r| r.flying);
            row.push(if idle || !flies { Vector3::zeros() } else { c.accel_cmd_mps2 });
            if !s.ours {
                continue;
            }
            let flown = s.present && c.present && !s.landing;
            let (Some(scale), Some(peer), true) = (&s.scale, s.peer, flown) else { continue };
            let one_way_s = s.timesync.one_way_s().unwrap_or(0.0);
            let stamp = s.session.vehicle_now_ms(now_s, one_way_s).unwrap_or(0);
            let setpoint = if idle {
                quadform_sim::AttitudeSetpoint {
                    attitude: nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, self.mission.yaw_rad),
                    body_rate_radps: Vector3::zeros(),
                    thrust_n: 0.0,
                }
            } else {
                c.setpoint
            };
            let message = match s.adapter.as_mut() {
                // quadform's own vehicle (and a mission flown before the adapter exists): the
                // setpoint as the tick computed it, thrust through the hover throttle, its
                // attitude led by the mission's `setpoint_lead_s` along its rates: over a lossy
                // link the setpoint the vehicle holds is often older than the newest sent. (A
                // PX4 or ArduPilot vehicle's adapter turns q_d ahead for its attitude loop
                // already; the lead is not measured on those.)
                None => {
                    let mut led = setpoint;
                    if !idle {
                        let lead_s = self.mission.setpoint_lead_s;
                        led.attitude = attitude_reference::led(&led.attitude, &led.body_rate_radps, lead_s);
                    }
                    set_attitude_target(&led, scale, s.session.system_id, stamp)
                }
                Some(a) => {
                    // Its newest measurements first (a PX4 hover throttle is measured in flight).
                    if let Some((t_ms, vz, cos_tilt)) = s.session.track.measured_vertical() {
                        if s.adapter_fed_ms != Some(t_ms) {
                            s.adapter_fed_ms = Some(t_ms);
                            let airborne = s.session.landed_state == Some(MavLandedState::MAV_LANDED_STATE_IN_AIR);
                            a.observe_vertical(f64::from(t_ms) * 1e-3, vz, cos_tilt, airborne);
                        }
                    }
                    let attitude = self.states[i].attitude;
                    let reference_rates = if idle { Vector3::zeros() } else { c.reference_body_rate_radps };
                    a.command(f64::from(stamp) * 1e-3, &setpoint, &reference_rates, &attitude).and_then(|adapted| {
                        let scale = ThrustScale { weight_n: a.weight_n, hover_throttle: a.hover.hover_throttle() };
                        shaped_attitude_target(&adapted.shaped, &scale, s.session.system_id, stamp)
                    })
                }
            };
            if let Some(m) = message {
                out.push((peer, MavMessage::SET_ATTITUDE_TARGET(m)));
                if formation {
                    s.setpoints += 1;
                }
            }
        }
        self.history.finish_row(now_s, row);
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
        // One on its way back is not in the figures until it is in its slot.
        for (i, s) in self.slots.iter().enumerate() {
            if s.present && s.observed && s.rejoin.is_none() {
                self.present_positions.push(self.states[i].position_m);
                self.present_offsets.push(self.offsets[i]);
            }
        }
        let c = formation_centroid(&self.present_positions, &self.present_offsets);
        let leader = self.mission.leader;
        let mut worst: f64 = 0.0;
        for i in 0..self.slots.len() {
            self.slots[i].error_m = None;
            if !self.slots[i].present || !self.slots[i].observed || self.slots[i].rejoin.is_some() {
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
            // What the vehicle reported, not the prediction the control used: over 50 ms of delay
            // the prediction's tilt overshot the vehicle's by 20–40°.
            let (q, w) = self.slots[i].session.track.measured_attitude().unwrap_or((st.attitude, st.body_rate_radps));
            pk.tilt_rad = pk.tilt_rad.max(quadform_sim::frame::tilt_rad(&q));
            pk.body_rate_radps = pk.body_rate_radps.sup(&w.abs());
        }
        if t + 1e-9 >= self.next_sample_s {
            self.next_sample_s += 1.0 / self.mission.sample_rate_hz;
            let first = self.samples.len();
            for (i, (st, c)) in self.states.iter().zip(&commands).enumerate() {
                if !self.slots[i].observed {
                    continue;
                }
                self.samples.push(Sample {
                    t_s: t,
                    index: i,
                    state: *st,
                    thrust_n: c.setpoint.thrust_n,
                    reference_m: c.reference_position_m,
                });
            }
            // Only a pair closer than the closest so far can change it: looked for among cells
            // that wide (O(N), no sort), the full search's answer (`ClosestApproach::update`).
            let rows = &self.samples[first..];
            let positions: Vec<Vector3<f64>> = rows.iter().map(|r| r.state.position_m).collect();
            if let Some(now) = crate::metrics::ClosestApproach::update(self.closest, t, &positions) {
                if self.closest != Some(now) {
                    let (a, b) = now.pair;
                    self.closest =
                        Some(crate::metrics::ClosestApproach { pair: (rows[a].index, rows[b].index), ..now });
                }
            }
        }
        self.commands = commands;
    }

    /// Whether slot `i`, out of the formation, may be taken back ([`CommanderConfig::rejoin_after_s`]):
    /// a follower (a lost leader stays virtual) of a fixed formation frame, in the formation
    /// phase, not an agent's own vehicle (an agent that lost it has ended), not one that would
    /// not fly OFFBOARD when taken back before.
    fn may_rejoin(&self, i: usize) -> bool {
        let s = &self.slots[i];
        self.config.rejoin_after_s.is_some()
            && self.stage == Stage::Formation
            && !self.timeline.landed()
            && i != self.mission.leader
            && self.controller.spec().frame == FormationFrame::Fixed
            && !s.rejoin_refused
            && !(self.config.agent.is_some() && s.ours)
    }

    /// Take back the vehicles that left the formation and are heard again, and run the fades of
    /// those coming back ([`CommanderConfig::rejoin_after_s`]), at mission time `t` with the
    /// leader's reference `leader_ref`; then the controller's slots and presence follow.
    fn rejoins(&mut self, now_s: f64, t: f64, leader_ref: &TrajectorySample) {
        let Some(after_s) = self.config.rejoin_after_s else { return };
        let returning = |s: &Slot<P>| s.rejoin.is_some() || (!s.present && s.fresh_since_s.is_some());
        if !self.rejoin_faded && !self.slots.iter().any(returning) {
            return;
        }
        let leader = self.mission.leader;
        let lead_slot = self.flown[leader];
        let centre = TrajectorySample {
            position_m: leader_ref.position_m - lead_slot.position_m,
            velocity_mps: leader_ref.velocity_mps - lead_slot.velocity_mps,
            accel_mps2: leader_ref.accel_mps2 - lead_slot.accel_mps2,
            jerk_mps3: leader_ref.jerk_mps3 - lead_slot.jerk_mps3,
        };
        let base: &[crate::control::Offset] = if self.handover.is_some() { &self.faded } else { &self.flown };
        let base = base.to_vec();
        // Those coming back: OFFBOARD asked for and confirmed, or given up.
        for (i, slot) in base.iter().enumerate() {
            let found = (self.states[i].position_m, self.states[i].velocity_mps);
            let stream_lead_s = self.config.stream_lead_s;
            let s = &mut self.slots[i];
            let Some(mut r) = s.rejoin else { continue };
            if !s.present {
                // Lost again on the way back: out, as before.
                s.rejoin = None;
                continue;
            }
            if !r.flying {
                let result = s.session.take_result();
                let id = s.session.system_id;
                match result {
                    Some((MavCmd::MAV_CMD_DO_SET_MODE, CommandResult::Accepted)) => r.flying = true,
                    Some((_, CommandResult::Accepted)) | None => r.flying = s.session.offboard(),
                    Some((_, refused)) => {
                        let how = refused.describe();
                        s.present = false;
                        s.rejoin = None;
                        s.rejoin_refused = true;
                        s.queue_hold();
                        let mode = s.session.dialect().offboard_name();
                        self.event(now_s, Some(id), format!("refused {mode} on its way back ({how}): left in Hold"));
                        continue;
                    }
                }
                // Until it flies our setpoints, its reference is where it is.
                let (a, min) = (REJOIN_FADE_ACCEL_MPS2, REJOIN_FADE_MIN_S);
                r.fade = Rejoin::new(Approach::FromRest, &found, &centre, slot, t, a, min);
                if r.flying {
                    let text = format!(
                        "back in OFFBOARD: its slot fades {:.2} m onto its own over {:.1} s",
                        r.fade.distance_m(),
                        r.fade.duration_s
                    );
                    self.event(now_s, Some(id), text);
                } else if r.asked_s.is_none() && now_s - r.since_s >= stream_lead_s {
                    // After a stream of setpoints, as at the start (PX4 wants one first).
                    let (command, params) = s.session.dialect().mode_command(ModeRequest::Offboard);
                    if s.session.send_command(now_s, command, params).is_ok() {
                        r.asked_s = Some(now_s);
                    }
                }
                self.slots[i].rejoin = Some(r);
            } else if r.fade.done(t) {
                s.rejoin = None;
            }
        }
        // Those heard again long enough, holding (ours) or flying for their agent (a neighbour's),
        // and joined to the leader through the formation when back.
        let mut back: Vec<usize> = (0..self.slots.len())
            .filter(|&i| {
                let s = &self.slots[i];
                let heard = s.fresh_since_s.is_some_and(|f| now_s - f >= after_s);
                let Some(h) = s.session.heartbeat.filter(|h| heard && h.received_s >= s.fresh_since_s.unwrap_or(now_s))
                else {
                    return false;
                };
                // Ours from a hold (Hold, Position, Loiter, Brake: a failsafe's fallback or ours) or
                // still offboard; never from a pilot, nor from a landing or a return.
                let mode = s.session.dialect().mode(h.base_mode, h.custom_mode);
                let armed = h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                let flies = if s.ours {
                    armed && mode.class.may_take_over() && !s.session.busy()
                } else {
                    let agent_heard = s.agent_heard_s.is_some_and(|a| now_s - a <= AGENT_SILENT_AFTER_S);
                    armed && mode.class == ModeClass::Ours && agent_heard
                };
                !s.present && s.observed && flies && self.may_rejoin(i)
            })
            .collect();
        if !back.is_empty() {
            let mut mask: Vec<bool> = self.slots.iter().map(|s| s.present).collect();
            back.iter().for_each(|&i| mask[i] = true);
            let cut = self.controller.spec().topology.cut_off_from_leader(leader, &mask);
            back.retain(|i| !cut.contains(i));
        }
        for i in back {
            let found = (self.states[i].position_m, self.states[i].velocity_mps);
            // Ours comes from Hold, at rest; a neighbour flies with the formation for its agent.
            let ours = self.slots[i].ours;
            let (a, min) = (REJOIN_FADE_ACCEL_MPS2, REJOIN_FADE_MIN_S);
            let approach = if ours { Approach::FromRest } else { Approach::Alongside };
            let fade = Rejoin::new(approach, &found, &centre, &base[i], t, a, min);
            let s = &mut self.slots[i];
            let heard_s = now_s - s.fresh_since_s.unwrap_or(now_s);
            // What a command answered while it was away is not about this.
            let _ = s.session.take_result();
            s.present = true;
            s.fresh_since_s = None;
            s.rejoin = Some(Rejoining { since_s: now_s, asked_s: None, flying: !ours, fade });
            let (id, mode) = (s.session.system_id, s.session.heartbeat.map(|_| s.session.mode_name()));
            let text = if ours {
                format!(
                    "heard again for {heard_s:.1} s, {}: taking it back into the formation",
                    mode.unwrap_or_default()
                )
            } else {
                format!("heard again for {heard_s:.1} s, flying for its agent: back in the consensus, {:.2} m from its slot", fade.distance_m())
            };
            self.event(now_s, Some(id), text);
        }
        // The controller flies the slots as faded, and the vehicles back.
        let fading = self.slots.iter().any(|s| s.rejoin.is_some());
        if fading || self.rejoin_faded {
            self.rejoin_slots.clear();
            self.rejoin_slots.extend_from_slice(&base);
            for (slot, s) in self.rejoin_slots.iter_mut().zip(&self.slots) {
                if let Some(r) = &s.rejoin {
                    r.fade.slot(t, &centre, slot);
                }
            }
            self.controller.set_offsets(&self.rejoin_slots);
            self.rejoin_faded = fading;
        }
        self.copy_presence();
        self.controller.set_present(&self.present_mask);
    }

    /// `present_mask` from the slots (a buffer kept across ticks), for the controller.
    fn copy_presence(&mut self) {
        for (m, s) in self.present_mask.iter_mut().zip(&self.slots) {
            *m = s.present;
        }
    }

    /// A take-over (`resume`): until OFFBOARD is asked for, a fade that starts at every
    /// vehicle's state now (its setpoint keeps it doing what it does); then that fade, run on the
    /// mission clock. The leader reference it gives; the faded slots go to the controller.
    fn fade(&mut self, t: f64, mission_ref: &TrajectorySample) -> TrajectorySample {
        if self.stage == Stage::Stream {
            self.found.clear();
            self.found.extend(self.states.iter().map(|s| (s.position_m, s.velocity_mps)));
            let leader = self.mission.leader;
            let duration_s = handover::duration_for(
                &self.found,
                leader,
                mission_ref,
                &self.flown,
                RESUME_FADE_ACCEL_MPS2,
                RESUME_FADE_MIN_S,
            );
            self.handover = Some(Handover::new(&self.found, leader, mission_ref, &self.flown, duration_s));
        }
        let Some(h) = &self.handover else { return *mission_ref };
        if h.done(t) {
            self.controller.set_offsets(&self.flown);
            self.handover = None;
            return *mission_ref;
        }
        self.faded.clear();
        self.faded.extend_from_slice(&self.flown);
        h.slots(t, &mut self.faded);
        self.controller.set_offsets(&self.faded);
        h.reference(t, mission_ref)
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
            closest: self.closest.map(|c| {
                let id = |k: usize| self.slots[k].session.system_id;
                ([id(c.pair.0), id(c.pair.1)], c.distance_m, c.t_s)
            }),
            vehicles: self
                .slots
                .iter()
                .map(|s| VehicleStatus {
                    id: s.session.system_id,
                    mode: s.session.mode_name(),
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
        let closest = crate::lockstep::closest_in_samples(&self.samples);
        let flight = Flight {
            result: RunResult {
                samples: std::mem::take(&mut self.samples),
                ticks: std::mem::take(&mut self.ticks),
                peaks: std::mem::take(&mut self.peaks),
                vehicle_steps: 0,
                final_states: self.states.clone(),
                diverged: None,
                timeline_events: Vec::new(),
                closest,
                separation: Vec::new(),
                off_reference_m: Vec::new(),
            },
            phases: std::mem::take(&mut self.phases),
            events: std::mem::take(&mut self.events),
            vehicle_ids: self.mission.vehicles.iter().map(|v| v.id).collect(),
            setpoints_sent: self.slots.iter().map(|s| s.setpoints).collect(),
            flown: self.slots.iter().map(|s| s.ours).collect(),
            round_trip_s: self.slots.iter().map(|s| s.timesync.round_trip_s()).collect(),
            formation_s,
            rejected: self.rejected,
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

/// The name PX4 and QGroundControl give a heartbeat's mode ([`super::dialect::px4::mode_name`]).
pub fn px4_mode_name(base_mode: MavModeFlag, custom_mode: u32) -> String {
    super::dialect::px4::mode_name(base_mode, custom_mode)
}

impl<P> Slot<P> {
    /// Send it to hold where it is (PX4 Hold, ArduCopter BRAKE), now or after the command in
    /// flight.
    pub(super) fn hold(&mut self, now_s: f64) {
        let (command, params) = self.session.dialect().mode_command(ModeRequest::Hold);
        if self.session.send_command(now_s, command, params).is_err() {
            self.session.queue_command(command, params);
        }
    }

    /// Send it to hold after whatever is in flight or queued.
    pub(super) fn queue_hold(&mut self) {
        let (command, params) = self.session.dialect().mode_command(ModeRequest::Hold);
        self.session.queue_command(command, params);
    }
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
