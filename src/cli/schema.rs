//! `dem-fit schema`: the JSON Schemas of the input files.

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

/// Options of `dem-fit schema`.
#[derive(Args, Debug)]
pub struct SchemaArgs {
    /// Output folder: material.schema.json, card.schema.json, scene.schema.json.
    #[arg(long, default_value = "docs/schema")]
    pub out: PathBuf,
}

/// Writes the schemas and names the files.
pub fn schema_cmd(a: &SchemaArgs) -> Result<()> {
    for p in dem_fit::schema::write(&a.out)? {
        println!("wrote {}", p.display());
    }
    Ok(())
}
