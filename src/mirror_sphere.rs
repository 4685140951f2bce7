//! A mirror sphere under a distant environment, rendered with Mitsuba's camera (see
//! [`crate::camera`]) and an analytic ray–sphere hit, shaded one of two ways:
//!
//! - [`Shading::Exact`]: the reflected direction looked up in the original lat-long panorama
//!   — the approximation-free distant-environment answer, equal to Mitsuba's mirror render;
//! - [`Shading::SphereMap`]: the reflected direction, rotated into the map's eye space, looked
//!   up per pixel in a sphere map — the approximation under test.
//!
//! Camera rays that miss show the environment itself (as Mitsuba's envmap does).

use crate::camera::Camera;
use crate::error::{invalid, Result};
use crate::image::{Image, ImageView};
use crate::latlong_mitsuba::latlong_lookup;
use crate::reflect::reflect;
use crate::sphere_gl::spheremap_lookup;
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// How the mirror is shaded.
#[derive(Clone, Copy, Debug)]
pub enum Shading<'a> {
    /// Exact lookup in the lat-long environment.
    Exact,
    /// Per-pixel lookup in `map`, a sphere map made for a viewer with eye→world rotation
    /// `view` (the render camera's own [`Camera::frame`] for an up-to-date map).
    SphereMap { map: ImageView<'a>, view: DMat3 },
}

/// A sphere.
#[derive(Clone, Copy, Debug)]
pub struct Sphere {
    pub center: DVec3,
    pub radius: f64,
}

/// The colour image (H×W×channels) and the object mask (true where the pixel-centre ray hits).
#[derive(Debug)]
pub struct Render {
    pub image: Image,
    pub mask: Vec<bool>,
}

/// The nearest positive hit distance of the ray `o + t d` (`d` unit) with the sphere.
#[inline]
fn hit(o: DVec3, d: DVec3, s: &Sphere) -> Option<f64> {
    let oc = o - s.center;
    let b = oc.dot(d);
    // c = |oc|² - r², written as a product to keep precision when the camera is far away.
    let c = (oc.length() - s.radius) * (oc.length() + s.radius);
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    // The stable root: q = -(b + sign(b)·√disc); roots q and c/q.
    let q = -(b + b.signum() * disc.sqrt());
    let (t0, t1) = if q == 0.0 { (0.0, 0.0) } else { (q, c / q) };
    let t = t0.min(t1);
    (t > 0.0).then_some(t)
}

/// Renders the mirror sphere `sphere` seen by `camera` in the environment `env`, one ray per
/// pixel centre.
pub fn render_mirror_sphere(
    env: &ImageView<'_>,
    camera: &Camera,
    sphere: &Sphere,
    shading: Shading<'_>,
) -> Result<Render> {
    if !(sphere.radius > 0.0 && sphere.radius.is_finite() && sphere.center.is_finite()) {
        return Err(invalid!(
            "sphere: radius must be positive and finite, centre finite"
        ));
    }
    if (camera.origin - sphere.center).length() <= sphere.radius {
        return Err(invalid!(
            "camera is inside the mirror sphere (a one-sided mirror shows black)"
        ));
    }
    if let Shading::SphereMap { map, .. } = &shading {
        if map.width != map.height {
            return Err(invalid!(
                "sphere map must be square, got {}x{}",
                map.width,
                map.height
            ));
        }
        if map.channels != env.channels {
            return Err(invalid!(
                "sphere map has {} channels, environment {}",
                map.channels,
                env.channels
            ));
        }
    }
    let (w, h, ch) = (camera.width, camera.height, env.channels);
    let mut image = Image::zeros(w, h, ch)?;
    let mut mask = vec![false; w * h];
    image
        .data
        .par_chunks_mut(w * ch)
        .zip(mask.par_chunks_mut(w))
        .enumerate()
        .for_each(|(j, (row, mrow))| {
            for i in 0..w {
                let d = camera.ray_dir(i, j, 0.5, 0.5);
                let out = &mut row[i * ch..(i + 1) * ch];
                let Some(t) = hit(camera.origin, d, sphere) else {
                    latlong_lookup(env, d.to_array(), out);
                    continue;
                };
                mrow[i] = true;
                let p = camera.origin + t * d;
                let n = ((p - sphere.center) / sphere.radius).normalize();
                let r = DVec3::from(reflect(d.to_array(), n.to_array()));
                match &shading {
                    Shading::Exact => {
                        latlong_lookup(env, r.to_array(), out);
                    }
                    Shading::SphereMap { map, view } => {
                        let r_eye = view.transpose() * r;
                        spheremap_lookup(map, r_eye.to_array(), out);
                    }
                }
            }
        });
    Ok(Render { image, mask })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(w: usize, h: usize) -> Camera {
        Camera::look_at([0.0, 0.0, 5.0], [0.0; 3], [0.0, 1.0, 0.0], 30.0, w, h).unwrap()
    }

    #[test]
    fn constant_environment_renders_constant() {
        let env = Image {
            width: 8,
            height: 4,
            channels: 3,
            data: vec![0.5; 96],
        };
        let s = Sphere {
            center: DVec3::ZERO,
            radius: 1.0,
        };
        let r = render_mirror_sphere(&env.view(), &camera(32, 24), &s, Shading::Exact).unwrap();
        assert!(r.image.data.iter().all(|&v| v == 0.5));
        let hits = r.mask.iter().filter(|&&m| m).count();
        // Analytic disk: the sphere subtends asin(1/5); on the film its radius in pixels is
        // tan(asin(0.2)) / tan(15°) · 16. 10%: a 32-pixel-wide disk's pixel count vs its area.
        let rad = (0.2_f64.asin().tan() / 15f64.to_radians().tan()) * 16.0;
        let area = std::f64::consts::PI * rad * rad;
        assert!((hits as f64 - area).abs() < 0.1 * area, "{hits} vs {area}");
    }

    #[test]
    fn centre_pixel_reflects_straight_back() {
        // Env: +Z hemisphere (image centre columns) bright.
        let (w, h) = (16, 8);
        let mut data = vec![0.0_f32; w * h];
        for j in 0..h {
            for i in 6..10 {
                data[j * w + i] = 1.0;
            }
        }
        let env = ImageView::new(w, h, 1, &data).unwrap();
        let s = Sphere {
            center: DVec3::ZERO,
            radius: 1.0,
        };
        let r = render_mirror_sphere(&env, &camera(33, 33), &s, Shading::Exact).unwrap();
        assert!(r.mask[16 * 33 + 16]);
        assert_eq!(r.image.data[16 * 33 + 16], 1.0);
    }

    #[test]
    fn camera_inside_and_bad_maps_are_errors() {
        let env = Image {
            width: 8,
            height: 4,
            channels: 3,
            data: vec![0.5; 96],
        };
        let s = Sphere {
            center: DVec3::new(0.0, 0.0, 5.0),
            radius: 1.0,
        };
        assert!(render_mirror_sphere(&env.view(), &camera(8, 8), &s, Shading::Exact).is_err());
        let s = Sphere {
            center: DVec3::ZERO,
            radius: 1.0,
        };
        let map = Image {
            width: 4,
            height: 2,
            channels: 3,
            data: vec![0.0; 24],
        };
        let sh = Shading::SphereMap {
            map: map.view(),
            view: DMat3::IDENTITY,
        };
        assert!(render_mirror_sphere(&env.view(), &camera(8, 8), &s, sh).is_err());
    }
}
