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
