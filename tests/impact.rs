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
    scene_with(dir, name, speed, effects, extra, "fits/paper/sic.json")
}

/// [`scene`] with the tile's card at `card` (relative to the repository).
fn scene_with(
    dir: &Path,
    name: &str,
    speed: f64,
    effects: &[&str],
    extra: &str,
    card: &str,
) -> PathBuf {
    let card = Path::new(env!("CARGO_MANIFEST_DIR")).join(card);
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
    run_n(path, out, None)
}

/// [`run`] with an `--n` override.
fn run_n(
    path: &Path,
    out: &Path,
    n: Option<usize>,
) -> dem_fit::error::Result<impact::ImpactSummary> {
    impact::run(&ImpactOptions {
        scene: path.to_path_buf(),
        out: out.to_path_buf(),
        n,
        progress: false,
        cache: None,
        stop: dem_fit::stop::StopFlag::new(),
        checkpoint_every_s: None,
    })
}

/// The hard-case invariants: momentum conserved to 1e-9 relative, the ledger (kinetic +
/// potential + dissipated) balanced within 1 %, and no particle passed through another
/// (no pair closer than 0.5 R0).
fn assert_balanced(s: &impact::ImpactSummary, what: &str) {
    assert!(
        s.momentum_rel_error < 1e-9,
        "{what}: momentum {}",
        s.momentum_rel_error
    );
    assert!(
        s.energy_balance_rel_error < 0.01,
        "{what}: energy balance {}",
        s.energy_balance_rel_error
    );
    assert!(
        s.min_pair_distance_r0 > 0.5,
        "{what}: pair at {} R0",
        s.min_pair_distance_r0
    );
}

#[test]
fn hypervelocity_impacts_stay_finite_and_balanced() {
    let d = tmp("hv");
    // The paper's SiC card at 6.7 and 10 km/s, and the model options at 10 km/s: the SiC
    // trial card (repulsion onset λ = 0.97 below d0, brittle tension, angle springs).
    for (k, (card, speed)) in [
        ("fits/paper/sic.json", 6700.0),
        ("fits/paper/sic.json", 10_000.0),
        ("docs/options/sic-trial-card.json", 10_000.0),
    ]
    .into_iter()
    .enumerate()
    {
        let what = format!("{card} at {speed} m/s");
        let name = format!("hv{k}");
        let p = scene_with(
            &d,
            &name,
            speed,
            &["cohesion", "repulsion", "failure", "projectile"],
            "",
            card,
        );
        let s = run(&p, &d.join(format!("out-{name}"))).unwrap();
        eprintln!(
            "{what}: broken {:.3}, energy balance {:.2e}, closest pair {:.3} R0",
            s.broken_fraction, s.energy_balance_rel_error, s.min_pair_distance_r0
        );
        assert!(
            s.broken_fraction > 0.01,
            "{what} broke only {}",
            s.broken_fraction
        );
        assert_balanced(&s, &what);
        let v = s.projectile_velocity_m_s.unwrap();
        assert!(
            v.iter().all(|c| c.is_finite()) && v[0] < speed,
            "{what}: {v:?}"
        );
        assert_eq!(s.target_inside_projectile, 0, "{what}");
        assert!(s.energy_end.dissipated > 0.0, "{what}");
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
    // The states the run recorded stay within velocity Verlet's stability limit, near the
    // bound at rest (dt·ω_max = 0.12·2π): the paper card's compressed bonds are in the
    // repulsion at once.
    assert!(
        s.dt_omega_max > 0.5 && s.dt_omega_max < 2.0,
        "dt·ω_max {}",
        s.dt_omega_max
    );
    // The projectile has hit and slowed down.
    assert!(s.projectile_velocity_m_s.unwrap()[0] < 1000.0);
    use dem_fit::impact::scene::Effect;
    assert_eq!(
        s.active_effects,
        [Effect::Cohesion, Effect::Repulsion, Effect::Projectile]
    );
}

/// summary.json says how the run was made: the build, the identity of the inputs (the one
/// a checkpoint checks), the card's parameters as read, and the scene as read. The echoed
/// scene is a scene file: run again, it gives the same run bit for bit.
#[test]
fn the_summary_says_how_the_run_was_made_and_its_scene_runs_again() {
    let d = tmp("provenance");
    let p = scene(
        &d,
        "provenance",
        3000.0,
        &["cohesion", "repulsion", "failure", "projectile"],
        "",
    );
    let s = run(&p, &d.join("out")).unwrap();
    assert!(s.broken_fraction > 0.0, "the tile broke nothing");
    let (sc, card, _) = Scene::read(&p).unwrap();
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("out/summary.json")).unwrap())
            .unwrap();
    let pv = &written["provenance"];
    assert_eq!(pv["build"], dem_fit::provenance::BUILD_ID);
    assert!(dem_fit::provenance::BUILD_ID.starts_with(env!("CARGO_PKG_VERSION")));
    assert_eq!(
        pv["run_id"],
        format!("{:016x}", impact::checkpoint::run_id(&sc, &card, None))
    );
    assert!(pv["n_override"].is_null());
    let inv = &pv["invocation"];
    assert_eq!(
        inv["threads"].as_u64(),
        Some(rayon::current_num_threads() as u64)
    );
    assert_eq!(inv["ranks"], 1);
    assert_eq!(
        inv["command_line"][0].as_str(),
        std::env::args().next().as_deref()
    );
    // The card's parameters, to the last bit.
    assert_eq!(pv["card"]["material"], card.material.as_str());
    assert_eq!(pv["card"]["alpha_pa"].as_f64(), Some(card.alpha_pa));
    assert_eq!(pv["card"]["beta_pa"].as_f64(), Some(card.beta_pa));
    assert_eq!(pv["card"]["gamma"].as_f64(), Some(card.gamma));
    assert_eq!(
        pv["card"]["density_kg_m3"].as_f64(),
        Some(card.density_kg_m3)
    );
    assert_eq!(
        pv["card"]["packing"]["theta"].as_f64(),
        Some(card.packing.theta)
    );
    // The scene as read: the same scene, and run from the echo, the same run.
    let echoed: Scene = serde_json::from_value(pv["scene"].clone()).unwrap();
    assert_eq!(echoed, sc);
    let again = d.join("again.json");
    std::fs::write(&again, serde_json::to_string_pretty(&pv["scene"]).unwrap()).unwrap();
    let s2 = run(&again, &d.join("out2")).unwrap();
    assert_eq!(s2.steps, s.steps);
    assert_eq!(s2.broken_fraction, s.broken_fraction);
    assert_eq!(s2.energy_end.kinetic, s.energy_end.kinetic);
    assert_eq!(s2.energy_end.dissipated, s.energy_end.dissipated);
    assert_eq!(s2.provenance.run_id, s.provenance.run_id);
    // An --n override is recorded, and changes the identity.
    let s3 = run_n(&p, &d.join("out3"), Some(300)).unwrap();
    assert_eq!(s3.provenance.n_override, Some(300));
    assert_eq!(s3.n_target, 300);
    assert_ne!(s3.provenance.run_id, s.provenance.run_id);
}

#[test]
fn only_requested_outputs_are_written() {
    let d = tmp("outputs");
    let card = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits/paper/sic.json");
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
    let c =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("fits/paper/sic.json"))
            .unwrap()
            .replace("\"dim\": 2", "\"dim\": 3");
    std::fs::write(&card3d, c).unwrap();
    for (label, edit, needle) in [
        (
            "missing card",
            text.replace("fits/paper/sic.json", "fits/nosuch.json"),
            "target.card",
        ),
        (
            "3D card in a 2D scene",
            {
                let card = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits/paper/sic.json");
                text.replace(&card.display().to_string(), &card3d.display().to_string())
            },
            "target.card",
        ),
        (
            "unknown effect",
            text.replace("\"failure\"", "\"gravity\""),
            "effects[2]: unknown variant `gravity`, expected one of `cohesion`, `repulsion`",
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
    // scenes/: the tiles with the default (extended) ceramic cards of fits/.
    for m in ["sic", "al2o3", "alon"] {
        let (s, card, _) = Scene::read(&dir.join(format!("scenes/eoi-{m}.json"))).unwrap();
        assert_eq!(s.name, format!("eoi-{m}"));
        assert_eq!(s.target.card, Path::new(&format!("fits/{m}.json")));
        assert_eq!(card.dim, 2);
        assert_eq!(s.target.n, 100_000);
        assert!(s.has(dem_fit::impact::scene::Effect::Failure));
        let o = card.model_options().unwrap();
        assert!(!o.is_paper() && o.tensile_strain().is_some(), "{m}");
        assert!(o.angle_stiffness > 0.0 && o.repulsion_onset < 1.0, "{m}");
    }
    // scenes/paper/: the same tiles with the paper's cards (fits/paper/), and the elastic
    // tile.
    for name in ["eoi-sic", "eoi-al2o3", "eoi-alon", "eoi-sic-elastic"] {
        let (s, card, _) = Scene::read(&dir.join(format!("scenes/paper/{name}.json"))).unwrap();
        assert_eq!(s.name, format!("{name}-paper"));
        assert_eq!(card.dim, 2);
        assert_eq!(s.target.n, 100_000);
        assert_eq!(
            s.has(dem_fit::impact::scene::Effect::Failure),
            name != "eoi-sic-elastic"
        );
        assert!(card.model_options().unwrap().is_paper(), "{name}");
        if name != "eoi-sic-elastic" {
            let (ext, _, _) = Scene::read(&dir.join(format!("scenes/{name}.json"))).unwrap();
            assert_eq!(ext.duration_s, s.duration_s);
            assert_eq!(ext.projectile, s.projectile);
        }
    }
    // The debris cloud with the 3D extended Al 6061 card: one modulus, brittle bonds, no
    // angle springs; the same sphere, plate and speed as the paper's scene.
    let (s, card, _) = Scene::read(&dir.join("scenes/extended/debris-al-6.7kms.json")).unwrap();
    let (paper, _, _) = Scene::read(&dir.join("scenes/debris-al-6.7kms.json")).unwrap();
    assert_eq!(s.name, "debris-al-6.7kms-extended");
    assert_eq!(card.dim, 3);
    assert_eq!(s.target.n, paper.target.n);
    assert_eq!(s.duration_s, paper.duration_s);
    let o = card.model_options().unwrap();
    assert!(o.tensile_strain().is_some() && o.angle_stiffness == 0.0);
    assert!(o.repulsion_onset < 1.0);
}

#[test]
fn the_sweep_breaks_more_bonds_at_higher_speed() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scenes = [
        root.join("scenes/paper/eoi-sic.json"),
        root.join("scenes/paper/eoi-al2o3.json"),
    ];
    // At N = 3000 the bidisperse cards break no bond at 100 m/s by 3 μs and some at
    // 1000 m/s (their bonds stretch or shorten by about 10 % before they fail).
    let pts = impact::sweep(&scenes, &[100.0, 1000.0], &[3000], 3e-6, None, false).unwrap();
    assert_eq!(pts.len(), 4);
    for pair in pts.chunks(2) {
        assert_eq!(pair[0].scene, pair[1].scene);
        assert!(
            pair[1].broken_fraction > pair[0].broken_fraction,
            "{}: {} at 100 m/s, {} at 1000 m/s",
            pair[0].scene,
            pair[0].broken_fraction,
            pair[1].broken_fraction
        );
    }
}

/// The same impact with and without sleeping chunks (card `card`, N = `n`, `duration_s`):
/// the same damage, the same projectile speed and energies to 1e-8, and fewer chunks
/// computed while the wave has not crossed the tile.
fn skipping_changes_nothing_but_the_work(
    card: &str,
    n: usize,
    duration_s: f64,
    wake: f64,
    tol: f64,
) {
    let d = tmp(&format!("skip-{}", card.replace('/', "-")));
    let card = Path::new(env!("CARGO_MANIFEST_DIR")).join(card);
    let mut sums = Vec::new();
    for skip in [false, true] {
        let p = d.join(format!("s{skip}.json"));
        std::fs::write(
            &p,
            format!(
                r#"{{ "schema": "dem-fit/scene/1", "name": "skip", "dim": 2,
  "target": {{ "card": "{}", "size_m": [0.1, 0.05], "n": {n} }},
  "projectile": {{ "kind": "rigid", "size_m": [0.01, 0.01], "center_m": [-0.005, 0.025],
                  "velocity_m_s": [300.0, 0.0], "density_kg_m3": 7850.0 }},
  "duration_s": {duration_s:e}, "skip_at_rest": {skip}, "wake_speed_fraction": {wake:e},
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
    let (ka, kb) = (full.energy_end.kinetic, skip.energy_end.kinetic);
    assert!(rel(ka, kb) <= tol, "kinetic {ka:e} vs {kb:e}");
    let (va, vb) = (
        full.projectile_velocity_m_s.as_ref().unwrap()[0],
        skip.projectile_velocity_m_s.as_ref().unwrap()[0],
    );
    assert!(rel(va, vb) <= tol, "{va} vs {vb}");
    assert!(skip.momentum_rel_error < 1e-9);
}

#[test]
fn skipping_what_is_at_rest_changes_nothing_but_the_work() {
    skipping_changes_nothing_but_the_work("fits/paper/sic.json", 12000, 2e-6, 1e-9, 1e-8);
}

/// With angle springs a chunk's force depends on particles two bonds away: sleeping
/// chunks wake two bonds ahead (exact to round-off: tests/engine.rs), and the impact is
/// the full computation's to 10⁻⁸ with the default threshold.
#[test]
fn skipping_with_angle_springs_changes_nothing_but_the_work() {
    skipping_changes_nothing_but_the_work("fits/sic.json", 6000, 1e-6, 1e-9, 1e-8);
}

/// The bundled debris-cloud scene at small N and a shorter time: sphere of bonded
/// particles on a plate at 6.7 km/s (3D).
fn debris_scene(dir: &Path, n: usize, duration: f64, edit: &dyn Fn(String) -> String) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("scenes/debris-al-6.7kms.json"))
        .unwrap()
        .replace(
            "\"fits/al6061.json\"",
            &format!("\"{}\"", root.join("fits/al6061.json").display()),
        )
        .replace("\"n\": 88000", &format!("\"n\": {n}"))
        .replace(
            "\"duration_s\": 4e-6",
            &format!("\"duration_s\": {duration:e}"),
        );
    let p = dir.join("debris.json");
    std::fs::write(&p, edit(text)).unwrap();
    p
}

#[test]
fn the_debris_cloud_stays_balanced_and_breaks_up() {
    let d = tmp("debris");
    let p = debris_scene(&d, 4000, 2e-6, &|t| t);
    let out = d.join("out");
    let s = run(&p, &out).unwrap();
    assert!(
        s.n_projectile > 100,
        "projectile particles {}",
        s.n_projectile
    );
    assert_balanced(&s, "debris");
    // The plate slows the sphere, and the sphere and plate break into many fragments.
    let vz = s.projectile_velocity_m_s.as_ref().unwrap()[2];
    assert!(vz > -6700.0 && vz < -3000.0, "impactor velocity {vz}");
    let frags = s.fragments.unwrap();
    assert!(frags > 50, "fragments {frags}");
    assert!(s.largest_fragment_mass_fraction.unwrap() < 0.95);
    // The fragments partition the particles: their masses add up to the total and their
    // momenta to the system's.
    let csv = std::fs::read_to_string(out.join("fragments.csv")).unwrap();
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), frags);
    let parts: f64 = rows.iter().map(|r| r[1]).sum();
    assert_eq!(parts as usize, s.n_target + s.n_projectile);
    let impactor: f64 = rows.iter().map(|r| r[3]).sum();
    assert_eq!(impactor as usize, s.n_projectile);
    let mass: f64 = rows.iter().map(|r| r[2]).sum();
    let pz: f64 = rows.iter().map(|r| r[2] * r[9]).sum();
    // Initial momentum: the sphere's mass times -6.7 km/s.
    let m_sphere = mass * s.n_projectile as f64 / (s.n_target + s.n_projectile) as f64;
    assert!(
        ((pz / (m_sphere * -6700.0)) - 1.0).abs() < 0.05,
        "fragment momentum {pz} vs {}",
        m_sphere * -6700.0
    );
    // The leading edge runs ahead of the plate at about the impact speed (the foremost
    // debris is the fastest; experiments find 0.9-1 × v).
    let le = s.leading_edge_velocity_m_s.unwrap();
    assert!(le > 0.6 * 6700.0 && le < 1.6 * 6700.0, "leading edge {le}");
    // VTK: one file per μs plus the start, each with every particle.
    let vtk: Vec<_> = std::fs::read_dir(out.join("vtk")).unwrap().collect();
    assert_eq!(vtk.len(), 3);
    let bytes = std::fs::read(out.join("vtk/particles_002.vtk")).unwrap();
    let head = String::from_utf8_lossy(&bytes[..200]).to_string();
    assert!(
        head.contains(&format!("POINTS {} float", s.n_target + s.n_projectile)),
        "{head}"
    );
    for f in [
        "snapshot-002-bodies.png",
        "fragments.svg",
        "leading_edge.csv",
        "damage.csv",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
}

#[test]
fn bad_projectiles_are_rejected() {
    let d = tmp("badproj");
    let other = d.join("other.json");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let c = std::fs::read_to_string(root.join("fits/al6061.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&c).unwrap();
    let alpha = v["alpha_pa"].as_f64().unwrap();
    let mut w = v.clone();
    w["alpha_pa"] = serde_json::json!(alpha * 2.0);
    std::fs::write(&other, serde_json::to_string_pretty(&w).unwrap()).unwrap();
    for (label, edit, needle) in [
        (
            "ball without a diameter",
            Box::new(|t: String| t.replace("\"diameter_m\": 0.00635,", ""))
                as Box<dyn Fn(String) -> String>,
            "projectile.diameter_m",
        ),
        (
            "unknown shape",
            Box::new(|t: String| t.replace("\"ball\"", "\"cone\"")),
            "projectile.shape",
        ),
        (
            "unknown kind",
            Box::new(|t: String| t.replace("\"particles\"", "\"fluid\"")),
            "projectile.kind",
        ),
        (
            "density on a particles projectile",
            Box::new(|t: String| t.replace("\"shape\"", "\"density_kg_m3\": 2700, \"shape\"")),
            "projectile.density_kg_m3",
        ),
        (
            "a card of another α",
            Box::new(move |t: String| {
                t.replace(
                    "\"shape\"",
                    &format!("\"card\": \"{}\", \"shape\"", other.display()),
                )
            }),
            "projectile.card",
        ),
        (
            "sphere inside the plate",
            Box::new(|t: String| t.replace("0.004875", "0.001")),
            "overlaps",
        ),
    ] {
        let p = debris_scene(&d, 1500, 1e-7, &*edit);
        let e = Scene::read(&p).map(|_| ()).unwrap_err().to_string();
        assert!(
            e.contains("debris.json") && e.contains(needle),
            "{label}: {e}"
        );
    }
    // The bundled scene itself is good and 3D.
    let (s, card, _) = Scene::read(&root.join("scenes/debris-al-6.7kms.json")).unwrap();
    assert_eq!((s.dim, card.dim), (3, 3));
    assert_eq!(
        s.projectile.unwrap().density_kg_m3,
        Some(card.density_kg_m3)
    );
}

#[test]
fn the_debris_cloud_is_the_same_for_one_and_two_threads() {
    let d = tmp("debris-threads");
    let p = debris_scene(&d, 4000, 6e-7, &|t| t);
    let mut outs = Vec::new();
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let out = d.join(format!("t{threads}"));
        let s = pool.install(|| run(&p, &out)).unwrap();
        outs.push((s, out));
    }
    let (a, b) = (&outs[0].0, &outs[1].0);
    assert!(a.broken_fraction > 0.0);
    assert_eq!(a.broken_fraction, b.broken_fraction);
    assert_eq!(a.energy_end.kinetic, b.energy_end.kinetic);
    assert_eq!(a.projectile_velocity_m_s, b.projectile_velocity_m_s);
    for f in [
        "fragments.csv",
        "leading_edge.csv",
        "damage.csv",
        "energy.csv",
    ] {
        let x = std::fs::read(outs[0].1.join(f)).unwrap();
        let y = std::fs::read(outs[1].1.join(f)).unwrap();
        assert!(x == y, "{f} differs between 1 and 2 threads");
    }
}

/// A time step far above the stability limit trips the numerical guard: the run stops
/// with an error naming the step, the particle and the time step, before any position is
/// non-finite, and its outputs so far are written with a summary flagged incomplete.
#[test]
fn a_too_large_time_step_stops_with_an_error_naming_step_particle_and_cause() {
    let d = tmp("guard");
    // The default step of this scene is about 16 ns (dt·ω_max = 0.75); 6× it is unstable
    // (4.7 > 2), while the projectile at 100 m/s moves only 0.05 R0 per step: the guard
    // sees the blow-up.
    let p = scene(
        &d,
        "big-dt",
        100.0,
        &["cohesion", "repulsion", "failure", "projectile"],
        r#", "dt_s": 1e-7"#,
    );
    let out = d.join("out");
    let e = run(&p, &out).unwrap_err().to_string();
    assert!(e.contains("numerical failure: step "), "{e}");
    assert!(e.contains("particle "), "{e}");
    assert!(e.contains("time step dt = 1.000e-7 s is too large"), "{e}");
    // Not at the first step: the projectile alone is within the guard.
    assert!(!e.contains("step 1 "), "{e}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["complete"], false, "{s}");
    assert!(
        s["stop_reason"].as_str().unwrap().contains("particle "),
        "{s}"
    );
    // The outputs so far: the damage history is complete CSV up to the stop, and every
    // energy and position in the summary is finite.
    let damage = std::fs::read_to_string(out.join("damage.csv")).unwrap();
    assert!(damage.lines().count() >= 2, "{damage}");
    assert!(
        s["energy_end"]["kinetic"].as_f64().unwrap().is_finite(),
        "{s}"
    );
    assert!(s["time_s"].as_f64().unwrap() < 2e-6, "{s}");
}

/// A stop request (what SIGINT sets in the binary) ends the run at the next step with
/// `DemError::Interrupted`; the outputs so far are written, flagged incomplete.
#[test]
fn a_stop_request_ends_the_run_with_complete_flagged_outputs() {
    let d = tmp("stop");
    let p = scene(
        &d,
        "stop",
        1000.0,
        &["cohesion", "repulsion", "failure", "projectile"],
        "",
    );
    let out = d.join("out");
    let stop = dem_fit::stop::StopFlag::new();
    stop.request();
    let e = impact::run(&ImpactOptions {
        scene: p,
        out: out.clone(),
        n: None,
        progress: false,
        cache: None,
        stop,
        checkpoint_every_s: None,
    })
    .unwrap_err();
    assert!(matches!(e, dem_fit::DemError::Interrupted(_)), "{e}");
    assert!(e.to_string().contains("at step 1 of "), "{e}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["complete"], false, "{s}");
    assert_eq!(s["time_s"], 0.0, "{s}");
    assert!(out.join("damage.csv").is_file());
    // A complete run says so.
    let s = run(
        &scene(&d, "full", 1000.0, &["cohesion"], ""),
        &d.join("full"),
    )
    .unwrap();
    assert!(s.complete && s.stop_reason.is_none());
}
