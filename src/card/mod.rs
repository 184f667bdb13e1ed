//! Material cards: the fitted parameters of a material (written by the calibration,
//! read by `dem-fit curve --card` and the impact runner). Schema `dem-fit/card/1`; unknown
//! fields are rejected, so that a misspelt field is an error rather than a silent default.

use crate::error::{DemError, Result};
use crate::model::{ModelOptions, TensileCriterion};
use crate::packing::Protocol;
use serde::{Deserialize, Serialize};
use std::path::Path;

mod report;

pub use report::{
    CardCheck, CardTargets, CheckCv, CheckPredicted, Checked, FitLoads, FitRecord, FitStart,
    MeanStd, PerTarget, PoissonCheck, Predicted, RelativeError, Strengths,
};

/// Serialises a report section with its keys sorted, as every card is written: the
/// section's types group related values ([`MeanStd`]) and keep the file's flat names at
/// the serde boundary, and the sorted order keeps the file independent of field order.
fn sorted<T: Serialize, S: serde::Serializer>(v: &T, s: S) -> std::result::Result<S::Ok, S::Error> {
    serde_json::to_value(v)
        .map_err(serde::ser::Error::custom)?
        .serialize(s)
}

/// The packing a card was fitted with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CardPacking {
    /// `relaxed`, `bidisperse` or `random`.
    pub protocol: String,
    /// Packing fraction Θ.
    pub theta: f64,
    /// Minimum centre distance of `random`, in units of R0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d_min: Option<f64>,
    /// Radius ratio of the `bidisperse` protocol's quench (default 1.4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius_ratio: Option<f64>,
    /// Relative half-width of the `polydisperse` protocol's radii (default 0.25).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<f64>,
}

impl CardPacking {
    /// The card's packing section for a protocol at Θ.
    pub fn of(protocol: Protocol, theta: f64) -> Self {
        let (d_min, radius_ratio, width) = match protocol {
            Protocol::Random { d_min_r0 } => (Some(d_min_r0), None, None),
            Protocol::Bidisperse { radius_ratio } => (None, Some(radius_ratio), None),
            Protocol::Polydisperse { width } => (None, None, Some(width)),
            Protocol::Relaxed => (None, None, None),
        };
        CardPacking {
            protocol: protocol.name().into(),
            theta,
            d_min,
            radius_ratio,
            width,
        }
    }
}

/// The model a card uses (field `model`; absent: the paper's Eqs. 1-4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CardModel {
    /// `paper` (Eqs. 1-4, no parameters) or `extended` (the options below).
    pub name: String,
    /// `extended`: repulsion onset λ, 0 < λ ≤ 1 (default 1: Eq. 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub repulsion_onset: Option<f64>,
    /// `extended`: bond strain ε_t of the tensile criterion d > (1 + ε_t)·d0, 0 < ε_t ≤ 1
    /// (absent: Eq. 3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tensile_strain: Option<f64>,
    /// `extended`: bond-angle stiffness κ ≥ 0 of the three-body springs κβR0³(cos θ −
    /// cos θ⁰)² (absent: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angle_stiffness: Option<f64>,
}

/// The names a card's `model.name` takes.
pub const MODEL_NAMES: &str = "paper, extended";

impl CardModel {
    /// The card section of model options: None for the paper's model (so that a card of
    /// the paper's model is written as it always was).
    pub fn of(options: ModelOptions) -> Option<Self> {
        if options.is_paper() {
            return None;
        }
        Some(CardModel {
            name: "extended".into(),
            repulsion_onset: (options.repulsion_onset != 1.0).then_some(options.repulsion_onset),
            tensile_strain: match options.tension {
                TensileCriterion::Contact => None,
                TensileCriterion::Strain(e) => Some(e),
            },
            angle_stiffness: (options.angle_stiffness != 0.0).then_some(options.angle_stiffness),
        })
    }

    /// The options; an unknown name lists the known ones, a parameter of `paper` or one out
    /// of range is an error naming the field.
    pub fn options(&self) -> Result<ModelOptions> {
        match self.name.as_str() {
            "paper" => {
                for (field, given) in [
                    ("repulsion_onset", self.repulsion_onset.is_some()),
                    ("tensile_strain", self.tensile_strain.is_some()),
                    ("angle_stiffness", self.angle_stiffness.is_some()),
                ] {
                    if given {
                        return Err(DemError::invalid(
                            format!("model.{field}"),
                            "given",
                            "no parameters with model \"paper\" (name \"extended\" takes them)",
                        ));
                    }
                }
                Ok(ModelOptions::PAPER)
            }
            "extended" => {
                let o = ModelOptions {
                    repulsion_onset: self.repulsion_onset.unwrap_or(1.0),
                    tension: match self.tensile_strain {
                        None => TensileCriterion::Contact,
                        Some(e) => TensileCriterion::Strain(e),
                    },
                    angle_stiffness: self.angle_stiffness.unwrap_or(0.0),
                };
                o.validate()?;
                Ok(o)
            }
            other => Err(DemError::invalid(
                "model.name",
                other,
                format!("one of {MODEL_NAMES}"),
            )),
        }
    }
}

/// A material card (see docs/formats.md, "Material cards").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MaterialCard {
    /// Schema name, `dem-fit/card/1`.
    pub schema: String,
    /// Material name (`sic`, `al2o3`, …).
    pub material: String,
    /// Dimension the card was fitted in (2 or 3).
    pub dim: usize,
    /// α (Pa).
    pub alpha_pa: f64,
    /// β (Pa).
    pub beta_pa: f64,
    /// γ.
    pub gamma: f64,
    /// Model options beyond the paper (absent: the paper's Eqs. 1-4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<CardModel>,
    /// Packing.
    pub packing: CardPacking,
    /// Density (kg/m³).
    pub density_kg_m3: f64,
    /// The target properties the card was fitted to (absent in a hand-written card).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "sorted"
    )]
    pub targets: Option<CardTargets>,
    /// The predictions on the fit's own packings.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "sorted"
    )]
    pub predicted: Option<Predicted>,
    /// prediction/target − 1.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "sorted"
    )]
    pub relative_error: Option<RelativeError>,
    /// Targets the model cannot reach.
    #[serde(default)]
    pub out_of_reach: Vec<String>,
    /// Targets whose prediction changed beyond the bar at a larger N (the size check).
    #[serde(default)]
    pub size_dependent: Vec<String>,
    /// Targets whose prediction changed beyond the bar on fresh seeds at the fitted N
    /// (the fit matched them on its own packings only).
    #[serde(default)]
    pub seed_dependent: Vec<String>,
    /// The size check, with the fresh-seed check inside (`null` when the checks were
    /// skipped).
    #[serde(default, serialize_with = "sorted")]
    pub check: Option<CardCheck>,
    /// How the card was fitted; a hand-written card may give `fit.load` alone.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "sorted"
    )]
    pub fit: Option<FitRecord>,
    /// Plain-words notes of the fit: what was matched, what is out of reach and why.
    #[serde(default)]
    pub notes: Vec<String>,
    /// dem-fit version that wrote the card.
    #[serde(default)]
    pub version: String,
}

impl MaterialCard {
    /// The particle radius R0 (m) of the card's calibration samples: N = `fit.n`
    /// particles at Θ filling a square (cube) of side `fit.sample_size_m`. None when the
    /// card does not say. The model is scale-free (stresses do not depend on the length
    /// unit), so its strengths depend on how many particles span a specimen: a card's
    /// strengths are those of a specimen of `sample_size_m` resolved with this R0.
    pub fn calibration_r0_m(&self) -> Option<f64> {
        let fit = self.fit.as_ref()?;
        let (n, size) = (fit.n, fit.sample_size_m);
        if !(n >= 1 && size > 0.0 && self.packing.theta > 0.0) {
            return None;
        }
        Some(crate::dim::radius_for_theta_dyn(
            self.dim,
            n,
            self.packing.theta,
            size.powi(self.dim as i32),
        ))
    }

    /// The strengths (σt, σc) in Pa to expect from this card at particle radius `r0_m`:
    /// the card's predictions scaled by the size exponents its size check measured,
    /// σ ∝ N^x at a fixed specimen size, N ∝ R0^−D, so σ(R0) = σ_card·(R0_card/R0)^(D·x).
    /// None when the card has no calibration R0, predictions or measured exponents.
    pub fn strengths_at_r0(&self, r0_m: f64) -> Option<(f64, f64)> {
        let r0c = self.calibration_r0_m()?;
        let ex = self.check.as_ref()?.size_exponent?;
        let p = self.predicted?.values;
        let scale = |sigma: f64, x: f64| sigma * (r0c / r0_m).powf(self.dim as f64 * x);
        Some((
            scale(p.tensile_strength.mean, ex.tensile_strength),
            scale(p.compressive_strength.mean, ex.compressive_strength),
        ))
    }

    /// The platens of the card's calibration tests (`fit.load.compression.platens`; the
    /// default without it).
    pub fn platens(&self) -> crate::loading::Platens {
        self.fit
            .as_ref()
            .and_then(|f| f.load.compression)
            .map_or_else(Default::default, |c| c.platens)
    }

    /// The settings of the card's calibration test of `kind` (`fit.load.<kind>`: force
    /// tolerance, strain increment, stop rules, platens), so that a test of the card runs
    /// as the fit ran it. A card without them gets the defaults; the platens are
    /// [`MaterialCard::platens`].
    /// [`MaterialCard::read`] has checked the section, so a card that was read never
    /// falls back silently.
    pub fn calibration_load(&self, kind: crate::loading::TestKind) -> crate::loading::LoadSpec {
        self.checked_load(kind)
            .unwrap_or_else(|_| crate::loading::LoadSpec::new(kind))
    }

    /// [`MaterialCard::calibration_load`], or what is wrong with `fit.load.<kind>`.
    fn checked_load(&self, kind: crate::loading::TestKind) -> Result<crate::loading::LoadSpec> {
        use crate::loading::{LoadSpec, TestKind};
        let given = self.fit.as_ref().and_then(|f| match kind {
            TestKind::Tension => f.load.tension,
            TestKind::Compression => f.load.compression,
        });
        let mut load = given.map_or_else(|| LoadSpec::new(kind), |l| l.with_kind(kind));
        load.platens = self.platens();
        load.validate()?;
        Ok(load)
    }

    /// Reads and checks a card; errors name the file and the field.
    pub fn read(path: &Path) -> Result<Self> {
        let p = path.display().to_string();
        let card: MaterialCard = crate::io::read_json(path)?;
        let bad = |field: &str, expected: &str| DemError::Parse {
            path: p.clone(),
            message: format!("field `{field}`: expected {expected}"),
        };
        if card.schema != "dem-fit/card/1" {
            return Err(bad("schema", "\"dem-fit/card/1\""));
        }
        if card.dim != 2 && card.dim != 3 {
            return Err(bad("dim", "2 or 3"));
        }
        use crate::error::limits::{DENSITY_KG_M3, STRESS_PA, within};
        for (name, v, range, what) in [
            (
                "alpha_pa",
                card.alpha_pa,
                STRESS_PA,
                "a stress in Pa from 1 Pa to 1e15 Pa",
            ),
            (
                "beta_pa",
                card.beta_pa,
                STRESS_PA,
                "a stress in Pa from 1 Pa to 1e15 Pa",
            ),
            (
                "density_kg_m3",
                card.density_kg_m3,
                DENSITY_KG_M3,
                "a density in kg/m³ from 1e-3 to 1e6",
            ),
        ] {
            if !within(v, range) {
                return Err(bad(name, what));
            }
        }
        if !(card.gamma > 0.0 && card.gamma < 1.0) {
            return Err(bad("gamma", "a ratio with 0 < gamma < 1"));
        }
        card.protocol().map_err(|e| DemError::Parse {
            path: p.clone(),
            message: e.to_string(),
        })?;
        card.model_options().map_err(|e| DemError::Parse {
            path: p.clone(),
            message: e.to_string(),
        })?;
        if !crate::error::limits::within(card.packing.theta, crate::error::limits::THETA) {
            return Err(bad("packing.theta", "a packing fraction Θ with 0 < Θ ≤ 20"));
        }
        for kind in [
            crate::loading::TestKind::Tension,
            crate::loading::TestKind::Compression,
        ] {
            card.checked_load(kind).map_err(|e| DemError::Parse {
                path: p.clone(),
                message: format!(
                    "field `fit.load.{}`: expected the settings of a quasi-static test ({e})",
                    kind.name()
                ),
            })?;
        }
        Ok(card)
    }

    /// The model options (the paper's model without a `model` section).
    pub fn model_options(&self) -> Result<ModelOptions> {
        self.model
            .as_ref()
            .map_or(Ok(ModelOptions::PAPER), CardModel::options)
    }

    /// The packing protocol; an unknown name lists the known ones, and a parameter the
    /// protocol does not take is an error naming the field.
    pub fn protocol(&self) -> Result<Protocol> {
        let pk = &self.packing;
        let stray = |field: &str, proto: &str| {
            Err(DemError::invalid(
                format!("packing.{field}"),
                "given",
                format!("no packing.{field} with protocol {proto}"),
            ))
        };
        // The parameters each protocol takes; any other is an error naming it.
        let takes: &[&str] = match pk.protocol.as_str() {
            "relaxed" => &[],
            "random" => &["d_min"],
            "bidisperse" => &["radius_ratio"],
            "polydisperse" => &["width"],
            other => {
                return Err(DemError::invalid(
                    "packing.protocol",
                    other,
                    format!("one of {}", crate::packing::PROTOCOL_NAMES),
                ));
            }
        };
        for (field, given) in [
            ("d_min", pk.d_min.is_some()),
            ("radius_ratio", pk.radius_ratio.is_some()),
            ("width", pk.width.is_some()),
        ] {
            if given && !takes.contains(&field) {
                return stray(field, &pk.protocol);
            }
        }
        let p = match pk.protocol.as_str() {
            "random" => match pk.d_min {
                Some(d) => Protocol::Random { d_min_r0: d },
                None => {
                    return Err(DemError::invalid(
                        "packing.d_min",
                        "missing",
                        "the minimum centre distance of protocol random (units of R0)",
                    ));
                }
            },
            "bidisperse" => Protocol::Bidisperse {
                radius_ratio: pk
                    .radius_ratio
                    .unwrap_or(crate::packing::DEFAULT_RADIUS_RATIO),
            },
            "polydisperse" => Protocol::Polydisperse {
                width: pk.width.unwrap_or(crate::packing::DEFAULT_WIDTH),
            },
            _ => Protocol::Relaxed,
        };
        p.validate().map_err(|e| match e {
            DemError::InvalidParameter {
                name,
                value,
                expected,
            } => DemError::InvalidParameter {
                name: format!("packing.{name}"),
                value,
                expected,
            },
            e => e,
        })?;
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The committed cards, written by the calibration (and two hand-written trial cards).
    fn committed_cards() -> Vec<std::path::PathBuf> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let mut cards = Vec::new();
        for dir in [
            "fits",
            "fits/extended",
            "fits/paper",
            "docs/levels",
            "docs/eoi-packing",
            "docs/options",
        ] {
            for e in std::fs::read_dir(root.join(dir)).unwrap() {
                let p = e.unwrap().path();
                if p.extension().is_some_and(|x| x == "json")
                    && std::fs::read_to_string(&p)
                        .unwrap()
                        .contains("\"dem-fit/card/1\"")
                {
                    cards.push(p);
                }
            }
        }
        cards.sort();
        cards
    }

    #[test]
    fn every_committed_card_reads_into_the_typed_sections_and_writes_back_byte_for_byte() {
        let cards = committed_cards();
        assert!(cards.len() >= 14, "{cards:?}");
        let mut full = 0;
        for p in &cards {
            let text = std::fs::read_to_string(p).unwrap();
            let card = MaterialCard::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            if card.version.is_empty() {
                continue; // hand-written: read, not written back
            }
            let back = crate::io::json_text(&card).unwrap();
            assert!(back == text, "{}: re-written card differs", p.display());
            if let (Some(_), Some(pr), Some(c), Some(f)) =
                (&card.targets, card.predicted, &card.check, &card.fit)
            {
                full += 1;
                // The typed sections hold what the file says.
                let v: serde_json::Value = serde_json::from_str(&text).unwrap();
                assert_eq!(
                    v["predicted"]["compressive_strength_pa_std"].as_f64(),
                    Some(pr.values.compressive_strength.std)
                );
                assert_eq!(v["check"]["n"].as_u64(), Some(c.n as u64));
                assert_eq!(
                    v["check"]["fresh_seeds"]["predicted"]["tensile_strength_change"].as_f64(),
                    Some(
                        c.fresh_seeds
                            .as_ref()
                            .unwrap()
                            .predicted
                            .0
                            .tensile_strength
                            .change
                    )
                );
                assert_eq!(v["fit"]["sample_size_m"].as_f64(), Some(f.sample_size_m));
            }
        }
        assert!(full >= 12, "{full} full cards");
    }

    fn card(protocol: &str, d_min: Option<f64>, radius_ratio: Option<f64>) -> MaterialCard {
        let mut c = MaterialCard::read(Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/fits/paper/sic.json"
        )))
        .unwrap();
        c.packing = CardPacking {
            protocol: protocol.into(),
            theta: 1.2,
            d_min,
            radius_ratio,
            width: None,
        };
        c
    }

    #[test]
    fn packing_protocols_round_trip_and_bad_ones_name_the_field() {
        for p in [
            Protocol::Relaxed,
            Protocol::Random { d_min_r0: 1.0 },
            Protocol::Bidisperse { radius_ratio: 1.4 },
            Protocol::Bidisperse { radius_ratio: 1.2 },
            Protocol::Polydisperse { width: 0.2 },
        ] {
            let pk = CardPacking::of(p, 1.2);
            let mut c = card(&pk.protocol, pk.d_min, pk.radius_ratio);
            c.packing.width = pk.width;
            assert_eq!(c.protocol().unwrap(), p);
        }
        // A bidisperse card without a ratio takes the default 1.4.
        assert_eq!(
            card("bidisperse", None, None).protocol().unwrap(),
            Protocol::Bidisperse { radius_ratio: 1.4 }
        );
        for (c, needle) in [
            (
                card("glassy", None, None),
                "relaxed, bidisperse, polydisperse or random",
            ),
            (card("relaxed", None, Some(1.4)), "packing.radius_ratio"),
            (card("relaxed", Some(1.0), None), "packing.d_min"),
            (card("bidisperse", Some(1.0), None), "packing.d_min"),
            (card("random", None, None), "packing.d_min"),
            (card("bidisperse", None, Some(0.9)), "packing.radius_ratio"),
        ] {
            let e = c.protocol().unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        }
    }

    #[test]
    fn model_options_round_trip_and_bad_ones_name_the_field() {
        // The committed cards have no `model`: the paper's model, written as it was.
        let c = card("bidisperse", None, Some(1.4));
        assert_eq!(c.model_options().unwrap(), ModelOptions::PAPER);
        assert!(!serde_json::to_string(&c).unwrap().contains("\"model\""));
        assert!(CardModel::of(ModelOptions::PAPER).is_none());
        for o in [
            ModelOptions {
                repulsion_onset: 0.97,
                ..ModelOptions::PAPER
            },
            ModelOptions {
                tension: TensileCriterion::Strain(0.002),
                ..ModelOptions::PAPER
            },
            ModelOptions {
                angle_stiffness: 0.1,
                ..ModelOptions::PAPER
            },
            ModelOptions {
                repulsion_onset: 0.9,
                tension: TensileCriterion::Strain(0.01),
                angle_stiffness: 0.5,
            },
        ] {
            let mut c = c.clone();
            c.model = CardModel::of(o);
            let text = serde_json::to_string(&c).unwrap();
            let back: MaterialCard = serde_json::from_str(&text).unwrap();
            assert_eq!(back.model_options().unwrap(), o, "{text}");
        }
        let model = |name: &str, l: Option<f64>, e: Option<f64>| CardModel {
            name: name.into(),
            repulsion_onset: l,
            tensile_strain: e,
            angle_stiffness: None,
        };
        assert_eq!(
            model("paper", None, None).options().unwrap(),
            ModelOptions::PAPER
        );
        for (m, needle) in [
            (model("angles", None, None), "paper, extended"),
            (model("paper", Some(0.9), None), "model.repulsion_onset"),
            (model("paper", None, Some(0.01)), "model.tensile_strain"),
            (model("extended", Some(0.0), None), "model.repulsion_onset"),
            (model("extended", Some(1.1), None), "model.repulsion_onset"),
            (model("extended", None, Some(-0.1)), "model.tensile_strain"),
            (
                model("extended", None, Some(f64::NAN)),
                "model.tensile_strain",
            ),
            (
                CardModel {
                    angle_stiffness: Some(-1.0),
                    ..model("extended", None, None)
                },
                "model.angle_stiffness",
            ),
            (
                CardModel {
                    angle_stiffness: Some(0.1),
                    ..model("paper", None, None)
                },
                "model.angle_stiffness",
            ),
        ] {
            let e = m.options().unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        }
        // A misspelt parameter is rejected by name.
        let e = serde_json::from_str::<CardModel>(r#"{"name": "extended", "onset": 0.9}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("onset"), "{e}");
    }
}
