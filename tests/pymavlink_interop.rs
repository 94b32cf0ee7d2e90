//! A real MAVLink client flies a vehicle of `quadform sim`: pymavlink (pinned in
//! tests/python/requirements.txt, installed into `<target>/pyenv` by tests/python/setup_venv.sh)
//! runs tests/python/interop.py as a ground station plus an offboard client against two simulated
//! PX4-style vehicles over UDP on 127.0.0.1, and tests/python/signing.py, pymavlink's own MAVLink 2
//! signing against vehicles started with `--signing-key`. See each script for its checks.
//!
//! Ports: each test takes a block of its own from `common::reserve_port_block` (a lock file per
//! block, held until the simulator is gone), so parallel tests and runs cannot collide.

mod common;
use common::{repo, setup_venv};

use std::io::Read;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

const VEHICLES: u16 = 2;
const SCRIPT_TIMEOUT: Duration = Duration::from_secs(90);
const SIM_DURATION_S: u32 = 90;

/// Kills and reaps the child when dropped: on success, on failure and on panic.
struct Reaper {
    child: Child,
}

impl Drop for Reaper {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Port layout of one run: vehicle `i` (0-based, system id `i + 1`) binds `offboard_bind + i` and
/// sends offboard traffic to `offboard_remote + i`, binds `gcs_bind + i` and sends GCS traffic to `gcs_remote`.
#[derive(Debug, Clone, Copy)]
struct Ports {
    offboard_bind: u16,
    offboard_remote: u16,
    gcs_bind: u16,
    gcs_remote: u16,
}

impl Ports {
    fn all(&self) -> Vec<u16> {
        let n = VEHICLES;
        let mut v: Vec<u16> =
            (0..n).flat_map(|i| [self.offboard_bind + i, self.offboard_remote + i, self.gcs_bind + i]).collect();
        v.push(self.gcs_remote);
        v
    }
}

/// `3 n + 1` consecutive UDP ports on 127.0.0.1 at the start of a block reserved for this test
/// (`common::reserve_port_block`), which the caller holds until the simulator is gone.
fn pick_ports() -> (Ports, common::PortBlock) {
    let block = common::reserve_port_block();
    let base = block.base;
    let ports = Ports {
        offboard_bind: base,
        offboard_remote: base + VEHICLES,
        gcs_bind: base + 2 * VEHICLES,
        gcs_remote: base + 3 * VEHICLES,
    };
    assert!(ports.all().iter().all(|&p| p < base + common::BLOCK_PORTS));
    (ports, block)
}

/// Reads a pipe to the end on a thread, so a chatty child never blocks on a full pipe.
fn collect(pipe: Option<impl Read + Send + 'static>) -> JoinHandle<String> {
    std::thread::spawn(move || {
        let mut bytes = Vec::new();
        if let Some(mut p) = pipe {
            let _ = p.read_to_end(&mut bytes);
        }
        String::from_utf8_lossy(&bytes).into_owned()
    })
}

fn tail(text: &str, max: usize) -> &str {
    if text.len() <= max {
        return text;
    }
    let mut start = text.len() - max;
    while !text.is_char_boundary(start) {
        start += 1;
    }
    &text[start..]
}

/// Waits for the script up to `limit`, killing it past that, or 1 s after the simulator stopped
/// on its own (nothing is left to talk to). Returns its status, or None if it was killed.
fn wait_for(script: &mut Child, sim: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let start = Instant::now();
    let mut sim_gone: Option<Instant> = None;
    loop {
        if let Ok(Some(status)) = script.try_wait() {
            return Some(status);
        }
        if sim_gone.is_none() && sim.try_wait().is_ok_and(|s| s.is_some()) {
            sim_gone = Some(Instant::now());
        }
        let give_up = start.elapsed() >= limit || sim_gone.is_some_and(|t| t.elapsed() >= Duration::from_secs(1));
        if give_up {
            let _ = script.kill();
            let _ = script.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn pymavlink_flies_a_simulated_vehicle() {
    let python = setup_venv();
    let (ports, _block) = pick_ports();
    let script_args = vec![
        "--vehicles".to_string(),
        VEHICLES.to_string(),
        "--gcs-port".to_string(),
        ports.gcs_remote.to_string(),
        "--offboard-port".to_string(),
        ports.offboard_remote.to_string(),
    ];
    let stdout = run_script(&python, ports, VEHICLES, "interop", &[], "tests/python/interop.py", &script_args);
    println!("{}", stdout.trim_end());
}

/// pymavlink's own signing (tests/python/signing.py) against a `quadform sim --signing-key`
/// vehicle: it verifies the vehicle's signatures, its signed command is obeyed, its replay and
/// its unsigned commands are not, and with another key it accepts nothing.
#[test]
fn pymavlink_checks_the_signatures_of_a_signing_vehicle() {
    let python = setup_venv();
    let (ports, _block) = pick_ports();
    let key_hex: String = (0..32u8).map(|i| format!("{:02x}", i.wrapping_mul(73).wrapping_add(5))).collect();
    let key_path = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("pymavlink-signing-{}.key", std::process::id()));
    // The hex form of a key file, with its newline (the raw form is tests/signing_udp.rs's).
    std::fs::write(&key_path, format!("{key_hex}\n")).unwrap_or_else(|e| panic!("{}: {e}", key_path.display()));
    let sim_extra = vec!["--signing-key".to_string(), key_path.display().to_string()];
    let script_args =
        vec!["--offboard-port".to_string(), ports.offboard_remote.to_string(), "--key-hex".to_string(), key_hex];
    let stdout = run_script(&python, ports, VEHICLES, "signing", &sim_extra, "tests/python/signing.py", &script_args);
    let _ = std::fs::remove_file(&key_path);
    println!("{}", stdout.trim_end());
    assert!(stdout.contains("PASS: "), "{stdout}");
}

/// A client on the second MAVLink network's ground-station port (tests/python/networks.py) of
/// `quadform sim --vehicles 7 --per-network 3` sees that network's vehicles, system ids 1–3,
/// each from its own port on that network (not network 0's 1–3), and one answers it; on the
/// third network's port, system 1 alone. The networks are 50 ports apart in this test's block
/// (`--network-port-offset 50`); docs/simulator.md has the real plan (1100 apart).
#[test]
fn pymavlink_on_the_second_network_sees_its_own_system_ids() {
    const OFFSET: u16 = 50;
    let python = setup_venv();
    let block = common::reserve_port_block();
    let base = block.base;
    let ports = Ports { offboard_bind: base, offboard_remote: base + 10, gcs_bind: base + 20, gcs_remote: base + 30 };
    assert!(ports.gcs_remote + 2 * OFFSET < base + common::BLOCK_PORTS);
    let sim_extra: Vec<String> =
        ["--per-network", "3", "--network-port-offset", &OFFSET.to_string()].iter().map(|s| s.to_string()).collect();
    for (network, expect) in [(1u16, "1,2,3"), (2, "1")] {
        let script_args = vec![
            "--port".to_string(),
            (ports.gcs_remote + network * OFFSET).to_string(),
            "--expect".to_string(),
            expect.to_string(),
            "--from-base".to_string(),
            (ports.gcs_bind + network * OFFSET).to_string(),
        ];
        let name = format!("networks-{network}");
        let stdout = run_script(&python, ports, 7, &name, &sim_extra, "tests/python/networks.py", &script_args);
        println!("{}", stdout.trim_end());
        assert!(stdout.contains("PASS: "), "{stdout}");
    }
    drop(block);
}

/// Run `quadform sim` (`vehicles` vehicles on `ports`, plus `sim_extra`) and `script` with
/// `script_args` against it; the script's stdout if it passed, else a panic with both logs.
fn run_script(
    python: &Path,
    ports: Ports,
    vehicles: u16,
    name: &str,
    sim_extra: &[String],
    script: &str,
    script_args: &[String],
) -> String {
    let log_path =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("pymavlink-{name}-sim-{}.log", std::process::id()));
    let log = std::fs::File::create(&log_path).unwrap_or_else(|e| panic!("create {}: {e}", log_path.display()));
    let log_err = log.try_clone().unwrap_or_else(|e| panic!("clone {}: {e}", log_path.display()));
    let mut sim_args: Vec<String> = [
        "sim",
        "--vehicles",
        &vehicles.to_string(),
        "--host",
        "127.0.0.1",
        "--offboard-bind-base",
        &ports.offboard_bind.to_string(),
        "--offboard-remote-base",
        &ports.offboard_remote.to_string(),
        "--gcs-bind-base",
        &ports.gcs_bind.to_string(),
        "--gcs-remote-port",
        &ports.gcs_remote.to_string(),
        "--duration-s",
        &SIM_DURATION_S.to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    sim_args.extend(sim_extra.iter().cloned());
    let sim = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(&sim_args)
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(log_err)
        .spawn()
        .unwrap_or_else(|e| panic!("spawn quadform {}: {e}", sim_args.join(" ")));
    let mut sim = Reaper { child: sim };

    let script_child = Command::new(python)
        .arg(repo().join(script))
        .args(script_args)
        .env("PYTHONUNBUFFERED", "1")
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("spawn {}: {e}", python.display()));
    let mut script_child = Reaper { child: script_child };
    let stdout = collect(script_child.child.stdout.take());
    let stderr = collect(script_child.child.stderr.take());
    let status = wait_for(&mut script_child.child, &mut sim.child, SCRIPT_TIMEOUT);
    let stdout = stdout.join().unwrap_or_default();
    let stderr = stderr.join().unwrap_or_default();

    // Did the simulator stop early (a CLI error, a bind failure, a crash)?
    let sim_early = sim.child.try_wait().ok().flatten();
    drop(sim);
    let sim_log = std::fs::read_to_string(&log_path).unwrap_or_default();

    if status.is_some_and(|s| s.success()) {
        let _ = std::fs::remove_file(&log_path);
        return stdout;
    }
    let verdict = match (status, sim_early) {
        (Some(s), _) => format!("{script} failed ({s})"),
        (None, Some(_)) => format!("{script} killed: the simulator had stopped"),
        (None, None) => format!("{script} killed after {} s", SCRIPT_TIMEOUT.as_secs()),
    };
    let sim_state = match sim_early {
        Some(s) => format!("simulator exited on its own before the script ended ({s})"),
        None => "simulator was still running".to_string(),
    };
    panic!(
        "{verdict}; {sim_state}\nports: {ports:?}\nsimulator: quadform {}\n\
         --- {script} stdout ---\n{}\n--- {script} stderr ---\n{}\n--- simulator log ({}, last 8000 bytes) ---\n{}",
        sim_args.join(" "),
        stdout.trim_end(),
        stderr.trim_end(),
        log_path.display(),
        tail(&sim_log, 8000).trim_end()
    );
}
