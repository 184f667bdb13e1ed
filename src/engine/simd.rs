//! A two-lane f64 vector for the force kernel: packed SSE2 on x86-64 (part of every
//! x86-64 CPU, so no run-time detection is needed), plain arrays elsewhere. Every
//! operation is an IEEE operation per lane, so both paths give identical results.

#[cfg(target_arch = "x86_64")]
mod imp {
    use std::arch::x86_64::*;

    /// Two f64 lanes.
    #[derive(Clone, Copy, Debug)]
    pub struct F2(__m128d);

    // SAFETY (whole impl): SSE2 is always enabled on x86-64, and these intrinsics only
    // read and write their register arguments.
    #[allow(unused_unsafe)]
    impl F2 {
        #[inline(always)]
        pub fn new(a: f64, b: f64) -> Self {
            F2(unsafe { _mm_set_pd(b, a) })
        }
        #[inline(always)]
        pub fn splat(a: f64) -> Self {
            F2(unsafe { _mm_set1_pd(a) })
        }
        #[inline(always)]
        pub fn add(self, o: Self) -> Self {
            F2(unsafe { _mm_add_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn sub(self, o: Self) -> Self {
            F2(unsafe { _mm_sub_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn mul(self, o: Self) -> Self {
            F2(unsafe { _mm_mul_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn div(self, o: Self) -> Self {
            F2(unsafe { _mm_div_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn sqrt(self) -> Self {
            F2(unsafe { _mm_sqrt_pd(self.0) })
        }
        #[inline(always)]
        pub fn max(self, o: Self) -> Self {
            F2(unsafe { _mm_max_pd(self.0, o.0) })
        }
        /// Bit k set when lane k of `self` > lane k of `o`.
        #[inline(always)]
        pub fn gt_mask(self, o: Self) -> u32 {
            unsafe { _mm_movemask_pd(_mm_cmpgt_pd(self.0, o.0)) as u32 }
        }
        /// Bit k set when lane k of `self` < lane k of `o`.
        #[inline(always)]
        pub fn lt_mask(self, o: Self) -> u32 {
            unsafe { _mm_movemask_pd(_mm_cmplt_pd(self.0, o.0)) as u32 }
        }
        #[inline(always)]
        pub fn lanes(self) -> [f64; 2] {
            let mut out = [0.0; 2];
            unsafe { _mm_storeu_pd(out.as_mut_ptr(), self.0) };
            out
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
        pub fn splat(a: f64) -> Self {
            F2([a, a])
        }
        #[inline(always)]
        pub fn add(self, o: Self) -> Self {
            F2([self.0[0] + o.0[0], self.0[1] + o.0[1]])
        }
        #[inline(always)]
        pub fn sub(self, o: Self) -> Self {
            F2([self.0[0] - o.0[0], self.0[1] - o.0[1]])
        }
        #[inline(always)]
        pub fn mul(self, o: Self) -> Self {
            F2([self.0[0] * o.0[0], self.0[1] * o.0[1]])
        }
        #[inline(always)]
        pub fn div(self, o: Self) -> Self {
            F2([self.0[0] / o.0[0], self.0[1] / o.0[1]])
        }
        #[inline(always)]
        pub fn sqrt(self) -> Self {
            F2([self.0[0].sqrt(), self.0[1].sqrt()])
        }
        #[inline(always)]
        pub fn max(self, o: Self) -> Self {
            // maxpd semantics: the second operand when either is NaN.
            let m = |a: f64, b: f64| if a > b { a } else { b };
            F2([m(self.0[0], o.0[0]), m(self.0[1], o.0[1])])
        }
        #[inline(always)]
        pub fn gt_mask(self, o: Self) -> u32 {
            (self.0[0] > o.0[0]) as u32 | (((self.0[1] > o.0[1]) as u32) << 1)
        }
        #[inline(always)]
        pub fn lt_mask(self, o: Self) -> u32 {
            (self.0[0] < o.0[0]) as u32 | (((self.0[1] < o.0[1]) as u32) << 1)
        }
        #[inline(always)]
        pub fn lanes(self) -> [f64; 2] {
            self.0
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
    /// Bit k set where lane k of `self` > lane k of `o`.
    fn gt_mask(self, o: Self) -> u32;
    /// Bit k set where lane k of `self` < lane k of `o`.
    fn lt_mask(self, o: Self) -> u32;
    /// Sum of the lanes, in lane order.
    fn sum(self) -> f64 {
        let mut out = [0.0; 4];
        self.store(&mut out);
        out[..Self::N].iter().sum()
    }
}

impl Lanes for F2 {
    const N: usize = 2;
    #[inline(always)]
    fn splat(a: f64) -> Self {
        F2::splat(a)
    }
    #[inline(always)]
    fn from_fn(f: impl Fn(usize) -> f64) -> Self {
        F2::new(f(0), f(1))
    }
    #[inline(always)]
    fn store(self, out: &mut [f64]) {
        let l = self.lanes();
        out[0] = l[0];
        out[1] = l[1];
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        F2::add(self, o)
    }
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        F2::sub(self, o)
    }
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        F2::mul(self, o)
    }
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        F2::div(self, o)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        F2::sqrt(self)
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        F2::max(self, o)
    }
    #[inline(always)]
    fn gt_mask(self, o: Self) -> u32 {
        F2::gt_mask(self, o)
    }
    #[inline(always)]
    fn lt_mask(self, o: Self) -> u32 {
        F2::lt_mask(self, o)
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
