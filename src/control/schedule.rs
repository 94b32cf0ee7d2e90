//! Offset schedules: moving every slot smoothly from one formation shape to the next.
//!
//! A shape change gives each vehicle an old slot `a_i` and a new one `b_i` (NED, from the
//! optimal assignment, [`super::assignment`]). Over a transition of `T` seconds every slot
//! moves on the straight line between them with the same quintic time scaling
//! ```text
//! σ(τ) = 10τ³ − 15τ⁴ + 6τ⁵,  τ = (t − t₀)/T ∈ [0, 1]
//! δ_i = a_i + σ (b_i − a_i),  δ̇_i = σ̇ (b_i − a_i),  δ̈_i = σ̈ (b_i − a_i),  δ⃛_i = σ⃛ (b_i − a_i)
//! ```
//! so the offset, its velocity and its acceleration are continuous at both ends (the jerk
//! steps by 60/T³·(b − a), which only touches the body-rate feed-forward). The rates are
//! analytic and enter the law as a turning frame's do. The peak slot speed is
//! `15/8 · |b − a| / T` ([`duration_for`] picks `T` from a speed).
//!
//! Because every vehicle shares σ, the distance between two vehicles' slots is the norm of
//! `p + σ q` (p, q fixed vectors): its minimum over the transition is found exactly
//! ([`closest_approach`]), which is how a mission is refused before it flies when a transition
//! would bring two slots closer than the minimum separation.
//!
//! [`Blend::eval`] writes into a caller's buffer: allocation-free, pure, cheap per tick.

use nalgebra::Vector3;

use super::tick::Offset;

/// The quintic scaling at normalised time `tau` and its time derivatives for a transition of
/// `duration_s`: `[σ, σ̇, σ̈, σ⃛]` (0 before, 1 after with zero rates).
pub fn quintic(tau: f64, duration_s: f64) -> [f64; 4] {
    if tau <= 0.0 || !tau.is_finite() {
        return [0.0, 0.0, 0.0, 0.0];
    }
    if tau >= 1.0 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let t = duration_s;
    let (t2, t3, t4, t5) = (tau * tau, tau * tau * tau, tau.powi(4), tau.powi(5));
    [
        10.0 * t3 - 15.0 * t4 + 6.0 * t5,
        (30.0 * t2 - 60.0 * t3 + 30.0 * t4) / t,
        (60.0 * tau - 180.0 * t2 + 120.0 * t3) / (t * t),
        (60.0 - 360.0 * tau + 360.0 * t2) / (t * t * t),
    ]
}

/// A transition of every slot from `from[i]` to `to[i]` (NED, m) over `duration_s`.
#[derive(Clone, Debug, PartialEq)]
pub struct Blend {
    /// Where each slot starts, m.
    pub from: Vec<Vector3<f64>>,
    /// Where each slot ends, m.
    pub to: Vec<Vector3<f64>>,
    /// How long the move takes, s (positive).
    pub duration_s: f64,
}

impl Blend {
    /// The offsets `elapsed_s` after the transition began, into `out` (one per slot).
    pub fn eval(&self, elapsed_s: f64, out: &mut [Offset]) {
        let [s, ds, dds, ddds] = quintic(elapsed_s / self.duration_s, self.duration_s);
        for ((o, a), b) in out.iter_mut().zip(&self.from).zip(&self.to) {
            let d = b - a;
            *o = Offset { position_m: a + s * d, velocity_mps: ds * d, accel_mps2: dds * d, jerk_mps3: ddds * d };
        }
    }
}

/// The transition time at which no slot moves faster than `speed_mps` (the quintic's peak
/// speed is 15/8 of the mean), and at least `min_s`.
pub fn duration_for(from: &[Vector3<f64>], to: &[Vector3<f64>], speed_mps: f64, min_s: f64) -> f64 {
    let longest = from.iter().zip(to).map(|(a, b)| (b - a).norm()).fold(0.0, f64::max);
    (15.0 / 8.0 * longest / speed_mps).max(min_s)
}

/// The closest two slots come during a synchronised straight-line blend from `from` to `to`:
/// `(distance m, i, j, σ at which it happens)`, `i < j`; `(∞, 0, 0, 0)` with fewer than two.
pub fn closest_approach(from: &[Vector3<f64>], to: &[Vector3<f64>]) -> (f64, usize, usize, f64) {
    let mut best = (f64::INFINITY, 0, 0, 0.0);
    for i in 0..from.len() {
        for j in (i + 1)..from.len() {
            let p = from[i] - from[j];
            let q = (to[i] - to[j]) - p;
            let qq = q.norm_squared();
            let sigma = if qq > 0.0 { (-p.dot(&q) / qq).clamp(0.0, 1.0) } else { 0.0 };
            let d = (p + sigma * q).norm();
            if d < best.0 {
                best = (d, i, j, sigma);
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_blends_rates_are_its_derivatives_and_it_starts_and_ends_at_rest() {
        let blend = Blend {
            from: vec![Vector3::zeros(), Vector3::new(0.0, 2.0, 0.0)],
            to: vec![Vector3::zeros(), Vector3::new(-1.5, 1.0, 0.5)],
            duration_s: 2.5,
        };
        let mut m = [Offset::default(); 2];
        let mut o = [Offset::default(); 2];
        let mut p = [Offset::default(); 2];
        let h = 1e-5;
        for t in [0.1, 0.7, 1.25, 2.0, 2.4] {
            blend.eval(t - h, &mut m);
            blend.eval(t, &mut o);
            blend.eval(t + h, &mut p);
            let vel = (p[1].position_m - m[1].position_m) / (2.0 * h);
            let acc = (p[1].velocity_mps - m[1].velocity_mps) / (2.0 * h);
            let jerk = (p[1].accel_mps2 - m[1].accel_mps2) / (2.0 * h);
            assert!((vel - o[1].velocity_mps).norm() < 1e-7, "t {t}");
            assert!((acc - o[1].accel_mps2).norm() < 1e-6, "t {t}");
            assert!((jerk - o[1].jerk_mps3).norm() < 1e-5, "t {t}");
            assert_eq!(o[0], Offset::default(), "a slot that does not move has no rates");
        }
        for (t, at) in [(-1.0, blend.from[1]), (0.0, blend.from[1]), (2.5, blend.to[1]), (9.0, blend.to[1])] {
            blend.eval(t, &mut o);
            assert!((o[1].position_m - at).norm() < 1e-12, "t {t}");
            assert!(o[1].velocity_mps.norm() < 1e-12 && o[1].accel_mps2.norm() < 1e-12, "t {t}");
        }
        // The peak speed is 15/8 of the mean.
        blend.eval(1.25, &mut o);
        let d = (blend.to[1] - blend.from[1]).norm();
        assert!((o[1].velocity_mps.norm() - 15.0 / 8.0 * d / 2.5).abs() < 1e-12);
        assert!((duration_for(&blend.from, &blend.to, 15.0 / 8.0 * d / 2.5, 0.5) - 2.5).abs() < 1e-12);
    }

    #[test]
    fn the_closest_approach_is_exact_and_matches_fine_sampling() {
        // Two slots swapping across each other meet in the middle.
        let from = [Vector3::new(0.0, -1.0, 0.0), Vector3::new(0.0, 1.0, 0.0), Vector3::new(5.0, 0.0, 0.0)];
        let to = [Vector3::new(0.0, 1.0, 0.0), Vector3::new(0.0, -1.0, 0.0), Vector3::new(6.0, 0.0, 0.0)];
        let (d, i, j, s) = closest_approach(&from, &to);
        assert!(d < 1e-12 && (i, j) == (0, 1) && (s - 0.5).abs() < 1e-12);
        // Against sampling for a skewed pair.
        let from = [Vector3::new(0.0, 0.0, 0.0), Vector3::new(3.0, 1.0, 0.0)];
        let to = [Vector3::new(2.0, 2.0, 0.0), Vector3::new(0.0, 2.5, 0.5)];
        let sampled = (0..=10_000)
            .map(|k| {
                let s = k as f64 / 10_000.0;
                ((from[0] + s * (to[0] - from[0])) - (from[1] + s * (to[1] - from[1]))).norm()
            })
            .fold(f64::INFINITY, f64::min);
        let (d, ..) = closest_approach(&from, &to);
        assert!(d <= sampled + 1e-12 && sampled - d < 1e-6, "{d} vs {sampled}");
    }
}
