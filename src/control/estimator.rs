//! The commander's telemetry filter: a steady-state Kalman filter per vehicle on position and
//! velocity, driven by the acceleration the vehicle was commanded.
//!
//! The position law multiplies the measured position by `1 + k1 k2` (101 with the paper's
//! gains) and the velocity by `k1 + k2`, and its feed-forward body rates differentiate that
//! once more: 2 cm of white position noise is 2 m/s² of commanded acceleration, redrawn every
//! tick. At 1 kHz the vehicle averages it away; at a MAVLink commander's 50 Hz each draw is
//! held for 20 ms and the formation shakes (docs/saturation.md, "Sensor noise"). Real
//! autopilots send the output of their own estimator, already smooth; a commander flying
//! vehicles whose telemetry is not, or a simulator whose sensors are white, needs its own.
//!
//! The model per axis is the double integrator the position law assumes, `ṗ = v`,
//! `v̇ = a_cmd + w`, with `w` white of spectral level `accel_uncertainty_mps2²` (what the
//! commanded acceleration does not account for: the attitude loop's lag, wind, drag), sampled
//! at the control tick. Position and velocity are both measured. The gain is the filter's
//! steady state, solved once when the filter is made (the Riccati recursion iterated to a
//! fixed point), so a step is a handful of multiply-adds and the same inputs give the same
//! outputs. Attitude and body rates pass through untouched. Pure: no clock, no I/O.

use nalgebra::{Matrix2, Vector2, Vector3};
use quadform_sim::RigidBodyState;

/// What a mission that gives only the noises takes for the acceleration uncertainty, m/s²:
/// measured best on paper-udp.toml at 50 Hz with paper-windy's sensors (docs/saturation.md).
pub const DEFAULT_ACCEL_UNCERTAINTY_MPS2: f64 = 2.0;

/// The filter's settings, per vehicle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterConfig {
    /// Standard deviation of a position sample, m, per axis.
    pub position_noise_m: f64,
    /// Standard deviation of a velocity sample, m/s, per axis.
    pub velocity_noise_mps: f64,
    /// How far the true acceleration strays from the commanded one, m/s² (the process noise).
    pub accel_uncertainty_mps2: f64,
}

/// One vehicle's filter.
#[derive(Clone, Debug)]
pub struct StateFilter {
    /// Steady-state gain: rows are (position, velocity), columns (position, velocity)
    /// innovations.
    gain: Matrix2<f64>,
    /// The tick, s.
    dt_s: f64,
    /// The estimate per axis: (position, velocity), once a sample has been seen.
    estimate: Option<[Vector2<f64>; 3]>,
}

impl StateFilter {
    /// A filter for samples every `dt_s` with the noise of `config`; `None` when a setting is
    /// not a finite positive number (the caller then flies the samples as they come).
    pub fn new(config: &FilterConfig, dt_s: f64) -> Option<Self> {
        let FilterConfig { position_noise_m: sp, velocity_noise_mps: sv, accel_uncertainty_mps2: sa } = *config;
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if !(positive(sp) && positive(sv) && positive(sa) && positive(dt_s)) {
            return None;
        }
        let f = Matrix2::new(1.0, dt_s, 0.0, 1.0);
        let (dt2, dt3, dt4) = (dt_s * dt_s, dt_s.powi(3), dt_s.powi(4));
        let q = Matrix2::new(dt4 / 4.0, dt3 / 2.0, dt3 / 2.0, dt2) * (sa * sa);
        let r = Matrix2::new(sp * sp, 0.0, 0.0, sv * sv);
        let mut p = r;
        let mut gain = Matrix2::identity();
        for _ in 0..10_000 {
            let predicted = f * p * f.transpose() + q;
            let k = predicted * (predicted + r).try_inverse()?;
            let next = (Matrix2::identity() - k) * predicted;
            let converged = (k - gain).abs().max() < 1e-12;
            gain = k;
            p = next;
            if converged {
                break;
            }
        }
        gain.iter().all(|v| v.is_finite()).then_some(Self { gain, dt_s, estimate: None })
    }

    /// The steady-state gain (position row, velocity row).
    pub fn gain(&self) -> Matrix2<f64> {
        self.gain
    }

    /// Forget the estimate: the next sample is taken as it is (a vehicle that rejoined).
    pub fn reset(&mut self) {
        self.estimate = None;
    }

    /// The filtered state for this tick's `measured` sample, the vehicle having been commanded
    /// `accel_cmd_mps2` (NED) over the tick before. A non-finite sample or command resets the
    /// filter and passes the sample through.
    pub fn update(&mut self, measured: &RigidBodyState, accel_cmd_mps2: &Vector3<f64>) -> RigidBodyState {
        let finite = measured.position_m.iter().chain(measured.velocity_mps.iter()).all(|v| v.is_finite())
            && accel_cmd_mps2.iter().all(|v| v.is_finite());
        let Some(estimate) = self.estimate.as_mut().filter(|_| finite) else {
            self.estimate =
                finite.then(|| [0, 1, 2].map(|i| Vector2::new(measured.position_m[i], measured.velocity_mps[i])));
            return *measured;
        };
        let dt = self.dt_s;
        let mut out = *measured;
        for (i, x) in estimate.iter_mut().enumerate() {
            let a = accel_cmd_mps2[i];
            let predicted = Vector2::new(x[0] + x[1] * dt + 0.5 * a * dt * dt, x[1] + a * dt);
            let innovation = Vector2::new(measured.position_m[i], measured.velocity_mps[i]) - predicted;
            *x = predicted + self.gain * innovation;
            out.position_m[i] = x[0];
            out.velocity_mps[i] = x[1];
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> FilterConfig {
        FilterConfig { position_noise_m: 0.02, velocity_noise_mps: 0.05, accel_uncertainty_mps2: 1.0 }
    }

    fn state(p: Vector3<f64>, v: Vector3<f64>) -> RigidBodyState {
        RigidBodyState { velocity_mps: v, ..RigidBodyState::at_rest(p) }
    }

    #[test]
    fn a_bad_setting_makes_no_filter() {
        assert!(StateFilter::new(&config(), 0.02).is_some());
        assert!(StateFilter::new(&config(), 0.0).is_none());
        assert!(StateFilter::new(&FilterConfig { position_noise_m: f64::NAN, ..config() }, 0.02).is_none());
        assert!(StateFilter::new(&FilterConfig { accel_uncertainty_mps2: -1.0, ..config() }, 0.02).is_none());
    }

    /// A vehicle that flies exactly what it was commanded is tracked without lag: the
    /// prediction is the truth and the filter never moves off it.
    #[test]
    fn an_exact_double_integrator_is_followed_without_lag() {
        let dt = 0.02;
        let mut f = StateFilter::new(&config(), dt).unwrap_or_else(|| panic!("filter"));
        let (mut p, mut v) = (Vector3::new(1.0, 2.0, -5.0), Vector3::new(0.5, 0.0, 0.0));
        let a = Vector3::new(-1.0, 2.0, 0.3);
        f.update(&state(p, v), &a);
        for _ in 0..200 {
            p += v * dt + 0.5 * a * dt * dt;
            v += a * dt;
            let out = f.update(&state(p, v), &a);
            assert!((out.position_m - p).norm() < 1e-9 && (out.velocity_mps - v).norm() < 1e-9);
        }
    }

    /// White samples about a hovering vehicle come out with a fraction of their spread.
    #[test]
    fn white_noise_is_reduced() {
        let dt = 0.02;
        let mut f = StateFilter::new(&config(), dt).unwrap_or_else(|| panic!("filter"));
        let mut rng = quadform_sim::rng::SplitMix64::new(3);
        let (mut sum_in, mut sum_out) = (0.0, 0.0);
        for k in 0..5000 {
            let n = Vector3::new(rng.next_normal(), rng.next_normal(), rng.next_normal());
            let sample = state(n * 0.02, n * 0.05);
            let out = f.update(&sample, &Vector3::zeros());
            if k > 100 {
                sum_in += sample.position_m.norm_squared();
                sum_out += out.position_m.norm_squared();
            }
        }
        let ratio = (sum_out / sum_in).sqrt();
        assert!(ratio < 0.6, "position noise kept: {ratio}");
    }

    #[test]
    fn a_non_finite_sample_passes_through_and_restarts_the_filter() {
        let mut f = StateFilter::new(&config(), 0.02).unwrap_or_else(|| panic!("filter"));
        f.update(&state(Vector3::zeros(), Vector3::zeros()), &Vector3::zeros());
        let bad = state(Vector3::new(f64::NAN, 0.0, 0.0), Vector3::zeros());
        assert!(f.update(&bad, &Vector3::zeros()).position_m.x.is_nan());
        let next = state(Vector3::new(3.0, 0.0, 0.0), Vector3::zeros());
        assert_eq!(f.update(&next, &Vector3::zeros()).position_m, next.position_m);
    }
}
