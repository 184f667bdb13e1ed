//! JSON Schemas (draft 2020-12) of the input files: material targets, material cards and
//! impact scenes, generated from the types that read them (`schemars`), so that the
//! schema and the reader cannot disagree. `dem-fit schema --out docs/schema` writes them;
//! a test checks that the committed ones match and that every bundled file validates.
//! Editors that understand JSON Schema check a file against them while it is written.
//!
//! A schema describes the shape of a file (fields, types, names). The readers check more:
//! ranges, that a projectile is outside the target, that a card's dimension matches its
//! scene. Those rules are in the readers' error messages and in docs/formats.md and the pages it links.

use crate::error::Result;
use std::path::{Path, PathBuf};

/// The schemas: (file name, schema), for `materials/*.json`, cards and `scenes/*.json`.
pub fn schemas() -> Vec<(&'static str, serde_json::Value)> {
    vec![
        (
            "material.schema.json",
            schemars::schema_for!(crate::material::MaterialTargets).to_value(),
        ),
        (
            "card.schema.json",
            schemars::schema_for!(crate::card::MaterialCard).to_value(),
        ),
        (
            "scene.schema.json",
            schemars::schema_for!(crate::impact::scene::Scene).to_value(),
        ),
    ]
}

/// Writes [`schemas`] into `dir` (atomically, pretty JSON); returns the files written.
pub fn write(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for (name, schema) in schemas() {
        let p = dir.join(name);
        crate::io::write_json(&p, &schema)?;
        files.push(p);
    }
    Ok(files)
}
