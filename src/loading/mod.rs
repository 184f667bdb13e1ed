//! Quasi-static uniaxial tension and compression tests: the calibration driver (the
//! paper's "uni-axial, quasi-static load simulations").
//!
//! Protocol (MODEL.md, standard in bonded-particle work):
//! 1. a layer of thickness `platen_r0`·R0 at each loading face is a platen: its axial
//!    coordinates are prescribed, and it either slides freely across the axis
//!    ([`Platens::Frictionless`], the default, as the frictionless walls of a PFC test) or
//!    is clamped ([`Platens::Clamped`]); lateral faces are free;
//! 2. each strain increment moves the top platen, moves the free particles by the elastic
//!    response of the previous increment (the first increment: the elastic probe's,
//!    scaled; the affine map for a particle whose response departs from it by more than
//!    [`PREDICTOR_MAX_DEVIATION_R0`]·R0) and relaxes them by Newton's method on the
//!    energy ([`Solver::Newton`], `engine::newton`, the default of [`LoadSpec::new`]) or
//!    with FIRE ([`Solver::Fire`]: displacement cap, largest step from the current
//!    stiffness), to the force tolerance;
//! 3. bonds meeting a failure criterion are broken and the sample relaxed again, until no
//!    bond breaks: an avalanche is resolved at fixed strain;
//! 4. strain, platen stress, broken bonds and energies are recorded;
//! 5. the test stops once the stress has fallen below `stop_fraction` of its peak, once
//!    the strain has passed `peak_strain_factor` times the strain at the peak (after
//!    damage), or at `max_strain`.
//!
//! Strains and stresses are reported as positive magnitudes in both tests.

mod curve;

pub use curve::{CurveSummary, Flag, GAUGE_PLATEN_FACTOR, analyse, flags};

use crate::dim::{self, Vector};
use crate::engine::fire::FireParams;
use crate::engine::{AxisLock, DEFAULT_DT_FACTOR, System};
use crate::error::{DemError, Result};
use serde::{Deserialize, Serialize};

/// Which test.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum TestKind {
    /// Uniaxial tension.
    Tension,
    /// Uniaxial compression.
    Compression,
}

impl TestKind {
    /// +1 for tension, −1 for compression: the sign of the platen displacement.
    pub fn sign(&self) -> f64 {
        match self {
            TestKind::Tension => 1.0,
            TestKind::Compression => -1.0,
        }
    }

    /// The name, as on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            TestKind::Tension => "tension",
            TestKind::Compression => "compression",
        }
    }
}

/// How the platens hold the sample's loading faces.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Platens {
    /// Axial coordinates prescribed, lateral motion free: a uniaxial stress state, as
    /// lubricated platens aim for and as PFC's frictionless walls give.
    #[default]
    Frictionless,
    /// Every coordinate prescribed: the platens stop the faces' lateral expansion, which
    /// confines the sample's ends.
    Clamped,
}

impl Platens {
    /// The name, as on the command line and in files.
    pub fn name(&self) -> &'static str {
        match self {
            Platens::Frictionless => "frictionless",
            Platens::Clamped => "clamped",
        }
    }
}

/// The relaxation that brings each increment (and each round of breaks) to equilibrium.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
    clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum Solver {
    /// FIRE dynamic relaxation (`engine::fire`): first-order, cheap per iteration, its
    /// iteration count grows with the network's condition number. `Default` (what a file
    /// without the field was made with); [`LoadSpec::new`] takes Newton.
    #[default]
    Fire,
    /// Newton's method on the energy with the exact sparse Hessian (`engine::newton`),
    /// FIRE finishing where Newton fails to descend.
    Newton,
}

impl Solver {
    /// The name, as on the command line and in files.
    pub fn name(&self) -> &'static str {
        match self {
            Solver::Fire => "fire",
            Solver::Newton => "newton",
        }
    }
}

/// Settings of a quasi-static test. The accuracy knobs are `strain_increment` and
/// `f_tol_rel` (see `dem-fit study accuracy`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct LoadSpec {
    /// Tension or compression.
    pub kind: TestKind,
    /// Strain per increment (dimensionless).
    pub strain_increment: f64,
    /// Force tolerance of the relaxations (Newton's and FIRE's: the largest force on a
    /// mobile particle) relative to β·R0² (the force of a bond strained by 1/(2·R0)·R0).
    pub f_tol_rel: f64,
    /// Stop when the stress has fallen below this fraction of its peak (after bonds have
    /// broken); 0 runs to `max_strain`.
    pub stop_fraction: f64,
    /// Stop once bonds have broken and the strain exceeds this multiple of the strain at
    /// the peak so far; 0 switches the rule off. A later peak beyond that strain is not
    /// recorded: it would belong to a sample that is no longer one brittle solid.
    #[serde(default)]
    pub peak_strain_factor: f64,
    /// Stop at this strain at the latest.
    pub max_strain: f64,
    /// Platen thickness in units of R0.
    pub platen_r0: f64,
    /// How the platens hold the loading faces.
    #[serde(default)]
    pub platens: Platens,
    /// FIRE iteration limit per relaxation.
    pub max_fire_iter: usize,
    /// Start each increment from the previous increment's elastic response (true, the
    /// default) instead of the affine map. It changes the cost, not the minimum.
    #[serde(default = "yes")]
    pub predictor: bool,
    /// The relaxation (a file without the field reads as FIRE, as it was made).
    #[serde(default)]
    pub solver: Solver,
    /// Locate the test's first break between two increments and record the state just
    /// before it (true for new tests; a file without the field reads as false, as it was
    /// made). In brittle tension the first break starts the avalanche, so the peak lies
    /// there and not on the increment grid, which would miss it by up to one increment.
    #[serde(default)]
    pub locate_first_break: bool,
    /// Apply the stop rule of `stop_fraction` to every relaxed state inside an
    /// increment's avalanche, not only at its end (true for new tests; a file without the
    /// field reads as false, as it was made, and a false one is not written). Once a round
    /// of breaks leaves the stress below `stop_fraction` of the peak, that state is the
    /// curve's last point (its `broken_bonds` those broken so far) and the rest of the
    /// collapse is not resolved: it changes no peak, and in a brittle compression test
    /// the final collapse is the dearest part (docs/performance.md).
    #[serde(default, skip_serializing_if = "is_false")]
    pub stop_in_avalanche: bool,
}

fn yes() -> bool {
    true
}

fn is_false(b: &bool) -> bool {
    !*b
}

impl LoadSpec {
    /// Default settings for a test (chosen from `dem-fit study accuracy` and `dem-fit
    /// study paired`, see docs/calibration.md). The force tolerance 2·10⁻⁴
    /// changes no mean strength measurably against 10⁻⁵ (16 paired seeds) and saves
    /// 16-28 % of the iterations. Against a stop fraction of 0.3, 0.6 changes one
    /// strength in 88 paired samples (2D and 3D cards and the default sample) and saves
    /// 16-35 % of the 2D tension iterations. The relaxation is Newton's: on 16 paired
    /// seeds of the SiC card it gives FIRE's strengths and moduli to 0.02 % in 4× less
    /// time (docs/performance.md).
    pub fn new(kind: TestKind) -> Self {
        LoadSpec {
            kind,
            strain_increment: 2e-4,
            f_tol_rel: 2e-4,
            stop_fraction: 0.6,
            peak_strain_factor: 2.0,
            max_strain: match kind {
                TestKind::Tension => 0.1,
                TestKind::Compression => 0.3,
            },
            platen_r0: 2.0,
            platens: Platens::default(),
            max_fire_iter: 20_000,
            predictor: true,
            solver: Solver::Newton,
            locate_first_break: true,
            stop_in_avalanche: true,
        }
    }

    /// These settings for another test: `kind` and that test's default `max_strain`,
    /// everything else (tolerance, increment, platens, stop rules) kept.
    pub fn with_kind(self, kind: TestKind) -> Self {
        LoadSpec {
            kind,
            max_strain: LoadSpec::new(kind).max_strain,
            ..self
        }
    }

    /// Checks the settings, naming the offending one.
    pub fn validate(&self) -> Result<()> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(DemError::invalid(name, v, "a positive number"))
            }
        };
        pos("strain_increment", self.strain_increment)?;
        pos("f_tol_rel", self.f_tol_rel)?;
        pos("max_strain", self.max_strain)?;
        pos("platen_r0", self.platen_r0)?;
        // Bounds that keep a test finite: at most MAX_INCREMENTS increments, and
        // tolerances a relaxation can meet in f64.
        if !(1e-7..=0.05).contains(&self.strain_increment) {
            return Err(DemError::invalid(
                "strain_increment",
                self.strain_increment,
                "a strain from 1e-7 to 0.05",
            ));
        }
        if self.max_strain > 1.0 || self.max_strain / self.strain_increment > MAX_INCREMENTS {
            return Err(DemError::invalid(
                "max_strain",
                self.max_strain,
                format!(
                    "a strain of at most 1 and at most {MAX_INCREMENTS:e} strain increments ({:e} here)",
                    self.strain_increment
                ),
            ));
        }
        if !(1e-10..=1.0).contains(&self.f_tol_rel) {
            return Err(DemError::invalid(
                "f_tol_rel",
                self.f_tol_rel,
                "a relative force tolerance from 1e-10 to 1",
            ));
        }
        if self.platen_r0 > 100.0 {
            return Err(DemError::invalid(
                "platen_r0",
                self.platen_r0,
                "a platen thickness of at most 100 R0",
            ));
        }
        if !(self.peak_strain_factor == 0.0 || self.peak_strain_factor > 1.0) {
            return Err(DemError::invalid(
                "peak_strain_factor",
                self.peak_strain_factor,
                "0 (off) or a factor above 1",
            ));
        }
        if !(0.0..1.0).contains(&self.stop_fraction) {
            return Err(DemError::invalid(
                "stop_fraction",
                self.stop_fraction,
                "a fraction in [0, 1)",
            ));
        }
        Ok(())
    }
}

/// The most strain increments a test may take (`max_strain / strain_increment`).
pub const MAX_INCREMENTS: f64 = 1e6;

/// One recorded point of a stress-strain curve.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Strain (magnitude).
    pub strain: f64,
    /// Platen stress (Pa, magnitude: tensile in tension, compressive in compression).
    pub stress_pa: f64,
    /// Bonds broken so far.
    pub broken_bonds: usize,
    /// Fraction of the initial bonds broken so far.
    pub broken_fraction: f64,
    /// Spring energy (J).
    pub spring_j: f64,
    /// Repulsion energy (J).
    pub repulsion_j: f64,
    /// Energy dissipated by breaking so far (J).
    pub dissipated_j: f64,
    /// FIRE iterations spent at this strain.
    pub fire_iterations: usize,
}

/// A stress-strain curve with what is needed to analyse it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Curve {
    /// The test.
    pub spec: LoadSpec,
    /// Recorded points, the unloaded state first.
    pub points: Vec<CurvePoint>,
    /// Number of initial bonds.
    pub bonds: usize,
    /// Number of particles.
    pub n: usize,
    /// Whether a relaxation hit its iteration limit (the curve is then less accurate).
    pub unconverged_relaxations: usize,
    /// The largest residual force left by an unconverged relaxation, over the force
    /// tolerance (0 when every relaxation converged), and the strain at which it was left
    /// (0 for the elastic probe).
    #[serde(default)]
    pub worst_residual_over_tol: f64,
    /// See `worst_residual_over_tol`.
    #[serde(default)]
    pub worst_residual_strain: f64,
    /// Total FIRE iterations (with the Newton solver: those of its FIRE fallbacks).
    pub fire_iterations: usize,
    /// Newton iterations, numeric factorisations and FIRE fallbacks (0 with FIRE).
    #[serde(default)]
    pub newton: NewtonCounts,
    /// Contact-list builds during the test.
    pub neighbour_builds: u64,
    /// FIRE relaxations (one per increment plus one per round of breaks).
    pub relaxations: usize,
    /// Particle moves (particles × increments) that took the affine map instead of the
    /// predictor (see [`PREDICTOR_MAX_DEVIATION_R0`]).
    pub predictor_fallbacks: usize,
    /// Initial tangent modulus (Pa) from a probe at strain [`PROBE_STRAIN`] without
    /// failure: the slope of the curve at zero strain.
    pub probe_modulus_pa: f64,
    /// The probe's interior modulus (Pa): virial stress over strain in the central
    /// window (half the width, half the free length), away from the free faces and the
    /// platens. NaN when the window holds fewer than two mobile particles.
    pub probe_bulk_modulus_pa: f64,
    /// The probe's extensometer modulus (Pa): the platen stress (reaction over the
    /// cross-section) over the strain of the gauge section, the central half of the free
    /// length across the whole width (least-squares slope of the axial displacement
    /// against the axial coordinate of its particles), as a strain gauge on a real
    /// specimen reads it. Free of the platens' end zones, whose share of the length
    /// makes the platen modulus [`Self::probe_modulus_pa`] depend on N. NaN when the
    /// section holds fewer than two mobile particles.
    pub probe_gauge_modulus_pa: f64,
    /// The probe's Poisson's ratio: minus the lateral strain over the axial strain of the
    /// middle third of the free length, as a biaxial strain gauge reads it: the
    /// Green-Lagrange strain of the least-squares affine map of its mobile particles'
    /// displacements (the lateral one averaged over the lateral axes in 3D), which a rigid
    /// rotation of the sample leaves unchanged. NaN when the section holds too few mobile
    /// particles to span the space.
    pub probe_poissons_ratio: f64,
}

/// What the Newton solver did in a test.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NewtonCounts {
    /// Newton iterations (accepted steps).
    pub iterations: usize,
    /// Numeric Cholesky factorisations (failed ones included).
    pub factorizations: usize,
    /// Factorisations that needed a shift (an indefinite Hessian).
    pub shifted: usize,
    /// Symbolic analyses (the pattern changed with the contact list).
    pub analyses: usize,
    /// Conjugate-gradient iterations preconditioned with an earlier factorisation.
    #[serde(default)]
    pub cg_iterations: usize,
    /// Newton steps taken from conjugate gradients (the others from a factorisation).
    #[serde(default)]
    pub cg_steps: usize,
    /// Relaxations that FIRE finished.
    pub fallbacks: usize,
}

impl NewtonCounts {
    /// The sums of two tests' counts.
    pub fn plus(&self, o: &NewtonCounts) -> NewtonCounts {
        NewtonCounts {
            iterations: self.iterations + o.iterations,
            factorizations: self.factorizations + o.factorizations,
            shifted: self.shifted + o.shifted,
            analyses: self.analyses + o.analyses,
            cg_iterations: self.cg_iterations + o.cg_iterations,
            cg_steps: self.cg_steps + o.cg_steps,
            fallbacks: self.fallbacks + o.fallbacks,
        }
    }
}

/// The relaxation of one test: FIRE, or Newton with its solver state.
enum Relaxer<const D: usize> {
    Fire,
    Newton(Box<crate::engine::Newton<D>>, NewtonCounts),
}

/// Outcome of one relaxation: FIRE iterations, converged, largest force (N).
struct Relaxed {
    fire_iterations: usize,
    converged: bool,
    max_force: f64,
}

/// The largest step of a Newton iteration, in R0: a tenth of a bond, well inside the
/// distance at which the r⁻¹² wall stiffens by an order of magnitude.
pub const NEWTON_MAX_STEP_R0: f64 = 0.1;

/// Newton iterations of one relaxation before FIRE finishes it.
pub const NEWTON_MAX_ITER: usize = 60;

impl<const D: usize> Relaxer<D> {
    fn new(sys: &System<D>, solver: Solver) -> Self {
        match solver {
            Solver::Fire => Relaxer::Fire,
            Solver::Newton => Relaxer::Newton(
                Box::new(crate::engine::Newton::new(sys)),
                NewtonCounts::default(),
            ),
        }
    }

    /// Relaxes `sys` to `fp.f_tol` with FIRE's settings `fp` (Newton's fallback).
    fn relax(
        &mut self,
        sys: &mut System<D>,
        fp: &FireParams,
        scratch: &mut Vec<[f64; 3]>,
    ) -> Relaxed {
        match self {
            Relaxer::Fire => {
                let r = sys.relax(fp, scratch);
                Relaxed {
                    fire_iterations: r.iterations,
                    converged: r.converged,
                    max_force: r.max_force,
                }
            }
            Relaxer::Newton(nt, counts) => {
                let np = crate::engine::NewtonParams {
                    f_tol: fp.f_tol,
                    max_iter: NEWTON_MAX_ITER,
                    max_step: NEWTON_MAX_STEP_R0 * sys.params.r0,
                };
                let r = sys.relax_newton(nt, &np, fp, scratch);
                counts.iterations += r.iterations;
                counts.factorizations += r.factorizations;
                counts.shifted += r.shifted;
                counts.analyses += r.analyses;
                counts.cg_iterations += r.cg_iterations;
                counts.cg_steps += r.cg_steps;
                counts.fallbacks += usize::from(r.fallback.is_some());
                Relaxed {
                    fire_iterations: r.fallback.map_or(0, |f| f.iterations),
                    converged: r.converged,
                    max_force: r.max_force,
                }
            }
        }
    }

    fn counts(&self) -> NewtonCounts {
        match self {
            Relaxer::Fire => NewtonCounts::default(),
            Relaxer::Newton(_, c) => *c,
        }
    }
}

/// Relative change of any pair distance for which a relaxation's largest time step stays
/// stable (see [`relaxation_params`]).
pub const STIFFNESS_MARGIN: f64 = 0.01;

/// The FIRE settings of one relaxation: the largest step from the stiffness at the
/// current positions (compressed pairs are stiffer than at rest, and a step that is stable
/// at rest can blow a crushed region up: measured once in 16 tests before this bound),
/// capped at `fp.dt_max`, and FIRE starts at that step. Every relaxation starts close to
/// its minimum (the predictor, or the relaxed state before a round of breaks), so the
/// ramp from the MD step to the largest one (about 30 iterations) is not needed; FIRE
/// 2.0's uphill correction halves the step where it is too large.
fn relaxation_params<const D: usize>(sys: &System<D>, fp: &FireParams) -> FireParams {
    let w = sys.current_max_frequency(STIFFNESS_MARGIN);
    let mut fq = *fp;
    // The same ratio of largest step to 2π/ω as `fp.dt_max` has at rest.
    fq.dt_max = fp
        .dt_max
        .min(10.0 * DEFAULT_DT_FACTOR * std::f64::consts::TAU / w);
    fq.dt_start = fq.dt_max;
    fq
}

/// A particle's predicted displacement in an increment is refused (and the affine one
/// used instead) where the two differ by more than this many R0.
pub const PREDICTOR_MAX_DEVIATION_R0: f64 = 0.05;

/// The Green-Lagrange strain E = ½(H + Hᵀ + HᵀH) of the particles of `mobile` that
/// `take` selects (by reference position), from the displacement gradient H of the
/// least-squares affine map of their reference positions `x_ref` onto `x`
/// (dimensionless). A rigid rotation leaves E at zero, as a strain gauge reads it: in 3D
/// a frictionless sample may turn about its axis (a zero mode of the Newton solver's
/// Hessian), and the lateral strain of the lab frame would then carry the rotation's
/// −θ²/2, which at the probe's strain is of the order of the strain itself. None when
/// fewer than D + 1 particles are selected or they do not span the space.
fn green_strain<const D: usize>(
    mobile: &[usize],
    x_ref: &[Vector<D>],
    x: &[Vector<D>],
    take: &dyn Fn(&Vector<D>) -> bool,
) -> Option<nalgebra::SMatrix<f64, D, D>> {
    let picked: Vec<usize> = mobile
        .iter()
        .copied()
        .filter(|&i| take(&x_ref[i]))
        .collect();
    if picked.len() <= D {
        return None;
    }
    let m = picked.len() as f64;
    let xm = picked.iter().map(|&i| x_ref[i]).sum::<Vector<D>>() / m;
    let um = picked.iter().map(|&i| x[i] - x_ref[i]).sum::<Vector<D>>() / m;
    let mut a = nalgebra::SMatrix::<f64, D, D>::zeros();
    let mut b = nalgebra::SMatrix::<f64, D, D>::zeros();
    for &i in &picked {
        let dx = x_ref[i] - xm;
        let du = x[i] - x_ref[i] - um;
        a += dx * dx.transpose();
        b += du * dx.transpose();
    }
    let h = b * a.try_inverse()?;
    let e = (h + h.transpose() + h.transpose() * h) * 0.5;
    e.iter().all(|v| v.is_finite()).then_some(e)
}

/// Strain of the elastic probe that measures the initial tangent modulus.
pub const PROBE_STRAIN: f64 = 1e-6;

/// Relaxations tried, each at half the strain fraction of the last, to find a state just
/// before the test's first break that breaks nothing.
const FIRST_BREAK_TRIES: usize = 3;

/// The least fraction t ∈ (0, 1] of an increment, from the relaxed state `x_a` to the
/// system's relaxed state at fixed bonds, at which an intact bond meets its criterion
/// (its length interpolated linearly: beyond its tensile cutoff, or below γ·d0); 1 where
/// none crosses.
fn first_break_fraction<const D: usize>(sys: &System<D>, x_a: &[Vector<D>]) -> f64 {
    let net = &sys.network;
    let gamma = sys.kernel().gamma_sq.sqrt();
    let mut t: f64 = 1.0;
    for b in 0..net.bonds.len() {
        if net.bspring[b] == 0.0 {
            continue;
        }
        let (i, j) = (net.bi[b] as usize, net.bj[b] as usize);
        let ra = (x_a[j] - x_a[i]).norm();
        let rb = (sys.x[j] - sys.x[i]).norm();
        let (cut, squeeze) = (net.bcut2[b].sqrt(), gamma * net.bd0[b]);
        if rb > cut && ra <= cut {
            t = t.min((cut - ra) / (rb - ra));
        } else if rb < squeeze && ra >= squeeze {
            t = t.min((ra - squeeze) / (ra - rb));
        }
    }
    t
}

/// The unconverged relaxations of a test and the worst residual left by one.
struct Residuals {
    unconverged: usize,
    /// (residual over the tolerance, strain)
    worst: (f64, f64),
}

impl Residuals {
    /// Counts a relaxation that did not converge, with its residual over its tolerance.
    fn note(&mut self, converged: bool, over_tol: f64, strain: f64) {
        if !converged {
            self.unconverged += 1;
            if over_tol > self.worst.0 {
                self.worst = (over_tol, strain);
            }
        }
    }
}

/// The loaded platen: its particles, the axis, the test's sign and the cross-section.
struct Gauge<'a> {
    top: &'a [usize],
    axis: usize,
    sign: f64,
    area: f64,
}

impl Gauge<'_> {
    /// The stress (Pa, positive in both tests) from the platen's reaction in the forces
    /// last computed.
    fn stress<const D: usize>(&self, sys: &System<D>) -> f64 {
        let reaction: f64 = self.top.iter().map(|&i| sys.f[i][self.axis]).sum();
        -self.sign * reaction / self.area
    }

    /// The curve's point of the present (relaxed) state at `strain`, its energies
    /// refreshed; a non-finite stress is an error.
    fn record<const D: usize>(
        &self,
        sys: &mut System<D>,
        strain: f64,
        fire_iterations: usize,
    ) -> Result<CurvePoint> {
        sys.refresh_energies();
        let stress_pa = self.stress(sys);
        if !stress_pa.is_finite() {
            return Err(DemError::Numerical(format!(
                "non-finite stress at strain {strain:.4}"
            )));
        }
        Ok(CurvePoint {
            strain,
            stress_pa,
            broken_bonds: sys.network.n_broken,
            broken_fraction: sys.network.broken_fraction(),
            spring_j: sys.ledger.spring,
            repulsion_j: sys.ledger.repulsion,
            dissipated_j: sys.ledger.dissipated,
            fire_iterations,
        })
    }
}

/// Runs a quasi-static test on `sys`, a box-shaped sample from `lo` to `hi` (m) loaded
/// along the last axis. The system's velocities are ignored and its bonds break as the
/// test goes. Deterministic for any thread count.
pub fn run<const D: usize>(
    sys: &mut System<D>,
    lo: Vector<D>,
    hi: Vector<D>,
    spec: &LoadSpec,
) -> Result<Curve> {
    spec.validate()?;
    let axis = D - 1;
    let r0 = sys.params.r0;
    let length = hi[axis] - lo[axis];
    let width: f64 = (0..axis).map(|k| hi[k] - lo[k]).product();
    let area = width * dim::thickness::<D>(r0);
    let platen = spec.platen_r0 * r0;
    if length <= 4.0 * platen {
        return Err(DemError::invalid(
            "sample length",
            length,
            format!(
                "more than 4 platen thicknesses ({:.3e} m): use more particles",
                4.0 * platen
            ),
        ));
    }
    // Platens: bottom (fixed) and top (moved). Clamped, their particles have 1/m = 0;
    // frictionless, their axial coordinate is held (`AxisLock`) and they slide across.
    let mut top = Vec::new();
    let mut mobile = Vec::new();
    let mut sliding = Vec::new();
    let mut held = vec![false; sys.len()];
    for i in 0..sys.len() {
        let y = sys.x[i][axis];
        let in_top = y > hi[axis] - platen;
        if y < lo[axis] + platen || in_top {
            match spec.platens {
                Platens::Clamped => sys.inv_mass[i] = 0.0,
                Platens::Frictionless => {
                    held[i] = true;
                    sliding.push(i);
                }
            }
            if in_top {
                top.push(i);
            }
        } else {
            mobile.push(i);
        }
    }
    sys.axis_lock = (spec.platens == Platens::Frictionless).then_some(AxisLock { axis, held });
    if top.is_empty() || mobile.is_empty() {
        return Err(DemError::invalid(
            "sample",
            sys.len(),
            "enough particles for two platens and a free part",
        ));
    }
    let mut relaxer = Relaxer::new(sys, spec.solver);
    let dt = sys.default_dt(DEFAULT_DT_FACTOR);
    let beta_r0sq = sys.params.beta * r0 * r0;
    let mut fp = FireParams::new(
        dt,
        0.02 * r0,
        spec.f_tol_rel * beta_r0sq,
        spec.max_fire_iter,
    );
    fp.dt_max = 10.0 * dt;
    let y_bottom = lo[axis] + platen;
    let l_free = length - 2.0 * platen;
    let x_ref: Vec<Vector<D>> = sys.x.clone();
    let builds0 = sys.contacts.builds();
    let gauge = Gauge {
        top: &top,
        axis,
        sign: spec.kind.sign(),
        area,
    };
    let mut residuals = Residuals {
        unconverged: 0,
        worst: (0.0, 0.0),
    };
    let mut scratch = Vec::new();
    // The predictor of each increment: the elastic response (displacement field) of the
    // previous increment's first relaxation, before any bond of it broke. In the linear
    // regime it is the exact answer, so FIRE only resolves what changed (breaks); against
    // the affine map it alone saves 15-34 % of a test's iterations (seeds 1-8, docs/performance.md,
    // `dem-fit bench`). `x_start` holds the state at the previous strain.
    let mut response: Vec<Vector<D>> = vec![Vector::<D>::zeros(); sys.len()];
    let mut x_start: Vec<Vector<D>> = x_ref.clone();
    // The relaxed state at an increment's strain while its first break is located.
    let mut x_end: Vec<Vector<D>> = Vec::new();
    // The elastic probe: the initial tangent modulus, from one relaxation at a strain far
    // below the first break (linear response), with a tolerance scaled to its forces.
    let probe_bulk_modulus_pa;
    let probe_gauge_modulus_pa;
    let probe_poissons_ratio;
    let probe_modulus_pa = {
        let e = PROBE_STRAIN;
        let dy = spec.kind.sign() * length * e;
        for &i in &top {
            sys.x[i][axis] = x_ref[i][axis] + dy;
        }
        let ratio = 1.0 + spec.kind.sign() * e * length / l_free;
        for &i in &mobile {
            sys.x[i][axis] = y_bottom + (x_ref[i][axis] - y_bottom) * ratio;
        }
        let mut pp = relaxation_params(sys, &fp);
        pp.f_tol = 1e-3 * e * beta_r0sq;
        pp.max_disp = 1e-3 * r0;
        let report = relaxer.relax(sys, &pp, &mut scratch);
        residuals.note(report.converged, report.max_force / pp.f_tol, 0.0);
        sys.compute_forces(false);
        let probe_stress = gauge.stress(sys);
        // The interior (bulk) modulus: the bonds' virial stress over the central window
        // (half the width on every lateral axis, half the free length) over the strain
        // of that window (least-squares slope of the axial displacement against the
        // axial coordinate of its mobile particles). Free of the free faces' surface
        // layer and of the platens' end zones.
        let centre: Vector<D> = (lo + hi) * 0.5;
        let half: Vector<D> = Vector::<D>::from_fn(|k, _| {
            if k == axis {
                0.25 * l_free
            } else {
                0.25 * (hi[k] - lo[k])
            }
        });
        let y_mid = y_bottom + 0.5 * l_free;
        let inside = |p: &Vector<D>| {
            (0..D).all(|k| {
                let c = if k == axis { y_mid } else { centre[k] };
                (p[k] - c).abs() <= half[k]
            })
        };
        let window_volume: f64 =
            (0..D).map(|k| 2.0 * half[k]).product::<f64>() * dim::thickness::<D>(r0);
        let sigma_window = sys.bond_virial(axis, inside) / window_volume;
        // The normal strain along axis k of a set of particles: the least-squares slope
        // of their displacement along k against their coordinate along k.
        let strain_along = |k: usize, take: &dyn Fn(&Vector<D>) -> bool| {
            let (mut sy, mut su, mut syy, mut syu, mut m) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for &i in &mobile {
                if take(&x_ref[i]) {
                    let (y, u) = (x_ref[i][k], sys.x[i][k] - x_ref[i][k]);
                    sy += y;
                    su += u;
                    syy += y * y;
                    syu += y * u;
                    m += 1.0;
                }
            }
            let var = syy - sy * sy / m;
            if m >= 2.0 && var > 0.0 {
                (syu - sy * su / m) / var
            } else {
                f64::NAN
            }
        };
        // The axial strain as a magnitude (positive in both tests).
        let slope = |take: &dyn Fn(&Vector<D>) -> bool| spec.kind.sign() * strain_along(axis, take);
        let eps_window = slope(&inside);
        probe_bulk_modulus_pa = spec.kind.sign() * sigma_window / eps_window;
        let eps_gauge = slope(&|p: &Vector<D>| (p[axis] - y_mid).abs() <= 0.25 * l_free);
        probe_gauge_modulus_pa = probe_stress / eps_gauge;
        let third = |p: &Vector<D>| (p[axis] - y_mid).abs() <= l_free / 6.0;
        probe_poissons_ratio = match green_strain(&mobile, &x_ref, &sys.x, &third) {
            Some(e) => {
                let lateral = (0..D)
                    .filter(|&k| k != axis)
                    .map(|k| e[(k, k)])
                    .sum::<f64>()
                    / (D - 1) as f64;
                -lateral / e[(axis, axis)]
            }
            None => f64::NAN,
        };
        // The probe's displacement field, scaled to one increment: the predictor of the
        // first increment.
        let scale = spec.strain_increment / e;
        for ((r, x), x0) in response.iter_mut().zip(&sys.x).zip(&x_ref) {
            *r = (x - x0) * scale;
        }
        sys.x.copy_from_slice(&x_ref);
        probe_stress / e
    };
    let mut points = vec![CurvePoint {
        strain: 0.0,
        stress_pa: 0.0,
        broken_bonds: 0,
        broken_fraction: 0.0,
        spring_j: 0.0,
        repulsion_j: 0.0,
        dissipated_j: 0.0,
        fire_iterations: 0,
    }];
    let mut affine_fallbacks = 0usize;
    let mut total_iter = 0;
    let mut relaxations = 0usize;
    let mut peak: f64 = 0.0;
    let mut peak_strain: f64 = 0.0;
    let mut step = 0usize;
    loop {
        step += 1;
        let strain = step as f64 * spec.strain_increment;
        if strain > spec.max_strain + 1e-12 {
            break;
        }
        sys.stop
            .check(|| format!("at strain {strain:.4} of the {} test", spec.kind.name()))?;
        // Move the top platen to the new strain and the free particles by the predicted
        // elastic response (`response`).
        let prev = (step - 1) as f64 * spec.strain_increment;
        let dy = spec.kind.sign() * length * strain;
        x_start.copy_from_slice(&sys.x);
        for &i in &top {
            sys.x[i][axis] = x_ref[i][axis] + dy;
        }
        // A particle whose predicted displacement departs from the affine one by more than
        // PREDICTOR_MAX_DEVIATION_R0·R0 takes the affine one: a response scaled far beyond
        // the linear regime (a huge increment, or the probe's field scaled up to one) could
        // carry particles through their neighbours, and a loosely held particle drifts.
        let ratio = (1.0 + spec.kind.sign() * strain * length / l_free)
            / (1.0 + spec.kind.sign() * prev * length / l_free);
        let max_dev2 = (PREDICTOR_MAX_DEVIATION_R0 * r0).powi(2);
        for &i in &mobile {
            let mut affine = Vector::<D>::zeros();
            affine[axis] = (sys.x[i][axis] - y_bottom) * (ratio - 1.0);
            if spec.predictor && (response[i] - affine).norm_squared() <= max_dev2 {
                sys.x[i] += response[i];
            } else {
                sys.x[i] += affine;
                affine_fallbacks += usize::from(spec.predictor);
            }
        }
        // A sliding platen particle: the lateral part of its response (its axial
        // coordinate is the platen's).
        for &i in &sliding {
            let mut lateral = response[i];
            lateral[axis] = 0.0;
            if spec.predictor && lateral.norm_squared() <= max_dev2 {
                sys.x[i] += lateral;
            }
        }
        // Relax, break, relax again until no bond breaks.
        let mut iters = 0;
        let mut first = true;
        let mut collapsed = false;
        loop {
            let fq = relaxation_params(sys, &fp);
            let report = relaxer.relax(sys, &fq, &mut scratch);
            iters += report.fire_iterations;
            relaxations += 1;
            let fresh = first;
            if first {
                // The elastic response to this increment: the next increment's predictor.
                for ((r, x), x0) in response.iter_mut().zip(&sys.x).zip(&x_start) {
                    *r = x - x0;
                }
                first = false;
            }
            if !report.max_force.is_finite() {
                return Err(DemError::Numerical(format!(
                    "the relaxation diverged at strain {strain:.4} ({} test)",
                    spec.kind.name()
                )));
            }
            residuals.note(report.converged, report.max_force / fq.f_tol, strain);
            let mut flagged = sys.compute_forces(false);
            if spec.locate_first_break && fresh && flagged > 0 && sys.network.n_broken == 0 {
                // The test's first break, located: between the relaxed states at the two
                // strains (fixed bonds, nearly linear) a bond's length is interpolated to
                // the fraction t of the increment where it meets its criterion; the state
                // at the least t is relaxed and recorded (t halved where the relaxed state
                // already breaks), then the increment goes on from its own state.
                let t = first_break_fraction(sys, &x_start);
                x_end.clone_from(&sys.x);
                let mut tt = t;
                for _ in 0..FIRST_BREAK_TRIES * usize::from(t > 0.0 && t < 1.0) {
                    for ((x, a), b) in sys.x.iter_mut().zip(&x_start).zip(&x_end) {
                        *x = a + (b - a) * tt;
                    }
                    let fq = relaxation_params(sys, &fp);
                    let report = relaxer.relax(sys, &fq, &mut scratch);
                    iters += report.fire_iterations;
                    relaxations += 1;
                    residuals.note(report.converged, report.max_force / fq.f_tol, strain);
                    if sys.compute_forces(false) == 0 {
                        let at = prev + tt * spec.strain_increment;
                        let p = gauge.record(sys, at, 0)?;
                        if p.stress_pa > peak {
                            peak = p.stress_pa;
                            peak_strain = at;
                        }
                        points.push(p);
                        break;
                    }
                    tt *= 0.5;
                }
                sys.x.clone_from(&x_end);
                flagged = sys.compute_forces(false);
            }
            if flagged > 0
                && spec.stop_in_avalanche
                && report.converged
                && spec.stop_fraction > 0.0
                && sys.network.n_broken > 0
                && gauge.stress(sys) < spec.stop_fraction * peak
            {
                // The collapse has taken the stress below the stop rule's bound: this
                // state is the test's last.
                collapsed = true;
                break;
            }
            let before = sys.ledger.dissipated;
            let broken = sys.apply_breaks(flagged);
            if broken == 0 {
                break;
            }
            // A bond breaks just past 2R0 (or γ·d0) at a relaxed state, holding less than
            // βR0·(2R0)² = 4βR0³ (its spring energy at d − d0 = 2R0); more on average means
            // the relaxation blew up and broke stretched-out bonds: refuse the curve rather
            // than report it.
            let per_bond = (sys.ledger.dissipated - before) / broken as f64;
            if per_bond.is_nan() || per_bond > 4.0 * beta_r0sq * r0 {
                return Err(DemError::Numerical(format!(
                    "the relaxation blew up at strain {strain:.4} ({} test): {broken} bonds \
                     broke holding {per_bond:.3e} J each, above the bound {:.3e} J",
                    spec.kind.name(),
                    4.0 * beta_r0sq * r0
                )));
            }
        }
        total_iter += iters;
        let p = gauge.record(sys, strain, iters)?;
        if p.stress_pa > peak {
            peak = p.stress_pa;
            peak_strain = strain;
        }
        let stress = p.stress_pa;
        points.push(p);
        if collapsed
            || (spec.stop_fraction > 0.0
                && peak > 0.0
                && stress < spec.stop_fraction * peak
                && sys.network.n_broken > 0)
        {
            break;
        }
        if spec.peak_strain_factor > 0.0
            && sys.network.n_broken > 0
            && strain > spec.peak_strain_factor * peak_strain
        {
            break;
        }
    }
    Ok(Curve {
        spec: *spec,
        points,
        bonds: sys.network.bonds.len(),
        n: sys.len(),
        unconverged_relaxations: residuals.unconverged,
        worst_residual_over_tol: residuals.worst.0,
        worst_residual_strain: residuals.worst.1,
        fire_iterations: total_iter,
        newton: relaxer.counts(),
        neighbour_builds: sys.contacts.builds() - builds0,
        relaxations,
        predictor_fallbacks: affine_fallbacks,
        probe_modulus_pa,
        probe_bulk_modulus_pa,
        probe_gauge_modulus_pa,
        probe_poissons_ratio,
    })
}
