//! MPI ranks (cargo feature `mpi`): `mpirun -np K dem-fit ...` writes byte for byte what
//! one process writes (wall-clock fields apart), for ensembles at K = 2 and 3 and for
//! impacts split into domains at K = 2, 3 and 4.
//!
//! These tests need OpenMPI (`mpirun`, `mpicc`; README, "Running on a cluster"). Where
//! it is missing they print why and pass; where it is present they build the binary
//! with `--features mpi` into `target/mpi` (about 3 minutes on 2 cores the first time)
//! and compare its outputs under mpirun with those of the default binary.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The `mpi` build of dem-fit, or None (and why) when OpenMPI is not installed.
fn mpi_bin() -> Option<&'static Path> {
    static BIN: OnceLock<Option<PathBuf>> = OnceLock::new();
    BIN.get_or_init(|| {
        let has = |c: &str, a: &str| {
            Command::new(c)
                .arg(a)
                .output()
                .is_ok_and(|o| o.status.success())
        };
        if !has("mpirun", "--version") || !has("mpicc", "--showme:version") {
            eprintln!(
                "skipped: OpenMPI is not installed (apt-get install openmpi-bin libopenmpi-dev libclang-dev)"
            );
            return None;
        }
        let target = std::env::var_os("CARGO_TARGET_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target"))
            .join("mpi");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let out = Command::new(cargo)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .args(["build", "--release", "--features", "mpi", "--bin", "dem-fit"])
            .arg("--target-dir")
            .arg(&target)
            .output()
            .expect("run cargo");
        assert!(
            out.status.success(),
            "OpenMPI is installed but the mpi feature does not build:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        Some(target.join("release/dem-fit"))
    })
    .as_deref()
}

/// `mpirun -np k BIN args` (oversubscribed, unbound: the tests share two cores).
fn mpirun(bin: &Path, k: usize) -> Command {
    let mut c = Command::new("mpirun");
    c.env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        // More ranks than cores: a rank waiting in a collective yields its core.
        .env("OMPI_MCA_mpi_yield_when_idle", "1")
        .args(["--oversubscribe", "--bind-to", "none", "-np"])
        .arg(k.to_string())
        .arg(bin);
    c
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dem-fit-mpi-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn ok(mut c: Command) -> String {
    let out = c.output().expect("start dem-fit");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{c:?} failed:\n{err}");
    err
}

/// A CSV text without its `seconds` column.
fn csv_sans_clock(text: &str) -> Vec<Vec<String>> {
    let mut lines = text
        .lines()
        .map(|l| l.split(',').map(String::from).collect::<Vec<_>>());
    let head = lines.next().unwrap_or_default();
    let col = head.iter().position(|h| h == "seconds");
    std::iter::once(head.clone())
        .chain(lines)
        .map(|mut row| {
            if let Some(c) = col.filter(|&c| c < row.len()) {
                row.remove(c);
            }
            row
        })
        .collect()
}

/// Every file of `a` is in `b` with the same content: bytes, or for JSON and CSV files
/// the same values apart from wall-clock fields. Returns how many files were compared.
fn same_outputs(a: &Path, b: &Path) -> usize {
    let mut names: Vec<_> = std::fs::read_dir(a)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    names.sort();
    let theirs = std::fs::read_dir(b).unwrap().count();
    assert_eq!(names.len(), theirs, "{} and {}", a.display(), b.display());
    for n in &names {
        let (x, y) = (a.join(n), b.join(n));
        let (bx, by) = (std::fs::read(&x).unwrap(), std::fs::read(&y).unwrap());
        let name = n.to_string_lossy();
        if name.ends_with(".json") {
            let j = |b: &[u8]| common::sans_clock(serde_json::from_slice(b).unwrap());
            assert_eq!(j(&bx), j(&by), "{}", y.display());
        } else if name.ends_with(".csv") {
            let c = |b: &[u8]| csv_sans_clock(&String::from_utf8_lossy(b));
            assert_eq!(c(&bx), c(&by), "{}", y.display());
        } else {
            assert!(bx == by, "{} differs from {}", y.display(), x.display());
        }
    }
    names.len()
}

/// `curve --realizations` in 2D and 3D: the curves, plots and summaries of 2 and 3 ranks
/// are those of one process.
#[test]
fn curve_realizations_on_2_and_3_ranks_are_those_of_one_process() {
    let Some(mb) = mpi_bin() else { return };
    let dir = tmp("curve");
    for (dim, n, k) in [("2", "300", "5"), ("3", "250", "3")] {
        let args = [
            "curve",
            "--dim",
            dim,
            "--n",
            n,
            "--realizations",
            k,
            "--test",
        ];
        let one = dir.join(format!("{dim}d-1"));
        let mut c = single();
        c.args(args).arg("compression").arg("--out").arg(&one);
        ok(c);
        for ranks in [2, 3] {
            let many = dir.join(format!("{dim}d-{ranks}"));
            let mut c = mpirun(mb, ranks);
            c.args(args).arg("compression").arg("--out").arg(&many);
            ok(c);
            assert_eq!(same_outputs(&one, &many), 3);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `c` (a dem-fit command) as a short fit of the `light` material (written into
/// `dir/mats`) at N = 120 with `k` realisations and at most `iters` iterations, no
/// checks, into `out`.
fn light_fit(mut c: Command, dir: &Path, k: usize, iters: usize, out: &Path) -> Command {
    let (st, sc) = common::LIGHT_2D;
    common::write_light(&dir.join("mats"), st, sc);
    c.args(["--material", "light", "--model", "paper", "--materials"])
        .arg(dir.join("mats"))
        .args(["--n", "120", "--realizations", &k.to_string()])
        .args(["--max-iters", &iters.to_string(), "--check", "0", "--out"])
        .arg(out);
    c
}

fn single() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dem-fit"))
}

/// A fit on 2 and 3 ranks writes the card, plots and history of the single-process fit
/// (wall times apart), and its evaluation log is written by rank 0 alone and removed.
#[test]
fn a_fit_on_2_and_3_ranks_writes_the_single_process_card() {
    let Some(mb) = mpi_bin() else { return };
    let dir = tmp("fit");
    let one = dir.join("one");
    ok(light_fit(single(), &dir, 3, 2, &one));
    for ranks in [2, 3] {
        let many = dir.join(format!("np{ranks}"));
        let err = ok(light_fit(mpirun(mb, ranks), &dir, 3, 2, &many));
        // Rank 0 speaks for the job: its report once, not once per rank.
        assert_eq!(err.matches("simulations in").count(), 1, "{err}");
        assert_eq!(same_outputs(&one, &many), 4);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A fit on 2 ranks stopped by SIGTERM (mpirun passes it to every rank) leaves its
/// evaluation log, written by rank 0; the same fit started again on 3 ranks replays the
/// log (rank 0 reads it and sends its records to the others) and writes the card of the
/// uninterrupted single-process fit.
#[test]
fn a_fit_stopped_on_2_ranks_resumes_on_3_from_its_log() {
    let Some(mb) = mpi_bin() else { return };
    let dir = tmp("fit-resume");
    let one = dir.join("one");
    ok(light_fit(single(), &dir, 2, 3, &one));
    let many = dir.join("many");
    let mut child = light_fit(mpirun(mb, 2), &dir, 2, 3, &many)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait for two records (each an evaluation's curves) before the stop.
    let log = many.join("light-evaluations.log");
    common::wait_for_records(&log, 2);
    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let status = child.wait().unwrap();
    assert!(!status.success(), "the fit ended before it was stopped");
    assert!(!many.join("light.json").exists());
    let err = ok(light_fit(mpirun(mb, 3), &dir, 2, 3, &many));
    assert!(common::replayed(&err) >= 2, "{err}");
    assert!(!log.exists());
    assert_eq!(same_outputs(&one, &many), 4);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `reach` and `study paired` spread their grids and seeds over 2 ranks and write what
/// one process writes.
#[test]
fn reach_and_a_study_on_2_ranks_write_what_one_process_writes() {
    let Some(mb) = mpi_bin() else { return };
    let dir = tmp("studies");
    let cases: [&[&str]; 2] = [
        &[
            "reach", "--n", "200", "--seeds", "2", "--thetas", "0.9,1.2", "--ratios", "10",
            "--gammas", "0.5",
        ],
        &[
            "study",
            "paired",
            "--knob",
            "f_tol_rel",
            "--values",
            "1e-3,2e-4",
            "--seeds",
            "3",
            "--n",
            "200",
        ],
    ];
    for (i, args) in cases.iter().enumerate() {
        let (one, two) = (dir.join(format!("{i}-1")), dir.join(format!("{i}-2")));
        let mut c = single();
        c.args(*args).arg("--out").arg(&one);
        ok(c);
        let mut c = mpirun(mb, 2);
        c.args(*args).arg("--out").arg(&two);
        ok(c);
        assert!(same_outputs(&one, &two) >= 2);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A single simulation that is not split (`pack`, `bench`) on several ranks is refused with a
/// message that says what to do; an error ends every rank with a non-zero status and
/// is reported by rank 0; one rank under mpirun runs as one process does.
#[test]
fn single_runs_are_refused_on_several_ranks_and_an_error_ends_the_job() {
    let Some(mb) = mpi_bin() else { return };
    let out = mpirun(mb, 2)
        .args(["pack", "--n", "100", "--out"])
        .arg(tmp("pack"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("`dem-fit pack` runs on one rank"), "{err}");
    assert!(!tmp("pack").exists());

    let t = std::time::Instant::now();
    let out = mpirun(mb, 2)
        .args(["curve", "--realizations", "0"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("invalid --realizations = 0"), "{err}");
    assert_eq!(err.matches("invalid --realizations").count(), 1, "{err}");
    assert!(t.elapsed().as_secs() < 60, "the job did not end: {err}");

    let dir = tmp("pack-1");
    let mut c = mpirun(mb, 1);
    c.args(["pack", "--n", "100", "--out"]).arg(&dir);
    ok(c);
    assert!(dir.join("packing.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `dem-fit impact` split into 2 and 4 domains writes the single-process outputs byte
/// for byte (summary.json apart from wall-clock fields): the 2D edge-on impact, and the
/// 3D debris cloud, whose fragments fly across the domains' faces (its ghost lists are
/// remade at every rebuild of the contact list).
#[test]
fn an_impact_on_2_and_4_ranks_writes_the_single_process_outputs() {
    let Some(mb) = mpi_bin() else { return };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cache = tmp("impact-cache");
    for (scene, n) in [
        ("scenes/paper/eoi-sic.json", "5000"),
        ("scenes/debris-al-6.7kms.json", "6000"),
    ] {
        let args = |c: &mut Command, out: &Path| {
            c.current_dir(root)
                .args(["impact", scene, "--n", n, "--out"])
                .arg(out)
                .arg("--cache")
                .arg(&cache);
        };
        let one = tmp("impact-one");
        let mut c = single();
        args(&mut c, &one);
        ok(c);
        for k in [2, 4] {
            let many = tmp(&format!("impact-{k}"));
            let mut c = mpirun(mb, k);
            args(&mut c, &many);
            let err = ok(c);
            assert!(err.contains(&format!("domains: {k} ranks")), "{err}");
            let lists: usize = err
                .split("ghost lists made ")
                .nth(1)
                .and_then(|t| t.split(' ').next())
                .and_then(|t| t.parse().ok())
                .unwrap_or(0);
            assert!(lists > 1, "{err}");
            common::assert_same_outputs(&one, &many);
            let _ = std::fs::remove_dir_all(&many);
        }
        if scene.contains("debris") {
            let s: serde_json::Value =
                serde_json::from_slice(&std::fs::read(one.join("summary.json")).unwrap()).unwrap();
            assert!(s["broken_fraction"].as_f64().unwrap() > 0.5, "{s}");
        }
    }
}

/// An impact stopped (SIGTERM to mpirun) on 2 ranks writes a checkpoint (rank 0, the
/// single-process format), and resumed on 3 ranks writes the uninterrupted
/// single-process outputs.
#[test]
fn an_impact_stopped_on_2_ranks_resumes_on_3_with_the_single_process_outputs() {
    let Some(mb) = mpi_bin() else { return };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cache = tmp("stop-cache");
    let args = |c: &mut Command, out: &Path, every: &str| {
        c.current_dir(root)
            .args([
                "impact",
                "scenes/debris-al-6.7kms.json",
                "--n",
                "6000",
                "--out",
            ])
            .arg(out)
            .arg("--cache")
            .arg(&cache)
            .args(["--checkpoint-every-s", every]);
    };
    let one = tmp("stop-one");
    let mut c = single();
    args(&mut c, &one, "0");
    ok(c);
    let many = tmp("stop-many");
    let mut c = mpirun(mb, 2);
    args(&mut c, &many, "0.3");
    let mut child = c
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let ck = many.join("checkpoint.bin");
    let t = std::time::Instant::now();
    while !ck.exists() && t.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert!(ck.exists(), "no checkpoint");
    std::thread::sleep(std::time::Duration::from_millis(300));
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let status = child.wait().unwrap();
    assert!(!status.success(), "the run ended before it was stopped");
    assert!(ck.exists());
    let mut c = mpirun(mb, 3);
    c.current_dir(root).args(["impact", "--resume"]).arg(&many);
    ok(c);
    common::assert_same_outputs(&one, &many);
    assert!(!ck.exists(), "a completed run removes its checkpoint");
}
