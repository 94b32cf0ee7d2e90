//! `quadform check MISSION…`: validate missions and say what each will do, before it flies.
//!
//! The shell around [`crate::check`]: load each mission, time a few control periods of it to
//! see how much of it a quick lockstep run can afford in the time budget, run that, and print
//! the report (text, or `--json`). Every mission is checked even when an earlier one fails;
//! each failure is one `error:` line on stderr, and the exit code is the worst: 2 for an
//! invalid mission, 1 for a quick run that went past a limit or diverged.

use std::time::Instant;

use crate::check::{self, Outcome, QuickRun, Report};
use crate::cli::{CheckArgs, Failure};
use crate::lockstep::{self, RunOptions};
use crate::mission::Mission;

/// Control periods first timed to measure the speed of a mission before planning its quick run.
const CALIBRATION_PERIODS: f64 = 3.0;

pub fn run(args: &CheckArgs) -> Result<(), Failure> {
    if !(args.budget_s.is_finite() && args.budget_s > 0.0) {
        return Err(Failure::input(format!("--budget-s must be a positive number of seconds, got {}", args.budget_s)));
    }
    let mut outcomes = Vec::new();
    let mut failures = Vec::new();
    for path in &args.missions {
        let shown = path.display().to_string();
        let mission = match Mission::load(path) {
            Ok(m) => m,
            Err(e) => {
                failures.push(Failure::input(e.to_string()));
                outcomes.push(Outcome::invalid(&shown, &e));
                continue;
            }
        };
        let mut report = Report::new(&mission);
        if !args.no_run {
            let q = quick_run(&mission, if args.full { f64::INFINITY } else { args.budget_s });
            if let Some(d) = q.diverged {
                failures.push(Failure::run(format!(
                    "{shown}: vehicle {} diverged at t = {:.3} s in the quick run (its state stopped being finite); the gains may be too high for the physics step",
                    d.vehicle, d.t_s
                )));
            } else if !q.within_limits {
                failures.push(Failure::run(format!(
                    "{shown}: the quick run goes past the vehicle limits (vehicles {}); see docs/saturation.md",
                    check::id_ranges(&q.over_limits)
                )));
            }
            report.quick_run = Some(q);
        }
        if !args.json {
            crate::say!("{}", report.text(&shown));
        }
        outcomes.push(Outcome::valid(&shown, report));
    }
    if args.json {
        let text = serde_json::to_string_pretty(&outcomes)
            .map_err(|e| Failure::run(format!("cannot encode the report as JSON: {e}")))?;
        crate::say!("{text}");
    }
    // One `error:` line per failure; the last goes back to main with the worst exit code.
    let code = failures.iter().map(|f| f.code).max();
    let Some(mut last) = failures.pop() else { return Ok(()) };
    for f in &failures {
        eprintln!("error: {}", f.message);
    }
    last.code = code.unwrap_or(last.code);
    Err(last)
}

/// Time the first control periods, then run as much of the mission as `budget_s` allows.
fn quick_run(mission: &Mission, budget_s: f64) -> QuickRun {
    // The first ticks are the slowest (cold caches, every vehicle far from its slot): time
    // four times as many until the timing itself took a twentieth of the budget.
    let mut probe = mission.clone();
    let mut periods = CALIBRATION_PERIODS;
    let ns_per_vehicle_step = loop {
        probe.duration_s = (periods / mission.control_rate_hz).min(mission.duration_s);
        let started = Instant::now();
        let r = lockstep::run(&probe, RunOptions { record_samples: false, ..RunOptions::default() }, &mut |_| {});
        let wall_s = started.elapsed().as_secs_f64();
        let done = !budget_s.is_finite() || wall_s >= budget_s / 20.0 || probe.duration_s >= mission.duration_s;
        if done || r.diverged.is_some() {
            break wall_s * 1e9 / r.vehicle_steps.max(1) as f64;
        }
        periods *= 4.0;
    };

    let plan = check::plan(mission, ns_per_vehicle_step, budget_s);
    let mut shortened = mission.clone();
    shortened.duration_s = plan.duration_s;
    let options = RunOptions { sample_rate_hz: Some(plan.sample_rate_hz), ..RunOptions::default() };
    let started = Instant::now();
    let result = lockstep::run(&shortened, options, &mut |_| {});
    QuickRun::new(&shortened, &result, &plan, started.elapsed().as_secs_f64())
}
