//! `mission/paper-udp.toml` flown in-process (the real sans-IO commander and real simulated
//! vehicles exchanging encoded MAVLink frames on simulated time) through an impaired link:
//! 20 % loss both ways and 50 ± 20 ms of delay each way. The formation error is measured on the
//! vehicles' true states (not the commander's estimate of them) on the circle, t ≥ 10 s of
//! mission time, as `tests/fly_paper_udp.rs` measures it over UDP. Deterministic: one seed, one
//! flight. The figures are printed: `cargo test --test link_impairment -- --nocapture`.

use quadform::commander::flight::{CommanderConfig, Flight, Prediction, Stage};
use quadform::commander::inprocess::{nodes_for, InProcess};
use quadform::metrics::formation_errors;
use quadform::mission::Mission;
use quadform_sim::link::impair::{ImpairConfig, LinkImpairment, LinkStats};

/// The circle's steady state starts here (mission time, s): after the 8 s hold and 2 s spin-up.
const STEADY_FROM_S: f64 = 10.0;
/// Issue 6's target for the formation error's p95 in steady state under this impairment.
const P95_MAX_M: f64 = 0.15;

fn paper_udp() -> Mission {
    Mission::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/mission/paper-udp.toml")))
        .unwrap_or_else(|e| panic!("{e}"))
}

/// 20 % loss, 50 ± 20 ms, both ways.
fn lossy(seed: u64) -> LinkImpairment {
    let one = ImpairConfig { loss_probability: 0.2, delay_s: 0.05, jitter_s: 0.02, ..ImpairConfig::default() };
    LinkImpairment { uplink: one, downlink: one, seed }
}

struct Measured {
    flight: Flight,
    failure: Option<String>,
    /// The true formation error at each control tick on the circle, m.
    steady_errors_m: Vec<f64>,
    /// The largest true tilt of any vehicle at any tick, degrees, and its mission time.
    peak_tilt: (f64, f64),
    link: Option<LinkStats>,
}

fn fly(m: &Mission, config: CommanderConfig, link: &LinkImpairment) -> Measured {
    let swarm = InProcess::new(m, nodes_for(m, m.vehicle_count(), m.attitude_gains), config).with_link_impairment(link);
    let offsets: Vec<_> = m.vehicles.iter().map(|v| v.offset_m).collect();
    let mut steady = Vec::new();
    let mut peak_tilt = (0.0f64, 0.0);
    let (flight, failure, swarm) = swarm
        .run(120.0, |s| {
            let t = s.commander.status(s.now_s).mission_t_s.unwrap_or(0.0);
            for n in &s.nodes {
                let up = n.vehicle.state.attitude * nalgebra::Vector3::z();
                let tilt = up.z.clamp(-1.0, 1.0).acos().to_degrees();
                if tilt > peak_tilt.0 {
                    peak_tilt = (tilt, t);
                }
            }
            if s.commander.stage() == Stage::Formation && t >= STEADY_FROM_S {
                let positions: Vec<_> = s.nodes.iter().map(|n| n.vehicle.state.position_m).collect();
                steady.push(formation_errors(&positions, &offsets, m.leader).0);
            }
            false
        })
        .unwrap_or_else(|| panic!("the flight did not end within 120 s"));
    if failure.is_some() {
        for session in swarm.commander.sessions() {
            println!("vehicle {} said {:?}", session.system_id, session.status_texts);
        }
    }
    Measured { flight, failure, steady_errors_m: steady, peak_tilt, link: swarm.link_stats() }
}

fn percentile(xs: &[f64], p: f64) -> f64 {
    let mut v = xs.to_vec();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

#[test]
fn paper_udp_keeps_its_formation_through_20_percent_loss_and_50_ms_jitter_both_ways() {
    let m = paper_udp();
    let r = fly(&m, CommanderConfig::for_mission(&m), &lossy(1));
    assert_eq!(r.failure, None, "the mission was flown");
    let stale: Vec<_> = r.flight.events.iter().filter(|e| e.text.contains("left the formation")).collect();
    assert!(stale.is_empty(), "no vehicle was dropped as stale: {stale:?}");
    assert!(r.steady_errors_m.len() > 1000, "{} samples on the circle", r.steady_errors_m.len());
    let p95 = percentile(&r.steady_errors_m, 0.95);
    let max = r.steady_errors_m.iter().copied().fold(0.0, f64::max);
    let link = r.link.unwrap_or_else(|| panic!("the link was not impaired"));
    println!(
        "20 % loss, 50 ± 20 ms both ways: formation error on the circle (t ≥ {STEADY_FROM_S} s, {} ticks) p50 {:.2} cm, p95 {:.2} cm, max {:.2} cm",
        r.steady_errors_m.len(),
        100.0 * percentile(&r.steady_errors_m, 0.5),
        100.0 * p95,
        100.0 * max
    );
    println!("link: {link}");
    println!("round trips by TIMESYNC: {:?}", r.flight.round_trip_s);
    println!("true peak tilt {:.1}° (mission t {:.2} s)", r.peak_tilt.0, r.peak_tilt.1);
    assert!(r.peak_tilt.0 <= m.profile.tilt_max_rad.to_degrees() + 1.0, "within the profile's tilt limit");
    let lost_fraction = link.downlink.lost as f64 / link.downlink.submitted as f64;
    assert!((0.18..0.22).contains(&lost_fraction), "downlink loss {lost_fraction}");
    assert!(p95 <= P95_MAX_M, "p95 {p95} m");
}

#[test]
fn latency_compensation_is_what_keeps_it() {
    // The same flight (same seed) with less compensation: the last command held over the
    // horizon, and none at all. Both ring far beyond the target; the figures go in the docs.
    let m = paper_udp();
    let mut p95 = Vec::new();
    for prediction in [Prediction::Commanded, Prediction::LastCommand, Prediction::Off] {
        let r = fly(&m, CommanderConfig { prediction, ..CommanderConfig::for_mission(&m) }, &lossy(1));
        let p = percentile(&r.steady_errors_m, 0.95);
        println!("prediction {prediction:?}: p95 on the circle {:.2} cm (failure: {:?})", 100.0 * p, r.failure);
        p95.push(p);
    }
    assert!(p95[0] <= P95_MAX_M && p95[1] > 3.0 * P95_MAX_M && p95[2] > 3.0 * P95_MAX_M, "{p95:?}");
}

#[test]
fn the_same_seed_flies_the_same_flight() {
    let m = paper_udp();
    let a = fly(&m, CommanderConfig::for_mission(&m), &lossy(7));
    let b = fly(&m, CommanderConfig::for_mission(&m), &lossy(7));
    assert_eq!(a.steady_errors_m, b.steady_errors_m);
    assert_eq!(a.link, b.link);
    let c = fly(&m, CommanderConfig::for_mission(&m), &lossy(8));
    assert_ne!(a.steady_errors_m, c.steady_errors_m);
}

/// A measurement, not a check: `QF_LOSS=0.2 QF_DELAY_MS=50 QF_JITTER_MS=20 cargo test --test
/// link_impairment measure -- --ignored --nocapture`.
#[test]
#[ignore]
fn measure() {
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    let one = ImpairConfig {
        loss_probability: env("QF_LOSS"),
        delay_s: env("QF_DELAY_MS") * 1e-3,
        jitter_s: env("QF_JITTER_MS") * 1e-3,
        ..ImpairConfig::default()
    };
    let m = paper_udp();
    let prediction = match std::env::var("QF_PREDICTION").as_deref() {
        Ok("off") => Prediction::Off,
        Ok("last") => Prediction::LastCommand,
        _ => Prediction::Commanded,
    };
    let config = CommanderConfig { prediction, ..CommanderConfig::for_mission(&m) };
    let seed = std::env::var("QF_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(1);
    let r = fly(&m, config, &LinkImpairment { uplink: one, downlink: one, seed });
    let e = &r.steady_errors_m;
    println!(
        "{prediction:?} {one:?}: failure {:?}, p50 {:.2} cm p95 {:.2} cm max {:.2} cm; events {:?}; rtt {:?}",
        r.failure,
        100.0 * percentile(e, 0.5),
        100.0 * percentile(e, 0.95),
        100.0 * e.iter().copied().fold(0.0, f64::max),
        r.flight.events.iter().map(|e| e.text.clone()).collect::<Vec<_>>(),
        r.flight.round_trip_s
    );
    println!("phases {:?}", r.flight.phases);
    println!("true peak tilt {:.1}° at mission t {:.2} s", r.peak_tilt.0, r.peak_tilt.1);
}
