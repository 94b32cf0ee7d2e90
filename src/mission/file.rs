//! The mission file's schema, exactly as it is written in TOML.
//!
//! These structs only describe the text: unknown keys are refused, and every value that is
//! checked later keeps its place in the file (`Spanned`) so that [`super::validate`] can say
//! `file:line:column`. Units are in the key names.

use serde::Deserialize;
use toml::Spanned;

pub type S<T> = Spanned<T>;
/// A vector of exactly three components (`toml` alone would drop a fourth).
pub type Vec3 = super::exact::Exact<f64, 3>;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionFile {
    pub mission: MissionSection,
    pub airframe: AirframeSection,
    #[serde(default)]
    pub profile: Option<S<ProfileSection>>,
    pub control: ControlSection,
    pub formation: FormationSection,
    pub leader_trajectory: S<TrajectorySection>,
    pub ground: Option<GroundSection>,
    #[serde(rename = "vehicle", default)]
    pub vehicles: Vec<S<VehicleSection>>,
    /// The compact form: `count` vehicles instead of one `[[vehicle]]` table each.
    #[serde(rename = "vehicles", default)]
    pub vehicle_block: Option<S<VehiclesSection>>,
    /// The timeline: shape changes, holds and the landing, in order (see `timeline.rs`).
    #[serde(rename = "phase", default)]
    pub phases: Vec<S<PhaseSection>>,
    /// Hard limits and the geofence (`limits.rs`).
    #[serde(default)]
    pub limits: Option<S<super::limits::LimitsSection>>,
    /// The wind (`disturbances.rs`).
    #[serde(default)]
    pub world: Option<S<super::disturbances::WorldSection>>,
    /// Sensor noise (`disturbances.rs`).
    #[serde(default)]
    pub sensors: Option<S<super::disturbances::SensorsSection>>,
    /// The ranges of `quadform sweep` (`sweep.rs`).
    #[serde(default)]
    pub sweep: Option<S<super::sweep::SweepSection>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionSection {
    pub name: String,
    #[serde(default)]
    pub description: Option<String>,
    pub duration_s: S<f64>,
    #[serde(default)]
    pub control_rate_hz: Option<S<f64>>,
    #[serde(default)]
    pub physics_dt_s: Option<S<f64>>,
    #[serde(default)]
    pub sample_rate_hz: Option<S<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AirframeSection {
    pub mass_kg: S<f64>,
    pub inertia_kgm2: S<Vec3>,
    #[serde(default)]
    pub gravity_mps2: Option<S<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProfileSection {
    pub kind: S<String>,
    pub thrust_to_weight: Option<S<f64>>,
    pub torque_max_nm: Option<S<Vec3>>,
    pub body_rate_max_dps: Option<S<Vec3>>,
    pub motor_time_constant_s: Option<S<f64>>,
    pub drag_coefficient_nspm: Option<S<f64>>,
    pub tilt_max_deg: Option<S<f64>>,
    #[serde(default)]
    pub torque_saturation: Option<S<String>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlSection {
    pub k1: S<f64>,
    pub k2: S<f64>,
    pub k3: S<f64>,
    pub k4: S<f64>,
    #[serde(default)]
    pub yaw_deg: Option<S<f64>>,
    #[serde(default)]
    pub approach_accel_mps2: Option<S<f64>>,
    #[serde(default)]
    pub centre_feedforward: Option<S<String>>,
    #[serde(default)]
    pub setpoint: Option<S<String>>,
    #[serde(default)]
    pub ki: Option<S<f64>>,
    #[serde(default)]
    pub setpoint_lead_s: Option<S<f64>>,
    #[serde(default)]
    pub feedback_turn_bound: Option<S<String>>,
    #[serde(default)]
    pub telemetry_position_noise_m: Option<S<f64>>,
    #[serde(default)]
    pub telemetry_velocity_noise_mps: Option<S<f64>>,
    #[serde(default)]
    pub telemetry_accel_uncertainty_mps2: Option<S<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FormationSection {
    pub leader: S<i64>,
    pub topology: S<String>,
    #[serde(default, deserialize_with = "super::exact::pairs")]
    pub edges: Option<S<Vec<[i64; 2]>>>,
    #[serde(default)]
    pub undirected: Option<S<bool>>,
    #[serde(default)]
    pub shape: Option<S<String>>,
    #[serde(default)]
    pub spacing_m: Option<S<f64>>,
    #[serde(default)]
    pub columns: Option<S<i64>>,
    #[serde(default)]
    pub angle_deg: Option<S<f64>>,
    #[serde(default)]
    pub frame: Option<S<String>>,
    #[serde(default)]
    pub frame_min_speed_mps: Option<S<f64>>,
    /// Moved to `[limits]`: read only to refuse it with a hint.
    #[serde(default)]
    pub min_separation_m: Option<S<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectorySection {
    pub kind: S<String>,
    pub position_m: Option<S<Vec3>>,
    pub center_m: Option<S<Vec3>>,
    pub radius_m: Option<S<f64>>,
    pub angular_rate_radps: Option<S<f64>>,
    pub phase_rad: Option<S<f64>>,
    pub start_s: Option<S<f64>>,
    pub ramp_s: Option<S<f64>>,
    pub size_m: Option<S<[f64; 2]>>,
    pub period_s: Option<S<f64>>,
    pub points_m: Option<S<Vec<S<Vec3>>>>,
    pub speed_mps: Option<S<f64>>,
    pub waypoints: Option<S<Vec<S<WaypointEntry>>>>,
    pub file: Option<S<String>>,
    pub altitude_frame: Option<S<String>>,
}

/// One entry of `waypoints = [{ position_m = [...], speed_mps = ... }, …]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaypointEntry {
    pub position_m: S<Vec3>,
    pub speed_mps: Option<S<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundSection {
    pub z_m: S<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleSection {
    pub id: S<i64>,
    /// The MAVLink network it is on (0 the first); all or none of the tables give it.
    #[serde(default)]
    pub network: Option<S<i64>>,
    /// Its MAVLink system id on that network (1–255) [default: derived, docs/missions.md].
    #[serde(default)]
    pub system_id: Option<S<i64>>,
    pub position_m: Option<S<Vec3>>,
    pub velocity_mps: Option<S<Vec3>>,
    pub yaw_deg: Option<S<f64>>,
    #[serde(default)]
    pub offset_m: Option<S<Vec3>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehiclesSection {
    /// Required unless the block only names the `autopilot` of `[[vehicle]]` tables.
    #[serde(default)]
    pub count: Option<S<i64>>,
    #[serde(default)]
    pub first_id: Option<S<i64>>,
    /// How many vehicles each MAVLink network holds when quadform places them (1–255, 255).
    #[serde(default)]
    pub per_network: Option<S<i64>>,
    #[serde(default)]
    pub start: Option<S<String>>,
    #[serde(default)]
    pub start_spacing_m: Option<S<f64>>,
    #[serde(default)]
    pub assign: Option<S<String>>,
    /// The flight stack every vehicle runs: "quadform" (default), "px4" or "ardupilot".
    #[serde(default)]
    pub autopilot: Option<S<String>>,
}

impl VehiclesSection {
    /// True when the block sets nothing but `autopilot` (allowed beside `[[vehicle]]` tables).
    pub fn only_autopilot(&self) -> bool {
        self.count.is_none()
            && self.first_id.is_none()
            && self.per_network.is_none()
            && self.start.is_none()
            && self.start_spacing_m.is_none()
            && self.assign.is_none()
    }
}

/// One `[[phase]]` of the timeline.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhaseSection {
    pub at_s: Option<S<f64>>,
    pub after: Option<S<String>>,
    pub delay_s: Option<S<f64>>,
    pub formed_within_m: Option<S<f64>>,
    pub formed_for_s: Option<S<f64>>,
    pub shape: Option<S<String>>,
    pub spacing_m: Option<S<f64>>,
    pub columns: Option<S<i64>>,
    pub angle_deg: Option<S<f64>>,
    pub transition_s: Option<S<f64>>,
    pub hold: Option<S<bool>>,
    pub land: Option<S<bool>>,
}
