//! The `quadform` binary, run as a user would: outputs, their schema, and error reporting.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_quadform"))
}

fn mission(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("mission").join(name)
}

/// A fresh folder under the target dir, unique per test and process.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// A shipped mission with `edits` (from, to) applied, written to a scratch folder as
/// `<test>/<test>.toml`; the path and the text.
fn edited(test: &str, base: &str, edits: &[(&str, &str)]) -> (PathBuf, String) {
    let dir = scratch(test);
    let _ = std::fs::create_dir_all(&dir);
    let path = dir.join(format!("{test}.toml"));
    let mut text = std::fs::read_to_string(mission(base)).unwrap_or_default();
    for (from, to) in edits {
        assert!(text.contains(from), "{base} has no {from:?}");
        text = text.replace(from, to);
    }
    let _ = std::fs::write(&path, &text);
    (path, text)
}

#[test]
fn simulate_writes_the_trajectory_and_the_summary() {
    let out = scratch("simulate");
    let status = bin().args(["simulate", "--quiet", "--out"]).arg(&out).arg(mission("paper.toml")).status();
    assert!(status.is_ok_and(|s| s.success()));
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap_or_default();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t,id,x,y,z,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz,thrust,ref_x,ref_y,ref_z"));
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap_or(f64::NAN)).collect()).collect();
    // 100 Hz over 9.5 s, t = 0 included, five vehicles.
    assert_eq!(rows.len(), 951 * 5);
    assert!(rows.iter().all(|r| r.len() == 19 && r.iter().all(|v| v.is_finite())));
    assert_eq!(rows[4][1], 5.0, "ids are MAVLink system ids, 1-based, leader included");
    assert!((rows[rows.len() - 1][0] - 9.5).abs() < 1e-9);
    // Unit quaternions, w first.
    for r in &rows {
        let n = (r[8] * r[8] + r[9] * r[9] + r[10] * r[10] + r[11] * r[11]).sqrt();
        assert!((n - 1.0).abs() < 1e-5);
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap_or_default())
            .unwrap_or(serde_json::Value::Null);
    assert_eq!(summary["leader"], 5);
    assert_eq!(summary["offsets"]["2"], serde_json::json!([-0.5, 0.0, 0.0]));
    for t in ["0.5", "1", "2", "5", "end"] {
        assert!(summary["formation_error_m"][t].is_number(), "formation error at {t}");
    }
    assert!(summary["settling_time_5cm_s"].is_number());
    assert!(summary["per_vehicle"]["3"]["peak_thrust_n"].is_number());
    assert!(summary["per_vehicle"]["3"]["peak_tilt_deg"].is_number());
}

#[test]
fn plot_draws_the_papers_figures() {
    let out = scratch("plot");
    let status = bin().args(["simulate", "--quiet", "--plot", "--out"]).arg(&out).arg(mission("paper.toml")).status();
    assert!(status.is_ok_and(|s| s.success()));
    for f in ["fig2_trajectories_3d.png", "fig3_x.png", "fig4_y.png", "fig5_z.png", "fig6_centre_error.png"] {
        let bytes = std::fs::read(out.join(f)).unwrap_or_default();
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 5000, "{f}");
    }
}

#[test]
fn a_malformed_mission_is_refused_with_its_line_and_column() {
    let (bad, text) = edited("bad", "paper.toml", &[("k2 = 10.0", "k2 = -3.0")]);
    let line = text.lines().position(|l| l.starts_with("k2 = -3.0")).map(|i| i + 1).unwrap_or(0);
    let out = bin().arg("simulate").arg(&bad).arg("--out").arg(bad.with_file_name("o")).output();
    let Ok(out) = out else { panic!("could not run quadform") };
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("bad.toml:{line}:6: k2 must be positive")), "{err}");
    assert!(err.contains("hint:"), "{err}");
}

#[test]
fn agent_and_resume_refuse_what_they_cannot_fly_before_opening_anything() {
    let run = |args: &[&str]| {
        let out = bin().args(args).output();
        let Ok(out) = out else { panic!("could not run quadform") };
        (out.status.code(), String::from_utf8_lossy(&out.stderr).to_string())
    };
    let paper = mission("paper-udp.toml");
    let paper = paper.to_str().unwrap_or_default();
    let swarm = ["--vehicle", "udpin:127.0.0.1:1", "--swarm", "udpin:127.0.0.1:2"];
    // A vehicle the mission does not have, named with the ids it has.
    let mut args = vec!["agent", paper, "--id", "9", "--start-at", "4000000000"];
    args.extend(swarm);
    let (code, err) = run(&args);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--id 9") && err.contains("its ids: 1, 2, 3, 4, 5"), "{err}");
    // A start long gone.
    let mut args = vec!["agent", paper, "--id", "1", "--start-at", "1000"];
    args.extend(swarm);
    let (code, err) = run(&args);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("in the past"), "{err}");
    // No swarm network at all.
    let (code, err) = run(&["agent", paper, "--id", "1", "--start-at", "4000000000", "--vehicle", "udpin:127.0.0.1:1"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--swarm"), "{err}");
    // --resume takes over vehicles in the air: not the embedded simulator's, on the ground.
    let (code, err) = run(&["fly", "--resume", paper]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--resume") && err.contains("--external or --connect"), "{err}");
}

#[test]
fn help_names_every_command() {
    let out = bin().arg("--help").output();
    let Ok(out) = out else { panic!("could not run quadform") };
    let text = String::from_utf8_lossy(&out.stdout);
    for c in ["simulate", "sim", "fly", "agent", "bench", "check"] {
        assert!(text.contains(c), "{text}");
    }
}

#[test]
fn a_closed_stdout_is_not_a_crash() {
    // `quadform simulate … | head -1`: the reader goes away before the report is printed.
    let out = scratch("pipe");
    let child = bin()
        .args(["simulate", "--out"])
        .arg(&out)
        .arg(mission("paper.toml"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn();
    let Ok(mut child) = child else { panic!("could not run quadform") };
    drop(child.stdout.take()); // close the read end at once
    let status = child.wait_with_output();
    let Ok(status) = status else { panic!("no exit status") };
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    assert!(!String::from_utf8_lossy(&status.stderr).contains("panicked"));
    assert!(out.join("summary.json").exists());
}

#[test]
fn fly_refuses_what_it_cannot_fly_before_opening_anything() {
    let dir = scratch("fly-refusals");
    let _ = std::fs::create_dir_all(&dir);
    let text = std::fs::read_to_string(mission("demo.toml")).unwrap_or_default();
    let fast = dir.join("fast.toml");
    let _ = std::fs::write(&fast, text.replace("control_rate_hz = 50", "control_rate_hz = 500"));
    let out = bin().args(["fly", "--quiet"]).arg(&fast).output();
    let Ok(out) = out else { panic!("could not run quadform") };
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("control_rate_hz = 500") && stderr.contains("at most 250 Hz"), "{stderr}");
    // A connection string that does not parse names the bad part and shows an example.
    let out = bin().args(["fly", "--connect", "udpin:14540"]).arg(mission("demo.toml")).output();
    let Ok(out) = out else { panic!("could not run quadform") };
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("expected udpin:HOST:PORT, e.g. udpin:0.0.0.0:14540"), "{stderr}");
    // System id 0 is MAVLink's broadcast address, never a sender's.
    let out = bin().args(["fly", "--gcs-system-id", "0"]).arg(mission("demo.toml")).output();
    let Ok(out) = out else { panic!("could not run quadform") };
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    // A mission on several MAVLink networks: fly and sim take it; agent and --link-* not yet.
    let many = mission("swarm-1000.toml");
    let now_s = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let start = (now_s + 60).to_string();
    let runs: [&[&str]; 2] = [
        &[
            "agent",
            "--id",
            "1",
            "--start-at",
            start.as_str(),
            "--vehicle",
            "udpin:127.0.0.1:1",
            "--swarm",
            "udpin:127.0.0.1:2",
        ],
        &["simulate", "--link-loss", "0.1", "--out"],
    ];
    for args in runs {
        let mut command = bin();
        command.args(args);
        if args[0] == "simulate" {
            command.arg(dir.join("linked"));
        }
        let Ok(out) = command.arg(&many).output() else { panic!("could not run quadform") };
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains("on 4 MAVLink networks") && stderr.contains("does not yet"), "{args:?}: {stderr}");
    }
    // Links over several networks: every network needs one, and a link belongs to one network
    // (docs/connections.md); refused before anything opens.
    let refusals: [(&[&str], &str); 4] = [
        (&["--connect", "udpin:127.0.0.1:1"], "network 1's 255 vehicles have no link"),
        (
            &[
                "--connect",
                "udpin:127.0.0.1:1",
                "--connect",
                "net1=udpin:0.0.0.0:1",
                "--connect",
                "net2=udpin:127.0.0.1:2",
            ],
            "claimed by networks 0 and 1",
        ),
        (&["--connect", "net9=udpin:127.0.0.1:1"], "no vehicle on network 9 (its networks: 0, 1, 2, 3)"),
        (&["--connect", "net1udpin:127.0.0.1:1"], "netK=URL"),
    ];
    for (args, why) in refusals {
        let Ok(out) = bin().args(["fly", "--quiet"]).args(args).arg(&many).output() else {
            panic!("could not run quadform")
        };
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(why), "{args:?}: {stderr}");
    }
}

#[test]
fn check_summarises_a_valid_mission() {
    let out = bin().arg("check").arg(mission("paper.toml")).output();
    let Ok(out) = out else { panic!("could not run quadform") };
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{text}{}", String::from_utf8_lossy(&out.stderr));
    for line in [
        "paper.toml: valid mission \"paper\"",
        "vehicles    5 (ids 1–5), leader 5",
        "closest two 0.500 m apart",
        "topology    complete, 20 directed links; every follower hears the leader",
        "trajectory  circle: x -1.00…1.00, y -1.00…1.00, z 5.00…5.00 m; peak speed 3.14 m/s",
        "timing      9.5 s, control at 1000 Hz, physics step 1 ms",
        "profile     ideal: no limits",
        "quick run   the ",
        "peak thrust ",
        "within limits: yes; closest approach ",
    ] {
        assert!(text.contains(line), "{line:?} missing from:\n{text}");
    }
}

#[test]
fn check_reports_every_mission_in_json_and_exits_2_for_an_invalid_one() {
    let (bad, text) = edited("check-json", "paper.toml", &[("leader = 5", "leader = 9")]);
    let line = text.lines().position(|l| l == "leader = 9").map_or(0, |i| i + 1);
    let out = bin().args(["check", "--json", "--no-run"]).arg(mission("paper.toml")).arg(&bad).output();
    let Ok(out) = out else { panic!("could not run quadform") };
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.starts_with(&format!("error: {}:{line}:10: leader = 9 is not a vehicle", bad.display())), "{err}");
    assert_eq!(err.lines().filter(|l| l.starts_with("error:")).count(), 1, "{err}");
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    assert_eq!(json[0]["valid"], true);
    assert_eq!(json[0]["report"]["vehicles"], 5);
    assert_eq!(json[0]["report"]["slots"]["min_slot_distance_m"], 0.5);
    assert!(json[0]["report"]["quick_run"].is_null(), "--no-run");
    assert_eq!(json[1]["valid"], false);
    assert_eq!(json[1]["error"]["line"], line);
    assert!(json[1]["error"]["hint"].is_string());
}

#[test]
fn check_exits_1_when_the_quick_run_goes_past_a_limit() {
    // Body rates capped at 20 °/s: the vehicles cannot turn as fast as the approach needs.
    let (path, _) = edited(
        "check-limits",
        "paper-realistic.toml",
        &[
            ("body_rate_max_dps = [720.0, 720.0, 200.0]", "body_rate_max_dps = [20.0, 20.0, 20.0]"),
            ("duration_s = 9.5", "duration_s = 1.0"),
        ],
    );
    let out = bin().args(["check", "--json", "--full"]).arg(&path).output();
    let Ok(out) = out else { panic!("could not run quadform") };
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("goes past the vehicle limits"));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    let q = &json[0]["report"]["quick_run"];
    assert_eq!(q["within_limits"], false);
    assert_eq!(q["shortened"], false, "--full");
    assert_eq!(q["simulated_s"], 1.0);
    assert!(q["over_limits"].as_array().is_some_and(|v| !v.is_empty()));
}

#[test]
fn check_shortens_a_big_mission_to_its_budget_and_says_so() {
    let out = bin().args(["check", "--json", "--budget-s", "0.3"]).arg(mission("swarm-255.toml")).output();
    let Ok(out) = out else { panic!("could not run quadform") };
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    let r = &json[0]["report"];
    assert_eq!(r["vehicles"], 255);
    assert_eq!(r["leader"], 120);
    assert_eq!(r["topology"]["edges"], 254);
    let q = &r["quick_run"];
    let simulated = q["simulated_s"].as_f64().unwrap_or(f64::NAN);
    assert!(simulated > 0.0 && simulated <= 30.0, "{q}");
    assert_eq!(q["shortened"], simulated < 30.0);
    assert_eq!(q["within_limits"], true);
}

#[test]
fn simulate_through_an_impaired_link_is_reproducible_from_its_seed_and_bad_link_options_are_refused() {
    let (path, _) = edited("link", "paper-udp.toml", &[("duration_s = 32.0", "duration_s = 12.0")]);
    let flags = [
        "--link-loss",
        "0.2",
        "--link-delay-ms",
        "50",
        "--link-jitter-ms",
        "20",
        "--link-duplicate",
        "0.05",
        "--link-reorder",
        "0.05",
        "--downlink-loss",
        "0.1",
    ];
    let fly = |name: &str, seed: &str| {
        let out = scratch(name);
        let o = bin()
            .args(["simulate", "--out"])
            .arg(&out)
            .arg(&path)
            .args(flags)
            .args(["--link-seed", seed])
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        let stdout = String::from_utf8_lossy(&o.stdout).to_string();
        assert!(o.status.success(), "{stdout}{}", String::from_utf8_lossy(&o.stderr));
        assert!(stdout.contains("duplicated") && stdout.contains("reordered"), "{stdout}");
        // summary.json records what the link did: about 20 % of the uplink lost.
        let text = std::fs::read_to_string(out.join("summary.json")).unwrap_or_default();
        let j: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("summary.json: {e}"));
        let up = &j["commander"]["link"]["uplink"];
        let (lost, sent) = (up["lost"].as_f64().unwrap_or(0.0), up["submitted"].as_f64().unwrap_or(0.0));
        assert!(sent > 100.0 && (lost / sent - 0.2).abs() < 0.05, "uplink {lost} of {sent} lost: {text}");
        (std::fs::read(out.join("trajectory.csv")).unwrap_or_default(), stdout)
    };
    let (a, report) = fly("link-a", "5");
    let (b, _) = fly("link-b", "5");
    let (c, _) = fly("link-c", "6");
    println!("{report}");
    assert!(a.len() > 1000, "trajectory.csv written");
    assert!(a == b, "the same seed, the same flight, byte for byte");
    assert!(a != c, "another seed, another flight");
    for (args, says) in [
        (vec!["--link-loss", "1.5"], "loss probability must be in [0, 1]"),
        (vec!["--link-delay-ms", "10", "--uplink-jitter-ms", "20"], "uplink jitter (20 ms) must not exceed the delay"),
        (vec!["--downlink-delay-ms=-5"], "downlink delay must be a finite number"),
        (vec!["--link-reorder", "NaN"], "reorder probability"),
    ] {
        let o = bin().arg("simulate").arg(&path).args(&args).output().unwrap_or_else(|e| panic!("{e}"));
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
    let o =
        bin().args(["fly", "--external", "--link-loss", "0.1"]).arg(&path).output().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("embedded simulator"));
}

#[test]
fn a_windy_simulation_is_reproducible_and_sim_refuses_bad_wind_and_noise_options() {
    // paper-windy.toml (wind with gusts, noisy sensors) flies the same file twice, byte for byte.
    let run = |name: &str| {
        let out = scratch(name);
        let o = bin()
            .args(["simulate", "--quiet", "--out"])
            .arg(&out)
            .arg(mission("paper-windy.toml"))
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read(out.join("trajectory.csv")).unwrap_or_default()
    };
    let (a, b) = (run("windy-a"), run("windy-b"));
    assert!(a.len() > 1000 && a == b, "the same seeds, the same trajectory.csv");
    // `check` says what the disturbances are, and nothing for a mission without them.
    let check = |name: &str| {
        let o = bin().args(["check", "--no-run"]).arg(mission(name)).output().unwrap_or_else(|e| panic!("{e}"));
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    let windy = check("paper-windy.toml");
    assert!(windy.contains("world       wind 3.00 m/s (3, 0, 0 NED), gusts σ 1.00 m/s, τ 2 s, seed 7; sensor noise 0.02 m, 0.05 m/s, 0.5°"), "{windy}");
    assert!(!check("paper-realistic.toml").contains("world"));
    // `sim` refuses before it opens a socket.
    for (args, says) in [
        (vec!["--vehicles", "2", "--gust-std-mps", "1"], "gust correlation time must be finite and > 0"),
        (vec!["--vehicles", "2", "--position-noise-m=-0.1"], "position noise must be finite and ≥ 0"),
        (vec!["--vehicles", "2", "--profile", "ideal", "--wind-mps", "3,0,0"], "the ideal profile has no drag"),
        (vec!["--vehicles", "2", "--wind-mps", "3,0"], "--wind-mps takes three numbers N,E,D, got 2"),
        (
            vec!["--mission", "mission/paper-realistic.toml", "--wind-mps", "3,0,0"],
            "set them in its [world] and [sensors]",
        ),
    ] {
        let o = bin()
            .arg("sim")
            .args(&args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
}

#[test]
fn the_in_process_commander_flies_the_missions_wind_and_noise_reproducibly() {
    // `simulate --link-*` flies as `fly` does, with the vehicles `fly`'s embedded simulator
    // builds (lockstep::vehicles_for): the mission's [world] and [sensors] are in them, and the
    // noise is on the wire (trajectory.csv is the commander's telemetry here).
    let last = "offset_m = [0.0, 0.0, 0.0]\n";
    let sections = "offset_m = [0.0, 0.0, 0.0]\n\n[world]\nwind_mps = [3.0, 0.0, 0.0]\ngust_std_mps = 1.0\ngust_time_s = 2.0\n\n[sensors]\nposition_noise_m = 0.02\n";
    let (windy, _) = edited("inprocess-windy", "paper-udp.toml", &[(last, sections)]);
    let fly = |name: &str, path: &Path| {
        let out = scratch(name);
        let o = bin()
            .args(["simulate", "--quiet", "--link-loss", "0", "--out"])
            .arg(&out)
            .arg(path)
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read(out.join("trajectory.csv")).unwrap_or_default()
    };
    let (a, b) = (fly("inprocess-windy-a", &windy), fly("inprocess-windy-b", &windy));
    let calm = fly("inprocess-calm", &mission("paper-udp.toml"));
    assert!(a.len() > 1000 && a == b, "the same seeds, the same flight, byte for byte");
    assert!(a != calm, "the wind and the noise are flown");
}
