//! `quadform bench`: print ns per vehicle-step for the requested formation sizes.

use crate::bench::{synthetic_mission, time_runs, time_ticks};
use crate::cli::{BenchArgs, Failure};
use crate::commander::flight::{CommanderConfig, Stage};
use crate::commander::inprocess::{nodes_for, InProcess};
use crate::mission::Mission;
use crate::record::summary::Percentiles;

pub fn run(args: &BenchArgs) -> Result<(), Failure> {
    super::pool(args.jobs)?.install(|| bench(args))
}

fn bench(args: &BenchArgs) -> Result<(), Failure> {
    let realistic = match args.profile.as_str() {
        "ideal" => false,
        "realistic" => true,
        other => return Err(Failure::input(format!("--profile must be ideal or realistic, not {other}"))),
    };
    if !(args.seconds.is_finite() && args.seconds >= 0.0) {
        return Err(Failure::input("--seconds must be a non-negative number"));
    }
    crate::say!("quadform bench: lockstep control tick + physics step, release build = {}", !cfg!(debug_assertions));
    if let Some(path) = &args.mission {
        let mission = Mission::load(path).map_err(|e| Failure::input(e.to_string()))?;
        let t = time_runs(&mission, args.seconds);
        crate::say!(
            "mission {:<20} {:>4} vehicles {:>9} vehicle-steps  median {:>8.3} ms  best {:>8.3} ms  ({} runs)  {:>6.1} ns/vehicle-step",
            mission.name,
            t.vehicles,
            t.vehicle_steps,
            t.median_run_s * 1e3,
            t.best_run_s * 1e3,
            t.runs,
            t.ns_per_vehicle_step
        );
    }
    if let Some(path) = &args.commander {
        let mission = Mission::load(path).map_err(|e| Failure::input(e.to_string()))?;
        crate::say!(
            "commander   flying {} ({} vehicles) in-process on simulated time: decode, sequence, control core, encode…",
            mission.name,
            mission.vehicle_count()
        );
        let gains = mission.attitude_gains;
        let config = CommanderConfig::for_mission(&mission);
        let swarm = InProcess::new(&mission, nodes_for(&mission, mission.vehicle_count(), gains), config);
        let limit_s = mission.duration_s + 120.0;
        let Some((flight, failure, swarm)) = swarm.run(limit_s, |_| false) else {
            return Err(Failure::run(format!("the in-process flight did not end within {limit_s} s")));
        };
        if let Some(why) = failure {
            return Err(Failure::run(format!("the in-process flight failed: {why}")));
        }
        let in_formation: Vec<bool> = swarm.tick_work_s.iter().map(|(stage, _)| *stage == Stage::Formation).collect();
        let work: Vec<f64> =
            swarm.tick_work_s.iter().filter(|(stage, _)| *stage == Stage::Formation).map(|(_, s)| *s).collect();
        let cpu: Vec<f64> = swarm.tick_cpu_s.iter().zip(&in_formation).filter(|(_, f)| **f).map(|(s, _)| *s).collect();
        let p = Percentiles::of_seconds(&work);
        let c = Percentiles::of_seconds(&cpu);
        let sent: u64 = flight.setpoints_sent.iter().sum();
        crate::say!(
            "commander tick, {} vehicles, {} formation ticks at {} Hz: p50 {:.1} µs, p95 {:.1} µs, p99 {:.1} µs, max {:.1} µs; {} setpoints",
            mission.vehicle_count(),
            p.count,
            mission.control_rate_hz,
            p.p50,
            p.p95,
            p.p99,
            p.max,
            sent
        );
        crate::say!(
            "commander tick's CPU time (its thread's own, without preemption): p50 {:.1} µs, p95 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
            c.p50,
            c.p95,
            c.p99,
            c.max
        );
        let part = |k: usize| {
            let v: Vec<f64> =
                swarm.tick_cpu_parts_s.iter().zip(&in_formation).filter(|(_, f)| **f).map(|(p, _)| p[k]).collect();
            Percentiles::of_seconds(&v)
        };
        let (decode, step, encode) = (part(0), part(1), part(2));
        crate::say!(
            "  of which: decode {:.1} / {:.1} µs, sequence and control core {:.1} / {:.1} µs, encode {:.1} / {:.1} µs (p50 / p99)",
            decode.p50,
            decode.p99,
            step.p50,
            step.p99,
            encode.p50,
            encode.p99
        );
    }
    if let Some(n) = args.tick_vehicles {
        if n == 0 || n > 100_000 {
            return Err(Failure::input("--tick-vehicles takes a size from 1 to 100000"));
        }
        // A commander's tick at 50 Hz: the control core alone, on a flying formation.
        let mut mission = synthetic_mission(n, realistic, 10.0);
        mission.control_rate_hz = 50.0;
        let t = time_ticks(&mission, 500);
        crate::say!(
            "control tick alone, {n} vehicles ({} profile), 500 ticks at 50 Hz on {} thread{}: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs; process CPU per tick p50 {:.1} µs, p99 {:.1} µs; feed-forward solve {:.2} + {:.2} iterations a tick",
            args.profile,
            t.threads,
            if t.threads == 1 { "" } else { "s" },
            t.p50_ns / 1e3,
            t.p99_ns / 1e3,
            t.max_ns / 1e3,
            t.cpu_p50_ns / 1e3,
            t.cpu_p99_ns / 1e3,
            t.solve_iterations[0],
            t.solve_iterations[1]
        );
    }
    for &n in &args.vehicles {
        if n == 0 || n > 100_000 {
            return Err(Failure::input("--vehicles takes sizes from 1 to 100000"));
        }
        // About two million vehicle-steps per run, at least 50 ticks.
        let duration = (2_000_000.0 / n as f64 / 1000.0).clamp(0.05, 2.0);
        let mission = synthetic_mission(n, realistic, duration);
        let t = time_runs(&mission, args.seconds);
        crate::say!(
            "{:>5} vehicles ({:>9} profile) {:>9} vehicle-steps/run, {:>5} runs: {:>6.1} ns/vehicle-step = {:>5.2} M vehicle-steps/s on one core",
            n,
            args.profile,
            t.vehicle_steps,
            t.runs,
            t.ns_per_vehicle_step,
            1e3 / t.ns_per_vehicle_step
        );
    }
    Ok(())
}
