//! QGroundControl `.plan` files: the waypoints of a plan drawn in QGC, as local NED points.
//!
//! A `.plan` is JSON (`fileType = "Plan"`); its `mission.items[]` are `SimpleItem`s, each a
//! MAVLink mission item (`command`, `frame`, `params[0..7]` with latitude, longitude and
//! altitude in `params[4..7]`), or `ComplexItem`s (surveys, corridor and structure scans) that
//! QGC expands into simple items only when it uploads them. We read NAV_WAYPOINT (16) and
//! NAV_TAKEOFF (22) items and refuse everything else by name — a silently skipped item would be
//! a plan flown differently from the one drawn. Complex items are refused with a hint to
//! convert them in QGC first.
//!
//! Positions are converted around `mission.plannedHomePosition` with a flat-earth (local
//! tangent plane) approximation using the WGS-84 radii of curvature at home's latitude: for
//! the few hundred metres a formation flies, the error is far below a centimetre (it grows as
//! the square of the distance; points more than [`MAX_DISTANCE_M`] from home are refused).
//! Altitudes follow each item's own MAVLink frame (relative to home, or AMSL); terrain frames
//! are refused (they need terrain data). Pure: the mission layer reads the file and passes the text.

use nalgebra::Vector3;
use serde_json::Value;

/// Points further than this from home are refused: the flat-earth approximation is for a formation's extent.
pub const MAX_DISTANCE_M: f64 = 10_000.0;

/// WGS-84 semi-major axis, m.
const WGS84_A_M: f64 = 6_378_137.0;
/// WGS-84 flattening.
const WGS84_F: f64 = 1.0 / 298.257_223_563;

/// Where the mission's `z = 0` is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AltitudeFrame {
    /// At the planned home position's altitude: `z = −(altitude above home)` (the default).
    Home,
    /// At mean sea level: `z = −(altitude AMSL)`.
    Amsl,
}

/// One point of the plan, in NED metres around home.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanPoint {
    /// m, NED.
    pub position_m: Vector3<f64>,
    /// The item it came from: its index in `mission.items` (0-based).
    pub item: usize,
}

/// Why a plan cannot be flown.
#[derive(Clone, Debug, PartialEq)]
pub enum PlanError {
    /// Not JSON, with serde_json's line and column.
    Json(String),
    /// JSON, but not a QGC plan as we read it.
    Format(String),
    /// An item we do not fly.
    Item { item: usize, problem: String },
}

impl std::fmt::Display for PlanError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlanError::Json(e) => write!(f, "not valid JSON: {e}"),
            PlanError::Format(e) => write!(f, "not a QGroundControl plan: {e}"),
            PlanError::Item { item, problem } => write!(f, "mission.items[{item}]: {problem}"),
        }
    }
}

impl std::error::Error for PlanError {}

/// The NED points of a plan's waypoint and take-off items, in the plan's order.
pub fn points(text: &str, frame: AltitudeFrame) -> Result<Vec<PlanPoint>, PlanError> {
    let root: Value = serde_json::from_str(text).map_err(|e| PlanError::Json(e.to_string()))?;
    let file_type = root.get("fileType").and_then(Value::as_str);
    if file_type != Some("Plan") {
        return Err(PlanError::Format(format!("fileType must be \"Plan\", found {}", shown(root.get("fileType")))));
    }
    let mission = root.get("mission").ok_or_else(|| PlanError::Format("it has no \"mission\" object".into()))?;
    let home =
        mission.get("plannedHomePosition").and_then(Value::as_array).and_then(|a| numbers(a, 3)).ok_or_else(|| {
            PlanError::Format("mission.plannedHomePosition must be [latitude, longitude, altitude]".into())
        })?;
    let (home_lat, home_lon, home_alt) = (home[0], home[1], home[2]);
    if home_lat.abs() > 85.0 || home_lon.abs() > 180.0 {
        return Err(PlanError::Format(format!(
            "mission.plannedHomePosition {home_lat}°, {home_lon}° is not a usable latitude/longitude"
        )));
    }
    let items = mission
        .get("items")
        .and_then(Value::as_array)
        .ok_or_else(|| PlanError::Format("mission.items must be a list".into()))?;
    let tangent = Tangent::new(home_lat, home_lon);
    let mut out = Vec::new();
    for (item, v) in items.iter().enumerate() {
        let bad = |problem: String| PlanError::Item { item, problem };
        match v.get("type").and_then(Value::as_str) {
            Some("SimpleItem") => {}
            Some("ComplexItem") => {
                let what = v.get("complexItemType").and_then(Value::as_str).unwrap_or("complex");
                return Err(bad(format!(
                    "a {what} item (ComplexItem) is not read; only simple waypoints are (in QGC, \
                     convert it to waypoints, or draw the waypoints yourself)"
                )));
            }
            other => return Err(bad(format!("unknown item type {}", shown(other.map(|s| s.into()).as_ref())))),
        }
        let command = v.get("command").and_then(Value::as_u64).ok_or_else(|| bad("it has no command number".into()))?;
        let params = v.get("params").and_then(Value::as_array).ok_or_else(|| bad("it has no params list".into()))?;
        if params.len() != 7 {
            return Err(bad(format!("params must hold 7 values, found {}", params.len())));
        }
        let param = |i: usize| params[i].as_f64().filter(|x| x.is_finite());
        let (lat, lon) = match command {
            16 => match (param(4), param(5)) {
                (Some(lat), Some(lon)) => (lat, lon),
                _ => return Err(bad("a waypoint needs a latitude and a longitude (params[4], params[5])".into())),
            },
            // A take-off without a position (null or 0, 0) climbs over home.
            22 => match (param(4), param(5)) {
                (Some(lat), Some(lon)) if lat != 0.0 || lon != 0.0 => (lat, lon),
                _ => (home_lat, home_lon),
            },
            other => {
                return Err(bad(format!(
                "command {other} ({}) is not flown; a plan leader flies NAV_WAYPOINT (16) and NAV_TAKEOFF (22) items",
                command_name(other)
            )))
            }
        };
        let alt = param(6).ok_or_else(|| bad("it has no altitude (params[6])".into()))?;
        let frame_number =
            v.get("frame").and_then(Value::as_u64).ok_or_else(|| bad("it has no frame number".into()))?;
        let above_home = match frame_number {
            3 | 6 => alt,            // MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT): above home
            0 | 5 => alt - home_alt, // MAV_FRAME_GLOBAL(_INT): above mean sea level
            10 | 11 => {
                return Err(bad(
                    "terrain-relative altitudes (frame 10/11) need terrain data; use relative or AMSL altitudes".into(),
                ))
            }
            other => return Err(bad(format!("frame {other} is not a global frame with a latitude and longitude"))),
        };
        if lat.abs() > 90.0 || lon.abs() > 180.0 {
            return Err(bad(format!("{lat}°, {lon}° is not a latitude/longitude")));
        }
        let (north, east) = tangent.north_east(lat, lon);
        let distance = north.hypot(east);
        if distance > MAX_DISTANCE_M {
            return Err(bad(format!(
                "it is {:.1} km from home; the flat-earth conversion is for points within {} km",
                distance / 1000.0,
                MAX_DISTANCE_M / 1000.0
            )));
        }
        let z = match frame {
            AltitudeFrame::Home => -above_home,
            AltitudeFrame::Amsl => -(above_home + home_alt),
        };
        out.push(PlanPoint { position_m: Vector3::new(north, east, z), item });
    }
    Ok(out)
}

/// The local tangent plane at home: metres per radian north and east.
struct Tangent {
    lat0_deg: f64,
    lon0_deg: f64,
    north_per_rad: f64,
    east_per_rad: f64,
}

impl Tangent {
    fn new(lat0_deg: f64, lon0_deg: f64) -> Self {
        let e2 = WGS84_F * (2.0 - WGS84_F);
        let s = lat0_deg.to_radians().sin();
        let w = (1.0 - e2 * s * s).sqrt();
        let meridian = WGS84_A_M * (1.0 - e2) / (w * w * w);
        let prime_vertical = WGS84_A_M / w;
        Self { lat0_deg, lon0_deg, north_per_rad: meridian, east_per_rad: prime_vertical * lat0_deg.to_radians().cos() }
    }

    fn north_east(&self, lat_deg: f64, lon_deg: f64) -> (f64, f64) {
        // The longitude difference the short way round (across ±180° too).
        let dlon = (lon_deg - self.lon0_deg + 540.0).rem_euclid(360.0) - 180.0;
        ((lat_deg - self.lat0_deg).to_radians() * self.north_per_rad, dlon.to_radians() * self.east_per_rad)
    }
}

fn numbers(a: &[Value], n: usize) -> Option<Vec<f64>> {
    let v: Vec<f64> = a.iter().filter_map(Value::as_f64).filter(|x| x.is_finite()).collect();
    (a.len() == n && v.len() == n).then_some(v)
}

fn shown(v: Option<&Value>) -> String {
    v.map_or_else(|| "nothing".to_string(), Value::to_string)
}

fn command_name(command: u64) -> &'static str {
    match command {
        17 => "NAV_LOITER_UNLIM",
        18 => "NAV_LOITER_TURNS",
        19 => "NAV_LOITER_TIME",
        20 => "NAV_RETURN_TO_LAUNCH",
        21 => "NAV_LAND",
        82 => "NAV_SPLINE_WAYPOINT",
        93 => "NAV_DELAY",
        112 => "CONDITION_DELAY",
        177 => "DO_JUMP",
        178 => "DO_CHANGE_SPEED",
        201 => "DO_SET_ROI",
        205 => "DO_MOUNT_CONTROL",
        206 => "DO_SET_CAM_TRIGG_DIST",
        _ => "not read here",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(items: &str) -> String {
        format!(
            r#"{{"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "mission": {{"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 15, "hoverSpeed": 5,
            "plannedHomePosition": [47.3977, 8.5456, 488.0], "items": [{items}]}},
            "geoFence": {{"circles": [], "polygons": [], "version": 2}}, "rallyPoints": {{"points": [], "version": 2}}}}"#
        )
    }

    fn item(command: u32, frame: u32, lat: &str, lon: &str, alt: f64) -> String {
        format!(
            r#"{{"type": "SimpleItem", "autoContinue": true, "command": {command}, "doJumpId": 1, "frame": {frame},
            "params": [0, 0, 0, null, {lat}, {lon}, {alt}], "AltitudeMode": 1, "Altitude": {alt}}}"#
        )
    }

    #[test]
    fn waypoints_become_ned_metres_around_home() {
        // 0.001° of latitude is about 111.2 m at 47°; 0.001° of longitude about 75.9 m.
        let items = [
            item(22, 3, "0", "0", 5.0),
            item(16, 3, "47.3987", "8.5456", 5.0),
            item(16, 0, "47.3987", "8.5466", 498.0),
        ];
        let pts = match points(&plan(&items.join(",")), AltitudeFrame::Home) {
            Ok(p) => p,
            Err(e) => panic!("{e}"),
        };
        assert_eq!(pts.len(), 3);
        assert!((pts[0].position_m - Vector3::new(0.0, 0.0, -5.0)).norm() < 1e-9, "take-off over home");
        assert!((pts[1].position_m.x - 111.2).abs() < 0.2 && pts[1].position_m.y.abs() < 1e-9);
        assert!((pts[2].position_m.y - 75.5).abs() < 0.5, "{:?}", pts[2]);
        assert!((pts[2].position_m.z + 10.0).abs() < 1e-9, "AMSL 498 m is 10 m above a 488 m home");
        let amsl = points(&plan(&items.join(",")), AltitudeFrame::Amsl).unwrap_or_default();
        assert!((amsl[1].position_m.z + 493.0).abs() < 1e-9);
        assert_eq!(pts[2].item, 2);
    }

    #[test]
    fn what_is_not_a_waypoint_plan_is_refused_by_name() {
        let refused = |text: &str, needle: &str| match points(text, AltitudeFrame::Home) {
            Ok(_) => panic!("accepted (expected {needle})"),
            Err(e) => assert!(e.to_string().contains(needle), "expected {needle:?} in {e}"),
        };
        refused("{\"fileType\": \"Plan\",", "not valid JSON");
        refused("{\"fileType\": \"Fence\"}", "fileType must be \"Plan\"");
        refused(&plan(&item(21, 3, "47.3977", "8.5456", 0.0)), "command 21 (NAV_LAND)");
        refused(&plan(&item(16, 10, "47.3977", "8.5456", 5.0)), "terrain");
        refused(&plan(&item(16, 3, "null", "8.5456", 5.0)), "needs a latitude");
        refused(&plan(&item(16, 3, "48.5", "8.5456", 5.0)), "km from home");
        refused(&plan(r#"{"type": "ComplexItem", "complexItemType": "survey"}"#), "a survey item (ComplexItem)");
        refused(
            &plan(&item(16, 3, "47.3977", "8.5456", 5.0)).replace("[47.3977, 8.5456, 488.0]", "[47.3977]"),
            "plannedHomePosition",
        );
    }
}
