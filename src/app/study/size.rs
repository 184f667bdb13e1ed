//! `dem-fit study size`: a card's predictions on fresh packings at N, 4 N, 16 N.

use crate::app::curve::{CurveOptions, run_one};
use crate::error::Result;
use crate::io::CsvTable;
use crate::loading::TestKind;
use crate::stats::mean_std;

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
    // Spread over the ranks of an MPI job and this rank's threads.
    let runs: Vec<Option<(f64, f64, f64)>> = crate::cluster::map(&tasks, |&(n, s, kind)| {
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
    })?
    .into_iter()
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
    let mut header = vec!["n".to_string(), "seeds".to_string()];
    for n in names {
        header.extend(["pa", "std_pa", "cv", "rsem"].map(|q| format!("{n}_{q}")));
    }
    header.push("seconds".into());
    let mut csv = CsvTable::new(&header);
    for r in rows {
        let mut row = vec![r.n.to_string(), r.seeds.to_string()];
        let (cv, se) = (r.cv(), r.rsem());
        for k in 0..4 {
            row.extend([r.mean[k], r.std[k], cv[k], se[k]].map(|v| v.to_string()));
        }
        row.push(r.seconds.to_string());
        csv.cells(row);
    }
    csv.text()
}
