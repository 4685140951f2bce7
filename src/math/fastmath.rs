//! A fast `atan2` for the resampling hot loop, accurate to ~1e-11 rad, a branch-free
//! `sin_cos` on `[0, π/2]` accurate to an ulp of 1 ([`sin_cos_quarter`]) and a branch-free
//! `log2` accurate to a few ulps ([`log2`]).
//!
//! Lat-long lookups need two `atan2` per sample and the standard library's is the largest
//! cost of a sphere-map build. This one reduces the argument to `|a| ≤ tan(π/8)` (octant
//! swap, then `atan(a) = π/4 + atan((a-1)/(a+1))`) and evaluates an odd polynomial of degree 13
//! there, with one division and selects instead of branches (the octant of a random direction
//! is unpredictable). The coefficients were fitted for this project (iteratively reweighted
//! least squares towards minimax on [0, tan π/8], numpy; measured maximum error 8.4e-12 rad);
//! the test below measures the error against `f64::atan2`. A 1e-11 rad error moves a lookup in
//! a 16k-wide panorama by 3e-8 texels.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

const TAN_PI_8: f64 = 0.414_213_562_373_095_03;
#[allow(clippy::excessive_precision)] // printed at 17 digits by the fit; f64 rounds them.
const C: [f64; 7] = [
    9.999_999_999_798_334_65e-1,
    -3.333_333_215_744_048_73e-1,
    1.999_988_790_845_181_05e-1,
    -1.428_168_923_262_214_67e-1,
    1.104_161_583_794_292_52e-1,
    -8.462_018_920_518_801_78e-2,
    4.718_650_054_449_908_40e-2,
];

/// `atan(n/d)` for `0 ≤ n ≤ d`, `d > 0`, with one division: above `tan(π/8)` the reduction
/// `atan(a) = π/4 + atan((a-1)/(a+1))` is taken directly as `(n-d)/(n+d)`.
#[inline]
fn atan_ratio(n: f64, d: f64) -> f64 {
    let big = n > TAN_PI_8 * d;
    let num = if big { n - d } else { n };
    let den = if big { n + d } else { d };
    let base = if big { FRAC_PI_4 } else { 0.0 };
    let x = num / den;
    let z = x * x;
    // Plain multiply-adds: `mul_add` is a slow library call on targets built without FMA.
    let p = ((((((C[6] * z + C[5]) * z + C[4]) * z + C[3]) * z + C[2]) * z + C[1]) * z) + C[0];
    base + x * p
}

/// `floor(x)` as an integer for |x| < 2⁶³, without the library call `f64::floor` becomes on
/// targets built without SSE4.1.
#[inline]
pub fn floor_i64(x: f64) -> i64 {
    let k = x as i64;
    if (k as f64) > x {
        k - 1
    } else {
        k
    }
}

/// `atan2(y, x)` in (-π, π], for finite arguments not both zero (the caller handles (0, 0)).
#[inline]
pub fn atan2(y: f64, x: f64) -> f64 {
    atan2_signs(atan2_abs(y.abs(), x.abs()), y, x)
}

/// The first half of [`atan2`]: the angle of `(|x|, |y|)`, in `[0, π/2]`, from `ay = |y|`
/// and `ax = |x|`. It depends on the magnitudes only, so directions that differ in signs
/// alone can share it (the lat-long → cube kernel does, for opposite cube faces).
#[inline]
pub fn atan2_abs(ay: f64, ax: f64) -> f64 {
    let swap = ay > ax;
    // min/max rather than a swap, and the sign of x by a float comparison rather than a bit
    // test: the same values, in forms that stay branch-free and vectorise under SSE2 (which
    // has no 64-bit integer comparison).
    let t = atan_ratio(ay.min(ax), ay.max(ax));
    if swap {
        FRAC_PI_2 - t
    } else {
        t
    }
}

/// The second half of [`atan2`]: the angle `t` of `(|x|, |y|)` ([`atan2_abs`]) moved into the
/// quadrant of `(x, y)`.
#[inline]
pub fn atan2_signs(t: f64, y: f64, x: f64) -> f64 {
    let r = if 1.0_f64.copysign(x) < 0.0 { PI - t } else { t };
    // The sign of y, zeros included: atan2(-0, -1) = -π and atan2(-0, 1) = -0, as in libm.
    r.copysign(y)
}

/// `1/k!` for the odd `k` of sine's Taylor series (3..=17) and the even `k` of cosine's
/// (2..=16).
const SIN_C: [f64; 8] = [
    -1.0 / 6.0,
    1.0 / 120.0,
    -1.0 / 5040.0,
    1.0 / 362_880.0,
    -1.0 / 39_916_800.0,
    1.0 / 6_227_020_800.0,
    -1.0 / 1_307_674_368_000.0,
    1.0 / 355_687_428_096_000.0,
];
const COS_C: [f64; 8] = [
    -1.0 / 2.0,
    1.0 / 24.0,
    -1.0 / 720.0,
    1.0 / 40_320.0,
    -1.0 / 3_628_800.0,
    1.0 / 479_001_600.0,
    -1.0 / 87_178_291_200.0,
    1.0 / 20_922_789_888_000.0,
];

/// `(sin φ, cos φ)` for `φ` in `[0, π/2]`, without branches or a library call, so that a
/// loop over many angles vectorises (the equal-area octahedral map's decode, the prefilters'
/// source build). Reduced to `x = min(φ, π/2 - φ) ≤ π/4`, where the Taylor series of sine to
/// degree 17 and of cosine to degree 16 are truncated below 1e-19; the two swap for `φ > π/4`.
/// Measured against the standard library: within 1.1e-16 (the test below), an ulp of 1.
#[inline]
pub fn sin_cos_quarter(phi: f64) -> (f64, f64) {
    let upper = phi > FRAC_PI_4;
    let x = if upper { FRAC_PI_2 - phi } else { phi };
    let z = x * x;
    let ps = ((((((SIN_C[7] * z + SIN_C[6]) * z + SIN_C[5]) * z + SIN_C[4]) * z + SIN_C[3]) * z
        + SIN_C[2])
        * z
        + SIN_C[1])
        * z
        + SIN_C[0];
    let s = x + x * z * ps;
    let pc = ((((((COS_C[7] * z + COS_C[6]) * z + COS_C[5]) * z + COS_C[4]) * z + COS_C[3]) * z
        + COS_C[2])
        * z
        + COS_C[1])
        * z
        + COS_C[0];
    let c = 1.0 + z * pc;
    if upper {
        (c, s)
    } else {
        (s, c)
    }
}

/// `log2(x)` for a positive normal `x`, without branches or a library call, so that a loop
/// over many values vectorises (the ball prefilter's mip level per sample). `x = 2^e · f`
/// with `f ∈ [√½, √2)` (from the bits), then `log2 f = (2/ln 2) atanh(s)`, `s = (f-1)/(f+1)`,
/// `|s| ≤ 0.1716`, by its odd series to `s¹⁹` (the next term is below 1e-17). Measured against
/// the standard library: within one ulp of the result on `[1e-300, 1e300]` (the test below).
/// Zero, subnormals, infinities and NaN give unspecified finite or NaN values.
#[inline]
pub fn log2(x: f64) -> f64 {
    let bits = x.to_bits();
    let e = ((bits >> 52) & 0x7ff) as i64 - 1023;
    let f = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    let big = f > std::f64::consts::SQRT_2;
    let f = if big { 0.5 * f } else { f };
    let e = if big { e + 1 } else { e } as f64;
    let s = (f - 1.0) / (f + 1.0);
    let z = s * s;
    let mut p = 1.0 / 19.0;
    for k in (0..9).rev() {
        p = p * z + 1.0 / (2 * k + 1) as f64;
    }
    e + 2.0 * std::f64::consts::LOG2_E * s * p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sin_cos_quarter_matches_std_to_a_few_ulp() {
        let n = 200_000;
        let mut worst = 0.0_f64;
        let ends = [0.0, 1e-300, 1e-8, FRAC_PI_4, FRAC_PI_2, FRAC_PI_2 - 1e-12];
        let grid = (0..=n).map(|i| FRAC_PI_2 * i as f64 / n as f64);
        for phi in grid.chain(ends) {
            let (s, c) = sin_cos_quarter(phi);
            let (ws, wc) = phi.sin_cos();
            worst = worst.max((s - ws).abs()).max((c - wc).abs());
        }
        // 2.3e-16: one ulp of 1 (measured 1.1e-16: the Horner sums and π/2 - φ round a few
        // times, each within half an ulp of a value below 1).
        assert!(worst <= 2.3e-16, "worst {worst:e}");
        assert_eq!(sin_cos_quarter(0.0), (0.0, 1.0));
    }

    #[test]
    fn floor_matches_std() {
        for x in [
            -2.5,
            -2.0,
            -0.5,
            -0.0,
            0.0,
            0.3,
            1.0,
            7.99,
            -1e-300,
            1e15 + 0.5,
        ] {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
        }
    }

    #[test]
    fn matches_std_atan2_to_2e_11() {
        let mut worst = 0.0_f64;
        let n = 2000;
        for i in 0..n {
            let a = std::f64::consts::TAU * (i as f64 + 0.37) / n as f64;
            for r in [1e-300, 1e-5, 1.0, 3.5e7, 1e300] {
                let (y, x) = (r * a.sin(), r * a.cos());
                worst = worst.max((atan2(y, x) - y.atan2(x)).abs());
            }
        }
        for (y, x) in [
            (0.0, 1.0),
            (0.0, -1.0),
            (1.0, 0.0),
            (-1.0, 0.0),
            (-0.0, -1.0),
            (1.0, 1.0),
        ] {
            worst = worst.max((atan2(y, x) - f64::atan2(y, x)).abs());
        }
        // 2e-11 rad: the fitted polynomial's measured maximum error is 8.4e-12 on the reduced
        // interval; the reductions add a few f64 roundings of π/4 and π/2.
        assert!(worst < 2e-11, "worst {worst:e}");
    }

    #[test]
    fn log2_is_within_a_few_ulps_of_the_standard_librarys() {
        // In ulps of the result (at least one of 1.0: near x = 1 the value is near 0).
        let ulps = |x: f64| {
            let (a, b) = (log2(x), x.log2());
            (a - b).abs() / (b.abs().max(1.0) * f64::EPSILON)
        };
        let mut worst = 0.0_f64;
        for k in 0..200_000 {
            let [a, _] = crate::math::rng::hammersley(k, 200_000);
            worst = worst.max(ulps(10f64.powf(-300.0 + 600.0 * a)));
            worst = worst.max(ulps(0.5 + 1.5 * a)); // [½, 2) finely: the series' range
        }
        for x in [
            1.0,
            2.0,
            0.5,
            std::f64::consts::SQRT_2,
            3.0,
            1e-300,
            1e300,
            f64::MIN_POSITIVE,
        ] {
            worst = worst.max(ulps(x));
        }
        // 4 ulps: measured 1 (the series' truncation is below 1e-17; the rest is rounding of
        // s and of the final sum). A wrong series coefficient fails it.
        assert!(worst <= 4.0, "{worst} ulps");
    }
}
