//! `dem-fit pack`: make a packing and write its statistics and figures.

use crate::dim::Vector;
use crate::error::{DemError, Result};
use crate::io::{CsvTable, write_json};
use crate::packing::{
    HexaticOrder, Packing, PackingSpec, PackingStats, Protocol, Shape, SteinhardtOrder,
};
use crate::plot;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Options of `dem-fit pack`.
#[derive(Clone, Debug)]
pub struct PackOptions {
    /// Number of particles.
    pub n: usize,
    /// Packing fraction Θ.
    pub theta: f64,
    /// Placement protocol.
    pub protocol: Protocol,
    /// Random seed.
    pub seed: u64,
    /// Sample size per axis (m); one value means a square or cube.
    pub size: Vec<f64>,
    /// Output folder.
    pub out: PathBuf,
}

/// What `packing.json` holds.
#[derive(Serialize)]
struct PackingFile<'a> {
    schema: &'static str,
    version: &'static str,
    dim: usize,
    spec: &'a PackingSpec,
    shape: &'a Shape,
    r0_m: f64,
    rigid: bool,
    #[serde(flatten)]
    stats: &'a PackingStats,
    /// 2D: the hexatic order (how crystalline, and the grain radius in R0).
    #[serde(skip_serializing_if = "Option::is_none")]
    hexatic: Option<HexaticOrder>,
    /// 3D: the Steinhardt order (mean local q6, fraction of crystal-like particles).
    #[serde(skip_serializing_if = "Option::is_none")]
    steinhardt: Option<SteinhardtOrder>,
    seconds: f64,
}

/// Makes the packing and writes DIR/packing.json, DIR/particles.csv, DIR/packing.svg and
/// DIR/d0-histogram.svg. Fails (after writing, so that the user can look at it) when the
/// network is not rigid.
pub fn run<const D: usize>(opt: &PackOptions) -> Result<PackingStats> {
    let size = size_vector::<D>(&opt.size)?;
    let shape = Shape::sized_box(size);
    let spec = PackingSpec {
        theta: opt.theta,
        protocol: opt.protocol,
        seed: opt.seed,
    };
    let t = std::time::Instant::now();
    let packing = Packing::<D>::generate(&shape, opt.n, &spec)?;
    let seconds = t.elapsed().as_secs_f64();
    let stats = packing.stats();
    let rigid = packing.check_rigid();
    let file = PackingFile {
        schema: "dem-fit/packing/1",
        version: env!("CARGO_PKG_VERSION"),
        dim: D,
        spec: &spec,
        shape: &shape,
        r0_m: packing.r0,
        rigid: rigid.is_ok(),
        stats: &stats,
        hexatic: packing.hexatic(),
        steinhardt: packing.steinhardt(),
        seconds,
    };
    write_outputs(&opt.out, &packing, &file)?;
    rigid?;
    Ok(stats)
}

fn write_outputs<const D: usize>(out: &Path, p: &Packing<D>, file: &PackingFile) -> Result<()> {
    write_json(&out.join("packing.json"), file)?;
    let z: Vec<usize> = (0..p.len()).map(|i| p.network.row(i).len()).collect();
    let header: &[&str] = if D == 2 {
        &["id", "x_m", "y_m", "z_bonds"]
    } else {
        &["id", "x_m", "y_m", "z_m", "z_bonds"]
    };
    let mut csv = CsvTable::new(header);
    for (i, x) in p.x.iter().enumerate() {
        let mut row = vec![i.to_string()];
        row.extend((0..D).map(|k| format!("{:e}", x[k])));
        row.push(z[i].to_string());
        csv.cells(row);
    }
    csv.write(&out.join("particles.csv"))?;
    let s = &file.stats;
    let title = format!(
        "{}D {} packing: N = {}, Θ = {}, mean z = {:.2}{}",
        D,
        p.spec.protocol.name(),
        s.n,
        p.spec.theta,
        s.mean_z,
        if D == 3 { " (x-y projection)" } else { "" }
    );
    plot::particles_svg(&out.join("packing.svg"), &title, &p.x, p.r0, &z)?;
    plot::histogram_svg(
        &out.join("d0-histogram.svg"),
        &format!(
            "Initial distances d0: N = {}, Θ = {}, {} protocol",
            s.n,
            p.spec.theta,
            p.spec.protocol.name()
        ),
        "d0 / R0",
        s.d0_hist_lo_r0,
        (s.d0_hist_hi_r0 - s.d0_hist_lo_r0) / s.d0_bins as f64,
        &s.d0_histogram,
    )
}

/// The sample size as a D-vector: one value for all axes, or one per axis (m).
pub fn size_vector<const D: usize>(size: &[f64]) -> Result<Vector<D>> {
    let v = match size.len() {
        1 => Vector::<D>::repeat(size[0]),
        n if n == D => Vector::<D>::from_column_slice(size),
        n => {
            return Err(DemError::invalid(
                "--size",
                format!("{n} values"),
                format!("1 or {D} lengths in m"),
            ));
        }
    };
    for k in 0..D {
        if !(v[k].is_finite() && v[k] > 0.0) {
            return Err(DemError::invalid("--size", v[k], "positive lengths in m"));
        }
    }
    Ok(v)
}
