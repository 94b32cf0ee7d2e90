//! The mission timeline: `[[phase]]` tables that change the formation in flight.
//!
//! Each phase has one trigger — `at_s` (mission time) or `after = "formed"` (the formation
//! error has stayed ≤ `formed_within_m`, default 5 cm, for `formed_for_s`, default 1 s) —
//! an optional `delay_s`, and actions: a new `shape` (the `[formation]` shape keys), `hold`
//! (the leader's reference stops where it is) or `land` (the mission ends). Phases fire in
//! order, each once its trigger holds after the previous one fired *and its transition ended*,
//! so every transition starts from a settled shape and the whole plan is known before flying.
//!
//! Validation plans every shape change here: the optimal assignment of vehicles to the new
//! slots ([`crate::control::assignment`]; the leader keeps slot 0), the quintic blend and its
//! duration ([`crate::control::schedule`]), and the closest two slots come on the way, which
//! must not be below `[limits] min_separation_m`. What is left for the flight is only *when*
//! each phase fires: [`TimelineRunner`] decides that from the time and the measured formation
//! error, allocation-free, and gives the reference and the offsets to fly each tick.

use nalgebra::Vector3;

use super::file::{FormationSection, PhaseSection, S};
use super::formation::{shape_of, ShapeKeys};
use super::shapes::follower_slots;
use super::{non_negative, positive, Locator, MissionError};
use crate::control::assignment::assign;
use crate::control::frame::rotate_fixed;
use crate::control::schedule::{closest_approach, duration_for, Blend};
use crate::control::Offset;
use crate::trajectory::{Trajectory, TrajectorySample};

/// The minimum separation shape changes are planned for when the mission does not say
/// (`[limits] min_separation_m`; without it the separation filter is off), m.
pub const DEFAULT_MIN_SEPARATION_M: f64 = 0.5;
/// The formation error under which it counts as formed (`formed_within_m`), m.
pub const DEFAULT_FORMED_WITHIN_M: f64 = 0.05;
/// How long it must stay formed (`formed_for_s`), s.
pub const DEFAULT_FORMED_FOR_S: f64 = 1.0;
/// The peak slot speed a transition is timed for when `transition_s` is not given, m/s.
pub const DEFAULT_TRANSITION_SPEED_MPS: f64 = 1.0;
/// The shortest transition timed from the speed, s.
pub const MIN_TRANSITION_S: f64 = 1.0;

/// When a phase fires.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Trigger {
    /// At this mission time, s.
    At(f64),
    /// Once the leader's reference has reached the end of its trajectory (at this time, s).
    Reached(f64),
    /// Once the formation error has stayed ≤ `within_m` for `for_s`.
    Formed {
        /// m.
        within_m: f64,
        /// s.
        for_s: f64,
    },
}

/// A planned shape change.
#[derive(Clone, Debug, PartialEq)]
pub struct Change {
    /// The shape's name, for reports.
    pub shape: String,
    /// Every vehicle's slot move (NED, vehicle order), with its duration.
    pub blend: Blend,
    /// The closest two slots come during the move, m.
    pub closest_m: f64,
}

/// One `[[phase]]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Phase {
    /// When it fires.
    pub trigger: Trigger,
    /// Added to the trigger's time, s.
    pub delay_s: f64,
    /// A new shape, if any.
    pub change: Option<Change>,
    /// Stop the leader's reference where it is.
    pub hold: bool,
    /// End the mission.
    pub land: bool,
}

/// The validated timeline (empty for a mission without `[[phase]]`).
#[derive(Clone, Debug, PartialEq)]
pub struct Timeline {
    /// The phases, in order.
    pub phases: Vec<Phase>,
    /// No two vehicles' planned slots may come closer, m.
    pub min_separation_m: f64,
}

impl Default for Timeline {
    fn default() -> Self {
        Self { phases: Vec::new(), min_separation_m: DEFAULT_MIN_SEPARATION_M }
    }
}

/// What the timeline needs from the rest of the mission.
pub(super) struct Context {
    pub leader: usize,
    /// The slots flown at t = 0 (NED), vehicle order.
    pub offsets: Vec<Vector3<f64>>,
    pub yaw_rad: f64,
    pub duration_s: f64,
    /// When the leader's trajectory ends (`None`: it never does), s.
    pub trajectory_end_s: Option<f64>,
    /// Its `kind`, for messages.
    pub trajectory_kind: String,
}

/// The closest two of slots that do not move: `(distance, i, j)` as [`closest_approach`] of
/// the slots with themselves gives it, without comparing every pair (10,000-vehicle missions).
fn still_closest(slots: &[Vector3<f64>]) -> (f64, usize, usize) {
    crate::metrics::closest_pair_of(slots).map_or((f64::INFINITY, 0, 0), |(i, j, d)| (d, i, j))
}

pub(super) fn timeline(
    loc: &Locator,
    fs: &FormationSection,
    phases: &[S<PhaseSection>],
    separation: Option<&S<f64>>,
    cx: &Context,
) -> Result<Timeline, MissionError> {
    if let Some(v) = &fs.min_separation_m {
        return Err(loc.error(
            v.span(),
            "min_separation_m has moved from [formation] to [limits]",
            Some(format!(
                "write it under [limits] as min_separation_m = {}: one key for the slots, the starts, the shape changes and the separation filter (docs/separation.md)",
                v.get_ref()
            )),
        ));
    }
    let min_separation_m = match separation {
        Some(v) => positive(loc, v, "min_separation_m", "the smallest distance two vehicles may keep, m")?,
        None => DEFAULT_MIN_SEPARATION_M,
    };
    if phases.is_empty() {
        // The slots and the starts are [limits]' to check (crate::mission::limits).
        return Ok(Timeline { phases: Vec::new(), min_separation_m });
    }
    let n = cx.offsets.len();
    // The starting shape must respect it too.
    let (d, i, j) = still_closest(&cx.offsets);
    if d < min_separation_m - 1e-9 {
        let span = fs.spacing_m.as_ref().or(separation).map_or(fs.leader.span(), |s| s.span());
        return Err(loc.error(
            span,
            format!(
                "vehicles {} and {} start {d:.3} m apart in the formation, below min_separation_m = {min_separation_m}",
                i + 1,
                j + 1
            ),
            Some("widen spacing_m (or the offsets), or lower [limits] min_separation_m".to_string()),
        ));
    }
    let heading0 = match fs.frame.as_ref().map(|f| f.get_ref().as_str()) {
        Some("heading") => cx.yaw_rad,
        _ => 0.0,
    };
    let mut current = cx.offsets.clone();
    let mut out = Vec::with_capacity(phases.len());
    let mut last_at = 0.0;
    for ps in phases {
        let p = ps.get_ref();
        let trigger = match (&p.at_s, &p.after) {
            (Some(_), Some(a)) => {
                return Err(loc.error(a.span(), "a phase has one trigger: at_s or after, not both", Some("remove one".to_string())))
            }
            (None, None) => {
                return Err(loc.error(
                    ps.span(),
                    "a [[phase]] needs a trigger",
                    Some("at_s = 12.0 (mission time) or after = \"formed\"".to_string()),
                ))
            }
            (Some(at), None) => {
                let x = non_negative(loc, at, "at_s")?;
                if x < last_at {
                    return Err(loc.error(
                        at.span(),
                        format!("at_s = {x} is before the previous phase's at_s = {last_at}"),
                        Some("phases fire in order: list them by time".to_string()),
                    ));
                }
                if x >= cx.duration_s {
                    return Err(loc.error(
                        at.span(),
                        format!("at_s = {x} is not before the end of the mission (duration_s = {})", cx.duration_s),
                        Some("raise [mission] duration_s or move the phase earlier".to_string()),
                    ));
                }
                last_at = x;
                Trigger::At(x)
            }
            (None, Some(a)) => match a.get_ref().as_str() {
                "formed" => Trigger::Formed {
                    within_m: match &p.formed_within_m {
                        Some(v) => positive(loc, v, "formed_within_m", "the formation error that counts as formed, m, e.g. 0.05")?,
                        None => DEFAULT_FORMED_WITHIN_M,
                    },
                    for_s: match &p.formed_for_s {
                        Some(v) => positive(loc, v, "formed_for_s", "how long the formation must stay formed, s, e.g. 1.0")?,
                        None => DEFAULT_FORMED_FOR_S,
                    },
                },
                "reached" => match cx.trajectory_end_s {
                    Some(end) => Trigger::Reached(end),
                    None => {
                        return Err(loc.error(
                            a.span(),
                            format!("the leader's {} trajectory has no end: after = \"reached\" would never fire", cx.trajectory_kind),
                            Some("use after = \"reached\" with a segments, waypoints or plan trajectory; otherwise at_s or after = \"formed\"".to_string()),
                        ))
                    }
                },
                other => {
                    return Err(loc.error(
                        a.span(),
                        format!("unknown event after = \"{other}\""),
                        Some("use after = \"formed\" (the formation error stayed under formed_within_m for formed_for_s), after = \"reached\" (the leader at its trajectory's end), or at_s".to_string()),
                    ))
                }
            },
        };
        if !matches!(trigger, Trigger::Formed { .. }) {
            if let Some(v) = p.formed_within_m.as_ref().or(p.formed_for_s.as_ref()) {
                return Err(loc.error(
                    v.span(),
                    "formed_within_m and formed_for_s are only read with after = \"formed\"",
                    Some("remove them, or trigger the phase with after = \"formed\"".to_string()),
                ));
            }
        }
        let delay_s = match &p.delay_s {
            Some(v) => non_negative(loc, v, "delay_s")?,
            None => 0.0,
        };
        let hold = p.hold.as_ref().is_some_and(|h| *h.get_ref());
        let land = p.land.as_ref().is_some_and(|h| *h.get_ref());
        let keys = ShapeKeys { shape: &p.shape, spacing_m: &p.spacing_m, columns: &p.columns, angle_deg: &p.angle_deg };
        let change = match &p.shape {
            None => {
                if let Some(v) = p.spacing_m.as_ref().or(p.angle_deg.as_ref()).or(p.transition_s.as_ref()) {
                    return Err(loc.error(
                        v.span(),
                        "this key is only read with a shape",
                        Some("add shape = \"line\", \"column\", \"wedge\", \"diamond\", \"ring\" or \"grid\", or remove it".to_string()),
                    ));
                }
                if let Some(c) = &p.columns {
                    return Err(loc.error(
                        c.span(),
                        "columns is only read with shape = \"grid\"",
                        Some("add shape = \"grid\", or remove columns".to_string()),
                    ));
                }
                None
            }
            Some(key) => {
                if fs.frame.as_ref().is_some_and(|f| f.get_ref() == "velocity") {
                    return Err(loc.error(
                        key.span(),
                        "shape changes in flight need a formation frame that does not turn",
                        Some("use [formation] frame = \"fixed\" or \"heading\" with [[phase]] shapes".to_string()),
                    ));
                }
                if land {
                    return Err(loc.error(
                        key.span(),
                        "a landing phase cannot change the shape",
                        Some("put the shape in an earlier phase".to_string()),
                    ));
                }
                let Some((shape, spacing)) = shape_of(loc, &keys, n)? else {
                    return Err(loc.error(
                        key.span(),
                        "shape = \"offsets\" cannot be flown to in flight",
                        Some(
                            "use \"line\", \"column\", \"wedge\", \"diamond\", \"ring\" or \"grid\" with spacing_m"
                                .to_string(),
                        ),
                    ));
                };
                let slots: Vec<Vector3<f64>> =
                    follower_slots(shape, spacing, n - 1).iter().map(|s| rotate_fixed(s, heading0)).collect();
                let followers: Vec<usize> = (0..n).filter(|&i| i != cx.leader).collect();
                let cost: Vec<Vec<f64>> =
                    followers.iter().map(|&i| slots.iter().map(|b| (current[i] - b).norm()).collect()).collect();
                let mut to = vec![Vector3::zeros(); n];
                for (&i, k) in followers.iter().zip(assign(&cost)) {
                    to[i] = slots[k];
                }
                let duration_s = match &p.transition_s {
                    Some(v) => {
                        positive(loc, v, "transition_s", "how long the move to the new shape takes, s, e.g. 2.0")?
                    }
                    None => duration_for(&current, &to, DEFAULT_TRANSITION_SPEED_MPS, MIN_TRANSITION_S),
                };
                // The new shape itself first, then the way there.
                let (d, i, j) = still_closest(&to);
                if d < min_separation_m - 1e-9 {
                    return Err(loc.error(
                        p.spacing_m.as_ref().map_or(key.span(), |s| s.span()),
                        format!(
                            "vehicles {} and {} are {d:.3} m apart in this \"{}\", below min_separation_m = {min_separation_m}",
                            i + 1,
                            j + 1,
                            key.get_ref()
                        ),
                        Some("widen spacing_m, or lower [limits] min_separation_m".to_string()),
                    ));
                }
                let (d, i, j, sigma) = closest_approach(&current, &to);
                if d < min_separation_m - 1e-9 {
                    let (span, what) = if sigma >= 1.0 - 1e-9 {
                        (p.spacing_m.as_ref().map_or(key.span(), |s| s.span()), "in the new shape".to_string())
                    } else {
                        (
                            key.span(),
                            format!("on the way to \"{}\" ({:.0}% through the move)", key.get_ref(), sigma * 100.0),
                        )
                    };
                    return Err(loc.error(
                        span,
                        format!(
                            "vehicles {} and {} come within {d:.3} m of each other {what}, below min_separation_m = {min_separation_m}",
                            i + 1,
                            j + 1
                        ),
                        Some("widen spacing_m, go through an intermediate shape, or lower [limits] min_separation_m".to_string()),
                    ));
                }
                let blend = Blend { from: current.clone(), to: to.clone(), duration_s };
                current = to;
                Some(Change { shape: key.get_ref().clone(), blend, closest_m: d })
            }
        };
        if change.is_none() && !hold && !land {
            return Err(loc.error(
                ps.span(),
                "this phase does nothing",
                Some("give it an action: shape = \"…\" (with spacing_m), hold = true or land = true".to_string()),
            ));
        }
        out.push(Phase { trigger, delay_s, change, hold, land });
        if land {
            break;
        }
    }
    if out.len() < phases.len() {
        return Err(loc.error(
            phases[out.len()].span(),
            "this phase comes after a landing phase",
            Some("land = true ends the mission: remove the phases after it, or move it last".to_string()),
        ));
    }
    Ok(Timeline { phases: out, min_separation_m })
}

/// A phase that fired.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseEvent {
    /// Its index in [`Timeline::phases`].
    pub phase: usize,
    /// When it fired, s.
    pub t_s: f64,
    /// When its transition ends (= `t_s` without a shape change), s.
    pub transition_end_s: f64,
}

/// The timeline during a flight: which phases fired, what to fly now.
#[derive(Clone, Debug)]
pub struct TimelineRunner {
    timeline: Timeline,
    initial: Vec<Offset>,
    next: usize,
    formed_since: Option<f64>,
    due_s: Option<f64>,
    active: Option<(usize, f64)>,
    busy_until_s: f64,
    held: Option<TrajectorySample>,
    landed: bool,
    events: Vec<PhaseEvent>,
}

impl TimelineRunner {
    /// Before the first tick; `initial` are the slots at t = 0 (NED).
    pub fn new(timeline: &Timeline, initial: &[Vector3<f64>]) -> Self {
        Self {
            timeline: timeline.clone(),
            initial: initial.iter().map(|o| Offset::fixed(*o)).collect(),
            next: 0,
            formed_since: None,
            due_s: None,
            active: None,
            busy_until_s: 0.0,
            held: None,
            landed: false,
            events: Vec::with_capacity(timeline.phases.len()),
        }
    }

    /// The leader's reference at `t_s`: the trajectory's, or where it stopped after a hold.
    pub fn reference(&self, t_s: f64, trajectory: &Trajectory) -> TrajectorySample {
        self.held.unwrap_or_else(|| trajectory.sample(t_s))
    }

    /// The offsets to fly at `t_s`, into `out` (one per vehicle).
    pub fn offsets(&self, t_s: f64, out: &mut [Offset]) {
        match self.active.and_then(|(k, t0)| self.timeline.phases[k].change.as_ref().map(|c| (c, t0))) {
            Some((c, t0)) => c.blend.eval(t_s - t0, out),
            None => out.copy_from_slice(&self.initial),
        }
    }

    /// After the tick at `t_s` whose formation error (against the slots flown) was `error_m`;
    /// `reference` is the leader reference flown at that tick. Fires at most one phase.
    pub fn observe(&mut self, t_s: f64, error_m: f64, reference: &TrajectorySample) {
        let Some(p) = self.timeline.phases.get(self.next) else { return };
        if t_s < self.busy_until_s - 1e-9 {
            self.formed_since = None;
            return;
        }
        if self.due_s.is_none() {
            self.due_s = match p.trigger {
                Trigger::At(at) | Trigger::Reached(at) => Some(at + p.delay_s),
                Trigger::Formed { within_m, for_s } => {
                    if error_m <= within_m {
                        let since = *self.formed_since.get_or_insert(t_s);
                        (t_s - since >= for_s - 1e-9).then_some(t_s + p.delay_s)
                    } else {
                        self.formed_since = None;
                        None
                    }
                }
            };
        }
        if self.due_s.is_some_and(|d| t_s >= d - 1e-9) {
            let end = t_s + p.change.as_ref().map_or(0.0, |c| c.blend.duration_s);
            self.events.push(PhaseEvent { phase: self.next, t_s, transition_end_s: end });
            if p.change.is_some() {
                self.active = Some((self.next, t_s));
                self.busy_until_s = end;
            }
            if p.hold {
                self.held = Some(TrajectorySample { position_m: reference.position_m, ..TrajectorySample::default() });
            }
            self.landed |= p.land;
            self.next += 1;
            self.formed_since = None;
            self.due_s = None;
        }
    }

    /// True once a landing phase fired.
    pub fn landed(&self) -> bool {
        self.landed
    }

    /// The phases fired so far.
    pub fn events(&self) -> &[PhaseEvent] {
        &self.events
    }
}
