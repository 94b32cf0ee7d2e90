//! The separation filter: a pairwise control barrier function on every pair's distance,
//! counting the braking distance the vehicles' acceleration limits allow, applied to each
//! vehicle's commanded acceleration.
//!
//! For a pair `i, j` with `p = p_i − p_j`, `d = ‖p‖`, `n = p / d`, `v = v_i − v_j`,
//! `ḋ = n·v`, closing speed `s = max(−ḋ, 0)`, separation `D` and relative braking
//! acceleration `A` (each vehicle brakes at `A/2`):
//! ```text
//! s' = s + a_c τ                                 (closing speed once the lag τ has passed)
//! h  = (d − D) − s τ − a_c τ²/2 − s'² / (2A)      (distance left after the lag and braking)
//! ḣ + γ h ≥ 0  ⟺  n·(a_i − a_j) ≥ (s − γ h) / (s'/A + τ) − w,   w = (‖v‖² − ḋ²) / d ≥ 0
//! ```
//! (`d̈ = n·(a_i − a_j) + w`; `a_c ≥ 0` is the closing part of the relative acceleration
//! commanded at the previous tick, which runs on for the lag `τ` — the tick, the attitude
//! loop's turn — before a new command takes effect, taken as constant in `ḣ`). `h ≥ 0` means
//! the pair can still stop before `D` at `A`; the constraint keeps it so. Decentralised: each vehicle takes half, `n·(a_i − a_0) ≥ L/2` and
//! `−n·(a_j − a_0) ≥ L/2`, around a common acceleration `a_0` that every vehicle knows (the
//! leader's reference: a formation accelerating as a whole, on a circle, has nothing to undo),
//! so a vehicle needs only its neighbours' positions and velocities, never their commands, and
//! the central commander, `fly` and every `agent` compute the same thing.
//!
//! Each vehicle's constraints are half-spaces on its own acceleration. The command is moved
//! onto them by a few passes of sequential projections, each pass followed by the vehicle's
//! saturation ([`ThrustLimits::apply`]); if that does not satisfy them (the nominal command
//! wants more than the limits leave), the nominal part is halved until it does, down to the
//! corrections alone, which fit in the limits by the choice of `A` ([`braking_accel_mps2`]).
//!
//! **Tie-break.** Each correction is not applied along `n` but along `n` turned by
//! [`SeparationConfig::tie_break_rad`] about the world down axis (the same sense for every
//! pair), scaled so that its component along `n` is what the constraint needs. Two vehicles
//! meeting head-on then both sidestep to their right, and a ring of vehicles swapping across
//! a circle turns into a roundabout instead of a standstill.
//!
//! **Margin.** `D` in `h` is the separation plus [`SeparationConfig::margin_m`] (ε): the
//! continuous condition above does not see the command held for a tick or a squeeze.
//!
//! **Squeeze.** A vehicle takes all of a pair's constraint
//! ([`SeparationConfig::squeeze_share`]) instead of half when the other vehicle is squeezed:
//! pushed away from it and, within 60° ([`SQUEEZE_COS`]) of the opposite side, back towards
//! it by a third vehicle. The squeezed vehicle cannot do its half of both; its free
//! neighbours cover it. Computed from the states alone, like everything else here.
//!
//! **Inactive far apart.** A pair whose `h` exceeds [`SeparationConfig::activation_m`]
//! (tested first without a square root) contributes nothing, and a constraint the command
//! already satisfies changes nothing: with no pair active the command is returned untouched,
//! bit for bit.
//!
//! Pure and allocation-free: the caller owns the scratch ([`Filter`]).

use nalgebra::Vector3;

use super::saturation::ThrustLimits;

/// How the filter is tuned (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeparationConfig {
    /// `D`: no two vehicles closer, m (the mission's `[limits] min_separation_m`).
    pub min_separation_m: f64,
    /// `γ`, 1/s: how fast `h` may shrink towards 0.
    pub gamma_per_s: f64,
    /// `τ`, s: the latency between a command and the acceleration it produces (the tick, the
    /// attitude loop's response), counted as distance travelled at the closing speed.
    pub lag_s: f64,
    /// A pair with `h` above this is not considered at all, m.
    pub activation_m: f64,
    /// The turn of each correction about the world down axis, rad (negative: to the right).
    pub tie_break_rad: f64,
    /// Projection passes per vehicle per tick (at most: they stop once every constraint holds).
    pub passes: usize,
    /// `ε`, m: the barrier plans for `D + ε`, a margin for what a continuous-time condition
    /// does not see (the command held for a tick, the attitude loop's turn, a squeeze).
    pub margin_m: f64,
    /// `β`: the share of a pair's constraint each vehicle takes (½: exactly the pair's; more
    /// makes each vehicle cover part of a neighbour that cannot do its half).
    pub share: f64,
    /// The share a vehicle takes of its pair with a squeezed neighbour (see [`Filter`]).
    pub squeeze_share: f64,
    /// Whether each vehicle also counts its own nominal of this tick in the run-on `a_c`
    /// (against its neighbour's flown and previous accelerations). Off by default: it ends the
    /// take-off chatter (shape-line `id`: 0 runs in 1,000 below D instead of 14) but holds a
    /// vehicle whose nominal pulls it back towards a neighbour (shape-grid `id`: 158 runs in
    /// 1,000 not formed, 143 with the leader held; swap-8: 80 of 200 formed), docs/separation.md.
    pub own_nominal: bool,
    /// Whether the leader is the formation's anchor: not filtered, each follower taking the
    /// whole of its pair with it and braking alone (see [`Filter::vehicle`]); the mission's
    /// `[limits] separation_anchor_leader`, off by default (the leader takes its half). On for
    /// a tight formation round its leader flown over a late link (paper-udp): there a
    /// correction on the leader moved every follower's slot with it and shook the formation
    /// (docs/separation.md, "Over a lossy link"); off for form-ups from random starts, where a
    /// follower braking alone for the leader comes closer (the 200-run sweeps).
    pub anchor_leader: bool,
    /// `α`, rad/s²: how fast the vehicle can turn its thrust axis (its torque over its
    /// inertia about roll and pitch; ∞: at once, the lag `τ` alone). With it, a pair's lag is
    /// `τ` plus the time the more tilted of the two needs beyond a level vehicle to swing its
    /// thrust from where it points (or will point before it can stop turning) to its braking
    /// direction ([`swing_lag_s`]): a vehicle tilted hard at its neighbour does not brake after
    /// `τ` (docs/separation.md, "The vehicle model").
    pub turn_accel_radps2: f64,
    /// `κ`: the share of the swing's extra time counted as lag (1: the bang-bang swing's half,
    /// the acceleration's mean crossing).
    pub swing_factor: f64,
    /// The vertical tie-break: the tangent of the climb (for one of a pair: the even index of
    /// two of different parity, else the lower) or descent (for the other) added to each
    /// correction's direction once a vehicle has been held by the filter for
    /// [`Self::vertical_after_ticks`] ticks in a row. A ring of vehicles swapping across its
    /// centre jams level, each held by its two neighbours, and the horizontal tie-break alone
    /// turns the jam round without opening it; pairs sliding apart vertically do open it
    /// (docs/separation.md, "The vertical tie-break"). 0: off.
    pub vertical_tie_break: f64,
    /// Ticks a vehicle must have been held in a row before its corrections take the vertical
    /// tie-break (a form-up's passing corrections do not: near the ground a descent costs the
    /// climb its thrust).
    pub vertical_after_ticks: u32,
    /// The ground's NED `z`, m (the mission's `[ground] z_m`; `None`: no ground). A vehicle
    /// lower than [`DESCENT_CLEARANCE_M`] above it keeps its tie-break corrections level
    /// instead of descending: one that touches down stops dead, against the filter's model
    /// of it moving on (shape-ring `id` seed 118, 0.729 m, docs/separation.md).
    pub ground_z_m: Option<f64>,
}

impl SeparationConfig {
    /// The defaults for a separation of `min_separation_m`.
    pub fn new(min_separation_m: f64) -> Self {
        Self {
            min_separation_m,
            gamma_per_s: DEFAULT_GAMMA_PER_S,
            lag_s: DEFAULT_LAG_S,
            activation_m: DEFAULT_ACTIVATION_M.max(0.5 * min_separation_m),
            tie_break_rad: -DEFAULT_TIE_BREAK_DEG.to_radians(),
            passes: DEFAULT_PASSES,
            margin_m: DEFAULT_MARGIN_M,
            share: DEFAULT_SHARE,
            squeeze_share: DEFAULT_SQUEEZE_SHARE,
            own_nominal: false,
            anchor_leader: false,
            turn_accel_radps2: f64::INFINITY,
            swing_factor: DEFAULT_SWING_FACTOR,
            vertical_tie_break: DEFAULT_VERTICAL_TIE_BREAK,
            vertical_after_ticks: vertical_after_ticks(50.0),
            ground_z_m: None,
        }
    }
}

/// How many candidates for each vehicle's acceleration over the lag [`Filter::vehicle`] takes:
/// the one flown now, the one commanded at the previous tick, the nominal of this tick
/// (counted only by the vehicle itself, and only with [`SeparationConfig::own_nominal`]: see
/// [`Filter::vehicle`]), and the one it will fly at the tilt it reaches before it can stop
/// turning ([`stop_turn_accel`]; the flown one again for a vehicle that turns at once).
pub const COMMITTED: usize = 4;

/// `κ`.
pub const DEFAULT_SWING_FACTOR: f64 = 1.0;

/// The acceleration a vehicle flying `flown_mps2` (NED, its thrust along its body axis) will
/// fly once it has stopped turning: its thrust axis turning at `axis_rate_radps` (the rate
/// of the thrust direction, world frame, rad/s along the direction it turns to), braked at
/// `turn_accel_radps2`, turns on by `ω²/(2α)` first. The thrust's size is kept. A vehicle
/// that does not turn, or turns at once (α = ∞), keeps `flown_mps2`.
pub fn stop_turn_accel(
    flown_mps2: &Vector3<f64>,
    axis_rate_radps: &Vector3<f64>,
    turn_accel_radps2: f64,
    gravity_mps2: f64,
) -> Vector3<f64> {
    let omega = axis_rate_radps.norm();
    if !(turn_accel_radps2.is_finite() && turn_accel_radps2 > 0.0 && omega > 1e-9) {
        return *flown_mps2;
    }
    // The thrust vector (m/s², "up"), from a = g·e3 − u.
    let u = Vector3::new(-flown_mps2.x, -flown_mps2.y, gravity_mps2 - flown_mps2.z);
    let size = u.norm();
    if size.is_nan() || size <= 1e-9 {
        return *flown_mps2;
    }
    let axis = u / size;
    // The turn's direction, orthogonal to the axis.
    let dir = axis_rate_radps - axis * axis.dot(axis_rate_radps);
    let dn = dir.norm();
    if dn.is_nan() || dn <= 1e-9 {
        return *flown_mps2;
    }
    let phi = (omega * omega / (2.0 * turn_accel_radps2)).min(std::f64::consts::FRAC_PI_2);
    let turned = (axis * phi.cos() + dir / dn * phi.sin()) * size;
    Vector3::new(-turned.x, -turned.y, gravity_mps2 - turned.z)
}

/// The lag beyond `τ` a vehicle flying (or about to fly) `accel_mps2` needs before it brakes
/// away from a neighbour along `n` (unit, from the neighbour to it) at `brake_mps2`, s: its
/// thrust axis swings from where the acceleration points it to the braking one, bang-bang at
/// `α`, in `2√(Δθ/α)`, and the acceleration crosses over half way (`√(Δθ/α)`). `τ` already
/// holds a level vehicle's swing, so only what this one needs beyond it is counted:
/// `κ (√(Δθ/α) − √(Δθ₀/α))`, `Δθ₀` the level vehicle's swing. 0 for a vehicle that turns at
/// once.
pub fn swing_lag_s(
    config: &SeparationConfig,
    accel_mps2: &Vector3<f64>,
    n: &Vector3<f64>,
    brake_mps2: f64,
    gravity_mps2: f64,
) -> f64 {
    let alpha = config.turn_accel_radps2;
    if !(alpha.is_finite() && alpha > 0.0) {
        return 0.0;
    }
    let g = gravity_mps2;
    let thrust = |a: &Vector3<f64>| Vector3::new(-a.x, -a.y, g - a.z);
    let braking = thrust(&(n * brake_mps2));
    let angle = |u: &Vector3<f64>| {
        let (nu, nb) = (u.norm(), braking.norm());
        if nu > 1e-9 && nb > 1e-9 {
            (u.dot(&braking) / (nu * nb)).clamp(-1.0, 1.0).acos()
        } else {
            0.0
        }
    };
    let swing = angle(&thrust(accel_mps2));
    let level = angle(&Vector3::new(0.0, 0.0, g));
    let extra = config.swing_factor * ((swing / alpha).sqrt() - (level / alpha).sqrt());
    if extra.is_finite() {
        extra.max(0.0)
    } else {
        0.0
    }
}

/// `ε`, m.
pub const DEFAULT_MARGIN_M: f64 = 0.05;
/// `β`.
pub const DEFAULT_SHARE: f64 = 0.5;
/// The share of a pair with a squeezed neighbour.
pub const DEFAULT_SQUEEZE_SHARE: f64 = 1.0;
/// A neighbour `j` of `i` is squeezed when another vehicle pushes it back towards `i` within
/// this cosine of `i`'s push (the normal of `(j, k)` against that of `(i, j)`: 60°).
pub const SQUEEZE_COS: f64 = 0.5;

/// `γ`, 1/s.
pub const DEFAULT_GAMMA_PER_S: f64 = 6.0;
/// `τ`, s.
pub const DEFAULT_LAG_S: f64 = 0.1;
/// Activation margin on `h`, m (at least half the separation).
pub const DEFAULT_ACTIVATION_M: f64 = 0.5;
/// The tie-break's turn, degrees (applied to the right).
pub const DEFAULT_TIE_BREAK_DEG: f64 = 20.0;
/// Projection passes.
pub const DEFAULT_PASSES: usize = 4;
/// The vertical tie-break's slope, tan(21.8°) ([`SeparationConfig::vertical_tie_break`]).
pub const DEFAULT_VERTICAL_TIE_BREAK: f64 = 0.4;
/// Held this long before the vertical tie-break, s ([`vertical_after_ticks`]).
pub const DEFAULT_VERTICAL_AFTER_S: f64 = 0.8;

/// [`DEFAULT_VERTICAL_AFTER_S`] in ticks of a tick rate, at least one
/// ([`SeparationConfig::vertical_after_ticks`]; [`SeparationConfig::new`] takes 50 Hz).
pub fn vertical_after_ticks(control_rate_hz: f64) -> u32 {
    let ticks = (DEFAULT_VERTICAL_AFTER_S * control_rate_hz).round();
    if ticks.is_finite() {
        ticks.clamp(1.0, f64::from(u32::MAX)) as u32
    } else {
        1
    }
}
/// Height above the ground below which the vertical tie-break does not descend, m
/// ([`SeparationConfig::ground_z_m`]).
pub const DESCENT_CLEARANCE_M: f64 = 1.0;
/// How much lower than the vehicle's tilt limit a filtered command's tilt is capped, degrees
/// ([`filter_limits`]).
pub const FILTER_TILT_MARGIN_DEG: f64 = 15.0;
/// The share of a vehicle's acceleration capability the filter counts on for braking.
pub const BRAKE_FRACTION: f64 = 0.5;
/// The braking acceleration counted on for a vehicle without limits (the ideal profile), m/s².
pub const UNLIMITED_BRAKE_MPS2: f64 = 5.0;

/// The acceleration a vehicle can surely brake at, in any direction, while hovering, m/s²:
/// [`BRAKE_FRACTION`] of the least of its horizontal room (tilt and thrust), its climb and
/// its descent acceleration.
pub fn braking_accel_mps2(limits: &ThrustLimits) -> f64 {
    if limits.is_unlimited() {
        return UNLIMITED_BRAKE_MPS2;
    }
    let g = limits.gravity_mps2;
    let u_max = limits.accel_max_mps2;
    let horizontal = (g * limits.tan_tilt_max).min(((u_max - g).max(0.0) * (u_max + g)).sqrt());
    let climb = u_max - g;
    let descend = g - limits.vertical_min_mps2;
    let cap = horizontal.min(climb).min(descend);
    if cap.is_finite() && cap > 0.0 {
        BRAKE_FRACTION * cap
    } else {
        // A vehicle that cannot hover with room to spare: brake at a token rate (and saturate).
        0.1 * g
    }
}

/// One constraint on a vehicle's acceleration: `normal · a ≥ bound_mps2`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HalfSpace {
    /// Unit vector from the other vehicle towards this one.
    pub normal: Vector3<f64>,
    /// The least acceleration away from the other vehicle, m/s².
    pub bound_mps2: f64,
    /// The vertical part of the correction's direction, per unit of its horizontal one
    /// (negative: up, NED), [`SeparationConfig::vertical_tie_break`]; 0 for a level correction.
    pub lift: f64,
}

/// The barrier `h` of a pair, m (see the module docs), from the relative position `p_m`
/// (this vehicle minus the other) and relative velocity `v_mps`.
pub fn barrier_m(config: &SeparationConfig, relative_accel_mps2: f64, p_m: &Vector3<f64>, v_mps: &Vector3<f64>) -> f64 {
    let d = p_m.norm();
    let closing = if d > 0.0 { (-p_m.dot(v_mps) / d).max(0.0) } else { v_mps.norm() };
    d - config.min_separation_m
        - config.margin_m
        - closing * closing / (2.0 * relative_accel_mps2)
        - config.lag_s * closing
}

/// This vehicle's half of the pair's constraint, or `None` when the pair is far enough apart
/// not to be considered (`h` above the activation margin). `p_m = p_i − p_j`,
/// `v_mps = v_i − v_j`, `committed_mps2`: candidates for `a_i − a_j` over the lag `τ` (what
/// runs on before a new command takes effect: the acceleration flown now, and the one
/// commanded at the previous tick, which the attitude loop is turning to), of which the most
/// closing is counted as `a_c`; `relative_accel_mps2` is `A`,
/// the same for both vehicles of the pair (so that each computes the same `L`: the sum of the
/// two halves is the pair's constraint).
pub fn half_constraint(
    config: &SeparationConfig,
    relative_accel_mps2: f64,
    p_m: &Vector3<f64>,
    v_mps: &Vector3<f64>,
    committed_mps2: &[Vector3<f64>],
) -> Option<HalfSpace> {
    let a = relative_accel_mps2;
    let (tau, gamma) = (config.lag_s, config.gamma_per_s);
    // Cheap reject first: with S = ‖v‖ + τ‖a_c‖ (the closing speed the lag can reach),
    // h ≥ d − D − τS − S²/(2A) − ½τ²‖a_c‖ ≥ d − D − S²/A − τ²A/2 − ½τ²‖a_c‖ (AM–GM), and
    // S² ≤ 2‖v‖² + 2τ²‖a_c‖².
    let d2 = p_m.norm_squared();
    let v2 = v_mps.norm_squared();
    let c2 = committed_mps2.iter().map(Vector3::norm_squared).fold(0.0, f64::max);
    let s2 = 2.0 * v2 + 2.0 * tau * tau * c2;
    // The run-on's own distance, ½τ²‖a_c‖ ≤ τ²(‖a_c‖²/A + A)/4 (AM–GM again).
    let run_on = 0.25 * tau * tau * (c2 / a + a);
    let reach = config.min_separation_m + config.margin_m + config.activation_m + s2 / a + 0.5 * tau * tau * a + run_on;
    if !(d2.is_finite() && reach.is_finite()) || d2 > reach * reach {
        return None; // far apart (or NaN: nothing to say about a vehicle with no state)
    }
    let d = d2.sqrt();
    if d <= 1e-9 {
        // Coincident: no direction to push along; pick north deterministically by the order of
        // the caller (the other vehicle gets the opposite normal, −p).
        return Some(HalfSpace {
            normal: Vector3::x(),
            bound_mps2: gamma * config.min_separation_m / tau.max(1e-3),
            lift: 0.0,
        });
    }
    let n = p_m / d;
    let d_dot = n.dot(v_mps);
    let s = (-d_dot).max(0.0);
    // The closing acceleration already flown or commanded, which the lag lets run on.
    let a_c = committed_mps2.iter().map(|c| -n.dot(c)).fold(0.0, f64::max);
    let s_lag = s + a_c * tau;
    let h = d - config.min_separation_m - config.margin_m - tau * s - 0.5 * a_c * tau * tau - s_lag * s_lag / (2.0 * a);
    if h > config.activation_m {
        return None;
    }
    let w = ((v2 - d_dot * d_dot) / d).max(0.0);
    let bound = (s - gamma * h) / (s_lag / a + tau).max(1e-6) - w;
    if !bound.is_finite() {
        return None;
    }
    Some(HalfSpace { normal: n, bound_mps2: config.share * bound, lift: 0.0 })
}

/// The largest relative closing acceleration `c` a pair may fly over the lag `lag_s` and still
/// stop before `D + ε` at `relative_accel_mps2` (`A`): the root of
/// `h(c) = (d − D − ε) − s·τ − c·τ²/2 − (s + c·τ)²/(2A) = 0`, 0 when the pair is already
/// inside its braking distance with no closing acceleration (the barrier then brakes it).
/// `p_m`, `v_mps`: this vehicle minus the other. `None` for a pair with no state.
///
/// The barrier's constraint counts the closing acceleration already flown or commanded; a
/// command it lets through is counted only from the next tick on, and a saturated take-off
/// command passed every other tick (the chatter, docs/separation.md). The cap is on the
/// command itself: each vehicle keeps the closing part of its own command (relative to the
/// formation's `a_0`) within half of `c`, so that whatever it issues now, held over the lag,
/// leaves the pair its braking distance. It only ever limits a closing command: it never pushes
/// a vehicle away (unlike counting the nominal in the barrier, which did, and held vehicles off
/// their slots).
pub fn run_on_cap(
    config: &SeparationConfig,
    relative_accel_mps2: f64,
    p_m: &Vector3<f64>,
    v_mps: &Vector3<f64>,
    lag_s: f64,
) -> Option<f64> {
    let d = p_m.norm();
    if !(d.is_finite() && v_mps.iter().all(|x| x.is_finite())) {
        return None;
    }
    let a = relative_accel_mps2;
    let tau = lag_s;
    // Signed: a pair moving apart has that much more room before it closes.
    let s = if d > 1e-9 { -p_m.dot(v_mps) / d } else { v_mps.norm() };
    let room = d - config.min_separation_m - config.margin_m;
    if s < 0.0 {
        // Still opening at the end of the lag: no braking distance to count.
        let linear = 2.0 * (room - s * tau) / (tau * tau);
        if s + linear * tau <= 0.0 {
            return linear.is_finite().then_some(linear.max(0.0));
        }
    }
    let qa = tau * tau / (2.0 * a);
    let qb = 0.5 * tau * tau + s * tau / a;
    let qc = s * s / (2.0 * a) + s * tau - room;
    if qc >= 0.0 {
        return Some(0.0);
    }
    let c = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
    c.is_finite().then_some(c.max(0.0))
}

/// Beyond this distance the run-on cap cannot bind on a vehicle with `limits` (its
/// largest closing acceleration, twice for the pair, flown over the longest lag), m.
fn cap_reach_m(
    config: &SeparationConfig,
    relative_accel_mps2: f64,
    limits: &ThrustLimits,
    v_mps: &Vector3<f64>,
) -> f64 {
    let c = 2.0 * limits.accel_max_mps2.max(limits.gravity_mps2 * limits.tan_tilt_max);
    let tau = config.lag_s
        + config.swing_factor.max(0.0) * (std::f64::consts::PI / config.turn_accel_radps2.max(1e-9)).sqrt();
    let v = v_mps.norm();
    let sl = v + c * tau;
    config.min_separation_m + config.margin_m + v * tau + 0.5 * c * tau * tau + sl * sl / (2.0 * relative_accel_mps2)
}

/// `v` turned by `angle_rad` about the world down axis (NED z): positive turns north to east.
#[inline]
pub fn turn_about_down(v: &Vector3<f64>, angle_rad: f64) -> Vector3<f64> {
    let (s, c) = angle_rad.sin_cos();
    Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
}

/// Move `a` onto the half-space along the tie-broken normal; true when it moved.
#[inline]
pub fn project(a: &mut Vector3<f64>, hs: &HalfSpace, tie_break_rad: f64) -> bool {
    let gap = hs.bound_mps2 - hs.normal.dot(a);
    if gap.is_nan() || gap <= 0.0 {
        return false;
    }
    let mut m = turn_about_down(&hs.normal, tie_break_rad);
    if hs.lift != 0.0 {
        m.z += hs.lift;
        m /= m.norm();
    }
    let along = hs.normal.dot(&m);
    // ≥ cos(tie-break) for a horizontal normal, 1 for a vertical one.
    *a += m * (gap / along.max(1e-3));
    true
}

/// The specific thrust for acceleration `a`, saturated, and back to an acceleration.
#[inline]
fn saturate(limits: &ThrustLimits, a: &Vector3<f64>) -> Vector3<f64> {
    let g = limits.gravity_mps2;
    let (u, _) = limits.apply(&Vector3::new(-a.x, -a.y, g - a.z));
    Vector3::new(-u.x, -u.y, g - u.z)
}

/// The limits a filtered command is saturated to: the vehicle's, with its tilt
/// [`FILTER_TILT_MARGIN_DEG`] lower (never below what braking at [`braking_accel_mps2`]
/// needs). A filtered command is a step the nominal law did not plan (its feed-forward rates
/// are dropped), and an attitude loop asked to swing across the tilt cone overshoots the
/// setpoint's tilt: measured 10° past a 60° cap in form-up sweeps (docs/separation.md).
pub fn filter_limits(limits: &ThrustLimits) -> ThrustLimits {
    if limits.is_unlimited() || !limits.tan_tilt_max.is_finite() {
        return *limits;
    }
    let tilt = limits.tan_tilt_max.atan();
    let floor = (braking_accel_mps2(limits) / limits.gravity_mps2).atan();
    let cap = (tilt - FILTER_TILT_MARGIN_DEG.to_radians()).max(floor).min(tilt);
    ThrustLimits { tan_tilt_max: cap.tan(), ..*limits }
}

/// [`filter_limits`] for a formation whose common acceleration is `frame_accel_mps2` (`a_0`,
/// NED): the lowered tilt is never less than `a_0`'s own tilt plus
/// [`FILTER_TILT_MARGIN_DEG`] (within the vehicle's limit). The margin is for a correction's
/// swing away from what the formation flies; a formation accelerating as a whole tilts for
/// that, and the swing is measured from there. paper-udp's circle (9.9 m/s² centripetal)
/// flies at 45–55° of tilt: capped at the lowered 45°, a filtered command dropped part of the
/// circle's acceleration on every filtered tick, which pushed the vehicle off its slot and
/// into the next correction (docs/separation.md, "Over a lossy link"). A formation whose
/// common acceleration is vertical or zero gets exactly [`filter_limits`].
pub fn filter_limits_for(limits: &ThrustLimits, frame_accel_mps2: &Vector3<f64>) -> ThrustLimits {
    let low = filter_limits(limits);
    if (frame_accel_mps2.x == 0.0 && frame_accel_mps2.y == 0.0) || low.tan_tilt_max >= limits.tan_tilt_max {
        return low;
    }
    let u = Vector3::new(-frame_accel_mps2.x, -frame_accel_mps2.y, limits.gravity_mps2 - frame_accel_mps2.z);
    let frame_tilt = if u.z > 0.0 { (u.xy().norm() / u.z).atan() } else { std::f64::consts::FRAC_PI_2 };
    let tilt = (frame_tilt + FILTER_TILT_MARGIN_DEG.to_radians()).min(limits.tan_tilt_max.atan());
    if !tilt.is_finite() || tilt.tan() <= low.tan_tilt_max {
        return low;
    }
    ThrustLimits { tan_tilt_max: tilt.tan(), ..low }
}

/// True when `a` satisfies every constraint to within 1 mm/s².
fn satisfies(a: &Vector3<f64>, constraints: &[HalfSpace]) -> bool {
    constraints.iter().all(|hs| hs.normal.dot(a) >= hs.bound_mps2 - 1e-3)
}

/// Filter one vehicle's (already saturated) acceleration `nominal` against `constraints`:
/// the nominal itself when it satisfies them all (no arithmetic touches it), otherwise the
/// projected and saturated command (see the module docs).
pub fn filter(
    config: &SeparationConfig,
    limits: &ThrustLimits,
    nominal: &Vector3<f64>,
    constraints: &[HalfSpace],
) -> Option<Vector3<f64>> {
    filter_around(config, limits, nominal, &Vector3::zeros(), constraints)
}

/// [`filter`], with the nominal's share cut back towards `frame_accel_mps2` (the formation's
/// common acceleration, see [`Filter::vehicle`]) instead of towards hover, in the lowered
/// cone of [`filter_limits_for`] first.
pub fn filter_around(
    config: &SeparationConfig,
    limits: &ThrustLimits,
    nominal: &Vector3<f64>,
    frame_accel_mps2: &Vector3<f64>,
    constraints: &[HalfSpace],
) -> Option<Vector3<f64>> {
    if constraints.iter().all(|hs| hs.normal.dot(nominal) >= hs.bound_mps2) {
        return None;
    }
    // Within the lowered tilt first; the vehicle's whole cone when that cannot satisfy them
    // (an emergency: already inside the braking distance).
    let mut best = *nominal;
    for limits in [&filter_limits_for(limits, frame_accel_mps2), limits] {
        // The nominal's share: all of it first, then less while the limits leave no room.
        for share in [1.0, 0.5, 0.25, 0.0] {
            // Scaling what the law adds to the formation's common acceleration (hover, for a
            // formation at rest).
            let mut a = frame_accel_mps2 + (nominal - frame_accel_mps2) * share;
            for _ in 0..config.passes.max(1) {
                for hs in constraints {
                    project(&mut a, hs, config.tie_break_rad);
                }
                a = saturate(limits, &a);
                if satisfies(&a, constraints) {
                    break;
                }
            }
            best = a;
            if satisfies(&a, constraints) {
                return Some(best);
            }
        }
    }
    Some(best)
}

/// The filter for a formation, with its scratch (sized once: no allocation per tick).
#[derive(Clone, Debug)]
pub struct Filter {
    /// Its tuning.
    pub config: SeparationConfig,
    /// The formation's leader, if it is one of the filtered vehicles.
    pub leader: Option<usize>,
    /// How many ticks in a row the vehicle about to be filtered has been held (set by the
    /// caller before [`Filter::vehicle`]; it turns on the vertical tie-break).
    pub held_ticks: u32,
    constraints: Vec<HalfSpace>,
}

impl Filter {
    /// A filter for `vehicles` vehicles.
    pub fn new(config: SeparationConfig, vehicles: usize) -> Self {
        Self { config, leader: None, held_ticks: 0, constraints: Vec::with_capacity(vehicles) }
    }

    /// Filter vehicle `i`'s acceleration `nominal` against every other vehicle `j` with
    /// `known(j)`: `positions`, `velocities`, `committed` (the acceleration each is flying
    /// now, the one it was commanded at the previous tick, which its attitude loop is turning
    /// it to, and its nominal of this tick, which runs on for the lag if let through: vehicle
    /// `i` counts its own nominal against each neighbour's other two, never the neighbour's) and
    /// `brake` (each vehicle's [`braking_accel_mps2`])
    /// index by vehicle. `frame_accel_mps2` is the acceleration the two halves of every pair
    /// are split around (`a_0`): each vehicle keeps `n·(a_i − a_0) ≥ L/2`, so that a formation
    /// accelerating as a whole (a circle's centripetal 10 m/s²) has nothing to undo; every
    /// vehicle must use the same one (the leader's reference, which every agent knows).
    /// `anchor` is the vehicle that keeps to its trajectory and takes no share (the
    /// formation's leader, whose position every follower's slot is computed from: see
    /// [`Filter`]); vehicle `i` takes the whole of its pair with it, braking alone. The caller
    /// does not filter the anchor itself. `None` when nothing changed.
    #[allow(clippy::too_many_arguments)]
    pub fn vehicle(
        &mut self,
        i: usize,
        frame_accel_mps2: &Vector3<f64>,
        positions: impl Fn(usize) -> Vector3<f64>,
        velocities: impl Fn(usize) -> Vector3<f64>,
        committed: impl Fn(usize) -> [Vector3<f64>; COMMITTED],
        known: impl Fn(usize) -> bool,
        brake: impl Fn(usize) -> f64,
        anchor: Option<usize>,
        n: usize,
        limits: &ThrustLimits,
        nominal: &Vector3<f64>,
    ) -> Option<Vector3<f64>> {
        self.constraints.clear();
        let config = &self.config;
        // The pair (j, k)'s full constraint on j's acceleration (bound unshared), if near.
        // `own`: j is the vehicle being filtered, which also counts its own nominal of this
        // tick running on against k's flown and previous accelerations (each vehicle answers
        // for its own nominal, not for its neighbour's, which that neighbour filters).
        let anchored = |k: usize| anchor == Some(k);
        // The vehicle model's parts (the swing in the lag, the run-on cap, the urgent
        // constraint last, the leader's right of way) are on only with a turn rate: without
        // one, the filter is what it was, bit for bit.
        let modelled = config.turn_accel_radps2.is_finite();
        // The longest lag a swing can add: a half turn.
        let max_swing_lag = if config.turn_accel_radps2.is_finite() && config.turn_accel_radps2 > 0.0 {
            config.swing_factor.max(0.0) * (std::f64::consts::PI / config.turn_accel_radps2).sqrt()
        } else {
            0.0
        };
        let pair = |j: usize, k: usize, own: bool| {
            // An anchor does not brake for the pair: the other vehicle brakes alone.
            let both = if anchored(j) || anchored(k) { 1.0 } else { 2.0 };
            let a = both * brake(j).min(brake(k));
            let p = positions(j) - positions(k);
            let v = velocities(j) - velocities(k);
            let (cj, ck) = (committed(j), committed(k));
            let with_own = own && config.own_nominal;
            let relative = [cj[0] - ck[0], cj[1] - ck[1], cj[3] - ck[3], cj[2] - ck[0], cj[2] - ck[1], cj[2] - ck[3]];
            let counted = &relative[..if with_own { 6 } else { 3 }];
            let mut hs = if config.turn_accel_radps2.is_finite() {
                // First with the longest lag a swing can add (h falls with the lag: a pair
                // far apart with it is far apart with any), then with this pair's.
                let longest = SeparationConfig { lag_s: config.lag_s + max_swing_lag, ..*config };
                half_constraint(&longest, a, &p, &v, counted)?;
                let d = p.norm();
                let n = if d > 1e-9 { p / d } else { Vector3::x() };
                let g = limits.gravity_mps2;
                let swing = |c: &[Vector3<f64>; COMMITTED], own: bool, n: &Vector3<f64>, b: f64| {
                    let last = if own { 3 } else { 2 };
                    let mut worst = swing_lag_s(config, &c[0], n, b, g).max(swing_lag_s(config, &c[1], n, b, g));
                    worst = worst.max(swing_lag_s(config, &c[3], n, b, g));
                    if last == 3 {
                        worst = worst.max(swing_lag_s(config, &c[2], n, b, g));
                    }
                    worst
                };
                let extra = swing(&cj, with_own, &n, brake(j)).max(swing(&ck, false, &-n, brake(k)));
                let lagged = SeparationConfig { lag_s: config.lag_s + extra, ..*config };
                half_constraint(&lagged, a, &p, &v, counted)?
            } else {
                half_constraint(config, a, &p, &v, counted)?
            };
            if p == Vector3::zeros() && j > k {
                hs.normal = -hs.normal; // coincident: the pair pushes apart, not together
            }
            hs.bound_mps2 /= config.share.max(1e-9);
            Some(hs)
        };
        for j in 0..n {
            if j == i || !known(j) {
                continue;
            }
            // The run-on cap: the command about to be issued, held over the lag, must leave
            // the pair its braking distance (see [`run_on_cap`]).
            let barrier = pair(i, j, true);
            if modelled && anchor != Some(i) && self.leader != Some(i) && barrier.is_none() {
                let g = limits.gravity_mps2;
                let p = positions(i) - positions(j);
                let v = velocities(i) - velocities(j);
                let both = if anchored(j) { 1.0 } else { 2.0 };
                let a = both * brake(i).min(brake(j));
                let reach = cap_reach_m(config, a, limits, &v);
                if p.norm_squared() <= reach * reach {
                    let d = p.norm();
                    let n = if d > 1e-9 { p / d } else { Vector3::x() };
                    let cj = committed(j);
                    // The lag: the larger swing of this vehicle's nominal and the neighbour's
                    // candidates.
                    let extra = swing_lag_s(config, nominal, &n, brake(i), g)
                        .max(swing_lag_s(config, &cj[0], &-n, brake(j), g))
                        .max(swing_lag_s(config, &cj[1], &-n, brake(j), g))
                        .max(swing_lag_s(config, &cj[3], &-n, brake(j), g));
                    let lag = config.lag_s + extra;
                    // The neighbour's own closing (relative to a_0), for an anchor, which
                    // does not share: this vehicle gets what it leaves.
                    let yields = anchored(j) || self.leader == Some(j);
                    let theirs = if yields {
                        [cj[0], cj[1], cj[3]].iter().map(|c| n.dot(&(c - frame_accel_mps2))).fold(0.0, f64::max)
                    } else {
                        0.0
                    };
                    if let Some(c_max) = run_on_cap(config, a, &p, &v, lag) {
                        // Never below what this vehicle was already commanded (the barrier
                        // counts that run-on): the cap stops a fresh step, not a steady command.
                        let before = -n.dot(&(committed(i)[1] - frame_accel_mps2));
                        let share = if yields { (c_max - theirs).max(0.0) } else { 0.5 * c_max };
                        let mine = share.max(before);
                        self.constraints.push(HalfSpace {
                            normal: n,
                            bound_mps2: n.dot(frame_accel_mps2) - mine,
                            lift: 0.0,
                        });
                    }
                }
            }
            let Some(mut hs) = barrier else { continue };
            // A squeeze: j is pushed away from i and, from roughly the other side, towards i
            // by a third vehicle k. j cannot take its half of both, so i takes all of the
            // pair's constraint (and k all of its own with j).
            let squeezed = hs.bound_mps2 > 0.0
                && (0..n).any(|k| {
                    k != i
                        && k != j
                        && known(k)
                        && pair(j, k, false)
                            .is_some_and(|jk| jk.bound_mps2 > 0.0 && jk.normal.dot(&hs.normal) > SQUEEZE_COS)
                });
            // Against the anchor, vehicle i takes all of it (the anchor takes none).
            hs.bound_mps2 *= if anchored(j) {
                1.0
            } else if squeezed {
                config.squeeze_share
            } else {
                config.share
            };
            hs.bound_mps2 += hs.normal.dot(frame_accel_mps2);
            if self.held_ticks >= config.vertical_after_ticks {
                // One of the pair climbs, the other descends: every pair opens the same way.
                // Near the ground the one that would descend stays level: the climb opens it.
                let clear = config.ground_z_m.is_none_or(|g| g - positions(i).z >= DESCENT_CLEARANCE_M);
                // Which of the pair climbs: of two indices of different parity the even one
                // (ids 1, 3, 5, …), else the lower. A vehicle thus climbs against every
                // neighbour of the other parity: a ring of eight numbered round it opens at
                // every pair, where "the lower index" alone cancels out for all but the ends.
                let (even_i, even_j) = (i.is_multiple_of(2), j.is_multiple_of(2));
                let climbs = if even_i != even_j { even_i } else { i < j };
                hs.lift = if climbs {
                    -config.vertical_tie_break
                } else if clear {
                    config.vertical_tie_break
                } else {
                    0.0
                };
            }
            self.constraints.push(hs);
        }
        if self.constraints.is_empty() {
            return None;
        }
        let mut out = filter_around(&self.config, limits, nominal, frame_accel_mps2, &self.constraints);
        if out.is_some_and(|a| !satisfies(&a, &self.constraints)) && self.constraints.iter().any(|c| c.lift != 0.0) {
            // The vertical tie-break never costs the barrier: where its climb or descent took
            // thrust the constraints needed (altitude first), the corrections go level.
            self.constraints.iter_mut().for_each(|c| c.lift = 0.0);
            out = filter_around(&self.config, limits, nominal, frame_accel_mps2, &self.constraints);
        }
        if modelled && out.is_some_and(|a| !satisfies(&a, &self.constraints)) {
            // They conflict (a vehicle between two others closing on it): the sequential
            // projections end on the last, so the most demanding goes last.
            self.constraints.sort_by(|a, b| a.bound_mps2.total_cmp(&b.bound_mps2));
            out = filter_around(&self.config, limits, nominal, frame_accel_mps2, &self.constraints);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = 9.81;

    fn config() -> SeparationConfig {
        SeparationConfig::new(0.5)
    }

    fn realistic() -> ThrustLimits {
        ThrustLimits::new(2.5 * 0.6 * G, 0.6, 35f64.to_radians(), G)
    }

    /// Vehicle `i` of a pair of realistic vehicles, filtered (nothing flown or commanded yet).
    fn filter_pair(
        i: usize,
        pos: &[Vector3<f64>; 2],
        vel: &[Vector3<f64>; 2],
        nominal: &Vector3<f64>,
    ) -> Option<Vector3<f64>> {
        filter_pair_held(config(), i, pos, vel, nominal, None, &realistic(), 0)
    }

    /// [`filter_pair`] with an anchor and the vehicles' limits given, for a vehicle the filter
    /// has held `held_ticks` ticks in a row.
    #[allow(clippy::too_many_arguments)]
    fn filter_pair_held(
        config: SeparationConfig,
        i: usize,
        pos: &[Vector3<f64>; 2],
        vel: &[Vector3<f64>; 2],
        nominal: &Vector3<f64>,
        anchor: Option<usize>,
        limits: &ThrustLimits,
        held_ticks: u32,
    ) -> Option<Vector3<f64>> {
        let mut f = Filter::new(config, 2);
        f.held_ticks = held_ticks;
        f.vehicle(
            i,
            &Vector3::zeros(),
            |k| pos[k],
            |k| vel[k],
            |_| [Vector3::zeros(); COMMITTED],
            |_| true,
            |_| 2.5,
            anchor,
            2,
            limits,
            nominal,
        )
    }

    #[test]
    fn far_apart_the_command_is_untouched() {
        let c = config();
        let p = Vector3::new(3.0, 0.0, 0.0);
        // Closing at 2 m/s from 3 m: h = 2.5 − 4/(2·2·2.5) − 0.3 = 1.8 > 0.5.
        assert_eq!(half_constraint(&c, 5.0, &p, &Vector3::new(-2.0, 0.0, 0.0), &[]), None);
        let pos = [Vector3::zeros(), p];
        let vel = [Vector3::new(1.0, 0.0, 0.0), Vector3::new(-1.0, 0.0, 0.0)];
        assert_eq!(filter_pair(0, &pos, &vel, &Vector3::new(3.0, -1.0, 0.2)), None);
        // Near but satisfied (moving apart): no change either.
        let near = [Vector3::zeros(), Vector3::new(0.8, 0.0, 0.0)];
        let apart = [Vector3::new(-1.0, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0)];
        assert_eq!(filter_pair(0, &near, &apart, &Vector3::zeros()), None);
    }

    #[test]
    fn the_two_halves_add_up_to_the_pairs_constraint() {
        let c = config();
        let (a, p, v) = (5.0, Vector3::new(0.3, 0.6, -0.1), Vector3::new(-1.0, -0.5, 0.2));
        let hi = half_constraint(&c, a, &p, &v, &[]).expect("close");
        let hj = half_constraint(&c, a, &-p, &-v, &[]).expect("close");
        assert!((hi.normal + hj.normal).norm() < 1e-15);
        assert!((hi.bound_mps2 - hj.bound_mps2).abs() < 1e-12);
        // The filtered accelerations of both satisfy ḣ + γ h ≥ 0, checked by a finite difference
        // of h along the motion they command.
        let unlimited = ThrustLimits::unlimited(G);
        let a_i = filter(&c, &unlimited, &Vector3::new(-4.0, 0.0, 0.0), &[hi]).expect("active");
        let a_j = filter(&c, &unlimited, &Vector3::new(4.0, 0.0, 0.0), &[hj]).expect("active");
        let dt = 1e-6;
        let h0 = barrier_m(&c, a, &p, &v);
        let dv = (a_i - a_j) * dt;
        let h1 = barrier_m(&c, a, &(p + v * dt + 0.5 * dv * dt), &(v + dv));
        let h_dot = (h1 - h0) / dt;
        assert!(h_dot + c.gamma_per_s * h0 >= -1e-4, "ḣ + γh = {}", h_dot + c.gamma_per_s * h0);
    }

    #[test]
    fn a_formation_accelerating_as_a_whole_is_left_alone() {
        // Two vehicles 0.6 m apart (D = 0.5), still relative to each other, both accelerating
        // north at 9 m/s² (a circle's centripetal): vehicle 0 is behind, vehicle 1 ahead.
        let pos = [Vector3::zeros(), Vector3::new(0.6, 0.0, 0.0)];
        let vel = [Vector3::new(3.0, 0.0, 0.0); 2];
        let a0 = Vector3::new(9.0, 0.0, 0.0);
        let mut f = Filter::new(config(), 2);
        let mut run = |i: usize, frame: &Vector3<f64>| {
            f.vehicle(
                i,
                frame,
                |k| pos[k],
                |k| vel[k],
                |_| [a0; COMMITTED],
                |_| true,
                |_| 2.5,
                None,
                2,
                &ThrustLimits::unlimited(G),
                &a0,
            )
        };
        // Split around the common acceleration: nothing to undo.
        assert_eq!(run(0, &a0), None);
        assert_eq!(run(1, &a0), None);
        // Split around hover, the vehicle behind would be told to brake: the bug this prevents.
        assert!(run(0, &Vector3::zeros()).is_some());
    }

    /// A take-off pair at rest, 1.3 m apart (D = 0.5 m): vehicle 0's nominal tilts it hard at
    /// vehicle 1 (14 m/s²), and nothing was flown or commanded before. Counting only what was
    /// flown and commanded, the pair is outside the activation margin and the nominal would go
    /// through whole — every other tick, once a filtered tick leaves a mild previous command
    /// (the chatter that let take-off pairs in form-up sweeps close to 0.65 m). Counting its
    /// own nominal, vehicle 0 is held back; vehicle 1, whose own nominal is hover, does not
    /// answer for vehicle 0's.
    #[test]
    fn a_vehicle_counts_its_own_nominal_running_on_over_the_lag() {
        let pos = [Vector3::zeros(), Vector3::new(1.3, 0.0, 0.0)];
        let vel = [Vector3::zeros(); 2];
        let nominal = [Vector3::new(14.0, 0.0, 0.0), Vector3::zeros()];
        let run = |i: usize, counted: &dyn Fn(usize) -> Vector3<f64>| {
            let mut f = Filter::new(SeparationConfig { own_nominal: true, ..config() }, 2);
            f.vehicle(
                i,
                &Vector3::zeros(),
                |k| pos[k],
                |k| vel[k],
                |k| [Vector3::zeros(), Vector3::zeros(), counted(k), Vector3::zeros()],
                |_| true,
                |_| 2.5,
                None,
                2,
                &realistic(),
                &nominal[i],
            )
        };
        // The default (own_nominal off) does not count it: untouched, as the shipped filter.
        let mut f = Filter::new(config(), 2);
        let plain = f.vehicle(
            0,
            &Vector3::zeros(),
            |k| pos[k],
            |k| vel[k],
            |k| [Vector3::zeros(), Vector3::zeros(), nominal[k], Vector3::zeros()],
            |_| true,
            |_| 2.5,
            None,
            2,
            &realistic(),
            &nominal[0],
        );
        assert_eq!(plain, None);
        // Without the nominal (as if it were hover): untouched.
        assert_eq!(run(0, &|_| Vector3::zeros()), None);
        // With it: cut back along the line between them.
        let a = run(0, &|k| nominal[k]).expect("held back");
        assert!(a.x < 0.5 * nominal[0].x, "{a:?}");
        // Vehicle 1 does not count vehicle 0's nominal: hovering, it is left alone.
        assert_eq!(run(1, &|k| nominal[k]), None);
    }

    /// Against the formation's anchor (the leader, on the commander's predicted states) a
    /// vehicle takes the whole of the pair's constraint, with the relative braking of one
    /// vehicle: the anchor does not brake for it. Without an anchor it takes half.
    #[test]
    fn against_the_anchor_a_vehicle_takes_all_of_the_pair_braking_alone() {
        let c = config();
        let pos = [Vector3::zeros(), Vector3::new(0.9, 0.0, 0.0)];
        let vel = [Vector3::new(1.5, 0.0, 0.0), Vector3::zeros()];
        let nominal = Vector3::zeros();
        let run = |anchor: Option<usize>| {
            filter_pair_held(config(), 0, &pos, &vel, &nominal, anchor, &ThrustLimits::unlimited(G), 0)
        };
        let (p, v) = (pos[0] - pos[1], vel[0] - vel[1]);
        let zeros = [Vector3::zeros(); 2];
        // The pair's whole constraint with one vehicle braking (A = 2.5), and half of it with both (A = 5).
        let alone = half_constraint(&c, 2.5, &p, &v, &zeros).expect("near").bound_mps2 / c.share;
        let shared = half_constraint(&c, 5.0, &p, &v, &zeros).expect("near").bound_mps2;
        assert!(alone > 2.0 * shared && shared > 0.0, "alone {alone}, shared {shared}");
        let n = p / p.norm();
        let a = run(Some(1)).expect("filtered");
        assert!(n.dot(&a) >= alone - 1e-3, "{a:?}: {} < {alone}", n.dot(&a));
        let b = run(None).expect("filtered");
        assert!((n.dot(&b) - shared).abs() < 1e-3, "{b:?}: {} against half {shared}", n.dot(&b));
    }

    /// On a circle the formation's common acceleration tilts every vehicle (paper-udp: 9.9
    /// m/s², 45°): the lowered cone is measured from there, so a filtered command keeps the
    /// circle's acceleration. Capped at the vehicle's limit less 15° (40° here) it could not
    /// (8.2 m/s²), and each filtered tick pushed the vehicle off the circle.
    #[test]
    fn the_lowered_cone_is_measured_from_the_formations_common_acceleration() {
        let c = config();
        let limits = ThrustLimits::new(2.5 * 0.6 * G, 0.6, 55f64.to_radians(), G);
        // At rest, or accelerating vertically: the lowered cone as it was.
        assert_eq!(filter_limits_for(&limits, &Vector3::zeros()), filter_limits(&limits));
        assert_eq!(filter_limits_for(&limits, &Vector3::new(0.0, 0.0, -3.0)), filter_limits(&limits));
        // On the circle: 45.2° + 15°, within the vehicle's 55°.
        let a0 = Vector3::new(9.87, 0.0, 0.0);
        let on_circle = filter_limits_for(&limits, &a0);
        assert!((on_circle.tan_tilt_max - limits.tan_tilt_max).abs() < 1e-12, "{on_circle:?}");
        // A neighbour beside it (+y) asks for 0.5 m/s² away; the nominal is the circle's
        // acceleration and a little feedback towards the neighbour.
        let hs = HalfSpace { normal: Vector3::new(0.0, -1.0, 0.0), bound_mps2: 0.5, lift: 0.0 };
        let nominal = a0 + Vector3::new(0.0, 0.3, 0.0);
        let a = filter_around(&c, &limits, &nominal, &a0, &[hs]).expect("filtered");
        assert!(hs.normal.dot(&a) >= hs.bound_mps2 - 1e-3, "{a:?}");
        assert!(a.x >= 9.0, "the circle's acceleration kept: {a:?}");
        let low = filter_limits(&limits);
        assert!(G * low.tan_tilt_max < 9.0, "the old cone could not: {}", G * low.tan_tilt_max);
    }

    #[test]
    fn a_pair_held_long_opens_vertically_the_lower_index_climbing() {
        // The head-on pair above, held: each vehicle's filter has held it for some ticks.
        let pos = [Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0)];
        let vel = [Vector3::new(1.0, 0.0, 0.0), Vector3::new(-1.0, 0.0, 0.0)];
        let nominal = [Vector3::new(2.0, 0.0, 0.0), Vector3::new(-2.0, 0.0, 0.0)];
        let run = |held: u32| -> Vec<Vector3<f64>> {
            (0..2)
                .map(|i| {
                    filter_pair_held(config(), i, &pos, &vel, &nominal[i], None, &realistic(), held).expect("active")
                })
                .collect()
        };
        let after = config().vertical_after_ticks;
        let (level, opened) = (run(after - 1), run(after));
        // Before: level corrections, exactly the horizontal tie-break's.
        assert!(level.iter().all(|a| a.z.abs() < 1e-12), "{level:?}");
        assert_eq!(level[0], filter_pair(0, &pos, &vel, &nominal[0]).expect("active"));
        // Held long enough: vehicle 0 climbs (−z, NED) and vehicle 1 descends (not mirror
        // images: the thrust limits are altitude first), and each still brakes at least as
        // hard along the pair as it did level.
        assert!(opened[0].z < -0.1 && opened[1].z > 0.1, "{opened:?}");
        assert!(opened[0].x <= level[0].x + 1e-9 && opened[1].x >= level[1].x - 1e-9, "{opened:?} {level:?}");
    }

    #[test]
    fn near_the_ground_the_vertical_tie_break_does_not_descend() {
        // The held head-on pair, 0.5 m above the ground (NED z = 0): vehicle 1, which would
        // descend, stays level; vehicle 0 still climbs. At 4 m both open as before.
        let run = |z_m: f64| -> Vec<Vector3<f64>> {
            let pos = [Vector3::new(0.0, 0.0, z_m), Vector3::new(1.0, 0.0, z_m)];
            let vel = [Vector3::new(1.0, 0.0, 0.0), Vector3::new(-1.0, 0.0, 0.0)];
            let nominal = [Vector3::new(2.0, 0.0, 0.0), Vector3::new(-2.0, 0.0, 0.0)];
            let c = SeparationConfig { ground_z_m: Some(0.0), ..config() };
            let held = c.vertical_after_ticks;
            (0..2)
                .map(|i| filter_pair_held(c, i, &pos, &vel, &nominal[i], None, &realistic(), held).expect("active"))
                .collect()
        };
        let low = run(-0.5);
        assert!(low[0].z < -0.1 && low[1].z.abs() < 1e-12, "{low:?}");
        let high = run(-4.0);
        assert!(high[0].z < -0.1 && high[1].z > 0.1, "{high:?}");
    }

    #[test]
    fn of_two_indices_of_different_parity_the_even_one_climbs() {
        // Indices 1 and 2: the lower index would climb; by parity index 2 does.
        let c = SeparationConfig::new(0.5);
        let pos = [Vector3::zeros(), Vector3::new(1.0, 0.0, -4.0), Vector3::new(2.0, 0.0, -4.0)];
        let vel = [Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0), Vector3::new(-1.0, 0.0, 0.0)];
        let lift_of = |i: usize, known: [bool; 3]| -> f64 {
            let mut f = Filter::new(SeparationConfig { ground_z_m: None, ..c }, 3);
            f.held_ticks = c.vertical_after_ticks;
            let nominal = Vector3::new(if i == 1 { 2.0 } else { -2.0 }, 0.0, 0.0);
            f.vehicle(
                i,
                &Vector3::zeros(),
                |k| pos[k],
                |k| vel[k],
                |_| [Vector3::zeros(); COMMITTED],
                |k| known[k],
                |_| 2.5,
                None,
                3,
                &realistic(),
                &nominal,
            )
            .expect("active")
            .z
        };
        // The pair 1–2 alone (vehicle 0 unknown): 2 climbs (−z), 1 descends.
        assert!(lift_of(2, [false, true, true]) < -0.1);
        assert!(lift_of(1, [false, true, true]) > 0.1);
    }

    #[test]
    fn a_head_on_pair_both_sidestep_to_their_right() {
        // Vehicle 0 flies north at vehicle 1, which flies south: both are told to go on.
        let pos = [Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0)];
        let vel = [Vector3::new(1.0, 0.0, 0.0), Vector3::new(-1.0, 0.0, 0.0)];
        let nominal = [Vector3::new(2.0, 0.0, 0.0), Vector3::new(-2.0, 0.0, 0.0)];
        let out: Vec<_> = (0..2).map(|i| filter_pair(i, &pos, &vel, &nominal[i]).expect("active")).collect();
        // Mirror images: a_1 = −a_0 (horizontally).
        assert!((out[0].xy() + out[1].xy()).norm() < 1e-12, "{out:?}");
        // 0 heads north: its right is east (+y); 1 heads south: its right is west (−y).
        assert!(out[0].y > 0.1 && out[1].y < -0.1, "{out:?}");
        // And both brake.
        assert!(out[0].x < 0.0 && out[1].x > 0.0, "{out:?}");
    }

    /// The realistic vehicle's constraint against one `gap_m` north of it, closing at
    /// `closing_mps`.
    fn north_of(gap_m: f64, closing_mps: f64) -> HalfSpace {
        let limits = realistic();
        let (p, v) = (Vector3::new(-gap_m, 0.0, 0.0), Vector3::new(closing_mps, 0.0, 0.0));
        half_constraint(&config(), 2.0 * braking_accel_mps2(&limits), &p, &v, &[]).expect("near")
    }

    #[test]
    fn the_filtered_command_stays_within_the_limits() {
        let c = config();
        let limits = realistic();
        let hs = north_of(0.55, 2.0);
        // Asked to fly on hard at the other vehicle, sideways too.
        let a = filter(&c, &limits, &Vector3::new(8.0, 6.0, 0.0), &[hs]).expect("active");
        let (u, limited) = limits.apply(&Vector3::new(-a.x, -a.y, G - a.z));
        assert!(!limited || (u - Vector3::new(-a.x, -a.y, G - a.z)).norm() < 1e-9, "{a:?}");
        assert!(hs.normal.dot(&a) >= hs.bound_mps2 - 1e-3, "{a:?} {hs:?}");
    }

    #[test]
    fn a_mild_correction_keeps_the_command_below_the_lowered_tilt() {
        let c = config();
        let limits = realistic();
        // Closing slowly from well outside D: a small bound, which the lowered cone satisfies.
        let hs = north_of(0.9, 0.5);
        // The nominal asks for the whole cone (35°) towards the other vehicle's side.
        let nominal = Vector3::new(G * 35f64.to_radians().tan(), 0.0, 0.0);
        let a = filter(&c, &limits, &nominal, &[hs]).expect("active");
        assert!(hs.normal.dot(&a) >= hs.bound_mps2 - 1e-3, "{a:?} {hs:?}");
        let tilt_deg = (a.xy().norm() / (G - a.z)).atan().to_degrees();
        assert!(tilt_deg <= 35.0 - FILTER_TILT_MARGIN_DEG + 1e-6, "{tilt_deg}° for {a:?}");
        // The lowered cone never drops below what braking needs.
        let low = filter_limits(&limits);
        assert!(G * low.tan_tilt_max >= braking_accel_mps2(&limits) - 1e-12);
        assert_eq!(filter_limits(&ThrustLimits::unlimited(G)), ThrustLimits::unlimited(G));
    }

    #[test]
    fn the_braking_acceleration_fits_in_the_tilt_cone() {
        let l = realistic();
        let b = braking_accel_mps2(&l);
        assert!(b > 1.0 && b <= 0.5 * G * 35f64.to_radians().tan() + 1e-12, "{b}");
        assert_eq!(braking_accel_mps2(&ThrustLimits::unlimited(G)), UNLIMITED_BRAKE_MPS2);
    }

    /// The cheap reject (no square root) never drops a pair the exact barrier would keep.
    #[test]
    fn the_cheap_reject_is_conservative() {
        let c = config();
        let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for _ in 0..20_000 {
            let p = Vector3::new(next(), next(), next()) * 3.0;
            let v = Vector3::new(next(), next(), next()) * 4.0;
            let committed = [Vector3::new(next(), next(), next()) * 25.0];
            let a = 2.0 + 10.0 * next().abs();
            let exact = {
                let d = p.norm();
                let n = p / d;
                let s = (-n.dot(&v)).max(0.0);
                let a_c = (-n.dot(&committed[0])).max(0.0);
                let s_lag = s + a_c * c.lag_s;
                d - c.min_separation_m
                    - c.margin_m
                    - c.lag_s * s
                    - 0.5 * a_c * c.lag_s.powi(2)
                    - s_lag * s_lag / (2.0 * a)
            };
            if exact <= c.activation_m {
                assert!(half_constraint(&c, a, &p, &v, &committed).is_some(), "h = {exact} at p {p:?} v {v:?}");
            }
        }
    }

    #[test]
    fn a_vehicle_with_no_state_is_never_a_constraint() {
        let c = config();
        assert_eq!(half_constraint(&c, 5.0, &Vector3::new(f64::NAN, 0.0, 0.0), &Vector3::zeros(), &[]), None);
        assert_eq!(run_on_cap(&c, 5.0, &Vector3::new(f64::NAN, 0.0, 0.0), &Vector3::zeros(), 0.1), None);
    }

    /// The realistic vehicle's turn: 150 rad/s² (its torque over its inertia).
    fn modelled() -> SeparationConfig {
        SeparationConfig { turn_accel_radps2: 150.0, ..config() }
    }

    /// A level vehicle needs no more than `τ`; one tilted at its neighbour needs the extra time
    /// its thrust takes to swing over to braking, growing with the tilt; one tilted away needs
    /// less than a level one (none extra). Without a turn rate, never any.
    #[test]
    fn the_swing_lag_grows_with_the_tilt_towards_the_neighbour() {
        let c = modelled();
        let n = Vector3::new(-1.0, 0.0, 0.0); // the neighbour is north: braking is south
        let b = braking_accel_mps2(&realistic());
        assert_eq!(swing_lag_s(&c, &Vector3::zeros(), &n, b, G), 0.0);
        let at = |deg: f64| swing_lag_s(&c, &Vector3::new(G * deg.to_radians().tan(), 0.0, 0.0), &n, b, G);
        let (mild, hard) = (at(10.0), at(50.0));
        assert!(mild > 0.0 && hard > mild, "{mild} {hard}");
        // 50° at it: sqrt(Δθ/α) − sqrt(Δθ₀/α) with Δθ = 50° + the braking tilt.
        let brake_tilt = (b / G).atan();
        let expected = ((50f64.to_radians() + brake_tilt) / 150.0).sqrt() - (brake_tilt / 150.0).sqrt();
        assert!((hard - expected).abs() < 1e-9, "{hard} against {expected}");
        assert!(hard > 0.04 && hard < 0.08, "{hard}");
        assert_eq!(at(-20.0), 0.0);
        assert_eq!(swing_lag_s(&config(), &Vector3::new(10.0, 0.0, 0.0), &n, b, G), 0.0);
    }

    /// A vehicle turning keeps turning by ω²/(2α) before its torque stops it: the acceleration
    /// counted is the one at that tilt, with the thrust's size kept.
    #[test]
    fn a_turning_vehicle_is_counted_at_the_tilt_it_cannot_stop_short_of() {
        let hover = Vector3::zeros();
        // Its thrust axis turning north at 6 rad/s: 36/300 = 0.12 rad more.
        let rate = Vector3::new(-6.0, 0.0, 0.0); // body z (down) turning south: thrust tilts north
        let a = stop_turn_accel(&hover, &rate, 150.0, G);
        let tilt = (a.x / (G - a.z)).atan();
        assert!((tilt - 0.12).abs() < 1e-9, "{a:?}");
        assert!(a.x > 0.0, "accelerates north: {a:?}");
        let size = Vector3::new(-a.x, -a.y, G - a.z).norm();
        assert!((size - G).abs() < 1e-9);
        // Not turning, or turning at once: what it flies.
        assert_eq!(stop_turn_accel(&hover, &Vector3::zeros(), 150.0, G), hover);
        assert_eq!(stop_turn_accel(&hover, &rate, f64::INFINITY, G), hover);
    }

    /// The run-on cap: the largest closing acceleration that, held over the lag, still stops
    /// the pair before `D + ε`; 0 once the pair is inside its braking distance; more for a
    /// pair moving apart.
    #[test]
    fn the_run_on_cap_leaves_exactly_the_braking_distance() {
        let c = config();
        let (a, tau) = (9.0, 0.14);
        let p = Vector3::new(1.8, 0.0, 0.0);
        let h = |c_mps2: f64, s: f64| {
            let room = p.norm() - c.min_separation_m - c.margin_m;
            room - s * tau - 0.5 * c_mps2 * tau * tau - (s + c_mps2 * tau).powi(2) / (2.0 * a)
        };
        let at_rest = run_on_cap(&c, a, &p, &Vector3::zeros(), tau).expect("a state");
        assert!(at_rest > 0.0 && h(at_rest, 0.0).abs() < 1e-9, "{at_rest}: h {}", h(at_rest, 0.0));
        let closing = run_on_cap(&c, a, &p, &Vector3::new(-2.0, 0.0, 0.0), tau).expect("a state");
        assert!(closing < at_rest && h(closing, 2.0).abs() < 1e-9, "{closing}");
        let opening = run_on_cap(&c, a, &p, &Vector3::new(1.0, 0.0, 0.0), tau).expect("a state");
        assert!(opening > at_rest, "{opening} against {at_rest}");
        // Inside the braking distance: nothing more may close (the barrier brakes).
        assert_eq!(run_on_cap(&c, a, &p, &Vector3::new(-6.0, 0.0, 0.0), tau), Some(0.0));
    }

    /// Two realistic vehicles 1.45 m apart on a line, closing at 1.5 m/s.
    fn closing_pair() -> ([Vector3<f64>; 2], [Vector3<f64>; 2]) {
        (
            [Vector3::zeros(), Vector3::new(1.45, 0.0, 0.0)],
            [Vector3::new(0.75, 0.0, 0.0), Vector3::new(-0.75, 0.0, 0.0)],
        )
    }

    /// Vehicle `i` of [`closing_pair`], filtered (nothing flown or commanded yet).
    fn closing_pair_filtered(
        config: SeparationConfig,
        leader: Option<usize>,
        i: usize,
        nominal: &Vector3<f64>,
    ) -> Option<Vector3<f64>> {
        let (pos, vel) = closing_pair();
        filtered_among(config, leader, &pos, &vel, i, nominal)
    }

    /// Vehicle `i` of realistic vehicles at `pos` moving at `vel`, filtered (nothing flown or
    /// commanded yet).
    fn filtered_among(
        config: SeparationConfig,
        leader: Option<usize>,
        pos: &[Vector3<f64>],
        vel: &[Vector3<f64>],
        i: usize,
        nominal: &Vector3<f64>,
    ) -> Option<Vector3<f64>> {
        let mut f = Filter::new(config, pos.len());
        f.leader = leader;
        f.vehicle(
            i,
            &Vector3::zeros(),
            |k| pos[k],
            |k| vel[k],
            |_| [Vector3::zeros(); COMMITTED],
            |_| true,
            |_| braking_accel_mps2(&realistic()),
            None,
            pos.len(),
            &realistic(),
            nominal,
        )
    }

    /// The take-off chatter closed without a push: two realistic vehicles 1.45 m apart closing
    /// at 1.5 m/s (D = 0.5 m here), nothing flown or commanded yet, each with a saturated
    /// nominal at the other. The barrier alone is inactive and lets both through whole; with the vehicle
    /// model each is cut back to its half of the run-on cap, no further (never pushed away).
    /// A nominal away from the neighbour, or a mild one, is untouched.
    #[test]
    fn a_fresh_saturated_command_at_a_neighbour_is_capped_not_reversed() {
        let (pos, vel) = closing_pair();
        let run = |config: SeparationConfig, nominal: Vector3<f64>| closing_pair_filtered(config, None, 0, &nominal);
        let hard = Vector3::new(G * 34f64.to_radians().tan(), 0.0, 0.0);
        assert_eq!(run(config(), hard), None, "the barrier alone lets it through");
        let a = run(modelled(), hard).expect("capped");
        assert!(a.x > 0.0 && a.x < hard.x, "cut back, still towards its slot: {a:?}");
        // Within its half of the cap, with the lag of its own nominal's swing (and, a filtered
        // command, within the lowered cone).
        let b = braking_accel_mps2(&realistic());
        let n = Vector3::new(-1.0, 0.0, 0.0);
        let lag = modelled().lag_s + swing_lag_s(&modelled(), &hard, &n, b, G);
        let cap = run_on_cap(&modelled(), 2.0 * b, &(pos[0] - pos[1]), &(vel[0] - vel[1]), lag).expect("a state");
        assert!(a.x <= 0.5 * cap + 1e-3 && 0.5 * cap < hard.x, "{} against {}", a.x, 0.5 * cap);
        let low = filter_limits(&realistic());
        assert!(a.xy().norm() <= G * low.tan_tilt_max + 1e-6, "{a:?}");
        assert_eq!(run(modelled(), -hard), None, "away from it: untouched");
        assert_eq!(run(modelled(), Vector3::new(1.0, 0.0, 0.0)), None, "mild: untouched");
    }

    /// A vehicle between two neighbours closing on it from opposite sides cannot meet both
    /// constraints; the projections then end on the more demanding one.
    #[test]
    fn a_squeezed_vehicle_meets_the_more_urgent_constraint() {
        let pos = [Vector3::zeros(), Vector3::new(0.62, 0.0, 0.0), Vector3::new(-0.9, 0.0, 0.0)];
        let vel = [Vector3::zeros(), Vector3::new(-1.5, 0.0, 0.0), Vector3::new(0.5, 0.0, 0.0)];
        let a = filtered_among(modelled(), None, &pos, &vel, 0, &Vector3::zeros()).expect("filtered");
        // Vehicle 1 (north, fast) is the urgent one: vehicle 0 moves south, away from it.
        assert!(a.x < 0.0, "{a:?}");
    }

    /// The leader keeps its right of way under the cap: it is not capped, and a follower caps
    /// itself by what the leader leaves it.
    #[test]
    fn the_leader_is_not_capped_and_a_follower_yields_to_it() {
        let hard = Vector3::new(G * 34f64.to_radians().tan(), 0.0, 0.0);
        let run = |i: usize, leader: Option<usize>, nominal: Vector3<f64>| {
            closing_pair_filtered(modelled(), leader, i, &nominal)
        };
        assert_eq!(run(0, Some(0), hard), None, "the leader is not capped");
        let shared = run(0, None, hard).expect("capped");
        // Against a leader that flies nothing at it yet, the follower gets the whole cap (here
        // more than its nominal asks).
        let yielding = run(0, Some(1), hard).map_or(hard.x, |a| a.x);
        assert!(yielding > shared.x, "{yielding} against {shared:?}");
    }
}
