//! Impact scenes (a scene's `fits/…` card is the repository's, found by walking up from
//! the scene's folder): never a panic; a rejection names the
//! file; an accepted scene has a positive duration, N ≥ 10 and vectors of its dimension.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // Inside the repository, so that the scene's `fits/…` card is found.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/fuzz-tmp");
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(format!("fuzzed-scene-{}.json", std::process::id()));
    std::fs::write(&p, data).unwrap();
    match dem_fit::impact::scene::Scene::read(&p) {
        Err(e) => assert!(e.to_string().contains("fuzzed-scene-"), "{e}"),
        Ok((s, card, _)) => {
            assert!(s.duration_s.is_finite() && s.duration_s > 0.0);
            assert!(s.target.n >= 10 && s.target.size_m.len() == s.dim);
            assert!(s.target.size_m.iter().all(|x| x.is_finite() && *x > 0.0));
            assert_eq!(card.dim, s.dim);
            if let Some(pr) = &s.projectile {
                assert_eq!(pr.velocity_m_s.len(), s.dim);
                assert!(pr.velocity_m_s.iter().all(|v| v.is_finite()));
            }
        }
    }
});
