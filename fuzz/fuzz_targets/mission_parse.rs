//! Arbitrary text into the mission parser and validator ([`Mission::parse`]).
//!
//! Asserts: nothing panics; a refusal points into the text (`line ≥ 1`, `column ≥ 1`, the line
//! within the text) and prints as `path:line:column: problem`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use quadform::mission::Mission;

fuzz_target!(|text: &str| {
    if let Err(e) = Mission::parse(text, "fuzz.toml") {
        let lines = text.split('\n').count();
        assert!(e.line >= 1 && e.line <= lines, "line {} of {lines}: {e}", e.line);
        assert!(e.column >= 1, "column {}: {e}", e.column);
        let shown = e.to_string();
        let place = format!("fuzz.toml:{}:{}: ", e.line, e.column);
        assert!(shown.starts_with(&place), "{shown:?} does not start with {place:?}");
    }
});
