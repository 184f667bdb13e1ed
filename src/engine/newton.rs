//! Newton relaxation of a [`System`] at fixed bonds: Newton's method on the total energy
//! with the exact sparse Hessian ([`super::hessian`]), factorised by faer's supernodal
//! sparse Cholesky (the symbolic analysis, with its fill-reducing AMD ordering, done once
//! per sparsity pattern), a backtracking (Armijo) line search on the energy, and a
//! Levenberg-Marquardt shift H + τI where the Hessian is not positive definite.
//!
//! - **Degrees of freedom.** Every coordinate of a particle with 1/m > 0, less the held
//!   coordinate of the particles of an [`super::AxisLock`] (frictionless platens).
//! - **Pattern.** One D×D block per particle and per pair that can interact: every bond
//!   (intact or broken: a broken bond's pair still repels), every pair of the contact
//!   list (never-bonded pairs within cutoff + skin) and the two ends of every angle. It
//!   changes only when the contact list is rebuilt, and is rebuilt (with its symbolic
//!   factorisation) only then.
//! - **Zero modes.** A frictionless sample slides freely across its axis, and a particle
//!   or fragment that has lost its bonds can float. Every factorisation carries the shift
//!   τ₀ = 10⁻¹⁰ of the mean diagonal: along a zero mode the step is then the force's
//!   component over τ₀, which vanishes with that component, and elsewhere the shift
//!   changes the step by a relative 10⁻¹⁰/(smallest stiffness/mean).
//! - **Indefinite Hessians** (compressed springs soften sideways, near failure): the
//!   factorisation is a modified Cholesky one (faer's dynamic regularisation: a pivot
//!   below 10⁻⁸ of the mean diagonal becomes the mean diagonal), so its factor is that of
//!   a positive definite neighbour of H and the step descends. A factor with a
//!   non-finite entry (a negative pivot inside a dense supernode) is refused, and τ is
//!   raised by decades from 10⁻⁶ of the mean diagonal until one is accepted. The next
//!   factorisation starts its ladder a decade below the last accepted shift
//!   (Levenberg-Marquardt's memory): an avalanche's run of indefinite Hessians does not
//!   climb the ladder each time (measured on the SiC card's compression test, N = 800:
//!   1513 factorisations instead of 2415, the same curve).
//! - **Damping.** Where the line search had to cut a step below [`DAMP_UP`] of its
//!   length, the next steps are Levenberg-Marquardt steps (H + τI)p = f, τ rising by a
//!   decade from 10⁻⁶ of the mean diagonal with each such cut and falling by one with each
//!   full step (back to τ₀ below 10⁻⁶). The Hessians of an avalanche's fragments are
//!   nearly singular and their Newton steps far too long; damped, they stay where the
//!   quadratic model holds (an extended SiC card's compression test, 8 seeds at
//!   N = 800, f_tol 10⁻⁴: 30.2 s instead of 48.1 s, the same strengths; the paper card's
//!   tests unchanged).
//! - **Factorisation reuse.** A step is first sought by conjugate gradients
//!   preconditioned with the last factor (of an earlier Hessian of the same pattern: a
//!   few breaks or an increment ago), to a residual of [`PCG_FORCING`]·|f| in at most
//!   [`PCG_MAX_ITER`] iterations (an inexact Newton step); the Hessian is factorised
//!   anew only where that fails.
//! - **Step.** A particle moves at most `max_step` per iteration (the step is scaled as
//!   a whole), then the line search halves it until the energy falls by Armijo's
//!   condition (to within the energy's round-off).
//! - **Fallback.** Where Newton fails to descend or reach the tolerance in `max_iter`
//!   iterations, FIRE finishes the relaxation from Newton's state; the report counts it.
//!
//! A relaxation runs on one thread (the force evaluations inside it on rayon's, as
//! FIRE's do), and its result is the same for any thread count.

use super::fire::{FireParams, FireReport};
use super::hessian::{Block, angle_blocks, bond_block, contact_block};
use super::system::System;
use crate::dim::Vector;
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

/// Settings of a Newton relaxation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NewtonParams {
    /// Converged when the largest force on a mobile particle (its free components) is
    /// below this (N): the same criterion as FIRE's.
    pub f_tol: f64,
    /// Newton iterations before FIRE takes over.
    pub max_iter: usize,
    /// Largest displacement of a particle in one iteration (m).
    pub max_step: f64,
}

/// Outcome of a Newton relaxation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NewtonReport {
    /// Newton iterations (accepted steps).
    pub iterations: usize,
    /// Numeric factorisations, the failed ones (non-positive pivot) included.
    pub factorizations: usize,
    /// Factorisations that needed a shift above τ₀ (an indefinite Hessian).
    pub shifted: usize,
    /// Conjugate-gradient iterations preconditioned with an earlier factorisation.
    pub cg_iterations: usize,
    /// Steps taken from conjugate gradients (the others from a fresh factorisation).
    pub cg_steps: usize,
    /// Energy and force evaluations (the line search's trials and the first).
    pub evaluations: usize,
    /// Symbolic analyses (pattern rebuilds).
    pub analyses: usize,
    /// Whether the force tolerance was reached.
    pub converged: bool,
    /// Largest force on a mobile particle at the end (N).
    pub max_force: f64,
    /// FIRE's report where FIRE finished the relaxation (Newton failed to descend or to
    /// converge in its iterations).
    pub fallback: Option<FireReport>,
}

const FIXED: u32 = u32::MAX;
/// The base shift τ₀ relative to the mean diagonal (see the module's doc).
const BASE_SHIFT: f64 = 1e-10;
/// The first shift tried after a failed factorisation, relative to the mean diagonal.
const FIRST_SHIFT: f64 = 1e-6;
/// The largest shift tried, relative to the mean diagonal.
const MAX_SHIFT: f64 = 1e3;
/// A Cholesky pivot below this fraction of the mean diagonal is replaced by the mean
/// diagonal (dynamic regularisation).
const PIVOT_FLOOR: f64 = 1e-8;
/// Conjugate-gradient iterations with the last factor as preconditioner before the
/// Hessian is factorised anew.
pub const PCG_MAX_ITER: usize = 6;
/// The relative residual |H·p − f|/|f| an iterative step must reach (the forcing term
/// of an inexact Newton method).
pub const PCG_FORCING: f64 = 0.05;
/// A line search that had to cut the step below this fraction raises the damping.
const DAMP_UP: f64 = 0.1;
/// Armijo's sufficient-decrease constant.
const ARMIJO: f64 = 1e-4;
/// Halvings of the line search before it gives up.
const MAX_HALVINGS: usize = 30;

/// The Newton solver of one quasi-static test: its degrees of freedom, sparsity pattern,
/// symbolic factorisation and buffers, kept between relaxations (no allocation while the
/// pattern holds).
pub struct Newton<const D: usize> {
    /// Per particle, the index of each coordinate's degree of freedom (FIXED: held).
    dof: Vec<[u32; D]>,
    n_dof: usize,
    /// Pairs (lo < hi) of the pattern: `pair_start[lo]..pair_start[lo + 1]` index
    /// `pair_hi` (sorted).
    pair_start: Vec<u32>,
    pair_hi: Vec<u32>,
    /// The pair of each bond, of each angle's ends (j, k), and the contacts (i < j, pair).
    bond_pair: Vec<u32>,
    angle_pair: Vec<u32>,
    contacts: Vec<(u32, u32, u32)>,
    /// Blocks: the N diagonal ones, then one per pair (the block H[lo, hi]).
    blocks: Vec<Block<D>>,
    /// The lower triangle in CSC, each entry's source in `blocks` (block·D² + b·D + a,
    /// nalgebra's column-major element order), and the diagonal entries' positions.
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    src: Vec<u32>,
    vals: Vec<f64>,
    diag_at: Vec<usize>,
    symbolic: Option<SymbolicCholesky<usize>>,
    l_vals: Vec<f64>,
    stack: MemBuffer,
    /// The contact list's build count the pattern was made for.
    built_for: Option<u64>,
    rhs: Vec<f64>,
    force: Vec<f64>,
    x0: Vec<Vector<D>>,
    step: Vec<Vector<D>>,
    /// Whether `l_vals` holds a factorisation for the current pattern (of this or an
    /// earlier Hessian), and the mean diagonal it was made with.
    factor_ok: bool,
    mean_diag: f64,
    /// The decade (log₁₀ of τ over the mean diagonal) at which the next factorisation's
    /// shift ladder starts: one below the last accepted shifted factorisation, so that a
    /// run of indefinite Hessians (an avalanche) does not climb the ladder each time.
    shift_start: Option<f64>,
    /// Levenberg-Marquardt damping (log₁₀ of τ over the mean diagonal): raised by a
    /// decade when the line search had to cut a step below [`DAMP_UP`], lowered by one
    /// after each full step. The steps of a nearly singular Hessian (fragments and loose
    /// particles in an avalanche) then stay where its quadratic model holds.
    damping: Option<f64>,
    cg_r: Vec<f64>,
    cg_z: Vec<f64>,
    cg_d: Vec<f64>,
    cg_q: Vec<f64>,
}

impl<const D: usize> Newton<D> {
    /// A solver for `sys` with its current masses and axis lock (they fix the degrees of
    /// freedom for the solver's life).
    pub fn new(sys: &System<D>) -> Self {
        let mut n_dof = 0u32;
        let lock = sys.axis_lock.as_ref();
        let dof = (0..sys.len())
            .map(|i| {
                std::array::from_fn(|k| {
                    let held =
                        sys.inv_mass[i] == 0.0 || lock.is_some_and(|l| l.held[i] && l.axis == k);
                    if held {
                        FIXED
                    } else {
                        n_dof += 1;
                        n_dof - 1
                    }
                })
            })
            .collect();
        Newton {
            dof,
            n_dof: n_dof as usize,
            pair_start: Vec::new(),
            pair_hi: Vec::new(),
            bond_pair: Vec::new(),
            angle_pair: Vec::new(),
            contacts: Vec::new(),
            blocks: Vec::new(),
            col_ptr: Vec::new(),
            row_idx: Vec::new(),
            src: Vec::new(),
            vals: Vec::new(),
            diag_at: Vec::new(),
            symbolic: None,
            l_vals: Vec::new(),
            stack: MemBuffer::new(StackReq::EMPTY),
            built_for: None,
            rhs: Vec::new(),
            force: Vec::new(),
            x0: Vec::new(),
            step: Vec::new(),
            factor_ok: false,
            mean_diag: 0.0,
            shift_start: None,
            damping: None,
            cg_r: Vec::new(),
            cg_z: Vec::new(),
            cg_d: Vec::new(),
            cg_q: Vec::new(),
        }
    }

    /// Degrees of freedom.
    pub fn n_dof(&self) -> usize {
        self.n_dof
    }

    /// The degree of freedom of coordinate `k` of particle `i` (None: held).
    pub fn dof_of(&self, i: usize, k: usize) -> Option<usize> {
        let d = self.dof[i][k];
        (d != FIXED).then_some(d as usize)
    }

    /// The Hessian (N/m) at the system's positions as (row, column, value) entries of
    /// its lower triangle over the degrees of freedom (for tests and diagnostics; the
    /// pattern is rebuilt first where the contact list changed).
    pub fn hessian_lower(&mut self, sys: &System<D>) -> Vec<(usize, usize, f64)> {
        if self.built_for != Some(sys.contacts.builds()) {
            self.build_pattern(sys);
        }
        self.assemble(sys);
        let mut out = Vec::with_capacity(self.vals.len());
        for c in 0..self.n_dof {
            for e in self.col_ptr[c]..self.col_ptr[c + 1] {
                out.push((self.row_idx[e], c, self.vals[e]));
            }
        }
        out
    }

    fn pair(&self, a: usize, b: usize) -> u32 {
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        let r = self.pair_start[lo] as usize..self.pair_start[lo + 1] as usize;
        let row = &self.pair_hi[r.clone()];
        r.start as u32
            + row
                .binary_search(&(hi as u32))
                .expect("pair in the pattern") as u32
    }

    /// Makes the pattern, the CSC structure and the symbolic factorisation for the
    /// system's bonds, angles and contact list.
    fn build_pattern(&mut self, sys: &System<D>) {
        let n = sys.len();
        let net = &sys.network;
        let con = &sys.contacts;
        let angles = &sys.angles;
        let mut adj: Vec<Vec<u32>> = vec![Vec::new(); n];
        let mut add = |a: usize, b: usize| {
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            adj[lo].push(hi as u32);
        };
        for b in 0..net.bonds.len() {
            add(net.bi[b] as usize, net.bj[b] as usize);
        }
        // The contact list is built at the first force evaluation with repulsion.
        let listed = if con.row_start.len() == n + 1 { n } else { 0 };
        for i in 0..listed {
            for &j in &con.neighbours[con.row(i)] {
                if (j as usize) > i {
                    add(i, j as usize);
                }
            }
        }
        for e in &angles.ends {
            add(e[0] as usize, e[1] as usize);
        }
        self.pair_start.clear();
        self.pair_hi.clear();
        self.pair_start.push(0);
        for row in &mut adj {
            row.sort_unstable();
            row.dedup();
            self.pair_hi.extend_from_slice(row);
            self.pair_start.push(self.pair_hi.len() as u32);
        }
        self.bond_pair = (0..net.bonds.len())
            .map(|b| self.pair(net.bi[b] as usize, net.bj[b] as usize))
            .collect();
        self.angle_pair = angles
            .ends
            .iter()
            .map(|e| self.pair(e[0] as usize, e[1] as usize))
            .collect();
        self.contacts.clear();
        for i in 0..listed {
            for &j in &con.neighbours[con.row(i)] {
                if (j as usize) > i {
                    let p = self.pair(i, j as usize);
                    self.contacts.push((i as u32, j, p));
                }
            }
        }
        let n_pairs = self.pair_hi.len();
        self.blocks.resize(n + n_pairs, Block::<D>::zeros());
        // The lower triangle, column by column: the particle's own coordinates from the
        // diagonal down, then its higher pairs' (rows sorted: degrees of freedom are
        // numbered particle by particle).
        let dd = (D * D) as u32;
        self.col_ptr.clear();
        self.row_idx.clear();
        self.src.clear();
        self.diag_at.clear();
        self.col_ptr.push(0);
        for p in 0..n {
            for kb in 0..D {
                let c = self.dof[p][kb];
                if c == FIXED {
                    continue;
                }
                self.diag_at.push(self.row_idx.len());
                for ka in kb..D {
                    let r = self.dof[p][ka];
                    if r != FIXED {
                        self.row_idx.push(r as usize);
                        self.src.push(p as u32 * dd + (kb * D + ka) as u32);
                    }
                }
                for e in self.pair_start[p] as usize..self.pair_start[p + 1] as usize {
                    let q = self.pair_hi[e] as usize;
                    let blk = (n + e) as u32;
                    for ka in 0..D {
                        let r = self.dof[q][ka];
                        if r != FIXED {
                            // Row (q, ka), column (p, kb): element (kb, ka) of H[p, q].
                            self.row_idx.push(r as usize);
                            self.src.push(blk * dd + (ka * D + kb) as u32);
                        }
                    }
                }
                self.col_ptr.push(self.row_idx.len());
            }
        }
        self.vals.resize(self.row_idx.len(), 0.0);
        let m = self.n_dof;
        let sym = SymbolicSparseColMatRef::new_checked(m, m, &self.col_ptr, None, &self.row_idx);
        let symbolic = factorize_symbolic_cholesky(
            sym,
            Side::Lower,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams {
                // Supernodal throughout: on the SiC card's N = 800 Hessians (1491
                // degrees of freedom, 8·10⁴ non-zeros in the factor) it factorises in
                // 0.39 of the simplicial time.
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            },
        )
        .expect("symbolic factorisation of the Hessian's pattern");
        let req = StackReq::any_of(&[
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
            symbolic.solve_in_place_scratch::<f64>(1, Par::Seq),
        ]);
        self.l_vals.resize(symbolic.len_val(), 0.0);
        self.stack = MemBuffer::new(req);
        self.symbolic = Some(symbolic);
        self.factor_ok = false;
        self.built_for = Some(sys.contacts.builds());
    }

    /// Assembles the Hessian at the system's positions into `vals`.
    fn assemble(&mut self, sys: &System<D>) {
        let n = sys.len();
        let (x, net, k) = (&sys.x[..], &sys.network, sys.kernel());
        let it = sys.interactions;
        // The interactions the force kernel computes: springs (and angles) with cohesion,
        // the repulsion of bonded pairs and contacts with repulsion.
        let k = &crate::model::PairKernel {
            k_spring: if it.cohesion { k.k_spring } else { 0.0 },
            k_rep: if it.repulsion { k.k_rep } else { 0.0 },
            k_angle: if it.cohesion { k.k_angle } else { 0.0 },
            ..*k
        };
        self.blocks
            .iter_mut()
            .for_each(|b| *b = Block::<D>::zeros());
        let blocks = &mut self.blocks;
        // A pair block K on (i, j): +K on both diagonals, −K coupling.
        let mut add_pair = |i: usize, j: usize, p: u32, kb: &Block<D>| {
            blocks[i] += kb;
            blocks[j] += kb;
            blocks[n + p as usize] -= kb;
        };
        for b in 0..net.bonds.len() {
            let kb = bond_block(b, x, net, k);
            add_pair(
                net.bi[b] as usize,
                net.bj[b] as usize,
                self.bond_pair[b],
                &kb,
            );
        }
        for &(i, j, p) in &self.contacts {
            if let Some(kb) = contact_block(i as usize, j as usize, x, net, k) {
                add_pair(i as usize, j as usize, p, &kb);
            }
        }
        let angles = &sys.angles;
        for a in 0..angles.len() * usize::from(k.k_angle != 0.0) {
            let Some([muu, muw, mww]) = angle_blocks(angles, a, x, net, k.k_angle) else {
                continue;
            };
            let i = angles.centre[a] as usize;
            let [j, kk] = angles.ends[a];
            let (j, kk) = (j as usize, kk as usize);
            let mwu = muw.transpose();
            // H[p, q] into the pair's stored block H[lo, hi].
            let mut off = |p: usize, q: usize, pair: u32, b: Block<D>| {
                let slot = &mut blocks[n + pair as usize];
                if p < q {
                    *slot += b;
                } else {
                    *slot += b.transpose();
                }
            };
            off(j, kk, self.angle_pair[a], muw);
            let [bij, bik] = angles.bonds[a].map(|b| self.bond_pair[b as usize]);
            off(i, j, bij, -(muu + mwu));
            off(i, kk, bik, -(muw + mww));
            blocks[j] += muu;
            blocks[kk] += mww;
            blocks[i] += muu + muw + mwu + mww;
        }
        let dd = D * D;
        for (v, &s) in self.vals.iter_mut().zip(&self.src) {
            let s = s as usize;
            *v = self.blocks[s / dd].as_slice()[s % dd];
        }
    }

    /// Factorises the assembled Hessian plus τ₀·I by Cholesky with dynamic
    /// regularisation: a pivot below [`PIVOT_FLOOR`] of the mean diagonal (a zero mode,
    /// or a direction of negative curvature) is replaced by the mean diagonal, which makes
    /// the factor that of a positive definite neighbour of H (a modified Cholesky
    /// factorisation, as in Gill-Murray). Where that still fails, τ is raised by decades
    /// from [`FIRST_SHIFT`], or from a decade below the last accepted shift. Returns
    /// whether a factorisation succeeded; counts into `rep`.
    fn factorise(&mut self, rep: &mut NewtonReport) -> bool {
        self.factor_ok = false;
        let mean_diag = self.diag_at.iter().map(|&d| self.vals[d]).sum::<f64>()
            / self.diag_at.len().max(1) as f64;
        if !(mean_diag.is_finite() && mean_diag > 0.0) {
            return false;
        }
        self.mean_diag = mean_diag;
        let mut level: Option<f64> = match (self.shift_start, self.damping) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        };
        loop {
            let tau = mean_diag * level.map_or(BASE_SHIFT, |l| 10f64.powf(l));
            for &d in &self.diag_at {
                self.vals[d] += tau;
            }
            let symbolic = self.symbolic.as_ref().expect("analysed pattern");
            let m = self.n_dof;
            let sym =
                SymbolicSparseColMatRef::new_checked(m, m, &self.col_ptr, None, &self.row_idx);
            let a = SparseColMatRef::new(sym, &self.vals);
            rep.factorizations += 1;
            let reg = LltRegularization {
                dynamic_regularization_delta: mean_diag,
                dynamic_regularization_epsilon: PIVOT_FLOOR * mean_diag,
            };
            let ok = symbolic
                .factorize_numeric_llt(
                    &mut self.l_vals,
                    a,
                    Side::Lower,
                    reg,
                    Par::Seq,
                    MemStack::new(&mut self.stack),
                    Default::default(),
                )
                .is_ok()
                // A negative pivot inside a dense supernode can leave NaN in the factor
                // even where the factorisation reports success: such a factor is refused.
                && self.l_vals.iter().all(|v| v.is_finite());
            for &d in &self.diag_at {
                self.vals[d] -= tau;
            }
            if ok {
                if level.is_some() {
                    rep.shifted += 1;
                }
                // Levenberg-Marquardt's memory: the next ladder starts a decade lower,
                // back at τ₀ below FIRST_SHIFT.
                self.shift_start = level.map(|l| l - 1.0).filter(|&l| l >= FIRST_SHIFT.log10());
                self.factor_ok = true;
                return true;
            }
            let next = level.map_or(FIRST_SHIFT.log10(), |l| l + 1.0);
            if next > MAX_SHIFT.log10() {
                return false;
            }
            level = Some(next);
        }
    }

    /// y = (H + τ₀I)·x over the degrees of freedom, from the assembled lower triangle.
    fn hessian_times(&self, x: &[f64], y: &mut [f64]) {
        let tau = self.mean_diag * self.damping.map_or(BASE_SHIFT, |l| 10f64.powf(l));
        for (yi, xi) in y.iter_mut().zip(x) {
            *yi = tau * xi;
        }
        for c in 0..self.n_dof {
            let xc = x[c];
            let mut acc = 0.0;
            for e in self.col_ptr[c]..self.col_ptr[c + 1] {
                let (r, v) = (self.row_idx[e], self.vals[e]);
                y[r] += v * xc;
                if r != c {
                    acc += v * x[r];
                }
            }
            y[c] += acc;
        }
    }

    /// Solves (H + τ₀I)·p = f (f in `force`) by conjugate gradients preconditioned with
    /// the last factorisation (of an earlier Hessian: a few broken bonds or a strain
    /// increment ago), to a residual of `eta`·|f|, in at most [`PCG_MAX_ITER`]
    /// iterations. The step goes to `rhs`. Returns false (and leaves the step undefined)
    /// where it does not converge or meets a direction of non-positive curvature: the
    /// caller then refactorises.
    fn pcg(&mut self, eta: f64, max_iter: usize, rep: &mut NewtonReport) -> bool {
        let m = self.n_dof;
        let (mut r, mut z, mut d, mut q) = (
            std::mem::take(&mut self.cg_r),
            std::mem::take(&mut self.cg_z),
            std::mem::take(&mut self.cg_d),
            std::mem::take(&mut self.cg_q),
        );
        r.clone_from(&self.force);
        let mut x = std::mem::take(&mut self.rhs);
        x.iter_mut().for_each(|v| *v = 0.0);
        z.resize(m, 0.0);
        d.resize(m, 0.0);
        q.resize(m, 0.0);
        let f_norm = r.iter().map(|v| v * v).sum::<f64>().sqrt();
        let goal = eta * f_norm;
        let mut ok = false;
        // z = M⁻¹ r through the stored factor.
        z.copy_from_slice(&r);
        self.solve(&mut z);
        d.copy_from_slice(&z);
        let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
        for _ in 0..max_iter {
            rep.cg_iterations += 1;
            self.hessian_times(&d, &mut q);
            let dq: f64 = d.iter().zip(&q).map(|(a, b)| a * b).sum();
            if !(dq > 0.0 && dq.is_finite()) {
                break;
            }
            let a = rz / dq;
            for k in 0..m {
                x[k] += a * d[k];
                r[k] -= a * q[k];
            }
            let rn = r.iter().map(|v| v * v).sum::<f64>().sqrt();
            if rn <= goal {
                ok = true;
                break;
            }
            z.copy_from_slice(&r);
            self.solve(&mut z);
            let rz_new: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
            let b = rz_new / rz;
            rz = rz_new;
            for k in 0..m {
                d[k] = z[k] + b * d[k];
            }
        }
        self.rhs = x;
        (self.cg_r, self.cg_z, self.cg_d, self.cg_q) = (r, z, d, q);
        ok
    }

    /// Solves the factorised system for `v` (one value per degree of freedom) in place.
    fn solve(&mut self, v: &mut [f64]) {
        let symbolic = self.symbolic.as_ref().expect("analysed pattern");
        let llt = faer::sparse::linalg::cholesky::LltRef::new(symbolic, &self.l_vals);
        let m = self.n_dof;
        llt.solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(v, m, 1),
            Par::Seq,
            MemStack::new(&mut self.stack),
        );
    }
}

/// The total potential energy (J) and the largest force on a mobile particle (N; its free
/// components), with the free components of the force in `rhs`; forces without failure
/// checks.
fn evaluate<const D: usize>(sys: &mut System<D>, dof: &[[u32; D]], rhs: &mut [f64]) -> (f64, f64) {
    let failure = std::mem::replace(&mut sys.interactions.failure, false);
    sys.compute_forces(true);
    sys.interactions.failure = failure;
    let mut fmax2: f64 = 0.0;
    for (f, d) in sys.f.iter().zip(dof) {
        let mut s = 0.0;
        let mut free = false;
        for k in 0..D {
            if d[k] != FIXED {
                rhs[d[k] as usize] = f[k];
                s += f[k] * f[k];
                free = true;
            }
        }
        if free {
            fmax2 = fmax2.max(s);
        }
    }
    (sys.ledger.spring + sys.ledger.repulsion, fmax2.sqrt())
}

impl<const D: usize> System<D> {
    /// Minimises the energy at fixed bonds by Newton's method (see [`super::newton`]),
    /// FIRE (with `fire`) finishing where Newton fails to descend or to converge in
    /// `p.max_iter` iterations. The caller breaks at the relaxed state, as after
    /// [`System::relax`]. Velocities are zero at the end.
    pub fn relax_newton(
        &mut self,
        solver: &mut Newton<D>,
        p: &NewtonParams,
        fire: &FireParams,
        scratch: &mut Vec<[f64; 3]>,
    ) -> NewtonReport {
        let mut rep = NewtonReport::default();
        self.v.iter_mut().for_each(|v| *v = Vector::<D>::zeros());
        if self.sleep.is_some() || self.own.is_some() || solver.dof.len() != self.len() {
            let f = self.relax(fire, scratch);
            rep.fallback = Some(f);
            rep.converged = f.converged;
            rep.max_force = f.max_force;
            return rep;
        }
        solver.rhs.resize(solver.n_dof, 0.0);
        let (mut energy, mut fmax) = evaluate(self, &solver.dof, &mut solver.rhs);
        rep.evaluations += 1;
        let mut failed = false;
        loop {
            if !fmax.is_finite() {
                failed = true;
                break;
            }
            if fmax < p.f_tol {
                rep.converged = true;
                break;
            }
            if rep.iterations >= p.max_iter {
                failed = true;
                break;
            }
            if solver.built_for != Some(self.contacts.builds()) {
                solver.build_pattern(self);
                rep.analyses += 1;
            }
            solver.assemble(self);
            // The force vector, kept for the line search; `rhs` becomes the step.
            solver.force.clone_from(&solver.rhs);
            // An inexact Newton step by CG preconditioned with the last factor where
            // there is one; a fresh factorisation where CG does not converge.
            if solver.factor_ok && solver.pcg(PCG_FORCING, PCG_MAX_ITER, &mut rep) {
                rep.cg_steps += 1;
            } else {
                if !solver.factorise(&mut rep) {
                    failed = true;
                    break;
                }
                let mut step = std::mem::take(&mut solver.rhs);
                step.clone_from(&solver.force);
                solver.solve(&mut step);
                solver.rhs = step;
            }
            let slope: f64 = solver
                .force
                .iter()
                .zip(&solver.rhs)
                .map(|(f, s)| f * s)
                .sum();
            if !(slope.is_finite() && slope > 0.0) {
                failed = true;
                break;
            }
            // The step per particle, capped at max_step.
            solver.x0.clone_from(&self.x);
            solver.step.resize(self.len(), Vector::<D>::zeros());
            let mut longest: f64 = 0.0;
            for (s, d) in solver.step.iter_mut().zip(&solver.dof) {
                for k in 0..D {
                    s[k] = if d[k] == FIXED {
                        0.0
                    } else {
                        solver.rhs[d[k] as usize]
                    };
                }
                longest = longest.max(s.norm());
            }
            let a_cap = if longest > p.max_step {
                p.max_step / longest
            } else {
                1.0
            };
            let mut a = a_cap;
            let scale = self.ledger.spring.abs() + self.ledger.repulsion.abs();
            let slack = 1e-13 * scale;
            let mut accepted = false;
            for _ in 0..MAX_HALVINGS {
                for ((x, x0), s) in self.x.iter_mut().zip(&solver.x0).zip(&solver.step) {
                    *x = x0 + s * a;
                }
                let (e, fm) = evaluate(self, &solver.dof, &mut solver.rhs);
                rep.evaluations += 1;
                // Armijo's condition, to within the energy's round-off; at the round-off
                // floor a step that lowers the largest force is taken.
                if e.is_finite()
                    && fm.is_finite()
                    && (e <= energy - ARMIJO * a * slope || (e <= energy + slack && fm < fmax))
                {
                    energy = e;
                    fmax = fm;
                    accepted = true;
                    break;
                }
                a *= 0.5;
            }
            if !accepted {
                // FIRE goes on from the last accepted state (it evaluates its own forces).
                self.x.clone_from(&solver.x0);
                failed = true;
                break;
            }
            rep.iterations += 1;
            // Levenberg-Marquardt's damping follows the line search.
            let cut = a / a_cap;
            solver.damping = if cut < DAMP_UP {
                Some(
                    solver
                        .damping
                        .map_or(FIRST_SHIFT.log10(), |l| l + 1.0)
                        .min(MAX_SHIFT.log10()),
                )
            } else if cut == 1.0 {
                solver
                    .damping
                    .map(|l| l - 1.0)
                    .filter(|&l| l >= FIRST_SHIFT.log10())
            } else {
                solver.damping
            };
        }
        if failed {
            let f = self.relax(fire, scratch);
            rep.fallback = Some(f);
            rep.converged = f.converged;
            rep.max_force = f.max_force;
        } else {
            rep.max_force = fmax;
        }
        self.v.iter_mut().for_each(|v| *v = Vector::<D>::zeros());
        rep
    }
}
