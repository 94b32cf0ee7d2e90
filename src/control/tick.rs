//! One control tick for the whole formation: states in, attitude setpoints out.
//!
//! ```text
//! states ──► centre estimates c_i, ċ_i (eq. 21–23) ──► position law f_i (eq. 18)
//!        ──► feed-forward c̈_i, c⃛_i (the loop, solved) ──► saturation ──► T_i, n_i
//!        ──► q_d, ω_d (eq. 2–3) ──► AttitudeSetpoint
//! ```
//! The leader tracks its trajectory with the same law; followers track `c_i + δ_i`.
//! [`FormationController`] owns only scratch space and the previous tick's feed-forward
//! (a warm start), so a tick allocates nothing and the same inputs give the same outputs.
//!
//! **Vehicles that leave.** The commander drops a vehicle whose telemetry went stale with
//! [`FormationController::set_present`]: from the next tick its state is never read, nobody
//! hears it (the mission's topology minus its edges), and its command is marked
//! `present: false` for the shell to skip (it sends that vehicle to hold). A gone leader is
//! replaced by a virtual one that shares the reference itself, so the followers keep flying the
//! mission. Lockstep never calls it, and with everyone present a tick is bit for bit what it was.
//!
//! **Turning formations.** With [`FormationFrame::Velocity`] the slots turn with the leader
//! reference's direction of travel ([`super::frame`]): each tick starts by turning them, and the
//! offsets' rates `δ̇, δ̈, δ⃛` enter the consensus, the position law and the feed-forward as a
//! fixed offset's zeros did. The heading held when the reference is slow is the only other
//! state the controller keeps; with a fixed frame a tick is what it was.
//!
//! **The fence.** With [`FormationSpec::fence`] set, a reference (`c_i + δ_i`, or the trajectory
//! for the leader) that would leave it is clamped to the nearest point inside, with the
//! feed-forward removed along the clamped directions ([`super::fence`]): the vehicle holds at the
//! boundary. Such a vehicle enters the solved feed-forward at the acceleration it will command
//! (as a limited one does). [`FormationController::fenced`] and
//! [`FormationController::outside_fence`] tell the shell who was clamped and who is out. Without
//! a fence, or inside it, a tick is bit for bit what it was.
//!
//! **Separation.** With [`FormationController::with_separation`] every vehicle's commanded
//! acceleration, after its limits, goes through the separation filter ([`super::separation`]):
//! a pairwise barrier on distance that counts the braking distance the limits allow, each
//! vehicle taking half of each pair's correction, turned a little to the right so that
//! symmetric swaps resolve. A filtered vehicle counts as limited (no integration, its command
//! momentarily constant in the feed-forward rates), and at the next tick it enters the solved
//! feed-forward at the acceleration the filter gave it, as a limited one enters at its limited
//! value. [`FormationController::separating`] and
//! [`FormationController::separating_ticks`] tell the shell who is being kept apart and for
//! how long (a vehicle held off its slot for long is blocked). With no pair near, a tick is bit
//! for bit what it was.

// Vehicles are indexed across several parallel arrays; index loops say so most plainly.
#![allow(clippy::needless_range_loop)]

use nalgebra::Vector3;
use quadform_sim::{AttitudeSetpoint, RigidBodyState};

use super::attitude_reference::attitude_reference;
use super::consensus::{
    centre_estimates_among, solve_centre_derivative_among, solve_centre_derivative_pooled, Contribution, Membership,
    Topology,
};
use super::fence::{Clamp, Fence};
use super::frame::{rotate, velocity_heading, FormationFrame, Heading};
use super::position::{feedback_in_cone, feedback_tilt_max_rad, feedback_weighted, specific_thrust, PositionGains};
use super::saturation::ThrustLimits;
use super::separation::{braking_accel_mps2, stop_turn_accel, Filter, SeparationConfig};
use crate::trajectory::TrajectorySample;

/// A vehicle's slot in the formation: its offset from the centre and the offset's rates.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Offset {
    /// `δ_i`, m (NED).
    pub position_m: Vector3<f64>,
    /// `δ̇_i`, m/s.
    pub velocity_mps: Vector3<f64>,
    /// `δ̈_i`, m/s².
    pub accel_mps2: Vector3<f64>,
    /// `δ⃛_i`, m/s³ (enters the body-rate feed-forward).
    pub jerk_mps3: Vector3<f64>,
}

impl Offset {
    /// A constant offset.
    pub fn fixed(position_m: Vector3<f64>) -> Self {
        Self { position_m, ..Self::default() }
    }
}

/// The per-vehicle constants the tick needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VehicleModel {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Thrust and tilt limits (unlimited for the ideal vehicle).
    pub limits: ThrustLimits,
}

/// How a follower gets its centre's acceleration `c̈_i` (and jerk), the feed-forward of eq. 18.
///
/// It depends on the accelerations the law is about to command (see [`super::consensus`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CentreFeedforward {
    /// Solve the loop exactly each tick (default; needs every vehicle's feedback, as a central
    /// commander has).
    #[default]
    Solved,
    /// Use the neighbours' previous-tick commanded accelerations (what a decentralised agent
    /// can know), and no jerk feed-forward.
    PreviousTick,
    /// Carry only the leader's reference acceleration and jerk through the topology, without
    /// the followers' feedback: exact once the formation has formed, slower to form (the
    /// common mode of the followers' errors is no longer cancelled), and with no loop through
    /// the other vehicles' feedback — which is what makes it robust to delayed telemetry
    /// (`quadform fly`).
    Leader,
    /// No feed-forward at all (the ablation: a visible lag on a moving leader).
    None,
}

/// What the formation is: leader, slots and who hears whom.
#[derive(Clone, Debug, PartialEq)]
pub struct FormationSpec {
    /// Index of the leader (0-based).
    pub leader: usize,
    /// Offsets, one per vehicle (the leader's is normally zero), in the formation frame: NED
    /// for [`FormationFrame::Fixed`], turned each tick otherwise.
    pub offsets: Vec<Offset>,
    /// How the offsets turn (see [`super::frame`]).
    pub frame: FormationFrame,
    /// Communication topology.
    pub topology: Topology,
    /// How the centre's acceleration is fed forward.
    pub centre_feedforward: CentreFeedforward,
    /// The geofence no reference may leave (none: references are never clamped).
    pub fence: Option<Fence>,
}

/// One vehicle's output of a tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VehicleCommand {
    /// The setpoint to send.
    pub setpoint: AttitudeSetpoint,
    /// The position the vehicle is tracking (`c_i + δ_i`, or the trajectory for the leader), m.
    pub reference_position_m: Vector3<f64>,
    /// The velocity it is tracking, m/s.
    pub reference_velocity_mps: Vector3<f64>,
    /// The acceleration commanded, after limits, m/s².
    pub accel_cmd_mps2: Vector3<f64>,
    /// True when the limits changed the command this tick.
    pub limited: bool,
    /// False for a vehicle marked gone ([`FormationController::set_present`]): the command is
    /// a level hover at the mission's heading with the vehicle's nominal slot as reference,
    /// computed without its state and never meant to be sent; the shell sends it to hold.
    pub present: bool,
    /// The body rates of the desired attitude from the reference's motion alone (its jerk),
    /// without the feedback's nominal derivative, rad/s; zero unless the controller was built
    /// [`FormationController::with_reference_rates`]. This is what a lead on a slow attitude
    /// loop may use: the feedback's derivative assumes the error decays as the ideal closed loop
    /// would, and led by a slow loop's time constant it cancels the feedback itself.
    pub reference_body_rate_radps: Vector3<f64>,
}

/// The tilt a vehicle near the ground is asked for at most, degrees (PX4's `MPC_TILTMAX_LND`
/// default; [`FormationController::with_takeoff_tilt`]).
pub const TAKEOFF_TILT_DEG: f64 = 12.0;
/// Below this height above the ground the take-off tilt cap holds whole, m.
pub const TAKEOFF_CAPPED_M: f64 = 0.2;
/// From this height on a vehicle has its own tilt limit again (linear from the cap), m.
pub const TAKEOFF_FULL_TILT_M: f64 = 0.6;

/// The control core for a formation.
#[derive(Clone, Debug)]
pub struct FormationController {
    spec: FormationSpec,
    gains: PositionGains,
    vehicles: Vec<VehicleModel>,
    gravity_mps2: f64,
    // Scratch, sized once.
    shared_pos: Vec<Vector3<f64>>,
    shared_vel: Vec<Vector3<f64>>,
    centre_pos: Vec<Vector3<f64>>,
    centre_vel: Vec<Vector3<f64>>,
    feedback: Vec<Vector3<f64>>,
    feedback_jerk: Vec<Vector3<f64>>,
    centre_acc: Vec<Vector3<f64>>,
    centre_jerk: Vec<Vector3<f64>>,
    realized: Vec<Vector3<f64>>,
    demand: Vec<Vector3<f64>>,
    thrust: Vec<Vector3<f64>>,
    limited: Vec<bool>,
    commands: Vec<VehicleCommand>,
    // The offsets flown this tick (NED) and the heading a velocity frame holds when slow.
    offsets: Vec<Offset>,
    held_heading_rad: f64,
    // Who is there (set_present), and what that makes each vehicle in the consensus.
    present: Vec<bool>,
    membership: Vec<Membership>,
    // The fence's work this tick: each reference's clamp (None inside), who is outside.
    clamps: Vec<Option<Clamp>>,
    outside: Vec<bool>,
    // Every vehicle present and joined: the tick passes the consensus no mask (`&[]`), which
    // skips its membership checks.
    all_joined: bool,
    // Integral action (off unless `with_integral`): `ki`, 1/s³, the tick's period, s, and per
    // vehicle `∫ z1 dt` (m·s) and this tick's `z1`.
    integral_gain: f64,
    integral_dt_s: f64,
    integral: Vec<Vector3<f64>>,
    position_error: Vec<Vector3<f64>>,
    // Whether commands carry the reference's own body rates (`with_reference_rates`).
    reference_rates: bool,
    // The thrust-error fade (`with_thrust_error_fade`): the tick's period, s (0: off), and per
    // vehicle how long its thrust error has stood above THRUST_ERROR_FADE_START_RAD, s.
    fade_dt_s: f64,
    thrust_error_s: Vec<f64>,
    // The separation filter (off unless `with_separation`) and its per-vehicle state: the
    // braking acceleration it counts on, whose state it may read (`set_separation_known`),
    // who it changed this tick, for how many ticks in a row, and the filtered accelerations.
    separation: Option<Filter>,
    brake_mps2: Vec<f64>,
    separation_known: Vec<bool>,
    separating: Vec<bool>,
    separating_ticks: Vec<u32>,
    separated: Vec<Vector3<f64>>,
    // From this many vehicles on, the per-vehicle steps of a tick run on the current rayon pool
    // (`with_parallel_from`; usize::MAX: never).
    parallel_from: usize,
    // Iterations of the last tick's solved feed-forward loop: acceleration, jerk (0: not solved).
    solve_iterations: [usize; 2],
    // Tan of the largest turn the feedback may give the thrust away from the formation's
    // nominal (`with_turn_limited_feedback`; ∞: no bound).
    feedback_tan_max: f64,
    // The angular acceleration that bound was computed for (`with_turn_limited_feedback`),
    // to compute it again for new gains (`set_position_gains`).
    feedback_turn_accel_radps2: Option<f64>,
    // With `with_takeoff_tilt`: the ground's NED z, and each vehicle's own limits, of which the
    // tick flies a lower tilt near the ground.
    takeoff_ground_z_m: Option<f64>,
    base_limits: Vec<ThrustLimits>,
    // Per vehicle, how much of its own motion moves its error z1: 1 − 1/m for a follower
    // averaging itself with m − 1 heard neighbours on a sparse topology (the mission's), 1 for
    // the leader and on the complete graph.
    own_weight: Vec<f64>,
    // The pooled solve's contributions, one per vehicle (sized by `with_parallel_from`).
    contributions: Vec<Contribution>,
}

impl FormationController {
    /// A controller for `spec` with one [`VehicleModel`] per vehicle.
    ///
    /// # Panics
    /// When `vehicles` and `spec.offsets` differ in length or the leader index is out of range:
    /// these are programming errors (missions are validated before they get here).
    pub fn new(spec: FormationSpec, gains: PositionGains, vehicles: Vec<VehicleModel>, gravity_mps2: f64) -> Self {
        let n = vehicles.len();
        assert_eq!(spec.offsets.len(), n, "one offset per vehicle");
        assert!(spec.leader < n, "leader index in range");
        let zero = vec![Vector3::zeros(); n];
        let own_weight: Vec<f64> = (0..n)
            .map(|i| {
                // Not on the complete graph, where a follower's own share of the centre is 1/N:
                // there the correction is small, and measured it cost swap-8 ten formed runs
                // in 200 (more vehicles held by the separation filter; docs/saturation.md §7).
                let m = match &spec.topology {
                    Topology::Complete => 1,
                    Topology::Graph { neighbours } => 1 + neighbours[i].len(),
                };
                if i == spec.leader || m < 2 {
                    1.0
                } else {
                    1.0 - 1.0 / m as f64
                }
            })
            .collect();
        let idle = VehicleCommand {
            setpoint: AttitudeSetpoint::level(0.0),
            reference_position_m: Vector3::zeros(),
            reference_velocity_mps: Vector3::zeros(),
            accel_cmd_mps2: Vector3::zeros(),
            limited: false,
            present: true,
            reference_body_rate_radps: Vector3::zeros(),
        };
        let present = vec![true; n];
        let mut membership = vec![Membership::Joined; n];
        spec.topology.memberships(spec.leader, &present, &mut membership);
        let all_joined = everyone_joined(&present, &membership);
        let (offsets, held_heading_rad) = match spec.frame {
            FormationFrame::Fixed => (spec.offsets.clone(), 0.0),
            FormationFrame::Velocity { initial_heading_rad, .. } => {
                let h = Heading { angle_rad: initial_heading_rad, ..Heading::default() };
                (spec.offsets.iter().map(|o| rotate(&o.position_m, &h)).collect(), initial_heading_rad)
            }
        };
        Self {
            spec,
            gains,
            vehicles,
            gravity_mps2,
            shared_pos: zero.clone(),
            shared_vel: zero.clone(),
            centre_pos: zero.clone(),
            centre_vel: zero.clone(),
            feedback: zero.clone(),
            feedback_jerk: zero.clone(),
            centre_acc: zero.clone(),
            centre_jerk: zero.clone(),
            realized: zero.clone(),
            demand: zero.clone(),
            thrust: zero,
            limited: vec![false; n],
            commands: vec![idle; n],
            offsets,
            held_heading_rad,
            present,
            membership,
            clamps: vec![None; n],
            outside: vec![false; n],
            all_joined,
            integral_gain: 0.0,
            integral_dt_s: 0.0,
            integral: vec![Vector3::zeros(); n],
            position_error: vec![Vector3::zeros(); n],
            reference_rates: false,
            fade_dt_s: 0.0,
            thrust_error_s: vec![0.0; n],
            separation: None,
            brake_mps2: Vec::new(),
            separation_known: vec![true; n],
            separating: vec![false; n],
            separating_ticks: vec![0; n],
            separated: vec![Vector3::zeros(); n],
            parallel_from: usize::MAX,
            solve_iterations: [0; 2],
            feedback_tan_max: f64::INFINITY,
            feedback_turn_accel_radps2: None,
            takeoff_ground_z_m: None,
            base_limits: Vec::new(),
            own_weight,
            contributions: Vec::new(),
        }
    }

    /// How many iterations the last tick's solved feed-forward loop took for the acceleration
    /// and for the jerk ([`CentreFeedforward::Solved`]; 0 for the other feed-forwards): on the
    /// complete graph each is one pass over every vehicle's limits, the cost of a limited
    /// formation's tick.
    pub fn solve_iterations(&self) -> [usize; 2] {
        self.solve_iterations
    }

    /// The same controller, running the per-vehicle steps of a tick of at least `vehicles`
    /// vehicles (the position law, the limits, the thrust-error fade, the attitude reference)
    /// on the current rayon pool, [`VEHICLES_PER_TASK`] vehicles to a task. Each vehicle's
    /// arithmetic is its own and the sums over vehicles stay on the calling thread in index
    /// order, so a tick gives the same commands, bit for bit, on any number of threads. Off by
    /// default (every tick on the calling thread); `lockstep` and `bench` turn it on.
    pub fn with_parallel_from(mut self, vehicles: usize) -> Self {
        self.parallel_from = vehicles.max(1);
        self.contributions = vec![Contribution::Fixed(Vector3::zeros()); self.vehicles.len()];
        self
    }

    /// The same controller with the separation filter ([`super::separation`]) on every
    /// vehicle's commanded acceleration. Without it (the default) nothing changes; with it,
    /// a tick in which no pair is near is bit for bit what it was. A non-positive or
    /// non-finite separation leaves the filter off.
    pub fn with_separation(mut self, config: SeparationConfig) -> Self {
        let ok = config.min_separation_m.is_finite() && config.min_separation_m > 0.0;
        self.separation = ok.then(|| Filter::new(config, self.vehicles.len()));
        self.brake_mps2 = self.vehicles.iter().map(|v| braking_accel_mps2(&v.limits)).collect();
        self
    }

    /// The separation filter's tuning, if it is on.
    pub fn separation(&self) -> Option<&SeparationConfig> {
        self.separation.as_ref().map(|f| &f.config)
    }

    /// Which vehicles' states the separation filter may read (all, by default): an agent
    /// knows only its neighbours', and the others' stand-ins must not push it around. A
    /// vehicle marked gone ([`FormationController::set_present`]) is never read either.
    ///
    /// # Panics
    /// When `known` does not have one entry per vehicle (a programming error, as in `tick`).
    pub fn set_separation_known(&mut self, known: &[bool]) {
        assert_eq!(known.len(), self.separation_known.len(), "one flag per vehicle");
        self.separation_known.copy_from_slice(known);
    }

    /// The commands of the last tick (what [`FormationController::tick`] returned).
    pub fn commands(&self) -> &[VehicleCommand] {
        &self.commands
    }

    /// Which vehicles the separation filter changed at the last tick (all false without it).
    pub fn separating(&self) -> &[bool] {
        &self.separating
    }

    /// For how many ticks in a row each vehicle's command has been changed by the separation
    /// filter (0: not at the last tick). A vehicle kept from its slot for long is blocked: the
    /// shell, which knows its tick's period, reports it.
    pub fn separating_ticks(&self) -> &[u32] {
        &self.separating_ticks
    }

    /// The same controller, its commands carrying
    /// [`VehicleCommand::reference_body_rate_radps`] (one more attitude-rate evaluation per
    /// vehicle per tick; off by default, and nothing else changes).
    pub fn with_reference_rates(mut self) -> Self {
        self.reference_rates = true;
        self
    }

    /// The same controller with the position law's predicted jerk faded out on a thrust error
    /// that has stood for [`THRUST_ERROR_PERSIST_S`] ([`thrust_error_fade`]), ticking every
    /// `tick_dt_s`. Off by default; `lockstep::controller_for` turns it on for every mission.
    pub fn with_thrust_error_fade(mut self, tick_dt_s: f64) -> Self {
        self.fade_dt_s = if tick_dt_s.is_finite() && tick_dt_s > 0.0 { tick_dt_s } else { 0.0 };
        self
    }

    /// The same controller with each vehicle's feedback bounded to turn its thrust at most
    /// [`feedback_tilt_max_rad`] away from the formation's nominal (the leader's reference and its
    /// slot's own motion: its own feedback and its neighbours' fed forward), for vehicles that turn at no more than
    /// `angular_accel_max_radps2`: beyond it the torque-limited attitude is a delay past the
    /// position loop's margin, and the loop falls into a limit cycle (docs/saturation.md §7).
    /// The feedback is shortened along itself; a command so bounded counts as limited (no
    /// feed-forward rates, no integration), as a saturated one does. Off by default (the
    /// paper's law); `lockstep::controller_for` turns it on for vehicles with a torque limit.
    ///
    /// On any topology: the mission's `[control] feedback_turn_bound` says where (sparse
    /// topologies by default, where a chain follower's own loop is the paper's full gain on
    /// its relative error). Form-ups from random starts on the complete graph fall into the
    /// same limit cycle, and the shape and swap missions ask for it everywhere
    /// (docs/separation.md, "The feedback's turn bounded on the complete graph"). It slows a
    /// form-up from far (demo.toml would settle at 2.4 s instead of 1.96 s) and paper-udp's
    /// windy hover (4–8 s p95 0.80 → 2.07 cm), which keep the default.
    pub fn with_turn_limited_feedback(mut self, angular_accel_max_radps2: f64) -> Self {
        self.feedback_turn_accel_radps2 = Some(angular_accel_max_radps2);
        self.bound_feedback_turn();
        self
    }

    fn bound_feedback_turn(&mut self) {
        if let Some(alpha) = self.feedback_turn_accel_radps2 {
            let theta = feedback_tilt_max_rad(&self.gains, alpha);
            self.feedback_tan_max = if theta < std::f64::consts::FRAC_PI_2 { theta.tan() } else { f64::INFINITY };
        }
    }

    /// The same controller with PX4's take-off tilt limit: a vehicle less than
    /// [`TAKEOFF_FULL_TILT_M`] above the ground at `ground_z_m` (NED) is asked for no more tilt
    /// than [`TAKEOFF_TILT_DEG`] below [`TAKEOFF_CAPPED_M`], rising linearly to its own limit
    /// at [`TAKEOFF_FULL_TILT_M`]; its separation filter brakes within the same. PX4 caps the
    /// tilt at `MPC_TILTMAX_LND` (12°) until its take-off state reaches `flight`
    /// (`MulticopterPositionControl.cpp`, the limit slewed): a vehicle leaving the ground does
    /// not tilt hard at a neighbour before it is off it. Only vehicles with a tilt limit (the
    /// paper's ideal vehicle flies as before); a vehicle that lands flies the same cap, as
    /// PX4's does. Non-finite ground: off.
    pub fn with_takeoff_tilt(mut self, ground_z_m: f64) -> Self {
        if ground_z_m.is_finite() {
            self.takeoff_ground_z_m = Some(ground_z_m);
            self.base_limits = self.vehicles.iter().map(|v| v.limits).collect();
        }
        self
    }

    fn limit_takeoff_tilt(&mut self, states: &[RigidBodyState], ground_z_m: f64) {
        let cap = TAKEOFF_TILT_DEG.to_radians();
        for (i, base) in self.base_limits.iter().enumerate() {
            let mut l = *base;
            if base.tan_tilt_max.is_finite() {
                let height = ground_z_m - states[i].position_m.z;
                let w = ((height - TAKEOFF_CAPPED_M) / (TAKEOFF_FULL_TILT_M - TAKEOFF_CAPPED_M)).clamp(0.0, 1.0);
                let full = base.tan_tilt_max.atan();
                // NaN height (no state): the cap, the safer side.
                let w = if w.is_nan() { 0.0 } else { w };
                l.tan_tilt_max = (cap + (full - cap) * w).min(full).tan();
            }
            if l != self.vehicles[i].limits {
                self.vehicles[i].limits = l;
                if let Some(b) = self.brake_mps2.get_mut(i) {
                    *b = braking_accel_mps2(&l);
                }
            }
        }
    }

    /// The position law's gains this controller flies.
    pub fn position_gains(&self) -> PositionGains {
        self.gains
    }

    /// Fly `gains` from the next tick on (the commander lowers them for its link once it has
    /// measured it: [`super::inner_loop::link_latency_s`]); everything computed from the gains
    /// (the feedback's turn bound) follows. Non-finite or non-positive gains are ignored.
    pub fn set_position_gains(&mut self, gains: PositionGains) {
        let ok = |k: f64| k.is_finite() && k > 0.0;
        if ok(gains.k1) && ok(gains.k2) && !gains.approach_accel_mps2.is_nan() {
            self.gains = gains;
            self.bound_feedback_turn();
        }
    }

    /// The same controller with integral action on each vehicle's position error: the
    /// feedback gains `−ki ∫ z1 dt`, integrated once per tick of `tick_dt_s` while the
    /// vehicle's command is not limited (conditional integration: a saturated vehicle does not
    /// wind up) and its error is within [`INTEGRAL_ZONE_M`], and each integral bounded so that it never asks more than
    /// [`INTEGRAL_ACCEL_MAX_MPS2`]. A steady disturbance (wind, a thrust scale a few per cent
    /// off, a tilt the autopilot flies a little steeper than asked) then leaves no steady
    /// error. `ki = 0` (the default) is the paper's law, bit for bit. See docs/equations.md.
    pub fn with_integral(mut self, ki_per_s3: f64, tick_dt_s: f64) -> Self {
        let ok = ki_per_s3.is_finite() && ki_per_s3 > 0.0 && tick_dt_s.is_finite() && tick_dt_s > 0.0;
        self.integral_gain = if ok { ki_per_s3 } else { 0.0 };
        self.integral_dt_s = if ok { tick_dt_s } else { 0.0 };
        self
    }

    /// The integral action's acceleration per vehicle now, m/s² (zero without it).
    pub fn integral_accel_mps2(&self, i: usize) -> Vector3<f64> {
        -self.integral_gain * self.integral.get(i).copied().unwrap_or_else(Vector3::zeros)
    }

    /// Which vehicles had their reference clamped to the fence at the last tick (all false
    /// without a fence): they are holding at the boundary.
    pub fn fenced(&self) -> impl Iterator<Item = bool> + '_ {
        self.clamps.iter().map(Option::is_some)
    }

    /// Which vehicles were outside the fence at the last tick (all false without a fence).
    pub fn outside_fence(&self) -> &[bool] {
        &self.outside
    }

    /// Mark which vehicles are there: `present[i]` false drops vehicle `i` from the consensus
    /// from the next tick on, true brings it back (the mission's full topology is restored when
    /// every vehicle is present again).
    ///
    /// - A gone vehicle's state is never read (it may be stale, garbage or NaN), nobody hears it:
    ///   the topology is the mission's with every edge to or from it removed. Its command is still
    ///   produced, marked `present: false`, for the shell to skip.
    /// - A gone **leader** is replaced by a *virtual leader*: this commander knows the
    ///   trajectory, so the leader's slot shares the reference itself (`leader_ref` minus the
    ///   leader's offset, with its velocity and acceleration) and the followers keep flying the
    ///   mission.
    /// - A present follower the reduced graph no longer connects to the leader
    ///   ([`FormationController::cut_off_followers`]) averages what it still hears (itself
    ///   alone if nobody: it holds its own centre estimate, so it gets no position feedback) with
    ///   its centre acceleration held at zero; the shell should send it to hold too.
    ///
    /// Cheap and allocation-free when nothing changed, so the shell may call it every tick with
    /// its freshness mask; a change costs one reachability walk (it allocates, once).
    ///
    /// # Panics
    /// When `present` does not have one entry per vehicle (a programming error, as in `tick`).
    pub fn set_present(&mut self, present: &[bool]) {
        assert_eq!(present.len(), self.present.len(), "one presence flag per vehicle");
        if present == self.present.as_slice() {
            return;
        }
        self.present.copy_from_slice(present);
        self.spec.topology.memberships(self.spec.leader, &self.present, &mut self.membership);
        self.all_joined = everyone_joined(&self.present, &self.membership);
    }

    /// Which vehicles are there (all of them unless [`FormationController::set_present`] said
    /// otherwise).
    pub fn present(&self) -> &[bool] {
        &self.present
    }

    /// The present followers that no longer hear the leader, directly or through others, in
    /// the reduced topology (empty when everyone is present on a validated mission). For the
    /// shell's report: "vehicle 4 lost; vehicles 5, 6 no longer hear the leader".
    pub fn cut_off_followers(&self) -> Vec<usize> {
        self.spec.topology.cut_off_from_leader(self.spec.leader, &self.present)
    }

    /// The formation this controller flies.
    pub fn spec(&self) -> &FormationSpec {
        &self.spec
    }

    /// The offsets (NED) flown at the last tick: the spec's for a fixed frame, turned with the
    /// leader's direction for a velocity frame (the spec's turned by the initial heading before
    /// the first tick).
    pub fn offsets(&self) -> &[Offset] {
        &self.offsets
    }

    /// Replace the slots flown from the next tick on, with their rates (a shape change in
    /// flight: [`super::schedule::Blend`] evaluated at the tick's time). For a fixed frame these
    /// are the NED offsets flown; for a velocity frame the formation-frame slots it turns (their
    /// rates are then not turned: shape changes are only planned on fixed frames). Allocation-free.
    ///
    /// # Panics
    /// When `offsets` does not have one entry per vehicle (a programming error, as in `tick`).
    pub fn set_offsets(&mut self, offsets: &[Offset]) {
        assert_eq!(offsets.len(), self.spec.offsets.len(), "one offset per vehicle");
        self.spec.offsets.copy_from_slice(offsets);
        if self.spec.frame == FormationFrame::Fixed {
            self.offsets.copy_from_slice(offsets);
        }
    }

    /// The offset positions (NED) a tick for `leader_ref` would fly, without ticking: what a
    /// shell judges the formation against between ticks (e.g. a run's final state).
    pub fn offset_positions_for(&self, leader_ref: &TrajectorySample, out: &mut [Vector3<f64>]) {
        let h = match self.spec.frame {
            FormationFrame::Fixed => None,
            FormationFrame::Velocity { min_speed_mps, .. } => {
                Some(velocity_heading(leader_ref, min_speed_mps, self.held_heading_rad).0)
            }
        };
        for (o, slot) in out.iter_mut().zip(&self.spec.offsets) {
            *o = h.map_or(slot.position_m, |h| rotate(&slot.position_m, &h).position_m);
        }
    }

    /// One tick: `states[i]` is vehicle `i`'s freshest state, `leader_ref` the leader's
    /// trajectory now, `yaw_rad` the heading every vehicle holds (ψ_d; 0 in the paper).
    /// The states of vehicles marked gone ([`FormationController::set_present`]) are not read.
    pub fn tick(
        &mut self,
        states: &[RigidBodyState],
        leader_ref: &TrajectorySample,
        yaw_rad: f64,
    ) -> &[VehicleCommand] {
        assert_eq!(states.len(), self.vehicles.len(), "one state per vehicle");
        if let Some(ground_z_m) = self.takeoff_ground_z_m {
            self.limit_takeoff_tilt(states, ground_z_m);
        }
        if self.all_joined {
            self.tick_among::<true>(states, leader_ref, yaw_rad);
        } else {
            self.tick_among::<false>(states, leader_ref, yaw_rad);
        }
        &self.commands
    }

    /// The tick, into `self.commands`. `EVERYONE`: every vehicle is present and joined (set by
    /// [`FormationController::set_present`]), so the presence checks compile away and the
    /// consensus gets no mask; one body for both cases, so every law is written once.
    fn tick_among<const EVERYONE: bool>(
        &mut self,
        states: &[RigidBodyState],
        leader_ref: &TrajectorySample,
        yaw_rad: f64,
    ) {
        let n = self.vehicles.len();
        let leader = self.spec.leader;
        let g = self.gravity_mps2;
        self.solve_iterations = [0; 2];

        // 0. The formation frame: turn the slots with the leader's direction (no-op when fixed).
        if let FormationFrame::Velocity { min_speed_mps, .. } = self.spec.frame {
            let (h, held) = velocity_heading(leader_ref, min_speed_mps, self.held_heading_rad);
            self.held_heading_rad = held;
            for (o, slot) in self.offsets.iter_mut().zip(&self.spec.offsets) {
                *o = rotate(&slot.position_m, &h);
            }
        }

        let lead_offset = &self.offsets[leader];
        let present = &self.present;
        let here = |i: usize| EVERYONE || present[i];
        let leader_here = here(leader);
        // No mask when everyone is there: the same consensus, without its membership checks.
        let membership: &[Membership] = if EVERYONE { &[] } else { &self.membership };
        // The leader tracks its reference itself, with no offset.
        let no_offset = Offset::default();

        // 1. What each vehicle shares: its own centre estimate ξ_j − δ_j (eq. 21–23). A gone
        //    vehicle shares nothing; a gone leader's slot shares the reference (virtual leader),
        //    which is also the placeholder for a gone follower (never read by anyone).
        for j in 0..n {
            if here(j) {
                let o = &self.offsets[j];
                self.shared_pos[j] = states[j].position_m - o.position_m;
                self.shared_vel[j] = states[j].velocity_mps - o.velocity_mps;
            } else {
                self.shared_pos[j] = leader_ref.position_m - lead_offset.position_m;
                self.shared_vel[j] = leader_ref.velocity_mps - lead_offset.velocity_mps;
            }
        }
        let topology = &self.spec.topology;
        centre_estimates_among(topology, membership, &self.shared_pos, &mut self.centre_pos);
        centre_estimates_among(topology, membership, &self.shared_vel, &mut self.centre_vel);
        self.centre_pos[leader] = leader_ref.position_m;
        self.centre_vel[leader] = leader_ref.velocity_mps;

        // 2. The position law's feedback around each reference (eq. 18), each vehicle its own
        //    (on the pool's threads for a big formation: `with_parallel_from`).
        let parallel = n >= self.parallel_from && rayon::current_num_threads() > 1;
        let feedback_of = |start: usize,
                           fb: &mut [Vector3<f64>],
                           fj: &mut [Vector3<f64>],
                           clamps: &mut [Option<Clamp>],
                           outside: &mut [bool],
                           position_error: &mut [Vector3<f64>]| {
            for k in 0..fb.len() {
                let i = start + k;
                if !here(i) {
                    fb[k] = Vector3::zeros();
                    fj[k] = Vector3::zeros();
                    clamps[k] = None;
                    continue;
                }
                let o = if i == leader { &no_offset } else { &self.offsets[i] };
                if let Some(fence) = &self.spec.fence {
                    clamps[k] = fence.clamp(&(self.centre_pos[i] + o.position_m));
                    outside[k] = !fence.contains(&states[i].position_m);
                }
                let (z1, e_dot) = match &clamps[k] {
                    None => (
                        states[i].position_m - self.centre_pos[i] - o.position_m,
                        states[i].velocity_mps - self.centre_vel[i] - o.velocity_mps,
                    ),
                    // Held at the fence: the nearest point inside, no velocity out of it.
                    Some(c) => (
                        states[i].position_m - c.position_m,
                        states[i].velocity_mps - c.project(&(self.centre_vel[i] + o.velocity_mps)),
                    ),
                };
                let out = feedback_weighted(&self.gains, &z1, &e_dot, self.own_weight[i]);
                fb[k] = out.feedback_accel_mps2;
                fj[k] = out.feedback_jerk_mps3;
                if self.integral_gain > 0.0 {
                    position_error[k] = z1;
                    fb[k] -= self.integral_gain * self.integral[i];
                    fj[k] -= self.integral_gain * z1;
                }
            }
        };
        chunked5(
            parallel,
            (
                &mut self.feedback,
                &mut self.feedback_jerk,
                &mut self.clamps,
                &mut self.outside,
                &mut self.position_error,
            ),
            feedback_of,
        );

        // 3. The leader's command, then the followers' centre acceleration c̈_i with every
        //    vehicle entering at the acceleration its limits allow.
        let lead_ff = self.clamps[leader].map_or(leader_ref.accel_mps2, |c| c.project(&leader_ref.accel_mps2));
        let tan_f = self.feedback_tan_max;
        // The formation's nominal acceleration for vehicle j: the leader's reference and the
        // slot's own motion. The feedback is bounded around it, the vehicle's own and its
        // neighbours' fed forward through c̈ alike (`with_turn_limited_feedback`).
        let lead_nominal = leader_ref.accel_mps2 - self.offsets[leader].accel_mps2;
        let offsets_now = &self.offsets;
        let within_cone = move |j: usize, reference: &Vector3<f64>, f: &Vector3<f64>| -> (Vector3<f64>, bool) {
            if tan_f == f64::INFINITY {
                return (*f, false);
            }
            let nominal = lead_nominal + offsets_now[j].accel_mps2;
            let (bounded, cut) = feedback_in_cone(g, &nominal, &(reference + f - nominal), tan_f);
            if cut {
                (nominal + bounded - reference, true)
            } else {
                (*f, false)
            }
        };
        let (lead_fb, lead_coned) = feedback_in_cone(g, &lead_ff, &self.feedback[leader], tan_f);
        let (lead_u, lead_saturated) = self.vehicles[leader].limits.apply(&specific_thrust(g, &(lead_ff + lead_fb)));
        let lead_limited = lead_saturated || lead_coned;
        let lead_accel = Vector3::new(-lead_u.x, -lead_u.y, g - lead_u.z);
        // A virtual leader flies the reference exactly, without limits.
        let leader_share =
            if leader_here { lead_accel } else { leader_ref.accel_mps2 } - self.offsets[leader].accel_mps2;
        match self.spec.centre_feedforward {
            CentreFeedforward::Solved => {}
            CentreFeedforward::Leader => {
                // The leader's reference acceleration carried through the topology, without the
                // followers' feedback: exact once formed, and no fast loop through the others.
                let lead = leader_ref.accel_mps2 - self.offsets[leader].accel_mps2;
                let contribution = |_: usize, _: &Vector3<f64>| Contribution::Linear(Vector3::zeros());
                solve_centre_derivative_among(
                    &self.spec.topology,
                    membership,
                    leader,
                    lead,
                    contribution,
                    &mut self.centre_acc,
                    &mut self.realized,
                );
            }
            CentreFeedforward::PreviousTick => {
                // Neighbours' last commanded accelerations: what a vehicle that cannot see the
                // others' next commands would use (one tick late).
                for j in 0..n {
                    self.realized[j] = if j == leader {
                        leader_share
                    } else {
                        self.commands[j].accel_cmd_mps2 - self.offsets[j].accel_mps2
                    };
                }
                centre_estimates_among(&self.spec.topology, membership, &self.realized, &mut self.centre_acc);
            }
            CentreFeedforward::None => self.centre_acc.iter_mut().for_each(|a| *a = Vector3::zeros()),
        }
        if self.spec.centre_feedforward == CentreFeedforward::Solved {
            let (vehicles, offsets, feedback, clamps) = (&self.vehicles, &self.offsets, &self.feedback, &self.clamps);
            let (separating, separated) = (&self.separating, &self.separated);
            let contribution = |j: usize, x: &Vector3<f64>| {
                let d = offsets[j].accel_mps2;
                if separating[j] {
                    // Held by the separation filter at the last tick: it enters at what it was
                    // made to fly, not at its nominal, as a saturated vehicle enters at its
                    // saturated value. Otherwise every follower downstream fed forward an
                    // acceleration it did not fly, and on the column's chain the error grew
                    // from follower to follower until a released vehicle swung past its tilt
                    // limit (docs/separation.md, "A held vehicle in the feed-forward").
                    return Contribution::Fixed(separated[j] - d);
                }
                if let Some(c) = &clamps[j] {
                    // Held at the fence: it flies what the clamp leaves of its feed-forward.
                    let r = c.project(&(x + d));
                    let (f, _) = within_cone(j, &r, &feedback[j]);
                    let (u, _) = vehicles[j].limits.apply(&specific_thrust(g, &(r + f)));
                    return Contribution::Fixed(Vector3::new(-u.x, -u.y, g - u.z) - d);
                }
                // The feedback within its cone around the formation's nominal; a vehicle so bounded
                // enters at the value it will fly, as a saturated one does.
                let (f, coned) = within_cone(j, &(x + d), &feedback[j]);
                let wanted = x + d + f;
                let (u, limited) = vehicles[j].limits.apply(&specific_thrust(g, &wanted));
                if limited || coned {
                    Contribution::Fixed(Vector3::new(-u.x, -u.y, g - u.z) - d)
                } else {
                    Contribution::Linear(f)
                }
            };
            self.solve_iterations[0] = solve_centre_derivative_pooled(
                &self.spec.topology,
                membership,
                leader,
                leader_share,
                contribution,
                &mut self.centre_acc,
                &mut self.realized,
                parallel.then_some(&mut self.contributions[..]),
            );
        }
        sanitize(&mut self.centre_acc);
        hold_unanchored(&mut self.centre_acc, membership, leader);
        let demand_of =
            |start: usize, demand: &mut [Vector3<f64>], thrust: &mut [Vector3<f64>], limited: &mut [bool]| {
                for k in 0..demand.len() {
                    let j = start + k;
                    if !here(j) {
                        // Nothing to command from: a level hover (never sent; the shell holds it).
                        demand[k] = Vector3::new(0.0, 0.0, g);
                        thrust[k] = demand[k];
                        limited[k] = false;
                        continue;
                    }
                    let (wanted, coned) = if j == leader {
                        (lead_ff + lead_fb, lead_coned)
                    } else {
                        let r = if let Some(c) = &self.clamps[j] {
                            c.project(&(self.centre_acc[j] + self.offsets[j].accel_mps2))
                        } else {
                            self.centre_acc[j] + self.offsets[j].accel_mps2
                        };
                        let (f, coned) = within_cone(j, &r, &self.feedback[j]);
                        (r + f, coned)
                    };
                    demand[k] = specific_thrust(g, &wanted);
                    let (u, is_limited) =
                        if j == leader { (lead_u, lead_limited) } else { self.vehicles[j].limits.apply(&demand[k]) };
                    thrust[k] = u;
                    limited[k] = is_limited || coned;
                }
            };
        chunked3(parallel, (&mut self.demand, &mut self.thrust, &mut self.limited), demand_of);

        // 3b. The separation filter on the commands after their limits (each vehicle from the
        //     states alone: what a decentralised agent computes for itself).
        if let Some(filter) = &mut self.separation {
            let (known, brake, previous, nominal) =
                (&self.separation_known, &self.brake_mps2, &self.commands, &self.thrust);
            let readable = |k: usize| here(k) && known[k];
            let turn_accel = filter.config.turn_accel_radps2;
            filter.leader = Some(leader);
            for i in 0..n {
                let u = self.thrust[i];
                // The leader is the formation's anchor: it keeps to its trajectory, and each
                // follower takes the whole of its pair with it. Every follower's slot is the
                // consensus centre, which holds the leader's position; a correction that moved
                // the leader moved every slot with it, its followers after it and it back into
                // them: over a late, lossy link the whole formation wandered at 1–2 m/s in the
                // hover with the leader filtered alone (docs/separation.md, "Over a lossy link").
                let anchor = filter.config.anchor_leader.then_some(leader);
                filter.held_ticks = self.separating_ticks[i];
                let changed = readable(i)
                    && anchor != Some(i)
                    && match filter.vehicle(
                        i,
                        &leader_ref.accel_mps2,
                        |k| states[k].position_m,
                        |k| states[k].velocity_mps,
                        // What the vehicle accelerates at now (the previous command's thrust
                        // along the body axis it has actually turned to), and what it was
                        // commanded, which its attitude loop is turning it to: a saturated
                        // take-off command tilts it within the lag, before the flown one shows.
                        // And this tick's nominal (vehicle i counts its own, with
                        // `SeparationConfig::own_nominal`, off by default), which runs on
                        // for the lag if let through: a barrier that counted only the previous
                        // command let every other tick's nominal through (a filtered tick
                        // leaves a mild previous command, h rises out of the activation
                        // margin) and a take-off pair flew half its nominal at each other
                        // (docs/separation.md).
                        // And what it will fly once it has stopped turning: its thrust axis,
                        // turning at its body rates, turns on by ω²/(2α) before its torque can
                        // stop it (`separation::stop_turn_accel`; the flown one again for a
                        // vehicle that turns at once).
                        |k| {
                            let commanded = previous[k].accel_cmd_mps2;
                            let thrust = specific_thrust(g, &commanded).norm();
                            let z = quadform_sim::frame::body_z_in_world(&states[k].attitude);
                            let flown = Vector3::new(0.0, 0.0, g) - z * thrust;
                            let stop = if turn_accel.is_finite() {
                                // The thrust axis (body z, g·e3 − a) turns at ω_world × z.
                                let omega = states[k].attitude * states[k].body_rate_radps;
                                stop_turn_accel(&flown, &omega.cross(&z), turn_accel, g)
                            } else {
                                flown
                            };
                            let u = nominal[k];
                            [flown, commanded, Vector3::new(-u.x, -u.y, g - u.z), stop]
                        },
                        readable,
                        |k| brake[k],
                        anchor,
                        n,
                        &self.vehicles[i].limits,
                        &Vector3::new(-u.x, -u.y, g - u.z),
                    ) {
                        Some(a) => {
                            self.separated[i] = a;
                            true
                        }
                        None => false,
                    };
                self.separating[i] = changed;
                self.separating_ticks[i] = if changed { self.separating_ticks[i].saturating_add(1) } else { 0 };
            }
            for i in 0..n {
                if self.separating[i] {
                    self.demand[i] = specific_thrust(g, &self.separated[i]);
                    self.thrust[i] = self.vehicles[i].limits.apply(&self.demand[i]).0;
                    self.limited[i] = true;
                }
            }
        }

        // The integrals step once the tick knows who is limited (conditional integration).
        if self.integral_gain > 0.0 {
            let bound = INTEGRAL_ACCEL_MAX_MPS2 / self.integral_gain;
            for i in 0..n {
                if !here(i) || !self.position_error[i].iter().all(|v| v.is_finite()) {
                    self.integral[i] = Vector3::zeros();
                } else if !self.limited[i] && self.position_error[i].norm_squared() <= INTEGRAL_ZONE_M * INTEGRAL_ZONE_M
                {
                    let next = self.integral[i] + self.position_error[i] * self.integral_dt_s;
                    let norm = next.norm();
                    self.integral[i] = if norm > bound { next * (bound / norm) } else { next };
                }
            }
        }

        // 3b. The feedback's predicted jerk assumes the vehicle flies the acceleration it is
        //     commanded (ë = f). A vehicle whose thrust has pointed far from its demand for
        //     THRUST_ERROR_PERSIST_S does not, and the prediction then asks for body rates away
        //     from the demand: faded out between THRUST_ERROR_FADE_START_RAD and _END_RAD
        //     (docs/saturation.md). A passing error (a take-off's turn, a late sample over a
        //     lossy link) keeps it. Off unless `with_thrust_error_fade`, and never for the
        //     paper's ideal vehicle (no limits), whose law is the paper's exactly.
        if self.fade_dt_s > 0.0 {
            let fade_of = |start: usize, thrust_error_s: &mut [f64], fj: &mut [Vector3<f64>]| {
                for k in 0..fj.len() {
                    let i = start + k;
                    if !here(i) || self.vehicles[i].limits.is_unlimited() {
                        thrust_error_s[k] = 0.0;
                        continue;
                    }
                    let fade = thrust_error_fade(&states[i].attitude, &self.thrust[i]);
                    thrust_error_s[k] = if fade < 1.0 { thrust_error_s[k] + self.fade_dt_s } else { 0.0 };
                    if fade < 1.0 && thrust_error_s[k] >= THRUST_ERROR_PERSIST_S {
                        fj[k] *= fade;
                    }
                }
            };
            chunked2(parallel, (&mut self.thrust_error_s, &mut self.feedback_jerk), fade_of);
        }

        // 4. The same loop one derivative up, for the feed-forward body rates. A limited
        //    vehicle's command is taken as momentarily constant.
        if self.spec.centre_feedforward == CentreFeedforward::Leader {
            let contribution = |_: usize, _: &Vector3<f64>| Contribution::Linear(Vector3::zeros());
            solve_centre_derivative_among(
                &self.spec.topology,
                membership,
                leader,
                leader_ref.jerk_mps3 - self.offsets[leader].jerk_mps3,
                contribution,
                &mut self.centre_jerk,
                &mut self.realized,
            );
        } else if self.spec.centre_feedforward != CentreFeedforward::Solved {
            self.centre_jerk.iter_mut().for_each(|a| *a = Vector3::zeros());
        } else {
            let (limited, feedback_jerk, clamps) = (&self.limited, &self.feedback_jerk, &self.clamps);
            let contribution = |j: usize, _: &Vector3<f64>| {
                if limited[j] || clamps[j].is_some() {
                    Contribution::Fixed(Vector3::zeros())
                } else {
                    Contribution::Linear(feedback_jerk[j])
                }
            };
            let leader_jerk = if !leader_here {
                leader_ref.jerk_mps3 - lead_offset.jerk_mps3
            } else if lead_limited || self.clamps[leader].is_some() {
                Vector3::zeros()
            } else {
                leader_ref.jerk_mps3 + self.feedback_jerk[leader] - lead_offset.jerk_mps3
            };
            self.solve_iterations[1] = solve_centre_derivative_pooled(
                &self.spec.topology,
                membership,
                leader,
                leader_jerk,
                contribution,
                &mut self.centre_jerk,
                &mut self.realized,
                parallel.then_some(&mut self.contributions[..]),
            );
        }
        sanitize(&mut self.centre_jerk);
        hold_unanchored(&mut self.centre_jerk, membership, leader);

        // 5. Thrust, direction and attitude setpoint for each vehicle (one call of the attitude
        //    law for present and gone vehicles alike).
        let command_of = |start: usize, cmds: &mut [VehicleCommand]| {
            for k in 0..cmds.len() {
                let i = start + k;
                let here = here(i);
                let o = if i == leader { &no_offset } else { &self.offsets[i] };
                let u = self.thrust[i];
                // Held at the fence: the reference's motion out of it is dropped.
                let clamp = self.clamps[i].as_ref().filter(|_| here);
                // A gone vehicle: a level hover, its thrust the hover demand of step 3.
                let ref_jerk = if here {
                    let ref_jerk = if i == leader { leader_ref.jerk_mps3 } else { self.centre_jerk[i] + o.jerk_mps3 };
                    clamp.map_or(ref_jerk, |c| c.project(&ref_jerk))
                } else {
                    Vector3::zeros()
                };
                // No feed-forward rates for a limited (or separated) command: the derivative of a
                // saturated command sweeps along the tilt cone at rates a torque-limited vehicle
                // cannot stop from where the sweep ends (form-up sweeps: 70-99 deg past a 55 deg
                // cap; without it 62-63 deg, docs/saturation.md). The vehicle's own attitude law,
                // which knows its torque, turns it from the attitude error alone.
                let u_dot = if here && !self.separating[i] && !self.limited[i] {
                    self.vehicles[i].limits.rate_of_change(&self.demand[i], &-(ref_jerk + self.feedback_jerk[i]))
                } else {
                    Vector3::zeros()
                };
                let att = attitude_reference(&u, &u_dot, yaw_rad, 0.0);
                let reference_body_rate_radps = if self.reference_rates && here {
                    let u_dot_ref = self.vehicles[i].limits.rate_of_change(&self.demand[i], &-ref_jerk);
                    attitude_reference(&u, &u_dot_ref, yaw_rad, 0.0).body_rate_radps
                } else {
                    Vector3::zeros()
                };
                cmds[k] = if here {
                    let thrust_n = self.vehicles[i].mass_kg * u.norm();
                    VehicleCommand {
                        setpoint: AttitudeSetpoint {
                            attitude: att.attitude,
                            body_rate_radps: att.body_rate_radps,
                            thrust_n: if thrust_n.is_finite() { thrust_n } else { 0.0 },
                        },
                        reference_position_m: clamp.map_or(self.centre_pos[i] + o.position_m, |c| c.position_m),
                        reference_velocity_mps: {
                            let v = self.centre_vel[i] + o.velocity_mps;
                            clamp.map_or(v, |c| c.project(&v))
                        },
                        accel_cmd_mps2: Vector3::new(-u.x, -u.y, g - u.z),
                        limited: self.limited[i],
                        present: true,
                        reference_body_rate_radps,
                    }
                } else {
                    // Its nominal slot around the mission's centre.
                    let slot = &self.offsets[i];
                    VehicleCommand {
                        setpoint: AttitudeSetpoint {
                            attitude: att.attitude,
                            body_rate_radps: Vector3::zeros(),
                            thrust_n: (self.vehicles[i].mass_kg * g).max(0.0),
                        },
                        reference_position_m: leader_ref.position_m - lead_offset.position_m + slot.position_m,
                        reference_velocity_mps: leader_ref.velocity_mps - lead_offset.velocity_mps + slot.velocity_mps,
                        accel_cmd_mps2: Vector3::zeros(),
                        limited: false,
                        present: false,
                        reference_body_rate_radps,
                    }
                };
            }
        };
        chunked(parallel, &mut self.commands, command_of);
    }
}

/// Vehicles per rayon task when a tick runs on the pool ([`FormationController::with_parallel_from`]).
const VEHICLES_PER_TASK: usize = 256;

/// `body(start, part)` over `a` in parts of [`VEHICLES_PER_TASK`] vehicles on the current rayon
/// pool when `parallel`, else once over the whole of it on this thread: each vehicle's
/// arithmetic is the same either way, so the result is too, bit for bit.
fn chunked<A: Send>(parallel: bool, a: &mut [A], body: impl Fn(usize, &mut [A]) + Sync) {
    use rayon::prelude::*;
    if parallel {
        a.par_chunks_mut(VEHICLES_PER_TASK).enumerate().for_each(|(c, a)| body(c * VEHICLES_PER_TASK, a));
    } else {
        body(0, a);
    }
}

/// [`chunked`] over two arrays of one entry per vehicle.
fn chunked2<A: Send, B: Send>(
    parallel: bool,
    (a, b): (&mut [A], &mut [B]),
    body: impl Fn(usize, &mut [A], &mut [B]) + Sync,
) {
    use rayon::prelude::*;
    if parallel {
        let k = VEHICLES_PER_TASK;
        a.par_chunks_mut(k).zip(b.par_chunks_mut(k)).enumerate().for_each(|(c, (a, b))| body(c * k, a, b));
    } else {
        body(0, a, b);
    }
}

/// [`chunked`] over three arrays of one entry per vehicle.
fn chunked3<A: Send, B: Send, C: Send>(
    parallel: bool,
    (a, b, c): (&mut [A], &mut [B], &mut [C]),
    body: impl Fn(usize, &mut [A], &mut [B], &mut [C]) + Sync,
) {
    use rayon::prelude::*;
    if parallel {
        let k = VEHICLES_PER_TASK;
        (a.par_chunks_mut(k), b.par_chunks_mut(k), c.par_chunks_mut(k))
            .into_par_iter()
            .enumerate()
            .for_each(|(n, (a, b, c))| body(n * k, a, b, c));
    } else {
        body(0, a, b, c);
    }
}

/// [`chunked`] over five arrays of one entry per vehicle.
#[allow(clippy::type_complexity)]
fn chunked5<A: Send, B: Send, C: Send, D: Send, E: Send>(
    parallel: bool,
    (a, b, c, d, e): (&mut [A], &mut [B], &mut [C], &mut [D], &mut [E]),
    body: impl Fn(usize, &mut [A], &mut [B], &mut [C], &mut [D], &mut [E]) + Sync,
) {
    use rayon::prelude::*;
    if parallel {
        let k = VEHICLES_PER_TASK;
        (a.par_chunks_mut(k), b.par_chunks_mut(k), c.par_chunks_mut(k), d.par_chunks_mut(k), e.par_chunks_mut(k))
            .into_par_iter()
            .enumerate()
            .for_each(|(n, (a, b, c, d, e))| body(n * k, a, b, c, d, e));
    } else {
        body(0, a, b, c, d, e);
    }
}

/// Below this angle between a vehicle's thrust axis (from its reported attitude) and the thrust
/// direction it is commanded, the position law's predicted jerk enters its feed-forward body
/// rates in full, rad. The trap the fade undoes (docs/saturation.md, section 4) also has
/// small-signal equilibria: in paper-udp's windy hover (gust seed 7) a follower sat 2.5 s at a
/// 16° thrust error, 3 cm from its slot, its predicted 6 rad/s of pitch rate balanced by the
/// attitude law's braking-limited return rate; from 15° the fade left 96 % of it (3.2 cm p95 in
/// the 4–8 s hover), from 5° it leaves 56 % and the trap has no equilibrium (0.80 cm).
pub const THRUST_ERROR_FADE_START_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// A thrust error must stand this long before the predicted jerk fades, s (two ticks at 50 Hz):
/// the trap it undoes (docs/saturation.md, section 4) held for 2.5 s; a late attitude sample
/// over a lossy link passes sooner, and fading on every one took a vehicle past its tilt limit
/// in the take-off (64° in `tests/link_impairment.rs`; 60.0° with this). Longer lets the trap
/// begin: 0.06 s left 2.0 cm in the windy hover, 0.1 s 3.4 cm (0.83 cm with this; measured
/// with the fade from 15°).
pub const THRUST_ERROR_PERSIST_S: f64 = 0.04;

/// From this thrust error on, the predicted jerk is dropped from the feed-forward, rad
/// (linear in between; ArduCopter fades its rate feed-forward the same way, 30°–60°).
pub const THRUST_ERROR_FADE_END_RAD: f64 = 30.0 * std::f64::consts::PI / 180.0;

/// How much of the feedback's predicted jerk to keep for a vehicle at `attitude` commanded the
/// specific thrust `u` (NED, along the desired body z axis): 1 within
/// [`THRUST_ERROR_FADE_START_RAD`], 0 beyond [`THRUST_ERROR_FADE_END_RAD`].
pub fn thrust_error_fade(attitude: &nalgebra::UnitQuaternion<f64>, u: &Vector3<f64>) -> f64 {
    let norm = u.norm();
    let axis = quadform_sim::frame::body_z_in_world(attitude);
    if !norm.is_finite() || norm <= 1e-9 || !axis.iter().all(|v| v.is_finite()) {
        return 1.0;
    }
    let angle = (axis.dot(u) / norm).clamp(-1.0, 1.0).acos();
    ((THRUST_ERROR_FADE_END_RAD - angle) / (THRUST_ERROR_FADE_END_RAD - THRUST_ERROR_FADE_START_RAD)).clamp(0.0, 1.0)
}

/// The most an integral may ask, m/s²: enough for a 5 m/s wind on a draggy airframe or a
/// thrust scale 20 % off, small beside the 1 g a formation manoeuvre takes.
pub const INTEGRAL_ACCEL_MAX_MPS2: f64 = 2.0;

/// The integrals step only while the position error is within this, m ("integral
/// separation"): a take-off from the ground or a form-up from far away is the proportional
/// law's job, and must not wind the integral up on the way. 0.5 m wound it up in paper-udp's
/// form-up and left 3.2 cm in the hover after it at ki = 4 (0.27 cm at 0.15 m).
pub const INTEGRAL_ZONE_M: f64 = 0.15;

/// True when every vehicle is present and joined to the leader: the consensus needs no mask.
fn everyone_joined(present: &[bool], membership: &[Membership]) -> bool {
    present.iter().all(|&p| p) && membership.iter().all(|&m| m == Membership::Joined)
}

/// A follower that is gone or cut off from the leader has no centre derivative to follow:
/// hold it at zero (the solvers already do; the previous-tick estimate does not).
fn hold_unanchored(values: &mut [Vector3<f64>], membership: &[Membership], leader: usize) {
    for (j, (v, m)) in values.iter_mut().zip(membership).enumerate() {
        if j != leader && *m != Membership::Joined {
            *v = Vector3::zeros();
        }
    }
}

/// A non-finite warm start (after a non-finite state) must not outlive its tick.
fn sanitize(values: &mut [Vector3<f64>]) {
    for v in values {
        if !v.iter().all(|c| c.is_finite()) {
            *v = Vector3::zeros();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadform_sim::frame::STANDARD_GRAVITY_MPS2 as G;

    /// The predicted jerk is kept whole while the thrust points within 5° of its demand, half
    /// of it at 17.5°, none from 30°; a non-finite or zero demand keeps it (nothing to judge by).
    /// At the 16° where paper-udp's windy hover was trapped (docs/saturation.md, section 4) at
    /// most 60 % is left.
    #[test]
    fn the_predicted_jerk_fades_with_the_thrust_error() {
        use nalgebra::UnitQuaternion;
        let level = UnitQuaternion::identity();
        let tilted = |deg: f64| Vector3::new(deg.to_radians().sin(), 0.0, deg.to_radians().cos()) * G;
        assert_eq!(thrust_error_fade(&level, &Vector3::new(0.0, 0.0, G)), 1.0);
        assert_eq!(thrust_error_fade(&level, &tilted(4.9)), 1.0);
        assert!((thrust_error_fade(&level, &tilted(17.5)) - 0.5).abs() < 1e-12);
        assert!(thrust_error_fade(&level, &tilted(16.0)) < 0.6);
        assert_eq!(thrust_error_fade(&level, &tilted(31.0)), 0.0);
        let pitched = UnitQuaternion::from_euler_angles(0.0, 50f64.to_radians(), 0.0);
        assert!((thrust_error_fade(&pitched, &tilted(50.0)) - 1.0).abs() < 1e-12, "aligned again");
        assert_eq!(thrust_error_fade(&level, &Vector3::zeros()), 1.0);
        assert_eq!(thrust_error_fade(&level, &Vector3::new(f64::NAN, 0.0, G)), 1.0);
    }

    fn hover_sample(p: Vector3<f64>) -> TrajectorySample {
        TrajectorySample {
            position_m: p,
            velocity_mps: Vector3::zeros(),
            accel_mps2: Vector3::zeros(),
            jerk_mps3: Vector3::zeros(),
        }
    }

    fn controller(topology: Topology, offsets: Vec<Vector3<f64>>) -> FormationController {
        let n = offsets.len();
        let spec = FormationSpec {
            leader: 0,
            offsets: offsets.into_iter().map(Offset::fixed).collect(),
            topology,
            centre_feedforward: CentreFeedforward::Solved,
            frame: FormationFrame::Fixed,
            fence: None,
        };
        FormationController::new(
            spec,
            PositionGains::paper(),
            vec![VehicleModel { mass_kg: 0.6, limits: ThrustLimits::unlimited(G) }; n],
            G,
        )
    }

    /// With the separation filter on and every pair far apart, the commands are bit for bit
    /// the unfiltered ones (limited or not, over ticks that warm-start each other); bring two
    /// vehicles close and closing and the filter changes exactly those two.
    #[test]
    fn the_separation_filter_changes_nothing_far_apart() {
        let offsets = vec![Vector3::zeros(), Vector3::new(10.0, 0.0, 0.0), Vector3::new(0.0, 10.0, 0.0)];
        let limits = ThrustLimits::new(2.5 * 0.6 * G, 0.6, 0.6, G);
        let mut states: Vec<_> = offsets
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let mut s = RigidBodyState::at_rest(Vector3::new(0.3 * i as f64, -0.2, -5.0) + o);
                s.velocity_mps = Vector3::new(0.5, -0.3 * i as f64, 0.1);
                s
            })
            .collect();
        for limited in [false, true] {
            let mut plain = controller(Topology::Complete, offsets.clone());
            if limited {
                plain.vehicles.iter_mut().for_each(|v| v.limits = limits);
            }
            let mut filtered = plain.clone().with_separation(super::SeparationConfig::new(1.0));
            for _ in 0..4 {
                let a = plain.tick(&states, &moving_sample(), 0.3).to_vec();
                let b = filtered.tick(&states, &moving_sample(), 0.3).to_vec();
                assert_eq!(format!("{a:?}"), format!("{b:?}"), "limited {limited}");
                assert!(filtered.separating().iter().all(|&s| !s));
            }
        }
        // Vehicles 1 and 2 within 0.9 m of each other, closing at 2 m/s.
        // Their slots pull them together: 1 towards y = 0, 2 towards y = 10.
        states[1].position_m = Vector3::new(3.0, 3.9, -5.0);
        states[2].position_m = Vector3::new(3.0, 3.0, -5.0);
        states[1].velocity_mps = Vector3::new(0.0, -1.0, 0.0);
        states[2].velocity_mps = Vector3::new(0.0, 1.0, 0.0);
        let mut plain = controller(Topology::Complete, offsets.clone());
        let mut filtered = plain.clone().with_separation(super::SeparationConfig::new(1.0));
        let a = plain.tick(&states, &moving_sample(), 0.3).to_vec();
        let b = filtered.tick(&states, &moving_sample(), 0.3).to_vec();
        assert_eq!(filtered.separating(), &[false, true, true]);
        assert_eq!(filtered.separating_ticks(), &[0, 1, 1]);
        assert_eq!(format!("{:?}", a[0]), format!("{:?}", b[0]));
        // Both pushed apart along y (1 towards +y, 2 towards −y), relative to what they had.
        assert!(b[1].accel_cmd_mps2.y > a[1].accel_cmd_mps2.y && b[2].accel_cmd_mps2.y < a[2].accel_cmd_mps2.y);
        assert!(b[1].limited && b[2].limited);
    }

    /// On a chain (leader 0 → 1 → 2 → 3 → 4) a follower held by the filter (1, closing on the
    /// tail 4) enters the solved feed-forward at what the filter made it fly: at the first tick
    /// (nobody held before) its successor's acceleration is the unfiltered controller's, at the
    /// next the successor's acceleration moves with its predecessor's filtered one, not its
    /// nominal (on the chain's solved loop, by as much: `c̈_2 = ẍ_1 + f_2`).
    #[test]
    fn a_held_vehicle_enters_the_solved_feedforward_at_what_it_flies() {
        let offsets: Vec<_> = (0..5).map(|k| Vector3::new(-8.0 * k as f64, 0.0, 0.0)).collect();
        let chain = Topology::from_edges(5, &[(0, 1), (1, 2), (2, 3), (3, 4)]);
        let lead = Vector3::new(0.0, 0.0, -5.0);
        let mut states: Vec<_> = offsets.iter().map(|o| RigidBodyState::at_rest(lead + o)).collect();
        // Vehicles 1 and 4 within 0.9 m of each other, closing at 2 m/s along y (1 only 0.1 m
        // from its slot: its successor's command is not saturated).
        states[1].position_m = Vector3::new(-8.0, 0.1, -5.0);
        states[4].position_m = Vector3::new(-8.0, -0.8, -5.0);
        states[1].velocity_mps = Vector3::new(0.0, -1.0, 0.0);
        states[4].velocity_mps = Vector3::new(0.0, 1.0, 0.0);
        let mut plain = controller(chain, offsets);
        let limits = ThrustLimits::new(2.5 * 0.6 * G, 0.6, 0.6, G);
        plain.vehicles.iter_mut().for_each(|v| v.limits = limits);
        let mut filtered = plain.clone().with_separation(super::SeparationConfig::new(1.0));
        let a = plain.tick(&states, &hover_sample(lead), 0.0).to_vec();
        let b = filtered.tick(&states, &hover_sample(lead), 0.0).to_vec();
        assert!(filtered.separating()[1] && !filtered.separating()[2], "{:?}", filtered.separating());
        assert_eq!(a[2].accel_cmd_mps2, b[2].accel_cmd_mps2, "nobody was held before");
        let pushed = b[1].accel_cmd_mps2 - a[1].accel_cmd_mps2;
        assert!(pushed.norm() > 1.0, "vehicle 1 pushed: {pushed:?}");
        let a = plain.tick(&states, &hover_sample(lead), 0.0).to_vec();
        let b = filtered.tick(&states, &hover_sample(lead), 0.0).to_vec();
        assert!(!filtered.separating()[2], "{:?}", filtered.separating());
        let followed = b[2].accel_cmd_mps2 - a[2].accel_cmd_mps2;
        assert!(
            followed.dot(&pushed) > 0.5 * pushed.norm_squared(),
            "vehicle 2 follows its held predecessor: {followed:?} (pushed {pushed:?})"
        );
    }

    /// PX4's take-off tilt limit: a vehicle on the ground whose slot is far to the side is asked
    /// for at most 12°; from 0.6 m up it has its own limit again, and in between a tilt between
    /// the two. The ideal vehicle (no tilt limit) is not capped; without a ground, nothing is.
    #[test]
    fn a_vehicle_near_the_ground_is_asked_for_no_more_than_the_take_off_tilt() {
        let offsets = vec![Vector3::zeros(), Vector3::new(0.0, 20.0, 0.0)];
        let limits = ThrustLimits::new(2.5 * 0.6 * G, 0.6, 60f64.to_radians(), G);
        let tilt_at = |height_m: f64, limited: bool, ground: bool| {
            let mut c = controller(Topology::Complete, offsets.clone());
            if limited {
                c.vehicles.iter_mut().for_each(|v| v.limits = limits);
            }
            if ground {
                c = c.with_takeoff_tilt(0.0);
            }
            let lead = Vector3::new(0.0, 0.0, -height_m);
            let states: Vec<_> = [Vector3::new(0.0, 0.0, -height_m), Vector3::new(0.0, 0.0, -height_m)]
                .into_iter()
                .map(RigidBodyState::at_rest)
                .collect();
            let cmd = c.tick(&states, &hover_sample(lead), 0.0)[1];
            let z = cmd.setpoint.attitude * Vector3::z();
            z.z.clamp(-1.0, 1.0).acos().to_degrees()
        };
        assert!((tilt_at(0.0, true, true) - TAKEOFF_TILT_DEG).abs() < 1e-6, "{}", tilt_at(0.0, true, true));
        assert!((tilt_at(0.1, true, true) - TAKEOFF_TILT_DEG).abs() < 1e-6);
        let between = tilt_at(0.4, true, true);
        assert!(between > TAKEOFF_TILT_DEG + 1.0 && between < 59.0, "{between}");
        assert!((tilt_at(1.0, true, true) - tilt_at(1.0, true, false)).abs() < 1e-9);
        assert!(tilt_at(1.0, true, false) > 59.0, "{}", tilt_at(1.0, true, false));
        assert!(tilt_at(0.0, true, false) > 59.0, "no ground, no cap");
        assert!(tilt_at(0.0, false, true) > 60.0, "the ideal vehicle is not capped");
    }

    #[test]
    fn a_formed_hovering_formation_is_commanded_to_hover() {
        let offsets = vec![Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0)];
        let mut c = controller(Topology::Complete, offsets.clone());
        let lead = Vector3::new(0.0, 0.0, -5.0);
        let states: Vec<_> = offsets.iter().map(|o| RigidBodyState::at_rest(lead + o)).collect();
        for cmd in c.tick(&states, &hover_sample(lead), 0.0) {
            assert!((cmd.setpoint.thrust_n - 0.6 * G).abs() < 1e-9);
            assert!(cmd.setpoint.attitude.angle() < 1e-12);
            assert!(cmd.accel_cmd_mps2.norm() < 1e-9);
        }
    }

    #[test]
    fn a_displaced_follower_is_pulled_back_to_its_slot() {
        let offsets = vec![Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0)];
        let mut c = controller(Topology::Complete, offsets.clone());
        let lead = Vector3::new(0.0, 0.0, -5.0);
        let mut states: Vec<_> = offsets.iter().map(|o| RigidBodyState::at_rest(lead + o)).collect();
        states[1].position_m.x += 0.5; // too far north
        let cmds = c.tick(&states, &hover_sample(lead), 0.0);
        assert!(cmds[1].accel_cmd_mps2.x < 0.0, "pulled south: {:?}", cmds[1].accel_cmd_mps2);
        // Thrust tilts south: the body z axis leans north (x > 0) so that −thrust points south.
        let z = cmds[1].setpoint.attitude * Vector3::z();
        assert!(z.x > 0.0);
    }

    proptest::proptest! {
        /// Finite in, finite out: whatever finite states and references come in, every
        /// setpoint is valid (finite, thrust ≥ 0, unit quaternion), limited or not.
        #[test]
        fn any_finite_input_gives_a_valid_setpoint(
            p in proptest::collection::vec(-1e4f64..1e4, 9),
            v in proptest::collection::vec(-1e3f64..1e3, 9),
            lead in proptest::collection::vec(-1e3f64..1e3, 12),
            limited in proptest::bool::ANY,
            sparse in proptest::bool::ANY,
        ) {
            let offsets = vec![Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0)];
            let limits = if limited { ThrustLimits::new(2.5 * 0.6 * G, 0.6, 1.0, G) } else { ThrustLimits::unlimited(G) };
            let topology = if sparse { Topology::from_edges(3, &[(0, 1), (1, 2)]) } else { Topology::Complete };
            let spec = FormationSpec { leader: 0, offsets: offsets.into_iter().map(Offset::fixed).collect(), topology, centre_feedforward: CentreFeedforward::Solved, frame: FormationFrame::Fixed, fence: None };
            let mut c = FormationController::new(spec, PositionGains { approach_accel_mps2: if limited { 3.0 } else { f64::INFINITY }, ..PositionGains::paper() }, vec![VehicleModel { mass_kg: 0.6, limits }; 3], G);
            let states: Vec<_> = (0..3).map(|i| {
                let mut s = RigidBodyState::at_rest(Vector3::new(p[3 * i], p[3 * i + 1], p[3 * i + 2]));
                s.velocity_mps = Vector3::new(v[3 * i], v[3 * i + 1], v[3 * i + 2]);
                s
            }).collect();
            let sample = TrajectorySample {
                position_m: Vector3::new(lead[0], lead[1], lead[2]),
                velocity_mps: Vector3::new(lead[3], lead[4], lead[5]),
                accel_mps2: Vector3::new(lead[6], lead[7], lead[8]),
                jerk_mps3: Vector3::new(lead[9], lead[10], lead[11]),
            };
            for _ in 0..3 {
                for cmd in c.tick(&states, &sample, 0.3) {
                    proptest::prop_assert!(cmd.setpoint.is_valid(), "{:?}", cmd);
                    proptest::prop_assert!((cmd.setpoint.attitude.quaternion().norm() - 1.0).abs() < 1e-9);
                    if limited {
                        proptest::prop_assert!(cmd.setpoint.thrust_n <= 2.5 * 0.6 * G * (1.0 + 1e-9));
                    }
                }
            }
        }
    }

    #[test]
    fn the_leader_feedforward_equals_the_solved_one_once_formed() {
        let offsets = vec![Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0)];
        let circle = crate::trajectory::Trajectory::Circle {
            center_m: Vector3::new(0.0, 0.0, -5.0),
            radius_m: 1.0,
            angular_rate_radps: 1.0,
            phase_rad: 0.0,
            start_s: 0.0,
            ramp_s: 0.0,
        };
        let lead = circle.sample(0.3);
        // Everyone exactly in its slot, moving with the leader.
        let states: Vec<_> = offsets
            .iter()
            .map(|o| {
                let mut s = RigidBodyState::at_rest(lead.position_m + o);
                s.velocity_mps = lead.velocity_mps;
                s
            })
            .collect();
        let mut outputs = Vec::new();
        for ff in [CentreFeedforward::Solved, CentreFeedforward::Leader] {
            let mut c = controller(Topology::Complete, offsets.clone());
            c.spec.centre_feedforward = ff;
            outputs.push(c.tick(&states, &lead, 0.0).to_vec());
        }
        for (a, b) in outputs[0].iter().zip(&outputs[1]) {
            assert!((a.accel_cmd_mps2 - b.accel_cmd_mps2).norm() < 1e-12);
            assert!((a.accel_cmd_mps2 - lead.accel_mps2).norm() < 1e-12, "followers get the leader's acceleration");
            assert!((a.setpoint.body_rate_radps - b.setpoint.body_rate_radps).norm() < 1e-9);
        }
    }

    #[test]
    fn non_finite_states_never_reach_a_setpoint() {
        let offsets = vec![Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0)];
        let a = ThrustLimits::new(2.5 * 0.6 * G, 0.6, 1.0, G);
        let spec = FormationSpec {
            leader: 0,
            offsets: offsets.into_iter().map(Offset::fixed).collect(),
            topology: Topology::Complete,
            centre_feedforward: CentreFeedforward::Solved,
            frame: FormationFrame::Fixed,
            fence: None,
        };
        let mut c = FormationController::new(
            spec,
            PositionGains::paper(),
            vec![VehicleModel { mass_kg: 0.6, limits: a }; 2],
            G,
        );
        let mut states = vec![RigidBodyState::at_rest(Vector3::zeros()); 2];
        states[1].position_m.x = f64::NAN;
        for cmd in c.tick(&states, &hover_sample(Vector3::zeros()), 0.0) {
            assert!(cmd.setpoint.is_valid(), "{cmd:?}");
        }
    }

    // --- Vehicles leaving the consensus -------------------------------------------------

    fn moving_sample() -> TrajectorySample {
        TrajectorySample {
            position_m: Vector3::new(0.5, -0.3, -5.0),
            velocity_mps: Vector3::new(0.4, 0.2, 0.0),
            accel_mps2: Vector3::new(-0.3, 0.1, 0.05),
            jerk_mps3: Vector3::new(0.02, -0.04, 0.0),
        }
    }

    /// Five vehicles somewhere near their slots, moving, none formed.
    fn five() -> (Vec<Vector3<f64>>, Vec<RigidBodyState>) {
        let offsets = vec![
            Vector3::zeros(),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(-1.0, 0.0, 0.0),
            Vector3::new(0.0, -1.0, 0.5),
        ];
        let states = offsets
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let k = i as f64;
                let mut s = RigidBodyState::at_rest(Vector3::new(0.3 * k, -0.2 * k * k, -5.0 + 0.1 * k) + o);
                s.velocity_mps = Vector3::new(0.1 * k, 0.05, -0.02 * k);
                s
            })
            .collect();
        (offsets, states)
    }

    fn assert_same_command(a: &VehicleCommand, b: &VehicleCommand, tolerance: f64, what: &str) {
        assert!((a.reference_position_m - b.reference_position_m).norm() <= tolerance, "{what}: {a:?} vs {b:?}");
        assert!((a.reference_velocity_mps - b.reference_velocity_mps).norm() <= tolerance, "{what}: {a:?} vs {b:?}");
        assert!((a.accel_cmd_mps2 - b.accel_cmd_mps2).norm() <= tolerance, "{what}: {a:?} vs {b:?}");
        assert!((a.setpoint.thrust_n - b.setpoint.thrust_n).abs() <= tolerance, "{what}: {a:?} vs {b:?}");
        assert!(a.setpoint.attitude.angle_to(&b.setpoint.attitude) <= tolerance, "{what}: {a:?} vs {b:?}");
        assert!((a.setpoint.body_rate_radps - b.setpoint.body_rate_radps).norm() <= 1e3 * tolerance, "{what}");
        assert_eq!(a.present, b.present, "{what}");
    }

    /// Dropping follower 2 of five gives the others exactly what a four-vehicle mission
    /// without it gives them, on the complete graph and on a sparse one (the reduced graph).
    #[test]
    fn a_dropped_follower_leaves_the_smaller_missions_references() {
        let (offsets, mut states) = five();
        let keep = [0usize, 1, 3, 4];
        let sparse5 = [(0, 1), (1, 2), (2, 3), (0, 3), (3, 4), (4, 1), (1, 3)];
        // The same edges without vehicle 2, renumbered 0, 1, 3, 4 → 0, 1, 2, 3.
        let renumber = |v: usize| keep.iter().position(|&k| k == v);
        let sparse4: Vec<_> = sparse5.iter().filter_map(|&(a, b)| Some((renumber(a)?, renumber(b)?))).collect();
        for (full, small, tolerance) in [
            (Topology::Complete, Topology::Complete, 1e-12),
            (Topology::from_edges(5, &sparse5), Topology::from_edges(4, &sparse4), 1e-8),
        ] {
            for ff in [CentreFeedforward::Solved, CentreFeedforward::Leader, CentreFeedforward::PreviousTick] {
                let mut c5 = controller(full.clone(), offsets.clone());
                c5.spec.centre_feedforward = ff;
                let mut c4 = controller(small.clone(), keep.iter().map(|&k| offsets[k]).collect());
                c4.spec.centre_feedforward = ff;
                c5.set_present(&[true, true, false, true, true]);
                states[2] = RigidBodyState::at_rest(Vector3::new(1e6, -1e6, 1e6)); // must not matter
                let states4: Vec<_> = keep.iter().map(|&k| states[k]).collect();
                for _ in 0..3 {
                    let a = c5.tick(&states, &moving_sample(), 0.2).to_vec();
                    let b = c4.tick(&states4, &moving_sample(), 0.2).to_vec();
                    for (small_index, &k) in keep.iter().enumerate() {
                        assert_same_command(&a[k], &b[small_index], tolerance, &format!("{full:?} {ff:?} vehicle {k}"));
                    }
                    assert!(!a[2].present && a[2].setpoint.is_valid());
                }
            }
        }
    }

    /// With everyone present the tick takes its fast path (no presence checks, no mask for the
    /// consensus): bit for bit the path that checks a mask of everyone joined, on every topology
    /// and feed-forward, limited or not, over ticks that warm-start each other.
    #[test]
    fn the_everyone_present_path_is_the_masked_path() {
        let (offsets, states) = five();
        let limits = ThrustLimits::new(2.5 * 0.6 * G, 0.6, 1.0, G);
        let ring = Topology::from_edges(5, &[(0, 1), (1, 2), (2, 3), (3, 4), (4, 1)]);
        for topology in [Topology::Complete, ring] {
            for limited in [false, true] {
                for ff in [
                    CentreFeedforward::Solved,
                    CentreFeedforward::Leader,
                    CentreFeedforward::PreviousTick,
                    CentreFeedforward::None,
                ] {
                    let mut fast = controller(topology.clone(), offsets.clone());
                    fast.spec.centre_feedforward = ff;
                    if limited {
                        fast.vehicles.iter_mut().for_each(|v| v.limits = limits);
                    }
                    let mut masked = fast.clone();
                    assert!(fast.all_joined);
                    masked.all_joined = false;
                    for _ in 0..4 {
                        let a = fast.tick(&states, &moving_sample(), 0.3).to_vec();
                        let b = masked.tick(&states, &moving_sample(), 0.3).to_vec();
                        // Debug prints every f64 exactly, −0.0 too.
                        assert_eq!(format!("{a:?}"), format!("{b:?}"), "{topology:?} {ff:?} limited {limited}");
                    }
                }
            }
        }
    }

    /// A big formation's tick on a pool of four threads (`with_parallel_from`) gives the commands
    /// of the one-thread tick, bit for bit: 1,200 limited vehicles off their slots on the
    /// complete graph (the pooled feed-forward solve) and on a ring, every feed-forward, with
    /// integral action, the thrust-error fade and a vehicle gone, over ticks that warm-start.
    #[test]
    fn a_tick_on_the_pool_is_the_tick_on_one_thread() {
        let n = 1200;
        let offsets: Vec<_> = (0..n).map(|i| Vector3::new((i % 40) as f64 * 2.0, (i / 40) as f64 * 2.0, 0.0)).collect();
        let states: Vec<_> = offsets
            .iter()
            .enumerate()
            .map(|(i, o)| {
                // Every third vehicle far off its slot (limited), the others near it.
                let (k, far) = (i as f64, if i % 3 == 0 { 1.0 } else { 1e-3 });
                let off = Vector3::new((k * 0.37).sin(), (k * 0.11).cos(), 0.2) * far;
                let mut s = RigidBodyState::at_rest(o + off + Vector3::new(0.0, 0.0, -5.0));
                s.velocity_mps = Vector3::new((k * 0.7).cos() * 2.0, 0.3, -0.1 * (k * 0.05).sin()) * far;
                s
            })
            .collect();
        let limits = ThrustLimits::new(2.5 * 0.6 * G, 0.6, 0.6, G);
        let ring: Vec<_> = (0..n).map(|i| (i, (i + 1) % n)).collect();
        let pool = rayon::ThreadPoolBuilder::new().num_threads(4).build().unwrap_or_else(|e| panic!("{e}"));
        for topology in [Topology::Complete, Topology::from_edges(n, &ring)] {
            for ff in [CentreFeedforward::Solved, CentreFeedforward::Leader, CentreFeedforward::PreviousTick] {
                let mut serial = controller(topology.clone(), offsets.clone()).with_integral(4.0, 0.02);
                serial = serial.with_thrust_error_fade(0.02);
                serial.spec.centre_feedforward = ff;
                serial.vehicles.iter_mut().for_each(|v| v.limits = limits);
                let mut pooled = serial.clone().with_parallel_from(1);
                let mut present = vec![true; n];
                for tick in 0..4 {
                    if tick == 2 {
                        present[7] = false;
                        serial.set_present(&present);
                        pooled.set_present(&present);
                    }
                    let a = serial.tick(&states, &moving_sample(), 0.3).to_vec();
                    let b = pool.install(|| pooled.tick(&states, &moving_sample(), 0.3).to_vec());
                    assert!(format!("{a:?}") == format!("{b:?}"), "{ff:?} tick {tick}");
                    assert_eq!(serial.solve_iterations(), pooled.solve_iterations());
                }
            }
        }
    }

    /// A gone vehicle's NaN state never reaches anyone's command, whoever is gone, on every
    /// topology, limited or not.
    #[test]
    fn a_gone_vehicles_nan_state_does_not_leak() {
        let (offsets, states) = five();
        let limits = ThrustLimits::new(2.5 * 0.6 * G, 0.6, 1.0, G);
        for topology in [Topology::Complete, Topology::from_edges(5, &[(0, 1), (1, 2), (2, 3), (3, 4), (2, 1)])] {
            for limited in [false, true] {
                for ff in [CentreFeedforward::Solved, CentreFeedforward::Leader, CentreFeedforward::PreviousTick] {
                    for gone in 0..5 {
                        let mut c = controller(topology.clone(), offsets.clone());
                        c.spec.centre_feedforward = ff;
                        if limited {
                            c.vehicles.iter_mut().for_each(|v| v.limits = limits);
                        }
                        let mut present = [true; 5];
                        present[gone] = false;
                        c.set_present(&present);
                        let mut s = states.clone();
                        s[gone].position_m = Vector3::repeat(f64::NAN);
                        s[gone].velocity_mps = Vector3::repeat(f64::NAN);
                        for _ in 0..3 {
                            for (i, cmd) in c.tick(&s, &moving_sample(), 0.1).iter().enumerate() {
                                assert_eq!(cmd.present, i != gone);
                                assert!(cmd.setpoint.is_valid(), "{topology:?} gone {gone}: {i} {cmd:?}");
                                assert!(cmd.reference_position_m.iter().all(|v| v.is_finite()), "{cmd:?}");
                                assert!(cmd.accel_cmd_mps2.iter().all(|v| v.is_finite()), "{cmd:?}");
                            }
                        }
                    }
                }
            }
        }
    }

    /// The paper's mission with its leader lost after 1 s: the followers fly on around the
    /// virtual leader and reach their slots on the trajectory, in a lockstep-style loop with
    /// the simulator's vehicles (the lost leader is no longer stepped and its state is NaN).
    #[test]
    fn followers_fly_the_mission_around_a_virtual_leader() {
        let mission = match crate::mission::Mission::parse(include_str!("../../mission/paper.toml"), "paper.toml") {
            Ok(m) => m,
            Err(e) => panic!("{e}"),
        };
        let n = mission.vehicle_count();
        let leader = mission.leader;
        let mut vehicles = crate::lockstep::vehicles_for(&mission);
        let mut c = crate::lockstep::controller_for(&mission);
        let control_dt = 1.0 / mission.control_rate_hz;
        let steps = ((control_dt / mission.physics_dt_s).round() as usize).max(1);
        let ticks = (mission.duration_s / control_dt).round() as usize;
        let mut present = vec![true; n];
        let mut states: Vec<RigidBodyState> = vehicles.iter().map(|v| v.state).collect();
        let mut worst_late = 0.0f64;
        for tick in 0..ticks {
            let t = tick as f64 * control_dt;
            if t >= 1.0 && present[leader] {
                present[leader] = false;
                c.set_present(&present);
            }
            for (i, (s, v)) in states.iter_mut().zip(&vehicles).enumerate() {
                *s = if present[i] { v.state } else { RigidBodyState::at_rest(Vector3::repeat(f64::NAN)) };
            }
            let lead = mission.trajectory.sample(t);
            let lead_offset = mission.vehicles[leader].offset_m;
            let commands = c.tick(&states, &lead, mission.yaw_rad);
            for (i, (v, cmd)) in vehicles.iter_mut().zip(commands).enumerate() {
                if !present[i] {
                    assert!(!cmd.present);
                    continue;
                }
                if t >= 6.0 {
                    let slot = lead.position_m - lead_offset + mission.vehicles[i].offset_m;
                    worst_late = worst_late.max((v.state.position_m - slot).norm());
                    assert!((cmd.reference_position_m - slot).norm() < 1e-3, "vehicle {i} tracks {cmd:?}");
                }
                v.command(cmd.setpoint);
            }
            for (i, v) in vehicles.iter_mut().enumerate() {
                if present[i] {
                    for _ in 0..steps {
                        v.step(mission.physics_dt_s);
                    }
                }
            }
        }
        assert!(worst_late < 1e-3, "largest distance to the slot after 6 s: {worst_late} m");
    }

    /// Chain 0 → 1 → 2 → 3 → 4 without 2: 3 and 4 no longer hear the leader, 3 hears nobody and
    /// holds its own estimate with no feed-forward; bringing 2 back restores the full topology.
    #[test]
    fn dropping_the_middle_of_a_chain_cuts_off_the_downstream_vehicles() {
        let (offsets, mut states) = five();
        let chain = Topology::from_edges(5, &[(0, 1), (1, 2), (2, 3), (3, 4)]);
        let mut c = controller(chain.clone(), offsets.clone());
        let mut reference = controller(chain, offsets);
        assert!(c.cut_off_followers().is_empty());
        c.set_present(&[true, true, false, true, true]);
        assert_eq!(c.cut_off_followers(), vec![3, 4]);
        assert_eq!(c.present(), &[true, true, false, true, true]);
        states[2].position_m = Vector3::repeat(f64::NAN);
        let cmds = c.tick(&states, &moving_sample(), 0.0).to_vec();
        // Vehicle 3 hears nobody: it tracks where it is, with nothing commanded.
        assert!((cmds[3].reference_position_m - states[3].position_m).norm() < 1e-12, "{:?}", cmds[3]);
        assert!(cmds[3].accel_cmd_mps2.norm() < 1e-12, "{:?}", cmds[3]);
        assert!(cmds.iter().all(|c| c.setpoint.is_valid()));
        // The leader gone too: still 3 and 4 (a virtual leader keeps 1 connected).
        c.set_present(&[false, true, false, true, true]);
        assert_eq!(c.cut_off_followers(), vec![3, 4]);
        // Back again: the full chain, the same commands as a controller that never lost anyone.
        c.set_present(&[true; 5]);
        assert!(c.cut_off_followers().is_empty());
        let (_, states) = five();
        for _ in 0..3 {
            let a = c.tick(&states, &moving_sample(), 0.0).to_vec();
            let b = reference.tick(&states, &moving_sample(), 0.0).to_vec();
            for i in 0..5 {
                assert_same_command(&a[i], &b[i], 1e-8, &format!("vehicle {i} after re-adding"));
            }
        }
    }
}
