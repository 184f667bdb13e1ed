//! The fit's history CSV: one row per stage-1 point, secant or Nelder-Mead iteration and the final
//! verification (and a last `interrupted` row when a stop request ended the fit),
//! rewritten atomically after every row.

use super::ShapeParams;
use super::objective::Scaled;
use crate::error::Result;
use crate::io::CsvTable;
use std::path::PathBuf;

/// One row.
#[derive(Clone, Debug)]
pub struct Row {
    /// `chart`, `grid`, `secant`, `simplex`, `nelder-mead`, `start`, `verify` or
    /// `interrupted`.
    pub stage: String,
    /// Search iteration (0 for the start or the simplex).
    pub iteration: u64,
    /// Shape evaluations so far.
    pub evaluations: usize,
    /// Quasi-static tests run so far.
    pub simulations: usize,
    /// Wall time since the fit started (s).
    pub seconds: f64,
    /// The best shape.
    pub shape: ShapeParams,
    /// Its closed-form scale and cost (None: not a rigid solid).
    pub scaled: Option<Scaled>,
}

/// The history file.
pub struct History {
    path: PathBuf,
    targets: [f64; 4],
    rows: Vec<Row>,
}

impl History {
    /// An empty history that writes to `path`.
    pub fn new(path: PathBuf, targets: [f64; 4]) -> Self {
        History {
            path,
            targets,
            rows: Vec::new(),
        }
    }

    /// Appends a row.
    pub fn push(&mut self, r: Row) {
        self.rows.push(r);
    }

    /// Appends the `interrupted` row that flags a history the fit did not finish: the
    /// last row's counts and shape (or zeros and empty shape cells), no objective, `seconds` the fit's wall
    /// time when it stopped.
    pub fn mark_interrupted(&mut self, seconds: f64) {
        let last = self.rows.last().cloned();
        self.rows.push(Row {
            stage: "interrupted".into(),
            seconds,
            scaled: None,
            ..last.unwrap_or(Row {
                stage: String::new(),
                iteration: 0,
                evaluations: 0,
                simulations: 0,
                seconds,
                shape: ShapeParams {
                    theta: f64::NAN,
                    alpha_over_beta: f64::NAN,
                    gamma: f64::NAN,
                    tensile_strain: None,
                },
                scaled: None,
            })
        });
    }

    /// Writes the file (atomically).
    pub fn write(&self) -> Result<()> {
        let mut t = CsvTable::new(&HEADER);
        for r in &self.rows {
            let sh = r.shape;
            let mut cells: Vec<String> = vec![
                r.stage.clone(),
                r.iteration.to_string(),
                r.evaluations.to_string(),
                r.simulations.to_string(),
                format!("{:.3}", r.seconds),
            ];
            // Empty under Eq. 3 (the paper's tensile criterion).
            let strain = sh.tensile_strain.map_or(String::new(), |e| e.to_string());
            let shape = [
                sh.theta.to_string(),
                sh.alpha_over_beta.to_string(),
                sh.gamma.to_string(),
                strain,
            ];
            match r.scaled {
                Some(sc) => {
                    cells.push(sc.cost.to_string());
                    cells.extend(shape);
                    cells.push((sh.alpha_over_beta * sc.beta).to_string());
                    cells.push(sc.beta.to_string());
                    cells.extend(
                        (0..4).map(|k| (self.targets[k] * (1.0 + sc.rel_err[k])).to_string()),
                    );
                    cells.extend(sc.rel_err.iter().map(|e| e.to_string()));
                }
                None if r.stage == "interrupted" => {
                    // No objective; the last shape, if the fit had reached one.
                    cells.push(String::new());
                    if sh.theta.is_finite() {
                        cells.extend(shape);
                    }
                    cells.resize(HEADER.len(), String::new());
                }
                None => {
                    // Not a rigid solid: no objective, β or predictions.
                    cells.push("not rigid".into());
                    cells.extend(shape);
                    cells.resize(HEADER.len(), String::new());
                }
            }
            t.row(
                &cells
                    .iter()
                    .map(|c| c as &dyn std::fmt::Display)
                    .collect::<Vec<_>>(),
            );
        }
        t.write(&self.path)
    }
}

/// The history's columns.
const HEADER: [&str; 20] = [
    "stage",
    "iteration",
    "evaluations",
    "simulations",
    "seconds",
    "objective",
    "theta",
    "alpha_over_beta",
    "gamma",
    "tensile_strain",
    "alpha_pa",
    "beta_pa",
    "youngs_modulus_tension_pa",
    "youngs_modulus_compression_pa",
    "tensile_strength_pa",
    "compressive_strength_pa",
    "err_youngs_modulus_tension",
    "err_youngs_modulus_compression",
    "err_tensile_strength",
    "err_compressive_strength",
];
