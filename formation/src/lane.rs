//! Arithmetic over "lanes": one `f64`, or a fixed bundle of `f64`s that the compiler keeps in
//! SIMD registers.
//!
//! The plant and control-law arithmetic of the DDR experiments is written once, generic over
//! [`Lane`]. The in-process simulator calls it with `f64` (one experiment), the gain sweep with
//! [`Lanes<N>`] (N gain combinations side by side). Because both run the *same* operations in
//! the *same* order, including our own `sin_cos` (the platform's libm is not vectorisable and
//! could round differently), the sweep reports bit-for-bit the figures `simulate` reports.

// Element loops over fixed arrays are written with indices so that LLVM vectorises them.
#![allow(clippy::needless_range_loop)]
// fdlibm's constants are kept digit for digit as published.
#![allow(clippy::excessive_precision)]

use std::ops::{Add, Div, Mul, Neg, Sub};

/// A number or a bundle of numbers with IEEE-754 double semantics, element-wise.
pub trait Lane:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Sized
{
    /// Element-wise boolean.
    type Mask: Copy + std::fmt::Debug;
    /// Every element `x`.
    fn splat(x: f64) -> Self;
    /// Element-wise square root (exactly rounded).
    fn sqrt(self) -> Self;
    /// Element-wise absolute value.
    fn abs(self) -> Self;
    /// Element-wise `self < other`.
    fn lt(self, other: Self) -> Self::Mask;
    /// `a` where the mask holds, `b` elsewhere.
    fn select(mask: Self::Mask, a: Self, b: Self) -> Self;
    /// Element-wise `a | b`.
    fn mask_or(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    /// 1.0 where the mask holds, 0.0 elsewhere.
    fn mask_to_unit(mask: Self::Mask) -> Self;
    /// Element-wise larger of the two (a compare-select: `other` where either is NaN).
    fn max(self, other: Self) -> Self;
    /// Element-wise smaller of the two (a compare-select: `other` where either is NaN).
    fn min(self, other: Self) -> Self;
    /// How many numbers one value holds.
    const WIDTH: usize;
    /// Number `l` of the bundle (the number itself for an `f64`).
    fn lane(self, l: usize) -> f64;
    /// Sets number `l` of the bundle to `x` (the number itself for an `f64`).
    fn set_lane(&mut self, l: usize, x: f64);
    /// Sets element `l` of the mask to `b`.
    fn set_mask_lane(m: &mut Self::Mask, l: usize, b: bool);
    /// Round to the nearest integer (ties to even), exact for |x| < 2^51.
    #[inline(always)]
    fn round_nearest(self) -> Self {
        const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52
        (self + Self::splat(MAGIC)) - Self::splat(MAGIC)
    }
    /// Clamp to [-limit, limit].
    #[inline(always)]
    fn clamp_sym(self, limit: Self) -> Self {
        self.min(limit).max(-limit)
    }
    /// `(sin x, cos x)`: Cody-Waite reduction to |r| <= pi/4 and fdlibm's minimax kernels.
    /// Error below 2 ulp for |x| < 1e5 rad, which covers any heading a run accumulates.
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        sin_cos(self)
    }
}

impl Lane for f64 {
    type Mask = bool;
    const WIDTH: usize = 1;
    #[inline(always)]
    fn lane(self, _l: usize) -> f64 {
        self
    }
    #[inline(always)]
    fn set_lane(&mut self, _l: usize, x: f64) {
        *self = x;
    }
    #[inline(always)]
    fn set_mask_lane(m: &mut bool, _l: usize, b: bool) {
        *m = b;
    }
    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn lt(self, other: Self) -> bool {
        self < other
    }
    #[inline(always)]
    fn select(mask: bool, a: Self, b: Self) -> Self {
        if mask {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn mask_or(a: bool, b: bool) -> bool {
        a | b
    }
    #[inline(always)]
    fn mask_to_unit(mask: bool) -> Self {
        if mask {
            1.0
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        // Written as a compare-select (not f64::max) so that lanes and scalars agree on NaN.
        if self > other {
            self
        } else {
            other
        }
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        if self < other {
            self
        } else {
            other
        }
    }
}

/// N doubles processed element-wise; plain arrays that LLVM vectorises.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(align(64))]
pub struct Lanes<const N: usize>(pub [f64; N]);

macro_rules! lanes_binop {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<const N: usize> $tr for Lanes<N> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                let mut r = [0.0; N];
                for k in 0..N {
                    r[k] = self.0[k] $op o.0[k];
                }
                Lanes(r)
            }
        }
    };
}
lanes_binop!(Add, add, +);
lanes_binop!(Sub, sub, -);
lanes_binop!(Mul, mul, *);
lanes_binop!(Div, div, /);

impl<const N: usize> Neg for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Lanes(self.0.map(|x| -x))
    }
}

impl<const N: usize> Lanes<N> {
    #[inline(always)]
    fn zip(self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut r = [0.0; N];
        for k in 0..N {
            r[k] = f(self.0[k], o.0[k]);
        }
        Lanes(r)
    }
}

impl<const N: usize> Lane for Lanes<N> {
    type Mask = [bool; N];
    const WIDTH: usize = N;
    #[inline(always)]
    fn lane(self, l: usize) -> f64 {
        self.0[l]
    }
    #[inline(always)]
    fn set_lane(&mut self, l: usize, x: f64) {
        self.0[l] = x;
    }
    #[inline(always)]
    fn set_mask_lane(m: &mut [bool; N], l: usize, b: bool) {
        m[l] = b;
    }
    #[inline(always)]
    fn splat(x: f64) -> Self {
        Lanes([x; N])
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        Lanes(self.0.map(f64::sqrt))
    }
    #[inline(always)]
    fn abs(self) -> Self {
        Lanes(self.0.map(f64::abs))
    }
    #[inline(always)]
    fn lt(self, o: Self) -> [bool; N] {
        let mut m = [false; N];
        for k in 0..N {
            m[k] = self.0[k] < o.0[k];
        }
        m
    }
    #[inline(always)]
    fn select(mask: [bool; N], a: Self, b: Self) -> Self {
        let mut r = [0.0; N];
        for k in 0..N {
            r[k] = if mask[k] { a.0[k] } else { b.0[k] };
        }
        Lanes(r)
    }
    #[inline(always)]
    fn mask_or(a: [bool; N], b: [bool; N]) -> [bool; N] {
        let mut m = [false; N];
        for k in 0..N {
            m[k] = a[k] | b[k];
        }
        m
    }
    #[inline(always)]
    fn mask_to_unit(mask: [bool; N]) -> Self {
        Lanes(mask.map(|b| if b { 1.0 } else { 0.0 }))
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        self.zip(o, |a, b| if a > b { a } else { b })
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        self.zip(o, |a, b| if a < b { a } else { b })
    }
}

// fdlibm k_sin.c / k_cos.c coefficients, valid on |x| <= pi/4, kept as fdlibm prints them.
const S1: f64 = -1.666_666_666_666_663_243_48e-1;
const S2: f64 = 8.333_333_333_322_489_461_24e-3;
const S3: f64 = -1.984_126_982_985_794_931_34e-4;
const S4: f64 = 2.755_731_370_707_006_767_89e-6;
const S5: f64 = -2.505_076_025_340_686_341_95e-8;
const S6: f64 = 1.589_690_995_211_550_102_21e-10;
const C1: f64 = 4.166_666_666_666_660_190_37e-2;
const C2: f64 = -1.388_888_888_887_410_957_49e-3;
const C3: f64 = 2.480_158_728_947_672_941_78e-5;
const C4: f64 = -2.755_731_435_139_066_330_35e-7;
const C5: f64 = 2.087_572_321_298_174_827_90e-9;
const C6: f64 = -1.135_964_755_778_819_482_65e-11;
// pi/2 split: the first part has 33 significant bits so k * PIO2_1 is exact for |k| < 2^20.
const PIO2_1: f64 = 1.570_796_326_734_125_614_17;
const PIO2_1T: f64 = 6.077_100_506_506_192_249_32e-11;

/// `sin(x)/x` polynomial part: sin(r) = r + r^3 * sin_poly(r^2).
#[inline(always)]
fn sin_poly<R: Lane>(z: R) -> R {
    R::splat(S1)
        + z * (R::splat(S2)
            + z * (R::splat(S3) + z * (R::splat(S4) + z * (R::splat(S5) + z * R::splat(S6)))))
}

#[inline(always)]
fn cos_poly<R: Lane>(z: R) -> R {
    R::splat(C1)
        + z * (R::splat(C2)
            + z * (R::splat(C3) + z * (R::splat(C4) + z * (R::splat(C5) + z * R::splat(C6)))))
}

#[inline(always)]
fn sin_cos<R: Lane>(x: R) -> (R, R) {
    let k = (x * R::splat(std::f64::consts::FRAC_2_PI)).round_nearest();
    let r = (x - k * R::splat(PIO2_1)) - k * R::splat(PIO2_1T);
    let z = r * r;
    let s = r + r * z * sin_poly(z);
    let c = R::splat(1.0) - R::splat(0.5) * z + z * z * cos_poly(z);
    // Quadrant q = k mod 4 in {0,1,2,3}: floor(k/4) = round(k/4 - 3/8) for integer k; in
    // floating point so that it vectorises.
    let q = k - R::splat(4.0) * (k * R::splat(0.25) - R::splat(0.375)).round_nearest();
    let odd = R::mask_or(
        (q - R::splat(1.0)).abs().lt(R::splat(0.5)),
        (q - R::splat(3.0)).abs().lt(R::splat(0.5)),
    );
    let sin_neg = R::splat(1.5).lt(q); // q in {2, 3}
    let cos_neg = (q - R::splat(1.5)).abs().lt(R::splat(1.0)); // q in {1, 2}
    let sv = R::select(odd, c, s);
    let cv = R::select(odd, s, c);
    (R::select(sin_neg, -sv, sv), R::select(cos_neg, -cv, cv))
}

/// `sin(h)/h`, smooth through h = 0.
///
/// `small_only`: the caller guarantees |h| <= pi/4 for every lane (then the kernel polynomial
/// alone is exact to an ulp and nothing else is evaluated).
#[inline(always)]
pub fn sinc<R: Lane>(h: R, small_only: bool) -> R {
    let z = h * h;
    let poly = R::splat(1.0) + z * sin_poly(z);
    if small_only {
        return poly;
    }
    let small = h.abs().lt(R::splat(std::f64::consts::FRAC_PI_4));
    let safe = R::select(small, R::splat(1.0), h);
    let (s, _) = safe.sin_cos();
    R::select(small, poly, s / safe)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: the platform's libm, correctly rounded to within an ulp on these arguments.
    #[test]
    fn sin_cos_matches_libm_within_two_ulp_over_many_turns() {
        let mut worst = 0.0f64;
        for k in -200_000..200_000 {
            let x = k as f64 * 1.0e-3 + 0.000_123_456;
            let (s, c) = Lane::sin_cos(x);
            worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
        }
        assert!(worst < 4.5e-16, "worst abs error {worst:e}");
    }

    #[test]
    fn lanes_agree_bitwise_with_scalar() {
        let xs = [-7.3, -1.0e-9, 0.0, 0.785, 2.2, 3.0, 40.0, 123.456];
        let (s8, c8) = Lanes(xs).sin_cos();
        for k in 0..8 {
            let (s, c) = Lane::sin_cos(xs[k]);
            assert_eq!(s.to_bits(), s8.0[k].to_bits());
            assert_eq!(c.to_bits(), c8.0[k].to_bits());
        }
    }

    /// Truth: the scalar compare-select, lane by lane, to the bit: ties of signed zeros
    /// (max(0, -0) is the second operand, -0) and NaN (the second operand unless the first
    /// compares greater) included; a sweep equals `simulate` to the bit only so.
    #[test]
    fn lane_max_and_min_agree_bitwise_with_scalar() {
        let a = [0.0, -0.0, 1.0, f64::NAN, 2.0, -3.0, 0.0, 5.0];
        let b = [-0.0, 0.0, 1.0, 1.0, f64::NAN, -3.0, 0.0, -5.0];
        let (mx, mn) = (Lanes(a).max(Lanes(b)), Lanes(a).min(Lanes(b)));
        for k in 0..8 {
            assert_eq!(
                mx.0[k].to_bits(),
                Lane::max(a[k], b[k]).to_bits(),
                "max {k}"
            );
            assert_eq!(
                mn.0[k].to_bits(),
                Lane::min(a[k], b[k]).to_bits(),
                "min {k}"
            );
        }
        assert_eq!(Lane::max(0.0f64, -0.0).to_bits(), (-0.0f64).to_bits());
        assert_eq!(Lane::min(-0.0f64, 0.0).to_bits(), 0.0f64.to_bits());
    }

    /// Truth: sin(h)/h from libm away from 0, and the Taylor series 1 - h^2/6 near it.
    #[test]
    fn sinc_is_smooth_through_zero() {
        for &h in &[0.0, 1e-12, 1e-4, 0.05, 0.7, 1.3, 3.0] {
            let want = if h < 1e-3 {
                1.0 - h * h / 6.0
            } else {
                f64::sin(h) / h
            };
            assert!((sinc(h, false) - want).abs() < 1e-15, "h={h}");
            if h <= std::f64::consts::FRAC_PI_4 {
                assert_eq!(sinc(h, true), sinc(h, false));
            }
        }
    }
}
