//! JSON reports (`eval.json`, `sweep.json`).

use std::path::Path;

use serde::Serialize;

use crate::error::{Error, Result};

/// Write `value` as pretty JSON, with a final newline.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).expect("reports serialise");
    std::fs::write(path, text + "\n").map_err(|source| Error::Write { path: path.to_path_buf(), source })
}
