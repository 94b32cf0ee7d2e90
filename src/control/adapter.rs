//! The last piece between the control core and one vehicle: the tick's setpoint as that
//! vehicle's autopilot must be given it.
//!
//! The tick speaks the paper's language (a desired attitude, its body rates, a thrust in
//! newtons). A vehicle speaks its autopilot's: the fields its attitude loop uses, and a
//! normalised thrust whose scale is the vehicle's hover throttle. [`VehicleAdapter`] holds what
//! that takes for one vehicle — its [`InnerLoopModel`], the [`SetpointMode`] flown, and where its
//! hover throttle comes from ([`HoverSource`]) — so that lockstep and the MAVLink commander
//! shape and scale every setpoint the same way, and lockstep is the digital twin of a flight.
//! Pure: the shell passes the vehicle's time and telemetry in.

use nalgebra::{UnitQuaternion, Vector3};
use quadform_sim::{AttitudeSetpoint, RigidBodyState};

use super::hover_thrust::HoverThrustEstimator;
use super::inner_loop::{shape, InnerLoopModel, SetpointMode, ShapedSetpoint};

/// Where a vehicle's hover throttle comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum HoverSource {
    /// A parameter that means it (ArduCopter's learned `MOT_THST_HOVER`; quadform's simulated
    /// vehicle's `MPC_THR_HOVER`, which it honours exactly).
    Parameter(f64),
    /// Measured in flight, from a prior (PX4's `MPC_THR_HOVER`, a tuning value only).
    Measured(HoverThrustEstimator),
}

impl HoverSource {
    /// The hover throttle now.
    pub fn hover_throttle(&self) -> f64 {
        match self {
            HoverSource::Parameter(h) => *h,
            HoverSource::Measured(e) => e.hover_throttle(),
        }
    }

    /// How it is known, for the status and summary.
    pub fn describe(&self) -> &'static str {
        match self {
            HoverSource::Parameter(_) => "parameter",
            HoverSource::Measured(_) => "measured in flight",
        }
    }
}

/// The smallest cosine the angle boost is undone with (ArduCopter limits its boost the same way,
/// near 60° of tilt).
pub const ANGLE_BOOST_COS_MIN: f64 = 0.5;

/// A setpoint ready for the wire: shaped, with its normalised thrust.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptedSetpoint {
    /// The shaped setpoint (thrust still in newtons).
    pub shaped: ShapedSetpoint,
    /// Normalised collective thrust, [0, 1].
    pub thrust_norm: f64,
}

/// One vehicle's adapter.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleAdapter {
    /// Its attitude loop, as the commander models it.
    pub model: InnerLoopModel,
    /// The setpoint mode flown.
    pub mode: SetpointMode,
    /// Its weight, N.
    pub weight_n: f64,
    /// Its hover throttle.
    pub hover: HoverSource,
}

impl VehicleAdapter {
    /// An adapter for a vehicle of `weight_n` whose hover throttle comes from `hover`.
    pub fn new(model: InnerLoopModel, mode: SetpointMode, weight_n: f64, hover: HoverSource) -> Self {
        Self { model, mode, weight_n, hover }
    }

    /// A telemetry sample at vehicle time `t_s` (fed to a measured hover throttle; `airborne`
    /// false on the ground, landing or disarmed).
    pub fn observe(&mut self, t_s: f64, state: &RigidBodyState, airborne: bool) {
        if let HoverSource::Measured(e) = &mut self.hover {
            let body_z_down = quadform_sim::frame::body_z_in_world(&state.attitude).z;
            e.observe(t_s, state.velocity_mps.z, body_z_down, airborne);
        }
    }

    /// A telemetry sample given as its parts (vehicle time, vertical velocity NED, `cos(tilt)`),
    /// for a shell that has them apart; see [`Self::observe`].
    pub fn observe_vertical(&mut self, t_s: f64, velocity_z_mps: f64, body_z_down: f64, airborne: bool) {
        if let HoverSource::Measured(e) = &mut self.hover {
            e.observe(t_s, velocity_z_mps, body_z_down, airborne);
        }
    }

    /// `thrust_n` normalised with the hover throttle: `T/W · h`, in [0, 1]; None when it is not
    /// usable (the weight or the thrust not finite).
    pub fn normalise(&self, thrust_n: f64) -> Option<f64> {
        let h = self.hover.hover_throttle();
        let ok = self.weight_n.is_finite() && self.weight_n > 0.0 && h.is_finite() && h > 0.0 && h <= 1.0;
        let u = thrust_n / self.weight_n * h;
        (ok && u.is_finite()).then(|| u.clamp(0.0, 1.0))
    }

    /// The tick's `setpoint` for this vehicle, to be flown from vehicle time `t_s`, with its
    /// measured (or predicted) `attitude`. The thrust sent is remembered by a measured hover
    /// throttle. None when the setpoint cannot be sent (nothing non-finite ever is).
    pub fn command(
        &mut self,
        t_s: f64,
        setpoint: &AttitudeSetpoint,
        reference_rate_radps: &Vector3<f64>,
        attitude: &UnitQuaternion<f64>,
    ) -> Option<AdaptedSetpoint> {
        let mut shaped = shape(&self.model, self.mode, setpoint, reference_rate_radps, attitude);
        if self.model.angle_boost {
            // The autopilot divides by its own cos(tilt): send the collective times it.
            let cos_tilt = quadform_sim::frame::body_z_in_world(attitude).z;
            if cos_tilt.is_finite() {
                shaped.setpoint.thrust_n *= cos_tilt.clamp(ANGLE_BOOST_COS_MIN, 1.0);
            }
        }
        let thrust_norm = self.normalise(shaped.setpoint.thrust_n)?;
        if let HoverSource::Measured(e) = &mut self.hover {
            e.sent(t_s, thrust_norm);
        }
        Some(AdaptedSetpoint { shaped, thrust_norm })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_parameter_scales_the_thrust_and_a_measurement_starts_from_its_prior() {
        let w = 0.6 * 9.80665;
        let mut a =
            VehicleAdapter::new(InnerLoopModel::quadform(), SetpointMode::Attitude, w, HoverSource::Parameter(0.4));
        let sp = AttitudeSetpoint::level(w);
        let out =
            a.command(0.0, &sp, &Vector3::zeros(), &UnitQuaternion::identity()).unwrap_or_else(|| panic!("refused"));
        assert!((out.thrust_norm - 0.4).abs() < 1e-12);
        assert_eq!(out.shaped.setpoint, sp);
        assert_eq!(a.normalise(f64::NAN), None);
        assert_eq!(a.normalise(100.0 * w), Some(1.0));
        let m = VehicleAdapter::new(
            InnerLoopModel::px4_default(),
            SetpointMode::Attitude,
            w,
            HoverSource::Measured(HoverThrustEstimator::new(0.5)),
        );
        assert_eq!(m.normalise(w), Some(0.5));
        assert_eq!(m.hover.describe(), "measured in flight");
    }

    #[test]
    fn a_measured_hover_throttle_converges_on_a_hovering_vehicle() {
        // A vehicle whose true hover throttle is 0.4 flies what the adapter sends, vertically.
        let w = 0.6 * 9.80665;
        let mut a = VehicleAdapter::new(
            InnerLoopModel::px4_default(),
            SetpointMode::Attitude,
            w,
            HoverSource::Measured(HoverThrustEstimator::new(0.5)),
        );
        let mut state = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -5.0));
        let (dt, mut u) = (1e-3, 0.5);
        for k in 0..6000 {
            let t = k as f64 * dt;
            if k % 20 == 0 {
                // A vertical position loop in newtons, as the tick's would be.
                let thrust = w * (1.0 + 0.5 * (state.position_m.z + 5.0) + 0.8 * state.velocity_mps.z);
                let sp = AttitudeSetpoint::level(thrust);
                u = a.command(t, &sp, &Vector3::zeros(), &state.attitude).map_or(u, |o| o.thrust_norm);
            }
            if k % 33 == 0 {
                a.observe(t, &state, true);
            }
            let accel = 9.80665 - 9.80665 * u / 0.4;
            state.velocity_mps.z += accel * dt;
            state.position_m.z += state.velocity_mps.z * dt;
        }
        let h = a.hover.hover_throttle();
        assert!((h - 0.4).abs() < 0.004, "{h}");
    }
}
