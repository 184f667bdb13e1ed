//! Sample shapes: a packing is made in a box and cut to one of these.

use crate::dim::Vector;
use serde::{Deserialize, Serialize};

/// A region of space that a sample fills (all lengths in m).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Shape {
    /// An axis-aligned box (a rectangle in 2D) from `lo` to `hi` (m). Tiles, plates and
    /// the quasi-static samples are boxes.
    Box {
        /// Lower corner (m).
        lo: Vec<f64>,
        /// Upper corner (m).
        hi: Vec<f64>,
    },
    /// A ball (a disc in 2D) of `radius` (m) around `center` (m).
    Ball {
        /// Centre (m).
        center: Vec<f64>,
        /// Radius (m).
        radius: f64,
    },
}

impl Shape {
    /// A box from the origin to `size` (m).
    pub fn sized_box<const D: usize>(size: Vector<D>) -> Self {
        Shape::Box {
            lo: vec![0.0; D],
            hi: size.iter().copied().collect(),
        }
    }

    fn vec<const D: usize>(v: &[f64]) -> Vector<D> {
        Vector::<D>::from_fn(|k, _| v.get(k).copied().unwrap_or(0.0))
    }

    /// Whether the shape's vectors have D components.
    pub fn has_dim(&self, d: usize) -> bool {
        match self {
            Shape::Box { lo, hi } => lo.len() == d && hi.len() == d,
            Shape::Ball { center, .. } => center.len() == d,
        }
    }

    /// Whether `x` lies inside.
    pub fn contains<const D: usize>(&self, x: &Vector<D>) -> bool {
        match self {
            Shape::Box { lo, hi } => (0..D).all(|k| x[k] >= lo[k] && x[k] < hi[k]),
            Shape::Ball { center, radius } => (x - Self::vec::<D>(center)).norm() < *radius,
        }
    }

    /// The bounding box (lower and upper corner, m).
    pub fn bounds<const D: usize>(&self) -> (Vector<D>, Vector<D>) {
        match self {
            Shape::Box { lo, hi } => (Self::vec::<D>(lo), Self::vec::<D>(hi)),
            Shape::Ball { center, radius } => {
                let c = Self::vec::<D>(center);
                (c.add_scalar(-radius), c.add_scalar(*radius))
            }
        }
    }

    /// The D-dimensional measure (m² in 2D, m³ in 3D).
    pub fn measure<const D: usize>(&self) -> f64 {
        match self {
            Shape::Box { .. } => {
                let (lo, hi) = self.bounds::<D>();
                (hi - lo).iter().product()
            }
            Shape::Ball { radius, .. } => crate::dim::particle_measure::<D>(*radius),
        }
    }

    /// Whether two shapes' regions overlap (conservative for ball-box: bounding boxes).
    pub fn overlaps<const D: usize>(&self, other: &Shape) -> bool {
        match (self, other) {
            (
                Shape::Ball {
                    center: a,
                    radius: ra,
                },
                Shape::Ball {
                    center: b,
                    radius: rb,
                },
            ) => (Self::vec::<D>(a) - Self::vec::<D>(b)).norm() < ra + rb,
            (Shape::Ball { center, radius }, Shape::Box { .. })
            | (Shape::Box { .. }, Shape::Ball { center, radius }) => {
                let (lo, hi) = if let Shape::Box { .. } = self {
                    self.bounds::<D>()
                } else {
                    other.bounds::<D>()
                };
                let c = Self::vec::<D>(center);
                let nearest = Vector::<D>::from_fn(|k, _| c[k].clamp(lo[k], hi[k]));
                (nearest - c).norm() < *radius
            }
            _ => {
                let (alo, ahi) = self.bounds::<D>();
                let (blo, bhi) = other.bounds::<D>();
                (0..D).all(|k| alo[k] < bhi[k] && blo[k] < ahi[k])
            }
        }
    }
}
