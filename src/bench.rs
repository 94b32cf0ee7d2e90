//! `quadform bench`: how fast the lockstep loop is, honestly measured.
//!
//! The unit is the **vehicle-step**: one vehicle's share of a control tick plus one physics
//! step (with its onboard attitude law). A synthetic formation of N vehicles on a grid,
//! complete topology, leader on the paper's circle, runs through the real lockstep loop
//! ([`crate::lockstep::run`], sample recording off) for at least the requested wall time.
//! The figures go in docs/performance.md with the command that produced them.

use std::time::Instant;

use nalgebra::{UnitQuaternion, Vector3};
use quadform_sim::{Airframe, AttitudeGains, Profile, RigidBodyState};
use rayon::prelude::*;

use crate::control::{PositionGains, Topology};
use crate::lockstep::{self, RunOptions};
use crate::mission::{Mission, MissionVehicle};
use crate::trajectory::Trajectory;

/// A formation of `n` vehicles (the leader alone when n = 1) on a square grid 2 m apart
/// around the leader, each follower starting 0.3 m off its slot, flown at 1 kHz for
/// `duration_s`.
pub fn synthetic_mission(n: usize, realistic: bool, duration_s: f64) -> Mission {
    let n = n.max(1);
    let side = (n as f64).sqrt().ceil() as usize;
    let airframe = Airframe::paper();
    let trajectory = Trajectory::Circle {
        center_m: Vector3::new(0.0, 0.0, -10.0),
        radius_m: 1.0,
        angular_rate_radps: std::f64::consts::PI,
        phase_rad: 0.0,
        start_s: 0.0,
        ramp_s: 0.0,
    };
    let start = trajectory.sample(0.0);
    let vehicles = (0..n)
        .map(|i| {
            let offset = if i == 0 {
                Vector3::zeros()
            } else {
                Vector3::new(2.0 * (i % side) as f64, 2.0 * (i / side) as f64 + 2.0, 0.0)
            };
            let nudge = Vector3::new(0.3 * ((i * 7) % 5) as f64 / 5.0, -0.2, 0.1);
            let position_m = start.position_m + offset + if i == 0 { Vector3::zeros() } else { nudge };
            let initial_state = RigidBodyState {
                position_m,
                velocity_mps: if i == 0 { start.velocity_mps } else { Vector3::zeros() },
                attitude: UnitQuaternion::identity(),
                body_rate_radps: Vector3::zeros(),
            };
            MissionVehicle {
                id: (i + 1) as u32,
                network: (i / 255) as u16,
                system_id: (i % 255 + 1) as u8,
                initial_state,
                offset_m: offset,
                slot_m: offset,
            }
        })
        .collect();
    Mission {
        name: format!("bench-{n}"),
        description: String::new(),
        duration_s,
        control_rate_hz: 1000.0,
        physics_dt_s: 0.001,
        sample_rate_hz: 100.0,
        airframe,
        profile: if realistic { Profile::realistic(&airframe, 2.5) } else { Profile::ideal() },
        position_gains: if realistic {
            PositionGains { approach_accel_mps2: 3.0, ..PositionGains::paper() }
        } else {
            PositionGains::paper()
        },
        attitude_gains: AttitudeGains::default(),
        yaw_rad: 0.0,
        ground: None,
        leader: 0,
        vehicles,
        topology: Topology::Complete,
        formation_frame: crate::control::FormationFrame::Fixed,
        trajectory,
        centre_feedforward: crate::control::CentreFeedforward::Solved,
        setpoint_mode: crate::control::SetpointMode::Attitude,
        integral_gain: 0.0,
        feedback_turn_bound: crate::mission::FeedbackTurnBound::Sparse,
        setpoint_lead_s: 0.0,
        telemetry_filter: None,
        timeline: crate::mission::Timeline::default(),
        limits: crate::mission::Limits::default(),
        wind: quadform_sim::WindConfig::default(),
        sensor_noise: quadform_sim::SensorNoise::default(),
        autopilot: quadform_sim::FlightStack::Quadform,
        assign: crate::mission::SlotAssign::Id,
        sweep: crate::mission::sweep::SweepConfig::default(),
    }
}

/// One measurement.
#[derive(Clone, Copy, Debug)]
pub struct Timing {
    /// Vehicles in the formation.
    pub vehicles: usize,
    /// Vehicle-steps timed.
    pub vehicle_steps: u64,
    /// Lockstep runs timed.
    pub runs: usize,
    /// Wall time of the fastest run, s.
    pub best_run_s: f64,
    /// Median wall time of a run, s.
    pub median_run_s: f64,
    /// ns per vehicle-step, from the median run.
    pub ns_per_vehicle_step: f64,
}

/// Run `mission` in lockstep (no recording) until `min_seconds` of wall time have passed,
/// at least three times; report the median and best run.
pub fn time_runs(mission: &Mission, min_seconds: f64) -> Timing {
    let options = RunOptions { record_samples: false, ..RunOptions::default() };
    let mut times = Vec::new();
    let mut steps = 0;
    let started = Instant::now();
    while times.len() < 3 || started.elapsed().as_secs_f64() < min_seconds {
        let t0 = Instant::now();
        let r = lockstep::run(mission, options, &mut |_| {});
        times.push(t0.elapsed().as_secs_f64());
        steps = r.vehicle_steps;
        if times.len() >= 10_000 {
            break;
        }
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    Timing {
        vehicles: mission.vehicle_count(),
        vehicle_steps: steps,
        runs: times.len(),
        best_run_s: times[0],
        median_run_s: median,
        ns_per_vehicle_step: median * 1e9 / steps.max(1) as f64,
    }
}

/// Percentiles of the control tick alone (what a commander runs each period), ns.
#[derive(Clone, Copy, Debug)]
pub struct TickTiming {
    /// Vehicles in the formation.
    pub vehicles: usize,
    /// Ticks timed.
    pub ticks: usize,
    /// Median, 99th percentile and worst tick, ns.
    pub p50_ns: f64,
    /// 99th percentile, ns.
    pub p99_ns: f64,
    /// Worst, ns.
    pub max_ns: f64,
    /// Threads the tick ran on (the current rayon pool's when the formation is big enough for
    /// [`lockstep::PARALLEL_TICK_FROM`], else 1).
    pub threads: usize,
    /// CPU time of the whole process per tick (every thread's, so also the pool's share of
    /// the tick), median and 99th percentile, ns: what the tick costs whatever the machine's
    /// load; the physics between ticks is not counted.
    pub cpu_p50_ns: f64,
    /// 99th percentile of the process CPU time per tick, ns.
    pub cpu_p99_ns: f64,
    /// Mean iterations of the solved feed-forward loop per tick: acceleration, jerk.
    pub solve_iterations: [f64; 2],
}

/// Time `FormationController::tick` alone for `mission`'s formation, flying it in lockstep so
/// that every tick sees realistic states (the physics is not timed). `ticks` ticks at the
/// mission's control rate.
pub fn time_ticks(mission: &Mission, ticks: usize) -> TickTiming {
    let mut vehicles = lockstep::vehicles_for(mission);
    let mut controller = lockstep::controller_for(mission).with_parallel_from(lockstep::PARALLEL_TICK_FROM);
    let control_dt = 1.0 / mission.control_rate_hz;
    let steps = ((control_dt / mission.physics_dt_s).round() as usize).max(1);
    let mut states: Vec<RigidBodyState> = vehicles.iter().map(|v| v.state).collect();
    let mut times = Vec::with_capacity(ticks);
    let mut cpu = Vec::with_capacity(ticks);
    let mut iterations = [0.0; 2];
    for k in 0..ticks {
        for (s, v) in states.iter_mut().zip(&vehicles) {
            *s = v.reported_state();
        }
        let leader = mission.trajectory.sample(k as f64 * control_dt);
        let c0 = process_cpu_ns();
        let t0 = Instant::now();
        controller.tick(&states, &leader, mission.yaw_rad);
        times.push(t0.elapsed().as_nanos() as f64);
        cpu.push(process_cpu_ns() - c0);
        let [a, j] = controller.solve_iterations();
        iterations[0] += a as f64 / ticks as f64;
        iterations[1] += j as f64 / ticks as f64;
        for (v, c) in vehicles.iter_mut().zip(controller.commands()) {
            v.command(c.setpoint);
        }
        // The physics between ticks is not timed: on every thread of the pool.
        vehicles.par_iter_mut().with_min_len(64).for_each(|v| {
            for _ in 0..steps {
                v.step(mission.physics_dt_s);
            }
        });
    }
    times.sort_by(f64::total_cmp);
    cpu.sort_by(f64::total_cmp);
    let at = |v: &[f64], q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    let threads =
        if mission.vehicle_count() >= lockstep::PARALLEL_TICK_FROM { rayon::current_num_threads() } else { 1 };
    TickTiming {
        vehicles: mission.vehicle_count(),
        ticks,
        p50_ns: at(&times, 0.5),
        p99_ns: at(&times, 0.99),
        max_ns: at(&times, 1.0),
        threads,
        cpu_p50_ns: at(&cpu, 0.5),
        cpu_p99_ns: at(&cpu, 0.99),
        solve_iterations: iterations,
    }
}

/// This process's CPU time so far (every thread's), ns; 0 where the clock cannot be read.
fn process_cpu_ns() -> f64 {
    let mut t = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    if unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut t) } != 0 {
        return 0.0;
    }
    t.tv_sec as f64 * 1e9 + t.tv_nsec as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn synthetic_formations_are_valid_and_fly() {
        for n in [1, 2, 10, 37] {
            let m = synthetic_mission(n, true, 0.05);
            assert_eq!(m.vehicle_count(), n);
            let mut offsets: Vec<_> = m.vehicles.iter().map(|v| v.offset_m).collect();
            offsets.dedup();
            assert_eq!(offsets.len(), n, "distinct slots");
            let t = time_runs(&m, 0.0);
            assert_eq!(t.vehicle_steps, (n * 50) as u64);
            assert!(t.ns_per_vehicle_step > 0.0);
            let k = time_ticks(&m, 20);
            assert!(k.ticks == 20 && k.p50_ns <= k.p99_ns && k.p99_ns <= k.max_ns);
        }
    }
}
