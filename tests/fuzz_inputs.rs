//! A mutation fuzzer for the input parsers, on the stable toolchain: the bundled
//! material, card and scene files, mutated at random (bytes cut, inserted or replaced;
//! values replaced by extremes, wrong types or nothing; fields removed or added), go
//! through the same readers as the command line. The property: no reader panics; every
//! rejection is an error naming the file; everything accepted is valid (finite, in range,
//! of the right shape). `DEM_FIT_FUZZ_CASES` sets the cases per reader (default 2000);
//! docs/formats.md gives the longer campaign.

use dem_fit::card::MaterialCard;
use dem_fit::impact::scene::Scene;
use dem_fit::material::MaterialTargets;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn cases() -> usize {
    std::env::var("DEM_FIT_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2000)
}

/// Values that break assumptions: extremes, wrong types, nothing.
const NASTY: [&str; 18] = [
    "-1",
    "0",
    "-0",
    "1e308",
    "-1e308",
    "1e-320",
    "1e999",
    "2",
    "0.5",
    "\"x\"",
    "\"\"",
    "null",
    "[]",
    "{}",
    "true",
    "[1e308, -1e308]",
    "[0, 0, 0, 0]",
    "18446744073709551616",
];

/// Every path (object keys and array indices) in `v`.
fn paths(v: &Value, prefix: &mut Vec<Value>, out: &mut Vec<Vec<Value>>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                prefix.push(Value::String(k.clone()));
                out.push(prefix.clone());
                paths(x, prefix, out);
                prefix.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                prefix.push(Value::from(i));
                out.push(prefix.clone());
                paths(x, prefix, out);
                prefix.pop();
            }
        }
        _ => {}
    }
}

/// The parent of `path` in `v` and the last key.
fn parent<'a>(v: &'a mut Value, path: &[Value]) -> Option<&'a mut Value> {
    let mut cur = v;
    for k in &path[..path.len() - 1] {
        cur = match k {
            Value::String(s) => cur.get_mut(s.as_str())?,
            Value::Number(n) => cur.get_mut(n.as_u64()? as usize)?,
            _ => return None,
        };
    }
    Some(cur)
}

/// One mutant of `text` (whose JSON is `v`).
fn mutate(text: &str, v: &Value, rng: &mut StdRng) -> String {
    let bytes = text.as_bytes();
    match rng.random_range(0..10) {
        // Byte-level: cut a range, insert or replace a character.
        0 => {
            let a = rng.random_range(0..bytes.len());
            let b = (a + rng.random_range(1..40)).min(bytes.len());
            String::from_utf8_lossy(&[&bytes[..a], &bytes[b..]].concat()).into_owned()
        }
        1 => {
            let a = rng.random_range(0..bytes.len());
            const CHARS: &[u8] = b"{}[]\",:-.0123456789eE \n\\tnull";
            let c = CHARS[rng.random_range(0..CHARS.len())];
            let mut out = bytes.to_vec();
            if rng.random_bool(0.5) {
                out.insert(a, c);
            } else {
                out[a] = c;
            }
            String::from_utf8_lossy(&out).into_owned()
        }
        // Structural: replace a value, remove a field, add an unknown one.
        k => {
            let mut v = v.clone();
            let mut all = Vec::new();
            paths(&v, &mut Vec::new(), &mut all);
            let path = &all[rng.random_range(0..all.len())];
            let last = path.last().unwrap().clone();
            if let Some(p) = parent(&mut v, path) {
                let nasty: Value = serde_json::from_str(NASTY[rng.random_range(0..NASTY.len())])
                    .unwrap_or(Value::Null);
                match (k, p, &last) {
                    (2..=6, Value::Object(m), Value::String(s)) => {
                        m.insert(s.clone(), nasty);
                    }
                    (2..=6, Value::Array(a), Value::Number(i)) => {
                        a[i.as_u64().unwrap() as usize] = nasty;
                    }
                    (7 | 8, Value::Object(m), Value::String(s)) => {
                        m.remove(s);
                    }
                    (7 | 8, Value::Array(a), Value::Number(i)) => {
                        a.remove(i.as_u64().unwrap() as usize);
                    }
                    (_, Value::Object(m), _) => {
                        m.insert("fuzz".into(), nasty);
                    }
                    _ => {}
                }
            }
            serde_json::to_string_pretty(&v).unwrap()
        }
    }
}

fn finite_pos(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

/// Reads `path` as a `kind` file; Ok(()) when accepted and valid, Err(message) when
/// rejected. Panics (the finding) when an accepted file is not valid.
fn check(kind: &str, path: &Path) -> Result<(), String> {
    match kind {
        "material" => {
            let m = MaterialTargets::read(path).map_err(|e| e.to_string())?;
            let p = &m.properties;
            for q in [
                &p.youngs_modulus,
                &p.tensile_strength,
                &p.compressive_strength,
                &p.density,
            ] {
                assert!(finite_pos(q.value), "accepted {q:?}");
                assert!(q.range[0] <= q.value && q.value <= q.range[1], "{q:?}");
            }
            let nu = p.poissons_ratio.value;
            assert!(
                nu.is_finite() && (0.0..0.5).contains(&nu),
                "accepted ν = {nu}"
            );
        }
        "card" => {
            let c = MaterialCard::read(path).map_err(|e| e.to_string())?;
            assert!(c.dim == 2 || c.dim == 3, "accepted dim {}", c.dim);
            assert!(finite_pos(c.alpha_pa) && finite_pos(c.beta_pa), "{c:?}");
            assert!(c.gamma > 0.0 && c.gamma < 1.0, "accepted γ = {}", c.gamma);
            assert!(
                finite_pos(c.density_kg_m3) && finite_pos(c.packing.theta),
                "{c:?}"
            );
            assert!(c.protocol().is_ok() && c.model_options().is_ok());
        }
        _ => {
            let (s, card, _) = Scene::read(path).map_err(|e| e.to_string())?;
            assert!(
                finite_pos(s.duration_s),
                "accepted duration {}",
                s.duration_s
            );
            assert!(s.target.n >= 10 && s.target.size_m.len() == s.dim);
            assert!(s.target.size_m.iter().all(|&x| finite_pos(x)));
            assert!(s.dt_s.is_none_or(finite_pos), "accepted dt {:?}", s.dt_s);
            assert_eq!(card.dim, s.dim);
            if let Some(p) = &s.projectile {
                assert_eq!(p.velocity_m_s.len(), s.dim);
                assert!(p.velocity_m_s.iter().all(|v| v.is_finite()));
            }
        }
    }
    Ok(())
}

fn fuzz(kind: &str, source: &str, seed: u64) {
    let text = std::fs::read_to_string(root().join(source)).unwrap();
    let v: Value = serde_json::from_str(&text).unwrap();
    let dir = std::env::temp_dir().join(format!("dem-fit-fuzz-{}-{kind}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A scene finds its card by walking up from its folder: give it the repository's.
    let file: PathBuf = dir.join(format!("fuzzed-{kind}.json"));
    let text = text.replace("\"fits/", &format!("\"{}/fits/", root().display()));
    let v2: Value = serde_json::from_str(&text).unwrap_or(v);
    let mut rng = StdRng::seed_from_u64(seed);
    let (mut accepted, mut rejected) = (0, 0);
    for case in 0..cases() {
        let mutant = mutate(&text, &v2, &mut rng);
        std::fs::write(&file, &mutant).unwrap();
        let r = std::panic::catch_unwind(|| check(kind, &file));
        match r {
            Err(_) => panic!(
                "{kind} case {case} (seed {seed}) panicked or was accepted invalid:\n{mutant}"
            ),
            Ok(Ok(())) => accepted += 1,
            Ok(Err(e)) => {
                assert!(
                    e.contains("fuzzed-"),
                    "the error does not name the file: {e}"
                );
                rejected += 1;
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    println!("{kind}: {accepted} accepted, {rejected} rejected");
    assert!(
        rejected > 0 && accepted > 0,
        "{kind}: {accepted} accepted, {rejected} rejected"
    );
}

#[test]
fn mutated_materials_never_panic_and_accepted_ones_are_valid() {
    fuzz("material", "materials/sic.json", 1);
}

#[test]
fn mutated_cards_never_panic_and_accepted_ones_are_valid() {
    fuzz("card", "fits/sic.json", 2);
}

#[test]
fn mutated_scenes_never_panic_and_accepted_ones_are_valid() {
    fuzz("scene", "scenes/eoi-sic.json", 3);
}
