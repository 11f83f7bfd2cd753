//! Two `f64` lanes operated on together, for the RK4 stepper ([`crate::rk4`]).
//!
//! On x86-64 the lanes are one SSE2 register ([`Sse2`]: every x86-64 processor has SSE2, so
//! nothing is detected at run time); elsewhere a plain array ([`Pair`]). Each operation is the
//! IEEE operation on each lane (no fused multiply-add), so the two give the same bits, and a
//! test runs both side by side. [`Fast`] is the one the plant steps with.
//!
//! Why not leave it to the compiler: written on scalars, LLVM's SLP vectorizer packs pairs of
//! the stepper's values into registers and unpacks them again (about 150 shuffles per step) and
//! the step got slower than with that pass off; written on lanes it has nothing to repack.

use std::ops::{Add, Mul, Sub};

/// The lanes the plant steps with.
#[cfg(target_arch = "x86_64")]
pub(crate) type Fast = Sse2;
#[cfg(not(target_arch = "x86_64"))]
pub(crate) type Fast = Pair;

/// Two `f64` lanes, `[lo, hi]`.
pub(crate) trait Lanes: Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> {
    /// `[lo, hi]`.
    fn new(lo: f64, hi: f64) -> Self;
    fn splat(a: f64) -> Self;
    fn lo(self) -> f64;
    fn hi(self) -> f64;
    /// `[lo, lo]`.
    fn splat_lo(self) -> Self;
    /// `[hi, hi]`.
    fn splat_hi(self) -> Self;
    /// `[hi, lo]`.
    fn swap(self) -> Self;
    /// `[self.lo, other.lo]`.
    fn lo_lo(self, other: Self) -> Self;
    /// `[self.lo, other.hi]`.
    fn lo_hi(self, other: Self) -> Self;
    fn abs(self) -> Self;
    /// `[−lo, hi]`.
    fn neg_lo(self) -> Self;
    /// `[lo, −hi]`.
    fn neg_hi(self) -> Self;
}

/// The portable lanes.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(target_arch = "x86_64", allow(dead_code))] // the tests run it beside Sse2
pub(crate) struct Pair([f64; 2]);

macro_rules! lanewise {
    ($t:ident, $f:ident, $op:tt) => {
        impl $t for Pair {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                Pair([self.0[0] $op o.0[0], self.0[1] $op o.0[1]])
            }
        }
    };
}
lanewise!(Add, add, +);
lanewise!(Sub, sub, -);
lanewise!(Mul, mul, *);

impl Lanes for Pair {
    #[inline(always)]
    fn new(lo: f64, hi: f64) -> Self {
        Pair([lo, hi])
    }
    #[inline(always)]
    fn splat(a: f64) -> Self {
        Pair([a, a])
    }
    #[inline(always)]
    fn lo(self) -> f64 {
        self.0[0]
    }
    #[inline(always)]
    fn hi(self) -> f64 {
        self.0[1]
    }
    #[inline(always)]
    fn splat_lo(self) -> Self {
        Pair([self.0[0]; 2])
    }
    #[inline(always)]
    fn splat_hi(self) -> Self {
        Pair([self.0[1]; 2])
    }
    #[inline(always)]
    fn swap(self) -> Self {
        Pair([self.0[1], self.0[0]])
    }
    #[inline(always)]
    fn lo_lo(self, o: Self) -> Self {
        Pair([self.0[0], o.0[0]])
    }
    #[inline(always)]
    fn lo_hi(self, o: Self) -> Self {
        Pair([self.0[0], o.0[1]])
    }
    #[inline(always)]
    fn abs(self) -> Self {
        Pair([self.0[0].abs(), self.0[1].abs()])
    }
    #[inline(always)]
    fn neg_lo(self) -> Self {
        Pair([-self.0[0], self.0[1]])
    }
    #[inline(always)]
    fn neg_hi(self) -> Self {
        Pair([self.0[0], -self.0[1]])
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) use sse2::Sse2;

#[cfg(target_arch = "x86_64")]
mod sse2 {
    use super::Lanes;
    use std::arch::x86_64::*;
    use std::ops::{Add, Mul, Sub};

    /// The lanes in one SSE2 register.
    ///
    /// Safety of every `unsafe` below: the intrinsics are SSE2 instructions on values (no
    /// memory), and SSE2 is part of the x86-64 baseline, enabled in every build for it.
    #[derive(Debug, Clone, Copy)]
    pub(crate) struct Sse2(__m128d);

    macro_rules! lanewise {
        ($t:ident, $f:ident, $intrinsic:ident) => {
            impl $t for Sse2 {
                type Output = Self;
                #[inline(always)]
                fn $f(self, o: Self) -> Self {
                    unsafe { Sse2($intrinsic(self.0, o.0)) }
                }
            }
        };
    }
    lanewise!(Add, add, _mm_add_pd);
    lanewise!(Sub, sub, _mm_sub_pd);
    lanewise!(Mul, mul, _mm_mul_pd);

    impl Lanes for Sse2 {
        #[inline(always)]
        fn new(lo: f64, hi: f64) -> Self {
            unsafe { Sse2(_mm_set_pd(hi, lo)) }
        }
        #[inline(always)]
        fn splat(a: f64) -> Self {
            unsafe { Sse2(_mm_set1_pd(a)) }
        }
        #[inline(always)]
        fn lo(self) -> f64 {
            unsafe { _mm_cvtsd_f64(self.0) }
        }
        #[inline(always)]
        fn hi(self) -> f64 {
            unsafe { _mm_cvtsd_f64(_mm_unpackhi_pd(self.0, self.0)) }
        }
        #[inline(always)]
        fn splat_lo(self) -> Self {
            unsafe { Sse2(_mm_unpacklo_pd(self.0, self.0)) }
        }
        #[inline(always)]
        fn splat_hi(self) -> Self {
            unsafe { Sse2(_mm_unpackhi_pd(self.0, self.0)) }
        }
        #[inline(always)]
        fn swap(self) -> Self {
            unsafe { Sse2(_mm_shuffle_pd::<0b01>(self.0, self.0)) }
        }
        #[inline(always)]
        fn lo_lo(self, o: Self) -> Self {
            unsafe { Sse2(_mm_unpacklo_pd(self.0, o.0)) }
        }
        #[inline(always)]
        fn lo_hi(self, o: Self) -> Self {
            // [a.lo, b.hi] = move_sd(b, a).
            unsafe { Sse2(_mm_move_sd(o.0, self.0)) }
        }
        #[inline(always)]
        fn abs(self) -> Self {
            unsafe { Sse2(_mm_andnot_pd(_mm_set1_pd(-0.0), self.0)) }
        }
        #[inline(always)]
        fn neg_lo(self) -> Self {
            unsafe { Sse2(_mm_xor_pd(self.0, _mm_set_pd(0.0, -0.0))) }
        }
        #[inline(always)]
        fn neg_hi(self) -> Self {
            unsafe { Sse2(_mm_xor_pd(self.0, _mm_set_pd(-0.0, 0.0))) }
        }
    }
}
