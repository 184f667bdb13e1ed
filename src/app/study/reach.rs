//! `dem-fit reach`: the reachable region, σt/E_c and σc/E_c over Θ, α/β and γ.

use super::reference_sample;
use crate::app::curve::run_one;
use crate::error::Result;
use crate::io::{CsvTable, write_atomic};
use crate::loading::{LoadSpec, TestKind};
use crate::model::ModelOptions;
use crate::packing::Protocol;
use crate::stats::mean_std;
use std::path::Path;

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
    // Spread over the ranks of an MPI job and this rank's threads.
    let results: Vec<Option<(usize, TestKind, f64, f64)>> =
        crate::cluster::map(&tasks, |&(g, s, kind)| {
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
        })?;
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
    let mut csv = CsvTable::new(&crate::fit::chart::CHART_COLUMNS);
    for p in pts {
        let strain = match p.model.tension {
            crate::model::TensileCriterion::Contact => "eq3".to_string(),
            crate::model::TensileCriterion::Strain(e) => e.to_string(),
        };
        csv.row(&[
            &p.theta,
            &p.alpha_over_beta,
            &p.gamma,
            &p.rigid,
            &p.e_t_over_beta,
            &p.e_c_over_beta,
            &p.st_over_ec,
            &p.sc_over_ec,
            &p.sc_over_st,
            &p.seeds,
            &p.rsem[0],
            &p.rsem[1],
            &p.rsem[2],
            &p.model.repulsion_onset,
            &strain,
            &p.model.angle_stiffness,
        ]);
    }
    csv.text()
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
