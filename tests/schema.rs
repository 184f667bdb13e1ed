//! The JSON Schemas in docs/schema/ are the ones the code generates, and every bundled
//! material, card and scene validates against its schema (and a broken one does not).

use serde_json::Value;
use std::path::{Path, PathBuf};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Validates `v` against `schema` (the subset of JSON Schema 2020-12 that schemars
/// writes: $ref into $defs, type, const, oneOf, anyOf, properties, required,
/// additionalProperties, items, minItems, maxItems, minimum). Returns the first
/// violation as "path: what".
fn validate(root: &Value, schema: &Value, v: &Value, path: &str) -> Result<(), String> {
    let fail = |what: String| Err(format!("{path}: {what}"));
    if schema == &Value::Bool(true) {
        return Ok(());
    }
    let Some(s) = schema.as_object() else {
        return fail(format!("unsupported schema {schema}"));
    };
    for key in s.keys() {
        if !matches!(
            key.as_str(),
            "$ref"
                | "$schema"
                | "$defs"
                | "title"
                | "description"
                | "default"
                | "format"
                | "type"
                | "const"
                | "oneOf"
                | "anyOf"
                | "properties"
                | "required"
                | "additionalProperties"
                | "items"
                | "minItems"
                | "maxItems"
                | "minimum"
        ) {
            return fail(format!("the validator does not know the keyword {key}"));
        }
    }
    if let Some(r) = s.get("$ref").and_then(Value::as_str) {
        let name = r
            .strip_prefix("#/$defs/")
            .ok_or(format!("{path}: ref {r}"))?;
        validate(root, &root["$defs"][name], v, path)?;
    }
    if let Some(t) = s.get("type") {
        let types: Vec<&str> = match t {
            Value::String(t) => vec![t.as_str()],
            Value::Array(a) => a.iter().filter_map(Value::as_str).collect(),
            _ => return fail(format!("bad type {t}")),
        };
        let ok = types.iter().any(|t| match *t {
            "null" => v.is_null(),
            "boolean" => v.is_boolean(),
            "string" => v.is_string(),
            "number" => v.is_number(),
            "integer" => v.is_u64() || v.is_i64(),
            "array" => v.is_array(),
            "object" => v.is_object(),
            _ => false,
        });
        if !ok {
            return fail(format!("expected {t}, found {v}"));
        }
    }
    if let Some(c) = s.get("const")
        && c != v
    {
        return fail(format!("expected {c}, found {v}"));
    }
    if let Some(m) = s.get("minimum").and_then(Value::as_f64)
        && v.as_f64().is_some_and(|x| x < m)
    {
        return fail(format!("below the minimum {m}"));
    }
    for (key, exactly_one) in [("oneOf", true), ("anyOf", false)] {
        if let Some(alts) = s.get(key).and_then(Value::as_array) {
            let errors: Vec<String> = alts
                .iter()
                .filter_map(|a| validate(root, a, v, path).err())
                .collect();
            let n = alts.len() - errors.len();
            // An optional section (`anyOf` [section, null]) that is not null: its own error.
            let not_null: Vec<&Value> = alts.iter().filter(|a| a["type"] != "null").collect();
            if n == 0 && not_null.len() == 1 && !v.is_null() {
                return validate(root, not_null[0], v, path);
            }
            if (exactly_one && n != 1) || n == 0 {
                return fail(format!("matches {n} of the {key} alternatives"));
            }
        }
    }
    if let Some(o) = v.as_object() {
        let props = s.get("properties").and_then(Value::as_object);
        for r in s
            .get("required")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            let r = r.as_str().unwrap();
            if !o.contains_key(r) {
                return fail(format!("missing field {r}"));
            }
        }
        for (k, x) in o {
            let sub = format!("{path}.{k}");
            match (props.and_then(|p| p.get(k)), s.get("additionalProperties")) {
                (Some(ps), _) => validate(root, ps, x, &sub)?,
                (None, Some(Value::Bool(false))) => return fail(format!("unknown field {k}")),
                (None, Some(a)) => validate(root, a, x, &sub)?,
                (None, None) => {}
            }
        }
    }
    if let Some(a) = v.as_array() {
        if let Some(items) = s.get("items") {
            for (i, x) in a.iter().enumerate() {
                validate(root, items, x, &format!("{path}[{i}]"))?;
            }
        }
        let len = a.len() as u64;
        if s.get("minItems")
            .and_then(Value::as_u64)
            .is_some_and(|m| len < m)
            || s.get("maxItems")
                .and_then(Value::as_u64)
                .is_some_and(|m| len > m)
        {
            return fail(format!("{len} items"));
        }
    }
    Ok(())
}

fn check(schema: &Value, text: &str) -> Result<(), String> {
    let v: Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
    validate(schema, schema, &v, "")
}

/// The JSON files under `dirs` (recursively) whose text contains `needle`.
fn files(dirs: &[&str], needle: &str) -> Vec<PathBuf> {
    fn walk(d: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "json") {
                out.push(p);
            }
        }
    }
    let mut out = Vec::new();
    for d in dirs {
        walk(&root().join(d), &mut out);
    }
    // A file of the kind: its top-level `schema` names it (an impact's summary echoes its
    // scene, schema field and all, one level down); a file that does not parse stays in,
    // so that the check reports it.
    let kind = needle.trim_matches('"');
    out.retain(|p| {
        let text = std::fs::read_to_string(p).unwrap();
        text.contains(needle)
            && !serde_json::from_str::<Value>(&text)
                .is_ok_and(|v| v["schema"].as_str() != Some(kind))
    });
    out.sort();
    out
}

#[test]
fn the_committed_schemas_are_the_generated_ones() {
    for (name, schema) in dem_fit::schema::schemas() {
        let p = root().join("docs/schema").join(name);
        let committed = std::fs::read_to_string(&p)
            .unwrap_or_else(|e| panic!("{}: {e}; run `dem-fit schema`", p.display()));
        assert!(
            committed == dem_fit::io::json_text(&schema).unwrap(),
            "{name} is stale: run `cargo run --release -- schema` and commit docs/schema/"
        );
    }
}

#[test]
fn every_bundled_file_validates_against_its_schema() {
    let schemas: std::collections::HashMap<_, _> = dem_fit::schema::schemas().into_iter().collect();
    for (schema, dirs, needle, at_least) in [
        (
            "material.schema.json",
            &["materials"][..],
            "dem-fit/material/1",
            4,
        ),
        (
            "card.schema.json",
            &["fits", "docs"][..],
            "\"dem-fit/card/1\"",
            14,
        ),
        (
            "scene.schema.json",
            &["scenes", "docs"][..],
            "\"dem-fit/scene/1\"",
            8,
        ),
    ] {
        let found = files(dirs, needle);
        assert!(found.len() >= at_least, "{schema}: {found:?}");
        for p in found {
            let text = std::fs::read_to_string(&p).unwrap();
            check(&schemas[schema], &text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        }
    }
}

#[test]
fn a_broken_file_does_not_validate() {
    let schemas: std::collections::HashMap<_, _> = dem_fit::schema::schemas().into_iter().collect();
    let read = |p: &str| std::fs::read_to_string(root().join(p)).unwrap();
    let card = read("fits/paper/sic.json");
    let scene = read("scenes/debris-al-6.7kms.json");
    let material = read("materials/sic.json");
    for (schema, text, needle) in [
        (
            "card.schema.json",
            card.replace("\"gamma\": 0.9,", "\"gama\": 0.9,"),
            "missing field gamma",
        ),
        (
            "card.schema.json",
            card.replace(
                "\"tensile_strength_pa_std\": 3866216.722135233",
                "\"tensile_strength_pa_std\": \"big\"",
            ),
            ".predicted.tensile_strength_pa_std: expected \"number\"",
        ),
        (
            "card.schema.json",
            card.replace("\"n\": 3200,", "\"n\": 3200, \"m\": 1,"),
            ".check: unknown field m",
        ),
        (
            "scene.schema.json",
            scene.replace("\"failure\"", "\"gravity\""),
            ".effects[2]:",
        ),
        (
            "scene.schema.json",
            scene.replace("\"ball\"", "\"cone\""),
            ".projectile.shape:",
        ),
        (
            "material.schema.json",
            material.replace("\"unit\": \"Pa\"", "\"units\": \"Pa\""),
            ": missing field unit",
        ),
    ] {
        assert_ne!(
            text,
            match schema {
                "card.schema.json" => card.clone(),
                "scene.schema.json" => scene.clone(),
                _ => material.clone(),
            },
            "{needle}: the edit did not apply"
        );
        let e = check(&schemas[schema], &text).expect_err(needle);
        assert!(e.contains(needle), "{needle}: {e}");
    }
}
