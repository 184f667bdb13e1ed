//! `materials/*.json`: never a panic; a rejection names the file; an accepted file has
//! finite, positive values inside their ranges.
#![no_main]
use libfuzzer_sys::fuzz_target;
mod common;

fuzz_target!(|data: &[u8]| {
    let p = common::file("fuzzed-material.json", data);
    match dem_fit::material::MaterialTargets::read(&p) {
        Err(e) => assert!(common::names(&e, "fuzzed-material.json"), "{e}"),
        Ok(m) => {
            let q = &m.properties;
            for v in [&q.youngs_modulus, &q.tensile_strength, &q.compressive_strength, &q.density] {
                assert!(v.value.is_finite() && v.value > 0.0, "{v:?}");
                assert!(v.range[0] <= v.value && v.value <= v.range[1], "{v:?}");
            }
        }
    }
});
