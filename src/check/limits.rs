//! `quadform check`'s view of a mission's `[limits]`: what is set, and how close the leader's
//! trajectory comes to the fence (its smallest margin over the mission's control ticks).

use nalgebra::Vector3;
use serde::Serialize;

use crate::control::Fence;
use crate::mission::limits::closest_approach;
use crate::mission::Mission;

/// The fence and the trajectory's closest approach to it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FenceReport {
    /// `"box"` or `"cylinder"`.
    pub kind: String,
    /// The fence, in words (NED for a box, altitudes for a cylinder).
    pub shape: String,
    /// Smallest distance from the leader's trajectory to the fence's boundary, m (inside: ≥ 0).
    pub margin_m: f64,
    /// When it is smallest, s.
    pub margin_t_s: f64,
    /// Where the trajectory is then, m (NED).
    pub margin_point_m: [f64; 3],
}

/// The mission's `[limits]` (present only when the mission has the section's keys).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LimitsReport {
    pub min_separation_m: Option<f64>,
    pub max_speed_mps: Option<f64>,
    pub max_tilt_deg: Option<f64>,
    pub fence: Option<FenceReport>,
}

impl LimitsReport {
    /// `None` when the mission sets no limit.
    pub fn new(mission: &Mission) -> Option<Self> {
        let l = &mission.limits;
        if *l == crate::mission::Limits::default() {
            return None;
        }
        let fence = l.fence.map(|f| {
            let (margin_m, margin_t_s, p) =
                closest_approach(&f, &mission.trajectory, mission.duration_s, mission.control_rate_hz);
            let (kind, shape) = describe(&f);
            FenceReport { kind, shape, margin_m, margin_t_s, margin_point_m: p.into() }
        });
        Some(Self {
            min_separation_m: l.min_separation_m,
            max_speed_mps: l.max_speed_mps,
            max_tilt_deg: l.max_tilt_rad.map(f64::to_degrees),
            fence,
        })
    }

    /// One line for the text report, and one for the fence when there is one.
    pub fn text(&self) -> String {
        let mut parts = Vec::new();
        if let Some(d) = self.min_separation_m {
            parts.push(format!("separation ≥ {d} m"));
        }
        if let Some(v) = self.max_speed_mps {
            parts.push(format!("speed ≤ {v} m/s"));
        }
        if let Some(t) = self.max_tilt_deg {
            parts.push(format!("commanded tilt ≤ {t:.1}°"));
        }
        let mut s = String::new();
        if !parts.is_empty() {
            s.push_str(&format!("  limits      {}\n", parts.join(", ")));
        }
        if let Some(f) = &self.fence {
            let p = Vector3::from(f.margin_point_m);
            s.push_str(&format!(
                "  fence       {}; the trajectory comes within {:.3} m of it, at t = {:.2} s at ({:.2}, {:.2}, {:.2}) m\n",
                f.shape, f.margin_m, f.margin_t_s, p.x, p.y, p.z
            ));
        }
        s
    }
}

fn describe(f: &Fence) -> (String, String) {
    match f {
        Fence::Box { min_m, max_m } => (
            "box".to_string(),
            format!(
                "box x {:.2}…{:.2}, y {:.2}…{:.2}, z {:.2}…{:.2} m (NED)",
                min_m.x, max_m.x, min_m.y, max_m.y, min_m.z, max_m.z
            ),
        ),
        Fence::Cylinder { center_m, radius_m, z_min_m, z_max_m } => (
            "cylinder".to_string(),
            format!(
                "cylinder of radius {radius_m:.2} m around ({:.2}, {:.2}), altitude {:.2}…{:.2} m",
                center_m[0], center_m[1], -z_max_m, -z_min_m
            ),
        ),
    }
}
