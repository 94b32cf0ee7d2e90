//! The command line: clap definitions and the dispatch to each command.
//!
//! `main.rs` only calls [`main`]; each subcommand lives in [`crate::commands`] and returns a
//! `Result`, which is turned here into a message on stderr and an exit code:
//! 0 success, 1 the run itself failed (e.g. it diverged), 2 bad input (mission, arguments).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use crate::commands;

/// quadform: fly quadrotor formations with the consensus + backstepping method of
/// Wang, Yang & Dong (2018).
#[derive(Debug, Parser)]
#[command(name = "quadform", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Fly a mission in lockstep: the control core and the vehicle models in one process,
    /// deterministic, no network. Writes trajectory.csv and summary.json (and figures).
    Simulate(SimulateArgs),
    /// Measure the speed of the control tick + physics step (ns per vehicle-step).
    Bench(BenchArgs),
}

#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// The mission file (TOML), e.g. mission/paper.toml.
    pub mission: PathBuf,
    /// Output folder [default: a new folder under out/, printed at the end].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Also draw the paper's figures (PNG) into the output folder.
    #[arg(long)]
    pub plot: bool,
    /// Rows per vehicle per second in trajectory.csv [default: the mission's, else 100].
    #[arg(long, value_name = "HZ")]
    pub sample_rate_hz: Option<f64>,
    /// Override the mission's physics step, in seconds (e.g. 0.0005 to check convergence).
    #[arg(long, value_name = "S")]
    pub physics_dt_s: Option<f64>,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Formation sizes to measure, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "1,1000")]
    pub vehicles: Vec<usize>,
    /// Vehicle profile of the synthetic formation: ideal or realistic.
    #[arg(long, default_value = "ideal")]
    pub profile: String,
    /// Seconds of wall time to spend on each size (at least one repetition runs).
    #[arg(long, default_value_t = 2.0)]
    pub seconds: f64,
    /// Also time whole lockstep runs of this mission, without writing files.
    #[arg(long, value_name = "MISSION")]
    pub mission: Option<PathBuf>,
}

/// An error and the exit code it maps to.
#[derive(Debug)]
pub struct Failure {
    /// What to tell the user.
    pub message: String,
    /// 1: the run failed; 2: bad input.
    pub code: u8,
}

impl Failure {
    /// Bad input: a mission or an argument.
    pub fn input(message: impl Into<String>) -> Self {
        Self { message: message.into(), code: 2 }
    }

    /// The run itself failed.
    pub fn run(message: impl Into<String>) -> Self {
        Self { message: message.into(), code: 1 }
    }
}

/// Parse the command line, run the command, report.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .try_init();
    let result = match cli.command {
        Command::Simulate(args) => commands::simulate::run(&args),
        Command::Bench(args) => commands::bench::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}
