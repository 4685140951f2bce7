//! Mitsuba 3's `perspective` sensor with a `look_at` transform, reproduced ray for ray.
//!
//! # Convention (written once here; checked against Mitsuba in `docs/mitsuba.md` and
//! pinned by `tests/test_against_mitsuba.py`)
//! `look_at(origin, target, up)`: `f = normalize(target - origin)`, `right = normalize(f × up)`,
//! `up' = right × f`. `fov` (degrees) spans the film's **x** axis (Mitsuba's default
//! `fov_axis = "x"`). Film row 0 is the top, column 0 the left. The pixel-centre ray of
//! (row `j`, column `i`) on a W×H film, at sample offset `(fx, fy)` inside the pixel (½, ½ is
//! the centre), has direction ∝ `f + (2sx-1)·t·right + (1-2sy)·t·(H/W)·up'` with
//! `sx = (i+fx)/W`, `sy = (j+fy)/H`, `t = tan(fov/2)`.
//!
//! The eye space of this camera (OpenGL's, see [`crate::envmap::param::sphere_gl`]) has axes
//! `x = right`, `y = up'`, `z = -f`; [`Camera::frame`] returns them as the columns of the
//! eye→world rotation.

use crate::error::{invalid, Result};
use crate::math::direction::normalize;
use glam::{DMat3, DVec3};

/// A pinhole camera exactly as Mitsuba's `perspective` sensor with `look_at`.
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    pub origin: DVec3,
    pub forward: DVec3,
    pub right: DVec3,
    pub up: DVec3,
    pub width: usize,
    pub height: usize,
    tan_half: f64,
}

impl Camera {
    /// Builds the camera; errors for a degenerate frame (target at the origin, up parallel to
    /// the view direction), a field of view outside (0°, 180°) or an empty film.
    pub fn look_at(
        origin: [f64; 3],
        target: [f64; 3],
        up: [f64; 3],
        fov_deg: f64,
        width: usize,
        height: usize,
    ) -> Result<Self> {
        let all = origin.iter().chain(&target).chain(&up);
        if !all.clone().all(|v| v.is_finite()) {
            return Err(invalid!("camera: origin, target and up must be finite"));
        }
        if !(fov_deg > 0.0 && fov_deg < 180.0) {
            return Err(invalid!(
                "camera: fov must be in (0, 180) degrees, got {fov_deg}"
            ));
        }
        crate::util::limits::check_image("camera film", width, height, 3)?;
        let o = DVec3::from(origin);
        let f = normalize((DVec3::from(target) - o).to_array())
            .ok_or_else(|| invalid!("camera: target coincides with origin"))?;
        let f = DVec3::from(f);
        let r = f.cross(DVec3::from(up));
        if r.length() < 1e-12 * DVec3::from(up).length().max(1e-300) {
            return Err(invalid!(
                "camera: up vector is zero or parallel to the view direction"
            ));
        }
        let r = r.normalize();
        let u = r.cross(f);
        Ok(Self {
            origin: o,
            forward: f,
            right: r,
            up: u,
            width,
            height,
            tan_half: (fov_deg.to_radians() * 0.5).tan(),
        })
    }

    /// The unit direction of the ray through (row `j`, column `i`) at offset `(fx, fy)`.
    #[inline]
    pub fn ray_dir(&self, i: usize, j: usize, fx: f64, fy: f64) -> DVec3 {
        self.ray_dir_from(self.film_x(i, fx), self.film_y(j, fy))
    }

    /// The `right` coefficient of [`Camera::ray_dir`] for column `i` at offset `fx`:
    /// `(2sx - 1)·t`. With [`Camera::film_y`] and [`Camera::ray_dir_from`] it gives the same
    /// direction bit for bit, so a renderer can hoist the per-column and per-row parts.
    #[inline]
    pub fn film_x(&self, i: usize, fx: f64) -> f64 {
        let sx = (i as f64 + fx) / self.width as f64;
        (2.0 * sx - 1.0) * self.tan_half
    }

    /// The `up` coefficient of [`Camera::ray_dir`] for row `j` at offset `fy`:
    /// `(1 - 2sy)·t·(H/W)`.
    #[inline]
    pub fn film_y(&self, j: usize, fy: f64) -> f64 {
        let sy = (j as f64 + fy) / self.height as f64;
        let aspect = self.height as f64 / self.width as f64;
        (1.0 - 2.0 * sy) * self.tan_half * aspect
    }

    /// `normalize(forward + cx·right + cy·up)`: the ray direction from the film coefficients.
    #[inline]
    pub fn ray_dir_from(&self, cx: f64, cy: f64) -> DVec3 {
        (self.forward + cx * self.right + cy * self.up).normalize()
    }

    /// [`Camera::ray_dir_from`] for every `cx` of a row with coefficient `cy`, into the
    /// components `x`, `y`, `z` (resized): the same operations in the same order (bit-identical
    /// to [`Camera::ray_dir`]), in a loop without branches that the compiler vectorises.
    #[inline]
    pub fn row_dirs(
        &self,
        cx: &[f64],
        cy: f64,
        x: &mut Vec<f64>,
        y: &mut Vec<f64>,
        z: &mut Vec<f64>,
    ) {
        let n = cx.len();
        x.resize(n, 0.0);
        y.resize(n, 0.0);
        z.resize(n, 0.0);
        let b = self.row_term(cy);
        for (((&c, dx), dy), dz) in cx
            .iter()
            .zip(x.iter_mut())
            .zip(y.iter_mut())
            .zip(z.iter_mut())
        {
            let d = self.dir_at(c, b);
            (*dx, *dy, *dz) = (d.x, d.y, d.z);
        }
    }

    /// The per-row part of [`Camera::dir_at`]: `cy·up`.
    #[inline]
    pub fn row_term(&self, cy: f64) -> DVec3 {
        cy * self.up
    }

    /// [`Camera::ray_dir_from`] with the row's term `b = cy·up` ([`Camera::row_term`]) hoisted:
    /// the same operations in the same order, bit-identical. Always inlined, so that a
    /// caller's loop over a row vectorises (and is compiled for the caller's target features).
    #[allow(clippy::inline_always)]
    #[inline(always)]
    pub fn dir_at(&self, cx: f64, b: DVec3) -> DVec3 {
        let (f, r) = (self.forward, self.right);
        let vx = f.x + cx * r.x + b.x;
        let vy = f.y + cx * r.y + b.y;
        let vz = f.z + cx * r.z + b.z;
        // glam's normalize: v · (1 / sqrt(v·v)).
        let k = 1.0 / (vx * vx + vy * vy + vz * vz).sqrt();
        DVec3::new(vx * k, vy * k, vz * k)
    }

    /// The eye→world rotation: columns are eye-space x (right), y (up), z (towards viewer).
    pub fn frame(&self) -> DMat3 {
        DMat3::from_cols(self.right, self.up, -self.forward)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_pixel_looks_at_the_target_and_row_zero_is_up() {
        let c = Camera::look_at([0.0, 0.0, 5.0], [0.0; 3], [0.0, 1.0, 0.0], 40.0, 101, 51).unwrap();
        let d = c.ray_dir(50, 25, 0.5, 0.5);
        // 1e-15: the centre pixel's offsets cancel exactly up to f64 rounding.
        assert!((d - DVec3::NEG_Z).length() < 1e-15);
        assert!(c.ray_dir(50, 0, 0.5, 0.5).y > 0.0);
        assert!(c.ray_dir(100, 25, 0.5, 0.5).x > 0.0);
        // fov spans x: the left edge of the film is fov/2 off axis.
        let edge = c.ray_dir(0, 25, 0.0, 0.5);
        assert!((edge.x.atan2(-edge.z).abs() - 20f64.to_radians()).abs() < 1e-12);
        // Eye space of a camera looking down -Z with +Y up is world space.
        assert!((c.frame() - DMat3::IDENTITY).abs_diff_eq(DMat3::ZERO, 1e-15));
    }

    #[test]
    fn hoisted_row_directions_equal_ray_dir_bit_for_bit() {
        let c = Camera::look_at(
            [0.3, 1.2, 5.0],
            [0.1, 0.0, -0.2],
            [0.1, 1.0, 0.0],
            37.0,
            61,
            23,
        )
        .unwrap();
        let (mut x, mut y, mut z) = (Vec::new(), Vec::new(), Vec::new());
        for (fx, fy) in [(0.5, 0.5), (0.125, 0.875)] {
            let cx: Vec<f64> = (0..c.width).map(|i| c.film_x(i, fx)).collect();
            for j in 0..c.height {
                c.row_dirs(&cx, c.film_y(j, fy), &mut x, &mut y, &mut z);
                for i in 0..c.width {
                    let d = c.ray_dir(i, j, fx, fy);
                    assert_eq!([x[i], y[i], z[i]], d.to_array(), "({i}, {j})");
                }
            }
        }
    }

    #[test]
    fn degenerate_cameras_are_errors() {
        let z = [0.0; 3];
        assert!(Camera::look_at(z, z, [0.0, 1.0, 0.0], 40.0, 8, 8).is_err());
        assert!(Camera::look_at([0.0, 5.0, 0.0], z, [0.0, 1.0, 0.0], 40.0, 8, 8).is_err());
        assert!(Camera::look_at([0.0, 0.0, 5.0], z, [0.0, 1.0, 0.0], 180.0, 8, 8).is_err());
        assert!(Camera::look_at([0.0, 0.0, 5.0], z, [0.0, 1.0, 0.0], 40.0, 0, 8).is_err());
    }
}
