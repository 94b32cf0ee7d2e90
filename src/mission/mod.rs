//! Missions: the TOML file a user writes, checked, and turned into what a run needs.
//!
//! [`Mission::load`] reads a file, [`Mission::parse`] a text. Both refuse a mission that
//! cannot be flown with `file:line:column`, the problem and a hint, before anything moves.
//! The format reference, with examples, is docs/missions.md.

mod disturbances;
mod error;
mod exact;
mod file;
mod formation;
pub mod limits;
pub mod shapes;
pub mod sweep;
pub mod timeline;

use std::path::Path;

use nalgebra::Vector3;
use quadform_sim::frame::STANDARD_GRAVITY_MPS2;
use quadform_sim::{Airframe, AttitudeGains, FlightStack, Ground, Profile, RigidBodyState, SensorNoise, WindConfig};

pub use error::{Locator, MissionError};
use file::{MissionFile, Vec3, S};
pub use formation::{nearest_slots, SlotAssign};
pub use limits::Limits;
pub use timeline::Timeline;

use crate::control::estimator::{FilterConfig, DEFAULT_ACCEL_UNCERTAINTY_MPS2};
use crate::control::saturation::TILT_MARGIN_RAD;
use crate::control::tick::VehicleModel;
use crate::control::{
    CentreFeedforward, FormationFrame, FormationSpec, Offset, PositionGains, SetpointMode, ThrustLimits, Topology,
};
use crate::trajectory::Trajectory;

/// Where the feedback's turn is bounded (`[control] feedback_turn_bound`, docs/saturation.md
/// §7): a torque-limited vehicle's feedback turns its thrust no further from the formation's
/// nominal than its attitude can take back within the position loop's delay margin. Nothing
/// changes for a vehicle without a torque limit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FeedbackTurnBound {
    /// On sparse topologies only (the default): the complete graph's missions fly as they did.
    Sparse,
    /// On every topology: form-ups from random starts on the complete graph fall into the
    /// same limit cycle (docs/separation.md, "The feedback's turn bounded on the complete graph").
    Always,
    /// Nowhere.
    Off,
}

/// One vehicle of a mission.
#[derive(Clone, Debug, PartialEq)]
pub struct MissionVehicle {
    /// Its id in the mission: what `leader`, `edges` and the reports name it by. On a mission
    /// that fits one MAVLink network it is also its MAVLink system id.
    pub id: u32,
    /// The MAVLink network it is on (0: the first; docs/missions.md, "Networks").
    pub network: u16,
    /// Its MAVLink system id on that network (1–255).
    pub system_id: u8,
    /// Where and how it starts.
    pub initial_state: RigidBodyState,
    /// Its slot: offset from the formation centre, m (NED; at t = 0 for a turning frame).
    pub offset_m: Vector3<f64>,
    /// Its slot in the formation frame (x forward, y right), m: what a turning frame turns.
    pub slot_m: Vector3<f64>,
}

/// A validated mission.
#[derive(Clone, Debug, PartialEq)]
pub struct Mission {
    /// Name, for reports.
    pub name: String,
    /// Free text.
    pub description: String,
    /// How long to fly, s.
    pub duration_s: f64,
    /// Position-control rate, Hz.
    pub control_rate_hz: f64,
    /// Physics step, s.
    pub physics_dt_s: f64,
    /// Output sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Mass properties, shared by every vehicle.
    pub airframe: Airframe,
    /// Vehicle limits.
    pub profile: Profile,
    /// Position-law gains.
    pub position_gains: PositionGains,
    /// Onboard attitude-law gains.
    pub attitude_gains: AttitudeGains,
    /// Heading every vehicle holds, rad.
    pub yaw_rad: f64,
    /// Ground plane, if any.
    pub ground: Option<Ground>,
    /// Index of the leader in `vehicles`.
    pub leader: usize,
    /// The vehicles, by index (ids 1..=N in order).
    pub vehicles: Vec<MissionVehicle>,
    /// Who hears whom.
    pub topology: Topology,
    /// How the slots turn (fixed, or with the leader's direction of travel).
    pub formation_frame: FormationFrame,
    /// The leader's trajectory.
    pub trajectory: Trajectory,
    /// How followers feed their centre's acceleration forward.
    pub centre_feedforward: CentreFeedforward,
    /// `[control] setpoint`: attitude (the autopilot's attitude loop runs) or body rates (the
    /// commander closes the attitude loop), see `control::inner_loop`.
    pub setpoint_mode: SetpointMode,
    /// `[control] ki`: integral action on the position error, 1/s³ (0: none, the paper's law).
    pub integral_gain: f64,
    /// `[control] feedback_turn_bound`: where a torque-limited vehicle's feedback is bounded
    /// to the turn its attitude can take back within the position loop's delay margin.
    pub feedback_turn_bound: FeedbackTurnBound,
    /// `[control] setpoint_lead_s`: each attitude setpoint `quadform fly` (and `agent`) sends
    /// is led this far along its feed-forward body rates (`control::attitude_reference::led`),
    /// s; 0 (default): as computed. Lockstep flies the tick's own setpoints.
    pub setpoint_lead_s: f64,
    /// `[control] telemetry_*`: the commander's telemetry filter (`control::estimator`), off
    /// unless the noise of the vehicles' reports is given.
    pub telemetry_filter: Option<FilterConfig>,
    /// The `[[phase]]` timeline (shape changes in flight, hold, land) and the minimum
    /// separation; empty for a mission that flies one shape.
    pub timeline: Timeline,
    /// `[limits]`: separation, speed, tilt and the geofence (none set: no limits).
    pub limits: Limits,
    /// `[world]`: the wind every vehicle flies through (calm by default).
    pub wind: WindConfig,
    /// `[sensors]`: the noise on what every vehicle reports (exact by default).
    pub sensor_noise: SensorNoise,
    /// `[vehicles] autopilot`: the flight stack every simulated vehicle runs (quadform by default).
    pub autopilot: FlightStack,
    /// `[vehicles] assign`: how the followers were given their slots from where they start.
    pub assign: SlotAssign,
    /// `[sweep]`: the ranges `quadform sweep` draws its runs from (nothing said by default).
    pub sweep: sweep::SweepConfig,
}

impl Mission {
    /// Read and validate a mission file.
    pub fn load(path: &Path) -> Result<Self, MissionError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| MissionError {
            path: shown.clone(),
            line: 0,
            column: 0,
            message: format!("cannot read the mission file: {e}"),
            hint: Some("check the path; example missions are in mission/".into()),
        })?;
        Self::parse(&text, &shown)
    }

    /// Parse and validate a mission text; `path` is only used in messages.
    pub fn parse(text: &str, path: &str) -> Result<Self, MissionError> {
        let loc = Locator { path, source: text };
        let file: MissionFile = toml::from_str(text).map_err(|e| {
            let span = e.span().unwrap_or(0..0);
            let mut message = e.message().trim().to_string();
            if message == "duplicate key" {
                // toml does not say which: the span holds the key (or the table's name).
                if let Some(key) = text.get(span.clone()).map(str::trim).filter(|k| !k.is_empty()) {
                    message = format!("duplicate key `{key}`");
                }
            }
            let hint = if message.starts_with("duplicate key") {
                Some("each key, and each [table], may appear only once; remove or merge the second".to_string())
            } else if message.contains("unknown field") {
                Some(
                    "keys carry their unit (duration_s, rate_hz, position_m); see docs/missions.md for every key"
                        .to_string(),
                )
            } else if message.contains("missing field") {
                Some("see docs/missions.md for the keys each section needs".to_string())
            } else if message.starts_with("invalid type") || message.starts_with("invalid length") {
                Some("numbers are written bare (the unit is in the key: duration_s = 2.0), vectors as [x, y, z], ids as whole numbers, names in quotes; see docs/missions.md".to_string())
            } else {
                Some("this is not valid mission TOML; see docs/missions.md".to_string())
            };
            loc.error(span, message, hint)
        })?;
        validate(file, &loc)
    }

    /// Number of vehicles.
    pub fn vehicle_count(&self) -> usize {
        self.vehicles.len()
    }

    /// How many MAVLink networks the vehicles are on (the largest network number + 1).
    pub fn network_count(&self) -> usize {
        self.vehicles.iter().map(|v| usize::from(v.network) + 1).max().unwrap_or(1)
    }

    /// True when every vehicle is on network 0 (every mission of at most 255 vehicles unless it
    /// says otherwise): its system ids are its ids, and the outputs keep their one-network
    /// columns.
    pub fn fits_one_network(&self) -> bool {
        self.vehicles.iter().all(|v| v.network == 0)
    }

    /// Why `fly`, `sim`, `agent` and the in-process commander cannot fly this mission, if they
    /// cannot: its vehicles are on more than one MAVLink network (only lockstep flies them).
    pub fn multi_network_problem(&self) -> Option<String> {
        (!self.fits_one_network()).then(|| {
            format!(
                "its {} vehicles are on {} MAVLink networks: `quadform fly` and `sim` take that, but this command does not yet (agents and in-process links are on network 0 only); run it in lockstep with `quadform simulate` or fly it with `quadform fly` (docs/missions.md, \"Networks\")",
                self.vehicle_count(),
                self.network_count()
            )
        })
    }

    /// Physics steps per control tick.
    pub fn steps_per_tick(&self) -> usize {
        (1.0 / (self.control_rate_hz * self.physics_dt_s)).round() as usize
    }

    /// Why this mission cannot be flown on its autopilot as it stands, if it cannot: body-rate
    /// setpoints on ArduCopter are not supported (the commander's attitude loop over
    /// ArduCopter's rate input diverged in lockstep; docs/autopilots.md).
    pub fn stack_problem(&self) -> Option<String> {
        (self.autopilot == quadform_sim::FlightStack::ArduPilot && self.setpoint_mode == SetpointMode::BodyRate).then(|| {
            "setpoint = \"body_rate\" is not supported on ardupilot vehicles (the commander's attitude loop over ArduCopter's rate input diverged in lockstep); use setpoint = \"attitude\", see docs/autopilots.md".to_string()
        })
    }

    /// The commander's model of this mission's autopilot's attitude loop (its default
    /// parameters; `fly` reads the vehicles' own).
    pub fn inner_loop_model(&self) -> crate::control::InnerLoopModel {
        crate::control::InnerLoopModel::for_stack(self.autopilot)
    }

    /// The formation (leader, offsets, topology) the control core flies.
    pub fn formation_spec(&self) -> FormationSpec {
        FormationSpec {
            leader: self.leader,
            offsets: self
                .vehicles
                .iter()
                .map(|v| match self.formation_frame {
                    FormationFrame::Fixed => Offset::fixed(v.offset_m),
                    FormationFrame::Velocity { .. } => Offset::fixed(v.slot_m),
                })
                .collect(),
            topology: self.topology.clone(),
            centre_feedforward: self.centre_feedforward,
            frame: self.formation_frame,
            fence: self.limits.fence,
        }
    }

    /// The per-vehicle constants the control core needs.
    /// The least angular acceleration a vehicle of this mission can give itself about its roll
    /// and pitch axes, rad/s² (torque limit over inertia); `None` for the ideal profile or an
    /// unlimited torque.
    pub fn angular_accel_max_radps2(&self) -> Option<f64> {
        if self.profile.is_ideal() {
            return None;
        }
        let (t, j) = (self.profile.torque_max_nm, self.airframe.inertia_kgm2);
        let alpha = (t.x / j.x).min(t.y / j.y);
        (alpha.is_finite() && alpha > 0.0).then_some(alpha)
    }

    pub fn vehicle_models(&self) -> Vec<VehicleModel> {
        let limits = if self.profile.is_ideal() {
            ThrustLimits::unlimited(self.airframe.gravity_mps2)
        } else {
            ThrustLimits::new(
                self.profile.thrust_max_n,
                self.airframe.mass_kg,
                self.limits.max_tilt_rad.map_or(self.profile.tilt_max_rad, |t| t.min(self.profile.tilt_max_rad))
                    - TILT_MARGIN_RAD,
                self.airframe.gravity_mps2,
            )
        };
        vec![VehicleModel { mass_kg: self.airframe.mass_kg, limits }; self.vehicles.len()]
    }
}

/// A string key that names one of `words`: its value, `default` when the key is absent, and an
/// unknown word refused at its place (`unknown WHAT "word"`, with `hint`).
fn keyword<T: Copy>(
    loc: &Locator,
    v: Option<&S<String>>,
    what: &str,
    default: T,
    words: &[(&str, T)],
    hint: &str,
) -> Result<T, MissionError> {
    let Some(v) = v else { return Ok(default) };
    let word = v.get_ref().as_str();
    words
        .iter()
        .find(|(w, _)| *w == word)
        .map(|&(_, t)| t)
        .ok_or_else(|| loc.error(v.span(), format!("unknown {what} \"{word}\""), Some(hint.to_string())))
}

fn finite(loc: &Locator, v: &S<f64>, what: &str) -> Result<f64, MissionError> {
    let x = *v.get_ref();
    if x.is_finite() {
        Ok(x)
    } else {
        Err(loc.error(
            v.span(),
            format!("{what} must be a finite number, not {x}"),
            Some("nan and inf are not allowed in a mission".to_string()),
        ))
    }
}

fn positive(loc: &Locator, v: &S<f64>, what: &str, hint: &str) -> Result<f64, MissionError> {
    let x = finite(loc, v, what)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(loc.error(v.span(), format!("{what} must be positive, got {x}"), Some(hint.to_string())))
    }
}

fn non_negative(loc: &Locator, v: &S<f64>, what: &str) -> Result<f64, MissionError> {
    let x = finite(loc, v, what)?;
    if x >= 0.0 {
        Ok(x)
    } else {
        Err(loc.error(
            v.span(),
            format!("{what} cannot be negative, got {x}"),
            Some("a time in seconds from the start of the mission".to_string()),
        ))
    }
}

fn vector(loc: &Locator, v: &S<Vec3>, what: &str) -> Result<Vector3<f64>, MissionError> {
    let a = v.get_ref();
    if a.iter().all(|x| x.is_finite()) {
        Ok(Vector3::new(a[0], a[1], a[2]))
    } else {
        Err(loc.error(
            v.span(),
            format!("{what} must hold three finite numbers, got {a:?}"),
            Some("nan and inf are not allowed in a mission".to_string()),
        ))
    }
}

fn validate(f: MissionFile, loc: &Locator) -> Result<Mission, MissionError> {
    // [mission]
    let m = &f.mission;
    let duration_s = positive(loc, &m.duration_s, "duration_s", "how long the mission runs, in seconds")?;
    let control_rate_hz = match &m.control_rate_hz {
        Some(v) => positive(loc, v, "control_rate_hz", "the position-control rate, e.g. 50 or 1000")?,
        None => 50.0,
    };
    let physics_dt_s = match &m.physics_dt_s {
        Some(v) => positive(loc, v, "physics_dt_s", "the physics step, normally 0.001 s")?,
        None => 0.001,
    };
    let sample_rate_hz = match &m.sample_rate_hz {
        Some(v) => positive(loc, v, "sample_rate_hz", "how often trajectory.csv gets a row per vehicle, e.g. 100")?,
        None => 100.0,
    };
    // Checked with the defaults too: at the control rate, or at the physics step when only it is set.
    let ratio = 1.0 / (control_rate_hz * physics_dt_s);
    if let Some(v) = m.control_rate_hz.as_ref().or(m.physics_dt_s.as_ref()) {
        if ratio < 0.999_999 {
            return Err(loc.error(v.span(), format!("the control period 1/{control_rate_hz} s is shorter than the physics step {physics_dt_s} s: it must be a whole number of physics steps"), Some("physics_dt_s = 0.001 with a control rate that divides 1000 Hz (1000, 500, 250, 100, 50 Hz …)".to_string())));
        }
        if (ratio - ratio.round()).abs() > 1e-6 {
            return Err(loc.error(v.span(), format!("the control period 1/{control_rate_hz} s is not a whole number of physics steps of {physics_dt_s} s"), Some("use a control rate that divides the physics rate (1000 Hz physics: 1000, 500, 250, 100, 50 Hz …)".to_string())));
        }
    }

    // [airframe]
    let a = &f.airframe;
    let mass_kg = positive(loc, &a.mass_kg, "mass_kg", "the vehicle's mass in kilograms")?;
    let inertia = vector(loc, &a.inertia_kgm2, "inertia_kgm2")?;
    if inertia.iter().any(|&j| j <= 0.0) {
        return Err(loc.error(
            a.inertia_kgm2.span(),
            "every principal inertia must be positive",
            Some("inertia_kgm2 = [Jx, Jy, Jz] in kg·m², e.g. [0.2, 0.2, 0.04]".to_string()),
        ));
    }
    let gravity_mps2 = match &a.gravity_mps2 {
        Some(v) => positive(loc, v, "gravity_mps2", "gravity along +z (NED), normally 9.80665")?,
        None => STANDARD_GRAVITY_MPS2,
    };
    let airframe = Airframe { mass_kg, inertia_kgm2: inertia, gravity_mps2 };

    // [profile]
    let profile = match &f.profile {
        None => Profile::ideal(),
        Some(p) => profile(loc, p, &airframe)?,
    };

    // [control]
    let c = &f.control;
    let gain_hint = "backstepping gains must be positive; the paper uses k1 = k2 = 10";
    let k1 = positive(loc, &c.k1, "k1", gain_hint)?;
    let k2 = positive(loc, &c.k2, "k2", gain_hint)?;
    let k3 = positive(loc, &c.k3, "k3", "attitude gain k3, 1/s; 40 is a good start")?;
    let k4 = positive(loc, &c.k4, "k4", "rate-damping gain k4, N·m·s; 16 is a good start for the paper's inertia")?;
    let yaw_rad = match &c.yaw_deg {
        Some(v) => finite(loc, v, "yaw_deg")?.to_radians(),
        None => 0.0,
    };
    // The laws are run by sampled controllers: a gain whose time constant is shorter than the
    // sample period makes the loop ring or diverge. Refuse it before anything flies.
    let law_dt_s = 1.0 / quadform_sim::vehicle::ATTITUDE_LAW_RATE_HZ;
    let j_min = inertia.min();
    if k4 * law_dt_s / j_min >= 1.5 {
        return Err(loc.error(
            c.k4.span(),
            format!("k4 = {k4} is too stiff for the attitude law's {} Hz rate with the smallest inertia {j_min} kg·m² (k4·Δt/J = {:.2})", quadform_sim::vehicle::ATTITUDE_LAW_RATE_HZ, k4 * law_dt_s / j_min),
            Some(format!("use k4 below {:.1}; the rate error decays at k4/J per second, which must stay well below the loop rate", 1.5 * j_min / law_dt_s)),
        ));
    }
    if 0.5 * k3 * law_dt_s >= 1.0 {
        return Err(loc.error(
            c.k3.span(),
            format!("k3 = {k3} is too stiff for the attitude law's rate"),
            Some(format!("use k3 below {:.0}", 2.0 / law_dt_s)),
        ));
    }
    if (k1 + k2) / control_rate_hz >= 1.0 {
        return Err(loc.error(
            c.k2.span(),
            format!("k1 + k2 = {} is too stiff for a {control_rate_hz} Hz control rate", k1 + k2),
            Some("raise control_rate_hz or lower the gains so that (k1 + k2) / control_rate_hz < 1".to_string()),
        ));
    }
    let approach = match &c.approach_accel_mps2 {
        Some(v) => positive(
            loc,
            v,
            "approach_accel_mps2",
            "the braking acceleration of the approach shaping, m/s²; leave it out for the paper's linear law",
        )?,
        None => f64::INFINITY,
    };

    let feedback_turn_bound = keyword(
        loc,
        c.feedback_turn_bound.as_ref(),
        "feedback_turn_bound",
        FeedbackTurnBound::Sparse,
        &[
            ("sparse", FeedbackTurnBound::Sparse),
            ("always", FeedbackTurnBound::Always),
            ("off", FeedbackTurnBound::Off),
        ],
        "use \"sparse\" (default), \"always\" or \"off\"; see docs/saturation.md §7",
    )?;

    let centre_feedforward = keyword(
        loc,
        c.centre_feedforward.as_ref(),
        "centre_feedforward",
        CentreFeedforward::Solved,
        &[
            ("solved", CentreFeedforward::Solved),
            ("previous-tick", CentreFeedforward::PreviousTick),
            ("leader", CentreFeedforward::Leader),
            ("none", CentreFeedforward::None),
        ],
        "use \"solved\" (default), \"leader\", \"previous-tick\" or \"none\"; see docs/equations.md",
    )?;

    let setpoint_mode = keyword(
        loc,
        c.setpoint.as_ref(),
        "setpoint",
        SetpointMode::Attitude,
        &[("attitude", SetpointMode::Attitude), ("body_rate", SetpointMode::BodyRate)],
        "use \"attitude\" (default: the autopilot's attitude loop) or \"body_rate\" (the commander closes it); see docs/autopilots.md",
    )?;

    let integral_gain = match &c.ki {
        None => 0.0,
        Some(v) => {
            let ki = *v.get_ref();
            if !(ki.is_finite() && (0.0..=(k1 * k2).max(1.0) * (k1 + k2)).contains(&ki)) {
                return Err(loc.error(
                    v.span(),
                    format!("ki = {ki} is not an integral gain this law can carry"),
                    Some(format!(
                        "use 0 (none) up to k1·k2·(k1+k2) = {:.0}, in 1/s³; about a tenth of (1 + k1·k2)·k1 is usual; see docs/equations.md",
                        (k1 * k2).max(1.0) * (k1 + k2)
                    )),
                ));
            }
            ki
        }
    };

    let setpoint_lead_s = match &c.setpoint_lead_s {
        None => 0.0,
        Some(v) => {
            let lead = *v.get_ref();
            let period_s = 1.0 / control_rate_hz;
            if !(lead.is_finite() && (0.0..=period_s).contains(&lead)) {
                return Err(loc.error(
                    v.span(),
                    format!("setpoint_lead_s = {lead} is not a lead within one control period"),
                    Some(format!(
                        "use 0 (none) up to the control period, {period_s} s: about the mean age of the setpoint a vehicle flies behind the newest sent, over a lossy link; see docs/separation.md"
                    )),
                ));
            }
            lead
        }
    };

    let telemetry_filter = telemetry_filter(loc, c)?;

    // [ground]
    let ground = match &f.ground {
        Some(g) => Some(Ground { z_m: finite(loc, &g.z_m, "z_m")? }),
        None => None,
    };

    // [leader_trajectory]
    let mut trajectory = trajectory(loc, &f.leader_trajectory)?;

    // [[vehicle]] or [vehicles], and [formation]
    let context = formation::Context { trajectory: &trajectory, ground, yaw_rad, duration_s, control_rate_hz };
    let formation::Formation { leader, vehicles, topology, frame: formation_frame, assign } =
        formation::formation(&f, loc, &context)?;
    if let Trajectory::External { position_m } = &mut trajectory {
        // Where the external leader starts: what lockstep holds, and the checks see.
        *position_m = vehicles[leader].initial_state.position_m;
    }
    let timeline = timeline::timeline(
        loc,
        &f.formation,
        &f.phases,
        f.limits.as_ref().and_then(|l| l.get_ref().min_separation_m.as_ref()),
        &timeline::Context {
            leader,
            offsets: vehicles.iter().map(|v| v.offset_m).collect(),
            yaw_rad,
            duration_s,
            trajectory_end_s: trajectory.end_s(),
            trajectory_kind: f.leader_trajectory.get_ref().kind.get_ref().clone(),
        },
    )?;

    // [limits]
    let flight = limits::Flight {
        trajectory: &trajectory,
        vehicles: &vehicles,
        leader,
        frame: formation_frame,
        duration_s,
        control_rate_hz,
        profile_tilt_rad: profile.tilt_max_rad,
    };
    let limits = limits::limits(loc, f.limits.as_ref(), &flight)?;

    // [world], [sensors]
    let wind = disturbances::world(loc, f.world.as_ref(), &profile)?;
    let sensor_noise = disturbances::sensors(loc, f.sensors.as_ref())?;
    let autopilot = formation::autopilot(&f, loc)?;
    let sweep = sweep::sweep(loc, f.sweep.as_ref(), duration_s, profile.drag_coefficient_nspm)?;

    Ok(Mission {
        name: f.mission.name.clone(),
        description: f.mission.description.clone().unwrap_or_default(),
        duration_s,
        control_rate_hz,
        physics_dt_s,
        sample_rate_hz,
        airframe,
        profile,
        position_gains: PositionGains { k1, k2, approach_accel_mps2: approach },
        attitude_gains: AttitudeGains { k3, k4 },
        yaw_rad,
        ground,
        leader,
        vehicles,
        topology,
        formation_frame,
        trajectory,
        centre_feedforward,
        setpoint_mode,
        integral_gain,
        feedback_turn_bound,
        setpoint_lead_s,
        telemetry_filter,
        timeline,
        limits,
        wind,
        sensor_noise,
        autopilot,
        assign,
        sweep,
    })
}

/// The telemetry filter's keys: both noises, or none; the acceleration uncertainty defaults to
/// [`DEFAULT_ACCEL_UNCERTAINTY_MPS2`].
fn telemetry_filter(loc: &Locator, c: &file::ControlSection) -> Result<Option<FilterConfig>, MissionError> {
    let hint = "the standard deviation of the vehicles' reports, e.g. telemetry_position_noise_m = 0.02 and \
                telemetry_velocity_noise_mps = 0.05; see docs/saturation.md";
    let (p, v) = match (&c.telemetry_position_noise_m, &c.telemetry_velocity_noise_mps) {
        (None, None) => {
            if let Some(a) = &c.telemetry_accel_uncertainty_mps2 {
                return Err(loc.error(
                    a.span(),
                    "telemetry_accel_uncertainty_mps2 without the telemetry filter's noises".to_string(),
                    Some(format!("add {hint}")),
                ));
            }
            return Ok(None);
        }
        (Some(p), Some(v)) => (p, v),
        (Some(one), None) | (None, Some(one)) => {
            return Err(loc.error(
                one.span(),
                "the telemetry filter needs both telemetry_position_noise_m and telemetry_velocity_noise_mps"
                    .to_string(),
                Some(hint.to_string()),
            ))
        }
    };
    let config = FilterConfig {
        position_noise_m: positive(loc, p, "telemetry_position_noise_m", hint)?,
        velocity_noise_mps: positive(loc, v, "telemetry_velocity_noise_mps", hint)?,
        accel_uncertainty_mps2: match &c.telemetry_accel_uncertainty_mps2 {
            Some(a) => positive(
                loc,
                a,
                "telemetry_accel_uncertainty_mps2",
                "how far a vehicle's acceleration strays from the commanded one, m/s², e.g. 2",
            )?,
            None => DEFAULT_ACCEL_UNCERTAINTY_MPS2,
        },
    };
    Ok(Some(config))
}

fn profile(loc: &Locator, p: &S<file::ProfileSection>, airframe: &Airframe) -> Result<Profile, MissionError> {
    let s = p.get_ref();
    match s.kind.get_ref().as_str() {
        "ideal" => {
            let extra = [
                s.thrust_to_weight.is_some(),
                s.torque_max_nm.is_some(),
                s.body_rate_max_dps.is_some(),
                s.motor_time_constant_s.is_some(),
                s.drag_coefficient_nspm.is_some(),
                s.tilt_max_deg.is_some(),
                s.torque_saturation.is_some(),
            ];
            if extra.iter().any(|&e| e) {
                return Err(loc.error(
                    s.kind.span(),
                    "the ideal profile takes no limits",
                    Some("use kind = \"realistic\" to set limits, or remove them".to_string()),
                ));
            }
            Ok(Profile::ideal())
        }
        "realistic" => {
            let Some(t2w) = &s.thrust_to_weight else {
                return Err(loc.error(
                    p.span(),
                    "a realistic profile needs thrust_to_weight",
                    Some("e.g. thrust_to_weight = 2.5".to_string()),
                ));
            };
            let t2w_v =
                positive(loc, t2w, "thrust_to_weight", "the largest collective thrust over the weight, e.g. 2.5")?;
            if t2w_v <= 1.0 {
                return Err(loc.error(
                    t2w.span(),
                    format!("thrust_to_weight = {t2w_v} cannot lift the vehicle"),
                    Some("it must be above 1; 2 to 4 is usual".to_string()),
                ));
            }
            let mut prof = Profile::realistic(airframe, t2w_v);
            if let Some(v) = &s.torque_max_nm {
                prof.torque_max_nm = vector(loc, v, "torque_max_nm")?;
                if prof.torque_max_nm.iter().any(|&x| x <= 0.0) {
                    return Err(loc.error(
                        v.span(),
                        "torque limits must be positive",
                        Some("torque_max_nm = [roll, pitch, yaw] in N·m; leave it out for the default".to_string()),
                    ));
                }
            }
            if let Some(v) = &s.body_rate_max_dps {
                let r = vector(loc, v, "body_rate_max_dps")?;
                if r.iter().any(|&x| x <= 0.0) {
                    return Err(loc.error(
                        v.span(),
                        "body-rate limits must be positive",
                        Some("body_rate_max_dps = [roll, pitch, yaw] in °/s, e.g. [720, 720, 200]".to_string()),
                    ));
                }
                prof.body_rate_max_radps = r.map(f64::to_radians);
            }
            if let Some(v) = &s.motor_time_constant_s {
                let x = finite(loc, v, "motor_time_constant_s")?;
                if x < 0.0 {
                    return Err(loc.error(
                        v.span(),
                        "motor_time_constant_s cannot be negative",
                        Some("0 means the motors follow at once".to_string()),
                    ));
                }
                prof.motor_time_constant_s = x;
            }
            if let Some(v) = &s.drag_coefficient_nspm {
                let x = finite(loc, v, "drag_coefficient_nspm")?;
                if x < 0.0 {
                    return Err(loc.error(
                        v.span(),
                        "drag_coefficient_nspm cannot be negative",
                        Some("drag force = −coefficient × velocity; 0 means no drag".to_string()),
                    ));
                }
                prof.drag_coefficient_nspm = x;
            }
            if let Some(v) = &s.tilt_max_deg {
                let x = positive(loc, v, "tilt_max_deg", "the largest tilt, degrees")?;
                if x >= 90.0 {
                    return Err(loc.error(
                        v.span(),
                        format!("tilt_max_deg = {x} would let the vehicle lose lift"),
                        Some("use a tilt below 90°, typically 35–60°".to_string()),
                    ));
                }
                prof.tilt_max_rad = x.to_radians();
            }
            use quadform_sim::profile::TorqueSaturation;
            prof.torque_saturation = keyword(
                loc,
                s.torque_saturation.as_ref(),
                "torque_saturation",
                TorqueSaturation::PerAxis,
                &[("axis", TorqueSaturation::PerAxis), ("mixer", TorqueSaturation::Mixer)],
                "use \"axis\" (each axis clipped alone, the default) or \"mixer\" (roll and pitch scaled \
                 together, as PX4's and ArduPilot's mixers do)",
            )?;
            Ok(prof)
        }
        other => Err(loc.error(
            s.kind.span(),
            format!("unknown profile kind \"{other}\""),
            Some("use \"ideal\" or \"realistic\"".to_string()),
        )),
    }
}

mod leader_trajectory;

fn trajectory(loc: &Locator, t: &S<file::TrajectorySection>) -> Result<Trajectory, MissionError> {
    leader_trajectory::trajectory(loc, t)
}

#[cfg(test)]
mod tests;
