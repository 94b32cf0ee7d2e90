//! `--signing-key FILE` for `sim` and `fly`: read a MAVLink 2 signing key, or say exactly
//! why the file is not one (exit 2, as any other bad input). The format rules themselves are
//! the sim crate's ([`SecretKey::parse`]), shared with everything that signs.

use std::path::Path;

use quadform_sim::link::signing::SecretKey;

use crate::cli::Failure;

/// The key in `path`: exactly 32 raw bytes, or 64 hex digits with an optional newline.
pub fn load(path: &Path) -> Result<SecretKey, Failure> {
    let bytes = std::fs::read(path)
        .map_err(|e| Failure::input(format!("--signing-key {}: cannot read it: {e}", path.display())))?;
    SecretKey::parse(&bytes).map_err(|e| Failure::input(format!("--signing-key {}: {e}", path.display())))
}

/// The signing timestamp now, by the wall clock (10 µs units since 2015-01-01).
pub fn wall_timestamp() -> u64 {
    let unix_s = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
    quadform_sim::link::signing::timestamp_10us(unix_s)
}
