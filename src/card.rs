//! Material cards: the fitted parameters of a material (written by the calibration,
//! read by `dem-fit curve --card` and the impact runner). Schema `dem-fit/card/1`; unknown
//! fields are rejected, so that a misspelt field is an error rather than a silent default.

use crate::error::{DemError, Result};
use crate::packing::Protocol;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The packing a card was fitted with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CardPacking {
    /// `random` or `relaxed`.
    pub protocol: String,
    /// Packing fraction Θ.
    pub theta: f64,
    /// Minimum centre distance of `random`, in units of R0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d_min: Option<f64>,
}

/// A material card (see README, "Material cards").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
    /// Packing.
    pub packing: CardPacking,
    /// Density (kg/m³).
    pub density_kg_m3: f64,
    /// Target properties (free-form until the calibration fixes them).
    #[serde(default)]
    pub targets: serde_json::Value,
    /// Predicted properties.
    #[serde(default)]
    pub predicted: serde_json::Value,
    /// Relative errors.
    #[serde(default)]
    pub relative_error: serde_json::Value,
    /// Targets the model cannot reach.
    #[serde(default)]
    pub out_of_reach: Vec<String>,
    /// Targets whose prediction changed beyond the spread at a larger N (the size check).
    #[serde(default)]
    pub size_dependent: Vec<String>,
    /// Targets whose prediction changed beyond the spread on fresh seeds at the fitted N
    /// (the fit matched them on its own packings only).
    #[serde(default)]
    pub seed_dependent: Vec<String>,
    /// The size check: predictions at a larger N on fresh seeds, and whether they hold.
    #[serde(default)]
    pub check: serde_json::Value,
    /// How the card was fitted.
    #[serde(default)]
    pub fit: serde_json::Value,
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
        let n = self.fit.get("n")?.as_f64()?;
        let size = self.fit.get("sample_size_m")?.as_f64()?;
        if !(n >= 1.0 && size > 0.0 && self.packing.theta > 0.0) {
            return None;
        }
        Some(crate::dim::radius_for_theta_dyn(
            self.dim,
            n as usize,
            self.packing.theta,
            size.powi(self.dim as i32),
        ))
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
        for (name, v) in [
            ("alpha_pa", card.alpha_pa),
            ("beta_pa", card.beta_pa),
            ("density_kg_m3", card.density_kg_m3),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(name, "a positive number"));
            }
        }
        if !(card.gamma > 0.0 && card.gamma < 1.0) {
            return Err(bad("gamma", "a ratio with 0 < gamma < 1"));
        }
        card.protocol().map_err(|_| {
            bad(
                "packing.protocol",
                "\"random\" (with packing.d_min) or \"relaxed\"",
            )
        })?;
        if !(card.packing.theta.is_finite() && card.packing.theta > 0.0) {
            return Err(bad("packing.theta", "a positive packing fraction"));
        }
        Ok(card)
    }

    /// The packing protocol.
    pub fn protocol(&self) -> Result<Protocol> {
        match (self.packing.protocol.as_str(), self.packing.d_min) {
            ("relaxed", _) => Ok(Protocol::Relaxed),
            ("random", Some(d)) => Ok(Protocol::Random { d_min_r0: d }),
            _ => Err(DemError::invalid(
                "packing.protocol",
                &self.packing.protocol,
                "random (with d_min) or relaxed",
            )),
        }
    }
}
