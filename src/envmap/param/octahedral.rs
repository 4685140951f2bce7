//! The octahedral map (Engelhardt & Dachsbacher 2008, "Octahedron Environment Maps"; the
//! "octahedron normal encoding" of Meyer et al. 2010 and Cigolle et al. 2014) as a
//! [`Parametrization`]: one N×N face.
//!
//! # Convention (written once here)
//! World space, **pole axis Z**: the centre of the square shows **+Z**, its four corners
//! show **-Z**. Laid out like the GL sphere map (a picture of the sphere seen from far out
//! along +Z): **+X to the right** (the middle of the right edge), **+Y at the top** (the
//! middle of row 0's edge), -X left, -Y bottom. With square coordinates `(a, b) ∈ [-1, 1]²`
//! (a to the right, b up), texel-centred: `x = (a + 1)/2 · N - ½`, `y = (1 - b)/2 · N - ½`.
//!
//! The sphere is projected centrally onto the octahedron `|x| + |y| + |z| = 1`, the upper
//! half (z ≥ 0) flattened onto the inner diamond `|a| + |b| ≤ 1` by `(a, b) = (x, y)/L`,
//! `L = |x| + |y| + |z|`, and each lower face folded outwards over its diamond edge into the
//! corner triangle of its quadrant: `(a, b) = (sgn x (1 - |y|/L), sgn y (1 - |x|/L))`, with
//! `sgn 0 = +1`. Inversely `z = 1 - |a| - |b|`, and where `z < 0`, `(x, y) = (sgn a (1 - |b|),
//! sgn b (1 - |a|))`; then normalise.
//!
//! Seams: the equator is the inner diamond, the upper meridians x = 0, y = 0 (z > 0) are the
//! square's midlines; the map is continuous across all of them, with a kink (the
//! octahedron's edges). The lower meridians (z < 0) are the square's outer edges:
//! the **outer edges mirror-fold**: a point `(a, 1)` of the top edge shows the same direction
//! as `(-a, 1)` (likewise on every edge), so a lookup just past an edge continues at the
//! point mirrored about that edge's midpoint. [`crate::image::Wrap`] has no such mode:
//! **wrap is clamp**, so bilinear lookups in the outermost half texel are clamped rather than
//! blended across the fold (a seam of at most half a texel at the outer edges).
//!
//! [`Parametrization::pixel_to_dir`] shows a direction anywhere within the extent
//! `[-½, N-½]²` and `None` beyond; [`Parametrization::pixel_to_dir_nearest`] clamps to it.

use super::Parametrization;
use crate::image::Wrap;
use glam::{DVec2, DVec3};

/// `sgn` with `sgn(±0) = +1`: one rule for both directions of the map, so the two sides of
/// a fold never disagree about a zero.
#[inline]
pub(super) fn sgn(a: f64) -> f64 {
    if a < 0.0 {
        -1.0
    } else {
        1.0
    }
}

/// Square coordinates `(a, b)` (a right, b up) at continuous pixel coordinates `p`.
#[inline]
pub(super) fn square_ab(p: DVec2, dims: (usize, usize)) -> DVec2 {
    DVec2::new(
        2.0 * (p.x + 0.5) / dims.0 as f64 - 1.0,
        1.0 - 2.0 * (p.y + 0.5) / dims.1 as f64,
    )
}

/// Continuous pixel coordinates of square coordinates `ab`.
#[inline]
pub(super) fn ab_pixel(ab: DVec2, dims: (usize, usize)) -> DVec2 {
    DVec2::new(
        (ab.x + 1.0) * 0.5 * dims.0 as f64 - 0.5,
        (1.0 - ab.y) * 0.5 * dims.1 as f64 - 0.5,
    )
}

/// The octahedral map, pole +Z at the centre, -Z at the corners, +X right, +Y up.
#[derive(Clone, Copy, Debug, Default)]
pub struct Octahedral;

impl Octahedral {
    /// Square coordinates of direction `d` (any positive length); `None` for a zero or
    /// non-finite `d`.
    pub fn encode(d: DVec3) -> Option<DVec2> {
        if !d.is_finite() {
            return None;
        }
        // Scale by the largest component first: the L1 norm then neither under- nor
        // overflows.
        let m = d.abs().max_element();
        if !(m > 0.0) {
            return None;
        }
        let d = d / m;
        let a = d.abs();
        let l = a.x + a.y + a.z;
        Some(if d.z >= 0.0 {
            DVec2::new(d.x / l, d.y / l)
        } else {
            // 1 - |y|/L written as (|x| + |z|)/L: no cancellation near the outer edges.
            DVec2::new(sgn(d.x) * (a.x + a.z) / l, sgn(d.y) * (a.y + a.z) / l)
        })
    }

    /// The unit direction at square coordinates `ab` (taken as they are, inside the square
    /// or not).
    pub fn decode(ab: DVec2) -> DVec3 {
        let z = 1.0 - ab.x.abs() - ab.y.abs();
        let (x, y) = if z < 0.0 {
            (
                sgn(ab.x) * (1.0 - ab.y.abs()),
                sgn(ab.y) * (1.0 - ab.x.abs()),
            )
        } else {
            (ab.x, ab.y)
        };
        DVec3::new(x, y, z).normalize()
    }
}

impl Parametrization for Octahedral {
    fn name(&self) -> &'static str {
        "octahedral"
    }
    fn faces(&self) -> usize {
        1
    }
    fn face_dims(&self, n: usize) -> (usize, usize) {
        (n, n)
    }
    fn dir_to_pixel(&self, d: DVec3, dims: (usize, usize)) -> Option<(usize, DVec2)> {
        Some((0, ab_pixel(Octahedral::encode(d)?, dims)))
    }
    fn pixel_to_dir(&self, face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3> {
        if face != 0 || !p.is_finite() {
            return None;
        }
        let ab = square_ab(p, dims);
        (ab.abs().max_element() <= 1.0).then(|| Octahedral::decode(ab))
    }
    fn pixel_to_dir_nearest(&self, face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3> {
        if face != 0 || !p.is_finite() {
            return None;
        }
        Some(Octahedral::decode(
            square_ab(p, dims).clamp(DVec2::NEG_ONE, DVec2::ONE),
        ))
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
            // -Z: every corner shows it; the encoder picks the top-right one (sgn 0 = +1).
            (-DVec3::Z, DVec2::new(e, -0.5)),
        ];
        for (d, p) in cases {
            assert_eq!(Octahedral.dir_to_pixel(d, DIMS), Some((0, p)), "{d}");
        }
        for corner in [(-0.5, -0.5), (e, -0.5), (-0.5, e), (e, e)] {
            let d = Octahedral.pixel_to_dir(0, corner.into(), DIMS).unwrap();
            assert_eq!(d, -DVec3::Z);
        }
        // The equator's octant midpoints sit on the inner diamond: (1,1,0)/√2 at (½, ½).
        let d = Octahedral
            .pixel_to_dir(0, ab_pixel(DVec2::new(0.5, 0.5), DIMS), DIMS)
            .unwrap();
        // 1e-15 rad: one normalisation.
        assert_dir_close(
            d,
            DVec3::new(1.0, 1.0, 0.0).normalize(),
            1e-15,
            "equator x=y",
        );
    }

    #[test]
    fn round_trip_from_directions() {
        let mut dirs = fibonacci(20_000);
        dirs.extend(octahedral_seam_dirs());
        let worst = max_round_trip(&Octahedral, &dirs, DIMS);
        // 1e-14 rad: an L1 normalisation, the fold, pixels and back, one normalisation.
        assert!(worst < 1e-14, "worst {worst:e} rad");
    }

    #[test]
    fn continuous_across_the_inner_folds() {
        // The equator (the inner diamond) and the upper meridians x = 0, y = 0 (the square's
        // midlines). The lower meridians are the outer edges: `outer_edges_mirror_fold`.
        let eps = 1e-7;
        for k in 0..400 {
            let phi = std::f64::consts::TAU * (k as f64 + 0.25) / 400.0;
            let d = DVec3::new(phi.cos(), phi.sin(), 0.0);
            let s = straddle(&Octahedral, d, DVec3::Z, eps, DIMS);
            // 10·ε·N px: the map spans at most ~1.5·N px per radian (the stretch near the
            // octahedron's vertices is bounded), so 2ε rad is far below this; a jump is O(N).
            assert!(s.pa.distance(s.pb) < 10.0 * eps * N as f64, "equator {s:?}");
            // Upper-hemisphere meridians: across x = 0 and across y = 0.
            let t = phi.sin().abs() * 0.999;
            let up = DVec3::new(0.0, t.copysign(phi.cos()), (1.0 - t * t).sqrt());
            let s = straddle(&Octahedral, up, DVec3::X, eps, DIMS);
            assert!(s.pa.distance(s.pb) < 10.0 * eps * N as f64, "x=0 {s:?}");
            let up = DVec3::new(up.y, 0.0, up.z);
            let s = straddle(&Octahedral, up, DVec3::Y, eps, DIMS);
            assert!(s.pa.distance(s.pb) < 10.0 * eps * N as f64, "y=0 {s:?}");
        }
    }

    #[test]
    fn outer_edges_mirror_fold() {
        // Directions a hair either side of the lower meridians (x = 0 or y = 0, z < 0) land
        // on one outer edge at points mirrored about its midpoint, and show neighbouring
        // directions.
        let eps = 1e-7;
        let e = N as f64 - 0.5;
        for k in 1..200 {
            let th = std::f64::consts::FRAC_PI_2 * k as f64 / 200.0; // from -Z towards the equator
            let (st, ct) = th.sin_cos();
            for (d, t) in [
                (DVec3::new(0.0, st, -ct), DVec3::X),
                (DVec3::new(0.0, -st, -ct), DVec3::X),
                (DVec3::new(st, 0.0, -ct), DVec3::Y),
                (DVec3::new(-st, 0.0, -ct), DVec3::Y),
            ] {
                let s = straddle(&Octahedral, d, t, eps, DIMS);
                // Mirror about the edge's midpoint: one coordinate on the edge (within
                // 10·ε·N px), the other reflected about the centre (N-1)/2.
                let on_edge = |p: DVec2| {
                    let m = (p.x + 0.5).min(e - p.x).min(p.y + 0.5).min(e - p.y);
                    m < 10.0 * eps * N as f64
                };
                assert!(on_edge(s.pa) && on_edge(s.pb), "{s:?}");
                let mirrored = if t == DVec3::X {
                    DVec2::new(N as f64 - 1.0 - s.pb.x, s.pb.y)
                } else {
                    DVec2::new(s.pb.x, N as f64 - 1.0 - s.pb.y)
                };
                assert!(s.pa.distance(mirrored) < 10.0 * eps * N as f64, "{s:?}");
                // 1e-14 rad: f64 rounding of the round trip.
                assert!((s.gap - 2.0 * eps).abs() < 1e-14, "{s:?}");
            }
        }
    }

    #[test]
    fn extent_and_clamp() {
        let c = (N as f64 - 1.0) / 2.0;
        assert!(Octahedral
            .pixel_to_dir(0, DVec2::new(-0.5, c), DIMS)
            .is_some());
        assert!(Octahedral
            .pixel_to_dir(0, DVec2::new(-0.51, c), DIMS)
            .is_none());
        assert!(Octahedral.pixel_to_dir(1, DVec2::new(c, c), DIMS).is_none());
        let far = Octahedral
            .pixel_to_dir_nearest(0, DVec2::new(1e6, c), DIMS)
            .unwrap();
        assert_dir_close(far, DVec3::X, 1e-15, "clamped to +X");
        assert!(Octahedral::encode(DVec3::ZERO).is_none());
        // Tiny and huge inputs: scaled before the L1 norm.
        assert_eq!(
            Octahedral::encode(DVec3::new(1e-320, 0.0, 0.0)),
            Some(DVec2::X)
        );
        assert_eq!(
            Octahedral::encode(DVec3::new(0.0, 1e308, 1e308)),
            Some(DVec2::new(0.0, 0.5))
        );
    }
}
