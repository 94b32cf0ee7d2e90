//! `[leader_trajectory]`: each kind's keys checked and turned into a [`Trajectory`].
//!
//! One flat TOML table serves every kind (file.rs), so this is where a key that belongs to
//! another kind is refused (a `radius_m` on a figure-eight would otherwise be silently
//! ignored). The point-list kinds hand their points to the pure builders of
//! `crate::trajectory`, whose refusals carry the point's index; here that index becomes the
//! point's place in the mission file (or, for a `.plan`, the item in the plan file).

use std::ops::Range;
use std::path::Path;
use std::sync::Arc;

use nalgebra::Vector3;

use super::file::{TrajectorySection, S};
use super::{finite, non_negative, positive, vector, Locator, MissionError};
use crate::trajectory::plan::{self, AltitudeFrame};
use crate::trajectory::{min_snap, segments, PathError, Trajectory};

const HINT: &str = "see docs/missions.md, [leader_trajectory]";

/// Each kind and the keys it reads (besides `kind`).
const KINDS: &[(&str, &[&str])] = &[
    ("fixed", &["position_m"]),
    ("hover", &["position_m"]),
    ("circle", &["center_m", "radius_m", "angular_rate_radps", "phase_rad", "start_s", "ramp_s"]),
    ("figure-eight", &["center_m", "size_m", "period_s", "start_s", "ramp_s"]),
    ("segments", &["points_m", "speed_mps", "start_s"]),
    ("waypoints", &["waypoints", "speed_mps", "start_s"]),
    ("plan", &["file", "speed_mps", "altitude_frame", "start_s"]),
    ("external", &[]),
];

/// The keys present in the section, with where they are.
fn present(s: &TrajectorySection) -> Vec<(&'static str, Range<usize>)> {
    fn at<T>(v: &Option<S<T>>) -> Option<Range<usize>> {
        v.as_ref().map(S::span)
    }
    [
        ("position_m", at(&s.position_m)),
        ("center_m", at(&s.center_m)),
        ("radius_m", at(&s.radius_m)),
        ("angular_rate_radps", at(&s.angular_rate_radps)),
        ("phase_rad", at(&s.phase_rad)),
        ("start_s", at(&s.start_s)),
        ("ramp_s", at(&s.ramp_s)),
        ("size_m", at(&s.size_m)),
        ("period_s", at(&s.period_s)),
        ("points_m", at(&s.points_m)),
        ("speed_mps", at(&s.speed_mps)),
        ("waypoints", at(&s.waypoints)),
        ("file", at(&s.file)),
        ("altitude_frame", at(&s.altitude_frame)),
    ]
    .into_iter()
    .filter_map(|(name, span)| span.map(|span| (name, span)))
    .collect()
}

/// The validated trajectory of a `[leader_trajectory]` section.
pub fn trajectory(loc: &Locator, t: &S<TrajectorySection>) -> Result<Trajectory, MissionError> {
    let s = t.get_ref();
    let kind = s.kind.get_ref().as_str();
    let Some(&(_, keys)) = KINDS.iter().find(|(k, _)| *k == kind) else {
        let names: Vec<String> = KINDS.iter().map(|(k, _)| format!("\"{k}\"")).collect();
        return Err(loc.error(
            s.kind.span(),
            format!("unknown trajectory kind \"{kind}\""),
            Some(format!("use one of {}", names.join(", "))),
        ));
    };
    if let Some((name, span)) = present(s).into_iter().find(|(name, _)| !keys.contains(name)) {
        if keys.is_empty() {
            return Err(loc.error(
                span,
                format!("{name} is not a key of an {kind} trajectory"),
                Some(format!(
                    "an external leader is flown by someone else and takes no other keys: remove {name} (its start is its [[vehicle]] position_m); {HINT}"
                )),
            ));
        }
        return Err(loc.error(
            span,
            format!("{name} is not a key of a {kind} trajectory"),
            Some(format!("a {kind} trajectory takes {}; {HINT}", keys.join(", "))),
        ));
    }
    let need = |name: &str| {
        loc.error(
            t.span(),
            format!("a {kind} trajectory needs {name}"),
            Some(format!("it takes {}; {HINT}", keys.join(", "))),
        )
    };
    let time = |v: &Option<S<f64>>, what: &str| match v {
        Some(v) => non_negative(loc, v, what),
        None => Ok(0.0),
    };
    match kind {
        "fixed" | "hover" => {
            let p = s.position_m.as_ref().ok_or_else(|| need("position_m"))?;
            Ok(Trajectory::Fixed { position_m: vector(loc, p, "position_m")? })
        }
        "circle" => {
            let c = s.center_m.as_ref().ok_or_else(|| need("center_m"))?;
            let r = s.radius_m.as_ref().ok_or_else(|| need("radius_m"))?;
            let w = s.angular_rate_radps.as_ref().ok_or_else(|| need("angular_rate_radps"))?;
            Ok(Trajectory::Circle {
                center_m: vector(loc, c, "center_m")?,
                radius_m: positive(loc, r, "radius_m", "the circle's radius, m")?,
                angular_rate_radps: finite(loc, w, "angular_rate_radps")?,
                phase_rad: match &s.phase_rad {
                    Some(p) => finite(loc, p, "phase_rad")?,
                    None => 0.0,
                },
                start_s: time(&s.start_s, "start_s")?,
                ramp_s: time(&s.ramp_s, "ramp_s")?,
            })
        }
        "figure-eight" => {
            let c = s.center_m.as_ref().ok_or_else(|| need("center_m"))?;
            let size = s.size_m.as_ref().ok_or_else(|| need("size_m"))?;
            let period = s.period_s.as_ref().ok_or_else(|| need("period_s"))?;
            let [l, w] = *size.get_ref();
            if !(l.is_finite() && w.is_finite() && l > 0.0 && w > 0.0) {
                return Err(loc.error(
                    size.span(),
                    format!("size_m must hold two positive finite numbers, got [{l}, {w}]"),
                    Some("size_m = [extent along north, extent along east], m, e.g. [6.0, 3.0]".to_string()),
                ));
            }
            Ok(Trajectory::FigureEight {
                center_m: vector(loc, c, "center_m")?,
                size_m: [l, w],
                period_s: positive(loc, period, "period_s", "the time for one whole figure-eight, s")?,
                start_s: time(&s.start_s, "start_s")?,
                ramp_s: time(&s.ramp_s, "ramp_s")?,
            })
        }
        "segments" => {
            let list = s.points_m.as_ref().ok_or_else(|| need("points_m"))?;
            let speed = s.speed_mps.as_ref().ok_or_else(|| need("speed_mps"))?;
            let speed = positive(loc, speed, "speed_mps", "the top speed on each leg, m/s")?;
            let mut points = Vec::with_capacity(list.get_ref().len());
            for p in list.get_ref() {
                points.push(vector(loc, p, "each point of points_m")?);
            }
            let spans: Vec<Range<usize>> = list.get_ref().iter().map(S::span).collect();
            let speeds = vec![speed; points.len().saturating_sub(1)];
            segments::stop_and_go(time(&s.start_s, "start_s")?, &points, &speeds)
                .map(|p| Trajectory::Path(Arc::new(p)))
                .map_err(|e| path_error(loc, &e, list.span(), &spans, "points_m"))
        }
        "waypoints" => {
            let list = s.waypoints.as_ref().ok_or_else(|| need("waypoints"))?;
            let default_speed = match &s.speed_mps {
                Some(v) => Some(positive(loc, v, "speed_mps", "the top speed on each leg, m/s")?),
                None => None,
            };
            let mut points = Vec::with_capacity(list.get_ref().len());
            let mut speeds = Vec::with_capacity(list.get_ref().len());
            for (k, w) in list.get_ref().iter().enumerate() {
                let entry = w.get_ref();
                points.push(vector(loc, &entry.position_m, "position_m")?);
                let speed = match (&entry.speed_mps, k) {
                    (Some(v), 0) => {
                        return Err(loc.error(
                            v.span(),
                            "the first waypoint takes no speed_mps",
                            Some("a waypoint's speed_mps is the top speed of the leg that arrives at it; the first is where the leader starts".to_string()),
                        ))
                    }
                    (None, 0) => continue,
                    (Some(v), _) => positive(loc, v, "speed_mps", "the top speed of the leg into this waypoint, m/s")?,
                    (None, _) => default_speed.ok_or_else(|| {
                        loc.error(
                            w.span(),
                            format!("waypoint {} has no speed_mps, and the section sets none", k + 1),
                            Some("give each waypoint after the first a speed_mps, or set speed_mps for all of them".to_string()),
                        )
                    })?,
                };
                speeds.push(speed);
            }
            let spans: Vec<Range<usize>> = list.get_ref().iter().map(S::span).collect();
            min_snap::min_snap(time(&s.start_s, "start_s")?, &points, &speeds)
                .map(|m| Trajectory::Path(Arc::new(m.path)))
                .map_err(|e| path_error(loc, &e, list.span(), &spans, "waypoints"))
        }
        "plan" => {
            let file = s.file.as_ref().ok_or_else(|| need("file"))?;
            let speed = s.speed_mps.as_ref().ok_or_else(|| need("speed_mps"))?;
            let speed = positive(loc, speed, "speed_mps", "the top speed on each leg, m/s")?;
            let frame = match &s.altitude_frame {
                None => AltitudeFrame::Home,
                Some(v) => match v.get_ref().as_str() {
                    "home" => AltitudeFrame::Home,
                    "amsl" => AltitudeFrame::Amsl,
                    other => {
                        return Err(loc.error(
                            v.span(),
                            format!("unknown altitude_frame \"{other}\""),
                            Some("\"home\" (z = 0 at the plan's home altitude, the default) or \"amsl\" (z = 0 at sea level)".to_string()),
                        ))
                    }
                },
            };
            let name = file.get_ref();
            let full = Path::new(loc.path).parent().unwrap_or(Path::new("")).join(name);
            let text = std::fs::read_to_string(&full).map_err(|e| {
                loc.error(
                    file.span(),
                    format!("cannot read the plan file {name} ({}): {e}", full.display()),
                    Some("file is relative to the mission file's folder".to_string()),
                )
            })?;
            let plan_hint = || {
                Some(
                    "save the plan from QGroundControl (File → Save); see docs/missions.md, kind = \"plan\""
                        .to_string(),
                )
            };
            let found =
                plan::points(&text, frame).map_err(|e| loc.error(file.span(), format!("{name}: {e}"), plan_hint()))?;
            let points: Vec<Vector3<f64>> = found.iter().map(|p| p.position_m).collect();
            let speeds = vec![speed; points.len().saturating_sub(1)];
            min_snap::min_snap(time(&s.start_s, "start_s")?, &points, &speeds).map(|m| Trajectory::Path(Arc::new(m.path))).map_err(|e| {
                let message = match e {
                    PathError::TooFewPoints(n) => format!("{name} has {n} waypoint(s); a plan leader needs at least 2"),
                    PathError::TooClose { index, distance_m } => format!(
                        "{name}: mission.items[{}] is {distance_m:.3} m from the waypoint before it (mission.items[{}]); waypoints must be at least {} m apart",
                        found[index].item,
                        found[index - 1].item,
                        crate::trajectory::piecewise::MIN_SPACING_M
                    ),
                    other => format!("{name}: {other}"),
                };
                loc.error(file.span(), message, plan_hint())
            })
        }
        // The start position is the leader vehicle's, filled in once the vehicles are known.
        "external" => Ok(Trajectory::External { position_m: Vector3::zeros() }),
        _ => Err(need("a known kind")),
    }
}

/// A builder's refusal, at the point it names.
fn path_error(loc: &Locator, e: &PathError, list: Range<usize>, spans: &[Range<usize>], key: &str) -> MissionError {
    let (span, hint) = match e {
        PathError::TooFewPoints(_) => {
            (list, format!("{key} needs at least two points: where the leader starts, and one more"))
        }
        PathError::TooManyPoints(_) => (list, "split the path, or thin out its points".to_string()),
        PathError::TooClose { index, .. } => (
            spans.get(*index).cloned().unwrap_or(list),
            "remove the repeated point, or move it further from the one before".to_string(),
        ),
        PathError::NotFinite { index } | PathError::BadSpeed { index, .. } => {
            (spans.get(*index).cloned().unwrap_or(list), HINT.to_string())
        }
        PathError::Singular => (list, "report this mission: the spline should always be solvable".to_string()),
    };
    loc.error(span, format!("{key}: {e}"), Some(hint))
}
