//! The subcommands: the imperative shell around the pure core. Each reads its inputs,
//! calls the library, writes its outputs and reports progress; none holds control logic.

pub mod agent;
pub mod bench;
pub mod check;
pub mod fly;
pub mod key;
pub mod sim;
pub mod simulate;
pub mod sweep;
pub mod view;

/// The rayon pool of `--jobs N` threads (every core without it), for `simulate`, `bench` and
/// `sweep`.
pub(crate) fn pool(jobs: Option<u32>) -> Result<rayon::ThreadPool, crate::cli::Failure> {
    let jobs = jobs.map_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()), |j| j as usize);
    rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| crate::cli::Failure::run(format!("cannot start {jobs} threads: {e}")))
}
