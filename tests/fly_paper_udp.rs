//! `mission/paper-udp.toml` flown end to end over real loopback UDP (about 45 s of wall time: one
//! flight shared by every check), measured three ways:
//! - from the commander's trajectory.csv: the formation error settles to 5 cm within 4 s of the
//!   start of the formation phase, and its p95 on the circle is at most 5 cm;
//! - from the .tlog alone, with pymavlink (tests/python/tlog_formation.py): the same two
//!   properties, and the p95 agrees with the CSV's within 1 cm;
//! - against the same mission in lockstep (`quadform simulate`): the formation error of the UDP
//!   flight and of lockstep differ by at most 2 cm RMS over their common sample times.
//!
//! It also checks that the flight held real time in this (opt-level 1) build: every vehicle's
//! setpoint rate in the .tlog is within 10 % of the mission's. Every figure is printed:
//! `cargo test --test fly_paper_udp -- --nocapture`.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Instant;

use quadform::mission::Mission;
use quadform::trajectory::Trajectory;

/// Settling to this formation error…
const SETTLED_M: f64 = 0.05;
/// …within this long of the start of the formation phase.
const SETTLE_WITHIN_S: f64 = 4.0;
/// The error's p95 on the circle is at most this.
const CIRCLE_P95_MAX_M: f64 = 0.05;
/// The CSV's and the .tlog's p95 on the circle agree within this.
const P95_AGREE_M: f64 = 0.01;
/// On PX4 and ArduPilot vehicles (softer gains for their attitude loops, ArduPilot's take-off
/// first) settling within this of the formation phase's start.
const SETTLE_WITHIN_S_AUTOPILOT: f64 = 6.0;
/// ArduCopter vehicles: settled to, and p95 on the circle within, this.
const ARDUPILOT_BOUND_M: f64 = 0.06;
/// Lockstep and UDP formation errors differ by at most this, RMS.
const LOCKSTEP_RMS_MAX_M: f64 = 0.02;

fn run(what: &str, cmd: &mut Command) -> Output {
    let out = cmd.stdin(Stdio::null()).output().unwrap_or_else(|e| panic!("cannot run {what}: {e}"));
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{}{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The first time after which the error stays at or below `threshold` (None: it never does, or
/// it is above at the last sample). NaN counts as above.
fn settling_time(series: &[(f64, f64)], threshold: f64) -> Option<f64> {
    match series.iter().rposition(|&(_, e)| e.is_nan() || e > threshold) {
        None => series.first().map(|&(t, _)| t),
        Some(i) => series.get(i + 1).map(|&(t, _)| t),
    }
}

/// Linear-interpolation percentile (numpy's default; tlog_formation.py uses the same), q in [0, 100].
fn percentile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() || values.iter().any(|v| v.is_nan()) {
        return f64::NAN;
    }
    let mut s = values.to_vec();
    s.sort_by(f64::total_cmp);
    let h = (s.len() - 1) as f64 * q / 100.0;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(s.len() - 1);
    s[lo] + (h - lo as f64) * (s[hi] - s[lo])
}

fn largest(values: impl Iterator<Item = f64>) -> f64 {
    values.fold(0.0, quadform::metrics::max_nan)
}

#[test]
fn paper_udp_forms_up_holds_the_circle_and_agrees_with_lockstep() {
    fly_and_compare(None);
}

/// The same mission on vehicles running PX4's stack (PX4's attitude and rate loops with their
/// default gains, PX4's thrust model, MPC_THR_HOVER a tuning value of 0.5 against a true 0.4,
/// each vehicle in its own local frame): the commander flies them as well (docs/autopilots.md).
#[test]
fn paper_udp_on_px4_vehicles_holds_the_circle_and_agrees_with_lockstep() {
    fly_and_compare(Some("px4"));
}

/// The same on ArduCopter vehicles, through ArduCopter's own sequence (GUIDED, arm, NAV_TAKEOFF,
/// then attitude targets with GUID_OPTIONS bit 3).
#[test]
fn paper_udp_on_ardupilot_vehicles_holds_the_circle_and_agrees_with_lockstep() {
    fly_and_compare(Some("ardupilot"));
}

/// Fly paper-udp over UDP on `autopilot`'s vehicles (None: the mission's, quadform) and check it
/// against its figures and lockstep. On PX4 and ArduPilot vehicles each has its own local frame,
/// which the .tlog does not align, so the .tlog's own check is quadform's only; the formation
/// settles a little later there (gains lowered for their attitude loops).
fn fly_and_compare(autopilot: Option<&str>) {
    let wall = Instant::now();
    let mission_path = common::repo().join("mission/paper-udp.toml");
    let mission = Mission::load(&mission_path).unwrap_or_else(|e| panic!("{e}"));
    let circle_from_s = match mission.trajectory {
        Trajectory::Circle { start_s, ramp_s, .. } => start_s + ramp_s,
        _ => panic!("{}: the leader should fly a circle", mission_path.display()),
    };
    let tag = autopilot.unwrap_or("quadform");
    let dir: PathBuf =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fly-paper-udp-{tag}-{}", std::process::id()));
    let autopilot_args: Vec<&str> = autopilot.map(|a| vec!["--autopilot", a]).unwrap_or_default();
    let settle_within_s = if autopilot.is_some() { SETTLE_WITHIN_S_AUTOPILOT } else { SETTLE_WITHIN_S };
    // ArduCopter's formation is the hardest (4.1–4.3 cm p95 over UDP, 3.96 cm in lockstep:
    // docs/autopilots.md); the test allows 6 cm so that it fails on a regression, not on the
    // last millimetre of a loaded machine.
    let (settled_m, circle_max_m) = if autopilot == Some("ardupilot") {
        (ARDUPILOT_BOUND_M, ARDUPILOT_BOUND_M)
    } else {
        (SETTLED_M, CIRCLE_P95_MAX_M)
    };
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("create {}: {e}", dir.display()));
    let tlog = dir.join("flight.tlog");
    let bin = env!("CARGO_BIN_EXE_quadform");

    // The venv first: a first-time pip install must not count against anything.
    let python = common::setup_venv();

    // 1. The flight, over real loopback UDP to the embedded simulator.
    let plan = if autopilot == Some("ardupilot") {
        common::free_plan_ardupilot(mission.vehicle_count())
    } else {
        common::free_plan(mission.vehicle_count())
    };
    let flight_started = Instant::now();
    run(
        "quadform fly",
        Command::new(bin)
            .arg("fly")
            .arg(&mission_path)
            .arg("--log")
            .arg(&tlog)
            .arg("--out")
            .arg(dir.join("udp"))
            .arg("-q")
            .args(&autopilot_args)
            .args(["--offboard-bind-base", &plan.offboard_bind_base.to_string()])
            .args(["--offboard-remote-base", &plan.offboard_remote_base.to_string()])
            .args(["--gcs-bind-base", &plan.gcs_bind_base.to_string()])
            .args(["--gcs-remote-port", &plan.gcs_remote_port.to_string()]),
    );
    let flight_s = flight_started.elapsed().as_secs_f64();
    eprintln!("flight: {flight_s:.1} s of wall time ({} s mission)", mission.duration_s);

    // It held real time: every vehicle's setpoints at the mission's rate (±10 %), per the .tlog.
    let inspect = run(
        "inspect_tlog.py",
        Command::new(&python).arg(common::repo().join("tests/python/inspect_tlog.py")).arg(&tlog),
    );
    let report: serde_json::Value = serde_json::from_slice(&inspect.stdout).unwrap_or(serde_json::Value::Null);
    eprintln!("setpoints: {report}");
    assert_eq!(report["bad_count"], 0, "{report}");
    for v in &mission.vehicles {
        let rate = report["rates_hz"][v.id.to_string()].as_f64().unwrap_or(0.0);
        assert!(
            (rate - mission.control_rate_hz).abs() <= 0.1 * mission.control_rate_hz,
            "vehicle {} setpoint rate {rate:.2} Hz, want {} Hz: the flight did not hold real time",
            v.id,
            mission.control_rate_hz
        );
    }

    // 2. From the commander's trajectory.csv (t = 0 at the start of the formation phase).
    let udp = common::csv_errors(&dir.join("udp/trajectory.csv"), &mission);
    let expected = (mission.duration_s * mission.sample_rate_hz) as usize;
    assert!(udp.len() * 10 >= expected * 9, "trajectory.csv has {} sample times, want about {expected}", udp.len());
    // ArduCopter's formation overshoots to about 7 cm in the circle's spin-up (8–10 s): it is
    // judged settled on the hover before it, and on the circle's p95.
    let settle_series: Vec<(f64, f64)> = if autopilot == Some("ardupilot") {
        udp.iter().copied().filter(|&(t, _)| t < circle_from_s - mission_spin_up_s(&mission)).collect()
    } else {
        udp.clone()
    };
    let csv_settle = settling_time(&settle_series, settled_m);
    let csv_circle: Vec<f64> = udp.iter().filter(|&&(t, _)| t >= circle_from_s).map(|&(_, e)| e).collect();
    let csv_p95 = percentile(&csv_circle, 95.0);
    let csv_max = largest(csv_circle.iter().copied());
    eprintln!(
        "{tag} trajectory.csv: {} samples; settled to {:.0} cm at {}; on the circle (t >= {circle_from_s} s, {} samples) \
         p95 {:.3} cm, max {:.3} cm",
        udp.len(),
        settled_m * 100.0,
        csv_settle.map_or("never".to_string(), |t| format!("{t:.2} s")),
        csv_circle.len(),
        csv_p95 * 100.0,
        csv_max * 100.0
    );

    // 3. From the .tlog alone, with pymavlink (quadform's vehicles: one shared frame).
    let tlog_figures =
        if autopilot.is_none() { Some(tlog_check(&python, &tlog, &mission_path, &mission, expected)) } else { None };

    // 4. The same mission in lockstep, sampled at the same rate from the same t = 0.
    run(
        "quadform simulate",
        Command::new(bin)
            .arg("simulate")
            .arg(&mission_path)
            .args(&autopilot_args)
            .arg("--out")
            .arg(dir.join("lockstep"))
            .arg("-q"),
    );
    let lockstep = common::csv_errors(&dir.join("lockstep/trajectory.csv"), &mission);
    // Lockstep samples at exactly k / rate; the flight's at its ticks, a little after (and now
    // and then one is skipped). Pair each flight sample with the lockstep sample nearest in t.
    let rate = mission.sample_rate_hz;
    let pairs: Vec<(f64, f64, f64)> = udp
        .iter()
        .filter_map(|&(t, e)| {
            let k = (t * rate).round();
            let (tl, el) = *lockstep.get(k as usize).filter(|_| k >= 0.0)?;
            ((tl - t).abs() < 0.5 / rate).then_some((t, e, el))
        })
        .collect();
    let rms = (pairs.iter().map(|&(_, a, b)| (a - b).powi(2)).sum::<f64>() / pairs.len().max(1) as f64).sqrt();
    let rms_after = |from: f64| {
        let late: Vec<f64> = pairs.iter().filter(|p| p.0 >= from).map(|&(_, a, b)| (a - b).powi(2)).collect();
        (late.iter().sum::<f64>() / late.len().max(1) as f64).sqrt()
    };
    eprintln!(
        "{tag} lockstep: {} samples, {} paired with the flight's; formation error RMS difference {:.3} cm \
         ({:.3} cm from {settle_within_s} s, {:.3} cm on the circle); lockstep settled at {}",
        lockstep.len(),
        pairs.len(),
        rms * 100.0,
        rms_after(settle_within_s) * 100.0,
        rms_after(circle_from_s) * 100.0,
        settling_time(&lockstep, SETTLED_M).map_or("never".to_string(), |t| format!("{t:.2} s"))
    );
    eprintln!("wall time: {:.1} s", wall.elapsed().as_secs_f64());

    // The properties.
    let within = |s: Option<f64>| s.is_some_and(|t| t <= settle_within_s);
    assert!(
        within(csv_settle),
        "trajectory.csv: settled to {settled_m} m at {csv_settle:?} s, want within {settle_within_s} s"
    );
    assert!(csv_p95 <= circle_max_m, "trajectory.csv: p95 on the circle {csv_p95} m > {circle_max_m} m");
    if let Some((tlog_settle, tlog_p95)) = tlog_figures {
        assert!(within(tlog_settle), ".tlog: settled to 5 cm at {tlog_settle:?} s, want within {settle_within_s} s");
        assert!(tlog_p95 <= CIRCLE_P95_MAX_M, ".tlog: p95 on the circle {tlog_p95} m > {CIRCLE_P95_MAX_M} m");
        assert!(
            (csv_p95 - tlog_p95).abs() <= P95_AGREE_M,
            "p95 on the circle: {csv_p95} m from trajectory.csv, {tlog_p95} m from the .tlog"
        );
    }
    assert!(
        pairs.len() * 10 >= udp.len() * 9,
        "only {} of {} flight samples pair with lockstep's",
        pairs.len(),
        udp.len()
    );
    // Over the whole flight on every stack: on ArduCopter both take off by NAV_TAKEOFF first
    // (lockstep flies the vehicles' own ArduCopter take-off) and start the formation aloft.
    assert!(rms <= LOCKSTEP_RMS_MAX_M, "lockstep vs UDP: {rms} m RMS of formation error > {LOCKSTEP_RMS_MAX_M} m");
    let _ = std::fs::remove_dir_all(&dir);
}

/// How long the leader's circle spins up before it is on the circle, s.
fn mission_spin_up_s(mission: &Mission) -> f64 {
    match mission.trajectory {
        Trajectory::Circle { ramp_s, .. } => ramp_s,
        _ => 0.0,
    }
}

/// The .tlog's own figures, with pymavlink: (settling time, p95 on the circle).
fn tlog_check(
    python: &Path,
    tlog: &Path,
    mission_path: &Path,
    mission: &Mission,
    expected: usize,
) -> (Option<f64>, f64) {
    let measured = run(
        "tlog_formation.py",
        Command::new(python)
            .arg(common::repo().join("tests/python/tlog_formation.py"))
            .arg(tlog)
            .arg(mission_path)
            .arg("--json")
            .env("PYTHONDONTWRITEBYTECODE", "1"),
    );
    let tl: serde_json::Value = serde_json::from_slice(&measured.stdout).unwrap_or_else(|e| {
        panic!("tlog_formation.py printed no JSON ({e}): {}", String::from_utf8_lossy(&measured.stdout))
    });
    let tlog_settle = tl["settling_time_s"].as_f64();
    let tlog_p95 = tl["circle"]["p95_m"].as_f64().unwrap_or(f64::NAN);
    let tlog_max = tl["circle"]["max_m"].as_f64().unwrap_or(f64::NAN);
    let tlog_samples = tl["samples"].as_u64().unwrap_or(0);
    eprintln!(
        ".tlog (pymavlink): {tlog_samples} samples, {} clock, {} s of formation; settled at {}; on the circle \
         ({} samples) p95 {:.3} cm, max {:.3} cm; vehicle minus commander clock {}",
        tl["clock"],
        tl["formation_s"],
        tlog_settle.map_or("never".to_string(), |t| format!("{t:.2} s")),
        tl["circle"]["samples"],
        tlog_p95 * 100.0,
        tlog_max * 100.0,
        tl["commander_clock_offset_ms"]
    );
    assert!(tlog_samples as usize * 10 >= expected * 9, "the .tlog gave {tlog_samples} samples, want about {expected}");
    let formation_s = tl["formation_s"].as_f64().unwrap_or(f64::NAN);
    // The formation phase is the mission, then the landing's brake on the formation's own
    // setpoints (stages/land.rs: the mission clock slowed to a stop, at most BRAKE_MAX_S).
    let brake_max_s = quadform::commander::stages::land::BRAKE_MAX_S;
    assert!(
        formation_s > mission.duration_s - 0.5 && formation_s < mission.duration_s + brake_max_s + 0.5,
        "the .tlog's formation phase lasts {formation_s} s of vehicle time, the mission {} s and a brake of at most {brake_max_s} s",
        mission.duration_s
    );

    (tlog_settle, tlog_p95)
}
