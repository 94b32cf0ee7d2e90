//! One vehicle's state as the commander knows it: assembled from telemetry, each part with its
//! own timestamp, and predicted forward over a short gap.
//!
//! Position and velocity come from `LOCAL_POSITION_NED`, attitude and body rates from
//! `ATTITUDE_QUATERNION`, each stamped with the vehicle's `time_boot_ms`. The control tick
//! needs one [`RigidBodyState`] "now": [`VehicleTrack::state_at`] extrapolates the position
//! with the last velocity and the accelerations commanded since the sample was taken, and says
//! how old it is, so that the caller can drop a vehicle whose link has gone quiet. Pure: times
//! are passed in, in the vehicle's clock.
//!
//! **Why the commanded accelerations, all of them.** Over a delayed link the sample is a round
//! trip and a tick old when the setpoint it feeds reaches the vehicle (150 ms at 50 ms each
//! way); in that time the vehicle flew every setpoint already sent and not yet seen in its
//! telemetry. Integrating that history (a Smith predictor, with the vehicle's response to an
//! acceleration command taken as immediate) takes the delay out of the position loop; with the
//! last command alone the loop rings at 50 ms each way (docs/commander.md, "Latency
//! compensation").

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use quadform_sim::RigidBodyState;

/// How fresh a predicted state is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Freshness {
    /// The newest sample is at most `predict_after_s` old.
    Fresh,
    /// Older than that but within `stale_after_s`: the state is a prediction.
    Predicted,
    /// Older than `stale_after_s`: do not fly on it.
    Stale,
}

/// Limits of prediction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackLimits {
    /// Up to this age a sample is used as it is (with the small extrapolation), s.
    pub predict_after_s: f64,
    /// Beyond this age the vehicle counts as lost, s.
    pub stale_after_s: f64,
}

impl Default for TrackLimits {
    /// Fresh up to 50 ms (a couple of telemetry periods), stale after 0.5 s.
    fn default() -> Self {
        Self { predict_after_s: 0.05, stale_after_s: 0.5 }
    }
}

/// The telemetry of one vehicle.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VehicleTrack {
    position: Option<(u32, Vector3<f64>, Vector3<f64>)>,
    attitude: Option<(u32, UnitQuaternion<f64>, Vector3<f64>)>,
}

impl VehicleTrack {
    /// An empty track.
    pub fn new() -> Self {
        Self::default()
    }

    /// A `LOCAL_POSITION_NED`. Non-finite samples and samples older than the newest are ignored.
    pub fn on_local_position(&mut self, time_boot_ms: u32, position_m: [f32; 3], velocity_mps: [f32; 3]) {
        let p = Vector3::new(position_m[0], position_m[1], position_m[2]).cast::<f64>();
        let v = Vector3::new(velocity_mps[0], velocity_mps[1], velocity_mps[2]).cast::<f64>();
        if !(p.iter().chain(v.iter()).all(|x| x.is_finite())) {
            return;
        }
        if self.position.is_some_and(|(t, _, _)| t > time_boot_ms) {
            return;
        }
        self.position = Some((time_boot_ms, p, v));
    }

    /// An `ATTITUDE_QUATERNION` (`q` = w, x, y, z). Non-unit, non-finite and old samples are ignored.
    pub fn on_attitude(&mut self, time_boot_ms: u32, q_wxyz: [f32; 4], body_rate_radps: [f32; 3]) {
        let q = Quaternion::new(q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3]).cast::<f64>();
        let w = Vector3::new(body_rate_radps[0], body_rate_radps[1], body_rate_radps[2]).cast::<f64>();
        if !(q.coords.iter().chain(w.iter()).all(|x| x.is_finite())) || (q.norm() - 1.0).abs() > 1e-3 {
            return;
        }
        if self.attitude.is_some_and(|(t, _, _)| t > time_boot_ms) {
            return;
        }
        self.attitude = Some((time_boot_ms, UnitQuaternion::new_normalize(q), w));
    }

    /// The newest position sample as measured: its vehicle time (ms), vertical velocity (NED,
    /// m/s), and the newest attitude's body z axis's world z component (`cos(tilt)`). What a
    /// hover-throttle estimate is fed: measurements, never a prediction.
    pub fn measured_vertical(&self) -> Option<(u32, f64, f64)> {
        let (t, _, v) = self.position?;
        let (_, q, _) = self.attitude?;
        Some((t, v.z, quadform_sim::frame::body_z_in_world(&q).z))
    }

    /// The newest position as measured (in the vehicle's own local frame), m.
    pub fn measured_position(&self) -> Option<Vector3<f64>> {
        self.position.map(|(_, p, _)| p)
    }

    /// The vehicle time of the newest position sample (`time_boot_ms`), ms.
    pub fn measured_position_ms(&self) -> Option<u32> {
        self.position.map(|(t, _, _)| t)
    }

    /// The newest velocity as measured (NED), m/s.
    pub fn measured_velocity(&self) -> Option<Vector3<f64>> {
        self.position.map(|(_, _, v)| v)
    }

    /// The newest attitude and body rates as measured (not predicted): what the vehicle
    /// reported, for the figures (a prediction over a long delay overshoots its peaks).
    pub fn measured_attitude(&self) -> Option<(UnitQuaternion<f64>, Vector3<f64>)> {
        self.attitude.map(|(_, q, w)| (q, w))
    }

    /// The state at vehicle time `now_ms`, predicted from the newest samples, and how fresh
    /// it is (by the older of position and attitude). None until both have arrived.
    ///
    /// `commanded` is the accelerations commanded, oldest first, each `(ago_s, accel)`: it acts
    /// from `ago_s` before `now_ms` until the next one starts (the oldest also before its start;
    /// none: no acceleration). A non-finite acceleration counts as zero.
    pub fn state_at(
        &self,
        now_ms: u32,
        commanded: &[(f64, Vector3<f64>)],
        limits: &TrackLimits,
    ) -> Option<(RigidBodyState, Freshness)> {
        let (tp, p, v) = self.position?;
        let (tq, q, w) = self.attitude?;
        let age_s = |t: u32| sample_age_s(now_ms, t);
        let (age_p, age_q) = (age_s(tp), age_s(tq));
        let age = age_p.max(age_q);
        let freshness = if age <= limits.predict_after_s {
            Freshness::Fresh
        } else if age <= limits.stale_after_s {
            Freshness::Predicted
        } else {
            Freshness::Stale
        };
        // Extrapolate over at most the prediction horizon: beyond it the caller stops flying on it.
        let h = age_p.min(limits.stale_after_s);
        let (position_m, velocity_mps) = advance(p, v, h, commanded);
        let hq = age_q.min(limits.stale_after_s);
        let attitude = q * UnitQuaternion::from_scaled_axis(w * hq);
        Some((RigidBodyState { position_m, velocity_mps, attitude, body_rate_radps: w }, freshness))
    }
}

impl VehicleTrack {
    /// How far [`VehicleTrack::state_at`] at `now_ms` advances the position (its horizon, s):
    /// of its `commanded`, only the accelerations younger than this act, and the newest older
    /// one (None: no position yet). The caller can hand `state_at` just those.
    pub fn position_horizon_s(&self, now_ms: u32, limits: &TrackLimits) -> Option<f64> {
        self.position.map(|(tp, _, _)| sample_age_s(now_ms, tp).min(limits.stale_after_s))
    }
}

/// A sample's age at `now_ms`, s (0 for one from the future).
fn sample_age_s(now_ms: u32, t: u32) -> f64 {
    f64::from(now_ms.saturating_sub(t)) * 1e-3
}

/// Position and velocity `h` seconds on under the piecewise-constant accelerations `commanded`
/// (see [`VehicleTrack::state_at`]), ending at the prediction instant.
fn advance(
    mut p: Vector3<f64>,
    mut v: Vector3<f64>,
    h: f64,
    commanded: &[(f64, Vector3<f64>)],
) -> (Vector3<f64>, Vector3<f64>) {
    let finite = |a: &Vector3<f64>| if a.iter().all(|x| x.is_finite()) { *a } else { Vector3::zeros() };
    let mut a = commanded.first().map_or_else(Vector3::zeros, |(_, a)| finite(a));
    // t runs from -h (the sample) to 0 (the prediction instant).
    let mut t = -h;
    let fly = |d: f64, a: &Vector3<f64>, p: &mut Vector3<f64>, v: &mut Vector3<f64>| {
        if d > 0.0 {
            *p += *v * d + a * (0.5 * d * d);
            *v += a * d;
        }
    };
    for (ago_s, next) in commanded {
        let start = (-ago_s).min(0.0);
        if start > t {
            fly(start - t, &a, &mut p, &mut v);
            t = start;
        }
        if t >= 0.0 {
            break;
        }
        a = finite(next);
    }
    fly(-t, &a, &mut p, &mut v);
    (p, v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_until_both_halves_arrive() {
        let mut t = VehicleTrack::new();
        assert!(t.state_at(0, &[], &TrackLimits::default()).is_none());
        t.on_local_position(10, [1.0, 2.0, -3.0], [0.0; 3]);
        assert!(t.state_at(10, &[], &TrackLimits::default()).is_none());
        t.on_attitude(10, [1.0, 0.0, 0.0, 0.0], [0.0; 3]);
        let (s, f) = t.state_at(10, &[], &TrackLimits::default()).unwrap_or_else(|| panic!("no state"));
        assert_eq!(f, Freshness::Fresh);
        assert_eq!(s.position_m, Vector3::new(1.0, 2.0, -3.0));
    }

    #[test]
    fn the_commands_past_the_horizon_but_the_newest_change_nothing() {
        // A hundred commands 20 ms apart (2 s, as the commander keeps them), ages from the
        // prediction instant; the state from all of them and from the cut the commander hands
        // over (the horizon's, and the newest older one) must be the same bits.
        let limits = TrackLimits::default();
        let mut t = VehicleTrack::new();
        t.on_local_position(1000, [0.5, -1.0, -5.0], [1.5, -0.5, 0.25]);
        t.on_attitude(1000, [1.0, 0.0, 0.0, 0.0], [0.1, 0.0, 0.0]);
        let now_s = 7.0;
        let sent: Vec<(f64, Vector3<f64>)> = (0..100)
            .map(|k| {
                let k = f64::from(k);
                (now_s - 2.0 + 0.02 * k, Vector3::new((0.3 * k).sin(), (0.7 * k).cos(), 0.1 * k - 5.0))
            })
            .collect();
        let ago = |c: &[(f64, Vector3<f64>)]| c.iter().map(|&(s, a)| (now_s - s, a)).collect::<Vec<_>>();
        for now_ms in [1000, 1001, 1013, 1037, 1120, 1499, 1700] {
            let h = t.position_horizon_s(now_ms, &limits).unwrap_or(f64::NAN);
            let from = sent.iter().rposition(|&(s, _)| now_s - s >= h).unwrap_or(0);
            assert!(sent.len() - from <= 30, "the cut keeps {} of 100 at {now_ms} ms", sent.len() - from);
            let all = t.state_at(now_ms, &ago(&sent), &limits).map(|(s, _)| (s.position_m, s.velocity_mps));
            let cut = t.state_at(now_ms, &ago(&sent[from..]), &limits).map(|(s, _)| (s.position_m, s.velocity_mps));
            assert_eq!(all, cut, "at {now_ms} ms (horizon {h} s, from {from})");
        }
    }

    #[test]
    fn a_short_gap_is_predicted_a_long_one_is_stale() {
        let mut t = VehicleTrack::new();
        t.on_local_position(1000, [0.0, 0.0, -5.0], [2.0, 0.0, 0.0]);
        t.on_attitude(1000, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0]);
        let l = TrackLimits::default();
        let (s, f) = t.state_at(1200, &[(1.0, Vector3::new(0.0, 1.0, 0.0))], &l).unwrap_or_else(|| panic!());
        assert_eq!(f, Freshness::Predicted);
        assert!((s.position_m - Vector3::new(0.4, 0.02, -5.0)).norm() < 1e-9, "{:?}", s.position_m);
        assert!((s.velocity_mps - Vector3::new(2.0, 0.2, 0.0)).norm() < 1e-9);
        let (_, _, yaw) = s.attitude.euler_angles();
        assert!((yaw - 0.2).abs() < 1e-9, "yaw advanced by the body rate: {yaw}");
        assert_eq!(t.state_at(2000, &[], &l).map(|(_, f)| f), Some(Freshness::Stale));
    }

    #[test]
    fn bad_and_out_of_order_samples_are_ignored() {
        let mut t = VehicleTrack::new();
        t.on_local_position(500, [1.0, 1.0, 1.0], [0.0; 3]);
        t.on_local_position(400, [9.0, 9.0, 9.0], [0.0; 3]); // older: ignored
        t.on_local_position(600, [f32::NAN, 0.0, 0.0], [0.0; 3]); // not finite: ignored
        t.on_attitude(500, [0.5, 0.5, 0.5, 0.6], [0.0; 3]); // not unit: ignored
        assert!(t.state_at(500, &[], &TrackLimits::default()).is_none());
        t.on_attitude(500, [1.0, 0.0, 0.0, 0.0], [0.0; 3]);
        let (s, _) = t
            .state_at(500, &[(1.0, Vector3::new(f64::NAN, 0.0, 0.0))], &TrackLimits::default())
            .unwrap_or_else(|| panic!());
        assert_eq!(s.position_m, Vector3::new(1.0, 1.0, 1.0));
        assert!(s.is_finite());
    }

    #[test]
    fn the_commanded_accelerations_since_the_sample_are_integrated_piecewise() {
        let mut t = VehicleTrack::new();
        t.on_local_position(1000, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]);
        t.on_attitude(1000, [1.0, 0.0, 0.0, 0.0], [0.0; 3]);
        let l = TrackLimits::default();
        // 0.2 s on: +2 m/s² x from 0.3 s ago (before the sample), then -2 from 0.1 s ago.
        let history = [(0.3, Vector3::new(2.0, 0.0, 0.0)), (0.1, Vector3::new(-2.0, 0.0, 0.0))];
        let (s, _) = t.state_at(1200, &history, &l).unwrap_or_else(|| panic!());
        // First 0.1 s at +2: v 1.2, x 0.11; then 0.1 s at -2: v 1.0, x 0.11 + 0.12 - 0.01.
        assert!((s.velocity_mps.x - 1.0).abs() < 1e-9, "{}", s.velocity_mps.x);
        assert!((s.position_m.x - 0.22).abs() < 1e-9, "{}", s.position_m.x);
        // A command younger than the horizon's end (ago 0) changes nothing.
        let (s2, _) = t
            .state_at(1200, &[(0.3, Vector3::new(2.0, 0.0, 0.0)), (0.0, Vector3::new(9.0, 0.0, 0.0))], &l)
            .unwrap_or_else(|| panic!());
        assert!((s2.position_m.x - (0.2 + 0.04)).abs() < 1e-9, "{}", s2.position_m.x);
    }
}
