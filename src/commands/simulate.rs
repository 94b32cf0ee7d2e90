//! `quadform simulate MISSION [--out DIR] [--plot]`: lockstep run, then files.
//!
//! With any `--link-*` option the mission is flown instead as `fly` flies it — the real
//! commander and simulated MAVLink vehicles, in one process on simulated time
//! (`commander::inprocess`) — through the impaired link, so that a lossy, delayed flight is
//! reproducible from its seed. Without them nothing here changes: lockstep, byte for byte.
//!
//! `--sweep-seed S` replays run S of `quadform sweep` (docs/sweep.md): the mission is first
//! turned into that run's by [`crate::sweep::derive`] (and flown through its link when the
//! sweep has a link range), and sweep-run.csv gets its row.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

use crate::cli::{Failure, SimulateArgs};
use crate::lockstep::{self, RunOptions};
use crate::mission::Mission;
use crate::record::{csv, plot, summary::Summary};

/// Runs longer than this get a progress bar.
const PROGRESS_AFTER: Duration = Duration::from_millis(800);

pub fn run(args: &SimulateArgs) -> Result<(), Failure> {
    let mut mission = Mission::load(&args.mission).map_err(|e| Failure::input(e.to_string()))?;
    if let Some(stack) = args.autopilot {
        mission.autopilot = stack;
    }
    if let Some(problem) = mission.stack_problem() {
        return Err(Failure::input(format!("{}: {problem}", args.mission.display())));
    }
    let replay = match args.sweep_seed {
        None if args.sweep.any() => {
            return Err(Failure::input("the sweep range options (--start, --box-m, --wind-speed-mps, …) need --sweep-seed"))
        }
        None => None,
        Some(_) if args.link.any() => {
            return Err(Failure::input(
                "--sweep-seed takes its link from the sweep's --sweep-link-* ranges (or [sweep] link_*): drop the --link-* options",
            ))
        }
        Some(seed) => {
            let config = super::sweep::replay_config(&mission, &args.sweep)
                .map_err(|f| Failure::input(format!("{}: {}", args.mission.display(), f.message)))?;
            mission = crate::sweep::derive(&mission, &config, seed)
                .map_err(|e| Failure::input(format!("{}: {e}", args.mission.display())))?;
            Some((seed, config))
        }
    };
    if mission.trajectory.is_external() {
        // Nobody flies an external leader in lockstep: it holds where it starts.
        eprintln!(
            "note: the leader is external (flown by someone else in `quadform fly`); simulated, it hovers at its start position"
        );
    }
    for (name, v) in [("--sample-rate-hz", args.sample_rate_hz), ("--physics-dt-s", args.physics_dt_s)] {
        if let Some(x) = v {
            if !(x.is_finite() && x > 0.0) {
                return Err(Failure::input(format!("{name} must be a positive number, got {x}")));
            }
        }
    }
    if let Some(dt) = args.physics_dt_s {
        let ratio = 1.0 / (mission.control_rate_hz * dt);
        if ratio < 0.999_999 || (ratio - ratio.round()).abs() > 1e-6 {
            return Err(Failure::input(format!(
                "--physics-dt-s {dt} does not divide the control period 1/{} s",
                mission.control_rate_hz
            )));
        }
    }
    let out_dir = match &args.out {
        Some(d) => {
            fs::create_dir_all(d).map_err(|e| Failure::input(format!("cannot create {}: {e}", d.display())))?;
            d.clone()
        }
        None => {
            new_out_dir(&mission.name).map_err(|e| Failure::input(format!("cannot create a folder under out/: {e}")))?
        }
    };

    let sweep_link = replay.as_ref().and_then(|(seed, config)| crate::sweep::link_of(config, *seed));
    if args.link.any() || sweep_link.is_some() {
        if let Some(problem) = mission.multi_network_problem() {
            return Err(Failure::input(format!(
                "{}: the --link-* options fly the commander: {problem}",
                args.mission.display()
            )));
        }
        let link = match sweep_link {
            Some(link) => link,
            None => args.link.impairment().map_err(Failure::input)?,
        };
        return run_linked(args, mission, &out_dir, &link, replay.as_ref());
    }
    let options =
        RunOptions { physics_dt_s: args.physics_dt_s, sample_rate_hz: args.sample_rate_hz, record_samples: true };
    let started = Instant::now();
    let mut bar: Option<ProgressBar> = None;
    let quiet = args.quiet;
    let mut progress = |fraction: f64| {
        if quiet || started.elapsed() < PROGRESS_AFTER {
            return;
        }
        let b = bar.get_or_insert_with(|| {
            let b = ProgressBar::new(1000);
            if let Ok(style) = ProgressStyle::with_template("{msg} [{bar:40}] {percent:>3}% eta {eta}") {
                b.set_style(style.progress_chars("=> "));
            }
            b.set_message(format!("simulating {}", mission.name));
            b
        });
        b.set_position((fraction * 1000.0) as u64);
    };
    let pool = super::pool(args.jobs)?;
    let result = pool.install(|| lockstep::run(&mission, options, &mut progress));
    let wall = started.elapsed().as_secs_f64();
    if let Some(b) = bar {
        b.finish_and_clear();
    }

    let summary = Summary::new(&mission, &result, wall);
    write_outputs(&out_dir, &result, &summary, &mission.vehicles)?;
    if let Some((seed, config)) = &replay {
        write_sweep_row(&out_dir, &mission, (*seed, config), &result, None, quiet)?;
    }
    if args.plot {
        let files = plot::draw(&out_dir, &mission, &result)
            .map_err(|e| Failure::run(format!("drawing the figures failed: {e:#}")))?;
        if !quiet {
            for f in files {
                crate::say!("figure      {}", f.display());
            }
        }
    }
    if !quiet {
        print_report(&summary, &out_dir);
    }
    if let Some(w) = summary.separation_warning() {
        eprintln!("{w}");
    }
    if let Some((i, t)) = result.diverged {
        return Err(Failure::run(format!(
            "vehicle {} diverged at t = {t:.3} s (its state stopped being finite); the gains may be too high for the physics step, see docs/missions.md",
            mission.vehicles[i].id
        )));
    }
    Ok(())
}

/// sweep-run.csv: the sweep.csv row of run `seed` of the sweep `config`, flown as `result`
/// (`failure`: why an in-process flight failed). Its run column is the seed's index from the
/// sweep's first seed (empty when the seed is before it).
fn write_sweep_row(
    dir: &Path,
    mission: &Mission,
    (seed, config): (u64, &crate::mission::sweep::SweepConfig),
    result: &lockstep::RunResult,
    failure: Option<String>,
    quiet: bool,
) -> Result<(), Failure> {
    let window_s = crate::sweep::error_from_s(mission, config);
    let figures = crate::sweep::RunFigures { failure, ..crate::sweep::RunFigures::of(mission, result, window_s) };
    let index = seed.checked_sub(config.run_seed(0)).and_then(|k| usize::try_from(k).ok());
    let row = crate::sweep::RunRow { run: index.unwrap_or(0), seed, figures }.csv();
    let line = match index {
        Some(_) => row,
        None => row.split_once(',').map_or(row.clone(), |(_, rest)| format!(",{rest}")),
    };
    let path = dir.join("sweep-run.csv");
    fs::write(&path, format!("{}\n{line}\n", crate::sweep::CSV_HEADER))
        .map_err(|e| Failure::run(format!("cannot write {}: {e}", path.display())))?;
    if !quiet {
        crate::say!("sweep run   {line}");
    }
    Ok(())
}

fn write_outputs(
    dir: &Path,
    result: &lockstep::RunResult,
    summary: &Summary,
    vehicles: &[crate::mission::MissionVehicle],
) -> Result<(), Failure> {
    let io = |path: &Path, e: std::io::Error| Failure::run(format!("cannot write {}: {e}", path.display()));
    let csv_path = dir.join("trajectory.csv");
    let mut file = fs::File::create(&csv_path).map_err(|e| io(&csv_path, e))?;
    csv::write(&mut file, &result.samples, vehicles).map_err(|e| io(&csv_path, e))?;
    let json_path = dir.join("summary.json");
    let text =
        serde_json::to_string_pretty(summary).map_err(|e| Failure::run(format!("cannot encode summary.json: {e}")))?;
    fs::write(&json_path, text + "\n").map_err(|e| io(&json_path, e))?;
    Ok(())
}

/// A new folder `out/<name>-<n>` (the first n not taken).
pub(crate) fn new_out_dir(name: &str) -> std::io::Result<PathBuf> {
    let base = Path::new("out");
    fs::create_dir_all(base)?;
    let safe: String =
        name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect();
    for n in 1..100_000 {
        let dir = base.join(format!("{safe}-{n:03}"));
        match fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::other("too many runs under out/; clean it up"))
}

fn print_report(s: &Summary, dir: &Path) {
    let cm = |x: Option<&f64>| x.map_or("-".to_string(), |v| format!("{:.3} cm", v * 100.0));
    crate::say!("mission     {} ({} vehicles, leader {})", s.mission, s.vehicles, s.leader);
    crate::say!(
        "formation   error at 0.5 s {}, 1 s {}, 2 s {}, 5 s {}, end {}",
        cm(s.formation_error_m.get("0.5")),
        cm(s.formation_error_m.get("1")),
        cm(s.formation_error_m.get("2")),
        cm(s.formation_error_m.get("5")),
        cm(s.formation_error_m.get("end"))
    );
    crate::say!(
        "            settled to 5 cm at {}, centroid-to-leader at end {:.3} mm",
        s.settling_time_5cm_s.map_or("never".to_string(), |t| format!("{t:.3} s")),
        s.centroid_to_leader_end_m * 1000.0
    );
    let peak_thrust = s.per_vehicle.values().map(|v| v.peak_thrust_n).fold(0.0, f64::max);
    let peak_tilt = s.per_vehicle.values().map(|v| v.peak_tilt_deg).fold(0.0, f64::max);
    crate::say!(
        "vehicles    peak thrust {peak_thrust:.2} N, peak tilt {peak_tilt:.1}°, within limits: {}",
        if s.within_limits { "yes" } else { "NO" }
    );
    crate::say!("run         {} vehicle-steps in {:.1} ms", s.vehicle_steps, s.wall_time_s * 1000.0);
    crate::say!("output      {}", dir.display());
}

/// The mission flown by the commander and simulated MAVLink vehicles in-process, on simulated
/// time, through `link` (the `--link-*` options', or a replayed sweep run's); the outputs are
/// fly's (and, for a replay, sweep-run.csv).
fn run_linked(
    args: &SimulateArgs,
    mut mission: Mission,
    out_dir: &Path,
    link: &quadform_sim::link::impair::LinkImpairment,
    replay: Option<&(u64, crate::mission::sweep::SweepConfig)>,
) -> Result<(), Failure> {
    use crate::commander::flight::{CommanderConfig, Stage, STOPPED};
    use crate::commander::inprocess::{nodes_for, InProcess};
    use crate::commander::shell::ShellStats;
    use crate::record::summary::CommanderSummary;

    if mission.control_rate_hz > crate::commands::fly::MAX_RATE_HZ {
        return Err(Failure::input(format!(
            "{}: control_rate_hz = {} is more than the commander streams (at most {} Hz); --link-* flies the mission as quadform fly does",
            args.mission.display(),
            mission.control_rate_hz,
            crate::commands::fly::MAX_RATE_HZ
        )));
    }
    if let Some(dt) = args.physics_dt_s {
        mission.physics_dt_s = dt;
    }
    if let Some(hz) = args.sample_rate_hz {
        mission.sample_rate_hz = hz;
    }
    if !args.quiet {
        crate::say!(
            "quadform simulate: {} flown by the commander over in-process MAVLink, link {}",
            mission.name,
            crate::commands::sim::describe_link(link)
        );
    }
    let started = Instant::now();
    let nodes = nodes_for(&mission, mission.vehicle_count(), mission.attitude_gains);
    let swarm = InProcess::new(&mission, nodes, CommanderConfig::for_mission(&mission)).with_link_impairment(link);
    // Preflight, parameters and landing take their timeouts at most (15 + 10 + 90 s).
    let max_s = mission.duration_s + crate::sweep::LINKED_SLACK_S;
    let (flight, failure, swarm) = swarm
        .run(max_s, |_| false)
        .ok_or_else(|| Failure::run(format!("the flight did not end within {max_s:.0} s of simulated time")))?;
    let wall = started.elapsed().as_secs_f64();
    let stats = ShellStats {
        tick_s: swarm.tick_work_s.iter().filter(|(stage, _)| *stage == Stage::Formation).map(|&(_, s)| s).collect(),
        tick_cpu_s: swarm
            .tick_work_s
            .iter()
            .zip(&swarm.tick_cpu_s)
            .filter(|((stage, _), _)| *stage == Stage::Formation)
            .map(|(_, &c)| c)
            .collect(),
        ..ShellStats::default()
    };
    let mut summary = Summary::new(&mission, &flight.result, wall);
    summary.phases = flight.phases.clone();
    let mut commander = CommanderSummary::new(&flight, &stats, mission.control_rate_hz);
    commander.link = swarm.link_stats().map(|l| crate::record::summary::LinkSummary::new(link, &l));
    summary.commander = Some(commander);
    write_outputs(out_dir, &flight.result, &summary, &mission.vehicles)?;
    if let Some((seed, config)) = replay {
        write_sweep_row(out_dir, &mission, (*seed, config), &flight.result, failure.clone(), args.quiet)?;
    }
    if args.plot && !flight.result.samples.is_empty() {
        plot::draw(out_dir, &mission, &flight.result)
            .map_err(|e| Failure::run(format!("drawing the figures failed: {e:#}")))?;
    }
    if !args.quiet {
        print_report(&summary, out_dir);
        for p in &summary.phases {
            crate::say!("phase       {:<10} {:7.2} → {:7.2} s", p.name, p.start_s, p.end_s);
        }
        if let Some(l) = swarm.link_stats() {
            crate::say!("link        {l}");
        }
    }
    if let Some(w) = summary.separation_warning() {
        eprintln!("{w}");
    }
    match failure {
        Some(why) if why == STOPPED => Err(Failure::interrupted(why)),
        Some(why) => Err(Failure::run(why)),
        None => Ok(()),
    }
}
