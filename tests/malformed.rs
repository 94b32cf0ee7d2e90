//! The malformed-mission corpus, tests/malformed/*.toml: every case is refused at its line,
//! with its problem and a hint, by the library and by `quadform check`, and none panics.
//!
//! A case is a file: a small mission with one thing wrong, opened by comment lines that say
//! what must come out (see tests/malformed/README.md). A new case is a new file; this test
//! finds it. All mismatches are collected before failing, so one run shows every one.

use std::path::{Path, PathBuf};
use std::process::Command;

use quadform::mission::Mission;

/// The categories the file names start with, and how many cases each must hold at least.
const CATEGORIES: [(&str, usize); 7] =
    [("syntax", 5), ("types", 5), ("keys", 5), ("values", 10), ("vehicles", 5), ("topology", 5), ("trajectory", 5)];

struct Case {
    path: PathBuf,
    name: String,
    expect: String,
    hint: String,
    line: usize,
}

fn corpus() -> Vec<Case> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join("malformed");
    let Ok(entries) = std::fs::read_dir(&dir) else { panic!("no {}", dir.display()) };
    let mut paths: Vec<PathBuf> =
        entries.flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|e| e == "toml")).collect();
    paths.sort();
    paths.into_iter().map(|path| read_case(&path)).collect()
}

/// The `# expect:`, `# hint:` and `# line:` comments at the top of a case.
fn read_case(path: &Path) -> Case {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let header = |key: &str| {
        text.lines()
            .take_while(|l| l.starts_with('#'))
            .find_map(|l| l.strip_prefix(&format!("# {key}: ")).map(str::to_string))
            .unwrap_or_else(|| panic!("{}: no `# {key}:` line at the top", path.display()))
    };
    let line = header("line");
    Case {
        name: path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
        expect: header("expect"),
        hint: header("hint"),
        line: line.parse().unwrap_or_else(|_| panic!("{}: `# line: {line}` is not a number", path.display())),
        path: path.to_path_buf(),
    }
}

#[test]
fn the_corpus_covers_every_category() {
    let cases = corpus();
    assert!(cases.len() >= 50, "only {} cases", cases.len());
    for (category, least) in CATEGORIES {
        let n = cases.iter().filter(|c| c.name.starts_with(&format!("{category}-"))).count();
        assert!(n >= least, "{n} {category} cases, want at least {least}");
    }
    for c in &cases {
        assert!(CATEGORIES.iter().any(|(k, _)| c.name.starts_with(&format!("{k}-"))), "{}: no category", c.name);
        assert!(!c.expect.is_empty() && c.line >= 1, "{}: empty expectation", c.name);
    }
}

#[test]
fn every_case_is_refused_at_its_line_with_its_problem_and_a_hint() {
    let mut wrong = Vec::new();
    for c in corpus() {
        let path = c.path.clone();
        let loaded = std::panic::catch_unwind(move || Mission::load(&path));
        let e = match loaded {
            Err(_) => {
                wrong.push(format!("{}: panicked", c.name));
                continue;
            }
            Ok(Ok(_)) => {
                wrong.push(format!("{}: accepted (expected {:?})", c.name, c.expect));
                continue;
            }
            Ok(Err(e)) => e,
        };
        let shown = e.to_string();
        if !shown.starts_with(&format!("{}:{}:", c.path.display(), c.line)) {
            wrong.push(format!("{}: expected line {}, got: {shown}", c.name, c.line));
        }
        if e.column < 1 {
            wrong.push(format!("{}: no column: {shown}", c.name));
        }
        if !e.message.contains(&c.expect) {
            wrong.push(format!("{}: expected {:?} in: {shown}", c.name, c.expect));
        }
        if !e.hint.as_deref().is_some_and(|h| h.contains(&c.hint)) {
            wrong.push(format!("{}: expected a hint with {:?}: {shown}", c.name, c.hint));
        }
    }
    assert!(wrong.is_empty(), "{} of the corpus' cases are off:\n{}", wrong.len(), wrong.join("\n"));
}

#[test]
fn quadform_check_refuses_every_case_with_exit_code_2() {
    let cases = corpus();
    let mut wrong = Vec::new();
    for c in &cases {
        let out = Command::new(env!("CARGO_BIN_EXE_quadform")).arg("check").arg(&c.path).output();
        let Ok(out) = out else { panic!("could not run quadform") };
        let err = String::from_utf8_lossy(&out.stderr);
        let at = format!("error: {}:{}:", c.path.display(), c.line);
        if out.status.code() != Some(2) || !err.starts_with(&at) || !err.contains(&c.expect) || err.contains("panicked")
        {
            wrong.push(format!("{}: exit {:?}, stderr: {err}", c.name, out.status.code()));
        }
        if !out.stdout.is_empty() {
            wrong.push(format!("{}: printed a report for an invalid mission", c.name));
        }
    }
    assert!(wrong.is_empty(), "{} cases are off:\n{}", wrong.len(), wrong.join("\n"));

    // All at once: each is reported, one `error:` line apiece, and the exit code is still 2.
    let out = Command::new(env!("CARGO_BIN_EXE_quadform")).arg("check").args(cases.iter().map(|c| &c.path)).output();
    let Ok(out) = out else { panic!("could not run quadform") };
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().filter(|l| l.starts_with("error: ")).count(), cases.len(), "{err}");
}
