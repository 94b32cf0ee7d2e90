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
//!
//! The attitude controller is the vehicle's flight stack's ([`crate::stack`]): quadform's own
//! law by default ([`Vehicle::new`]), or PX4's or ArduPilot's inner loop
//! ([`Vehicle::with_stack`]), which track an [`InnerCommand`] — an attitude or body rates and a
//! collective — instead of the newtons-and-feed-forward [`AttitudeSetpoint`]. Both kinds of
//! command reach every stack: a setpoint becomes an attitude command, and an inner command on
//! the quadform stack becomes a setpoint; the quadform path itself is unchanged.

use nalgebra::{UnitQuaternion, Vector3};

use crate::attitude::{AttitudeError, AttitudeGains, AttitudeLaw};
use crate::autopilot::offboard::AttitudeTarget;
use crate::dynamics::{step_rk4, Wrench};
use crate::profile::{Airframe, Profile};
use crate::sensors::Sensors;
use crate::setpoint::AttitudeSetpoint;
use crate::stack::{
    ArduPilotGains, ArduPilotInnerLoop, Collective, Feedforward, FlightStack, InnerCommand, InnerLoop, Px4Gains,
    Px4InnerLoop, TargetEffect,
};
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
    /// The flight stack's inner loop ([`InnerLoop::Quadform`]: [`Self::law`]).
    pub inner: InnerLoop,
    /// What a PX4 or ArduPilot inner loop tracks (held between commands; on the quadform stack
    /// [`Self::setpoint`] is what is tracked).
    pub inner_command: InnerCommand,
    /// Quadform stack given body rates (attitude ignored): the setpoint's attitude turns at them.
    quadform_rates_radps: Option<Vector3<f64>>,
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
            inner: InnerLoop::Quadform,
            inner_command: InnerCommand::level(Collective::Newtons(thrust)),
            quadform_rates_radps: None,
            steps: 0,
            lag_alpha: (0.0, 1.0),
            torque_cmd: Vector3::zeros(),
            since_law_s: f64::INFINITY,
        };
        v.resolve_contact();
        v
    }

    /// The same vehicle flying `stack`'s inner loop with that stack's default parameters
    /// ([`FlightStack::Quadform`]: unchanged). The held command becomes level at the weight.
    pub fn with_stack(self, stack: FlightStack) -> Self {
        let inner = InnerLoop::new(stack, &self.airframe, &self.profile);
        self.with_inner_loop(inner)
    }

    /// The same vehicle flying PX4's inner loop with `gains`.
    pub fn with_px4(self, gains: Px4Gains) -> Self {
        let l = Px4InnerLoop::new(gains, &self.airframe, &self.profile);
        self.with_inner_loop(InnerLoop::Px4(Box::new(l)))
    }

    /// The same vehicle flying ArduCopter's inner loop with `gains`.
    pub fn with_ardupilot(self, gains: ArduPilotGains) -> Self {
        let l = ArduPilotInnerLoop::new(gains, &self.airframe, &self.profile);
        self.with_inner_loop(InnerLoop::ArduPilot(Box::new(l)))
    }

    /// The same vehicle flying `inner`.
    pub fn with_inner_loop(mut self, inner: InnerLoop) -> Self {
        self.inner = inner;
        self.quadform_rates_radps = None;
        let setpoint = self.setpoint;
        self.command(setpoint);
        self
    }

    /// The flight stack it flies.
    pub fn stack(&self) -> FlightStack {
        self.inner.stack()
    }

    /// The normalised collective its stack needs to hold its weight (PX4's ideal
    /// `MPC_THR_HOVER`, ArduPilot's learned `MOT_THST_HOVER`); `None` on the quadform stack,
    /// whose normalisation is the autopilot's `MPC_THR_HOVER`.
    pub fn hover_throttle(&self) -> Option<f64> {
        self.inner.hover_throttle(self.airframe.weight_n())
    }

    /// What its stack does with the valid `SET_ATTITUDE_TARGET` `target`, the quadform stack
    /// normalising thrust with `hover_throttle` (see [`InnerLoop::command_from_target`]).
    pub fn command_from_target(&self, target: &AttitudeTarget, hover_throttle: f64) -> TargetEffect {
        let thrust_max_n = if self.profile.thrust_max_n > 0.0 { self.profile.thrust_max_n } else { f64::INFINITY };
        let rate_max = self.profile.body_rate_max_radps.map(|r| {
            if r.is_finite() && r > 0.0 {
                r
            } else {
                crate::autopilot::OFFBOARD_RATE_MAX_RADPS
            }
        });
        self.inner.command_from_target(target, self.airframe.weight_n(), hover_throttle, thrust_max_n, &rate_max)
    }

    /// Track the inner command `command` from now on. An invalid one (NaN/inf, negative
    /// newtons) is refused and the previous one kept; returns whether it was applied. On the
    /// quadform stack it becomes the setpoint: the attitude with its body-rate feed-forward
    /// (a world yaw rate as body rates), thrust in newtons, a normalised thrust as that fraction
    /// of the stack's thrust limit (`stack::thrust_max_n`), a climb rate as the weight; body
    /// rates turn the held attitude, as an offboard rate setpoint does today.
    pub fn command_inner(&mut self, command: InnerCommand) -> bool {
        if !command.is_valid() {
            return false;
        }
        if matches!(self.inner, InnerLoop::Quadform) {
            let thrust_n = match command.thrust() {
                Collective::Newtons(t) => t,
                Collective::Normalised(u) => {
                    u.clamp(0.0, 1.0) * crate::stack::thrust_max_n(&self.airframe, &self.profile)
                }
                Collective::ClimbRateUp(_) => self.airframe.weight_n(),
            };
            let setpoint = match command {
                InnerCommand::Attitude { attitude, feedforward, .. } => {
                    self.quadform_rates_radps = None;
                    let body_rate_radps = match feedforward {
                        Feedforward::None => Vector3::zeros(),
                        Feedforward::BodyRates(w) => w,
                        Feedforward::WorldYawRate(r) => attitude.inverse() * Vector3::z() * r,
                    };
                    AttitudeSetpoint { attitude, body_rate_radps, thrust_n }
                }
                InnerCommand::BodyRate { body_rate_radps, .. } => {
                    let w = Vector3::from(body_rate_radps.map(|r| r.unwrap_or(0.0)));
                    self.quadform_rates_radps = Some(w);
                    AttitudeSetpoint { body_rate_radps: w, thrust_n, ..self.setpoint }
                }
            };
            let applied = self.command_setpoint(setpoint);
            if applied {
                self.inner_command = command;
            }
            return applied;
        }
        self.inner_command = command;
        if let InnerLoop::ArduPilot(l) = &mut self.inner {
            l.set_command(&command);
        }
        if let InnerCommand::Attitude { attitude, .. } = command {
            self.setpoint.attitude = attitude;
        }
        true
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
    ///
    /// On a PX4 or ArduPilot stack the setpoint goes through the stack's attitude path: its
    /// attitude, its rates as feed-forward, its thrust in newtons (the stack's normalisation
    /// inverted exactly, as a well-tuned hover thrust would).
    pub fn command(&mut self, setpoint: AttitudeSetpoint) -> bool {
        if !matches!(self.inner, InnerLoop::Quadform) && setpoint.is_valid() {
            self.setpoint = setpoint;
            let command = InnerCommand::Attitude {
                attitude: setpoint.attitude,
                feedforward: Feedforward::BodyRates(setpoint.body_rate_radps),
                thrust: Collective::Newtons(setpoint.thrust_n),
            };
            return self.command_inner(command);
        }
        self.quadform_rates_radps = None;
        self.command_setpoint(setpoint)
    }

    fn command_setpoint(&mut self, setpoint: AttitudeSetpoint) -> bool {
        if setpoint.is_valid() {
            self.setpoint = setpoint;
            true
        } else {
            false
        }
    }

    /// Advance the vehicle by `dt_s`.
    pub fn step(&mut self, dt_s: f64) {
        let (torque_cmd, thrust_cmd) = if matches!(self.inner, InnerLoop::Quadform) {
            if let Some(w) = self.quadform_rates_radps {
                self.setpoint.attitude =
                    crate::autopilot::offboard::integrate_body_rate(&self.setpoint.attitude, &w, dt_s);
            }
            if self.since_law_s >= 1.0 / ATTITUDE_LAW_RATE_HZ - 1e-9 {
                let (torque, err) = self.law.torque(&self.state, &self.setpoint, &self.body_accel_ff_radps2);
                self.torque_cmd = torque;
                self.attitude_error = err;
                self.since_law_s = 0.0;
            }
            self.since_law_s += dt_s;
            (self.torque_cmd, self.setpoint.thrust_n.clamp(0.0, self.profile.thrust_max_n))
        } else {
            self.step_stack(dt_s)
        };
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

    /// The PX4 or ArduPilot inner loop's torque and thrust for this step (NaN-free, limited).
    fn step_stack(&mut self, dt_s: f64) -> (Vector3<f64>, f64) {
        let (torque, thrust) = self.inner.step(dt_s, &self.state, self.on_ground, &self.inner_command);
        let torque = crate::mixer::saturate(&torque, &self.profile.torque_max_nm, self.profile.torque_saturation);
        let thrust = if thrust.is_finite() { thrust.clamp(0.0, self.profile.thrust_max_n) } else { 0.0 };
        if let InnerCommand::Attitude { attitude, .. } = self.inner_command {
            let (eta, z3, _) = crate::attitude::error_quaternion(&self.state.attitude, &attitude);
            self.attitude_error = AttitudeError { eta, z3, z4: Vector3::zeros(), lyapunov: 2.0 * (1.0 - eta) };
        }
        (torque, thrust)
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
