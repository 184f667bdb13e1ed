//! Packings (paper Figs. 3 and 5): N monodisperse particles of radius R0 at packing
//! fraction Θ = N·v(R0)/V, made by one of two protocols and cut to a sample shape; every
//! overlapping pair (d0 < 2R0) is then bonded with rest length d0.
//!
//! - `random`: random sequential addition with a minimum centre distance d_min;
//! - `relaxed`: random placement, then FIRE relaxation of soft discs of diameter 2R0 in a
//!   periodic box until mechanically stable, then cut to shape (a polycrystal: hexagonal
//!   grains in 2D);
//! - `bidisperse`: the same quench of a 50:50 mixture of soft discs of radii R0 and
//!   R0/ratio (ratio 1.4: the standard glass former), which does not crystallise; the
//!   bonded model is the paper's, with the one radius R0 (an unordered network of
//!   monodisperse particles).

mod order;
mod random;
mod relaxed;
mod shape;
mod stats;

pub use order::{HexaticOrder, SteinhardtOrder, hexatic_order, steinhardt_order};
pub use shape::Shape;
pub use stats::PackingStats;

use crate::dim::{self, Vector};
use crate::engine::{BondNetwork, System};
use crate::error::{DemError, Result};
use crate::model::{ModelOptions, ModelParams};
use serde::{Deserialize, Serialize};

/// How the particles are placed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "protocol", rename_all = "snake_case", deny_unknown_fields)]
pub enum Protocol {
    /// Random sequential addition with minimum centre distance `d_min_r0`·R0.
    Random {
        /// Minimum centre distance in units of R0 (> 0: the r⁻¹² repulsion is singular at 0).
        d_min_r0: f64,
    },
    /// Random placement relaxed by FIRE as soft discs of diameter 2R0 in a periodic box.
    Relaxed,
    /// Random placement relaxed by FIRE as a 50:50 mixture of soft discs of radii R0 and
    /// R0/`radius_ratio`; bonds and potentials then use the one radius R0.
    Bidisperse {
        /// Ratio of the two radii of the quench (> 1; 1.4 is the standard glass former).
        radius_ratio: f64,
    },
    /// Particles of radii uniform in R0·[1 − `width`, 1 + `width`] (R0 the mean radius),
    /// quenched by FIRE as soft discs of those radii; bonds where d0 < R_i + R_j, Eq. 3 at
    /// d > R_i + R_j, never-bonded pairs repel from R_i + R_j; the prefactors of Eqs. 1-2
    /// keep the one R0.
    Polydisperse {
        /// Relative half-width of the radius distribution (0 < width ≤ 0.5).
        width: f64,
    },
}

/// Default width of the `polydisperse` protocol: radii uniform in R0·[0.75, 1.25], a
/// ratio of 1:1.67 as in PFC's specimens.
pub const DEFAULT_WIDTH: f64 = 0.25;

/// Default radius ratio of the `bidisperse` protocol (the standard 2D glass former).
pub const DEFAULT_RADIUS_RATIO: f64 = 1.4;

/// The protocols' names, for error messages.
pub const PROTOCOL_NAMES: &str = "relaxed, bidisperse, polydisperse or random";

impl Protocol {
    /// The protocol's name, as on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            Protocol::Random { .. } => "random",
            Protocol::Relaxed => "relaxed",
            Protocol::Bidisperse { .. } => "bidisperse",
            Protocol::Polydisperse { .. } => "polydisperse",
        }
    }

    /// An error unless the protocol's parameter is in range (field names as in a card).
    pub fn validate(&self) -> Result<()> {
        match *self {
            Protocol::Random { d_min_r0 } if !(d_min_r0.is_finite() && d_min_r0 > 0.0) => Err(
                DemError::invalid("d_min", d_min_r0, "a positive distance in units of R0"),
            ),
            Protocol::Bidisperse { radius_ratio }
                if !(radius_ratio.is_finite() && radius_ratio > 1.0 && radius_ratio <= 3.0) =>
            {
                Err(DemError::invalid(
                    "radius_ratio",
                    radius_ratio,
                    "a ratio of the two radii with 1 < ratio ≤ 3",
                ))
            }
            Protocol::Polydisperse { width }
                if !(width.is_finite() && width > 0.0 && width <= 0.5) =>
            {
                Err(DemError::invalid(
                    "width",
                    width,
                    "a relative half-width of the radii with 0 < width ≤ 0.5",
                ))
            }
            _ => Ok(()),
        }
    }
}

/// Everything that defines a packing besides its shape and size.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PackingSpec {
    /// Packing fraction Θ at radius R0 (dimensionless).
    pub theta: f64,
    /// Placement protocol.
    pub protocol: Protocol,
    /// Random seed.
    pub seed: u64,
}

/// A generated, bonded packing.
#[derive(Clone, Debug)]
pub struct Packing<const D: usize> {
    /// Particle centres (m), in a space-filling-curve order for cache locality.
    pub x: Vec<Vector<D>>,
    /// Particle radius R0 (m).
    pub r0: f64,
    /// The shape the packing fills.
    pub shape: Shape,
    /// How it was made.
    pub spec: PackingSpec,
    /// Bonds between all pairs with d0 < 2R0.
    pub network: BondNetwork,
}

/// Version of the packing algorithms; part of the cache key, so that a change of the
/// protocols never reuses packings made by an older version.
pub const PACKING_ALGORITHM_VERSION: u32 = 1;

/// Default packing fraction of the relaxed protocol (2D: brittle like a ceramic, MODEL.md).
pub fn default_theta<const D: usize>() -> f64 {
    if D == 2 { 0.9 } else { 0.75 }
}

/// Default packing fraction of the bidisperse protocol (rigid with margin: z ≈ 5 in 2D).
pub fn default_bidisperse_theta<const D: usize>() -> f64 {
    if D == 2 { 1.2 } else { 1.0 }
}

/// Default packing fraction of the polydisperse protocol (at the mean radius).
pub fn default_polydisperse_theta<const D: usize>() -> f64 {
    if D == 2 { 0.95 } else { 0.75 }
}

impl<const D: usize> Packing<D> {
    /// Makes a packing of `n` particles filling `shape` (for a box exactly `n`; for other
    /// shapes about `n`, from a box packing cut to the shape).
    pub fn generate(shape: &Shape, n: usize, spec: &PackingSpec) -> Result<Self> {
        if !shape.has_dim(D) {
            return Err(DemError::invalid(
                "shape",
                format!("{shape:?}"),
                format!("{D} coordinates"),
            ));
        }
        let (lo, hi) = shape.bounds::<D>();
        let size = hi - lo;
        for k in 0..D {
            if !crate::error::limits::within(size[k], crate::error::limits::LENGTH_M) {
                return Err(DemError::invalid(
                    "size",
                    size[k],
                    "a length in m from 1e-9 m to 1e3 m on every axis",
                ));
            }
        }
        if n == 0 {
            return Err(DemError::invalid("n", 0, "at least 1 particle"));
        }
        if !crate::error::limits::within(spec.theta, crate::error::limits::THETA) {
            return Err(DemError::invalid(
                "theta",
                spec.theta,
                "a packing fraction Θ with 0 < Θ ≤ 20",
            ));
        }
        spec.protocol.validate()?;
        crate::memory::check("a packing and its system", "N", D, n, spec.theta, 1)?;
        let measure = shape.measure::<D>();
        let r0 = dim::radius_for_theta::<D>(n, spec.theta, measure);
        let box_measure: f64 = size.iter().product();
        let n_box = ((n as f64) * box_measure / measure).round().max(1.0) as usize;
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(spec.seed);
        let mut radius: Option<Vec<f64>> = None;
        let mut x = match spec.protocol {
            Protocol::Random { d_min_r0 } => {
                random::place::<D>(n_box, size, r0, d_min_r0, spec.theta, &mut rng)?
            }
            Protocol::Polydisperse { width } => {
                use rand::RngExt;
                let rad: Vec<f64> = (0..n_box)
                    .map(|_| r0 * (1.0 + width * (2.0 * rng.random::<f64>() - 1.0)))
                    .collect();
                let x = relaxed::place_polydisperse::<D>(size, r0, spec.theta, &rad, &mut rng)?;
                radius = Some(rad);
                x
            }
            Protocol::Relaxed => relaxed::place::<D>(n_box, size, r0, spec.theta, &mut rng)?,
            Protocol::Bidisperse { radius_ratio } => {
                relaxed::place_bidisperse::<D>(n_box, size, r0, spec.theta, radius_ratio, &mut rng)?
            }
        };
        for p in &mut x {
            *p += lo;
        }
        let network = match radius {
            None => {
                x.retain(|p| shape.contains(p));
                if x.is_empty() {
                    return Err(DemError::Packing(format!(
                        "no particle lies inside {shape:?}"
                    )));
                }
                sort_spatially(&mut x, 2.0 * r0);
                BondNetwork::from_positions(&x, 2.0 * r0)
            }
            Some(rad) => {
                let mut xr: Vec<(Vector<D>, f64)> = x
                    .into_iter()
                    .zip(rad)
                    .filter(|(p, _)| shape.contains(p))
                    .collect();
                if xr.is_empty() {
                    return Err(DemError::Packing(format!(
                        "no particle lies inside {shape:?}"
                    )));
                }
                sort_pairs_spatially(&mut xr, 2.0 * r0);
                x = xr.iter().map(|p| p.0).collect();
                BondNetwork::from_positions_radii(&x, xr.iter().map(|p| p.1).collect())
            }
        };
        Ok(Packing {
            x,
            r0,
            shape: shape.clone(),
            spec: *spec,
            network,
        })
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Coordination and d0 statistics.
    pub fn stats(&self) -> PackingStats {
        PackingStats::of(&self.network, self.r0)
    }

    /// The bond-orientational (hexatic) order: |ψ6| and the orientational correlation
    /// length, about a grain's radius (2D only; None in 3D).
    pub fn hexatic(&self) -> Option<HexaticOrder> {
        hexatic_order(&self.x, &self.network, self.r0)
    }

    /// The Steinhardt bond order: mean local q6 and the fraction of crystal-like
    /// particles (3D only; None in 2D).
    pub fn steinhardt(&self) -> Option<SteinhardtOrder> {
        steinhardt_order(&self.x, &self.network, self.r0)
    }

    /// An error unless the network is rigid: mean coordination z ≥ 2D (central forces).
    pub fn check_rigid(&self) -> Result<()> {
        let z = self.network.mean_coordination();
        let threshold = dim::rigidity_threshold::<D>();
        if z < threshold {
            let hint = match self.spec.protocol {
                Protocol::Relaxed => format!(
                    "Raise --theta above {:.2} (now {}) so that more particles overlap.",
                    if D == 2 { 0.88 } else { 0.7 },
                    self.spec.theta
                ),
                Protocol::Bidisperse { .. } => format!(
                    "Raise --theta above {:.2} (now {}) so that more particles overlap.",
                    if D == 2 { 1.1 } else { 1.0 },
                    self.spec.theta
                ),
                Protocol::Polydisperse { .. } => format!(
                    "Raise --theta (now {}) so that more particles overlap.",
                    self.spec.theta
                ),
                Protocol::Random { d_min_r0 } => format!(
                    "Raise --theta (now {}) or lower --d-min (now {} R0).",
                    self.spec.theta, d_min_r0
                ),
            };
            return Err(DemError::NotRigid { z, threshold, hint });
        }
        Ok(())
    }

    /// Mass of one particle (kg) for a material of `density` (kg/m³): the sample has the
    /// material's density, ρ·V/N, with 2D particles as cylinders of height 2R0.
    pub fn particle_mass(&self, density: f64) -> f64 {
        density * dim::volume::<D>(self.shape.measure::<D>(), self.r0) / self.len() as f64
    }

    /// A system of these particles at rest with the given parameters and density (kg/m³),
    /// under the paper's model.
    pub fn to_system(&self, alpha: f64, beta: f64, gamma: f64, density: f64) -> Result<System<D>> {
        self.to_system_with(alpha, beta, gamma, density, ModelOptions::PAPER)
    }

    /// [`Packing::to_system`] with model options beyond the paper.
    pub fn to_system_with(
        &self,
        alpha: f64,
        beta: f64,
        gamma: f64,
        density: f64,
        options: ModelOptions,
    ) -> Result<System<D>> {
        let params = ModelParams {
            alpha,
            beta,
            gamma,
            r0: self.r0,
            options,
        };
        params.validate()?;
        if !crate::error::limits::within(density, crate::error::limits::DENSITY_KG_M3) {
            return Err(DemError::invalid(
                "density",
                density,
                "a density in kg/m³ from 1e-3 to 1e6",
            ));
        }
        let m = self.particle_mass(density);
        Ok(System::new(
            self.x.clone(),
            vec![m; self.len()],
            self.network.clone(),
            params,
        ))
    }
}

/// Reorders points along a Morton (Z-order) curve of cells of side `cell` (m), so that
/// particles close in space are close in memory.
fn sort_spatially<const D: usize>(x: &mut [Vector<D>], cell: f64) {
    if x.is_empty() {
        return;
    }
    let key = morton_key(x, cell);
    x.sort_by(|a, b| key(a).cmp(&key(b)).then(a[0].total_cmp(&b[0])));
}

/// [`sort_spatially`] of points that carry a value (a radius) along.
fn sort_pairs_spatially<const D: usize>(x: &mut [(Vector<D>, f64)], cell: f64) {
    if x.is_empty() {
        return;
    }
    let pts: Vec<Vector<D>> = x.iter().map(|p| p.0).collect();
    let key = morton_key(&pts, cell);
    x.sort_by(|a, b| key(&a.0).cmp(&key(&b.0)).then(a.0[0].total_cmp(&b.0[0])));
}

/// The Morton key of a point, over cells of side `cell` (m) from the points' lower corner.
fn morton_key<const D: usize>(x: &[Vector<D>], cell: f64) -> impl Fn(&Vector<D>) -> u64 + use<D> {
    let mut lo = x[0];
    for p in x.iter() {
        for k in 0..D {
            lo[k] = lo[k].min(p[k]);
        }
    }
    move |p: &Vector<D>| -> u64 {
        let mut key = 0u64;
        let bits = 63 / D as u32;
        for b in (0..bits).rev() {
            for k in 0..D {
                let c = ((p[k] - lo[k]) / cell) as u64;
                key = (key << 1) | ((c >> b) & 1);
            }
        }
        key
    }
}

impl<const D: usize> Packing<D> {
    /// Like [`Packing::generate`], but keeps the particle positions in `dir` (a cache of
    /// packings keyed by dimension, N, Θ, protocol, seed and shape) and reuses them on the
    /// next call. Relaxed packings of 10⁵ particles take minutes to make; a cached one
    /// loads in milliseconds. A cache file that cannot be read is ignored and rewritten.
    pub fn generate_cached(
        shape: &Shape,
        n: usize,
        spec: &PackingSpec,
        dir: &std::path::Path,
    ) -> Result<Self> {
        if crate::error::limits::within(spec.theta, crate::error::limits::THETA) {
            crate::memory::check("a packing and its system", "N", D, n, spec.theta, 1)?;
        }
        let key = format!(
            "{D}d-n{n}-v{PACKING_ALGORITHM_VERSION}-{:?}-{:?}",
            spec, shape
        );
        let h = crate::provenance::hash(key.as_bytes());
        let path = dir.join(format!("packing-{D}d-n{n}-{h:016x}.bin"));
        // Layout: R0, then D coordinates per particle (m), then for a protocol with
        // per-particle radii one radius per particle (m).
        let per = D + usize::from(matches!(spec.protocol, Protocol::Polydisperse { .. }));
        if let Some(p) = std::fs::read(&path)
            .ok()
            .and_then(|b| Self::from_cache_bytes(&b, shape, n, spec))
        {
            return Ok(p);
        }
        let p = Self::generate(shape, n, spec)?;
        let mut bytes = Vec::with_capacity(8 * (1 + D * p.len()));
        bytes.extend_from_slice(&p.r0.to_le_bytes());
        for x in &p.x {
            for k in 0..D {
                bytes.extend_from_slice(&x[k].to_le_bytes());
            }
        }
        if per > D {
            for r in &p.network.radius {
                bytes.extend_from_slice(&r.to_le_bytes());
            }
        }
        let _ = std::fs::create_dir_all(dir);
        let _ = crate::io::write_atomic(&path, &bytes);
        Ok(p)
    }

    /// The packing a cache file holds (R0, then D coordinates per particle, then a
    /// polydisperse protocol's radii; f64, little-endian), if it is a packing of this
    /// request: R0 that of `n` particles at the spec's Θ in `shape`, every value finite,
    /// a whole number of particles, at most 2n, each inside the shape's bounding box
    /// grown by 2R0, radii positive and below 10 R0. Anything else is None: a cache
    /// miss.
    pub fn from_cache_bytes(
        bytes: &[u8],
        shape: &Shape,
        n: usize,
        spec: &PackingSpec,
    ) -> Option<Self> {
        if !shape.has_dim(D) || n == 0 || !(spec.theta.is_finite() && spec.theta > 0.0) {
            return None;
        }
        let per = D + usize::from(matches!(spec.protocol, Protocol::Polydisperse { .. }));
        let vals: Vec<f64> = bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .collect();
        let expected_r0 = dim::radius_for_theta::<D>(n, spec.theta, shape.measure::<D>());
        if !bytes.len().is_multiple_of(8)
            || !cached_is_valid::<D>(&vals, per, n, shape)
            || (vals[0] - expected_r0).abs() > 1e-9 * expected_r0
        {
            return None;
        }
        let r0 = vals[0];
        let m = (vals.len() - 1) / per;
        let x: Vec<Vector<D>> = vals[1..1 + D * m]
            .chunks_exact(D)
            .map(Vector::<D>::from_column_slice)
            .collect();
        let network = if per > D {
            BondNetwork::from_positions_radii(&x, vals[1 + D * m..].to_vec())
        } else {
            BondNetwork::from_positions(&x, 2.0 * r0)
        };
        Some(Packing {
            x,
            r0,
            shape: shape.clone(),
            spec: *spec,
            network,
        })
    }
}

/// Whether the values of a cache file are a packing for `n` particles in `shape`: R0 and
/// every coordinate and radius finite, R0 and the radii positive, a whole number of
/// particles (at most 2n), each inside the shape's bounding box grown by 2R0.
fn cached_is_valid<const D: usize>(vals: &[f64], per: usize, n: usize, shape: &Shape) -> bool {
    if vals.len() < 2 || !(vals.len() - 1).is_multiple_of(per) {
        return false;
    }
    let r0 = vals[0];
    let m = (vals.len() - 1) / per;
    if !(r0.is_finite() && r0 > 0.0) || m > 2 * n.max(1) {
        return false;
    }
    let (lo, hi) = shape.bounds::<D>();
    let inside = vals[1..1 + D * m].chunks_exact(D).all(|x| {
        (0..D).all(|k| x[k].is_finite() && x[k] >= lo[k] - 2.0 * r0 && x[k] <= hi[k] + 2.0 * r0)
    });
    let radii = vals[1 + D * m..]
        .iter()
        .all(|r| r.is_finite() && *r > 0.0 && *r < 10.0 * r0);
    inside && radii
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cache file that is not a packing of the request (corrupted values, truncated) is
    /// a miss: the packing is made again, the same as without a cache, and the file is
    /// replaced by a good one.
    #[test]
    fn a_corrupted_cache_file_is_a_miss_not_a_packing() {
        let dir = std::env::temp_dir().join(format!("dem-fit-cache-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let shape = Shape::sized_box(Vector::<2>::repeat(0.01));
        let spec = PackingSpec {
            theta: 0.9,
            protocol: Protocol::Relaxed,
            seed: 3,
        };
        let fresh = Packing::<2>::generate(&shape, 300, &spec).unwrap();
        let first = Packing::<2>::generate_cached(&shape, 300, &spec, &dir).unwrap();
        assert_eq!(first.x, fresh.x);
        let file = std::fs::read_dir(&dir)
            .unwrap()
            .next()
            .unwrap()
            .unwrap()
            .path();
        let good = std::fs::read(&file).unwrap();
        let mut nan = good.clone();
        nan[8..16].copy_from_slice(&f64::NAN.to_le_bytes());
        let mut far = good.clone();
        far[8..16].copy_from_slice(&1e3f64.to_le_bytes());
        let truncated = good[..good.len() - 5].to_vec();
        let zero_r0 = [0u8; 8]
            .iter()
            .chain(&good[8..])
            .copied()
            .collect::<Vec<u8>>();
        for bad in [nan, far, truncated, zero_r0, Vec::new()] {
            std::fs::write(&file, &bad).unwrap();
            let p = Packing::<2>::generate_cached(&shape, 300, &spec, &dir).unwrap();
            assert_eq!(p.x, fresh.x);
            assert_eq!(std::fs::read(&file).unwrap(), good);
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
