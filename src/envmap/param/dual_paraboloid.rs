//! The dual-paraboloid map (W. Heidrich & H.-P. Seidel, "View-independent Environment Maps",
//! Eurographics/SIGGRAPH Workshop on Graphics Hardware 1998) as a [`Parametrization`]: two
//! N×N faces, each a disk inscribed in the square.
//!
//! # Convention (written once here)
//! World space. **Face 0 = front = the +Z hemisphere** (z ≥ 0, the equator z = 0 included),
//! **face 1 = back = the -Z hemisphere** (z < 0). Both faces are laid out alike, **+X to the
//! right, +Y at the top**, with disk coordinates `(s, t) ∈ [-1, 1]²` (s right, t up),
//! texel-centred: `x = (s + 1)/2 · N - ½`, `y = (1 - t)/2 · N - ½`. So the front face is the
//! +Z hemisphere seen from outside along +Z (like the GL sphere map), the back face is the -Z
//! hemisphere as a GL camera at the centre looking down -Z sees it, and **an equator
//! direction lands on the same pixel of both faces** (the rim circle is the seam).
//!
//! A paraboloid `f(s, t) = ½ - ½(s² + t²)` reflects the rays from its focus into parallel
//! rays; for a unit direction `d` the point is `(s, t) = (x, y)/(1 + |z|)` on the face of
//! the sign of z, inversely `d = (2s, 2t, ±(1 - ρ²))/(1 + ρ²)`, `ρ² = s² + t²`. (This is
//! the stereographic projection from the opposite pole: conformal, so texels stay square,
//! and `dω = 4/(1 + ρ²)² ds dt`, from 4 at the centre to 1 at the rim — the ratio 4.)
//!
//! Outside the disk `ρ > 1` a face shows no direction: [`Parametrization::pixel_to_dir`] is
//! `None` there (up to `RIM_SLACK`, a few roundings, so that rim directions round-trip), and
//! [`Parametrization::pixel_to_dir_nearest`] projects the point radially onto the rim (the
//! equator). Wrap: clamp (the corners outside the disk hold the rim's continuation).

use super::Parametrization;
use crate::image::Wrap;
use glam::{DVec2, DVec3};

/// How far past ρ² = 1 a point still counts as on the rim: f64 rounding of a rim direction's
/// pixel coordinates and back moves ρ² by a few 1e-16; 1e-12 is 5e-13 of the radius.
const RIM_SLACK: f64 = 1e-12;

/// The dual paraboloid: face 0 the +Z hemisphere, face 1 the -Z hemisphere, +X right, +Y up.
#[derive(Clone, Copy, Debug, Default)]
pub struct DualParaboloid;

impl DualParaboloid {
    /// The face and disk coordinates `(s, t)` of direction `d` (any positive length); `None`
    /// for a zero or non-finite `d`.
    pub fn encode(d: DVec3) -> Option<(usize, DVec2)> {
        let d = d.try_normalize().or_else(|| {
            // try_normalize gives up on tiny or huge finite vectors: rescale first.
            let m = d.abs().max_element();
            (d.is_finite() && m > 0.0).then(|| (d / m).normalize())
        })?;
        let face = usize::from(d.z < 0.0);
        // 1 + |z| ≥ 1: no cancellation anywhere, and |(s, t)| ≤ 1 up to rounding.
        Some((face, DVec2::new(d.x, d.y) / (1.0 + d.z.abs())))
    }

    /// The unit direction at disk coordinates `st` of `face`, `st` inside the closed disk.
    pub fn decode(face: usize, st: DVec2) -> DVec3 {
        let r2 = st.length_squared().min(1.0);
        let z = (1.0 - r2) / (1.0 + r2);
        let xy = st * (2.0 / (1.0 + r2));
        DVec3::new(xy.x, xy.y, if face == 0 { z } else { -z })
    }

    /// Disk coordinates at continuous pixel coordinates `p`.
    fn st(p: DVec2, dims: (usize, usize)) -> DVec2 {
        DVec2::new(
            2.0 * (p.x + 0.5) / dims.0 as f64 - 1.0,
            1.0 - 2.0 * (p.y + 0.5) / dims.1 as f64,
        )
    }
}

impl Parametrization for DualParaboloid {
    fn name(&self) -> &'static str {
        "dual_paraboloid"
    }
    fn faces(&self) -> usize {
        2
    }
    fn face_dims(&self, n: usize) -> (usize, usize) {
        (n, n)
    }
    fn dir_to_pixel(&self, d: DVec3, dims: (usize, usize)) -> Option<(usize, DVec2)> {
        let (face, st) = DualParaboloid::encode(d)?;
        let p = DVec2::new(
            (st.x + 1.0) * 0.5 * dims.0 as f64 - 0.5,
            (1.0 - st.y) * 0.5 * dims.1 as f64 - 0.5,
        );
        Some((face, p))
    }
    fn pixel_to_dir(&self, face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3> {
        if face >= 2 || !p.is_finite() {
            return None;
        }
        let st = DualParaboloid::st(p, dims);
        let r2 = st.length_squared();
        if !(r2 <= 1.0 + RIM_SLACK) {
            return None;
        }
        // Within the slack: onto the rim, so the direction is on the equator exactly.
        let st = if r2 > 1.0 { st / r2.sqrt() } else { st };
        Some(DualParaboloid::decode(face, st))
    }
    fn pixel_to_dir_nearest(&self, face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3> {
        if face >= 2 || !p.is_finite() {
            return None;
        }
        let st = DualParaboloid::st(p, dims);
        let r2 = st.length_squared();
        let st = if r2 > 1.0 { st / r2.sqrt() } else { st };
        Some(DualParaboloid::decode(face, st))
    }
    fn wrap(&self) -> (Wrap, Wrap) {
        (Wrap::Clamp, Wrap::Clamp)
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{assert_dir_close, fibonacci, max_round_trip, straddle};
    use super::*;

    const N: usize = 64;
    const DIMS: (usize, usize) = (N, N);

    #[test]
    fn axes_land_where_documented() {
        let (c, e) = ((N as f64 - 1.0) / 2.0, N as f64 - 0.5);
        let cases = [
            (DVec3::Z, 0, DVec2::new(c, c)),
            (-DVec3::Z, 1, DVec2::new(c, c)),
            // The equator belongs to the front face, on its rim.
            (DVec3::X, 0, DVec2::new(e, c)),
            (-DVec3::X, 0, DVec2::new(-0.5, c)),
            (DVec3::Y, 0, DVec2::new(c, -0.5)),
            (-DVec3::Y, 0, DVec2::new(c, e)),
        ];
        for (d, f, p) in cases {
            assert_eq!(DualParaboloid.dir_to_pixel(d, DIMS), Some((f, p)), "{d}");
        }
        // (s, t) = (½, 0) shows (0.8, 0, ±0.6) on the two faces: a 3-4-5 triangle.
        let p = DVec2::new(0.75 * N as f64 - 0.5, c);
        let front = DualParaboloid.pixel_to_dir(0, p, DIMS).unwrap();
        let back = DualParaboloid.pixel_to_dir(1, p, DIMS).unwrap();
        // 1e-15 rad: exact inputs, a division each.
        assert_dir_close(front, DVec3::new(0.8, 0.0, 0.6), 1e-15, "front");
        assert_dir_close(back, DVec3::new(0.8, 0.0, -0.6), 1e-15, "back");
        // Row 0's side is +Y on both faces.
        let top = DVec2::new(c, 0.25 * N as f64 - 0.5);
        assert!(DualParaboloid.pixel_to_dir(0, top, DIMS).unwrap().y > 0.5);
        assert!(DualParaboloid.pixel_to_dir(1, top, DIMS).unwrap().y > 0.5);
    }

    /// The lattice, the axes and the equator exactly (z = ±0) and a hair off it.
    fn test_dirs() -> Vec<DVec3> {
        let mut d = fibonacci(20_000);
        d.extend([
            DVec3::X,
            -DVec3::X,
            DVec3::Y,
            -DVec3::Y,
            DVec3::Z,
            -DVec3::Z,
        ]);
        for k in 0..720 {
            let (s, c) = (std::f64::consts::TAU * k as f64 / 720.0).sin_cos();
            for z in [0.0, -0.0, 1e-300, -1e-300, 1e-9, -1e-9] {
                d.push(DVec3::new(c, s, z).normalize());
            }
        }
        d
    }

    #[test]
    fn round_trip_from_directions() {
        let worst = max_round_trip(&DualParaboloid, &test_dirs(), DIMS);
        // 1e-14 rad: a normalisation, a division and back, in f64.
        assert!(worst < 1e-14, "worst {worst:e} rad");
    }

    #[test]
    fn the_equator_matches_across_the_faces() {
        let eps = 1e-7;
        let tol = 10.0 * eps * N as f64;
        for k in 0..720 {
            let (s, c) = (std::f64::consts::TAU * (k as f64 + 0.3) / 720.0).sin_cos();
            let d = DVec3::new(c, s, 0.0);
            let st = straddle(&DualParaboloid, d, DVec3::Z, eps, DIMS);
            assert_eq!((st.fa, st.fb), (0, 1));
            // Same pixel point on both faces: 10·ε·N px, as the map spans N/2 px per radian
            // at the rim (ds/dθ = ½ there) and the two points are ε off the equator.
            assert!(st.pa.distance(st.pb) < tol, "{st:?}");
            // On the rim: the distance from the disk centre is N/2 px.
            let centre = DVec2::splat((N as f64 - 1.0) / 2.0);
            assert!(
                (st.pa.distance(centre) - N as f64 / 2.0).abs() < tol,
                "{st:?}"
            );
            // 1e-14 rad: f64 rounding of the round trip.
            assert!((st.gap - 2.0 * eps).abs() < 1e-14, "{st:?}");
        }
    }

    #[test]
    fn continuous_inside_each_face() {
        let eps = 1e-7;
        for d in fibonacci(2000) {
            let s = straddle(&DualParaboloid, d, d.any_orthonormal_vector(), eps, DIMS);
            if s.fa == s.fb {
                // 10·ε·N px: at most N/2 px per radian (the rim), N/4 at the centre.
                assert!(s.pa.distance(s.pb) < 10.0 * eps * N as f64, "{s:?}");
            }
        }
    }

    #[test]
    fn outside_the_disk_is_none_or_the_rim() {
        let corner = DVec2::new(-0.5, -0.5);
        for face in 0..2 {
            assert!(DualParaboloid.pixel_to_dir(face, corner, DIMS).is_none());
            let d = DualParaboloid
                .pixel_to_dir_nearest(face, corner, DIMS)
                .unwrap();
            // 1e-15 rad: a normalisation of (-1, 1)/√2.
            assert_dir_close(d, DVec3::new(-1.0, 1.0, 0.0).normalize(), 1e-15, "rim");
        }
        // The texel just inside the rim's top point shows a direction; the corner texel not.
        let c = (N as f64 - 1.0) / 2.0;
        assert!(DualParaboloid
            .pixel_to_dir(0, DVec2::new(c, -0.5), DIMS)
            .is_some());
        assert!(DualParaboloid.pixel_to_dir(0, DVec2::ZERO, DIMS).is_none());
        assert!(DualParaboloid
            .pixel_to_dir(2, DVec2::splat(c), DIMS)
            .is_none());
        assert!(DualParaboloid
            .pixel_to_dir(0, DVec2::new(f64::NAN, 0.0), DIMS)
            .is_none());
        assert!(DualParaboloid.dir_to_pixel(DVec3::ZERO, DIMS).is_none());
    }
}
