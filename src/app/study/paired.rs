//! `dem-fit study paired`: one knob of the tests on the same packings, its effect on the
//! strengths with a paired standard error.

use crate::app::curve::CurveOptions;
use crate::error::Result;
use crate::io::CsvTable;
use crate::loading::{LoadSpec, TestKind};
use crate::packing::PackingSpec;
use crate::stats::mean_std;
use std::path::Path;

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
    /// Young's modulus of every seed (Pa, the probe's gauge modulus), in seed order.
    pub moduli: Vec<f64>,
    /// FIRE iterations, summed over the seeds.
    pub fire_iterations: usize,
    /// Newton iterations, summed over the seeds (0 under FIRE).
    pub newton_iterations: usize,
    /// Wall time of the tests (not the packings), summed over the seeds (s).
    pub seconds: f64,
    /// Mean over the seeds of the relative strength change against the reference (the
    /// first value) on the same packing, and its standard error.
    pub diff_mean: f64,
    /// See `diff_mean`.
    pub diff_se: f64,
    /// Seeds whose strength differs from the reference's at all.
    pub changed: usize,
    /// Mean over the seeds of the relative change of Young's modulus against the
    /// reference on the same packing, and its standard error.
    pub modulus_diff_mean: f64,
    /// See `modulus_diff_mean`.
    pub modulus_diff_se: f64,
}

/// What one test of the paired study gave.
#[derive(serde::Serialize, serde::Deserialize)]
struct Outcome {
    strength: f64,
    modulus: f64,
    fire_iterations: usize,
    newton_iterations: usize,
    seconds: f64,
}

/// Sets `knob` of `load` to `v`, or says which knobs exist. The knob `solver` takes 0
/// (FIRE) or 1 (Newton).
pub fn set_knob(load: &mut LoadSpec, knob: &str, v: f64) -> Result<()> {
    match knob {
        "f_tol_rel" => load.f_tol_rel = v,
        "strain_increment" => load.strain_increment = v,
        "peak_strain_factor" => load.peak_strain_factor = v,
        "stop_fraction" => load.stop_fraction = v,
        "solver" => {
            load.solver = if v == 0.0 {
                crate::loading::Solver::Fire
            } else if v == 1.0 {
                crate::loading::Solver::Newton
            } else {
                return Err(crate::error::DemError::invalid(
                    "--values",
                    v,
                    "0 (fire) or 1 (newton) for the knob solver",
                ));
            }
        }
        _ => {
            return Err(crate::error::DemError::invalid(
                "--knob",
                knob,
                "f_tol_rel, strain_increment, peak_strain_factor, stop_fraction or solver",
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
    let size = crate::app::pack::size_vector::<D>(&base.size)?;
    // Per seed: the outcome of every spec.
    let seed_list: Vec<u64> = (1..=seeds as u64).collect();
    // Spread over the ranks of an MPI job and this rank's threads.
    let per_seed: Vec<Result<Vec<Outcome>>> = crate::cluster::map(&seed_list, |&seed| {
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
                Ok(Outcome {
                    strength: s.strength_pa,
                    modulus: s.youngs_modulus_pa,
                    fire_iterations: c.fire_iterations,
                    newton_iterations: c.newton.iterations,
                    seconds: t.elapsed().as_secs_f64(),
                })
            })
            .collect()
    })?;
    let per_seed: Vec<Vec<Outcome>> = per_seed.into_iter().collect::<Result<_>>()?;
    let mut rows = Vec::new();
    for (k, (kind, v, _)) in specs.iter().enumerate() {
        let reference = k - k % values.len();
        let strengths: Vec<f64> = per_seed.iter().map(|r| r[k].strength).collect();
        let moduli: Vec<f64> = per_seed.iter().map(|r| r[k].modulus).collect();
        let diffs: Vec<f64> = per_seed
            .iter()
            .map(|r| r[k].strength / r[reference].strength - 1.0)
            .collect();
        let (diff_mean, diff_std) = mean_std(&diffs);
        let modulus_diffs: Vec<f64> = per_seed
            .iter()
            .map(|r| r[k].modulus / r[reference].modulus - 1.0)
            .collect();
        let (modulus_diff_mean, modulus_diff_std) = mean_std(&modulus_diffs);
        rows.push(PairedRow {
            knob: knob.to_string(),
            value: *v,
            test: *kind,
            fire_iterations: per_seed.iter().map(|r| r[k].fire_iterations).sum(),
            newton_iterations: per_seed.iter().map(|r| r[k].newton_iterations).sum(),
            seconds: per_seed.iter().map(|r| r[k].seconds).sum(),
            changed: per_seed
                .iter()
                .filter(|r| r[k].strength != r[reference].strength)
                .count(),
            strengths,
            moduli,
            diff_mean,
            diff_se: diff_std / (seeds as f64).sqrt(),
            modulus_diff_mean,
            modulus_diff_se: modulus_diff_std / (seeds as f64).sqrt(),
        });
    }
    Ok(rows)
}

/// Writes DIR/paired.csv (one row per value and test) and DIR/paired-seeds.csv (every
/// seed's strength).
pub fn write_paired(dir: &Path, rows: &[PairedRow]) -> Result<()> {
    let mut csv = CsvTable::new(&[
        "knob",
        "value",
        "test",
        "seeds",
        "strength_mean_pa",
        "strength_std_pa",
        "diff_mean",
        "diff_se",
        "changed",
        "modulus_diff_mean",
        "modulus_diff_se",
        "fire_iterations",
        "newton_iterations",
        "seconds",
    ]);
    let mut seeds = CsvTable::new(&[
        "knob",
        "value",
        "test",
        "seed",
        "strength_pa",
        "youngs_modulus_pa",
    ]);
    for r in rows {
        let (m, s) = mean_std(&r.strengths);
        csv.row(&[
            &r.knob,
            &r.value,
            &r.test.name(),
            &r.strengths.len(),
            &m,
            &s,
            &r.diff_mean,
            &r.diff_se,
            &r.changed,
            &r.modulus_diff_mean,
            &r.modulus_diff_se,
            &r.fire_iterations,
            &r.newton_iterations,
            &r.seconds,
        ]);
        for (i, (x, e)) in r.strengths.iter().zip(&r.moduli).enumerate() {
            seeds.row(&[&r.knob, &r.value, &r.test.name(), &(i + 1), x, e]);
        }
    }
    csv.write(&dir.join("paired.csv"))?;
    seeds.write(&dir.join("paired-seeds.csv"))
}
