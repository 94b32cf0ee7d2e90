//! What a vehicle is (mass, inertia) and what it can do (its limits).
//!
//! The paper's vehicle has no limits: that is [`Profile::ideal`]. A real quadrotor has a
//! collective thrust limit, per-axis torque and body-rate limits, motors that lag their
//! command, and drag: that is [`Profile::realistic`]. "No limit" is stored as `+∞`, so that
//! the hot path clamps without branching on the profile.

use nalgebra::Vector3;

use crate::frame::STANDARD_GRAVITY_MPS2;

/// Mass properties of a rigid quadrotor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Airframe {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Principal moments of inertia about body x, y, z, kg·m² (the inertia matrix is diagonal).
    pub inertia_kgm2: Vector3<f64>,
    /// Gravitational acceleration, m/s².
    pub gravity_mps2: f64,
}

impl Airframe {
    /// The vehicle of the paper's section V: m = 0.6 kg, Jx = Jy = 0.2, Jz = 0.04 kg·m².
    pub fn paper() -> Self {
        Self { mass_kg: 0.6, inertia_kgm2: Vector3::new(0.2, 0.2, 0.04), gravity_mps2: STANDARD_GRAVITY_MPS2 }
    }

    /// Weight, N.
    pub fn weight_n(&self) -> f64 {
        self.mass_kg * self.gravity_mps2
    }
}

/// How a torque past the limit is cut ([`crate::mixer`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TorqueSaturation {
    /// Each axis clipped on its own (the simulator's model so far, and the default).
    #[default]
    PerAxis,
    /// As a motor mixer does: roll and pitch scaled together, their direction kept (PX4's
    /// allocation, ArduPilot's `rpy_scale`), yaw clipped alone; the onboard attitude law
    /// then shapes its roll-and-pitch braking as one vector.
    Mixer,
}

/// The limits of a vehicle. `f64::INFINITY` means "no limit"; a motor time constant of 0 means
/// the motors follow their command at once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Profile {
    /// Largest collective thrust, N.
    pub thrust_max_n: f64,
    /// Largest torque magnitude about each body axis, N·m.
    pub torque_max_nm: Vector3<f64>,
    /// Largest body rate the onboard controller will command about each axis, rad/s.
    pub body_rate_max_radps: Vector3<f64>,
    /// First-order time constant of thrust and torque (motor lag), s.
    pub motor_time_constant_s: f64,
    /// Linear drag coefficient: drag force = −`drag_coefficient_nspm` · velocity, N·s/m.
    pub drag_coefficient_nspm: f64,
    /// Largest tilt the vehicle may be commanded to, rad (the commander's saturation honours it).
    pub tilt_max_rad: f64,
    /// How a torque past `torque_max_nm` is cut (`[profile] torque_saturation`).
    pub torque_saturation: TorqueSaturation,
}

impl Profile {
    /// The paper's vehicle: no limits, no lag, no drag.
    pub fn ideal() -> Self {
        Self {
            thrust_max_n: f64::INFINITY,
            torque_max_nm: Vector3::repeat(f64::INFINITY),
            body_rate_max_radps: Vector3::repeat(f64::INFINITY),
            motor_time_constant_s: 0.0,
            drag_coefficient_nspm: 0.0,
            tilt_max_rad: f64::INFINITY,
            torque_saturation: TorqueSaturation::PerAxis,
        }
    }

    /// A realistic quadrotor for the given airframe and thrust-to-weight ratio, with the
    /// agility of a PX4 x500-class vehicle: torque limits that give 150 rad/s² of angular
    /// acceleration about roll and pitch and 20 rad/s² about yaw, body rates capped at PX4's
    /// acro defaults (720°/s roll/pitch, 200°/s yaw), a 15 ms motor time constant (PX4's
    /// Gazebo models use 12.5 ms up, 25 ms down), a linear drag of 0.1 N·s/m per kg, and a 60°
    /// tilt limit. See docs/vehicle-model.md for the reasoning.
    pub fn realistic(airframe: &Airframe, thrust_to_weight: f64) -> Self {
        let j = airframe.inertia_kgm2;
        Self {
            thrust_max_n: thrust_to_weight * airframe.weight_n(),
            torque_max_nm: Vector3::new(150.0 * j.x, 150.0 * j.y, 20.0 * j.z),
            body_rate_max_radps: Vector3::new(720f64, 720.0, 200.0).map(f64::to_radians),
            motor_time_constant_s: 0.015,
            drag_coefficient_nspm: 0.1 * airframe.mass_kg,
            tilt_max_rad: 60f64.to_radians(),
            torque_saturation: TorqueSaturation::PerAxis,
        }
    }

    /// True when this profile sets no limit at all.
    pub fn is_ideal(&self) -> bool {
        *self == Self::ideal()
    }
}
