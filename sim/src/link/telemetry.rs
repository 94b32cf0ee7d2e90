//! Which messages a link streams, how often, and when each is next due.
//!
//! Each link starts with PX4's default rates for its kind (the offboard/API link is PX4's
//! "onboard" mode, the ground-station link its "normal" mode) and any message's rate can be
//! changed with `MAV_CMD_SET_MESSAGE_INTERVAL`. Time is simulated time, passed in: the
//! scheduler is pure, and its output is the list of message ids due now.
//!
//! A link's streams share one time grid: message `k` is due at `epoch + n · interval_k`. Streams
//! whose intervals divide one another (PX4's defaults: 100, 50, 10, 5 and 1 Hz) then come due
//! in the same step, as PX4's streams do in one pass of its mavlink loop (they all start
//! together), and leave in one datagram (`fleet.rs` packs a step's frames). With each
//! stream's own phase, as before, a vehicle's 262 frames a second on the offboard link took
//! 262 datagrams; on the grid they take 120 (`aligned_streams_share_their_steps`), and the
//! datagrams are the simulator's largest cost at 1,000 vehicles (docs/performance.md).

/// The two links every vehicle has.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkKind {
    /// The offboard/API link (PX4 SITL: binds 14580+i, sends to 14540+i).
    Offboard,
    /// The ground-station link (PX4 SITL: binds 18570+i, sends to 14550).
    Gcs,
}

/// Message ids of the common dialect the vehicle can stream.
pub mod ids {
    pub const HEARTBEAT: u32 = 0;
    pub const SYS_STATUS: u32 = 1;
    pub const SYSTEM_TIME: u32 = 2;
    pub const ATTITUDE: u32 = 30;
    pub const ATTITUDE_QUATERNION: u32 = 31;
    pub const LOCAL_POSITION_NED: u32 = 32;
    pub const GLOBAL_POSITION_INT: u32 = 33;
    pub const GPS_GLOBAL_ORIGIN: u32 = 49;
    pub const ATTITUDE_TARGET: u32 = 83;
    pub const TIMESYNC: u32 = 111;
    pub const HOME_POSITION: u32 = 242;
    pub const EXTENDED_SYS_STATE: u32 = 245;
    pub const AUTOPILOT_VERSION: u32 = 148;
    pub const PROTOCOL_VERSION: u32 = 300;
}

/// The messages that can be streamed, in a fixed order (the scheduler's slots).
pub const STREAMABLE: [u32; 11] = [
    ids::HEARTBEAT,
    ids::SYS_STATUS,
    ids::SYSTEM_TIME,
    ids::ATTITUDE,
    ids::ATTITUDE_QUATERNION,
    ids::LOCAL_POSITION_NED,
    ids::GLOBAL_POSITION_INT,
    ids::ATTITUDE_TARGET,
    ids::TIMESYNC,
    ids::HOME_POSITION,
    ids::EXTENDED_SYS_STATE,
];

/// PX4's default rate of `id` on a link of `kind`, Hz (0 = not streamed by default).
pub fn default_rate_hz(kind: LinkKind, id: u32) -> f64 {
    use ids::*;
    match (kind, id) {
        (_, HEARTBEAT) => 1.0,
        (LinkKind::Offboard, ATTITUDE) => 100.0,
        (LinkKind::Offboard, ATTITUDE_QUATERNION) => 50.0,
        (LinkKind::Offboard, GLOBAL_POSITION_INT) => 50.0,
        (LinkKind::Offboard, LOCAL_POSITION_NED) => 30.0,
        (LinkKind::Offboard, ATTITUDE_TARGET) => 10.0,
        (LinkKind::Offboard, TIMESYNC) => 10.0,
        (LinkKind::Offboard, EXTENDED_SYS_STATE) => 5.0,
        (LinkKind::Offboard, SYS_STATUS) => 5.0,
        (LinkKind::Offboard, SYSTEM_TIME) => 1.0,
        (LinkKind::Gcs, ATTITUDE) => 15.0,
        (LinkKind::Gcs, ATTITUDE_QUATERNION) => 10.0,
        (LinkKind::Gcs, GLOBAL_POSITION_INT) => 5.0,
        (LinkKind::Gcs, LOCAL_POSITION_NED) => 1.0,
        (LinkKind::Gcs, ATTITUDE_TARGET) => 2.0,
        (LinkKind::Gcs, SYS_STATUS) => 1.0,
        (LinkKind::Gcs, EXTENDED_SYS_STATE) => 1.0,
        (LinkKind::Gcs, SYSTEM_TIME) => 1.0,
        (LinkKind::Gcs, TIMESYNC) => 1.0,
        (_, HOME_POSITION) => 0.5,
        _ => 0.0,
    }
}

/// Why a rate change was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IntervalError {
    /// The message cannot be streamed by this vehicle.
    NotStreamable,
    /// The interval is not −1, 0 or a positive number of microseconds.
    BadInterval,
}

/// The stream schedule of one link.
#[derive(Clone, Debug)]
pub struct Telemetry {
    kind: LinkKind,
    /// The grid's origin, s: every stream's due times are this plus whole intervals.
    epoch_s: f64,
    /// This link's share of [`PHASE_SPREAD_S`], s: where its grid sits among a fleet's.
    spread_s: f64,
    interval_s: [f64; STREAMABLE.len()], // ∞ = off
    next_due_s: [f64; STREAMABLE.len()],
    /// The earliest of `next_due_s` over the streams that are on (∞ when none is): the physics
    /// asks every millisecond, and most milliseconds nothing is due.
    next_any_due_s: f64,
}

/// How far apart a fleet's vehicles' grids are spread, at most, s: the slowest common stream's
/// interval (HEARTBEAT, 1 Hz), so that every stream's frames, the 10 Hz and 1 Hz ones too, are
/// spread evenly over a fleet's steps (a spread of only 10 ms put every vehicle's 10 Hz frames
/// into one 20 ms commander tick of five, and the tick's p99 up by a third).
pub const PHASE_SPREAD_S: f64 = 1.0;

/// The first time of the grid `epoch_s + n · interval_s` at or after `t_s` (n ≥ 0).
fn grid_at_or_after(epoch_s: f64, interval_s: f64, t_s: f64) -> f64 {
    let n = ((t_s - epoch_s) / interval_s - 1e-9).ceil();
    epoch_s + n * interval_s
}

impl Telemetry {
    /// PX4's defaults for `kind`, the first messages due at `now_s`.
    pub fn new(kind: LinkKind, now_s: f64) -> Self {
        Self::staggered(kind, now_s, 0.0)
    }

    /// PX4's defaults for `kind`, on a grid shifted by `phase` (0–1) of [`PHASE_SPREAD_S`]; every
    /// stream starts at its first grid point from `now_s` on. A fleet gives each vehicle its
    /// own phase so that 255 vehicles do not all send their 100 Hz ATTITUDE in the same
    /// millisecond; a vehicle's own streams stay on one grid.
    pub fn staggered(kind: LinkKind, now_s: f64, phase: f64) -> Self {
        let phase = if phase.is_finite() { phase.rem_euclid(1.0) } else { 0.0 };
        let spread_s = phase * PHASE_SPREAD_S;
        let epoch_s = now_s - spread_s;
        let mut t = Self {
            kind,
            epoch_s,
            spread_s,
            interval_s: [f64::INFINITY; STREAMABLE.len()],
            next_due_s: [now_s; STREAMABLE.len()],
            next_any_due_s: now_s,
        };
        for (slot, &id) in STREAMABLE.iter().enumerate() {
            let interval = rate_to_interval(default_rate_hz(kind, id));
            t.interval_s[slot] = interval;
            if interval.is_finite() {
                t.next_due_s[slot] = grid_at_or_after(epoch_s, interval, now_s);
            }
        }
        t.refresh_next_any_due();
        t
    }

    fn refresh_next_any_due(&mut self) {
        self.next_any_due_s = self
            .interval_s
            .iter()
            .zip(&self.next_due_s)
            .filter(|(interval, _)| interval.is_finite())
            .fold(f64::INFINITY, |earliest, (_, &due)| earliest.min(due));
    }

    /// `MAV_CMD_SET_MESSAGE_INTERVAL`: `interval_us` −1 stops the message, 0 restores the
    /// default, a positive value sets the interval. Returns the new interval in s (∞ = off).
    pub fn set_interval(&mut self, id: u32, interval_us: f32, now_s: f64) -> Result<f64, IntervalError> {
        let slot = STREAMABLE.iter().position(|&s| s == id).ok_or(IntervalError::NotStreamable)?;
        let interval = if interval_us == -1.0 {
            f64::INFINITY
        } else if interval_us == 0.0 {
            rate_to_interval(default_rate_hz(self.kind, id))
        } else if interval_us.is_finite() && interval_us > 0.0 {
            // No faster than 1 kHz: the physics rate.
            (f64::from(interval_us) * 1e-6).max(1e-3)
        } else {
            return Err(IntervalError::BadInterval);
        };
        self.interval_s[slot] = interval;
        // The grid moves to the command's time: its origin goes back from now by the whole
        // periods of the link's fastest stream nearest the link's spread. The fastest streams
        // (those a commander sets to its control rate) are then due at once, as a commander
        // expects; the slower ones (10 Hz, 1 Hz) stay spread over a fleet's instants even when
        // every vehicle's rates were set at one instant; and every other stream joins the moved
        // grid after its next frame, so the link's streams stay in step with one another.
        let fastest = self.interval_s.iter().copied().filter(|i| i.is_finite()).fold(f64::INFINITY, f64::min);
        if fastest.is_finite() {
            self.epoch_s = now_s - (self.spread_s / fastest).round() * fastest;
        }
        if interval.is_finite() {
            self.next_due_s[slot] = grid_at_or_after(self.epoch_s, interval, now_s);
        }
        self.refresh_next_any_due();
        Ok(interval)
    }

    /// The interval of `id`, s (∞ = off), or None if it cannot be streamed.
    pub fn interval_s(&self, id: u32) -> Option<f64> {
        STREAMABLE.iter().position(|&s| s == id).map(|slot| self.interval_s[slot])
    }

    /// Push the ids due at `now_s` into `out` and schedule their next time.
    pub fn due(&mut self, now_s: f64, out: &mut Vec<u32>) {
        if now_s + 1e-9 < self.next_any_due_s {
            return;
        }
        for (slot, &id) in STREAMABLE.iter().enumerate() {
            let interval = self.interval_s[slot];
            if interval.is_finite() && now_s + 1e-9 >= self.next_due_s[slot] {
                out.push(id);
                // The grid's next point after now: no drift, and a step that came late (a
                // stream asked faster than the physics) skips what it missed.
                self.next_due_s[slot] = grid_at_or_after(self.epoch_s, interval, now_s + 1e-6);
            }
        }
        self.refresh_next_any_due();
    }
}

fn rate_to_interval(rate_hz: f64) -> f64 {
    if rate_hz > 0.0 {
        1.0 / rate_hz
    } else {
        f64::INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(t: &mut Telemetry, id: u32, seconds: f64) -> usize {
        let mut n = 0;
        let mut out = Vec::new();
        for k in 0..(seconds * 1000.0) as usize {
            out.clear();
            t.due(k as f64 * 1e-3, &mut out);
            n += out.iter().filter(|&&x| x == id).count();
        }
        n
    }

    #[test]
    fn default_rates_are_px4s() {
        let mut t = Telemetry::new(LinkKind::Offboard, 0.0);
        assert_eq!(count(&mut t, ids::ATTITUDE, 2.0), 200);
        let mut t = Telemetry::new(LinkKind::Offboard, 0.0);
        assert_eq!(count(&mut t, ids::HEARTBEAT, 2.0), 2);
        let mut t = Telemetry::new(LinkKind::Gcs, 0.0);
        assert_eq!(count(&mut t, ids::ATTITUDE, 2.0), 30);
    }

    /// The steps (of 1 ms) in which a link sends anything, over `seconds`.
    fn busy_steps(t: &mut Telemetry, seconds: f64) -> usize {
        let mut out = Vec::new();
        (0..(seconds * 1000.0) as usize)
            .filter(|k| {
                out.clear();
                t.due(*k as f64 * 1e-3, &mut out);
                !out.is_empty()
            })
            .count()
    }

    #[test]
    fn aligned_streams_share_their_steps() {
        // PX4 onboard defaults: 262 frames a second, in 120 steps (100 Hz ATTITUDE's, and the
        // 30 Hz LOCAL_POSITION_NED's that fall between them), at any phase.
        for phase in [0.0, 0.37, 0.99] {
            let mut t = Telemetry::staggered(LinkKind::Offboard, 0.0, phase);
            let frames: usize = STREAMABLE.iter().map(|&id| count(&mut t.clone(), id, 10.0)).sum();
            assert!((2610..=2630).contains(&frames), "{frames} frames in 10 s");
            let steps = busy_steps(&mut t, 10.0);
            assert!((1195..=1205).contains(&steps), "{steps} steps at phase {phase}");
        }
        // The ground-station link: 40 frames a second in 20 steps.
        let mut t = Telemetry::staggered(LinkKind::Gcs, 0.0, 0.61);
        let steps = busy_steps(&mut t, 10.0);
        assert!((195..=205).contains(&steps), "{steps} ground-station steps");
        // What a large swarm's commander keeps (flight.rs, `trim_streams`): 50 steps a second.
        let mut t = Telemetry::staggered(LinkKind::Offboard, 0.0, 0.23);
        for (id, us) in [(ids::LOCAL_POSITION_NED, 20_000.0), (ids::ATTITUDE_QUATERNION, 20_000.0)] {
            let _ = t.set_interval(id, us, 0.0);
        }
        let _ = t.set_interval(ids::ATTITUDE, -1.0, 0.0);
        let _ = t.set_interval(ids::GLOBAL_POSITION_INT, 500_000.0, 0.0);
        let steps = busy_steps(&mut t, 10.0);
        assert!((495..=505).contains(&steps), "{steps} trimmed offboard steps");
        // A stream set anew moves the grid to its time and the others follow: 50 Hz next to
        // 100 Hz adds no step.
        let mut t = Telemetry::staggered(LinkKind::Offboard, 0.0, 0.5);
        let _ = t.set_interval(ids::LOCAL_POSITION_NED, 20_000.0, 0.0);
        assert_eq!(count(&mut t.clone(), ids::LOCAL_POSITION_NED, 1.0), 50);
        let steps = busy_steps(&mut t, 10.0);
        assert!((1000..=1002).contains(&steps), "{steps} steps");
    }

    #[test]
    fn intervals_can_be_changed_stopped_and_restored() {
        let mut t = Telemetry::new(LinkKind::Offboard, 0.0);
        assert_eq!(t.set_interval(ids::LOCAL_POSITION_NED, 10_000.0, 0.0), Ok(0.01));
        assert_eq!(count(&mut t, ids::LOCAL_POSITION_NED, 1.0), 100);
        assert_eq!(t.set_interval(ids::ATTITUDE, -1.0, 0.0), Ok(f64::INFINITY));
        assert_eq!(count(&mut t, ids::ATTITUDE, 1.0), 0);
        assert!(t.set_interval(ids::ATTITUDE, 0.0, 0.0).is_ok());
        assert_eq!(t.interval_s(ids::ATTITUDE), Some(0.01));
        assert_eq!(t.set_interval(9999, 1000.0, 0.0), Err(IntervalError::NotStreamable));
        assert_eq!(t.set_interval(ids::ATTITUDE, f32::NAN, 0.0), Err(IntervalError::BadInterval));
        assert_eq!(t.set_interval(ids::ATTITUDE, -5.0, 0.0), Err(IntervalError::BadInterval));
    }
}
