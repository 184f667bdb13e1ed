//! The calibration: the card it writes, its reproducibility, its predictions on fresh
//! seeds and at 4× N, the homogeneity it relies on, and its outputs and errors.
//!
//! Over 600 lines: one test binary per area (each binary is linked separately, so
//! splitting it would lengthen the suite's build); the tests in it are independent.

mod common;

use dem_fit::app::curve::{CurveOptions, run_all};
use dem_fit::card::MaterialCard;
use dem_fit::fit::{self, Accuracy, FitOptions, objective::Weights};
use dem_fit::loading::TestKind;
use dem_fit::material::{MaterialTargets, default_dir};
use dem_fit::model::ModelOptions;
use dem_fit::packing::{PackingSpec, Protocol};
use dem_fit::stats::mean_std;
use std::path::PathBuf;
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dem-fit-fit-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// [`common::write_light`]'s material, read back (its own temporary folder per call).
fn light(st_over_e: f64, sc_over_e: f64) -> MaterialTargets {
    let dir = tmp(&format!("light-{st_over_e:e}-{sc_over_e:e}"));
    common::write_light(&dir, st_over_e, sc_over_e);
    let m = MaterialTargets::load("light", &dir).unwrap();
    assert_eq!(m.properties.youngs_modulus.value, 100e9);
    m
}

fn options(out: PathBuf, n: usize) -> FitOptions {
    FitOptions {
        material: MaterialTargets::load("sic", &default_dir()).unwrap(),
        dim: 2,
        accuracy: Accuracy::Quick,
        n: Some(n),
        realizations: Some(2),
        max_iters: Some(0),
        seed: 1,
        protocol: dem_fit::fit::default_protocol(2),
        weights: Weights::default(),
        out,
        size: 0.01,
        progress: false,
        check_factor: Some(0),
        fit_gamma: false,
        fix_theta: true,
        f_tol_rel: None,
        solver: dem_fit::loading::Solver::default(),
        model: ModelOptions::PAPER,
        fit_poisson: false,
        stop: dem_fit::stop::StopFlag::new(),
        resume: false,
    }
}

/// The card's test settings as `dem-fit curve --card` would use them.
fn curve_options(
    card: &MaterialCard,
    kind: TestKind,
    n: usize,
    seed: u64,
    k: usize,
) -> CurveOptions {
    CurveOptions {
        n,
        packing: PackingSpec {
            theta: card.packing.theta,
            protocol: card.protocol().unwrap(),
            seed,
        },
        size: vec![0.01],
        alpha: card.alpha_pa,
        beta: card.beta_pa,
        gamma: card.gamma,
        density: card.density_kg_m3,
        model: card.model_options().unwrap(),
        load: card.calibration_load(kind),
        realizations: k,
        out: PathBuf::new(),
        progress: false,
        stop: dem_fit::stop::StopFlag::new(),
    }
}

/// Mean and std of (E, strength) over realisations of a card's test, in the card's
/// dimension.
fn predict(card: &MaterialCard, kind: TestKind, n: usize, seed: u64, k: usize) -> [(f64, f64); 2] {
    let o = curve_options(card, kind, n, seed, k);
    let rs = dem_fit::by_dim!(card.dim, run_all(&o)).unwrap();
    let e: Vec<f64> = rs.iter().map(|r| r.summary.youngs_modulus_pa).collect();
    let s: Vec<f64> = rs.iter().map(|r| r.summary.strength_pa).collect();
    [mean_std(&e), mean_std(&s)]
}

/// The card's predictions (mean, std) of E_t, E_c, σt, σc.
fn preds(card: &MaterialCard) -> [(f64, f64); 4] {
    card.predicted
        .expect("a fitted card has predictions")
        .values
        .to_array()
        .map(|v| (v.mean, v.std))
}

/// The card's contents and its checks' rules at N = 300, on [`common::LIGHT_2D`]'s
/// targets (the rules do not depend on N or the targets; the physics of the size check,
/// E_t's N-independence, needs N = 800: the ignored test below).
#[test]
fn a_fit_writes_a_complete_card_that_reproduces_and_applies_the_checks_rules() {
    let (st, sc) = common::LIGHT_2D;
    fit_card_and_checks(light(st, sc), 300);
}

/// The same with SiC's targets, on the dense packing (Θ = 2.95) they need: about 30 min
/// on 2 cores.
#[test]
#[ignore = "the SiC fit's checks at N = 800 on Θ = 2.95 (about 30 min); run with --ignored"]
fn a_sic_fit_writes_a_complete_card_that_reproduces_and_holds_at_2x_n() {
    fit_card_and_checks(MaterialTargets::load("sic", &default_dir()).unwrap(), 800);
}

fn fit_card_and_checks(material: MaterialTargets, n: usize) {
    // N = 800 is the smallest N whose moduli and tensile strength are N-independent
    // within the spread (at N = 300 → 1200 they change by 12-28 %: platens and surfaces
    // are a large part of so small a sample).
    let name = material.material.clone();
    let out = tmp(&name);
    let mut o = options(out.clone(), n);
    o.material = material;
    // The size check at 2 N (the default is 4 N; 2 N tests the same rules in half the
    // time).
    o.check_factor = Some(2);
    let r = fit::run(&o).unwrap();
    for f in [".json", "-tension.svg", "-compression.svg", "-history.csv"] {
        let f = format!("{name}{f}");
        assert!(out.join(&f).is_file(), "{f} missing");
    }
    let card = MaterialCard::read(&out.join(format!("{name}.json"))).unwrap();
    assert_eq!(card, r.card);
    assert_eq!(card.dim, 2);
    assert!(card.alpha_pa > 0.0 && card.beta_pa > 0.0 && card.gamma > 0.0 && card.gamma < 1.0);
    let fr = card.fit.as_ref().unwrap();
    assert_eq!(fr.n, n);
    assert_eq!(fr.realizations, 2);
    assert!(fr.simulations >= 4);
    assert!(!card.notes.is_empty());
    // Relative errors agree with the predictions and the targets; out_of_reach is
    // exactly the targets more than 5 % off.
    let t = card.targets.as_ref().unwrap().values().to_array();
    let p = preds(&card);
    let rel = card.relative_error.unwrap().values.to_array();
    for (k, name) in fit::objective::TARGET_NAMES.iter().enumerate() {
        let (m, s) = p[k];
        assert!(
            m.is_finite() && m > 0.0 && s.is_finite() && s >= 0.0,
            "{name}"
        );
        assert!((rel[k] - (m / t[k] - 1.0)).abs() < 1e-12, "{name}");
        assert_eq!(
            card.out_of_reach.contains(&name.to_string()),
            rel[k].abs() > fit::REACH_TOLERANCE,
            "{name}"
        );
    }
    // The history has the chart start, the optimiser's iterations and the verification.
    let h = std::fs::read_to_string(out.join(format!("{name}-history.csv"))).unwrap();
    assert!(h.lines().nth(1).unwrap().starts_with("chart,"));
    // Θ is kept at the chart's (the default in 2D), and with no iteration the start alone
    // is simulated; every row has the start's Θ.
    assert!(fr.fix_theta);
    assert_eq!(fr.evaluations, 1, "{fr:?}");
    let t = common::Table::parse(&h);
    for row in &t.rows {
        assert_eq!(t.num(row, "theta"), card.packing.theta, "{row:?}");
    }
    assert!(h.lines().any(|l| l.starts_with("start,")));
    assert!(!h.lines().any(|l| l.starts_with("simplex,")));
    assert!(h.lines().last().unwrap().starts_with("verify,"));
    // The tests ran at the bidisperse packing's force tolerance, and the card says so.
    assert_eq!(
        card.calibration_load(TestKind::Compression).f_tol_rel,
        fit::BIDISPERSE_F_TOL_REL
    );

    // Reproducible: the card's own tests on the fit's seeds give exactly its predictions.
    let [tension_e, tension_s] = predict(&card, TestKind::Tension, n, 1, 2);
    let [comp_e, comp_s] = predict(&card, TestKind::Compression, n, 1, 2);
    assert_eq!(
        [tension_e.0, comp_e.0, tension_s.0, comp_s.0],
        p.map(|x| x.0)
    );

    // Fresh seeds at 2× N: the fit's size check, with at least 8 realisations. A
    // prediction holds by the bar alone (E_t, E_c, σt within 10 % of the card, σc at most
    // 6.7 % below its fresh-seed mean at N: a Weibull modulus of 10); the 2σ spread rule
    // is reported beside it.
    let c = card.check.as_ref().unwrap();
    let f = c.fresh_seeds.as_deref().unwrap();
    let (c_pred, f_pred) = (c.predicted.0.to_array(), f.predicted.0.to_array());
    let (holds, spread_of) = (c.holds.to_array(), c.within_spread.unwrap().to_array());
    assert_eq!(c.factor, 2);
    assert_eq!(c.seeds.len(), fit::CHECK_MIN_REALIZATIONS);
    // The paper's model runs every compression test at 2 N.
    assert_eq!(c.compression_realizations, None);
    assert!(c.n >= 2 * n - 20, "{c:?}");
    for (k, name) in fit::objective::TARGET_NAMES.iter().enumerate() {
        let (m, s) = p[k];
        let (m2, s2) = (c_pred[k].value.mean, c_pred[k].value.std);
        let change = m2 / m - 1.0;
        assert!((c_pred[k].change - change).abs() < 1e-12, "{name}");
        let ok = if k == 3 {
            m2 / f_pred[3].value.mean - 1.0 >= 2f64.powf(-0.1) - 1.0
        } else {
            change.abs() <= fit::CHECK_TOLERANCE
        };
        assert_eq!(holds[k], ok, "{name}");
        let spread = (m2 - m).abs() <= 2.0 * (s * s + s2 * s2).sqrt();
        assert_eq!(spread_of[k], spread, "{name}");
        assert_eq!(
            card.size_dependent.contains(&name.to_string()),
            !ok,
            "{name}"
        );
    }
    // The size exponents of the strengths, against the fresh-seed means at N.
    let x = c.size_exponent.unwrap();
    for (k, x) in [(2, x.tensile_strength), (3, x.compressive_strength)] {
        let r = c_pred[k].value.mean / f_pred[k].value.mean;
        assert!((x - r.ln() / 2f64.ln()).abs() < 1e-12, "{k}: {x}");
    }
    // The tensile modulus changes by less than 5 % (the paper's Fig. 4), from N = 800 on.
    let et_change = c_pred[0].change;
    if n >= 800 {
        assert!(et_change.abs() < 0.05, "E_t at 2N: {c:?}");
    }
    if !card.size_dependent.is_empty() {
        assert!(card.notes.iter().any(|n| n.contains("Size effect")));
    }
    // Fresh seeds at the fitted N, by the bar: what fails is the fitted packings' luck,
    // listed in seed_dependent and explained, with the CV of σc.
    assert_eq!(f.factor, 1);
    assert!(f.n.abs_diff(n) <= 10, "{f:?}");
    assert_eq!(f.seeds, c.seeds);
    for (k, name) in fit::objective::TARGET_NAMES.iter().enumerate() {
        let m2 = f_pred[k].value.mean;
        assert_ne!(m2, p[k].0, "{name}: fresh seeds must give other packings");
        let ok = (m2 / p[k].0 - 1.0).abs() <= fit::CHECK_TOLERANCE;
        assert_eq!(f.holds.to_array()[k], ok, "{name}");
        assert_eq!(
            card.seed_dependent.contains(&name.to_string()),
            !ok,
            "{name}"
        );
    }
    let cv = f.cv.unwrap().compressive_strength;
    assert!((cv - f_pred[3].value.cv()).abs() < 1e-12);
    assert_eq!(
        card.seed_dependent
            .contains(&"compressive_strength_cv".to_string()),
        cv > fit::CHECK_MAX_CV
    );
    assert!(
        card.notes
            .iter()
            .any(|n| n.contains("Fresh-seed check passed") || n.contains("Seed scatter"))
    );
}

/// `b`'s modulus and strength are `factor` × `a`'s (E to 1e-6, strength to 1e-3) at the
/// same peak strain (to 1e-12). The two runs take the same path in exact arithmetic; at
/// the default force tolerance their relaxations can stop at states that differ below
/// it (the sliding platens add soft modes: measured 0.2 % in a stress, relaxed Θ = 0.98,
/// N = 300, seed 1, tension), so the homogeneity test relaxes to 10⁻⁷.
fn assert_scaled(
    a: &dem_fit::loading::CurveSummary,
    b: &dem_fit::loading::CurveSummary,
    factor: f64,
    kind: TestKind,
) {
    let rel = |x: f64, y: f64| (y / (factor * x) - 1.0).abs();
    assert!(
        rel(a.youngs_modulus_pa, b.youngs_modulus_pa) < 1e-6,
        "{kind:?} E"
    );
    assert!(
        rel(a.strength_pa, b.strength_pa) < 1e-3,
        "{kind:?} strength: {} vs {} / {factor} (peak strains {}, {})",
        a.strength_pa,
        b.strength_pa,
        a.strain_at_peak,
        b.strain_at_peak
    );
    assert!(
        (a.strain_at_peak - b.strain_at_peak).abs() < 1e-12,
        "{kind:?} peak strain"
    );
}

/// A card of the shape Θ 0.98 (relaxed), α/β 3, β 350 GPa, for the scaling tests.
fn shape_card() -> MaterialCard {
    MaterialCard {
        schema: "dem-fit/card/1".into(),
        material: "t".into(),
        dim: 2,
        alpha_pa: 3.0 * 350e9,
        beta_pa: 350e9,
        gamma: 0.9,
        model: None,
        packing: dem_fit::card::CardPacking {
            protocol: "relaxed".into(),
            theta: 0.98,
            d_min: None,
            radius_ratio: None,
            width: None,
        },
        density_kg_m3: 3210.0,
        targets: None,
        predicted: None,
        relative_error: None,
        out_of_reach: vec![],
        size_dependent: vec![],
        seed_dependent: vec![],
        check: None,
        fit: None,
        notes: vec![],
        version: String::new(),
    }
}

#[test]
fn homogeneity_scaling_alpha_and_beta_scales_every_stress() {
    // The closed-form β of the fit rests on this: the same shape at 3× (α, β) gives 3×
    // the moduli and strengths at the same strains.
    let card = shape_card();
    let mut big = card.clone();
    big.alpha_pa *= 3.0;
    big.beta_pa *= 3.0;
    for kind in [TestKind::Tension, TestKind::Compression] {
        // A tight tolerance: both runs then stop at the same state to round-off.
        let tight = |c: &MaterialCard| {
            let mut o = curve_options(c, kind, 300, 1, 1);
            o.load.f_tol_rel = 1e-7;
            o
        };
        let a = run_all::<2>(&tight(&card)).unwrap();
        let b = run_all::<2>(&tight(&big)).unwrap();
        assert_scaled(&a[0].summary, &b[0].summary, 3.0, kind);
    }
}

#[test]
fn the_model_is_scale_free_a_twice_larger_sample_of_the_same_n_behaves_the_same() {
    // Why the size check's "4 N in the same sample" is a specimen-size effect: with α and
    // β in Pa, only the particles per specimen matter, not R0 in metres.
    let card = shape_card();
    for kind in [TestKind::Tension, TestKind::Compression] {
        let small = curve_options(&card, kind, 300, 1, 1);
        let mut large = small.clone();
        large.size = small.size.iter().map(|s| 2.0 * s).collect();
        let a = run_all::<2>(&small).unwrap()[0].summary;
        let b = run_all::<2>(&large).unwrap()[0].summary;
        assert_scaled(&a, &b, 1.0, kind);
    }
}

#[test]
fn a_failed_fit_leaves_an_existing_card_untouched() {
    let out = tmp("keep");
    std::fs::create_dir_all(&out).unwrap();
    let card = out.join("sic.json");
    std::fs::write(&card, "{\"old\": true}\n").unwrap();
    // Three particles cannot make a rigid sample: the fit fails before writing a card.
    let e = fit::run(&options(out.clone(), 3)).unwrap_err().to_string();
    assert!(!e.is_empty());
    assert_eq!(std::fs::read_to_string(&card).unwrap(), "{\"old\": true}\n");
    let stray: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .filter(|f| f.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(stray.is_empty(), "temporary files left: {stray:?}");
}

#[test]
fn the_default_action_and_fit_subcommand_write_the_same_card() {
    let a = tmp("cli-a");
    let b = tmp("cli-b");
    // Cheap tests: the targets of a charted point of low Θ (`common::LIGHT_2D`).
    let mats = tmp("cli-materials");
    common::write_light(&mats, common::LIGHT_2D.0, common::LIGHT_2D.1);
    // With Θ in the simplex (the default keeps the chart's Θ, as the other 2D tests do).
    let common = [
        "--materials",
        mats.to_str().unwrap(),
        "--free-theta",
        "--n",
        "150",
        "--realizations",
        "1",
        "--max-iters",
        "1",
        "--accuracy",
        "quick",
    ];
    let run = |args: Vec<&str>| {
        let o = Command::new(env!("CARGO_BIN_EXE_dem-fit"))
            .args(args)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let mut args = vec![
        "--material",
        "light",
        "--model",
        "paper",
        "--out",
        a.to_str().unwrap(),
    ];
    args.extend(common);
    let stdout = run(args);
    assert!(stdout.contains("compressive strength"), "{stdout}");
    let mut args = vec![
        "fit",
        "--material",
        "light",
        "--model",
        "paper",
        "--out",
        b.to_str().unwrap(),
        "--threads",
        "1",
    ];
    args.extend(common);
    run(args);
    let ca = MaterialCard::read(&a.join("light.json")).unwrap();
    let cb = MaterialCard::read(&b.join("light.json")).unwrap();
    // Same seeds, same card, for any thread count (only the timing differs).
    assert_eq!(ca.alpha_pa, cb.alpha_pa);
    assert_eq!(ca.beta_pa, cb.beta_pa);
    assert_eq!(ca.gamma, cb.gamma);
    assert_eq!(ca.predicted, cb.predicted);
    // With an iteration, the history has the optimiser's initial simplex.
    let h = std::fs::read_to_string(a.join("light-history.csv")).unwrap();
    assert!(h.lines().any(|l| l.starts_with("simplex,")), "{h}");
}

#[test]
fn a_3d_fit_starts_from_the_bundled_3d_chart() {
    let out = tmp("sic3d-chart");
    // At N = 300 the dense charted packings (Θ up to 3) leave no free part between the
    // platens of a 10 mm cube: a clear error, not a panic inside the optimiser.
    let mut o = options(out.clone(), 300);
    o.dim = 3;
    o.protocol = dem_fit::fit::default_protocol(3);
    o.realizations = Some(1);
    let e = fit::run(&o).unwrap_err().to_string();
    assert!(e.contains("platen") && e.contains("more particles"), "{e}");
    // A material whose ratios are those of the 3D chart's least dense point (Θ = 2,
    // α/β = 10), so that the fit runs on the cheapest charted packing.
    let mut o = options(out.clone(), 300);
    o.material = light(4.887e-3, 2.877e-2);
    o.dim = 3;
    o.protocol = dem_fit::fit::default_protocol(3);
    o.realizations = Some(1);
    let r = fit::run(&o).unwrap();
    assert_eq!(r.card.dim, 3);
    assert_eq!(r.card.packing.theta, 2.0);
    let h = std::fs::read_to_string(out.join("light-history.csv")).unwrap();
    assert_eq!(h.lines().filter(|l| l.starts_with("chart,")).count(), 1);
    assert_eq!(h.lines().filter(|l| l.starts_with("grid,")).count(), 0);
    // The chart's Θ is kept, and it is one of the charted values of the 3D chart.
    let (text, name) = fit::chart::bundled(3, o.protocol).unwrap();
    let pts = fit::chart::parse(text, name).unwrap();
    let card = MaterialCard::read(&out.join("light.json")).unwrap();
    assert_eq!(card.dim, 3);
    let (tmin, tmax) = pts.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.theta), b.max(p.theta))
    });
    assert!(
        card.packing.theta >= tmin && card.packing.theta <= tmax,
        "{}",
        card.packing.theta
    );
    for (name, (p, _)) in fit::objective::TARGET_NAMES.iter().zip(preds(&r.card)) {
        assert!(p.is_finite() && p > 0.0, "{name}");
    }
}

#[test]
fn a_3d_fit_without_a_chart_runs_its_simulated_start_grid_and_writes_a_3d_card() {
    let out = tmp("sic3d");
    let mut o = options(out.clone(), 300);
    o.dim = 3;
    o.protocol = Protocol::Relaxed;
    o.realizations = Some(1);
    let r = fit::run(&o).unwrap();
    assert_eq!(r.card.dim, 3);
    let h = std::fs::read_to_string(out.join("sic-history.csv")).unwrap();
    assert_eq!(h.lines().filter(|l| l.starts_with("grid,")).count(), 9);
    for (name, (p, _)) in fit::objective::TARGET_NAMES.iter().zip(preds(&r.card)) {
        assert!(p.is_finite() && p > 0.0, "{name}");
    }
    // A 3D card is read back as 3D and its packing Θ lies in the 3D search bounds.
    let card = MaterialCard::read(&out.join("sic.json")).unwrap();
    let [lo, hi] = fit::grid_3d_bounds(o.protocol);
    assert!(card.packing.theta >= lo && card.packing.theta <= hi);
}

/// A fit of the model options: λ and κ kept, ε_t and γ moved from the start
/// the measured slopes give, on the bidisperse packing at Θ = 1.2 and α/β = 4; one
/// modulus, brittle tension, and a card that reproduces with `curve --card`.
#[test]
fn a_fit_of_the_model_options_moves_the_bond_strain_and_gamma_and_its_card_reproduces() {
    let out = tmp("sic-options");
    let n = 400;
    let mut o = options(out.clone(), n);
    o.model = ModelOptions::EXTENDED;
    o.weights = Weights([1.0; 4]);
    o.realizations = Some(1);
    o.max_iters = Some(2);
    let r = fit::run(&o).unwrap();
    let card = MaterialCard::read(&out.join("sic.json")).unwrap();
    assert_eq!(card, r.card);
    let m = card.model_options().unwrap();
    assert_eq!(m.repulsion_onset, 0.97);
    assert_eq!(m.angle_stiffness, 0.1);
    let eps = m.tensile_strain().expect("a bond strain");
    assert_eq!(card.packing.theta, fit::OPTIONS_THETA);
    assert!((card.alpha_pa / card.beta_pa / fit::OPTIONS_ALPHA_OVER_BETA - 1.0).abs() < 1e-12);
    let fr = card.fit.as_ref().unwrap();
    assert_eq!(
        fr.free.as_deref(),
        Some(&["gamma".to_string(), "tensile_strain".to_string()][..])
    );
    // The start: ε_t = (σt/E)/0.70 and 1 − γ = (σc/E)/0.73.
    let p = &o.material.properties;
    let e = p.youngs_modulus.value;
    let start = fr.start;
    let start_eps = start.tensile_strain.unwrap();
    let start_gamma = start.gamma;
    assert!(
        (start_eps / (p.tensile_strength.value / e / fit::OPTIONS_STRAIN_SLOPE) - 1.0).abs()
            < 1e-12
    );
    assert!(
        ((1.0 - start_gamma) / (p.compressive_strength.value / e / fit::OPTIONS_GAMMA_SLOPE) - 1.0)
            .abs()
            < 1e-9
    );
    // The secant search moved ε_t and γ from the start: its rows carry the start and at
    // least one step, and the card's values are those of the history's last row. Where
    // it stopped short of its tolerance, Nelder-Mead went on from its best point.
    let h = std::fs::read_to_string(out.join("sic-history.csv")).unwrap();
    let t = common::Table::parse(&h);
    let (ce, cg) = (t.col("tensile_strain"), t.col("gamma"));
    let rows = &t.rows;
    assert!(rows.iter().all(|r| r[ce].parse::<f64>().is_ok()), "{h}");
    assert_eq!(rows[0][0], "secant", "{h}");
    let last = rows.last().unwrap();
    assert_eq!(last[0], "verify");
    assert_eq!(last[ce].parse::<f64>().unwrap(), eps);
    assert_eq!(last[cg].parse::<f64>().unwrap(), card.gamma);
    assert!(fr.evaluations >= 2, "{fr:?}");
    let before_verify = &rows[rows.len() - 2][0];
    if before_verify == "secant" {
        // Converged: every target within the secant's 0.5 % on the fitted packings, at
        // the reference β the search ran at (the verification's rerun at the card's β
        // follows another avalanche path in compression at this N and may differ by
        // about 1 %).
        let last = &rows[rows.len() - 2];
        let errs = [
            "youngs_modulus_tension",
            "youngs_modulus_compression",
            "tensile_strength",
            "compressive_strength",
        ]
        .map(|k| last[t.col(&format!("err_{k}"))].parse::<f64>().unwrap());
        assert!(errs.iter().all(|e| e.abs() <= 0.005), "{errs:?}\n{h}");
    } else {
        assert!(rows.iter().any(|r| r[0] == "simplex"), "{h}");
    }
    // One modulus at small strain, and brittle tension (σt/E of a ceramic's order).
    let (et, _) = preds(&card)[0];
    let (ec, _) = preds(&card)[1];
    assert!((et / ec - 1.0).abs() < 1e-3, "E_t {et}, E_c {ec}");
    assert_eq!(fr.tension_peaks_reached, Some(1));
    assert!(fr.tension_strain_at_peak.unwrap() < 0.005, "{fr:?}");
    let (st, _) = preds(&card)[2];
    assert!(st / et < 3.0 * eps, "σt/E {} against ε_t {eps}", st / et);
    // Reproducible with the card's own tests (`curve --card`).
    let [tension_e, tension_s] = predict(&card, TestKind::Tension, n, 1, 1);
    let [comp_e, comp_s] = predict(&card, TestKind::Compression, n, 1, 1);
    assert_eq!(tension_e.0, et);
    assert_eq!(tension_s.0, st);
    assert_eq!(comp_e.0, ec);
    assert_eq!(comp_s.0, preds(&card)[3].0);
    assert!(
        card.notes
            .iter()
            .any(|n| n.contains("Model options beyond the paper"))
    );
}

/// `fit_poisson`: κ is fitted to the target Poisson's ratio before the strengths. SiC's
/// 0.161 lies below the 0.235 of κ = 0.1, so κ rises; the card's own tension tests (the
/// same packings) give the target ν to the stage's tolerance, and `fit.free` and the
/// notes say that κ was fitted. The checks (fresh seeds at N, and 2 N) record ν, and the
/// fitted ν holds on fresh packings: within 10 % of the target in both tests. A target
/// out of reach ends at the nearest κ, flagged.
#[test]
fn a_fit_of_the_extended_model_fits_the_angle_stiffness_to_poissons_ratio() {
    let out = tmp("sic-poisson");
    let mut o = options(out.clone(), 300);
    o.model = ModelOptions::EXTENDED;
    o.weights = Weights([1.0; 4]);
    o.fit_poisson = true;
    o.check_factor = Some(2);
    let r = fit::run(&o).unwrap();
    let card = r.card;
    let target = o.material.properties.poissons_ratio.value;
    let size = card.check.as_ref().unwrap();
    // The extended model's size check runs ⌈8/√2⌉ = 6 compression tests at 2 N, and
    // the fresh-seed check all 8.
    assert_eq!(size.compression_realizations, Some(6));
    assert_eq!(
        size.fresh_seeds
            .as_deref()
            .unwrap()
            .compression_realizations,
        None
    );
    for c in [size, size.fresh_seeds.as_deref().unwrap()] {
        let nu = c.poissons_ratio.unwrap();
        for mean in [nu.tension, nu.compression] {
            assert!(
                (mean / target - 1.0).abs() < 0.1,
                "ν = {mean} at N = {}",
                c.n
            );
        }
        assert!(nu.holds, "{nu:?}");
        assert!(nu.tension_std > 0.0 && nu.tension_std < 0.05, "{nu:?}");
    }
    o.check_factor = Some(0);
    let kappa = card.model_options().unwrap().angle_stiffness;
    assert!(
        kappa > 0.12 && kappa < fit::poisson::KAPPA_MAX,
        "κ = {kappa}"
    );
    let nu = card
        .predicted
        .as_ref()
        .unwrap()
        .poissons_ratio_tension
        .unwrap()
        .mean;
    assert!(
        (nu / target - 1.0).abs() <= 1.5 * fit::poisson::NU_REL_TOLERANCE,
        "ν = {nu} against {target}"
    );
    let fr = card.fit.as_ref().unwrap();
    assert_eq!(fr.free.as_ref().unwrap()[0], "angle_stiffness");
    assert!(
        card.notes
            .iter()
            .any(|n| n.contains("was fitted to the target Poisson"))
    );
    // ν = 0.45 needs a negative κ: the nearest end, κ = 0, flagged in the notes.
    let out2 = tmp("high-poisson");
    let mut m = o.material.clone();
    m.properties.poissons_ratio.value = 0.45;
    m.properties.poissons_ratio.range = [0.45, 0.45];
    let o2 = FitOptions {
        material: m,
        out: out2,
        ..o
    };
    let card = fit::run(&o2).unwrap().card;
    assert_eq!(card.model_options().unwrap().angle_stiffness, 0.0);
    assert!(
        card.notes
            .iter()
            .any(|n| n.contains("is out of reach of κ")),
        "{:?}",
        card.notes
    );
}

/// A 3D fit of options starts from the slopes measured in 3D (σt/E ≈ 0.84 ε_t,
/// σc/E ≈ 0.76 (1 − γ)), here without angle springs (the Al 6061 card of the extended
/// debris cloud), and its card is 3D with one modulus.
#[test]
fn a_3d_fit_of_options_starts_from_the_3d_slopes() {
    let out = tmp("al-options-3d");
    let mut o = options(out.clone(), 400);
    o.material = MaterialTargets::load("al6061", &default_dir()).unwrap();
    o.dim = 3;
    o.protocol = dem_fit::fit::default_protocol(3);
    o.model = ModelOptions {
        angle_stiffness: 0.0,
        ..ModelOptions::EXTENDED
    };
    o.weights = Weights([1.0; 4]);
    o.realizations = Some(1);
    let r = fit::run(&o).unwrap();
    let card = &r.card;
    assert_eq!(card.dim, 3);
    assert_eq!(fit::options_slopes(3), (0.84, 0.76));
    let p = &o.material.properties;
    let e = p.youngs_modulus.value;
    let start = card.fit.as_ref().unwrap().start;
    let eps = start.tensile_strain.unwrap();
    let gamma = start.gamma;
    assert!((eps / (p.tensile_strength.value / e / 0.84) - 1.0).abs() < 1e-12);
    assert!(((1.0 - gamma) / (p.compressive_strength.value / e / 0.76) - 1.0).abs() < 1e-9);
    let (et, _) = preds(card)[0];
    let (ec, _) = preds(card)[1];
    assert!((et / ec - 1.0).abs() < 1e-3, "E_t {et}, E_c {ec}");
    // The start alone lands within 15 % of σt: the 3D slope is the right one (the 2D
    // slope, 0.70, would put it 20 % high).
    let (st, _) = preds(card)[2];
    assert!(
        (st / p.tensile_strength.value - 1.0).abs() < 0.15,
        "σt {st} against {}",
        p.tensile_strength.value
    );
}

#[test]
fn a_fit_of_options_needs_a_bond_strain_and_the_bidisperse_packing() {
    let out = tmp("sic-options-bad");
    let mut o = options(out.clone(), 300);
    o.model = ModelOptions {
        repulsion_onset: 0.97,
        ..ModelOptions::PAPER
    };
    let e = fit::run(&o).unwrap_err().to_string();
    assert!(e.contains("--model") && e.contains("bond strain"), "{e}");
    o.model = ModelOptions::EXTENDED;
    o.protocol = Protocol::Relaxed;
    let e = fit::run(&o).unwrap_err().to_string();
    assert!(e.contains("--packing") && e.contains("bidisperse"), "{e}");
    o.protocol = dem_fit::fit::default_protocol(2);
    o.model.angle_stiffness = -1.0;
    let e = fit::run(&o).unwrap_err().to_string();
    assert!(e.contains("--angle-stiffness"), "{e}");
    assert!(!out.join("sic.json").exists());
}

/// The committed cards of the extended model (the 2D ceramics' default cards in `fits/`,
/// and the 3D Al 6061 of `fits/extended/`) reproduce: their own tension tests on the
/// fit's seeds give exactly the card's E_t and σt (the compression tests, 5 × dearer, are
/// covered by the fit test above), they carry the model, and the ceramics' κ was fitted
/// to their Poisson's ratio, which their checks confirm on fresh packings and at 4 N.
#[test]
fn the_committed_extended_cards_reproduce_their_tension_predictions() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = root.join("fits");
    for m in ["sic", "al2o3", "alon"] {
        let card = MaterialCard::read(&dir.join(format!("{m}.json"))).unwrap();
        let o = card.model_options().unwrap();
        assert_eq!(o.repulsion_onset, 0.97, "{m}");
        assert!(o.tensile_strain().is_some(), "{m}");
        // κ was fitted to the material's Poisson's ratio, and ν holds on the fitted, the
        // fresh and the 4 N packings.
        let fr = card.fit.as_ref().unwrap();
        assert_eq!(fr.free.as_ref().unwrap()[0], "angle_stiffness", "{m}");
        let target = card.targets.as_ref().unwrap().poissons_ratio;
        let nu = card.predicted.unwrap().poissons_ratio_tension.unwrap().mean;
        assert!(
            (nu / target - 1.0).abs() < 0.015,
            "{m}: ν {nu}, target {target}"
        );
        let size = card.check.as_ref().unwrap();
        // The size check at 4 N ran ⌈8/√4⌉ = 4 compression tests, the fresh-seed one 8.
        assert_eq!(size.compression_realizations, Some(4), "{m}");
        for c in [size, size.fresh_seeds.as_deref().unwrap()] {
            let p = c.poissons_ratio.unwrap();
            assert!(p.holds, "{m}: {p:?}");
            assert!((p.tension / target - 1.0).abs() < 0.05, "{m}: {p:?}");
        }
        let n = card.fit.as_ref().unwrap().n_requested;
        let k = card.fit.as_ref().unwrap().realizations;
        let [e, s] = predict(&card, TestKind::Tension, n, 1, k);
        assert_eq!(e.0, preds(&card)[0].0, "{m}");
        assert_eq!(s.0, preds(&card)[2].0, "{m}");
        // One modulus: the compression modulus the card predicts is the same.
        let ec = preds(&card)[1].0;
        assert!((e.0 / ec - 1.0).abs() < 1e-5, "{m}: E_t {} E_c {ec}", e.0);
        assert!(card.out_of_reach.is_empty(), "{m}: {:?}", card.out_of_reach);
    }
    // The 3D Al 6061 card of the extended debris cloud: no angle springs, one modulus.
    let card = MaterialCard::read(&root.join("fits/extended/al6061.json")).unwrap();
    assert_eq!(card.dim, 3);
    let o = card.model_options().unwrap();
    assert_eq!((o.repulsion_onset, o.angle_stiffness), (0.97, 0.0));
    let n = card.fit.as_ref().unwrap().n_requested;
    let k = card.fit.as_ref().unwrap().realizations;
    let [e, s] = predict(&card, TestKind::Tension, n, 1, k);
    assert_eq!(e.0, preds(&card)[0].0);
    assert_eq!(s.0, preds(&card)[2].0);
    assert!(card.out_of_reach.is_empty(), "{:?}", card.out_of_reach);
}

const SHAPE: fit::ShapeParams = fit::ShapeParams {
    theta: 0.9,
    alpha_over_beta: 1.0,
    gamma: 0.9,
    tensile_strain: None,
};

/// A fit names the readings of its tests that no isotropic elastic solid gives (the
/// card's notes use it), with the seed of each: on the loose relaxed packing of seed 127
/// (N = 625, Θ = 0.9), the gauge modulus is negative in tension.
#[test]
fn an_evaluation_names_its_flagged_readings() {
    use dem_fit::loading::LoadSpec;
    let o = |kind| CurveOptions {
        n: 625,
        packing: PackingSpec {
            theta: 0.9,
            protocol: Protocol::Relaxed,
            seed: 127,
        },
        size: vec![0.01],
        alpha: 20.0,
        beta: 350.0,
        gamma: 0.9,
        density: 3210.0,
        model: ModelOptions::PAPER,
        load: LoadSpec {
            max_strain: 2e-4,
            ..LoadSpec::new(kind)
        },
        realizations: 1,
        out: PathBuf::new(),
        progress: false,
        stop: dem_fit::stop::StopFlag::new(),
    };
    let t = run_all::<2>(&o(TestKind::Tension)).unwrap().remove(0);
    let c = run_all::<2>(&o(TestKind::Compression)).unwrap().remove(0);
    let ev = fit::Evaluation {
        shape: SHAPE,
        beta: 350.0,
        tension: vec![t.curve],
        compression: vec![c.curve],
    };
    let f = ev.flagged(127, 2);
    assert!(
        f.iter()
            .any(|s| s.starts_with("tension at N = 625, seed 127: youngs_modulus_pa = -")),
        "{f:?}"
    );
    // The committed SiC card's packing is flagged on none.
    let card = MaterialCard::read(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fits/sic.json"))
        .unwrap();
    let run = |kind| {
        let mut o = curve_options(&card, kind, 300, 1, 2);
        o.load.max_strain = 2e-4;
        run_all::<2>(&o).unwrap()
    };
    let (t, c) = (run(TestKind::Tension), run(TestKind::Compression));
    let ev = fit::Evaluation {
        shape: SHAPE,
        beta: card.beta_pa,
        tension: t.into_iter().map(|a| a.curve).collect(),
        compression: c.into_iter().map(|b| b.curve).collect(),
    };
    assert_eq!(ev.flagged(1, 2), Vec::<String>::new());
}
