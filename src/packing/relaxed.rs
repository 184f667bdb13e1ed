//! The `relaxed` protocol: uniform random placement at Θ, then FIRE relaxation of soft
//! harmonic discs of diameter 2R0 in a periodic box until mechanically stable. The caller
//! cuts the result to the sample shape (pairs across the periodic faces are not bonded).
//!
//! The relaxation runs in units of R0 with unit stiffness and mass; only the geometry
//! matters, because the bonded model takes the final distances as its rest lengths and
//! is therefore force-free whatever the soft potential was.

use crate::dim::Vector;
use crate::engine::fire::{self, FireParams, Relax};
use crate::engine::par::{CHUNK, MIN_TASK, chunk_range};
use crate::engine::{Boundary, ContactList};
use crate::error::{DemError, Result};
use rayon::prelude::*;

/// Largest force (in units of stiffness × R0) at which the soft packing counts as relaxed.
pub const RELAX_F_TOL: f64 = 1e-5;
/// Minimum centre distance (in R0) of the random start, where the packing fraction allows.
const START_D_MIN: f64 = 1.3;
/// Iteration limit of the relaxation.
pub const RELAX_MAX_ITER: usize = 20_000;
/// Skin of the relaxation's neighbour list (units of R0). Any skin gives bitwise the same
/// packing (the forces are summed over the same pairs in the same order); these minimise
/// the time (measured: 2D N = 2·10⁴, 10.9 s at 0.4 and 8.5 s at 1.0; 3D N = 8000, 8.8 s at
/// 0.4 and 9.6 s at 1.0).
fn skin<const D: usize>() -> f64 {
    if D == 2 { 1.0 } else { 0.4 }
}

struct SoftDiscs<const D: usize> {
    x: Vec<Vector<D>>,
    v: Vec<Vector<D>>,
    f: Vec<Vector<D>>,
    im: Vec<f64>,
    /// Soft radius of each disc (units of R0): 1 for the monodisperse `relaxed` protocol,
    /// 1 or 1/ratio for `bidisperse`.
    rad: Vec<f64>,
    boundary: Boundary<D>,
    /// Verlet list (full rows, minimum image) of pairs within 2 R0 + skin.
    list: ContactList<D>,
}

impl<const D: usize> Relax<D> for SoftDiscs<D> {
    fn relax_forces(&mut self) {
        self.list.update_excluding(&self.x, |_, _| false);
        let n = self.x.len();
        let (x, list, rad) = (&self.x, &self.list, &self.rad);
        let Boundary::Periodic(l) = self.boundary else {
            unreachable!()
        };
        let half = l * 0.5;
        self.f
            .par_chunks_mut(CHUNK)
            .with_min_len(MIN_TASK)
            .enumerate()
            .for_each(|(c, fs)| {
                for (slot, i) in chunk_range(c, n).enumerate() {
                    let (xi, ri) = (x[i], rad[i]);
                    let mut fi = Vector::<D>::zeros();
                    for &j in &list.neighbours[list.row(i)] {
                        let mut d = x[j as usize] - xi;
                        // Minimum image: positions are not wrapped during the relaxation, but
                        // move far less than a box length, so one shift suffices.
                        for k in 0..D {
                            if d[k] > half[k] {
                                d[k] -= l[k];
                            } else if d[k] < -half[k] {
                                d[k] += l[k];
                            }
                        }
                        // Contact distance: 2 for two discs of radius 1 (exactly, so that
                        // the monodisperse relaxation is bit for bit what it always was).
                        let sigma = ri + rad[j as usize];
                        let r2 = d.norm_squared();
                        if r2 < sigma * sigma && r2 > 0.0 {
                            let r = r2.sqrt();
                            fi -= d * ((sigma - r) / r);
                        }
                    }
                    fs[slot] = fi;
                }
            });
    }

    fn relax_state(&mut self) -> (&mut [Vector<D>], &mut [Vector<D>], &[Vector<D>], &[f64]) {
        (&mut self.x, &mut self.v, &self.f, &self.im)
    }
}

/// Places `n` centres in the periodic box `[0, size)` and relaxes them as soft discs of
/// radius `r0`. Returns positions (m) wrapped into the box.
pub fn place<const D: usize>(
    n: usize,
    size: Vector<D>,
    r0: f64,
    theta: f64,
    rng: &mut impl rand::Rng,
) -> Result<Vec<Vector<D>>> {
    quench::<D>(n, size, r0, theta, "relaxed", |_| 1.0, rng)
}

/// Largest Θ of the relaxed protocol.
pub const THETA_MAX_RELAXED: f64 = 2.5;
/// Largest Θ of the bidisperse and polydisperse protocols.
pub const THETA_MAX: f64 = 3.5;

/// The `bidisperse` protocol's structure: like [`place`], but the soft discs of the
/// quench are a 50:50 mixture of radii R0 and R0/`ratio` (every second particle small;
/// the start positions are independent, so which ones does not matter). Ratio 1.4 is the
/// standard two-dimensional glass former: the mixture does not crystallise. Only the
/// positions are kept: the bonded model gives every particle the one radius R0.
pub fn place_bidisperse<const D: usize>(
    n: usize,
    size: Vector<D>,
    r0: f64,
    theta: f64,
    ratio: f64,
    rng: &mut impl rand::Rng,
) -> Result<Vec<Vector<D>>> {
    quench::<D>(
        n,
        size,
        r0,
        theta,
        "bidisperse",
        |i| if i % 2 == 1 { 1.0 / ratio } else { 1.0 },
        rng,
    )
}

/// The `polydisperse` protocol: like [`place`] with soft discs of the radii `radius`
/// (m), which the bonded model then keeps. Returns positions (m) wrapped into the box.
pub fn place_polydisperse<const D: usize>(
    size: Vector<D>,
    r0: f64,
    theta: f64,
    radius: &[f64],
    rng: &mut impl rand::Rng,
) -> Result<Vec<Vector<D>>> {
    quench::<D>(
        radius.len(),
        size,
        r0,
        theta,
        "polydisperse",
        |i| radius[i] / r0,
        rng,
    )
}

/// The quench of `n` soft discs of radii `rad(i)`·R0 at Θ (at R0) in the periodic box.
fn quench<const D: usize>(
    n: usize,
    size: Vector<D>,
    r0: f64,
    theta: f64,
    name: &str,
    rad: impl Fn(usize) -> f64,
    rng: &mut impl rand::Rng,
) -> Result<Vec<Vector<D>>> {
    let max = if name == "relaxed" {
        THETA_MAX_RELAXED
    } else {
        THETA_MAX
    };
    if theta > max {
        return Err(DemError::invalid(
            "theta",
            theta,
            format!("at most {max} for the {name} protocol"),
        ));
    }
    let l = size / r0;
    for k in 0..D {
        if l[k] < 4.0 {
            return Err(DemError::Packing(format!(
                "the box is only {:.2} R0 wide on axis {k}; the {name} protocol needs at least 4 R0 (use more particles or a thicker sample)",
                l[k]
            )));
        }
    }
    // Start from random sequential addition with a minimum distance: the same random
    // ensemble without the deepest overlaps, which FIRE would spend most of its time on.
    let dmin = START_D_MIN
        .min(0.8 * 2.0 * (crate::dim::rsa_jamming_limit::<D>() / theta).powf(1.0 / D as f64));
    let x: Vec<Vector<D>> = super::random::place::<D>(n, l, 1.0, dmin, theta, rng)?;
    let boundary = Boundary::Periodic(l);
    let rad: Vec<f64> = (0..n).map(rad).collect();
    // The list's reach: 2 R0 for discs no larger than R0 (exactly 2 for `relaxed`).
    let rad_max = rad.iter().copied().fold(1.0, f64::max);
    let mut discs = SoftDiscs {
        v: vec![Vector::<D>::zeros(); n],
        f: vec![Vector::<D>::zeros(); n],
        im: vec![1.0; n],
        list: ContactList::with_boundary(2.0 * rad_max, skin::<D>(), boundary),
        rad,
        boundary,
        x,
    };
    let p = FireParams {
        dt_max: 0.6,
        ..FireParams::new(0.05, 0.1, RELAX_F_TOL, RELAX_MAX_ITER)
    };
    let report = fire::minimize(&mut discs, &p, &mut Vec::new());
    if std::env::var_os("DEM_FIT_DEBUG").is_some() {
        eprintln!(
            "relaxation: {report:?}, {} list builds",
            discs.list.builds()
        );
    }
    if !report.max_force.is_finite() {
        return Err(DemError::Numerical(
            "the relaxation of the packing diverged".into(),
        ));
    }
    Ok(discs
        .x
        .iter()
        .map(|p| Vector::<D>::from_fn(|k, _| (p[k] - l[k] * (p[k] / l[k]).floor()) * r0))
        .collect())
}
