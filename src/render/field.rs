//! The reflected directions of a frame's pixel-centre rays, with their screen-space
//! differentials: what a filtered environment lookup (trilinear, EWA) needs to size its
//! footprint, for any parametrization, without shading anything.
//!
//! `r` at pixel (row `j`, column `i`) is `reflect(d, n)` of the pixel-centre ray, the same
//! direction the `exact` method of [`crate::render`] looks up. The differentials are per pixel
//! step along x (column +1) and y (row +1), by central differences of rays offset by
//! ±[`STEP`] pixel, traced and reflected like the centre ray; where one offset misses the
//! object (the silhouette) the one-sided difference with the centre is used. Central
//! differences approximate Igehy's analytic ray differentials to `O(STEP²)` (pinned against
//! them on the sphere in `tests/test_sweep.py`), and work unchanged on meshes.

use crate::error::Result;
use crate::geometry::shape::Shape;
use crate::math::reflect::reflect;
use crate::render::camera::Camera;
use glam::DVec3;
use rayon::prelude::*;

/// The differentials' offset, in pixels: small enough that the central difference is the
/// derivative to ~1e-3 relative on a sphere seen at 64 px, large enough to be far from f64
/// cancellation (directions change by ~1e-3 per pixel; 1e-16 / (1e-3 · 0.25) ≈ 4e-13).
pub const STEP: f64 = 0.25;

/// Per-pixel reflection geometry of a `width × height` frame, row 0 at the top; `r`, `dr_dx`
/// and `dr_dy` are zero where `mask` is false (the pixel-centre ray misses).
#[derive(Debug)]
pub struct Field {
    pub width: usize,
    pub height: usize,
    pub mask: Vec<bool>,
    pub r: Vec<[f64; 3]>,
    pub dr_dx: Vec<[f64; 3]>,
    pub dr_dy: Vec<[f64; 3]>,
}

/// The reflected direction of the camera ray through `(i + fx, j + fy)`, if it hits.
fn reflected(
    camera: &Camera,
    shape: &dyn Shape,
    i: usize,
    j: usize,
    fx: f64,
    fy: f64,
) -> Option<DVec3> {
    let d = camera.ray_dir(i, j, fx, fy);
    let h = shape.intersect(camera.origin, d, 0.0, f64::INFINITY)?;
    Some(DVec3::from(reflect(d.to_array(), h.normal.to_array())))
}

/// The derivative from samples at `-STEP`, `0` and `+STEP` (pixels), any of them missing.
fn derivative(minus: Option<DVec3>, centre: DVec3, plus: Option<DVec3>) -> DVec3 {
    match (minus, plus) {
        (Some(m), Some(p)) => (p - m) / (2.0 * STEP),
        (None, Some(p)) => (p - centre) / STEP,
        (Some(m), None) => (centre - m) / STEP,
        (None, None) => DVec3::ZERO,
    }
}

/// The reflection field of `shape` seen by `camera` (see the module docs).
pub fn reflection_field(camera: &Camera, shape: &dyn Shape) -> Result<Field> {
    let (w, h) = (camera.width, camera.height);
    crate::util::limits::check_image("reflection field", w, h, 9)?;
    let rows: Vec<Vec<Option<[[f64; 3]; 3]>>> = (0..h)
        .into_par_iter()
        .map(|j| {
            (0..w)
                .map(|i| {
                    let c = reflected(camera, shape, i, j, 0.5, 0.5)?;
                    let dx = derivative(
                        reflected(camera, shape, i, j, 0.5 - STEP, 0.5),
                        c,
                        reflected(camera, shape, i, j, 0.5 + STEP, 0.5),
                    );
                    let dy = derivative(
                        reflected(camera, shape, i, j, 0.5, 0.5 - STEP),
                        c,
                        reflected(camera, shape, i, j, 0.5, 0.5 + STEP),
                    );
                    Some([c.to_array(), dx.to_array(), dy.to_array()])
                })
                .collect()
        })
        .collect();
    let mut f = Field {
        width: w,
        height: h,
        mask: Vec::with_capacity(w * h),
        r: Vec::with_capacity(w * h),
        dr_dx: Vec::with_capacity(w * h),
        dr_dy: Vec::with_capacity(w * h),
    };
    for px in rows.into_iter().flatten() {
        let [r, dx, dy] = px.unwrap_or([[0.0; 3]; 3]);
        f.mask.push(px.is_some());
        f.r.push(r);
        f.dr_dx.push(dx);
        f.dr_dy.push(dy);
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::sphere::Sphere;

    fn setup() -> (Camera, Sphere) {
        let cam =
            Camera::look_at([0.0, 0.5, 4.0], [0.0; 3], [0.0, 1.0, 0.0], 40.0, 48, 40).unwrap();
        (
            cam,
            Sphere {
                center: DVec3::ZERO,
                radius: 1.0,
            },
        )
    }

    #[test]
    fn centre_directions_are_the_exact_renders_and_differentials_match_finer_steps() {
        let (cam, s) = setup();
        let f = reflection_field(&cam, &s).unwrap();
        let hits = f.mask.iter().filter(|&&m| m).count();
        let mut worst = 0.0_f64;
        assert!(hits > 100, "{hits}");
        for j in 0..cam.height {
            for i in 0..cam.width {
                let k = j * cam.width + i;
                let want = reflected(&cam, &s, i, j, 0.5, 0.5);
                assert_eq!(f.mask[k], want.is_some());
                if let Some(r) = want {
                    assert_eq!(f.r[k], r.to_array());
                    // A pixel whose neighbours hit (not at the silhouette, where the derivative
                    // diverges like 1/cos and no finite step is the derivative): the central
                    // difference agrees with one at a 100× finer step to O(STEP²); 2e-2
                    // relative: measured 9.3e-3 worst, on the pixels next to the silhouette.
                    let at = |fx: f64| reflected(&cam, &s, i, j, fx, 0.5);
                    let e = STEP / 100.0;
                    let coarse = (at(-0.5), at(1.5));
                    let fine = (at(0.5 - e), at(0.5 + e));
                    if let ((Some(_), Some(_)), (Some(a), Some(b))) = (coarse, fine) {
                        let d = (b - a) / (2.0 * e);
                        let got = DVec3::from(f.dr_dx[k]);
                        assert!(
                            (got - d).length() <= 2e-2 * d.length(),
                            "({i}, {j}) {:e}",
                            (got - d).length() / d.length()
                        );
                        worst = worst.max((got - d).length() / d.length());
                    }
                } else {
                    assert_eq!(f.r[k], [0.0; 3]);
                }
            }
        }
        println!("worst relative differential error {worst:.2e}");
    }
}
