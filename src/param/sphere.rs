//! The GL sphere map as a [`Parametrization`]: one N×N face, eye space, row 0 at the top.
//! The formulas and the singular back direction are documented in [`crate::sphere_gl`].

use super::Parametrization;
use crate::image::Wrap;
use crate::sphere_gl::{sphere_dir, sphere_uv};
use glam::{DVec2, DVec3};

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
        // The inverse of crate::sphere_gl inlined for the resampling hot loop: s = 2u - 1 and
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
mod tests {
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
