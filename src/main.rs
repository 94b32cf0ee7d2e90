//! The `quadform` binary: a thin shell over the library (see `cli`).
//!
//! It sets the global allocator to mimalloc. Its threads allocate from heaps of their own and
//! free another thread's memory without a lock. glibc's malloc guards each arena with a lock that
//! has no priority inheritance. The simulator's physics loop runs under `SCHED_FIFO`, and it
//! waited up to 7.5 ms on an arena lock held by a lower-priority sending thread that had been
//! preempted: a late physics tick (docs/simulator.md, "The allocator").

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    quadform::cli::main()
}
