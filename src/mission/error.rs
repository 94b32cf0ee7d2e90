//! Mission errors that point at the file: `path:line:column: problem` and a hint.

use std::fmt;
use std::ops::Range;

/// A mission that cannot be flown, and where in the file the problem is.
#[derive(Clone, Debug, PartialEq)]
pub struct MissionError {
    /// The file, as the user named it.
    pub path: String,
    /// 1-based line (0 when the problem is not tied to a place, e.g. an unreadable file).
    pub line: usize,
    /// 1-based column.
    pub column: usize,
    /// What is wrong.
    pub message: String,
    /// What to do about it.
    pub hint: Option<String>,
}

impl fmt::Display for MissionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line > 0 {
            write!(f, "{}:{}:{}: {}", self.path, self.line, self.column, self.message)?;
        } else {
            write!(f, "{}: {}", self.path, self.message)?;
        }
        if let Some(h) = &self.hint {
            write!(f, "\n  hint: {h}")?;
        }
        Ok(())
    }
}

impl std::error::Error for MissionError {}

/// Turns byte spans into line:column for one source text.
#[derive(Clone, Copy, Debug)]
pub struct Locator<'a> {
    /// The file name to print.
    pub path: &'a str,
    /// The text the spans index into.
    pub source: &'a str,
}

impl Locator<'_> {
    /// 1-based line and column (in characters) of byte offset `at`.
    pub fn line_column(&self, at: usize) -> (usize, usize) {
        let at = at.min(self.source.len());
        let before = &self.source[..self.source.floor_char_boundary_compat(at)];
        let line = before.matches('\n').count() + 1;
        let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
        (line, column)
    }

    /// An error at `span`.
    pub fn error(
        &self,
        span: Range<usize>,
        message: impl Into<String>,
        hint: impl Into<Option<String>>,
    ) -> MissionError {
        let (line, column) = self.line_column(span.start);
        MissionError { path: self.path.to_string(), line, column, message: message.into(), hint: hint.into() }
    }
}

trait FloorCharBoundary {
    fn floor_char_boundary_compat(&self, at: usize) -> usize;
}

impl FloorCharBoundary for str {
    fn floor_char_boundary_compat(&self, mut at: usize) -> usize {
        while at > 0 && !self.is_char_boundary(at) {
            at -= 1;
        }
        at
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_become_lines_and_columns() {
        let l = Locator { path: "m.toml", source: "a = 1\nbb = 2\n  c = 3" };
        assert_eq!(l.line_column(0), (1, 1));
        assert_eq!(l.line_column(6), (2, 1));
        assert_eq!(l.line_column(11), (2, 6));
        assert_eq!(l.line_column(15), (3, 3));
        let e = l.error(15..16, "bad c", Some("use d".to_string()));
        assert_eq!(e.to_string(), "m.toml:3:3: bad c\n  hint: use d");
    }
}
