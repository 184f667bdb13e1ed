//! Stage 2: argmin's Nelder-Mead over the free shape parameters, from a simplex around
//! the start. The cost function is the evaluator's memoised objective plus the penalties
//! of shapes outside the bounds or not rigid; the history and the progress bar live in
//! the observer.

use super::evaluator::Evaluator;
use super::history::History;
use super::objective::Scaled;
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
        self.record(state, "simplex")
    }

    fn observe_iter(
        &mut self,
        state: &NmState,
        _kv: &KV,
    ) -> std::result::Result<(), argmin::core::Error> {
        self.record(state, "nelder-mead")
    }
}

/// Runs the search from `start` for at most `max_iters` iterations. With none (quick),
/// the start alone is scored: the chart's point with its closed-form β.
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
    let (mut best, iterations) = if max_iters == 0 {
        (start, 0)
    } else {
        let simplex = simplex(&x0, free, start, bounds);
        // The initial simplex is evaluated here (the memo shares the results with the
        // optimiser), so that an error of the samples themselves, for example a sample too
        // small for its platens, is returned as an error: argmin's Nelder-Mead unwraps the
        // costs of its initial vertices.
        for v in &simplex {
            let shape = ShapeParams::from_slice(v, free, start);
            if bounds.excess(&shape) == 0.0 && v.iter().all(|x| x.is_finite()) {
                evaluator.score(shape)?;
            }
        }
        let solver = NelderMead::new(simplex)
            .with_sd_tolerance(1e-4)
            .map_err(|e| DemError::Numerical(e.to_string()))?;
        let observer = Observer {
            evaluator: evaluator.clone(),
            history: history.clone(),
            progress: progress.clone(),
            free,
            base: start,
        };
        let problem = Problem {
            evaluator,
            bounds,
            free,
            base: start,
        };
        let res = Executor::new(problem, solver)
            .configure(|s| s.max_iters(max_iters))
            .add_observer(observer, ObserverMode::Always)
            .run()
            .map_err(|e| {
                if evaluator.stop.requested() {
                    DemError::Interrupted("during the search".into())
                } else {
                    DemError::Numerical(format!("the optimiser failed: {e}"))
                }
            })?;
        let best_vec = res
            .state
            .get_best_param()
            .cloned()
            .unwrap_or_else(|| x0.clone());
        (
            ShapeParams::from_slice(&best_vec, free, start),
            res.state.get_iter(),
        )
    };
    let mut best_scaled = evaluator.score(best)?;
    let start_scaled = evaluator.score(start)?;
    if max_iters == 0 {
        let mut h = history.lock().unwrap_or_else(|e| e.into_inner());
        h.push(evaluator.row("start", 0, start, start_scaled));
        h.write()?;
    }
    // The simplex can only improve on the start; keep the start if it was better.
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
