//! SIMD lanes for the force kernel, behind one trait ([`Lanes`]) so that the kernel is
//! written once: `F2`, two f64 lanes as packed SSE2 on x86-64 (part of every x86-64 CPU,
//! so no run-time detection is needed) or plain arrays elsewhere, and `F4`, four lanes
//! in an AVX register for the AVX2 path chosen at run time. Every operation is an IEEE
//! operation per lane, so the F2 variants give identical results.
//!
//! [`fire`] holds FIRE's 2D passes with one particle per SSE2 register.

#[cfg(target_arch = "x86_64")]
pub(crate) mod fire;

#[cfg(target_arch = "x86_64")]
mod imp {
    use std::arch::x86_64::*;

    /// Two f64 lanes.
    #[derive(Clone, Copy, Debug)]
    pub struct F2(__m128d);

    #[allow(unused_unsafe)]
    impl F2 {
        #[inline(always)]
        pub fn new(a: f64, b: f64) -> Self {
            F2(unsafe { _mm_set_pd(b, a) })
        }
        #[inline(always)]
        pub fn lanes(self) -> [f64; 2] {
            let mut out = [0.0; 2];
            unsafe { _mm_storeu_pd(out.as_mut_ptr(), self.0) };
            out
        }
    }

    // SAFETY (whole impl): SSE2 is always enabled on x86-64, and these intrinsics only
    // read and write their register arguments.
    #[allow(unused_unsafe)]
    impl super::Lanes for F2 {
        const N: usize = 2;
        #[inline(always)]
        fn from_fn(f: impl Fn(usize) -> f64) -> Self {
            Self::new(f(0), f(1))
        }
        #[inline(always)]
        fn store(self, out: &mut [f64]) {
            let l = self.lanes();
            out[0] = l[0];
            out[1] = l[1];
        }
        #[inline(always)]
        fn splat(a: f64) -> Self {
            F2(unsafe { _mm_set1_pd(a) })
        }
        #[inline(always)]
        fn add(self, o: Self) -> Self {
            F2(unsafe { _mm_add_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn sub(self, o: Self) -> Self {
            F2(unsafe { _mm_sub_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn mul(self, o: Self) -> Self {
            F2(unsafe { _mm_mul_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn div(self, o: Self) -> Self {
            F2(unsafe { _mm_div_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn sqrt(self) -> Self {
            F2(unsafe { _mm_sqrt_pd(self.0) })
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            F2(unsafe { _mm_max_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn gt_mask(self, o: Self) -> u32 {
            unsafe { _mm_movemask_pd(_mm_cmpgt_pd(self.0, o.0)) as u32 }
        }
        #[inline(always)]
        fn lt_mask(self, o: Self) -> u32 {
            unsafe { _mm_movemask_pd(_mm_cmplt_pd(self.0, o.0)) as u32 }
        }
    }
}

#[cfg(not(target_arch = "x86_64"))]
mod imp {
    /// Two f64 lanes.
    #[derive(Clone, Copy, Debug)]
    pub struct F2([f64; 2]);

    impl F2 {
        #[inline(always)]
        pub fn new(a: f64, b: f64) -> Self {
            F2([a, b])
        }
        #[inline(always)]
        pub fn lanes(self) -> [f64; 2] {
            self.0
        }
    }

    impl super::Lanes for F2 {
        const N: usize = 2;
        #[inline(always)]
        fn from_fn(f: impl Fn(usize) -> f64) -> Self {
            Self::new(f(0), f(1))
        }
        #[inline(always)]
        fn store(self, out: &mut [f64]) {
            let l = self.lanes();
            out[0] = l[0];
            out[1] = l[1];
        }
        #[inline(always)]
        fn splat(a: f64) -> Self {
            F2([a, a])
        }
        #[inline(always)]
        fn add(self, o: Self) -> Self {
            F2([self.0[0] + o.0[0], self.0[1] + o.0[1]])
        }
        #[inline(always)]
        fn sub(self, o: Self) -> Self {
            F2([self.0[0] - o.0[0], self.0[1] - o.0[1]])
        }
        #[inline(always)]
        fn mul(self, o: Self) -> Self {
            F2([self.0[0] * o.0[0], self.0[1] * o.0[1]])
        }
        #[inline(always)]
        fn div(self, o: Self) -> Self {
            F2([self.0[0] / o.0[0], self.0[1] / o.0[1]])
        }
        #[inline(always)]
        fn sqrt(self) -> Self {
            F2([self.0[0].sqrt(), self.0[1].sqrt()])
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            // maxpd semantics: the second operand when either is NaN.
            let m = |a: f64, b: f64| if a > b { a } else { b };
            F2([m(self.0[0], o.0[0]), m(self.0[1], o.0[1])])
        }
        #[inline(always)]
        fn gt_mask(self, o: Self) -> u32 {
            (self.0[0] > o.0[0]) as u32 | (((self.0[1] > o.0[1]) as u32) << 1)
        }
        #[inline(always)]
        fn lt_mask(self, o: Self) -> u32 {
            (self.0[0] < o.0[0]) as u32 | (((self.0[1] < o.0[1]) as u32) << 1)
        }
    }
}

pub use imp::F2;
#[cfg(target_arch = "x86_64")]
pub use imp4::F4;

/// The operations the force kernel needs from a SIMD vector of `N` f64 lanes.
pub trait Lanes: Copy {
    /// Number of lanes.
    const N: usize;
    /// All lanes `a`.
    fn splat(a: f64) -> Self;
    /// Lanes `f(0), …, f(N − 1)`, built in registers (no trip through memory, which
    /// would stall store-to-load forwarding).
    fn from_fn(f: impl Fn(usize) -> f64) -> Self;
    /// Stores the lanes into the first `N` values of `out`.
    fn store(self, out: &mut [f64]);
    /// Lane-wise sum.
    fn add(self, o: Self) -> Self;
    /// Lane-wise difference.
    fn sub(self, o: Self) -> Self;
    /// Lane-wise product.
    fn mul(self, o: Self) -> Self;
    /// Lane-wise quotient.
    fn div(self, o: Self) -> Self;
    /// Lane-wise square root.
    fn sqrt(self) -> Self;
    /// Lane-wise maximum (the second operand if either is NaN).
    fn max(self, o: Self) -> Self;
    /// Lane-wise 1/√x, correctly rounded (a square root and a division). A Newton
    /// refinement of `rsqrt` was tried and is slower: the kernel is bound by latency and
    /// branch prediction, not by the divider.
    #[inline(always)]
    fn inv_sqrt(self) -> Self {
        Self::splat(1.0).div(self.sqrt())
    }
    /// Bit k set where lane k of `self` > lane k of `o`.
    fn gt_mask(self, o: Self) -> u32;
    /// Bit k set where lane k of `self` < lane k of `o`.
    fn lt_mask(self, o: Self) -> u32;
    /// Loads the `N` bonds starting at bond `s` of the per-bond arrays (first, second,
    /// d0, spring), of which the first `len` are live: the displacements x_j − x_i per
    /// axis (m), the squared distances, the rest lengths and the spring switches. Dead
    /// lanes get a zero displacement, unit squared distance, d0 = 0 and no spring, so
    /// they contribute exactly nothing. The arrays must extend at least `N` past `s`.
    #[inline(always)]
    fn load_bonds<const D: usize>(
        x: &[crate::dim::Vector<D>],
        arrays: (&[u32], &[u32], &[f64], &[f64]),
        s: usize,
        len: usize,
    ) -> ([Self; D], Self, Self, Self) {
        let (bi, bj, d0, spring) = arrays;
        let live = |m: usize, v: f64| if m < len { v } else { 0.0 };
        let mut dk = [Self::splat(0.0); D];
        let mut r2 = Self::splat(0.0);
        for c in 0..D {
            dk[c] = Self::from_fn(|m| live(m, x[bj[s + m] as usize][c] - x[bi[s + m] as usize][c]));
            r2 = r2.add(dk[c].mul(dk[c]));
        }
        let r2 = r2.max(Self::from_fn(|m| if m < len { 0.0 } else { 1.0 }));
        (
            dk,
            r2,
            Self::from_fn(|m| live(m, d0[s + m])),
            Self::from_fn(|m| live(m, spring[s + m])),
        )
    }
    /// Stores the first `len` lanes to `out`.
    ///
    /// # Safety
    /// `out` must be valid for writing `len` values.
    #[inline(always)]
    unsafe fn store_partial(self, out: *mut f64, len: usize) {
        let mut l = [0.0f64; 4];
        self.store(&mut l);
        for (m, v) in l.iter().enumerate().take(len.min(Self::N)) {
            unsafe { *out.add(m) = *v };
        }
    }
    /// The signed bond forces of row entries `s..s + len` (`N` lanes, dead ones zero):
    /// lane m holds ±(force of bond `code >> 1`) per axis, + for the bond's first
    /// particle. `forces` holds D arrays of the given stride. `codes` must extend at
    /// least `N` past `s`, and every code's bond must exist.
    #[inline(always)]
    fn gather_row<const D: usize>(
        forces: (&[f64], usize),
        codes: &[u32],
        s: usize,
        len: usize,
    ) -> [Self; D] {
        let sign = |m: usize| {
            if m >= len {
                0.0
            } else if codes[s + m] & 1 == 0 {
                1.0
            } else {
                -1.0
            }
        };
        std::array::from_fn(|c| {
            Self::from_fn(|m| {
                if m < len {
                    forces.0[c * forces.1 + (codes[s + m] >> 1) as usize] * sign(m)
                } else {
                    0.0
                }
            })
        })
    }
    /// Sum of the lanes, in lane order.
    fn sum(self) -> f64 {
        let mut out = [0.0; 4];
        self.store(&mut out);
        out[..Self::N].iter().sum()
    }
}

/// Four f64 lanes in one AVX register. Only for code compiled with the `avx` target
/// feature (the force kernel's AVX2 path, chosen at run time by CPU detection).
#[cfg(target_arch = "x86_64")]
mod imp4 {
    use super::Lanes;
    use std::arch::x86_64::*;

    /// Four f64 lanes.
    #[derive(Clone, Copy, Debug)]
    pub struct F4(__m256d);

    // SAFETY (whole impl): these methods are only called from functions compiled with
    // `#[target_feature(enable = "avx2")]`, after run-time detection of AVX2; the loads
    // and stores read and write 4 values of slices that hold at least 4.
    #[allow(unused_unsafe)]
    impl Lanes for F4 {
        const N: usize = 4;
        #[inline(always)]
        fn splat(a: f64) -> Self {
            F4(unsafe { _mm256_set1_pd(a) })
        }
        #[inline(always)]
        fn from_fn(f: impl Fn(usize) -> f64) -> Self {
            F4(unsafe { _mm256_set_pd(f(3), f(2), f(1), f(0)) })
        }
        /// AVX2 gathers: one instruction per axis for four bond forces; the sign comes from
        /// the code's low bit moved into the sign bit.
        #[inline(always)]
        fn gather_row<const D: usize>(
            forces: (&[f64], usize),
            codes: &[u32],
            s: usize,
            len: usize,
        ) -> [Self; D] {
            debug_assert!(s + 4 <= codes.len());
            unsafe {
                let lane = _mm256_set_epi64x(3, 2, 1, 0);
                let mask =
                    _mm256_castsi256_pd(_mm256_cmpgt_epi64(_mm256_set1_epi64x(len as i64), lane));
                let code = _mm_loadu_si128(codes.as_ptr().add(s) as *const __m128i);
                let idx = _mm_srli_epi32::<1>(code);
                // Low bit of each code into bit 63 of its lane: XOR flips the sign.
                let flip = _mm256_slli_epi64::<63>(_mm256_cvtepu32_epi64(_mm_and_si128(
                    code,
                    _mm_set1_epi32(1),
                )));
                let flip = _mm256_castsi256_pd(flip);
                let mut out = [F4(_mm256_setzero_pd()); D];
                for c in 0..D {
                    // SAFETY: every code (also in the padding) names an existing bond, and
                    // axis c's array starts at c·stride.
                    let g = _mm256_i32gather_pd::<8>(forces.0.as_ptr().add(c * forces.1), idx);
                    out[c] = F4(_mm256_and_pd(_mm256_xor_pd(g, flip), mask));
                }
                out
            }
        }
        /// Masked store of the first `len` lanes.
        #[inline(always)]
        unsafe fn store_partial(self, out: *mut f64, len: usize) {
            unsafe {
                let lane = _mm256_set_epi64x(3, 2, 1, 0);
                let mask = _mm256_cmpgt_epi64(_mm256_set1_epi64x(len as i64), lane);
                _mm256_maskstore_pd(out, mask, self.0);
            }
        }
        /// AVX2 gathers: two instructions per axis for the positions of four bonds.
        #[inline(always)]
        fn load_bonds<const D: usize>(
            x: &[crate::dim::Vector<D>],
            arrays: (&[u32], &[u32], &[f64], &[f64]),
            s: usize,
            len: usize,
        ) -> ([Self; D], Self, Self, Self) {
            let (bi, bj, d0, spring) = arrays;
            // The caller checked once per evaluation that the arrays extend BOND_PADDING
            // (≥ 4) entries past the last bond.
            debug_assert!(
                s + 4 <= bi.len()
                    && s + 4 <= bj.len()
                    && s + 4 <= d0.len()
                    && s + 4 <= spring.len()
            );
            unsafe {
                // Live-lane mask: lane m < len.
                let lane = _mm256_set_epi64x(3, 2, 1, 0);
                let mask =
                    _mm256_castsi256_pd(_mm256_cmpgt_epi64(_mm256_set1_epi64x(len as i64), lane));
                let dmul = _mm_set1_epi32(D as i32);
                // Element index of a particle's first coordinate: index·D (fits i32 below
                // 7·10⁸ particles).
                let ii =
                    _mm_mullo_epi32(_mm_loadu_si128(bi.as_ptr().add(s) as *const __m128i), dmul);
                let jj =
                    _mm_mullo_epi32(_mm_loadu_si128(bj.as_ptr().add(s) as *const __m128i), dmul);
                let base = x.as_ptr() as *const f64;
                let mut dk = [F4(_mm256_setzero_pd()); D];
                let mut r2 = _mm256_setzero_pd();
                for c in 0..D {
                    // SAFETY: every particle index (also in the padding) is valid, so
                    // index·D + c < N·D.
                    let xi = _mm256_i32gather_pd::<8>(base.add(c), ii);
                    let xj = _mm256_i32gather_pd::<8>(base.add(c), jj);
                    let d = _mm256_and_pd(_mm256_sub_pd(xj, xi), mask);
                    r2 = _mm256_add_pd(r2, _mm256_mul_pd(d, d));
                    dk[c] = F4(d);
                }
                let r2 = _mm256_blendv_pd(_mm256_set1_pd(1.0), r2, mask);
                let d0v = _mm256_and_pd(_mm256_loadu_pd(d0.as_ptr().add(s)), mask);
                let sv = _mm256_and_pd(_mm256_loadu_pd(spring.as_ptr().add(s)), mask);
                (dk, F4(r2), F4(d0v), F4(sv))
            }
        }
        #[inline(always)]
        fn store(self, out: &mut [f64]) {
            assert!(out.len() >= 4);
            unsafe { _mm256_storeu_pd(out.as_mut_ptr(), self.0) }
        }
        #[inline(always)]
        fn add(self, o: Self) -> Self {
            F4(unsafe { _mm256_add_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn sub(self, o: Self) -> Self {
            F4(unsafe { _mm256_sub_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn mul(self, o: Self) -> Self {
            F4(unsafe { _mm256_mul_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn div(self, o: Self) -> Self {
            F4(unsafe { _mm256_div_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn sqrt(self) -> Self {
            F4(unsafe { _mm256_sqrt_pd(self.0) })
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            F4(unsafe { _mm256_max_pd(self.0, o.0) })
        }

        #[inline(always)]
        fn gt_mask(self, o: Self) -> u32 {
            unsafe { _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(self.0, o.0)) as u32 }
        }
        #[inline(always)]
        fn lt_mask(self, o: Self) -> u32 {
            unsafe { _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(self.0, o.0)) as u32 }
        }
    }
}
