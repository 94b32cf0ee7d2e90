//! The documentation's examples work: every ```toml block in docs/missions.md that holds a
//! whole mission parses and validates.

use quadform::mission::Mission;

#[test]
fn the_mission_reference_example_is_a_valid_mission() {
    let text = include_str!("../docs/missions.md");
    let blocks: Vec<&str> = text.split("```toml").skip(1).filter_map(|b| b.split("```").next()).collect();
    let whole: Vec<&&str> = blocks.iter().filter(|b| b.contains("[mission]")).collect();
    assert!(!whole.is_empty(), "docs/missions.md has a complete example");
    for b in whole {
        if let Err(e) = Mission::parse(b, "docs/missions.md example") {
            panic!("{e}");
        }
    }
}
