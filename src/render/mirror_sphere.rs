//! A mirror sphere under a distant environment, rendered with Mitsuba's camera (see
//! [`crate::render::camera`]) and an analytic ray–sphere hit, shaded one of two ways:
//!
//! - [`Shading::Exact`]: the reflected direction looked up in the original lat-long panorama
//!   — the approximation-free distant-environment answer, equal to Mitsuba's mirror render;
//! - [`Shading::SphereMap`]: the reflected direction, rotated into the map's eye space, looked
//!   up per pixel in a sphere map — the approximation under test.
//!
//! Camera rays that miss show the environment itself (as Mitsuba's envmap does).

use crate::error::Result;
use crate::geometry::sphere::Sphere;
use crate::image::{Image, ImageView};
use crate::render::camera::Camera;
use crate::render::method::Method;
use crate::render::{render_sphere, SphereMapInput, Texgen};
use glam::DMat3;

/// How the mirror is shaded.
#[derive(Clone, Copy, Debug)]
pub enum Shading<'a> {
    /// Exact lookup in the lat-long environment.
    Exact,
    /// Per-pixel lookup in `map`, a sphere map made for a viewer with eye→world rotation
    /// `view` (the render camera's own [`Camera::frame`] for an up-to-date map).
    SphereMap { map: ImageView<'a>, view: DMat3 },
}

/// The colour image (H×W×channels) and the object mask (true where the pixel-centre ray hits).
#[derive(Debug)]
pub struct Render {
    pub image: Image,
    pub mask: Vec<bool>,
}

/// Renders the mirror sphere `sphere` seen by `camera` in the environment `env`, one ray per
/// pixel centre: [`crate::render::render_sphere`] with `exact`, or, for a sphere map made for
/// any view, `spheremap-stale` (whose lookup rotates R into that view: with the camera's own
/// frame it is `spheremap-pixel`).
pub fn render_mirror_sphere(
    env: &ImageView<'_>,
    camera: &Camera,
    sphere: &Sphere,
    shading: Shading<'_>,
) -> Result<Render> {
    let (method, map) = match shading {
        Shading::Exact => (Method::Exact, None),
        Shading::SphereMap { map, view } => (
            Method::SpheremapStale,
            Some(SphereMapInput {
                map,
                view: Some(view),
                texgen: Texgen::Stable,
            }),
        ),
    };
    let f = render_sphere(env, camera, sphere, method, map, 1)?;
    Ok(Render {
        image: f.color,
        mask: f.mask,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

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
