//! Stage 2 of a fit of model options: Gauss-Newton on the errors, with the Jacobian
//! started from the model's proportionality and updated by Broyden's rule, as an argmin
//! solver.
//!
//! In a fit of model options the free parameters are ln(1 − γ) and ln ε_t at a fixed
//! packing and α/β, and σc/E follows 1 − γ and σt/E follows ε_t nearly in proportion
//! ([`super::OPTIONS_STRAIN_SLOPE`], [`super::OPTIONS_GAMMA_SLOPE`]). The residuals are
//! the log-errors at the closed-form β, r_k = ln(β*·a_k/t_k) (the objective is their
//! weighted mean square), so r = P·ρ with ρ_k = ln(a_k/t_k) and P the projection that
//! removes their weighted mean. The first Jacobian is P·G₀ with G₀ the proportional
//! model (∂ρ_σc/∂ln(1 − γ) = ∂ρ_σt/∂ln ε_t = 1, the rest 0); each evaluation corrects it
//! by Broyden's rank-one update, and each step is the weighted least-squares step of the
//! linear model from the best point so far, capped at [`MAX_STEP`] per coordinate. The
//! search stops when every weighted target is within [`TOLERANCE`]; a search that does not
//! get there in its iterations hands its best point to Nelder-Mead
//! ([`super::search`]).

use super::objective::Scaled;
use argmin::core::{
    Error, IterState, KV, Operator, Problem, Solver, State, TerminationReason, TerminationStatus,
};

/// A search that brings every weighted target within this relative error has converged
/// (the standard fit's fresh-seed standard errors are 0.5-2 %).
pub const TOLERANCE: f64 = 0.005;

/// The largest step per coordinate (natural log: a factor 1.5 in 1 − γ or ε_t).
pub const MAX_STEP: f64 = 0.405;

/// The argmin state the secant search shares with Nelder-Mead.
pub(super) type SearchState = IterState<Vec<f64>, (), (), (), (), f64>;

/// The residual map the solver sees: a shape vector's closed-form scale (None: a shape
/// outside the bounds, not a rigid solid, or refused).
pub(super) trait Residuals {
    /// The scaled objective of the shape vector `p`.
    fn scaled(&self, p: &[f64]) -> std::result::Result<Option<Scaled>, Error>;
}

/// The solver.
pub(super) struct Secant {
    weights: [f64; 4],
    /// Jacobian of the residuals, one column per coordinate.
    jac: Vec<[f64; 4]>,
    /// The best point and its scale.
    best: Option<(Vec<f64>, Scaled)>,
}

/// The log-errors of a scale.
fn residuals(s: &Scaled) -> [f64; 4] {
    s.rel_err.map(|e| e.ln_1p())
}

impl Secant {
    /// A solver for the targets' `weights`, coordinate j moving target `roles[j]` (2: σt,
    /// 3: σc) in proportion.
    pub(super) fn new(weights: [f64; 4], roles: Vec<usize>) -> Self {
        let ws: f64 = weights.iter().sum();
        let jac = roles
            .iter()
            .map(|&k| {
                // P·e_k: e_k minus its weighted mean.
                let mean = weights[k] / ws;
                std::array::from_fn(|i| f64::from(u8::from(i == k)) - mean)
            })
            .collect();
        Secant {
            weights,
            jac,
            best: None,
        }
    }

    /// Whether every weighted target of `s` is within [`TOLERANCE`].
    pub(super) fn converged(weights: &[f64; 4], s: &Scaled) -> bool {
        (0..4).all(|k| weights[k] == 0.0 || s.rel_err[k].abs() <= TOLERANCE)
    }

    /// The weighted least-squares step −(JᵀWJ)⁻¹JᵀW·r of the linear model, capped at
    /// [`MAX_STEP`] per coordinate; None where JᵀWJ is singular.
    fn step(&self, r: &[f64; 4]) -> Option<Vec<f64>> {
        let m = self.jac.len();
        let w = &self.weights;
        // Normal equations, augmented: [JᵀWJ | −JᵀWr].
        let mut a: Vec<Vec<f64>> = (0..m)
            .map(|i| {
                let mut row: Vec<f64> = (0..m)
                    .map(|j| (0..4).map(|k| w[k] * self.jac[i][k] * self.jac[j][k]).sum())
                    .collect();
                row.push(-(0..4).map(|k| w[k] * self.jac[i][k] * r[k]).sum::<f64>());
                row
            })
            .collect();
        let scale = (0..m).map(|i| a[i][i].abs()).fold(0.0, f64::max);
        // Gaussian elimination with partial pivoting (m ≤ 4).
        for c in 0..m {
            let p = (c..m).max_by(|&x, &y| a[x][c].abs().total_cmp(&a[y][c].abs()))?;
            if a[p][c].abs() <= 1e-12 * scale || !a[p][c].is_finite() {
                return None;
            }
            a.swap(c, p);
            for i in c + 1..m {
                let f = a[i][c] / a[c][c];
                for j in c..=m {
                    a[i][j] -= f * a[c][j];
                }
            }
        }
        let mut x = vec![0.0; m];
        for i in (0..m).rev() {
            let s: f64 = (i + 1..m).map(|j| a[i][j] * x[j]).sum();
            x[i] = (a[i][m] - s) / a[i][i];
        }
        let longest = x.iter().fold(0.0f64, |l, v| l.max(v.abs()));
        if !longest.is_finite() {
            return None;
        }
        if longest > MAX_STEP {
            x.iter_mut().for_each(|v| *v *= MAX_STEP / longest);
        }
        Some(x)
    }

    /// Broyden's rank-one correction of the Jacobian by the step `dx` and the change of
    /// the residuals `dr`.
    fn update(&mut self, dx: &[f64], dr: &[f64; 4]) {
        let dd: f64 = dx.iter().map(|v| v * v).sum();
        if dd <= 0.0 || !dd.is_finite() {
            return;
        }
        let pred: [f64; 4] =
            std::array::from_fn(|k| (0..dx.len()).map(|j| self.jac[j][k] * dx[j]).sum());
        for (j, col) in self.jac.iter_mut().enumerate() {
            for k in 0..4 {
                col[k] += (dr[k] - pred[k]) * dx[j] / dd;
            }
        }
    }
}

/// The problem wrapper argmin needs: the residual map as an operator.
pub(super) struct Wrap<'a, R: Residuals>(pub(super) &'a R);

impl<R: Residuals> Operator for Wrap<'_, R> {
    type Param = Vec<f64>;
    type Output = Option<Scaled>;

    fn apply(&self, p: &Vec<f64>) -> std::result::Result<Option<Scaled>, Error> {
        self.0.scaled(p)
    }
}

impl<R: Residuals> Solver<Wrap<'_, R>, SearchState> for Secant {
    fn name(&self) -> &str {
        "secant"
    }

    fn init(
        &mut self,
        problem: &mut Problem<Wrap<'_, R>>,
        state: SearchState,
    ) -> std::result::Result<(SearchState, Option<KV>), Error> {
        let x0 = state
            .get_param()
            .cloned()
            .ok_or_else(|| Error::msg("the secant search needs a start"))?;
        let s = problem
            .apply(&x0)?
            .ok_or_else(|| Error::msg("the start is not a rigid solid"))?;
        self.best = Some((x0.clone(), s));
        Ok((state.param(x0).cost(s.cost), None))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<Wrap<'_, R>>,
        state: SearchState,
    ) -> std::result::Result<(SearchState, Option<KV>), Error> {
        let (xb, sb) = self
            .best
            .clone()
            .ok_or_else(|| Error::msg("not initialised"))?;
        let rb = residuals(&sb);
        let Some(dx) = self.step(&rb) else {
            return Ok((
                state.terminate_with(TerminationReason::SolverExit("singular".into())),
                None,
            ));
        };
        let x: Vec<f64> = xb.iter().zip(&dx).map(|(a, b)| a + b).collect();
        let Some(s) = problem.apply(&x)? else {
            // Outside the bounds or not rigid: Nelder-Mead takes over from the best point.
            return Ok((
                state.terminate_with(TerminationReason::SolverExit("left the region".into())),
                None,
            ));
        };
        let r = residuals(&s);
        let dr: [f64; 4] = std::array::from_fn(|k| r[k] - rb[k]);
        self.update(&dx, &dr);
        if s.cost < sb.cost {
            self.best = Some((x.clone(), s));
        }
        Ok((state.param(x).cost(s.cost), None))
    }

    fn terminate(&mut self, _state: &SearchState) -> TerminationStatus {
        match &self.best {
            Some((_, s)) if Secant::converged(&self.weights, s) => {
                TerminationStatus::Terminated(TerminationReason::SolverConverged)
            }
            _ => TerminationStatus::NotTerminated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::objective::{Weights, scale};
    use std::cell::Cell;

    /// The targets' σt/E and σc/E over 0.7: the proportional start.
    const E0: f64 = 300e6 / 400e9 / 0.7;
    const G0: f64 = 3.5e9 / 400e9 / 0.7;

    /// A model whose σt/E and σc/E are 10 % below and 30 % above the proportional
    /// model's at its start, with log-slopes 0.8 and 1.2 and cross-slopes 0.1 and 0.3.
    struct Toy {
        calls: Cell<usize>,
    }

    impl Residuals for Toy {
        fn scaled(&self, p: &[f64]) -> std::result::Result<Option<Scaled>, Error> {
            self.calls.set(self.calls.get() + 1);
            let (g, e) = (p[0].exp(), p[1].exp());
            let a = [
                1.0,
                1.0,
                0.9 * 0.7 * E0 * (e / E0).powf(0.8) * (g / G0).powf(0.1),
                1.3 * 0.7 * G0 * (g / G0).powf(1.2) * (e / E0).powf(0.3),
            ];
            let t = [400e9, 400e9, 300e6, 3.5e9];
            Ok(scale(&a, &t, &Weights([1.0; 4])))
        }
    }

    #[test]
    fn the_secant_reaches_a_model_that_is_not_proportional() {
        let toy = Toy {
            calls: Cell::new(0),
        };
        // The proportional start: ε_t = (σt/E)/0.7, 1 − γ = (σc/E)/0.7.
        let x0 = vec![G0.ln(), E0.ln()];
        let solver = Secant::new([1.0; 4], vec![3, 2]);
        let res = argmin::core::Executor::new(Wrap(&toy), solver)
            .configure(|s| s.param(x0).max_iters(8))
            .run()
            .unwrap();
        let best = res.state.get_best_param().unwrap().clone();
        let s = toy.scaled(&best).unwrap().unwrap();
        assert!(Secant::converged(&[1.0; 4], &s), "{:?}", s.rel_err);
        // The start is 10 % and 30 % off; the proportional Jacobian and Broyden's
        // updates get within 0.5 % in a few evaluations.
        assert!(toy.calls.get() <= 5, "{} evaluations", toy.calls.get());
    }

    #[test]
    fn a_singular_model_stops_the_search() {
        let s = Secant::new([1.0, 1.0, 0.0, 0.0], vec![3]);
        // σc carries no weight: the step is undefined.
        assert!(s.step(&[0.0, 0.0, 0.1, 0.1]).is_none());
    }
}
