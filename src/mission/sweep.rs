//! The mission's `[sweep]` table: the ranges `quadform sweep` draws each run from.
//!
//! ```toml
//! [sweep]
//! runs = 200                       # how many runs (default 100)
//! seed = 1                         # run k (0-based) has seed `seed + k` (default 1)
//! start = "box"                    # "box" (default), "swap" (head-on swaps) or "mission"
//! assign = "nearest"               # box starts: slots by "id" or "nearest" [default: the mission's]
//! box_m = [4.0, 4.0, 0.0]          # the start box's sides, m, NED [default: the slots' box]
//! start_spacing_m = 0.6            # no two box starts closer than this, m
//! swap_jitter_m = 0.05             # each swap start moved up to this, per axis, m
//! wind_speed_mps = [0.0, 3.0]      # the steady wind's horizontal speed, uniform in the range
//! wind_direction_deg = [0.0, 360.0]# where it blows towards, clockwise from north
//! gust_std_mps = [0.0, 1.0]        # the gusts' standard deviation, uniform in the range
//! gust_time_s = 2.0                # their correlation time [default: the mission's, else 2 s]
//! error_from_s = 5.0               # formation error figures from this time on [default: half the mission]
//! link_loss = [0.0, 0.2]           # with any link_*: each run flown by the commander in-process,
//! link_delay_ms = [0.0, 50.0]      #   through a link impaired both ways by values in these
//! link_jitter_ms = [0.0, 20.0]     #   ranges (the jitter at most the delay)
//! ```
//!
//! Every key is optional, and `quadform sweep`'s flags of the same names override them one by
//! one ([`SweepConfig::overlay`]). What a run does with them is [`crate::sweep::derive`]; the
//! reference is docs/sweep.md. Each value is checked here by the same function the flags go
//! through ([`check`]), so a bad value reads the same either way; in a file it is refused at its
//! `file:line:column`.

use nalgebra::Vector3;
use serde::Deserialize;

use super::exact::Exact;
use super::file::{Vec3, S};
use super::{Locator, MissionError, SlotAssign};

/// `[lo, hi]` as written.
pub type Pair = Exact<f64, 2>;

/// `[sweep]`, as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSection {
    #[serde(default)]
    pub runs: Option<S<i64>>,
    #[serde(default)]
    pub seed: Option<S<i64>>,
    #[serde(default)]
    pub start: Option<S<String>>,
    #[serde(default)]
    pub assign: Option<S<String>>,
    #[serde(default)]
    pub box_m: Option<S<Vec3>>,
    #[serde(default)]
    pub start_spacing_m: Option<S<f64>>,
    #[serde(default)]
    pub swap_jitter_m: Option<S<f64>>,
    #[serde(default)]
    pub wind_speed_mps: Option<S<Pair>>,
    #[serde(default)]
    pub wind_direction_deg: Option<S<Pair>>,
    #[serde(default)]
    pub gust_std_mps: Option<S<Pair>>,
    #[serde(default)]
    pub gust_time_s: Option<S<f64>>,
    #[serde(default)]
    pub error_from_s: Option<S<f64>>,
    #[serde(default)]
    pub link_loss: Option<S<Pair>>,
    #[serde(default)]
    pub link_delay_ms: Option<S<Pair>>,
    #[serde(default)]
    pub link_jitter_ms: Option<S<Pair>>,
}

/// Where each run's vehicles start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum StartMode {
    /// Uniform in a box (on the ground when the mission has one), at least `start_spacing_m`
    /// apart.
    #[default]
    Box,
    /// Head-on swaps: each vehicle hovers at the slot opposite its own (through the slots'
    /// centre), a little off it.
    Swap,
    /// Where the mission starts them (only the disturbances change).
    Mission,
}

impl StartMode {
    /// The name in `[sweep] start` and `--start`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Box => "box",
            Self::Swap => "swap",
            Self::Mission => "mission",
        }
    }
}

impl std::str::FromStr for StartMode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "box" => Ok(Self::Box),
            "swap" => Ok(Self::Swap),
            "mission" => Ok(Self::Mission),
            other => Err(format!("unknown start \"{other}\"; use \"box\", \"swap\" or \"mission\"")),
        }
    }
}

/// A closed range `[lo, hi]` a value is drawn from, uniformly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    pub lo: f64,
    pub hi: f64,
}

impl Range {
    /// The value at `u` ∈ [0, 1) of the way from `lo` to `hi`.
    pub fn at(&self, u: f64) -> f64 {
        self.lo + (self.hi - self.lo) * u
    }

    /// `lo,hi` (`lo` alone when they are equal), as the flags take it.
    pub fn flag_value(&self) -> String {
        if self.lo == self.hi {
            format!("{}", self.lo)
        } else {
            format!("{},{}", self.lo, self.hi)
        }
    }
}

/// The sweep's settings: each `None` is "not said here" (the next source, then the default).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SweepConfig {
    pub runs: Option<usize>,
    pub seed: Option<u64>,
    pub start: Option<StartMode>,
    /// How the followers take their slots from box starts (the mission's `[vehicles] assign`
    /// when not said).
    pub assign: Option<SlotAssign>,
    pub box_m: Option<Vector3<f64>>,
    pub start_spacing_m: Option<f64>,
    pub swap_jitter_m: Option<f64>,
    pub wind_speed_mps: Option<Range>,
    pub wind_direction_deg: Option<Range>,
    pub gust_std_mps: Option<Range>,
    pub gust_time_s: Option<f64>,
    pub error_from_s: Option<f64>,
    pub link_loss: Option<Range>,
    pub link_delay_ms: Option<Range>,
    pub link_jitter_ms: Option<Range>,
}

/// The number of runs when nobody says.
pub const DEFAULT_RUNS: usize = 100;
/// The first run's seed when nobody says.
pub const DEFAULT_SEED: u64 = 1;
/// How far a swap start is moved, per axis, when nobody says, m.
pub const DEFAULT_SWAP_JITTER_M: f64 = 0.05;
/// The gusts' correlation time when neither the sweep nor the mission gives one, s.
pub const DEFAULT_GUST_TIME_S: f64 = 2.0;
/// At most this many runs.
pub const MAX_RUNS: usize = 1_000_000;

impl SweepConfig {
    /// `self` with every value `over` says replacing its own.
    pub fn overlay(self, over: &SweepConfig) -> SweepConfig {
        SweepConfig {
            runs: over.runs.or(self.runs),
            seed: over.seed.or(self.seed),
            start: over.start.or(self.start),
            assign: over.assign.or(self.assign),
            box_m: over.box_m.or(self.box_m),
            start_spacing_m: over.start_spacing_m.or(self.start_spacing_m),
            swap_jitter_m: over.swap_jitter_m.or(self.swap_jitter_m),
            wind_speed_mps: over.wind_speed_mps.or(self.wind_speed_mps),
            wind_direction_deg: over.wind_direction_deg.or(self.wind_direction_deg),
            gust_std_mps: over.gust_std_mps.or(self.gust_std_mps),
            gust_time_s: over.gust_time_s.or(self.gust_time_s),
            error_from_s: over.error_from_s.or(self.error_from_s),
            link_loss: over.link_loss.or(self.link_loss),
            link_delay_ms: over.link_delay_ms.or(self.link_delay_ms),
            link_jitter_ms: over.link_jitter_ms.or(self.link_jitter_ms),
        }
    }

    /// Whether any link range is given: then each run is flown by the commander and simulated
    /// MAVLink vehicles in-process, through that run's impaired link, as `simulate --link-*`.
    pub fn draws_link(&self) -> bool {
        self.link_loss.is_some() || self.link_delay_ms.is_some() || self.link_jitter_ms.is_some()
    }

    /// How many runs.
    pub fn run_count(&self) -> usize {
        self.runs.unwrap_or(DEFAULT_RUNS)
    }

    /// The seed of run `index` (0-based): the first seed plus the index.
    pub fn run_seed(&self, index: usize) -> u64 {
        self.seed.unwrap_or(DEFAULT_SEED).wrapping_add(index as u64)
    }

    /// The start mode.
    pub fn start_mode(&self) -> StartMode {
        self.start.unwrap_or_default()
    }

    /// Whether any wind range is given (the mission's own wind is kept otherwise).
    pub fn draws_wind(&self) -> bool {
        self.wind_speed_mps.is_some() || self.wind_direction_deg.is_some() || self.gust_std_mps.is_some()
    }

    /// Why this sweep cannot be run on a mission of `duration_s` whose vehicles have
    /// `drag_coefficient_nspm`, if it cannot (the flags' check; the file's is at its keys).
    pub fn refusal(&self, duration_s: f64, drag_coefficient_nspm: f64) -> Option<String> {
        if let Some(t) = self.error_from_s.filter(|&t| t >= duration_s) {
            return Some(format!("error_from_s = {t} is not before the mission's end ({duration_s} s)"));
        }
        let windy = self.wind_speed_mps.is_some_and(|r| r.hi > 0.0) || self.gust_std_mps.is_some_and(|r| r.hi > 0.0);
        (windy && drag_coefficient_nspm == 0.0).then(|| {
            "a wind range would do nothing: the mission's vehicles have no drag (use a realistic [profile])".to_string()
        })
    }
}

/// `assign`: `"id"` or `"nearest"`, as `[vehicles] assign`.
pub fn parse_assign(s: &str) -> Result<SlotAssign, String> {
    match s {
        "id" => Ok(SlotAssign::Id),
        "nearest" => Ok(SlotAssign::Nearest),
        other => Err(format!("unknown assign \"{other}\"; use \"id\" or \"nearest\"")),
    }
}

/// The checks on each value, shared by `[sweep]` and the flags: `Ok` the value, or the
/// problem and a hint.
pub mod check {
    use super::Range;

    type Checked<T> = Result<T, (String, String)>;

    fn problem<T>(message: String, hint: &str) -> Checked<T> {
        Err((message, hint.to_string()))
    }

    /// `runs`: 1 to [`super::MAX_RUNS`].
    pub fn runs(x: i64) -> Checked<usize> {
        match usize::try_from(x) {
            Ok(n) if (1..=super::MAX_RUNS).contains(&n) => Ok(n),
            _ => problem(format!("runs = {x} is not a number of runs"), "use 1 to 1000000"),
        }
    }

    /// `seed`: a whole number ≥ 0.
    pub fn seed(x: i64) -> Checked<u64> {
        u64::try_from(x).or_else(|_| {
            problem(format!("seed must be a whole number ≥ 0, got {x}"), "run k (from 0) has seed `seed + k`")
        })
    }

    /// A length that may be zero.
    pub fn length(what: &str, x: f64) -> Checked<f64> {
        if x.is_finite() && x >= 0.0 {
            Ok(x)
        } else {
            problem(format!("{what} must be a finite length ≥ 0, got {x}"), "in metres")
        }
    }

    /// A length or time that must be positive.
    pub fn positive(what: &str, x: f64, hint: &str) -> Checked<f64> {
        if x.is_finite() && x > 0.0 {
            Ok(x)
        } else {
            problem(format!("{what} must be positive, got {x}"), hint)
        }
    }

    /// The start box's sides.
    pub fn box_m(x: [f64; 3]) -> Checked<nalgebra::Vector3<f64>> {
        if x.iter().all(|v| v.is_finite() && *v >= 0.0) {
            Ok(nalgebra::Vector3::new(x[0], x[1], x[2]))
        } else {
            problem(
                format!("box_m must hold three finite lengths ≥ 0, got {x:?}"),
                "the start box's sides north, east, down, m, centred on the slots' centre",
            )
        }
    }

    /// A range `[lo, hi]` with `min ≤ lo ≤ hi ≤ max`.
    pub fn range(what: &str, [lo, hi]: [f64; 2], min: f64, max: f64, hint: &str) -> Checked<Range> {
        if !(lo.is_finite() && hi.is_finite()) {
            return problem(format!("{what} must hold two finite numbers, got [{lo}, {hi}]"), hint);
        }
        if lo > hi {
            return problem(format!("{what} = [{lo}, {hi}] runs backwards"), "write [lo, hi] with lo ≤ hi");
        }
        if lo < min || hi > max {
            return problem(format!("{what} = [{lo}, {hi}] is outside {min} to {max}"), hint);
        }
        Ok(Range { lo, hi })
    }

    /// `wind_speed_mps`.
    pub fn wind_speed(x: [f64; 2]) -> Checked<Range> {
        range("wind_speed_mps", x, 0.0, 50.0, "the steady wind's horizontal speed, m/s, e.g. [0.0, 3.0]")
    }

    /// `wind_direction_deg`.
    pub fn wind_direction(x: [f64; 2]) -> Checked<Range> {
        let r = range(
            "wind_direction_deg",
            x,
            -360.0,
            720.0,
            "where the wind blows towards, degrees clockwise from north, e.g. [0.0, 360.0]",
        )?;
        if r.hi - r.lo > 360.0 {
            return problem(
                format!("wind_direction_deg = [{}, {}] spans more than a full turn", r.lo, r.hi),
                "at most 360° from lo to hi",
            );
        }
        Ok(r)
    }

    /// `link_loss`: probabilities.
    pub fn link_loss(x: [f64; 2]) -> Checked<Range> {
        range("link_loss", x, 0.0, 1.0, "the probability that a datagram is lost, each way, e.g. [0.0, 0.2]")
    }

    /// `link_delay_ms` and `link_jitter_ms`.
    pub fn link_ms(what: &str, x: [f64; 2]) -> Checked<Range> {
        range(what, x, 0.0, 10_000.0, "milliseconds added to each datagram, each way, e.g. [0.0, 50.0]")
    }

    /// `gust_std_mps`.
    pub fn gust_std(x: [f64; 2]) -> Checked<Range> {
        range("gust_std_mps", x, 0.0, 20.0, "the gusts' standard deviation per axis, m/s, e.g. [0.0, 1.0]")
    }
}

/// Validate `[sweep]` (absent: nothing said). `duration_s` and `drag_coefficient_nspm` are the
/// mission's: an error window must start before the end, a wind needs drag to act.
pub(super) fn sweep(
    loc: &Locator,
    section: Option<&S<SweepSection>>,
    duration_s: f64,
    drag_coefficient_nspm: f64,
) -> Result<SweepConfig, MissionError> {
    let Some(section) = section else {
        return Ok(SweepConfig::default());
    };
    let s = section.get_ref();
    let at = |span: std::ops::Range<usize>| {
        move |(message, hint): (String, String)| loc.error(span.clone(), message, Some(hint))
    };
    let mut c = SweepConfig::default();
    if let Some(v) = &s.runs {
        c.runs = Some(check::runs(*v.get_ref()).map_err(at(v.span()))?);
    }
    if let Some(v) = &s.seed {
        c.seed = Some(check::seed(*v.get_ref()).map_err(at(v.span()))?);
    }
    if let Some(v) = &s.start {
        c.start = Some(v.get_ref().parse().map_err(|e: String| {
            loc.error(
                v.span(),
                e,
                Some("box: random starts in a box; swap: head-on swaps; mission: the mission's starts".to_string()),
            )
        })?);
    }
    if let Some(v) = &s.assign {
        c.assign = Some(parse_assign(v.get_ref()).map_err(|e| {
            loc.error(
                v.span(),
                e,
                Some("id: follower slots in id order; nearest: given anew from each run's box starts".to_string()),
            )
        })?);
    }
    if let Some(v) = &s.box_m {
        c.box_m = Some(check::box_m(v.get_ref().0).map_err(at(v.span()))?);
    }
    if let Some(v) = &s.start_spacing_m {
        c.start_spacing_m = Some(
            check::positive("start_spacing_m", *v.get_ref(), "the closest two box starts may be, m, e.g. 0.6")
                .map_err(at(v.span()))?,
        );
    }
    if let Some(v) = &s.swap_jitter_m {
        c.swap_jitter_m = Some(check::length("swap_jitter_m", *v.get_ref()).map_err(at(v.span()))?);
    }
    if let Some(v) = &s.wind_speed_mps {
        c.wind_speed_mps = Some(check::wind_speed(v.get_ref().0).map_err(at(v.span()))?);
    }
    if let Some(v) = &s.wind_direction_deg {
        c.wind_direction_deg = Some(check::wind_direction(v.get_ref().0).map_err(at(v.span()))?);
    }
    if let Some(v) = &s.gust_std_mps {
        c.gust_std_mps = Some(check::gust_std(v.get_ref().0).map_err(at(v.span()))?);
    }
    if let Some(v) = &s.gust_time_s {
        c.gust_time_s = Some(
            check::positive("gust_time_s", *v.get_ref(), "the gusts' correlation time, s, e.g. 2.0")
                .map_err(at(v.span()))?,
        );
    }
    if let Some(v) = &s.link_loss {
        c.link_loss = Some(check::link_loss(v.get_ref().0).map_err(at(v.span()))?);
    }
    if let Some(v) = &s.link_delay_ms {
        c.link_delay_ms = Some(check::link_ms("link_delay_ms", v.get_ref().0).map_err(at(v.span()))?);
    }
    if let Some(v) = &s.link_jitter_ms {
        c.link_jitter_ms = Some(check::link_ms("link_jitter_ms", v.get_ref().0).map_err(at(v.span()))?);
    }
    if let Some(v) = &s.error_from_s {
        let t = check::length("error_from_s", *v.get_ref()).map_err(at(v.span()))?;
        if t >= duration_s {
            return Err(loc.error(
                v.span(),
                format!("error_from_s = {t} is not before the mission's end ({duration_s} s)"),
                Some("the formation error figures are taken from this time to the end".to_string()),
            ));
        }
        c.error_from_s = Some(t);
    }
    if drag_coefficient_nspm == 0.0 {
        let windy = [(&s.wind_speed_mps, c.wind_speed_mps), (&s.gust_std_mps, c.gust_std_mps)]
            .into_iter()
            .find(|(_, r)| r.is_some_and(|r| r.hi > 0.0));
        if let Some((Some(key), _)) = windy {
            return Err(loc.error(
                key.span(),
                "this wind would do nothing: the vehicle has no drag",
                Some(
                    "the wind acts through drag; use a [profile] kind = \"realistic\" or set its drag_coefficient_nspm"
                        .to_string(),
                ),
            ));
        }
    }
    Ok(c)
}
