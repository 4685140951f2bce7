//! The analytic sphere: its ray hit, exact and branch-free (the renderer's fast path uses
//! [`Sphere::hit_lanes`] directly), as a [`Shape`].

use crate::error::{invalid, Result};
use crate::geometry::shape::{Hit, Shape};
use glam::DVec3;

/// A sphere.
#[derive(Clone, Copy, Debug)]
pub struct Sphere {
    pub center: DVec3,
    pub radius: f64,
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
