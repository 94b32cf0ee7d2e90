//! The queues between the simulator's physics loop and its datagram threads, shaped so that the
//! real-time loop never waits on them.
//!
//! Why it exists: the physics loop runs under `SCHED_FIFO` above the commander, and the datagram
//! threads below it (realtime.rs). A queue whose consumer can wait for a producer in the middle
//! of a push is a priority inversion: std's `mpsc` channel spins and yields while the slot it
//! reads is being written, and its waker takes a lock. When the receiving thread was preempted
//! by the commander's tick in that window, the physics loop yielded for up to 21 ms
//! (`sched_yield` in a `perf` profile of `fly mission/swarm-1000.toml`), and at the top FIFO
//! priority a yield finds nobody to yield to: the loop spins until the producer gets a core.
//!
//! A [`Handoff`] is a `Vec` behind a mutex. The real-time side only ever `try_lock`s it: if the
//! other thread holds it (for a `mem::swap` or a push, never longer), the loop keeps what it
//! had and tries again on its next tick, a millisecond later. The other side may block on the
//! lock, and a consumer that finds the queue empty parks until the producer unparks it (a
//! futex wake, no lock).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, MutexGuard, OnceLock};
use std::thread::Thread;
use std::time::Duration;

/// A queue of `T` from one thread to another (see the module documentation).
#[derive(Debug)]
pub struct Handoff<T> {
    queue: Mutex<Vec<T>>,
    closed: AtomicBool,
    /// The thread that waits in [`Handoff::take_all_wait`], once it has.
    consumer: OnceLock<Thread>,
}

impl<T> Default for Handoff<T> {
    fn default() -> Self {
        Handoff { queue: Mutex::new(Vec::new()), closed: AtomicBool::new(false), consumer: OnceLock::new() }
    }
}

impl<T> Handoff<T> {
    /// An empty, open queue.
    pub fn new() -> Self {
        Self::default()
    }

    /// The queue, locked, waiting if need be (a panic elsewhere leaves the `Vec` usable).
    fn lock(&self) -> MutexGuard<'_, Vec<T>> {
        self.queue.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// The queue, locked, if nobody holds it now.
    fn try_lock(&self) -> Option<MutexGuard<'_, Vec<T>>> {
        match self.queue.try_lock() {
            Ok(q) => Some(q),
            Err(std::sync::TryLockError::Poisoned(p)) => Some(p.into_inner()),
            Err(std::sync::TryLockError::WouldBlock) => None,
        }
    }

    fn wake(&self) {
        if let Some(t) = self.consumer.get() {
            t.unpark();
        }
    }

    /// A producer that may wait: move every item of `items` to the queue.
    pub fn push_all(&self, items: &mut Vec<T>) {
        if items.is_empty() {
            return;
        }
        self.lock().append(items);
        self.wake();
    }

    /// A producer that must not wait: move every item of `items` to the queue if nobody holds
    /// it; otherwise keep them in `items` (for the next try). Whether they went.
    pub fn try_push_all(&self, items: &mut Vec<T>) -> bool {
        if items.is_empty() {
            return true;
        }
        let Some(mut q) = self.try_lock() else { return false };
        q.append(items);
        drop(q);
        self.wake();
        true
    }

    /// A consumer that must not wait: append what is queued to `into`, if nobody holds the
    /// queue. Whether it looked.
    pub fn try_take_all(&self, into: &mut Vec<T>) -> bool {
        let Some(mut q) = self.try_lock() else { return false };
        if into.is_empty() {
            std::mem::swap(&mut *q, into);
        } else {
            into.append(&mut q);
        }
        true
    }

    /// A consumer that may wait: append what is queued to `into`, parking until something is
    /// (looking again every `recheck`, in case a wake-up went astray). Returns false once the
    /// queue is closed and empty.
    pub fn take_all_wait(&self, into: &mut Vec<T>, recheck: Duration) -> bool {
        let _ = self.consumer.get_or_init(std::thread::current);
        loop {
            {
                let mut q = self.lock();
                if !q.is_empty() {
                    into.append(&mut q);
                    return true;
                }
            }
            if self.closed.load(Ordering::Acquire) {
                // One last look: a producer may have pushed just before it closed.
                let mut q = self.lock();
                let any = !q.is_empty();
                into.append(&mut q);
                return any;
            }
            // An unpark between the look and here is not lost: it makes this return at once.
            std::thread::park_timeout(recheck);
        }
    }

    /// No more items will come: a waiting consumer returns.
    pub fn close(&self) {
        self.closed.store(true, Ordering::Release);
        self.wake();
    }

    /// Whether [`Handoff::close`] has been called.
    pub fn is_closed(&self) -> bool {
        self.closed.load(Ordering::Acquire)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn items_arrive_in_order_and_none_is_lost_across_threads() {
        let h = Arc::new(Handoff::new());
        let producer = {
            let h = h.clone();
            std::thread::spawn(move || {
                for chunk in (0..10_000u32).collect::<Vec<_>>().chunks(7) {
                    let mut items = chunk.to_vec();
                    h.push_all(&mut items);
                    assert!(items.is_empty());
                }
                h.close();
            })
        };
        let mut got = Vec::new();
        while h.take_all_wait(&mut got, Duration::from_millis(50)) {}
        producer.join().unwrap();
        assert_eq!(got, (0..10_000u32).collect::<Vec<_>>());
    }

    #[test]
    fn the_real_time_side_never_waits_for_a_held_queue_and_keeps_its_items() {
        let h: Handoff<u32> = Handoff::new();
        let held = h.lock();
        let mut pending = vec![1, 2];
        assert!(!h.try_push_all(&mut pending));
        assert_eq!(pending, vec![1, 2]);
        let mut into = Vec::new();
        assert!(!h.try_take_all(&mut into));
        drop(held);
        assert!(h.try_push_all(&mut pending));
        assert!(pending.is_empty());
        assert!(h.try_take_all(&mut into));
        assert_eq!(into, vec![1, 2]);
    }

    #[test]
    fn a_waiting_consumer_is_woken_by_a_push_and_by_close() {
        let h = Arc::new(Handoff::new());
        let consumer = {
            let h = h.clone();
            std::thread::spawn(move || {
                let mut got = Vec::new();
                let first = h.take_all_wait(&mut got, Duration::from_secs(10));
                let second = h.take_all_wait(&mut Vec::new(), Duration::from_secs(10));
                (first, got, second)
            })
        };
        std::thread::sleep(Duration::from_millis(50));
        h.push_all(&mut vec![7u8]);
        std::thread::sleep(Duration::from_millis(50));
        h.close();
        let started = std::time::Instant::now();
        let (first, got, second) = consumer.join().unwrap();
        assert!(first && !second);
        assert_eq!(got, vec![7]);
        assert!(started.elapsed() < Duration::from_secs(5), "close woke the consumer");
    }
}
