//! Mission parsing and validation: every malformed mission is refused with the place and the
//! problem, and none panics.

use super::*;

const PAPER: &str = include_str!("../../mission/paper.toml");

fn parse(text: &str) -> Result<Mission, MissionError> {
    Mission::parse(text, "m.toml")
}

/// Replace the first line starting with `prefix` by `with` (or append `with` if no prefix).
fn edit(prefix: &str, with: &str) -> (String, usize) {
    let mut lines: Vec<String> = PAPER.lines().map(str::to_string).collect();
    let at = lines.iter().position(|l| l.starts_with(prefix));
    let line = match at {
        Some(i) => {
            lines[i] = with.to_string();
            i + 1
        }
        None => {
            lines.push(with.to_string());
            lines.len()
        }
    };
    (lines.join("\n") + "\n", line)
}

#[track_caller]
fn refused(text: &str, line: usize, needle: &str) -> MissionError {
    match parse(text) {
        Ok(_) => panic!("accepted a malformed mission (expected: {needle})"),
        Err(e) => {
            assert_eq!(e.line, line, "{e}");
            assert!(e.column >= 1, "{e}");
            assert!(e.message.contains(needle), "expected {needle:?} in: {e}");
            assert!(e.hint.is_some(), "every refusal carries a hint: {e}");
            assert!(e.to_string().starts_with(&format!("m.toml:{line}:")), "{e}");
            e
        }
    }
}

#[test]
fn the_example_missions_are_valid() {
    for text in [PAPER, include_str!("../../mission/paper-realistic.toml")] {
        if let Err(e) = parse(text) {
            panic!("{e}");
        }
    }
}

#[test]
fn the_leader_starts_on_its_trajectory_when_it_has_no_position() {
    let m = parse(PAPER).unwrap_or_else(|e| panic!("{e}"));
    let s = m.trajectory.sample(0.0);
    assert_eq!(m.vehicles[m.leader].initial_state.position_m, s.position_m);
    assert_eq!(m.vehicles[m.leader].initial_state.velocity_mps, s.velocity_mps);
}

#[test]
fn syntax_errors_point_at_the_line() {
    let (t, line) = edit("k1 = ", "k1 = = 10");
    refused(&t, line, "");
    let (t, line) = edit("duration_s", "duration_s = \"long\"");
    refused(&t, line, "");
    // An unclosed array is noticed where the next line begins.
    let (t, line) = edit("radius_m", "radius_m = [1.0");
    refused(&t, line + 1, "");
}

#[test]
fn unknown_keys_are_refused_with_a_units_hint() {
    let (t, line) = edit("duration_s", "duration = 9.5");
    let e = refused(&t, line, "unknown field");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("duration_s")), "{e}");
    let (t, line) = edit("radius_m", "radius = 1.0");
    refused(&t, line, "unknown field");
    let (t, line) = edit("mass_kg", "mass_g = 600");
    refused(&t, line, "unknown field");
}

#[test]
fn non_finite_numbers_are_refused() {
    for (prefix, with) in [
        ("duration_s", "duration_s = nan"),
        ("k1 = ", "k1 = inf"),
        ("radius_m", "radius_m = -inf"),
        ("angular_rate_radps", "angular_rate_radps = nan"),
        ("center_m", "center_m = [0.0, nan, 5.0]"),
        ("position_m = [0.8", "position_m = [0.8, inf, 0.0]"),
        ("offset_m = [0.0, 0.5", "offset_m = [nan, 0.5, 0.0]"),
        ("inertia_kgm2", "inertia_kgm2 = [0.2, nan, 0.04]"),
    ] {
        let (t, line) = edit(prefix, with);
        refused(&t, line, "finite");
    }
}

#[test]
fn non_positive_quantities_are_refused() {
    for (prefix, with, needle) in [
        ("k1 = ", "k1 = 0.0", "k1 must be positive"),
        ("k2 = ", "k2 = -10.0", "k2 must be positive"),
        ("k3 = ", "k3 = -1.0", "k3 must be positive"),
        ("k4 = ", "k4 = 0", "k4 must be positive"),
        ("mass_kg", "mass_kg = 0.0", "mass_kg must be positive"),
        ("duration_s", "duration_s = -1.0", "duration_s must be positive"),
        ("control_rate_hz", "control_rate_hz = 0", "control_rate_hz must be positive"),
        ("physics_dt_s", "physics_dt_s = -0.001", "physics_dt_s must be positive"),
        ("sample_rate_hz", "sample_rate_hz = 0", "sample_rate_hz must be positive"),
        ("radius_m", "radius_m = 0.0", "radius_m must be positive"),
        ("inertia_kgm2", "inertia_kgm2 = [0.2, -0.2, 0.04]", "inertia must be positive"),
    ] {
        let (t, line) = edit(prefix, with);
        refused(&t, line, needle);
    }
}

#[test]
fn a_control_rate_must_divide_the_physics_rate() {
    let (t, line) = edit("control_rate_hz", "control_rate_hz = 300");
    refused(&t, line, "whole number of physics steps");
    let (t, line) = edit("control_rate_hz", "control_rate_hz = 2000");
    refused(&t, line, "whole number of physics steps");
}

#[test]
fn gains_too_stiff_for_the_physics_step_are_refused() {
    let (t, line) = edit("k4 = ", "k4 = 200.0");
    refused(&t, line, "too stiff");
}

#[test]
fn vehicle_lists_must_be_consistent() {
    let (t, line) = edit("id = 3", "id = 2");
    refused(&t, line, "used twice");
    let (t, line) = edit("id = 4", "id = 9");
    refused(&t, line, "out of range");
    let (t, line) = edit("leader = 5", "leader = 6");
    refused(&t, line, "not a vehicle");
    let (t, line) = edit("leader = 5", "leader = 0");
    refused(&t, line, "not a vehicle");
    let (t, line) = edit("offset_m = [-0.5, 0.0, 0.0]", "offset_m = [0.0, 0.5, 0.0]");
    refused(&t, line, "same slot");
}

#[test]
fn a_follower_needs_a_start() {
    let (t, _) = edit("position_m = [0.8, 1.5, 0.0]", "");
    let e = parse(&t).err();
    assert!(e.is_some_and(|e| e.message.contains("no position_m")));
}

#[test]
fn bad_topologies_are_refused_and_the_cut_off_vehicles_named() {
    let (t, line) = edit("topology = ", "topology = \"mesh\"");
    refused(&t, line, "unknown topology");
    let (t, line) = edit("topology = ", "topology = \"edges\"");
    refused(&t, line, "needs an edges list");
    let (t, line) = edit("topology = ", "topology = \"edges\"\nedges = [[5, 1], [1, 2], [3, 4]]");
    let e = refused(&t, line, "vehicles 3, 4 cannot hear the leader");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("reachable")));
    let (t, line) = edit("topology = ", "topology = \"edges\"\nedges = [[5, 1], [1, 7]]");
    refused(&t, line + 1, "vehicle 7");
    let (t, line) = edit("topology = ", "topology = \"edges\"\nedges = [[5, 5]]");
    refused(&t, line + 1, "to itself");
    let (t, line) = edit("topology = ", "topology = \"complete\"\nedges = [[5, 1]]");
    refused(&t, line + 1, "only read with topology = \"edges\"");
}

#[test]
fn profiles_are_checked() {
    let (t, line) = edit("kind = \"ideal\"", "kind = \"sporty\"");
    refused(&t, line, "unknown profile");
    let (t, line) = edit("kind = \"ideal\"", "kind = \"ideal\"\nthrust_to_weight = 2.0");
    refused(&t, line, "takes no limits");
    let realistic = include_str!("../../mission/paper-realistic.toml");
    let swap = |from: &str, to: &str| {
        let line = realistic.lines().position(|l| l.starts_with(from)).map_or(0, |i| i + 1);
        (realistic.replacen(from, to, 1), line)
    };
    let (t, line) = swap("thrust_to_weight = 2.5", "thrust_to_weight = 0.9");
    refused(&t, line, "cannot lift");
    let (t, line) = swap("tilt_max_deg = 60.0", "tilt_max_deg = 95.0");
    refused(&t, line, "lose lift");
    let (t, line) = swap("motor_time_constant_s = 0.015", "motor_time_constant_s = -0.1");
    refused(&t, line, "negative");
    let (t, line) = swap("torque_max_nm = [30.0", "torque_max_nm = [0.0");
    refused(&t, line, "torque limits must be positive");
}

#[test]
fn trajectories_are_checked() {
    let (t, line) = edit("kind = \"circle\"", "kind = \"spiral\"");
    refused(&t, line, "unknown trajectory");
    let (t, _) = edit("radius_m", "");
    let e = parse(&t).err();
    assert!(e.is_some_and(|e| e.message.contains("needs radius_m")));
}

#[test]
fn a_vehicle_below_the_ground_is_refused() {
    let (t, line) = edit("position_m = [0.8, 1.5, 0.0]", "position_m = [0.8, 1.5, 0.5]");
    let t = t + "\n[ground]\nz_m = 0.0\n";
    refused(&t, line, "below the ground");
}

#[test]
fn an_unreadable_file_is_reported_without_a_place() {
    let e = Mission::load(Path::new("/nonexistent/quadform/mission.toml")).err();
    let Some(e) = e else { panic!("loaded a file that does not exist") };
    assert_eq!(e.line, 0);
    assert!(e.to_string().contains("cannot read the mission file"));
}

#[test]
fn random_garbage_never_panics() {
    // A cheap deterministic fuzz: byte-level mutations of a valid mission.
    let base = PAPER.as_bytes();
    let mut seed: u64 = 0x9e37_79b9_7f4a_7c15;
    for _ in 0..2000 {
        let mut bytes = base.to_vec();
        for _ in 0..4 {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            let at = (seed as usize) % bytes.len();
            let alphabet = b"=[]\",.0123456789-+eEnaifx \n#";
            bytes[at] = alphabet[(seed >> 32) as usize % alphabet.len()];
        }
        if let Ok(text) = std::str::from_utf8(&bytes) {
            let _ = parse(text);
        }
    }
}

/// The paper's mission with its `[leader_trajectory]` table replaced by `body`.
fn with_trajectory(body: &str) -> String {
    let start = PAPER.find("[leader_trajectory]").unwrap_or(0);
    let end = PAPER[start..].find("[[vehicle]]").map_or(PAPER.len(), |e| start + e);
    format!("{}[leader_trajectory]\n{body}\n\n{}", &PAPER[..start], &PAPER[end..])
}

/// The 1-based line of the first line containing `needle`.
fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).map_or(0, |i| i + 1)
}

#[track_caller]
fn refused_at(body: &str, at: &str, needle: &str) -> MissionError {
    let t = with_trajectory(body);
    refused(&t, line_of(&t, at), needle)
}

const EIGHT: &str = "kind = \"figure-eight\"\ncenter_m = [0.0, 0.0, 5.0]\nsize_m = [6.0, 3.0]\nperiod_s = 8.0";
const WAYPOINTS: &str = "kind = \"waypoints\"\nspeed_mps = 1.0\nwaypoints = [\n  { position_m = [0.0, 0.0, 5.0] },\n  { position_m = [3.0, 0.0, 5.0] },\n  { position_m = [3.0, 3.0, 5.0], speed_mps = 2.0 },\n]";

/// A `.plan` in the temporary folder, and the `[leader_trajectory]` body that flies it.
fn plan_file(name: &str, text: &str) -> String {
    let path = std::env::temp_dir().join(format!("quadform-test-{}-{name}.plan", std::process::id()));
    if let Err(e) = std::fs::write(&path, text) {
        panic!("cannot write {}: {e}", path.display());
    }
    format!("kind = \"plan\"\nfile = \"{}\"\nspeed_mps = 2.0", path.display())
}

fn plan_text(items: &[(u32, f64, f64)]) -> String {
    let items: Vec<String> = items
        .iter()
        .map(|(command, lat, lon)| {
            format!(
                r#"{{"type": "SimpleItem", "command": {command}, "frame": 3, "params": [0, 0, 0, null, {lat}, {lon}, 5]}}"#
            )
        })
        .collect();
    format!(
        r#"{{"fileType": "Plan", "version": 1, "mission": {{"plannedHomePosition": [47.3977, 8.5456, 488], "items": [{}]}}}}"#,
        items.join(", ")
    )
}

#[test]
fn every_trajectory_kind_is_read() {
    let kinds = [
        "kind = \"hover\"\nposition_m = [0.0, 0.0, 5.0]".to_string(),
        EIGHT.to_string() + "\nstart_s = 1.0\nramp_s = 2.0",
        "kind = \"segments\"\nspeed_mps = 1.0\npoints_m = [[0.0, 0.0, 5.0], [2.0, 0.0, 5.0], [2.0, 2.0, 4.0]]"
            .to_string(),
        WAYPOINTS.to_string(),
        plan_file("ok", &plan_text(&[(22, 0.0, 0.0), (16, 47.3978, 8.5456), (16, 47.3978, 8.5457)])),
    ];
    for body in kinds {
        let m = parse(&with_trajectory(&body)).unwrap_or_else(|e| panic!("{e}\n{body}"));
        // The leader starts on its trajectory, at rest at the first point of each new kind.
        assert_eq!(m.vehicles[m.leader].initial_state.velocity_mps, Vector3::zeros(), "{body}");
    }
    let m = parse(&with_trajectory(&plan_file("ok2", &plan_text(&[(22, 0.0, 0.0), (16, 47.3978, 8.5456)]))));
    let m = m.unwrap_or_else(|e| panic!("{e}"));
    assert!((m.trajectory.sample(0.0).position_m - Vector3::new(0.0, 0.0, -5.0)).norm() < 1e-9);
    assert!((m.trajectory.sample(1e3).position_m.x - 11.12).abs() < 0.02);
}

#[test]
fn trajectory_kinds_refuse_keys_of_other_kinds_and_unknown_kinds_list_the_known() {
    let e =
        refused_at(&(EIGHT.to_string() + "\nradius_m = 1.0"), "radius_m", "radius_m is not a key of a figure-eight");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("period_s")), "{e}");
    refused_at("kind = \"hover\"\nposition_m = [0.0, 0.0, 5.0]\nspeed_mps = 1.0", "speed_mps", "not a key of a hover");
    let e = refused_at("kind = \"lissajous\"", "lissajous", "unknown trajectory kind");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("\"figure-eight\"") && h.contains("\"plan\"")), "{e}");
    // A misspelt key is refused by the schema itself.
    refused_at(&(EIGHT.to_string() + "\nperiod = 8.0"), "period =", "unknown field");
}

#[test]
fn figure_eights_are_checked() {
    for (with, needle) in [
        ("period_s = 0.0", "period_s must be positive"),
        ("period_s = -8.0", "period_s must be positive"),
        ("period_s = nan", "finite"),
        ("size_m = [0.0, 3.0]", "size_m must hold two positive finite numbers"),
        ("size_m = [6.0, inf]", "size_m must hold two positive finite numbers"),
        ("center_m = [0.0, nan, 5.0]", "finite"),
    ] {
        let key = &with[..with.find(' ').unwrap_or(0)];
        let body: Vec<String> =
            EIGHT.lines().map(|l| if l.starts_with(key) { with.to_string() } else { l.to_string() }).collect();
        refused_at(&body.join("\n"), with, needle);
    }
    refused_at(&(EIGHT.to_string() + "\nramp_s = -1.0"), "ramp_s", "cannot be negative");
    let t = with_trajectory("kind = \"figure-eight\"\ncenter_m = [0.0, 0.0, 5.0]\nsize_m = [6.0, 3.0]");
    refused(&t, line_of(&t, "[leader_trajectory]"), "needs period_s");
}

#[test]
fn segment_lists_are_checked() {
    let seg = |points: &str, speed: &str| format!("kind = \"segments\"\nspeed_mps = {speed}\npoints_m = {points}");
    refused_at(&seg("[[0.0, 0.0, 5.0]]", "1.0"), "points_m", "at least 2 points");
    refused_at(
        &seg("[[0.0, 0.0, 5.0], [0.0, 0.05, 5.0]]", "1.0"),
        "points_m",
        "point 2 is 0.050 m from the one before",
    );
    refused_at(&seg("[[0.0, 0.0, 5.0], [1.0, 0.0, 5.0]]", "0.0"), "speed_mps", "speed_mps must be positive");
    refused_at(&seg("[[0.0, 0.0, 5.0], [1.0, nan, 5.0]]", "1.0"), "points_m", "finite");
    let t = with_trajectory("kind = \"segments\"\npoints_m = [[0.0, 0.0, 5.0], [1.0, 0.0, 5.0]]");
    refused(&t, line_of(&t, "[leader_trajectory]"), "needs speed_mps");
}

#[test]
fn waypoint_lists_are_checked() {
    let wp = |entries: &str| format!("kind = \"waypoints\"\nspeed_mps = 1.0\nwaypoints = [\n{entries}\n]");
    refused_at(&wp("  { position_m = [0.0, 0.0, 5.0] },"), "waypoints = [", "at least 2 points");
    refused_at(
        &wp("  { position_m = [0.0, 0.0, 5.0] },\n  { position_m = [0.0, 0.0, 5.01] },"),
        "5.01",
        "point 2 is 0.010 m from the one before",
    );
    refused_at(
        &wp("  { position_m = [0.0, 0.0, 5.0], speed_mps = 1.0 },\n  { position_m = [1.0, 0.0, 5.0] },"),
        "[0.0, 0.0, 5.0], speed",
        "the first waypoint takes no speed_mps",
    );
    refused_at(
        &wp("  { position_m = [0.0, 0.0, 5.0] },\n  { position_m = [1.0, 0.0, 5.0], speed_mps = -1.0 },"),
        "-1.0",
        "speed_mps must be positive",
    );
    refused_at(
        &wp("  { position_m = [0.0, 0.0, 5.0] },\n  { position_m = [1.0, 0.0, 5.0], speed_mps = inf },"),
        "inf",
        "finite",
    );
    refused_at(
        &wp("  { position_m = [0.0, 0.0, 5.0] },\n  { position = [1.0, 0.0, 5.0] },"),
        "position =",
        "unknown field",
    );
    let no_speed = "kind = \"waypoints\"\nwaypoints = [\n  { position_m = [0.0, 0.0, 5.0] },\n  { position_m = [1.0, 0.0, 5.0] },\n]";
    refused_at(no_speed, "[1.0, 0.0, 5.0]", "waypoint 2 has no speed_mps");
}

#[test]
fn plans_are_checked_and_their_problems_named() {
    // A file that is not there: the file key, the name and the folder it was looked for in.
    let e = refused_at(
        "kind = \"plan\"\nfile = \"/nonexistent/quadform/x.plan\"\nspeed_mps = 1.0",
        "file =",
        "cannot read the plan file /nonexistent/quadform/x.plan",
    );
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("relative to the mission file")), "{e}");
    let body = plan_file("bad-json", "{\"fileType\": \"Plan\",\n \"mission\": [}");
    refused_at(&body, "file =", "not valid JSON: expected value at line 2");
    let body = plan_file(
        "complex",
        &plan_text(&[])
            .replace("\"items\": []", "\"items\": [{\"type\": \"ComplexItem\", \"complexItemType\": \"survey\"}]"),
    );
    refused_at(&body, "file =", "mission.items[0]: a survey item (ComplexItem) is not read");
    let body = plan_file("land", &plan_text(&[(16, 47.3978, 8.5456), (21, 47.3978, 8.5456)]));
    refused_at(&body, "file =", "mission.items[1]: command 21 (NAV_LAND) is not flown");
    let body = plan_file("close", &plan_text(&[(22, 0.0, 0.0), (16, 47.3977, 8.5456)]));
    refused_at(&body, "file =", "mission.items[1] is 0.000 m from the waypoint before it (mission.items[0])");
    let body = plan_file("one", &plan_text(&[(16, 47.3978, 8.5456)]));
    refused_at(&body, "file =", "has 1 waypoint(s); a plan leader needs at least 2");
    let body = plan_file("frame", &plan_text(&[(22, 0.0, 0.0), (16, 47.3978, 8.5456)])) + "\naltitude_frame = \"agl\"";
    refused_at(&body, "altitude_frame", "unknown altitude_frame \"agl\"");
    let body = plan_file("speed", &plan_text(&[(22, 0.0, 0.0), (16, 47.3978, 8.5456)]))
        .replace("speed_mps = 2.0", "speed_mps = 0.0");
    refused_at(&body, "speed_mps", "speed_mps must be positive");
}

// --- Shapes, formation frames, the compact vehicle list, topologies -------------------------

const WEDGE: &str = include_str!("../../mission/shape-wedge.toml");

/// Replace the first line of `base` starting with `prefix` by `with`; the line number.
fn edit_in(base: &str, prefix: &str, with: &str) -> (String, usize) {
    let mut lines: Vec<String> = base.lines().map(str::to_string).collect();
    let Some(i) = lines.iter().position(|l| l.starts_with(prefix)) else { panic!("no line {prefix:?}") };
    lines[i] = with.to_string();
    (lines.join("\n") + "\n", i + 1)
}

fn ok(text: &str) -> Mission {
    parse(text).unwrap_or_else(|e| panic!("{e}"))
}

/// The paper's mission with a shape: its [[vehicle]] tables lose their offset_m.
fn paper_with(formation_keys: &str) -> String {
    let text: String = PAPER.lines().filter(|l| !l.starts_with("offset_m")).map(|l| format!("{l}\n")).collect();
    text.replace("topology = \"complete\"\n", &format!("topology = \"complete\"\n{formation_keys}\n"))
}

#[test]
fn every_shipped_mission_is_valid() {
    for text in [
        include_str!("../../mission/shape-line.toml"),
        include_str!("../../mission/shape-column.toml"),
        WEDGE,
        include_str!("../../mission/shape-diamond.toml"),
        include_str!("../../mission/shape-ring.toml"),
        include_str!("../../mission/shape-grid.toml"),
        include_str!("../../mission/swarm-20.toml"),
        include_str!("../../mission/swarm-100.toml"),
        include_str!("../../mission/swarm-255.toml"),
    ] {
        ok(text);
    }
}

#[test]
fn a_shape_gives_the_followers_their_slots_in_id_order() {
    // The paper's five with leader 5: followers 1, 2, 3, 4 take the column's slots in order.
    let m = ok(&paper_with("shape = \"column\"\nspacing_m = 1.5"));
    assert_eq!(m.leader, 4);
    let offsets: Vec<_> = m.vehicles.iter().map(|v| v.offset_m).collect();
    let want = [[-1.5, 0.0, 0.0], [-3.0, 0.0, 0.0], [-4.5, 0.0, 0.0], [-6.0, 0.0, 0.0], [0.0, 0.0, 0.0]];
    for (o, w) in offsets.iter().zip(want) {
        assert!((o - Vector3::from(w)).norm() < 1e-12, "{offsets:?}");
    }
    // The heading frame turns them by yaw_deg: 90° puts the column behind, to the west.
    let turned = ok(&paper_with("shape = \"column\"\nspacing_m = 1.5\nframe = \"heading\"")
        .replace("yaw_deg = 0.0", "yaw_deg = 90.0"));
    assert!((turned.vehicles[0].offset_m - Vector3::new(0.0, -1.5, 0.0)).norm() < 1e-12, "{:?}", turned.vehicles[0]);
    assert_eq!(turned.formation_frame, FormationFrame::Fixed, "a constant turn is baked in");
    assert_eq!(turned.vehicles[0].slot_m, Vector3::new(-1.5, 0.0, 0.0));
    // "offsets" is today's explicit form.
    let explicit = ok(&PAPER.replace("topology = \"complete\"\n", "topology = \"complete\"\nshape = \"offsets\"\n"));
    assert_eq!(explicit.vehicles, ok(PAPER).vehicles);
}

#[test]
fn the_compact_vehicle_list_numbers_and_places_the_vehicles() {
    let m = ok(include_str!("../../mission/swarm-255.toml"));
    assert_eq!(m.vehicle_count(), 255);
    assert_eq!((m.vehicles[0].id, m.vehicles[254].id, m.vehicles[m.leader].id), (1, 255, 120));
    // start = "shape": on the ground under the slot, around the leader's starting point (0, 0).
    assert_eq!(m.vehicles[0].offset_m, Vector3::new(14.0, -14.0, 0.0));
    assert_eq!(m.vehicles[0].initial_state.position_m, Vector3::new(14.0, -14.0, 0.0));
    assert!(m.vehicles[m.leader].initial_state.position_m.norm() < 1e-12);
    assert!(m.vehicles.iter().all(|v| v.initial_state.velocity_mps == Vector3::zeros()));
    // start = "grid" with first_id: a square grid in id order, centred on the leader's start.
    let line = include_str!("../../mission/shape-line.toml");
    let m = ok(&line.replace("count = 7\n", "count = 7\nfirst_id = 11\n").replace("leader = 1\n", "leader = 14\n"));
    assert_eq!(m.vehicles.iter().map(|v| v.id).collect::<Vec<_>>(), (11..=17).collect::<Vec<u32>>());
    assert_eq!(m.leader, 3);
    // 7 vehicles: 3 columns, 3 rows, 3 m apart, centred on (4, 0); the first row is the northern one.
    assert!((m.vehicles[0].initial_state.position_m - Vector3::new(7.0, -3.0, 0.0)).norm() < 1e-12);
    assert!((m.vehicles[6].initial_state.position_m - Vector3::new(1.0, -3.0, 0.0)).norm() < 1e-12);
}

#[test]
fn new_topologies_follow_the_slot_order() {
    let five = |kind: &str| ok(&PAPER.replace("topology = \"complete\"", &format!("topology = \"{kind}\""))).topology;
    // Leader 5; followers 1, 2, 3, 4 (indices 0..3) in slot order.
    assert_eq!(five("star"), Topology::from_edges(5, &[(4, 0), (4, 1), (4, 2), (4, 3)]));
    assert_eq!(five("chain"), Topology::from_edges(5, &[(4, 0), (0, 1), (1, 2), (2, 3)]));
    let ring = [(4, 0), (0, 1), (1, 2), (2, 3), (3, 4)];
    let both: Vec<_> = ring.iter().flat_map(|&(a, b)| [(a, b), (b, a)]).collect();
    assert_eq!(five("ring"), Topology::from_edges(5, &both));
}

#[test]
fn malformed_shapes_are_refused() {
    let (t, line) = edit_in(WEDGE, "shape = ", "shape = \"triangle\"");
    let e = refused(&t, line, "unknown shape \"triangle\"");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("\"wedge\"")));
    for bad in ["0.0", "-2.0", "nan", "inf"] {
        let (t, line) = edit_in(WEDGE, "spacing_m = ", &format!("spacing_m = {bad}"));
        refused(&t, line, "spacing_m must be");
    }
    let (t, line) = edit_in(WEDGE, "spacing_m = ", "");
    refused(&t, line - 1, "needs spacing_m");
    let (t, line) = edit_in(WEDGE, "angle_deg = ", "angle_deg = 20.0");
    refused(&t, line, "outside 30 to 90");
    let (t, line) = edit_in(WEDGE, "shape = ", "shape = \"ring\"");
    refused(&t, line + 2, "angle_deg is only read with shape = \"wedge\"");
    let grid = include_str!("../../mission/shape-grid.toml");
    let (t, line) = edit_in(grid, "columns = ", "columns = 0");
    refused(&t, line, "columns = 0");
    let (t, line) = edit_in(grid, "shape = ", "shape = \"line\"");
    refused(&t, line + 2, "columns is only read with shape = \"grid\"");
    let (t, line) = edit("topology = ", "topology = \"complete\"\nspacing_m = 2.0");
    refused(&t, line + 1, "spacing_m is only read with a shape");
}

#[test]
fn an_offset_with_a_shape_is_refused() {
    let text =
        PAPER.replace("topology = \"complete\"\n", "topology = \"complete\"\nshape = \"ring\"\nspacing_m = 1.0\n");
    let line = text.lines().position(|l| l.starts_with("offset_m")).map_or(0, |i| i + 1);
    let e = refused(&text, line, "gives offset_m, but the formation has a shape");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("shape = \"offsets\"")));
}

#[test]
fn malformed_frames_are_refused() {
    let (t, line) = edit_in(WEDGE, "frame = ", "frame = \"body\"");
    refused(&t, line, "unknown formation frame \"body\"");
    let (t, line) = edit_in(WEDGE, "frame = ", "frame = \"velocity\"\nframe_min_speed_mps = 0");
    refused(&t, line + 1, "frame_min_speed_mps must be positive");
    let (t, line) = edit_in(WEDGE, "frame = ", "frame = \"heading\"\nframe_min_speed_mps = 0.1");
    refused(&t, line + 1, "only read with frame = \"velocity\"");
}

#[test]
fn malformed_vehicle_counts_and_ids_are_refused() {
    for bad in ["0", "1", "100001", "-3"] {
        let (t, line) = edit_in(WEDGE, "count = ", &format!("count = {bad}"));
        refused(&t, line, "from 2 to 100000 vehicles");
    }
    let (t, line) = edit_in(WEDGE, "count = ", "count = 7\nfirst_id = 250");
    let e = refused(&t, line + 1, "ids 250 to 256 are not all MAVLink system ids");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("from 1 to 249")));
    let (t, line) = edit_in(WEDGE, "count = ", "count = 7\nfirst_id = 0");
    refused(&t, line + 1, "not all MAVLink system ids");
    let (t, line) = edit_in(WEDGE, "count = ", "count = 7\nfirst_id = 20");
    let _ = line;
    let leader_line = t.lines().position(|l| l.starts_with("leader = ")).map_or(0, |i| i + 1);
    refused(&t, leader_line, "leader = 1 is not a vehicle");
    let (t, line) = edit("id = 4", "id = 300");
    let e = refused(&t, line, "out of range");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("1 to the number of vehicles")));
    let (t, line) = edit_in(WEDGE, "start = ", "start = \"random\"");
    refused(&t, line, "unknown start");
    let (t, line) = edit_in(WEDGE, "start = ", "start = \"shape\"\nstart_spacing_m = 2.0");
    refused(&t, line + 1, "only read with start = \"grid\"");
    let (t, line) = edit_in(WEDGE, "start = ", "start = \"grid\"\nstart_spacing_m = nan");
    refused(&t, line + 1, "finite");
    let (t, line) = edit_in(WEDGE, "count = ", "counts = 7");
    refused(&t, line, "unknown field");
    let (t, line) = edit_in(WEDGE, "start = ", "start = \"grid\"\nassign = \"closest\"");
    let e = refused(&t, line + 1, "unknown assign \"closest\"");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("\"nearest\"")));
}

/// `assign = "nearest"`: each follower takes the follower slot that keeps the total of the
/// squared distances from the starting grid least (the leader keeps its own); the same slots
/// as in id order, only handed out otherwise, and never a longer total.
#[test]
fn nearest_assignment_hands_the_follower_slots_out_by_distance() {
    let grid = include_str!("../../mission/shape-grid.toml");
    let by_id = ok(grid);
    let nearest = ok(&grid.replace("start = \"grid\"", "start = \"grid\"\nassign = \"nearest\""));
    let leader = by_id.leader;
    assert_eq!(nearest.vehicles[leader].offset_m, by_id.vehicles[leader].offset_m, "the leader keeps its slot");
    let origin = by_id.trajectory.sample(0.0).position_m;
    let total = |m: &Mission| -> f64 {
        m.vehicles
            .iter()
            .map(|v| {
                let p = v.initial_state.position_m;
                (p.xy() - (origin + v.offset_m).xy()).norm_squared()
            })
            .sum()
    };
    let key = |v: &nalgebra::Vector3<f64>| ((v.x * 1e6).round() as i64, (v.y * 1e6).round() as i64);
    let mut a: Vec<_> = by_id.vehicles.iter().map(|v| key(&v.offset_m)).collect();
    let mut b: Vec<_> = nearest.vehicles.iter().map(|v| key(&v.offset_m)).collect();
    a.sort_unstable();
    b.sort_unstable();
    assert_eq!(a, b, "the same slots");
    let (t_id, t_nearest) = (total(&by_id), total(&nearest));
    assert!(t_nearest < t_id, "nearest {t_nearest} m² vs id order {t_id} m²");
    for (x, y) in by_id.vehicles.iter().zip(&nearest.vehicles) {
        assert_eq!(x.initial_state.position_m, y.initial_state.position_m, "the vehicles stand where they stood");
    }
}

#[test]
fn the_two_vehicle_forms_cannot_be_mixed_and_the_compact_one_needs_a_shape_and_ground() {
    let mixed = format!("{WEDGE}\n[[vehicle]]\nid = 1\n");
    let line = mixed.lines().position(|l| l.starts_with("[vehicles]")).map_or(0, |i| i + 1);
    let e = refused(&mixed, line, "cannot be mixed");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("count = N")));
    let (t, _) = edit_in(WEDGE, "shape = ", "shape = \"offsets\"");
    let (t, _) = edit_in(&t, "spacing_m = ", "");
    let (t, _) = edit_in(&t, "angle_deg = ", "");
    let line = t.lines().position(|l| l.starts_with("[vehicles]")).map_or(0, |i| i + 1);
    refused(&t, line, "needs a formation shape");
    let no_ground = WEDGE.replace("[ground]\nz_m = 0.0\n", "");
    let line = no_ground.lines().position(|l| l.starts_with("[vehicles]")).map_or(0, |i| i + 1);
    refused(&no_ground, line, "on the ground, and this mission has none");
}

/// `[vehicles] autopilot`: quadform unless set; in the compact form beside `count`, and alone
/// in a `[vehicles]` block beside `[[vehicle]]` tables; an unknown stack is refused at its value.
#[test]
fn the_autopilot_key_names_the_flight_stack() {
    use quadform_sim::FlightStack;
    assert_eq!(ok(PAPER).autopilot, FlightStack::Quadform);
    assert_eq!(ok(WEDGE).autopilot, FlightStack::Quadform);
    let (t, _) = edit_in(WEDGE, "count = ", "count = 7\nautopilot = \"px4\"");
    assert_eq!(ok(&t).autopilot, FlightStack::Px4);
    let tables = format!("{PAPER}\n[vehicles]\nautopilot = \"ardupilot\"\n");
    let m = ok(&tables);
    assert_eq!((m.autopilot, m.vehicles.len()), (FlightStack::ArduPilot, ok(PAPER).vehicles.len()));
    let (t, line) = edit_in(WEDGE, "count = ", "count = 7\nautopilot = \"PX4\"");
    let e = refused(&t, line + 1, "unknown autopilot \"PX4\"");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("\"px4\"") && h.contains("\"ardupilot\"")));
    // Beside tables, [vehicles] may set nothing else; alone it needs a count.
    let mixed = format!("{PAPER}\n[vehicles]\nautopilot = \"px4\"\nassign = \"nearest\"\n");
    let line = mixed.lines().position(|l| l.starts_with("[vehicles]")).map_or(0, |i| i + 1);
    refused(&mixed, line, "cannot be mixed");
    let (t, line) = edit_in(WEDGE, "count = ", "autopilot = \"px4\"");
    let _ = line;
    let line = t.lines().position(|l| l.starts_with("[vehicles]")).map_or(0, |i| i + 1);
    refused(&t, line, "[vehicles] needs count = N");
}

#[test]
fn unreachable_followers_are_named_for_every_id_numbering() {
    // Edges with first_id = 11: vehicles 15 and 17 hear nobody who hears the leader.
    let (t, line) =
        edit_in(WEDGE, "topology = ", "topology = \"edges\"\nedges = [[11, 12], [12, 13], [13, 14], [15, 16]]");
    let t = t.replace("count = 7\n", "count = 7\nfirst_id = 11\n").replace("leader = 1\n", "leader = 11\n");
    let e = refused(&t, line, "vehicles 15, 16, 17 cannot hear the leader (vehicle 11)");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("reachable")));
    // The check is made for the built-in kinds too (they always pass it by construction).
    let f: file::MissionFile = toml::from_str(WEDGE).unwrap_or_else(|e| panic!("{e}"));
    let loc = Locator { path: "m.toml", source: WEDGE };
    let cut = Topology::from_edges(3, &[(0, 1)]);
    let e = formation::check_reachable(&loc, &f.formation, &cut, 0, 3, 1).err();
    assert!(e.is_some_and(|e| e.message.contains("vehicle 3 cannot hear the leader (vehicle 1)")));
    let (t, line) = edit_in(WEDGE, "topology = ", "topology = \"star\"\nundirected = true");
    refused(&t, line + 1, "undirected is not read with topology = \"star\"");
    let (t, line) = edit_in(WEDGE, "topology = ", "topology = \"ring\"\nedges = [[1, 2]]");
    refused(&t, line + 1, "edges are only read with topology = \"edges\"");
}

// ---- The timeline: [[phase]] tables and min_separation_m ----

const RECONFIGURE: &str = include_str!("../../mission/reconfigure.toml");

/// The 1-based line of the last line of `text` containing `needle`.
fn last_line_of(text: &str, needle: &str) -> usize {
    text.lines().collect::<Vec<_>>().iter().rposition(|l| l.contains(needle)).map_or(0, |i| i + 1)
}

#[test]
fn the_reconfigure_timeline_is_planned_with_optimal_assignments() {
    let m = parse(RECONFIGURE).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(m.timeline.phases.len(), 3);
    assert_eq!(m.timeline.min_separation_m, 0.8);
    assert!(
        matches!(m.timeline.phases[0].trigger, timeline::Trigger::Formed { within_m, for_s } if within_m == 0.05 && for_s == 1.0)
    );
    assert!(m.timeline.phases[2].land);
    for p in &m.timeline.phases {
        let Some(c) = &p.change else { continue };
        // The leader keeps the centre; the assignment is the best of every permutation.
        assert_eq!(c.blend.to[m.leader], Vector3::zeros());
        let followers: Vec<usize> = (0..m.vehicle_count()).filter(|&i| i != m.leader).collect();
        let travel = |to: &[usize]| -> f64 {
            followers.iter().zip(to).map(|(&i, &j)| (c.blend.from[i] - c.blend.to[j]).norm()).sum()
        };
        let chosen = travel(&followers);
        let mut best = f64::INFINITY;
        let mut perm = followers.clone();
        permute(&mut perm, 0, &mut |p| best = best.min(travel(p)));
        assert!((chosen - best).abs() < 1e-9, "{chosen} vs {best}");
        assert!(c.closest_m >= m.timeline.min_separation_m);
    }
}

fn permute(v: &mut Vec<usize>, k: usize, f: &mut dyn FnMut(&[usize])) {
    if k == v.len() {
        f(v);
        return;
    }
    for i in k..v.len() {
        v.swap(k, i);
        permute(v, k + 1, f);
        v.swap(k, i);
    }
}

#[test]
fn malformed_phases_are_refused_with_place_and_hint() {
    let cases: &[(&str, &str, &str)] = &[
        ("\n[[phase]]\nat_s = 30.0\nsurprise = 1\n", "surprise = 1", "unknown field"),
        ("\n[[phase]]\ndelay_s = 1.0\nhold = true\n", "[[phase]]", "needs a trigger"),
        ("\n[[phase]]\nat_s = 30.0\nafter = \"formed\"\nhold = true\n", "after = ", "one trigger"),
        ("\n[[phase]]\nafter = \"reaching\"\nhold = true\n", "after = ", "unknown event"),
        ("\n[[phase]]\nat_s = 99.0\nhold = true\n", "at_s = 99.0", "not before the end"),
        ("\n[[phase]]\nat_s = -1.0\nhold = true\n", "at_s = -1.0", "cannot be negative"),
        ("\n[[phase]]\nat_s = 30.0\n", "[[phase]]", "does nothing"),
        ("\n[[phase]]\nat_s = 30.0\nspacing_m = 2.0\n", "spacing_m = 2.0", "only read with a shape"),
        ("\n[[phase]]\nat_s = 30.0\nshape = \"blob\"\nspacing_m = 2.0\n", "shape = \"blob\"", "unknown shape"),
        ("\n[[phase]]\nat_s = 30.0\nshape = \"column\"\n", "shape = \"column\"", "needs spacing_m"),
        (
            "\n[[phase]]\nat_s = 30.0\nshape = \"column\"\nspacing_m = 0.5\n",
            "spacing_m = 0.5",
            "below min_separation_m",
        ),
        ("\n[[phase]]\nat_s = 30.0\nformed_for_s = 2.0\nhold = true\n", "formed_for_s", "only read with after"),
        (
            "\n[[phase]]\nat_s = 30.0\nshape = \"line\"\nspacing_m = 2.0\ntransition_s = 0.0\n",
            "transition_s",
            "must be positive",
        ),
    ];
    // These come after the landing phase: put them before it by dropping the landing.
    let base = RECONFIGURE.replace(
        "after = \"formed\"\ndelay_s = 4.0\nland = true\n",
        "after = \"formed\"\ndelay_s = 4.0\nhold = true\n",
    );
    assert_ne!(base, RECONFIGURE);
    for (with, at, needle) in cases {
        let text = format!("{base}{with}");
        refused(&text, last_line_of(&text, at), needle);
    }
    // After a landing, nothing.
    let text = format!("{RECONFIGURE}\n[[phase]]\nat_s = 30.0\nhold = true\n");
    refused(&text, last_line_of(&text, "at_s = 30.0") - 1, "after a landing");
    // A transition through another slot, and a turning frame.
    let tight = RECONFIGURE.replace("min_separation_m = 0.8", "min_separation_m = 1.0");
    refused(&tight, last_line_of(&tight, "shape = \"ring\""), "on the way to \"ring\"");
    let turning = RECONFIGURE.replace(
        "spacing_m = 2.0\n\n[leader_trajectory]",
        "spacing_m = 2.0\nframe = \"velocity\"\n\n[leader_trajectory]",
    );
    assert_ne!(turning, RECONFIGURE);
    refused(&turning, last_line_of(&turning, "shape = \"wedge\""), "does not turn");
    let close = RECONFIGURE.replace("min_separation_m = 0.8", "min_separation_m = 2.5");
    let formation_spacing = close.lines().position(|l| l.starts_with("spacing_m = 2.0")).map_or(0, |i| i + 1);
    refused(&close, formation_spacing, "start");
}

/// The key's old home, `[formation] min_separation_m`, is refused where it stands, with the
/// way to its new one.
#[test]
fn min_separation_m_in_formation_is_refused_with_where_it_moved() {
    let old = RECONFIGURE.replace(
        "spacing_m = 2.0\n\n[leader_trajectory]",
        "spacing_m = 2.0\nmin_separation_m = 0.8\n\n[leader_trajectory]",
    );
    assert_ne!(old, RECONFIGURE);
    let e = parse(&old).expect_err("refused");
    let line = old.lines().position(|l| l == "min_separation_m = 0.8").map_or(0, |i| i + 1);
    assert_eq!((e.line, e.column), (line, 20), "{e}");
    assert!(e.message.contains("moved from [formation] to [limits]"), "{e}");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("under [limits] as min_separation_m = 0.8")), "{e}");
}

// ── [limits] ────────────────────────────────────────────────────────────────────────────────

/// The paper's mission with `[limits]` appended (after its last [[vehicle]] table); the line
/// of the first appended key is `lines + 2`.
fn paper_limits(base: &str, keys: &str) -> (String, usize) {
    let line = base.lines().count() + 2;
    (format!("{base}[limits]\n{keys}\n"), line)
}

/// The paper's mission with a 2.5 m circle: the leader reaches x = −2.5 at t = 1 s.
fn wide_paper() -> String {
    edit("radius_m = ", "radius_m = 2.5").0
}

#[test]
fn limits_are_optional_and_read_when_given() {
    assert_eq!(ok(PAPER).limits, Limits::default());
    assert_eq!(ok(PAPER).formation_spec().fence, None);
    let keys = "min_separation_m = 0.4\nmax_speed_mps = 3.5\nfence = { kind = \"box\", min_m = [-3, -3, -3], max_m = [3, 3, 6] }";
    let m = ok(&paper_limits(PAPER, keys).0);
    assert_eq!(m.limits.min_separation_m, Some(0.4));
    assert_eq!(m.limits.max_speed_mps, Some(3.5));
    let fence =
        crate::control::Fence::Box { min_m: Vector3::new(-3.0, -3.0, -3.0), max_m: Vector3::new(3.0, 3.0, 6.0) };
    assert_eq!(m.limits.fence, Some(fence));
    assert_eq!(m.formation_spec().fence, Some(fence), "the fence reaches the control core");
}

#[test]
fn a_cylinder_fence_takes_altitudes() {
    let keys = "fence = { kind = \"cylinder\", center_m = [0, 0], radius_m = 3, floor_alt_m = -6, ceiling_alt_m = 3 }";
    let m = ok(&paper_limits(PAPER, keys).0);
    let fence = crate::control::Fence::Cylinder { center_m: [0.0, 0.0], radius_m: 3.0, z_min_m: -3.0, z_max_m: 6.0 };
    assert_eq!(m.limits.fence, Some(fence));
}

#[test]
fn slots_closer_than_the_minimum_separation_are_refused_by_name() {
    // The leader's slot is the centre, 0.5 m from vehicle 1's.
    let (text, line) = paper_limits(PAPER, "min_separation_m = 0.6");
    let e = refused(&text, line, "the slots of vehicles 1 and 5 are 0.500 m apart");
    assert!(e.message.contains("min_separation_m = 0.6"), "{e}");
}

#[test]
fn vehicles_starting_closer_than_the_minimum_separation_are_refused_by_name() {
    let base = edit("position_m = [-1.5, 0.9, -2.0]", "position_m = [0.8, 1.3, 0.0]").0;
    let (text, line) = paper_limits(&base, "min_separation_m = 0.3");
    refused(&text, line, "vehicles 1 and 2 start 0.200 m apart");
    ok(&paper_limits(&base, "min_separation_m = 0.19").0);
}

#[test]
fn a_trajectory_faster_than_max_speed_is_refused() {
    let (text, line) = paper_limits(PAPER, "max_speed_mps = 3.0");
    refused(&text, line, "the leader's trajectory reaches 3.142 m/s");
    ok(&paper_limits(PAPER, "max_speed_mps = 3.2").0);
}

#[test]
fn max_tilt_only_tightens_a_realistic_profile() {
    let (text, line) = paper_limits(PAPER, "max_tilt_deg = 30");
    refused(&text, line, "needs a realistic profile");
    let realistic = include_str!("../../mission/paper-realistic.toml");
    let (text, line) = paper_limits(realistic, "max_tilt_deg = 70");
    refused(&text, line, "above the profile's own tilt limit of 60.0°");
    let m = ok(&paper_limits(realistic, "max_tilt_deg = 30").0);
    let tan = m.vehicle_models()[0].limits.tan_tilt_max;
    let expected = (30f64.to_radians() - crate::control::saturation::TILT_MARGIN_RAD).tan();
    assert!((tan - expected).abs() < 1e-12, "the commander's tilt is tightened: tan {tan} vs {expected}");
    assert_eq!(m.profile.tilt_max_rad, 60f64.to_radians(), "the vehicle's own limit is left alone");
}

#[test]
fn a_trajectory_leaving_the_fence_is_refused_with_its_time_and_point() {
    let fence = "fence = { kind = \"box\", min_m = [-2, -3, -3], max_m = [2.6, 3, 6] }";
    let (text, line) = paper_limits(&wide_paper(), fence);
    let e = refused(&text, line, "the leader's trajectory leaves the fence at t = 0.80 s, at (-2.0");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("NED")), "{e}");
}

#[test]
fn a_slot_leaving_the_fence_is_refused_by_name() {
    // The leader stays inside (x ≥ −2.5), vehicle 2's slot 0.5 m behind it does not.
    let fence = "fence = { kind = \"box\", min_m = [-2.7, -3, -3], max_m = [3.1, 3, 6] }";
    let (text, line) = paper_limits(&wide_paper(), fence);
    refused(&text, line, "the slot of vehicle 2 leaves the fence at t = 0.84 s");
}

#[test]
fn a_vehicle_starting_outside_the_fence_is_refused() {
    let fence = "fence = { kind = \"box\", min_m = [-3, -3, -1], max_m = [3, 3, 6] }";
    let (text, line) = paper_limits(PAPER, fence);
    refused(&text, line, "vehicle 2 starts outside the fence");
}

#[test]
fn malformed_fences_are_refused_with_a_hint() {
    let cases = [
        ("fence = { kind = \"box\", min_m = [-3, -3, 6], max_m = [3, 3, -3] }", "the box is empty along z (down)"),
        ("fence = { kind = \"box\", min_m = [-3, -3, -3] }", "a box fence needs min_m and max_m"),
        (
            "fence = { kind = \"box\", min_m = [-3, -3, -3], max_m = [3, 3, 6], radius_m = 2 }",
            "takes min_m and max_m only",
        ),
        ("fence = { kind = \"sphere\", radius_m = 2 }", "unknown fence kind \"sphere\""),
        (
            "fence = { kind = \"cylinder\", center_m = [0, 0], radius_m = 3, floor_alt_m = 3, ceiling_alt_m = -6 }",
            "ceiling_alt_m = -6 is not above floor_alt_m = 3",
        ),
        (
            "fence = { kind = \"cylinder\", center_m = [0, 0], radius_m = -3, floor_alt_m = -6, ceiling_alt_m = 3 }",
            "radius_m must be positive",
        ),
        (
            "fence = { kind = \"cylinder\", center_m = [0, 0], radius_m = 3 }",
            "needs center_m, radius_m, floor_alt_m and ceiling_alt_m",
        ),
        ("fence = { kind = \"box\", min = [-3, -3, -3], max_m = [3, 3, 6] }", "unknown field `min`"),
        ("max_speed = 3", "unknown field `max_speed`"),
        ("min_separation_m = 0", "min_separation_m must be positive"),
        ("max_speed_mps = nan", "max_speed_mps must be a finite number"),
    ];
    for (keys, needle) in cases {
        let (text, line) = paper_limits(PAPER, keys);
        refused(&text, line, needle);
    }
}

// ---- after = "reached" and the external leader ----

#[test]
fn after_reached_fires_at_the_end_of_the_trajectory_not_before() {
    // reconfigure.toml's leader flies a waypoints spline; its end is known.
    let text = RECONFIGURE
        .replace(
            "after = \"formed\"\ndelay_s = 4.0\nland = true\n",
            "after = \"reached\"\ndelay_s = 1.5\nland = true\n",
        )
        .replace("duration_s = 40.0", "duration_s = 90.0");
    assert_ne!(text, RECONFIGURE);
    let m = ok(&text);
    let end = m.trajectory.end_s().unwrap_or(f64::NAN);
    assert!(end > 6.0 && end < m.duration_s, "end {end}");
    let last = m.timeline.phases.len() - 1;
    assert_eq!(m.timeline.phases[last].trigger, timeline::Trigger::Reached(end));
    // Only the landing phase: the runner lands at end + delay, not a tick before.
    let only = timeline::Timeline { phases: vec![m.timeline.phases[last].clone()], ..m.timeline.clone() };
    let offsets: Vec<Vector3<f64>> = m.vehicles.iter().map(|v| v.offset_m).collect();
    let mut runner = timeline::TimelineRunner::new(&only, &offsets);
    let dt = 0.01;
    let mut fired = None;
    for k in 0..((m.duration_s / dt) as usize) {
        let t = k as f64 * dt;
        runner.observe(t, 0.0, &m.trajectory.sample(t));
        if runner.landed() {
            fired = Some(t);
            break;
        }
    }
    let fired = fired.unwrap_or(f64::NAN);
    assert!(fired >= end + 1.5 - 1e-9 && fired < end + 1.5 + dt + 1e-9, "fired at {fired}, end {end}");
    assert_eq!(runner.events().len(), 1);
    // The leader has stopped there.
    assert_eq!(m.trajectory.sample(fired).velocity_mps, Vector3::zeros());
}

#[test]
fn after_reached_is_refused_for_a_trajectory_without_an_end() {
    for body in [EIGHT, "kind = \"hover\"\nposition_m = [0.0, 0.0, 5.0]"] {
        let text = format!("{}\n[[phase]]\nafter = \"reached\"\nhold = true\n", with_trajectory(body));
        let e = refused(&text, last_line_of(&text, "after = \"reached\""), "has no end");
        assert!(e.hint.as_deref().is_some_and(|h| h.contains("segments, waypoints or plan")), "{e}");
        assert_eq!(e.column, 9, "at the value: {e}");
    }
    // Circle too.
    let circle = "kind = \"circle\"\ncenter_m = [0.0, 0.0, 5.0]\nradius_m = 1.0\nangular_rate_radps = 1.0";
    let text = format!("{}\n[[phase]]\nafter = \"reached\"\nhold = true\n", with_trajectory(circle));
    refused(&text, last_line_of(&text, "after = \"reached\""), "circle trajectory has no end");
}

#[test]
fn an_external_leader_starts_and_holds_where_its_vehicle_starts() {
    let placed = |text: String| text.replace("id = 5   #", "id = 5\nposition_m = [0.5, -1.0, -4.0]\n#");
    let m = ok(&placed(with_trajectory("kind = \"external\"")));
    assert!(m.trajectory.is_external());
    let start = m.vehicles[m.leader].initial_state.position_m;
    assert_eq!(start, Vector3::new(0.5, -1.0, -4.0));
    for t in [0.0, 3.0, 1e3] {
        let s = m.trajectory.sample(t);
        assert_eq!((s.position_m, s.velocity_mps), (start, Vector3::zeros()));
    }
    // It takes no keys.
    let e = refused_at(
        "kind = \"external\"\nposition_m = [0.0, 0.0, 5.0]",
        "position_m = [0.0, 0.0, 5.0]",
        "not a key of an external",
    );
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("flown by someone else")), "{e}");
    refused_at("kind = \"external\"\nstart_s = 2.0", "start_s", "not a key of an external");
    // And its leader needs a position to start from.
    let e = parse(&with_trajectory("kind = \"external\"")).err();
    assert!(e.is_some_and(|e| e.message.contains("external trajectory, and has no position_m")));
}

#[test]
fn world_and_sensors_are_read_with_their_units_and_default_to_nothing() {
    // Without the sections: calm and exact, seed 1.
    let m = parse(PAPER).unwrap_or_else(|e| panic!("{e}"));
    assert!(m.wind.is_calm() && m.sensor_noise.is_exact());
    assert_eq!((m.wind.seed, m.sensor_noise.seed), (1, 1));
    let windy = parse(include_str!("../../mission/paper-windy.toml")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(windy.wind.steady_mps, Vector3::new(3.0, 0.0, 0.0));
    assert_eq!((windy.wind.gust_std_mps, windy.wind.gust_time_s, windy.wind.seed), (1.0, 2.0, 7));
    let n = windy.sensor_noise;
    assert_eq!((n.position_m, n.velocity_mps, n.seed), (0.02, 0.05, 7));
    assert!((n.attitude_rad - 0.5f64.to_radians()).abs() < 1e-15);
    // A steady wind needs no gust time; only the sensors' own keys are theirs.
    let realistic = include_str!("../../mission/paper-realistic.toml");
    let steady = format!("{realistic}\n[world]\nwind_mps = [0.0, 2.0, 0.0]\n");
    let m = parse(&steady).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((m.wind.steady_mps.y, m.wind.gust_std_mps), (2.0, 0.0));
    let line = realistic.lines().count() + 3;
    refused(&format!("{realistic}\n[sensors]\nwind_mps = [1.0, 0.0, 0.0]\n"), line, "unknown field `wind_mps`");
    // The ideal vehicle has no drag: a wind would do nothing, and is refused.
    let (text, line) = edit("zzz", "[world]\nwind_mps = [3.0, 0.0, 0.0]");
    refused(&text, line + 1, "this wind would do nothing");
    // Sensor noise needs no drag.
    let (text, _) = edit("zzz", "[sensors]\nposition_noise_m = 0.1");
    assert_eq!(parse(&text).map(|m| m.sensor_noise.position_m), Ok(0.1));
}

// ---- The telemetry filter ----

#[test]
fn the_telemetry_filter_takes_both_noises_or_none() {
    assert!(ok(PAPER).telemetry_filter.is_none(), "off unless asked for");
    let (t, _) =
        edit_in(PAPER, "k4 = ", "k4 = 30.0\ntelemetry_position_noise_m = 0.02\ntelemetry_velocity_noise_mps = 0.05");
    let f = ok(&t).telemetry_filter.unwrap_or_else(|| panic!("filter"));
    assert_eq!((f.position_noise_m, f.velocity_noise_mps), (0.02, 0.05));
    assert_eq!(f.accel_uncertainty_mps2, crate::control::estimator::DEFAULT_ACCEL_UNCERTAINTY_MPS2);
    let (t, line) = edit_in(PAPER, "k4 = ", "k4 = 30.0\ntelemetry_position_noise_m = 0.02");
    refused(&t, line + 1, "needs both telemetry_position_noise_m and telemetry_velocity_noise_mps");
    let (t, line) =
        edit_in(PAPER, "k4 = ", "k4 = 30.0\ntelemetry_position_noise_m = 0.02\ntelemetry_velocity_noise_mps = 0.0");
    refused(&t, line + 2, "telemetry_velocity_noise_mps must be positive");
    let (t, line) = edit_in(PAPER, "k4 = ", "k4 = 30.0\ntelemetry_accel_uncertainty_mps2 = 2.0");
    refused(&t, line + 1, "without the telemetry filter's noises");
}

/// Past 255 vehicles quadform places them on networks, 255 to a network in id order; a mission
/// that fits one keeps its ids as system ids on network 0 (docs/missions.md, "Networks").
#[test]
fn vehicles_are_placed_on_networks_in_id_order() {
    let addresses = |m: &Mission| m.vehicles.iter().map(|v| (v.id, v.network, v.system_id)).collect::<Vec<_>>();
    let m = ok(&WEDGE.replace("count = 7", "count = 7\nfirst_id = 11").replace("leader = 1\n", "leader = 11\n"));
    assert!(m.fits_one_network() && m.multi_network_problem().is_none());
    assert_eq!(addresses(&m)[0], (11, 0, 11));
    let (t, _) = edit_in(WEDGE, "count = ", "count = 600");
    let m = ok(&t);
    let a = addresses(&m);
    assert_eq!(
        (a[0], a[254], a[255], a[509], a[510], a[599]),
        ((1, 0, 1), (255, 0, 255), (256, 1, 1), (510, 1, 255), (511, 2, 1), (600, 2, 90))
    );
    assert_eq!(m.network_count(), 3);
    assert!(m.multi_network_problem().is_some_and(|p| p.contains("does not yet")));
    let (t, _) = edit_in(WEDGE, "count = ", "count = 7\nper_network = 3");
    let a = addresses(&ok(&t));
    assert_eq!(
        a.iter().map(|x| (x.1, x.2)).collect::<Vec<_>>(),
        [(0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3), (2, 1)]
    );
    let (t, line) = edit_in(WEDGE, "count = ", "count = 7\nper_network = 256");
    refused(&t, line + 1, "a MAVLink network holds from 1 to 255 vehicles");
}

/// `[[vehicle]]` tables may say their network (and system id): all or none, at most 255 to a
/// network, one vehicle per (network, system id).
#[test]
fn vehicle_tables_name_their_networks() {
    let with_networks = |networks: &[&str]| {
        let mut k = 0;
        PAPER
            .lines()
            .map(|l| {
                if l.starts_with("id = ") && k < networks.len() {
                    k += 1;
                    format!("{l}\n{}\n", networks[k - 1])
                } else {
                    format!("{l}\n")
                }
            })
            .collect::<String>()
    };
    let m = ok(&with_networks(&["network = 0", "network = 1", "network = 1", "network = 2", "network = 2"]));
    let a: Vec<_> = m.vehicles.iter().map(|v| (v.network, v.system_id)).collect();
    assert_eq!(a, [(0, 1), (1, 1), (1, 2), (2, 1), (2, 2)]);
    let m = ok(&with_networks(&["network = 0", "network = 0", "network = 0", "network = 0", "network = 0"]));
    assert!(m.fits_one_network() && m.vehicles.iter().all(|v| u32::from(v.system_id) == v.id));
    let t = with_networks(&[
        "network = 0",
        "network = 1\nsystem_id = 7",
        "network = 1\nsystem_id = 7",
        "network = 2",
        "network = 2",
    ]);
    let line = t.lines().enumerate().filter(|(_, l)| l.starts_with("system_id = 7")).nth(1).map_or(0, |(i, _)| i + 1);
    let e = refused(&t, line, "are both system 7 on network 1");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("(network, system id)")));
    let t = with_networks(&["network = 0", "network = 1"]);
    let line = t.lines().position(|l| l == "id = 3").map_or(0, |i| i + 1);
    refused(&t, line, "vehicle 3 gives no network, and 2 other vehicles do");
    let t = with_networks(&["network = 0", "network = -1", "network = 0", "network = 0", "network = 0"]);
    refused(&t, line_of(&t, "network = -1"), "network = -1 is out of range");
    let t = with_networks(&["network = 0\nsystem_id = 0", "network = 0", "network = 0", "network = 0", "network = 0"]);
    refused(&t, line_of(&t, "system_id = 0"), "system_id = 0 is not a MAVLink system id");
}

/// 256 tables on one network: the 256th is refused at its network key.
#[test]
fn a_network_holds_at_most_255_vehicles() {
    let (head, _) = PAPER.split_once("[[vehicle]]").unwrap_or((PAPER, ""));
    let head = head.replace("topology = \"complete\"", "topology = \"star\"");
    let mut t = head.to_string();
    for id in 1..=257 {
        let network = if id == 257 { 1 } else { 0 };
        t.push_str(&format!(
            "[[vehicle]]\nid = {id}\nnetwork = {network}\nposition_m = [{}.0, 0.0, -1.0]\noffset_m = [{}.0, 0.0, 0.0]\n\n",
            id * 2,
            id * 2
        ));
    }
    let t = t.replace("leader = 5", "leader = 1");
    let line = t.lines().enumerate().filter(|(_, l)| l.starts_with("network = ")).nth(255).map_or(0, |(i, _)| i + 1);
    let e = refused(&t, line, "vehicle 256 is the 256th on network 0");
    assert!(e.hint.as_deref().is_some_and(|h| h.contains("another network")));
}

#[test]
fn a_setpoint_lead_is_within_one_control_period() {
    // paper.toml: 1 kHz control, a period of 1 ms. None given: no lead.
    assert_eq!(parse(PAPER).map(|m| m.setpoint_lead_s).ok(), Some(0.0));
    let with = |lead: &str| PAPER.replacen("[control]\n", &format!("[control]\nsetpoint_lead_s = {lead}\n"), 1);
    assert_eq!(parse(&with("0.0005")).map(|m| m.setpoint_lead_s).ok(), Some(0.0005));
    let line = PAPER.lines().position(|l| l == "[control]").map_or(0, |i| i + 2);
    for bad in ["0.002", "-0.0001"] {
        refused(&with(bad), line, "not a lead within one control period");
    }
    // paper-udp's, uncommented (docs/separation.md, "What took the room").
    let udp =
        include_str!("../../mission/paper-udp.toml").replace("# setpoint_lead_s = 0.01", "setpoint_lead_s = 0.01");
    assert_eq!(parse(&udp).map(|m| m.setpoint_lead_s).ok(), Some(0.01));
}

#[test]
fn the_feedback_turn_bound_is_sparse_by_default_and_a_bad_value_is_refused() {
    use crate::mission::FeedbackTurnBound;
    assert_eq!(parse(PAPER).map(|m| m.feedback_turn_bound).ok(), Some(FeedbackTurnBound::Sparse));
    let with = |v: &str| PAPER.replacen("[control]\n", &format!("[control]\nfeedback_turn_bound = {v}\n"), 1);
    assert_eq!(parse(&with("\"always\"")).map(|m| m.feedback_turn_bound).ok(), Some(FeedbackTurnBound::Always));
    assert_eq!(parse(&with("\"off\"")).map(|m| m.feedback_turn_bound).ok(), Some(FeedbackTurnBound::Off));
    let line = PAPER.lines().position(|l| l == "[control]").map_or(0, |i| i + 2);
    refused(&with("\"everywhere\""), line, "unknown feedback_turn_bound \"everywhere\"");
    // The shape and swap missions on the complete graph ask for it (docs/separation.md).
    for text in [include_str!("../../mission/shape-line.toml"), include_str!("../../mission/swap-8.toml")] {
        assert_eq!(parse(text).map(|m| m.feedback_turn_bound).ok(), Some(FeedbackTurnBound::Always));
    }
}

#[test]
fn torque_saturation_is_per_axis_by_default_the_mixer_on_request_and_a_bad_value_is_refused() {
    use quadform_sim::profile::TorqueSaturation;
    let base = include_str!("../../mission/shape-diamond.toml");
    let with = |v: &str| {
        base.replacen("kind = \"realistic\"\n", &format!("kind = \"realistic\"\ntorque_saturation = {v}\n"), 1)
    };
    let mode = |t: &str| parse(t).map(|m| m.profile.torque_saturation).ok();
    assert_eq!(mode(base), Some(TorqueSaturation::PerAxis));
    assert_eq!(mode(&with("\"axis\"")), Some(TorqueSaturation::PerAxis));
    assert_eq!(mode(&with("\"mixer\"")), Some(TorqueSaturation::Mixer));
    let line = base.lines().position(|l| l == "kind = \"realistic\"").map_or(0, |i| i + 2);
    refused(&with("\"motors\""), line, "unknown torque_saturation \"motors\"");
    // The ideal vehicle has no torque limit to cut.
    let ideal = PAPER.replacen("kind = \"ideal\"\n", "kind = \"ideal\"\ntorque_saturation = \"mixer\"\n", 1);
    assert!(parse(&ideal).is_err());
}
