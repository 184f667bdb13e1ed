//! Stage 2: argmin's Nelder-Mead over the free shape parameters, from a simplex around
//! the start. The cost function is the evaluator's memoised objective plus the penalties
//! of shapes outside the bounds or not rigid; the history and the progress bar live in
//! the observer.

use super::evaluator::Evaluator;
use super::history::History;
use super::objective::Scaled;
use super::secant::{Residuals, Secant, Wrap};
use super::shape::{Bounds, Free, ShapeParams};
use crate::error::{DemError, Result};
use argmin::core::observers::{Observe, ObserverMode};
use argmin::core::{CostFunction, Executor, KV, State};
use argmin::solver::neldermead::NelderMead;
use std::sync::{Arc, Mutex};

/// Cost of a shape whose packing is not a rigid solid or cannot be made.
const PENALTY_NOT_RIGID: f64 = 50.0;

/// Cost of a shape outside the bounds (plus the distance to them).
const PENALTY_OUT_OF_BOUNDS: f64 = 100.0;

/// The fit's progress on stderr (hidden without `FitOptions::progress`); clones share
/// their bar or their line clock.
#[derive(Clone)]
pub(super) enum Progress {
    /// Nothing shown.
    Off,
    /// A bar on a terminal.
    Bar(indicatif::ProgressBar),
    /// A line on stderr at most every [`PROGRESS_LINE_EVERY_S`] when stderr is not a
    /// terminal (a log file, a batch job), so that a long fit shows it is alive.
    Lines {
        prefix: String,
        clock: std::time::Instant,
        last: std::sync::Arc<std::sync::Mutex<Option<f64>>>,
    },
}

/// Seconds between two progress lines of a fit whose stderr is not a terminal.
pub(super) const PROGRESS_LINE_EVERY_S: f64 = 30.0;

impl Progress {
    /// A bar of `len` steps labelled `prefix` when stderr is a terminal, lines when it is
    /// not, or nothing when `show` is false.
    pub(super) fn new(show: bool, len: u64, prefix: String) -> Self {
        use std::io::IsTerminal;
        if !show {
            return Progress::Off;
        }
        if !std::io::stderr().is_terminal() {
            return Progress::Lines {
                prefix,
                clock: std::time::Instant::now(),
                last: std::sync::Arc::new(std::sync::Mutex::new(None)),
            };
        }
        let b = indicatif::ProgressBar::new(len);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos} evaluations, {elapsed}, {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_prefix(prefix);
        Progress::Bar(b)
    }

    /// Shows the evaluations and simulations so far and the best cost `best`.
    pub(super) fn update<const D: usize>(&self, evaluator: &Evaluator<D>, best: f64) {
        match self {
            Progress::Off => {}
            Progress::Bar(bar) => {
                bar.set_position(evaluator.evaluations() as u64);
                bar.set_message(format!(
                    "best J = {best:.4}, {} simulations",
                    evaluator.simulations()
                ));
            }
            Progress::Lines {
                prefix,
                clock,
                last,
            } => {
                let now = clock.elapsed().as_secs_f64();
                let mut last = last.lock().unwrap_or_else(|e| e.into_inner());
                if last.is_none_or(|t| now - t >= PROGRESS_LINE_EVERY_S) {
                    *last = Some(now);
                    eprintln!(
                        "{prefix}: {} evaluations, {} simulations, best J = {best:.4}, {now:.0} s",
                        evaluator.evaluations(),
                        evaluator.simulations()
                    );
                }
            }
        }
    }

    /// Removes the bar.
    pub(super) fn finish(&self) {
        if let Progress::Bar(b) = self {
            b.finish_and_clear();
        }
    }
}

/// What the search found.
pub(super) struct Found {
    /// The best shape (the start when the simplex found nothing better).
    pub(super) best: ShapeParams,
    /// Its closed-form scale and cost.
    pub(super) scaled: Scaled,
    /// The start as the optimiser saw it (exp(ln r) may differ from r in the last bit).
    pub(super) start: ShapeParams,
    /// Nelder-Mead iterations run.
    pub(super) iterations: u64,
}

/// The argmin problem: cost of a vector of the free shape parameters, with the start's
/// values of the others.
struct Problem<'a, const D: usize> {
    evaluator: &'a Evaluator<D>,
    bounds: Bounds,
    free: Free,
    base: ShapeParams,
}

impl<const D: usize> CostFunction for Problem<'_, D> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, p: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        let shape = ShapeParams::from_slice(p, self.free, self.base);
        let excess = self.bounds.excess(&shape);
        if excess > 0.0 || !p.iter().all(|v| v.is_finite()) {
            return Ok(PENALTY_OUT_OF_BOUNDS + excess);
        }
        match self.evaluator.score(shape) {
            Ok(Some(s)) => Ok(s.cost),
            Ok(None) => Ok(PENALTY_NOT_RIGID),
            Err(e) => Err(argmin::core::Error::msg(e.to_string())),
        }
    }
}

/// The observer: one history row per Nelder-Mead iteration (the best shape so far),
/// written to the history CSV at once, so that a killed fit leaves a complete history,
/// and the progress bar.
struct Observer<const D: usize> {
    evaluator: Arc<Evaluator<D>>,
    history: Arc<Mutex<History>>,
    progress: Progress,
    free: Free,
    base: ShapeParams,
    /// The history's stage names of the initial state and of the iterations.
    stages: [&'static str; 2],
}

type NmState = argmin::core::IterState<Vec<f64>, (), (), (), (), f64>;

impl<const D: usize> Observer<D> {
    /// Appends the best shape of `state` to the history and rewrites the file.
    fn record(
        &mut self,
        state: &NmState,
        stage: &str,
    ) -> std::result::Result<(), argmin::core::Error> {
        self.progress.update(&self.evaluator, state.get_best_cost());
        let Some(p) = state.get_best_param() else {
            return Ok(());
        };
        let shape = ShapeParams::from_slice(p, self.free, self.base);
        let s = self.evaluator.scored(shape);
        let row = self.evaluator.row(stage, state.get_iter(), shape, s);
        let mut h = self.history.lock().unwrap_or_else(|e| e.into_inner());
        h.push(row);
        h.write()
            .map_err(|e| argmin::core::Error::msg(e.to_string()))
    }
}

impl<const D: usize> Observe<NmState> for Observer<D> {
    /// The initial simplex, evaluated.
    fn observe_init(
        &mut self,
        _name: &str,
        state: &NmState,
        _kv: &KV,
    ) -> std::result::Result<(), argmin::core::Error> {
        self.record(state, self.stages[0])
    }

    fn observe_iter(
        &mut self,
        state: &NmState,
        _kv: &KV,
    ) -> std::result::Result<(), argmin::core::Error> {
        self.record(state, self.stages[1])
    }
}

/// Runs the search from `start` for at most `max_iters` iterations. With none (quick),
/// the start alone is scored: the chart's point with its closed-form β. A fit of model
/// options runs the secant search first ([`super::secant`]) and Nelder-Mead only from
/// where that stops short of its tolerance; the other fits run Nelder-Mead.
pub(super) fn search<const D: usize>(
    evaluator: &Arc<Evaluator<D>>,
    bounds: Bounds,
    free: Free,
    start: ShapeParams,
    max_iters: u64,
    history: &Arc<Mutex<History>>,
    progress: &Progress,
) -> Result<Found> {
    let x0 = start.to_vec(free);
    // The start as the optimiser sees it, so that its evaluation is shared through the
    // memo.
    let start = ShapeParams::from_slice(&x0, free, start);
    let base = Base {
        evaluator,
        bounds,
        free,
        start,
        history,
        progress,
    };
    let (mut best, iterations) = if max_iters == 0 {
        (start, 0)
    } else if let Some(roles) = secant_roles(free) {
        let (x, iters, converged) = base.secant(&x0, roles, max_iters.min(SECANT_MAX_ITERS))?;
        // Nelder-Mead gets the level's iterations the secant search left.
        let left = max_iters.saturating_sub(iters);
        if converged || left == 0 {
            (ShapeParams::from_slice(&x, free, start), iters)
        } else {
            let (x, more) = base.nelder_mead(&x, left)?;
            (ShapeParams::from_slice(&x, free, start), iters + more)
        }
    } else {
        let (x, iters) = base.nelder_mead(&x0, max_iters)?;
        (ShapeParams::from_slice(&x, free, start), iters)
    };
    let mut best_scaled = evaluator.score(best)?;
    let start_scaled = evaluator.score(start)?;
    if max_iters == 0 {
        let mut h = history.lock().unwrap_or_else(|e| e.into_inner());
        h.push(evaluator.row("start", 0, start, start_scaled));
        h.write()?;
    }
    // The search can only improve on the start; keep the start if it was better.
    if let (Some(b), Some(s0)) = (best_scaled, start_scaled)
        && s0.cost < b.cost
    {
        best = start;
        best_scaled = Some(s0);
    }
    let scaled = best_scaled.ok_or_else(|| {
        DemError::Packing(format!(
            "the fit ended on a shape that is not a rigid solid ({best:?})"
        ))
    })?;
    Ok(Found {
        best,
        scaled,
        start,
        iterations,
    })
}

/// Secant iterations before Nelder-Mead takes over (each is one evaluation).
const SECANT_MAX_ITERS: u64 = 4;

/// The targets the free coordinates move in proportion (σc for ln(1 − γ), σt for ln ε_t),
/// in the vector's order: Some only for a fit of model options, whose free coordinates
/// are exactly those.
fn secant_roles(free: Free) -> Option<Vec<usize>> {
    if free.theta || free.ratio || !free.strain {
        return None;
    }
    let mut roles = Vec::with_capacity(2);
    if free.gamma {
        roles.push(3);
    }
    roles.push(2);
    Some(roles)
}

/// What both searches share.
struct Base<'a, const D: usize> {
    evaluator: &'a Arc<Evaluator<D>>,
    bounds: Bounds,
    free: Free,
    start: ShapeParams,
    history: &'a Arc<Mutex<History>>,
    progress: &'a Progress,
}

impl<const D: usize> Base<'_, D> {
    fn observer(&self, stages: [&'static str; 2]) -> Observer<D> {
        Observer {
            evaluator: self.evaluator.clone(),
            history: self.history.clone(),
            progress: self.progress.clone(),
            free: self.free,
            base: self.start,
            stages,
        }
    }

    /// The optimiser's error as the fit's: an interruption where a stop was requested.
    fn failed(&self, e: argmin::core::Error) -> DemError {
        if self.evaluator.stop.requested() {
            DemError::Interrupted("during the search".into())
        } else {
            DemError::Numerical(format!("the optimiser failed: {e}"))
        }
    }

    /// The secant search from `x0` (see [`super::secant`]): its best vector, its
    /// iterations and whether it converged.
    fn secant(
        &self,
        x0: &[f64],
        roles: Vec<usize>,
        max_iters: u64,
    ) -> Result<(Vec<f64>, u64, bool)> {
        // The start is scored here, so that an error of the samples themselves is
        // returned as that error.
        self.evaluator
            .score(ShapeParams::from_slice(x0, self.free, self.start))?;
        let weights = self.evaluator.weights.0;
        let res = Executor::new(Wrap(self), Secant::new(weights, roles))
            .configure(|s| s.param(x0.to_vec()).max_iters(max_iters))
            .add_observer(self.observer(["secant", "secant"]), ObserverMode::Always)
            .run()
            .map_err(|e| self.failed(e))?;
        let best = best_or(&res.state, x0);
        let shape = ShapeParams::from_slice(&best, self.free, self.start);
        let converged = self
            .evaluator
            .scored(shape)
            .is_some_and(|s| Secant::converged(&weights, &s));
        Ok((best, res.state.get_iter(), converged))
    }

    /// Nelder-Mead from a simplex around `x0`: its best vector and iterations.
    fn nelder_mead(&self, x0: &[f64], max_iters: u64) -> Result<(Vec<f64>, u64)> {
        let (evaluator, free, bounds) = (self.evaluator, self.free, self.bounds);
        let around = ShapeParams::from_slice(x0, free, self.start);
        let simplex = simplex(x0, free, around, bounds);
        // The initial simplex is evaluated here (the memo shares the results with the
        // optimiser), so that an error of the samples themselves, for example a sample too
        // small for its platens, is returned as an error: argmin's Nelder-Mead unwraps the
        // costs of its initial vertices.
        for v in &simplex {
            let shape = ShapeParams::from_slice(v, free, self.start);
            if bounds.excess(&shape) == 0.0 && v.iter().all(|x| x.is_finite()) {
                evaluator.score(shape)?;
            }
        }
        let solver = NelderMead::new(simplex)
            .with_sd_tolerance(1e-4)
            .map_err(|e| DemError::Numerical(e.to_string()))?;
        let problem = Problem {
            evaluator,
            bounds,
            free,
            base: self.start,
        };
        let res = Executor::new(problem, solver)
            .configure(|s| s.max_iters(max_iters))
            .add_observer(
                self.observer(["simplex", "nelder-mead"]),
                ObserverMode::Always,
            )
            .run()
            .map_err(|e| self.failed(e))?;
        Ok((best_or(&res.state, x0), res.state.get_iter()))
    }
}

/// The best vector a search's state holds, or `x0` where it holds none.
fn best_or(state: &NmState, x0: &[f64]) -> Vec<f64> {
    state
        .get_best_param()
        .cloned()
        .unwrap_or_else(|| x0.to_vec())
}

impl<const D: usize> Residuals for Base<'_, D> {
    fn scaled(&self, p: &[f64]) -> std::result::Result<Option<Scaled>, argmin::core::Error> {
        let shape = ShapeParams::from_slice(p, self.free, self.start);
        if self.bounds.excess(&shape) > 0.0 || !p.iter().all(|v| v.is_finite()) {
            return Ok(None);
        }
        self.evaluator
            .score(shape)
            .map_err(|e| argmin::core::Error::msg(e.to_string()))
    }
}

/// The initial simplex around `x0`: one vertex per free parameter, each moved along its
/// own axis, by half a chart cell in Θ (0.01, inward at the upper bound), a factor 1.5 in
/// α/β and 0.04 in γ; the options' ε_t and 1 − γ by 10 %, about twice the start's error
/// on the SiC trial card.
fn simplex(x0: &[f64], free: Free, start: ShapeParams, bounds: Bounds) -> Vec<Vec<f64>> {
    let dtheta = if start.theta + 0.01 <= bounds.theta[1] {
        0.01
    } else {
        -0.01
    };
    let mut steps = Vec::with_capacity(4);
    if free.theta {
        steps.push(dtheta);
    }
    if free.ratio {
        steps.push(1.5f64.ln());
    }
    if free.gamma {
        steps.push(if free.log_gamma() { 1.1f64.ln() } else { -0.04 });
    }
    if free.strain {
        steps.push(1.1f64.ln());
    }
    let mut simplex = vec![x0.to_vec(); x0.len() + 1];
    for (k, d) in steps.into_iter().enumerate() {
        simplex[k + 1][k] += d;
    }
    simplex
}
