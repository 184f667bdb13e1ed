//! The bundled target files, and the errors a bad one gives.

use dem_fit::material::{MaterialClass, MaterialTargets, default_dir, known};
use dem_fit::model::ModelOptions;
use std::path::PathBuf;

#[test]
fn bundled_targets_load_and_are_plausible() {
    let dir = default_dir();
    assert_eq!(known(&dir), vec!["al2o3", "al6061", "alon", "sic"]);
    for m in ["al2o3", "al6061", "alon", "sic"] {
        let t = MaterialTargets::load(m, &dir).unwrap();
        let p = &t.properties;
        // The class decides the model a fit calibrates by default: the extended one for
        // the ceramics, the paper's for the metal.
        let (class, model) = if m == "al6061" {
            (MaterialClass::Metal, ModelOptions::PAPER)
        } else {
            (MaterialClass::Ceramic, ModelOptions::EXTENDED)
        };
        assert_eq!(t.class, class, "{m}");
        assert_eq!(t.class.default_model(), model, "{m}");
        // Ceramics: σt/E ≈ 0.6-1.1·10⁻³ and σc/σt ≈ 7-12 (MODEL.md).
        if m != "al6061" {
            let st_e = p.tensile_strength.value / p.youngs_modulus.value;
            let sc_st = p.compressive_strength.value / p.tensile_strength.value;
            assert!((0.5e-3..1.5e-3).contains(&st_e), "{m}: σt/E = {st_e}");
            assert!((6.0..13.0).contains(&sc_st), "{m}: σc/σt = {sc_st}");
        }
        assert!(p.density.value > 2000.0 && p.density.value < 4500.0);
    }
}

fn tmpfile(name: &str, text: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dem-fit-mat-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn bad_target_files_name_the_file_and_the_field() {
    let good = std::fs::read_to_string(default_dir().join("sic.json")).unwrap();
    for (name, text, needle) in [
        (
            "unknown.json",
            good.replacen("\"notes\"", "\"remarks\"", 1),
            "remarks",
        ),
        (
            "class.json",
            good.replacen("\"class\": \"ceramic\"", "\"class\": \"glass\"", 1),
            "unknown variant `glass`, expected `ceramic` or `metal`",
        ),
        (
            "missing.json",
            good.replacen("\"density\"", "\"densty\"", 1),
            "densty",
        ),
        (
            "unit.json",
            good.replacen("\"unit\": \"kg/m3\"", "\"unit\": \"g/cm3\"", 1),
            "properties.density.unit",
        ),
        (
            "range.json",
            good.replacen("\"range\": [370e9, 490e9]", "\"range\": [420e9, 490e9]", 1),
            "properties.youngs_modulus.range",
        ),
        (
            "kind.json",
            good.replacen("\"kind\": \"tensile\"", "\"kind\": \"bending\"", 1),
            "properties.tensile_strength.kind",
        ),
        (
            "negative.json",
            good.replacen("\"value\": 3.5e9", "\"value\": -3.5e9", 1),
            "properties.compressive_strength.value",
        ),
        (
            "schema.json",
            good.replacen("dem-fit/material/1", "dem-fit/material/9", 1),
            "schema",
        ),
        ("truncated.json", good[..good.len() / 2].to_string(), "EOF"),
    ] {
        let path = tmpfile(name, &text);
        let err = MaterialTargets::read(&path).unwrap_err().to_string();
        assert!(err.contains(name) && err.contains(needle), "{name}: {err}");
    }
}

#[test]
fn an_unknown_material_lists_the_known_ones() {
    let err = MaterialTargets::load("b4c", &default_dir())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("b4c") && err.contains("al2o3, al6061, alon, sic"),
        "{err}"
    );
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dem-fit"))
        .args(["--material", "b4c"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("al2o3, al6061, alon, sic"), "{stderr}");
}

#[test]
fn the_embedded_targets_are_the_files_of_materials() {
    // The binary carries materials/ (so an installed one works without its checkout);
    // a file added, changed or removed there without the list changes this.
    let dir = default_dir();
    assert_eq!(dem_fit::material::bundled_names(), known(&dir));
    for (m, text) in dem_fit::material::BUNDLED {
        let file = std::fs::read_to_string(dir.join(format!("{m}.json"))).unwrap();
        assert_eq!(text, file, "{m}");
        assert_eq!(
            MaterialTargets::bundled(m).unwrap(),
            MaterialTargets::load(m, &dir).unwrap()
        );
    }
    let err = MaterialTargets::bundled("b4c").unwrap_err().to_string();
    assert!(
        err.contains("b4c") && err.contains("al2o3, al6061, alon, sic"),
        "{err}"
    );
}
