//! Link impairment: loss, delay, jitter, duplication and reordering of whole datagrams, one
//! direction of one link at a time, deterministic for a seed.
//!
//! **What it is for.** Radio links drop, delay, repeat and reorder packets; the commander must
//! keep a formation through that (issue 6), and a result worth quoting must be reproducible.
//! So the impairment is a pure unit with its own small PRNG ([`crate::rng`]): the shell passes
//! the time in ([`Impairment::submit`] when a datagram is sent, [`Impairment::drain_due`] when
//! it may be delivered) and the same seed and the same submissions give the same schedule, on real
//! sockets (`fleet.rs`, on simulated time) and in the in-process harness alike
//! (`quadform::commander::inprocess`). It knows nothing of MAVLink: a datagram is any `T`.
//!
//! **The model, per datagram, in this order** (each draw from the PRNG, in this order):
//! 1. **loss**: dropped with `loss_probability`;
//! 2. **delay**: `delay_s + U(−jitter_s, +jitter_s)` (uniform), never below 0;
//! 3. **reordering**: with `reorder_probability` it is held back a further
//!    [`reorder_hold_s`](ImpairConfig::reorder_hold_s) = `2 jitter_s + REORDER_OVERTAKE_S`,
//!    so every datagram submitted up to [`REORDER_OVERTAKE_S`] (20 ms) after it overtakes it,
//!    whatever their jitter draws;
//! 4. **duplication**: with `duplicate_probability` a copy is delivered too, with its own delay
//!    draw (step 2; not lost, reordered or duplicated again).
//!
//! Jitter alone reorders too (two datagrams a few ms apart with ±20 ms of jitter often swap);
//! only step 3's are counted as reordered. Due datagrams come out by due time, ties in
//! submission order, so a zero configuration is a pass-through: every datagram, unchanged, in
//! order, at the instant it was submitted, and no random number is drawn.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// A reordered datagram is overtaken by every datagram submitted up to this long after it, s.
pub const REORDER_OVERTAKE_S: f64 = 0.02;

/// How one direction of a link is impaired. Probabilities in [0, 1], times in seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ImpairConfig {
    /// Probability that a datagram is lost.
    pub loss_probability: f64,
    /// The mean one-way delay added, s.
    pub delay_s: f64,
    /// Half-width of the uniform jitter about the delay, s (at most `delay_s`).
    pub jitter_s: f64,
    /// Probability that a datagram is delivered twice.
    pub duplicate_probability: f64,
    /// Probability that a datagram is held back so that later ones overtake it.
    pub reorder_probability: f64,
}

impl ImpairConfig {
    /// Nothing impaired: a pass-through.
    pub fn is_none(&self) -> bool {
        self.loss_probability == 0.0
            && self.delay_s == 0.0
            && self.jitter_s == 0.0
            && self.duplicate_probability == 0.0
            && self.reorder_probability == 0.0
    }

    /// The extra delay of a reordered datagram, s.
    pub fn reorder_hold_s(&self) -> f64 {
        2.0 * self.jitter_s + REORDER_OVERTAKE_S
    }

    /// Check the configuration; `what` names the direction in the message (e.g. `"uplink"`).
    pub fn validate(&self, what: &str) -> Result<(), String> {
        for (name, p) in [
            ("loss", self.loss_probability),
            ("duplicate", self.duplicate_probability),
            ("reorder", self.reorder_probability),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!("{what} {name} probability must be in [0, 1], got {p}"));
            }
        }
        for (name, t) in [("delay", self.delay_s), ("jitter", self.jitter_s)] {
            if !(0.0..=3600.0).contains(&t) {
                return Err(format!(
                    "{what} {name} must be a finite number of milliseconds, 0 to 3,600,000, got {} ms",
                    t * 1e3
                ));
            }
        }
        if self.jitter_s > self.delay_s {
            return Err(format!(
                "{what} jitter ({} ms) must not exceed the delay ({} ms): a delay is never negative",
                self.jitter_s * 1e3,
                self.delay_s * 1e3
            ));
        }
        Ok(())
    }
}

/// What an impairment did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ImpairStats {
    /// Datagrams submitted.
    pub submitted: u64,
    /// Datagrams lost.
    pub lost: u64,
    /// Datagrams delivered twice (the copies).
    pub duplicated: u64,
    /// Datagrams held back to be overtaken.
    pub reordered: u64,
    /// Datagrams handed out by `drain_due` (copies included).
    pub delivered: u64,
}

impl ImpairStats {
    /// The sum of two counts (a fleet's directions, say).
    pub fn add(&mut self, other: &ImpairStats) {
        self.submitted += other.submitted;
        self.lost += other.lost;
        self.duplicated += other.duplicated;
        self.reordered += other.reordered;
        self.delivered += other.delivered;
    }
}

pub use crate::rng::SplitMix64;

/// Which way a datagram goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// To the vehicle.
    Uplink,
    /// From the vehicle.
    Downlink,
}

/// The seed of one direction of one vehicle's link from the run's `--link-seed`: every stream
/// its own, none correlated with another's.
pub fn stream_seed(link_seed: u64, vehicle: usize, direction: Direction) -> u64 {
    let d = match direction {
        Direction::Uplink => 1u64,
        Direction::Downlink => 2u64,
    };
    crate::rng::vehicle_stream(link_seed, vehicle, d)
}

/// The nanosecond a time falls in (due times are ordered as integers).
fn due_ns(t_s: f64) -> i64 {
    (t_s * 1e9).round() as i64
}

/// One direction of one link, impaired (see the module doc).
#[derive(Clone, Debug)]
pub struct Impairment<T> {
    config: ImpairConfig,
    rng: SplitMix64,
    /// Held datagrams by (due ns, submission number): a min-heap.
    queue: BinaryHeap<Reverse<(i64, u64, Held<T>)>>,
    next: u64,
    stats: ImpairStats,
}

/// A datagram in the queue; compared by the key beside it only.
#[derive(Clone, Debug)]
struct Held<T>(T);

impl<T> PartialEq for Held<T> {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}
impl<T> Eq for Held<T> {}
impl<T> PartialOrd for Held<T> {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl<T> Ord for Held<T> {
    fn cmp(&self, _: &Self) -> std::cmp::Ordering {
        std::cmp::Ordering::Equal
    }
}

impl<T: Clone> Impairment<T> {
    /// An impairment with `config`, its PRNG seeded with `seed` (see [`stream_seed`]).
    pub fn new(config: ImpairConfig, seed: u64) -> Self {
        Self { config, rng: SplitMix64::new(seed), queue: BinaryHeap::new(), next: 0, stats: ImpairStats::default() }
    }

    /// The configuration.
    pub fn config(&self) -> &ImpairConfig {
        &self.config
    }

    /// What it has done so far.
    pub fn stats(&self) -> ImpairStats {
        self.stats
    }

    /// Datagrams held, not yet due.
    pub fn in_flight(&self) -> usize {
        self.queue.len()
    }

    fn hold(&mut self, due_s: f64, datagram: T) {
        self.queue.push(Reverse((due_ns(due_s), self.next, Held(datagram))));
        self.next += 1;
    }

    fn delay_draw(&mut self) -> f64 {
        let c = self.config;
        if c.jitter_s == 0.0 {
            return c.delay_s;
        }
        (c.delay_s + c.jitter_s * (2.0 * self.rng.next_f64() - 1.0)).max(0.0)
    }

    fn chance(&mut self, p: f64) -> bool {
        p > 0.0 && self.rng.next_f64() < p
    }

    /// A datagram sent at `now_s`.
    pub fn submit(&mut self, now_s: f64, datagram: T) {
        self.stats.submitted += 1;
        let c = self.config;
        if self.chance(c.loss_probability) {
            self.stats.lost += 1;
            return;
        }
        let mut delay_s = self.delay_draw();
        if self.chance(c.reorder_probability) {
            self.stats.reordered += 1;
            delay_s += c.reorder_hold_s();
        }
        if self.chance(c.duplicate_probability) {
            self.stats.duplicated += 1;
            let copy_delay_s = self.delay_draw();
            self.hold(now_s + copy_delay_s, datagram.clone());
        }
        self.hold(now_s + delay_s, datagram);
    }

    /// Move every datagram due by `now_s` into `out`, by due time (ties: as submitted).
    pub fn drain_due(&mut self, now_s: f64, out: &mut Vec<T>) {
        let now_ns = due_ns(now_s);
        while self.queue.peek().is_some_and(|Reverse((due, _, _))| *due <= now_ns) {
            if let Some(Reverse((_, _, Held(d)))) = self.queue.pop() {
                self.stats.delivered += 1;
                out.push(d);
            }
        }
    }
}

/// Both directions of a link.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkImpairment {
    /// To the vehicle.
    pub uplink: ImpairConfig,
    /// From the vehicle.
    pub downlink: ImpairConfig,
    /// The run's seed; each vehicle's directions get their own stream of it ([`stream_seed`]).
    pub seed: u64,
}

impl LinkImpairment {
    /// Nothing impaired either way.
    pub fn is_none(&self) -> bool {
        self.uplink.is_none() && self.downlink.is_none()
    }

    /// Check both directions.
    pub fn validate(&self) -> Result<(), String> {
        self.uplink.validate("uplink")?;
        self.downlink.validate("downlink")
    }

    /// The impairment of `vehicle`'s link in `direction`.
    pub fn for_vehicle<T: Clone>(&self, vehicle: usize, direction: Direction) -> Impairment<T> {
        let config = match direction {
            Direction::Uplink => self.uplink,
            Direction::Downlink => self.downlink,
        };
        Impairment::new(config, stream_seed(self.seed, vehicle, direction))
    }
}

/// Counts of both directions, for a report.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// To the vehicles.
    pub uplink: ImpairStats,
    /// From the vehicles.
    pub downlink: ImpairStats,
}

impl std::fmt::Display for LinkStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let one = |s: &ImpairStats| {
            format!("{} sent, {} lost, {} duplicated, {} reordered", s.submitted, s.lost, s.duplicated, s.reordered)
        };
        write!(f, "uplink {}; downlink {}", one(&self.uplink), one(&self.downlink))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Submit `n` datagrams numbered 0.. every `period_s`, draining at 0.1 ms steps; each
    /// delivery as (number, delivery time).
    fn run(config: ImpairConfig, seed: u64, n: usize, period_s: f64) -> (Vec<(usize, f64)>, ImpairStats) {
        let mut imp = Impairment::new(config, seed);
        let mut out = Vec::new();
        let mut got = Vec::new();
        let step_s = 1e-4;
        let end_s = n as f64 * period_s + 1.0;
        let mut next = 0usize;
        let mut k = 0u64;
        loop {
            let now_s = k as f64 * step_s;
            if now_s > end_s {
                break;
            }
            while next < n && (next as f64 * period_s) <= now_s + 1e-12 {
                imp.submit(next as f64 * period_s, next);
                next += 1;
            }
            imp.drain_due(now_s, &mut out);
            got.extend(out.drain(..).map(|d| (d, now_s)));
            k += 1;
        }
        (got, imp.stats())
    }

    /// A binomial count's bounds at about 5 standard deviations.
    fn within_binomial(count: u64, n: u64, p: f64) -> bool {
        let mean = n as f64 * p;
        let sd = (n as f64 * p * (1.0 - p)).sqrt();
        (count as f64 - mean).abs() <= 5.0 * sd + 1.0
    }

    #[test]
    fn zero_config_is_a_pass_through_in_order_at_once() {
        let mut imp = Impairment::new(ImpairConfig::default(), 7);
        let mut out = Vec::new();
        for k in 0..1000u32 {
            imp.submit(f64::from(k) * 1e-3, k.to_le_bytes().to_vec());
            imp.drain_due(f64::from(k) * 1e-3, &mut out);
            assert_eq!(out.len(), (k + 1) as usize, "delivered at the instant it was sent");
        }
        let expect: Vec<Vec<u8>> = (0..1000u32).map(|k| k.to_le_bytes().to_vec()).collect();
        assert_eq!(out, expect);
        assert_eq!(imp.stats(), ImpairStats { submitted: 1000, delivered: 1000, ..ImpairStats::default() });
        assert!(ImpairConfig::default().is_none());
    }

    #[test]
    fn the_loss_fraction_is_the_configured_one() {
        for p in [0.05, 0.2, 0.5] {
            let n = 20_000;
            let config = ImpairConfig { loss_probability: p, ..ImpairConfig::default() };
            let (got, stats) = run(config, 42, n, 1e-3);
            assert_eq!(stats.lost as usize + got.len(), n);
            assert!(within_binomial(stats.lost, n as u64, p), "p {p}: lost {} of {n}", stats.lost);
            let frac = stats.lost as f64 / n as f64;
            println!("loss {p}: measured {frac:.4}");
        }
    }

    #[test]
    fn delays_stay_within_delay_plus_minus_jitter_and_fill_it() {
        let config = ImpairConfig { delay_s: 0.05, jitter_s: 0.02, ..ImpairConfig::default() };
        let (got, stats) = run(config, 3, 5000, 1e-3);
        assert_eq!(got.len(), 5000);
        assert_eq!(stats.lost + stats.duplicated + stats.reordered, 0);
        let delays: Vec<f64> = got.iter().map(|&(k, at)| at - k as f64 * 1e-3).collect();
        let (lo, hi) = delays.iter().fold((f64::MAX, f64::MIN), |(a, b), &d| (a.min(d), b.max(d)));
        // Drained at 0.1 ms steps: a delivery is at most one step after it was due.
        assert!(lo >= 0.03 - 1e-9 && hi <= 0.07 + 1e-4 + 1e-9, "delays in [{lo}, {hi}]");
        assert!(lo < 0.032 && hi > 0.068, "the whole ±jitter band is used: [{lo}, {hi}]");
        let mean = delays.iter().sum::<f64>() / delays.len() as f64;
        assert!((mean - 0.05).abs() < 0.001, "mean delay {mean}");
        // Jitter of ±20 ms at 1 ms spacing reorders on its own.
        assert!(got.windows(2).any(|w| w[1].0 < w[0].0));
    }

    #[test]
    fn duplicates_and_reorders_come_at_their_rates() {
        let n = 20_000;
        let config = ImpairConfig {
            delay_s: 0.01,
            duplicate_probability: 0.1,
            reorder_probability: 0.05,
            ..ImpairConfig::default()
        };
        // 5 ms apart, no jitter: only the reordered ones can be overtaken.
        let (got, stats) = run(config, 11, n, 5e-3);
        assert!(within_binomial(stats.duplicated, n as u64, 0.1), "duplicated {}", stats.duplicated);
        assert!(within_binomial(stats.reordered, n as u64, 0.05), "reordered {}", stats.reordered);
        assert_eq!(got.len(), n + stats.duplicated as usize);
        let mut seen = vec![0u32; n];
        for &(k, _) in &got {
            seen[k] += 1;
        }
        assert_eq!(seen.iter().filter(|&&c| c == 2).count() as u64, stats.duplicated);
        // A datagram delivered after a later-numbered one: exactly the reordered ones (a
        // reordered one's copy, if it has one, comes on time; the held original is overtaken).
        let mut overtaken = 0;
        let mut newest = None::<usize>;
        for &(k, _) in &got {
            if newest.is_some_and(|m| k < m) {
                overtaken += 1;
            }
            newest = Some(newest.map_or(k, |m| m.max(k)));
        }
        assert_eq!(overtaken, stats.reordered, "every reordered datagram, and only those, is overtaken");
        println!("duplicated {} / {n}, reordered {} / {n}", stats.duplicated, stats.reordered);
    }

    #[test]
    fn the_same_seed_gives_the_same_schedule_and_another_seed_another() {
        let config = ImpairConfig {
            loss_probability: 0.2,
            delay_s: 0.05,
            jitter_s: 0.02,
            duplicate_probability: 0.05,
            reorder_probability: 0.05,
        };
        let a = run(config, 99, 3000, 2e-3);
        let b = run(config, 99, 3000, 2e-3);
        let c = run(config, 100, 3000, 2e-3);
        assert_eq!(a, b);
        assert_ne!(a.0, c.0);
    }

    #[test]
    fn streams_differ_by_vehicle_and_direction() {
        let seeds = [
            stream_seed(1, 0, Direction::Uplink),
            stream_seed(1, 0, Direction::Downlink),
            stream_seed(1, 1, Direction::Uplink),
            stream_seed(2, 0, Direction::Uplink),
        ];
        for i in 0..seeds.len() {
            for j in i + 1..seeds.len() {
                assert_ne!(seeds[i], seeds[j]);
            }
        }
    }

    #[test]
    fn bad_configurations_are_refused_with_what_is_wrong() {
        let ok = ImpairConfig { loss_probability: 0.2, delay_s: 0.05, jitter_s: 0.02, ..ImpairConfig::default() };
        assert_eq!(ok.validate("uplink"), Ok(()));
        let e = ImpairConfig { loss_probability: 1.5, ..ok }.validate("uplink").unwrap_err();
        assert!(e.contains("uplink loss probability must be in [0, 1]"), "{e}");
        let e = ImpairConfig { reorder_probability: f64::NAN, ..ok }.validate("downlink").unwrap_err();
        assert!(e.contains("downlink reorder"), "{e}");
        let e = ImpairConfig { delay_s: -0.01, jitter_s: 0.0, ..ok }.validate("uplink").unwrap_err();
        assert!(e.contains("delay must be a finite number"), "{e}");
        let e = ImpairConfig { jitter_s: 0.06, ..ok }.validate("uplink").unwrap_err();
        assert!(e.contains("must not exceed the delay"), "{e}");
        let e = ImpairConfig { delay_s: f64::INFINITY, ..ok }.validate("uplink").unwrap_err();
        assert!(e.contains("finite"), "{e}");
    }
}
