//! The fit's outputs: the stress-strain figures of the card's own tests, then the card,
//! written last and atomically so that a card always has its figures.

use super::FitOptions;
use super::shape::ShapeParams;
use super::verify::Verified;
use crate::card::MaterialCard;
use crate::error::Result;
use crate::io::write_json;
use crate::loading::{Curve, TestKind};
use std::path::PathBuf;

/// Writes `DIR/<m>-tension.svg`, `DIR/<m>-compression.svg` and `DIR/<m>.json` and
/// returns them after `history` (the history CSV, already written).
pub(super) fn write<const D: usize>(
    opt: &FitOptions,
    verified: &Verified,
    best: ShapeParams,
    card: &MaterialCard,
    history: PathBuf,
) -> Result<Vec<PathBuf>> {
    let p = &opt.material.properties;
    let name = &card.material;
    let ev = &verified.evaluation;
    let (alpha, beta, mean) = (verified.alpha, verified.beta, &verified.mean);
    let n = card.fit.as_ref().map_or(0, |f| f.n_requested);
    let mut files = vec![history];
    for (kind, idx, target_strength) in [
        (TestKind::Tension, 0usize, p.tensile_strength.value),
        (TestKind::Compression, 1, p.compressive_strength.value),
    ] {
        let path = opt.out.join(format!("{name}-{}.svg", kind.name()));
        let curves: Vec<(String, &Curve)> = if idx == 0 {
            &ev.tension
        } else {
            &ev.compression
        }
        .iter()
        .enumerate()
        .map(|(k, c)| (format!("seed {}", opt.seed + k as u64), c))
        .collect();
        let options = match best.tensile_strain {
            None => String::new(),
            Some(e) => format!(
                ", ε_t = {e:.3e}, λ = {}, κ = {}",
                opt.model.repulsion_onset, opt.model.angle_stiffness
            ),
        };
        let title = format!(
            "{name} {D}D {}: fitted α = {:.3e} Pa, β = {:.3e} Pa, γ = {:.*}, Θ = {:.4}{options}, N = {}",
            kind.name(),
            alpha,
            beta,
            if best.tensile_strain.is_some() { 4 } else { 3 },
            best.gamma,
            best.theta,
            ev.n_or(n),
        );
        crate::plot::curve_svg(
            &path,
            &title,
            &curves,
            Some(mean[idx]),
            Some((p.youngs_modulus.value, target_strength)),
        )?;
        files.push(path);
    }
    let card_path = opt.out.join(format!("{name}.json"));
    write_json(&card_path, card)?;
    files.push(card_path);
    Ok(files)
}
