//! `dem-fit study` and `dem-fit reach`: measured trade-offs, one module per study.

mod accuracy;
mod fig4;
mod paired;
mod reach;
mod size;

pub use accuracy::*;
pub use fig4::*;
pub use paired::*;
pub use reach::*;
pub use size::*;

use crate::app::curve::CurveOptions;
use crate::loading::{LoadSpec, TestKind};
use crate::packing::{PackingSpec, Protocol};

/// The studies' reference sample with `n` particles: the `dem-fit curve` defaults (2D
/// relaxed Θ = 0.9, a 10 mm square, α = 20 GPa, β = 350 GPa, γ = 0.9, ρ = 3210 kg/m³,
/// the default tension test, one realisation from seed 1).
pub fn reference_sample(n: usize) -> CurveOptions {
    CurveOptions {
        n,
        packing: PackingSpec {
            theta: 0.9,
            protocol: Protocol::Relaxed,
            seed: 1,
        },
        size: vec![0.01],
        alpha: crate::model::REFERENCE_ALPHA_PA,
        beta: crate::model::REFERENCE_BETA_PA,
        gamma: crate::model::REFERENCE_GAMMA,
        density: crate::model::REFERENCE_DENSITY_KG_M3,
        model: crate::model::ModelOptions::PAPER,
        load: LoadSpec::new(TestKind::Tension),
        realizations: 1,
        out: ".".into(),
        progress: false,
        stop: crate::stop::StopFlag::new(),
    }
}
