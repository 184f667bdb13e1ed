//! Scene files (`scenes/*.json`, schema `dem-fit/scene/1`): what an impact run
//! simulates and what it writes. Unknown fields are rejected, and every check names the
//! scene file and the field.

use crate::card::MaterialCard;
use crate::error::{DemError, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The effects a scene can declare. Only the declared ones are assembled; an unknown name
/// is rejected with the list of known ones.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Effect {
    /// The bonds' springs (Eq. 2).
    Cohesion,
    /// The repulsion between particles (Eq. 1), within and between bodies.
    Repulsion,
    /// Bonds break (Eq. 3 and the compressive criterion).
    Failure,
    /// A projectile (the `projectile` section).
    Projectile,
}

impl Effect {
    /// The name in a scene file.
    pub fn name(self) -> &'static str {
        match self {
            Effect::Cohesion => "cohesion",
            Effect::Repulsion => "repulsion",
            Effect::Failure => "failure",
            Effect::Projectile => "projectile",
        }
    }
}

/// What a projectile is made of.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum ProjectileKind {
    /// One rigid body of particles on a lattice.
    Rigid,
    /// A bonded packing of a card, which deforms, breaks and fragments.
    Particles,
}

/// A projectile's shape.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum ProjectileShape {
    /// A box of edge lengths `size_m`.
    #[default]
    Box,
    /// A ball (disc in 2D) of diameter `diameter_m`.
    Ball,
}

/// The target body: a box of the card's material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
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

fn two() -> u64 {
    2
}

/// The projectile.
///
/// - `rigid`: particles of the target's radius on a lattice of spacing 2R0 filling the
///   shape, moving as one body of mass `density_kg_m3` × volume (2D bodies are plates of
///   thickness 2R0 like the target). It cannot deform or break.
/// - `particles`: a bonded packing of the target's card (same α, β, γ, Θ and R0), with
///   its own bonds, failure and fragments; the debris-cloud case (the paper's Fig. 7).
///   Its density is the card's; `card` may name another card of the same α, β, γ and Θ
///   (another density).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Projectile {
    /// `rigid` or `particles`.
    pub kind: ProjectileKind,
    /// `box` (the default) or `ball`.
    #[serde(default)]
    pub shape: ProjectileShape,
    /// Edge lengths of a box (m).
    #[serde(default)]
    pub size_m: Vec<f64>,
    /// Diameter of a ball (m).
    #[serde(default)]
    pub diameter_m: Option<f64>,
    /// Centre (m).
    pub center_m: Vec<f64>,
    /// Velocity (m/s).
    pub velocity_m_s: Vec<f64>,
    /// Density (kg/m³) of a rigid projectile.
    #[serde(default)]
    pub density_kg_m3: Option<f64>,
    /// Card of a `particles` projectile (default: the target's card).
    #[serde(default)]
    pub card: Option<PathBuf>,
    /// Packing seed of a `particles` projectile.
    #[serde(default = "two")]
    pub seed: u64,
}

impl Projectile {
    /// The region it fills (m): a box or a ball around `center_m`.
    pub fn region(&self) -> crate::packing::Shape {
        match (self.shape, self.diameter_m) {
            (ProjectileShape::Ball, Some(d)) => crate::packing::Shape::Ball {
                center: self.center_m.clone(),
                radius: 0.5 * d,
            },
            _ => crate::packing::Shape::Box {
                lo: (0..self.center_m.len())
                    .map(|k| self.center_m[k] - 0.5 * self.size_m.get(k).copied().unwrap_or(0.0))
                    .collect(),
                hi: (0..self.center_m.len())
                    .map(|k| self.center_m[k] + 0.5 * self.size_m.get(k).copied().unwrap_or(0.0))
                    .collect(),
            },
        }
    }

    /// Half-extent along each axis (m).
    pub fn half_extent(&self) -> Vec<f64> {
        match (self.shape, self.diameter_m) {
            (ProjectileShape::Ball, Some(d)) => vec![0.5 * d; self.center_m.len()],
            _ => self.size_m.iter().map(|s| 0.5 * s).collect(),
        }
    }
}

/// What a run writes besides `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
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
    /// Snapshots at this interval (s); absent: none. In 2D `snapshot-<k>-speed` and
    /// `snapshot-<k>-damage` (SVG up to 20 000 particles, PNG above); in 3D
    /// `snapshot-<k>-bodies.png`, a side view with the impactor red and the target grey.
    #[serde(default)]
    pub snapshots_every_s: Option<f64>,
    /// `fragments.csv` (connected components of intact bonds: particles, mass, centre,
    /// velocity, impactor share) at the end, `fragments.svg` (cumulative mass and
    /// velocity distributions), and `fragments` in the summary. Absent: no fragment
    /// analysis runs.
    #[serde(default)]
    pub fragments: bool,
    /// `leading_edge.csv` (`time_s,edge_m,edge_p999_m`): how far the foremost particle
    /// (and the 1/1000 foremost) is past the target's rear face along the impact
    /// direction, and the fitted `leading_edge_velocity_m_s` (and
    /// `leading_edge_p999_velocity_m_s`) in the summary.
    #[serde(default)]
    pub leading_edge: bool,
    /// VTK files for ParaView (`vtk/particles_<k>.vtk`, legacy binary polydata: position,
    /// velocity, radius, body, damage) at this interval (s); absent: none.
    #[serde(default)]
    pub vtk_every_s: Option<f64>,
    /// `damage_profile.csv` (`time_s,distance_m,bonds,broken_fraction`): the target's
    /// broken-bond fraction in [`PROFILE_SLABS`] slabs by the distance of each bond's
    /// midpoint from the impact face, along the projectile's velocity, at every snapshot
    /// time (or only at the end without snapshots), and `damage_profile.svg`.
    #[serde(default)]
    pub damage_profile: bool,
}

/// Slabs of the `damage_profile` output across the target's depth.
pub const PROFILE_SLABS: usize = 50;

impl Outputs {
    /// Nothing but `summary.json`, with one record per `record_every_s` (s).
    pub fn none(record_every_s: f64) -> Self {
        Outputs {
            record_every_s,
            damage_history: false,
            energy_ledger: false,
            wave_front: false,
            snapshots_every_s: None,
            fragments: false,
            leading_edge: false,
            vtk_every_s: None,
            damage_profile: false,
        }
    }
}

/// A scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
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
    /// projectile's speed reaches them through a bond or a contact (or two bonds, with
    /// angle springs).
    #[serde(default = "yes")]
    pub skip_at_rest: bool,
    /// The wake threshold of `skip_at_rest`, relative to the projectile's speed (0: exact,
    /// which wakes everything about as many steps as the sample is particles across).
    #[serde(default = "wake_default")]
    pub wake_speed_fraction: f64,
    /// Verlet-list skin in units of R0; absent: 0.3 below 1 km/s and 0.8 from 1 km/s
    /// (fast particles rebuild the list every skin/2 of travel: at 6.7 km/s a larger
    /// skin halves the neighbour stage; results change only by round-off).
    #[serde(default)]
    pub skin_r0: Option<f64>,
    /// Declared effects.
    pub effects: Vec<Effect>,
    /// Requested outputs.
    pub outputs: Outputs,
}

/// A card path as given (absolute, or found from the current folder), or against the scene
/// file's folder or the first folder above it that has it.
fn resolve(c: &Path, scene_path: &Path) -> PathBuf {
    if c.is_absolute() || c.is_file() {
        return c.to_path_buf();
    }
    let dir = scene_path.parent().unwrap_or(Path::new("."));
    for base in dir.ancestors() {
        let p = base.join(c);
        if p.is_file() {
            return p;
        }
    }
    c.to_path_buf()
}

impl Scene {
    /// Reads and checks a scene, and loads its card (checked too). Errors name the scene
    /// file and the field; nothing is simulated before this passes. A `particles`
    /// projectile's card is loaded and checked too, and its density put into the
    /// projectile's `density_kg_m3`.
    pub fn read(path: &Path) -> Result<(Self, MaterialCard, PathBuf)> {
        let mut s: Scene = crate::io::read_json(path)?;
        let card_path = resolve(&s.target.card, path);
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
        let projectile_card = s
            .projectile
            .as_ref()
            .filter(|p| p.kind == ProjectileKind::Particles)
            .map(|p| p.card.clone());
        if let Some(pc) = projectile_card {
            let other = match pc {
                None => card.clone(),
                Some(c) => {
                    let cp = resolve(&c, path);
                    if !cp.is_file() {
                        return Err(bad(
                            "projectile.card",
                            format!("no card file at {:?}", cp.display().to_string()),
                        ));
                    }
                    MaterialCard::read(&cp)?
                }
            };
            let same = other.dim == card.dim
                && other.alpha_pa == card.alpha_pa
                && other.beta_pa == card.beta_pa
                && other.gamma == card.gamma
                && other.model_options()? == card.model_options()?
                && other.packing.theta == card.packing.theta
                && other.packing.protocol == card.packing.protocol;
            if !same {
                return Err(bad(
                    "projectile.card",
                    "a `particles` projectile must share the target's dim, α, β, γ, model and \
                     packing (one parameter set per run in this version); only the density may differ"
                        .into(),
                ));
            }
            if let Some(p) = &mut s.projectile {
                p.density_kg_m3 = Some(other.density_kg_m3);
            }
        }
        Ok((s, card, card_path))
    }

    /// Whether an effect is declared.
    pub fn has(&self, effect: Effect) -> bool {
        self.effects.contains(&effect)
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
        if !card_path.is_file() {
            return Err(bad(
                "target.card",
                format!(
                    "no card file at {:?} (make it with `dem-fit --material M`)",
                    card_path.display()
                ),
            ));
        }
        if !(self.wake_speed_fraction.is_finite() && self.wake_speed_fraction >= 0.0) {
            return Err(bad("wake_speed_fraction", "expected a fraction ≥ 0".into()));
        }
        if let Some(k) = self.skin_r0
            && !(k.is_finite() && k > 0.0 && k <= 4.0)
        {
            return Err(bad("skin_r0", "expected a skin in (0, 4] R0".into()));
        }
        if !pos(self.duration_s) {
            return Err(bad("duration_s", "expected a positive time in s".into()));
        }
        if let Some(dt) = self.dt_s
            && !pos(dt)
        {
            return Err(bad("dt_s", "expected a positive time step in s".into()));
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
        match (&self.projectile, self.has(Effect::Projectile)) {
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
        if let Some(s) = self.outputs.vtk_every_s
            && !pos(s)
        {
            return Err(bad(
                "outputs.vtk_every_s",
                "expected a positive interval in s".into(),
            ));
        }
        if let Some(p) = &self.projectile {
            if !self.has(Effect::Repulsion) {
                return Err(bad(
                    "effects",
                    "a projectile acts on the target through the repulsion: declare `repulsion`"
                        .into(),
                ));
            }
            let d = self.dim;
            match p.shape {
                ProjectileShape::Box => {
                    if p.size_m.len() != d || !p.size_m.iter().all(|&v| pos(v)) {
                        return Err(bad(
                            "projectile.size_m",
                            format!("expected {d} positive lengths in m for a box"),
                        ));
                    }
                    if p.diameter_m.is_some() {
                        return Err(bad(
                            "projectile.diameter_m",
                            "a box has `size_m`, not `diameter_m`".into(),
                        ));
                    }
                }
                ProjectileShape::Ball => {
                    if !p.diameter_m.is_some_and(pos) {
                        return Err(bad(
                            "projectile.diameter_m",
                            "expected a positive diameter in m for a ball".into(),
                        ));
                    }
                    if !p.size_m.is_empty() {
                        return Err(bad(
                            "projectile.size_m",
                            "a ball has `diameter_m`, not `size_m`".into(),
                        ));
                    }
                }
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
            match (p.kind, p.density_kg_m3) {
                (ProjectileKind::Rigid, Some(rho)) if pos(rho) => {}
                (ProjectileKind::Rigid, _) => {
                    return Err(bad(
                        "projectile.density_kg_m3",
                        "expected a positive density in kg/m³ for a rigid projectile".into(),
                    ));
                }
                (_, Some(_)) => {
                    return Err(bad(
                        "projectile.density_kg_m3",
                        "a `particles` projectile takes its density from its card".into(),
                    ));
                }
                _ => {}
            }
            if p.kind == ProjectileKind::Rigid && p.card.is_some() {
                return Err(bad(
                    "projectile.card",
                    "a rigid projectile has no card (give `density_kg_m3`)".into(),
                ));
            }
            // Bodies must not overlap: the bounding boxes are separated on some axis.
            let half = p.half_extent();
            let separated = (0..d).any(|k| {
                let (lo, hi) = (p.center_m[k] - half[k], p.center_m[k] + half[k]);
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
