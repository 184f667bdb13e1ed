//! `dem-fit reach`: the chart of the reachable region.

use super::*;
use anyhow::Context;

#[derive(Args, Debug)]
pub(crate) struct ReachArgs {
    /// Dimension, 2 or 3.
    #[arg(long, default_value_t = 2)]
    pub(crate) dim: usize,
    /// Particles per sample.
    #[arg(long, default_value_t = 800)]
    pub(crate) n: usize,
    /// Packing seeds per point (8 for the bundled chart: the standard error of σc's mean
    /// is then about 12 % at N = 800, against 25 % with 2).
    #[arg(long, default_value_t = 8)]
    pub(crate) seeds: usize,
    /// A 4-point grid instead of the full one: in 2D 73 points (relaxed) or 46
    /// (bidisperse), in 3D 6 (relaxed) or 9 (bidisperse).
    #[arg(long)]
    pub(crate) quick: bool,
    /// Chart these Θ values (with --ratios) instead of the bundled grid.
    #[arg(long, value_delimiter = ',', requires = "ratios")]
    pub(crate) thetas: Vec<f64>,
    /// Chart these α/β values (with --thetas).
    #[arg(long, value_delimiter = ',', requires = "thetas")]
    pub(crate) ratios: Vec<f64>,
    /// Chart these γ values (with --thetas; default 0.9).
    #[arg(long, value_delimiter = ',', requires = "thetas")]
    pub(crate) gammas: Vec<f64>,
    /// Placement protocol of the charted packings (default bidisperse).
    #[command(flatten)]
    pub(crate) pk: PackingArgs,
    /// Model options beyond the paper (default: the paper's model).
    #[command(flatten)]
    pub(crate) model: ModelArgs,
    /// Output folder.
    #[arg(long, default_value = "out/reach")]
    pub(crate) out: PathBuf,
}

pub(crate) fn reach_cmd(a: &ReachArgs) -> Result<()> {
    use dem_fit::app::study;
    if a.dim != 2 && a.dim != 3 {
        bail!("invalid --dim {}: expected 2 or 3", a.dim);
    }
    if a.seeds == 0 {
        bail!("invalid --seeds 0: expected at least 1");
    }
    let t = std::time::Instant::now();
    let protocol = a.pk.protocol(ProtocolArg::Bidisperse, None)?;
    if matches!(protocol, Protocol::Random { .. }) {
        bail!("invalid --packing random: the reach chart is made for the quenched protocols");
    }
    let grid = if a.thetas.is_empty() {
        if a.dim == 3 {
            study::reach_grid_3d(a.quick, protocol)
        } else {
            study::reach_grid(a.quick, protocol)
        }
    } else {
        if a.gammas.iter().any(|g| !(*g > 0.0 && *g < 1.0)) {
            bail!("invalid --gammas: expected ratios 0 < γ < 1");
        }
        let gammas = if a.gammas.is_empty() {
            vec![0.9]
        } else {
            a.gammas.clone()
        };
        study::custom_grid(&a.thetas, &a.ratios, &gammas)
    };
    let pts = study::reach(a.dim, &grid, a.n, a.seeds, protocol, a.model.options(None)?)
        .context("dem-fit reach")?;
    study::write_reach(&a.out, &pts)?;
    print!("{}", study::reach_csv(&pts));
    eprintln!(
        "reach: {} points in {:.1} s; wrote {}",
        pts.len(),
        t.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}
