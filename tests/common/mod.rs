//! Helpers shared by the integration tests (not every test uses every helper).
#![allow(dead_code)]

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU16, Ordering};

use quadform_sim::link::PortPlan;

/// A port plan whose every port is free now, distinct from every other test's.
pub fn free_plan(n: usize) -> PortPlan {
    static NEXT: AtomicU16 = AtomicU16::new(0);
    let pid = std::process::id() as usize;
    for _ in 0..500 {
        let k = NEXT.fetch_add(1, Ordering::Relaxed) as usize;
        let base = 20_000 + ((pid * 7919 + k * 1231) % 400) * 100;
        let plan = PortPlan {
            host: "127.0.0.1".parse().unwrap_or(std::net::IpAddr::from([127, 0, 0, 1])),
            offboard_bind_base: base as u16,
            offboard_remote_base: (base + 30) as u16,
            gcs_bind_base: (base + 50) as u16,
            gcs_remote_port: (base + 80) as u16,
        };
        if plan.check(n).is_err() {
            continue;
        }
        let ports: Vec<u16> = (0..n)
            .flat_map(|i| {
                let v = plan.vehicle(i);
                [v.offboard_bind.port(), v.offboard_remote.port(), v.gcs_bind.port(), v.gcs_remote.port()]
            })
            .collect();
        let held: Vec<_> = ports.iter().filter_map(|&p| UdpSocket::bind(("127.0.0.1", p)).ok()).collect();
        let mut unique = ports.clone();
        unique.sort_unstable();
        unique.dedup();
        if held.len() == unique.len() {
            return plan;
        }
    }
    panic!("no free port range found");
}

pub fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Cargo's target directory for this build (`CARGO_TARGET_TMPDIR` is `<target>/tmp`).
pub fn target_dir() -> PathBuf {
    let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
    tmp.parent().map(Path::to_path_buf).unwrap_or_else(|| tmp.to_path_buf())
}

pub fn setup_venv() -> PathBuf {
    let target = target_dir();
    let out = Command::new("bash")
        .arg(repo().join("tests/python/setup_venv.sh"))
        .env("CARGO_TARGET_DIR", &target)
        .stdin(Stdio::null())
        .output();
    match out {
        Ok(o) if o.status.success() => {}
        Ok(o) => panic!(
            "tests/python/setup_venv.sh failed ({}):\n{}{}",
            o.status,
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => panic!("cannot run bash tests/python/setup_venv.sh: {e}"),
    }
    let python = target.join("pyenv/bin/python");
    assert!(python.exists(), "setup_venv.sh succeeded but {} is missing", python.display());
    python
}
