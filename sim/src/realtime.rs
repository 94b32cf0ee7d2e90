//! Real-time scheduling for the loops that keep a wall clock: the simulator's physics, its
//! datagram threads, and the commander's tick.
//!
//! Why it exists: on a shared machine (two cores, a browser drawing the live view, a compiler)
//! the kernel's fair scheduler gives a loop that wakes every millisecond or every 20 ms no
//! promise of when it runs. Measured on swarm-255 (docs/performance.md, issue 15), the
//! commander's tick used 4–5 ms of CPU but 9–20 ms of wall time, and a tick that waits past
//! its period is a late tick: every vehicle misses a setpoint. PX4 on Linux (its POSIX layer)
//! runs its tasks under `SCHED_FIFO` for the same reason, and so does every real-time audio
//! or robot-control stack.
//!
//! What it does: [`promote`] moves the calling thread to `SCHED_FIFO` at the priority of its
//! [`Loop`], with `SCHED_RESET_ON_FORK` so that any thread or process it starts goes back to
//! normal scheduling (the view's server, a spawned tool). The order is physics over commander
//! over the simulator's datagram threads: the simulated world must not be delayed by the
//! commander that flies in it, and the commander's tick is short and bounded (a few ms of a
//! 20 ms period). The simulator's receiving thread is above its sending one: at equal FIFO
//! priority a sender that is behind never yields, and the commands it does not receive are
//! never answered. Every promoted loop sleeps or blocks for most of its period, and the
//! kernel's real-time throttling (`/proc/sys/kernel/sched_rt_runtime_us`, 95 % by default)
//! keeps the machine responsive even if one did not.
//!
//! It needs the permission to (root, `CAP_SYS_NICE`, or an `rtprio` limit in
//! /etc/security/limits.conf). Without it, [`promote`] says why and the loops run as before:
//! correct, but exposed to the machine's load. `--no-realtime` turns it off.

/// Which loop a thread runs: decides its real-time priority.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Loop {
    /// The simulator's physics loop (1 kHz, paced against the wall clock).
    Physics,
    /// The commander's tick (and the runtime that receives its telemetry).
    Commander,
    /// The simulator's thread that receives its datagrams (commands and setpoints: few, and
    /// each awaited by someone), above the one that sends.
    Inbound,
    /// The simulator's thread that sends its datagrams (the telemetry: the bulk of its work).
    Datagrams,
}

impl Loop {
    /// The `SCHED_FIFO` priority (1–99; higher runs first). Well below the kernel's own
    /// threaded interrupts (50 on PREEMPT_RT) is not needed here: these are modest, and in the
    /// middle of the range, so a user can still put something above them.
    pub fn priority(self) -> i32 {
        match self {
            Loop::Physics => 30,
            Loop::Commander => 20,
            Loop::Inbound => 15,
            Loop::Datagrams => 10,
        }
    }
}

/// Move the calling thread to `SCHED_FIFO` at `which`'s priority. Err (with the reason, e.g.
/// "Operation not permitted") leaves the thread as it was.
pub fn promote(which: Loop) -> Result<(), String> {
    imp::promote(which.priority())
}

/// [`promote`], when `enabled`; logs the outcome once per loop kind (a failure as a warning
/// that says how to grant the permission). Returns whether the thread is now real-time.
pub fn promote_if(enabled: bool, which: Loop) -> bool {
    if !enabled {
        return false;
    }
    match promote(which) {
        Ok(()) => {
            tracing::debug!(?which, priority = which.priority(), "real-time scheduling (SCHED_FIFO)");
            true
        }
        Err(e) => {
            warn_once(which, &e);
            false
        }
    }
}

fn warn_once(which: Loop, reason: &str) {
    use std::sync::atomic::{AtomicBool, Ordering};
    static WARNED: AtomicBool = AtomicBool::new(false);
    if !WARNED.swap(true, Ordering::Relaxed) {
        tracing::warn!(
            "real-time scheduling refused for the {which:?} loop ({reason}): the loops run at normal \
             priority, and a loaded machine can delay them (grant CAP_SYS_NICE or an rtprio limit, \
             or pass --no-realtime to silence this)"
        );
    }
}

/// While it lives, the thread that made it runs real-time (if it could be promoted); dropped, the
/// thread goes back to normal scheduling. For a loop that runs on a thread it does not own
/// (`quadform sim`'s main thread, the commander's `block_on`).
#[must_use = "the thread goes back to normal scheduling when this is dropped"]
pub struct Scoped {
    promoted: bool,
}

/// [`promote_if`], undone when the returned guard is dropped.
pub fn scoped(enabled: bool, which: Loop) -> Scoped {
    Scoped { promoted: promote_if(enabled, which) }
}

impl Scoped {
    /// Whether the thread was promoted.
    pub fn is_active(&self) -> bool {
        self.promoted
    }
}

impl Drop for Scoped {
    fn drop(&mut self) {
        if self.promoted {
            imp::demote();
        }
    }
}

/// The calling thread's scheduling policy and priority, as the kernel reports them.
pub fn current() -> (i32, i32) {
    imp::current()
}

#[cfg(target_os = "linux")]
mod imp {
    pub fn promote(priority: i32) -> Result<(), String> {
        let param = libc::sched_param { sched_priority: priority };
        // SAFETY: sched_setscheduler reads one sched_param through a pointer to a live local;
        // pid 0 is the calling thread.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO | libc::SCHED_RESET_ON_FORK, &param) };
        if rc == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error().to_string())
        }
    }

    pub fn demote() {
        let param = libc::sched_param { sched_priority: 0 };
        // SAFETY: as in `promote`; going back to SCHED_OTHER needs no permission.
        let _ = unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
    }

    pub fn current() -> (i32, i32) {
        let mut param = libc::sched_param { sched_priority: 0 };
        // SAFETY: both calls only read the calling thread's scheduling state; the second writes
        // one sched_param through a pointer to a live local.
        let policy = unsafe { libc::sched_getscheduler(0) };
        let _ = unsafe { libc::sched_getparam(0, &mut param) };
        (policy & !libc::SCHED_RESET_ON_FORK, param.sched_priority)
    }
}

#[cfg(not(target_os = "linux"))]
mod imp {
    pub fn promote(_priority: i32) -> Result<(), String> {
        Err("real-time scheduling is only implemented on Linux".to_string())
    }

    pub fn demote() {}

    pub fn current() -> (i32, i32) {
        (0, 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn physics_outranks_the_commander_which_outranks_the_datagram_threads() {
        assert!(Loop::Physics.priority() > Loop::Commander.priority());
        assert!(Loop::Commander.priority() > Loop::Inbound.priority());
        // A sender that is behind must not starve the receiver of the commands it waits for
        // (at equal FIFO priority it would: 1,000 vehicles answered no command).
        assert!(Loop::Inbound.priority() > Loop::Datagrams.priority());
        for l in [Loop::Physics, Loop::Commander, Loop::Inbound, Loop::Datagrams] {
            assert!((1..=99).contains(&l.priority()));
        }
    }

    #[test]
    fn a_promoted_thread_reports_fifo_and_its_children_start_normal() {
        // On its own thread: the test harness's threads must stay as they are.
        let r = std::thread::spawn(|| {
            let promoted = promote(Loop::Datagrams);
            let me = current();
            let child = std::thread::spawn(current).join().unwrap_or((-1, -1));
            (promoted, me, child)
        })
        .join();
        let Ok((promoted, me, child)) = r else { panic!("the test thread panicked") };
        match promoted {
            Ok(()) => {
                #[cfg(target_os = "linux")]
                {
                    assert_eq!(me, (libc::SCHED_FIFO, Loop::Datagrams.priority()));
                    assert_eq!(child, (libc::SCHED_OTHER, 0), "SCHED_RESET_ON_FORK");
                }
            }
            // Not permitted here (no CAP_SYS_NICE): the thread is left as it was.
            Err(e) => {
                assert!(!e.is_empty());
                assert_eq!(me.1, 0);
            }
        }
    }

    #[test]
    fn a_scoped_promotion_ends_with_its_guard() {
        let r = std::thread::spawn(|| {
            let guard = scoped(true, Loop::Commander);
            let during = current();
            let promoted = guard.promoted;
            drop(guard);
            (promoted, during, current())
        })
        .join();
        let Ok((promoted, during, after)) = r else { panic!("the test thread panicked") };
        if promoted {
            assert_eq!(during.1, Loop::Commander.priority());
        }
        assert_eq!(after.1, 0);
    }

    #[test]
    fn disabled_promotes_nothing() {
        let r = std::thread::spawn(|| (promote_if(false, Loop::Physics), current())).join();
        let Ok((promoted, (_, priority))) = r else { panic!("the test thread panicked") };
        assert!(!promoted);
        assert_eq!(priority, 0);
    }
}
