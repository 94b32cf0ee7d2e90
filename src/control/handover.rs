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
    let a = accel_mps2;
    let t = h
        .slot_fades
        .iter()
        .chain([&h.leader_fade])
        .map(|f| {
            let (b, c) = (3.95 * f.w_mps.norm(), 10.0 / 3f64.sqrt() * f.d_m.norm());
            (b + (b * b + 4.0 * a * c).sqrt()) / (2.0 * a)
        })
        .fold(min_s, f64::max);
    if t.is_finite() {
        t
    } else {
        min_s
    }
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
}
