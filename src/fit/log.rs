//! The evaluation log of a fit: `DIR/<m>-evaluations.log`, beside the history. Every
//! evaluation (both tests on every realisation of one shape at one β) is appended as it
//! finishes, with its results and curves, its count of tests, or why its shape was
//! refused. A fit started again with the same command after a kill or a stop replays
//! the evaluations the log holds instead of running them: the search takes the same
//! path (the cost is a deterministic function of the shape) and writes the same card,
//! apart from its wall-clock fields. The log is removed once the card is written.
//!
//! Records are keyed by a hash of what an evaluation runs (the samples and test
//! settings, the shape, β), so a log also serves a command that differs only in what
//! does not change evaluations (targets, weights, iterations). The file: the magic
//! `DEMFITEV`, then frames of a u32 length, postcard bytes and their FNV-1a checksum
//! (u64), all little-endian; the first frame is the build ([`BUILD_ID`]). A frame cut
//! short by a kill ends the log there; a log of another build is not reused.
//!
//! [`BUILD_ID`]: crate::provenance::BUILD_ID

use crate::error::{DemError, Result};
use crate::loading::Curve;
use crate::provenance::{BUILD_ID, FNV_START, fnv1a};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

const MAGIC: &[u8; 8] = b"DEMFITEV";

/// How an evaluation ended.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(super) enum Outcome {
    /// The tension and the compression curves, per realisation.
    Done {
        tension: Vec<Curve>,
        compression: Vec<Curve>,
    },
    /// A packing was not a rigid solid, or could not be made.
    NotSolid,
    /// A test failed numerically: the shape is refused with this message.
    Refused(String),
}

/// One logged evaluation.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(super) struct Record {
    /// Hash of what the evaluation runs ([`key`]).
    pub key: u64,
    /// Quasi-static tests it ran.
    pub simulations: usize,
    /// Its outcome.
    pub outcome: Outcome,
}

/// The key of an evaluation: a hash of `what` (the samples' and the shape's debug text,
/// which prints every number exactly) and β's bits.
pub(super) fn key(what: &str, beta: f64) -> u64 {
    fnv1a(
        &beta.to_bits().to_le_bytes(),
        fnv1a(what.as_bytes(), FNV_START),
    )
}

/// The log: the records read at the start, and the file appended to (rank 0 of an MPI
/// job; the other ranks get rank 0's records and append nothing).
pub(super) struct EvalLog {
    path: PathBuf,
    file: Option<Mutex<std::fs::File>>,
    done: Mutex<HashMap<u64, Record>>,
    /// Records read from an earlier run.
    pub(super) reused: usize,
}

fn frame(bytes: &[u8]) -> Vec<u8> {
    let mut f = Vec::with_capacity(bytes.len() + 12);
    f.extend_from_slice(&(bytes.len() as u32).to_le_bytes());
    f.extend_from_slice(bytes);
    f.extend_from_slice(&fnv1a(bytes, FNV_START).to_le_bytes());
    f
}

/// The frames of `data` that are whole and whose checksums match, and where they end.
fn frames(data: &[u8]) -> (Vec<&[u8]>, usize) {
    let mut out = Vec::new();
    let mut at = 0;
    while data.len() >= at + 4 {
        let len = u32::from_le_bytes(data[at..at + 4].try_into().unwrap_or_default()) as usize;
        let Some(end) = (at + 4).checked_add(len).and_then(|e| e.checked_add(8)) else {
            break;
        };
        if end > data.len() {
            break;
        }
        let body = &data[at + 4..at + 4 + len];
        let sum = u64::from_le_bytes(data[end - 8..end].try_into().unwrap_or_default());
        if fnv1a(body, FNV_START) != sum {
            break;
        }
        out.push(body);
        at = end;
    }
    (out, at)
}

impl EvalLog {
    /// Opens the log at `path`: the records of an earlier run of this build are read
    /// (a torn last frame is cut off), anything else is started afresh; `warn` gets a
    /// line for a log that is not reused.
    pub(super) fn open(path: &Path, warn: impl Fn(String)) -> Result<Self> {
        let io_err = |error| DemError::Io {
            path: path.display().to_string(),
            error,
        };
        let mut done = HashMap::new();
        let mut keep = 0usize;
        if let Some(data) = crate::cluster::read_on_root(path)? {
            let header = data.get(..MAGIC.len()) == Some(MAGIC.as_slice());
            let (fr, end) = if header {
                frames(&data[MAGIC.len()..])
            } else {
                (Vec::new(), 0)
            };
            let build: Option<String> = fr.first().and_then(|b| postcard::from_bytes(b).ok());
            if build.as_deref() == Some(BUILD_ID) {
                for b in &fr[1..] {
                    match postcard::from_bytes::<Record>(b) {
                        Ok(r) => {
                            done.insert(r.key, r);
                        }
                        Err(_) => break,
                    }
                }
                keep = MAGIC.len() + end;
            } else {
                warn(format!(
                    "{}: {}; not reused, the fit starts afresh",
                    path.display(),
                    match build {
                        Some(b) => format!("an evaluation log of dem-fit {b}, this is {BUILD_ID}"),
                        None => "not an evaluation log".into(),
                    }
                ));
            }
        }
        let reused = done.len();
        if !crate::cluster::writes_files() {
            return Ok(EvalLog {
                path: path.to_path_buf(),
                file: None,
                done: Mutex::new(done),
                reused,
            });
        }
        if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io_err)?;
        }
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .read(true)
            .write(true)
            .open(path)
            .map_err(io_err)?;
        file.set_len(keep as u64).map_err(io_err)?;
        use std::io::Seek;
        file.seek(std::io::SeekFrom::End(0)).map_err(io_err)?;
        if keep == 0 {
            let mut head = MAGIC.to_vec();
            head.extend(frame(&postcard::to_stdvec(BUILD_ID).unwrap_or_default()));
            file.write_all(&head).map_err(io_err)?;
        }
        Ok(EvalLog {
            path: path.to_path_buf(),
            file: Some(Mutex::new(file)),
            done: Mutex::new(done),
            reused,
        })
    }

    /// The logged record of `key`.
    pub(super) fn get(&self, key: u64) -> Option<Record> {
        self.done
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&key)
            .cloned()
    }

    /// Appends a record (one write of a whole frame, then a sync).
    pub(super) fn append(&self, r: Record) -> Result<()> {
        let bytes = postcard::to_stdvec(&r).map_err(|e| DemError::Parse {
            path: self.path.display().to_string(),
            message: format!("cannot encode an evaluation: {e}"),
        })?;
        if let Some(file) = &self.file {
            let f = frame(&bytes);
            let mut file = file.lock().unwrap_or_else(|e| e.into_inner());
            file.write_all(&f)
                .and_then(|_| file.sync_data())
                .map_err(|error| DemError::Io {
                    path: self.path.display().to_string(),
                    error,
                })?;
        }
        self.done
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(r.key, r);
        Ok(())
    }

    /// Removes the log (the fit it served is complete).
    pub(super) fn remove(&self) {
        if self.file.is_some() {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_keeps_its_whole_records_and_drops_a_torn_one() {
        let dir = std::env::temp_dir().join(format!("dem-fit-evlog-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let p = dir.join("m-evaluations.log");
        let rec = |k: u64| Record {
            key: k,
            simulations: 4,
            outcome: Outcome::Refused(format!("shape {k}")),
        };
        {
            let log = EvalLog::open(&p, |w| panic!("{w}")).unwrap();
            assert_eq!(log.reused, 0);
            for k in 0..3 {
                log.append(rec(k)).unwrap();
            }
        }
        // A kill while the fourth record was written: half a frame.
        let mut data = std::fs::read(&p).unwrap();
        let whole = data.len();
        let f = frame(&postcard::to_stdvec(&rec(3)).unwrap());
        data.extend_from_slice(&f[..f.len() / 2]);
        std::fs::write(&p, &data).unwrap();
        let log = EvalLog::open(&p, |w| panic!("{w}")).unwrap();
        assert_eq!(log.reused, 3);
        assert!(matches!(log.get(2).unwrap().outcome, Outcome::Refused(ref m) if m == "shape 2"));
        assert!(log.get(3).is_none());
        assert_eq!(std::fs::metadata(&p).unwrap().len() as usize, whole);
        log.append(rec(3)).unwrap();
        drop(log);
        assert_eq!(EvalLog::open(&p, |w| panic!("{w}")).unwrap().reused, 4);
        // Not a log: started afresh, with a warning.
        std::fs::write(&p, b"history").unwrap();
        let warned = std::cell::Cell::new(false);
        let log = EvalLog::open(&p, |_| warned.set(true)).unwrap();
        assert!(warned.get());
        assert_eq!(log.reused, 0);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
