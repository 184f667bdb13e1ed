//! The checkpoint reader of `dem-fit impact --resume`: never a panic; a refusal names
//! checkpoint.bin. (Inputs rarely pass the checksum; the stable fuzzer in
//! tests/fuzz_inputs.rs also reseals mutants so that the decoder is reached.)
#![no_main]
use libfuzzer_sys::fuzz_target;
mod common;

fuzz_target!(|data: &[u8]| {
    let p = common::file("checkpoint.bin", data);
    let dir = p.parent().unwrap();
    if let Err(e) = dem_fit::impact::checkpoint::inspect(dir) {
        assert!(common::names(&e, "checkpoint.bin"), "{e}");
    }
});
