//! Taking over a formation that is already flying, without a jump in setpoint.
//!
//! A commander that restarts (`quadform fly --resume`) finds its vehicles in the air, holding
//! or landing on their own failsafe, wherever the last commander left them. Flying the mission
//! from there would start every position law with the whole distance to its slot as error, and
//! the first setpoint would tilt and throttle each vehicle at once. Instead the references start
//! **exactly at each vehicle's measured position and velocity** and fade onto the mission's over
//! `T` seconds:
//! ```text
//! r(t) = r_m(t) + d·H₀(τ) + w·T·H₁(τ),   τ = (t − t₀)/T ∈ [0, 1]
//! H₀(τ) = 1 − 10τ³ + 15τ⁴ − 6τ⁵        (H₀(0) = 1, H₀(1) = 0)
//! H₁(τ) = τ − 6τ³ + 8τ⁴ − 3τ⁵           (H₁'(0) = 1, H₁(1) = H₁'(1) = 0)
//! ```
//! with `d` the position and `w` the velocity by which the vehicle differs from the mission's
//! reference `r_m` at `t₀`. Both bases have zero first and second derivatives wherever their
//! value is not the point (H₀''(0) = H₁''(0) = 0, and both end at rest), so at `t₀` the reference
//! is the vehicle's own state with zero acceleration — the position law's error is zero and the
//! setpoint is the one that keeps it doing what it does — and at `t₀ + T` it is the mission's,
//! with position, velocity and acceleration continuous throughout.
//!
//! The leader's fade is applied to its trajectory sample; a follower's to its slot: the slot that
//! puts its reference at its own position is `δᵢ = pᵢ − p_L + δ_L` (the formation as found, around
//! the leader), and its rate `δ̇ᵢ = vᵢ − v_L`. Shapes are kept in mission order (each vehicle to
//! its own slot), which is where a formation that was flying when its commander stopped already
//! is. [`duration_for`] picks `T` so the fade's own acceleration stays gentle.
//!
//! [`Rejoin`] is the same fade for one follower coming back to a formation that kept flying (its
//! link was lost a while, and it held where it was): its slot fades from where it is, around the
//! formation's centre, onto its own, and the others' references are left alone. With its slot so,
//! what it shares with its neighbours (`pᵢ − δᵢ`, eq. 21–23) is the centre itself, so taking it
//! back into the consensus moves nobody else.

use nalgebra::Vector3;

use super::tick::Offset;
use crate::trajectory::TrajectorySample;

/// `[H₀, H₀', H₀'', H₀''']` and `[H₁·T, (H₁·T)', (H₁·T)'', (H₁·T)''']` at `elapsed_s` of a fade of
/// `duration_s`, derivatives in seconds; zero from the end on, `H₀ = 1`, `H₁ = 0` before it.
fn bases(elapsed_s: f64, duration_s: f64) -> ([f64; 4], [f64; 4]) {
    if !(elapsed_s.is_finite() && duration_s > 0.0) || elapsed_s >= duration_s {
        return ([0.0; 4], [0.0; 4]);
    }
    if elapsed_s <= 0.0 {
        // Before the start the reference is the vehicle's state at t₀ (velocity carried, as at t₀).
        return ([1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]);
    }
    let (t, u) = (duration_s, elapsed_s / duration_s);
    let (u2, u3, u4, u5) = (u * u, u * u * u, u.powi(4), u.powi(5));
    let h0 = [
        1.0 - 10.0 * u3 + 15.0 * u4 - 6.0 * u5,
        (-30.0 * u2 + 60.0 * u3 - 30.0 * u4) / t,
        (-60.0 * u + 180.0 * u2 - 120.0 * u3) / (t * t),
        (-60.0 + 360.0 * u - 360.0 * u2) / (t * t * t),
    ];
    let h1 = [
        t * (u - 6.0 * u3 + 8.0 * u4 - 3.0 * u5),
        1.0 - 18.0 * u2 + 32.0 * u3 - 15.0 * u4,
        (-36.0 * u + 96.0 * u2 - 60.0 * u3) / t,
        (-36.0 + 192.0 * u - 180.0 * u2) / (t * t),
    ];
    (h0, h1)
}

/// The fade of one reference: how far (`d`, m) and how fast (`w`, m/s) the vehicle differs from
/// the mission at the start.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Fade {
    d_m: Vector3<f64>,
    w_mps: Vector3<f64>,
}

impl Fade {
    /// `[e, ė, ë, e⃛]`: what to add to the mission's reference `elapsed_s` into the fade.
    fn eval(&self, h: &([f64; 4], [f64; 4])) -> [Vector3<f64>; 4] {
        let (h0, h1) = h;
        [0, 1, 2, 3].map(|k| self.d_m * h0[k] + self.w_mps * h1[k])
    }
}

/// A take-over of a flying formation: the leader's reference and every slot fade from the
/// formation as found onto the mission's.
#[derive(Clone, Debug, PartialEq)]
pub struct Handover {
    leader: usize,
    leader_fade: Fade,
    slot_fades: Vec<Fade>,
    /// How long the fade takes, s.
    pub duration_s: f64,
}

/// Where a vehicle was found: position (m) and velocity (m/s), in the commander's NED frame.
pub type Found = (Vector3<f64>, Vector3<f64>);

impl Handover {
    /// A take-over of vehicles found at `found` (mission order), whose mission would have the
    /// leader at `reference` and the slots at `slots` at the instant of the take-over.
    ///
    /// # Panics
    /// When `found` and `slots` differ in length or `leader` is out of range (programming errors).
    pub fn new(
        found: &[Found],
        leader: usize,
        reference: &TrajectorySample,
        slots: &[Offset],
        duration_s: f64,
    ) -> Self {
        assert_eq!(found.len(), slots.len(), "one found state per slot");
        let (p_l, v_l) = found[leader];
        let lead_slot = slots[leader];
        let slot_fades = found
            .iter()
            .zip(slots)
            .map(|((p, v), s)| Fade {
                d_m: (p - p_l + lead_slot.position_m) - s.position_m,
                w_mps: (v - v_l + lead_slot.velocity_mps) - s.velocity_mps,
            })
            .collect();
        let leader_fade = Fade { d_m: p_l - reference.position_m, w_mps: v_l - reference.velocity_mps };
        Self { leader, leader_fade, slot_fades, duration_s }
    }

    /// Whether the fade is over `elapsed_s` after the take-over (the mission's references are
    /// flown unchanged from then on).
    pub fn done(&self, elapsed_s: f64) -> bool {
        elapsed_s >= self.duration_s
    }

    /// The leader's reference `elapsed_s` after the take-over, given the mission's.
    pub fn reference(&self, elapsed_s: f64, mission: &TrajectorySample) -> TrajectorySample {
        let e = self.leader_fade.eval(&bases(elapsed_s, self.duration_s));
        TrajectorySample {
            position_m: mission.position_m + e[0],
            velocity_mps: mission.velocity_mps + e[1],
            accel_mps2: mission.accel_mps2 + e[2],
            jerk_mps3: mission.jerk_mps3 + e[3],
        }
    }

    /// The slots `elapsed_s` after the take-over, given the mission's, in place. The leader's is
    /// left as the mission has it.
    pub fn slots(&self, elapsed_s: f64, slots: &mut [Offset]) {
        let h = bases(elapsed_s, self.duration_s);
        for (i, (o, f)) in slots.iter_mut().zip(&self.slot_fades).enumerate() {
            if i == self.leader {
                continue;
            }
            let e = f.eval(&h);
            o.position_m += e[0];
            o.velocity_mps += e[1];
            o.accel_mps2 += e[2];
            o.jerk_mps3 += e[3];
        }
    }

    /// The largest distance a reference fades across, m.
    pub fn largest_distance_m(&self) -> f64 {
        self.slot_fades.iter().chain([&self.leader_fade]).map(|f| f.d_m.norm()).fold(0.0, f64::max)
    }
}

/// One follower's return to a formation in flight, over [`Rejoin::duration_s`] from mission time
/// [`Rejoin::start_s`]. Two cases:
///
/// - **From rest** ([`Approach::FromRest`]): a vehicle taken back from Hold, at or near rest
///   while its slot may be circling at 1 g. Its reference blends from its own motion onto its
///   slot:
///   ```text
///   r(t) = H₀(τ)·q(t) + (1 − H₀(τ))·m(t),   q(t) = p₀ + v₀·T·H₁(τ),   m(t) = c(t) + δ(t)
///   ```
///   with `p₀, v₀` the vehicle as found, `c` the formation's centre and `δ` its slot. The
///   blend scales the formation's own motion in: at `t₀` the reference is the vehicle's
///   position and velocity with **zero acceleration**, and the blend adds at most
///   `2·max|H₀'|·w + max|H₀''|·d = 3.75 w/T + 5.77 d/T²` to the formation's acceleration (`d`,
///   `w`: how far and how fast it is from its slot), which the fade time keeps within a bound.
///   As a slot: `δᵣ = δ + H₀·(q − m)`, with its rates.
/// - **Alongside** ([`Approach::Alongside`]): a vehicle that already flies with the formation
///   (an agent's neighbour, flown by its own agent): its slot is shifted by where it is off it,
///   the shift fading out as a take-over's does, `δᵣ = δ + d·H₀ + w·T·H₁`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rejoin {
    kind: RejoinKind,
    /// Mission time the fade starts, s.
    pub start_s: f64,
    /// How long it takes, s.
    pub duration_s: f64,
    distance_m: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum RejoinKind {
    FromRest(Found),
    Alongside(Fade),
}

/// How a vehicle comes back ([`Rejoin`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Approach {
    /// From Hold, at or near rest: its reference blends its own motion into its slot's.
    FromRest,
    /// Flying with the formation already: its slot is shifted by where it is off it, the shift
    /// faded out.
    Alongside,
}

impl Rejoin {
    /// A vehicle found at `found` at mission time `t_s`, back to `slot` in a formation whose
    /// centre is at `centre` then (the leader's reference less the leader's slot). The fade takes
    /// as long as keeps what it adds to the formation's acceleration within `accel_mps2` (peaks
    /// `3.75 w/T + 5.77 d/T²` for the blend, `3.95 w/T + 5.77 d/T²` for the shift), and at least
    /// `min_s`.
    pub fn new(
        approach: Approach,
        found: &Found,
        centre: &TrajectorySample,
        slot: &Offset,
        t_s: f64,
        accel_mps2: f64,
        min_s: f64,
    ) -> Self {
        let fade = Fade::off_slot(found, centre, slot);
        let (kind, w_gain) = match approach {
            Approach::FromRest => (RejoinKind::FromRest(*found), 3.75),
            Approach::Alongside => (RejoinKind::Alongside(fade), 3.95),
        };
        let duration_s = fade_time_s(fade.d_m.norm(), fade.w_mps.norm(), w_gain, accel_mps2, min_s);
        Self { kind, start_s: t_s, duration_s, distance_m: fade.d_m.norm() }
    }

    /// Whether the fade is over at mission time `t_s`.
    pub fn done(&self, t_s: f64) -> bool {
        t_s - self.start_s >= self.duration_s
    }

    /// The slot to fly at mission time `t_s`, given the formation's centre then and the
    /// mission's slot, in place (the slot itself once the fade is over).
    pub fn slot(&self, t_s: f64, centre: &TrajectorySample, slot: &mut Offset) {
        if self.done(t_s) || !t_s.is_finite() {
            return;
        }
        let h = bases(t_s - self.start_s, self.duration_s);
        let e = match self.kind {
            RejoinKind::Alongside(fade) => fade.eval(&h),
            RejoinKind::FromRest((p0, v0)) => {
                let (h0, h1) = h;
                // D = q − m and its rates; the slot gets H₀·D, differentiated.
                let q = [p0 + v0 * h1[0], v0 * h1[1], v0 * h1[2], v0 * h1[3]];
                let m = [
                    centre.position_m + slot.position_m,
                    centre.velocity_mps + slot.velocity_mps,
                    centre.accel_mps2 + slot.accel_mps2,
                    centre.jerk_mps3 + slot.jerk_mps3,
                ];
                let d: [Vector3<f64>; 4] = [0, 1, 2, 3].map(|k| q[k] - m[k]);
                [
                    d[0] * h0[0],
                    d[0] * h0[1] + d[1] * h0[0],
                    d[0] * h0[2] + d[1] * (2.0 * h0[1]) + d[2] * h0[0],
                    d[0] * h0[3] + d[1] * (3.0 * h0[2]) + d[2] * (3.0 * h0[1]) + d[3] * h0[0],
                ]
            }
        };
        slot.position_m += e[0];
        slot.velocity_mps += e[1];
        slot.accel_mps2 += e[2];
        slot.jerk_mps3 += e[3];
    }

    /// How far the vehicle was from its slot when found, m.
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }
}

impl Fade {
    /// How a vehicle found at `found` is off `slot` around `centre`.
    fn off_slot(found: &Found, centre: &TrajectorySample, slot: &Offset) -> Self {
        let (p, v) = found;
        Self { d_m: p - centre.position_m - slot.position_m, w_mps: v - centre.velocity_mps - slot.velocity_mps }
    }
}

/// The fade time at which a fade of `d_m` and `w_mps` asks no more than `accel_mps2`, and at least
/// `min_s`: the positive root of `a T² − k w T − 10/√3 · d = 0`, `k = w_gain` the peak of the
/// velocity term's basis (see [`duration_for`]).
fn fade_time_s(d_m: f64, w_mps: f64, w_gain: f64, accel_mps2: f64, min_s: f64) -> f64 {
    let (b, c) = (w_gain * w_mps, 10.0 / 3f64.sqrt() * d_m);
    let t = ((b + (b * b + 4.0 * accel_mps2 * c).sqrt()) / (2.0 * accel_mps2)).max(min_s);
    if t.is_finite() {
        t
    } else {
        min_s
    }
}

/// The fade time at which no reference's fade asks more than `accel_mps2`, and at least `min_s`.
/// A fade's acceleration is at most `10/√3 · d/T² + 3.95 · w/T` (the peaks of |H₀''| and
/// |H₁''|), so `T` is the positive root of `a T² − 3.95 w T − 10/√3 · d = 0`, the longest over
/// the references.
pub fn duration_for(
    found: &[Found],
    leader: usize,
    reference: &TrajectorySample,
    slots: &[Offset],
    accel_mps2: f64,
    min_s: f64,
) -> f64 {
    let h = Handover::new(found, leader, reference, slots, 1.0);
    h.slot_fades
        .iter()
        .chain([&h.leader_fade])
        .map(|f| fade_time_s(f.d_m.norm(), f.w_mps.norm(), 3.95, accel_mps2, min_s))
        .fold(min_s, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    #[test]
    fn the_bases_are_hermite_and_their_rates_are_their_derivatives() {
        let t = 2.5;
        let (h0, h1) = bases(1e-12, t);
        assert!((h0[0] - 1.0).abs() < 1e-9 && h0[1].abs() < 1e-9 && h0[2].abs() < 1e-9);
        assert!(h1[0].abs() < 1e-9 && (h1[1] - 1.0).abs() < 1e-9 && h1[2].abs() < 1e-9);
        let (e0, e1) = bases(t - 1e-12, t);
        for k in 0..3 {
            assert!(e0[k].abs() < 1e-9 && e1[k].abs() < 1e-9, "rest at the end, k {k}");
        }
        let h = 1e-6;
        for s in [0.1, 0.8, 1.25, 2.0, 2.4] {
            let (a0, a1) = bases(s - h, t);
            let (b0, b1) = bases(s + h, t);
            let (m0, m1) = bases(s, t);
            for k in 0..3 {
                assert!(((b0[k] - a0[k]) / (2.0 * h) - m0[k + 1]).abs() < 1e-5, "H0 {k} at {s}");
                assert!(((b1[k] - a1[k]) / (2.0 * h) - m1[k + 1]).abs() < 1e-5, "H1 {k} at {s}");
            }
        }
        assert_eq!(bases(9.0, t), ([0.0; 4], [0.0; 4]));
        assert_eq!(bases(f64::NAN, t), ([0.0; 4], [0.0; 4]));
    }

    #[test]
    fn references_start_at_the_vehicles_and_end_on_the_mission() {
        // The leader (index 1) found 2 m off its reference and sinking; a follower found off
        // its slot and drifting.
        let found = [(v(3.0, 1.0, -4.0), v(0.2, 0.0, 0.0)), (v(2.0, 0.0, -4.5), v(0.0, 0.0, 0.7))];
        let mission_ref =
            TrajectorySample { position_m: v(0.0, 0.0, -5.0), velocity_mps: v(0.0, 1.0, 0.0), ..Default::default() };
        let slots = [Offset::fixed(v(0.5, 0.5, 0.0)), Offset::default()];
        let h = Handover::new(&found, 1, &mission_ref, &slots, 3.0);

        // At the take-over: the leader's reference is its own state, with no acceleration.
        let r = h.reference(0.0, &mission_ref);
        assert!((r.position_m - found[1].0).norm() < 1e-12 && (r.velocity_mps - found[1].1).norm() < 1e-12);
        assert!(r.accel_mps2.norm() < 1e-12);
        // ... and the follower's reference (centre + slot = leader + slot − leader's slot) is its own.
        let mut s = slots;
        h.slots(0.0, &mut s);
        assert!((r.position_m + s[0].position_m - s[1].position_m - found[0].0).norm() < 1e-12);
        assert!((r.velocity_mps + s[0].velocity_mps - found[0].1).norm() < 1e-12);
        assert_eq!(s[1], slots[1], "the leader's slot is the mission's");

        // At and after the end: the mission's, exactly.
        for t in [3.0, 10.0] {
            assert_eq!(h.reference(t, &mission_ref), mission_ref);
            let mut s = slots;
            h.slots(t, &mut s);
            assert_eq!(s, slots);
            assert!(h.done(t));
        }
        assert!(!h.done(2.9));
        assert!((h.largest_distance_m() - (found[1].0 - mission_ref.position_m).norm()).abs() < 1e-12);
    }

    #[test]
    fn the_fade_time_keeps_the_acceleration_within_the_bound() {
        let found = [(v(0.0, 0.0, -5.0), v(0.0, 0.0, 0.0)), (v(4.0, 0.0, -5.0), v(0.0, 0.0, 0.7))];
        let mission_ref = TrajectorySample { position_m: v(0.0, 0.0, -5.0), ..Default::default() };
        let slots = [Offset::default(), Offset::fixed(v(1.0, 0.0, 0.0))];
        let a_max = 1.0;
        let t = duration_for(&found, 0, &mission_ref, &slots, a_max, 2.0);
        assert!(t > 2.0, "3 m of fade needs more than the minimum: {t}");
        let h = Handover::new(&found, 0, &mission_ref, &slots, t);
        let mut peak: f64 = 0.0;
        for k in 0..=1000 {
            let mut s = slots;
            h.slots(t * f64::from(k) / 1000.0, &mut s);
            peak = peak.max(s[1].accel_mps2.norm());
        }
        assert!(peak <= a_max * 1.01, "peak fade acceleration {peak} m/s²");
        assert!(peak > 0.5 * a_max, "and not needlessly slow: {peak}");
        // Nothing to fade: the minimum.
        let still = [(v(0.0, 0.0, -5.0), Vector3::zeros()), (v(1.0, 0.0, -5.0), Vector3::zeros())];
        assert_eq!(duration_for(&still, 0, &mission_ref, &slots, a_max, 2.0), 2.0);
    }

    /// A centre on a 1 m circle at π rad/s (about 1 g of centripetal acceleration), with its rates.
    fn circling(t: f64) -> TrajectorySample {
        let w = std::f64::consts::PI;
        let (s, c) = (w * t).sin_cos();
        TrajectorySample {
            position_m: v(c, s, -5.0),
            velocity_mps: v(-w * s, w * c, 0.0),
            accel_mps2: v(-w * w * c, -w * w * s, 0.0),
            jerk_mps3: v(w * w * w * s, -w * w * w * c, 0.0),
        }
    }

    #[test]
    fn a_rejoining_slot_starts_at_the_vehicle_at_rest_and_ends_on_its_own() {
        let slot = Offset::fixed(v(0.0, 1.5, 0.0));
        // Found 5 m away, drifting (it held where its link went), while the formation circles.
        let found = (v(5.0, -2.0, -4.0), v(0.1, 0.0, 0.0));
        let t0 = 20.0;
        let r = Rejoin::new(Approach::FromRest, &found, &circling(t0), &slot, t0, 1.0, 3.0);
        // The reference centre + slot, and its rates.
        let reference = |t: f64| {
            let c = circling(t);
            let mut s = slot;
            r.slot(t, &c, &mut s);
            [
                c.position_m + s.position_m,
                c.velocity_mps + s.velocity_mps,
                c.accel_mps2 + s.accel_mps2,
                c.jerk_mps3 + s.jerk_mps3,
            ]
        };
        let at0 = reference(t0);
        assert!((at0[0] - found.0).norm() < 1e-12, "where it is");
        assert!((at0[1] - found.1).norm() < 1e-12, "moving as it moves");
        assert!(
            at0[2].norm() < 1e-9,
            "with no acceleration, though its slot circles at {:.1} m/s²",
            circling(t0).accel_mps2.norm()
        );
        // Each rate is the derivative of the one before.
        let h = 1e-5;
        for t in [t0 + 0.3, t0 + 2.0, t0 + r.duration_s * 0.7] {
            let (a, b, m) = (reference(t - h), reference(t + h), reference(t));
            for k in 0..3 {
                let fd = (b[k] - a[k]) / (2.0 * h);
                assert!(
                    (fd - m[k + 1]).norm() < 1e-4 * (1.0 + m[k + 1].norm()),
                    "rate {k} at {t}: {fd} vs {}",
                    m[k + 1]
                );
            }
        }
        // What it adds to the formation's own acceleration stays within the bound.
        let mut extra: f64 = 0.0;
        for k in 0..=2000 {
            let t = t0 + r.duration_s * f64::from(k) / 2000.0;
            let u = (t - t0) / r.duration_s;
            let h0 = 1.0 - 10.0 * u.powi(3) + 15.0 * u.powi(4) - 6.0 * u.powi(5);
            extra = extra.max((reference(t)[2] - (1.0 - h0) * circling(t).accel_mps2).norm());
        }
        assert!(extra <= 1.0 * 1.05, "the fade adds {extra} m/s² over {} s", r.duration_s);
        // ... and ends on the slot itself.
        assert!(!r.done(t0 + r.duration_s - 0.01) && r.done(t0 + r.duration_s));
        let end = circling(t0 + r.duration_s);
        let mut s = slot;
        r.slot(t0 + r.duration_s, &end, &mut s);
        assert_eq!(s, slot);
        assert!((r.distance_m() - (found.0 - circling(t0).position_m - slot.position_m).norm()).abs() < 1e-12);
        // Nothing to fade: the minimum time.
        let c = circling(0.0);
        let on_slot = (c.position_m + slot.position_m, c.velocity_mps);
        assert_eq!(Rejoin::new(Approach::FromRest, &on_slot, &c, &slot, 0.0, 1.0, 3.0).duration_s, 3.0);
        // Alongside: a vehicle flying on its slot keeps flying it exactly.
        let a = Rejoin::new(Approach::Alongside, &on_slot, &c, &slot, 0.0, 1.0, 3.0);
        assert_eq!(a.duration_s, 3.0);
        for t in [0.0, 0.7, 2.9] {
            let mut s = slot;
            a.slot(t, &circling(t), &mut s);
            assert!((s.position_m - slot.position_m).norm() < 1e-12 && (s.accel_mps2 - slot.accel_mps2).norm() < 1e-12);
        }
    }
}
