//! The phase of a periodic trajectory that holds still, then spins up smoothly to a constant rate.
//!
//! The circle and the figure-eight are both functions of one angle φ(t). Both hold their first
//! point until `start_s` and then reach their full rate over `ramp_s` along the quintic
//! smoothstep `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵`, so φ̇ goes from 0 to ω with φ̈ continuous (φ⃛ is
//! bounded, which is what the position law needs of the reference's jerk). One function, so
//! both trajectories ramp the same way.

/// `φ(t)` and its first three derivatives `[φ, φ̇, φ̈, φ⃛]` for a rate `rate` (rad/s), held at 0
/// until `start_s`, spun up over `ramp_s`. With both 0 it is `ω t` at every time, negative ones too.
pub fn spin_up(t_s: f64, rate: f64, start_s: f64, ramp_s: f64) -> [f64; 4] {
    let t = t_s - start_s;
    if start_s == 0.0 && ramp_s == 0.0 {
        [rate * t, rate, 0.0, 0.0]
    } else if t <= 0.0 {
        [0.0; 4]
    } else if t < ramp_s {
        let u = t / ramp_s;
        let integral = ramp_s * (2.5 * u.powi(4) - 3.0 * u.powi(5) + u.powi(6));
        let s = 10.0 * u.powi(3) - 15.0 * u.powi(4) + 6.0 * u.powi(5);
        let ds = (30.0 * u * u - 60.0 * u.powi(3) + 30.0 * u.powi(4)) / ramp_s;
        let dds = (60.0 * u - 180.0 * u * u + 120.0 * u.powi(3)) / (ramp_s * ramp_s);
        [rate * integral, rate * s, rate * ds, rate * dds]
    } else {
        [rate * (0.5 * ramp_s + (t - ramp_s)), rate, 0.0, 0.0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ramp_is_continuous_and_its_derivatives_consistent() {
        let (w, start, ramp) = (2.0, 1.0, 3.0);
        let h = 1e-6;
        for t in [0.5, 1.2, 2.0, 3.9, 4.0 - 1e-3, 4.5, 10.0] {
            let (a, b, m) =
                (spin_up(t - h, w, start, ramp), spin_up(t + h, w, start, ramp), spin_up(t, w, start, ramp));
            for k in 0..3 {
                assert!(((b[k] - a[k]) / (2.0 * h) - m[k + 1]).abs() < 1e-5, "derivative {k} at {t}");
            }
        }
        // Held, then at full rate; no jump at either end of the ramp.
        assert_eq!(spin_up(0.9, w, start, ramp), [0.0; 4]);
        assert!((spin_up(4.0 + 1e-9, w, start, ramp)[0] - spin_up(4.0 - 1e-9, w, start, ramp)[0]).abs() < 1e-8);
        assert_eq!(spin_up(5.0, w, start, ramp)[1], w);
        assert_eq!(spin_up(-1.0, w, 0.0, 0.0), [-w, w, 0.0, 0.0]);
    }
}
