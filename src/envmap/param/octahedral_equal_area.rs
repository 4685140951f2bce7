//! Clarberg's equal-area octahedral map (P. Clarberg, "Fast Equal-Area Mapping of the
//! (Hemi)Sphere using SIMD", Journal of Graphics Tools 13(3), 2008 — the map pbrt-v4 uses for
//! its image infinite lights) as a [`Parametrization`]: one N×N face, every texel the same
//! solid angle `4π/N²`. Written here from the geometry below, not from either paper's code.
//!
//! # Convention (written once here)
//! The same layout as [`super::Octahedral`]: world space, **pole axis Z**, the centre of the
//! square shows **+Z**, its four corners **-Z**, **+X to the right**, **+Y at the top**;
//! square coordinates `(a, b) ∈ [-1, 1]²` (a right, b up), texel-centred:
//! `x = (a + 1)/2 · N - ½`, `y = (1 - b)/2 · N - ½`. The quadrant of `(a, b)` is the octant
//! pair of the signs of `(x, y)` (`sgn 0 = +1`), the inner diamond `|a| + |b| ≤ 1` the upper
//! hemisphere, the corner triangles the lower one, folded as in the octahedral map; outer
//! edges mirror-fold about their midpoints the same way, and **wrap is clamp** (see
//! [`super::Octahedral`] for what that costs at the outer edges).
//!
//! # The map (first quadrant, `u = |a|, v = |b|`)
//! Upper half: the diamond of L1 radius `r = u + v` (area `2r²`) goes to the polar cap of the
//! same area times 4π/4 = π, `2π(1 - z) = 2π r²`, so **`z = 1 - r²`**; along the diamond's
//! edge the azimuth is linear, **`φ = (π/4)((v - u)/r + 1)`** ∈ [0, π/2], which keeps the area
//! uniform because each wedge of the diamond has area ∝ r². Then `sin θ = r·sqrt(2 - r²)`,
//! `(x, y) = sin θ (cos φ, sin φ)`. Lower half: the same with `r = 2 - u - v`, `z = -(1 - r²)`
//! (the fold `(u, v) → (1 - v, 1 - u)` of the upper-half formulas). In one form:
//! `d = 1 - u - v`, `r = 1 - |d|`, `z = sgn(d)·|d|(2 - |d|)` (= `±(1 - r²)` without
//! cancellation at the equator). Inversely `r = sqrt(1 - |z|) = sqrt((x² + y²)/(1 + |z|))`
//! (cancellation-free at the poles), `φ = atan2(|y|, |x|)`, `v = 2rφ/π`, `u = r - v`, folded
//! for `z < 0`.

use super::octahedral::{ab_pixel, sgn, square_ab};
use super::soa::Dirs;
use super::Parametrization;
use crate::image::Wrap;
use crate::math::fastmath;
use glam::{DVec2, DVec3};
use std::f64::consts::{FRAC_2_PI, FRAC_PI_2, FRAC_PI_4};

/// Clarberg's equal-area octahedral map, pole +Z at the centre, -Z at the corners.
#[derive(Clone, Copy, Debug, Default)]
pub struct OctahedralEqualArea;

impl OctahedralEqualArea {
    /// Square coordinates of direction `d` (any positive length); `None` for a zero or
    /// non-finite `d`.
    pub fn encode(d: DVec3) -> Option<DVec2> {
        let d = d.try_normalize().or_else(|| {
            // try_normalize gives up on tiny or huge finite vectors: rescale first.
            let m = d.abs().max_element();
            (d.is_finite() && m > 0.0).then(|| (d / m).normalize())
        })?;
        let (ax, ay, az) = (d.x.abs(), d.y.abs(), d.z.abs());
        let r = ((ax * ax + ay * ay) / (1.0 + az)).sqrt();
        let phi = ay.atan2(ax);
        let v = r * phi * FRAC_2_PI;
        let u = r - v;
        let (u, v) = if d.z < 0.0 {
            (1.0 - v, 1.0 - u)
        } else {
            (u, v)
        };
        Some(DVec2::new(sgn(d.x) * u, sgn(d.y) * v))
    }

    /// The unit direction at square coordinates `ab` (in the square `[-1, 1]²`). Without
    /// branches or library calls (selects, and [`fastmath::sin_cos_quarter`] for the
    /// azimuth), so that the batch of [`Parametrization::pixel_to_dir_batch`] vectorises;
    /// always inlined, so that it is compiled for its caller's target features.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    pub fn decode(ab: DVec2) -> DVec3 {
        let (u, v) = (ab.x.abs(), ab.y.abs());
        let d = 1.0 - u - v;
        let ad = d.abs();
        let r = 1.0 - ad;
        let z = sgn(d) * ad * (2.0 - ad);
        // Clamped: rounding may put (v - u)/r a hair outside [-1, 1]. At r = 0 (a pole) the
        // ratio is not a number, and the select below gives 0 instead.
        let q = (FRAC_PI_4 * ((v - u) / r + 1.0)).clamp(0.0, FRAC_PI_2);
        let phi = if r > 0.0 { q } else { 0.0 };
        let sin_theta = r * (2.0 - r * r).max(0.0).sqrt();
        let (sp, cp) = fastmath::sin_cos_quarter(phi);
        DVec3::new(sgn(ab.x) * sin_theta * cp, sgn(ab.y) * sin_theta * sp, z)
    }
}

impl OctahedralEqualArea {
    /// [`Parametrization::pixel_to_dir`] on face 0 at pixel coordinates `(px, py)` without
    /// branches (its definition: `pixel_to_dir` is this): the direction and whether the
    /// point shows one (`decode` of the unclamped square point where it does not). Always
    /// inlined, for the vectorised loops of the batch and the fused lat-long kernel
    /// ([`crate::envmap::convert::latlong_to_square`]).
    #[allow(clippy::inline_always)]
    #[inline(always)]
    pub fn pixel_to_dir_lanes(px: f64, py: f64, dims: (usize, usize)) -> (DVec3, bool) {
        let p = DVec2::new(px, py);
        let ab = square_ab(p, dims);
        // Bitwise, not `&&`: a branch would stop the caller's loop vectorising.
        #[allow(clippy::needless_bitwise_bool)]
        let inside = p.is_finite() & (ab.abs().max_element() <= 1.0);
        (OctahedralEqualArea::decode(ab), inside)
    }
}

impl Parametrization for OctahedralEqualArea {
    fn name(&self) -> &'static str {
        "octahedral_equal_area"
    }
    fn faces(&self) -> usize {
        1
    }
    fn face_dims(&self, n: usize) -> (usize, usize) {
        (n, n)
    }
    fn dir_to_pixel(&self, d: DVec3, dims: (usize, usize)) -> Option<(usize, DVec2)> {
        Some((0, ab_pixel(OctahedralEqualArea::encode(d)?, dims)))
    }
    fn pixel_to_dir(&self, face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3> {
        let (d, inside) = OctahedralEqualArea::pixel_to_dir_lanes(p.x, p.y, dims);
        (face == 0 && inside).then_some(d)
    }
    fn pixel_to_dir_batch(
        &self,
        face: usize,
        px: &[f64],
        py: &[f64],
        dims: (usize, usize),
        out: &mut Dirs,
        ok: &mut Vec<bool>,
    ) {
        let n = px.len().min(py.len());
        out.resize(n);
        ok.resize(n, false);
        let (x, y, z, ok) = (
            &mut out.x[..n],
            &mut out.y[..n],
            &mut out.z[..n],
            &mut ok[..n],
        );
        // pixel_to_dir per point, in one loop of selects: the same bits.
        for i in 0..n {
            let (d, inside) = OctahedralEqualArea::pixel_to_dir_lanes(px[i], py[i], dims);
            let inside = inside && face == 0;
            ok[i] = inside;
            x[i] = if inside { d.x } else { 0.0 };
            y[i] = if inside { d.y } else { 0.0 };
            z[i] = if inside { d.z } else { -1.0 };
        }
    }
    fn pixel_to_dir_nearest(&self, face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3> {
        if face != 0 || !p.is_finite() {
            return None;
        }
        let ab = square_ab(p, dims).clamp(DVec2::NEG_ONE, DVec2::ONE);
        Some(OctahedralEqualArea::decode(ab))
    }
    fn wrap(&self) -> (Wrap, Wrap) {
        (Wrap::Clamp, Wrap::Clamp)
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{
        assert_dir_close, fibonacci, max_round_trip, octahedral_seam_dirs, straddle,
    };
    use super::*;
    use crate::math::direction::angle_between;

    const N: usize = 64;
    const DIMS: (usize, usize) = (N, N);

    #[test]
    fn axes_land_where_documented() {
        let (c, e) = ((N as f64 - 1.0) / 2.0, N as f64 - 0.5);
        let cases = [
            (DVec3::Z, DVec2::new(c, c)),
            (DVec3::X, DVec2::new(e, c)),
            (-DVec3::X, DVec2::new(-0.5, c)),
            (DVec3::Y, DVec2::new(c, -0.5)),
            (-DVec3::Y, DVec2::new(c, e)),
            (-DVec3::Z, DVec2::new(e, -0.5)),
        ];
        for (d, p) in cases {
            let (f, q) = OctahedralEqualArea.dir_to_pixel(d, DIMS).unwrap();
            // 1e-12 px: atan2 and π/2 scaling round a few ulps at pixel scale 64.
            assert!(f == 0 && q.distance(p) < 1e-12, "{d}: {q} vs {p}");
        }
        for corner in [(-0.5, -0.5), (e, -0.5), (-0.5, e), (e, e)] {
            let d = OctahedralEqualArea
                .pixel_to_dir(0, corner.into(), DIMS)
                .unwrap();
            assert_dir_close(d, -DVec3::Z, 0.0, "corner");
        }
        // The diamond of L1 radius ½ (area ½, an eighth of the square) holds an eighth of
        // the sphere, the cap down to z = 1 - ½² = ¾; its octant midline shows x = y.
        let d = OctahedralEqualArea::decode(DVec2::new(0.25, 0.25));
        // 1e-15: one rounding each in the closed form.
        assert!((d.z - 0.75).abs() < 1e-15, "{d}");
        assert_dir_close(
            d,
            DVec3::new((7.0_f64 / 32.0).sqrt(), (7.0_f64 / 32.0).sqrt(), 0.75),
            1e-15,
            "octant midline",
        );
    }

    #[test]
    fn decode_is_unit_length() {
        for j in 0..=64 {
            for i in 0..=64 {
                let ab = DVec2::new(i as f64 / 32.0 - 1.0, j as f64 / 32.0 - 1.0);
                let d = OctahedralEqualArea::decode(ab);
                // 1e-15: the closed form is unit length up to a few roundings.
                assert!((d.length() - 1.0).abs() < 1e-15, "{ab}: {d}");
            }
        }
    }

    #[test]
    fn equal_area_in_closed_form() {
        // Cap z ≥ 1 - r² ↔ diamond |a| + |b| ≤ r: the fraction of the sphere, (1 - z)/2,
        // equals the diamond's fraction of the square, 2r²/4, for every r (checked on the
        // map, not the formula: the diamond's corner (r, 0) must show z = 1 - r²).
        for k in 0..=100 {
            let r = k as f64 / 100.0;
            let z = OctahedralEqualArea::decode(DVec2::new(r, 0.0)).z;
            // 1e-15: rounding of |d|(2 - |d|).
            assert!(((1.0 - z) / 2.0 - r * r / 2.0).abs() < 1e-15);
            let z = OctahedralEqualArea::decode(DVec2::new(1.0, 1.0 - r)).z;
            // The lower cap from -Z: the corner triangle of legs r holds (1 + z)/2 = r²/2.
            assert!((f64::midpoint(1.0, z) - r * r / 2.0).abs() < 1e-15);
        }
    }

    #[test]
    fn round_trip_from_directions() {
        let mut dirs = fibonacci(20_000);
        dirs.extend(octahedral_seam_dirs());
        let worst = max_round_trip(&OctahedralEqualArea, &dirs, DIMS);
        // 1e-14 rad: atan2, a square root and sin/cos, each a few ulps, in f64.
        assert!(worst < 1e-14, "worst {worst:e} rad");
        // Near the poles the cancellation-free r keeps the azimuth: 1e-12 rad from ±Z.
        for s in [1.0, -1.0] {
            for k in 0..8 {
                let phi = k as f64 * 0.8;
                let d = DVec3::new(1e-12 * phi.cos(), 1e-12 * phi.sin(), s).normalize();
                let (_, p) = OctahedralEqualArea.dir_to_pixel(d, DIMS).unwrap();
                let back = OctahedralEqualArea.pixel_to_dir(0, p, DIMS).unwrap();
                // 1e-15 rad absolute (relative 1e-3 of the 1e-12 offset): f64 pixel
                // coordinates near 32 resolve ~7e-15 px, i.e. ~5e-16 rad.
                assert!(
                    angle_between(back.to_array(), d.to_array()) < 1e-15,
                    "{d}: {back}"
                );
            }
        }
    }

    #[test]
    fn continuous_across_the_folds_and_mirrored_at_the_edges() {
        let eps = 1e-7;
        let e = N as f64 - 0.5;
        let tol = 10.0 * eps * N as f64;
        for k in 0..400 {
            let phi = std::f64::consts::TAU * (k as f64 + 0.25) / 400.0;
            // Equator (the inner diamond): continuous inside the face. 10·ε·N px: the map
            // stretches at most a few N/π px per radian; a jump would be O(N).
            let d = DVec3::new(phi.cos(), phi.sin(), 0.0);
            let s = straddle(&OctahedralEqualArea, d, DVec3::Z, eps, DIMS);
            assert!(s.pa.distance(s.pb) < tol, "equator {s:?}");
            // Upper meridians x = 0 and y = 0 (the square's midlines): continuous.
            let t = phi.sin().abs() * 0.999;
            let up = DVec3::new(0.0, t.copysign(phi.cos()), (1.0 - t * t).sqrt());
            let s = straddle(&OctahedralEqualArea, up, DVec3::X, eps, DIMS);
            assert!(s.pa.distance(s.pb) < tol, "x=0 {s:?}");
            let up = DVec3::new(up.y, 0.0, up.z);
            let s = straddle(&OctahedralEqualArea, up, DVec3::Y, eps, DIMS);
            assert!(s.pa.distance(s.pb) < tol, "y=0 {s:?}");
            // Lower meridians: on an outer edge, mirrored about its midpoint.
            let low = DVec3::new(0.0, t.copysign(phi.cos()), -(1.0 - t * t).sqrt());
            let s = straddle(&OctahedralEqualArea, low, DVec3::X, eps, DIMS);
            let on_edge = |p: DVec2| (p.y + 0.5).min(e - p.y) < tol;
            assert!(on_edge(s.pa) && on_edge(s.pb), "{s:?}");
            assert!((s.pa.x - (N as f64 - 1.0 - s.pb.x)).abs() < tol, "{s:?}");
            // 1e-14 rad: f64 rounding of the round trip.
            assert!((s.gap - 2.0 * eps).abs() < 1e-14, "{s:?}");
        }
    }

    #[test]
    fn tiny_and_huge_inputs() {
        let a = OctahedralEqualArea::encode(DVec3::new(1e-310, 0.0, 1e-310)).unwrap();
        let b = OctahedralEqualArea::encode(DVec3::new(1.0, 0.0, 1.0)).unwrap();
        // 1e-15: one extra rounding from the rescale.
        assert!(a.distance(b) < 1e-15);
        assert!(OctahedralEqualArea::encode(DVec3::new(1e300, 1e300, -1e300)).is_some());
        assert!(OctahedralEqualArea::encode(DVec3::ZERO).is_none());
        assert!(OctahedralEqualArea::encode(DVec3::new(0.0, f64::INFINITY, 0.0)).is_none());
    }

    #[test]
    fn the_batch_is_pixel_to_dir_bit_for_bit() {
        let (mut px, mut py) = (Vec::new(), Vec::new());
        // A texel-centred grid, the square's centre (+Z, r = 0 at the pole), its corners
        // and edges, points outside it and non-finite ones.
        for j in 0..=40 {
            for i in 0..=40 {
                px.push(i as f64 * 1.6 - 0.5 + 0.013 * j as f64);
                py.push(j as f64 * 1.6 - 0.5);
            }
        }
        let c = (N as f64 - 1.0) / 2.0;
        let e = N as f64 - 0.5;
        for (x, y) in [
            (c, c),
            (-0.5, -0.5),
            (e, e),
            (e, c),
            (c, -0.5),
            (-0.6, c),
            (c, e + 1e-9),
            (f64::NAN, c),
            (c, f64::INFINITY),
        ] {
            px.push(x);
            py.push(y);
        }
        let (mut dirs, mut ok) = (Dirs::default(), Vec::new());
        for face in [0, 1] {
            OctahedralEqualArea.pixel_to_dir_batch(face, &px, &py, DIMS, &mut dirs, &mut ok);
            let mut inside = 0;
            for k in 0..px.len() {
                let want = OctahedralEqualArea.pixel_to_dir(face, DVec2::new(px[k], py[k]), DIMS);
                assert_eq!(ok[k], want.is_some(), "{k}");
                let got = dirs.get(k);
                let want = want.unwrap_or(DVec3::NEG_Z);
                assert_eq!(
                    got.to_array().map(f64::to_bits),
                    want.to_array().map(f64::to_bits)
                );
                inside += usize::from(ok[k]);
            }
            assert_eq!(inside > 1000, face == 0);
        }
        // The pole itself, exactly.
        let pole = OctahedralEqualArea
            .pixel_to_dir(0, DVec2::new(c, c), DIMS)
            .unwrap();
        assert_eq!(pole, DVec3::Z);
    }
}
