//! # dem-fit
//!
//! M.O. Steinhauser's discrete particle model of brittle ceramics ("Discrete Particle
//! Methods for Simulating High-Velocity Impact Phenomena"): a ceramic is a network of
//! overlapping soft particles joined by springs (Eq. 2) that break in tension (Eq. 3) or
//! compression (Eq. 4), with a Lennard-Jones-type repulsion (Eq. 1) that keeps pieces
//! apart. One code base serves 2D (discs) and 3D (spheres) through a const generic
//! dimension `D`.
//!
//! Units are SI throughout: m, s, kg, N, Pa, J. α and β are stresses (Pa).
//!
//! Layout:
//! - [`model`]: the pair potentials and failure criteria (Eqs. 1-4);
//! - [`dim`]: everything that depends on the dimension;
//! - [`packing`]: particle placement (random, relaxed), shapes, bonds, statistics;
//! - [`engine`]: state, neighbour search, force kernel, Verlet, FIRE, energy ledger;
//! - [`bench`](mod@bench): the throughput benchmark;
//! - [`material`], [`card`] (typed report sections), [`impact::scene`]: the input files,
//!   and [`schema`]: their JSON Schemas;
//! - [`plot`], [`io`]: SVG figures and atomic file output;
//! - [`stats`], [`provenance`]: the bottom layer (means over realisations; build ids and hashes);
//! - [`memory`]: the memory estimate and the check that refuses a run that would not fit;
//! - [`cluster`]: ensembles spread over the ranks of an MPI job (feature `mpi`).

// Loops over the D axes index several vectors at once; an iterator chain would hide that.
#![allow(clippy::needless_range_loop)]

pub mod app;
pub mod bench;
pub mod card;
pub mod cluster;
pub mod dim;
pub mod engine;
pub mod error;
pub mod fit;
pub mod impact;
pub mod io;
pub mod loading;
pub mod material;
pub mod memory;
pub mod model;
pub mod packing;
pub mod plot;
pub mod provenance;
pub mod schema;
pub mod stats;
pub mod stop;

pub use error::{DemError, Result};
