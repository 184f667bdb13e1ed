//! The force kernel's two stages on a chunk of particles, in SIMD lanes: stage 1, the
//! force on each bond's first particle (Eqs. 1-4); stage 2, each particle's gather of its
//! signed bond forces and its never-bonded contacts. One generic body per stage over
//! [`Lanes`], dispatched to four AVX2 lanes or two SSE2 (portable) ones.

use super::contacts::ContactList;
use super::network::BondNetwork;
use super::par::SharedMut;
use super::simd::{F2, Lanes};
use crate::dim::Vector;
use crate::model::PairKernel;

/// Whether the force kernel uses its four-lane AVX2 path (detected once per system; set
/// `DEM_FIT_SIMD=sse2` to force the two-lane path). The paths differ only in how lanes
/// are grouped in sums, so results agree to round-off; on one machine, results never
/// depend on the thread count.
pub fn simd_avx2_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::env::var("DEM_FIT_SIMD")
            .map(|v| v != "sse2")
            .unwrap_or(true)
            && std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Stage 1 for the bonds owned by the chunk of particles `r` (see [`bond_forces`]) with
/// the best kernel this CPU has (four AVX2 lanes or two portable ones).
///
/// # Safety
/// As [`bond_forces`]: no other thread may access the chunk's bonds in `bond_force`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn bond_forces_any<
    const D: usize,
    const COH: bool,
    const REP: bool,
    const FAIL: bool,
    const EN: bool,
>(
    avx2: bool,
    r: std::ops::Range<usize>,
    x: &[Vector<D>],
    net: &BondNetwork,
    k: &PairKernel,
    bond_force: (SharedMut<f64>, usize),
    n_fail: &mut [u32],
) -> ([f64; 2], u64) {
    let bonds = net.bond_start[r.start] as usize..net.bond_start[r.end] as usize;
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: AVX2 was detected on this CPU when the system was made.
        return unsafe {
            bond_forces_avx2::<D, COH, REP, FAIL, EN>(bonds, r.start, x, net, k, bond_force, n_fail)
        };
    }
    let _ = avx2;
    // SAFETY: as the caller promised.
    unsafe {
        bond_forces::<D, F2, COH, REP, FAIL, EN>(bonds, r.start, x, net, k, bond_force, n_fail)
    }
}

/// Stage 2 for one chunk with the best kernel this CPU has (AVX2 gathers or portable).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn gather_any<const D: usize, const REP: bool, const EN: bool>(
    avx2: bool,
    range: std::ops::Range<usize>,
    x: &[Vector<D>],
    net: &BondNetwork,
    con: &ContactList<D>,
    bond_force: (&[f64], usize),
    k: &PairKernel,
    fs: &mut [Vector<D>],
) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: AVX2 was detected on this CPU when the system was made.
        return unsafe { gather_avx2::<D, REP, EN>(range, x, net, con, bond_force, k, fs) };
    }
    let _ = avx2;
    gather_chunk::<D, F2, REP, EN>(range, x, net, con, bond_force, k, fs)
}

/// Stage 1 of the force evaluation for the bonds `bonds` (owned by the chunk of
/// particles starting at `first`): the force on each bond's first particle into
/// `bond_force`, `L::N` bonds per SIMD instruction. Eq. 2 on intact bonds, Eq. 1 on all
/// ever-bonded pairs. Counts the intact bonds that meet a failure criterion (Eqs. 3-4)
/// per first particle in `n_fail`, and returns them with, under `EN`, the spring and
/// repulsion energies of the bonds (J).
///
/// One square root and one division per bond. The repulsion reuses 1/d² and is cut off
/// at d ≥ d0 by clamping (d0/d)² to ≥ 1, which makes its force and energy exactly zero
/// there without a branch: about half the bonds of a vibrating solid are compressed, so
/// a branch would be mispredicted half of the time. Lanes past the end of the range are
/// dead (d0 = 0, no spring, unit distance): they contribute exactly nothing and are not
/// stored.
///
/// # Safety
/// `bond_force` must point to D arrays (of the given stride) of at least `bonds.end`
/// values each, and no other thread may access `bonds` of them during the call.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn bond_forces<
    const D: usize,
    L: Lanes,
    const COH: bool,
    const REP: bool,
    const FAIL: bool,
    const EN: bool,
>(
    bonds: std::ops::Range<usize>,
    first: usize,
    x: &[Vector<D>],
    net: &BondNetwork,
    k: &PairKernel,
    bond_force: (SharedMut<f64>, usize),
    n_fail: &mut [u32],
) -> ([f64; 2], u64) {
    let one = L::splat(1.0);
    let zero = L::splat(0.0);
    let k_spring = L::splat(k.k_spring);
    let k_rep = L::splat(k.k_rep);
    let gamma_sq = L::splat(k.gamma_sq);
    let onset_sq = L::splat(k.onset_sq);
    let mut e_s = L::splat(0.0);
    let mut e_r = L::splat(0.0);
    let mut flagged = 0u64;
    // Without failure checks the counts are not read (no bond is flagged: the break pass
    // returns at once), so they are not cleared either.
    if FAIL {
        n_fail.iter_mut().for_each(|c| *c = 0);
    }
    let arrays = (&net.bi[..], &net.bj[..], &net.bd0[..], &net.bspring[..]);
    let mut s = bonds.start;
    while s < bonds.end {
        let len = if bonds.end - s < L::N {
            bonds.end - s
        } else {
            L::N
        };
        let (dk, r2, d0, spring) = L::load_bonds::<D>(x, arrays, s, len);
        let inv_r = r2.inv_sqrt();
        let inv_r2 = inv_r.mul(inv_r);
        let d0sq = d0.mul(d0);
        let mut coef = L::splat(0.0);
        if COH {
            coef = k_spring.mul(one.sub(d0.mul(inv_r))).mul(spring);
            if EN {
                let dr = r2.mul(inv_r).sub(d0);
                e_s = e_s.add(dr.mul(dr).mul(spring));
            }
            if FAIL {
                // The padding extends BOND_PADDING (≥ L::N) past the last bond.
                let tension_sq = L::from_fn(|m| net.bcut2[s + m]);
                let m = r2.gt_mask(tension_sq) | r2.lt_mask(d0sq.mul(gamma_sq));
                if m != 0 {
                    for bit in 0..len {
                        if m & (1 << bit) != 0 && net.bspring[s + bit] != 0.0 {
                            n_fail[net.bi[s + bit] as usize - first] += 1;
                            flagged += 1;
                        }
                    }
                }
            }
        }
        if REP {
            // Eq. 1 from λ·d0 on (λ = 1: the paper's; d0² · 1 is d0² exactly).
            let q = d0sq.mul(onset_sq).mul(inv_r2).max(one);
            let q3 = q.mul(q).mul(q);
            coef = coef.add(k_rep.mul(q3.sub(q3.mul(q3))).mul(inv_r2));
            if EN {
                // (q³ − 1)², with q − 1 from the difference of the squares: q³² − 2q³ + 1
                // loses all its digits to cancellation for a pair just inside the onset
                // (2·10⁻¹⁶ absolute per pair), which swamps the energy changes that
                // Newton's line search compares.
                let t = d0sq.mul(onset_sq).sub(r2).mul(inv_r2).max(zero);
                let t3 = t.mul(q.mul(q).add(q).add(one));
                e_r = e_r.add(t3.mul(t3));
            }
        }
        for c in 0..D {
            // SAFETY: lanes s..s + len lie in this chunk's own bond range of axis c.
            unsafe {
                coef.mul(dk[c])
                    .store_partial(bond_force.0.get().add(c * bond_force.1 + s), len)
            };
        }
        s += L::N;
    }
    let e = if EN {
        [k.e_spring * e_s.sum(), k.e_rep * e_r.sum()]
    } else {
        [0.0, 0.0]
    };
    (e, flagged)
}

/// [`bond_forces`] with four-lane AVX2 blocks.
///
/// # Safety
/// The CPU must support AVX2 (see [`simd_avx2_available`]), and the conditions of
/// [`bond_forces`] hold.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn bond_forces_avx2<
    const D: usize,
    const COH: bool,
    const REP: bool,
    const FAIL: bool,
    const EN: bool,
>(
    bonds: std::ops::Range<usize>,
    first: usize,
    x: &[Vector<D>],
    net: &BondNetwork,
    k: &PairKernel,
    bond_force: (SharedMut<f64>, usize),
    n_fail: &mut [u32],
) -> ([f64; 2], u64) {
    unsafe {
        bond_forces::<D, super::simd::F4, COH, REP, FAIL, EN>(
            bonds, first, x, net, k, bond_force, n_fail,
        )
    }
}

/// Stage 2 of the force evaluation for a chunk of particles: each particle's signed bond
/// forces, `L::N` row entries per SIMD instruction, plus its never-bonded contacts
/// (Eq. 1 with d0 = 2R0). Writes the forces; returns the chunk's contact energy (J)
/// under `EN` (half per particle, as each contact is in both rows).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gather_chunk<const D: usize, L: Lanes, const REP: bool, const EN: bool>(
    range: std::ops::Range<usize>,
    x: &[Vector<D>],
    net: &BondNetwork,
    con: &ContactList<D>,
    bond_force: (&[f64], usize),
    k: &PairKernel,
    fs: &mut [Vector<D>],
) -> f64 {
    let rad = &net.radius[..];
    let mut e_r = 0.0;
    for (slot, i) in range.enumerate() {
        let row = net.row(i);
        let mut fi = if L::N >= 4 {
            let mut acc = [L::splat(0.0); D];
            let mut s = row.start;
            while s < row.end {
                let len = if row.end - s < L::N {
                    row.end - s
                } else {
                    L::N
                };
                let g = L::gather_row::<D>(bond_force, &net.code, s, len);
                for c in 0..D {
                    acc[c] = acc[c].add(g[c]);
                }
                s += L::N;
            }
            Vector::<D>::from_fn(|c, _| acc[c].sum())
        } else {
            // Without hardware gathers a plain loop is fastest.
            let mut fi = Vector::<D>::zeros();
            for &code in &net.code[row] {
                let b = (code >> 1) as usize;
                let f = Vector::<D>::from_fn(|c, _| bond_force.0[c * bond_force.1 + b]);
                if code & 1 == 0 {
                    fi += f;
                } else {
                    fi -= f;
                }
            }
            fi
        };
        if REP {
            let (xi, ri) = (x[i], rad[i]);
            for &j in &con.neighbours[con.row(i)] {
                let d = x[j as usize] - xi;
                let r2 = d.norm_squared();
                // Never-bonded pairs repel from R_i + R_j (2R0 for one radius, exactly).
                let c = ri + rad[j as usize];
                let cd0sq = c * c;
                if r2 < cd0sq {
                    fi += d * k.repulsion_coef(cd0sq, r2);
                    if EN {
                        e_r += 0.5 * k.repulsion_energy(cd0sq, r2);
                    }
                }
            }
        }
        fs[slot] = fi;
    }
    e_r
}

/// [`gather_chunk`] with four-lane AVX2 gathers.
///
/// # Safety
/// The CPU must support AVX2 (see [`simd_avx2_available`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn gather_avx2<const D: usize, const REP: bool, const EN: bool>(
    range: std::ops::Range<usize>,
    x: &[Vector<D>],
    net: &BondNetwork,
    con: &ContactList<D>,
    bond_force: (&[f64], usize),
    k: &PairKernel,
    fs: &mut [Vector<D>],
) -> f64 {
    gather_chunk::<D, super::simd::F4, REP, EN>(range, x, net, con, bond_force, k, fs)
}
