//! `dem-fit study`: measured trade-offs.
//!
//! `accuracy`: what accuracy costs in time. Each knob of a quasi-static test (strain
//! increment, FIRE force tolerance, N, realisations) is varied alone around the
//! defaults; E (tension), σt and σc are measured with the wall time, and their error is
//! taken against the knob's finest setting. The same packing seeds are used for every
//! setting of a knob (common random numbers), so that the errors measure the knob and not
//! the seed scatter (except for N and the number of realisations, which change the
//! packings by definition).

use super::curve::{CurveOptions, mean_std, run_one};
use crate::error::Result;
use crate::io::write_atomic;
use crate::loading::{LoadSpec, TestKind};
use crate::model::ModelOptions;
use crate::packing::{PackingSpec, Protocol};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// One row of the accuracy table.
#[derive(Clone, Debug)]
pub struct AccuracyRow {
    /// Knob name.
    pub knob: &'static str,
    /// Knob value.
    pub value: f64,
    /// Wall time of one tension plus one compression test per realisation, summed (s).
    pub seconds: f64,
    /// Tensile modulus (Pa), mean over realisations.
    pub e_t: f64,
    /// Tensile strength (Pa).
    pub sigma_t: f64,
    /// Compressive strength (Pa).
    pub sigma_c: f64,
    /// Relative errors against the knob's finest setting.
    pub err: [f64; 3],
}

/// (setting index, test, seconds, E, strength) of one run.
type TaskResult = (usize, TestKind, f64, f64, f64);

/// The knobs and their settings; the last value of each is the finest (the reference).
pub fn knobs(quick: bool) -> Vec<(&'static str, Vec<f64>)> {
    if quick {
        vec![
            ("strain_increment", vec![1e-3, 4e-4, 2e-4]),
            ("f_tol_rel", vec![1e-3, 1e-4]),
            ("n", vec![400.0, 800.0]),
            ("realizations", vec![1.0, 2.0]),
        ]
    } else {
        vec![
            ("strain_increment", vec![1e-3, 5e-4, 2e-4, 1e-4]),
            ("f_tol_rel", vec![1e-3, 3e-4, 2e-4, 1e-4, 3e-5, 1e-5]),
            ("n", vec![625.0, 1250.0, 2500.0, 5000.0]),
            ("realizations", vec![1.0, 2.0, 4.0]),
        ]
    }
}

/// The studies' reference sample with `n` particles: the `dem-fit curve` defaults (2D
/// relaxed Θ = 0.9, a 10 mm square, α = 20 GPa, β = 350 GPa, γ = 0.9, ρ = 3210 kg/m³,
/// the default tension test, one realisation from seed 1).
pub fn reference_sample(n: usize) -> CurveOptions {
    CurveOptions {
        n,
        packing: PackingSpec {
            theta: 0.9,
            protocol: Protocol::Relaxed,
            seed: 1,
        },
        size: vec![0.01],
        alpha: crate::model::REFERENCE_ALPHA_PA,
        beta: crate::model::REFERENCE_BETA_PA,
        gamma: crate::model::REFERENCE_GAMMA,
        density: crate::model::REFERENCE_DENSITY_KG_M3,
        model: crate::model::ModelOptions::PAPER,
        load: LoadSpec::new(TestKind::Tension),
        realizations: 1,
        out: ".".into(),
        progress: false,
    }
}

/// Runs the study (2D, relaxed Θ = 0.9, α = 20 GPa, β = 350 GPa, γ = 0.9) with `seeds`
/// packings per setting (the realisations knob uses that many times its value).
pub fn accuracy(quick: bool, seeds: usize) -> Result<Vec<AccuracyRow>> {
    let default_n = if quick { 800 } else { 2500 };
    let mut jobs: Vec<(usize, usize, CurveOptions, usize)> = Vec::new();
    let settings = knobs(quick);
    for (ki, (knob, values)) in settings.iter().enumerate() {
        for (vi, &v) in values.iter().enumerate() {
            let mut o = reference_sample(default_n);
            let mut k = seeds;
            match *knob {
                "strain_increment" => o.load.strain_increment = v,
                "f_tol_rel" => o.load.f_tol_rel = v,
                "n" => o.n = v as usize,
                _ => k = seeds * v as usize,
            }
            let _ = vi;
            jobs.push((ki, vi, o, k));
        }
    }
    // (setting, seed, test) triples, run in parallel.
    let mut tasks = Vec::new();
    for (j, (_, _, _, k)) in jobs.iter().enumerate() {
        for s in 0..*k {
            for kind in [TestKind::Tension, TestKind::Compression] {
                tasks.push((j, s as u64, kind));
            }
        }
    }
    let results: Vec<Result<TaskResult>> = tasks
        .par_iter()
        .map(|&(j, s, kind)| {
            let mut o = jobs[j].2.clone();
            o.load = LoadSpec {
                kind,
                max_strain: LoadSpec::new(kind).max_strain,
                ..o.load
            };
            let r = run_one::<2>(&o, 1 + s)?;
            Ok((
                j,
                kind,
                r.seconds,
                r.summary.youngs_modulus_pa,
                r.summary.strength_pa,
            ))
        })
        .collect();
    let results: Vec<(usize, TestKind, f64, f64, f64)> =
        results.into_iter().collect::<Result<_>>()?;
    let mut rows = Vec::new();
    for (j, (ki, vi, _, _)) in jobs.iter().enumerate() {
        let of = |kind: TestKind| results.iter().filter(move |r| r.0 == j && r.1 == kind);
        let seconds: f64 = results.iter().filter(|r| r.0 == j).map(|r| r.2).sum();
        let e_t = mean_std(&of(TestKind::Tension).map(|r| r.3).collect::<Vec<_>>()).0;
        let sigma_t = mean_std(&of(TestKind::Tension).map(|r| r.4).collect::<Vec<_>>()).0;
        let sigma_c = mean_std(&of(TestKind::Compression).map(|r| r.4).collect::<Vec<_>>()).0;
        rows.push(AccuracyRow {
            knob: settings[*ki].0,
            value: settings[*ki].1[*vi],
            seconds,
            e_t,
            sigma_t,
            sigma_c,
            err: [0.0; 3],
        });
    }
    // Errors against the finest setting of each knob (its last row).
    for (knob, _) in &settings {
        let idx: Vec<usize> = rows
            .iter()
            .enumerate()
            .filter(|(_, r)| r.knob == *knob)
            .map(|(i, _)| i)
            .collect();
        let reference = rows[*idx.last().unwrap()].clone();
        for i in idx {
            let r = &mut rows[i];
            r.err = [
                (r.e_t - reference.e_t).abs() / reference.e_t,
                (r.sigma_t - reference.sigma_t).abs() / reference.sigma_t,
                (r.sigma_c - reference.sigma_c).abs() / reference.sigma_c,
            ];
        }
    }
    Ok(rows)
}

/// Writes DIR/accuracy.csv and DIR/accuracy.svg (error against seconds).
pub fn write_accuracy(dir: &Path, rows: &[AccuracyRow]) -> Result<()> {
    let mut csv = String::from(
        "knob,value,seconds,youngs_modulus_tension_pa,tensile_strength_pa,compressive_strength_pa,err_youngs_modulus,err_tensile_strength,err_compressive_strength\n",
    );
    for r in rows {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{}",
            r.knob, r.value, r.seconds, r.e_t, r.sigma_t, r.sigma_c, r.err[0], r.err[1], r.err[2]
        );
    }
    write_atomic(&dir.join("accuracy.csv"), csv.as_bytes())?;
    let series: Vec<(String, Vec<(f64, f64)>)> = {
        let mut knobs: Vec<&str> = rows.iter().map(|r| r.knob).collect();
        knobs.dedup();
        knobs
            .iter()
            .map(|k| {
                // The reference settings (zero error by definition) are left out.
                let pts = rows
                    .iter()
                    .filter(|r| r.knob == *k && r.err.iter().any(|&e| e > 0.0))
                    .map(|r| {
                        (
                            r.seconds,
                            r.err.iter().copied().fold(0.0, f64::max).max(1e-4),
                        )
                    })
                    .collect();
                (k.to_string(), pts)
            })
            .collect()
    };
    crate::plot::pareto_svg(
        &dir.join("accuracy.svg"),
        "What accuracy costs: worst relative error of E, σt, σc against wall time",
        "wall time of the setting (s, summed over its runs)",
        &series,
    )
}

/// One N of Fig. 4b.
#[derive(Clone, Debug)]
pub struct Fig4Row {
    /// Number of particles.
    pub n: usize,
    /// The mean curve: (strain, mean stress in Pa).
    pub curve: Vec<(f64, f64)>,
    /// Mean and standard deviation over the seeds of the specimen's initial modulus
    /// (platen stress over strain, Pa).
    pub e: f64,
    /// See `e`.
    pub e_std: f64,
    /// Mean and standard deviation of the interior (bulk) modulus: virial stress over
    /// strain in the central window, away from the free faces and the platens (Pa).
    pub e_bulk: f64,
    /// See `e_bulk`.
    pub e_bulk_std: f64,
    /// Realisations in the moduli (rigid packings of seeds 1…max(curve seeds, moduli
    /// seeds)).
    pub seeds: usize,
    /// Realisations in the mean curve (rigid packings of the curve seeds).
    pub curve_seeds: usize,
    /// Seeds skipped because their packing was not rigid (a small sample at Θ = 0.9
    /// sometimes is not).
    pub skipped: usize,
}

/// The paper's Fig. 4b: tension curves averaged over `seeds` packings for each N (2D,
/// relaxed Θ = 0.9, α = 20 GPa, β = 350 GPa, γ = 0.9). Returns, per N, the mean curve
/// (strain, mean stress over the realisations that reached that strain) and the mean and
/// standard deviation of the initial modulus over seeds 1…max(`seeds`, `moduli_seeds`):
/// the seeds beyond the curves' run the elastic probe only, which costs little more than
/// making the packing (at N = 625 one realisation's modulus scatters by about ±25 %, so the
/// mean of 16 seeds is known to ±6 % only).
pub fn fig4(
    base: &CurveOptions,
    ns: &[usize],
    seeds: usize,
    moduli_seeds: usize,
) -> Result<Vec<Fig4Row>> {
    let all = seeds.max(moduli_seeds) as u64;
    let tasks: Vec<(usize, u64)> = ns
        .iter()
        .flat_map(|&n| (1..=all).map(move |s| (n, s)))
        .collect();
    let runs: Vec<Result<Option<(usize, super::curve::Realization)>>> = tasks
        .par_iter()
        .map(|&(n, s)| {
            let mut o = base.clone();
            o.n = n;
            o.load.max_strain = if s <= seeds as u64 {
                0.02
            } else {
                1e-12 // the elastic probe only
            };
            // The figure shows the softening tail: follow it to 30 % of the peak, not
            // just to the default 60 %.
            o.load.stop_fraction = 0.3;
            match run_one::<2>(&o, s) {
                Ok(r) => Ok(Some((n, r))),
                Err(crate::error::DemError::NotRigid { .. }) => Ok(None),
                Err(e) => Err(e),
            }
        })
        .collect();
    let runs: Vec<Option<(usize, super::curve::Realization)>> =
        runs.into_iter().collect::<Result<_>>()?;
    let failed: Vec<usize> = tasks
        .iter()
        .zip(&runs)
        .filter(|(_, r)| r.is_none())
        .map(|(t, _)| t.0)
        .collect();
    let skipped = |n: usize| failed.iter().filter(|&&m| m == n).count();
    let runs: Vec<(usize, u64, super::curve::Realization)> = tasks
        .iter()
        .zip(runs)
        .filter_map(|(t, r)| r.map(|(n, r)| (n, t.1, r)))
        .collect();
    let mut out = Vec::new();
    for &n in ns {
        // Every rigid seed for the moduli, the curve seeds for the mean curve.
        let rs: Vec<&super::curve::Realization> =
            runs.iter().filter(|r| r.0 == n).map(|r| &r.2).collect();
        let cs: Vec<&super::curve::Realization> = runs
            .iter()
            .filter(|r| r.0 == n && r.1 <= seeds as u64)
            .map(|r| &r.2)
            .collect();
        let len = cs.iter().map(|r| r.curve.points.len()).max().unwrap_or(0);
        let mut mean = Vec::with_capacity(len);
        for k in 0..len {
            let vals: Vec<f64> = cs
                .iter()
                .filter_map(|r| r.curve.points.get(k).map(|p| p.stress_pa))
                .collect();
            let strain = cs
                .iter()
                .find_map(|r| r.curve.points.get(k).map(|p| p.strain))
                .unwrap_or(0.0);
            mean.push((strain, vals.iter().sum::<f64>() / vals.len() as f64));
        }
        let (e, e_std) = mean_std(
            &rs.iter()
                .map(|r| r.summary.youngs_modulus_pa)
                .collect::<Vec<_>>(),
        );
        let (e_bulk, e_bulk_std) = mean_std(
            &rs.iter()
                .map(|r| r.summary.youngs_modulus_bulk_pa)
                .collect::<Vec<_>>(),
        );
        if cs.is_empty() {
            return Err(crate::error::DemError::Packing(format!(
                "no packing of N = {n} was rigid over {seeds} seeds"
            )));
        }
        out.push(Fig4Row {
            n,
            curve: mean,
            e,
            e_std,
            e_bulk,
            e_bulk_std,
            seeds: rs.len(),
            curve_seeds: cs.len(),
            skipped: skipped(n),
        });
    }
    Ok(out)
}

/// Least-squares fit of E(N) = E∞ (1 − a/√N) to the rows' mean moduli: a free surface
/// layer of fixed thickness is a fraction ∝ 1/√N of a 2D sample. Returns (E∞ in Pa, a);
/// None for fewer than two N.
pub fn fig4_surface_fit(rows: &[Fig4Row]) -> Option<(f64, f64)> {
    if rows.len() < 2 {
        return None;
    }
    // E = b0 + b1·u with u = 1/√N; E∞ = b0, a = −b1/b0.
    let pts: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| (1.0 / (r.n as f64).sqrt(), r.e))
        .collect();
    let k = pts.len() as f64;
    let (mu, me) = (
        pts.iter().map(|p| p.0).sum::<f64>() / k,
        pts.iter().map(|p| p.1).sum::<f64>() / k,
    );
    let sxx: f64 = pts.iter().map(|p| (p.0 - mu).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mu) * (p.1 - me)).sum();
    let b1 = sxy / sxx;
    let b0 = me - b1 * mu;
    (b0 > 0.0).then(|| (b0, -b1 / b0))
}

/// Writes DIR/fig4.csv (`n,strain,mean_stress_pa`) and DIR/fig4.svg.
pub fn write_fig4(dir: &Path, rows: &[Fig4Row], base: &CurveOptions) -> Result<()> {
    let mut csv = String::from("n,strain,mean_stress_pa\n");
    for r in rows {
        for (e, s) in &r.curve {
            let _ = writeln!(csv, "{},{e},{s}", r.n);
        }
    }
    write_atomic(&dir.join("fig4.csv"), csv.as_bytes())?;
    let mut moduli = String::from(
        "n,seeds,curve_seeds,skipped,youngs_modulus_pa,youngs_modulus_pa_std,youngs_modulus_pa_sem,youngs_modulus_bulk_pa,youngs_modulus_bulk_pa_std\n",
    );
    for r in rows {
        let _ = writeln!(
            moduli,
            "{},{},{},{},{},{},{},{},{}",
            r.n,
            r.seeds,
            r.curve_seeds,
            r.skipped,
            r.e,
            r.e_std,
            r.e_std / (r.seeds as f64).sqrt(),
            r.e_bulk,
            r.e_bulk_std
        );
    }
    write_atomic(&dir.join("fig4-moduli.csv"), moduli.as_bytes())?;
    let series: Vec<(String, Vec<(f64, f64)>)> = rows
        .iter()
        .map(|r| {
            (
                format!(
                    "N = {} ({} curves): E = {:.1} ± {:.1} GPa (mean ± s.e. over {} seeds)",
                    r.n,
                    r.curve_seeds,
                    r.e / 1e9,
                    r.e_std / 1e9 / (r.seeds as f64).sqrt(),
                    r.seeds
                ),
                r.curve.clone(),
            )
        })
        .collect();
    crate::plot::lines_svg(
        &dir.join("fig4.svg"),
        &format!(
            "Fig. 4b: tension, {} Θ = {}, α = {} GPa, β = {} GPa, mean over seeds",
            base.packing.protocol.name(),
            base.packing.theta,
            base.alpha / 1e9,
            base.beta / 1e9
        ),
        &series,
    )
}

/// One point of the reachable region: the shape parameters and the scale-free ratios
/// they give (by homogeneity, scaling α and β together scales every stress and leaves
/// these unchanged).
#[derive(Clone, Debug)]
pub struct ReachPoint {
    /// Packing fraction Θ (relaxed protocol).
    pub theta: f64,
    /// α/β.
    pub alpha_over_beta: f64,
    /// γ.
    pub gamma: f64,
    /// E_t/β and E_c/β (moduli from tension and compression).
    pub e_t_over_beta: f64,
    /// E_c/β.
    pub e_c_over_beta: f64,
    /// σt/E_c.
    pub st_over_ec: f64,
    /// σc/E_c.
    pub sc_over_ec: f64,
    /// σc/σt.
    pub sc_over_st: f64,
    /// Whether the packing was rigid (otherwise the ratios are NaN).
    pub rigid: bool,
    /// Realisations (packing seeds) that gave both tests.
    pub seeds: usize,
    /// Relative standard errors of the means of E_c, σt and σc over the realisations
    /// (standard deviation / mean / √seeds; NaN for fewer than two): how far the chart's
    /// ratios can be from the model's mean at this N.
    pub rsem: [f64; 3],
    /// The model options the point was charted with.
    pub model: ModelOptions,
}

/// The grid of `dem-fit reach --dim 3` for a protocol: (Θ, α/β, γ). The relaxed sphere
/// packing is rigid from Θ ≈ 0.72; the bidisperse one is charted over the dense range
/// where 2D networks reach the ceramics' σc/σt.
pub fn reach_grid_3d(quick: bool, protocol: Protocol) -> Vec<(f64, f64, f64)> {
    let bidisperse = matches!(protocol, Protocol::Bidisperse { .. });
    let (thetas, ratios): (&[f64], &[f64]) = match (quick, bidisperse) {
        (true, false) => (&[0.8, 0.85], &[1.0, 10.0]),
        (true, true) => (&[1.5, 2.0], &[10.0, 30.0]),
        (false, false) => (&[0.8, 0.9], &[1.0, 10.0, 30.0]),
        (false, true) => (&[2.0, 2.5, 3.0], &[10.0, 30.0, 100.0]),
    };
    custom_grid(thetas, ratios, &[0.9])
}

/// The grid of `dem-fit reach` (2D) for a protocol: (Θ, α/β, γ).
pub fn reach_grid(quick: bool, protocol: Protocol) -> Vec<(f64, f64, f64)> {
    let bidisperse = matches!(protocol, Protocol::Bidisperse { .. });
    let thetas: &[f64] = match (quick, bidisperse) {
        (true, false) => &[0.9, 0.93],
        (true, true) => &[1.2, 2.0],
        (false, false) => &[0.88, 0.9, 0.92, 0.94, 0.96, 0.97, 0.98, 0.99, 1.0, 1.02],
        (false, true) => &[1.2, 1.5, 1.8, 2.0, 2.1, 2.2, 2.3, 2.5, 2.75, 3.0],
    };
    let ratios: &[f64] = match (quick, bidisperse) {
        (true, _) => &[0.06, 1.0],
        (false, false) => &[0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0],
        // The ceramics' σt/E_c (0.7-1.2·10⁻³) needs α/β ≥ 3 on these packings.
        (false, true) => &[3.0, 10.0, 30.0, 100.0],
    };
    let mut g: Vec<(f64, f64, f64)> = thetas
        .iter()
        .flat_map(|&t| ratios.iter().map(move |&r| (t, r, 0.9)))
        .collect();
    if !quick {
        let (t, r) = if bidisperse { (2.5, 30.0) } else { (0.92, 0.3) };
        for gamma in [0.7, 0.97, 0.99] {
            g.push((t, r, gamma));
        }
    }
    if bidisperse && !quick {
        // The reach towards stiff, weak networks.
        g.extend(custom_grid(&[1.2, 1.5, 2.0], &[1.0], &[0.9]));
    }
    g
}

/// A grid of every Θ with every α/β and every γ (`dem-fit reach --thetas --ratios
/// --gammas`).
pub fn custom_grid(thetas: &[f64], ratios: &[f64], gammas: &[f64]) -> Vec<(f64, f64, f64)> {
    thetas
        .iter()
        .flat_map(|&t| {
            ratios
                .iter()
                .flat_map(move |&r| gammas.iter().map(move |&g| (t, r, g)))
        })
        .collect()
}

/// Charts the reachable region in `dim` dimensions (2 or 3) with `n` particles and
/// `seeds` packings of `protocol` per point, under the model options `model`.
pub fn reach(
    dim: usize,
    grid: &[(f64, f64, f64)],
    n: usize,
    seeds: usize,
    protocol: Protocol,
    model: ModelOptions,
) -> Result<Vec<ReachPoint>> {
    crate::by_dim!(dim, reach_dim(grid, n, seeds, protocol, model))
}

fn reach_dim<const D: usize>(
    grid: &[(f64, f64, f64)],
    n: usize,
    seeds: usize,
    protocol: Protocol,
    model: ModelOptions,
) -> Result<Vec<ReachPoint>> {
    let tasks: Vec<(usize, u64, TestKind)> = (0..grid.len())
        .flat_map(|g| {
            (1..=seeds as u64)
                .flat_map(move |s| [TestKind::Tension, TestKind::Compression].map(|k| (g, s, k)))
        })
        .collect();
    let beta = crate::model::REFERENCE_BETA_PA;
    let results: Vec<Option<(usize, TestKind, f64, f64)>> = tasks
        .par_iter()
        .map(|&(g, s, kind)| {
            let (theta, ratio, gamma) = grid[g];
            let mut o = reference_sample(n);
            o.packing.theta = theta;
            o.packing.protocol = protocol;
            o.alpha = ratio * beta;
            o.beta = beta;
            o.gamma = gamma;
            o.model = model;
            o.load = LoadSpec {
                platens: o.load.platens,
                ..LoadSpec::new(kind)
            };
            // A packing that is not a rigid solid gives no point, not an error.
            run_one::<D>(&o, s)
                .ok()
                .map(|r| (g, kind, r.summary.youngs_modulus_pa, r.summary.strength_pa))
        })
        .collect();
    let mut out = Vec::new();
    for (g, &(theta, ratio, gamma)) in grid.iter().enumerate() {
        let pick = |kind: TestKind, i: usize| -> Vec<f64> {
            results
                .iter()
                .flatten()
                .filter(|r| r.0 == g && r.1 == kind)
                .map(|r| if i == 0 { r.2 } else { r.3 })
                .collect()
        };
        let (et, ec, st, sc) = (
            pick(TestKind::Tension, 0),
            pick(TestKind::Compression, 0),
            pick(TestKind::Tension, 1),
            pick(TestKind::Compression, 1),
        );
        let rigid = !et.is_empty() && !ec.is_empty();
        let seeds_ok = et.len().min(ec.len());
        let m = |v: &[f64]| {
            if v.is_empty() {
                f64::NAN
            } else {
                mean_std(v).0
            }
        };
        let rsem = |v: &[f64]| {
            if v.len() < 2 {
                f64::NAN
            } else {
                let (mu, sd) = mean_std(v);
                sd / mu / (v.len() as f64).sqrt()
            }
        };
        let rsem = [rsem(&ec), rsem(&st), rsem(&sc)];
        let (et, ec, st, sc) = (m(&et), m(&ec), m(&st), m(&sc));
        out.push(ReachPoint {
            theta,
            alpha_over_beta: ratio,
            gamma,
            e_t_over_beta: et / beta,
            e_c_over_beta: ec / beta,
            st_over_ec: st / ec,
            sc_over_ec: sc / ec,
            sc_over_st: sc / st,
            rigid,
            seeds: seeds_ok,
            rsem,
            model,
        });
    }
    Ok(out)
}

/// The reach table as CSV (what `reach.csv` holds and `dem-fit reach` prints).
pub fn reach_csv(pts: &[ReachPoint]) -> String {
    let mut csv = String::from(
        "theta,alpha_over_beta,gamma,rigid,e_t_over_beta,e_c_over_beta,st_over_ec,sc_over_ec,sc_over_st,seeds,e_c_rsem,st_rsem,sc_rsem,repulsion_onset,tensile_strain,angle_stiffness\n",
    );
    for p in pts {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            p.theta,
            p.alpha_over_beta,
            p.gamma,
            p.rigid,
            p.e_t_over_beta,
            p.e_c_over_beta,
            p.st_over_ec,
            p.sc_over_ec,
            p.sc_over_st,
            p.seeds,
            p.rsem[0],
            p.rsem[1],
            p.rsem[2],
            p.model.repulsion_onset,
            match p.model.tension {
                crate::model::TensileCriterion::Contact => "eq3".to_string(),
                crate::model::TensileCriterion::Strain(e) => e.to_string(),
            },
            p.model.angle_stiffness
        );
    }
    csv
}

/// Writes DIR/reach.csv and DIR/reach.svg (σc/E_c against σt/E_c, with the targets of
/// the bundled ceramics marked).
pub fn write_reach(dir: &Path, pts: &[ReachPoint]) -> Result<()> {
    write_atomic(&dir.join("reach.csv"), reach_csv(pts).as_bytes())?;
    let mut targets = Vec::new();
    for m in ["alon", "al2o3", "sic"] {
        if let Ok(t) = crate::material::MaterialTargets::bundled(m) {
            let p = &t.properties;
            targets.push((
                m.to_string(),
                p.tensile_strength.value / p.youngs_modulus.value,
                p.compressive_strength.value / p.youngs_modulus.value,
            ));
        }
    }
    let points: Vec<(String, f64, f64)> = pts
        .iter()
        .filter(|p| p.rigid && p.st_over_ec > 0.0 && p.sc_over_ec > 0.0)
        .map(|p| {
            (
                format!("Θ={} α/β={} γ={}", p.theta, p.alpha_over_beta, p.gamma),
                p.st_over_ec,
                p.sc_over_ec,
            )
        })
        .collect();
    crate::plot::reach_svg(&dir.join("reach.svg"), &points, &targets)
}

/// One (knob value, test) of the paired study.
#[derive(Clone, Debug)]
pub struct PairedRow {
    /// Knob name (a [`LoadSpec`] field).
    pub knob: String,
    /// Knob value.
    pub value: f64,
    /// Test.
    pub test: TestKind,
    /// Strength of every seed (Pa), in seed order.
    pub strengths: Vec<f64>,
    /// FIRE iterations, summed over the seeds.
    pub fire_iterations: usize,
    /// Wall time of the tests (not the packings), summed over the seeds (s).
    pub seconds: f64,
    /// Mean over the seeds of the relative strength change against the reference (the
    /// first value) on the same packing, and its standard error.
    pub diff_mean: f64,
    /// See `diff_mean`.
    pub diff_se: f64,
    /// Seeds whose strength differs from the reference's at all.
    pub changed: usize,
}

/// Sets `knob` of `load` to `v`, or says which knobs exist.
pub fn set_knob(load: &mut LoadSpec, knob: &str, v: f64) -> Result<()> {
    match knob {
        "f_tol_rel" => load.f_tol_rel = v,
        "strain_increment" => load.strain_increment = v,
        "peak_strain_factor" => load.peak_strain_factor = v,
        "stop_fraction" => load.stop_fraction = v,
        _ => {
            return Err(crate::error::DemError::invalid(
                "--knob",
                knob,
                "f_tol_rel, strain_increment, peak_strain_factor or stop_fraction",
            ));
        }
    }
    Ok(())
}

/// The paired study of one test knob: every value of `knob` runs the tension and the
/// compression test on the same `seeds` packings (seeds 1…, made once each), so that the
/// change of a strength against the reference value (`values[0]`) is measured seed by
/// seed, free of the seed scatter. `base` gives the sample, the model and the other
/// test settings. Seeds run in parallel; the result does not depend on the thread count.
pub fn paired<const D: usize>(
    base: &CurveOptions,
    knob: &str,
    values: &[f64],
    seeds: usize,
) -> Result<Vec<PairedRow>> {
    use crate::dim::Vector;
    use crate::packing::{Packing, Shape};
    let kinds = [TestKind::Tension, TestKind::Compression];
    let mut specs = Vec::new();
    for &kind in &kinds {
        for &v in values {
            let mut load = LoadSpec {
                kind,
                max_strain: LoadSpec::new(kind).max_strain,
                ..base.load
            };
            set_knob(&mut load, knob, v)?;
            load.validate()?;
            specs.push((kind, v, load));
        }
    }
    let size = super::pack::size_vector::<D>(&base.size)?;
    // Per seed: (strength, iterations, seconds) of every spec.
    let per_seed: Vec<Result<Vec<(f64, usize, f64)>>> = (1..=seeds as u64)
        .into_par_iter()
        .map(|seed| {
            let spec = PackingSpec {
                seed,
                ..base.packing
            };
            let packing = Packing::<D>::generate(&Shape::sized_box(size), base.n, &spec)?;
            packing.check_rigid()?;
            specs
                .iter()
                .map(|(_, _, load)| {
                    let t = std::time::Instant::now();
                    let mut sys = packing.to_system_with(
                        base.alpha,
                        base.beta,
                        base.gamma,
                        base.density,
                        base.model,
                    )?;
                    let c = crate::loading::run(&mut sys, Vector::<D>::zeros(), size, load)?;
                    let s = crate::loading::analyse(&c);
                    Ok((s.strength_pa, c.fire_iterations, t.elapsed().as_secs_f64()))
                })
                .collect()
        })
        .collect();
    let per_seed: Vec<Vec<(f64, usize, f64)>> = per_seed.into_iter().collect::<Result<_>>()?;
    let mut rows = Vec::new();
    for (k, (kind, v, _)) in specs.iter().enumerate() {
        let reference = k - k % values.len();
        let strengths: Vec<f64> = per_seed.iter().map(|r| r[k].0).collect();
        let diffs: Vec<f64> = per_seed
            .iter()
            .map(|r| r[k].0 / r[reference].0 - 1.0)
            .collect();
        let (diff_mean, diff_std) = mean_std(&diffs);
        rows.push(PairedRow {
            knob: knob.to_string(),
            value: *v,
            test: *kind,
            fire_iterations: per_seed.iter().map(|r| r[k].1).sum(),
            seconds: per_seed.iter().map(|r| r[k].2).sum(),
            changed: per_seed.iter().filter(|r| r[k].0 != r[reference].0).count(),
            strengths,
            diff_mean,
            diff_se: diff_std / (seeds as f64).sqrt(),
        });
    }
    Ok(rows)
}

/// Writes DIR/paired.csv (one row per value and test) and DIR/paired-seeds.csv (every
/// seed's strength).
pub fn write_paired(dir: &Path, rows: &[PairedRow]) -> Result<()> {
    let mut csv = String::from(
        "knob,value,test,seeds,strength_mean_pa,strength_std_pa,diff_mean,diff_se,changed,fire_iterations,seconds\n",
    );
    let mut seeds = String::from("knob,value,test,seed,strength_pa\n");
    for r in rows {
        let (m, s) = mean_std(&r.strengths);
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{}",
            r.knob,
            r.value,
            r.test.name(),
            r.strengths.len(),
            m,
            s,
            r.diff_mean,
            r.diff_se,
            r.changed,
            r.fire_iterations,
            r.seconds
        );
        for (i, x) in r.strengths.iter().enumerate() {
            let _ = writeln!(
                seeds,
                "{},{},{},{},{}",
                r.knob,
                r.value,
                r.test.name(),
                i + 1,
                x
            );
        }
    }
    write_atomic(&dir.join("paired.csv"), csv.as_bytes())?;
    write_atomic(&dir.join("paired-seeds.csv"), seeds.as_bytes())
}

/// One N of `dem-fit study size`: the four properties over fresh packings.
#[derive(Clone, Debug)]
pub struct SizeRow {
    /// Particles per sample.
    pub n: usize,
    /// Realisations that gave both tests (rigid packings).
    pub seeds: usize,
    /// Means of E_t, E_c, σt, σc (Pa).
    pub mean: [f64; 4],
    /// Per-realisation standard deviations of E_t, E_c, σt, σc (Pa).
    pub std: [f64; 4],
    /// Wall time of the tests of this N, summed over realisations (s).
    pub seconds: f64,
}

impl SizeRow {
    /// Per-realisation coefficients of variation (std/mean).
    pub fn cv(&self) -> [f64; 4] {
        std::array::from_fn(|k| self.std[k] / self.mean[k])
    }
    /// Relative standard errors of the means (CV/√seeds).
    pub fn rsem(&self) -> [f64; 4] {
        let c = self.cv();
        std::array::from_fn(|k| c[k] / (self.seeds as f64).sqrt())
    }
}

/// The portability of one model and packing: tension and compression on `seeds` fresh
/// packings (seeds `first_seed`, `first_seed` + 1, …) at each of `ns`, in a sample of fixed size (so R0 shrinks as N
/// grows). Packings that are not rigid are skipped.
pub fn size<const D: usize>(
    base: &CurveOptions,
    ns: &[usize],
    first_seed: u64,
    seeds: usize,
) -> Result<Vec<SizeRow>> {
    let seed_range = first_seed..first_seed + seeds as u64;
    let tasks: Vec<(usize, u64, TestKind)> = ns
        .iter()
        .flat_map(|&n| {
            seed_range
                .clone()
                .flat_map(move |s| [TestKind::Tension, TestKind::Compression].map(|k| (n, s, k)))
        })
        .collect();
    let runs: Vec<Option<(f64, f64, f64)>> = tasks
        .par_iter()
        .map(|&(n, s, kind)| {
            let mut o = base.clone();
            o.n = n;
            o.load = o.load.with_kind(kind);
            match run_one::<D>(&o, s) {
                Ok(r) => Ok(Some((
                    r.summary.youngs_modulus_pa,
                    r.summary.strength_pa,
                    r.seconds,
                ))),
                Err(crate::error::DemError::NotRigid { .. }) => Ok(None),
                Err(e) => Err(e),
            }
        })
        .collect::<Result<_>>()?;
    let mut out = Vec::new();
    for &n in ns {
        let mut vals: [Vec<f64>; 4] = Default::default();
        let mut seconds = 0.0;
        for s in seed_range.clone() {
            let get = |kind: TestKind| {
                tasks
                    .iter()
                    .zip(&runs)
                    .find(|(t, _)| t.0 == n && t.1 == s && t.2 == kind)
                    .and_then(|(_, r)| *r)
            };
            if let (Some(t), Some(c)) = (get(TestKind::Tension), get(TestKind::Compression)) {
                vals[0].push(t.0);
                vals[1].push(c.0);
                vals[2].push(t.1);
                vals[3].push(c.1);
                seconds += t.2 + c.2;
            }
        }
        let ms: [(f64, f64); 4] = std::array::from_fn(|k| mean_std(&vals[k]));
        out.push(SizeRow {
            n,
            seeds: vals[0].len(),
            mean: ms.map(|m| m.0),
            std: ms.map(|m| m.1),
            seconds,
        });
    }
    Ok(out)
}

/// The size exponent x of a property, σ ∝ N^x, by least squares of ln σ on ln N over
/// the rows, with its standard error from the rows' standard errors (None for fewer
/// than two rows).
pub fn size_exponent(rows: &[SizeRow], k: usize) -> Option<(f64, f64)> {
    if rows.len() < 2 {
        return None;
    }
    let xs: Vec<f64> = rows.iter().map(|r| (r.n as f64).ln()).collect();
    let ys: Vec<f64> = rows.iter().map(|r| r.mean[k].ln()).collect();
    let m = xs.len() as f64;
    let (xm, ym) = (xs.iter().sum::<f64>() / m, ys.iter().sum::<f64>() / m);
    let sxx: f64 = xs.iter().map(|x| (x - xm).powi(2)).sum();
    let slope = xs
        .iter()
        .zip(&ys)
        .map(|(x, y)| (x - xm) * (y - ym))
        .sum::<f64>()
        / sxx;
    // Var(slope) = Σ (x − x̄)² var(y) / Sxx², var(ln σ) ≈ rsem².
    let var: f64 = xs
        .iter()
        .zip(rows)
        .map(|(x, r)| (x - xm).powi(2) * r.rsem()[k].powi(2))
        .sum::<f64>()
        / (sxx * sxx);
    Some((slope, var.sqrt()))
}

/// The size study as CSV: one row per N with means, standard deviations, coefficients of
/// variation and standard errors of E_t, E_c, σt, σc.
pub fn size_csv(rows: &[SizeRow]) -> String {
    let names = ["e_t", "e_c", "st", "sc"];
    let mut csv = String::from("n,seeds");
    for n in names {
        let _ = write!(csv, ",{n}_pa,{n}_std_pa,{n}_cv,{n}_rsem");
    }
    csv.push_str(",seconds\n");
    for r in rows {
        let _ = write!(csv, "{},{}", r.n, r.seeds);
        let (cv, se) = (r.cv(), r.rsem());
        for k in 0..4 {
            let _ = write!(csv, ",{},{},{},{}", r.mean[k], r.std[k], cv[k], se[k]);
        }
        let _ = writeln!(csv, ",{}", r.seconds);
    }
    csv
}
