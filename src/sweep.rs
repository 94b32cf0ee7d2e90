//! `quadform sweep`: many lockstep runs of one mission, each from its own seed. The pure core.
//!
//! - [`derive`] turns (mission, sweep settings, run seed) into the mission that run flies: its
//!   starting positions (a box, head-on swaps, or the mission's), its wind and gusts, and the
//!   seeds of its wind and sensor noise; [`link_of`] the impaired link it is flown through when
//!   the sweep has a link range (then [`fly_linked`] flies it with the commander in-process, as
//!   `simulate --link-*`). `quadform simulate --sweep-seed S` calls the same functions, so any
//!   run is replayed exactly.
//! - [`RunFigures::of`] gives one run's figures (a row of sweep.csv) from its [`RunResult`].
//! - [`SweepSummary::of`] the percentiles, the worst runs and the counts (sweep-summary.json).
//!
//! No I/O, no threads, no clock here: `commands/sweep.rs` runs the runs on a thread pool and
//! writes the files. docs/sweep.md is the reference.

use nalgebra::{UnitQuaternion, Vector3};
use quadform_sim::rng::SplitMix64;
use serde::Serialize;

use quadform_sim::link::impair::{ImpairConfig, LinkImpairment};

use crate::lockstep::{Peaks, RunResult};
use crate::mission::sweep::{StartMode, SweepConfig, DEFAULT_GUST_TIME_S, DEFAULT_SWAP_JITTER_M};
use crate::mission::{nearest_slots, Mission, SlotAssign};

/// What each random part of a run draws from: its own stream of the run's seed, so that adding
/// a wind range does not move the starts.
const STREAM_STARTS: u64 = 0x5354_4152_5453_0001;
const STREAM_WIND: u64 = 0x5749_4E44_0000_0002;
const STREAM_WIND_SEED: u64 = 0x5749_4E44_5345_0003;
const STREAM_NOISE_SEED: u64 = 0x4E4F_4953_4500_0004;
const STREAM_LINK: u64 = 0x4C49_4E4B_0000_0005;
const STREAM_LINK_SEED: u64 = 0x4C49_4E4B_5345_0006;

/// How much simulated time past the mission an in-process flight may take (preflight,
/// parameters and landing at their timeouts: 15 + 10 + 90 s, as `simulate --link-*`), s.
pub const LINKED_SLACK_S: f64 = 200.0;

/// How often a box start is redrawn to keep `start_spacing_m` before the run is refused.
const PLACEMENT_TRIES: usize = 10_000;

/// The formation error a run must settle to, m (summary.json's `settling_time_5cm_s`).
pub const SETTLED_M: f64 = 0.05;

fn stream(seed: u64, purpose: u64) -> SplitMix64 {
    SplitMix64::new(SplitMix64::new(seed ^ purpose).next_u64())
}

/// Where each vehicle's slot is at t = 0, m (NED): the leader's reference at the start, moved
/// by the slot's offset from the leader's.
pub fn slot_positions(mission: &Mission) -> Vec<Vector3<f64>> {
    let origin = mission.trajectory.sample(0.0).position_m;
    let leader_offset = mission.vehicles[mission.leader].offset_m;
    mission.vehicles.iter().map(|v| origin - leader_offset + v.offset_m).collect()
}

/// The default start box: the slots' bounding box, each horizontal side at least the
/// smallest distance between two slots (a line's depth, a column's width); flat (sides m).
pub fn default_box_m(slots: &[Vector3<f64>]) -> Vector3<f64> {
    let (lo, hi) =
        slots.iter().fold((Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY)), |(lo, hi), p| {
            (lo.inf(p), hi.sup(p))
        });
    let closest = crate::metrics::min_pairwise_distance(slots);
    let floor = if closest.is_finite() { closest } else { 1.0 };
    let side = hi - lo;
    Vector3::new(side.x.max(floor), side.y.max(floor), 0.0)
}

/// The mission run `seed` of the sweep `config` flies: `mission` with its starts, its wind and
/// the seeds of its wind and sensor noise drawn from `seed`. Pure: the same inputs, the same
/// mission. An error when `start_spacing_m` cannot be kept in the box.
pub fn derive(mission: &Mission, config: &SweepConfig, seed: u64) -> Result<Mission, String> {
    let mut m = mission.clone();
    match config.start_mode() {
        StartMode::Mission => {}
        StartMode::Box => box_starts(&mut m, config, seed)?,
        StartMode::Swap => swap_starts(&mut m, config, seed),
    }
    let mut wind_rng = stream(seed, STREAM_WIND);
    if config.draws_wind() {
        let w = &mut m.wind;
        let (u_speed, u_direction, u_gust) = (wind_rng.next_f64(), wind_rng.next_f64(), wind_rng.next_f64());
        let horizontal = Vector3::new(w.steady_mps.x, w.steady_mps.y, 0.0);
        let speed = config.wind_speed_mps.map_or(horizontal.norm(), |r| r.at(u_speed));
        let direction_rad = match config.wind_direction_deg {
            Some(r) => r.at(u_direction).to_radians(),
            None if config.wind_speed_mps.is_some() => std::f64::consts::TAU * u_direction,
            None => w.steady_mps.y.atan2(w.steady_mps.x),
        };
        w.steady_mps = Vector3::new(speed * direction_rad.cos(), speed * direction_rad.sin(), w.steady_mps.z);
        if let Some(r) = config.gust_std_mps {
            w.gust_std_mps = r.at(u_gust);
        }
        if w.gust_std_mps > 0.0 {
            w.gust_time_s =
                config.gust_time_s.unwrap_or(if w.gust_time_s > 0.0 { w.gust_time_s } else { DEFAULT_GUST_TIME_S });
        }
    }
    m.wind.seed = stream(seed, STREAM_WIND_SEED).next_u64();
    m.sensor_noise.seed = stream(seed, STREAM_NOISE_SEED).next_u64();
    Ok(m)
}

/// The link run `seed` of the sweep `config` is flown through, both ways alike (`None`: no link
/// range, a lockstep run): loss, delay and jitter uniform in their ranges (0 when not given; the
/// jitter at most the delay), and the impairment's own seed. Pure, as [`derive`].
pub fn link_of(config: &SweepConfig, seed: u64) -> Option<LinkImpairment> {
    if !config.draws_link() {
        return None;
    }
    let mut rng = stream(seed, STREAM_LINK);
    let (u_loss, u_delay, u_jitter) = (rng.next_f64(), rng.next_f64(), rng.next_f64());
    let delay_s = config.link_delay_ms.map_or(0.0, |r| r.at(u_delay)) * 1e-3;
    let way = ImpairConfig {
        loss_probability: config.link_loss.map_or(0.0, |r| r.at(u_loss)),
        delay_s,
        jitter_s: (config.link_jitter_ms.map_or(0.0, |r| r.at(u_jitter)) * 1e-3).min(delay_s),
        duplicate_probability: 0.0,
        reorder_probability: 0.0,
    };
    Some(LinkImpairment { uplink: way, downlink: way, seed: stream(seed, STREAM_LINK_SEED).next_u64() })
}

fn at_rest(position_m: Vector3<f64>, yaw_rad: f64) -> quadform_sim::RigidBodyState {
    quadform_sim::RigidBodyState {
        position_m,
        velocity_mps: Vector3::zeros(),
        attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad),
        body_rate_radps: Vector3::zeros(),
    }
}

/// The closest two box starts may be, m: the sweep's `start_spacing_m`, else the mission's
/// `[limits] min_separation_m` (a start closer than the limit cannot be guaranteed: the
/// separation filter can only push such a pair apart as fast as the limits allow), else 0.
pub fn start_spacing_m(mission: &Mission, config: &SweepConfig) -> f64 {
    config.start_spacing_m.or(mission.limits.min_separation_m).unwrap_or(0.0)
}

/// Every vehicle uniform in the box (on the ground when there is one), `start_spacing_m` apart;
/// with `assign = "nearest"` the followers take their slots anew from where they start.
fn box_starts(m: &mut Mission, config: &SweepConfig, seed: u64) -> Result<(), String> {
    let slots = slot_positions(m);
    let centre = slots.iter().sum::<Vector3<f64>>() / slots.len().max(1) as f64;
    let side = config.box_m.unwrap_or_else(|| default_box_m(&slots));
    let spacing = start_spacing_m(m, config);
    let mut rng = stream(seed, STREAM_STARTS);
    let mut starts: Vec<Vector3<f64>> = Vec::with_capacity(slots.len());
    for v in &m.vehicles {
        let placed = (0..PLACEMENT_TRIES).find_map(|_| {
            let u = Vector3::new(rng.next_f64(), rng.next_f64(), rng.next_f64());
            let mut p = centre + (u - Vector3::repeat(0.5)).component_mul(&side);
            if let Some(g) = m.ground {
                p.z = g.z_m;
            }
            starts.iter().all(|q| (p - q).norm() >= spacing).then_some(p)
        });
        let Some(p) = placed else {
            return Err(format!(
                "cannot place vehicle {} at least {spacing} m from the others in a {:.3} × {:.3} × {:.3} m box (seed {seed}); widen box_m or lower start_spacing_m (by default the mission's [limits] min_separation_m)",
                v.id, side.x, side.y, side.z
            ));
        };
        starts.push(p);
    }
    if config.assign.unwrap_or(m.assign) == SlotAssign::Nearest {
        let targets: Vec<Vector3<f64>> = match m.ground {
            Some(g) => slots.iter().map(|s| Vector3::new(s.x, s.y, g.z_m)).collect(),
            None => slots.clone(),
        };
        let slot_of = nearest_slots(&starts, &targets, m.leader);
        let old: Vec<(Vector3<f64>, Vector3<f64>)> = m.vehicles.iter().map(|v| (v.offset_m, v.slot_m)).collect();
        for (v, &k) in m.vehicles.iter_mut().zip(&slot_of) {
            (v.offset_m, v.slot_m) = old[k];
        }
    }
    for (v, p) in m.vehicles.iter_mut().zip(starts) {
        v.initial_state = at_rest(p, m.yaw_rad);
    }
    Ok(())
}

/// The slot opposite each vehicle's own through the slots' centre: the assignment of the slots'
/// mirror images onto the slots that moves them least (2 vehicles: each other's; a ring around
/// its centre: the antipode; a slot at the centre: itself).
pub fn opposite_slots(slots: &[Vector3<f64>]) -> Vec<usize> {
    let centre = slots.iter().sum::<Vector3<f64>>() / slots.len().max(1) as f64;
    let cost: Vec<Vec<f64>> =
        slots.iter().map(|p| slots.iter().map(|q| (2.0 * centre - p - q).norm_squared()).collect()).collect();
    crate::control::assignment::assign(&cost)
}

/// Head-on swaps: each vehicle hovers, at rest, at the slot opposite its own, moved by up to
/// `swap_jitter_m` per axis. The slots stay as the mission assigns them.
fn swap_starts(m: &mut Mission, config: &SweepConfig, seed: u64) {
    let slots = slot_positions(m);
    let opposite = opposite_slots(&slots);
    let jitter = config.swap_jitter_m.unwrap_or(DEFAULT_SWAP_JITTER_M);
    let mut rng = stream(seed, STREAM_STARTS);
    for (v, &k) in m.vehicles.iter_mut().zip(&opposite) {
        let u = Vector3::new(rng.next_f64(), rng.next_f64(), rng.next_f64());
        let p = slots[k] + (2.0 * u - Vector3::repeat(1.0)) * jitter;
        v.initial_state = at_rest(p, m.yaw_rad);
    }
}

/// The closest approach of a run, by vehicle id.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Closest {
    /// The two vehicles' MAVLink ids.
    pub pair: (u32, u32),
    pub distance_m: f64,
    pub t_s: f64,
}

/// One run's figures: a row of sweep.csv.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunFigures {
    /// First time after which the formation error stays ≤ 5 cm, s (`None`: never).
    pub settling_time_5cm_s: Option<f64>,
    /// The 95th percentile (nearest rank) of the formation error over the control ticks from
    /// `error_from_s` to the end, m (NaN: diverged).
    pub formation_error_p95_m: f64,
    /// Its largest value over the same ticks, m.
    pub formation_error_max_m: f64,
    /// The closest two vehicles came (true positions, every control tick).
    pub closest: Option<Closest>,
    /// The largest tilt of any vehicle, degrees.
    pub peak_tilt_deg: f64,
    /// The vehicle limits some vehicle went past, as `id:limit` (thrust, tilt, body_rate,
    /// torque), in id order.
    pub limits_exceeded: Vec<String>,
    /// A vehicle's state stopped being finite.
    pub diverged: bool,
    /// The vehicles whose command the separation filter changed for
    /// [`crate::lockstep::BLOCKED_AFTER_S`] without a break, as `id@t_s` (when the stretch
    /// began), in id order. In a run that does not settle these are the unreachable; a slow
    /// form-up can also be filtered that long and still form.
    pub blocked: Vec<String>,
    /// In a run that never settled, the vehicles farther than 5 cm from their own reference at
    /// the end, as `id:m` (the distance), in id order; empty for a run that settled. With
    /// `blocked` these name the vehicles that did not reach their slots.
    pub unformed: Vec<String>,
    /// Why an in-process flight (a link range) failed, if it did (`fly`'s error).
    pub failure: Option<String>,
}

/// The limits `peaks` went past on `profile`, by name (the tolerances of summary.json's
/// `within_limits`).
pub fn exceeded(profile: &quadform_sim::Profile, peaks: &Peaks) -> Vec<&'static str> {
    let over = |x: f64, max: f64| x > max * (1.0 + 1e-9);
    let mut out = Vec::new();
    if over(peaks.thrust_n, profile.thrust_max_n) {
        out.push("thrust");
    }
    if peaks.tilt_rad > profile.tilt_max_rad + 1e-9 {
        out.push("tilt");
    }
    if (0..3).any(|k| over(peaks.body_rate_radps[k], profile.body_rate_max_radps[k])) {
        out.push("body_rate");
    }
    if (0..3).any(|k| over(peaks.torque_nm[k], profile.torque_max_nm[k])) {
        out.push("torque");
    }
    out
}

/// Nearest-rank percentile `q` ∈ (0, 1] of sorted `v` (NaN when empty).
fn nearest_rank(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

/// The window the formation error figures are taken over: from this time to the end, s
/// (`error_from_s`, or half the mission).
pub fn error_from_s(mission: &Mission, config: &SweepConfig) -> f64 {
    config.error_from_s.unwrap_or(0.5 * mission.duration_s)
}

impl RunFigures {
    /// The figures of `result`, a run of `mission`, the formation error from `error_from_s` on.
    pub fn of(mission: &Mission, result: &RunResult, error_from_s: f64) -> Self {
        let diverged = result.diverged.is_some();
        let mut window: Vec<f64> =
            result.ticks.iter().filter(|m| m.t_s >= error_from_s - 1e-9).map(|m| m.formation_error_m).collect();
        let (p95, max) = if diverged || window.iter().any(|e| e.is_nan()) {
            (f64::NAN, f64::NAN)
        } else {
            window.sort_by(f64::total_cmp);
            (nearest_rank(&window, 0.95), window.last().copied().unwrap_or(f64::NAN))
        };
        let id = |i: usize| mission.vehicles.get(i).map_or(0, |v| v.id);
        let limits_exceeded = mission
            .vehicles
            .iter()
            .zip(&result.peaks)
            .flat_map(|(v, pk)| exceeded(&mission.profile, pk).into_iter().map(move |what| format!("{}:{what}", v.id)))
            .collect();
        let blocked = mission
            .vehicles
            .iter()
            .zip(&result.separation)
            .filter_map(|(v, s)| s.blocked_since_s.map(|t| format!("{}@{t:.2}", v.id)))
            .collect();
        let settling_time_5cm_s = result.settling_time(SETTLED_M);
        let unformed = if settling_time_5cm_s.is_some() {
            Vec::new()
        } else {
            mission
                .vehicles
                .iter()
                .zip(&result.off_reference_m)
                .filter(|(_, e)| e.is_nan() || **e > SETTLED_M)
                .map(|(v, e)| format!("{}:{e:.3}", v.id))
                .collect()
        };
        Self {
            settling_time_5cm_s,
            formation_error_p95_m: p95,
            formation_error_max_m: max,
            closest: result.closest.map(|c| Closest {
                pair: (id(c.pair.0), id(c.pair.1)),
                distance_m: c.distance_m,
                t_s: c.t_s,
            }),
            peak_tilt_deg: result.peaks.iter().map(|p| p.tilt_rad).fold(0.0, f64::max).to_degrees(),
            limits_exceeded,
            diverged,
            blocked,
            unformed,
            failure: None,
        }
    }

    /// Within every vehicle's limits.
    pub fn within_limits(&self) -> bool {
        self.limits_exceeded.is_empty()
    }

    /// It never settled, and some vehicle is named as not having reached its slot: held by
    /// the separation filter for [`crate::lockstep::BLOCKED_AFTER_S`] without a break
    /// (`blocked`), or more than 5 cm from its reference at the end (`unformed`).
    pub fn unreachable(&self) -> bool {
        self.settling_time_5cm_s.is_none() && !(self.blocked.is_empty() && self.unformed.is_empty())
    }
}

/// Run `index` of the sweep `config` of `mission`: its mission derived from its seed, flown in
/// lockstep (no samples recorded), or with a link range by the commander in-process through its
/// link ([`fly_linked`]); and its figures.
pub fn run_one(mission: &Mission, config: &SweepConfig, index: usize) -> Result<RunRow, String> {
    let seed = config.run_seed(index);
    let m = derive(mission, config, seed)?;
    let window_s = error_from_s(&m, config);
    let figures = match link_of(config, seed) {
        None => {
            let options = crate::lockstep::RunOptions { record_samples: false, ..Default::default() };
            RunFigures::of(&m, &crate::lockstep::run(&m, options, &mut |_| {}), window_s)
        }
        Some(link) => {
            let (result, failure) = fly_linked(&m, &link);
            RunFigures { failure, ..RunFigures::of(&m, &result, window_s) }
        }
    };
    Ok(RunRow { run: index, seed, figures })
}

/// `mission` flown as `quadform simulate --link-*` flies it: the commander and simulated MAVLink
/// vehicles in-process on simulated time, through `link`. The flight's record (built from
/// telemetry, on commander time) and why it failed, if it did.
pub fn fly_linked(mission: &Mission, link: &LinkImpairment) -> (RunResult, Option<String>) {
    use crate::commander::flight::CommanderConfig;
    use crate::commander::inprocess::{nodes_for, InProcess};
    let nodes = nodes_for(mission, mission.vehicle_count(), mission.attitude_gains);
    let swarm = InProcess::new(mission, nodes, CommanderConfig::for_mission(mission)).with_link_impairment(link);
    let max_s = mission.duration_s + LINKED_SLACK_S;
    match swarm.run(max_s, |_| false) {
        Some((flight, failure, _)) => (flight.result, failure),
        None => (RunResult::default(), Some(format!("the flight did not end within {max_s:.0} s of simulated time"))),
    }
}

/// One run of a sweep.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunRow {
    /// Its index, from 0.
    pub run: usize,
    pub seed: u64,
    #[serde(flatten)]
    pub figures: RunFigures,
}

/// sweep.csv's header.
pub const CSV_HEADER: &str = "run,seed,settling_time_5cm_s,formation_error_p95_m,formation_error_max_m,closest_m,closest_pair,closest_t_s,peak_tilt_deg,within_limits,limits_exceeded,diverged,failure,blocked,unformed";

/// A number as sweep.csv writes it: exact (shortest round-trip), empty when absent.
fn number(x: Option<f64>) -> String {
    x.map_or(String::new(), |v| format!("{v}"))
}

impl RunRow {
    /// The row, as sweep.csv has it (no newline): see [`CSV_HEADER`] and docs/sweep.md.
    pub fn csv(&self) -> String {
        let f = &self.figures;
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.run,
            self.seed,
            number(f.settling_time_5cm_s),
            f.formation_error_p95_m,
            f.formation_error_max_m,
            number(f.closest.map(|c| c.distance_m)),
            f.closest.map_or(String::new(), |c| format!("{}-{}", c.pair.0, c.pair.1)),
            number(f.closest.map(|c| c.t_s)),
            f.peak_tilt_deg,
            f.within_limits(),
            f.limits_exceeded.join(" "),
            f.diverged,
            f.failure.as_deref().map_or(String::new(), |w| w.replace([',', '\n', '\r'], ";")),
            f.blocked.join(" "),
            f.unformed.join(" ")
        )
    }
}

/// The spread of one figure over the runs that have it (nearest-rank percentiles).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Spread {
    /// Runs with a finite value.
    pub count: usize,
    pub min: Option<f64>,
    pub p50: Option<f64>,
    pub p95: Option<f64>,
    pub p99: Option<f64>,
    pub max: Option<f64>,
}

impl Spread {
    /// The spread of the finite `values`.
    pub fn of(values: impl Iterator<Item = f64>) -> Self {
        let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| (!v.is_empty()).then(|| nearest_rank(&v, q));
        Self {
            count: v.len(),
            min: v.first().copied(),
            p50: at(0.50),
            p95: at(0.95),
            p99: at(0.99),
            max: v.last().copied(),
        }
    }
}

/// The worst run by one figure.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WorstRun {
    pub run: usize,
    pub seed: u64,
    /// The figure's value in that run (null: diverged).
    pub value: Option<f64>,
}

/// sweep-summary.json: the spreads, the worst runs and the counts (docs/sweep.md).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepSummary {
    pub mission: String,
    pub runs: usize,
    pub start: &'static str,
    pub first_seed: u64,
    /// The formation error figures are from this time to the end, s.
    pub error_from_s: f64,
    /// Over the runs that settled.
    pub settling_time_5cm_s: Spread,
    pub formation_error_p95_m: Spread,
    pub formation_error_max_m: Spread,
    pub closest_m: Spread,
    pub peak_tilt_deg: Spread,
    /// The run whose vehicles came closest.
    pub worst_closest: Option<WorstRun>,
    /// The run with the largest formation error p95 (a diverged run first).
    pub worst_formation_error: Option<WorstRun>,
    pub not_settled: usize,
    pub limits_exceeded: usize,
    pub diverged: usize,
    /// In-process flights (a link range) that failed.
    pub failed: usize,
    /// Runs that did not settle with some vehicle named (`blocked` or `unformed`): it did
    /// not reach its slot (unreachable).
    pub unreachable: usize,
}

impl SweepSummary {
    /// The summary of `rows` (in run order), runs of `mission` under `config`.
    pub fn of(mission: &Mission, config: &SweepConfig, rows: &[RunRow]) -> Self {
        let figure = |f: fn(&RunFigures) -> f64| Spread::of(rows.iter().map(|r| f(&r.figures)));
        let worst = |key: &dyn Fn(&RunRow) -> Option<f64>, value: &dyn Fn(&RunRow) -> Option<f64>| {
            rows.iter()
                .filter_map(|r| key(r).map(|k| (k, r)))
                .max_by(|a, b| a.0.total_cmp(&b.0).then(b.1.run.cmp(&a.1.run)))
                .map(|(_, r)| WorstRun { run: r.run, seed: r.seed, value: value(r) })
        };
        let closest = |r: &RunRow| r.figures.closest.map(|c| c.distance_m);
        let error = |r: &RunRow| Some(r.figures.formation_error_p95_m).filter(|e| e.is_finite());
        Self {
            mission: mission.name.clone(),
            runs: rows.len(),
            start: config.start_mode().name(),
            first_seed: config.run_seed(0),
            error_from_s: error_from_s(mission, config),
            settling_time_5cm_s: Spread::of(rows.iter().filter_map(|r| r.figures.settling_time_5cm_s)),
            formation_error_p95_m: figure(|f| f.formation_error_p95_m),
            formation_error_max_m: figure(|f| f.formation_error_max_m),
            closest_m: Spread::of(rows.iter().filter_map(closest)),
            peak_tilt_deg: figure(|f| f.peak_tilt_deg),
            worst_closest: worst(&|r| closest(r).map(|d| -d), &closest),
            worst_formation_error: worst(&|r| Some(error(r).unwrap_or(f64::INFINITY)), &error),
            not_settled: rows.iter().filter(|r| r.figures.settling_time_5cm_s.is_none()).count(),
            limits_exceeded: rows.iter().filter(|r| !r.figures.within_limits()).count(),
            diverged: rows.iter().filter(|r| r.figures.diverged).count(),
            failed: rows.iter().filter(|r| r.figures.failure.is_some()).count(),
            unreachable: rows.iter().filter(|r| r.figures.unreachable()).count(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::sweep::Range;

    fn mission(name: &str) -> Mission {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("mission").join(name);
        Mission::load(&path).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn a_run_is_a_pure_function_of_its_seed() {
        let m = mission("shape-ring.toml");
        let config = SweepConfig {
            start_spacing_m: Some(0.5),
            wind_speed_mps: Some(Range { lo: 1.0, hi: 3.0 }),
            gust_std_mps: Some(Range { lo: 0.0, hi: 0.5 }),
            ..SweepConfig::default()
        };
        let a = derive(&m, &config, 7).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(Ok(&a), derive(&m, &config, 7).as_ref());
        let b = derive(&m, &config, 8).unwrap_or_else(|e| panic!("{e}"));
        assert_ne!(a.vehicles[0].initial_state, b.vehicles[0].initial_state);
        assert_ne!(a.wind.seed, b.wind.seed);
        assert_ne!(a.sensor_noise.seed, b.sensor_noise.seed);
        let speed = a.wind.steady_mps.xy().norm();
        assert!((1.0..=3.0).contains(&speed) && (0.0..=0.5).contains(&a.wind.gust_std_mps), "{:?}", a.wind);
        assert!(a.wind.gust_time_s > 0.0);
        // The starts are in the box, on the ground, spaced.
        let slots = slot_positions(&m);
        let side = default_box_m(&slots);
        let centre = slots.iter().sum::<Vector3<f64>>() / slots.len() as f64;
        let starts: Vec<_> = a.vehicles.iter().map(|v| v.initial_state.position_m).collect();
        for p in &starts {
            assert!((p.x - centre.x).abs() <= side.x / 2.0 + 1e-9 && (p.y - centre.y).abs() <= side.y / 2.0 + 1e-9);
            assert_eq!(Some(p.z), m.ground.map(|g| g.z_m));
        }
        assert!(crate::metrics::min_pairwise_distance(&starts) >= 0.5);
        // A wind range does not move the starts.
        let calm = derive(&m, &SweepConfig { start_spacing_m: Some(0.5), ..SweepConfig::default() }, 7);
        assert_eq!(calm.map(|c| c.vehicles), Ok(a.vehicles));
    }

    #[test]
    fn nearest_assignment_gives_the_slots_anew_from_the_random_starts() {
        let text = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("mission").join("shape-grid.toml"),
        )
        .unwrap_or_default()
        .replace("start = \"grid\"", "start = \"grid\"\nassign = \"nearest\"");
        let m = Mission::parse(&text, "grid.toml").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.assign, SlotAssign::Nearest);
        let r = derive(&m, &SweepConfig::default(), 3).unwrap_or_else(|e| panic!("{e}"));
        let mut before: Vec<_> = m.vehicles.iter().map(|v| v.offset_m).collect();
        let mut after: Vec<_> = r.vehicles.iter().map(|v| v.offset_m).collect();
        assert_ne!(before, after, "the slots follow the starts");
        let key = |a: &Vector3<f64>, b: &Vector3<f64>| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y));
        before.sort_by(key);
        after.sort_by(key);
        assert_eq!(before, after, "the same slots, given anew");
        assert_eq!(r.vehicles[m.leader].offset_m, m.vehicles[m.leader].offset_m, "the leader keeps its own");
        // The sweep's own assign overrides the mission's, both ways.
        let by_id = derive(&m, &SweepConfig { assign: Some(SlotAssign::Id), ..SweepConfig::default() }, 3);
        assert_eq!(
            by_id.map(|r| r.vehicles.iter().map(|v| v.offset_m).collect::<Vec<_>>()),
            Ok(m.vehicles.iter().map(|v| v.offset_m).collect())
        );
        let tables = mission("paper.toml");
        let nearest = SweepConfig { assign: Some(SlotAssign::Nearest), ..SweepConfig::default() };
        let r = derive(&tables, &nearest, 3).unwrap_or_else(|e| panic!("{e}"));
        let starts: Vec<_> = r.vehicles.iter().map(|v| v.initial_state.position_m).collect();
        let slots = slot_positions(&tables);
        assert_eq!(
            r.vehicles.iter().map(|v| v.offset_m).collect::<Vec<_>>(),
            nearest_slots(&starts, &slots, tables.leader)
                .iter()
                .map(|&k| tables.vehicles[k].offset_m)
                .collect::<Vec<_>>()
        );
    }

    #[test]
    fn swaps_start_each_vehicle_at_the_opposite_slot() {
        let two = [Vector3::new(0.0, -1.0, -5.0), Vector3::new(0.0, 1.0, -5.0)];
        assert_eq!(opposite_slots(&two), vec![1, 0]);
        let ring: Vec<_> = (0..8)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / 8.0;
                Vector3::new(a.cos(), a.sin(), -5.0)
            })
            .collect();
        assert_eq!(opposite_slots(&ring), vec![4, 5, 6, 7, 0, 1, 2, 3]);
        let mut centred = ring.clone();
        centred.push(Vector3::new(0.0, 0.0, -5.0));
        assert_eq!(opposite_slots(&centred)[8], 8, "the centre is its own opposite");

        let m = mission("shape-line.toml");
        let config = SweepConfig { start: Some(StartMode::Swap), swap_jitter_m: Some(0.02), ..SweepConfig::default() };
        let r = derive(&m, &config, 1).unwrap_or_else(|e| panic!("{e}"));
        let slots = slot_positions(&m);
        for (v, &k) in r.vehicles.iter().zip(&opposite_slots(&slots)) {
            let off = v.initial_state.position_m - slots[k];
            assert!(off.amax() <= 0.02 + 1e-12, "{off:?}");
            assert_eq!(v.initial_state.velocity_mps, Vector3::zeros());
        }
        assert_eq!(
            r.vehicles.iter().map(|v| v.offset_m).collect::<Vec<_>>(),
            m.vehicles.iter().map(|v| v.offset_m).collect::<Vec<_>>()
        );
    }

    #[test]
    fn a_link_is_drawn_only_with_a_link_range_and_keeps_the_jitter_within_the_delay() {
        assert_eq!(link_of(&SweepConfig::default(), 1), None);
        let config = SweepConfig {
            link_loss: Some(Range { lo: 0.1, hi: 0.2 }),
            link_delay_ms: Some(Range { lo: 0.0, hi: 10.0 }),
            link_jitter_ms: Some(Range { lo: 20.0, hi: 20.0 }),
            ..SweepConfig::default()
        };
        for seed in 0..50 {
            let link = link_of(&config, seed).unwrap_or_else(|| panic!("a link"));
            assert_eq!(link, link_of(&config, seed).unwrap_or_else(|| panic!("a link")));
            assert_eq!(link.uplink, link.downlink);
            assert!((0.1..=0.2).contains(&link.uplink.loss_probability));
            assert!(link.uplink.delay_s <= 0.010 && link.uplink.jitter_s == link.uplink.delay_s);
            assert!(link.validate().is_ok());
        }
        assert_ne!(link_of(&config, 1).map(|l| l.seed), link_of(&config, 2).map(|l| l.seed));
    }

    #[test]
    fn a_sweep_table_is_read_into_the_settings() {
        let text = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("mission").join("paper-realistic.toml"),
        )
        .unwrap_or_default()
            + "\n[sweep]\nruns = 12\nseed = 5\nstart = \"swap\"\nassign = \"nearest\"\nbox_m = [2.0, 3.0, 0.5]\nstart_spacing_m = 0.4\nswap_jitter_m = 0.1\nwind_speed_mps = [1.0, 2.0]\nwind_direction_deg = [90.0, 180.0]\ngust_std_mps = [0.0, 0.5]\ngust_time_s = 3.0\nerror_from_s = 4.0\nlink_loss = [0.0, 0.1]\nlink_delay_ms = [10.0, 20.0]\nlink_jitter_ms = [0.0, 5.0]\n";
        let m = Mission::parse(&text, "m.toml").unwrap_or_else(|e| panic!("{e}"));
        let r = |lo, hi| Some(Range { lo, hi });
        assert_eq!(
            m.sweep,
            SweepConfig {
                runs: Some(12),
                seed: Some(5),
                start: Some(StartMode::Swap),
                assign: Some(SlotAssign::Nearest),
                box_m: Some(Vector3::new(2.0, 3.0, 0.5)),
                start_spacing_m: Some(0.4),
                swap_jitter_m: Some(0.1),
                wind_speed_mps: r(1.0, 2.0),
                wind_direction_deg: r(90.0, 180.0),
                gust_std_mps: r(0.0, 0.5),
                gust_time_s: Some(3.0),
                error_from_s: Some(4.0),
                link_loss: r(0.0, 0.1),
                link_delay_ms: r(10.0, 20.0),
                link_jitter_ms: r(0.0, 5.0),
            }
        );
        assert_eq!(m.sweep.run_seed(3), 8);
        // A flag overrides its key alone.
        let over = m.sweep.overlay(&SweepConfig { runs: Some(3), ..SweepConfig::default() });
        assert_eq!((over.runs, over.seed), (Some(3), Some(5)));
        // Without the table nothing is said, and the file flies as before.
        assert_eq!(mission("paper-realistic.toml").sweep, SweepConfig::default());
    }

    /// With `[limits] min_separation_m` and no `start_spacing_m`, box starts keep the limit
    /// apart (a start closer than it cannot be guaranteed); a given spacing still wins.
    #[test]
    fn box_starts_keep_min_separation_apart_by_default() {
        let m = mission("shape-grid.toml");
        let d = m.limits.min_separation_m.unwrap_or_default();
        assert!(d > 0.0, "shape-grid.toml has [limits] min_separation_m");
        let spaced = |m: &Mission, config: &SweepConfig, seed| {
            let r = derive(m, config, seed).unwrap_or_else(|e| panic!("{e}"));
            let starts: Vec<_> = r.vehicles.iter().map(|v| v.initial_state.position_m).collect();
            crate::metrics::min_pairwise_distance(&starts)
        };
        for assign in [SlotAssign::Id, SlotAssign::Nearest] {
            let config = SweepConfig { assign: Some(assign), ..SweepConfig::default() };
            assert_eq!(start_spacing_m(&m, &config), d);
            let closest = (1..=200).map(|s| spaced(&m, &config, s)).fold(f64::INFINITY, f64::min);
            assert!(closest >= d, "{assign:?}: starts {closest} m apart, below {d} m");
        }
        let given = SweepConfig { start_spacing_m: Some(0.1), ..SweepConfig::default() };
        assert_eq!(start_spacing_m(&m, &given), 0.1);
        let mut without = m.clone();
        without.limits.min_separation_m = None;
        assert_eq!(start_spacing_m(&without, &SweepConfig::default()), 0.0);
        let closest = (1..=200).map(|s| spaced(&without, &SweepConfig::default(), s)).fold(f64::INFINITY, f64::min);
        assert!(closest < d, "without the key the starts are not spaced: {closest} m");
    }

    #[test]
    fn an_impossible_spacing_is_an_error_not_a_hang() {
        let m = mission("shape-ring.toml");
        let config = SweepConfig {
            box_m: Some(Vector3::new(0.1, 0.1, 0.0)),
            start_spacing_m: Some(1.0),
            ..SweepConfig::default()
        };
        let e = derive(&m, &config, 1).err().unwrap_or_default();
        assert!(e.contains("cannot place") && e.contains("start_spacing_m"), "{e}");
    }

    #[test]
    fn figures_percentiles_and_worst_runs() {
        let m = mission("paper.toml");
        let result = crate::lockstep::run(
            &Mission { duration_s: 2.0, ..m.clone() },
            crate::lockstep::RunOptions { record_samples: false, ..Default::default() },
            &mut |_| {},
        );
        let f = RunFigures::of(&m, &result, 1.0);
        assert!(f.formation_error_p95_m <= f.formation_error_max_m && f.formation_error_max_m.is_finite());
        assert_eq!(f.formation_error_max_m, result.max_error_since(1.0));
        assert!(f.closest.is_some_and(|c| c.pair.0 < c.pair.1 && c.pair.0 >= 1));
        assert!(!f.diverged && f.within_limits());
        let rows: Vec<RunRow> = (0..4)
            .map(|k| {
                let mut figures = f.clone();
                figures.formation_error_p95_m = [0.03, 0.01, f64::NAN, 0.02][k];
                figures.closest = figures.closest.map(|c| Closest { distance_m: [0.5, 0.2, 0.9, 0.3][k], ..c });
                figures.settling_time_5cm_s = [Some(1.0), None, None, Some(3.0)][k];
                figures.diverged = k == 2;
                RunRow { run: k, seed: 10 + k as u64, figures }
            })
            .collect();
        let s = SweepSummary::of(&m, &SweepConfig::default(), &rows);
        assert_eq!(s.worst_closest, Some(WorstRun { run: 1, seed: 11, value: Some(0.2) }));
        assert_eq!(s.worst_formation_error, Some(WorstRun { run: 2, seed: 12, value: None }));
        assert_eq!((s.not_settled, s.diverged, s.limits_exceeded), (2, 1, 0));
        assert_eq!(s.closest_m.min, Some(0.2));
        assert_eq!(s.closest_m.p50, Some(0.3));
        assert_eq!(s.formation_error_p95_m.count, 3);
        assert_eq!(s.formation_error_p95_m.max, Some(0.03));
        let row = rows[1].csv();
        assert_eq!(row.split(',').count(), CSV_HEADER.split(',').count(), "{row}");
        assert!(row.starts_with("1,11,,0.01,"), "{row}");
    }

    #[test]
    fn a_run_that_never_settled_names_the_vehicles_off_their_slots() {
        use crate::lockstep::TickMetrics;
        let m = mission("paper.toml");
        let n = m.vehicles.len();
        let tick = |e: f64| TickMetrics { t_s: 0.0, formation_error_m: e, centroid_to_leader_m: 0.0 };
        let mut off = vec![0.01; n];
        off[1] = 0.3;
        let mut result = RunResult {
            ticks: vec![tick(0.3)],
            peaks: vec![Peaks::new(); n],
            off_reference_m: off,
            ..RunResult::default()
        };
        let f = RunFigures::of(&m, &result, 0.0);
        assert_eq!(f.settling_time_5cm_s, None);
        assert_eq!(f.unformed, vec![format!("{}:0.300", m.vehicles[1].id)]);
        assert!(f.blocked.is_empty() && f.unreachable(), "named, so unreachable: {f:?}");
        assert!(RunRow { run: 0, seed: 1, figures: f }.csv().ends_with(&format!(",{}:0.300", m.vehicles[1].id)));
        // A run that settled names nobody, whatever its vehicles' distances.
        result.ticks = vec![tick(0.01)];
        let f = RunFigures::of(&m, &result, 0.0);
        assert!(f.settling_time_5cm_s.is_some() && f.unformed.is_empty() && !f.unreachable(), "{f:?}");
    }
}
