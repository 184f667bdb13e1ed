//! Memory: what a run of N particles needs, what the machine has, and the check that
//! refuses a run that would not fit before anything large is allocated.
//!
//! The estimate is per particle plus per bond, set on the peak resident sizes of impact
//! runs, the heaviest use (docs/performance.md, "Memory"): a bond costs its per-bond
//! arrays, two CSR entries, the kernel's per-bond forces and, while a run is assembled,
//! the pair list it is built from; a particle its state, the contact list and the
//! packing it came from. Before a packing exists its bonds are estimated from Θ: a pair
//! bonds when its centres are closer than 2R0, so a packing of fraction Θ = N·v(R0)/V
//! has about 2^D·Θ bonded neighbours per particle (the ideal-gas count), and at small Θ
//! a relaxed packing keeps the coordination of its near-crystal, z ≈ 5.4 in 2D and
//! 10.8 in 3D. Measured bonds per particle were 0.88-1.0 times this estimate.

use crate::error::{DemError, Result};

/// Peak resident bytes per particle, without its bonds (2D, 3D): with
/// [`BYTES_PER_BOND`], the measured peaks of the bundled impact scenes at N ≈ 10⁵
/// (1258 and 1178 bytes per particle at 5.44 and 4.74 bonds per particle); the
/// benchmark's stepping alone needs 55-75 % of it.
pub const BYTES_PER_PARTICLE: [f64; 2] = [440.0, 500.0];

/// Peak resident bytes per bond (2D, 3D); see [`BYTES_PER_PARTICLE`].
pub const BYTES_PER_BOND: [f64; 2] = [150.0, 145.0];

/// Bonds per particle of a relaxed packing at small Θ (2D, 3D): z/2 of its
/// near-crystal.
pub const MIN_BONDS_PER_PARTICLE: [f64; 2] = [2.7, 5.4];

/// Margin on the estimate for the check: allocator slack, vectors that grow by
/// doubling, a projectile's particles.
pub const MARGIN: f64 = 1.25;

/// The environment variable that sets the memory a run may use (bytes; also with a
/// suffix `K`, `M`, `G`), below what the machine has: a shared machine's share.
pub const LIMIT_VAR: &str = "DEM_FIT_MEMORY_LIMIT";

fn dim_index(dim: usize) -> usize {
    usize::from(dim == 3)
}

/// Expected bonds per particle of a packing of fraction Θ in `dim` dimensions:
/// 2^(D−1)·Θ, at least [`MIN_BONDS_PER_PARTICLE`] (see the module's doc).
pub fn bonds_per_particle(dim: usize, theta: f64) -> f64 {
    ((1u32 << (dim.clamp(2, 3) - 1)) as f64 * theta).max(MIN_BONDS_PER_PARTICLE[dim_index(dim)])
}

/// Estimated peak memory (bytes) of one system of `n` particles with `bonds` bonds.
pub fn estimate_bytes(dim: usize, n: usize, bonds: f64) -> f64 {
    let k = dim_index(dim);
    n as f64 * BYTES_PER_PARTICLE[k] + bonds * BYTES_PER_BOND[k]
}

/// The process's peak resident size so far (bytes; `VmHWM` of /proc/self/status), where
/// the system reports it.
pub fn peak_rss_bytes() -> Option<u64> {
    status_kib("VmHWM:").map(|k| k * 1024)
}

fn status_kib(key: &str) -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    kib_field(&s, key)
}

fn kib_field(text: &str, key: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with(key))?;
    line[key.len()..].split_whitespace().next()?.parse().ok()
}

/// Parses a byte count with an optional suffix K, M, G or T (powers of 1024).
pub fn parse_bytes(s: &str) -> Option<f64> {
    let s = s.trim();
    let (num, mult) = match s.chars().last()?.to_ascii_uppercase() {
        'K' => (&s[..s.len() - 1], 1024f64),
        'M' => (&s[..s.len() - 1], 1024f64.powi(2)),
        'G' => (&s[..s.len() - 1], 1024f64.powi(3)),
        'T' => (&s[..s.len() - 1], 1024f64.powi(4)),
        _ => (s, 1.0),
    };
    let v: f64 = num.trim().parse().ok()?;
    (v.is_finite() && v > 0.0).then_some(v * mult)
}

/// The memory a run may use (bytes) and where that figure comes from: the
/// [`LIMIT_VAR`] setting, else the smaller of the available memory (`MemAvailable` of
/// /proc/meminfo) and the room left under the process's cgroup limit. None where
/// neither can be read. A [`LIMIT_VAR`] that does not parse is an error.
pub fn available_bytes() -> Result<Option<(f64, String)>> {
    if let Ok(v) = std::env::var(LIMIT_VAR) {
        return match parse_bytes(&v) {
            Some(b) => Ok(Some((b, format!("{LIMIT_VAR}={v}")))),
            None => Err(DemError::invalid(
                LIMIT_VAR,
                format!("{v:?}"),
                "a positive byte count, optionally with a suffix K, M, G or T (powers of 1024)",
            )),
        };
    }
    let mut best: Option<(f64, String)> = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| kib_field(&s, "MemAvailable:"))
        .map(|k| {
            (
                (k * 1024) as f64,
                "MemAvailable in /proc/meminfo".to_string(),
            )
        });
    let cg = |f: &str| {
        std::fs::read_to_string(format!("/sys/fs/cgroup/{f}"))
            .ok()
            .and_then(|s| s.trim().parse::<f64>().ok())
    };
    if let (Some(max), Some(cur)) = (cg("memory.max"), cg("memory.current")) {
        let room = (max - cur).max(0.0);
        if best.as_ref().is_none_or(|b| room < b.0) {
            best = Some((room, "the cgroup's memory.max".to_string()));
        }
    }
    Ok(best)
}

/// Refuses, before allocating, a run of `systems` systems of `n` particles at packing
/// fraction `theta` whose estimated memory exceeds what the machine has (or
/// [`LIMIT_VAR`]); `what` names the run and `option` the setting that sets N.
pub fn check(
    what: &str,
    option: &str,
    dim: usize,
    n: usize,
    theta: f64,
    systems: usize,
) -> Result<()> {
    let bonds = n as f64 * bonds_per_particle(dim, theta);
    let need = systems.max(1) as f64 * estimate_bytes(dim, n, bonds) * MARGIN;
    let Some((have, source)) = available_bytes()? else {
        return Ok(());
    };
    if need > have {
        let gib = |b: f64| b / 1024f64.powi(3);
        let k = dim_index(dim);
        return Err(DemError::invalid(
            option,
            n,
            format!(
                "a run that fits in memory: {what} at N = {n} ({dim}D, Θ = {theta}{}) needs about {:.2} GiB (with a margin of {MARGIN}: {:.0} bytes per particle and {:.0} per bond, about {:.1} bonds per particle), and {:.2} GiB are available ({source}); lower N, or set {LIMIT_VAR} if more may be used",
                if systems > 1 {
                    format!(", {systems} systems at once")
                } else {
                    String::new()
                },
                gib(need),
                BYTES_PER_PARTICLE[k],
                BYTES_PER_BOND[k],
                bonds_per_particle(dim, theta),
                gib(have)
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_counts_parse_with_their_suffixes() {
        assert_eq!(parse_bytes("1024"), Some(1024.0));
        assert_eq!(parse_bytes("2K"), Some(2048.0));
        assert_eq!(parse_bytes(" 1.5g "), Some(1.5 * 1024f64.powi(3)));
        assert_eq!(parse_bytes("0"), None);
        assert_eq!(parse_bytes("lots"), None);
        assert_eq!(parse_bytes("-3M"), None);
        assert_eq!(kib_field("VmHWM:\t  5120 kB\n", "VmHWM:"), Some(5120));
    }

    #[test]
    fn the_estimate_grows_with_n_and_theta() {
        let a = estimate_bytes(2, 1000, 1000.0 * bonds_per_particle(2, 1.0));
        let b = estimate_bytes(2, 1000, 1000.0 * bonds_per_particle(2, 3.0));
        assert!(b > a && a > 1000.0 * BYTES_PER_PARTICLE[0]);
        assert_eq!(bonds_per_particle(3, 1.5), 6.0);
        assert_eq!(bonds_per_particle(2, 0.9), 2.7);
    }
}
