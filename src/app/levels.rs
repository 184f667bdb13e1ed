//! `dem-fit study accuracy --material M`: what each accuracy level of the fit buys in
//! portability and what it costs in time.
//!
//! Each level (`quick`, `standard`, `precise`) fits the material from the same start, and
//! every card, quick's included, is then checked the same way: on max(8, K) fresh
//! packings at the fitted N and at 4 N (the card's own checks, seeds 1001…). What a level buys is how
//! close those fresh packings come to the material's targets; what it costs is the
//! level's wall time as shipped (quick runs no checks, so its time is the fit alone).

use crate::card::MaterialCard;
use crate::error::{DemError, Result};
use crate::fit::objective::{TARGET_NAMES, target_values};
use crate::fit::{self, Accuracy, FitOptions};
use crate::io::{CsvTable, write_atomic};
use std::path::{Path, PathBuf};

/// The quantities a level is judged on: E_c, σt and σc (indices into [`TARGET_NAMES`]);
/// E_t is out of reach of the paper's model on every ceramic card and has weight 0.
pub const JUDGED: [usize; 3] = [1, 2, 3];

/// One accuracy level, measured.
#[derive(Clone, Debug)]
pub struct LevelRow {
    /// The level.
    pub level: Accuracy,
    /// Particles per sample, realisations per evaluation, Nelder-Mead iteration limit.
    pub n: usize,
    /// See `n`.
    pub realizations: usize,
    /// See `n`.
    pub max_iters: u64,
    /// Shape evaluations and quasi-static tests the fit ran (checks excluded).
    pub evaluations: u64,
    /// Tests of the fit and its checks.
    pub simulations: u64,
    /// Wall time of the fit (stages 1-3), of the fresh-seed check at N and of the size
    /// check at 4 N (s).
    pub fit_s: f64,
    /// See `fit_s`.
    pub fresh_s: f64,
    /// See `fit_s`.
    pub size_s: f64,
    /// What the level costs as shipped (s): the fit alone for quick, with its checks for
    /// the others.
    pub level_s: f64,
    /// Relative error against the target of E_t, E_c, σt, σc: the card's prediction (its
    /// fitted packings), the mean of the fresh packings at N, and at 4 N (max(8, K) each).
    pub err_card: [f64; 4],
    /// See `err_card`.
    pub err_fresh: [f64; 4],
    /// Standard error of the fresh mean at N, relative (E_t, E_c, σt, σc).
    pub se_fresh: [f64; 4],
    /// See `err_card`.
    pub err_4n: [f64; 4],
    /// Per-realisation coefficient of variation of σc on the fresh packings at N.
    pub cv_sc_fresh: f64,
    /// What the card's checks list as failing the bar.
    pub seed_dependent: Vec<String>,
    /// See `seed_dependent`.
    pub size_dependent: Vec<String>,
    /// Where the level's card was written.
    pub card: PathBuf,
}

impl LevelRow {
    /// The worst |error| over E_c, σt and σc of one of the error arrays.
    pub fn worst(err: &[f64; 4]) -> f64 {
        JUDGED.iter().map(|&k| err[k].abs()).fold(0.0, f64::max)
    }
}

/// Runs the fit at each of `levels` (each card and its files in `out/<level>/`), every
/// level with the card's checks at N and 4 N, and measures the cards against the targets.
/// `base` gives everything but the level, its checks and the output folder.
pub fn levels(base: &FitOptions, levels: &[Accuracy], out: &Path) -> Result<Vec<LevelRow>> {
    let targets = target_values(&base.material);
    let mut rows = Vec::new();
    for &level in levels {
        let dir = out.join(level.name());
        let opt = FitOptions {
            accuracy: level,
            check_factor: Some(4),
            out: dir.clone(),
            ..base.clone()
        };
        let set = level.settings();
        let r = fit::run(&opt)?;
        let card_path = dir.join(format!("{}.json", base.material.material));
        let row = measure(&r.card, &card_path, level, set, &targets)?;
        rows.push(row);
    }
    Ok(rows)
}

fn measure(
    card: &MaterialCard,
    path: &Path,
    level: Accuracy,
    set: fit::AccuracySettings,
    targets: &[f64; 4],
) -> Result<LevelRow> {
    let missing = |field: &str| DemError::Parse {
        path: path.display().to_string(),
        message: format!("field `{field}` is missing: the level's card has no checks"),
    };
    let predicted = card.predicted.ok_or_else(|| missing("predicted"))?;
    let f = card.fit.as_ref().ok_or_else(|| missing("fit"))?;
    let c = card.check.as_ref().ok_or_else(|| missing("check"))?;
    let fresh = c
        .fresh_seeds
        .as_deref()
        .ok_or_else(|| missing("check.fresh_seeds"))?;
    let fresh_k = fresh.seeds.len().max(1) as f64;
    let (card_p, fresh_p, size_p) = (
        predicted.values.to_array(),
        fresh.predicted.0.to_array(),
        c.predicted.0.to_array(),
    );
    let err_card = std::array::from_fn(|k| card_p[k].mean / targets[k] - 1.0);
    let err_fresh = std::array::from_fn(|k| fresh_p[k].value.mean / targets[k] - 1.0);
    let se_fresh = std::array::from_fn(|k| fresh_p[k].value.cv() / fresh_k.sqrt());
    let err_4n = std::array::from_fn(|k| size_p[k].value.mean / targets[k] - 1.0);
    let (fit_s, fresh_s, size_s) = (f.fit_seconds, fresh.seconds, c.seconds);
    Ok(LevelRow {
        level,
        n: f.n,
        realizations: f.realizations,
        max_iters: set.max_iters,
        evaluations: f.evaluations as u64,
        simulations: f.simulations as u64,
        fit_s,
        fresh_s,
        size_s,
        level_s: if set.check_factor == 0 {
            fit_s
        } else {
            fit_s + fresh_s + size_s
        },
        err_card,
        err_fresh,
        se_fresh,
        err_4n,
        cv_sc_fresh: fresh
            .cv
            .ok_or_else(|| missing("check.fresh_seeds.cv"))?
            .compressive_strength,
        seed_dependent: card.seed_dependent.clone(),
        size_dependent: card.size_dependent.clone(),
        card: path.to_path_buf(),
    })
}

/// The rows as CSV (one line per level; errors are relative, times in s).
pub fn levels_csv(rows: &[LevelRow]) -> String {
    let mut header: Vec<String> = [
        "level",
        "n",
        "realizations",
        "max_iters",
        "evaluations",
        "simulations",
        "fit_s",
        "fresh_check_s",
        "size_check_s",
        "level_s",
    ]
    .map(String::from)
    .to_vec();
    for what in ["card_err", "fresh_err", "fresh_se", "4n_err"] {
        header.extend(TARGET_NAMES.iter().map(|name| format!("{what}_{name}")));
    }
    header.extend(
        [
            "cv_compressive_strength_fresh",
            "seed_dependent",
            "size_dependent",
        ]
        .map(String::from),
    );
    let mut t = CsvTable::new(&header);
    for r in rows {
        let mut row = vec![
            r.level.name().to_string(),
            r.n.to_string(),
            r.realizations.to_string(),
            r.max_iters.to_string(),
            r.evaluations.to_string(),
            r.simulations.to_string(),
        ];
        row.extend([r.fit_s, r.fresh_s, r.size_s, r.level_s].map(|v| format!("{v:.1}")));
        for e in [&r.err_card, &r.err_fresh, &r.se_fresh, &r.err_4n] {
            row.extend(e.iter().map(|v| format!("{v:.5}")));
        }
        row.push(format!("{:.5}", r.cv_sc_fresh));
        row.push(r.seed_dependent.join(" "));
        row.push(r.size_dependent.join(" "));
        t.cells(row);
    }
    t.text()
}

/// Writes DIR/levels.csv and DIR/levels.svg (the worst error over E_c, σt, σc on the
/// fitted packings, on fresh ones at N and at 4 N, against the level's wall time).
pub fn write_levels(dir: &Path, rows: &[LevelRow]) -> Result<()> {
    write_atomic(&dir.join("levels.csv"), levels_csv(rows).as_bytes())?;
    let series = |label: &str, pick: fn(&LevelRow) -> &[f64; 4]| {
        (
            label.to_string(),
            rows.iter()
                .map(|r| (r.level_s, LevelRow::worst(pick(r)).max(1e-4)))
                .collect::<Vec<_>>(),
        )
    };
    crate::plot::pareto_svg(
        &dir.join("levels.svg"),
        "What each accuracy level buys: worst error of E_c, σt, σc against the targets",
        "wall time of the level (s; quick: the fit alone, the others with their checks)",
        &[
            series("on the fitted packings (the card)", |r| &r.err_card),
            series("fresh packings at N (max(8, K))", |r| &r.err_fresh),
            series("fresh packings at 4 N (max(8, K))", |r| &r.err_4n),
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The committed docs/levels/levels.csv is what the writer makes of the committed
    /// level cards, byte for byte.
    #[test]
    fn the_committed_levels_table_is_rewritten_from_its_cards() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/levels");
        let targets = target_values(&crate::material::MaterialTargets::bundled("sic").unwrap());
        let rows: Vec<LevelRow> = [Accuracy::Quick, Accuracy::Standard, Accuracy::Precise]
            .iter()
            .map(|&level| {
                let path = root.join(format!("sic-{}.json", level.name()));
                let card = MaterialCard::read(&path).unwrap();
                measure(&card, &path, level, level.settings(), &targets).unwrap()
            })
            .collect();
        let committed = std::fs::read_to_string(root.join("levels.csv")).unwrap();
        assert_eq!(levels_csv(&rows), committed);
    }
}
