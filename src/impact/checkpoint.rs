//! Checkpoints of an impact run: `DIR/checkpoint.bin`, written atomically every
//! `--checkpoint-every-s` seconds of wall time and when a stop request ends the run, and
//! read by `dem-fit impact --resume DIR`.
//!
//! A checkpoint holds what the time loop changes: the system's state
//! ([`crate::engine::SystemState`]: positions, velocities, the forces the next kick uses,
//! the broken bonds, the contact list, sleeping chunks, the ledger), the bonds with their
//! reference lengths d0, the rigid projectile's velocity, the loop's counters and the
//! recorders' buffers. The loop draws no random numbers (the packing's generator is
//! seeded and runs before it), so there is no generator state to keep. Resuming assembles
//! the scene again (the packing from the cache, or made again from its seed), checks
//! that its bonds and reference lengths are the checkpoint's bit for bit, puts the state
//! back and goes on from the next step: the outputs are the same bytes as an
//! uninterrupted run's, `summary.json` apart from its wall-clock fields.
//!
//! The file: the magic `DEMFITCK`, a [`Header`], the body, then an FNV-1a checksum of
//! everything before it (u64, little-endian); header and body in postcard's encoding. A
//! checkpoint resumes only with the build that wrote it (the crate version and a hash of
//! the sources and the lock file, [`BUILD_ID`]) and the scene, card and N it was
//! written for; anything else is refused with an error naming what differs.

use super::ImpactOptions;
use super::scene::Scene;
use crate::card::MaterialCard;
use crate::engine::{EnergyLedger, SystemState};
use crate::error::{DemError, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The checkpoint's file name in the output folder.
pub const CHECKPOINT_FILE: &str = "checkpoint.bin";

/// Default wall time between checkpoints (s).
pub const DEFAULT_CHECKPOINT_EVERY_S: f64 = 600.0;

/// The build that writes and reads checkpoints ([`crate::provenance::BUILD_ID`]).
pub use crate::provenance::BUILD_ID;
use crate::provenance::{FNV_START, fnv1a};

const MAGIC: &[u8; 8] = b"DEMFITCK";
const FORMAT: u32 = 1;

/// What a checkpoint is for: the build, the run and how far it got.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Header {
    /// Layout version of the file.
    pub format: u32,
    /// [`BUILD_ID`] of the build that wrote it.
    pub build: String,
    /// The scene file (absolute).
    pub scene_path: PathBuf,
    /// The scene's name.
    pub scene_name: String,
    /// [`run_id`] of the scene, card and N.
    pub run_id: u64,
    /// The `--n` override of the run.
    pub n: Option<usize>,
    /// The packing cache of the run (absolute).
    pub cache: Option<PathBuf>,
    /// The run's checkpoint interval (s of wall time).
    pub every_s: f64,
    /// Steps done.
    pub step: usize,
    /// Steps of the whole run.
    pub steps: usize,
    /// Simulated time at `step` (s).
    pub time_s: f64,
}

/// The time loop's own state besides the system's.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub(super) struct LoopState {
    pub next_rec: f64,
    pub next_snap: f64,
    pub snap_idx: usize,
    pub next_vtk: f64,
    pub vtk_idx: usize,
    pub e0: EnergyLedger,
    pub p0: Vec<f64>,
    pub p_scale: f64,
    /// Wall time so far (s): setup, outputs, rigid body, loop, whole run.
    pub setup: f64,
    pub outputs_s: f64,
    pub rigid_s: f64,
    pub loop_s: f64,
    pub seconds: f64,
    /// Files written so far.
    pub files: Vec<String>,
    /// Checkpoints written so far and the wall time they took (s).
    pub written: usize,
    pub write_s: f64,
    /// The steps earlier runs were resumed from.
    pub resumed_at_steps: Vec<usize>,
    /// The largest dt·ω_max over the recorded states so far, and its time (s).
    pub dt_omega: (f64, f64),
}

/// Everything a checkpoint holds besides its header.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(super) struct Body {
    pub state: SystemState,
    /// The rigid projectile's velocity (m/s).
    pub body_v: Option<Vec<f64>>,
    pub lp: LoopState,
    /// Each recorder's buffers, in the order of [`super::record::recorders`].
    pub recorders: Vec<Vec<u8>>,
}

/// The identity of a run's inputs: the scene and the card as read (their canonical
/// JSON) and the `--n` override.
pub fn run_id(scene: &Scene, card: &MaterialCard, n: Option<usize>) -> u64 {
    let s = serde_json::to_string(scene).unwrap_or_default();
    let c = serde_json::to_string(card).unwrap_or_default();
    let h = fnv1a(s.as_bytes(), FNV_START);
    let h = fnv1a(c.as_bytes(), h);
    fnv1a(format!("{n:?}").as_bytes(), h)
}

fn absolute(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf())
}

/// The header of a run at `step`.
pub(super) fn header(
    scene: &Scene,
    card: &MaterialCard,
    opt: &ImpactOptions,
    every_s: f64,
    step: usize,
    steps: usize,
    time_s: f64,
) -> Header {
    Header {
        format: FORMAT,
        build: BUILD_ID.to_string(),
        scene_path: absolute(&opt.scene),
        scene_name: scene.name.clone(),
        run_id: run_id(scene, card, opt.n),
        n: opt.n,
        cache: opt.cache.as_deref().map(absolute),
        every_s,
        step,
        steps,
        time_s,
    }
}

fn encode_err(path: &Path, e: postcard::Error) -> DemError {
    DemError::Parse {
        path: path.display().to_string(),
        message: format!("cannot encode the checkpoint: {e}"),
    }
}

/// Writes `DIR/checkpoint.bin` atomically; returns its size (bytes).
pub(super) fn write(dir: &Path, header: &Header, body: &Body) -> Result<usize> {
    let path = dir.join(CHECKPOINT_FILE);
    let mut bytes = MAGIC.to_vec();
    bytes = postcard::to_extend(header, bytes).map_err(|e| encode_err(&path, e))?;
    bytes = postcard::to_extend(body, bytes).map_err(|e| encode_err(&path, e))?;
    let sum = fnv1a(&bytes, FNV_START);
    bytes.extend_from_slice(&sum.to_le_bytes());
    crate::io::write_atomic(&path, &bytes)?;
    Ok(bytes.len())
}

fn refuse(path: &Path, message: String) -> DemError {
    DemError::Parse {
        path: path.display().to_string(),
        message,
    }
}

/// Reads `DIR/checkpoint.bin`: its header, checked against this build, and its body.
pub(super) fn read(dir: &Path) -> Result<(Header, Body)> {
    let path = dir.join(CHECKPOINT_FILE);
    let bytes = std::fs::read(&path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            refuse(
                &path,
                format!(
                    "no checkpoint in {} (a run writes one every --checkpoint-every-s seconds and when stopped; a completed run removes it)",
                    dir.display()
                ),
            )
        } else {
            DemError::Io {
                path: path.display().to_string(),
                error: e,
            }
        }
    })?;
    if bytes.len() < MAGIC.len() + 8 || &bytes[..MAGIC.len()] != MAGIC {
        return Err(refuse(
            &path,
            "not a dem-fit impact checkpoint (expected the magic bytes DEMFITCK)".into(),
        ));
    }
    let (data, sum) = bytes.split_at(bytes.len() - 8);
    let sum = u64::from_le_bytes(sum.try_into().unwrap_or_default());
    if fnv1a(data, FNV_START) != sum {
        return Err(refuse(
            &path,
            "the checkpoint is truncated or corrupt (its checksum does not match)".into(),
        ));
    }
    let (h, rest): (Header, &[u8]) =
        postcard::take_from_bytes(&data[MAGIC.len()..]).map_err(|e| {
            refuse(
                &path,
                format!("field header: not a checkpoint header this build reads ({e})"),
            )
        })?;
    if h.format != FORMAT {
        return Err(refuse(
            &path,
            format!(
                "field header.format: checkpoint format {} (this dem-fit reads format {FORMAT})",
                h.format
            ),
        ));
    }
    if h.build != BUILD_ID {
        return Err(refuse(
            &path,
            format!(
                "field header.build: written by dem-fit {}, this is dem-fit {BUILD_ID}; a checkpoint resumes only with the build that wrote it (finish the run with that build, or start it again)",
                h.build
            ),
        ));
    }
    let body: Body = postcard::from_bytes(rest)
        .map_err(|e| refuse(&path, format!("field body: cannot decode ({e})")))?;
    Ok((h, body))
}

/// Reads and decodes `DIR/checkpoint.bin` as `--resume` does, without running it: its
/// header, or the error that refuses it (naming the file and the field).
pub fn inspect(dir: &Path) -> Result<Header> {
    read(dir).map(|(h, _)| h)
}

/// Checks that `header` was written for this scene, card and N.
pub(super) fn check_run(
    dir: &Path,
    header: &Header,
    scene: &Scene,
    card: &MaterialCard,
) -> Result<()> {
    let id = run_id(scene, card, header.n);
    if id != header.run_id {
        return Err(refuse(
            &dir.join(CHECKPOINT_FILE),
            format!(
                "field header.run_id: the checkpoint was written for scene {:?} ({}) with another scene, card or N than {} has now; a checkpoint resumes only the run it was written for",
                header.scene_name,
                header.scene_path.display(),
                header.scene_path.display()
            ),
        ));
    }
    Ok(())
}

/// The options of the run a checkpoint continues: its scene, N, cache and interval,
/// writing to `dir`.
pub(super) fn resume_options(
    dir: &Path,
    header: &Header,
    progress: bool,
    stop: crate::stop::StopFlag,
) -> ImpactOptions {
    ImpactOptions {
        scene: header.scene_path.clone(),
        out: dir.to_path_buf(),
        n: header.n,
        progress,
        cache: header.cache.clone(),
        stop,
        checkpoint_every_s: Some(header.every_s),
    }
}

/// Removes the checkpoint of a completed run (absent: nothing to do), and the temporary
/// files of outputs whose writing a kill cut short (a killed run's `.<file>.tmp<pid>`,
/// see [`crate::io::remove_stale_temp_files`]).
pub(super) fn remove(dir: &Path) {
    let _ = std::fs::remove_file(dir.join(CHECKPOINT_FILE));
    crate::io::remove_stale_temp_files(dir);
}

/// Encodes a recorder's buffers.
pub(super) fn encode<T: Serialize>(t: &T) -> Vec<u8> {
    // Plain data (numbers, strings, vectors): postcard's encoder does not fail on it.
    postcard::to_stdvec(t).unwrap_or_default()
}

/// Decodes a recorder's buffers.
pub(super) fn decode<T: serde::de::DeserializeOwned>(b: &[u8]) -> std::result::Result<T, String> {
    postcard::from_bytes(b).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn damaged_and_foreign_checkpoints_are_refused() {
        let dir = std::env::temp_dir().join(format!("dem-fit-ckpt-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(CHECKPOINT_FILE);
        let msg = |dir: &Path| match read(dir) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("accepted"),
        };
        assert!(msg(&dir).contains("no checkpoint in"), "{}", msg(&dir));
        std::fs::write(&p, b"{\"schema\": 1}").unwrap();
        assert!(msg(&dir).contains("magic bytes"), "{}", msg(&dir));
        // A valid file from another build: its header names that build.
        let h = Header {
            format: FORMAT,
            build: "0.0.1+0000".into(),
            scene_path: "s.json".into(),
            scene_name: "s".into(),
            run_id: 1,
            n: None,
            cache: None,
            every_s: 1.0,
            step: 3,
            steps: 10,
            time_s: 0.0,
        };
        let mut bytes = MAGIC.to_vec();
        bytes = postcard::to_extend(&h, bytes).unwrap();
        let sum = fnv1a(&bytes, FNV_START);
        bytes.extend_from_slice(&sum.to_le_bytes());
        std::fs::write(&p, &bytes).unwrap();
        let m = msg(&dir);
        assert!(
            m.contains("header.build") && m.contains("0.0.1+0000"),
            "{m}"
        );
        // The same file cut short.
        std::fs::write(&p, &bytes[..bytes.len() - 3]).unwrap();
        assert!(msg(&dir).contains("truncated or corrupt"), "{}", msg(&dir));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
