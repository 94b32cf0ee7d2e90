//! Every mission shipped in mission/ is valid and flies in lockstep (its first seconds: three
//! for a mission that fits one network, as many vehicle-seconds beyond, so that the
//! 10,000-vehicle mission takes its first few ticks and the test stays quick in a debug build).

use quadform::lockstep::{run, RunOptions};
use quadform::mission::Mission;

#[test]
fn every_shipped_mission_validates_and_flies() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("mission");
    let mut count = 0;
    let Ok(entries) = std::fs::read_dir(&dir) else { panic!("no mission/ folder") };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let mut m = match Mission::load(&path) {
            Ok(m) => m,
            Err(e) => panic!("{e}"),
        };
        let n = m.vehicle_count() as f64;
        m.duration_s = m.duration_s.min(3.0 * (255.0 / n).min(1.0));
        let r = run(&m, RunOptions::default(), &mut |_| {});
        assert!(r.diverged.is_none(), "{} diverged", path.display());
        assert!(r.final_states.iter().all(|s| s.is_finite()));
        count += 1;
    }
    assert!(count >= 4, "found {count} missions");
}
