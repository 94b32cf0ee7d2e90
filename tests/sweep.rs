//! `quadform sweep`, run as a user would: the same files on one thread and on two, a run
//! replayed exactly by `simulate --sweep-seed`, bad ranges refused, the help.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A short sweep mission: three realistic vehicles, 3 s at 50 Hz, random starts 1 m apart,
/// wind and gusts drawn per run.
fn short_mission(dir: &Path) -> PathBuf {
    let _ = std::fs::create_dir_all(dir);
    let path = dir.join("short.toml");
    let text = common::three_vehicle_mission("sweep-short", 3.0)
        + "\n[sweep]\nruns = 4\nseed = 40\nstart_spacing_m = 1.0\nwind_speed_mps = [0.5, 2.0]\ngust_std_mps = [0.0, 0.3]\n";
    let _ = std::fs::write(&path, text);
    path
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("sweep-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn quadform(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_quadform")).args(args).output();
    out.unwrap_or_else(|e| panic!("cannot run quadform: {e}"))
}

fn text(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()))
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap_or_default()
}

#[test]
fn a_sweep_writes_the_same_rows_on_one_thread_and_on_two_and_a_run_replays_exactly() {
    let dir = scratch("jobs");
    let m = short_mission(&dir);
    let (one, two) = (dir.join("one"), dir.join("two"));
    let extra = ["--runs", "5", "--box-m", "4,4,0"];
    for (out, jobs) in [(&one, "1"), (&two, "2")] {
        let mut args = vec!["sweep", "-q", "--jobs", jobs, "--out", path(out), path(&m)];
        args.extend(extra);
        if jobs == "2" {
            args.push("--plot");
        }
        let o = quadform(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let csv = text(&one.join("sweep.csv"));
    assert_eq!(csv, text(&two.join("sweep.csv")), "byte for byte, whatever --jobs");
    assert!(std::fs::metadata(two.join("sweep-histograms.png")).is_ok_and(|m| m.len() > 1000));
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 6, "{csv}");
    assert!(rows[0].starts_with("run,seed,settling_time_5cm_s,formation_error_p95_m"));
    assert!(rows[1].starts_with("0,40,") && rows[5].starts_with("4,44,"), "{csv}");
    let summary: serde_json::Value =
        serde_json::from_str(&text(&two.join("sweep-summary.json"))).unwrap_or(serde_json::Value::Null);
    assert_eq!(summary["runs"], 5);
    assert_eq!(summary["jobs"], 2);
    assert!(summary["closest_m"]["min"].as_f64().is_some_and(|d| d > 0.0), "{summary}");
    let replay = summary["replay_worst_closest"].as_str().unwrap_or_default();
    assert!(replay.contains("--sweep-seed") && replay.contains("--box-m 4,4,0"), "{replay}");

    // Run 3, replayed: the same row.
    let out = dir.join("replay");
    let mut args = vec!["simulate", "-q", "--sweep-seed", "43", "--out", path(&out), path(&m)];
    args.extend(&extra[2..]);
    let o = quadform(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let replayed = text(&out.join("sweep-run.csv"));
    assert_eq!(replayed.lines().nth(1), Some(rows[4]), "the replay's row is the sweep's");
    let summary: serde_json::Value =
        serde_json::from_str(&text(&out.join("summary.json"))).unwrap_or(serde_json::Value::Null);
    let settled = rows[4].split(',').nth(2).and_then(|s| s.parse::<f64>().ok());
    assert_eq!(summary["settling_time_5cm_s"].as_f64(), settled);
}

#[test]
fn a_sweep_with_a_link_range_flies_the_commander_in_process_and_replays_exactly() {
    let dir = scratch("link");
    let m = short_mission(&dir);
    let link = [
        "--start",
        "mission",
        "--sweep-link-loss",
        "0,0.2",
        "--sweep-link-delay-ms",
        "0,50",
        "--sweep-link-jitter-ms",
        "20",
    ];
    let out = dir.join("sweep");
    let mut args = vec!["sweep", "-q", "--runs", "2", "--out", path(&out), path(&m)];
    args.extend(link);
    let o = quadform(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = text(&out.join("sweep.csv"));
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 3, "{csv}");
    // diverged, failure, blocked, unformed: false and empty (an in-process flight measures no
    // distance from the slots: `unformed` stays empty).
    assert!(rows[1..].iter().all(|r| r.ends_with(",false,,,")), "no failure, no divergence: {csv}");

    let replay = dir.join("replay");
    let mut args = vec!["simulate", "-q", "--sweep-seed", "41", "--out", path(&replay), path(&m)];
    args.extend(link);
    let o = quadform(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(text(&replay.join("sweep-run.csv")).lines().nth(1), Some(rows[2]));
    let summary: serde_json::Value =
        serde_json::from_str(&text(&replay.join("summary.json"))).unwrap_or(serde_json::Value::Null);
    assert!(summary["commander"]["link"]["uplink"]["lost"].as_u64().is_some(), "flown through the link: {summary}");
}

#[test]
fn a_sweep_refuses_bad_ranges_at_their_place() {
    let dir = scratch("bad");
    let m = short_mission(&dir);
    let bad = dir.join("bad.toml");
    let _ = std::fs::write(&bad, text(&m).replace("gust_std_mps = [0.0, 0.3]", "gust_std_mps = [0.3, -0.1]"));
    let o = quadform(&["sweep", "-q", path(&bad)]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    let line = text(&bad).lines().position(|l| l.starts_with("gust_std_mps")).map_or(0, |i| i + 1);
    assert!(err.contains(&format!("bad.toml:{line}:16: gust_std_mps = [0.3, -0.1] runs backwards")), "{err}");

    let o = quadform(&["sweep", "-q", "--wind-speed-mps", "1,2,3", path(&m)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--wind-speed-mps takes LO or LO,HI"));
    let o = quadform(&["sweep", "-q", "--box-m", "0.1,0.1,0", "--start-spacing-m", "2", path(&m)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot place vehicle"));
    let o = quadform(&["simulate", "-q", "--start", "swap", path(&m)]);
    assert_eq!(o.status.code(), Some(2), "range options without --sweep-seed");
    assert!(String::from_utf8_lossy(&o.stderr).contains("need --sweep-seed"));
}

#[test]
fn sweep_has_help() {
    let o = quadform(&["sweep", "--help"]);
    assert!(o.status.success());
    let help = String::from_utf8_lossy(&o.stdout);
    for flag in
        ["--runs", "--seed", "--jobs", "--out", "--plot", "--start", "--box-m", "--wind-speed-mps", "--error-from-s"]
    {
        assert!(help.contains(flag), "{flag} missing from:\n{help}");
    }
    let o = quadform(&["simulate", "--help"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("--sweep-seed"));
}
