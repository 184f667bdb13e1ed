//! File output that never leaves a half-written file: write to a temporary file in the
//! same folder, then rename over the target.

use crate::error::{DemError, Result};
use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` atomically (temporary file + rename). In an MPI job only
/// rank 0 writes ([`crate::cluster::writes_files`]); on the other ranks this does
/// nothing.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if !crate::cluster::writes_files() {
        return Ok(());
    }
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

/// Removes the temporary files [`write_atomic`] left in `dir` and its sub-folders
/// (`.<name>.tmp<pid>`) when a kill stopped a process between writing and renaming:
/// those of processes that no longer run (Linux: no `/proc/<pid>`). Returns how many it
/// removed.
pub fn remove_stale_temp_files(dir: &Path) -> usize {
    let mut removed = 0;
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    for e in entries.flatten() {
        let path = e.path();
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            removed += remove_stale_temp_files(&path);
            continue;
        }
        let name = e.file_name().to_string_lossy().into_owned();
        let pid = name
            .strip_prefix('.')
            .and_then(|n| n.rsplit_once(".tmp"))
            .map(|(_, pid)| pid)
            .filter(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()));
        if let Some(pid) = pid
            && !Path::new("/proc").join(pid).exists()
            && std::fs::remove_file(&path).is_ok()
        {
            removed += 1;
        }
    }
    removed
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
pub(crate) fn parse_json<T: serde::de::DeserializeOwned>(
    text: &str,
) -> std::result::Result<T, String> {
    let de = &mut serde_json::Deserializer::from_str(text);
    let value = serde_path_to_error::deserialize(&mut *de).map_err(|e| e.to_string())?;
    de.end().map_err(|e| e.to_string())?;
    Ok(value)
}

/// A CSV table built in memory with the `csv` crate (quoting and record layout) and
/// written atomically: one header row, then rows of cells formatted as Rust prints them
/// (numbers as the shortest decimal that reads back to the same f64).
pub struct CsvTable {
    w: csv::Writer<Vec<u8>>,
}

impl CsvTable {
    /// A table with these column names.
    pub fn new<S: AsRef<str>>(header: &[S]) -> Self {
        let mut t = CsvTable {
            w: csv::Writer::from_writer(Vec::new()),
        };
        t.record(header.iter().map(|h| h.as_ref().to_string()));
        t
    }

    /// Appends a row; each cell is written with its `Display` form.
    pub fn row(&mut self, cells: &[&dyn std::fmt::Display]) {
        self.record(cells.iter().map(|c| c.to_string()));
    }

    /// Appends a row of cells of one type, each written with its `Display` form.
    pub fn cells<T: std::fmt::Display>(&mut self, cells: impl IntoIterator<Item = T>) {
        self.record(cells.into_iter().map(|c| c.to_string()));
    }

    fn record(&mut self, cells: impl Iterator<Item = String>) {
        // Writing into memory cannot fail.
        let _ = self.w.write_record(cells.collect::<Vec<_>>());
    }

    /// The table's text.
    pub fn text(&mut self) -> String {
        let _ = self.w.flush();
        String::from_utf8_lossy(self.w.get_ref()).into_owned()
    }

    /// The table's bytes so far (for checkpoints).
    pub fn bytes(&mut self) -> Vec<u8> {
        let _ = self.w.flush();
        self.w.get_ref().clone()
    }

    /// A table that goes on from `bytes` of [`CsvTable::bytes`].
    pub fn from_bytes(bytes: Vec<u8>) -> Self {
        CsvTable {
            w: csv::Writer::from_writer(bytes),
        }
    }

    /// Writes the table to `path` atomically.
    pub fn write(&mut self, path: &Path) -> Result<()> {
        let _ = self.w.flush();
        write_atomic(path, self.w.get_ref())
    }
}

#[cfg(test)]
mod tests {
    use super::CsvTable;

    /// Temporary files of dead processes go, in sub-folders too; those of a live process
    /// (this one) and other dot-files stay.
    #[test]
    fn stale_temporary_files_of_dead_processes_are_removed() {
        let dir = std::env::temp_dir().join(format!("dem-fit-stale-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("vtk")).unwrap();
        // Above Linux's largest pid (2^22): no such process.
        let dead = [
            ".snapshot-014-speed.svg.tmp4194305",
            "vtk/.p_000.vtk.tmp4194306",
        ];
        let live = format!(".card.json.tmp{}", std::process::id());
        let keep = [
            live.as_str(),
            ".hidden",
            ".x.tmp",
            "a.tmp12",
            "summary.json",
        ];
        for f in dead.iter().chain(&keep) {
            std::fs::write(dir.join(f), b"x").unwrap();
        }
        assert_eq!(super::remove_stale_temp_files(&dir), 2);
        for f in dead {
            assert!(!dir.join(f).exists(), "{f}");
        }
        for f in keep {
            assert!(dir.join(f).exists(), "{f}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_csv_table_round_trips_through_the_csv_reader() {
        let mut t = CsvTable::new(&["time_s", "edge_m", "label"]);
        let rows: [(f64, f64, &str); 3] = [
            (0.0, -1.5e-3, "a"),
            (2.5e-7, 0.1 + 0.2, "b,c"),
            (1e-9, f64::MIN_POSITIVE, ""),
        ];
        for (a, b, c) in rows {
            t.row(&[&a, &b, &c]);
        }
        let text = t.text();
        assert!(
            text.starts_with("time_s,edge_m,label\n0,-0.0015,a\n"),
            "{text}"
        );
        let mut r = csv::Reader::from_reader(text.as_bytes());
        assert_eq!(r.headers().unwrap(), vec!["time_s", "edge_m", "label"]);
        let back: Vec<(f64, f64, String)> = r.deserialize().map(|x| x.unwrap()).collect();
        for ((a, b, c), (x, y, z)) in rows.iter().zip(&back) {
            assert_eq!(
                (a.to_bits(), b.to_bits(), *c),
                (x.to_bits(), y.to_bits(), z.as_str())
            );
        }
    }

    /// A full disk (the temporary file is a link to /dev/full, where every write fails
    /// with ENOSPC): a clear error naming the file, no file at the target and no
    /// temporary file left; an existing file at the target is kept as it was.
    #[cfg(target_os = "linux")]
    #[test]
    fn a_full_disk_gives_a_clear_error_and_no_partial_file() {
        let dir = std::env::temp_dir().join(format!("dem-fit-full-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let card = dir.join("sic.json");
        let tmp = dir.join(format!(".sic.json.tmp{}", std::process::id()));
        for existing in [None, Some("the previous card\n")] {
            if let Some(text) = existing {
                std::fs::write(&card, text).unwrap();
            }
            std::os::unix::fs::symlink("/dev/full", &tmp).unwrap();
            let e = super::write_atomic(&card, b"{ \"schema\": \"dem-fit/card/1\" }\n")
                .unwrap_err()
                .to_string();
            assert!(e.contains("sic.json") && e.contains("No space left"), "{e}");
            assert!(!tmp.exists() && std::fs::symlink_metadata(&tmp).is_err());
            match existing {
                None => assert!(!card.exists()),
                Some(text) => assert_eq!(std::fs::read_to_string(&card).unwrap(), text),
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
