//! The `dem-fit` binary: outputs, thread-count independence and clear errors.
//!
//! Over 600 lines: one test binary per area (each binary is linked separately, so
//! splitting it would lengthen the suite's build); the tests in it are independent.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dem-fit"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dem-fit-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn run(args: &[&str]) -> (bool, String, String) {
    let out = bin().args(args).output().expect("run dem-fit");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn pack_writes_its_outputs_and_threads_do_not_change_them() {
    let a = tmp("pack-a");
    let b = tmp("pack-b");
    let (ok, _, err) = run(&[
        "--threads",
        "1",
        "pack",
        "--n",
        "1500",
        "--out",
        a.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let (ok, _, err) = run(&[
        "pack",
        "--n",
        "1500",
        "--out",
        b.to_str().unwrap(),
        "--threads",
        "2",
    ]);
    assert!(ok, "{err}");
    for f in [
        "packing.json",
        "particles.csv",
        "packing.svg",
        "d0-histogram.svg",
    ] {
        assert!(a.join(f).is_file(), "missing {f}");
    }
    let ja = json(&a.join("packing.json"));
    let jb = json(&b.join("packing.json"));
    for key in [
        "n",
        "bonds",
        "mean_z",
        "z_histogram",
        "d0_min",
        "d0_max",
        "d0_mean",
        "d0_std",
        "d0_histogram",
        "r0_m",
    ] {
        assert!(ja.get(key).is_some(), "packing.json lacks {key}");
        assert_eq!(ja[key], jb[key], "{key} differs between 1 and 2 threads");
    }
    assert_eq!(ja["n"], 1500);
    assert_eq!(ja["rigid"], true);
    let z: f64 = ja["mean_z"].as_f64().unwrap();
    let hist_total: u64 = ja["z_histogram"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(hist_total, 1500);
    assert!(z > 4.0 && z < 6.5, "mean z = {z}");
    assert_eq!(
        std::fs::read(a.join("particles.csv")).unwrap(),
        std::fs::read(b.join("particles.csv")).unwrap()
    );
    let svg = std::fs::read_to_string(a.join("packing.svg")).unwrap();
    assert!(
        svg.starts_with("<svg") && svg.contains("x (mm)") && svg.matches("<circle").count() >= 1500
    );
}

#[test]
fn pack_reports_a_network_that_is_not_rigid() {
    let d = tmp("soft");
    let (ok, _, err) = run(&[
        "pack",
        "--n",
        "400",
        "--theta",
        "0.8",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(
        err.contains("not rigid") && err.contains("--theta"),
        "{err}"
    );
    assert_eq!(json(&d.join("packing.json"))["rigid"], false);
}

#[test]
fn bad_options_are_clear_errors() {
    let d = tmp("bad");
    let out = d.to_str().unwrap();
    for (args, needle) in [
        (vec!["pack", "--dim", "4", "--out", out], "--dim"),
        // An unknown solver lists the known ones.
        (
            vec!["curve", "--solver", "lbfgs", "--out", out],
            "[possible values: fire, newton]",
        ),
        (vec!["pack", "--n", "0", "--out", out], "n = 0"),
        (vec!["pack", "--size", "-0.01", "--out", out], "--size"),
        (
            vec![
                "pack",
                "--packing",
                "random",
                "--theta",
                "4",
                "--d-min",
                "1.5",
                "--out",
                out,
            ],
            "theta",
        ),
        (vec!["--threads", "0", "pack", "--out", out], "--threads"),
        (
            vec!["pack", "--radius-ratio", "1.4", "--out", out],
            "--radius-ratio is an option of --packing bidisperse only",
        ),
        (
            vec![
                "pack",
                "--packing",
                "bidisperse",
                "--d-min",
                "1",
                "--out",
                out,
            ],
            "--d-min is an option of --packing random only",
        ),
        (
            vec![
                "pack",
                "--packing",
                "bidisperse",
                "--radius-ratio",
                "0.5",
                "--out",
                out,
            ],
            "--radius-ratio",
        ),
        (vec!["--material", "nosuch", "--out", out], "sic"),
        (
            vec!["--material", "sic", "--accuracy", "sloppy", "--out", out],
            "--accuracy",
        ),
        (
            vec!["--material", "sic", "--weights", "et=x", "--out", out],
            "--weights",
        ),
        (
            vec!["--material", "sic", "--dim", "5", "--out", out],
            "--dim",
        ),
        (vec!["--dim", "3", "curve", "--out", out], "subcommand"),
        (vec!["fit", "--out", out], "--material"),
        (
            vec!["curve", "--peak-strain-factor", "0.5", "--out", out],
            "--peak-strain-factor",
        ),
        (
            vec!["curve", "--stop-fraction", "1.5", "--out", out],
            "--stop-fraction",
        ),
        (
            vec!["study", "accuracy", "--moduli-seeds", "8", "--out", out],
            "--moduli-seeds",
        ),
        (
            vec!["bench", "--curve", "tension", "--stop-fraction", "1.5"],
            "--stop-fraction",
        ),
        (
            vec!["--material", "sic", "--model", "keating", "--out", out],
            "paper, extended",
        ),
        (
            vec![
                "--material",
                "sic",
                "--model",
                "paper",
                "--fit-poisson",
                "--out",
                out,
            ],
            "--fit-poisson needs the extended model",
        ),
        (
            vec![
                "--material",
                "sic",
                "--fit-poisson",
                "--angle-stiffness",
                "0.2",
                "--out",
                out,
            ],
            "--angle-stiffness",
        ),
        (
            vec![
                "--material",
                "sic",
                "--fit-poisson",
                "--no-fit-poisson",
                "--out",
                out,
            ],
            "--no-fit-poisson",
        ),
        (
            vec![
                "--material",
                "sic",
                "--model",
                "paper",
                "--repulsion-onset",
                "0.97",
                "--out",
                out,
            ],
            "bond strain",
        ),
        (
            vec![
                "--material",
                "sic",
                "--model",
                "extended",
                "--repulsion-onset",
                "1.5",
                "--out",
                out,
            ],
            "--repulsion-onset",
        ),
        (
            vec![
                "--material",
                "sic",
                "--model",
                "extended",
                "--packing",
                "relaxed",
                "--out",
                out,
            ],
            "bidisperse",
        ),
        (
            vec![
                "impact",
                "--scenes",
                "scenes/paper/eoi-sic.json",
                "--out",
                out,
            ],
            "--sweep",
        ),
        // A library check of a value the command line set names the option.
        (
            vec!["curve", "--gamma", "1.5", "--out", out],
            "invalid --gamma = 1.5",
        ),
        (
            vec!["curve", "--strain-increment", "0", "--out", out],
            "invalid --strain-increment = 0",
        ),
        (
            vec!["curve", "--stop-fraction", "2", "--out", out],
            "invalid --stop-fraction = 2",
        ),
        // A fit option before a subcommand, even at its default value, is named.
        (
            vec!["--dim", "2", "pack", "--out", out],
            "--dim before a subcommand",
        ),
        (
            vec!["--model", "paper", "curve", "--out", out],
            "--model before a subcommand",
        ),
        (
            vec![
                "impact",
                "--sweep",
                "--scenes",
                "no-such-scene.json",
                "--ns",
                "100",
                "--out",
                out,
            ],
            "no-such-scene.json: No such file",
        ),
    ] {
        let (ok, _, err) = run(&args);
        assert!(!ok, "{args:?} should fail");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
}

#[test]
fn bench_prints_one_json_line_with_the_figures() {
    let cache = tmp("cache");
    let (ok, stdout, err) = run(&[
        "bench",
        "--n",
        "1500",
        "--steps",
        "20",
        "--threads",
        "1",
        "--cache",
        cache.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 1);
    let r: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
    for key in [
        "particle_steps_per_s",
        "n",
        "bonds",
        "steps",
        "threads",
        "seconds",
    ] {
        assert!(r.get(key).is_some(), "bench output lacks {key}");
    }
    assert_eq!(r["n"], 1500);
    assert_eq!(r["steps"], 20);
    assert_eq!(r["threads"], 1);
    assert!(r["particle_steps_per_s"].as_f64().unwrap() > 0.0);
    // The second run uses the cached packing and gives the same system.
    let (ok, stdout2, _) = run(&[
        "bench",
        "--n",
        "1500",
        "--steps",
        "20",
        "--threads",
        "1",
        "--cache",
        cache.to_str().unwrap(),
    ]);
    assert!(ok);
    let r2: serde_json::Value = serde_json::from_str(stdout2.trim()).unwrap();
    assert_eq!(r["bonds"], r2["bonds"]);
    assert_eq!(r["broken"], r2["broken"]);
}

const CARD: &str = r#"{
  "schema": "dem-fit/card/1",
  "material": "test",
  "dim": 2,
  "alpha_pa": 30e9,
  "beta_pa": 300e9,
  "gamma": 0.8,
  "packing": { "protocol": "relaxed", "theta": 0.9 },
  "density_kg_m3": 3000.0
}"#;

#[test]
fn curve_takes_its_parameters_from_a_card_and_options_override() {
    let d = tmp("card");
    std::fs::create_dir_all(&d).unwrap();
    let card = d.join("card.json");
    std::fs::write(&card, CARD).unwrap();
    let out = d.join("out");
    let (ok, _, err) = run(&[
        "curve",
        "--card",
        card.to_str().unwrap(),
        "--n",
        "300",
        "--gamma",
        "0.7",
        "--strain-increment",
        "1e-3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let s = json(&out.join("summary.json"));
    assert_eq!(s["alpha_pa"], 30e9);
    assert_eq!(s["beta_pa"], 300e9);
    assert_eq!(s["gamma"], 0.7);
    assert_eq!(s["density_kg_m3"], 3000.0);
    assert_eq!(s["n"], 300);
    // Where it came from: the build, the command line as given, the threads, the size.
    assert_eq!(s["build"], dem_fit::provenance::BUILD_ID);
    let argv: Vec<&str> = s["invocation"]["command_line"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap())
        .collect();
    assert_eq!(argv[1..4], ["curve", "--card", card.to_str().unwrap()]);
    assert!(s["invocation"]["threads"].as_u64().unwrap() >= 1);
    assert_eq!(s["invocation"]["ranks"], 1);
    assert_eq!(s["size_m"].as_array().map(|a| a.len()), Some(2));
    for key in [
        "youngs_modulus_pa",
        "strength_pa",
        "strain_at_peak",
        "n",
        "bonds",
        "seconds",
        "youngs_modulus_pa_std",
    ] {
        assert!(s.get(key).is_some(), "summary lacks {key}");
    }
    let csv = std::fs::read_to_string(out.join("curve.csv")).unwrap();
    assert!(csv.starts_with("strain,stress_pa,broken_bonds,broken_fraction"));
    assert!(out.join("curve.svg").is_file());
    // The paper's model: no `model` in the summary.
    assert!(s.get("model").is_none());

    // Model options from the command line are recorded in the summary as a card's `model`;
    // a value out of range names the option.
    let (ok, _, err) = run(&[
        "curve",
        "--card",
        card.to_str().unwrap(),
        "--n",
        "300",
        "--strain-increment",
        "1e-3",
        "--repulsion-onset",
        "0.95",
        "--tensile-strain",
        "0.002",
        "--angle-stiffness",
        "0.1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let s = json(&out.join("summary.json"));
    assert_eq!(s["model"]["name"], "extended");
    assert_eq!(s["model"]["repulsion_onset"], 0.95);
    assert_eq!(s["model"]["tensile_strain"], 0.002);
    assert_eq!(s["model"]["angle_stiffness"], 0.1);
    for (flag, value) in [
        ("--repulsion-onset", "1.5"),
        ("--tensile-strain", "0"),
        ("--angle-stiffness", "-1"),
    ] {
        let (ok, _, err) = run(&["curve", "--n", "300", flag, value]);
        assert!(!ok && err.contains(flag), "{flag} {value}: {err}");
    }
}

#[test]
fn a_bad_card_names_the_file_and_the_field() {
    let d = tmp("badcard");
    std::fs::create_dir_all(&d).unwrap();
    for (name, text, needle) in [
        (
            "unknown.json",
            CARD.replace("\"gamma\"", "\"gama\""),
            "gama",
        ),
        (
            "missing.json",
            CARD.replace("\"alpha_pa\": 30e9,", ""),
            "alpha_pa",
        ),
        ("negative.json", CARD.replace("300e9", "-300e9"), "beta_pa"),
        ("dim.json", CARD.replace("\"dim\": 2", "\"dim\": 4"), "dim"),
        (
            "model.json",
            CARD.replace(
                "\"gamma\": 0.8,",
                "\"gamma\": 0.8, \"model\": { \"name\": \"angles\" },",
            ),
            "paper, extended",
        ),
        (
            "onset.json",
            CARD.replace(
                "\"gamma\": 0.8,",
                "\"gamma\": 0.8, \"model\": { \"name\": \"extended\", \"repulsion_onset\": 1.2 },",
            ),
            "model.repulsion_onset",
        ),
    ] {
        let path = d.join(name);
        std::fs::write(&path, text).unwrap();
        let (ok, _, err) = run(&[
            "curve",
            "--card",
            path.to_str().unwrap(),
            "--out",
            d.join("o").to_str().unwrap(),
        ]);
        assert!(!ok, "{name} should fail");
        assert!(err.contains(name) && err.contains(needle), "{name}: {err}");
    }
}

#[test]
fn bench_curve_times_one_quasi_static_test() {
    let cache = tmp("cache-curve");
    let (ok, stdout, err) = run(&[
        "bench",
        "--curve",
        "tension",
        "--n",
        "300",
        "--threads",
        "1",
        "--cache",
        cache.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let r: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    for key in [
        "curve",
        "n",
        "bonds",
        "seconds",
        "setup_seconds",
        "fire_iterations",
        "relaxations",
        "particle_iterations_per_s",
        "strength_pa",
        "force_seconds",
        "neighbour_seconds",
        "breaking_seconds",
    ] {
        assert!(r.get(key).is_some(), "bench --curve output lacks {key}");
    }
    assert_eq!(r["curve"], "tension");
    assert!(r["strength_pa"].as_f64().unwrap() > 0.0);
    // The stages are parts of the test's time.
    let part = |k: &str| r[k].as_f64().unwrap();
    assert!(
        part("force_seconds") + part("neighbour_seconds") + part("breaking_seconds")
            <= part("seconds")
    );
    let (ok, _, err) = run(&["bench", "--curve", "shear", "--n", "300"]);
    assert!(!ok && err.contains("--curve"), "{err}");
}

/// `study fig4 --moduli-seeds`: the modulus table averages the elastic probes of every
/// seed (the ones beyond --seeds run the probe only), and its mean is the mean of the
/// per-seed moduli that `dem-fit curve` reports for the same samples.
#[test]
fn fig4_moduli_average_the_probe_of_every_seed() {
    let out = tmp("fig4");
    let (ok, _, err) = run(&[
        "study",
        "fig4",
        "--quick",
        "--seeds",
        "1",
        "--moduli-seeds",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let table = std::fs::read_to_string(out.join("fig4-moduli.csv")).unwrap();
    let t = common::Table::parse(&table);
    let col = |name: &str| t.col(name);
    let row = t.find("n", "1600");
    let seeds: usize = row[col("seeds")].parse().unwrap();
    let skipped: usize = row[col("skipped")].parse().unwrap();
    assert_eq!(seeds + skipped, 3, "{table}");
    assert!(row[col("curve_seeds")].parse::<usize>().unwrap() <= 1);
    let e: f64 = row[col("youngs_modulus_pa")].parse().unwrap();
    // The same samples through `dem-fit curve` (the study's sample is its default one).
    let mut per_seed = Vec::new();
    for seed in 1..=3 {
        let dir = tmp(&format!("fig4-seed{seed}"));
        let (ok, _, _) = run(&[
            "curve",
            "--n",
            "1600",
            "--seed",
            &seed.to_string(),
            "--max-strain",
            "1e-12",
            "--out",
            dir.to_str().unwrap(),
        ]);
        if ok {
            let s = json(&dir.join("summary.json"));
            per_seed.push((
                s["youngs_modulus_pa"].as_f64().unwrap(),
                s["flagged_realizations"].as_u64().unwrap() == 1,
            ));
        }
    }
    assert_eq!(per_seed.len(), seeds);
    let mean = per_seed.iter().map(|p| p.0).sum::<f64>() / per_seed.len() as f64;
    assert!(
        (e - mean).abs() <= 1e-12 * mean,
        "table {e:e}, curves {mean:e}"
    );
    // The study flags the realisations that `dem-fit curve` flags, and its modulus
    // without them is their mean.
    let flagged: usize = row[col("flagged")].parse().unwrap();
    assert_eq!(flagged, per_seed.iter().filter(|p| p.1).count(), "{table}");
    let clean: Vec<f64> = per_seed.iter().filter(|p| !p.1).map(|p| p.0).collect();
    let e_clean: f64 = row[col("youngs_modulus_unflagged_pa")].parse().unwrap();
    if clean.is_empty() {
        assert!(e_clean.is_nan(), "{table}");
    } else {
        let m = clean.iter().sum::<f64>() / clean.len() as f64;
        assert!((e_clean - m).abs() <= 1e-12 * m, "{table}");
    }
}

#[test]
fn reach_chart_points_are_the_mean_of_their_curves_with_standard_errors() {
    let out = tmp("reach");
    let (ok, _, err) = run(&[
        "reach",
        "--quick",
        "--packing",
        "relaxed",
        "--n",
        "400",
        "--seeds",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(out.join("reach.svg").is_file());
    let table = std::fs::read_to_string(out.join("reach.csv")).unwrap();
    let t = common::Table::parse(&table);
    let col = |name: &str| t.col(name);
    // The quick grid's point Θ = 0.93, α/β = 1 (γ = 0.9).
    let row = t
        .rows
        .iter()
        .find(|r| r[col("theta")] == "0.93" && r[col("alpha_over_beta")] == "1")
        .unwrap_or_else(|| panic!("{table}"));
    let num = |name: &str| row[col(name)].parse::<f64>().unwrap();
    assert_eq!(row[col("rigid")], "true");
    assert_eq!(num("seeds"), 3.0);
    // The same samples through `dem-fit curve` (3 realisations, seeds 1-3).
    let mut mean_sd = Vec::new();
    for test in ["tension", "compression"] {
        let dir = tmp(&format!("reach-{test}"));
        let (ok, _, err) = run(&[
            "curve",
            "--test",
            test,
            "--n",
            "400",
            "--theta",
            "0.93",
            "--alpha",
            "350e9",
            "--beta",
            "350e9",
            "--realizations",
            "3",
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert!(ok, "{err}");
        let s = json(&dir.join("summary.json"));
        let f = |k: &str| s[k].as_f64().unwrap();
        mean_sd.push([
            f("youngs_modulus_pa"),
            f("youngs_modulus_pa_std"),
            f("strength_pa"),
            f("strength_pa_std"),
        ]);
    }
    let [_, _, st, st_sd] = mean_sd[0];
    let [ec, ec_sd, sc, sc_sd] = mean_sd[1];
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs();
    assert!(close(num("st_over_ec"), st / ec), "{table}");
    assert!(close(num("sc_over_ec"), sc / ec), "{table}");
    assert!(close(num("e_c_over_beta"), ec / 350e9), "{table}");
    let r3 = 3f64.sqrt();
    assert!(close(num("e_c_rsem"), ec_sd / ec / r3), "{table}");
    assert!(close(num("st_rsem"), st_sd / st / r3), "{table}");
    assert!(close(num("sc_rsem"), sc_sd / sc / r3), "{table}");
    assert!(num("sc_rsem") > 0.0);
    // The chart records its model: the paper's here, the options when given.
    assert_eq!(
        [
            col("repulsion_onset"),
            col("tensile_strain"),
            col("angle_stiffness")
        ]
        .map(|c| row[c].as_str()),
        ["1", "eq3", "0"]
    );
    let (ok, _, err) = run(&[
        "reach",
        "--packing",
        "bidisperse",
        "--thetas",
        "1.2",
        "--ratios",
        "4",
        "--n",
        "200",
        "--seeds",
        "1",
        "--repulsion-onset",
        "0.97",
        "--tensile-strain",
        "0.002",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let t2 = common::Table::read(&out.join("reach.csv"));
    let row = &t2.rows[0];
    assert_eq!(
        [
            col("repulsion_onset"),
            col("tensile_strain"),
            col("angle_stiffness")
        ]
        .map(|c| row[c].as_str()),
        ["0.97", "0.002", "0"]
    );
}

/// A card whose calibration ran at f_tol 10⁻³ and increment 10⁻³ (clamped platens).
fn card_with_load(load: &str) -> String {
    CARD.trim_end().trim_end_matches('}').trim_end().to_string()
        + &format!(",\n  \"fit\": {{ \"load\": {load} }}\n}}")
}

#[test]
fn a_card_runs_its_tests_with_its_own_calibration_settings() {
    let d = tmp("card-load");
    std::fs::create_dir_all(&d).unwrap();
    let spec = |kind: &str, max: f64| {
        format!(
            r#"{{"kind": "{kind}", "strain_increment": 0.001, "f_tol_rel": 0.001, "stop_fraction": 0.6, "peak_strain_factor": 2.0, "max_strain": {max}, "platen_r0": 2.0, "platens": "clamped", "max_fire_iter": 20000, "predictor": true}}"#
        )
    };
    let load = format!(
        r#"{{"tension": {}, "compression": {}}}"#,
        spec("tension", 0.1),
        spec("compression", 0.3)
    );
    let card = d.join("card.json");
    std::fs::write(&card, card_with_load(&load)).unwrap();
    let out = d.join("out");
    let c = card.to_str().unwrap();
    let o = out.to_str().unwrap();
    let (ok, _, err) = run(&[
        "curve",
        "--card",
        c,
        "--n",
        "300",
        "--test",
        "compression",
        "--out",
        o,
    ]);
    assert!(ok, "{err}");
    let s = json(&out.join("summary.json"));
    assert_eq!(s["load"]["f_tol_rel"], 0.001);
    assert_eq!(s["load"]["strain_increment"], 0.001);
    assert_eq!(s["load"]["platens"], "clamped");
    assert_eq!(s["load"]["kind"], "compression");
    assert_eq!(s["load"]["max_strain"], 0.3);
    // The command line still overrides the card.
    let (ok, _, err) = run(&[
        "curve",
        "--card",
        c,
        "--n",
        "300",
        "--f-tol",
        "5e-4",
        "--platens",
        "frictionless",
        "--out",
        o,
    ]);
    assert!(ok, "{err}");
    let s = json(&out.join("summary.json"));
    assert_eq!(s["load"]["f_tol_rel"], 0.0005);
    assert_eq!(s["load"]["strain_increment"], 0.001);
    assert_eq!(s["load"]["platens"], "frictionless");
    // A card without fit.load gets the tests' defaults.
    let plain = d.join("plain.json");
    std::fs::write(&plain, CARD).unwrap();
    let (ok, _, err) = run(&[
        "curve",
        "--card",
        plain.to_str().unwrap(),
        "--n",
        "300",
        "--out",
        o,
    ]);
    assert!(ok, "{err}");
    let s = json(&out.join("summary.json"));
    assert_eq!(s["load"]["f_tol_rel"], 2e-4);
    // `study paired` relaxes with the card's solver (FIRE: its load has none) unless
    // --solver says otherwise.
    let newton_iterations = |extra: &[&str]| {
        let mut args = vec![
            "study", "paired", "--card", c, "--n", "150", "--seeds", "1", "--values", "1e-3",
            "--out", o,
        ];
        args.extend_from_slice(extra);
        let (ok, _, err) = run(&args);
        assert!(ok, "{err}");
        let t = std::fs::read_to_string(out.join("paired.csv")).unwrap();
        let head: Vec<&str> = t.lines().next().unwrap().split(',').collect();
        let col = head.iter().position(|h| *h == "newton_iterations").unwrap();
        t.lines()
            .skip(1)
            .map(|l| l.split(',').nth(col).unwrap().parse::<usize>().unwrap())
            .sum::<usize>()
    };
    assert_eq!(newton_iterations(&[]), 0);
    assert!(newton_iterations(&["--solver", "newton"]) > 0);
    // A broken fit.load is an error naming the file and the field, not a silent default.
    for bad in [
        r#"{"tension": {"kind": "tension"}}"#.to_string(),
        format!(
            r#"{{"compression": {}}}"#,
            spec("compression", 0.3).replace("0.001, \"stop", "-1, \"stop")
        ),
    ] {
        std::fs::write(&card, card_with_load(&bad)).unwrap();
        let (ok, _, err) = run(&["curve", "--card", c, "--n", "300", "--out", o]);
        assert!(!ok, "{bad}");
        assert!(
            err.contains("card.json") && err.contains("fit.load."),
            "{err}"
        );
    }
}

#[test]
fn the_levels_study_reports_each_cards_own_checks_against_the_targets() {
    let d = tmp("levels");
    // Cheap tests: the targets of a charted point of low Θ (`common::LIGHT_2D`).
    let mats = d.join("materials");
    let (st, sc) = common::LIGHT_2D;
    common::write_light(&mats, st, sc);
    let (ok, stdout, err) = run(&[
        "study",
        "accuracy",
        "--materials",
        mats.to_str().unwrap(),
        "--material",
        "light",
        "--model",
        "paper",
        "--levels",
        "quick",
        "--n",
        "100",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(stdout.starts_with("level,level_s"), "{stdout}");
    let csv = std::fs::read_to_string(d.join("levels.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert!(lines.next().is_none());
    let get = |name: &str| -> f64 {
        row[head.iter().position(|h| *h == name).unwrap()]
            .parse()
            .unwrap()
    };
    assert_eq!(row[0], "quick");
    // The card the level wrote, checked at N and 4 N although quick skips its checks.
    let card = json(&d.join("quick").join("light.json"));
    assert_eq!(card["fit"]["accuracy"], "quick");
    assert_eq!(card["packing"]["theta"], 1.2);
    assert_eq!(card["check"]["factor"], 4);
    // Quick ships without its checks: its cost is the fit alone.
    assert_eq!(get("level_s"), get("fit_s"));
    assert!(get("fresh_check_s") > 0.0 && get("size_check_s") > 0.0);
    let target = [100e9, st * 100e9, sc * 100e9];
    for (k, name) in [
        "youngs_modulus_compression",
        "tensile_strength",
        "compressive_strength",
    ]
    .iter()
    .enumerate()
    {
        let key = format!("{name}_pa");
        let card_v = card["predicted"][&key].as_f64().unwrap();
        let fresh = card["check"]["fresh_seeds"]["predicted"][&key]
            .as_f64()
            .unwrap();
        let big = card["check"]["predicted"][&key].as_f64().unwrap();
        for (col, v) in [("card_err", card_v), ("fresh_err", fresh), ("4n_err", big)] {
            let e = get(&format!("{col}_{name}"));
            assert!(
                (e - (v / target[k] - 1.0)).abs() < 1e-5,
                "{col} {name}: {e}"
            );
        }
    }
    assert!(d.join("levels.svg").is_file());
    // An unknown level names the option.
    let (ok, _, err) = run(&["study", "accuracy", "--material", "sic", "--levels", "fast"]);
    assert!(!ok && err.contains("--levels"), "{err}");
}

/// `--model extended` weighs the four targets alike unless `--weights` says otherwise,
/// and its card names the model; `--angle-stiffness` fixes κ, which is otherwise fitted to ν.
#[test]
fn the_extended_model_fit_weighs_one_modulus_and_writes_its_model() {
    let d = tmp("fit-extended");
    let out = d.to_str().unwrap();
    let common = [
        "--material",
        "sic",
        "--model",
        "extended",
        "--accuracy",
        "quick",
        "--n",
        "300",
        "--realizations",
        "1",
    ];
    let mut args = common.to_vec();
    args.extend(["--angle-stiffness", "0.2", "--out", out]);
    let (ok, _, err) = run(&args);
    assert!(ok, "{err}");
    let c = json(&d.join("sic.json"));
    assert_eq!(c["model"]["name"], "extended");
    assert_eq!(c["model"]["repulsion_onset"], 0.97);
    assert_eq!(c["model"]["angle_stiffness"], 0.2);
    assert!(c["model"]["tensile_strain"].as_f64().unwrap() > 0.0);
    for k in [
        "youngs_modulus_tension",
        "youngs_modulus_compression",
        "tensile_strength",
        "compressive_strength",
    ] {
        assert_eq!(c["fit"]["weights"][k], 1.0, "{k}");
    }
    let d2 = tmp("fit-extended-w");
    let mut args = common.to_vec();
    args.extend(["--weights", "et=0", "--out", d2.to_str().unwrap()]);
    let (ok, _, err) = run(&args);
    assert!(ok, "{err}");
    let c = json(&d2.join("sic.json"));
    assert_eq!(c["fit"]["weights"]["youngs_modulus_tension"], 0.0);
    assert_eq!(c["fit"]["weights"]["compressive_strength"], 1.0);
    // Without --angle-stiffness κ is fitted to SiC's ν (0.161), above κ = 0.1's 0.235.
    assert!(
        c["model"]["angle_stiffness"].as_f64().unwrap() > 0.12,
        "{c}"
    );
    assert_eq!(c["fit"]["free"][0], "angle_stiffness");
}

#[test]
fn a_missing_file_is_named_once_with_the_systems_reason() {
    let (ok, _, err) = run(&["impact", "no-such-scene.json"]);
    assert!(!ok);
    assert!(err.contains("no-such-scene.json"), "{err}");
    assert_eq!(err.matches("No such file or directory").count(), 1, "{err}");
}

#[test]
fn a_scene_finds_its_card_from_any_current_folder() {
    // scenes/paper/eoi-sic.json names `fits/paper/sic.json`, which lies two folders above
    // the scene: run from an empty folder, the card is found there.
    let d = tmp("any-cwd");
    std::fs::create_dir_all(&d).unwrap();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper/eoi-sic.json");
    let out = bin()
        .current_dir(&d)
        .args([
            "impact",
            scene.to_str().unwrap(),
            "--n",
            "300",
            "--out",
            "o",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = json(&d.join("o/summary.json"));
    assert_eq!(s["scene"], "eoi-sic-paper");
    assert_eq!(s["n_target"], 300);
}

/// Waits (at most `limit_s`) until `path` exists.
fn wait_for(path: &Path, limit_s: f64) -> bool {
    let t = std::time::Instant::now();
    while !path.exists() {
        if t.elapsed().as_secs_f64() > limit_s {
            return false;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    true
}

/// Sends `signal` (`INT`, `TERM`) to `child` and returns its exit code and how long it
/// took to exit (s).
fn signal_and_wait(child: &mut std::process::Child, signal: &str) -> (Option<i32>, f64) {
    let t = std::time::Instant::now();
    let ok = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill -{signal}");
    let status = child.wait().unwrap();
    (status.code(), t.elapsed().as_secs_f64())
}

/// SIGINT stops a running impact within a second or so: exit status 130, every output so
/// far complete (the damage history reads as CSV), and a summary flagged incomplete.
#[test]
fn sigint_stops_an_impact_with_complete_flagged_outputs() {
    let out = tmp("sigint-impact");
    // The bundled edge-on impact at N = 4000, run for 200 μs instead of 10 (about a
    // minute on 2 cores): long enough to be stopped part-way.
    let dir = tmp("sigint-scene");
    std::fs::create_dir_all(&dir).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("scenes/paper/eoi-sic.json"))
        .unwrap()
        .replace("\"duration_s\": 1e-5", "\"duration_s\": 2e-4")
        .replace(
            "\"fits/paper/sic.json\"",
            &format!("{:?}", root.join("fits/paper/sic.json")),
        );
    assert!(text.contains("2e-4"));
    let scene = dir.join("long.json");
    std::fs::write(&scene, text).unwrap();
    let mut child = bin()
        .args([
            "impact",
            scene.to_str().unwrap(),
            "--n",
            "4000",
            "--out",
            out.to_str().unwrap(),
            "--cache",
            tmp("sigint-cache").to_str().unwrap(),
        ])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The first snapshot is written at t = 0, once the run is stepping.
    assert!(
        wait_for(&out.join("snapshot-000-damage.svg"), 120.0),
        "no first snapshot"
    );
    let (code, seconds) = signal_and_wait(&mut child, "INT");
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(code, Some(130), "{err}");
    assert!(seconds < 5.0, "took {seconds} s to stop: {err}");
    assert!(err.contains("interrupted at step "), "{err}");
    let s = json(&out.join("summary.json"));
    assert_eq!(s["complete"], false, "{s}");
    assert!(s["time_s"].as_f64().unwrap() < 2e-4, "{s}");
    let t = common::Table::read(&out.join("damage.csv"));
    assert!(!t.rows.is_empty() && t.header[0] == "time_s");
}

/// SIGTERM stops a running fit: exit status 130, the history ends with an `interrupted`
/// row, and no card is written.
#[test]
fn sigterm_stops_a_fit_with_a_flagged_history_and_no_card() {
    let dir = tmp("sigterm-fit");
    let (st, sc) = common::LIGHT_2D;
    common::write_light(&dir.join("mats"), st, sc);
    let out = dir.join("out");
    let mut child = bin()
        .args([
            "--material",
            "light",
            "--model",
            "paper",
            "--materials",
            dir.join("mats").to_str().unwrap(),
            "--n",
            "300",
            "--realizations",
            "2",
            "--max-iters",
            "8",
            "--out",
            out.to_str().unwrap(),
        ])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The history is written at the chart's row, before the first simulation.
    assert!(wait_for(&out.join("light-history.csv"), 60.0), "no history");
    std::thread::sleep(std::time::Duration::from_millis(500));
    let (code, seconds) = signal_and_wait(&mut child, "TERM");
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(code, Some(130), "{err}");
    assert!(seconds < 5.0, "took {seconds} s to stop: {err}");
    let h = common::Table::read(&out.join("light-history.csv"));
    assert_eq!(h.rows.last().unwrap()[0], "interrupted", "{:?}", h.rows);
    assert_eq!(h.rows[0][0], "chart");
    assert!(!out.join("light.json").exists());
    // No temporary file is left behind either.
    for e in std::fs::read_dir(&out).unwrap() {
        let name = e.unwrap().file_name().into_string().unwrap();
        assert!(!name.contains(".tmp"), "{name}");
    }
}

/// A killed impact (SIGKILL at an arbitrary step, after its first checkpoint) and one
/// stopped by SIGINT, each resumed with `--resume`, give the same bytes as an
/// uninterrupted run; a checkpoint whose scene changed is refused.
#[test]
fn a_killed_and_resumed_impact_gives_the_uninterrupted_outputs() {
    let dir = tmp("resume-scene");
    std::fs::create_dir_all(&dir).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    // The bundled edge-on impact at N = 2000 for 40 μs, every output on: about 5 s.
    let mut s = json(&root.join("scenes/paper/eoi-sic.json"));
    s["duration_s"] = 4e-5.into();
    s["target"]["card"] = root.join("fits/paper/sic.json").to_str().unwrap().into();
    s["outputs"]["vtk_every_s"] = 1e-5.into();
    s["outputs"]["fragments"] = true.into();
    let scene = dir.join("eoi.json");
    std::fs::write(&scene, s.to_string()).unwrap();
    let cache = tmp("resume-cache");
    let run_args = |out: &Path, every: &str| {
        let mut c = bin();
        c.args(["impact", scene.to_str().unwrap(), "--n", "2000", "--out"])
            .arg(out)
            .arg("--cache")
            .arg(&cache)
            .args(["--checkpoint-every-s", every])
            .stderr(std::process::Stdio::piped());
        c
    };
    let whole = tmp("resume-whole");
    let out = run_args(&whole, "0").output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!whole.join("checkpoint.bin").exists());
    let resume = |out: &Path| {
        bin()
            .args(["impact", "--resume"])
            .arg(out)
            .output()
            .unwrap()
    };
    // SIGKILL at an arbitrary moment after the first checkpoint (the run takes about a
    // second here after it: a run that ended first is started again with a shorter
    // delay, down to a kill right after the first checkpoint).
    let killed = tmp("resume-killed");
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos();
    let mut delay_ms = u64::from(nanos % 600);
    loop {
        let _ = std::fs::remove_dir_all(&killed);
        let mut child = run_args(&killed, "0.2").spawn().unwrap();
        assert!(
            wait_for(&killed.join("checkpoint.bin"), 120.0),
            "no checkpoint"
        );
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        let (code, _) = signal_and_wait(&mut child, "KILL");
        if code.is_none() {
            break;
        }
        assert!(delay_ms > 0, "the run ended before it was killed");
        delay_ms /= 4;
    }
    assert!(!killed.join("summary.json").exists());
    // A checkpoint is for its scene: an edited scene is refused.
    std::fs::write(&scene, s.to_string().replace("eoi-sic", "eoi-sic-edited")).unwrap();
    let r = resume(&killed);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success());
    assert!(
        err.contains("checkpoint.bin") && err.contains("field header.run_id"),
        "{err}"
    );
    std::fs::write(&scene, s.to_string()).unwrap();
    let r = resume(&killed);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    common::assert_same_outputs(&whole, &killed);
    let k = json(&killed.join("summary.json"));
    assert_eq!(k["complete"], true);
    assert_eq!(
        k["checkpoints"]["resumed_at_steps"]
            .as_array()
            .unwrap()
            .len(),
        1
    );
    assert!(
        !killed.join("checkpoint.bin").exists(),
        "a completed run removes it"
    );
    // SIGINT: the stop writes a checkpoint at the step it stopped.
    let stopped = tmp("resume-stopped");
    let mut child = run_args(&stopped, "600").spawn().unwrap();
    assert!(wait_for(&stopped.join("snapshot-002-damage.svg"), 120.0));
    let (code, _) = signal_and_wait(&mut child, "INT");
    assert_eq!(code, Some(130));
    assert_eq!(json(&stopped.join("summary.json"))["complete"], false);
    let r = resume(&stopped);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    common::assert_same_outputs(&whole, &stopped);
    // Nothing to resume.
    let r = resume(&stopped);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("no checkpoint in"));
}

/// A card without its wall-clock fields (`seconds`, `fit_seconds`, at any depth).
fn card_sans_clock(path: &Path) -> serde_json::Value {
    common::sans_clock(json(path))
}

/// A fit killed (SIGKILL) after some evaluations and started again with the same
/// command replays them from its evaluation log and writes the uninterrupted fit's card,
/// plots and history (wall times apart); the log is removed once the card is written.
#[test]
fn a_killed_fit_started_again_replays_its_log_and_writes_the_same_card() {
    let dir = tmp("resume-fit");
    let (st, sc) = common::LIGHT_2D;
    common::write_light(&dir.join("mats"), st, sc);
    let fit = |out: &Path| {
        let mut c = bin();
        c.args(["--material", "light", "--model", "paper", "--materials"])
            .arg(dir.join("mats"))
            .args(["--n", "120", "--realizations", "1", "--max-iters", "2"])
            .args(["--check", "0", "--out"])
            .arg(out);
        c
    };
    let whole = dir.join("whole");
    let out = fit(&whole).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!whole.join("light-evaluations.log").exists());
    let killed = dir.join("killed");
    let mut child = fit(&killed)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait for two records (each an evaluation's curves) before the kill.
    let log = killed.join("light-evaluations.log");
    common::wait_for_records(&log, 2);
    let (code, _) = signal_and_wait(&mut child, "KILL");
    assert_eq!(code, None, "the fit ended before it was killed");
    assert!(!killed.join("light.json").exists());
    let out = fit(&killed).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(common::replayed(&err) >= 2, "{err}");
    assert_eq!(
        card_sans_clock(&whole.join("light.json")),
        card_sans_clock(&killed.join("light.json"))
    );
    for f in ["light-tension.svg", "light-compression.svg"] {
        assert!(
            std::fs::read(whole.join(f)).unwrap() == std::fs::read(killed.join(f)).unwrap(),
            "{f} differs"
        );
    }
    let (a, b) = (
        common::Table::read(&whole.join("light-history.csv")),
        common::Table::read(&killed.join("light-history.csv")),
    );
    let secs = a.header.iter().position(|h| h == "seconds").unwrap();
    let sans = |t: &common::Table| -> Vec<Vec<String>> {
        t.rows
            .iter()
            .map(|r| {
                let mut r = r.clone();
                r.remove(secs);
                r
            })
            .collect()
    };
    assert_eq!(sans(&a), sans(&b));
    assert!(!log.exists(), "a complete fit removes its log");
}

/// A run that would not fit in memory is refused before anything is allocated, with the
/// estimate and where the available figure comes from; nothing is written.
#[test]
fn a_run_too_large_for_memory_is_refused_before_allocating() {
    let out = tmp("memory-refused");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let t = std::time::Instant::now();
    let r = bin()
        .env("DEM_FIT_MEMORY_LIMIT", "64M")
        .arg("impact")
        .arg(root.join("scenes/paper/eoi-sic.json"))
        .args(["--n", "1000000", "--cache"])
        .arg(tmp("memory-cache"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1), "{err}");
    assert!(
        err.contains("invalid N = 1000000: expected a run that fits in memory")
            && err.contains("GiB are available (DEM_FIT_MEMORY_LIMIT=64M)"),
        "{err}"
    );
    // 10⁶ particles at Θ = 2.95: about 6 bonds each, 1.3 kB per particle with them.
    let need: f64 = err
        .split("needs about ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap();
    assert!((1.3..1.8).contains(&need), "{need} GiB");
    assert!(
        t.elapsed().as_secs_f64() < 10.0,
        "it made the packing first"
    );
    assert!(!out.exists(), "it wrote {}", out.display());
    let r = bin()
        .env("DEM_FIT_MEMORY_LIMIT", "lots")
        .args(["bench", "--n", "100"])
        .output()
        .unwrap();
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("invalid DEM_FIT_MEMORY_LIMIT = \"lots\""));
}

/// The domain decomposition's path on one process (`DEM_FIT_DECOMPOSE=1`: one domain,
/// its gathers, its break accounting and its guard) writes the undecomposed run's
/// outputs, byte for byte, for the 2D edge-on impact and the 3D debris cloud (which
/// breaks most of its bonds). tests/mpi.rs runs the same scenes on 2 and 4 ranks.
#[test]
fn the_decomposed_path_on_one_process_writes_the_undecomposed_outputs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cache = tmp("decompose-cache");
    for (scene, n) in [
        ("scenes/paper/eoi-sic.json", "2000"),
        ("scenes/debris-al-6.7kms.json", "4000"),
    ] {
        let run = |out: &Path, decompose: bool| {
            let mut c = bin();
            c.current_dir(root)
                .args(["impact", scene, "--n", n, "--threads", "2", "--out"])
                .arg(out)
                .arg("--cache")
                .arg(&cache);
            if decompose {
                c.env("DEM_FIT_DECOMPOSE", "1");
            }
            let o = c.output().unwrap();
            let err = String::from_utf8_lossy(&o.stderr).into_owned();
            assert!(o.status.success(), "{err}");
            err
        };
        let (a, b) = (tmp("decompose-whole"), tmp("decompose-one"));
        assert!(!run(&a, false).contains("domains:"));
        assert!(run(&b, true).contains("domains: 1 ranks"));
        common::assert_same_outputs(&a, &b);
        let s = json(&b.join("summary.json"));
        assert!(
            s["broken_fraction"].as_f64().unwrap() > 0.0,
            "{scene}: nothing broke"
        );
    }
}

/// A fit never replaces a card of another model: the default (extended) fit of SiC into a
/// folder that holds a paper card stops before any test, names the card and both models,
/// and leaves the card as it was.
#[test]
fn a_fit_does_not_replace_a_card_of_another_model() {
    let dir = tmp("mixed-models");
    std::fs::create_dir_all(&dir).unwrap();
    let card = dir.join("sic.json");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    std::fs::copy(root.join("fits/paper/sic.json"), &card).unwrap();
    let before = std::fs::read(&card).unwrap();
    let out = dir.to_str().unwrap();
    let (ok, _, err) = run(&["--material", "sic", "--accuracy", "quick", "--out", out]);
    assert!(!ok, "{err}");
    assert!(
        err.contains("sic.json is a card of the paper model")
            && err.contains("this fit is of the extended model"),
        "{err}"
    );
    assert_eq!(std::fs::read(&card).unwrap(), before);
    // And the reverse: `--model paper` into a folder that holds the bundled extended card.
    std::fs::copy(root.join("fits/sic.json"), &card).unwrap();
    let before = std::fs::read(&card).unwrap();
    let (ok, _, err) = run(&[
        "--material",
        "sic",
        "--model",
        "paper",
        "--accuracy",
        "quick",
        "--out",
        out,
    ]);
    assert!(!ok, "{err}");
    assert!(
        err.contains("sic.json is a card of the extended model")
            && err.contains("this fit is of the paper model"),
        "{err}"
    );
    assert_eq!(std::fs::read(&card).unwrap(), before);
}

/// `dem-fit --material sic` fits κ to the target Poisson's ratio by default (the extended
/// model of a ceramic): the card's `fit.free` starts with `angle_stiffness` and its ν is
/// SiC's. `--no-fit-poisson` keeps κ = 0.1 (ν about 0.235), `--angle-stiffness` fixes κ.
#[test]
fn the_default_fit_of_a_ceramic_fits_its_poissons_ratio() {
    let dir = tmp("default-poisson");
    let fit = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        let o = out.to_str().unwrap().to_string();
        let mut args = vec![
            "--material",
            "sic",
            "--accuracy",
            "quick",
            "--n",
            "300",
            "--out",
            &o,
        ];
        args.extend_from_slice(extra);
        let (ok, _, err) = run(&args);
        assert!(ok, "{err}");
        json(&out.join("sic.json"))
    };
    let free = |c: &serde_json::Value| c["fit"]["free"][0].as_str().unwrap().to_string();
    let nu = |c: &serde_json::Value| c["predicted"]["poissons_ratio_tension"].as_f64().unwrap();
    let card = fit("default", &[]);
    let kappa = card["model"]["angle_stiffness"].as_f64().unwrap();
    assert!(kappa > 0.12, "κ = {kappa}");
    assert_eq!(free(&card), "angle_stiffness");
    assert!((nu(&card) / 0.161 - 1.0).abs() < 0.02, "ν = {}", nu(&card));
    let kept = fit("kept", &["--no-fit-poisson"]);
    assert_eq!(kept["model"]["angle_stiffness"].as_f64(), Some(0.1));
    assert_ne!(free(&kept), "angle_stiffness");
    assert!(nu(&kept) > 0.2, "ν = {}", nu(&kept));
    let fixed = fit("fixed", &["--angle-stiffness", "0.2"]);
    assert_eq!(fixed["model"]["angle_stiffness"].as_f64(), Some(0.2));
    assert_ne!(free(&fixed), "angle_stiffness");
}

/// Readings no isotropic elastic solid gives are flagged, printed and counted, and never
/// dropped: a loose relaxed packing just above its rigidity threshold (z ≥ 4 by a hair)
/// localises its strain, and seed 127 reads a negative gauge modulus and ν < −1, seed 120
/// ν = 3.7 (measured). The means are over every realisation; `unflagged` holds the means
/// without the flagged ones.
#[test]
fn physically_impossible_readings_are_flagged_and_counted() {
    let out = tmp("flags");
    let (ok, _, err) = run(&[
        "curve",
        "--test",
        "tension",
        "--n",
        "625",
        "--theta",
        "0.9",
        "--packing",
        "relaxed",
        "--alpha",
        "20",
        "--beta",
        "350",
        "--gamma",
        "0.9",
        "--max-strain",
        "0.0002",
        "--seed",
        "120",
        "--realizations",
        "12",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let s = json(&out.join("summary.json"));
    let w = s["warnings"].as_array().unwrap();
    let has = |seed: u64, reading: &str| {
        w.iter()
            .any(|x| x["seed"] == seed && x["reading"] == reading && x["value"].is_f64())
    };
    assert!(has(127, "youngs_modulus_pa"), "{w:?}");
    assert!(has(127, "poissons_ratio"), "{w:?}");
    assert!(has(120, "poissons_ratio"), "{w:?}");
    assert!(
        err.contains("warning: seed 127: youngs_modulus_pa"),
        "{err}"
    );
    let flagged = s["flagged_realizations"].as_u64().unwrap();
    let seeds: std::collections::BTreeSet<u64> =
        w.iter().map(|x| x["seed"].as_u64().unwrap()).collect();
    assert_eq!(flagged as usize, seeds.len());
    assert!((2..12).contains(&flagged), "{flagged}");
    assert!(
        err.contains(&format!("{flagged} of 12 realisation(s) flagged")),
        "{err}"
    );
    // The means over all and over the unflagged realisations are both reported.
    let u = &s["unflagged"];
    assert_eq!(u["realizations"].as_u64().unwrap(), 12 - flagged);
    assert!(u["youngs_modulus_pa"].as_f64().unwrap() > 0.0);
    let nu = u["poissons_ratio"].as_f64().unwrap();
    assert!(nu > -1.0 && nu < 1.0, "{nu}");
    assert_ne!(u["youngs_modulus_pa"], s["youngs_modulus_pa"]);
    // The SiC card's unordered packing reads like a solid: nothing flagged, no
    // `unflagged`. (The default relaxed packing at N = 300 does not: its interior
    // modulus reads −9 GPa on seed 1, flagged.)
    let dense = tmp("flags-dense");
    let card = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits/sic.json");
    let (ok, _, err) = run(&[
        "curve",
        "--card",
        card.to_str().unwrap(),
        "--n",
        "300",
        "--max-strain",
        "0.0002",
        "--realizations",
        "4",
        "--out",
        dense.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let d = json(&dense.join("summary.json"));
    assert_eq!(d["warnings"].as_array().unwrap().len(), 0, "{d}");
    assert_eq!(d["flagged_realizations"], 0);
    assert!(d.get("unflagged").is_none());
    assert!(!err.contains("warning: seed"), "{err}");
}
