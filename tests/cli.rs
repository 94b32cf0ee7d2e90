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
    let dir = scratch("malformed");
    let _ = std::fs::create_dir_all(&dir);
    let bad = dir.join("bad.toml");
    let text = std::fs::read_to_string(mission("paper.toml")).unwrap_or_default().replace("k2 = 10.0", "k2 = -3.0");
    let _ = std::fs::write(&bad, &text);
    let line = text.lines().position(|l| l.starts_with("k2 = -3.0")).map(|i| i + 1).unwrap_or(0);
    let out = bin().arg("simulate").arg(&bad).arg("--out").arg(dir.join("o")).output();
    let Ok(out) = out else { panic!("could not run quadform") };
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("bad.toml:{line}:6: k2 must be positive")), "{err}");
    assert!(err.contains("hint:"), "{err}");
}

#[test]
fn help_names_every_command() {
    let out = bin().arg("--help").output();
    let Ok(out) = out else { panic!("could not run quadform") };
    let text = String::from_utf8_lossy(&out.stdout);
    for c in ["simulate", "bench"] {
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
}
