//! A fast `atan2` for the resampling hot loop, accurate to ~1e-11 rad.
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
