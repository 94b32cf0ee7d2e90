//! `quadform fly MISSION`: fly a mission's vehicles over MAVLink, then write what happened.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use crate::cli::{Failure, FlyArgs};
use crate::commander::shell::{fly, FlyOptions};
use crate::mission::Mission;
use crate::record::{csv, plot, summary::Summary};

pub fn run(args: &FlyArgs) -> Result<(), Failure> {
    let mission = Mission::load(&args.mission).map_err(|e| Failure::input(e.to_string()))?;
    let ports = args.ports.plan().map_err(Failure::input)?;
    if !(args.preflight_timeout_s.is_finite() && args.preflight_timeout_s > 0.0) {
        return Err(Failure::input("--preflight-timeout-s must be a positive number"));
    }
    let options = FlyOptions {
        ports,
        embedded: !args.external,
        quiet: args.quiet,
        log: args.log.clone(),
        preflight_timeout_s: args.preflight_timeout_s,
    };
    if !args.quiet {
        let where_ = if options.embedded { "the embedded simulator" } else { "external vehicles" };
        crate::say!(
            "quadform fly: {} ({} vehicles) on {where_}, {} Hz setpoints; Ctrl-C lands",
            mission.name,
            mission.vehicle_count(),
            mission.control_rate_hz
        );
    }
    let started = Instant::now();
    // Set by the commander's Ctrl-C handler: the flight then lands and ends, and is written as
    // usual (a user who aborts still wants the record), but the exit code says it was stopped.
    let stop = Arc::new(AtomicBool::new(false));
    let flight = fly(&mission, &options, stop.clone()).map_err(Failure::run)?;
    let stopped = stop.load(Ordering::Relaxed);
    let wall = started.elapsed().as_secs_f64();
    let mut summary = Summary::new(&mission, &flight.result, wall);
    summary.phases = flight.phases.clone();
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).map_err(|e| Failure::input(format!("cannot create {}: {e}", dir.display())))?;
        let csv_path = dir.join("trajectory.csv");
        let mut file =
            std::fs::File::create(&csv_path).map_err(|e| Failure::run(format!("{}: {e}", csv_path.display())))?;
        csv::write(&mut file, &flight.result.samples)
            .map_err(|e| Failure::run(format!("{}: {e}", csv_path.display())))?;
        let text = serde_json::to_string_pretty(&summary).map_err(|e| Failure::run(e.to_string()))?;
        std::fs::write(dir.join("summary.json"), text + "\n").map_err(|e| Failure::run(e.to_string()))?;
        if args.plot {
            plot::draw(dir, &mission, &flight.result)
                .map_err(|e| Failure::run(format!("drawing the figures failed: {e:#}")))?;
        }
        if !args.quiet {
            crate::say!("output      {}", dir.display());
        }
    }
    if !args.quiet {
        let cm = |k: &str| summary.formation_error_m.get(k).map_or("-".to_string(), |v| format!("{:.2} cm", v * 100.0));
        crate::say!(
            "formation   error at 2 s {}, 5 s {}, end {}; settled to 5 cm at {}",
            cm("2"),
            cm("5"),
            cm("end"),
            summary.settling_time_5cm_s.map_or("never".to_string(), |t| format!("{t:.2} s"))
        );
        for p in &summary.phases {
            crate::say!("phase       {:<10} {:7.2} → {:7.2} s", p.name, p.start_s, p.end_s);
        }
    }
    if stopped {
        return Err(Failure::interrupted("stopped by Ctrl-C; every vehicle landed and disarmed"));
    }
    Ok(())
}
