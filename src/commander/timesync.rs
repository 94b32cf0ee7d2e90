//! MAVLink TIMESYNC for one vehicle: the link's round-trip time and the vehicle's clock offset,
//! pure (times are passed in; no socket, no clock).
//!
//! **What it is for.** The commander ticks on telemetry stamped with the vehicle's clock
//! (`time_boot_ms`) and predicts each vehicle's state to "now" over the link delay
//! (`track.rs`). That needs two numbers per vehicle: how long a message takes to arrive (the
//! one-way delay, half the round trip) and how the vehicle's clock relates to the commander's
//! (`vehicle − commander`, to turn a telemetry stamp into the commander's time and so into an
//! age). TIMESYNC (common.xml) gives both: a request carries `tc1 = 0, ts1 = sender's time, ns`;
//! the answer carries `tc1 = the responder's time, ns` and the request's `ts1` echoed. When our
//! reply comes back at `t3` for our request sent at `t1 = ts1`, with the vehicle's stamp `tc1`:
//! ```text
//! round trip = t3 − t1,   offset = tc1 − (t1 + t3) / 2   (exact when both ways take as long)
//! ```
//! The offset's error is half the asymmetry of the two ways, `(up − down) / 2`, which is at
//! most half the round trip minus the fastest possible one-way delay.
//!
//! **Why it is filtered so.** PX4 (`src/lib/timesync/Timesync.cpp`) runs a double exponential
//! smoothing of every offset sample whose RTT is under 10 ms, with gains scheduled over 500
//! samples, and resets after 5 consecutive samples more than 100 ms away from the estimate (a
//! clock jump: the other side rebooted). That converges slowly and lets every sample's
//! asymmetry in. We keep PX4's outer shape (reject, detect jumps, reset) but estimate like NTP's
//! clock filter: over the last [`WINDOW`] samples,
//! - the **offset** comes from the sample with the **smallest round trip** (ties: the newest):
//!   queueing only ever adds delay, so the fastest exchange is the one least distorted, and its
//!   error is bounded by its own asymmetry. A single slow or lopsided exchange cannot move it.
//! - the **round trip** is the **median** of the window: what a typical message sees (the delay
//!   to compensate for), robust to the occasional spike that a mean or EWMA would smear in.
//!
//! Outliers are rejected: a reply whose `ts1` is not one of our recent requests (another
//! station's exchange, a duplicate, a reply to a request we have forgotten), a non-positive
//! stamp, a negative round trip or one above [`MAX_RTT_S`] (10 s: absurd on any link we fly
//! over). A sample whose offset is impossible given the best sample (their uncertainty
//! intervals `offset ± rtt/2` do not overlap, with [`JUMP_MARGIN_S`] for drift) is held back;
//! [`JUMP_SAMPLES`] of them in a row mean the vehicle's clock jumped, and the window restarts
//! from them. Everything is fixed-size: no allocation, no panic on hostile numbers (the
//! arithmetic is in `i128`).
//!
//! **How the shell uses it.** One `TimeSync` per vehicle. Every so often (PX4 and the simulated
//! vehicle do 10 Hz on the offboard link) send `request(now)` to the vehicle. Hand every
//! `TIMESYNC` from that vehicle to `on_timesync(now, &m)` and send back what it returns (the
//! vehicle's own requests must be answered). Then `one_way_s()` is the delay to predict over and
//! `vehicle_clock_offset_s()` turns a stamp into commander time: `t = stamp − offset`.

use mavlink::dialects::common::TIMESYNC_DATA;

/// How many samples the estimates rest on (1.6 s of history at 10 Hz).
pub const WINDOW: usize = 16;
/// How many of our requests may be awaiting an answer at once (the oldest is forgotten).
const PENDING: usize = 16;
/// The largest round trip believed, s.
pub const MAX_RTT_S: f64 = 10.0;
const MAX_RTT_NS: i128 = 10_000_000_000;
/// Slack on the consistency check, s: the clocks drift apart over a window (100 ppm × 16 s is
/// 1.6 ms), and a clock jump worth detecting is far larger.
pub const JUMP_MARGIN_S: f64 = 0.01;
const JUMP_MARGIN_NS: i128 = 10_000_000;
/// Consecutive inconsistent samples that mean the vehicle's clock jumped.
pub const JUMP_SAMPLES: usize = 3;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Sample {
    rtt_ns: i128,
    /// Twice the offset (vehicle − commander), ns: `2 tc1 − t1 − t3`, exact in integers.
    offset_x2_ns: i128,
}

/// Round-trip and clock-offset estimation for one vehicle (see the module doc).
#[derive(Clone, Debug)]
pub struct TimeSync {
    /// `ts1` of our requests awaiting an answer; 0 marks a free slot.
    pending: [i64; PENDING],
    next_pending: usize,
    /// A ring of accepted samples: `len` of them, the oldest at `(head + WINDOW - len) % WINDOW`.
    window: [Sample; WINDOW],
    len: usize,
    head: usize,
    /// Consecutive samples inconsistent with the estimate, and the newest of them.
    inconsistent: usize,
    /// The window's median round trip, s, kept as samples arrive: the control tick asks for it
    /// per vehicle per tick, samples come a few times a second.
    median_rtt_s: Option<f64>,
    /// The window's smallest-round-trip sample ([`TimeSync::best`]), kept likewise: the clock
    /// offset is asked for per vehicle per tick too.
    best_sample: Option<Sample>,
    /// Requests answered, and requests given up on (overwritten or forgotten unanswered): the
    /// link's loss, from exchanges that are over ([`TimeSync::loss_fraction`]).
    answered: u64,
    unanswered: u64,
}

impl Default for TimeSync {
    fn default() -> Self {
        Self::new()
    }
}

/// Seconds on a clock as that clock's nanoseconds (saturating; NaN is 0).
fn ns(t_s: f64) -> i64 {
    (t_s * 1e9).round() as i64
}

impl TimeSync {
    /// Nothing measured yet.
    pub fn new() -> Self {
        Self {
            pending: [0; PENDING],
            next_pending: 0,
            window: [Sample::default(); WINDOW],
            len: 0,
            head: 0,
            inconsistent: 0,
            median_rtt_s: None,
            best_sample: None,
            answered: 0,
            unanswered: 0,
        }
    }

    /// A request to send now: `tc1 = 0`, `ts1` = `now_s` on the commander's clock, in ns.
    /// Remembered so that its answer can be recognised. A time at or before 0 cannot be
    /// matched (a stamp must be positive), so the shell's clock should start before the first
    /// request (any monotonic clock that has run a little does).
    pub fn request(&mut self, now_s: f64) -> TIMESYNC_DATA {
        let ts1 = ns(now_s);
        self.forget_stale(i128::from(ts1));
        if ts1 > 0 && !self.pending.contains(&ts1) {
            if self.pending[self.next_pending] != 0 {
                self.unanswered += 1; // its answer never came: 16 requests later it is lost
            }
            self.pending[self.next_pending] = ts1;
            self.next_pending = (self.next_pending + 1) % PENDING;
        }
        TIMESYNC_DATA { tc1: 0, ts1 }
    }

    /// A `TIMESYNC` from the vehicle, received at `now_s` (commander clock).
    /// - The answer to one of our requests: the estimate is updated; returns `None`.
    /// - The vehicle's own request (`tc1 = 0`): returns our answer to send back
    ///   (`tc1` = now in ns, at least 1 so it never reads as a request; `ts1` echoed).
    /// - Anything else (an unknown or repeated `ts1`, a non-positive stamp, a round trip
    ///   below 0 or above [`MAX_RTT_S`]): ignored, `None`.
    pub fn on_timesync(&mut self, now_s: f64, m: &TIMESYNC_DATA) -> Option<TIMESYNC_DATA> {
        if m.tc1 == 0 {
            return Some(TIMESYNC_DATA { tc1: ns(now_s).max(1), ts1: m.ts1 });
        }
        let now_ns = i128::from(ns(now_s));
        self.forget_stale(now_ns);
        if m.tc1 < 0 || m.ts1 <= 0 {
            return None;
        }
        let slot = self.pending.iter().position(|&p| p == m.ts1)?;
        self.pending[slot] = 0; // answered: a duplicate of this reply is unknown from now on
        self.answered += 1;
        let (t1, tc1) = (i128::from(m.ts1), i128::from(m.tc1));
        let rtt_ns = now_ns - t1;
        if !(0..=MAX_RTT_NS).contains(&rtt_ns) {
            return None;
        }
        self.add(Sample { rtt_ns, offset_x2_ns: 2 * tc1 - t1 - now_ns });
        None
    }

    /// The round trip, s: the median over the window (`None` before the first sample).
    pub fn round_trip_s(&self) -> Option<f64> {
        self.median_rtt_s
    }

    /// The window's round trips, ns, smallest first (the first `len` of them; the rest 0).
    fn sorted_rtts_ns(&self) -> [i128; WINDOW] {
        let mut rtts = [0i128; WINDOW];
        for (r, s) in rtts.iter_mut().zip(self.samples_oldest_first()) {
            *r = s.rtt_ns;
        }
        rtts[..self.len].sort_unstable();
        rtts
    }

    /// The median of the window's round trips, s.
    fn median_rtt(&self) -> Option<f64> {
        if self.len == 0 {
            return None;
        }
        let sorted = self.sorted_rtts_ns();
        let rtts = &sorted[..self.len];
        let mid = self.len / 2;
        let median_ns = if self.len % 2 == 1 { rtts[mid] as f64 } else { (rtts[mid - 1] + rtts[mid]) as f64 / 2.0 };
        Some(median_ns * 1e-9)
    }

    /// The one-way delay, s: half the round trip (the link is taken as symmetric).
    pub fn one_way_s(&self) -> Option<f64> {
        self.round_trip_s().map(|r| r / 2.0)
    }

    /// A slow one-way delay, s: half the window's 90th-percentile round trip (nearest rank:
    /// the second slowest of 16), `None` before the first sample. What a command may take to
    /// arrive, for a loop that must stay stable over the link
    /// ([`crate::control::inner_loop::link_latency_s`]; the median is what the prediction
    /// compensates). One spike, a loaded machine's, does not count.
    pub fn slow_one_way_s(&self) -> Option<f64> {
        if self.len == 0 {
            return None;
        }
        let rtts = self.sorted_rtts_ns();
        let rank = (self.len * 9).div_ceil(10).clamp(1, self.len);
        Some(rtts[rank - 1] as f64 * 0.5e-9)
    }

    /// The share of datagrams the link loses one way, from the exchanges that are over: a
    /// round trip survives both ways, `1 − p_rt = (1 − p)²` (the link taken as symmetric).
    /// 0 before any exchange is over. A request counts as lost once [`PENDING`] newer ones
    /// have been sent (1.6 s at 10 Hz) or [`MAX_RTT_S`] has passed without its answer.
    pub fn loss_fraction(&self) -> f64 {
        let over = self.answered + self.unanswered;
        if over == 0 {
            return 0.0;
        }
        let survived = self.answered as f64 / over as f64;
        (1.0 - survived.sqrt()).clamp(0.0, 1.0)
    }

    /// The vehicle's clock minus the commander's, s, from the window's smallest-round-trip
    /// sample (`None` before the first sample). A vehicle stamp `t_v` is commander time
    /// `t_v − offset`.
    pub fn vehicle_clock_offset_s(&self) -> Option<f64> {
        self.best_sample.map(|s| s.offset_x2_ns as f64 * 0.5e-9)
    }

    /// How many samples the estimates rest on now (at most [`WINDOW`]).
    pub fn samples(&self) -> usize {
        self.len
    }

    fn samples_oldest_first(&self) -> impl Iterator<Item = &Sample> {
        let start = (self.head + WINDOW - self.len) % WINDOW;
        (0..self.len).map(move |k| &self.window[(start + k) % WINDOW])
    }

    /// The smallest round trip in the window; of equals, the newest.
    fn best(&self) -> Option<Sample> {
        let mut best: Option<Sample> = None;
        for s in self.samples_oldest_first() {
            if best.is_none_or(|b| s.rtt_ns <= b.rtt_ns) {
                best = Some(*s);
            }
        }
        best
    }

    fn add(&mut self, sample: Sample) {
        if let Some(best) = self.best() {
            // Each sample puts the true offset within ±rtt/2 of its own (twice: ±rtt).
            let allowed = sample.rtt_ns + best.rtt_ns + 2 * JUMP_MARGIN_NS;
            if (sample.offset_x2_ns - best.offset_x2_ns).abs() > allowed {
                self.inconsistent += 1;
                if self.inconsistent < JUMP_SAMPLES {
                    return;
                }
                // The vehicle's clock jumped (it rebooted): start again from here.
                self.len = 0;
            }
        }
        self.inconsistent = 0;
        self.window[self.head] = sample;
        self.head = (self.head + 1) % WINDOW;
        self.len = (self.len + 1).min(WINDOW);
        self.median_rtt_s = self.median_rtt();
        self.best_sample = self.best();
    }

    /// Requests older than [`MAX_RTT_S`] will never be answered in time: free their slots.
    fn forget_stale(&mut self, now_ns: i128) {
        for p in &mut self.pending {
            if *p != 0 && now_ns - i128::from(*p) > MAX_RTT_NS {
                *p = 0;
                self.unanswered += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The simulated vehicle's stamp (sim/src/link/node.rs truncates).
    fn vehicle_nanos(t_s: f64) -> i64 {
        (t_s * 1e9) as i64
    }

    /// One exchange over a link: request at `t_s` (commander clock), `up_s` to the vehicle,
    /// whose clock reads commander + `offset_s`, `down_s` back. Returns the arrival time.
    fn exchange(ts: &mut TimeSync, t_s: f64, up_s: f64, down_s: f64, offset_s: f64) -> f64 {
        let request = ts.request(t_s);
        assert_eq!(request.tc1, 0);
        let reply = TIMESYNC_DATA { tc1: vehicle_nanos(t_s + up_s + offset_s), ts1: request.ts1 };
        let back = t_s + up_s + down_s;
        assert!(ts.on_timesync(back, &reply).is_none(), "a reply is not answered");
        back
    }

    /// A small deterministic generator (xorshift64*), uniform in [0, 1).
    struct Noise(u64);
    impl Noise {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn a_constant_delay_and_offset_are_measured_within_a_microsecond() {
        for offset_s in [123.456_789, -50.25, 0.0] {
            let mut ts = TimeSync::new();
            assert!(ts.round_trip_s().is_none() && ts.vehicle_clock_offset_s().is_none());
            let mut t = 100.0;
            for _ in 0..20 {
                exchange(&mut ts, t, 0.0037, 0.0037, offset_s);
                t += 0.1;
            }
            assert_eq!(ts.samples(), WINDOW);
            let rtt = ts.round_trip_s().unwrap_or(f64::NAN);
            assert!((rtt - 0.0074).abs() < 1e-6, "{rtt}");
            assert!((ts.one_way_s().unwrap_or(f64::NAN) - 0.0037).abs() < 1e-6);
            let off = ts.vehicle_clock_offset_s().unwrap_or(f64::NAN);
            assert!((off - offset_s).abs() < 1e-6, "{off} vs {offset_s}");
        }
    }

    /// A link losing a fifth of its datagrams each way, 50 ± 20 ms: the loss is measured from
    /// the exchanges that are over, a slow one-way delay is the window's second slowest round
    /// trip halved, and a clean link reads 0 and its own delay.
    #[test]
    fn the_links_loss_and_slowest_delay_are_measured() {
        let mut noise = Noise(0x2545_f491_4f6c_dd1d);
        let mut ts = TimeSync::new();
        assert_eq!(ts.loss_fraction(), 0.0);
        assert!(ts.slow_one_way_s().is_none());
        let mut t = 10.0;
        let mut recent = Vec::new();
        for _ in 0..4000 {
            let request = ts.request(t);
            let (up, down) = (0.03 + 0.04 * noise.next(), 0.03 + 0.04 * noise.next());
            if noise.next() >= 0.2 && noise.next() >= 0.2 {
                let reply = TIMESYNC_DATA { tc1: vehicle_nanos(t + up), ts1: request.ts1 };
                assert!(ts.on_timesync(t + up + down, &reply).is_none());
                recent.push(up + down);
            }
            t += 0.1;
        }
        let p = ts.loss_fraction();
        assert!((p - 0.2).abs() < 0.02, "loss {p}");
        let mut last: Vec<f64> = recent.iter().rev().take(WINDOW).copied().collect();
        last.sort_by(f64::total_cmp);
        let slow = last[WINDOW - 2] / 2.0; // the second slowest of 16
        let measured = ts.slow_one_way_s().unwrap_or(f64::NAN);
        assert!((measured - slow).abs() < 1e-6, "{measured} vs {slow}");
        assert!(measured > 0.05 && measured <= 0.07, "{measured}");
        let mut clean = TimeSync::new();
        for k in 0..40 {
            exchange(&mut clean, 1.0 + 0.1 * f64::from(k), 0.0001, 0.0001, 0.0);
        }
        assert_eq!(clean.loss_fraction(), 0.0);
        assert!((clean.slow_one_way_s().unwrap_or(f64::NAN) - 0.0001).abs() < 1e-6);
        // One spike among fast exchanges is not the link's delay.
        exchange(&mut clean, 10.0, 0.2, 0.2, 0.0);
        assert!((clean.slow_one_way_s().unwrap_or(f64::NAN) - 0.0001).abs() < 1e-6);
    }

    /// Jittery delays both ways: the offset is the fastest exchange's, so its error is that
    /// exchange's asymmetry (up − down)/2; the round trip is the median; a 0.5 s spike now and
    /// then moves neither.
    #[test]
    fn jitter_leaves_the_offset_within_the_fastest_exchanges_asymmetry() {
        let (min_s, jitter_s, offset_s) = (0.002, 0.006, 42.0);
        let mut noise = Noise(0x9e37_79b9_7f4a_7c15);
        let mut ts = TimeSync::new();
        let mut recent: Vec<(f64, f64)> = Vec::new(); // (true rtt, true asymmetry / 2)
        let mut t = 10.0;
        for k in 0..300 {
            let mut up = min_s + jitter_s * noise.next();
            let down = min_s + jitter_s * noise.next();
            if k % 37 == 5 {
                up += 0.5; // a spike
            }
            exchange(&mut ts, t, up, down, offset_s);
            t += 0.1;
            recent.push((up + down, (up - down) / 2.0));
            if recent.len() > WINDOW {
                recent.remove(0);
            }
            let err = ts.vehicle_clock_offset_s().unwrap_or(f64::NAN) - offset_s;
            let fastest = recent.iter().fold((f64::INFINITY, 0.0), |a, &b| if b.0 <= a.0 { b } else { a });
            assert!((err - fastest.1).abs() < 5e-9, "sample {k}: error {err} vs asymmetry {}", fastest.1);
            assert!(err.abs() <= fastest.0 / 2.0 - min_s + 5e-9, "bounded by the fastest exchange");
            if k >= WINDOW {
                let mut rtts: Vec<f64> = recent.iter().map(|r| r.0).collect();
                rtts.sort_by(f64::total_cmp);
                let median = (rtts[WINDOW / 2 - 1] + rtts[WINDOW / 2]) / 2.0;
                let rtt = ts.round_trip_s().unwrap_or(f64::NAN);
                assert!((rtt - median).abs() < 5e-9, "{rtt} vs median {median}");
                // Near the distribution's median (2 min + jitter), spikes or not.
                assert!((rtt - (2.0 * min_s + jitter_s)).abs() < 0.003, "{rtt}");
            }
        }
    }

    #[test]
    fn replies_to_unknown_repeated_or_stale_requests_are_ignored() {
        let mut ts = TimeSync::new();
        // Never asked.
        assert!(ts.on_timesync(1.0, &TIMESYNC_DATA { tc1: 5_000_000_000, ts1: 900_000_000 }).is_none());
        assert_eq!(ts.samples(), 0);
        // Asked once, answered twice: the second copy is unknown.
        let r = ts.request(1.0);
        let reply = TIMESYNC_DATA { tc1: 7_000_000_000, ts1: r.ts1 };
        ts.on_timesync(1.01, &reply);
        ts.on_timesync(1.02, &reply);
        assert_eq!(ts.samples(), 1);
        assert!((ts.round_trip_s().unwrap_or(f64::NAN) - 0.01).abs() < 1e-9);
        // Answered after more than 10 s: forgotten.
        let r = ts.request(2.0);
        ts.on_timesync(12.5, &TIMESYNC_DATA { tc1: 7_000_000_000, ts1: r.ts1 });
        assert_eq!(ts.samples(), 1);
        // A reply that would arrive before it was sent, a negative stamp: ignored.
        let r = ts.request(20.0);
        ts.on_timesync(19.0, &TIMESYNC_DATA { tc1: 7_000_000_000, ts1: r.ts1 });
        ts.on_timesync(20.1, &TIMESYNC_DATA { tc1: -3, ts1: r.ts1 });
        assert_eq!(ts.samples(), 1);
        // A request at time 0 cannot be matched.
        let r = ts.request(0.0);
        ts.on_timesync(0.01, &TIMESYNC_DATA { tc1: 7_000_000_000, ts1: r.ts1 });
        assert_eq!(ts.samples(), 1);
    }

    #[test]
    fn overlapping_requests_are_matched_by_their_stamp() {
        let mut ts = TimeSync::new();
        let a = ts.request(5.0);
        let b = ts.request(5.1);
        // b's answer first (0.02 s round trip), then a's (0.2 s).
        ts.on_timesync(5.12, &TIMESYNC_DATA { tc1: vehicle_nanos(5.11 + 3.0), ts1: b.ts1 });
        ts.on_timesync(5.2, &TIMESYNC_DATA { tc1: vehicle_nanos(5.1 + 3.0), ts1: a.ts1 });
        assert_eq!(ts.samples(), 2);
        assert!((ts.vehicle_clock_offset_s().unwrap_or(f64::NAN) - 3.0).abs() < 1e-6);
        assert!((ts.round_trip_s().unwrap_or(f64::NAN) - 0.11).abs() < 1e-9);
    }

    #[test]
    fn the_vehicles_own_request_gets_a_correct_reply() {
        let mut ts = TimeSync::new();
        let reply = ts.on_timesync(12.5, &TIMESYNC_DATA { tc1: 0, ts1: 777_000 });
        assert_eq!(reply, Some(TIMESYNC_DATA { tc1: 12_500_000_000, ts1: 777_000 }));
        assert_eq!(ts.samples(), 0, "answering is not measuring");
        // Never a reply that reads as a request, whatever our clock says.
        let early = ts.on_timesync(0.0, &TIMESYNC_DATA { tc1: 0, ts1: -5 });
        assert_eq!(early, Some(TIMESYNC_DATA { tc1: 1, ts1: -5 }));
    }

    #[test]
    fn a_vehicle_reboot_is_followed_after_a_few_samples() {
        let mut ts = TimeSync::new();
        let mut t = 50.0;
        for _ in 0..10 {
            exchange(&mut ts, t, 0.001, 0.001, 30.0);
            t += 0.1;
        }
        // The vehicle restarts: its clock is now 80 s behind where it was (about 1 s since boot).
        for k in 0..JUMP_SAMPLES {
            let before = ts.vehicle_clock_offset_s().unwrap_or(f64::NAN);
            assert!((before - 30.0).abs() < 1e-6, "sample {k}: one odd sample does not move it");
            exchange(&mut ts, t, 0.001, 0.001, -50.0);
            t += 0.1;
        }
        assert!((ts.vehicle_clock_offset_s().unwrap_or(f64::NAN) + 50.0).abs() < 1e-6);
        assert_eq!(ts.samples(), 1);
    }

    proptest::proptest! {
        /// Whatever arrives, nothing panics and every estimate is finite and in range.
        #[test]
        fn hostile_values_never_panic(
            ops in proptest::collection::vec(
                (0u8..3, -1e12f64..1e12, proptest::num::i64::ANY, proptest::num::i64::ANY, proptest::bool::ANY),
                1..60,
            ),
        ) {
            let mut ts = TimeSync::new();
            let mut last_ts1 = 0i64;
            for (kind, now, tc1, ts1, echo) in ops {
                let now = match kind { 0 => now, 1 => now.abs() * 1e-3, _ => [f64::NAN, f64::INFINITY, -0.0, 1e300][(tc1 as u64 % 4) as usize] };
                if ts1 % 3 == 0 {
                    last_ts1 = ts.request(now).ts1;
                } else {
                    let m = TIMESYNC_DATA { tc1: if ts1 % 5 == 0 { 0 } else { tc1 }, ts1: if echo { last_ts1 } else { ts1 } };
                    if let Some(reply) = ts.on_timesync(now, &m) {
                        proptest::prop_assert!(reply.tc1 > 0);
                        proptest::prop_assert_eq!(reply.ts1, m.ts1);
                    }
                }
                if let Some(r) = ts.round_trip_s() {
                    proptest::prop_assert!(r.is_finite() && (0.0..=MAX_RTT_S).contains(&r));
                    proptest::prop_assert_eq!(ts.one_way_s(), Some(r / 2.0));
                }
                if let Some(o) = ts.vehicle_clock_offset_s() {
                    proptest::prop_assert!(o.is_finite());
                }
                proptest::prop_assert!(ts.samples() <= WINDOW);
            }
        }
    }
}
