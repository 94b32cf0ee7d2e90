//! `quadform check`: what a valid mission will do, before anything flies.
//!
//! Two halves, both pure. [`Report::new`] reads the mission alone: the vehicles, the
//! formation's slots, the topology, the leader's path sampled over the whole mission, the
//! timing and the profile. [`QuickRun::new`] reads a lockstep run of it (the command runs it:
//! the clock decides how much of the mission fits the time budget, see [`plan`]) for the
//! predicted peaks, the limits, the closest approach and any divergence. The command only
//! runs, times and prints; the text and the JSON are built here so that tests can read them.

use std::fmt::Write as _;

use nalgebra::Vector3;
use serde::Serialize;

use crate::control::Topology;
use crate::lockstep::RunResult;
use crate::metrics::min_pairwise_distance;
use crate::mission::{Mission, MissionError};
use crate::record::summary::Summary;
use crate::trajectory::Trajectory;

mod limits;
pub use limits::{FenceReport, LimitsReport};

/// Most points the leader's path is sampled at.
const MAX_PATH_SAMPLES: usize = 20_000;
/// Most rows (vehicles × times) the quick run records for the closest approach.
const MAX_RUN_SAMPLES: f64 = 200_000.0;

/// An axis-aligned box, m (NED).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct BoundingBox {
    pub min_m: [f64; 3],
    pub max_m: [f64; 3],
}

impl BoundingBox {
    /// The box around `points` (all zeros when there are none).
    pub fn around<'a>(points: impl IntoIterator<Item = &'a Vector3<f64>>) -> Self {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for p in points {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        if lo.x > hi.x {
            return Self { min_m: [0.0; 3], max_m: [0.0; 3] };
        }
        Self { min_m: lo.into(), max_m: hi.into() }
    }

    fn text(&self) -> String {
        let axis = |k: usize| format!("{:.2}…{:.2}", self.min_m[k], self.max_m[k]);
        format!("x {}, y {}, z {} m", axis(0), axis(1), axis(2))
    }
}

/// The formation's slots.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SlotReport {
    /// Around every offset `δ_i`.
    pub offsets: BoundingBox,
    /// Smallest distance between two slots, m.
    pub min_slot_distance_m: f64,
}

/// Who hears whom.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TopologyReport {
    /// `"complete"` or `"edges"`.
    pub kind: String,
    /// Directed links (`to` hears `from`); a complete topology of n has n(n − 1).
    pub edges: usize,
    /// Every follower hears the leader through some chain.
    pub all_reachable: bool,
    /// The followers that do not (ids).
    pub unreachable: Vec<u32>,
    /// The longest of the shortest chains from the leader to a follower, links.
    pub max_hops: usize,
}

/// The leader's path over the whole mission, sampled.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrajectoryReport {
    /// The trajectory's kind, as the mission spells it (`"circle"`, `"fixed"`, …).
    pub kind: String,
    pub extent: BoundingBox,
    pub peak_speed_mps: f64,
    pub peak_accel_mps2: f64,
    /// How many points the figures above come from.
    pub samples: usize,
}

/// The vehicle's limits (`None`: unlimited).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ProfileReport {
    /// `"ideal"` or `"realistic"`.
    pub kind: String,
    pub thrust_max_n: Option<f64>,
    pub thrust_to_weight: Option<f64>,
    pub tilt_max_deg: Option<f64>,
}

/// `[world]` and `[sensors]`: the wind and the sensor noise (absent when calm and exact).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DisturbanceReport {
    /// The steady wind, m/s, NED.
    pub wind_mps: [f64; 3],
    pub gust_std_mps: f64,
    pub gust_time_s: f64,
    pub wind_seed: u64,
    pub position_noise_m: f64,
    pub velocity_noise_mps: f64,
    pub attitude_noise_deg: f64,
    pub noise_seed: u64,
}

impl DisturbanceReport {
    fn new(mission: &Mission) -> Option<Self> {
        let (w, n) = (&mission.wind, &mission.sensor_noise);
        (!w.is_calm() || !n.is_exact()).then(|| Self {
            wind_mps: [w.steady_mps.x, w.steady_mps.y, w.steady_mps.z],
            gust_std_mps: w.gust_std_mps,
            gust_time_s: w.gust_time_s,
            wind_seed: w.seed,
            position_noise_m: n.position_m,
            velocity_noise_mps: n.velocity_mps,
            attitude_noise_deg: n.attitude_rad.to_degrees(),
            noise_seed: n.seed,
        })
    }

    fn text(&self) -> String {
        let [x, y, z] = self.wind_mps;
        let speed = (x * x + y * y + z * z).sqrt();
        let wind = if speed == 0.0 && self.gust_std_mps == 0.0 {
            "calm".to_string()
        } else {
            let gusts = if self.gust_std_mps > 0.0 {
                format!(", gusts σ {:.2} m/s, τ {} s", self.gust_std_mps, short(self.gust_time_s))
            } else {
                String::new()
            };
            format!(
                "wind {speed:.2} m/s ({}, {}, {} NED){gusts}, seed {}",
                short(x),
                short(y),
                short(z),
                self.wind_seed
            )
        };
        let noise = if self.position_noise_m == 0.0 && self.velocity_noise_mps == 0.0 && self.attitude_noise_deg == 0.0
        {
            "exact sensors".to_string()
        } else {
            format!(
                "sensor noise {} m, {} m/s, {}° (σ per axis), seed {}",
                short(self.position_noise_m),
                short(self.velocity_noise_mps),
                short(self.attitude_noise_deg),
                self.noise_seed
            )
        };
        format!("  world       {wind}; {noise}\n")
    }
}

/// The autopilot the mission assumes its vehicles run, and what `fly` will ask of it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AutopilotReport {
    /// `[vehicles] autopilot`: "quadform", "px4" or "ardupilot".
    pub stack: String,
    /// The dialect `fly` speaks to it: "PX4" or "ArduPilot".
    pub dialect: String,
    /// The mode the setpoints fly in: "OFFBOARD" or "GUIDED".
    pub offboard_mode: String,
    /// How the vehicles leave the ground: "offboard" (the formation's setpoints) or
    /// "NAV_TAKEOFF" (ArduCopter, in GUIDED, before any setpoint).
    pub takeoff: String,
    /// The parameters `fly` reads or writes, by name.
    pub parameters: Vec<String>,
    /// Whether the hover throttle the vehicle reports is measured (ArduCopter) or a tuning value.
    pub hover_throttle_measured: bool,
    /// The position gains the control core flies on this autopilot, `[k1, k2]` (the mission's,
    /// lowered into the attitude loop's stability margin; docs/autopilots.md).
    pub position_gains_flown: [f64; 2],
    /// The attitude loop's time constant the commander models, s (0: quadform's own, fast).
    pub attitude_time_constant_s: f64,
    /// What the trajectory asks of this autopilot's inner loop that it may not deliver.
    pub warnings: Vec<String>,
}

/// Above this `ω τ` (the trajectory's turn rate times the attitude loop's time constant) the
/// attitude loop lags the turn by more than ~39° before the lead, and the lead (a first-order
/// correction) leaves a visible error.
pub const TURN_RATE_LAG_MAX: f64 = 0.8;

impl AutopilotReport {
    fn new(mission: &Mission) -> Self {
        use crate::commander::dialect::{Dialect, Takeoff};
        let stack = mission.autopilot;
        let d = Dialect::for_stack(stack);
        let model = mission.inner_loop_model();
        let control_dt = 1.0 / mission.control_rate_hz;
        let flown = model.position_gains(mission.position_gains, control_dt, 0.0);
        let mut warnings = Vec::new();
        if flown != mission.position_gains {
            warnings.push(format!(
                "k1 = {}, k2 = {} are faster than {stack}'s attitude loop allows (a lag of {:.3} s): the commander flies k1 = {:.2}, k2 = {:.2}",
                mission.position_gains.k1,
                mission.position_gains.k2,
                model.loop_lag_s(control_dt, 0.0),
                flown.k1,
                flown.k2
            ));
        }
        warnings.extend(mission.stack_problem());
        let tau = model.residual_lag_s;
        if tau > 0.0 {
            let turn = max_turn_rate_radps(mission);
            if turn * tau > TURN_RATE_LAG_MAX {
                warnings.push(format!(
                    "the leader's trajectory turns at up to {turn:.2} rad/s; {stack}'s attitude loop (τ = {tau:.3} s) lags that by {:.0}°, more than the commander's lead corrects: expect a formation error of centimetres to decimetres, or slow the trajectory",
                    (turn * tau).atan().to_degrees()
                ));
            }
        }
        let mut parameters: Vec<String> =
            d.parameters(mission.limits.offboard_loss_timeout_s).iter().map(|n| n.name.to_string()).collect();
        if stack == quadform_sim::FlightStack::Quadform {
            parameters.extend(crate::commander::flight::GAIN_PARAMS.map(String::from));
        }
        Self {
            stack: stack.name().to_string(),
            dialect: d.name().to_string(),
            offboard_mode: d.offboard_name().to_string(),
            takeoff: match d.takeoff() {
                Takeoff::InOffboard => "offboard",
                Takeoff::Command => "NAV_TAKEOFF",
            }
            .to_string(),
            parameters,
            hover_throttle_measured: d.hover_throttle_is_measured(),
            position_gains_flown: [flown.k1, flown.k2],
            attitude_time_constant_s: model.attitude_time_constant_s.x.max(model.residual_lag_s),
            warnings,
        }
    }

    fn text(&self) -> String {
        let mut out = format!(
            "  autopilot   {} (flown in the {} dialect: {}, take-off {}, parameters {}; position gains {:.2}, {:.2})\n",
            self.stack,
            self.dialect,
            self.offboard_mode,
            self.takeoff,
            self.parameters.join(", "),
            self.position_gains_flown[0],
            self.position_gains_flown[1]
        );
        for w in &self.warnings {
            out.push_str(&format!("  warning     {w}\n"));
        }
        out
    }
}

/// The fastest turn of the leader's trajectory, rad/s: the largest `‖jerk‖ / ‖accel‖` over its
/// first `duration_s`, sampled at the control rate (a circle at ω: ω), where the acceleration is
/// at least half its largest and 0.5 m/s² (a spin-up's first instants, all jerk and no
/// acceleration, say nothing of a turn).
fn max_turn_rate_radps(mission: &Mission) -> f64 {
    let n = (mission.duration_s * mission.control_rate_hz).ceil().max(1.0) as usize;
    let samples: Vec<_> = (0..=n).map(|k| mission.trajectory.sample(k as f64 / mission.control_rate_hz)).collect();
    let peak = samples.iter().map(|s| s.accel_mps2.norm()).fold(0.0, f64::max);
    samples
        .iter()
        .filter(|s| s.accel_mps2.norm() >= (0.5 * peak).max(0.5))
        .map(|s| s.jerk_mps3.norm() / s.accel_mps2.norm())
        .filter(|r| r.is_finite())
        .fold(0.0, f64::max)
}

/// What the mission alone says.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    pub name: String,
    pub description: String,
    pub vehicles: usize,
    /// The vehicles' ids, in order (their MAVLink system ids on a mission that fits one network).
    pub ids: Vec<u32>,
    pub leader: u32,
    /// How many MAVLink networks the vehicles are on (docs/missions.md, "Networks"); 1 for a
    /// mission that fits network 0.
    pub networks: usize,
    pub slots: SlotReport,
    pub topology: TopologyReport,
    pub trajectory: TrajectoryReport,
    pub duration_s: f64,
    pub control_rate_hz: f64,
    pub physics_dt_s: f64,
    pub profile: ProfileReport,
    /// The autopilot the mission assumes, and what `fly` asks of it.
    pub autopilot: AutopilotReport,
    /// `[limits]` and the fence margin (absent when the mission sets none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub limits: Option<LimitsReport>,
    /// `[world]` and `[sensors]` (absent when calm and exact).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub disturbances: Option<DisturbanceReport>,
    /// The lockstep run's predictions (`None` until it has run).
    pub quick_run: Option<QuickRun>,
}

/// A vehicle that stopped being finite, and when.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Divergence {
    pub vehicle: u32,
    pub t_s: f64,
}

/// What a lockstep run of the mission predicts.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct QuickRun {
    /// Simulated time, s: the whole mission, or its first part when `shortened`.
    pub simulated_s: f64,
    /// True when only the first `simulated_s` of the mission fitted the time budget.
    pub shortened: bool,
    pub wall_time_s: f64,
    pub peak_thrust_n: f64,
    /// The vehicle (id) that needed it.
    pub peak_thrust_vehicle: u32,
    pub peak_tilt_deg: f64,
    pub peak_tilt_vehicle: u32,
    /// Thrust, tilt, body rates and torques all within the profile's limits, every vehicle.
    pub within_limits: bool,
    /// The vehicles (ids) that went past a limit.
    pub over_limits: Vec<u32>,
    /// Smallest distance between two vehicles over the recorded samples, m.
    pub min_pairwise_distance_m: f64,
    /// The two vehicles (ids) that came closest, and when, s.
    pub closest_pair: Option<(u32, u32, f64)>,
    /// The separation the mission wants kept (`[limits]` or the timeline's
    /// `min_separation_m`), m: a closer approach in the rehearsal is warned about.
    pub separation_m: f64,
    /// The rate those samples were taken at, Hz.
    pub sample_rate_hz: f64,
    /// Largest follower formation error at the end of the run, m.
    pub formation_error_end_m: f64,
    /// First time after which the formation error stays within 5 cm, s.
    pub settling_time_5cm_s: Option<f64>,
    pub diverged: Option<Divergence>,
}

/// Where the mission file's problem is (`--json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ErrorReport {
    pub line: usize,
    pub column: usize,
    pub message: String,
    pub hint: Option<String>,
}

/// One mission's verdict (`--json`): the error, or the report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Outcome {
    pub path: String,
    pub valid: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<ErrorReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub report: Option<Report>,
}

impl Outcome {
    /// The verdict on a mission that failed to load.
    pub fn invalid(path: &str, e: &MissionError) -> Self {
        let error = ErrorReport { line: e.line, column: e.column, message: e.message.clone(), hint: e.hint.clone() };
        Self { path: path.to_string(), valid: false, error: Some(error), report: None }
    }

    /// The verdict on a mission that loaded.
    pub fn valid(path: &str, report: Report) -> Self {
        Self { path: path.to_string(), valid: true, error: None, report: Some(report) }
    }
}

/// How long a quick run should simulate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunPlan {
    /// Simulated time, s (a whole number of control periods).
    pub duration_s: f64,
    pub shortened: bool,
    /// Output sample rate for the closest approach, Hz.
    pub sample_rate_hz: f64,
}

/// The longest run of `mission` that fits `budget_s` of wall time at `ns_per_vehicle_step`
/// (measured by the caller), at least ten control periods; and a sample rate that keeps the
/// recorded rows (and the pairwise distances over them) bounded.
pub fn plan(mission: &Mission, ns_per_vehicle_step: f64, budget_s: f64) -> RunPlan {
    let n = mission.vehicle_count() as f64;
    let period = 1.0 / mission.control_rate_hz;
    let affordable_steps = budget_s.max(0.0) * 1e9 / (ns_per_vehicle_step.max(1e-3) * n);
    let affordable_periods = (affordable_steps * mission.physics_dt_s / period).floor().max(10.0);
    let duration_s = (affordable_periods / mission.control_rate_hz).min(mission.duration_s);
    let shortened = duration_s < mission.duration_s - 1e-9;
    let sample_rate_hz =
        mission.sample_rate_hz.min(MAX_RUN_SAMPLES / (n * duration_s)).max(1.0).min(1.0 / mission.physics_dt_s);
    RunPlan { duration_s, shortened, sample_rate_hz }
}

impl Report {
    /// Everything that can be said of `mission` without flying it.
    pub fn new(mission: &Mission) -> Self {
        let offsets: Vec<Vector3<f64>> = mission.vehicles.iter().map(|v| v.offset_m).collect();
        let p = &mission.profile;
        let weight_n = mission.airframe.mass_kg * mission.airframe.gravity_mps2;
        let limited = |x: f64| x.is_finite().then_some(x);
        Report {
            name: mission.name.clone(),
            description: mission.description.clone(),
            vehicles: mission.vehicle_count(),
            ids: mission.vehicles.iter().map(|v| v.id).collect(),
            leader: mission.vehicles[mission.leader].id,
            networks: mission.network_count(),
            slots: SlotReport {
                offsets: BoundingBox::around(&offsets),
                min_slot_distance_m: min_pairwise_distance(&offsets),
            },
            topology: topology_report(mission),
            trajectory: trajectory_report(&mission.trajectory, mission.duration_s, mission.control_rate_hz),
            duration_s: mission.duration_s,
            control_rate_hz: mission.control_rate_hz,
            physics_dt_s: mission.physics_dt_s,
            profile: ProfileReport {
                kind: if p.is_ideal() { "ideal" } else { "realistic" }.to_string(),
                thrust_max_n: limited(p.thrust_max_n),
                thrust_to_weight: limited(p.thrust_max_n / weight_n),
                tilt_max_deg: limited(p.tilt_max_rad.to_degrees()),
            },
            autopilot: AutopilotReport::new(mission),
            limits: LimitsReport::new(mission),
            disturbances: DisturbanceReport::new(mission),
            quick_run: None,
        }
    }

    /// Fine to fly: the quick run (when there is one) stayed within the limits and finite.
    pub fn passes(&self) -> bool {
        self.quick_run.as_ref().is_none_or(|q| q.within_limits && q.diverged.is_none())
    }

    /// The human-readable summary, one aspect a line.
    pub fn text(&self, path: &str) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "{path}: valid mission \"{}\"", self.name);
        if !self.description.is_empty() {
            let _ = writeln!(s, "  about       {}", self.description);
        }
        let _ = writeln!(s, "  vehicles    {} (ids {}), leader {}", self.vehicles, id_ranges(&self.ids), self.leader);
        if self.networks > 1 {
            let _ = writeln!(
                s,
                "  networks    {} MAVLink networks of up to 255 (lockstep only: fly and sim refuse it)",
                self.networks
            );
        }
        let _ = writeln!(
            s,
            "  slots       {}; closest two {:.3} m apart",
            self.slots.offsets.text(),
            self.slots.min_slot_distance_m
        );
        let t = &self.topology;
        let reach = if t.all_reachable {
            format!("every follower hears the leader (at most {} hop{})", t.max_hops, plural(t.max_hops))
        } else {
            format!("NOT REACHABLE: vehicles {}", id_ranges(&t.unreachable))
        };
        let _ = writeln!(s, "  topology    {}, {} directed link{}; {reach}", t.kind, t.edges, plural(t.edges));
        let tr = &self.trajectory;
        let _ = writeln!(
            s,
            "  trajectory  {}: {}; peak speed {:.2} m/s, peak acceleration {:.2} m/s² ({} samples)",
            tr.kind,
            tr.extent.text(),
            tr.peak_speed_mps,
            tr.peak_accel_mps2,
            tr.samples
        );
        let _ = writeln!(
            s,
            "  timing      {} s, control at {} Hz, physics step {} ms",
            short(self.duration_s),
            short(self.control_rate_hz),
            short(self.physics_dt_s * 1e3)
        );
        let pr = &self.profile;
        let limits = match (pr.thrust_max_n, pr.thrust_to_weight, pr.tilt_max_deg) {
            (Some(t), Some(w), Some(tilt)) => {
                format!("thrust ≤ {t:.2} N (thrust-to-weight {w:.2}), tilt ≤ {tilt:.1}°")
            }
            _ => "no limits".to_string(),
        };
        let _ = writeln!(s, "  profile     {}: {limits}", pr.kind);
        s.push_str(&self.autopilot.text());
        if let Some(l) = &self.limits {
            s.push_str(&l.text());
        }
        if let Some(d) = &self.disturbances {
            s.push_str(&d.text());
        }
        if let Some(q) = &self.quick_run {
            let span = if q.shortened {
                format!(
                    "the first {} s of {} s (shortened to fit the time budget)",
                    short(q.simulated_s),
                    short(self.duration_s)
                )
            } else {
                format!("the whole {} s", short(q.simulated_s))
            };
            let _ = writeln!(
                s,
                "  quick run   {span}, in {:.2} s: peak thrust {:.2} N (vehicle {}), peak tilt {:.1}° (vehicle {})",
                q.wall_time_s, q.peak_thrust_n, q.peak_thrust_vehicle, q.peak_tilt_deg, q.peak_tilt_vehicle
            );
            let within = if q.within_limits {
                "yes".to_string()
            } else {
                format!("NO (vehicles {})", id_ranges(&q.over_limits))
            };
            let settled = q.settling_time_5cm_s.map_or("never".to_string(), |t| format!("at {t:.2} s"));
            let pair = q.closest_pair.map_or(String::new(), |(a, b, t)| format!(", vehicles {a} and {b} at {t:.2} s"));
            let _ = writeln!(
                s,
                "              within limits: {within}; closest approach {:.3} m{pair} (sampled at {} Hz); settles to 5 cm {settled}, error at the end {:.3} cm",
                q.min_pairwise_distance_m,
                short(q.sample_rate_hz),
                q.formation_error_end_m * 100.0
            );
            if q.min_pairwise_distance_m < q.separation_m {
                let _ = writeln!(
                    s,
                    "              WARNING: closer than min_separation_m = {} m in the rehearsal{pair}: their paths to the slots cross or converge; start them nearer their slots (start = \"shape\", or assign = \"nearest\" with start = \"grid\"), lower approach_accel_mps2, or widen the spacing",
                    short(q.separation_m)
                );
            }
            if let Some(d) = q.diverged {
                let _ = writeln!(s, "              DIVERGED: vehicle {} at t = {:.3} s", d.vehicle, d.t_s);
            }
        }
        s
    }
}

impl QuickRun {
    /// The predictions of `result`, a run of `mission` (already shortened to what ran),
    /// sampled at `plan.sample_rate_hz`, that took `wall_time_s`.
    pub fn new(mission: &Mission, result: &RunResult, plan: &RunPlan, wall_time_s: f64) -> Self {
        let summary = Summary::new(mission, result, wall_time_s);
        let id = |i: usize| mission.vehicles.get(i).map_or(0, |v| v.id);
        let argmax = |key: &dyn Fn(usize) -> f64| {
            (0..result.peaks.len()).max_by(|&a, &b| key(a).total_cmp(&key(b))).unwrap_or(0)
        };
        let thrust = argmax(&|i| result.peaks[i].thrust_n);
        let tilt = argmax(&|i| result.peaks[i].tilt_rad);
        let over_limits = mission
            .vehicles
            .iter()
            .filter(|v| summary.per_vehicle.get(&v.id.to_string()).is_some_and(|s| !s.within_limits))
            .map(|v| v.id)
            .collect();
        QuickRun {
            simulated_s: plan.duration_s,
            shortened: plan.shortened,
            wall_time_s,
            peak_thrust_n: result.peaks.get(thrust).map_or(0.0, |p| p.thrust_n),
            peak_thrust_vehicle: id(thrust),
            peak_tilt_deg: result.peaks.get(tilt).map_or(0.0, |p| p.tilt_rad.to_degrees()),
            peak_tilt_vehicle: id(tilt),
            within_limits: summary.within_limits,
            over_limits,
            min_pairwise_distance_m: summary.min_pairwise_distance_m,
            closest_pair: closest_pair(result).map(|(a, b, t)| (id(a), id(b), t)),
            separation_m: mission.limits.min_separation_m.unwrap_or(mission.timeline.min_separation_m),
            sample_rate_hz: plan.sample_rate_hz,
            formation_error_end_m: result.ticks.last().map_or(f64::NAN, |m| m.formation_error_m),
            settling_time_5cm_s: summary.settling_time_5cm_s,
            diverged: result.diverged.map(|(i, t_s)| Divergence { vehicle: id(i), t_s }),
        }
    }
}

/// The two vehicles (indices) that came closest over the samples of `result`, and when, s.
fn closest_pair(result: &RunResult) -> Option<(usize, usize, f64)> {
    crate::lockstep::closest_in_samples(&result.samples).map(|c| (c.pair.0, c.pair.1, c.t_s))
}

/// At most three decimals, no trailing zeros: `3.949`, `9.5`, `30`.
fn short(x: f64) -> String {
    let s = format!("{x:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

fn plural(n: usize) -> &'static str {
    if n == 1 {
        ""
    } else {
        "s"
    }
}

/// `1–5, 7, 9–10`.
pub fn id_ranges(ids: &[u32]) -> String {
    let mut sorted = ids.to_vec();
    sorted.sort_unstable();
    let mut parts = Vec::new();
    let mut i = 0;
    while i < sorted.len() {
        let mut j = i;
        while j + 1 < sorted.len() && sorted[j + 1] == sorted[j].saturating_add(1) {
            j += 1;
        }
        parts.push(if j == i { sorted[i].to_string() } else { format!("{}–{}", sorted[i], sorted[j]) });
        i = j + 1;
    }
    parts.join(", ")
}

fn topology_report(mission: &Mission) -> TopologyReport {
    let n = mission.vehicle_count();
    let id = |i: usize| mission.vehicles[i].id;
    let unreachable: Vec<u32> = mission.topology.unreachable_from(mission.leader, n).into_iter().map(id).collect();
    let (kind, edges, max_hops) = match &mission.topology {
        Topology::Complete => ("complete", n * n.saturating_sub(1), usize::from(n > 1)),
        Topology::Graph { neighbours } => {
            ("edges", neighbours.iter().map(Vec::len).sum(), max_hops(neighbours, mission.leader))
        }
    };
    TopologyReport { kind: kind.to_string(), edges, all_reachable: unreachable.is_empty(), unreachable, max_hops }
}

/// Breadth-first from the leader along "i hears j": the largest number of links to a
/// reachable follower.
fn max_hops(neighbours: &[Vec<usize>], leader: usize) -> usize {
    let listeners = crate::control::consensus::listeners_of(neighbours, neighbours.len());
    let mut depth = vec![usize::MAX; neighbours.len()];
    let Some(d) = depth.get_mut(leader) else { return 0 };
    *d = 0;
    let mut frontier = vec![leader];
    let mut hops = 0;
    while !frontier.is_empty() {
        let mut next = Vec::new();
        for &j in &frontier {
            for &i in &listeners[j] {
                if depth[i] == usize::MAX {
                    depth[i] = hops + 1;
                    next.push(i);
                }
            }
        }
        if !next.is_empty() {
            hops += 1;
        }
        frontier = next;
    }
    hops
}

/// The trajectory's kind as the mission spells it: its variant's name in kebab case. Read
/// from `Debug` so that a new kind is named without a list here to keep up to date.
pub fn trajectory_kind(t: &Trajectory) -> String {
    let debug = format!("{t:?}");
    let name = debug.split(|c: char| !c.is_alphanumeric()).next().unwrap_or("");
    let mut kebab = String::new();
    for (k, c) in name.chars().enumerate() {
        if c.is_uppercase() && k > 0 {
            kebab.push('-');
        }
        kebab.extend(c.to_lowercase());
    }
    kebab
}

/// Sample `t` at the control rate over `[0, duration_s]` (at most [`MAX_PATH_SAMPLES`] points,
/// both ends included).
fn trajectory_report(t: &Trajectory, duration_s: f64, control_rate_hz: f64) -> TrajectoryReport {
    let intervals = ((duration_s * control_rate_hz).ceil() as usize).clamp(1, MAX_PATH_SAMPLES - 1);
    let mut points = Vec::with_capacity(intervals + 1);
    let (mut speed, mut accel) = (0.0_f64, 0.0_f64);
    for k in 0..=intervals {
        let s = t.sample(duration_s * k as f64 / intervals as f64);
        points.push(s.position_m);
        speed = speed.max(s.velocity_mps.norm());
        accel = accel.max(s.accel_mps2.norm());
    }
    TrajectoryReport {
        kind: trajectory_kind(t),
        extent: BoundingBox::around(&points),
        peak_speed_mps: speed,
        peak_accel_mps2: accel,
        samples: points.len(),
    }
}

#[cfg(test)]
mod tests;
