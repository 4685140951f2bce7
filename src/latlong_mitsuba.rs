//! The lat-long (equirectangular) parametrization exactly as Mitsuba 3's `envmap` emitter
//! uses it, so that lookups here agree with Mitsuba's own evaluation.
//!
//! # Convention (written once here; verified in `docs/mitsuba.md` and pinned by
//! `tests/test_against_mitsuba.py`)
//! World space, +Y up. `θ = π v` is measured from +Y, `φ = 2π u`:
//! `d(u, v) = (sin φ sin θ, cos θ, -cos φ sin θ)`, inversely `u = atan2(dx, -dz) / 2π (mod 1)`,
//! `v = acos(dy) / π`. So row 0 (top) is +Y; `u = 0` (the left/right edge, the seam) is -Z,
//! `u = ¼` is +X, the image centre `u = ½` is +Z, `u = ¾` is -X.
//!
//! Pixel rule (Mitsuba's, which differs between the axes): **u is texel-centred and
//! periodic**, `x = u·W - ½` wrapping around; **v is align-corners**, `y = v·(H - 1)`, so row 0
//! lies exactly on +Y and row H-1 exactly on -Y (clamped). Lookup is bilinear, nothing else.

use crate::fastmath;
use crate::image::{ImageView, Wrap};
use std::f64::consts::{FRAC_1_PI, PI, TAU};

/// 1/2π: multiplying by it is a few times cheaper than dividing by 2π (one rounding more).
const INV_TAU: f64 = 0.5 * FRAC_1_PI;

/// Lat-long coordinates of direction `d` (any positive length: both angles are computed
/// with `atan2`, which is scale-invariant, so no normalisation is needed). `u ∈ [0, 1)`,
/// `v ∈ [0, 1]`. `None` for a zero or non-finite `d`. `v = atan2(√(x²+z²), y)/π` is accurate
/// at the poles, where `acos(y)` is not; at an exact pole `u = 0`, as in Mitsuba.
#[inline]
pub fn latlong_uv(d: [f64; 3]) -> Option<[f64; 2]> {
    uv_with(d, f64::atan2)
}

/// [`latlong_uv`] with the fast `atan2` of [`crate::fastmath`] (within 2e-11 rad, i.e. 3e-8
/// texels of a 16k-wide panorama): what lookups use in their hot loops.
#[inline]
pub fn latlong_uv_fast(d: [f64; 3]) -> Option<[f64; 2]> {
    uv_with(d, fastmath::atan2)
}

#[inline]
fn uv_with(d: [f64; 3], atan2: impl Fn(f64, f64) -> f64) -> Option<[f64; 2]> {
    let [x, y, z] = d;
    if !(x.is_finite() && y.is_finite() && z.is_finite()) {
        return None;
    }
    // At an exact pole Mitsuba reads u = 0 (the seam) whatever the signs of the zeros
    // (checked in llvm_ad_rgb and scalar_rgb); atan2(±0, -0) would give u = ½ here.
    if x == 0.0 && z == 0.0 {
        return match y.partial_cmp(&0.0) {
            Some(std::cmp::Ordering::Greater) => Some([0.0, 0.0]),
            Some(std::cmp::Ordering::Less) => Some([0.0, 1.0]),
            _ => None,
        };
    }
    let mut u = atan2(x, -z) * INV_TAU;
    if u < 0.0 {
        u += 1.0;
    }
    if u >= 1.0 {
        u -= 1.0;
    }
    // Plain sqrt in the common range. Outside it all three components are first divided by
    // the largest (exact enough: one rounding each), so 1e-200 or 1e200 components neither
    // under- nor overflow, and subnormal ones do not lose their few bits in √(x²+z²).
    let a = x.abs().max(y.abs()).max(z.abs());
    let (xs, ys, zs) = if a > 1e-150 && a < 1e150 {
        (x, y, z)
    } else {
        (x / a, y / a, z / a)
    };
    let rxz = (xs * xs + zs * zs).sqrt();
    let v = atan2(rxz, ys) * FRAC_1_PI;
    Some([u, v])
}

/// [`latlong_uv_fast`] without branches, for batched loops that LLVM vectorises: returns
/// `(u, v, ok)`, where `ok` says the direction is in the common case — finite, and
/// `max(|x|, |z|)` within `(1e-150, 1e150)`, so off the exact poles and needing no `hypot`.
/// Where `ok` holds, `(u, v)` are bit-identical to [`latlong_uv_fast`]'s (the same operations
/// in the same order, ifs turned into selects); elsewhere they are unspecified and the caller
/// must use [`latlong_uv_fast`].
#[inline]
pub fn latlong_uv_lanes(x: f64, y: f64, z: f64) -> (f64, f64, bool) {
    let u = wrap_u(fastmath::atan2(x, -z) * INV_TAU);
    let v = fastmath::atan2((x * x + z * z).sqrt(), y) * FRAC_1_PI;
    (u, v, lanes_ok(x, y, z))
}

/// The common case of the `*_lanes` forms: finite, `max(|x|, |z|)` within `(1e-150, 1e150)`.
#[inline]
fn lanes_ok(x: f64, y: f64, z: f64) -> bool {
    let a = x.abs().max(z.abs());
    // `max` drops NaN, so finiteness is checked apart; in range implies x, z not both zero.
    a > 1e-150 && a < 1e150 && x.is_finite() && y.is_finite() && z.is_finite()
}

/// `u = atan2(..)/2π` folded into `[0, 1)` by selects (no branch).
#[inline]
fn wrap_u(u: f64) -> f64 {
    let u = if u < 0.0 { u + 1.0 } else { u };
    if u >= 1.0 {
        u - 1.0
    } else {
        u
    }
}

/// [`latlong_uv_lanes`] of `d = (x, y, z)` and of `e = (s₀x, s₁y, s₂z)` (each `sᵢ = ±1`) at
/// once: `(u_d, v_d, u_e, v_e, ok)`, the same bits as two calls, `ok` the same for both. The
/// two directions have the same component magnitudes, so the parts of both `atan2` that see
/// only magnitudes (the divisions and polynomials, [`fastmath::atan2_abs`]) are computed
/// once: opposite cube faces are such pairs.
#[inline]
pub fn latlong_uv_lanes_pair(x: f64, y: f64, z: f64, s: [f64; 3]) -> (f64, f64, f64, f64, bool) {
    let ok = lanes_ok(x, y, z);
    let (xe, ye, ze) = (s[0] * x, s[1] * y, s[2] * z);
    // atan2(x, -z) of both: |x| and |-z| are shared.
    let tu = fastmath::atan2_abs(x.abs(), (-z).abs());
    let ud = wrap_u(fastmath::atan2_signs(tu, x, -z) * INV_TAU);
    let ue = wrap_u(fastmath::atan2_signs(tu, xe, -ze) * INV_TAU);
    // atan2(√(x² + z²), y) of both: (±x)² is x² exactly, and |±y| is |y|.
    let rxz = (x * x + z * z).sqrt();
    let tv = fastmath::atan2_abs(rxz.abs(), y.abs());
    let vd = fastmath::atan2_signs(tv, rxz, y) * FRAC_1_PI;
    let ve = fastmath::atan2_signs(tv, rxz, ye) * FRAC_1_PI;
    (ud, vd, ue, ve, ok)
}

/// The unit direction at lat-long coordinates `uv`; `None` for non-finite input.
#[inline]
pub fn latlong_dir(uv: [f64; 2]) -> Option<[f64; 3]> {
    if !(uv[0].is_finite() && uv[1].is_finite()) {
        return None;
    }
    let (sp, cp) = (TAU * uv[0]).sin_cos();
    let (st, ct) = (PI * uv[1]).sin_cos();
    Some([sp * st, ct, -cp * st])
}

/// Bilinear lookup of `env` (a lat-long image) in direction `d` with Mitsuba's pixel rule.
/// Returns false (leaving `out` untouched) for a zero or non-finite direction.
#[inline]
pub fn latlong_lookup(env: &ImageView<'_>, d: [f64; 3], out: &mut [f32]) -> bool {
    let Some(uv) = latlong_uv_fast(d) else {
        return false;
    };
    latlong_lookup_uv(env, uv, out);
    true
}

/// The bilinear lookup of [`latlong_lookup`] at lat-long coordinates `uv` (from
/// [`latlong_uv_fast`] or, where its `ok` holds, [`latlong_uv_lanes`]): Mitsuba's pixel rule.
#[inline]
pub fn latlong_lookup_uv(env: &ImageView<'_>, uv: [f64; 2], out: &mut [f32]) {
    let x = uv[0] * env.width as f64 - 0.5;
    let y = uv[1] * (env.height as f64 - 1.0);
    if env.channels == 3 {
        // The RGB case inlined with its wrap modes folded (same values as `bilinear`).
        out[..3].copy_from_slice(&env.bilinear3(x, y, Wrap::Repeat, Wrap::Clamp));
        return;
    }
    env.bilinear(x, y, Wrap::Repeat, Wrap::Clamp, out);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        // 1e-12: a few f64 roundings in sin/cos/atan2 on unit values.
        (0..3).all(|k| (a[k] - b[k]).abs() < 1e-12)
    }

    #[test]
    fn axes_follow_mitsubas_convention() {
        assert!(close(latlong_dir([0.0, 0.5]).unwrap(), [0.0, 0.0, -1.0]));
        assert!(close(latlong_dir([0.25, 0.5]).unwrap(), [1.0, 0.0, 0.0]));
        assert!(close(latlong_dir([0.5, 0.5]).unwrap(), [0.0, 0.0, 1.0]));
        assert!(close(latlong_dir([0.75, 0.5]).unwrap(), [-1.0, 0.0, 0.0]));
        assert!(close(latlong_dir([0.1, 0.0]).unwrap(), [0.0, 1.0, 0.0]));
        let uv = latlong_uv([1.0, 0.0, 0.0]).unwrap();
        assert!((uv[0] - 0.25).abs() < 1e-15 && (uv[1] - 0.5).abs() < 1e-15);
    }

    #[test]
    fn exact_poles_read_the_seam_whatever_the_sign_of_zero() {
        for (x, z) in [(0.0, 0.0), (-0.0, 0.0), (0.0, -0.0), (-0.0, -0.0)] {
            assert_eq!(latlong_uv([x, 1.0, z]).unwrap(), [0.0, 0.0]);
            assert_eq!(latlong_uv([x, -2.0, z]).unwrap(), [0.0, 1.0]);
        }
    }

    #[test]
    fn round_trip() {
        for i in 0..50 {
            for j in 1..50 {
                let uv = [i as f64 / 50.0, j as f64 / 50.0];
                let back = latlong_uv(latlong_dir(uv).unwrap()).unwrap();
                // 1e-12: f64 trig round trip, away from the poles (j ≥ 1).
                let du = (back[0] - uv[0]).abs();
                assert!(du.min(1.0 - du) < 1e-12 && (back[1] - uv[1]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn the_pair_form_is_two_single_calls_bit_for_bit() {
        let mut dirs: Vec<[f64; 3]> = (0..3000)
            .map(|k| {
                let a = k as f64 * 0.618_034;
                let b = (k as f64 * 0.754_877).sin();
                [a.cos() * 3.0, b, a.sin() * -2.0]
            })
            .collect();
        dirs.extend([
            [0.0, 1.0, 0.0],
            [-0.0, -1.0, 0.5],
            [0.5, 0.0, -0.0],
            [1.0, 1.0, 1.0],
            [1e-200, 1.0, 0.0],
            [f64::NAN, 0.0, 1.0],
        ]);
        let bits = |a: (f64, f64, bool)| (a.0.to_bits(), a.1.to_bits(), a.2);
        for d in dirs {
            for k in 0..8 {
                let s = [0, 1, 2].map(|i| if k >> i & 1 == 1 { -1.0 } else { 1.0 });
                let (ud, vd, ue, ve, ok) = latlong_uv_lanes_pair(d[0], d[1], d[2], s);
                let want_d = latlong_uv_lanes(d[0], d[1], d[2]);
                let want_e = latlong_uv_lanes(s[0] * d[0], s[1] * d[1], s[2] * d[2]);
                assert_eq!(bits((ud, vd, ok)), bits(want_d), "{d:?} {s:?}");
                if ok {
                    assert_eq!(bits((ue, ve, ok)), bits(want_e), "{d:?} {s:?}");
                }
            }
        }
    }

    #[test]
    fn pixel_rule_u_texel_centred_v_align_corners() {
        // A 4×3 ramp: value = column + 10·row.
        let w = 4;
        let h = 3;
        let data: Vec<f32> = (0..h)
            .flat_map(|j| (0..w).map(move |i| (i + 10 * j) as f32))
            .collect();
        let env = ImageView::new(w, h, 1, &data).unwrap();
        let mut out = [0.0];
        // Column 1's centre is u = 1.5/4; row 1 (the middle row) is exactly the equator.
        assert!(latlong_lookup(
            &env,
            latlong_dir([1.5 / 4.0, 0.5]).unwrap(),
            &mut out
        ));
        // 1e-5: f32 result of a bilinear blend whose weights are exact up to trig rounding.
        assert!((out[0] - 11.0).abs() < 1e-5, "{}", out[0]);
        // Row 0 lies exactly on +Y: the pole reads row 0 only.
        latlong_lookup(&env, latlong_dir([1.5 / 4.0, 0.0]).unwrap(), &mut out);
        assert!(out[0] < 4.0);
        // The seam: u = 0 is halfway between the last and the first column.
        latlong_lookup(&env, latlong_dir([0.0, 1.0]).unwrap(), &mut out);
        assert!((out[0] - 21.5).abs() < 1e-4, "{}", out[0]);
    }
}
