//! What the reflection renderer needs from geometry: the nearest hit of a ray, with the
//! shading normal there. Implemented by the analytic [`crate::geometry::sphere::Sphere`] and by
//! triangle meshes through their BVH ([`crate::geometry::mesh::bvh`]).

use glam::DVec3;

/// The nearest hit of a ray `o + t·d` (`d` unit) with a shape.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance along the ray (`d` is unit, so this is the eye-space depth along the ray).
    pub t: f64,
    /// World-space hit point.
    pub position: DVec3,
    /// Unit shading normal (the interpolated vertex normal on a mesh), facing the side the
    /// surface's normals face (not flipped towards the ray).
    pub normal: DVec3,
    /// The primitive hit: the triangle index on a mesh, 0 on an analytic shape.
    pub prim: u32,
    /// Barycentric weights `(b1, b2)` of the triangle's vertices 1 and 2 at the hit (vertex 0
    /// has `1 - b1 - b2`); ray-cast barycentrics are the perspective-correct ones, so
    /// interpolating per-vertex values with them is GL's perspective-correct interpolation.
    /// `[0, 0]` on an analytic shape.
    pub bary: [f64; 2],
}

/// A shape the renderer can cast rays against.
pub trait Shape: Sync {
    /// The nearest hit with `t` in `(t_min, t_max)`, or `None`.
    fn intersect(&self, origin: DVec3, dir: DVec3, t_min: f64, t_max: f64) -> Option<Hit>;

    /// The shape as the analytic sphere, when it is one (the renderer has a fast path for it).
    fn as_sphere(&self) -> Option<&crate::geometry::sphere::Sphere> {
        None
    }
}
