//! The 2D FIRE passes with one particle per SSE2 register (part of every x86-64 CPU):
//! the same IEEE operations per component, in the same order, as the vector forms, so
//! the results are identical bit for bit; the sums over particles are added in particle
//! order as there (two sums side by side in the two lanes).

use std::arch::x86_64::*;

/// [`crate::engine::fire::fire_chunk_stats`] for D = 2 on flat component slices, one
/// particle per SSE2 register: the same operations, in the same order, bit for bit.
#[inline]
pub(crate) fn chunk_stats(f: &[f64], v: &[f64], im: &[f64]) -> [f64; 2] {
    let n = im.len();
    assert!(f.len() == 2 * n && v.len() == 2 * n);
    let mut power = 0.0;
    let mut f2max: f64 = 0.0;
    // SAFETY: SSE2 is always enabled on x86-64; every load is at 2i < 2n.
    unsafe {
        for (i, &m) in im.iter().enumerate() {
            if m > 0.0 {
                let fi = _mm_loadu_pd(f.as_ptr().add(2 * i));
                let vi = _mm_loadu_pd(v.as_ptr().add(2 * i));
                let fv = _mm_mul_pd(fi, vi);
                let ff = _mm_mul_pd(fi, fi);
                // [fx·vx + fy·vy, fx² + fy²]
                let s = _mm_add_pd(_mm_unpacklo_pd(fv, ff), _mm_unpackhi_pd(fv, ff));
                power += _mm_cvtsd_f64(s);
                f2max = f2max.max(_mm_cvtsd_f64(_mm_unpackhi_pd(s, s)));
            }
        }
    }
    [power, f2max.sqrt()]
}

/// [`super::kick_chunk`] for D = 2 on flat component slices (x₀, y₀, x₁, …).
#[inline]
pub(crate) fn kick(
    x: &mut [f64],
    v: &mut [f64],
    f: &[f64],
    im: &[f64],
    dt: f64,
    uphill: bool,
) -> [f64; 2] {
    let n = im.len();
    assert!(x.len() == 2 * n && v.len() == 2 * n && f.len() == 2 * n);
    // SAFETY: SSE2 is always enabled on x86-64; every load and store is at 2i < 2n
    // (asserted lengths), unaligned accesses.
    unsafe {
        let half = _mm_set1_pd(0.5 * dt);
        let zero = _mm_setzero_pd();
        let mut acc = zero;
        for (i, &m) in im.iter().enumerate() {
            let p = 2 * i;
            let mut vi = _mm_loadu_pd(v.as_ptr().add(p));
            let fi = _mm_loadu_pd(f.as_ptr().add(p));
            if uphill {
                let xi = _mm_loadu_pd(x.as_ptr().add(p));
                _mm_storeu_pd(x.as_mut_ptr().add(p), _mm_sub_pd(xi, _mm_mul_pd(vi, half)));
                vi = zero;
            }
            vi = _mm_add_pd(vi, _mm_mul_pd(fi, _mm_set1_pd(dt * m)));
            _mm_storeu_pd(v.as_mut_ptr().add(p), vi);
            let vv = _mm_mul_pd(vi, vi);
            let ff = _mm_mul_pd(fi, fi);
            // [vx² + vy², fx² + fy²], added only for a mobile particle (+0 otherwise,
            // which leaves the non-negative sums unchanged).
            let s = _mm_add_pd(_mm_unpacklo_pd(vv, ff), _mm_unpackhi_pd(vv, ff));
            let mobile = _mm_cmpgt_pd(_mm_set1_pd(m), zero);
            acc = _mm_add_pd(acc, _mm_and_pd(s, mobile));
        }
        let mut out = [0.0; 2];
        _mm_storeu_pd(out.as_mut_ptr(), acc);
        out
    }
}

/// [`super::move_chunk`] for D = 2 on flat component slices.
#[inline]
#[allow(clippy::too_many_arguments)]
pub(crate) fn move_capped(
    x: &mut [f64],
    v: &mut [f64],
    f: &[f64],
    im: &[f64],
    dt: f64,
    alpha: f64,
    mix: f64,
    cap2: f64,
) {
    let n = im.len();
    assert!(x.len() == 2 * n && v.len() == 2 * n && f.len() == 2 * n);
    // SAFETY: as in `kick`.
    unsafe {
        let keep = _mm_set1_pd(1.0 - alpha);
        let mixv = _mm_set1_pd(mix);
        let dtv = _mm_set1_pd(dt);
        for (i, &m) in im.iter().enumerate() {
            if m == 0.0 {
                continue;
            }
            let p = 2 * i;
            let vi = _mm_loadu_pd(v.as_ptr().add(p));
            let fi = _mm_loadu_pd(f.as_ptr().add(p));
            let vi = _mm_add_pd(_mm_mul_pd(vi, keep), _mm_mul_pd(fi, mixv));
            _mm_storeu_pd(v.as_mut_ptr().add(p), vi);
            let mut dx = _mm_mul_pd(vi, dtv);
            let d2 = _mm_mul_pd(dx, dx);
            let l2 = _mm_cvtsd_f64(d2) + _mm_cvtsd_f64(_mm_unpackhi_pd(d2, d2));
            if l2 > cap2 {
                dx = _mm_mul_pd(dx, _mm_set1_pd((cap2 / l2).sqrt()));
            }
            let xi = _mm_loadu_pd(x.as_ptr().add(p));
            _mm_storeu_pd(x.as_mut_ptr().add(p), _mm_add_pd(xi, dx));
        }
    }
}
