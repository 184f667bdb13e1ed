//! The identity of builds and inputs, at the bottom of the layers (no imports from the
//! crate): the build id that checkpoints, fit logs and summaries carry, the one stable
//! hash they and the packing cache use, and how a process was started.
//!
//! `build.rs` computes the source hash with the same FNV-1a; a build script cannot use
//! the crate it builds, so it keeps its own copy of these five lines.

/// The build: the crate version and a hash of the sources and `Cargo.lock` (set by
/// `build.rs`), `version+hash`.
pub const BUILD_ID: &str = concat!(env!("CARGO_PKG_VERSION"), "+", env!("DEM_FIT_SOURCE_HASH"));

/// FNV-1a's offset basis: the start of a hash.
pub const FNV_START: u64 = 0xcbf2_9ce4_8422_2325;

/// FNV-1a, 64 bits, of `bytes` continuing from `h` ([`FNV_START`] for a new hash): a hash
/// that does not change between builds or platforms.
pub fn fnv1a(bytes: &[u8], mut h: u64) -> u64 {
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// FNV-1a of `bytes` from [`FNV_START`].
pub fn hash(bytes: &[u8]) -> u64 {
    fnv1a(bytes, FNV_START)
}

/// The command line and the parallelism of the process that wrote a result: the part of
/// a summary's provenance that differs between a run and its resume, or between thread
/// and rank counts, where the results are the same.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Invocation {
    /// The process's arguments, the program's path first.
    pub command_line: Vec<String>,
    /// Worker threads of the thread pool (per rank).
    pub threads: usize,
    /// MPI ranks (1 without mpirun).
    pub ranks: usize,
}

impl Invocation {
    /// This process's, on `ranks` ranks.
    pub fn here(ranks: usize) -> Self {
        Invocation {
            command_line: std::env::args().collect(),
            threads: rayon::current_num_threads(),
            ranks,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_has_its_reference_values() {
        assert_eq!(hash(b""), 0xcbf29ce484222325);
        assert_eq!(hash(b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a(b"a", hash(b"")), hash(b"a"));
    }
}
