//! File output that never leaves a half-written file: write to a temporary file in the
//! same folder, then rename over the target.

use crate::error::{DemError, Result};
use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` atomically (temporary file + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let io_err = |error| DemError::Io {
        path: path.display().to_string(),
        error,
    };
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(io_err)?;
    let name = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(io_err(e));
    }
    Ok(())
}

/// Serialises `value` as pretty JSON and writes it atomically to `path`.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let s = json_text(value).map_err(|e| DemError::Parse {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    write_atomic(path, s.as_bytes())
}

/// The text [`write_json`] writes: pretty JSON with a final newline.
pub fn json_text<T: serde::Serialize>(value: &T) -> serde_json::Result<String> {
    let mut s = serde_json::to_string_pretty(value)?;
    s.push('\n');
    Ok(s)
}

/// Reads `path` as JSON into `T`; an error names the file, the field's path in the file
/// (`fit.load.tension: missing field ...`) and the line.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let p = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|error| DemError::Io {
        path: p.clone(),
        error,
    })?;
    parse_json(&text).map_err(|message| DemError::Parse { path: p, message })
}

/// Parses JSON text into `T`; the error names the field's path (`packing.theta: invalid
/// type ...`), or only serde's message when the error is at the top level.
pub fn parse_json<T: serde::de::DeserializeOwned>(text: &str) -> std::result::Result<T, String> {
    let de = &mut serde_json::Deserializer::from_str(text);
    let value = serde_path_to_error::deserialize(&mut *de).map_err(|e| e.to_string())?;
    de.end().map_err(|e| e.to_string())?;
    Ok(value)
}
