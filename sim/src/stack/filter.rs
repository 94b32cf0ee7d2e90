//! The digital filters real autopilots put in their inner loops, as they implement them.
//!
//! PX4 and ArduPilot both filter the gyro and the rate controller's derivative; the phase lag
//! those filters add is a large part of why a real inner loop is slower than quadform's own
//! law, so a faithful simulated vehicle has to run them. Two kinds are enough:
//! [`LowPass2p`], the second-order Butterworth both use for the gyro (PX4's
//! `math::LowPassFilter2p`, ArduPilot's `LowPassFilter2pFloat`), and [`alpha`], the first-order
//! smoothing factor of PX4's `AlphaFilter` and ArduPilot's `calc_lowpass_alpha_dt`.
//!
//! Every filter here is pure state plus arithmetic: no clocks, nothing that can panic, and a
//! non-finite input never poisons the state (it is replaced, as PX4's `apply` does).

use std::f64::consts::PI;

/// The first-order low-pass factor for a sample interval `dt_s` and cutoff `cutoff_hz`:
/// `dt / (dt + 1/(2π f_c))` (PX4 `AlphaFilter::setCutoffFreq`, ArduPilot
/// `calc_lowpass_alpha_dt`). A cutoff ≤ 0 or a bad interval disables the filter (factor 1).
pub fn alpha(dt_s: f64, cutoff_hz: f64) -> f64 {
    if !(dt_s > 0.0 && cutoff_hz > 0.0 && dt_s.is_finite() && cutoff_hz.is_finite()) {
        return 1.0;
    }
    let rc = 1.0 / (2.0 * PI * cutoff_hz);
    dt_s / (dt_s + rc)
}

/// A second-order Butterworth low-pass filter in direct form II, designed for a fixed sample
/// rate (PX4 `math::LowPassFilter2p`, whose coefficients and reset these are). A cutoff ≤ 0,
/// or at or above the Nyquist frequency, makes it a pass-through, as in PX4.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LowPass2p {
    b: [f64; 3],
    a: [f64; 2],
    delay: [f64; 2],
    enabled: bool,
}

impl LowPass2p {
    /// A filter for samples at `sample_hz` with cutoff `cutoff_hz`.
    pub fn new(sample_hz: f64, cutoff_hz: f64) -> Self {
        let usable = sample_hz.is_finite() && cutoff_hz.is_finite() && cutoff_hz > 0.0 && sample_hz > 2.0 * cutoff_hz;
        if !usable {
            return Self { b: [1.0, 0.0, 0.0], a: [0.0, 0.0], delay: [0.0; 2], enabled: false };
        }
        let fr = sample_hz / cutoff_hz;
        let ohm = (PI / fr).tan();
        let c = 1.0 + 2.0 * (PI / 4.0).cos() * ohm + ohm * ohm;
        let b0 = ohm * ohm / c;
        Self {
            b: [b0, 2.0 * b0, b0],
            a: [2.0 * (ohm * ohm - 1.0) / c, (1.0 - 2.0 * (PI / 4.0).cos() * ohm + ohm * ohm) / c],
            delay: [0.0; 2],
            enabled: true,
        }
    }

    /// Filter one sample.
    pub fn apply(&mut self, sample: f64) -> f64 {
        if !self.enabled {
            return sample;
        }
        let mut d0 = sample - self.delay[0] * self.a[0] - self.delay[1] * self.a[1];
        if !d0.is_finite() {
            d0 = if sample.is_finite() { sample } else { 0.0 };
        }
        let out = d0 * self.b[0] + self.delay[0] * self.b[1] + self.delay[1] * self.b[2];
        self.delay = [d0, self.delay[0]];
        out
    }

    /// The same filter for a new sample rate and cutoff, continuing from where this one is:
    /// PX4 (`VehicleAngularVelocity::ParametersUpdate`) resets a retuned filter to the signal's
    /// current value, which is this filter's steady level, or `fallback` when it was a
    /// pass-through (it keeps no state). Unchanged coefficients keep the state as it is.
    pub fn retune(&mut self, sample_hz: f64, cutoff_hz: f64, fallback: f64) {
        let mut next = Self::new(sample_hz, cutoff_hz);
        if (next.b, next.a, next.enabled) == (self.b, self.a, self.enabled) {
            return;
        }
        let level = if self.enabled { self.delay[0] * (self.b[0] + self.b[1] + self.b[2]) } else { fallback };
        next.reset(if level.is_finite() { level } else { 0.0 });
        *self = next;
    }

    /// Put the filter in the steady state of a constant input `sample`.
    pub fn reset(&mut self, sample: f64) {
        let gain = self.b[0] + self.b[1] + self.b[2];
        let d = if self.enabled && sample.is_finite() && gain != 0.0 { sample / gain } else { 0.0 };
        self.delay = [d, d];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn butterworth_has_unit_dc_gain_and_minus_3db_at_cutoff() {
        let mut f = LowPass2p::new(1000.0, 40.0);
        let mut y = 0.0;
        for _ in 0..2000 {
            y = f.apply(1.0);
        }
        assert!((y - 1.0).abs() < 1e-9, "{y}");
        // Amplitude of a sine at the cutoff, after the transient.
        let mut f = LowPass2p::new(1000.0, 40.0);
        let mut peak: f64 = 0.0;
        for k in 0..4000 {
            let y = f.apply((2.0 * PI * 40.0 * k as f64 / 1000.0).sin());
            if k > 2000 {
                peak = peak.max(y.abs());
            }
        }
        assert!((peak - 0.5f64.sqrt()).abs() < 0.01, "{peak}");
        // Pass-through when disabled; a NaN never sticks.
        let mut off = LowPass2p::new(400.0, 0.0);
        assert_eq!(off.apply(3.0), 3.0);
        let mut f = LowPass2p::new(400.0, 20.0);
        f.apply(f64::NAN);
        assert!(f.apply(1.0).is_finite());
        f.reset(2.0);
        assert!((f.apply(2.0) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn alpha_is_first_order() {
        assert_eq!(alpha(0.01, 0.0), 1.0);
        assert_eq!(alpha(f64::NAN, 5.0), 1.0);
        let a = alpha(0.001, 2.0);
        assert!((a - 0.001 / (0.001 + 1.0 / (4.0 * PI))).abs() < 1e-15);
    }
}
