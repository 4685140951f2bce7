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
use crate::method::Method;
use crate::render::{render_sphere, SphereMapInput};
use crate::shape::{Hit, Shape};
use glam::{DMat3, DVec3};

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

impl Sphere {
    /// Errors unless the radius is positive and finite, the centre finite and `eye` outside.
    pub fn check_outside(&self, eye: DVec3) -> Result<()> {
        if !(self.radius > 0.0 && self.radius.is_finite() && self.center.is_finite()) {
            return Err(invalid!(
                "sphere: radius must be positive and finite, centre finite"
            ));
        }
        if (eye - self.center).length() <= self.radius {
            return Err(invalid!(
                "camera is inside the mirror sphere (a one-sided mirror shows black)"
            ));
        }
        Ok(())
    }
}

/// The ray–sphere hit: the nearer root of `|o + t d - c|² = r²` (`d` unit) inside
/// `(t_min, t_max)`, else the farther; normal `normalize(p - c)` (outward), `prim` 0, `bary` `[0, 0]`.
impl Shape for Sphere {
    #[inline]
    fn intersect(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Option<Hit> {
        let k = self.ray_constants(o);
        let l = self.hit_lanes(&k, d, t_min, t_max);
        l.hit.then_some(Hit {
            t: l.t,
            position: l.position,
            normal: l.normal,
            prim: 0,
            bary: [0.0, 0.0],
        })
    }

    #[inline]
    fn as_sphere(&self) -> Option<&Sphere> {
        Some(self)
    }
}

/// What [`Sphere::hit_lanes`] needs of a ray origin, fixed for all rays from it (a camera's).
#[derive(Clone, Copy, Debug)]
pub struct RayConstants {
    pub origin: DVec3,
    /// `origin - center`.
    pub oc: DVec3,
    /// `|oc|² - r²`, as `(|oc| - r)(|oc| + r)`.
    pub c: f64,
}

/// [`Sphere::hit_lanes`]'s answer: `hit`, and where it holds the hit's `t`, `position`,
/// `normal` (elsewhere unspecified, possibly NaN).
#[derive(Clone, Copy, Debug)]
pub struct HitLanes {
    pub hit: bool,
    pub t: f64,
    pub position: DVec3,
    pub normal: DVec3,
}

impl Sphere {
    /// The per-origin part of the ray–sphere hit.
    #[inline]
    pub fn ray_constants(&self, o: DVec3) -> RayConstants {
        let oc = o - self.center;
        // c = |oc|² - r², written as a product to keep precision when the camera is far away.
        let l = oc.length();
        RayConstants {
            origin: o,
            oc,
            c: (l - self.radius) * (l + self.radius),
        }
    }

    /// `(b, disc)` of [`Sphere::hit_lanes`]: `b = oc·d`, `disc = b² - c`. A ray with
    /// `!(disc >= 0)` misses.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    pub fn discriminant(k: &RayConstants, d: DVec3) -> (f64, f64) {
        let b = k.oc.dot(d);
        (b, b * b - k.c)
    }

    /// The ray–sphere hit of [`Shape::intersect`] (its definition: `intersect` is this),
    /// without branches (selects only), so that a loop over many rays vectorises. Always
    /// inlined, so that a caller compiled for wider vectors gets it compiled likewise.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    pub fn hit_lanes(&self, k: &RayConstants, d: DVec3, t_min: f64, t_max: f64) -> HitLanes {
        let (b, disc) = Self::discriminant(k, d);
        let c = k.c;
        // The stable root: q = -(b + sign(b)·√disc); roots q and c/q. NaN where disc < 0
        // (no hit; masked below).
        let q = -(b + b.signum() * disc.sqrt());
        let zero = q == 0.0;
        let t0 = if zero { 0.0 } else { q };
        let t1 = if zero { 0.0 } else { c / q };
        let (near, far) = (t0.min(t1), t0.max(t1));
        let near_ok = near > t_min && near < t_max;
        let far_ok = far > t_min && far < t_max;
        let t = if near_ok { near } else { far };
        let position = k.origin + t * d;
        // (p - c)/r up to rounding; normalised directly (dividing by r first changes nothing
        // but the last bits, and costs three divisions).
        let normal = (position - self.center).normalize();
        HitLanes {
            hit: disc >= 0.0 && (near_ok || far_ok),
            t,
            position,
            normal,
        }
    }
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
