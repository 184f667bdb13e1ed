//! `dem-fit study accuracy`: what accuracy costs in time. Each knob of a quasi-static test
//! (strain increment, FIRE force tolerance, N, realisations) is varied alone around the
//! defaults; E (tension), σt and σc are measured with the wall time, and their error is
//! taken against the knob's finest setting. The same packing seeds are used for every
//! setting of a knob (common random numbers), so that the errors measure the knob and not
//! the seed scatter (except for N and the number of realisations, which change the
//! packings by definition).

use super::reference_sample;
use crate::app::curve::{CurveOptions, run_one};
use crate::error::Result;
use crate::io::CsvTable;
use crate::loading::{LoadSpec, TestKind};
use crate::stats::mean_std;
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
    // Spread over the ranks of an MPI job and this rank's threads.
    let results: Vec<Result<TaskResult>> = crate::cluster::map(&tasks, |&(j, s, kind)| {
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
    })?;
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
    let mut csv = CsvTable::new(&[
        "knob",
        "value",
        "seconds",
        "youngs_modulus_tension_pa",
        "tensile_strength_pa",
        "compressive_strength_pa",
        "err_youngs_modulus",
        "err_tensile_strength",
        "err_compressive_strength",
    ]);
    for r in rows {
        csv.row(&[
            &r.knob, &r.value, &r.seconds, &r.e_t, &r.sigma_t, &r.sigma_c, &r.err[0], &r.err[1],
            &r.err[2],
        ]);
    }
    csv.write(&dir.join("accuracy.csv"))?;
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
