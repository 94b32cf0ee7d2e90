//! The separation filter in lockstep flights (issue 13): swaps and crowded form-ups keep every
//! pair at least `min_separation_m` apart on the vehicles' true positions with the filter, and
//! come closer without it (so each test can fail). Realistic vehicles at 50 Hz, the slowest
//! rate quadform commands at.

use nalgebra::Vector3;
use quadform::lockstep::{run, RunOptions, RunResult};
use quadform::mission::Mission;

/// A hovering leader far off (at (0, 20, -5)) and followers from `starts` to `slots` (NED, m),
/// with `[limits] min_separation_m` when `separation` is given.
fn mission(starts: &[Vector3<f64>], slots: &[Vector3<f64>], separation: Option<f64>, duration_s: f64) -> String {
    let leader = Vector3::new(0.0, 20.0, -5.0);
    // shape-diamond.toml's vehicles and control (realistic, 50 Hz), with our own formation.
    let shipped = include_str!("../mission/shape-diamond.toml");
    let head = shipped.split("[formation]").next().unwrap_or_default();
    assert!(head.contains("duration_s = 15.0"), "shape-diamond.toml changed: update this test");
    let mut text = head.replace("duration_s = 15.0", &format!("duration_s = {duration_s}"));
    text += &format!(
        "[formation]\nleader = {}\ntopology = \"complete\"\n\n[leader_trajectory]\nkind = \"fixed\"\nposition_m = [{}, {}, {}]\n",
        starts.len() + 1,
        leader.x,
        leader.y,
        leader.z
    );
    if let Some(d) = separation {
        text += &format!("\n[limits]\nmin_separation_m = {d}\n");
    }
    let vec = |v: Vector3<f64>| format!("[{}, {}, {}]", v.x, v.y, v.z);
    for (k, (s, slot)) in starts.iter().zip(slots).enumerate() {
        text +=
            &format!("\n[[vehicle]]\nid = {}\nposition_m = {}\noffset_m = {}\n", k + 1, vec(*s), vec(slot - leader));
    }
    text += &format!("\n[[vehicle]]\nid = {}\nposition_m = {}\noffset_m = [0, 0, 0]\n", starts.len() + 1, vec(leader));
    text
}

fn fly(text: &str) -> RunResult {
    let m = Mission::parse(text, "separation.toml").unwrap_or_else(|e| panic!("{e}\n{text}"));
    let r = run(&m, RunOptions { record_samples: false, ..RunOptions::default() }, &mut |_| {});
    assert!(r.diverged.is_none(), "diverged: {:?}", r.diverged);
    r
}

/// Closest approach with and without the filter, and the run with it; with the filter the
/// closest approach must be at least `d_min` (the full limit), without it less. Failures are
/// collected in `failures` (so that every trial of a test is measured and printed).
fn both(
    starts: &[Vector3<f64>],
    slots: &[Vector3<f64>],
    d_min: f64,
    duration_s: f64,
    what: &str,
    failures: &mut Vec<String>,
) -> RunResult {
    let with = fly(&mission(starts, slots, Some(d_min), duration_s));
    let without = fly(&mission(starts, slots, None, duration_s));
    let (c_with, c_without) = (with.closest.expect("pairs"), without.closest.expect("pairs"));
    let end = with.ticks.last().map_or(f64::NAN, |t| t.formation_error_m);
    eprintln!(
        "{what}: closest approach {:.3} m with the filter (vehicles {} and {} at {:.2} s), {:.3} m without; \
         min_separation_m = {d_min}; formation error at the end {:.3} m, settled to 5 cm at {}; \
         filter active {:.2} s at most per vehicle",
        c_with.distance_m,
        c_with.pair.0 + 1,
        c_with.pair.1 + 1,
        c_with.t_s,
        c_without.distance_m,
        end,
        with.settling_time(0.05).map_or("never".to_string(), |t| format!("{t:.2} s")),
        with.separation.iter().map(|s| s.active_s).fold(0.0, f64::max),
    );
    if c_without.distance_m >= d_min {
        failures.push(format!("{what}: without the filter they should come closer: {c_without:?}"));
    }
    if c_with.distance_m < d_min || c_with.distance_m.is_nan() {
        failures.push(format!("{what}: closer than {d_min} m with the filter: {c_with:?}"));
    }
    if end >= 0.05 || end.is_nan() {
        failures.push(format!("{what}: formation error {end} m at the end"));
    }
    // (A vehicle the filter holds for 5 s is reported blocked in summary.json; one that then
    // reaches its slot has formed up, which is what counts here.)
    if with.settling_time(0.05).is_none() {
        failures.push(format!("{what}: never settled to 5 cm"));
    }
    with
}

#[test]
fn a_head_on_swap_of_two_resolves_apart() {
    let a = Vector3::new(-3.0, 0.0, -5.0);
    let b = Vector3::new(3.0, 0.0, -5.0);
    let mut failures = Vec::new();
    both(&[a, b], &[b, a], 0.8, 14.0, "head-on swap of 2", &mut failures);
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn a_swap_of_eight_across_a_circle_resolves_apart() {
    let centre = Vector3::new(0.0, 0.0, -5.0);
    let at = |k: usize| {
        let a = k as f64 * std::f64::consts::TAU / 8.0;
        centre + 3.0 * Vector3::new(a.cos(), a.sin(), 0.0)
    };
    let starts: Vec<_> = (0..8).map(at).collect();
    let slots: Vec<_> = (0..8).map(|k| at(k + 4)).collect();
    let mut failures = Vec::new();
    both(&starts, &slots, 0.8, 20.0, "swap of 8 across a circle", &mut failures);
    assert!(failures.is_empty(), "{failures:#?}");
}

/// Seeded starts in a `side` × `side` box (0.4 m deep) at least `d_min` + 5 cm apart.
fn random_starts(seed: u64, count: usize, side: f64, d_min: f64) -> Vec<Vector3<f64>> {
    let mut seed = seed.max(1);
    let mut next = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut starts: Vec<Vector3<f64>> = Vec::new();
    while starts.len() < count {
        let p = Vector3::new(side * (next() - 0.5), side * (next() - 0.5), -5.0 + 0.4 * next());
        if starts.iter().all(|s| (s - p).norm() >= d_min + 0.05) {
            starts.push(p);
        }
    }
    starts
}

#[test]
fn crowded_random_starts_form_up_apart() {
    // Six vehicles from a 3 m × 3 m box to a line 1 m apart with the slots given by id (paths
    // cross).
    let d_min = 0.7;
    let slots: Vec<_> = (0..6).map(|k| Vector3::new(0.0, k as f64 - 2.5, -5.0)).collect();
    let mut failures = Vec::new();
    for trial in 0..3u64 {
        let starts = random_starts(0x2545_f491_4f6c_dd1d + trial, 6, 3.0, d_min);
        both(&starts, &slots, d_min, 14.0, &format!("6 random starts to a line, seed {trial}"), &mut failures);
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn nine_random_starts_form_up_into_a_grid_apart() {
    // Nine vehicles from a 2.5 m × 2.5 m box (tighter than the slots) to a 3 × 3 grid 1.2 m
    // apart, slots by id.
    let d_min = 0.7;
    let slots: Vec<_> =
        (0..9).map(|k| Vector3::new(1.2 * (k / 3) as f64 - 1.2, 1.2 * (k % 3) as f64 - 1.2, -5.0)).collect();
    let mut failures = Vec::new();
    for trial in 0..4u64 {
        let starts = random_starts(0x9e37_79b9_7f4a_7c15 ^ (trial + 1), 9, 2.5, d_min);
        both(&starts, &slots, d_min, 16.0, &format!("9 random starts to a grid, seed {trial}"), &mut failures);
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
