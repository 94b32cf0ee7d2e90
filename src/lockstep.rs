//! `quadform simulate`: the control core and the vehicle models in one deterministic loop.
//!
//! Each control tick: gather every vehicle's state, run [`FormationController::tick`],
//! hand each vehicle its setpoint, then step every vehicle's physics (and its onboard
//! attitude law) `steps_per_tick` times. No network, no clock: the same mission gives the
//! same numbers, bit for bit, on every run (wind and sensor noise included: they are seeded).
//! The controller gets the states as the vehicles report them (through their sensors, the
//! mission's `[sensors]`); the trajectory and the formation error are the true states. The
//! UDP commander runs the same tick on telemetry instead of on these states.
//!
//! A mission with a `[[phase]]` timeline also runs a [`TimelineRunner`]: before each tick it
//! gives the leader reference (held after `hold`) and the slots (blended during a shape
//! change), which the controller flies ([`FormationController::set_offsets`]) and the formation
//! error is measured against; after it, the runner sees the error and fires the next phase when
//! its trigger holds. A `land` phase ends the run there.

use nalgebra::Vector3;
use quadform_sim::{RigidBodyState, Sensors, Vehicle, Wind};

use crate::commander::wire::{shaped_attitude_target, ThrustScale};
use crate::control::adapter::{HoverSource, VehicleAdapter};
use crate::control::estimator::StateFilter;
use crate::control::hover_thrust::HoverThrustEstimator;
use crate::control::Offset;
use crate::control::{FormationController, VehicleCommand};
use crate::metrics::{formation_errors, max_nan, ClosestApproach};
use crate::mission::timeline::{PhaseEvent, TimelineRunner};
use crate::mission::FeedbackTurnBound;
use crate::mission::Mission;
use quadform_sim::link::node::attitude_target_of;
use quadform_sim::stack::TargetEffect;
use quadform_sim::FlightStack;
use quadform_sim::{autopilot, Autopilot};

/// One row of trajectory.csv.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Time, s.
    pub t_s: f64,
    /// Vehicle index (the MAVLink id is index + 1).
    pub index: usize,
    /// The vehicle's state.
    pub state: RigidBodyState,
    /// Collective thrust the motors produce, N.
    pub thrust_n: f64,
    /// Position the vehicle was tracking, m.
    pub reference_m: Vector3<f64>,
}

/// Formation figures at one control tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickMetrics {
    /// Time, s.
    pub t_s: f64,
    /// Largest follower formation error, m.
    pub formation_error_m: f64,
    /// Distance from the formation centroid to the leader, m.
    pub centroid_to_leader_m: f64,
}

/// Peaks of one vehicle over the run, to check against its limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Peaks {
    /// Largest collective thrust, N.
    pub thrust_n: f64,
    /// Largest tilt, rad.
    pub tilt_rad: f64,
    /// Largest |body rate| per axis, rad/s.
    pub body_rate_radps: Vector3<f64>,
    /// Largest |torque| per axis, N·m.
    pub torque_nm: Vector3<f64>,
    /// Smallest cos(tilt) seen (the hot loop tracks this; `tilt_rad` is derived at the end).
    min_cos_tilt: f64,
}

impl Peaks {
    /// Nothing seen yet.
    pub fn new() -> Self {
        Self {
            thrust_n: 0.0,
            tilt_rad: 0.0,
            body_rate_radps: Vector3::zeros(),
            torque_nm: Vector3::zeros(),
            min_cos_tilt: 1.0,
        }
    }
}

impl Default for Peaks {
    fn default() -> Self {
        Self::new()
    }
}

/// What a run produced.
#[derive(Clone, Debug, Default)]
pub struct RunResult {
    /// trajectory.csv rows, in time order, vehicles in index order within a time.
    pub samples: Vec<Sample>,
    /// Formation figures at every control tick.
    pub ticks: Vec<TickMetrics>,
    /// Per-vehicle peaks.
    pub peaks: Vec<Peaks>,
    /// Vehicle-steps simulated (vehicles × physics steps).
    pub vehicle_steps: u64,
    /// Final states.
    pub final_states: Vec<RigidBodyState>,
    /// Set when a vehicle's state stopped being finite: `(index, time s)`. The run stops there.
    pub diverged: Option<(usize, f64)>,
    /// The timeline's phases as they fired (empty without `[[phase]]`).
    pub timeline_events: Vec<PhaseEvent>,
    /// The closest two vehicles came, on their true positions at the control ticks and at
    /// the end (`None` for a single vehicle).
    pub closest: Option<ClosestApproach>,
    /// What the separation filter did to each vehicle (empty when it is off).
    pub separation: Vec<SeparationActivity>,
    /// Each vehicle's distance from its slot at the end, m, in index order (empty when not
    /// measured): the larger of its distance from its own reference (`c_i + δ_i`, or the
    /// leader's trajectory) and its formation error (`‖ξ_i − c − δ_i‖`, followers).
    pub off_reference_m: Vec<f64>,
}

/// What the separation filter ([`crate::control::separation`]) did to one vehicle in a run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SeparationActivity {
    /// Time with its command changed by the filter, s.
    pub active_s: f64,
    /// The longest stretch of it, s.
    pub longest_s: f64,
    /// When the first stretch of at least [`BLOCKED_AFTER_S`] began: the vehicle was kept
    /// from its slot that long (`None`: never).
    pub blocked_since_s: Option<f64>,
}

/// A vehicle whose command the separation filter changes for this long without a break is
/// reported as blocked (it cannot reach its slot), s.
pub const BLOCKED_AFTER_S: f64 = 5.0;

impl SeparationActivity {
    /// After a tick of `dt_s` ending at `t_s` in which the vehicle had been filtered for
    /// `ticks` ticks in a row (0: not filtered).
    pub fn observe(&mut self, t_s: f64, dt_s: f64, ticks: u32) {
        if ticks == 0 {
            return;
        }
        let streak_s = f64::from(ticks) * dt_s;
        self.active_s += dt_s;
        self.longest_s = self.longest_s.max(streak_s);
        if self.blocked_since_s.is_none() && streak_s >= BLOCKED_AFTER_S - 1e-9 {
            self.blocked_since_s = Some(t_s - streak_s + dt_s);
        }
    }
}

/// Run options that do not belong in the mission file.
#[derive(Clone, Copy, Debug)]
pub struct RunOptions {
    /// Override the mission's physics step, s (used by the step-halving accuracy test).
    pub physics_dt_s: Option<f64>,
    /// Override the mission's output sample rate, Hz.
    pub sample_rate_hz: Option<f64>,
    /// Record samples at all (a benchmark turns this off).
    pub record_samples: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self { physics_dt_s: None, sample_rate_hz: None, record_samples: true }
    }
}

/// The vehicles of a mission, at their initial states, flying the mission's autopilot
/// (`[vehicles] autopilot`), each in its own stream of the mission's wind and sensor noise (by
/// index: adding a vehicle does not change the others').
pub fn vehicles_for(mission: &Mission) -> Vec<Vehicle> {
    mission
        .vehicles
        .iter()
        .enumerate()
        .map(|(i, v)| {
            Vehicle::new(mission.airframe, mission.profile, mission.attitude_gains, v.initial_state, mission.ground)
                .with_stack(mission.autopilot)
                .with_wind(Wind::new(mission.wind, i))
                .with_sensors(Sensors::new(mission.sensor_noise, i))
        })
        .collect()
}

/// The control core of a mission: its position law's gains kept inside the stability margin of
/// the autopilot it flies ([`InnerLoopModel::position_gains`]), the reference's own body rates
/// carried for a real autopilot's lead, and the mission's integral action. For quadform's own
/// vehicle this is the mission's law exactly.
pub fn controller_for(mission: &Mission) -> FormationController {
    let model = mission.inner_loop_model();
    let control_dt = 1.0 / mission.control_rate_hz;
    let controller = FormationController::new(
        mission.formation_spec(),
        model.position_gains(mission.position_gains, control_dt, 0.0),
        mission.vehicle_models(),
        mission.airframe.gravity_mps2,
    )
    .with_integral(mission.integral_gain, control_dt)
    .with_thrust_error_fade(control_dt);
    // A torque-limited vehicle's feedback turns its thrust no further from the formation's
    // nominal than its attitude can take back within the position loop's delay margin
    // (docs/saturation.md §7): on sparse topologies, or everywhere if the mission asks.
    let bounded = match mission.feedback_turn_bound {
        FeedbackTurnBound::Sparse => mission.topology != crate::control::Topology::Complete,
        FeedbackTurnBound::Always => true,
        FeedbackTurnBound::Off => false,
    };
    let controller = match mission.angular_accel_max_radps2() {
        Some(alpha) if bounded => controller.with_turn_limited_feedback(alpha),
        _ => controller,
    };
    let controller = match mission.limits.min_separation_m {
        Some(d) => controller.with_separation(crate::control::SeparationConfig {
            anchor_leader: mission.limits.separation_anchor_leader,
            // The barrier's vehicle model: how fast a tilted vehicle turns its thrust to brake.
            turn_accel_radps2: separation_turn_accel(mission),
            // The vertical tie-break opens jams of held vehicles; not with the anchor, whose
            // lossy-link figures were measured with level corrections (as for the model).
            vertical_tie_break: if mission.limits.separation_anchor_leader {
                0.0
            } else {
                crate::control::separation::DEFAULT_VERTICAL_TIE_BREAK
            },
            vertical_after_ticks: crate::control::separation::vertical_after_ticks(mission.control_rate_hz),
            ground_z_m: mission.ground.map(|g| g.z_m),
            ..crate::control::SeparationConfig::new(d)
        }),
        None => controller,
    };
    // PX4's take-off tilt limit for every vehicle near the ground (docs/separation.md, "The
    // take-off tilt limit"); a mission with no ground has no take-off.
    let controller = match mission.ground {
        Some(g) => controller.with_takeoff_tilt(g.z_m),
        None => controller,
    };
    if mission.autopilot == FlightStack::Quadform {
        controller
    } else {
        controller.with_reference_rates()
    }
}

/// The turn rate the separation filter's vehicle model counts on: the vehicle's torque over its
/// inertia (∞, no model, for a vehicle without a torque limit). Not with
/// `separation_anchor_leader` (paper-udp's tight circle over a lossy link): there a longer lag
/// made the filter fire on more of the circle's ticks and shook the formation
/// (docs/separation.md, "Over a lossy link"), and its flights were not re-measured with the
/// model, so its filter is left as it was.
fn separation_turn_accel(mission: &Mission) -> f64 {
    if mission.limits.separation_anchor_leader {
        return f64::INFINITY;
    }
    mission.angular_accel_max_radps2().unwrap_or(f64::INFINITY)
}

/// One [`VehicleAdapter`] per vehicle, as `quadform fly` builds them for this mission's
/// autopilot: PX4's hover throttle measured in flight from its `MPC_THR_HOVER` default (0.5, a
/// tuning value), ArduPilot's `MOT_THST_HOVER` (which ArduCopter learns: the vehicle's own).
pub fn adapters_for(mission: &Mission, vehicles: &[Vehicle]) -> Vec<VehicleAdapter> {
    let model = mission.inner_loop_model();
    let weight = mission.airframe.weight_n();
    vehicles
        .iter()
        .map(|v| {
            let hover = match mission.autopilot {
                FlightStack::Px4 => HoverSource::Measured(HoverThrustEstimator::new(PX4_MPC_THR_HOVER_DEFAULT)),
                _ => HoverSource::Parameter(v.hover_throttle().unwrap_or(PX4_MPC_THR_HOVER_DEFAULT)),
            };
            VehicleAdapter::new(model, mission.setpoint_mode, weight, hover)
        })
        .collect()
}

/// One telemetry filter per vehicle when the mission asks for it (`[control] telemetry_*`), as
/// `quadform fly` and `agent` run them; `None` per vehicle otherwise (the reports flown as they
/// come, the paper's law exactly).
pub fn filters_for(mission: &Mission) -> Vec<Option<StateFilter>> {
    let dt_s = 1.0 / mission.control_rate_hz;
    mission.vehicles.iter().map(|_| mission.telemetry_filter.as_ref().and_then(|c| StateFilter::new(c, dt_s))).collect()
}

/// PX4's default `MPC_THR_HOVER`.
pub const PX4_MPC_THR_HOVER_DEFAULT: f64 = 0.5;

/// Hand a PX4 or ArduPilot vehicle the tick's command the way `quadform fly` would: shaped by
/// its adapter, as the very `SET_ATTITUDE_TARGET` the commander would send (f32 fields,
/// type_mask), through the vehicle's own rules for that message. An ArduPilot vehicle reads
/// thrust as thrust (`GUID_OPTIONS` bit 3, which `fly` writes).
fn command_as_over_mavlink(v: &mut Vehicle, adapter: &mut VehicleAdapter, t_s: f64, c: &VehicleCommand) {
    if let quadform_sim::stack::InnerLoop::ArduPilot(l) = &mut v.inner {
        l.gains.guid_options |= quadform_sim::stack::ardupilot::GUID_OPTIONS_THRUST_AS_THRUST;
    }
    let reported = v.reported_state();
    adapter.observe(t_s, &reported, !v.on_ground);
    let Some(adapted) = adapter.command(t_s, &c.setpoint, &c.reference_body_rate_radps, &reported.attitude) else {
        return;
    };
    let scale = ThrustScale { weight_n: adapter.weight_n, hover_throttle: adapter.hover.hover_throttle() };
    let Some(message) = shaped_attitude_target(&adapted.shaped, &scale, 1, 0) else { return };
    let target = attitude_target_of(&message);
    if target.validate().is_err() {
        return;
    }
    if let TargetEffect::Track(command) = v.command_from_target(&target, scale.hover_throttle) {
        v.command_inner(command);
    }
}

/// ArduCopter's take-off before the formation, as `quadform fly` flies it
/// ([`crate::commander::stages::takeoff`]): each vehicle's own ArduCopter, in GUIDED, armed,
/// climbs on MAV_CMD_NAV_TAKEOFF to its slot's height, and the formation starts (mission time
/// 0) at the control tick on which every vehicle reports it has climbed. A PX4 or quadform
/// vehicle takes off in the formation's own setpoints, so nothing happens for them; neither for
/// vehicles that do not all start on the ground (ArduCopter takes off only from the ground).
/// The climb is not recorded: trajectory.csv starts at the formation, as `fly`'s does.
fn take_off_in_guided(mission: &Mission, vehicles: &mut [Vehicle], dt_s: f64, steps_per_tick: usize) {
    use crate::commander::stages::takeoff::{climbed, takeoff_height_m, TAKEOFF_TIMEOUT_S};
    use autopilot::{ardupilot::number::GUIDED, modes::mode_flag::CUSTOM_MODE_ENABLED, CommandOutcome};
    if mission.autopilot != FlightStack::ArduPilot || vehicles.iter().any(|v| !v.on_ground) {
        return;
    }
    let (a, p, g) = (&mission.airframe, &mission.profile, mission.attitude_gains);
    let mut autopilots: Vec<Autopilot> =
        vehicles.iter().map(|_| Autopilot::for_stack(FlightStack::ArduPilot, a, p, g)).collect();
    let mut climbs = Vec::with_capacity(vehicles.len());
    for (i, (ap, v)) in autopilots.iter_mut().zip(vehicles.iter_mut()).enumerate() {
        ap.update(0.0, v);
        let height_m = takeoff_height_m(mission, i);
        let accepted = [
            ap.command_set_custom_mode(0.0, CUSTOM_MODE_ENABLED, GUIDED, v),
            ap.command_arm(0.0, true, false, v),
            ap.command_takeoff(0.0, Some(height_m), v),
        ];
        if accepted.iter().any(|r| *r != CommandOutcome::Accepted) {
            return;
        }
        climbs.push((v.reported_state().position_m.z, height_m));
    }
    let mut t_s = 0.0;
    while t_s < TAKEOFF_TIMEOUT_S {
        let up =
            vehicles.iter().zip(&climbs).all(|(v, &(from_z, h))| climbed(from_z, v.reported_state().position_m.z, h));
        if up {
            return;
        }
        for _ in 0..steps_per_tick {
            for (ap, v) in autopilots.iter_mut().zip(vehicles.iter_mut()) {
                ap.update(t_s, v);
                v.step(dt_s);
            }
            t_s += dt_s;
        }
    }
}

/// Fly `mission` in lockstep. `progress` is called with the fraction done, about a hundred
/// times over the run.
pub fn run(mission: &Mission, options: RunOptions, progress: &mut dyn FnMut(f64)) -> RunResult {
    let dt = options.physics_dt_s.unwrap_or(mission.physics_dt_s);
    let control_dt = 1.0 / mission.control_rate_hz;
    let steps_per_tick = ((control_dt / dt).round() as usize).max(1);
    let ticks = (mission.duration_s / control_dt).round() as usize;
    let sample_rate = options.sample_rate_hz.unwrap_or(mission.sample_rate_hz);
    let steps_per_sample = ((1.0 / (sample_rate * dt)).round() as usize).max(1);
    let n = mission.vehicle_count();
    let mut offsets: Vec<Vector3<f64>> = mission.vehicles.iter().map(|v| v.offset_m).collect();
    let turning = mission.formation_frame != crate::control::FormationFrame::Fixed;
    let timed = !mission.timeline.phases.is_empty();
    let mut timeline = TimelineRunner::new(&mission.timeline, &offsets);
    let mut flown = vec![Offset::default(); n];

    let mut vehicles = vehicles_for(mission);
    take_off_in_guided(mission, &mut vehicles, dt, steps_per_tick);
    let mut controller = controller_for(mission).with_parallel_from(PARALLEL_TICK_FROM);
    let quadform_stack = mission.autopilot == FlightStack::Quadform;
    let mut adapters = adapters_for(mission, &vehicles);
    let mut states: Vec<RigidBodyState> = vehicles.iter().map(|v| v.state).collect();
    let mut positions: Vec<Vector3<f64>> = states.iter().map(|s| s.position_m).collect();
    let mut references: Vec<Vector3<f64>> = positions.clone();
    let mut peaks = vec![Peaks::new(); n];
    let total_steps = ticks * steps_per_tick;
    let mut samples =
        Vec::with_capacity(if options.record_samples { n * (total_steps / steps_per_sample + 1) } else { 0 });
    let mut tick_metrics = Vec::with_capacity(ticks + 1);
    let progress_every = (ticks / 100).max(1);

    let record = |samples: &mut Vec<Sample>, t: f64, vehicles: &[Vehicle], refs: &[Vector3<f64>]| {
        for (i, v) in vehicles.iter().enumerate() {
            samples.push(Sample {
                t_s: t,
                index: i,
                state: v.state,
                thrust_n: v.wrench.thrust_n,
                reference_m: refs[i],
            });
        }
    };

    let mut filters = filters_for(mission);
    let mut last_accel = vec![Vector3::zeros(); n];
    let mut step = 0usize;
    let mut until_sample = steps_per_sample;
    let mut until_progress = progress_every;
    let mut diverged = None;
    let mut closest = None;
    let mut separation = vec![SeparationActivity::default(); if controller.separation().is_some() { n } else { 0 }];
    let mut sample_steps: Vec<usize> = Vec::with_capacity(steps_per_tick);
    let mut tick_samples: Vec<Option<Sample>> = Vec::new();
    for tick in 0..ticks {
        let t = tick as f64 * control_dt;
        // The controller sees what the vehicles report; the error is measured on the truth.
        gather_states(&vehicles, &mut states, &mut positions);
        for ((s, f), a) in states.iter_mut().zip(filters.iter_mut()).zip(&last_accel) {
            if let Some(f) = f {
                *s = f.update(s, a);
            }
        }

        let leader_ref = if timed { timeline.reference(t, &mission.trajectory) } else { mission.trajectory.sample(t) };
        if timed {
            timeline.offsets(t, &mut flown);
            controller.set_offsets(&flown);
            for (o, f) in offsets.iter_mut().zip(&flown) {
                *o = f.position_m;
            }
        }
        controller.tick(&states, &leader_ref, mission.yaw_rad);
        for (activity, &k) in separation.iter_mut().zip(controller.separating_ticks()) {
            activity.observe(t, control_dt, k);
        }
        let commands = controller.commands();
        for (c, a) in commands.iter().zip(last_accel.iter_mut()) {
            a.clone_from(&c.accel_cmd_mps2);
        }
        command_vehicles(&mut vehicles, commands, &mut references, &mut adapters, quadform_stack, t);
        // A turning formation is judged against the slots flown now.
        if turning {
            for (o, flown) in offsets.iter_mut().zip(controller.offsets()) {
                *o = flown.position_m;
            }
        }
        if tick == 0 && options.record_samples {
            record(&mut samples, 0.0, &vehicles, &references);
        }
        // The physics of the tick: which of its steps end on a sample (counted as before, one
        // countdown), then every vehicle its steps, on the pool's threads, each alone; beside
        // it, the tick's figures on the true positions at its start (a copy: the same numbers
        // whenever they are computed).
        sample_steps.clear();
        for k in 1..=steps_per_tick {
            until_sample -= 1;
            if until_sample == 0 {
                until_sample = steps_per_sample;
                if options.record_samples {
                    sample_steps.push(k);
                }
            }
        }
        let per_vehicle = sample_steps.len().max(1);
        tick_samples.resize(n * per_vehicle, None);
        let figures = || {
            let (err, lead) = formation_errors(&positions, &offsets, mission.leader);
            (err, lead, ClosestApproach::update(closest, t, &positions))
        };
        let mut physics = || {
            step_vehicles(
                &mut vehicles,
                &mut peaks,
                &mut tick_samples,
                &sample_steps,
                &references,
                step,
                dt,
                steps_per_tick,
            )
        };
        let ((err, lead, now_closest), ()) =
            if n < 2 * VEHICLES_PER_TASK { (figures(), physics()) } else { rayon::join(figures, physics) };
        tick_metrics.push(TickMetrics { t_s: t, formation_error_m: err, centroid_to_leader_m: lead });
        closest = now_closest;
        if timed {
            timeline.observe(t, err, &leader_ref);
        }
        for m in 0..sample_steps.len() {
            samples.extend((0..n).filter_map(|i| tick_samples[i * per_vehicle + m].take()));
        }
        step += steps_per_tick;
        until_progress -= 1;
        if until_progress == 0 {
            until_progress = progress_every;
            progress(tick as f64 / ticks as f64);
        }
        if let Some(i) = first_diverged(&vehicles) {
            diverged = Some((i, step as f64 * dt));
            break;
        }
        if timeline.landed() {
            break; // a land phase: the mission ends here (lockstep does not fly the descent)
        }
    }
    for pk in &mut peaks {
        pk.tilt_rad = pk.min_cos_tilt.clamp(-1.0, 1.0).acos();
    }
    let final_states: Vec<RigidBodyState> = vehicles.iter().map(|v| v.state).collect();
    for (p, s) in positions.iter_mut().zip(&final_states) {
        *p = s.position_m;
    }
    if turning {
        controller.offset_positions_for(&mission.trajectory.sample(step as f64 * dt), &mut offsets);
    }
    let (err, lead) = formation_errors(&positions, &offsets, mission.leader);
    tick_metrics.push(TickMetrics { t_s: step as f64 * dt, formation_error_m: err, centroid_to_leader_m: lead });
    closest = ClosestApproach::update(closest, step as f64 * dt, &positions);
    progress(1.0);
    let timeline_events = timeline.events().to_vec();
    RunResult {
        samples,
        ticks: tick_metrics,
        peaks,
        vehicle_steps: (n * step) as u64,
        final_states,
        diverged,
        timeline_events,
        closest,
        separation,
        off_reference_m: {
            // Off its own reference, or off its slot in the formation the others fly (the
            // formation error's term): a ring whose centre estimates never agreed tracks every
            // reference to centimetres and is still not formed (shape-ring `id` seed 927).
            let c = crate::metrics::formation_centroid(&positions, &offsets);
            (0..n)
                .map(|i| {
                    let own = (positions[i] - references[i]).norm();
                    let slot = if i == mission.leader { 0.0 } else { (positions[i] - c - offsets[i]).norm() };
                    crate::metrics::max_nan(own, slot)
                })
                .collect()
        },
    }
}

/// From this many vehicles on, the control tick's per-vehicle steps run on the pool too
/// ([`FormationController::with_parallel_from`]; the same commands bit for bit).
pub const PARALLEL_TICK_FROM: usize = 512;

/// Vehicles per rayon task in [`step_vehicles`]: below twice this the vehicles step on the
/// calling thread (a small formation's tick is too short to share).
const VEHICLES_PER_TASK: usize = 64;

/// Each vehicle's reported state (what the controller sees) and true position (what the
/// figures are judged on), on the pool's threads for a big formation: each vehicle's own.
fn gather_states(vehicles: &[Vehicle], states: &mut [RigidBodyState], positions: &mut [Vector3<f64>]) {
    use rayon::prelude::*;
    let one = |(v, (s, p)): (&Vehicle, (&mut RigidBodyState, &mut Vector3<f64>))| {
        *s = v.reported_state();
        *p = v.state.position_m;
    };
    if vehicles.len() < 2 * VEHICLES_PER_TASK {
        vehicles.iter().zip(states.iter_mut().zip(positions.iter_mut())).for_each(one);
    } else {
        vehicles
            .par_iter()
            .zip(states.par_iter_mut().zip(positions.par_iter_mut()))
            .with_min_len(4 * VEHICLES_PER_TASK)
            .for_each(one);
    }
}

/// Hand each vehicle its command (through its stack's MAVLink rules unless it flies
/// quadform's) and note the reference it tracks; on the pool's threads for a big formation,
/// each vehicle (and its adapter) its own.
fn command_vehicles(
    vehicles: &mut [Vehicle],
    commands: &[VehicleCommand],
    references: &mut [Vector3<f64>],
    adapters: &mut [VehicleAdapter],
    quadform_stack: bool,
    t_s: f64,
) {
    use rayon::prelude::*;
    let one = |((v, c), (r, a)): ((&mut Vehicle, &VehicleCommand), (&mut Vector3<f64>, &mut VehicleAdapter))| {
        if quadform_stack {
            v.command(c.setpoint);
        } else {
            command_as_over_mavlink(v, a, t_s, c);
        }
        *r = c.reference_position_m;
    };
    if vehicles.len() < 2 * VEHICLES_PER_TASK {
        vehicles.iter_mut().zip(commands).zip(references.iter_mut().zip(adapters.iter_mut())).for_each(one);
    } else {
        vehicles
            .par_iter_mut()
            .zip(commands.par_iter())
            .zip(references.par_iter_mut().zip(adapters.par_iter_mut()))
            .with_min_len(VEHICLES_PER_TASK)
            .for_each(one);
    }
}

/// The first vehicle (by index) whose state is no longer finite.
fn first_diverged(vehicles: &[Vehicle]) -> Option<usize> {
    use rayon::prelude::*;
    if vehicles.len() < 2 * VEHICLES_PER_TASK {
        vehicles.iter().position(|v| !v.state.is_finite())
    } else {
        vehicles.par_iter().with_min_len(4 * VEHICLES_PER_TASK).position_first(|v| !v.state.is_finite())
    }
}

/// One tick's physics: every vehicle steps `steps_per_tick` times (its peaks kept), and at the
/// tick's steps in `sample_steps` (1-based) writes its sample into its own
/// `tick_samples[i * max(1, sample_steps.len()) + m]`. The first step of the tick is run
/// step `first_step + 1`. Each vehicle's arithmetic is its own and the same whoever runs it, so
/// the result does not depend on the number of threads, bit for bit; the threads are the
/// current rayon pool's (`simulate --jobs`).
#[allow(clippy::too_many_arguments)]
fn step_vehicles(
    vehicles: &mut [Vehicle],
    peaks: &mut [Peaks],
    tick_samples: &mut [Option<Sample>],
    sample_steps: &[usize],
    references: &[Vector3<f64>],
    first_step: usize,
    dt: f64,
    steps_per_tick: usize,
) {
    use rayon::prelude::*;
    let per_vehicle = sample_steps.len().max(1);
    let one = |i: usize, v: &mut Vehicle, pk: &mut Peaks, out: &mut [Option<Sample>]| {
        let mut next = 0;
        for k in 1..=steps_per_tick {
            v.step(dt);
            pk.thrust_n = pk.thrust_n.max(v.wrench.thrust_n);
            // cos(tilt) is the body z axis's world z component; acos once, at the end.
            pk.min_cos_tilt = pk.min_cos_tilt.min(quadform_sim::frame::body_z_in_world(&v.state.attitude).z);
            pk.body_rate_radps = pk.body_rate_radps.sup(&v.state.body_rate_radps.abs());
            pk.torque_nm = pk.torque_nm.sup(&v.wrench.torque_nm.abs());
            if sample_steps.get(next) == Some(&k) {
                out[next] = Some(Sample {
                    t_s: (first_step + k) as f64 * dt,
                    index: i,
                    state: v.state,
                    thrust_n: v.wrench.thrust_n,
                    reference_m: references[i],
                });
                next += 1;
            }
        }
    };
    if vehicles.len() < 2 * VEHICLES_PER_TASK {
        for (i, ((v, pk), out)) in
            vehicles.iter_mut().zip(peaks.iter_mut()).zip(tick_samples.chunks_mut(per_vehicle)).enumerate()
        {
            one(i, v, pk, out);
        }
    } else {
        vehicles
            .par_iter_mut()
            .zip(peaks.par_iter_mut())
            .zip(tick_samples.par_chunks_mut(per_vehicle))
            .enumerate()
            .with_min_len(VEHICLES_PER_TASK)
            .for_each(|(i, ((v, pk), out))| one(i, v, pk, out));
    }
}

/// The closest approach over recorded samples (rows of one time together, in time order, as
/// trajectory.csv holds them; a time may lack a vehicle): what a flight's record gives.
pub fn closest_in_samples(samples: &[Sample]) -> Option<ClosestApproach> {
    let mut best: Option<ClosestApproach> = None;
    let mut positions = Vec::new();
    let mut indices = Vec::new();
    for rows in samples.chunk_by(|a, b| a.t_s == b.t_s) {
        positions.clear();
        indices.clear();
        positions.extend(rows.iter().map(|s| s.state.position_m));
        indices.extend(rows.iter().map(|s| s.index));
        let at = ClosestApproach::update(None, rows[0].t_s, &positions)
            .map(|c| ClosestApproach { pair: (indices[c.pair.0], indices[c.pair.1]), ..c });
        best = match (best, at) {
            (Some(b), Some(a)) if a.distance_m >= b.distance_m => Some(b),
            (b, None) => b,
            (_, a) => a,
        };
    }
    best
}

impl RunResult {
    /// The formation figures at the tick nearest `t_s` (NaN when there are none: a flight
    /// that never reached its formation phase).
    pub fn at(&self, t_s: f64) -> TickMetrics {
        self.ticks
            .iter()
            .min_by(|a, b| (a.t_s - t_s).abs().total_cmp(&(b.t_s - t_s).abs()))
            .copied()
            .unwrap_or(TickMetrics { t_s, formation_error_m: f64::NAN, centroid_to_leader_m: f64::NAN })
    }

    /// The largest follower formation error from `t_s` to the end, m (NaN if it diverged).
    pub fn max_error_since(&self, t_s: f64) -> f64 {
        self.ticks.iter().filter(|m| m.t_s >= t_s - 1e-9).map(|m| m.formation_error_m).fold(0.0, max_nan)
    }

    /// The first time after which the formation error stays at or below `threshold_m`.
    pub fn settling_time(&self, threshold_m: f64) -> Option<f64> {
        if self.diverged.is_some() {
            return None;
        }
        let last_above =
            self.ticks.iter().rposition(|m| m.formation_error_m.is_nan() || m.formation_error_m > threshold_m);
        match last_above {
            None => Some(0.0),
            Some(i) if i + 1 < self.ticks.len() => Some(self.ticks[i + 1].t_s),
            Some(_) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// paper-udp.toml's hover (50 Hz) through paper-windy's white sensor noise: the telemetry
    /// filter (`[control] telemetry_*`) takes most of the noise out of the formation.
    #[test]
    fn the_telemetry_filter_steadies_a_noisy_formation() {
        let text = include_str!("../mission/paper-udp.toml").replace("duration_s = 32.0", "duration_s = 8.0");
        let noisy = format!("{text}\n[sensors]\nposition_noise_m = 0.02\nvelocity_noise_mps = 0.05\nattitude_noise_deg = 0.5\nseed = 7\n");
        let filtered = noisy.replace(
            "centre_feedforward = \"leader\"",
            "centre_feedforward = \"leader\"\ntelemetry_position_noise_m = 0.02\ntelemetry_velocity_noise_mps = 0.05",
        );
        let hover_p95 = |text: &str| {
            let m = Mission::parse(text, "m.toml").unwrap_or_else(|e| panic!("{e}"));
            let r = run(&m, RunOptions { record_samples: false, ..RunOptions::default() }, &mut |_| {});
            let mut e: Vec<f64> = r.ticks.iter().filter(|t| t.t_s >= 4.0).map(|t| t.formation_error_m).collect();
            e.sort_by(f64::total_cmp);
            e[(e.len() * 95 / 100).min(e.len() - 1)]
        };
        let (raw, smooth) = (hover_p95(&noisy), hover_p95(&filtered));
        assert!(smooth < 0.5 * raw && smooth < 0.03, "hover p95 {raw} m raw, {smooth} m filtered");
    }

    /// paper-udp.toml in a 3 m/s wind with 1 m/s gusts (seed 7), 50 Hz: after the form-up the
    /// hover before the circle (4–8 s) holds within 1.5 cm p95. With the thrust-error fade from
    /// 15° a follower sat 2.5 s in the small-signal pitch trap, 3 cm from its slot (3.18 cm p95;
    /// 0.80 cm from 5°, docs/saturation.md section 4), and its integral wound up on it.
    #[test]
    fn a_windy_hover_after_the_form_up_holds_its_slots() {
        let text = include_str!("../mission/paper-udp.toml").replace("duration_s = 32.0", "duration_s = 8.0");
        let windy =
            format!("{text}\n[world]\nwind_mps = [3.0, 0.0, 0.0]\ngust_std_mps = 1.0\ngust_time_s = 2.0\nseed = 7\n");
        let m = Mission::parse(&windy, "m.toml").unwrap_or_else(|e| panic!("{e}"));
        let r = run(&m, RunOptions { record_samples: false, ..RunOptions::default() }, &mut |_| {});
        let mut e: Vec<f64> =
            r.ticks.iter().filter(|t| (4.0..8.0).contains(&t.t_s)).map(|t| t.formation_error_m).collect();
        e.sort_by(f64::total_cmp);
        let p95 = e[(e.len() * 95).div_ceil(100) - 1];
        assert!(p95 < 0.015, "windy hover p95 {p95} m");
        let peak = r.peaks.iter().map(|p| p.tilt_rad).fold(0.0, f64::max);
        assert!(peak < 60f64.to_radians(), "peak tilt {} deg", peak.to_degrees());
    }

    /// paper-realistic.toml hovering, with position gains soft enough for a real autopilot's
    /// attitude loop (k1 = k2 = 2; the paper's 10 assume quadform's), on each stack: the
    /// setpoints reach PX4 and ArduPilot vehicles through their wire rules and the formation
    /// settles (docs/autopilots.md).
    #[test]
    fn px4_and_ardupilot_vehicles_fly_a_lockstep_formation() {
        let text = include_str!("../mission/paper-realistic.toml");
        let (head, rest) = text.split_once("[leader_trajectory]").unwrap_or((text, ""));
        let vehicles = rest.find("[[vehicle]]").map_or("", |i| &rest[i..]);
        let hover = "[leader_trajectory]\nkind = \"hover\"\nposition_m = [0.0, 0.0, 5.0]\n\n";
        let base = format!("{head}{hover}{vehicles}").replace("k1 = 10.0", "k1 = 2.0").replace("k2 = 10.0", "k2 = 2.0");
        for stack in ["px4", "ardupilot"] {
            let m = Mission::parse(&format!("{base}\n[vehicles]\nautopilot = \"{stack}\"\n"), "m.toml")
                .unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(m.autopilot.name(), stack);
            let r = run(&m, RunOptions { record_samples: false, ..RunOptions::default() }, &mut |_| {});
            assert!(r.diverged.is_none(), "{stack}");
            let end = r.ticks.last().map_or(f64::INFINITY, |t| t.formation_error_m);
            assert!(end < 0.01, "{stack}: formation error {end} m at the end");
        }
    }

    /// 600 vehicles on a ring (a sparse topology with the solved feed-forward, the tightest
    /// coupling), in gusts (each vehicle's own random stream, drawn as it steps) and sensor
    /// noise, taking off from the ground: stepped on one thread and on four, the run is the
    /// same bit for bit (trajectory.csv's bytes, every state's bits, every tick's figures).
    #[test]
    fn a_run_is_the_same_on_one_thread_and_on_several() {
        let text = include_str!("../mission/shape-wedge.toml");
        let (head, _) = text.split_once("[formation]").unwrap_or((text, ""));
        let head = head.replace("duration_s = 24.0", "duration_s = 2.0");
        let text = format!(
            "{head}[formation]\nleader = 300\ntopology = \"ring\"\nshape = \"grid\"\nspacing_m = 2.0\n\n\
             [leader_trajectory]\nkind = \"hover\"\nposition_m = [0.0, 0.0, -3.0]\n\n[ground]\nz_m = 0.0\n\n\
             [vehicles]\ncount = 600\nstart = \"shape\"\n\n\
             [world]\nwind_mps = [1.0, 0.5, 0.0]\ngust_std_mps = 0.5\ngust_time_s = 1.0\nseed = 3\n\n\
             [sensors]\nposition_noise_m = 0.01\nseed = 5\n"
        )
        .replace("physics_dt_s = 0.001", "physics_dt_s = 0.002")
        .replace("k4 = 30.0", "k4 = 16.0");
        let m = Mission::parse(&text, "m.toml").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((m.vehicle_count(), m.network_count()), (600, 3));
        let on = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap_or_else(|e| panic!("{e}"));
            let r = pool
                .install(|| run(&m, RunOptions { sample_rate_hz: Some(10.0), ..RunOptions::default() }, &mut |_| {}));
            let mut csv = Vec::new();
            crate::record::csv::write(&mut csv, &r.samples, &m.vehicles).unwrap_or_else(|e| panic!("{e}"));
            (r, csv)
        };
        let ((one, one_csv), (four, four_csv)) = (on(1), on(4));
        assert!(one.diverged.is_none() && one.samples.len() == 600 * 21, "{} samples", one.samples.len());
        assert!(one_csv == four_csv, "trajectory.csv differs between one thread and four");
        let bits = |r: &RunResult| -> Vec<u64> {
            let states = r.final_states.iter().flat_map(|s| {
                let q = s.attitude.into_inner();
                [s.position_m, s.velocity_mps, s.body_rate_radps]
                    .into_iter()
                    .flat_map(|v| [v.x, v.y, v.z])
                    .chain([q.w, q.i, q.j, q.k])
            });
            let ticks = r.ticks.iter().flat_map(|t| [t.formation_error_m, t.centroid_to_leader_m]);
            let peaks = r.peaks.iter().flat_map(|p| [p.thrust_n, p.tilt_rad]);
            states.chain(ticks).chain(peaks).map(f64::to_bits).collect()
        };
        assert!(bits(&one) == bits(&four), "the states, figures or peaks differ between one thread and four");
        let header =
            String::from_utf8_lossy(&one_csv[..one_csv.iter().position(|&b| b == b'\n').unwrap_or(0)]).to_string();
        assert_eq!(header, crate::record::csv::HEADER_NETWORKS);
        assert!(
            String::from_utf8_lossy(&one_csv).contains("\n0.0000,256,1,1,"),
            "vehicle 256 is system 1 of network 1"
        );
    }
}
