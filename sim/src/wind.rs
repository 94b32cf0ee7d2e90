//! Wind: the air velocity a vehicle flies through, a steady wind plus gusts.
//!
//! ```text
//! w(t) = w̄ + g(t)                      (NED, m/s)
//! g_k ← g_k · a + σ √(1 − a²) · n,   a = e^(−Δt/τ),  n ~ N(0, 1)   (each axis k, each step)
//! ```
//! Each gust axis is an Ornstein–Uhlenbeck (first-order Gauss–Markov) process with standard
//! deviation σ = `gust_std_mps` and correlation time τ = `gust_time_s`, stepped exactly (the
//! discrete update above is the process's exact transition over Δt, whatever the step), so
//! its autocorrelation is `σ² e^(−|t|/τ)` and it starts in its stationary distribution
//! (`g(0) ~ N(0, σ²)`). The vehicle feels it through its drag (`−(d/m)(v − w)`,
//! [`crate::dynamics`]): a vehicle without drag feels no wind.
//!
//! Deterministic: each vehicle draws from its own [`SplitMix64`] stream of the seed
//! ([`vehicle_stream`] with the vehicle's index), so adding a vehicle does not change the
//! others' wind. A zero configuration (the default) draws nothing and is exactly zero. Pure
//! and allocation-free: [`Wind::step`] is on the physics hot path.

use nalgebra::Vector3;

use crate::rng::{vehicle_stream, SplitMix64};

/// The wind stream's salt in [`vehicle_stream`].
const WIND_STREAM: u64 = 3;

/// What the wind is. Everything zero (the default): no wind.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WindConfig {
    /// The steady wind, m/s, NED (the velocity of the air: `[2, 0, 0]` blows towards north).
    pub steady_mps: Vector3<f64>,
    /// Standard deviation of each gust axis, m/s (0: no gusts).
    pub gust_std_mps: f64,
    /// Correlation time of the gusts, s (> 0 when there are gusts).
    pub gust_time_s: f64,
    /// The run's seed; each vehicle draws its own stream from it.
    pub seed: u64,
}

impl WindConfig {
    /// True when there is no wind at all.
    pub fn is_calm(&self) -> bool {
        self.steady_mps == Vector3::zeros() && self.gust_std_mps == 0.0
    }

    /// Check the configuration: everything finite, the deviation non-negative, and a positive
    /// correlation time when there are gusts.
    pub fn validate(&self) -> Result<(), String> {
        if !self.steady_mps.iter().all(|x| x.is_finite()) {
            return Err(format!("the steady wind must be finite, got {:?}", self.steady_mps.as_slice()));
        }
        if !(self.gust_std_mps.is_finite() && self.gust_std_mps >= 0.0) {
            return Err(format!("the gust standard deviation must be finite and ≥ 0, got {}", self.gust_std_mps));
        }
        if self.gust_std_mps > 0.0 && !(self.gust_time_s.is_finite() && self.gust_time_s > 0.0) {
            return Err(format!("the gust correlation time must be finite and > 0, got {}", self.gust_time_s));
        }
        Ok(())
    }
}

/// One vehicle's wind, stepped once per physics step.
#[derive(Clone, Debug)]
pub struct Wind {
    config: WindConfig,
    rng: SplitMix64,
    /// The gust now, m/s.
    gust_mps: Vector3<f64>,
    /// `(Δt, a, σ√(1 − a²))` for the last step size, kept to avoid an `exp` per step.
    factors: (f64, f64, f64),
}

impl Default for Wind {
    /// No wind.
    fn default() -> Self {
        Self::new(WindConfig::default(), 0)
    }
}

impl Wind {
    /// The wind of vehicle `index` (0-based) under `config`, its gust drawn from the stationary
    /// distribution. An invalid configuration (see [`WindConfig::validate`]) is the caller's to
    /// refuse; here a non-positive correlation time turns the gusts off.
    pub fn new(config: WindConfig, index: usize) -> Self {
        let mut rng = SplitMix64::new(vehicle_stream(config.seed, index, WIND_STREAM));
        let gusty = config.gust_std_mps > 0.0 && config.gust_time_s > 0.0;
        let gust_mps = if gusty {
            Vector3::new(rng.next_normal(), rng.next_normal(), rng.next_normal()) * config.gust_std_mps
        } else {
            Vector3::zeros()
        };
        let config = if gusty { config } else { WindConfig { gust_std_mps: 0.0, ..config } };
        Self { config, rng, gust_mps, factors: (f64::NAN, 0.0, 0.0) }
    }

    /// The configuration.
    pub fn config(&self) -> &WindConfig {
        &self.config
    }

    /// The air velocity now, m/s, NED.
    pub fn air_velocity_mps(&self) -> Vector3<f64> {
        self.config.steady_mps + self.gust_mps
    }

    /// Advance the gusts by `dt_s` and return the air velocity at the end of the step.
    #[inline]
    pub fn step(&mut self, dt_s: f64) -> Vector3<f64> {
        if self.config.gust_std_mps > 0.0 {
            if self.factors.0 != dt_s {
                let a = (-dt_s / self.config.gust_time_s).exp();
                self.factors = (dt_s, a, self.config.gust_std_mps * (1.0 - a * a).max(0.0).sqrt());
            }
            let (_, a, b) = self.factors;
            let n = Vector3::new(self.rng.next_normal(), self.rng.next_normal(), self.rng.next_normal());
            self.gust_mps = self.gust_mps * a + n * b;
        }
        self.air_velocity_mps()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gusty(seed: u64) -> WindConfig {
        WindConfig { steady_mps: Vector3::new(3.0, -1.0, 0.0), gust_std_mps: 1.0, gust_time_s: 2.0, seed }
    }

    #[test]
    fn calm_is_exactly_zero() {
        let mut w = Wind::default();
        for _ in 0..1000 {
            assert_eq!(w.step(1e-3), Vector3::zeros());
        }
        let steady = WindConfig { steady_mps: Vector3::new(2.0, 0.0, 0.0), ..WindConfig::default() };
        let mut w = Wind::new(steady, 4);
        assert_eq!(w.step(1e-3), Vector3::new(2.0, 0.0, 0.0));
    }

    #[test]
    fn gusts_have_the_ou_mean_deviation_and_autocorrelation() {
        // 40 vehicles × 500 s at 10 ms: T = 20 000 s, 10 000 correlation times per axis (τ = 2 s),
        // so the sample mean has a standard error of about σ √(2τ/T) = 0.014 m/s, and the
        // deviation and the autocorrelation one or two per cent.
        let dt = 0.01;
        let steps = 50_000;
        let lag = 200; // 2 s = τ: the autocorrelation should be e⁻¹ = 0.368
        let cfg = gusty(7);
        let (mut n, mut sum, mut sum2) = (0.0, Vector3::zeros(), Vector3::zeros());
        let (mut lagged, mut pairs) = (0.0, 0.0);
        let mut history = vec![Vector3::zeros(); steps];
        for index in 0..40 {
            let mut w = Wind::new(cfg, index);
            for h in history.iter_mut() {
                *h = w.step(dt) - cfg.steady_mps;
            }
            for (k, g) in history.iter().enumerate() {
                n += 1.0;
                sum += g;
                sum2 += g.component_mul(g);
                if k >= lag {
                    lagged += g.dot(&history[k - lag]);
                    pairs += 3.0;
                }
            }
        }
        let mean = sum / n;
        let var = sum2 / n - mean.component_mul(&mean);
        let rho = lagged / pairs / var.mean();
        println!("mean {:?}, std {:?}, ρ(τ) {rho:.3}", mean.as_slice(), var.map(f64::sqrt).as_slice());
        assert!(mean.amax() < 0.06, "mean {mean:?}");
        for v in var.iter() {
            assert!((v.sqrt() - 1.0).abs() < 0.05, "std {}", v.sqrt());
        }
        assert!((rho - (-1.0f64).exp()).abs() < 0.04, "ρ(τ) = {rho}");
    }

    #[test]
    fn the_exact_update_does_not_depend_on_the_step() {
        // The stationary deviation is σ at any step size (an Euler update would not keep it).
        for dt in [1e-3, 0.1, 1.0] {
            let mut w = Wind::new(gusty(1), 0);
            let (mut n, mut sum2) = (0.0, 0.0);
            for _ in 0..100_000 {
                let g = w.step(dt) - gusty(1).steady_mps;
                sum2 += g.norm_squared();
                n += 3.0;
            }
            // 100 000 steps of 1 ms are only 50 τ: a looser bound there.
            let bound = if dt < 0.01 { 0.25 } else { 0.03 };
            assert!(((sum2 / n).sqrt() - 1.0).abs() < bound, "dt {dt}: std {}", (sum2 / n).sqrt());
        }
    }

    #[test]
    fn the_same_seed_repeats_and_vehicles_and_seeds_differ() {
        let run = |seed, index| {
            let mut w = Wind::new(gusty(seed), index);
            (0..500).map(|_| w.step(1e-3)).collect::<Vec<_>>()
        };
        assert_eq!(run(7, 0), run(7, 0));
        assert_ne!(run(7, 0), run(8, 0));
        assert_ne!(run(7, 0), run(7, 1));
    }

    #[test]
    fn bad_configurations_are_refused() {
        assert!(gusty(1).validate().is_ok());
        assert!(WindConfig { gust_time_s: 0.0, ..gusty(1) }.validate().is_err());
        assert!(WindConfig { gust_std_mps: -1.0, ..gusty(1) }.validate().is_err());
        assert!(WindConfig { steady_mps: Vector3::new(f64::NAN, 0.0, 0.0), ..gusty(1) }.validate().is_err());
        // No gusts: no correlation time needed.
        assert!(WindConfig { gust_std_mps: 0.0, gust_time_s: 0.0, ..gusty(1) }.validate().is_ok());
    }
}
