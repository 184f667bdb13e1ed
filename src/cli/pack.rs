//! `dem-fit pack`: a packing and its statistics.

use super::*;
use anyhow::Context;
use dem_fit::app::pack::{self, PackOptions};

#[derive(Args, Debug)]
pub(crate) struct PackArgs {
    /// Dimension: 2 (discs) or 3 (spheres).
    #[arg(long, default_value_t = 2)]
    pub(crate) dim: usize,
    /// Number of particles.
    #[arg(long, default_value_t = 2500)]
    pub(crate) n: usize,
    /// Packing fraction Θ = N·v(R0)/V (default: 0.9 in 2D, 0.75 in 3D for `relaxed`;
    /// 1.5 for `random`).
    #[arg(long)]
    pub(crate) theta: Option<f64>,
    /// Placement protocol (default relaxed).
    #[command(flatten)]
    pub(crate) pk: PackingArgs,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Sample size in m: one value (square or cube) or one per axis, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.01",
        allow_negative_numbers = true
    )]
    pub(crate) size: Vec<f64>,
    /// Output folder.
    #[arg(long, default_value = "out/pack")]
    pub(crate) out: PathBuf,
}

pub(crate) fn pack_cmd(a: &PackArgs) -> Result<()> {
    check_dim(a.dim)?;
    let protocol = a.pk.protocol(ProtocolArg::Relaxed, None)?;
    let theta = a.theta.unwrap_or(default_theta_for(protocol, a.dim));
    let opt = PackOptions {
        n: a.n,
        theta,
        protocol,
        seed: a.seed,
        size: a.size.clone(),
        out: a.out.clone(),
    };
    let stats = dem_fit::by_dim!(a.dim, pack::run(&opt))
        .with_context(|| format!("dem-fit pack --dim {} --n {} --theta {theta}", a.dim, a.n))?;
    eprintln!(
        "packing: N = {}, bonds = {}, mean z = {:.3}, d0 = {:.3e} ± {:.2e} m; wrote {}",
        stats.n,
        stats.bonds,
        stats.mean_z,
        stats.d0_mean,
        stats.d0_std,
        a.out.display()
    );
    Ok(())
}
