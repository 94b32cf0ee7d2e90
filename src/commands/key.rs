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
