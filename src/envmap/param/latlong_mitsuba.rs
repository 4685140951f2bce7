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

use super::{Dirs, Parametrization, Pixels};
use crate::image::{ImageView, Wrap};
use crate::math::fastmath;
use glam::{DVec2, DVec3};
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

/// [`latlong_uv`] with the fast `atan2` of [`crate::math::fastmath`] (within 2e-11 rad, i.e. 3e-8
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
    let u = u_of_angle(fastmath::atan2(x, -z));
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

/// LatLongMitsuba's `u` of the angle `a = atan2(x, -z)`: `a/2π` folded into `[0, 1)` by
/// selects (no branch). The lanes forms here and `convert::cube_upright` share it.
#[inline]
pub(crate) fn u_of_angle(a: f64) -> f64 {
    wrap_u(a * INV_TAU)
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
    let ud = u_of_angle(fastmath::atan2_signs(tu, x, -z));
    let ue = u_of_angle(fastmath::atan2_signs(tu, xe, -ze));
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

// ---------------------------------------------------------------------------------------
// Mitsuba's lat-long envmap as a `Parametrization` (`Kind::LatLongMitsuba`): one 2N×N face,
// world space, with the convention and its pixel rule documented above.

/// Mitsuba's `envmap`: u texel-centred and periodic (`x = u·W - ½`), v align-corners
/// (`y = v·(H - 1)`); a texel past a pole (`y < 0` or `y > H - 1`) shows no direction.
#[derive(Clone, Copy, Debug, Default)]
pub struct LatLongMitsuba;

impl Parametrization for LatLongMitsuba {
    fn name(&self) -> &'static str {
        "latlong_mitsuba"
    }
    fn faces(&self) -> usize {
        1
    }
    fn face_dims(&self, n: usize) -> (usize, usize) {
        (2 * n, n)
    }
    fn dir_to_pixel(&self, d: DVec3, dims: (usize, usize)) -> Option<(usize, DVec2)> {
        let [u, v] = latlong_uv_fast(d.to_array())?;
        Some((
            0,
            DVec2::new(u * dims.0 as f64 - 0.5, v * (dims.1 as f64 - 1.0)),
        ))
    }
    fn dir_to_pixel_batch(&self, d: &Dirs, dims: (usize, usize), out: &mut Pixels) {
        // One branch-free pass over the common case (see latlong_uv_lanes), then the rare
        // directions it leaves out (exact poles, non-finite, extreme magnitudes) one by one.
        let (w, hm1) = (dims.0 as f64, dims.1 as f64 - 1.0);
        out.resize(d.len());
        out.face.fill(0);
        let n = d.len();
        // Slices of one length up front: the loop then has no bounds checks and vectorises.
        let (xs, ys, zs) = (&d.x[..n], &d.y[..n], &d.z[..n]);
        let (px, py) = (&mut out.x[..n], &mut out.y[..n]);
        let all_ok = uv_pass(xs, ys, zs, px, py, w, hm1);
        out.ok.fill(true);
        if !all_ok {
            for i in 0..d.len() {
                if !latlong_uv_lanes(d.x[i], d.y[i], d.z[i]).2 {
                    out.set(i, self.dir_to_pixel(d.get(i), dims));
                }
            }
        }
    }
    fn pixel_to_dir(&self, _face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3> {
        let u = (p.x + 0.5) / dims.0 as f64;
        let v = p.y / (dims.1 as f64 - 1.0);
        if !(0.0..=1.0).contains(&v) {
            return None;
        }
        latlong_dir([u, v]).map(DVec3::from)
    }
    fn pixel_to_dir_nearest(&self, _face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3> {
        let u = (p.x + 0.5) / dims.0 as f64;
        let v = (p.y / (dims.1 as f64 - 1.0)).clamp(0.0, 1.0);
        latlong_dir([u, v]).map(DVec3::from)
    }
    fn wrap(&self) -> (Wrap, Wrap) {
        (Wrap::Repeat, Wrap::Clamp)
    }
}

/// The branch-free pass of `dir_to_pixel_batch`: pixel coordinates of every direction and
/// whether all were in the common case. Compiled twice, the second time for AVX2 (4 f64
/// lanes instead of SSE2's 2) and chosen at run time; the values are bit-identical, since
/// neither build contracts into FMA (Rust never does implicitly) and both use the same ops
/// (pinned by a test). Measured: lat-long → cube 512² faces, 66.7 vs 80.0 ms (median of 15,
/// interleaved, one run).
fn uv_pass(
    xs: &[f64],
    ys: &[f64],
    zs: &[f64],
    px: &mut [f64],
    py: &mut [f64],
    w: f64,
    hm1: f64,
) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::math::simd::Level::detect() >= crate::math::simd::Level::Avx2 {
            // SAFETY: the CPU supports AVX2 (Level::detect chose it only where it does).
            return unsafe { uv_pass_avx2(xs, ys, zs, px, py, w, hm1) };
        }
    }
    uv_pass_generic(xs, ys, zs, px, py, w, hm1)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn uv_pass_avx2(
    xs: &[f64],
    ys: &[f64],
    zs: &[f64],
    px: &mut [f64],
    py: &mut [f64],
    w: f64,
    hm1: f64,
) -> bool {
    uv_pass_generic(xs, ys, zs, px, py, w, hm1)
}

// Always inlined, so that each caller's target features (AVX2 or not) compile the loop.
#[allow(clippy::inline_always)]
#[inline(always)]
fn uv_pass_generic(
    xs: &[f64],
    ys: &[f64],
    zs: &[f64],
    px: &mut [f64],
    py: &mut [f64],
    w: f64,
    hm1: f64,
) -> bool {
    let n = xs
        .len()
        .min(ys.len())
        .min(zs.len())
        .min(px.len())
        .min(py.len());
    let (xs, ys, zs, px, py) = (&xs[..n], &ys[..n], &zs[..n], &mut px[..n], &mut py[..n]);
    let mut all_ok = true;
    for i in 0..n {
        let (u, v, ok) = latlong_uv_lanes(xs[i], ys[i], zs[i]);
        px[i] = u * w - 0.5;
        py[i] = v * hm1;
        all_ok &= ok;
    }
    all_ok
}

#[cfg(test)]
mod parametrization_tests {
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_pass_is_bit_identical_to_the_generic_pass() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return; // nothing to compare on this CPU: the generic pass is the only one
        }
        // Directions over the sphere, poles, signed zeros and huge/tiny magnitudes.
        let mut d: Vec<[f64; 3]> = (0..4096)
            .map(|k| {
                let a = k as f64 * 0.618_034;
                let b = (k as f64 * 0.754_877).sin();
                [a.cos() * 3.0, b, a.sin() * -2.0]
            })
            .collect();
        d.extend([
            [0.0, 1.0, 0.0],
            [-0.0, -1.0, 0.0],
            [1e-200, 1.0, 0.0],
            [1e200, 0.0, -1e200],
        ]);
        let xs: Vec<f64> = d.iter().map(|v| v[0]).collect();
        let ys: Vec<f64> = d.iter().map(|v| v[1]).collect();
        let zs: Vec<f64> = d.iter().map(|v| v[2]).collect();
        let n = d.len();
        let (mut a, mut b, mut c, mut e) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let ok1 = uv_pass_generic(&xs, &ys, &zs, &mut a, &mut b, 1024.0, 511.0);
        // SAFETY: AVX2 is present (checked above).
        let ok2 = unsafe { uv_pass_avx2(&xs, &ys, &zs, &mut c, &mut e, 1024.0, 511.0) };
        assert_eq!(ok1, ok2);
        for k in 0..n {
            assert_eq!(a[k].to_bits(), c[k].to_bits(), "{:?}", d[k]);
            assert_eq!(b[k].to_bits(), e[k].to_bits(), "{:?}", d[k]);
        }
    }

    use super::super::tests::{fibonacci, max_round_trip, round_trip_tol, straddle};
    use super::*;

    const H: usize = 32;

    #[test]
    fn axes_land_on_the_documented_pixels() {
        let dims = LatLongMitsuba.face_dims(H);
        let (w, h) = (dims.0 as f64, dims.1 as f64);
        let mid = (h - 1.0) / 2.0;
        let cases = [
            (-DVec3::Z, DVec2::new(-0.5, mid)),
            (DVec3::X, DVec2::new(w / 4.0 - 0.5, mid)),
            (DVec3::Z, DVec2::new(w / 2.0 - 0.5, mid)),
            (-DVec3::X, DVec2::new(3.0 * w / 4.0 - 0.5, mid)),
            (DVec3::Y, DVec2::new(-0.5, 0.0)),
            (-DVec3::Y, DVec2::new(-0.5, h - 1.0)),
        ];
        for (d, p) in cases {
            let (f, q) = LatLongMitsuba.dir_to_pixel(d, dims).unwrap();
            // 1e-9 px: the fast atan2's 2e-11 rad error times W/2π px per radian.
            assert!(f == 0 && q.distance(p) < 1e-9, "{d}: {q} vs {p}");
        }
    }

    #[test]
    fn round_trip_from_directions() {
        let dims = LatLongMitsuba.face_dims(H);
        let mut dirs = fibonacci(20_000);
        // The seam meridian (x = ±0, z < 0) and the poles.
        for k in 1..64 {
            let (s, c) = (std::f64::consts::PI * k as f64 / 64.0).sin_cos();
            dirs.extend([DVec3::new(0.0, c, -s), DVec3::new(-0.0, c, -s)]);
        }
        dirs.extend([DVec3::Y, -DVec3::Y]);
        let worst = max_round_trip(&LatLongMitsuba, &dirs, dims);
        assert!(
            worst < round_trip_tol("latlong_mitsuba"),
            "worst {worst:e} rad"
        );
    }

    #[test]
    fn the_batch_matches_dir_to_pixel_bit_for_bit() {
        let dims = LatLongMitsuba.face_dims(H);
        let mut dirs = fibonacci(999);
        // The cases the branch-free pass leaves to the scalar one, and signed zeros.
        dirs.extend([
            DVec3::Y,
            -DVec3::Y,
            DVec3::new(-0.0, 2.0, 0.0),
            DVec3::new(0.0, -1.0, -0.0),
            DVec3::new(-0.0, 0.5, -1.0),
            DVec3::new(1e-200, 1.0, 1e-200),
            DVec3::new(1e200, 1.0, -1e200),
            DVec3::new(f64::NAN, 0.0, 1.0),
            DVec3::new(0.0, f64::INFINITY, 1.0),
            DVec3::ZERO,
        ]);
        let mut batch = Dirs::default();
        for &d in &dirs {
            batch.push(d);
        }
        let mut out = Pixels::default();
        LatLongMitsuba.dir_to_pixel_batch(&batch, dims, &mut out);
        for (i, &d) in dirs.iter().enumerate() {
            let want = LatLongMitsuba.dir_to_pixel(d, dims);
            let got = out.ok[i].then(|| (out.face[i], DVec2::new(out.x[i], out.y[i])));
            assert_eq!(got, want, "{d}");
        }
    }

    #[test]
    fn the_seam_u0_matches_across_the_wrap() {
        // Either side of the -Z meridian: x at -½ and at W - ½, which Wrap::Repeat joins.
        let dims = LatLongMitsuba.face_dims(H);
        let w = dims.0 as f64;
        let eps = 1e-7;
        for k in 1..200 {
            let th = std::f64::consts::PI * k as f64 / 200.0;
            let d = DVec3::new(0.0, th.cos(), -th.sin());
            let s = straddle(&LatLongMitsuba, d, DVec3::X, eps, dims);
            // 10·ε·W px over sin θ: the map spans W/2π px per radian of φ, and ε of arc is
            // ε/sin θ of φ; a jump would be O(W).
            let tol = 10.0 * eps * w / th.sin();
            assert!(
                (s.pa.x + 0.5).abs() < tol && (s.pb.x - (w - 0.5)).abs() < tol,
                "{s:?}"
            );
            assert!((s.pa.y - s.pb.y).abs() < tol, "{s:?}");
            // 2ε apart, up to the round-trip tolerance.
            assert!(
                (s.gap - 2.0 * eps).abs() < round_trip_tol("latlong_mitsuba"),
                "{s:?}"
            );
        }
    }

    #[test]
    fn continuous_away_from_the_seam() {
        let dims = LatLongMitsuba.face_dims(H);
        let eps = 1e-7;
        for d in fibonacci(2000) {
            // Skip the seam meridian's neighbourhood and the poles (tested above / singular).
            if (d.x.abs() < 1e-3 && d.z < 0.0) || d.y.abs() > 0.99 {
                continue;
            }
            let s = straddle(&LatLongMitsuba, d, d.any_orthonormal_vector(), eps, dims);
            // 10·ε·W/cos(lat) px: as above, with sin θ ≥ 0.14 here.
            let tol = 10.0 * eps * dims.0 as f64 / (1.0 - d.y * d.y).sqrt();
            assert!(s.pa.distance(s.pb) < tol, "{s:?}");
        }
    }
}
