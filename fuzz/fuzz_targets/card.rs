//! Material cards: never a panic; a rejection names the file; an accepted card is of
//! dimension 2 or 3 with α, β, ρ, Θ in range, 0 < γ < 1, and a readable protocol and model.
#![no_main]
use dem_fit::error::limits::{DENSITY_KG_M3, STRESS_PA, THETA, within};
use libfuzzer_sys::fuzz_target;
mod common;

fuzz_target!(|data: &[u8]| {
    let p = common::file("fuzzed-card.json", data);
    match dem_fit::card::MaterialCard::read(&p) {
        Err(e) => assert!(common::names(&e, "fuzzed-card.json"), "{e}"),
        Ok(c) => {
            assert!(c.dim == 2 || c.dim == 3);
            assert!(within(c.alpha_pa, STRESS_PA) && within(c.beta_pa, STRESS_PA));
            assert!(within(c.density_kg_m3, DENSITY_KG_M3) && within(c.packing.theta, THETA));
            assert!(c.gamma > 0.0 && c.gamma < 1.0);
            assert!(c.protocol().is_ok() && c.model_options().is_ok());
        }
    }
});
