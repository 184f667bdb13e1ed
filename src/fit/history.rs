//! The fit's history CSV: one row per stage-1 point, Nelder-Mead iteration and the final
//! verification, rewritten atomically after every row.

use super::ShapeParams;
use super::objective::Scaled;
use crate::error::Result;
use crate::io::write_atomic;
use std::fmt::Write as _;
use std::path::PathBuf;

/// One row.
#[derive(Clone, Debug)]
pub struct Row {
    /// `chart`, `grid`, `simplex`, `nelder-mead` or `verify`.
    pub stage: String,
    /// Nelder-Mead iteration (0 before the simplex).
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

    /// Writes the file (atomically).
    pub fn write(&self) -> Result<()> {
        let mut s = String::from(
            "stage,iteration,evaluations,simulations,seconds,objective,theta,alpha_over_beta,gamma,tensile_strain,alpha_pa,beta_pa,youngs_modulus_tension_pa,youngs_modulus_compression_pa,tensile_strength_pa,compressive_strength_pa,err_youngs_modulus_tension,err_youngs_modulus_compression,err_tensile_strength,err_compressive_strength\n",
        );
        for r in &self.rows {
            let _ = write!(
                s,
                "{},{},{},{},{:.3},",
                r.stage, r.iteration, r.evaluations, r.simulations, r.seconds
            );
            let sh = r.shape;
            // Empty under Eq. 3 (the paper's tensile criterion).
            let strain = sh.tensile_strain.map_or(String::new(), |e| e.to_string());
            match r.scaled {
                Some(sc) => {
                    let pred: Vec<String> = (0..4)
                        .map(|k| format!("{}", self.targets[k] * (1.0 + sc.rel_err[k])))
                        .collect();
                    let err: Vec<String> = sc.rel_err.iter().map(|e| format!("{e}")).collect();
                    let _ = writeln!(
                        s,
                        "{},{},{},{},{strain},{},{},{},{}",
                        sc.cost,
                        sh.theta,
                        sh.alpha_over_beta,
                        sh.gamma,
                        sh.alpha_over_beta * sc.beta,
                        sc.beta,
                        pred.join(","),
                        err.join(",")
                    );
                }
                None => {
                    let _ = writeln!(
                        s,
                        "not rigid,{},{},{},{strain},,,,,,,,,,",
                        sh.theta, sh.alpha_over_beta, sh.gamma
                    );
                }
            }
        }
        write_atomic(&self.path, s.as_bytes())
    }
}
