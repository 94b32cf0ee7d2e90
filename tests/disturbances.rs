//! Wind and sensor noise in lockstep (`[world]`, `[sensors]`; models in sim/src/wind.rs and
//! sim/src/sensors.rs): reproducible for a seed, nothing changed without them, and the
//! formation keeps flying in mission/paper-windy.toml's 3 m/s wind with 1 m/s gusts, with and
//! without noisy sensors.

use std::path::Path;

use quadform::lockstep::{run, RunOptions, RunResult};
use quadform::mission::Mission;
use quadform_sim::{SensorNoise, WindConfig};

fn load(name: &str) -> Mission {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("mission").join(name);
    Mission::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn fly(m: &Mission) -> RunResult {
    let r = run(m, RunOptions::default(), &mut |_| {});
    assert!(r.diverged.is_none(), "diverged: {:?}", r.diverged);
    r
}

/// The formation error's 95th percentile and maximum from `t_s` on, m.
fn steady_error(r: &RunResult, t_s: f64) -> (f64, f64) {
    let mut e: Vec<f64> = r.ticks.iter().filter(|m| m.t_s >= t_s).map(|m| m.formation_error_m).collect();
    e.sort_by(f64::total_cmp);
    let p95 = e[((e.len() as f64 * 0.95) as usize).min(e.len() - 1)];
    (p95, e[e.len() - 1])
}

/// Formed up by then in every variant (the calm one by 4 s, as paper-realistic).
const STEADY_FROM_S: f64 = 5.0;

#[test]
fn zero_wind_and_noise_change_nothing() {
    // paper-realistic with both sections written out at zero flies bit for bit as without them.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("mission").join("paper-realistic.toml");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{e}"));
    let zero = format!(
        "{text}\n[world]\nwind_mps = [0.0, 0.0, 0.0]\ngust_std_mps = 0.0\nseed = 99\n\n[sensors]\nposition_noise_m = 0.0\nvelocity_noise_mps = 0.0\nattitude_noise_deg = 0.0\nseed = 5\n"
    );
    let with_zero = Mission::parse(&zero, "zero.toml").unwrap_or_else(|e| panic!("{e}"));
    let plain = load("paper-realistic.toml");
    let (a, b) = (fly(&plain), fly(&with_zero));
    assert_eq!(a.samples, b.samples);
    assert_eq!(a.ticks, b.ticks);
    assert_eq!(a.final_states, b.final_states);
}

#[test]
fn the_same_seed_flies_the_same_run_and_another_seed_another() {
    let mut m = load("paper-windy.toml");
    m.duration_s = 3.0;
    let (a, b) = (fly(&m), fly(&m));
    assert_eq!(a.samples, b.samples, "same seed, same trajectory");
    let mut wind_seed = m.clone();
    wind_seed.wind.seed += 1;
    assert_ne!(fly(&wind_seed).final_states, a.final_states, "another wind seed, another run");
    let mut noise_seed = m.clone();
    noise_seed.sensor_noise.seed += 1;
    assert_ne!(fly(&noise_seed).final_states, a.final_states, "another noise seed, another run");
}

#[test]
fn adding_a_vehicle_leaves_the_others_wind_alone() {
    // Vehicle i's wind is its own stream of the seed: the first five vehicles of a six-vehicle
    // fleet feel what the five of a five-vehicle fleet feel.
    let m = load("paper-windy.toml");
    let wind = |i: usize| {
        let mut w = quadform_sim::Wind::new(m.wind, i);
        (0..1000).map(|_| w.step(1e-3)).collect::<Vec<_>>()
    };
    let five: Vec<_> = (0..5).map(wind).collect();
    let six: Vec<_> = (0..6).map(wind).collect();
    assert_eq!(five[..], six[..5]);
}

#[test]
fn the_formation_keeps_flying_in_wind_and_with_noisy_sensors() {
    let windy = load("paper-windy.toml");
    let calm = Mission {
        wind: WindConfig { seed: 7, ..WindConfig::default() },
        sensor_noise: SensorNoise::default(),
        ..windy.clone()
    };
    let wind_only = Mission { sensor_noise: SensorNoise::default(), ..windy.clone() };
    let noise_only = Mission { wind: calm.wind, ..windy.clone() };
    let mut figures = Vec::new();
    for (name, m) in [("calm", &calm), ("wind", &wind_only), ("noise", &noise_only), ("wind+noise", &windy)] {
        let r = fly(m);
        let (p95, max) = steady_error(&r, STEADY_FROM_S);
        let lead =
            r.ticks.iter().filter(|t| t.t_s >= STEADY_FROM_S).map(|t| t.centroid_to_leader_m).fold(0.0, f64::max);
        println!("{name:>10}: formation error from t = {STEADY_FROM_S} s: p95 {:.2} cm, max {:.2} cm; centroid-to-leader max {:.2} cm; peak tilt {:.1}°",
            100.0 * p95, 100.0 * max, 100.0 * lead, r.peaks.iter().map(|p| p.tilt_rad).fold(0.0, f64::max).to_degrees());
        figures.push((p95, max));
    }
    let [calm, wind, noise, both] = [figures[0], figures[1], figures[2], figures[3]];
    // Calm, the realistic vehicle holds the paper's circle to well under a millimetre.
    assert!(calm.1 < 0.001, "calm: {calm:?}");
    // The wind pushes with at most (d/m)|w| ≈ 0.1/s × (3 + 3 × 1) m/s = 0.6 m/s² (steady plus
    // a 3σ gust), which the position law holds to 1/(1 + k1 k2) = 1/101 of that per m/s²: 6 mm
    // per vehicle, 12 mm between two. A common steady wind moves every vehicle alike; only the
    // vehicles' own gusts pull the formation apart. Measured: p95 0.48 cm, max 0.66 cm.
    assert!(wind.0 > calm.0 && wind.0 < 0.02 && wind.1 < 0.05, "wind: {wind:?}");
    // Noisy sensors (2 cm, 5 cm/s, 0.5° white at the 1 kHz control rate) make it grow, but it
    // stays bounded, a few centimetres. Measured: p95 0.62 cm alone, 2.25 cm with the wind.
    assert!(noise.0 > calm.0 && noise.0 < 0.05 && noise.1 < 0.1, "noise: {noise:?}");
    assert!(both.0 > wind.0 && both.0 < 0.05 && both.1 < 0.1, "wind and noise: {both:?}");
}
