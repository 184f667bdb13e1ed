//! `dem-fit study fig4`: the paper's Fig. 4b, tension curves and moduli against N.

use crate::app::curve::{CurveOptions, run_one};
use crate::error::Result;
use crate::io::CsvTable;
use crate::stats::mean_std;
use std::path::Path;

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
    /// Realisations among `seeds` with a reading no isotropic solid gives
    /// ([`crate::loading::flags`]); `e` and `e_bulk` include them.
    pub flagged: usize,
    /// Mean and standard deviation of the modulus over the realisations without a flag
    /// (Pa; equal to `e` where none is flagged, NaN where all are).
    pub e_unflagged: f64,
    /// See `e_unflagged`.
    pub e_unflagged_std: f64,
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
    // Spread over the ranks of an MPI job and this rank's threads.
    let runs: Vec<Result<Option<(usize, crate::app::curve::Realization)>>> =
        crate::cluster::map(&tasks, |&(n, s)| {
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
        })?;
    let runs: Vec<Option<(usize, crate::app::curve::Realization)>> =
        runs.into_iter().collect::<Result<_>>()?;
    let failed: Vec<usize> = tasks
        .iter()
        .zip(&runs)
        .filter(|(_, r)| r.is_none())
        .map(|(t, _)| t.0)
        .collect();
    let skipped = |n: usize| failed.iter().filter(|&&m| m == n).count();
    let runs: Vec<(usize, u64, crate::app::curve::Realization)> = tasks
        .iter()
        .zip(runs)
        .filter_map(|(t, r)| r.map(|(n, r)| (n, t.1, r)))
        .collect();
    let mut out = Vec::new();
    for &n in ns {
        // Every rigid seed for the moduli, the curve seeds for the mean curve.
        let rs: Vec<&crate::app::curve::Realization> =
            runs.iter().filter(|r| r.0 == n).map(|r| &r.2).collect();
        let cs: Vec<&crate::app::curve::Realization> = runs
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
        let clean: Vec<f64> = rs
            .iter()
            .filter(|r| crate::loading::flags(&r.summary, 2).is_empty())
            .map(|r| r.summary.youngs_modulus_pa)
            .collect();
        let (e_unflagged, e_unflagged_std) = if clean.is_empty() {
            (f64::NAN, f64::NAN)
        } else {
            mean_std(&clean)
        };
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
            flagged: rs.len() - clean.len(),
            e_unflagged,
            e_unflagged_std,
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
    let mut csv = CsvTable::new(&["n", "strain", "mean_stress_pa"]);
    for r in rows {
        for (e, s) in &r.curve {
            csv.row(&[&r.n, e, s]);
        }
    }
    csv.write(&dir.join("fig4.csv"))?;
    let mut moduli = CsvTable::new(&[
        "n",
        "seeds",
        "curve_seeds",
        "skipped",
        "youngs_modulus_pa",
        "youngs_modulus_pa_std",
        "youngs_modulus_pa_sem",
        "youngs_modulus_bulk_pa",
        "youngs_modulus_bulk_pa_std",
        "flagged",
        "youngs_modulus_unflagged_pa",
        "youngs_modulus_unflagged_pa_std",
    ]);
    for r in rows {
        moduli.row(&[
            &r.n,
            &r.seeds,
            &r.curve_seeds,
            &r.skipped,
            &r.e,
            &r.e_std,
            &(r.e_std / (r.seeds as f64).sqrt()),
            &r.e_bulk,
            &r.e_bulk_std,
            &r.flagged,
            &r.e_unflagged,
            &r.e_unflagged_std,
        ]);
    }
    moduli.write(&dir.join("fig4-moduli.csv"))?;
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
