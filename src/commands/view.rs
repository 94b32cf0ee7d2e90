//! `quadform view FILE.tlog | DIR`: replay a flight's .tlog or a `simulate`/`fly` output folder
//! in the view's page, with play, pause, speed and a time slider, until Ctrl-C.
//!
//! The shell of [`crate::view::replay`]: it reads the files, refuses what it cannot replay
//! (exit 2, saying why), serves the rest, and exits 2 after serving a log that was cut short
//! (replayed up to where it ends), so that a script sees the log was damaged.

use std::path::Path;

use crate::cli::{Failure, ViewArgs};
use crate::view::model::Replay;
use crate::view::replay::{from_output, from_tlog, with_mission};
use crate::view::server::{exposure_warning, parse_addr, serve_replay};

pub fn run(args: &ViewArgs) -> Result<(), Failure> {
    let addr = parse_addr(&args.view).map_err(|e| Failure::input(e.replace("--view", "--addr")))?;
    let mut replay = load(&args.path)?;
    if let Some(path) = &args.mission {
        let mission = crate::mission::Mission::load(path).map_err(|e| Failure::input(e.to_string()))?;
        replay = with_mission(replay, &mission).map_err(|e| Failure::input(e.to_string()))?;
    }
    if let Some(w) = &replay.warning {
        eprintln!("warning: {w}");
    }
    let server = serve_replay(addr, &replay).map_err(Failure::input)?;
    if let Some(w) = exposure_warning(&server.addr) {
        eprintln!("{w}");
    }
    crate::say!(
        "view        {} (replay of {}, {} frames; read-only; Ctrl-C stops)",
        server.url(),
        replay.scene.source,
        replay.frames.len()
    );
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .build()
        .map_err(|e| Failure::run(format!("cannot wait for Ctrl-C: {e}")))?;
    let _ = runtime.block_on(tokio::signal::ctrl_c());
    server.stop();
    match replay.warning {
        Some(w) if w.contains("truncated") || w.contains("stops being") => Err(Failure::input(w)),
        _ => Ok(()),
    }
}

/// The replay of `path`, or why there is none.
pub fn load(path: &Path) -> Result<Replay, Failure> {
    let name = path.display().to_string();
    if path.is_dir() {
        let csv_path = path.join("trajectory.csv");
        let csv = std::fs::read_to_string(&csv_path).map_err(|e| {
            Failure::input(format!(
                "{name} is a folder without a readable trajectory.csv ({e}): quadform view replays a folder \
                 written by `quadform simulate` or `quadform fly` with --out"
            ))
        })?;
        let summary = std::fs::read_to_string(path.join("summary.json")).ok();
        return from_output(&name, &csv, summary.as_deref()).map_err(|e| Failure::input(e.to_string()));
    }
    let bytes = std::fs::read(path).map_err(|e| Failure::input(format!("cannot read {name}: {e}")))?;
    from_tlog(&name, &bytes).map_err(|e| Failure::input(e.to_string()))
}
