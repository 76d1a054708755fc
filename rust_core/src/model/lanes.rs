//! The number type the physics is written in: [`Real`], implemented by `f64` (one env) and by
//! [`Lanes`] (a group of envs, one per lane, stepped together in SIMD registers). Every model is
//! written once, generic over `Real`, so an env gives the same numbers alone or in a lane of a
//! batch: each lane's arithmetic is the scalar arithmetic, operation by operation (IEEE add, sub,
//! mul, div, sqrt, min and max are exact per lane; nothing is fused). Branches that differ per
//! env are masks ([`Real::select`]); what has no lane form (the exact `sin_cos` of a new angle)
//! runs lane by lane through the scalar function.
//!
//! [`Lanes`] is a plain array whose operations are element-wise loops: compiled inside a
//! function cloned for the CPU's widest instruction set (`multiversion`, in the batch), they
//! become AVX-512 or AVX2 instructions; on other CPUs, SSE2 or the scalar fallback.
//!
//! The physics' small functions are `inline(always)` in optimized builds only
//! (`cfg_attr(not(debug_assertions), ..)`): unoptimized, forced inlining gives every temporary of
//! a lane group's control period its own stack slot, a 2.5 MB frame for the batch's physics, more
//! than the 2 MB stack of a test's or rayon's thread.

use std::fmt::Debug;
use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

/// Envs per lane group of the batch: eight f64 lanes fill an AVX-512 register (two AVX2 ones).
pub const WIDTH: usize = 8;

/// A real number, or a group of them stepped together.
pub trait Real:
    Copy + Debug + PartialEq + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self> + Neg<Output = Self>
{
    /// One comparison result per lane.
    type Mask: Copy + Debug + PartialEq + BitAnd<Output = Self::Mask> + BitOr<Output = Self::Mask> + Not<Output = Self::Mask>;
    /// Lanes in a value.
    const LANES: usize;

    /// Every lane `v`.
    fn splat(v: f64) -> Self;
    /// Lane `i` is `f(i)`.
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self;
    /// Lane `i`.
    fn lane(self, i: usize) -> f64;
    /// Sets lane `i`.
    fn set_lane(&mut self, i: usize, v: f64);
    /// A mask with lane `i` `f(i)`.
    fn mask_from_fn(f: impl FnMut(usize) -> bool) -> Self::Mask;
    /// Lane `i` of a mask.
    fn mask_lane(m: Self::Mask, i: usize) -> bool;
    /// Whether any lane of `m` is set.
    fn any(m: Self::Mask) -> bool;
    /// Whether every lane of `m` is set.
    fn all(m: Self::Mask) -> bool;

    /// `f64::max` per lane (the other where one is NaN).
    fn max(self, o: Self) -> Self;
    /// `f64::min` per lane.
    fn min(self, o: Self) -> Self;
    /// `f64::abs` per lane.
    fn abs(self) -> Self;
    /// `f64::ceil` per lane.
    fn ceil(self) -> Self;
    /// `f64::floor` per lane.
    fn floor(self) -> Self;
    /// `f64::sqrt` per lane.
    fn sqrt(self) -> Self;
    /// `f64::copysign` per lane.
    fn copysign(self, sign: Self) -> Self;
    /// `sin` and `cos` per lane, as `f64::sin_cos` computes them.
    fn sin_cos(self) -> (Self, Self);
    /// [`atan`] per lane (one branch of it where the number is one lane, the same bits).
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn atan_poly(self) -> Self {
        atan_select(self)
    }
    /// [`sin`] per lane (likewise).
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn sin_poly(self) -> Self {
        sin_select(self)
    }

    /// `self < o` per lane.
    fn lt(self, o: Self) -> Self::Mask;
    /// `self <= o` per lane.
    fn le(self, o: Self) -> Self::Mask;
    /// `self > o` per lane.
    fn gt(self, o: Self) -> Self::Mask;
    /// `self >= o` per lane.
    fn ge(self, o: Self) -> Self::Mask;
    /// `self != o` per lane (true where either is NaN).
    fn ne(self, o: Self) -> Self::Mask;
    /// `a` where `m` is set, else `b`, per lane.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;

    /// `f64::clamp` per lane (NaN stays NaN), without its panic on a reversed range.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn clamp(self, lo: Self, hi: Self) -> Self {
        let r = Self::select(self.lt(lo), lo, self);
        Self::select(r.gt(hi), hi, r)
    }

    /// The sign with `sgn(0) = 0`, as the sliding-mode laws use it (NaN gives 0).
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn sgn(self) -> Self {
        let zero = Self::splat(0.0);
        Self::select(self.gt(zero), Self::splat(1.0), Self::select(self.lt(zero), Self::splat(-1.0), zero))
    }
}

impl Real for f64 {
    type Mask = bool;
    const LANES: usize = 1;

    #[cfg_attr(not(debug_assertions), inline(always))]
    fn splat(v: f64) -> Self {
        v
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        f(0)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn lane(self, _i: usize) -> f64 {
        self
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn set_lane(&mut self, _i: usize, v: f64) {
        *self = v;
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn mask_from_fn(mut f: impl FnMut(usize) -> bool) -> bool {
        f(0)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn mask_lane(m: bool, _i: usize) -> bool {
        m
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn any(m: bool) -> bool {
        m
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn all(m: bool) -> bool {
        m
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn max(self, o: Self) -> Self {
        f64::max(self, o)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn min(self, o: Self) -> Self {
        f64::min(self, o)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn ceil(self) -> Self {
        f64::ceil(self)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn floor(self) -> Self {
        f64::floor(self)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn copysign(self, sign: Self) -> Self {
        f64::copysign(self, sign)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn sin_cos(self) -> (Self, Self) {
        f64::sin_cos(self)
    }
    #[inline]
    fn atan_poly(self) -> Self {
        atan_one(self)
    }
    #[inline]
    fn sin_poly(self) -> Self {
        sin_one(self)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn lt(self, o: Self) -> bool {
        self < o
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn le(self, o: Self) -> bool {
        self <= o
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn gt(self, o: Self) -> bool {
        self > o
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn ge(self, o: Self) -> bool {
        self >= o
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn ne(self, o: Self) -> bool {
        self != o
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn select(m: bool, a: Self, b: Self) -> Self {
        if m { a } else { b }
    }
}

/// `W` f64 lanes, one env each.
#[derive(Clone, Copy, PartialEq)]
#[repr(C, align(64))]
pub struct Lanes<const W: usize>(pub [f64; W]);

/// The mask of [`Lanes`]: every bit of a lane set where true (the form SIMD compares produce
/// and blends consume).
#[derive(Clone, Copy, PartialEq)]
#[repr(C, align(64))]
pub struct LaneMask<const W: usize>([u64; W]);

impl<const W: usize> LaneMask<W> {
    /// The mask with lane `i` `lanes[i]`.
    pub fn new(lanes: [bool; W]) -> Self {
        Self(lanes.map(|b| if b { u64::MAX } else { 0 }))
    }
}

impl<const W: usize> Debug for Lanes<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl<const W: usize> Debug for LaneMask<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.map(|m| m != 0).fmt(f)
    }
}

macro_rules! lane_binop {
    ($trait:ident, $f:ident, $op:tt) => {
        impl<const W: usize> $trait for Lanes<W> {
            type Output = Self;
            #[cfg_attr(not(debug_assertions), inline(always))]
            fn $f(self, o: Self) -> Self {
                Self(std::array::from_fn(|i| self.0[i] $op o.0[i]))
            }
        }
    };
}
lane_binop!(Add, add, +);
lane_binop!(Sub, sub, -);
lane_binop!(Mul, mul, *);
lane_binop!(Div, div, /);

impl<const W: usize> Neg for Lanes<W> {
    type Output = Self;
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn neg(self) -> Self {
        Self(std::array::from_fn(|i| -self.0[i]))
    }
}

macro_rules! mask_binop {
    ($trait:ident, $f:ident, $op:tt) => {
        impl<const W: usize> $trait for LaneMask<W> {
            type Output = Self;
            #[cfg_attr(not(debug_assertions), inline(always))]
            fn $f(self, o: Self) -> Self {
                Self(std::array::from_fn(|i| self.0[i] $op o.0[i]))
            }
        }
    };
}
mask_binop!(BitAnd, bitand, &);
mask_binop!(BitOr, bitor, |);

impl<const W: usize> Not for LaneMask<W> {
    type Output = Self;
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn not(self) -> Self {
        Self(std::array::from_fn(|i| !self.0[i]))
    }
}

impl<const W: usize> Lanes<W> {
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn map(self, f: impl Fn(f64) -> f64) -> Self {
        Self(std::array::from_fn(|i| f(self.0[i])))
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn zip(self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        Self(std::array::from_fn(|i| f(self.0[i], o.0[i])))
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn cmp(self, o: Self, f: impl Fn(f64, f64) -> bool) -> LaneMask<W> {
        LaneMask(std::array::from_fn(|i| if f(self.0[i], o.0[i]) { u64::MAX } else { 0 }))
    }
}

impl<const W: usize> Real for Lanes<W> {
    type Mask = LaneMask<W>;
    const LANES: usize = W;

    #[cfg_attr(not(debug_assertions), inline(always))]
    fn splat(v: f64) -> Self {
        Self([v; W])
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self {
        Self(std::array::from_fn(f))
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn lane(self, i: usize) -> f64 {
        self.0[i]
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn set_lane(&mut self, i: usize, v: f64) {
        self.0[i] = v;
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn mask_from_fn(mut f: impl FnMut(usize) -> bool) -> LaneMask<W> {
        LaneMask(std::array::from_fn(|i| if f(i) { u64::MAX } else { 0 }))
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn mask_lane(m: LaneMask<W>, i: usize) -> bool {
        m.0[i] != 0
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn any(m: LaneMask<W>) -> bool {
        m.0.iter().fold(0, |a, &b| a | b) != 0
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn all(m: LaneMask<W>) -> bool {
        m.0.iter().fold(u64::MAX, |a, &b| a & b) != 0
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn max(self, o: Self) -> Self {
        self.zip(o, f64::max)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn min(self, o: Self) -> Self {
        self.zip(o, f64::min)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn abs(self) -> Self {
        self.map(f64::abs)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn ceil(self) -> Self {
        self.map(f64::ceil)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn floor(self) -> Self {
        self.map(f64::floor)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn copysign(self, sign: Self) -> Self {
        self.zip(sign, f64::copysign)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = sin_cos_each(&self.0);
        (Self(s), Self(c))
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn lt(self, o: Self) -> LaneMask<W> {
        self.cmp(o, |a, b| a < b)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn le(self, o: Self) -> LaneMask<W> {
        self.cmp(o, |a, b| a <= b)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn gt(self, o: Self) -> LaneMask<W> {
        self.cmp(o, |a, b| a > b)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn ge(self, o: Self) -> LaneMask<W> {
        self.cmp(o, |a, b| a >= b)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn ne(self, o: Self) -> LaneMask<W> {
        self.cmp(o, |a, b| a != b)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn select(m: LaneMask<W>, a: Self, b: Self) -> Self {
        Self(std::array::from_fn(|i| f64::from_bits((a.0[i].to_bits() & m.0[i]) | (b.0[i].to_bits() & !m.0[i]))))
    }
}

/// `f64::sin_cos` of every lane, out of line: each call of the scalar function clobbers every
/// vector register, so inside the SIMD code its callers keep their values across one call
/// instead of one per lane.
#[inline(never)]
fn sin_cos_each<const W: usize>(x: &[f64; W]) -> ([f64; W], [f64; W]) {
    let (mut s, mut c) = ([0.0; W], [0.0; W]);
    for i in 0..W {
        (s[i], c[i]) = x[i].sin_cos();
    }
    (s, c)
}

/// The batch's lane group.
pub type Wide = Lanes<WIDTH>;

/// `p[0] x^n + ... + p[n]` by Horner's rule.
#[cfg_attr(not(debug_assertions), inline(always))]
fn horner<L: Real>(x: L, p: &[f64]) -> L {
    p[1..].iter().fold(L::splat(p[0]), |acc, &c| acc * x + L::splat(c))
}

/// [`atan`] of one number: its one range's branch, out of line (as libm's: inlined into the
/// plant, six per derivative, they would crowd its registers).
#[inline(never)]
fn atan_one(x: f64) -> f64 {
    let a = x.abs();
    if a < TINY {
        // atan(x) = x to rounding (the lane form's `t + t r` rounds to `t`); a straight-running
        // tire's zero slip is the common case.
        return x;
    }
    let (t, y0, more) = if a > ATAN_T3P8 {
        (-(1.0 / a), std::f64::consts::FRAC_PI_2, ATAN_MOREBITS)
    } else if a > 0.66 {
        ((a - 1.0) / (a + 1.0), std::f64::consts::FRAC_PI_4, 0.5 * ATAN_MOREBITS)
    } else {
        (a, 0.0, 0.0)
    };
    atan_tail(x, t, y0, more)
}

/// [`sin`] of one number: its octant's polynomial, out of line likewise.
#[inline(never)]
fn sin_one(x: f64) -> f64 {
    let a = x.abs();
    let q = a * SIN_FOPI;
    if q.is_nan() || q >= 4.0e15 {
        // NaN, infinite or far out: the lanes' arithmetic, whose floors have no shortcut.
        return sin_select(x);
    }
    if a < TINY {
        // sin(x) = x to rounding, likewise (the lane form's sign: -0 gives +0).
        return if x < 0.0 { -a } else { a };
    }
    if q < 1.0 {
        // The first octant: no reduction (j = 0 leaves |x| as it is).
        let y = sin_tail(a, 0.0, false);
        return if x < 0.0 { -y } else { y };
    }
    // The octant by integers (the floors of the lane form, exact below 2^53).
    let mut j = q as u64;
    j += j & 1;
    let oct = j & 7;
    let flip = oct > 3;
    let y = sin_tail(a, j as f64, oct & 3 > 1);
    let s = if flip { -y } else { y };
    if x < 0.0 { -s } else { s }
}

/// Below this, `atan(x)` and `sin(x)` round to `x` (their cubic terms are under half an ulp).
const TINY: f64 = 1.0 / 134_217_728.0; // 2^-27

/// `4 / pi`: the sine's octant of `|x|` is `floor(|x| 4 / pi)` (Cephes' `FOPI`).
const SIN_FOPI: f64 = 1.273_239_544_735_162_7;
const ATAN_T3P8: f64 = 2.414_213_562_373_095; // tan(3 pi / 8)
#[allow(clippy::excessive_precision)] // Cephes' digits, as published
const ATAN_MOREBITS: f64 = 6.123233995736765886130e-17;

/// The arctangent, as a lane polynomial (Cephes' `atan`: three ranges, a (4, 5) rational
/// approximation; within 2 ulp of libm's): the friction tires' Magic Formula runs it in every
/// lane at once, where libm's would run lane by lane.
#[cfg_attr(not(debug_assertions), inline(always))]
pub fn atan<L: Real>(x: L) -> L {
    x.atan_poly()
}

/// The sine, as a lane polynomial (Cephes' `sin`: reduction by multiples of pi/4 in three
/// parts, degree-6 polynomials; within 2 ulp of libm's for |x| below 1e4).
#[cfg_attr(not(debug_assertions), inline(always))]
pub fn sin<L: Real>(x: L) -> L {
    x.sin_poly()
}

/// [`atan`] with every range computed and the lane's picked.
#[cfg_attr(not(debug_assertions), inline(always))]
fn atan_select<L: Real>(x: L) -> L {
    let a = x.abs();
    let big = a.gt(L::splat(ATAN_T3P8));
    let mid = !big & a.gt(L::splat(0.66));
    let one = L::splat(1.0);
    // The outer ranges' divisions only where a lane is in them: a tire's slip mostly is not.
    let t = if L::any(big | mid) { L::select(big, -(one / a), L::select(mid, (a - one) / (a + one), a)) } else { a };
    let y0 = L::select(big, L::splat(std::f64::consts::FRAC_PI_2), L::select(mid, L::splat(std::f64::consts::FRAC_PI_4), L::splat(0.0)));
    let more = L::select(big, L::splat(ATAN_MOREBITS), L::select(mid, L::splat(0.5 * ATAN_MOREBITS), L::splat(0.0)));
    atan_tail(x, t, y0, more)
}

/// [`atan`] of `x` from its range's reduced argument `t`, offset `y0` and correction `more`.
#[cfg_attr(not(debug_assertions), inline(always))]
#[allow(clippy::excessive_precision)] // Cephes' coefficients, as published
fn atan_tail<L: Real>(x: L, t: L, y0: L, more: L) -> L {
    const P: [f64; 5] = [-8.750608600031904122785e-1, -1.615753718733365076637e1, -7.500855792314704667340e1, -1.228866684490136173410e2, -6.485021904942025371773e1];
    const Q: [f64; 6] = [1.0, 2.485846490142306297962e1, 1.650270098316988542046e2, 4.328810604912902668951e2, 4.853903996359136964868e2, 1.945506571482613964425e2];
    let z = t * t;
    let r = z * horner(z, &P) / horner(z, &Q);
    let y = y0 + ((t * r + t) + more);
    y.copysign(x)
}

/// [`sin`] with both polynomials computed and the lane's picked.
#[cfg_attr(not(debug_assertions), inline(always))]
fn sin_select<L: Real>(x: L) -> L {
    let a = x.abs();
    let mut j = (a * L::splat(SIN_FOPI)).floor();
    // Map zeros to origin: an odd octant moves up to the next even one.
    let odd = (j - L::splat(2.0) * (j * L::splat(0.5)).floor()).gt(L::splat(0.5));
    j = L::select(odd, j + L::splat(1.0), j);
    let oct = j - L::splat(8.0) * (j * L::splat(0.125)).floor(); // j mod 8, in {0, 2, 4, 6}
    let flip = oct.gt(L::splat(3.0));
    let oct = L::select(flip, oct - L::splat(4.0), oct); // 0 or 2
    // The polynomial of each lane's octant, each only where a lane needs it: the sine's argument
    // in the Magic Formula is mostly below pi / 4, where every lane takes the sine's.
    let cosine = oct.gt(L::splat(1.0));
    let y = if !L::any(cosine) {
        sin_tail(a, j, false)
    } else if L::all(cosine) {
        sin_tail(a, j, true)
    } else {
        L::select(cosine, sin_tail(a, j, true), sin_tail(a, j, false))
    };
    // The sign: that of x, flipped in the lower half-turn.
    let s = L::select(flip, -y, y);
    L::select(x.lt(L::splat(0.0)), -s, s)
}

/// The cosine (`cosine`) or sine polynomial of `|x| = a` reduced by `j` eighths of a turn.
#[cfg_attr(not(debug_assertions), inline(always))]
#[allow(clippy::excessive_precision)] // Cephes' coefficients, as published
fn sin_tail<L: Real>(a: L, j: L, cosine: bool) -> L {
    const S: [f64; 6] = [1.58962301576546568060e-10, -2.50507477628578072866e-8, 2.75573136213857245213e-6, -1.98412698295895385996e-4, 8.33333333332211858878e-3, -1.66666666666666307295e-1];
    const C: [f64; 6] = [-1.13585365213876817300e-11, 2.08757008419747316778e-9, -2.75573141792967388112e-7, 2.48015872888517045348e-5, -1.38888888888730564116e-3, 4.16666666666665929218e-2];
    const DP1: f64 = 7.853_981_256_484_985e-1;
    const DP2: f64 = 3.774_894_707_930_798e-8;
    const DP3: f64 = 2.695_151_429_079_059_5e-15;
    let z = ((a - j * L::splat(DP1)) - j * L::splat(DP2)) - j * L::splat(DP3);
    let zz = z * z;
    if cosine { L::splat(1.0) - L::splat(0.5) * zz + zz * zz * horner(zz, &C) } else { z + z * (zz * horner(zz, &S)) }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
    }

    #[test]
    fn atan_and_sin_are_within_two_ulp_of_libm() {
        let mut worst = (0, 0);
        for k in -20_000..=20_000 {
            let x = k as f64 * 1.37e-3; // [-27, 27]
            worst.0 = worst.0.max(ulps(atan(x), x.atan()));
            let y = k as f64 * 2.0e-4; // [-4, 4]: the Magic Formula's range
            if y != 0.0 {
                worst.1 = worst.1.max(ulps(sin(y), y.sin()));
            }
        }
        assert!(worst.0 <= 2 && worst.1 <= 2, "{worst:?}");
        assert_eq!(atan(0.0), 0.0);
        assert_eq!(sin(0.0), 0.0);
        assert!((atan(1e300) - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
    }

    #[test]
    fn lanes_compute_what_the_scalar_computes_lane_by_lane() {
        let xs = Wide::from_fn(|i| i as f64 * 0.7 - 2.3);
        let (s, c) = xs.sin_cos();
        for i in 0..WIDTH {
            let x = xs.lane(i);
            assert_eq!(atan(xs).lane(i).to_bits(), atan(x).to_bits());
            assert_eq!(sin(xs).lane(i).to_bits(), sin(x).to_bits());
            assert_eq!((s.lane(i), c.lane(i)), x.sin_cos());
            assert_eq!(xs.clamp(Wide::splat(-1.0), Wide::splat(1.0)).lane(i), x.clamp(-1.0, 1.0));
            assert_eq!(xs.sgn().lane(i), if x > 0.0 { 1.0 } else if x < 0.0 { -1.0 } else { 0.0 });
        }
        // The lane form's atan and sin, lane by lane, against the scalar's bits.
        let agree = |xs: Wide| {
            let (a, s) = (atan(xs), sin(xs));
            for i in 0..WIDTH {
                assert_eq!(a.lane(i).to_bits(), atan(xs.lane(i)).to_bits(), "atan({})", xs.lane(i));
                assert_eq!(s.lane(i).to_bits(), sin(xs.lane(i)).to_bits(), "sin({})", xs.lane(i));
            }
        };
        // Every range and octant, and the far and non-finite ends: the one-lane branches give
        // the lane form's bits.
        for k in -3000..3000 {
            agree(Wide::from_fn(|i| (k * WIDTH as i64 + i as i64) as f64 * 0.0137));
        }
        // Lane groups wholly in one range or octant and mixed ones: each of the selection's paths
        // (the polynomials computed only where a lane needs them).
        let picks = [0.05, -0.3, 0.9, -1.7, 3.0, -20.0, 2.2, -5.5];
        for (a, b) in (0..picks.len()).flat_map(|a| (0..picks.len()).map(move |b| (a, b))) {
            agree(Wide::from_fn(|i| (if i < WIDTH / 2 { picks[a] } else { picks[b] }) * (1.0 + i as f64 * 1e-3)));
        }
        let ends = Wide::from_fn(|i| [1e17, -3e16, f64::INFINITY, f64::NAN, -0.0, 1e-300, 5e15, -f64::INFINITY][i]);
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
        let (a, s) = (atan(ends), sin(ends));
        for i in 0..WIDTH {
            assert!(same(a.lane(i), atan(ends.lane(i))), "atan({})", ends.lane(i));
            assert!(same(s.lane(i), sin(ends.lane(i))), "sin({})", ends.lane(i));
        }
        assert!(f64::NAN.clamp(0.0, 1.0).is_nan() && Real::clamp(f64::NAN, 0.0, 1.0).is_nan());
        assert_eq!(Real::sgn(f64::NAN), 0.0);
    }
}
