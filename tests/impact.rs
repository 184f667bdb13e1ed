//! The impact runner: declared effects only, hard cases stable (hypervelocity), energy and
//! momentum balanced, no pass-through, and bad scenes rejected before any simulation.

use dem_fit::impact::{self, ImpactOptions, scene::Scene};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dem-fit-impact-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small edge-on scene: a 10 mm SiC tile (the bundled card) hit by a rigid steel block.
fn scene(dir: &Path, name: &str, speed: f64, effects: &[&str], extra: &str) -> PathBuf {
    let card = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits/sic.json");
    let projectile = if effects.contains(&"projectile") {
        format!(
            r#""projectile": {{ "kind": "rigid", "size_m": [0.002, 0.004], "center_m": [-0.00105, 0.005],
               "velocity_m_s": [{speed}, 0.0], "density_kg_m3": 7850.0 }},"#
        )
    } else {
        String::new()
    };
    let text = format!(
        r#"{{
  "schema": "dem-fit/scene/1", "name": "{name}", "dim": 2,
  "target": {{ "card": "{}", "size_m": [0.01, 0.01], "n": 600 }},
  {projectile}
  "duration_s": {},
  "effects": [{}],
  "outputs": {{ "record_every_s": 1e-8, "energy_ledger": true, "damage_history": true }}{extra}
}}"#,
        card.display(),
        // Long enough to cross the 1 mm gap and hit: 0.4 μs at 10 km/s, 2 μs at 1 km/s.
        (4e-3 / speed).min(2e-6),
        effects
            .iter()
            .map(|e| format!("\"{e}\""))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let p = dir.join(format!("{name}.json"));
    std::fs::write(&p, text).unwrap();
    p
}

fn run(path: &Path, out: &Path) -> dem_fit::error::Result<impact::ImpactSummary> {
    impact::run(&ImpactOptions {
        scene: path.to_path_buf(),
        out: out.to_path_buf(),
        n: None,
        progress: false,
        cache: None,
    })
}

#[test]
fn hypervelocity_impacts_stay_finite_and_balanced() {
    let d = tmp("hv");
    for speed in [6700.0, 10_000.0] {
        let p = scene(
            &d,
            &format!("hv{speed}"),
            speed,
            &["cohesion", "repulsion", "failure", "projectile"],
            "",
        );
        let s = run(&p, &d.join(format!("out{speed}"))).unwrap();
        assert!(
            s.broken_fraction > 0.01,
            "{speed} m/s broke only {}",
            s.broken_fraction
        );
        assert!(
            s.momentum_rel_error < 1e-9,
            "{speed} m/s: momentum {}",
            s.momentum_rel_error
        );
        assert!(
            s.energy_balance_rel_error < 0.01,
            "{speed} m/s: energy balance {}",
            s.energy_balance_rel_error
        );
        let v = s.projectile_velocity_m_s.unwrap();
        assert!(v.iter().all(|c| c.is_finite()) && v[0] < speed, "{v:?}");
        // No particle passed through another, nor through the projectile.
        assert!(
            s.min_pair_distance_r0 > 0.5,
            "{speed} m/s: pair at {} R0",
            s.min_pair_distance_r0
        );
        assert_eq!(s.target_inside_projectile, 0, "{speed} m/s");
        assert!(s.energy_end.dissipated > 0.0);
    }
}

#[test]
fn an_elastic_scene_conserves_energy_and_does_no_failure_checks() {
    let d = tmp("elastic");
    let p = scene(
        &d,
        "elastic",
        1000.0,
        &["cohesion", "repulsion", "projectile"],
        "",
    );
    let s = run(&p, &d.join("out")).unwrap();
    assert_eq!(s.broken_fraction, 0.0);
    assert_eq!(
        s.stage_seconds.breaking, 0.0,
        "a scene without failure broke or checked bonds"
    );
    assert!(
        s.energy_balance_rel_error < 1e-3,
        "energy {}",
        s.energy_balance_rel_error
    );
    assert!(s.momentum_rel_error < 1e-9);
    // The projectile has hit and slowed down.
    assert!(s.projectile_velocity_m_s.unwrap()[0] < 1000.0);
    assert!(s.active_effects == ["cohesion", "repulsion", "projectile"]);
}

#[test]
fn only_requested_outputs_are_written() {
    let d = tmp("outputs");
    let card = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits/sic.json");
    let p = d.join("s.json");
    std::fs::write(
        &p,
        format!(
            r#"{{ "schema": "dem-fit/scene/1", "name": "quiet", "dim": 2,
  "target": {{ "card": "{}", "size_m": [0.01, 0.01], "n": 300 }},
  "duration_s": 1e-7, "effects": ["cohesion", "repulsion"],
  "outputs": {{ "record_every_s": 1e-8 }} }}"#,
            card.display()
        ),
    )
    .unwrap();
    let out = d.join("out");
    let s = run(&p, &out).unwrap();
    let names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["summary.json"], "{names:?}");
    // At rest and force-free: nothing moves beyond round-off.
    assert!(s.energy_end.kinetic < 1e-20, "{:?}", s.energy_end);
    assert!(s.energy_end.potential() < 1e-20, "{:?}", s.energy_end);
    assert_eq!(s.broken_fraction, 0.0);
}

#[test]
fn bad_scenes_are_rejected_before_any_simulation() {
    let d = tmp("bad");
    let good = scene(
        &d,
        "good",
        150.0,
        &["cohesion", "repulsion", "failure", "projectile"],
        "",
    );
    let text = std::fs::read_to_string(&good).unwrap();
    let card3d = d.join("card3d.json");
    let c = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("fits/sic.json"))
        .unwrap()
        .replace("\"dim\": 2", "\"dim\": 3");
    std::fs::write(&card3d, c).unwrap();
    for (label, edit, needle) in [
        (
            "missing card",
            text.replace("fits/sic.json", "fits/nosuch.json"),
            "target.card",
        ),
        (
            "3D card in a 2D scene",
            {
                let card = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits/sic.json");
                text.replace(&card.display().to_string(), &card3d.display().to_string())
            },
            "target.card",
        ),
        (
            "unknown effect",
            text.replace("\"failure\"", "\"gravity\""),
            "unknown effect",
        ),
        (
            "overlapping bodies",
            text.replace("[-0.00105, 0.005]", "[0.002, 0.005]"),
            "overlaps",
        ),
        (
            "unknown field",
            text.replace("\"dim\": 2", "\"dim\": 2, \"colour\": 1"),
            "unknown field",
        ),
        (
            "projectile without the effect",
            text.replace(", \"projectile\"]", "]"),
            "projectile",
        ),
    ] {
        let p = d.join("bad.json");
        std::fs::write(&p, &edit).unwrap();
        let e = Scene::read(&p).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("bad.json") && e.contains(needle), "{label}: {e}");
        assert!(run(&p, &d.join("never")).is_err());
        assert!(
            !d.join("never").join("summary.json").exists(),
            "{label}: ran anyway"
        );
    }
}

#[test]
fn bundled_scenes_parse_and_refer_to_bundled_cards() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    for name in ["eoi-sic", "eoi-al2o3", "eoi-alon", "eoi-sic-elastic"] {
        let (s, card, _) = Scene::read(&dir.join(format!("scenes/{name}.json"))).unwrap();
        assert_eq!(s.name, name);
        assert_eq!(card.dim, 2);
        assert_eq!(s.target.n, 100_000);
        assert_eq!(s.has("failure"), name != "eoi-sic-elastic");
    }
}

#[test]
fn the_sweep_breaks_more_bonds_at_higher_speed() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scenes = [
        root.join("scenes/eoi-sic.json"),
        root.join("scenes/eoi-al2o3.json"),
    ];
    let pts = impact::sweep(&scenes, &[100.0, 400.0], &[3000], 3e-6, None, false).unwrap();
    assert_eq!(pts.len(), 4);
    for pair in pts.chunks(2) {
        assert_eq!(pair[0].scene, pair[1].scene);
        assert!(
            pair[1].broken_fraction > pair[0].broken_fraction,
            "{}: {} at 100 m/s, {} at 400 m/s",
            pair[0].scene,
            pair[0].broken_fraction,
            pair[1].broken_fraction
        );
    }
}

#[test]
fn skipping_what_is_at_rest_changes_nothing_but_the_work() {
    // The same impact with and without sleeping chunks: the same damage, the same
    // projectile speed and energies to 1e-8, and fewer chunks computed while the wave
    // has not crossed the tile.
    let d = tmp("skip");
    let card = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits/sic.json");
    let mut sums = Vec::new();
    for skip in [false, true] {
        let p = d.join(format!("s{skip}.json"));
        std::fs::write(
            &p,
            format!(
                r#"{{ "schema": "dem-fit/scene/1", "name": "skip", "dim": 2,
  "target": {{ "card": "{}", "size_m": [0.1, 0.05], "n": 12000 }},
  "projectile": {{ "kind": "rigid", "size_m": [0.01, 0.01], "center_m": [-0.005, 0.025],
                  "velocity_m_s": [300.0, 0.0], "density_kg_m3": 7850.0 }},
  "duration_s": 2e-6, "skip_at_rest": {skip},
  "effects": ["cohesion", "repulsion", "failure", "projectile"],
  "outputs": {{ "record_every_s": 1e-6 }} }}"#,
                card.display()
            ),
        )
        .unwrap();
        sums.push(run(&p, &d.join(format!("o{skip}"))).unwrap());
    }
    let (full, skip) = (&sums[0], &sums[1]);
    assert_eq!(full.awake_fraction, 1.0);
    assert!(skip.awake_fraction < 0.8, "awake {}", skip.awake_fraction);
    assert_eq!(full.broken_fraction, skip.broken_fraction);
    let rel = |a: f64, b: f64| (a - b).abs() / a.abs().max(1e-300);
    assert!(rel(full.energy_end.kinetic, skip.energy_end.kinetic) < 1e-8);
    let (va, vb) = (
        full.projectile_velocity_m_s.as_ref().unwrap()[0],
        skip.projectile_velocity_m_s.as_ref().unwrap()[0],
    );
    assert!(rel(va, vb) < 1e-8, "{va} vs {vb}");
    assert!(skip.momentum_rel_error < 1e-9);
}
