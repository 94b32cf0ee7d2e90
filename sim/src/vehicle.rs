//! One simulated quadrotor: the rigid body, its motors, its onboard attitude controller and
//! the ground under it, stepped at a fixed rate.
//!
//! Each [`Vehicle::step`] runs, in order: the attitude law on the current state and setpoint
//! (at its own fixed rate, [`ATTITUDE_LAW_RATE_HZ`], like PX4's rate loop, whatever the
//! physics step), the thrust and torque limits, the first-order motor lag, the wind
//! ([`crate::wind`]), one RK4 step of eq. 6 in that wind, and the ground contact. The setpoint
//! is whatever the commander last sent; it is held between commands. What the vehicle
//! reports ([`Vehicle::reported_state`]) is its state through its sensors ([`crate::sensors`]):
//! the true state unless the sensors are noisy. Because the controller's rate does not follow the physics step,
//! halving the step changes only the integration, which is how its accuracy is tested.

use nalgebra::{UnitQuaternion, Vector3};

use crate::attitude::{AttitudeError, AttitudeGains, AttitudeLaw};
use crate::dynamics::{step_rk4, Wrench};
use crate::profile::{Airframe, Profile};
use crate::sensors::Sensors;
use crate::setpoint::AttitudeSetpoint;
use crate::state::RigidBodyState;
use crate::wind::Wind;

/// Rate of the onboard attitude law, Hz.
pub const ATTITUDE_LAW_RATE_HZ: f64 = 1000.0;

/// A flat ground plane at a fixed NED height (`z_m`, so ground below the origin has `z_m > 0`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ground {
    /// World z of the ground surface, m (NED: positive is below the origin).
    pub z_m: f64,
}

/// A simulated vehicle.
#[derive(Clone, Debug)]
pub struct Vehicle {
    /// Mass properties.
    pub airframe: Airframe,
    /// Limits.
    pub profile: Profile,
    /// The onboard attitude law.
    pub law: AttitudeLaw,
    /// The rigid-body state.
    pub state: RigidBodyState,
    /// The setpoint being tracked (held between commands).
    pub setpoint: AttitudeSetpoint,
    /// Desired angular acceleration feed-forward, rad/s² (zero unless the commander knows it).
    pub body_accel_ff_radps2: Vector3<f64>,
    /// The thrust and torque the motors produce now (after limits and lag).
    pub wrench: Wrench,
    /// The ground plane, if any.
    pub ground: Option<Ground>,
    /// True while resting on the ground.
    pub on_ground: bool,
    /// The attitude law's error terms at the last step.
    pub attitude_error: AttitudeError,
    /// The air it flies through (calm unless set).
    pub wind: Wind,
    /// Its sensors (exact unless set).
    pub sensors: Sensors,
    /// Physics steps taken (what the sensor noise is drawn for).
    steps: u64,
    /// `(dt, 1 − e^(−dt/τ))`: the motor-lag factor for the last step size, kept to avoid an
    /// `exp` per step.
    lag_alpha: (f64, f64),
    /// The torque the attitude law last asked for (held between its runs).
    torque_cmd: Vector3<f64>,
    /// Time since the attitude law last ran, s.
    since_law_s: f64,
}

impl Vehicle {
    /// A vehicle at `state`, hovering-level setpoint at its weight, motors spun up to it.
    pub fn new(
        airframe: Airframe,
        profile: Profile,
        gains: AttitudeGains,
        state: RigidBodyState,
        ground: Option<Ground>,
    ) -> Self {
        let law = AttitudeLaw::new(&airframe, &profile, gains);
        let thrust = airframe.weight_n().min(profile.thrust_max_n);
        let mut v = Self {
            airframe,
            profile,
            law,
            state,
            setpoint: AttitudeSetpoint::level(thrust),
            body_accel_ff_radps2: Vector3::zeros(),
            wrench: Wrench { thrust_n: thrust, torque_nm: Vector3::zeros() },
            ground,
            on_ground: false,
            attitude_error: AttitudeError { eta: 1.0, z3: Vector3::zeros(), z4: Vector3::zeros(), lyapunov: 0.0 },
            wind: Wind::default(),
            sensors: Sensors::default(),
            steps: 0,
            lag_alpha: (0.0, 1.0),
            torque_cmd: Vector3::zeros(),
            since_law_s: f64::INFINITY,
        };
        v.resolve_contact();
        v
    }

    /// The same vehicle in `wind`.
    pub fn with_wind(mut self, wind: Wind) -> Self {
        self.wind = wind;
        self
    }

    /// The same vehicle reporting through `sensors`.
    pub fn with_sensors(mut self, sensors: Sensors) -> Self {
        self.sensors = sensors;
        self
    }

    /// The state as the vehicle reports it now: [`Self::state`] through its sensors (the same
    /// sample until the next step).
    pub fn reported_state(&self) -> RigidBodyState {
        self.sensors.measure(&self.state, self.steps)
    }

    /// Track `setpoint` from now on. An invalid setpoint (NaN/inf, negative thrust) is
    /// refused and the previous one is kept; returns whether it was applied.
    pub fn command(&mut self, setpoint: AttitudeSetpoint) -> bool {
        if setpoint.is_valid() {
            self.setpoint = setpoint;
            true
        } else {
            false
        }
    }

    /// Advance the vehicle by `dt_s`.
    pub fn step(&mut self, dt_s: f64) {
        if self.since_law_s >= 1.0 / ATTITUDE_LAW_RATE_HZ - 1e-9 {
            let (torque, err) = self.law.torque(&self.state, &self.setpoint, &self.body_accel_ff_radps2);
            self.torque_cmd = torque;
            self.attitude_error = err;
            self.since_law_s = 0.0;
        }
        self.since_law_s += dt_s;
        let torque_cmd = self.torque_cmd;
        let thrust_cmd = self.setpoint.thrust_n.clamp(0.0, self.profile.thrust_max_n);
        let tau = self.profile.motor_time_constant_s;
        if tau > 0.0 {
            if self.lag_alpha.0 != dt_s {
                self.lag_alpha = (dt_s, 1.0 - (-dt_s / tau).exp());
            }
            let alpha = self.lag_alpha.1;
            self.wrench.thrust_n += (thrust_cmd - self.wrench.thrust_n) * alpha;
            self.wrench.torque_nm += (torque_cmd - self.wrench.torque_nm) * alpha;
        } else {
            self.wrench = Wrench { thrust_n: thrust_cmd, torque_nm: torque_cmd };
        }
        let air_mps = self.wind.step(dt_s);
        step_rk4(&self.airframe, self.profile.drag_coefficient_nspm, &air_mps, &mut self.state, &self.wrench, dt_s);
        self.steps = self.steps.wrapping_add(1);
        if self.ground.is_some() {
            self.resolve_contact();
        }
    }

    /// Keep the vehicle on or above the ground. On the ground it rests (no velocity, no body
    /// rates, level at its current heading) until its thrust lifts it.
    fn resolve_contact(&mut self) {
        let Some(ground) = self.ground else {
            self.on_ground = false;
            return;
        };
        if self.state.position_m.z < ground.z_m {
            self.on_ground = false;
            return;
        }
        // Vertical specific force with the current thrust; negative z = upwards in NED.
        let up_force = self.wrench.thrust_n * crate::frame::body_z_in_world(&self.state.attitude).z;
        let lifting = up_force > self.airframe.weight_n() && self.state.velocity_mps.z < 0.0;
        self.state.position_m.z = ground.z_m;
        if !lifting {
            let (_, _, yaw) = self.state.attitude.euler_angles();
            self.state.velocity_mps = Vector3::zeros();
            self.state.body_rate_radps = Vector3::zeros();
            self.state.attitude = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
            self.on_ground = true;
        } else {
            self.on_ground = false;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vehicle(ground: Option<Ground>, z: f64) -> Vehicle {
        Vehicle::new(
            Airframe::paper(),
            Profile::ideal(),
            AttitudeGains::default(),
            RigidBodyState::at_rest(Vector3::new(0.0, 0.0, z)),
            ground,
        )
    }

    #[test]
    fn rests_on_the_ground_below_weight_and_lifts_off_above_it() {
        let mut v = vehicle(Some(Ground { z_m: 0.0 }), 0.0);
        assert!(v.on_ground);
        let w = v.airframe.weight_n();
        v.command(AttitudeSetpoint::level(0.5 * w));
        for _ in 0..1000 {
            v.step(1e-3);
            assert!(v.state.position_m.z <= 0.0 + 1e-12, "fell through: {}", v.state.position_m.z);
        }
        assert!(v.on_ground && v.state.velocity_mps.norm() == 0.0);
        v.command(AttitudeSetpoint::level(1.5 * w));
        for _ in 0..1000 {
            v.step(1e-3);
        }
        assert!(!v.on_ground);
        assert!(v.state.position_m.z < -1.0, "climbed: z = {}", v.state.position_m.z);
    }

    #[test]
    fn falls_onto_the_ground_and_stops_there() {
        let mut v = vehicle(Some(Ground { z_m: 0.0 }), -2.0);
        v.command(AttitudeSetpoint::level(0.0));
        let mut touched = false;
        for _ in 0..2000 {
            v.step(1e-3);
            assert!(v.state.position_m.z <= 1e-12);
            touched |= v.on_ground;
        }
        assert!(touched && v.on_ground);
    }

    #[test]
    fn invalid_setpoints_are_refused() {
        let mut v = vehicle(None, -5.0);
        let good = v.setpoint;
        assert!(!v.command(AttitudeSetpoint::level(f64::NAN)));
        assert!(!v.command(AttitudeSetpoint::level(-1.0)));
        let mut bad = AttitudeSetpoint::level(1.0);
        bad.body_rate_radps.x = f64::INFINITY;
        assert!(!v.command(bad));
        assert_eq!(v.setpoint, good);
    }

    #[test]
    fn motor_lag_is_first_order() {
        let a = Airframe::paper();
        let p = Profile::realistic(&a, 2.5);
        let mut v =
            Vehicle::new(a, p, AttitudeGains::default(), RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -10.0)), None);
        let t0 = v.wrench.thrust_n;
        let target = 2.0 * a.weight_n();
        v.command(AttitudeSetpoint::level(target));
        let steps = (p.motor_time_constant_s / 1e-3).round() as usize;
        for _ in 0..steps {
            v.step(1e-3);
        }
        // After one time constant: 1 − e⁻¹ of the way.
        let frac = (v.wrench.thrust_n - t0) / (target - t0);
        assert!((frac - (1.0 - (-1.0f64).exp())).abs() < 1e-9, "{frac}");
        // And the limit holds.
        v.command(AttitudeSetpoint::level(100.0 * a.weight_n()));
        for _ in 0..1000 {
            v.step(1e-3);
        }
        assert!(v.wrench.thrust_n <= p.thrust_max_n + 1e-9);
    }
}
