//! A real MAVLink client against `quadform sim`: a Python script in a venv of
//! tests/python/setup_venv.sh (`common::setup_client_venv`) flies or talks to vehicles of the
//! built binary, on a port block of the test's own (`common::free_plan`).
//!
//! Everything started is killed and reaped on every path (pass, fail, panic, timeout): the
//! simulator by a [`Reaper`], the script with its whole process group (it is the group's
//! leader), and the clients the script starts (mavsdk_server, MAVProxy on its pty, in a session
//! of its own) by `PR_SET_PDEATHSIG` in the scripts, so they die with it.

use std::io::Read;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use quadform_sim::link::PortPlan;

/// Kills and reaps a child when dropped; with `group`, its whole process group (it leads one).
struct Reaper {
    child: Child,
    group: bool,
}

impl Drop for Reaper {
    fn drop(&mut self) {
        if self.group {
            if let Ok(pgid) = i32::try_from(self.child.id()) {
                // SAFETY: kill(2) on the group this child leads (spawned with process_group(0)).
                unsafe {
                    libc::kill(-pgid, libc::SIGKILL);
                }
            }
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One run: `quadform sim` with `sim_args`, and `python script script_args` against it.
pub struct ClientRun<'a> {
    /// For file names and messages: `mavsdk-offboard`, `mavproxy-px4`, …
    pub name: &'a str,
    pub sim_args: Vec<String>,
    pub python: &'a Path,
    /// Relative to the repository.
    pub script: &'a str,
    pub script_args: Vec<String>,
    pub env: Vec<(String, String)>,
    /// The script is killed past this.
    pub limit: Duration,
}

/// `sim --vehicles N --autopilot STACK` on `plan`'s ports for `duration_s` of simulated time.
pub fn sim_args(plan: &PortPlan, vehicles: usize, stack: &str, duration_s: u32) -> Vec<String> {
    [
        "sim".to_string(),
        "--vehicles".to_string(),
        vehicles.to_string(),
        "--autopilot".to_string(),
        stack.to_string(),
        "--host".to_string(),
        plan.host.to_string(),
        "--offboard-bind-base".to_string(),
        plan.offboard_bind_base.to_string(),
        "--offboard-remote-base".to_string(),
        plan.offboard_remote_base.to_string(),
        "--gcs-bind-base".to_string(),
        plan.gcs_bind_base.to_string(),
        "--gcs-remote-port".to_string(),
        plan.gcs_remote_port.to_string(),
        "--duration-s".to_string(),
        duration_s.to_string(),
    ]
    .to_vec()
}

/// A fresh directory under `<target>/tmp` for one run's files.
pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("create {}: {e}", dir.display()));
    dir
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

pub fn tail(text: &str, max: usize) -> &str {
    if text.len() <= max {
        return text;
    }
    let mut start = text.len() - max;
    while !text.is_char_boundary(start) {
        start += 1;
    }
    &text[start..]
}

/// Waits for the script up to `limit`, or 1 s after the simulator stopped on its own (nothing is
/// left to talk to). Its status, or None if it had to be stopped (the caller's Reaper kills it).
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
        if start.elapsed() >= limit || sim_gone.is_some_and(|t| t.elapsed() >= Duration::from_secs(1)) {
            return None;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Runs the simulator and the script; the script's stdout if it exited 0 with a `PASS:` line,
/// else a panic with the script's output and the simulator's log.
pub fn run(r: ClientRun<'_>) -> String {
    let started = Instant::now();
    let log_path = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("{}-sim-{}.log", r.name, std::process::id()));
    let log = std::fs::File::create(&log_path).unwrap_or_else(|e| panic!("create {}: {e}", log_path.display()));
    let log_err = log.try_clone().unwrap_or_else(|e| panic!("clone {}: {e}", log_path.display()));
    let sim = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(&r.sim_args)
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(log_err)
        .spawn()
        .unwrap_or_else(|e| panic!("spawn quadform {}: {e}", r.sim_args.join(" ")));
    let mut sim = Reaper { child: sim, group: false };

    let script = super::repo().join(r.script);
    let child = Command::new(r.python)
        .arg(&script)
        .args(&r.script_args)
        .envs(r.env.iter().map(|(k, v)| (k.as_str(), v.as_str())))
        .env("PYTHONUNBUFFERED", "1")
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap_or_else(|e| panic!("spawn {} {}: {e}", r.python.display(), script.display()));
    let mut child = Reaper { child, group: true };
    let stdout = collect(child.child.stdout.take());
    let stderr = collect(child.child.stderr.take());
    let status = wait_for(&mut child.child, &mut sim.child, r.limit);
    drop(child); // kills what is left of the script's group, so its pipes close
    let stdout = stdout.join().unwrap_or_default();
    let stderr = stderr.join().unwrap_or_default();
    let sim_early = sim.child.try_wait().ok().flatten();
    drop(sim);
    let sim_log = std::fs::read_to_string(&log_path).unwrap_or_default();

    let passed = status.is_some_and(|s| s.success()) && stdout.lines().any(|l| l.starts_with("PASS: "));
    if passed {
        let _ = std::fs::remove_file(&log_path);
        println!("{}", stdout.trim_end());
        println!("{}: {:.1} s in all", r.name, started.elapsed().as_secs_f64());
        return stdout;
    }
    let verdict = match (status, sim_early) {
        (Some(s), _) if s.success() => format!("{} exited 0 without a PASS: line", r.script),
        (Some(s), _) => format!("{} failed ({s})", r.script),
        (None, Some(_)) => format!("{} killed: the simulator had stopped", r.script),
        (None, None) => format!("{} killed after {} s", r.script, r.limit.as_secs()),
    };
    let sim_state = match sim_early {
        Some(s) => format!("simulator exited on its own before the script ended ({s})"),
        None => "simulator was still running".to_string(),
    };
    panic!(
        "{verdict}; {sim_state}\nsimulator: quadform {}\nscript: {} {}\n--- stdout ---\n{}\n--- stderr ---\n{}\n\
         --- simulator log ({}, last 8000 bytes) ---\n{}",
        r.sim_args.join(" "),
        script.display(),
        r.script_args.join(" "),
        stdout.trim_end(),
        tail(&stderr, 8000).trim_end(),
        log_path.display(),
        tail(&sim_log, 8000).trim_end()
    );
}
