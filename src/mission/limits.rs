//! The mission's `[limits]`: hard limits for the whole mission, and the geofence.
//!
//! ```toml
//! [limits]
//! min_separation_m = 1.0      # no two slots, starts or shape changes closer; the filter keeps it
//! separation_anchor_leader = true   # the filter leaves the leader to its trajectory (followers take its pairs)
//! max_speed_mps = 4.0         # the leader's trajectory may not go faster
//! max_tilt_deg = 35.0         # tightens the commander's tilt (realistic profile only)
//! offboard_loss_timeout_s = 0.3   # COM_OF_LOSS_T, written to every vehicle before it arms
//! start_tolerance_m = 1.0     # fly refuses a vehicle farther than this from its position_m
//! fence = { kind = "box", min_m = [-10, -10, -12], max_m = [10, 10, 0] }   # NED: z down
//! # fence = { kind = "cylinder", center_m = [0, 0], radius_m = 8, floor_alt_m = 0.5, ceiling_alt_m = 12 }
//! ```
//!
//! Everything here is checked before anything flies, against the mission as written: the
//! trajectory is sampled at every control tick of the mission, and each slot is the leader's
//! reference plus its offset (turned, for a velocity frame, exactly as the tick turns it). A
//! refusal names the vehicles, or the time and the point, and points at the limit it breaks.
//! In flight the fence is enforced by the control core ([`crate::control::fence`]). The
//! reference is docs/missions.md.

use nalgebra::Vector3;
use serde::Deserialize;

use super::file::{Vec3, S};
use super::{finite, positive, vector, Locator, MissionError, MissionVehicle};
use crate::control::frame::{rotate, velocity_heading};
use crate::control::{Fence, FormationFrame};
use crate::trajectory::Trajectory;

/// `[limits]`, as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsSection {
    #[serde(default)]
    pub min_separation_m: Option<S<f64>>,
    #[serde(default)]
    pub separation_anchor_leader: Option<S<bool>>,
    #[serde(default)]
    pub max_speed_mps: Option<S<f64>>,
    #[serde(default)]
    pub max_tilt_deg: Option<S<f64>>,
    #[serde(default)]
    pub offboard_loss_timeout_s: Option<S<f64>>,
    #[serde(default)]
    pub start_tolerance_m: Option<S<f64>>,
    #[serde(default)]
    pub fence: Option<S<FenceSection>>,
}

/// `fence = { kind = …, … }`, as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FenceSection {
    pub kind: S<String>,
    #[serde(default)]
    pub min_m: Option<S<Vec3>>,
    #[serde(default)]
    pub max_m: Option<S<Vec3>>,
    #[serde(default)]
    pub center_m: Option<S<super::exact::Exact<f64, 2>>>,
    #[serde(default)]
    pub radius_m: Option<S<f64>>,
    #[serde(default)]
    pub floor_alt_m: Option<S<f64>>,
    #[serde(default)]
    pub ceiling_alt_m: Option<S<f64>>,
}

/// The validated limits (every one optional; the default is no limit at all).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Limits {
    /// No two slots, no two starting positions, and no two slots during a shape change closer
    /// than this, m; in flight the separation filter ([`crate::control::separation`]) keeps
    /// every pair this far apart (None: the filter is off).
    pub min_separation_m: Option<f64>,
    /// Whether the separation filter leaves the leader to its trajectory and each follower takes
    /// the whole of its pair with the leader ([`crate::control::SeparationConfig::anchor_leader`];
    /// needs `min_separation_m`).
    pub separation_anchor_leader: bool,
    /// The leader's trajectory never faster than this, m/s.
    pub max_speed_mps: Option<f64>,
    /// The commander's tilt limit, rad (at most the profile's; tightens it).
    pub max_tilt_rad: Option<f64>,
    /// The region no reference may leave.
    pub fence: Option<Fence>,
    /// How long a vehicle flies its last setpoint when the commander falls silent before its
    /// failsafe holds it (PX4's `COM_OF_LOSS_T`, which `fly` writes to every vehicle), s.
    pub offboard_loss_timeout_s: Option<f64>,
    /// How far (horizontally) `fly` lets a vehicle stand from its `position_m` before it
    /// refuses to take off, m (None: [`DEFAULT_START_TOLERANCE_M`]).
    pub start_tolerance_m: Option<f64>,
}

/// `fly` refuses a vehicle farther than this from its `position_m` (horizontally) unless the
/// mission says otherwise, m: a hand-placed vehicle, or RTK; plain GPS needs 2–3 m.
pub const DEFAULT_START_TOLERANCE_M: f64 = 1.0;

/// The range PX4 allows `COM_OF_LOSS_T`, s.
pub const OFFBOARD_LOSS_TIMEOUT_RANGE_S: (f64, f64) = (0.1, 60.0);

/// What the limits are checked against.
pub(super) struct Flight<'a> {
    pub trajectory: &'a Trajectory,
    pub vehicles: &'a [MissionVehicle],
    pub leader: usize,
    pub frame: FormationFrame,
    pub duration_s: f64,
    pub control_rate_hz: f64,
    /// The profile's tilt limit, rad (infinite for the ideal profile).
    pub profile_tilt_rad: f64,
}

/// Validate `[limits]` against the flight it limits.
pub(super) fn limits(
    loc: &Locator,
    section: Option<&S<LimitsSection>>,
    flight: &Flight,
) -> Result<Limits, MissionError> {
    let Some(section) = section else {
        return Ok(Limits::default());
    };
    let s = section.get_ref();
    let mut out = Limits::default();
    let id = |i: usize| flight.vehicles[i].id;

    if let Some(v) = &s.min_separation_m {
        let d_min = positive(loc, v, "min_separation_m", "the smallest distance two vehicles may keep, m")?;
        // Slots: turning the formation keeps its distances, so the formation-frame slots say it.
        if let Some((i, j, d)) =
            crate::metrics::closest_pair(flight.vehicles.iter().map(|v| v.slot_m)).filter(|p| p.2 < d_min)
        {
            return Err(loc.error(
                v.span(),
                format!(
                    "the slots of vehicles {} and {} are {d:.3} m apart, closer than min_separation_m = {d_min}",
                    id(i),
                    id(j)
                ),
                Some(
                    "widen the formation (spacing_m, or the offset_m of these vehicles), or lower min_separation_m"
                        .to_string(),
                ),
            ));
        }
        let starts = flight.vehicles.iter().map(|v| v.initial_state.position_m);
        if let Some((i, j, d)) = crate::metrics::closest_pair(starts).filter(|p| p.2 < d_min) {
            return Err(loc.error(
                v.span(),
                format!(
                    "vehicles {} and {} start {d:.3} m apart, closer than min_separation_m = {d_min}",
                    id(i),
                    id(j)
                ),
                Some("move their position_m apart (or widen start_spacing_m), or lower min_separation_m".to_string()),
            ));
        }
        out.min_separation_m = Some(d_min);
    }
    if let Some(v) = &s.separation_anchor_leader {
        if out.min_separation_m.is_none() && *v.get_ref() {
            return Err(loc.error(
                v.span(),
                "separation_anchor_leader = true without min_separation_m: there is no separation filter to anchor"
                    .to_string(),
                Some("add min_separation_m, or remove separation_anchor_leader".to_string()),
            ));
        }
        out.separation_anchor_leader = *v.get_ref();
    }

    if let Some(v) = &s.offboard_loss_timeout_s {
        let x = positive(loc, v, "offboard_loss_timeout_s", "how long a vehicle flies on without setpoints, s")?;
        let (lo, hi) = OFFBOARD_LOSS_TIMEOUT_RANGE_S;
        if !(lo..=hi).contains(&x) {
            return Err(loc.error(
                v.span(),
                format!("offboard_loss_timeout_s = {x} is outside PX4's range for COM_OF_LOSS_T, [{lo}, {hi}] s"),
                Some("0.2–0.5 s suits a tight, fast formation; PX4's default is 1 s".to_string()),
            ));
        }
        out.offboard_loss_timeout_s = Some(x);
    }

    if let Some(v) = &s.start_tolerance_m {
        let x =
            positive(loc, v, "start_tolerance_m", "how far a vehicle may stand from its position_m at take-off, m")?;
        out.start_tolerance_m = Some(x);
    }

    if let Some(v) = &s.max_tilt_deg {
        let x = positive(loc, v, "max_tilt_deg", "the largest tilt the commander may ask for, degrees")?;
        if !flight.profile_tilt_rad.is_finite() {
            return Err(loc.error(
                v.span(),
                "max_tilt_deg needs a realistic profile: the ideal vehicle has no tilt limit to tighten",
                Some("add [profile] kind = \"realistic\" (with thrust_to_weight), or remove max_tilt_deg".to_string()),
            ));
        }
        let profile_deg = flight.profile_tilt_rad.to_degrees();
        if x > profile_deg + 1e-9 {
            return Err(loc.error(
                v.span(),
                format!("max_tilt_deg = {x} is above the profile's own tilt limit of {profile_deg:.1}°"),
                Some(format!("a limit can only tighten the vehicle's: use at most {profile_deg:.1}, or raise [profile] tilt_max_deg")),
            ));
        }
        out.max_tilt_rad = Some(x.to_radians());
    }

    if let Some(v) = &s.max_speed_mps {
        let max = positive(loc, v, "max_speed_mps", "the fastest the leader's trajectory may go, m/s")?;
        let (t, speed) = ticks(flight)
            .map(|t| (t, flight.trajectory.sample(t).velocity_mps.norm()))
            .fold((0.0, 0.0), |best, x| if x.1 > best.1 { x } else { best });
        if speed > max {
            return Err(loc.error(
                v.span(),
                format!("the leader's trajectory reaches {speed:.3} m/s at t = {t:.2} s, above max_speed_mps = {max}"),
                Some(
                    "slow the trajectory (speed_mps, angular_rate_radps, period_s), or raise max_speed_mps".to_string(),
                ),
            ));
        }
        out.max_speed_mps = Some(max);
    }

    if let Some(f) = &s.fence {
        let fence = fence(loc, f)?;
        check_fence(loc, f, &fence, flight)?;
        out.fence = Some(fence);
    }
    Ok(out)
}

/// The control ticks of the mission, s (0 and every 1/rate up to the duration).
fn ticks(flight: &Flight) -> impl Iterator<Item = f64> {
    let (rate, duration) = (flight.control_rate_hz, flight.duration_s);
    let n = (duration * rate).floor() as usize;
    (0..=n).map(move |k| k as f64 / rate)
}

fn fence(loc: &Locator, f: &S<FenceSection>) -> Result<Fence, MissionError> {
    let s = f.get_ref();
    let box_keys = s.min_m.is_some() || s.max_m.is_some();
    let cylinder_keys =
        s.center_m.is_some() || s.radius_m.is_some() || s.floor_alt_m.is_some() || s.ceiling_alt_m.is_some();
    let missing = |what: &str, example: &str| {
        loc.error(f.span(), format!("a {} fence needs {what}", s.kind.get_ref()), Some(example.to_string()))
    };
    match s.kind.get_ref().as_str() {
        "box" => {
            if cylinder_keys {
                return Err(loc.error(
                    s.kind.span(),
                    "a box fence takes min_m and max_m only",
                    Some("center_m, radius_m, floor_alt_m and ceiling_alt_m belong to kind = \"cylinder\"".to_string()),
                ));
            }
            let box_hint = "fence = { kind = \"box\", min_m = [-10, -10, -12], max_m = [10, 10, 0] } (NED: z is down, so min_m's z is the top)";
            let (Some(lo), Some(hi)) = (&s.min_m, &s.max_m) else {
                return Err(missing("min_m and max_m", box_hint));
            };
            let (min_m, max_m) = (vector(loc, lo, "min_m")?, vector(loc, hi, "max_m")?);
            if let Some(k) = (0..3).find(|&k| min_m[k] >= max_m[k]) {
                let axis = ["x (north)", "y (east)", "z (down)"][k];
                return Err(loc.error(
                    hi.span(),
                    format!("the box is empty along {axis}: max_m = {} is not above min_m = {}", max_m[k], min_m[k]),
                    Some(format!("every component of max_m must be above min_m's; NED z is down, so the top is min_m's z (e.g. {box_hint})")),
                ));
            }
            Ok(Fence::Box { min_m, max_m })
        }
        "cylinder" => {
            if box_keys {
                return Err(loc.error(
                    s.kind.span(),
                    "a cylinder fence takes center_m, radius_m, floor_alt_m and ceiling_alt_m",
                    Some("min_m and max_m belong to kind = \"box\"".to_string()),
                ));
            }
            let cyl_hint = "fence = { kind = \"cylinder\", center_m = [0, 0], radius_m = 8, floor_alt_m = 0.5, ceiling_alt_m = 12 } (altitudes, up, = −z)";
            let (Some(c), Some(r), Some(floor), Some(ceiling)) =
                (&s.center_m, &s.radius_m, &s.floor_alt_m, &s.ceiling_alt_m)
            else {
                return Err(missing("center_m, radius_m, floor_alt_m and ceiling_alt_m", cyl_hint));
            };
            let center: [f64; 2] = **c.get_ref();
            if !center.iter().all(|x| x.is_finite()) {
                return Err(loc.error(
                    c.span(),
                    format!("center_m must hold two finite numbers, got {center:?}"),
                    Some("nan and inf are not allowed in a mission".to_string()),
                ));
            }
            let radius_m = positive(loc, r, "radius_m", "the fence's horizontal radius, m")?;
            let floor_alt = finite(loc, floor, "floor_alt_m")?;
            let ceiling_alt = finite(loc, ceiling, "ceiling_alt_m")?;
            if ceiling_alt <= floor_alt {
                return Err(loc.error(
                    ceiling.span(),
                    format!("ceiling_alt_m = {ceiling_alt} is not above floor_alt_m = {floor_alt}"),
                    Some("these are altitudes (up, = −z in NED): the ceiling is the larger, e.g. floor_alt_m = 0.5, ceiling_alt_m = 12".to_string()),
                ));
            }
            Ok(Fence::Cylinder { center_m: center, radius_m, z_min_m: -ceiling_alt, z_max_m: -floor_alt })
        }
        other => Err(loc.error(
            s.kind.span(),
            format!("unknown fence kind \"{other}\""),
            Some(
                "use \"box\" (min_m, max_m) or \"cylinder\" (center_m, radius_m, floor_alt_m, ceiling_alt_m)"
                    .to_string(),
            ),
        )),
    }
}

fn point(p: &Vector3<f64>) -> String {
    format!("({:.2}, {:.2}, {:.2}) m", p.x, p.y, p.z)
}

/// Every vehicle starts inside, the leader's trajectory stays inside, and so does every slot.
fn check_fence(loc: &Locator, f: &S<FenceSection>, fence: &Fence, flight: &Flight) -> Result<(), MissionError> {
    let id = |i: usize| flight.vehicles[i].id;
    for (i, v) in flight.vehicles.iter().enumerate() {
        let p = v.initial_state.position_m;
        if !fence.contains(&p) {
            return Err(loc.error(
                f.span(),
                format!(
                    "vehicle {} starts outside the fence, at {} ({:.3} m out)",
                    id(i),
                    point(&p),
                    -fence.margin(&p)
                ),
                Some("move its position_m inside, or widen the fence (NED: z is down)".to_string()),
            ));
        }
    }
    let leader = flight.leader;
    let mut held = match flight.frame {
        FormationFrame::Fixed => 0.0,
        FormationFrame::Velocity { initial_heading_rad, .. } => initial_heading_rad,
    };
    // The leader's trajectory first (the slots around it cannot fit if it does not), …
    for t in ticks(flight) {
        let r = flight.trajectory.sample(t);
        if !fence.contains(&r.position_m) {
            return Err(loc.error(
                f.span(),
                format!(
                    "the leader's trajectory leaves the fence at t = {t:.2} s, at {} ({:.3} m out)",
                    point(&r.position_m),
                    -fence.margin(&r.position_m)
                ),
                Some("move or shrink the trajectory, or widen the fence (NED: z is down)".to_string()),
            ));
        }
    }
    // … then every slot around it.
    for t in ticks(flight) {
        let r = flight.trajectory.sample(t);
        // The slots as the tick flies them: the leader's reference minus its offset, plus each.
        let heading = match flight.frame {
            FormationFrame::Fixed => None,
            FormationFrame::Velocity { min_speed_mps, .. } => {
                let (h, next) = velocity_heading(&r, min_speed_mps, held);
                held = next;
                Some(h)
            }
        };
        let turn = |v: &MissionVehicle| heading.map_or(v.offset_m, |h| rotate(&v.slot_m, &h).position_m);
        let lead_offset = turn(&flight.vehicles[leader]);
        for (i, v) in flight.vehicles.iter().enumerate() {
            if i == leader {
                continue;
            }
            let p = r.position_m - lead_offset + turn(v);
            if !fence.contains(&p) {
                return Err(loc.error(
                    f.span(),
                    format!(
                        "the slot of vehicle {} leaves the fence at t = {t:.2} s, at {} ({:.3} m out)",
                        id(i),
                        point(&p),
                        -fence.margin(&p)
                    ),
                    Some(
                        "the formation must fit inside the fence all along the trajectory: widen the fence, or move or shrink the trajectory or the formation".to_string(),
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The trajectory's closest approach to the fence: the smallest margin over the mission's
/// ticks, with its time and point (for `quadform check`).
pub fn closest_approach(
    fence: &Fence,
    trajectory: &Trajectory,
    duration_s: f64,
    control_rate_hz: f64,
) -> (f64, f64, Vector3<f64>) {
    let n = (duration_s * control_rate_hz).floor() as usize;
    let mut best = (f64::INFINITY, 0.0, Vector3::zeros());
    for k in 0..=n {
        let t = k as f64 / control_rate_hz;
        let p = trajectory.sample(t).position_m;
        let m = fence.margin(&p);
        if m < best.0 {
            best = (m, t, p);
        }
    }
    best
}
