//! The OpenGL sphere map (`GL_SPHERE_MAP` texgen, Direct3D `SPHEREMAP`).
//!
//! # Convention (eye space, written once here)
//! Eye space is OpenGL's: the camera at the origin looking down **-Z**, **+Y up**, +X right,
//! so +Z points from the scene towards the viewer. For a unit reflection vector `R`:
//!
//! `m = 2 sqrt(Rx² + Ry² + (Rz + 1)²)`, `u = Rx/m + 1/2`, `v = Ry/m + 1/2`
//!
//! — the three-term `m`, which stays accurate in float32 near the back direction (the common
//! shortcut `m = 2√2·sqrt(Rz + 1)` does not; see `docs/sphere-mapping.md`). `(2u-1,
//! 2v-1)` is the xy of `normalize(R + ẑ)`: the map is a picture of a mirror ball seen from far
//! away along +Z. `v = 0` is the *bottom* of the map (GL texture convention); images in this
//! crate store row 0 at the *top*, so row `j` of an N×N map holds `v = 1 - (j + 0.5)/N` (see
//! [`crate::image`]). The disk radius is `sin(θ/2)`, θ the angle between `R` and +Z.
//!
//! # The singular back direction
//! `R = (0,0,-1)` makes every form 0/0: the back direction is the whole rim circle. This
//! module defines it as the rim point `(u, v) = (0.5, 0)` (`s = 0, t = -1`, the bottom of the
//! disk). It is never NaN. (Mesa's old software texgen returned the centre (0.5, 0.5) there,
//! a 180° error; its llvmpipe fixed-function pipeline returns NaN, `tests/test_stability.py`.)
//! Directions next to -Z keep their azimuth: see [`sphere_uv`] for the
//! cancellation-free evaluation, so nothing degenerates to 0/0 before R is exactly -Z.
//!
//! # Inverse
//! For `s = 2u-1, t = 2v-1`, `r² = s² + t² ≤ 1`, the mirror-ball normal is
//! `P = (s, t, sqrt(1 - r²))` and the direction it shows is `R = 2 (P·ẑ) P - ẑ =
//! (2 Pz s, 2 Pz t, 1 - 2 r²)`. Points outside the disk are projected onto the rim first
//! (they show -Z), a documented clamp rather than a NaN.

use super::Parametrization;
use crate::image::{ImageView, Wrap};
use crate::math::direction::Real;
use crate::math::simd::Level;
use glam::{DVec2, DVec3};

// The documented (s, t) image of the exact back direction is the bottom rim point (0, -1);
// the kernels below write it where they say BACK_ST.

/// GL sphere-map texture coordinates of direction `r` (eye space, any positive length);
/// `None` when it is zero or non-finite (see [`crate::math::direction`]). The result is always in
/// the unit disk of (2u-1, 2v-1), up to one rounding.
///
/// Evaluated without normalising first: for `n = |r|`, the GL formula on `r/n` is
/// `s = x / sqrt(x² + y² + q²)` with `q = z + n` (`= n·(Rz + 1)`), which is scale-invariant.
/// Near the back direction (`z < 0`) `q` is computed as `(x² + y²)/(n - z)`, the same value
/// without cancellation, so the azimuth survives down to the last representable offset from
/// -Z. Components outside ~[1e-18, 1e18] are rescaled first so nothing under- or overflows.
#[inline]
pub fn sphere_uv<T: Real>(r: [T; 3]) -> Option<[T; 2]> {
    let [mut x, mut y, mut z] = r;
    if !(x.is_finite() && y.is_finite() && z.is_finite()) {
        return None;
    }
    let a = x.abs().max(y.abs()).max(z.abs());
    if !(a > T::zero()) {
        return None;
    }
    if a < T::SAFE_LO || a > T::SAFE_HI {
        x = x / a;
        y = y / a;
        z = z / a;
    }
    let one = T::one();
    let half = T::HALF;
    let b = x.abs().max(y.abs());
    if z < T::zero() && b > T::zero() && b < T::BACK_RATIO * -z {
        // Within ~1e-9 rad of -Z the exact value is the unit vector along (x, y) (the q²
        // term is below half an ulp); computed from (x, y)/b so that x² + y² cannot fall
        // into the subnormals and lose the azimuth (found by the property tests).
        let (xs, ys) = (x / b, y / b);
        let h = (xs * xs + ys * ys).sqrt();
        return Some([xs / h * half + half, ys / h * half + half]);
    }
    let xy2 = x * x + y * y;
    let n = (xy2 + z * z).sqrt();
    let q = if z >= T::zero() { z + n } else { xy2 / (n - z) };
    let d2 = xy2 + q * q;
    let (s, t) = if d2 > T::zero() {
        let k = one / d2.sqrt();
        (x * k, y * k)
    } else {
        (T::zero(), -one) // BACK_ST
    };
    let s = s.max(-one).min(one);
    let t = t.max(-one).min(one);
    Some([s * half + half, t * half + half])
}

/// [`sphere_uv`] over interleaved `xyz` records into interleaved `uv` records, written for
/// throughput: one pass assumes the common case (every record's largest component in the safe
/// range of [`sphere_uv`], all finite) and computes without any data-dependent branch while it
/// checks that assumption; if any record breaks it, the slice is redone record by record with
/// [`sphere_uv`]. The values are bit-identical to [`sphere_uv`]'s (the same operations in the
/// same order). Returns the index of the first zero or non-finite record.
pub fn sphere_uv_batch<T: Real>(r: &[T], out: &mut [T]) -> Result<(), usize> {
    if lanes_pass(r, out) {
        return Ok(());
    }
    for (i, (a, o)) in r.chunks_exact(3).zip(out.chunks_exact_mut(2)).enumerate() {
        o.copy_from_slice(&sphere_uv([a[0], a[1], a[2]]).ok_or(i)?);
    }
    Ok(())
}

/// The branch-free pass of [`sphere_uv_batch`]: true when every record was in the common
/// case. Compiled three times — for the baseline target (SSE2), AVX2 and AVX-512 — and chosen
/// at run time ([`Level::detect`], [`crate::math::simd`]);
/// the wider builds let LLVM vectorise the stride-3 loads, 8 or 16 lanes at a time. The
/// values are bit-identical across builds: every operation is IEEE-exact per lane (`sqrt`
/// and `/` correctly rounded, no FMA contraction, which Rust never does implicitly), pinned
/// by a test. Measured on 10 M float32 records (`spheremap.sphere_uv`, Xeon with AVX-512, 1
/// thread, min of 15): 28 ms AVX-512, 36 ms AVX2, 45 ms baseline; of the 28, ~15 ms is
/// numpy's allocation of the fresh 80 MB output (first-touch page clearing).
fn lanes_pass<T: Real>(r: &[T], out: &mut [T]) -> bool {
    match Level::detect() {
        Level::Baseline => lanes_pass_generic(r, out),
        // SAFETY: Level::detect chose these levels only where the CPU has the features.
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => unsafe { lanes_pass_avx2(r, out) },
        #[cfg(target_arch = "x86_64")]
        Level::Avx512 => unsafe { lanes_pass_avx512(r, out) },
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn lanes_pass_avx512<T: Real>(r: &[T], out: &mut [T]) -> bool {
    lanes_pass_generic(r, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn lanes_pass_avx2<T: Real>(r: &[T], out: &mut [T]) -> bool {
    lanes_pass_generic(r, out)
}

// Always inlined, so that each caller's target features compile the loop.
#[allow(clippy::inline_always)]
#[inline(always)]
fn lanes_pass_generic<T: Real>(r: &[T], out: &mut [T]) -> bool {
    let n = (r.len() / 3).min(out.len() / 2);
    // Slices of exact lengths up front: the loop has no bounds checks and vectorises.
    let (r, out) = (&r[..3 * n], &mut out[..2 * n]);
    let mut ok = true;
    for i in 0..n {
        let (u, v, good) = sphere_uv_lanes(r[3 * i], r[3 * i + 1], r[3 * i + 2]);
        ok &= good;
        out[2 * i] = u;
        out[2 * i + 1] = v;
    }
    ok
}

/// [`sphere_uv`] without data-dependent branches, for loops that the compiler vectorises:
/// returns `(u, v, ok)`, where `ok` says the record is in the common case (finite, largest
/// component inside the safe range, not within [`Real::BACK_RATIO`] of -Z). Where `ok`
/// holds, `(u, v)` are bit-identical to [`sphere_uv`]'s (the same operations in the same
/// order); elsewhere they are unspecified and the caller must use [`sphere_uv`].
#[inline]
pub fn sphere_uv_lanes<T: Real>(x: T, y: T, z: T) -> (T, T, bool) {
    let (zero, one, half) = (T::zero(), T::one(), T::HALF);
    let m = x.abs().max(y.abs()).max(z.abs());
    // In range implies non-zero; `max` drops NaN, so finiteness is checked apart.
    let ok = m > T::SAFE_LO && m < T::SAFE_HI && x.is_finite() && y.is_finite() && z.is_finite();
    // The near-back-direction records take sphere_uv's separate branch.
    let ok = ok & !(z < zero && x.abs().max(y.abs()) < T::BACK_RATIO * -z);
    let xy2 = x * x + y * y;
    let n = (xy2 + z * z).sqrt();
    let q = if z >= zero { z + n } else { xy2 / (n - z) };
    let d2 = xy2 + q * q;
    let k = one / d2.sqrt();
    let pos = d2 > zero;
    let s = if pos { x * k } else { zero }; // BACK_ST
    let t = if pos { y * k } else { -one };
    (
        s.max(-one).min(one) * half + half,
        t.max(-one).min(one) * half + half,
        ok,
    )
}

/// The eye-space unit direction shown at sphere-map coordinates `uv` (the inverse of
/// [`sphere_uv`]). Outside the disk `uv` is projected onto the rim (direction -Z).
/// `None` when `uv` is non-finite.
#[inline]
pub fn sphere_dir<T: Real>(uv: [T; 2]) -> Option<[T; 3]> {
    if !(uv[0].is_finite() && uv[1].is_finite()) {
        return None;
    }
    let one = T::one();
    let two = one + one;
    let s = two * uv[0] - one;
    let t = two * uv[1] - one;
    let r2 = s * s + t * t;
    if r2 > one {
        // Projected onto the rim, where Pz = 0: every rim point shows -Z. Returned directly,
        // so a huge uv (s or t overflowing to ±inf, found by the property tests) is not inf/inf.
        let zero = T::zero();
        return Some([zero * s.signum(), zero * t.signum(), -one]);
    }
    let pz = (one - r2).max(T::zero()).sqrt();
    Some([two * pz * s, two * pz * t, one - two * r2])
}

/// True when `uv` lies inside the closed unit disk of the map.
#[inline]
pub fn in_disk(uv: [f64; 2]) -> bool {
    let s = 2.0 * uv[0] - 1.0;
    let t = 2.0 * uv[1] - 1.0;
    s * s + t * t <= 1.0
}

/// Bilinear lookup of an N×N sphere map (row 0 at the top) in eye-space direction `r`.
/// Texel-centred on both axes, clamped at the edges: `x = u·N - ½`, `y = (1 - v)·N - ½`.
/// Returns false (leaving `out` untouched) for a zero or non-finite `r`.
#[inline]
pub fn spheremap_lookup(smap: &ImageView<'_>, r: [f64; 3], out: &mut [f32]) -> bool {
    let Some(uv) = sphere_uv(r) else {
        return false;
    };
    spheremap_lookup_uv(smap, uv, out);
    true
}

/// Bilinear lookup of an N×N sphere map (row 0 at the top) at texture coordinates `uv` (GL's,
/// `v = 0` at the bottom), texel-centred and clamped as [`spheremap_lookup`] does; for (u, v)
/// that were not computed from one direction (interpolated per-vertex texgen).
#[inline]
pub fn spheremap_lookup_uv(smap: &ImageView<'_>, uv: [f64; 2], out: &mut [f32]) {
    let x = uv[0] * smap.width as f64 - 0.5;
    let y = (1.0 - uv[1]) * smap.height as f64 - 0.5;
    if smap.channels == 3 {
        // The RGB case inlined with its wrap modes folded (same values as `bilinear`).
        out[..3].copy_from_slice(&smap.bilinear3(x, y, Wrap::Clamp, Wrap::Clamp));
        return;
    }
    smap.bilinear(x, y, Wrap::Clamp, Wrap::Clamp, out);
}

/// The (u, v) of the centre of sphere-map texel (row `j`, column `i`) of an N×N map, plus an
/// offset `(fx, fy) ∈ [0,1)²` inside the texel (½, ½ for the centre). Row 0 is the top (v
/// near 1): this is the single place where the GL bottom-up `v` meets the top-down rows.
#[inline]
pub fn texel_uv(i: usize, j: usize, n: usize, fx: f64, fy: f64) -> [f64; 2] {
    let nf = n as f64;
    [(i as f64 + fx) / nf, 1.0 - (j as f64 + fy) / nf]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::direction::{angle_between, normalize};

    /// The GL formula exactly as the spec writes it (f64, unit input).
    fn gl_reference(r: [f64; 3]) -> [f64; 2] {
        let m = 2.0 * (r[0] * r[0] + r[1] * r[1] + (r[2] + 1.0).powi(2)).sqrt();
        [r[0] / m + 0.5, r[1] / m + 0.5]
    }

    fn dirs() -> Vec<[f64; 3]> {
        // A deterministic spread over the sphere (a Fibonacci lattice).
        let n = 2000;
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let phi = i as f64 * 2.399_963_229_728_653;
                let r = (1.0 - z * z).sqrt();
                [r * phi.cos(), r * phi.sin(), z]
            })
            .collect()
    }

    #[test]
    fn axes_land_where_the_gl_definition_says() {
        assert_eq!(sphere_uv([0.0, 0.0, 1.0_f64]).unwrap(), [0.5, 0.5]);
        let px = sphere_uv([1.0, 0.0, 0.0_f64]).unwrap();
        let s2 = std::f64::consts::FRAC_1_SQRT_2;
        // 1e-15: one f64 rounding of sqrt(2)/4.
        assert!((px[0] - (0.5 + 0.5 * s2)).abs() < 1e-15 && px[1] == 0.5);
        let py = sphere_uv([0.0, 1.0, 0.0_f64]).unwrap();
        assert!((py[1] - (0.5 + 0.5 * s2)).abs() < 1e-15 && py[0] == 0.5);
    }

    #[test]
    fn back_direction_is_the_documented_rim_point() {
        assert_eq!(sphere_uv([0.0, 0.0, -1.0_f64]).unwrap(), [0.5, 0.0]);
        assert_eq!(sphere_uv([0.0_f32, 0.0, -1.0]).unwrap(), [0.5, 0.0]);
        assert_eq!(sphere_uv([-0.0_f32, -0.0, -1.0]).unwrap(), [0.5, 0.0]);
    }

    #[test]
    fn agrees_with_the_gl_formula() {
        for r in dirs() {
            let a = sphere_uv(r).unwrap();
            let b = gl_reference(r);
            // 1e-14: the scaled form differs from the literal formula by a few f64 roundings.
            assert!(
                (a[0] - b[0]).abs() < 1e-14 && (a[1] - b[1]).abs() < 1e-14,
                "{r:?}"
            );
        }
    }

    #[test]
    fn inverse_round_trips_in_f32_away_from_the_rim() {
        let mut worst = 0.0_f64;
        for r in dirs() {
            // Away from the rim: the angle from -Z above 5°, where one f32 ulp of uv is
            // still a small angle.
            if angle_between(r, [0.0, 0.0, -1.0]) < 5f64.to_radians() {
                continue;
            }
            let rf = [r[0] as f32, r[1] as f32, r[2] as f32];
            let back = sphere_dir(sphere_uv(rf).unwrap()).unwrap();
            let b = [f64::from(back[0]), f64::from(back[1]), f64::from(back[2])];
            worst = worst.max(angle_between(b, r));
        }
        // 1e-5 rad: the bound for the float32 round trip away from the rim.
        assert!(worst < 1e-5, "worst round trip {worst:e} rad");
    }

    #[test]
    fn near_back_directions_stay_finite_in_disk_and_keep_azimuth() {
        // Down to 1e-40, where x² + y² is far below float32's smallest normal (the property
        // tests found (6.4e-22, 1.1e-22, -1) leaving the disk before the separate branch).
        for k in 1..=40 {
            let eps = 10f64.powi(-k);
            for az in [0.3_f64, 2.0, 4.0] {
                let r = [eps * az.cos(), eps * az.sin(), -1.0];
                for uv in [
                    sphere_uv(r).unwrap(),
                    sphere_uv([r[0] as f32, r[1] as f32, r[2] as f32])
                        .map(|v| [f64::from(v[0]), f64::from(v[1])])
                        .unwrap(),
                ] {
                    assert!(uv[0].is_finite() && uv[1].is_finite());
                    let (s, t) = (2.0 * uv[0] - 1.0, 2.0 * uv[1] - 1.0);
                    // 1e-6: in-disk up to f32 rounding of s and t.
                    assert!(s * s + t * t <= 1.0 + 1e-6);
                    // Azimuth survives: the rim point lies in the direction of (x, y).
                    // 1e-3 rad: f32 rounding of components 1e-12 apart is far finer.
                    let da = (t.atan2(s) - az).rem_euclid(std::f64::consts::TAU);
                    assert!(da.min(std::f64::consts::TAU - da) < 1e-3, "k={k} az={az}");
                }
            }
        }
    }

    #[test]
    fn grazing_normals_give_finite_in_disk_results() {
        // View straight down -Z; a normal nearly perpendicular to it reflects to nearly -Z.
        for k in 1..=20 {
            let nz = 2f32.powi(-k);
            let n = normalize([1.0_f32, 0.0, nz]).unwrap();
            let r = crate::math::reflect::reflect([0.0, 0.0, -1.0], n);
            let uv = sphere_uv(r).unwrap();
            let (s, t) = (2.0 * uv[0] - 1.0, 2.0 * uv[1] - 1.0);
            // 1e-6: in-disk up to f32 rounding.
            assert!(uv[0].is_finite() && s * s + t * t <= 1.0 + 1e-6);
        }
    }

    #[test]
    fn batch_is_bit_identical_to_the_scalar_form_and_reports_the_first_bad_record() {
        let mut r: Vec<f32> = dirs()
            .iter()
            .flat_map(|d| [d[0] as f32 * 3.0, d[1] as f32 * 3.0, d[2] as f32 * 3.0])
            .collect();
        // Hard records in some blocks: the exact back direction, tiny and huge vectors.
        r.splice(30..36, [0.0, 0.0, -1.0, 1e-30, 0.0, -1e-30]);
        r.splice(300..303, [3e30, -1e30, 2e30]);
        r.splice(600..603, [6.387_248e-22, 1.087_025_6e-22, -1.0]);
        let mut out = vec![0.0_f32; r.len() / 3 * 2];
        sphere_uv_batch(&r, &mut out).unwrap();
        for (a, o) in r.chunks_exact(3).zip(out.chunks_exact(2)) {
            let want = sphere_uv([a[0], a[1], a[2]]).unwrap();
            assert_eq!(o, want, "{a:?}");
        }
        r[3 * 1001 + 1] = f32::NAN;
        r[3 * 1500..3 * 1501].fill(0.0);
        assert_eq!(sphere_uv_batch(&r, &mut out), Err(1001));
    }

    /// Records for the vector-build comparison: a spread over the sphere at several scales,
    /// records next to -Z on both sides of BACK_RATIO, and the cases the pass refuses.
    fn hard_records<T: Real>() -> Vec<T> {
        let mut v: Vec<f64> = Vec::new();
        for (k, d) in dirs().iter().enumerate() {
            let s = [1.0, 3.0, 1e-17, 1e17, 0.7][k % 5];
            v.extend([d[0] * s, d[1] * s, d[2] * s]);
        }
        for e in [1e-3, 1e-8, 9e-10, 1e-9, 1.1e-9, 1e-12] {
            v.extend([e, -e * 0.5, -1.0, -e, 0.0, -2.0, 0.0, 0.0, -1.0]);
        }
        v.extend([-0.0, -0.0, -1.0, 0.0, -0.0, 1.0, 1e-30, 0.0, -1e-30]);
        v.iter().map(|&x| T::from(x).unwrap()).collect()
    }

    fn vector_builds_agree<T: Real + std::fmt::Debug>() {
        let mut r = hard_records::<T>();
        // Lengths that are not multiples of any lane count, to cover the loops' tails.
        r.truncate(3 * (r.len() / 3 - 5));
        let n = r.len() / 3;
        let mut want = vec![T::zero(); 2 * n];
        let ok = lanes_pass_generic(&r, &mut want);
        #[cfg(target_arch = "x86_64")]
        {
            let mut got = vec![T::zero(); 2 * n];
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: AVX2 is present (checked just above).
                assert_eq!(unsafe { lanes_pass_avx2(&r, &mut got) }, ok);
                let bits = |v: &[T]| {
                    v.iter()
                        .map(|x| x.to_f64().unwrap().to_bits())
                        .collect::<Vec<_>>()
                };
                assert_eq!(bits(&got), bits(&want), "AVX2 build");
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                got.fill(T::zero());
                // SAFETY: AVX-512F is present (checked just above).
                assert_eq!(unsafe { lanes_pass_avx512(&r, &mut got) }, ok);
                let bits = |v: &[T]| {
                    v.iter()
                        .map(|x| x.to_f64().unwrap().to_bits())
                        .collect::<Vec<_>>()
                };
                assert_eq!(bits(&got), bits(&want), "AVX-512 build");
            }
        }
        // And the dispatching batch is the scalar form record by record.
        let mut out = vec![T::zero(); 2 * n];
        sphere_uv_batch(&r, &mut out).unwrap();
        for (a, o) in r.chunks_exact(3).zip(out.chunks_exact(2)) {
            assert_eq!(o, sphere_uv([a[0], a[1], a[2]]).unwrap(), "{a:?}");
        }
    }

    #[test]
    fn the_vector_builds_of_the_batch_pass_are_bit_identical() {
        vector_builds_agree::<f32>();
        vector_builds_agree::<f64>();
    }

    #[test]
    fn row_zero_is_the_top_of_the_map() {
        // +Y (up in eye space) lands in the top half, i.e. small row numbers.
        let uv = sphere_uv([0.0, 1.0, 0.0_f64]).unwrap();
        let row = (1.0 - uv[1]) * 8.0 - 0.5;
        assert!(row < 3.5, "row {row}");
        let c = texel_uv(0, 0, 8, 0.5, 0.5);
        assert_eq!(c, [1.0 / 16.0, 15.0 / 16.0]);
        // A map whose top half is 1 and bottom half is 0 returns 1 looking up.
        let mut data = vec![0.0_f32; 64];
        data[..32].fill(1.0);
        let smap = ImageView::new(8, 8, 1, &data).unwrap();
        let mut out = [0.0];
        assert!(spheremap_lookup(&smap, [0.0, 0.7, 0.7], &mut out));
        assert_eq!(out[0], 1.0);
        assert!(spheremap_lookup(&smap, [0.0, -0.7, 0.7], &mut out));
        assert_eq!(out[0], 0.0);
    }

    #[test]
    fn outside_disk_clamps_to_the_rim_and_rejects_nan() {
        assert_eq!(sphere_dir([1.0_f64, 1.0]).unwrap()[2], -1.0);
        assert!(sphere_dir([f64::NAN, 0.5]).is_none());
        assert!(sphere_uv([0.0_f64, 0.0, 0.0]).is_none());
    }
}

// ---------------------------------------------------------------------------------------
// The GL sphere map as a `Parametrization` (`Kind::SphereGl`): one N×N face, eye space,
// row 0 at the top, with the formulas and the back direction documented above.

/// `GL_SPHERE_MAP`: texel-centred on both axes, `x = u·N - ½`, `y = (1 - v)·N - ½`.
#[derive(Clone, Copy, Debug, Default)]
pub struct SphereGl;

impl Parametrization for SphereGl {
    fn name(&self) -> &'static str {
        "sphere_gl"
    }
    fn faces(&self) -> usize {
        1
    }
    fn face_dims(&self, n: usize) -> (usize, usize) {
        (n, n)
    }
    fn dir_to_pixel(&self, d: DVec3, dims: (usize, usize)) -> Option<(usize, DVec2)> {
        let [u, v] = sphere_uv(d.to_array())?;
        Some((
            0,
            DVec2::new(u * dims.0 as f64 - 0.5, (1.0 - v) * dims.1 as f64 - 0.5),
        ))
    }
    fn pixel_to_dir(&self, _face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3> {
        // The inverse of crate::envmap::param::sphere_gl inlined for the resampling hot loop: s = 2u - 1 and
        // t = 2v - 1 straight from the pixel coordinates, multiplications by reciprocals.
        let (kx, ky) = (2.0 / dims.0 as f64, 2.0 / dims.1 as f64);
        let s = (p.x + 0.5) * kx - 1.0;
        let t = 1.0 - (p.y + 0.5) * ky;
        let r2 = s * s + t * t;
        if !(r2 <= 1.0) {
            return None; // outside the disk, or a non-finite p
        }
        let pz2 = 2.0 * (1.0 - r2).sqrt();
        Some(DVec3::new(pz2 * s, pz2 * t, 1.0 - 2.0 * r2))
    }
    fn pixel_to_dir_nearest(&self, _face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3> {
        // sphere_dir projects points outside the disk onto the rim, i.e. -Z.
        let u = (p.x + 0.5) / dims.0 as f64;
        let v = 1.0 - (p.y + 0.5) / dims.1 as f64;
        sphere_dir([u, v]).map(DVec3::from)
    }
    fn wrap(&self) -> (Wrap, Wrap) {
        (Wrap::Clamp, Wrap::Clamp)
    }
}

#[cfg(test)]
mod parametrization_tests {
    use super::super::tests::{fibonacci, max_round_trip, straddle};
    use super::*;

    const N: usize = 64;
    const DIMS: (usize, usize) = (N, N);

    #[test]
    fn axes_land_on_the_documented_pixels() {
        let c = (N as f64 - 1.0) / 2.0;
        // +Z (towards the viewer) at the centre; -Z at the documented rim point, the bottom.
        assert_eq!(
            SphereGl.dir_to_pixel(DVec3::Z, DIMS),
            Some((0, DVec2::new(c, c)))
        );
        assert_eq!(
            SphereGl.dir_to_pixel(-DVec3::Z, DIMS),
            Some((0, DVec2::new(c, N as f64 - 0.5)))
        );
        // +X right, +Y up (row 0's side), at radius sin(45°) of the disk.
        let r = std::f64::consts::FRAC_1_SQRT_2 * N as f64 / 2.0;
        let (_, px) = SphereGl.dir_to_pixel(DVec3::X, DIMS).unwrap();
        let (_, py) = SphereGl.dir_to_pixel(DVec3::Y, DIMS).unwrap();
        // 1e-12 px: a few f64 roundings at pixel scale 64.
        assert!(px.distance(DVec2::new(c + r, c)) < 1e-12, "{px}");
        assert!(py.distance(DVec2::new(c, c - r)) < 1e-12, "{py}");
    }

    #[test]
    fn round_trip_from_directions() {
        let worst = max_round_trip(&SphereGl, &fibonacci(20_000), DIMS);
        // 1e-12 rad: f64, losing a few digits next to the -Z rim (~1/√20000 rad from it).
        assert!(worst < 1e-12, "worst {worst:e} rad");
    }

    #[test]
    fn the_back_direction_is_the_whole_rim() {
        // The one seam: either side of -Z the map jumps to opposite rim points (N px apart)
        // that show neighbouring directions.
        let eps = 1e-5;
        for k in 0..16 {
            let phi = std::f64::consts::TAU * k as f64 / 16.0;
            let t = DVec3::new(phi.cos(), phi.sin(), 0.0);
            let s = straddle(&SphereGl, -DVec3::Z, t, eps, DIMS);
            // 1e-3·N px: the two points are diametrically opposite on the rim, up to the
            // rim's ε-neighbourhood (radius 1 - O(ε²)).
            assert!(
                (s.pa.distance(s.pb) - N as f64).abs() < 1e-3 * N as f64,
                "{s:?}"
            );
            // 2ε apart; 1e-7 rad: on the rim, f64 pixel coordinates resolve the angle from -Z
            // only to ~√(8·2⁻⁵²) ≈ 4e-8 rad (ρ = cos(δ/2) ≈ 1 - δ²/8).
            assert!((s.gap - 2.0 * eps).abs() < 1e-7, "{s:?}");
        }
    }

    #[test]
    fn continuous_elsewhere() {
        let eps = 1e-7;
        for d in fibonacci(2000) {
            if d.z < -0.99 {
                continue;
            }
            let s = straddle(&SphereGl, d, d.any_orthonormal_vector(), eps, DIMS);
            // 10·ε·N/cos(θ/2) px: the disk radius is sin(θ/2), so N/4·1/cos(θ/2) px per
            // radian, ≤ 7·N/4 for z ≥ -0.99; a jump would be O(N).
            let half = f64::midpoint(1.0, d.z).sqrt();
            assert!(s.pa.distance(s.pb) < 10.0 * eps * N as f64 / half, "{s:?}");
        }
    }
}
