//! A mutation fuzzer for the input parsers, on the stable toolchain: the bundled
//! material, card and scene files, mutated at random (bytes cut, inserted or replaced;
//! values replaced by extremes, wrong types or nothing; fields removed or added), go
//! through the same readers as the command line. The property: no reader panics; every
//! rejection is an error naming the file; everything accepted is valid (finite, in range,
//! of the right shape). The packing cache reader and the checkpoint reader get mutated
//! binary files, and `dem-fit curve` numeric options at extremes (through the binary).
//! `DEM_FIT_FUZZ_CASES` sets the cases per reader (default 2000),
//! `DEM_FIT_CLI_FUZZ_CASES` the command lines (default 60); docs/formats.md gives the
//! longer campaigns and what they found.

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
    fuzz("card", "fits/paper/sic.json", 2);
}

#[test]
fn mutated_scenes_never_panic_and_accepted_ones_are_valid() {
    fuzz("scene", "scenes/paper/eoi-sic.json", 3);
}

/// Replaces, inserts, cuts or overwrites bytes of `b` (a binary file's mutant).
fn mutate_bytes(b: &[u8], rng: &mut StdRng) -> Vec<u8> {
    let mut out = b.to_vec();
    if out.is_empty() {
        return out;
    }
    match rng.random_range(0..5) {
        0 => {
            let a = rng.random_range(0..out.len());
            out.truncate(a);
        }
        1 => {
            for _ in 0..rng.random_range(1..8) {
                let a = rng.random_range(0..out.len());
                out[a] = rng.random();
            }
        }
        2 => {
            let a = rng.random_range(0..out.len());
            let junk: Vec<u8> = (0..rng.random_range(1..16)).map(|_| rng.random()).collect();
            out.splice(a..a, junk);
        }
        _ => {
            // An 8-byte value at an aligned place replaced by an extreme f64.
            const F: [f64; 9] = [
                f64::NAN,
                f64::INFINITY,
                -1.0,
                0.0,
                1e300,
                -1e300,
                5e-324,
                1e-3,
                0.5,
            ];
            let slots = out.len() / 8;
            if slots > 0 {
                let k = rng.random_range(0..slots) * 8;
                out[k..k + 8].copy_from_slice(&F[rng.random_range(0..F.len())].to_le_bytes());
            }
        }
    }
    out
}

/// The packing cache reader: a mutated cache file is a valid packing of the request or a
/// miss, never a panic, and never a packing of another R0 or outside the shape.
#[test]
fn mutated_packing_caches_are_a_packing_of_the_request_or_a_miss() {
    use dem_fit::dim::Vector;
    use dem_fit::packing::{Packing, PackingSpec, Protocol, Shape};
    let shape = Shape::sized_box(Vector::<2>::repeat(0.01));
    let spec = PackingSpec {
        theta: 1.0,
        protocol: Protocol::Relaxed,
        seed: 4,
    };
    let p = Packing::<2>::generate(&shape, 150, &spec).unwrap();
    let mut good = p.r0.to_le_bytes().to_vec();
    for x in &p.x {
        good.extend(x.iter().flat_map(|c| c.to_le_bytes()));
    }
    let back = Packing::<2>::from_cache_bytes(&good, &shape, 150, &spec).expect("the file read");
    assert_eq!(back.x, p.x);
    let mut rng = StdRng::seed_from_u64(5);
    let (mut hit, mut miss) = (0, 0);
    for case in 0..cases() {
        let m = mutate_bytes(&good, &mut rng);
        let r = std::panic::catch_unwind(|| Packing::<2>::from_cache_bytes(&m, &shape, 150, &spec));
        match r {
            Err(_) => panic!("cache case {case} panicked"),
            Ok(None) => miss += 1,
            Ok(Some(q)) => {
                assert!(
                    (q.r0 - p.r0).abs() <= 1e-9 * p.r0,
                    "case {case}: R0 {}",
                    q.r0
                );
                assert!(q.x.len() <= 300 && q.x.iter().all(|x| x.iter().all(|c| c.is_finite())));
                hit += 1;
            }
        }
    }
    println!("packing cache: {hit} read, {miss} misses");
    assert!(miss > 0 && hit > 0, "{hit} read, {miss} misses");
}

/// The checkpoint reader of `dem-fit impact --resume`: a mutated checkpoint (half of them
/// with the checksum made to match, so that the decoder sees the damage) is refused with
/// an error naming the file, never a panic.
#[test]
fn mutated_checkpoints_are_refused_by_name() {
    use dem_fit::impact::{self, ImpactOptions, checkpoint};
    let dir = std::env::temp_dir().join(format!("dem-fit-fuzz-{}-ckpt", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(root().join("scenes/paper/eoi-sic.json"))
        .unwrap()
        .replace("\"fits/", &format!("\"{}/fits/", root().display()));
    let scene = dir.join("scene.json");
    std::fs::write(&scene, text).unwrap();
    // A stop requested before the start stops at step 1 and checkpoints step 0.
    let stop = dem_fit::stop::StopFlag::new();
    stop.request();
    let out = dir.join("out");
    let e = impact::run(&ImpactOptions {
        scene: scene.clone(),
        out: out.clone(),
        n: Some(300),
        progress: false,
        cache: None,
        stop,
        checkpoint_every_s: Some(600.0),
    })
    .unwrap_err();
    assert!(matches!(e, dem_fit::DemError::Interrupted(_)), "{e}");
    let path = out.join(checkpoint::CHECKPOINT_FILE);
    let good = std::fs::read(&path).unwrap();
    assert_eq!(checkpoint::inspect(&out).unwrap().step, 0);
    let fnv = |b: &[u8]| {
        b.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &x| {
            (h ^ x as u64).wrapping_mul(0x0100_0000_01b3)
        })
    };
    let mut rng = StdRng::seed_from_u64(6);
    let (mut refused, mut read) = (0, 0);
    for case in 0..cases() {
        let mut m = mutate_bytes(&good[..good.len() - 8], &mut rng);
        let sum = if rng.random_bool(0.5) {
            fnv(&m)
        } else {
            rng.random()
        };
        m.extend_from_slice(&sum.to_le_bytes());
        std::fs::write(&path, &m).unwrap();
        match std::panic::catch_unwind(|| checkpoint::inspect(&out)) {
            Err(_) => panic!("checkpoint case {case} panicked"),
            Ok(Ok(_)) => read += 1,
            Ok(Err(e)) => {
                assert!(e.to_string().contains("checkpoint.bin"), "{e}");
                refused += 1;
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    println!("checkpoints: {read} read, {refused} refused");
    assert!(refused > 0);
}

/// Numeric options of `dem-fit curve` at random extremes, through the binary (the same
/// clap parsing and validation as a user's command line): never a panic (exit 101), a
/// signal or a hang; a rejection names one of the options given; an accepted command
/// runs and writes a curve with a finite strength. `DEM_FIT_CLI_FUZZ_CASES` sets the
/// cases (default 60; each runs the binary, a curve at N = 60 when accepted).
#[test]
fn numeric_options_at_extremes_are_rejected_by_name_or_run() {
    const OPTS: [&str; 21] = [
        "--n",
        "--theta",
        "--d-min",
        "--radius-ratio",
        "--width",
        "--repulsion-onset",
        "--tensile-strain",
        "--angle-stiffness",
        "--alpha",
        "--beta",
        "--gamma",
        "--density",
        "--size",
        "--seed",
        "--realizations",
        "--strain-increment",
        "--f-tol",
        "--max-strain",
        "--peak-strain-factor",
        "--stop-fraction",
        "--dim",
    ];
    const VALUES: [&str; 20] = [
        "-1",
        "0",
        "-0",
        "1e308",
        "-1e308",
        "1e-320",
        "1e999",
        "nan",
        "inf",
        "-inf",
        "2",
        "0.5",
        "1.5",
        "abc",
        "",
        "18446744073709551616",
        "3",
        "1e-3",
        "0.3",
        "1e9",
    ];
    // Values that would make an accepted run long (N, realisations) stay small.
    const SMALL: [&str; 8] = [
        "-1",
        "0",
        "1",
        "2",
        "3",
        "abc",
        "18446744073709551616",
        "1e3",
    ];
    let n_cases = std::env::var("DEM_FIT_CLI_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(60);
    let dir = std::env::temp_dir().join(format!("dem-fit-fuzz-{}-cli", std::process::id()));
    let mut rng = StdRng::seed_from_u64(7);
    let (mut ran, mut rejected) = (0, 0);
    for case in 0..n_cases {
        let out = dir.join(format!("c{case}"));
        let mut args: Vec<String> = vec!["curve".into(), "--n".into(), "60".into()];
        let mut given = Vec::new();
        for _ in 0..rng.random_range(1..=2) {
            let o = OPTS[rng.random_range(0..OPTS.len())];
            let v = if matches!(o, "--n" | "--realizations" | "--dim") {
                SMALL[rng.random_range(0..SMALL.len())]
            } else {
                VALUES[rng.random_range(0..VALUES.len())]
            };
            let protocol = match o {
                "--d-min" => Some("random"),
                "--radius-ratio" => Some("bidisperse"),
                "--width" => Some("polydisperse"),
                _ => None,
            };
            if let Some(p) = protocol {
                args.extend(["--packing".into(), p.into()]);
                given.push("--packing");
            }
            // `--opt=value`, so that a negative value reaches the option.
            args.push(format!("{o}={v}"));
            given.push(o);
        }
        args.extend(["--threads".into(), "1".into(), "--out".into()]);
        args.push(out.display().to_string());
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_dem-fit"))
            .args(&args)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let t = std::time::Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            if t.elapsed().as_secs() > 120 {
                let _ = child.kill();
                panic!("case {case} hangs: dem-fit {}", args.join(" "));
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        };
        let mut err = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
        let cmd = format!("dem-fit {}", args.join(" "));
        match status.code() {
            Some(0) => {
                let s: Value = serde_json::from_str(
                    &std::fs::read_to_string(out.join("summary.json")).unwrap(),
                )
                .unwrap();
                let st = s["strength_pa"]
                    .as_f64()
                    .or_else(|| s["summary"]["strength_pa"].as_f64());
                assert!(
                    st.is_some_and(|x| x.is_finite() && x >= 0.0),
                    "case {case}: {cmd} ran without a finite strength: {s}"
                );
                assert!(out.join("curve.csv").exists(), "case {case}: {cmd}");
                ran += 1;
            }
            Some(1 | 2) => {
                // A valid command whose packing is not a solid says so (and which option
                // to change); every other rejection names an option given.
                let physical =
                    err.contains("is not rigid") || err.contains("cannot make the packing");
                let named = physical
                    || given.iter().any(|o| {
                        let bare = o.trim_start_matches("--");
                        err.contains(o)
                            || err.contains(bare)
                            || err.contains(&bare.replace('-', "_"))
                    });
                assert!(
                    named,
                    "case {case}: {cmd}: the error names none of {given:?}: {err}"
                );
                rejected += 1;
            }
            c => panic!("case {case}: {cmd} ended with {c:?} (a panic or a signal): {err}"),
        }
        let _ = std::fs::remove_dir_all(&out);
    }
    let _ = std::fs::remove_dir_all(&dir);
    println!("numeric options: {ran} ran, {rejected} rejected");
    assert!(ran > 0 && rejected > 0, "{ran} ran, {rejected} rejected");
}
