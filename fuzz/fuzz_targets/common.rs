//! Shared by the targets: the input written to a file of this process, for the readers
//! that take a path.

use std::path::PathBuf;

/// Writes `data` to `<tmp>/dem-fit-fuzz-<pid>/<name>` and returns the path.
pub fn file(name: &str, data: &[u8]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dem-fit-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, data).unwrap();
    p
}

/// Whether the error text names the file.
pub fn names(e: &dem_fit::DemError, name: &str) -> bool {
    e.to_string().contains(name)
}
