//! The mission's `[world]` (wind) and `[sensors]` (noise): the disturbances the simulated
//! vehicles fly through and report with.
//!
//! ```toml
//! [world]
//! wind_mps = [2.0, 0.0, 0.0]   # the steady wind, NED (the air's velocity: towards north)
//! gust_std_mps = 0.5           # each axis an Ornstein–Uhlenbeck process with this deviation
//! gust_time_s = 2.0            # … and this correlation time (needed with gusts)
//! seed = 7                     # each vehicle draws its own stream from it (default 1)
//!
//! [sensors]
//! position_noise_m = 0.02      # white Gaussian noise on what the vehicles report, per axis
//! velocity_noise_mps = 0.05
//! attitude_noise_deg = 0.5     # a small random rotation, per body axis
//! seed = 7                     # (default 1)
//! ```
//!
//! Both sections are optional and everything defaults to zero: no wind, exact sensors, and
//! every result exactly as without them. The models are `quadform_sim::wind` and
//! `quadform_sim::sensors`; [`crate::lockstep::vehicles_for`] gives them to every vehicle of
//! `simulate`, `fly`'s embedded simulator and `sim --mission` alike. The reference is
//! docs/missions.md.

use serde::Deserialize;

use quadform_sim::{Profile, SensorNoise, WindConfig};

use super::file::{Vec3, S};
use super::{finite, vector, Locator, MissionError};

/// The seed when a section gives none (as `--link-seed`).
const DEFAULT_SEED: u64 = 1;

/// `[world]`, as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldSection {
    #[serde(default)]
    pub wind_mps: Option<S<Vec3>>,
    #[serde(default)]
    pub gust_std_mps: Option<S<f64>>,
    #[serde(default)]
    pub gust_time_s: Option<S<f64>>,
    #[serde(default)]
    pub seed: Option<S<i64>>,
}

/// `[sensors]`, as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorsSection {
    #[serde(default)]
    pub position_noise_m: Option<S<f64>>,
    #[serde(default)]
    pub velocity_noise_mps: Option<S<f64>>,
    #[serde(default)]
    pub attitude_noise_deg: Option<S<f64>>,
    #[serde(default)]
    pub seed: Option<S<i64>>,
}

/// A deviation: finite and not negative.
fn deviation(loc: &Locator, v: &S<f64>, what: &str, hint: &str) -> Result<f64, MissionError> {
    let x = finite(loc, v, what)?;
    if x >= 0.0 {
        Ok(x)
    } else {
        Err(loc.error(v.span(), format!("{what} cannot be negative, got {x}"), Some(hint.to_string())))
    }
}

fn seed(loc: &Locator, v: Option<&S<i64>>) -> Result<u64, MissionError> {
    match v {
        None => Ok(DEFAULT_SEED),
        Some(v) => u64::try_from(*v.get_ref()).map_err(|_| {
            loc.error(
                v.span(),
                format!("seed must be a whole number ≥ 0, got {}", v.get_ref()),
                Some("any seed gives a reproducible run; the same seed, the same run".to_string()),
            )
        }),
    }
}

/// Validate `[world]`. A wind needs drag to act through: refused for a vehicle without drag.
pub(super) fn world(
    loc: &Locator,
    section: Option<&S<WorldSection>>,
    profile: &Profile,
) -> Result<WindConfig, MissionError> {
    let Some(section) = section else {
        return Ok(WindConfig { seed: DEFAULT_SEED, ..WindConfig::default() });
    };
    let s = section.get_ref();
    let mut wind = WindConfig { seed: seed(loc, s.seed.as_ref())?, ..WindConfig::default() };
    if let Some(v) = &s.wind_mps {
        wind.steady_mps = vector(loc, v, "wind_mps")?;
    }
    if let Some(v) = &s.gust_std_mps {
        wind.gust_std_mps = deviation(
            loc,
            v,
            "gust_std_mps",
            "the standard deviation of each gust axis, m/s; 0 (or leave it out) for a steady wind",
        )?;
    }
    match &s.gust_time_s {
        Some(v) => {
            let x = finite(loc, v, "gust_time_s")?;
            if x <= 0.0 {
                return Err(loc.error(
                    v.span(),
                    format!("gust_time_s must be positive, got {x}"),
                    Some("the gusts' correlation time in seconds, e.g. 2.0 (Dryden-like gusts: 1–5 s)".to_string()),
                ));
            }
            wind.gust_time_s = x;
        }
        None => {
            if let Some(v) = s.gust_std_mps.as_ref().filter(|_| wind.gust_std_mps > 0.0) {
                return Err(loc.error(
                    v.span(),
                    "gusts need a correlation time",
                    Some("add gust_time_s = 2.0 (seconds) to [world]".to_string()),
                ));
            }
        }
    }
    if !wind.is_calm() && profile.drag_coefficient_nspm == 0.0 {
        let at = s.wind_mps.as_ref().map_or_else(|| section.span(), |v| v.span());
        let at = if wind.steady_mps == nalgebra::Vector3::zeros() {
            s.gust_std_mps.as_ref().map_or(at, |v| v.span())
        } else {
            at
        };
        return Err(loc.error(
            at,
            "this wind would do nothing: the vehicle has no drag",
            Some("the wind acts through drag, −(d/m)(v − w); use a [profile] kind = \"realistic\" (drag 0.1 N·s/m per kg) or set its drag_coefficient_nspm".to_string()),
        ));
    }
    Ok(wind)
}

/// Validate `[sensors]`.
pub(super) fn sensors(loc: &Locator, section: Option<&S<SensorsSection>>) -> Result<SensorNoise, MissionError> {
    let Some(section) = section else {
        return Ok(SensorNoise { seed: DEFAULT_SEED, ..SensorNoise::default() });
    };
    let s = section.get_ref();
    let hint = "the standard deviation of white Gaussian noise per axis; 0 (or leave it out) for exact";
    let mut noise = SensorNoise { seed: seed(loc, s.seed.as_ref())?, ..SensorNoise::default() };
    if let Some(v) = &s.position_noise_m {
        noise.position_m = deviation(loc, v, "position_noise_m", hint)?;
    }
    if let Some(v) = &s.velocity_noise_mps {
        noise.velocity_mps = deviation(loc, v, "velocity_noise_mps", hint)?;
    }
    if let Some(v) = &s.attitude_noise_deg {
        let x = deviation(loc, v, "attitude_noise_deg", hint)?;
        if x > 30.0 {
            return Err(loc.error(
                v.span(),
                format!("attitude_noise_deg = {x} is not a small rotation"),
                Some(
                    "the attitude noise is a small random rotation per axis; real estimators are within 1–2°"
                        .to_string(),
                ),
            ));
        }
        noise.attitude_rad = x.to_radians();
    }
    Ok(noise)
}
