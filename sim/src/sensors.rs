//! Sensor noise: what a vehicle reports is its state plus white Gaussian noise.
//!
//! ```text
//! p̂ = p + σ_p n_p          (m, NED, each axis)
//! v̂ = v + σ_v n_v          (m/s, NED, each axis)
//! q̂ = q ⊗ exp(½ σ_θ n_θ)   (a small body-frame rotation: each axis N(0, σ_θ²), rad)
//! ```
//! with `n` independent standard normal vectors, a fresh draw for every physics step (the
//! state estimate of that instant). Body rates are reported as they are. This is what the
//! simulated vehicle puts in LOCAL_POSITION_NED, ATTITUDE_QUATERNION and the messages built
//! from the same state ([`crate::link::node`]), and what lockstep hands the controller; the
//! vehicle itself, and the trajectory a run records, keep the true state.
//!
//! Deterministic and stateless: the noise of step `k` is drawn from the vehicle's
//! [`SplitMix64`] stream of the seed, started at step `k` ([`SplitMix64::at`]), so reading the
//! same step twice gives the same sample and how often telemetry is sent changes nothing.
//! Each vehicle has its own stream ([`vehicle_stream`] with its index). Zero noise (the
//! default) returns the true state exactly and draws nothing.

use nalgebra::{UnitQuaternion, Vector3};

use crate::rng::{vehicle_stream, SplitMix64};
use crate::state::RigidBodyState;

/// The sensor stream's salt in [`vehicle_stream`].
const SENSOR_STREAM: u64 = 4;
/// Uniform draws per sample: six normal deviates of two draws each, then three more for the
/// attitude (so a component that is off leaves the others' draws where they were).
const DRAWS_PER_SAMPLE: u64 = 18;

/// Standard deviations of the reported state's noise. Everything zero (the default): exact.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorNoise {
    /// Position, m, each axis.
    pub position_m: f64,
    /// Velocity, m/s, each axis.
    pub velocity_mps: f64,
    /// Attitude, rad, about each body axis.
    pub attitude_rad: f64,
    /// The run's seed; each vehicle draws its own stream from it.
    pub seed: u64,
}

impl SensorNoise {
    /// True when nothing is noisy.
    pub fn is_exact(&self) -> bool {
        self.position_m == 0.0 && self.velocity_mps == 0.0 && self.attitude_rad == 0.0
    }

    /// Check the configuration: every deviation finite and non-negative.
    pub fn validate(&self) -> Result<(), String> {
        for (what, x) in
            [("position", self.position_m), ("velocity", self.velocity_mps), ("attitude", self.attitude_rad)]
        {
            if !(x.is_finite() && x >= 0.0) {
                return Err(format!("the {what} noise must be finite and ≥ 0, got {x}"));
            }
        }
        Ok(())
    }
}

/// One vehicle's sensors.
#[derive(Clone, Debug, Default)]
pub struct Sensors {
    noise: SensorNoise,
    stream: u64,
}

impl Sensors {
    /// The sensors of vehicle `index` (0-based) under `noise`.
    pub fn new(noise: SensorNoise, index: usize) -> Self {
        Self { noise, stream: vehicle_stream(noise.seed, index, SENSOR_STREAM) }
    }

    /// The noise.
    pub fn noise(&self) -> &SensorNoise {
        &self.noise
    }

    /// What the vehicle reports at physics step `step` when its true state is `truth`.
    pub fn measure(&self, truth: &RigidBodyState, step: u64) -> RigidBodyState {
        let n = &self.noise;
        if n.is_exact() {
            return *truth;
        }
        let mut rng = SplitMix64::at(self.stream, step.wrapping_mul(DRAWS_PER_SAMPLE));
        let mut normal3 = |sigma: f64| {
            let v = Vector3::new(rng.next_normal(), rng.next_normal(), rng.next_normal());
            v * sigma
        };
        let mut out = *truth;
        let dp = normal3(n.position_m);
        let dv = normal3(n.velocity_mps);
        let dq = normal3(n.attitude_rad);
        if n.position_m > 0.0 {
            out.position_m += dp;
        }
        if n.velocity_mps > 0.0 {
            out.velocity_mps += dv;
        }
        if n.attitude_rad > 0.0 {
            out.attitude = truth.attitude * UnitQuaternion::from_scaled_axis(dq);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> RigidBodyState {
        let mut s = RigidBodyState::at_rest(Vector3::new(1.0, 2.0, -3.0));
        s.velocity_mps = Vector3::new(0.5, -0.5, 0.1);
        s.attitude = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
        s
    }

    fn noise(seed: u64) -> SensorNoise {
        SensorNoise { position_m: 0.02, velocity_mps: 0.05, attitude_rad: 0.5f64.to_radians(), seed }
    }

    #[test]
    fn no_noise_reports_the_truth_exactly() {
        let s = Sensors::default();
        assert_eq!(s.measure(&truth(), 17), truth());
    }

    #[test]
    fn the_noise_has_the_configured_deviations() {
        let sensors = Sensors::new(noise(7), 2);
        let t = truth();
        let n = 20_000;
        let (mut p2, mut v2, mut a2, mut p_sum) = (0.0, 0.0, 0.0, Vector3::zeros());
        for k in 0..n {
            let m = sensors.measure(&t, k);
            let dp = m.position_m - t.position_m;
            p_sum += dp;
            p2 += dp.norm_squared();
            v2 += (m.velocity_mps - t.velocity_mps).norm_squared();
            a2 += t.attitude.angle_to(&m.attitude).powi(2);
            assert_eq!(m.body_rate_radps, t.body_rate_radps);
        }
        let per_axis = |sum2: f64| (sum2 / (3 * n) as f64).sqrt();
        // 60 000 deviates: the deviation is within 1 % (σ/√(2N) = 0.3 %) of its value.
        assert!((per_axis(p2) / 0.02 - 1.0).abs() < 0.015, "position {}", per_axis(p2));
        assert!((per_axis(v2) / 0.05 - 1.0).abs() < 0.015, "velocity {}", per_axis(v2));
        assert!((per_axis(a2) / 0.5f64.to_radians() - 1.0).abs() < 0.015, "attitude {}", per_axis(a2));
        assert!((p_sum / n as f64).amax() < 0.001, "position mean {:?}", p_sum / n as f64);
    }

    #[test]
    fn a_step_always_gives_the_same_sample_and_seeds_and_vehicles_differ() {
        let t = truth();
        let a = Sensors::new(noise(7), 0);
        assert_eq!(a.measure(&t, 5), a.measure(&t, 5));
        assert_ne!(a.measure(&t, 5), a.measure(&t, 6));
        assert_ne!(a.measure(&t, 5), Sensors::new(noise(8), 0).measure(&t, 5));
        assert_ne!(a.measure(&t, 5), Sensors::new(noise(7), 1).measure(&t, 5));
        // Turning one component off leaves the others' noise as it was.
        let no_velocity = Sensors::new(SensorNoise { velocity_mps: 0.0, ..noise(7) }, 0).measure(&t, 5);
        assert_eq!(no_velocity.position_m, a.measure(&t, 5).position_m);
        assert_eq!(no_velocity.velocity_mps, t.velocity_mps);
        assert_eq!(no_velocity.attitude, a.measure(&t, 5).attitude);
    }

    #[test]
    fn bad_noise_is_refused() {
        assert!(noise(1).validate().is_ok());
        assert!(SensorNoise { position_m: -0.1, ..noise(1) }.validate().is_err());
        assert!(SensorNoise { attitude_rad: f64::INFINITY, ..noise(1) }.validate().is_err());
    }

    #[test]
    fn the_vehicle_reports_through_its_sensors_on_the_wire() {
        use crate::link::node::{GeoPoint, VehicleNode};
        use crate::link::telemetry::ids;
        use crate::{Airframe, AttitudeGains, Autopilot, Profile, Vehicle};
        use mavlink::dialects::common::MavMessage;

        let node = |noise: SensorNoise| {
            let a = Airframe::paper();
            let p = Profile::ideal();
            let v = Vehicle::new(a, p, AttitudeGains::default(), truth(), None).with_sensors(Sensors::new(noise, 0));
            VehicleNode::new(1, v, Autopilot::new(&a, &p, AttitudeGains::default()), GeoPoint::default(), 0.0)
        };
        let reported = |n: &VehicleNode| {
            let Some(MavMessage::LOCAL_POSITION_NED(p)) = n.build(ids::LOCAL_POSITION_NED, 0.0) else {
                panic!("no LOCAL_POSITION_NED")
            };
            let Some(MavMessage::ATTITUDE_QUATERNION(q)) = n.build(ids::ATTITUDE_QUATERNION, 0.0) else {
                panic!("no ATTITUDE_QUATERNION")
            };
            ([p.x, p.y, p.z, p.vx, p.vy, p.vz], [q.q1, q.q2, q.q3, q.q4])
        };
        let t = truth();
        let q = t.attitude;
        let exact = (
            [t.position_m.x, t.position_m.y, t.position_m.z, t.velocity_mps.x, t.velocity_mps.y, t.velocity_mps.z]
                .map(|x| x as f32),
            [q.w, q.i, q.j, q.k].map(|x| x as f32),
        );
        assert_eq!(reported(&node(SensorNoise::default())), exact);
        let noisy = node(noise(7));
        let (pv, att) = reported(&noisy);
        assert_ne!((pv, att), exact);
        // The same sample in both messages, and in the vehicle's own report.
        let m = noisy.vehicle.reported_state();
        assert_eq!(pv[0], m.position_m.x as f32);
        assert_eq!(att[0], m.attitude.w as f32);
        assert!((m.position_m - t.position_m).amax() < 0.2 && t.attitude.angle_to(&m.attitude) < 0.1);
        // The true state is the vehicle's own.
        assert_eq!(noisy.vehicle.state, t);
    }
}
