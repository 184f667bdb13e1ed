//! Evaluations of a shape: both quasi-static tests on every realisation, the packings
//! made once per (Θ, seed), and the objective memoised per shape. The cost of a shape is
//! a deterministic function of it (common random numbers); progress and history are the
//! observer's (see [`super::search`]).

use super::BETA_REF;
use super::history::Row;
use super::log::{EvalLog, Outcome, Record};
use super::objective::{Scaled, Weights, scale};
use super::shape::ShapeParams;
use crate::dim::Vector;
use crate::error::{DemError, Result};
use crate::loading::{self, Curve, LoadSpec, TestKind};
use crate::model::ModelOptions;
use crate::packing::{Packing, PackingSpec, Protocol, Shape};
use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// The results of one shape at one β: the curves of each test, per realisation.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// The shape.
    pub shape: ShapeParams,
    /// β (Pa) it ran at.
    pub beta: f64,
    /// The tension curve of each realisation (packing seeds seed, seed + 1, …).
    pub tension: Vec<Curve>,
    /// The compression curve of each of the first `compression.len()` realisations (the
    /// size check runs fewer compression tests than tension tests:
    /// [`super::size_check_compression_realizations`]).
    pub compression: Vec<Curve>,
}

impl Evaluation {
    /// E_t, E_c, σt, σc (Pa) of each realisation of its test ([`loading::analyse`]).
    pub fn values(&self) -> [Vec<f64>; 4] {
        // Each curve analysed once: (E, σ) per realisation.
        let read = |curves: &[Curve]| -> (Vec<f64>, Vec<f64>) {
            curves
                .iter()
                .map(|c| {
                    let a = loading::analyse(c);
                    (a.youngs_modulus_pa, a.strength_pa)
                })
                .unzip()
        };
        let ((e_t, s_t), (e_c, s_c)) = (read(&self.tension), read(&self.compression));
        [e_t, e_c, s_t, s_c]
    }

    /// Means and sample standard deviations over realisations (Pa) of E_t, E_c, σt, σc.
    pub fn mean_std(&self) -> ([f64; 4], [f64; 4]) {
        let v = self.values();
        let mut m = [0.0; 4];
        let mut s = [0.0; 4];
        for k in 0..4 {
            (m[k], s[k]) = crate::stats::mean_std(&v[k]);
        }
        (m, s)
    }

    /// Particles per sample (`n` where no test ran).
    pub fn n_or(&self, n: usize) -> usize {
        self.tension.first().map_or(n, |c| c.n)
    }

    /// The readings of its `dim`-dimensional tests that no isotropic elastic solid gives
    /// ([`loading::flags`]), in words, with the packing seed of each (realisation k has
    /// seed `first_seed` + k). The means include them.
    pub fn flagged(&self, first_seed: u64, dim: usize) -> Vec<String> {
        let mut out = Vec::new();
        for (name, curves) in [
            ("tension", &self.tension),
            ("compression", &self.compression),
        ] {
            for (k, curve) in curves.iter().enumerate() {
                for f in loading::flags(&loading::analyse(curve), dim) {
                    out.push(format!(
                        "{name} at N = {}, seed {}: {f}",
                        curve.n,
                        first_seed + k as u64
                    ));
                }
            }
        }
        out
    }

    /// Mean and sample standard deviation over realisations of Poisson's ratio
    /// (dimensionless) of the tension and of the compression tests: each test's elastic
    /// probe, on the middle third ([`loading::analyse`]).
    pub fn poissons_ratios(&self) -> [(f64, f64); 2] {
        let nu = |curves: &[Curve]| {
            crate::stats::mean_std(
                &curves
                    .iter()
                    .map(|c| loading::analyse(c).poissons_ratio)
                    .collect::<Vec<_>>(),
            )
        };
        [nu(&self.tension), nu(&self.compression)]
    }
}

/// What an evaluation runs: the samples and the tests' settings.
#[derive(Clone, Copy, Debug)]
pub(super) struct Samples {
    /// Particles per sample.
    pub(super) n: usize,
    /// Realisations (packing seeds seed, seed + 1, …) of the tension test.
    pub(super) realizations: usize,
    /// Realisations of the compression test: the first `compression_realizations` of
    /// the tension test's packings (at most `realizations`).
    pub(super) compression_realizations: usize,
    /// Seed of the first realisation.
    pub(super) seed: u64,
    /// Packing protocol.
    pub(super) protocol: Protocol,
    /// Edge length of the square or cubic sample (m).
    pub(super) size: f64,
    /// Mass density (kg/m³).
    pub(super) density: f64,
    /// The tension and compression test settings.
    pub(super) load: [LoadSpec; 2],
    /// The model options (a shape's ε_t replaces their tensile criterion).
    pub(super) model: ModelOptions,
}

/// Runs and scores shapes on one set of [`Samples`], with the caches and counters of a
/// fit.
pub(super) struct Evaluator<const D: usize> {
    /// What every evaluation runs.
    pub(super) samples: Samples,
    /// The stop request every test polls.
    pub(super) stop: crate::stop::StopFlag,
    targets: [f64; 4],
    pub(super) weights: Weights,
    packings: Mutex<HashMap<(u64, u64), Arc<Packing<D>>>>,
    memo: Mutex<HashMap<[u64; 4], Option<Scaled>>>,
    simulations: AtomicUsize,
    evaluations: AtomicUsize,
    start: Instant,
    /// The evaluation log the evaluations are replayed from and appended to (None: no
    /// log).
    pub(super) log: Option<Arc<EvalLog>>,
    /// Shapes the search refused because a test of theirs failed numerically (see
    /// [`refusal`]), in plain words, in the order they were met.
    refused: Mutex<Vec<String>>,
}

/// Whether an evaluation's error only refuses its shape: a numerical failure of one
/// quasi-static test (a relaxation that diverged, or the blow-up guard) marks that shape
/// infeasible for the search, as a packing that is not rigid does, and the fit goes on;
/// every other error (files, settings) stops the fit. The fitted shape itself is rerun
/// in stage 3, where any error stops the fit, so a card never rests on a failed test.
pub(super) fn refusal(e: DemError) -> std::result::Result<String, DemError> {
    match e {
        DemError::Numerical(msg) => Ok(msg),
        e => Err(e),
    }
}

impl<const D: usize> Evaluator<D> {
    /// An evaluator of `samples` against `targets` (Pa) with `weights`, whose tests stop
    /// at `stop`, replaying and logging its evaluations in `log`; its clock starts now.
    pub(super) fn new(
        samples: Samples,
        targets: [f64; 4],
        weights: Weights,
        stop: crate::stop::StopFlag,
        log: Option<Arc<EvalLog>>,
    ) -> Self {
        Evaluator {
            samples,
            stop,
            log,
            targets,
            weights,
            packings: Mutex::new(HashMap::new()),
            memo: Mutex::new(HashMap::new()),
            simulations: AtomicUsize::new(0),
            evaluations: AtomicUsize::new(0),
            start: Instant::now(),
            refused: Mutex::new(Vec::new()),
        }
    }

    /// The packing of (Θ, seed), made once.
    fn packing(&self, theta: f64, seed: u64) -> Result<Arc<Packing<D>>> {
        let key = (theta.to_bits(), seed);
        if let Some(p) = self
            .packings
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&key)
        {
            return Ok(p.clone());
        }
        let size = Vector::<D>::repeat(self.samples.size);
        let spec = PackingSpec {
            theta,
            protocol: self.samples.protocol,
            seed,
        };
        let p = Arc::new(Packing::<D>::generate(
            &Shape::sized_box(size),
            self.samples.n,
            &spec,
        )?);
        p.check_rigid()?;
        self.packings
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(key, p.clone());
        Ok(p)
    }

    /// Runs both tests on every realisation at (shape, β), or replays them from the
    /// evaluation log. None when the packing is not a rigid solid or cannot be made.
    pub(super) fn evaluate(&self, shape: ShapeParams, beta: f64) -> Result<Option<Evaluation>> {
        let Some(log) = &self.log else {
            let sims = AtomicUsize::new(0);
            let r = self.run_tests(shape, beta, &sims);
            self.simulations
                .fetch_add(sims.into_inner(), Ordering::Relaxed);
            return r;
        };
        let key = super::log::key(&format!("{:?} {:?}", self.samples, shape), beta);
        if let Some(rec) = log.get(key) {
            self.simulations
                .fetch_add(rec.simulations, Ordering::Relaxed);
            return match rec.outcome {
                Outcome::Done {
                    tension,
                    compression,
                } => Ok(Some(Evaluation {
                    shape,
                    beta,
                    tension,
                    compression,
                })),
                Outcome::NotSolid => Ok(None),
                Outcome::Refused(m) => Err(DemError::Numerical(m)),
            };
        }
        let sims = AtomicUsize::new(0);
        let r = self.run_tests(shape, beta, &sims);
        let simulations = sims.into_inner();
        self.simulations.fetch_add(simulations, Ordering::Relaxed);
        let outcome = match &r {
            Ok(Some(ev)) => Outcome::Done {
                tension: ev.tension.clone(),
                compression: ev.compression.clone(),
            },
            Ok(None) => Outcome::NotSolid,
            Err(DemError::Numerical(m)) => Outcome::Refused(m.clone()),
            // A stop request, files, settings: nothing to reuse.
            Err(_) => return r,
        };
        log.append(Record {
            key,
            simulations,
            outcome,
        })?;
        r
    }

    /// Runs the tension test on every realisation and the compression test on the first
    /// `compression_realizations` at (shape, β), counting them in `sims`.
    fn run_tests(
        &self,
        shape: ShapeParams,
        beta: f64,
        sims: &AtomicUsize,
    ) -> Result<Option<Evaluation>> {
        let nc = self
            .samples
            .compression_realizations
            .min(self.samples.realizations);
        // Realisation by realisation, tension then compression: the costly compression
        // tests are spread over the threads from the start.
        let tasks: Vec<(usize, TestKind)> = (0..self.samples.realizations)
            .flat_map(|k| {
                [TestKind::Tension, TestKind::Compression]
                    .into_iter()
                    .filter(move |&t| t == TestKind::Tension || k < nc)
                    .map(move |t| (k, t))
            })
            .collect();
        let size = Vector::<D>::repeat(self.samples.size);
        // Spread over the ranks of an MPI job and this rank's threads.
        let runs: Vec<Result<Option<Curve>>> = crate::cluster::map(&tasks, |&(k, kind)| {
            let p = match self.packing(shape.theta, self.samples.seed + k as u64) {
                Ok(p) => p,
                Err(DemError::NotRigid { .. } | DemError::Packing(_)) => return Ok(None),
                Err(e) => return Err(e),
            };
            let mut sys = p.to_system_with(
                shape.alpha_over_beta * beta,
                beta,
                shape.gamma,
                self.samples.density,
                shape.options(self.samples.model),
            )?;
            sys.stop = self.stop.clone();
            let load = &self.samples.load[usize::from(kind == TestKind::Compression)];
            let c = loading::run(&mut sys, Vector::<D>::zeros(), size, load)?;
            Ok(Some(c))
        })?;
        // The tests that ran to the end, counted from the results, which every rank holds.
        let ran = runs.iter().filter(|r| matches!(r, Ok(Some(_)))).count();
        sims.fetch_add(ran, Ordering::Relaxed);
        let mut curves: Vec<Option<Curve>> = Vec::new();
        for r in runs {
            curves.push(r?);
        }
        if curves.iter().any(|c| c.is_none()) {
            return Ok(None);
        }
        let (mut tension, mut compression) = (Vec::new(), Vec::new());
        for (c, &(_, kind)) in curves.into_iter().flatten().zip(&tasks) {
            match kind {
                TestKind::Tension => tension.push(c),
                TestKind::Compression => compression.push(c),
            }
        }
        Ok(Some(Evaluation {
            shape,
            beta,
            tension,
            compression,
        }))
    }

    /// The mean Poisson's ratio of the elastic probes of the tension test (one
    /// relaxation at a small strain, no increment) of `shape` with angle stiffness
    /// `kappa`, over the realisations (dimensionless). A packing that is not a rigid
    /// solid is an error: the fit's start must be one.
    pub(super) fn probe_poissons_ratio(&self, shape: ShapeParams, kappa: f64) -> Result<f64> {
        let size = Vector::<D>::repeat(self.samples.size);
        let model = ModelOptions {
            angle_stiffness: kappa,
            ..self.samples.model
        };
        // The probe alone: the first increment lies beyond the largest strain.
        let load = LoadSpec {
            max_strain: 1e-12,
            ..self.samples.load[0]
        };
        let seeds: Vec<u64> = (0..self.samples.realizations as u64)
            .map(|k| self.samples.seed + k)
            .collect();
        let nus: Vec<f64> = crate::cluster::map(&seeds, |&seed| {
            let p = self.packing(shape.theta, seed)?;
            let mut sys = p.to_system_with(
                shape.alpha_over_beta * BETA_REF,
                BETA_REF,
                shape.gamma,
                self.samples.density,
                shape.options(model),
            )?;
            sys.stop = self.stop.clone();
            let c = loading::run(&mut sys, Vector::<D>::zeros(), size, &load)?;
            Ok(c.probe_poissons_ratio)
        })?
        .into_iter()
        .collect::<Result<_>>()?;
        Ok(nus.iter().sum::<f64>() / nus.len() as f64)
    }

    /// The objective of a shape (memoised): the closed-form scale and its cost.
    pub(super) fn score(&self, shape: ShapeParams) -> Result<Option<Scaled>> {
        if let Some(s) = self
            .memo
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&shape.key())
        {
            return Ok(*s);
        }
        let s = match self.evaluate(shape, BETA_REF) {
            Ok(ev) => ev.and_then(|ev| {
                let (m, _) = ev.mean_std();
                scale(&m.map(|v| v / BETA_REF), &self.targets, &self.weights)
            }),
            Err(e) => {
                let msg = refusal(e)?;
                self.refused
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .push(format!(
                        "Θ = {:.5}, α/β = {:.4}, γ = {:.5}{}: {msg}",
                        shape.theta,
                        shape.alpha_over_beta,
                        shape.gamma,
                        shape
                            .tensile_strain
                            .map_or(String::new(), |e| format!(", ε_t = {e:.4e}"))
                    ));
                None
            }
        };
        self.memo
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(shape.key(), s);
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        Ok(s)
    }

    pub(super) fn row(&self, stage: &str, iter: u64, shape: ShapeParams, s: Option<Scaled>) -> Row {
        Row {
            stage: stage.to_string(),
            iteration: iter,
            evaluations: self.evaluations.load(Ordering::Relaxed),
            simulations: self.simulations.load(Ordering::Relaxed),
            seconds: self.start.elapsed().as_secs_f64(),
            shape,
            scaled: s,
        }
    }

    /// The memoised objective of a shape already scored (None: not scored, or not a
    /// rigid solid).
    pub(super) fn scored(&self, shape: ShapeParams) -> Option<Scaled> {
        self.memo
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&shape.key())
            .copied()
            .flatten()
    }

    /// Quasi-static tests run so far.
    pub(super) fn simulations(&self) -> usize {
        self.simulations.load(Ordering::Relaxed)
    }

    /// Counts `n` tests run by another evaluator (the checks) as this one's.
    pub(super) fn add_simulations(&self, n: usize) {
        self.simulations.fetch_add(n, Ordering::Relaxed);
    }

    /// Shapes scored so far.
    pub(super) fn evaluations(&self) -> usize {
        self.evaluations.load(Ordering::Relaxed)
    }

    /// Wall time since the evaluator was made (s).
    pub(super) fn seconds(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// The shapes refused so far, in the order they were met.
    pub(super) fn refused(&self) -> Vec<String> {
        self.refused
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }
}
