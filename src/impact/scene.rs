//! Scene files (`scenes/*.json`, schema `dem-fit/scene/1`): what an impact run
//! simulates and what it writes. Unknown fields are rejected, and every check names the
//! scene file and the field.

use crate::card::MaterialCard;
use crate::error::{DemError, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The effects a scene can declare. Only the declared ones are assembled.
pub const KNOWN_EFFECTS: [&str; 4] = ["cohesion", "repulsion", "failure", "projectile"];

/// The target body: a box of the card's material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Target {
    /// The material card (a path; a relative path is tried against the current folder,
    /// the scene file's folder and the folder above it, so `scenes/x.json` can name
    /// `fits/sic.json`).
    pub card: PathBuf,
    /// Edge lengths of the box (m), one per axis; the box starts at the origin.
    pub size_m: Vec<f64>,
    /// Number of particles (`dem-fit impact --n` overrides it).
    pub n: usize,
    /// Packing seed.
    #[serde(default = "one")]
    pub seed: u64,
}

fn one() -> u64 {
    1
}

fn yes() -> bool {
    true
}

fn wake_default() -> f64 {
    1e-9
}

/// A rigid projectile: a box of particles of the target's radius, moving as one body of
/// its own mass (ρ·volume, with 2D bodies as plates of thickness 2R0 like the target).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Projectile {
    /// `rigid` (the only kind in this version).
    pub kind: String,
    /// Edge lengths of the box (m).
    pub size_m: Vec<f64>,
    /// Centre of the box (m).
    pub center_m: Vec<f64>,
    /// Velocity (m/s).
    pub velocity_m_s: Vec<f64>,
    /// Density (kg/m³).
    pub density_kg_m3: f64,
}

/// What a run writes besides `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Outputs {
    /// Interval of the time series (s).
    pub record_every_s: f64,
    /// `damage.csv` (`time_s,broken_fraction`) and `damage.svg`.
    #[serde(default)]
    pub damage_history: bool,
    /// `energy.csv`: the ledger's terms over time.
    #[serde(default)]
    pub energy_ledger: bool,
    /// `wave_front.csv` (`time_s,front_m`): the furthest target particle, along the
    /// projectile's velocity, moving faster than 1 % of the projectile's speed; and the
    /// fitted front speed in the summary.
    #[serde(default)]
    pub wave_front: bool,
    /// Snapshots (`snapshot-<k>-speed.svg`, `snapshot-<k>-damage.svg`) at this interval
    /// (s); absent: none.
    #[serde(default)]
    pub snapshots_every_s: Option<f64>,
}

/// A scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// `dem-fit/scene/1`.
    pub schema: String,
    /// Name, used in logs and titles.
    pub name: String,
    /// Dimension (2 or 3); the card must have the same.
    pub dim: usize,
    /// The target.
    pub target: Target,
    /// The projectile, present exactly when `effects` has `projectile`.
    #[serde(default)]
    pub projectile: Option<Projectile>,
    /// Simulated time (s).
    pub duration_s: f64,
    /// Time step (s); absent: automatic (stiffest interaction, and at most 1 % of R0 per
    /// step at the projectile's speed).
    #[serde(default)]
    pub dt_s: Option<f64>,
    /// Skip what is at rest: chunks of particles at rest in the force-free initial state
    /// are not computed until a particle faster than `wake_speed_fraction` × the
    /// projectile's speed reaches them through a bond or a contact.
    #[serde(default = "yes")]
    pub skip_at_rest: bool,
    /// The wake threshold of `skip_at_rest`, relative to the projectile's speed (0: exact,
    /// which wakes everything about as many steps as the sample is particles across).
    #[serde(default = "wake_default")]
    pub wake_speed_fraction: f64,
    /// Declared effects, a subset of [`KNOWN_EFFECTS`].
    pub effects: Vec<String>,
    /// Requested outputs.
    pub outputs: Outputs,
}

impl Scene {
    /// Reads and checks a scene, and loads its card (checked too). Errors name the scene
    /// file and the field; nothing is simulated before this passes.
    pub fn read(path: &Path) -> Result<(Self, MaterialCard, PathBuf)> {
        let s: Scene = crate::io::read_json(path)?;
        let card_path = s.resolve_card(path);
        s.check(path, &card_path)?;
        let card = MaterialCard::read(&card_path)?;
        let bad = |field: &str, msg: String| DemError::Parse {
            path: path.display().to_string(),
            message: format!("field `{field}`: {msg}"),
        };
        if card.dim != s.dim {
            return Err(bad(
                "target.card",
                format!(
                    "the card {} is {}D, the scene is {}D",
                    card_path.display(),
                    card.dim,
                    s.dim
                ),
            ));
        }
        Ok((s, card, card_path))
    }

    fn resolve_card(&self, scene_path: &Path) -> PathBuf {
        let c = &self.target.card;
        if c.is_absolute() || c.exists() {
            return c.clone();
        }
        let dir = scene_path.parent().unwrap_or(Path::new("."));
        for base in [Some(dir), dir.parent()].into_iter().flatten() {
            let p = base.join(c);
            if p.exists() {
                return p;
            }
        }
        c.clone()
    }

    /// Whether an effect is declared.
    pub fn has(&self, effect: &str) -> bool {
        self.effects.iter().any(|e| e == effect)
    }

    fn check(&self, path: &Path, card_path: &Path) -> Result<()> {
        let bad = |field: &str, msg: String| DemError::Parse {
            path: path.display().to_string(),
            message: format!("field `{field}`: {msg}"),
        };
        if self.schema != "dem-fit/scene/1" {
            return Err(bad("schema", "expected \"dem-fit/scene/1\"".into()));
        }
        if self.dim != 2 && self.dim != 3 {
            return Err(bad("dim", "expected 2 or 3".into()));
        }
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if self.target.size_m.len() != self.dim || !self.target.size_m.iter().all(|&v| pos(v)) {
            return Err(bad(
                "target.size_m",
                format!("expected {} positive lengths in m", self.dim),
            ));
        }
        if self.target.n < 10 {
            return Err(bad("target.n", "expected at least 10 particles".into()));
        }
        if !card_path.exists() {
            return Err(bad(
                "target.card",
                format!(
                    "no card at {} (make it with `dem-fit --material M`)",
                    card_path.display()
                ),
            ));
        }
        if !(self.wake_speed_fraction.is_finite() && self.wake_speed_fraction >= 0.0) {
            return Err(bad("wake_speed_fraction", "expected a fraction ≥ 0".into()));
        }
        if !pos(self.duration_s) {
            return Err(bad("duration_s", "expected a positive time in s".into()));
        }
        if let Some(dt) = self.dt_s
            && !pos(dt)
        {
            return Err(bad("dt_s", "expected a positive time step in s".into()));
        }
        for e in &self.effects {
            if !KNOWN_EFFECTS.contains(&e.as_str()) {
                return Err(bad(
                    "effects",
                    format!("unknown effect {e:?}; known: {}", KNOWN_EFFECTS.join(", ")),
                ));
            }
        }
        if !pos(self.outputs.record_every_s) {
            return Err(bad(
                "outputs.record_every_s",
                "expected a positive interval in s".into(),
            ));
        }
        if let Some(s) = self.outputs.snapshots_every_s
            && !pos(s)
        {
            return Err(bad(
                "outputs.snapshots_every_s",
                "expected a positive interval in s".into(),
            ));
        }
        match (&self.projectile, self.has("projectile")) {
            (Some(_), false) => {
                return Err(bad(
                    "projectile",
                    "a projectile is given but `projectile` is not in `effects`".into(),
                ));
            }
            (None, true) => {
                return Err(bad(
                    "projectile",
                    "`effects` has `projectile` but no projectile is given".into(),
                ));
            }
            _ => {}
        }
        if let Some(p) = &self.projectile {
            if p.kind != "rigid" {
                return Err(bad("projectile.kind", "expected \"rigid\"".into()));
            }
            if !self.has("repulsion") {
                return Err(bad(
                    "effects",
                    "a projectile acts on the target through the repulsion: declare `repulsion`"
                        .into(),
                ));
            }
            let d = self.dim;
            if p.size_m.len() != d || !p.size_m.iter().all(|&v| pos(v)) {
                return Err(bad(
                    "projectile.size_m",
                    format!("expected {d} positive lengths in m"),
                ));
            }
            if p.center_m.len() != d || !p.center_m.iter().all(|v| v.is_finite()) {
                return Err(bad(
                    "projectile.center_m",
                    format!("expected {d} coordinates in m"),
                ));
            }
            if p.velocity_m_s.len() != d || !p.velocity_m_s.iter().all(|v| v.is_finite()) {
                return Err(bad(
                    "projectile.velocity_m_s",
                    format!("expected {d} components in m/s"),
                ));
            }
            if !pos(p.density_kg_m3) {
                return Err(bad(
                    "projectile.density_kg_m3",
                    "expected a positive density".into(),
                ));
            }
            // Bodies must not overlap: the boxes are separated on some axis.
            let separated = (0..d).any(|k| {
                let (lo, hi) = (
                    p.center_m[k] - 0.5 * p.size_m[k],
                    p.center_m[k] + 0.5 * p.size_m[k],
                );
                hi <= 0.0 || lo >= self.target.size_m[k]
            });
            if !separated {
                return Err(bad(
                    "projectile.center_m",
                    "the projectile overlaps the target: place it outside the target box".into(),
                ));
            }
        }
        Ok(())
    }
}
