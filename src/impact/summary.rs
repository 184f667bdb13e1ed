//! The last stage of a run: `summary.json`, what the run did and found.

use super::assemble::Assembly;
use super::record::Findings;
use super::scene::{self, Scene};
use crate::card::MaterialCard;
use crate::dim::Vector;
use crate::engine::EnergyLedger;
use serde::Serialize;

/// Wall time per stage (s).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct StageSeconds {
    /// Making the packing and the system.
    pub setup: f64,
    /// Force evaluation (bonds, contacts).
    pub force: f64,
    /// Neighbour (contact) lists.
    pub neighbour: f64,
    /// Breaking bonds.
    pub breaking: f64,
    /// Integration, including the rigid projectile.
    pub integrate: f64,
    /// Requested outputs (time series, snapshots).
    pub outputs: f64,
}

/// The checkpoints of a run (`summary.json`'s `checkpoints`).
#[derive(Clone, Debug, Serialize)]
pub struct CheckpointRecord {
    /// Wall time between checkpoints (s).
    pub every_s: f64,
    /// Checkpoints written, over all parts of a resumed run.
    pub written: usize,
    /// Wall time spent writing them (s).
    pub seconds: f64,
    /// The steps the run was resumed from (empty: never resumed).
    pub resumed_at_steps: Vec<usize>,
}

/// Where a run came from: the build, the inputs as read and their identity, so that a
/// result file says how to make it again (as LAMMPS echoes its input into its log).
#[derive(Clone, Debug, Serialize)]
pub struct Provenance {
    /// The program's version and the hash of its sources and lock file
    /// ([`BUILD_ID`](crate::provenance::BUILD_ID), `version+hash`).
    pub build: String,
    /// The identity of the inputs: FNV-1a (hex) of the scene and card as read and the
    /// `--n` override ([`run_id`](super::checkpoint::run_id)), the one a checkpoint
    /// checks on resume.
    pub run_id: String,
    /// The `--n` override of the command line (None: the scene's `target.n`).
    pub n_override: Option<usize>,
    /// The target card's parameters as read.
    pub card: CardEcho,
    /// The scene as read, defaults filled in (`target.card` is the card's path as the
    /// scene names it).
    pub scene: Scene,
    /// How this part of the run was started: it differs between a run and its
    /// `--resume`, and between thread and rank counts, where every other field is the
    /// same.
    pub invocation: crate::provenance::Invocation,
}

/// A card's parameters: what the run took from it.
#[derive(Clone, Debug, Serialize)]
pub struct CardEcho {
    /// The card's material name.
    pub material: String,
    /// Dimension (2 or 3).
    pub dim: usize,
    /// Repulsion prefactor α (Pa).
    pub alpha_pa: f64,
    /// Spring constant β (Pa).
    pub beta_pa: f64,
    /// Compressive failure ratio γ (a bond breaks below γ·d0).
    pub gamma: f64,
    /// The model's options beyond the paper's (None: the paper's model).
    pub model: Option<crate::card::CardModel>,
    /// The packing the card was fitted on.
    pub packing: crate::card::CardPacking,
    /// Density (kg/m³).
    pub density_kg_m3: f64,
}

impl CardEcho {
    /// The parameters of `card`.
    pub fn of(card: &MaterialCard) -> Self {
        CardEcho {
            material: card.material.clone(),
            dim: card.dim,
            alpha_pa: card.alpha_pa,
            beta_pa: card.beta_pa,
            gamma: card.gamma,
            model: card.model.clone(),
            packing: card.packing.clone(),
            density_kg_m3: card.density_kg_m3,
        }
    }
}

/// `summary.json` of a run.
#[derive(Clone, Debug, Serialize)]
pub struct ImpactSummary {
    /// `dem-fit/impact-summary/1`.
    pub schema: &'static str,
    /// Scene name.
    pub scene: String,
    /// Whether the run reached the scene's duration. A run stopped early (a stop request,
    /// the numerical guard) still writes its outputs so far and this summary, with
    /// `complete: false` and the reason in `stop_reason`, and exits non-zero.
    pub complete: bool,
    /// Why the run stopped early (absent for a complete run).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stop_reason: Option<String>,
    /// The effects assembled (the scene's declaration).
    pub active_effects: Vec<scene::Effect>,
    /// Target particles.
    pub n_target: usize,
    /// Projectile particles.
    pub n_projectile: usize,
    /// Bonds of the assembly (the target's, and a `particles` projectile's).
    pub bonds: usize,
    /// Particle radius R0 (m).
    pub r0_m: f64,
    /// Time step (s).
    pub dt_s: f64,
    /// Steps run.
    pub steps: usize,
    /// The largest dt·ω_max over the recorded states, ω_max (rad/s) being Gershgorin's
    /// bound on the highest frequency of the state's tangent stiffness (springs, angle
    /// springs, and the repulsion of pairs inside its onset at their distance).
    /// Velocity Verlet is stable below 2; the run warns above it.
    pub dt_omega_max: f64,
    /// The time of `dt_omega_max` (s).
    pub dt_omega_max_time_s: f64,
    /// Simulated time (s).
    pub time_s: f64,
    /// Wall time of the whole run (s).
    pub seconds: f64,
    /// Throughput: particles × steps / seconds of stepping.
    pub particle_steps_per_s: f64,
    /// Broken-bond fraction at the end.
    pub broken_fraction: f64,
    /// How far the projectile was moved back along its velocity so that it starts 2R0
    /// from the target (m).
    pub projectile_shift_m: f64,
    /// Projectile velocity at the end (m/s; its centre of mass for a `particles`
    /// projectile), if any.
    pub projectile_velocity_m_s: Option<Vec<f64>>,
    /// Fragments at the end (connected components of intact bonds, single particles
    /// included), with `fragments` output.
    pub fragments: Option<usize>,
    /// Fragments of two or more particles.
    pub fragments_of_two_or_more: Option<usize>,
    /// Mass of the largest fragment over the total mass.
    pub largest_fragment_mass_fraction: Option<f64>,
    /// Fitted speed (m/s) of the debris cloud's leading edge (the foremost particle past
    /// the target's rear face), with `leading_edge` output.
    pub leading_edge_velocity_m_s: Option<f64>,
    /// The same for the edge set by the 1/1000 foremost particle (the 100th of 10⁵): a
    /// front that a few stray fast particles do not set.
    pub leading_edge_p999_velocity_m_s: Option<f64>,
    /// Energy ledger at the start (J).
    pub energy_start: EnergyLedger,
    /// Energy ledger at the end (J).
    pub energy_end: EnergyLedger,
    /// Smallest distance between any two particles at the end, in units of R0 (the
    /// repulsion keeps it well above 0: no particle passes through another).
    pub min_pair_distance_r0: f64,
    /// Target particles inside the projectile's body at the end (0 unless one passed
    /// through the projectile's face).
    pub target_inside_projectile: usize,
    /// |E_end − E_start| / E_start of kinetic + potential + dissipated.
    pub energy_balance_rel_error: f64,
    /// |P_end − P_start| / Σ m|v| at the start.
    pub momentum_rel_error: f64,
    /// Fraction of the particle chunks awake at the end (1 without `skip_at_rest`).
    pub awake_fraction: f64,
    /// Fitted speed of the wave front (m/s), with `wave_front` output.
    pub wave_speed_m_s: Option<f64>,
    /// √(E_c/ρ) of the card (m/s), the longitudinal bar-wave speed to compare with.
    pub bar_wave_speed_m_s: Option<f64>,
    /// R0 (m) of the card's calibration samples ([`MaterialCard::calibration_r0_m`]).
    ///
    /// [`MaterialCard::calibration_r0_m`]: crate::card::MaterialCard::calibration_r0_m
    pub card_r0_m: Option<f64>,
    /// This run's R0 over the card's: the card's strengths hold where this is near 1
    /// (the model's strengths depend on the particles per specimen; see docs/calibration.md,
    /// Calibration).
    pub r0_over_card_r0: Option<f64>,
    /// The σt and σc (Pa) to expect from the card at this run's R0, from the size
    /// exponents its size check measured (None when the card has none).
    pub expected_strengths_pa: Option<(f64, f64)>,
    /// Wall time per stage.
    pub stage_seconds: StageSeconds,
    /// Peak resident size of the process (bytes; None where the system does not report
    /// it): with `n_target`, `n_projectile` and `bonds`, what a run of this size needs
    /// (docs/performance.md, "Memory").
    pub peak_rss_bytes: Option<u64>,
    /// Checkpoints of the run (absent when they were off).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub checkpoints: Option<CheckpointRecord>,
    /// Files written.
    pub files: Vec<String>,
    /// The build and the inputs of the run.
    pub provenance: Provenance,
}

/// What the time loop measured besides the system's own state.
pub(super) struct LoopRecord<const D: usize> {
    /// The energy ledger and the momentum at the start, and the scale of the momentum
    /// (Σ m|v|, kg·m/s).
    pub(super) e0: EnergyLedger,
    /// See `e0`.
    pub(super) p0: Vector<D>,
    /// See `e0`.
    pub(super) p_scale: f64,
    /// Wall time of the run so far, of the assembly and of the time loop (s).
    pub(super) seconds: f64,
    /// See `seconds`.
    pub(super) setup: f64,
    /// See `seconds`.
    pub(super) loop_s: f64,
    /// Wall time of the rigid body's kicks and the wake pass, and of the recorders (s).
    pub(super) rigid_s: f64,
    /// See `rigid_s`.
    pub(super) outputs_s: f64,
    /// Files written.
    pub(super) files: Vec<String>,
    /// Why the run stopped before its end (None: it ran to the end).
    pub(super) stop_reason: Option<String>,
    /// The run's checkpoints (None: they were off).
    pub(super) checkpoints: Option<CheckpointRecord>,
    /// The largest dt·ω_max over the recorded states and its time (s).
    pub(super) dt_omega: (f64, f64),
    /// The command line's `--n` override.
    pub(super) n_override: Option<usize>,
}

/// The summary of an assembled and stepped run.
pub(super) fn summarise<const D: usize>(
    scene: &Scene,
    card: &MaterialCard,
    a: &Assembly<D>,
    found: Findings,
    rec: LoopRecord<D>,
) -> ImpactSummary {
    let sys = &a.sys;
    let (n_t, n_p, r0, steps) = (a.n_t, a.n_p, a.r0, a.steps);
    let (e0, p0, p_scale, loop_s) = (rec.e0, rec.p0, rec.p_scale, rec.loop_s);
    let frags = found.fragments;
    let e_c = card
        .predicted
        .map(|p| p.values.youngs_modulus_compression.mean);
    let c_l = e_c.map(|e| (e / card.density_kg_m3).sqrt());
    let e1 = sys.ledger;
    let p1 = sys.momentum();
    let min_pair = crate::engine::pairs_within(&sys.x, 2.0 * r0)
        .iter()
        .map(|p| p.2)
        .fold(2.0 * r0, f64::min)
        / r0;
    let inside = match &a.body {
        Some(b) => {
            let ids = &b.ids;
            let (mut blo, mut bhi) = (sys.x[ids[0]], sys.x[ids[0]]);
            for &i in ids {
                for k in 0..D {
                    blo[k] = blo[k].min(sys.x[i][k]);
                    bhi[k] = bhi[k].max(sys.x[i][k]);
                }
            }
            sys.x[..n_t]
                .iter()
                .filter(|t| (0..D).all(|k| t[k] > blo[k] && t[k] < bhi[k]))
                .count()
        }
        None => 0,
    };
    ImpactSummary {
        schema: "dem-fit/impact-summary/1",
        scene: scene.name.clone(),
        complete: rec.stop_reason.is_none(),
        stop_reason: rec.stop_reason,
        active_effects: scene.effects.clone(),
        n_target: n_t,
        n_projectile: n_p,
        bonds: sys.network.bonds.len(),
        r0_m: r0,
        dt_s: a.dt,
        steps,
        dt_omega_max: rec.dt_omega.0,
        dt_omega_max_time_s: rec.dt_omega.1,
        time_s: sys.time,
        seconds: rec.seconds,
        particle_steps_per_s: (sys.len() * steps) as f64 / loop_s.max(1e-12),
        broken_fraction: sys.network.broken_fraction(),
        projectile_shift_m: a.projectile_shift,
        projectile_velocity_m_s: (n_p > 0).then(|| {
            let (mut m, mut mv) = (0.0, Vector::<D>::zeros());
            for i in n_t..sys.len() {
                m += sys.mass[i];
                mv += sys.v[i] * sys.mass[i];
            }
            (mv / m).iter().copied().collect()
        }),
        fragments: frags.as_ref().map(|f| f.len()),
        fragments_of_two_or_more: frags
            .as_ref()
            .map(|f| f.iter().filter(|f| f.particles >= 2).count()),
        largest_fragment_mass_fraction: frags.as_ref().map(|f| {
            f.first().map_or(0.0, |g| g.mass_kg) / f.iter().map(|g| g.mass_kg).sum::<f64>()
        }),
        leading_edge_velocity_m_s: found.leading_edge.0,
        leading_edge_p999_velocity_m_s: found.leading_edge.1,
        min_pair_distance_r0: min_pair,
        target_inside_projectile: inside,
        energy_start: e0,
        energy_end: e1,
        energy_balance_rel_error: (e1.total() - e0.total()).abs() / e0.total().abs().max(1e-300),
        momentum_rel_error: (p1 - p0).norm() / p_scale.max(1e-300),
        awake_fraction: sys
            .sleep
            .as_ref()
            .map_or(1.0, |s| s.woken.len() as f64 / s.awake.len().max(1) as f64),
        wave_speed_m_s: found.wave_speed,
        bar_wave_speed_m_s: c_l,
        card_r0_m: card.calibration_r0_m(),
        r0_over_card_r0: card.calibration_r0_m().map(|c| r0 / c),
        expected_strengths_pa: card.strengths_at_r0(r0),
        stage_seconds: StageSeconds {
            setup: rec.setup,
            force: sys.times.force.as_secs_f64(),
            neighbour: sys.times.neighbour.as_secs_f64(),
            breaking: sys.times.breaking.as_secs_f64(),
            integrate: sys.times.integrate.as_secs_f64() + rec.rigid_s,
            outputs: rec.outputs_s,
        },
        files: rec.files,
        peak_rss_bytes: crate::memory::peak_rss_bytes(),
        checkpoints: rec.checkpoints,
        provenance: Provenance {
            build: crate::provenance::BUILD_ID.to_string(),
            run_id: format!(
                "{:016x}",
                super::checkpoint::run_id(scene, card, rec.n_override)
            ),
            n_override: rec.n_override,
            card: CardEcho::of(card),
            scene: scene.clone(),
            invocation: crate::provenance::Invocation::here(crate::cluster::ranks().size),
        },
    }
}
