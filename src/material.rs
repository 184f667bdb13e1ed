//! Target properties of real materials (`materials/*.json`, schema `dem-fit/material/1`):
//! what the calibration fits to. Every value carries its unit, its accepted range and its
//! source; unknown fields are rejected and every check names the file and the field.

use crate::error::{DemError, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One property: value, unit, accepted range and source.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Property {
    /// The target value, in `unit`.
    pub value: f64,
    /// Unit: `Pa`, `kg/m3` or `1` (dimensionless).
    pub unit: String,
    /// Accepted range [low, high] (the spread of the sources), in `unit`.
    pub range: [f64; 2],
    /// Where the value comes from (secondary sources are marked so).
    pub source: String,
    /// For the tensile strength only: `tensile` or `flexural` (the test it comes from).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kind: Option<String>,
}

/// The five properties every target file holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Properties {
    /// Young's modulus (Pa).
    pub youngs_modulus: Property,
    /// Tensile strength (Pa), from a tensile or a flexural test (`kind`).
    pub tensile_strength: Property,
    /// Compressive strength (Pa).
    pub compressive_strength: Property,
    /// Density (kg/m³).
    pub density: Property,
    /// Poisson's ratio.
    pub poissons_ratio: Property,
}

/// The class of solid a target file describes.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum MaterialClass {
    /// A brittle ceramic: the model is the extended one (`ModelOptions::EXTENDED`), which
    /// has one modulus in tension and compression and breaks brittly in tension.
    #[default]
    Ceramic,
    /// A metal: the paper's model (`ModelOptions::PAPER`), whose bonds stretch to about
    /// 6 % before they break, until metals have a plastic bond of their own.
    Metal,
}

impl MaterialClass {
    /// The name, as in target files.
    pub fn name(&self) -> &'static str {
        match self {
            MaterialClass::Ceramic => "ceramic",
            MaterialClass::Metal => "metal",
        }
    }

    /// The model a fit of this class calibrates when none is named.
    pub fn default_model(&self) -> crate::model::ModelOptions {
        match self {
            MaterialClass::Ceramic => crate::model::ModelOptions::EXTENDED,
            MaterialClass::Metal => crate::model::ModelOptions::PAPER,
        }
    }
}

/// A target file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MaterialTargets {
    /// `dem-fit/material/1`.
    pub schema: String,
    /// Short name, equal to the file name without `.json` (`sic`).
    pub material: String,
    /// Full name and grade.
    pub name: String,
    /// The class of solid (`ceramic`, the default, or `metal`): it decides the model a
    /// fit calibrates when none is named ([`MaterialClass::default_model`]).
    #[serde(default)]
    pub class: MaterialClass,
    /// The properties.
    pub properties: Properties,
    /// Free text (other data worth knowing).
    #[serde(default)]
    pub notes: String,
}

/// The folder the bundled target files come from: `materials/` of the checkout the binary
/// was built from. The binary does not read it: the files are embedded ([`BUNDLED`]), so
/// an installed binary works after its checkout is moved or deleted.
pub fn default_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("materials")
}

/// The bundled target files, embedded at build time: (material, file text). A test checks
/// that this list and `materials/` hold the same files.
pub const BUNDLED: [(&str, &str); 4] = [
    ("al2o3", include_str!("../materials/al2o3.json")),
    ("al6061", include_str!("../materials/al6061.json")),
    ("alon", include_str!("../materials/alon.json")),
    ("sic", include_str!("../materials/sic.json")),
];

/// The names of the bundled materials, sorted.
pub fn bundled_names() -> Vec<String> {
    BUNDLED.iter().map(|(m, _)| m.to_string()).collect()
}

/// The materials with a target file in `dir`, sorted.
pub fn known(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter_map(|e| {
                    e.file_name()
                        .to_str()
                        .and_then(|n| n.strip_suffix(".json"))
                        .map(str::to_owned)
                })
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

impl MaterialTargets {
    /// The bundled target file of `material` (embedded in the binary); an unknown material
    /// lists the bundled ones.
    pub fn bundled(material: &str) -> Result<Self> {
        let Some((_, text)) = BUNDLED.iter().find(|(m, _)| *m == material) else {
            return Err(DemError::invalid(
                "--material",
                material,
                format!(
                    "one of: {} (the bundled target files; --materials DIR reads another folder)",
                    bundled_names().join(", ")
                ),
            ));
        };
        Self::parse(text, &format!("materials/{material}.json (bundled)"))
    }

    /// The target file of `material`: from `dir` where given (`--materials`), else the
    /// bundled one.
    pub fn named(material: &str, dir: Option<&Path>) -> Result<Self> {
        match dir {
            Some(dir) => Self::load(material, dir),
            None => Self::bundled(material),
        }
    }

    /// Loads `dir/<material>.json`; an unknown material lists the known ones.
    pub fn load(material: &str, dir: &Path) -> Result<Self> {
        let path = dir.join(format!("{material}.json"));
        if material.is_empty() || material.contains(['/', '\\']) || !path.is_file() {
            return Err(DemError::invalid(
                "--material",
                material,
                format!(
                    "one of: {} (target files in {})",
                    known(dir).join(", "),
                    dir.display()
                ),
            ));
        }
        let t = Self::read(&path)?;
        if t.material != material {
            return Err(DemError::Parse {
                path: path.display().to_string(),
                message: format!(
                    "field `material`: expected \"{material}\" (the file name), found \"{}\"",
                    t.material
                ),
            });
        }
        Ok(t)
    }

    /// Reads and checks one target file.
    pub fn read(path: &Path) -> Result<Self> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|error| DemError::Io {
            path: p.clone(),
            error,
        })?;
        Self::parse(&text, &p)
    }

    /// Parses and checks the text of a target file; errors name `label` (the file).
    pub fn parse(text: &str, label: &str) -> Result<Self> {
        let p = label.to_string();
        let t: MaterialTargets =
            crate::io::parse_json(text).map_err(|message| DemError::Parse {
                path: p.clone(),
                message,
            })?;
        let bad = |field: &str, msg: String| DemError::Parse {
            path: p.clone(),
            message: format!("field `{field}`: {msg}"),
        };
        if t.schema != "dem-fit/material/1" {
            return Err(bad(
                "schema",
                format!("expected \"dem-fit/material/1\", found \"{}\"", t.schema),
            ));
        }
        let pr = &t.properties;
        for (name, prop, unit) in [
            ("youngs_modulus", &pr.youngs_modulus, "Pa"),
            ("tensile_strength", &pr.tensile_strength, "Pa"),
            ("compressive_strength", &pr.compressive_strength, "Pa"),
            ("density", &pr.density, "kg/m3"),
            ("poissons_ratio", &pr.poissons_ratio, "1"),
        ] {
            let f = format!("properties.{name}");
            if prop.unit != unit {
                return Err(bad(
                    &format!("{f}.unit"),
                    format!("expected \"{unit}\", found \"{}\"", prop.unit),
                ));
            }
            if !(prop.value.is_finite() && prop.value > 0.0) {
                return Err(bad(
                    &format!("{f}.value"),
                    format!("expected a positive number, found {}", prop.value),
                ));
            }
            let [lo, hi] = prop.range;
            if !(lo.is_finite() && hi.is_finite() && lo <= prop.value && prop.value <= hi) {
                return Err(bad(
                    &format!("{f}.range"),
                    format!(
                        "expected [low, high] around the value {}, found [{lo}, {hi}]",
                        prop.value
                    ),
                ));
            }
            if prop.source.trim().is_empty() {
                return Err(bad(
                    &format!("{f}.source"),
                    "expected the source of the value".into(),
                ));
            }
            match (name, prop.kind.as_deref()) {
                ("tensile_strength", Some("tensile" | "flexural")) => {}
                ("tensile_strength", k) => {
                    return Err(bad(
                        &format!("{f}.kind"),
                        format!("expected \"tensile\" or \"flexural\", found {k:?}"),
                    ));
                }
                (_, Some(_)) => {
                    return Err(bad(
                        &format!("{f}.kind"),
                        "only the tensile strength has a kind".into(),
                    ));
                }
                _ => {}
            }
        }
        if pr.poissons_ratio.value >= 0.5 {
            return Err(bad(
                "properties.poissons_ratio.value",
                "expected a ratio below 0.5".into(),
            ));
        }
        Ok(t)
    }
}
