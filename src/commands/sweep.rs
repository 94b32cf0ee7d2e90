//! `quadform sweep MISSION`: the shell around [`crate::sweep`] — the runs on a thread pool of
//! `--jobs` threads, the progress bar, sweep.csv, sweep-summary.json, the histograms and the
//! report. Every figure comes from the pure core; the rows are in run order whatever the
//! threads did, so the files do not depend on `--jobs`.

use std::fs;
use std::io::Write as _;
use std::path::Path;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;

use crate::cli::{Failure, SweepArgs};
use crate::mission::sweep::{check, SweepConfig};
use crate::mission::Mission;
use crate::sweep::{derive, run_one, RunRow, Spread, SweepSummary, CSV_HEADER};

/// sweep-summary.json: the summary and how the sweep ran.
#[derive(Serialize)]
struct SummaryFile<'a> {
    #[serde(flatten)]
    summary: &'a SweepSummary,
    /// The command that replays the worst run by closest approach.
    replay_worst_closest: Option<String>,
    /// The command that replays the worst run by formation error.
    replay_worst_formation_error: Option<String>,
    jobs: usize,
    wall_time_s: f64,
}

pub fn run(args: &SweepArgs) -> Result<(), Failure> {
    let mission = Mission::load(&args.mission).map_err(|e| Failure::input(e.to_string()))?;
    if let Some(problem) = mission.stack_problem() {
        return Err(Failure::input(format!("{}: {problem}", args.mission.display())));
    }
    let mut flags = args.ranges.config().map_err(Failure::input)?;
    if let Some(n) = args.runs {
        let n = i64::try_from(n).unwrap_or(i64::MAX);
        flags.runs = Some(check::runs(n).map_err(|(m, h)| Failure::input(format!("--runs: {m} ({h})")))?);
    }
    flags.seed = args.seed;
    let config = mission.sweep.overlay(&flags);
    if let Some(why) = config.refusal(mission.duration_s, mission.profile.drag_coefficient_nspm) {
        return Err(Failure::input(format!("{}: {why}", args.mission.display())));
    }
    if config.draws_link() && mission.control_rate_hz > crate::commands::fly::MAX_RATE_HZ {
        return Err(Failure::input(format!(
            "{}: control_rate_hz = {} is more than the commander streams (at most {} Hz); a link range flies each run as quadform fly does",
            args.mission.display(),
            mission.control_rate_hz,
            crate::commands::fly::MAX_RATE_HZ
        )));
    }
    if let (true, Some(problem)) = (config.draws_link(), mission.multi_network_problem()) {
        return Err(Failure::input(format!("{}: a link range flies the commander: {problem}", args.mission.display())));
    }
    // A sweep whose starts cannot be placed is refused before anything runs.
    derive(&mission, &config, config.run_seed(0))
        .map_err(|e| Failure::input(format!("{}: {e}", args.mission.display())))?;
    let jobs = args.jobs.map_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()), |j| j as usize);
    let out_dir = match &args.out {
        Some(d) => {
            fs::create_dir_all(d).map_err(|e| Failure::input(format!("cannot create {}: {e}", d.display())))?;
            d.clone()
        }
        None => super::simulate::new_out_dir(&format!("sweep-{}", mission.name))
            .map_err(|e| Failure::input(format!("cannot create a folder under out/: {e}")))?,
    };
    let runs = config.run_count();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| Failure::run(format!("cannot start {jobs} threads: {e}")))?;
    let bar = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(runs as u64) };
    if let Ok(style) = ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} runs, eta {eta}") {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(format!("sweeping {}", mission.name));

    let started = Instant::now();
    let results: Vec<Result<RunRow, String>> = pool.install(|| {
        (0..runs)
            .into_par_iter()
            .map(|k| {
                let row = run_one(&mission, &config, k);
                bar.inc(1);
                row
            })
            .collect()
    });
    let wall_s = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let rows: Vec<RunRow> = results.into_iter().collect::<Result<_, _>>().map_err(Failure::run)?;

    let summary = SweepSummary::of(&mission, &config, &rows);
    let replay = |seed: u64| replay_command(&args.mission, seed, &args.ranges.flags());
    let file = SummaryFile {
        summary: &summary,
        replay_worst_closest: summary.worst_closest.as_ref().map(|w| replay(w.seed)),
        replay_worst_formation_error: summary.worst_formation_error.as_ref().map(|w| replay(w.seed)),
        jobs,
        wall_time_s: wall_s,
    };
    write_outputs(&out_dir, &rows, &file)?;
    if args.plot {
        let path = out_dir.join("sweep-histograms.png");
        let errors: Vec<f64> = rows.iter().map(|r| r.figures.formation_error_p95_m).collect();
        let closest: Vec<f64> = rows.iter().filter_map(|r| r.figures.closest.map(|c| c.distance_m)).collect();
        let title = format!("sweep of \"{}\": {} runs", mission.name, rows.len());
        crate::record::plot::sweep_histograms(&path, &title, &errors, &closest)
            .map_err(|e| Failure::run(format!("drawing the histograms failed: {e:#}")))?;
        if !args.quiet {
            crate::say!("figure      {}", path.display());
        }
    }
    if !args.quiet {
        report(&summary, &rows, &file, &out_dir);
    }
    Ok(())
}

/// `quadform simulate MISSION --sweep-seed SEED [the range options]`.
fn replay_command(mission: &Path, seed: u64, flags: &[String]) -> String {
    let mut words = vec!["quadform".to_string(), "simulate".to_string(), shell_word(&mission.display().to_string())];
    words.push("--sweep-seed".to_string());
    words.push(seed.to_string());
    words.extend(flags.iter().map(|f| shell_word(f)));
    words.join(" ")
}

/// `w`, quoted for a POSIX shell when it needs it.
fn shell_word(w: &str) -> String {
    if !w.is_empty() && w.chars().all(|c| c.is_ascii_alphanumeric() || "-_./,=:+".contains(c)) {
        w.to_string()
    } else {
        format!("'{}'", w.replace('\'', "'\\''"))
    }
}

fn write_outputs(dir: &Path, rows: &[RunRow], summary: &SummaryFile) -> Result<(), Failure> {
    let io = |path: &Path, e: std::io::Error| Failure::run(format!("cannot write {}: {e}", path.display()));
    let csv_path = dir.join("sweep.csv");
    let mut text = String::with_capacity(128 * (rows.len() + 1));
    text.push_str(CSV_HEADER);
    text.push('\n');
    for r in rows {
        text.push_str(&r.csv());
        text.push('\n');
    }
    fs::File::create(&csv_path).and_then(|mut f| f.write_all(text.as_bytes())).map_err(|e| io(&csv_path, e))?;
    let json_path = dir.join("sweep-summary.json");
    let json = serde_json::to_string_pretty(summary)
        .map_err(|e| Failure::run(format!("cannot encode sweep-summary.json: {e}")))?;
    fs::write(&json_path, json + "\n").map_err(|e| io(&json_path, e))?;
    Ok(())
}

/// How many unreachable runs the report names (sweep.csv has them all).
const BLOCKED_LISTED: usize = 10;

fn report(s: &SweepSummary, rows: &[RunRow], file: &SummaryFile, dir: &Path) {
    let line = |name: &str, spread: &Spread, scale: f64, unit: &str| {
        let v = |x: Option<f64>| x.map_or("-".to_string(), |x| format!("{:.3}", x * scale));
        crate::say!(
            "{name:<22} min {} p50 {} p95 {} p99 {} max {} {unit} ({} runs)",
            v(spread.min),
            v(spread.p50),
            v(spread.p95),
            v(spread.p99),
            v(spread.max),
            spread.count
        );
    };
    crate::say!(
        "sweep       {}: {} runs (start {}, seeds {}…{}) in {:.2} s on {} threads",
        s.mission,
        s.runs,
        s.start,
        s.first_seed,
        s.first_seed.wrapping_add(s.runs.saturating_sub(1) as u64),
        file.wall_time_s,
        file.jobs
    );
    line("settling time (5 cm)", &s.settling_time_5cm_s, 1.0, "s");
    line(&format!("error p95 from {} s", s.error_from_s), &s.formation_error_p95_m, 100.0, "cm");
    line("error max", &s.formation_error_max_m, 100.0, "cm");
    line("closest approach", &s.closest_m, 100.0, "cm");
    line("peak tilt", &s.peak_tilt_deg, 1.0, "°");
    crate::say!(
        "runs        not settled {}, past a vehicle limit {}, diverged {}, flights failed {}, unreachable {}",
        s.not_settled,
        s.limits_exceeded,
        s.diverged,
        s.failed,
        s.unreachable
    );
    // The unreachable, by name (the first few): which run, which vehicle, since when.
    for r in rows.iter().filter(|r| r.figures.unreachable()).take(BLOCKED_LISTED) {
        crate::say!("unreachable run {} (seed {}): never settled; {}", r.run, r.seed, unreachable_names(&r.figures));
    }
    if let (Some(w), Some(cmd)) = (&s.worst_closest, &file.replay_worst_closest) {
        let d = w.value.map_or("-".to_string(), |d| format!("{:.3} cm", d * 100.0));
        crate::say!("worst       closest approach {d}: run {} (seed {}): {cmd}", w.run, w.seed);
    }
    if let (Some(w), Some(cmd)) = (&s.worst_formation_error, &file.replay_worst_formation_error) {
        let e = w.value.map_or("diverged".to_string(), |e| format!("p95 {:.3} cm", e * 100.0));
        crate::say!("worst       formation error {e}: run {} (seed {}): {cmd}", w.run, w.seed);
    }
    crate::say!("output      {}", dir.display());
}

/// For `simulate --sweep-seed`: the sweep settings of the mission's `[sweep]` and the options.
pub fn replay_config(mission: &Mission, flags: &crate::cli::SweepRangeArgs) -> Result<SweepConfig, Failure> {
    let config = mission.sweep.overlay(&flags.config().map_err(Failure::input)?);
    if let Some(why) = config.refusal(mission.duration_s, mission.profile.drag_coefficient_nspm) {
        return Err(Failure::input(why));
    }
    Ok(config)
}

/// Who did not reach their slots in an unreachable run, for the terminal report.
fn unreachable_names(f: &crate::sweep::RunFigures) -> String {
    let mut parts = Vec::new();
    if !f.blocked.is_empty() {
        parts.push(format!("vehicle(s) {} held by the separation filter from (id@s)", f.blocked.join(" ")));
    }
    if !f.unformed.is_empty() {
        parts.push(format!("vehicle(s) {} off their slots at the end (id:m)", f.unformed.join(" ")));
    }
    parts.join("; ")
}
