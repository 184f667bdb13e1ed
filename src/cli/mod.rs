//! The subcommands: each module holds one command's arguments (clap) and its
//! dispatch to the library; this module holds the options they share.

pub(crate) mod bench;
pub(crate) mod curve;
pub(crate) mod fit;
pub(crate) mod impact;
pub(crate) mod pack;
pub(crate) mod reach;
pub(crate) mod schema;
pub(crate) mod study;

use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use dem_fit::model::{ModelOptions, TensileCriterion};
use dem_fit::packing::{Protocol, default_theta};
use std::path::PathBuf;

/// A fit's accuracy level (see `dem_fit::fit::Accuracy`).
#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
pub(crate) enum AccuracyArg {
    /// N = 800, 2 realisations, the charted start alone, no checks.
    Quick,
    /// N = 800, 8 realisations, 8 iterations, checks at N and 4 N.
    Standard,
    /// N = 800, 16 realisations, 15 iterations, checks at N and 4 N.
    Precise,
}

impl From<AccuracyArg> for dem_fit::fit::Accuracy {
    fn from(a: AccuracyArg) -> Self {
        match a {
            AccuracyArg::Quick => Self::Quick,
            AccuracyArg::Standard => Self::Standard,
            AccuracyArg::Precise => Self::Precise,
        }
    }
}

/// A quasi-static test.
#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
pub(crate) enum TestArg {
    /// Uniaxial tension.
    Tension,
    /// Uniaxial compression.
    Compression,
}

impl From<TestArg> for dem_fit::loading::TestKind {
    fn from(t: TestArg) -> Self {
        match t {
            TestArg::Tension => Self::Tension,
            TestArg::Compression => Self::Compression,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
pub(crate) enum PlatensArg {
    Frictionless,
    Clamped,
}

impl PlatensArg {
    pub(crate) fn platens(self) -> dem_fit::loading::Platens {
        match self {
            PlatensArg::Frictionless => dem_fit::loading::Platens::Frictionless,
            PlatensArg::Clamped => dem_fit::loading::Platens::Clamped,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
pub(crate) enum ProtocolArg {
    /// Random sequential addition with a minimum distance (--d-min).
    Random,
    /// FIRE quench of monodisperse soft discs: a polycrystal.
    Relaxed,
    /// FIRE quench of a 50:50 mixture of soft discs of radii R0 and R0/--radius-ratio;
    /// bonds and potentials with the one R0: an unordered network.
    Bidisperse,
    /// FIRE quench of particles of radii uniform in R0·[1 − w, 1 + w] (--width), which
    /// keep their radii: bonds and Eq. 3 at R_i + R_j.
    Polydisperse,
}

impl ProtocolArg {
    pub(crate) fn of(p: Protocol) -> Self {
        match p {
            Protocol::Random { .. } => ProtocolArg::Random,
            Protocol::Relaxed => ProtocolArg::Relaxed,
            Protocol::Bidisperse { .. } => ProtocolArg::Bidisperse,
            Protocol::Polydisperse { .. } => ProtocolArg::Polydisperse,
        }
    }
    pub(crate) fn name(self) -> &'static str {
        match self {
            ProtocolArg::Random => "random",
            ProtocolArg::Relaxed => "relaxed",
            ProtocolArg::Bidisperse => "bidisperse",
            ProtocolArg::Polydisperse => "polydisperse",
        }
    }
}

/// The model a fit calibrates (`--model`).
#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
pub(crate) enum ModelArg {
    /// The paper's Eqs. 1-4.
    Paper,
    /// λ = 0.97, a fitted bond strain ε_t and angle springs κ fitted to ν (0.1 with
    /// --no-fit-poisson).
    Extended,
}

impl ModelArg {
    /// The options of `arg`, or without one the default of the material's class
    /// (extended for a ceramic, paper for a metal).
    pub(crate) fn options(
        arg: Option<ModelArg>,
        material: &dem_fit::material::MaterialTargets,
    ) -> ModelOptions {
        match arg {
            Some(ModelArg::Paper) => ModelOptions::PAPER,
            Some(ModelArg::Extended) => ModelOptions::EXTENDED,
            None => material.class.default_model(),
        }
    }
}

/// Model options beyond the paper's Eqs. 1-4 (default: the card's `model`, else the
/// paper's model).
#[derive(Args, Debug, Clone)]
pub(crate) struct ModelArgs {
    /// Repulsion onset λ, 0 < λ ≤ 1: a pair that was bonded repels below λ·d0 (Eq. 1 with
    /// d0 → λd0; 1 is the paper's). λ < 1 removes the repulsion's stiffness at rest, so
    /// the tension and compression moduli are equal at small strain.
    #[arg(long, allow_negative_numbers = true)]
    pub(crate) repulsion_onset: Option<f64>,
    /// Tensile criterion by bond strain: a bond breaks when d > (1 + ε_t)·d0, 0 < ε_t ≤ 1
    /// (default: Eq. 3, d > 2R0).
    #[arg(long, allow_negative_numbers = true)]
    pub(crate) tensile_strain: Option<f64>,
    /// Bond-angle stiffness κ ≥ 0: three-body springs κ·β·R0³·(cos θ − cos θ⁰)² on every
    /// pair of intact bonds sharing a particle (default 0: none, the paper's model).
    #[arg(long, allow_negative_numbers = true)]
    pub(crate) angle_stiffness: Option<f64>,
}

impl ModelArgs {
    /// These flags over `base` (an error names a flag: `base` is valid, a card's having
    /// been checked when it was read).
    pub(crate) fn over(&self, base: ModelOptions) -> Result<ModelOptions> {
        let mut o = base;
        if let Some(l) = self.repulsion_onset {
            o.repulsion_onset = l;
        }
        if let Some(e) = self.tensile_strain {
            o.tension = TensileCriterion::Strain(e);
        }
        if let Some(k) = self.angle_stiffness {
            o.angle_stiffness = k;
        }
        o.validate_named(ModelOptions::FLAGS)?;
        Ok(o)
    }

    /// Whether a fit of `model` fits κ to the target Poisson's ratio: by default for the
    /// extended model unless --angle-stiffness fixes κ (`no` is --no-fit-poisson).
    pub(crate) fn fits_poisson(&self, model: &ModelOptions, no: bool) -> bool {
        !model.is_paper() && !no && self.angle_stiffness.is_none()
    }

    /// The options: these flags over the card's `model` over the paper's model.
    pub(crate) fn options(
        &self,
        card: Option<&dem_fit::card::MaterialCard>,
    ) -> Result<ModelOptions> {
        self.over(match card {
            Some(c) => c.model_options()?,
            None => ModelOptions::PAPER,
        })
    }
}

/// The packing options every command shares.
#[derive(Args, Debug, Clone)]
pub(crate) struct PackingArgs {
    /// Placement protocol: relaxed (a polycrystal), bidisperse (an unordered network of
    /// one radius), polydisperse (radii R0·[1 − w, 1 + w]) or random.
    #[arg(long, value_enum)]
    pub(crate) packing: Option<ProtocolArg>,
    /// Minimum centre distance of the `random` protocol, in units of R0 (default 1).
    #[arg(long)]
    pub(crate) d_min: Option<f64>,
    /// Radius ratio of the `bidisperse` protocol's quench (default 1.4).
    #[arg(long)]
    pub(crate) radius_ratio: Option<f64>,
    /// Relative half-width w of the `polydisperse` protocol's radii (default 0.25).
    #[arg(long)]
    pub(crate) width: Option<f64>,
}

impl PackingArgs {
    /// The protocol of `--packing` (or `default` without it, or the card's `base`) with
    /// its options; an option the protocol does not take is an error naming it.
    pub(crate) fn protocol(
        &self,
        default: ProtocolArg,
        base: Option<Protocol>,
    ) -> Result<Protocol> {
        let arg = self.packing.unwrap_or(match base {
            Some(p) => ProtocolArg::of(p),
            None => default,
        });
        let base = base.filter(|p| ProtocolArg::of(*p) == arg);
        for (given, option, takes) in [
            (self.d_min.is_some(), "--d-min", ProtocolArg::Random),
            (
                self.radius_ratio.is_some(),
                "--radius-ratio",
                ProtocolArg::Bidisperse,
            ),
            (self.width.is_some(), "--width", ProtocolArg::Polydisperse),
        ] {
            if given && arg != takes {
                bail!(
                    "{option} is an option of --packing {} only (the protocol here is {})",
                    takes.name(),
                    arg.name()
                );
            }
        }
        let p = match arg {
            ProtocolArg::Random => Protocol::Random {
                d_min_r0: self.d_min.unwrap_or(match base {
                    Some(Protocol::Random { d_min_r0 }) => d_min_r0,
                    _ => 1.0,
                }),
            },
            ProtocolArg::Relaxed => Protocol::Relaxed,
            ProtocolArg::Bidisperse => Protocol::Bidisperse {
                radius_ratio: self.radius_ratio.unwrap_or(match base {
                    Some(Protocol::Bidisperse { radius_ratio }) => radius_ratio,
                    _ => dem_fit::packing::DEFAULT_RADIUS_RATIO,
                }),
            },
            ProtocolArg::Polydisperse => Protocol::Polydisperse {
                width: self.width.unwrap_or(match base {
                    Some(Protocol::Polydisperse { width }) => width,
                    _ => dem_fit::packing::DEFAULT_WIDTH,
                }),
            },
        };
        p.validate().map_err(|e| {
            as_flag(
                e,
                &[
                    ("d_min", "--d-min"),
                    ("radius_ratio", "--radius-ratio"),
                    ("width", "--width"),
                ],
            )
        })?;
        Ok(p)
    }
}

/// Checks test settings taken from the command line, naming the option in the error.
pub(crate) fn validate_load(load: &dem_fit::loading::LoadSpec) -> Result<()> {
    load.validate().map_err(|e| {
        as_flag(
            e,
            &[
                ("strain_increment", "--strain-increment"),
                ("f_tol_rel", "--f-tol"),
                ("max_strain", "--max-strain"),
                ("peak_strain_factor", "--peak-strain-factor"),
                ("stop_fraction", "--stop-fraction"),
            ],
        )
    })
}

/// A library error about a parameter that the command line set: where `flags` maps the
/// parameter's field name (`f_tol_rel`) to an option (`--f-tol`), the error names the
/// option. Other errors pass unchanged.
pub(crate) fn as_flag(e: dem_fit::DemError, flags: &[(&str, &str)]) -> anyhow::Error {
    match e {
        dem_fit::DemError::InvalidParameter {
            name,
            value,
            expected,
        } => {
            let name = flags
                .iter()
                .find(|(field, _)| *field == name)
                .map_or(name, |(_, flag)| (*flag).into());
            dem_fit::DemError::InvalidParameter {
                name,
                value,
                expected,
            }
            .into()
        }
        e => e.into(),
    }
}

/// The default Θ of a protocol: 1.5 for `random`, the bidisperse default of the
/// dimension, or the relaxed one.
pub(crate) fn default_theta_for(protocol: Protocol, dim: usize) -> f64 {
    match (protocol, dim) {
        (Protocol::Random { .. }, _) => 1.5,
        (Protocol::Bidisperse { .. }, 2) => dem_fit::packing::default_bidisperse_theta::<2>(),
        (Protocol::Bidisperse { .. }, _) => dem_fit::packing::default_bidisperse_theta::<3>(),
        (Protocol::Polydisperse { .. }, 2) => dem_fit::packing::default_polydisperse_theta::<2>(),
        (Protocol::Polydisperse { .. }, _) => dem_fit::packing::default_polydisperse_theta::<3>(),
        (Protocol::Relaxed, 2) => default_theta::<2>(),
        _ => default_theta::<3>(),
    }
}

/// A stop flag that SIGINT and SIGTERM set, for the commands that poll one (fit, curve,
/// impact, study accuracy): the first signal asks the run to stop at its next step or
/// strain increment and to leave its outputs complete and flagged; a second one ends the
/// process at once (exit status 130). Commands that do not poll keep the default
/// handling (the signal ends them).
pub(crate) fn stop_on_signals() -> dem_fit::stop::StopFlag {
    let stop = dem_fit::stop::StopFlag::new();
    let flag = stop.clone();
    // Only the first call in a process installs the handler; a later one keeps it.
    let _ = ctrlc::set_handler(move || {
        if flag.requested() {
            std::process::exit(130);
        }
        eprintln!(
            "\nstop requested: finishing the current step and writing the outputs so far (again to quit at once)"
        );
        flag.request();
    });
    stop
}

pub(crate) fn check_dim(dim: usize) -> Result<()> {
    if dim != 2 && dim != 3 {
        bail!("invalid --dim {dim}: expected 2 (discs) or 3 (spheres)");
    }
    Ok(())
}
