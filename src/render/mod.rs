//! The reflection renderer: one mirror object (any [`Shape`]) seen by Mitsuba's camera
//! ([`crate::render::camera`]) in a distant lat-long environment, shaded by one of the [`Method`]s.
//!
//! # What each method computes (R = the reflected direction, V the unit camera ray, N the
//! hit's shading normal, `R = V - 2 (V·N) N`; F = the camera's eye→world rotation)
//! - `exact`: R looked up in the lat-long environment ([`latlong_lookup`]), as Mitsuba's
//!   `path` integrator with `max_depth = 2` and a one-sided `conductor` sees it: black where
//!   the shading normal faces away from the ray (`V·N ≥ 0`) and where the reflected ray hits
//!   the object again (a concave mirror's second bounce finds no emitter);
//! - `spheremap-pixel`: `Fᵀ R` looked up in a sphere map made for this camera's view (the
//!   map's view is F by definition);
//! - `spheremap-vertex`: fixed-function GL. At every vertex (see [`vertex_texcoords`]), in eye
//!   space, the eye vector `u = normalize(p_eye)`, `r = u - 2 n (n·u)` with the vertex normal,
//!   then `GL_SPHERE_MAP` (u, v) ([`sphere_uv`]); the hit's (u, v) is the barycentric blend
//!   of its triangle's three (ray-cast barycentrics are GL's perspective-correct ones), looked
//!   up bilinearly ([`spheremap_lookup_uv`]). Needs a mesh: an analytic shape has no vertices;
//! - `spheremap-stale`: a map made for another view with eye→world rotation `M`, looked up at
//!   `Mᵀ R` (the correct rotation: only the map's resolution and its view-dependent sampling
//!   differ from `spheremap-pixel`);
//! - `spheremap-eyelocked`: a map made for another view looked up at `Fᵀ R`, as if it had been
//!   made for this one (GL with a stale map, or a matcap): the environment appears rotated by
//!   `M Fᵀ`. The map's own view does not enter the lookup.
//!
//! # Texgen (`SphereMapInput::texgen`)
//! `spheremap-pixel` and `spheremap-vertex` compute the sphere-map coordinates by one of two
//! formulations ([`Texgen`], `src/envmap/param/sphere_texgen.rs`):
//! - `stable` (the default): the cancellation-free [`sphere_uv`] of the float64 reflection,
//!   as described above (its float32 counterpart `texgen_stable` agrees with it to ~1e-7);
//! - `gl`: GL's own float32 arithmetic ([`texgen_gl`]) on the eye-space position and normal
//!   rounded to float32, as GL is handed them: per vertex, the vertex's (fixed-function
//!   texgen); per pixel, the hit's `Fᵀ (t V)` and `Fᵀ N` (the interpolated varyings of a GLSL
//!   per-pixel shader). Where GL's arithmetic divides by zero (R is -Z to float32 precision)
//!   the render is refused rather than shaded with a NaN. The other methods look up a
//!   rotated R and take only `stable`.
//!
//! Camera rays that miss show the environment (exact lat-long lookup), as Mitsuba's `envmap`
//! does. The sphere map methods shade every hit (GL has no back-face or occlusion notion for a
//! reflection texture).
//!
//! # Sampling and outputs
//! `samples = k` traces k×k stratified rays per pixel at sub-pixel offsets `((a + ½)/k,
//! (b + ½)/k)`, `a, b = 0..k-1`, averaged with a box filter; `k = 1` is the pixel centre. The
//! mask, normals and depth come from the pixel-centre ray; the coverage is the fraction of
//! the k² rays that hit. Depth is the distance from the camera origin along the unit ray
//! (`Hit::t`). Mitsuba's `aov` integrator's `depth` is `si.t` of a camera ray that starts on
//! the near-clip plane (`perspective` moves the origin by `near_clip / (V·forward)`, default
//! `near_clip = 0.01`), i.e. `ours - near_clip / (V·forward)`: the Python tests convert and
//! compare. 0 on a miss, as there.

pub mod camera;
pub mod field;
mod frame;
pub mod glossy;
mod kernels;
pub mod matcap;
pub mod material;
pub mod method;
pub mod mirror_sphere;
pub mod prefiltered;

use crate::envmap::param::latlong_mitsuba::{latlong_lookup, latlong_lookup_uv, latlong_uv_lanes};
use crate::envmap::param::sphere_gl::{
    sphere_uv, sphere_uv_lanes, spheremap_lookup, spheremap_lookup_uv,
};
pub use crate::envmap::param::sphere_texgen::Texgen;
use crate::envmap::param::sphere_texgen::{texgen_gl, texgen_gl_raw};
use crate::error::{invalid, Result};
use crate::geometry::mesh::Mesh;
use crate::geometry::shape::{Hit, Shape};
use crate::geometry::sphere::Sphere;
use crate::image::ImageView;
use crate::math::reflect::reflect;
use crate::render::camera::Camera;
use crate::render::method::Method;
pub use frame::{Frame, FrameOut};
use glam::{DMat3, DVec3};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// The most samples per pixel axis (k² rays per pixel).
pub const MAX_SAMPLES: usize = 32;

/// A sphere map, the eye→world rotation of the view it was made for (`None`: this
/// camera's own view, [`Camera::frame`]), and the texgen that addresses it (see the module
/// docs; [`Texgen::Stable`] by default).
#[derive(Clone, Copy, Debug)]
pub struct SphereMapInput<'a> {
    pub map: ImageView<'a>,
    pub view: Option<DMat3>,
    pub texgen: Texgen,
}

/// The object to render: its shape, and its mesh when the method needs vertices
/// (`spheremap-vertex`; the mesh must be the one `shape` intersects, `Hit::prim` indexing
/// its triangles).
#[derive(Clone, Copy)]
pub struct Object<'a> {
    pub shape: &'a dyn Shape,
    pub mesh: Option<&'a Mesh>,
}

/// The per-vertex `GL_SPHERE_MAP` texture coordinates of every vertex of `mesh` seen by
/// `camera`: eye-space position `e = Fᵀ (p - origin)`, eye vector `u = e/|e|`, eye-space normal
/// `n = normalize(Fᵀ N)` (as with `GL_NORMALIZE`; in f64, so the f32-stored normal's
/// rounding does not make R non-unit), `r = u - 2 n (n·u)`, then [`sphere_uv`]; with
/// [`Texgen::Gl`], GL's float32 arithmetic on `e` and `Fᵀ N` rounded to float32
/// ([`texgen_gl`]). Errors for a vertex at the camera origin (no eye vector), and with `gl`
/// for one where GL's arithmetic divides by zero.
pub fn vertex_texcoords(camera: &Camera, mesh: &Mesh, texgen: Texgen) -> Result<Vec<[f64; 2]>> {
    let to_eye = camera.frame().transpose();
    // Every vertex's result first, then the first error in vertex order: the error names the
    // same vertex however the threads ran (a parallel collect into a Result returns any).
    let each: Vec<Result<[f64; 2]>> = mesh
        .positions
        .par_iter()
        .zip(&mesh.normals)
        .enumerate()
        .map(|(k, (p, n))| {
            let e = to_eye * (DVec3::from(p.map(f64::from)) - camera.origin);
            let at_origin =
                || invalid!("spheremap-vertex: vertex {k} {p:?} is at the camera origin");
            if texgen == Texgen::Gl {
                let (ef, nf) = (
                    e.as_vec3(),
                    (to_eye * DVec3::from(n.map(f64::from))).as_vec3(),
                );
                if ef == glam::Vec3::ZERO {
                    return Err(at_origin());
                }
                return texgen_gl(ef.to_array(), nf.to_array())
                    .map(|st| st.map(f64::from))
                    .ok_or_else(|| gl_division(&format!("vertex {k} {p:?}")));
            }
            let n = (to_eye * DVec3::from(n.map(f64::from))).normalize();
            let r = reflect((e / e.length()).to_array(), n.to_array());
            sphere_uv(r).ok_or_else(at_origin)
        })
        .collect();
    each.into_iter().collect()
}

/// The error for a vertex or pixel where GL's float32 texgen divides by zero.
fn gl_division(what: &str) -> crate::Error {
    invalid!(
        "texgen gl: at {what} GL's float32 arithmetic divides by zero (the reflection is -Z \
         to float32 precision, where GL computes NaN); texgen stable gives the rim point there"
    )
}

/// GL's per-pixel texgen ([`Texgen::Gl`] with `spheremap-pixel`): [`texgen_gl`] of the
/// hit's eye-space position `to_eye · (t d)` and normal `to_eye · n`, rounded to float32 (a
/// GLSL shader's interpolated varyings). `None` where GL's arithmetic divides by zero.
#[inline]
fn gl_pixel_uv(to_eye: &DMat3, d: DVec3, t: f64, normal: DVec3) -> Option<[f64; 2]> {
    let p = (*to_eye * (d * t)).as_vec3().to_array();
    let n = (*to_eye * normal).as_vec3().to_array();
    let st = texgen_gl_raw(p, n);
    (st[0].is_finite() && st[1].is_finite()).then(|| st.map(f64::from))
}

/// Everything a sample needs, fixed for the frame. Generic over the shape so that an analytic
/// one's intersection inlines into the pixel loop (meshes come as `dyn Shape`).
struct Shader<'a, S: ?Sized> {
    env: ImageView<'a>,
    shape: &'a S,
    method: Method,
    map: Option<ImageView<'a>>,
    /// World → the eye space the map is looked up in.
    to_map: DMat3,
    mesh: Option<&'a Mesh>,
    vertex_uv: Vec<[f64; 2]>,
    texgen: Texgen,
}

/// A sample's shading as far as [`Shader::shade_part`] takes it.
enum Shaded {
    /// Written to `out`; false when a lookup was refused.
    Done(bool),
    /// Still to do: the lat-long environment looked up in this direction (batched per row by
    /// [`Shader::centre_row`]).
    Latlong(DVec3),
    /// Still to do: the sphere map looked up in this eye-space direction (batched likewise).
    Spheremap(DVec3),
}

/// Pending lookups of a row: pixel index and eye-space direction components (SoA), then
/// their (u, v, in the common case) from a `*_lanes` kernel.
#[derive(Default)]
struct Pending {
    idx: Vec<usize>,
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    u: Vec<f64>,
    v: Vec<f64>,
    ok: Vec<bool>,
}

impl Pending {
    fn clear(&mut self) {
        self.idx.clear();
        self.x.clear();
        self.y.clear();
        self.z.clear();
    }

    fn push(&mut self, i: usize, d: DVec3) {
        self.idx.push(i);
        self.x.push(d.x);
        self.y.push(d.y);
        self.z.push(d.z);
    }

    /// Fills `u`, `v`, `ok` with `f` over every pending direction (a loop without branches).
    #[inline]
    fn run(&mut self, f: impl Fn(f64, f64, f64) -> (f64, f64, bool)) {
        let n = self.idx.len();
        self.u.resize(n, 0.0);
        self.v.resize(n, 0.0);
        self.ok.resize(n, false);
        for ((((&x, &y), &z), (u, v)), ok) in self
            .x
            .iter()
            .zip(&self.y)
            .zip(&self.z)
            .zip(self.u.iter_mut().zip(self.v.iter_mut()))
            .zip(self.ok.iter_mut())
        {
            (*u, *v, *ok) = f(x, y, z);
        }
    }
}

/// Per-thread scratch of the row loops, reused from row to row.
#[derive(Default)]
struct RowScratch {
    /// The row's camera-ray directions (SoA).
    dx: Vec<f64>,
    dy: Vec<f64>,
    dz: Vec<f64>,
    /// Pending lat-long lookups of a row ([`latlong_uv_lanes`]).
    l: Pending,
    /// Pending sphere-map lookups of a row ([`sphere_uv_lanes`]).
    s: Pending,
    /// The supersampled path's accumulators.
    acc: Vec<f64>,
    tmp: Vec<f32>,
}

impl<S: Shape + ?Sized> Shader<'_, S> {
    /// The colour of the ray with unit direction `d` from the camera and nearest hit `hit`
    /// into `out`; false when a lookup was refused (a non-finite direction: never for finite
    /// scenes, counted and reported by the caller rather than left as a silent black).
    #[inline]
    fn shade(&self, d: DVec3, hit: Option<&Hit>, out: &mut [f32]) -> bool {
        match self.shade_part(d, hit, out) {
            Shaded::Done(ok) => ok,
            Shaded::Latlong(r) => latlong_lookup(&self.env, r.to_array(), out),
            Shaded::Spheremap(r) => self
                .map
                .as_ref()
                .is_some_and(|m| spheremap_lookup(m, r.to_array(), out)),
        }
    }

    /// [`Shader::shade`] up to the lat-long lookup, which it returns undone.
    #[inline]
    fn shade_part(&self, d: DVec3, hit: Option<&Hit>, out: &mut [f32]) -> Shaded {
        let Some(h) = hit else {
            return Shaded::Latlong(d);
        };
        let r = DVec3::from(reflect(d.to_array(), h.normal.to_array()));
        match self.method {
            Method::Exact => {
                if d.dot(h.normal) >= 0.0 || self.occluded(h.position, r) {
                    out.fill(0.0);
                    return Shaded::Done(true);
                }
                Shaded::Latlong(r)
            }
            Method::SpheremapVertex => {
                let (Some(mesh), Some(map)) = (self.mesh, &self.map) else {
                    return Shaded::Done(false);
                };
                let Some(t) = mesh.triangles.get(h.prim as usize) else {
                    return Shaded::Done(false);
                };
                let [b1, b2] = h.bary;
                let b0 = 1.0 - b1 - b2;
                let [a, b, c] = t.map(|i| self.vertex_uv[i as usize]);
                let uv = [
                    b0 * a[0] + b1 * b[0] + b2 * c[0],
                    b0 * a[1] + b1 * b[1] + b2 * c[1],
                ];
                if !(uv[0].is_finite() && uv[1].is_finite()) {
                    return Shaded::Done(false);
                }
                spheremap_lookup_uv(map, uv, out);
                Shaded::Done(true)
            }
            Method::SpheremapPixel if self.texgen == Texgen::Gl => {
                let (Some(map), Some(uv)) =
                    (&self.map, gl_pixel_uv(&self.to_map, d, h.t, h.normal))
                else {
                    return Shaded::Done(false);
                };
                spheremap_lookup_uv(map, uv, out);
                Shaded::Done(true)
            }
            Method::SpheremapPixel | Method::SpheremapStale | Method::SpheremapEyelocked => {
                if self.map.is_none() {
                    return Shaded::Done(false);
                }
                Shaded::Spheremap(self.to_map * r)
            }
        }
    }

    /// Row `j` with one ray per pixel centre: the same values as [`Shader::shade`] per pixel,
    /// with the per-column film coefficients `cx` hoisted out of the frame and the row's
    /// lat-long lookups (misses, and `exact`'s reflections) batched in a branch-free pass
    /// ([`latlong_uv_lanes`], bit-identical to the per-pixel lookup where its `ok` holds,
    /// the per-pixel lookup elsewhere). Returns the number of refused lookups.
    #[allow(clippy::too_many_arguments)]
    fn centre_row(
        &self,
        camera: &Camera,
        cx: &[f64],
        j: usize,
        row: &mut [f32],
        out: RowOut<'_>,
        sc: &mut RowScratch,
    ) -> usize {
        let ch = self.env.channels;
        let cy = camera.film_y(j, 0.5);
        let mut bad = 0usize;
        camera.row_dirs(cx, cy, &mut sc.dx, &mut sc.dy, &mut sc.dz);
        sc.l.clear();
        sc.s.clear();
        for (i, ((((&dx, &dy), &dz), m), (c, (n, dp)))) in sc
            .dx
            .iter()
            .zip(&sc.dy)
            .zip(&sc.dz)
            .zip(out.mask.iter_mut())
            .zip(
                out.coverage
                    .iter_mut()
                    .zip(out.normals.chunks_exact_mut(3).zip(out.depth.iter_mut())),
            )
            .enumerate()
        {
            let d = DVec3::new(dx, dy, dz);
            let h0 = self.shape.intersect(camera.origin, d, 0.0, f64::INFINITY);
            if let Some(hit) = &h0 {
                *m = true;
                *c = 1.0;
                n.copy_from_slice(&hit.normal.as_vec3().to_array());
                *dp = hit.t as f32;
            }
            match self.shade_part(d, h0.as_ref(), &mut row[i * ch..(i + 1) * ch]) {
                Shaded::Done(ok) => bad += usize::from(!ok),
                Shaded::Latlong(r) => sc.l.push(i, r),
                Shaded::Spheremap(r) => sc.s.push(i, r),
            }
        }
        if let Some(map) = &self.map {
            let p = &mut sc.s;
            p.run(sphere_uv_lanes);
            for k in 0..p.idx.len() {
                let i = p.idx[k];
                let out = &mut row[i * ch..(i + 1) * ch];
                if p.ok[k] {
                    spheremap_lookup_uv(map, [p.u[k], p.v[k]], out);
                } else {
                    let d = [p.x[k], p.y[k], p.z[k]];
                    bad += usize::from(!spheremap_lookup(map, d, out));
                }
            }
        }
        let p = &mut sc.l;
        p.run(latlong_uv_lanes);
        for k in 0..p.idx.len() {
            let i = p.idx[k];
            let out = &mut row[i * ch..(i + 1) * ch];
            if p.ok[k] {
                latlong_lookup_uv(&self.env, [p.u[k], p.v[k]], out);
            } else {
                let d = [p.x[k], p.y[k], p.z[k]];
                bad += usize::from(!latlong_lookup(&self.env, d, out));
            }
        }
        bad
    }

    /// Row `j` with k×k stratified rays per pixel, box-filtered (see the module docs).
    /// Returns the number of refused lookups.
    #[allow(clippy::too_many_arguments)]
    fn supersampled_row(
        &self,
        camera: &Camera,
        k: usize,
        inv: f64,
        j: usize,
        row: &mut [f32],
        o: RowOut<'_>,
        sc: &mut RowScratch,
    ) -> usize {
        let ch = self.env.channels;
        sc.acc.resize(ch, 0.0);
        sc.tmp.resize(ch, 0.0);
        let mut bad = 0usize;
        for i in 0..camera.width {
            let d0 = camera.ray_dir(i, j, 0.5, 0.5);
            if let Some(hit) = self.shape.intersect(camera.origin, d0, 0.0, f64::INFINITY) {
                o.mask[i] = true;
                o.normals[3 * i..3 * i + 3].copy_from_slice(&hit.normal.as_vec3().to_array());
                o.depth[i] = hit.t as f32;
            }
            sc.acc.fill(0.0);
            let mut hits = 0usize;
            for b in 0..k {
                let fy = (b as f64 + 0.5) / k as f64;
                for a in 0..k {
                    let fx = (a as f64 + 0.5) / k as f64;
                    let d = camera.ray_dir(i, j, fx, fy);
                    let hs = self.shape.intersect(camera.origin, d, 0.0, f64::INFINITY);
                    hits += usize::from(hs.is_some());
                    sc.tmp.fill(0.0);
                    bad += usize::from(!self.shade(d, hs.as_ref(), &mut sc.tmp));
                    for (s, &v) in sc.acc.iter_mut().zip(&sc.tmp) {
                        *s += f64::from(v);
                    }
                }
            }
            for (out, s) in row[i * ch..(i + 1) * ch].iter_mut().zip(&sc.acc) {
                *out = (s * inv) as f32;
            }
            o.coverage[i] = (hits as f64 * inv) as f32;
        }
        bad
    }

    /// True when the reflected ray from `p` along `r` hits the object again. The ray starts
    /// `1e-7 (1 + max|p|)` away from the surface: far above the f64 rounding of a hit point
    /// (~1e-16 relative) and of f32 mesh vertices (~6e-8 relative), far below any feature.
    #[inline]
    fn occluded(&self, p: DVec3, r: DVec3) -> bool {
        let eps = 1e-7 * (1.0 + p.abs().max_element());
        self.shape.intersect(p, r, eps, f64::INFINITY).is_some()
    }
}

fn check_finite(name: &str, img: &ImageView<'_>) -> Result<()> {
    match crate::math::batch::first_non_finite(img.data) {
        None => Ok(()),
        Some(k) => {
            let px = k / img.channels;
            Err(invalid!(
                "{name} has a non-finite value at (row {}, col {})",
                px / img.width,
                px % img.width
            ))
        }
    }
}

/// Checks the method's inputs and builds the frame's shader.
fn shader<'a, S: Shape + ?Sized>(
    env: &ImageView<'a>,
    camera: &Camera,
    shape: &'a S,
    mesh: Option<&'a Mesh>,
    method: Method,
    map: Option<SphereMapInput<'a>>,
    samples: usize,
    checked: bool,
) -> Result<Shader<'a, S>> {
    if !(1..=MAX_SAMPLES).contains(&samples) {
        return Err(invalid!(
            "samples must be in 1..={MAX_SAMPLES} (k×k rays per pixel), got {samples}"
        ));
    }
    // `checked`: the caller holds a `FiniteImage` of each input (its values checked once).
    if !checked {
        check_finite("environment", env)?;
    }
    let frame = camera.frame();
    let mut to_map = frame.transpose();
    match (method, &map) {
        (Method::Exact, None) => {}
        (Method::Exact, Some(_)) => {
            return Err(invalid!(
                "method exact reads no sphere map; pass none (or a spheremap-* method)"
            ))
        }
        (m, None) => return Err(invalid!("method {m} needs a sphere map")),
        (m, Some(s)) => {
            let v = &s.map;
            if v.width != v.height {
                return Err(invalid!(
                    "sphere map must be square, got {}x{} (width x height)",
                    v.width,
                    v.height
                ));
            }
            if v.channels != env.channels {
                return Err(invalid!(
                    "sphere map has {} channels, environment {}",
                    v.channels,
                    env.channels
                ));
            }
            if !checked {
                check_finite("sphere map", v)?;
            }
            match (m, s.view) {
                (Method::SpheremapStale, None) => {
                    return Err(invalid!(
                        "spheremap-stale needs the view (eye→world rotation) its map was made for"
                    ))
                }
                (Method::SpheremapStale, Some(view)) => to_map = view.transpose(),
                (Method::SpheremapPixel | Method::SpheremapVertex, Some(view)) => {
                    // 1e-6: a rotation passed through float32 agrees to ~1e-7; a map made for
                    // any other view belongs to spheremap-stale or -eyelocked.
                    let off = (view - frame)
                        .to_cols_array()
                        .iter()
                        .fold(0.0_f64, |a, x| a.max(x.abs()));
                    if !(off < 1e-6) {
                        return Err(invalid!(
                            "method {m} uses a map made for this camera's view, but the map's \
                             view differs by {off:.2e}; use spheremap-stale (correct rotation) \
                             or spheremap-eyelocked (none)"
                        ));
                    }
                }
                _ => {}
            }
        }
    }
    let texgen = map.map_or(Texgen::Stable, |m| m.texgen);
    if texgen == Texgen::Gl && !matches!(method, Method::SpheremapPixel | Method::SpheremapVertex) {
        return Err(invalid!(
            "texgen gl is GL's own texgen of spheremap-pixel and spheremap-vertex; method \
             {method} looks up a rotated reflection and takes texgen stable"
        ));
    }
    let vertex_uv = if method == Method::SpheremapVertex {
        let mesh = mesh.ok_or_else(|| {
            invalid!(
                "spheremap-vertex needs mesh vertices (an analytic shape such as the sphere \
                 has none); use spheremap-pixel there"
            )
        })?;
        vertex_texcoords(camera, mesh, texgen)?
    } else {
        Vec::new()
    };
    Ok(Shader {
        env: *env,
        shape,
        method,
        map: map.map(|m| m.map),
        to_map,
        mesh,
        vertex_uv,
        texgen,
    })
}

/// Renders `object` seen by `camera` in the lat-long environment `env` with `method`, `map`
/// when the method reads one, and `samples`×`samples` rays per pixel (see the module docs).
pub fn render(
    env: &ImageView<'_>,
    camera: &Camera,
    object: Object<'_>,
    method: Method,
    map: Option<SphereMapInput<'_>>,
    samples: usize,
) -> Result<Frame> {
    fresh(render_with(
        env,
        camera,
        object.shape,
        object.mesh,
        method,
        map,
        samples,
        fast_level(),
        false,
        Target::Fresh,
    ))
}

/// An image every value of which [`FiniteImage::check`] found finite: the renderer's
/// finiteness check of an input, done by a caller that reports it in its own words (the
/// Python binding), so that [`render_checked`] and [`render_sphere_checked`] do not read the
/// image a second time for it.
#[derive(Clone, Copy, Debug)]
pub struct FiniteImage<'a> {
    view: ImageView<'a>,
}

impl<'a> FiniteImage<'a> {
    /// Checks every value of `view` ([`crate::math::batch::first_non_finite`]); `Err` holds
    /// the index of the first non-finite one.
    pub fn check(view: ImageView<'a>) -> std::result::Result<Self, usize> {
        match crate::math::batch::first_non_finite(view.data) {
            None => Ok(Self { view }),
            Some(k) => Err(k),
        }
    }

    pub fn view(&self) -> ImageView<'a> {
        self.view
    }

    /// An image whose every value the caller has already checked as
    /// [`FiniteImage::check_radiance`] does, in its own words (the Python binding: an array
    /// on each call, an immutable map once).
    #[cfg(feature = "python")]
    pub(crate) fn checked_by_caller(view: ImageView<'a>) -> Self {
        Self { view }
    }

    /// [`FiniteImage::check`] that also refuses negative values (a radiance image, the rule
    /// of the bindings for arrays): `Err` holds the index of the first NaN, ±∞ or negative
    /// value ([`crate::math::batch::first_bad_radiance`], one pass).
    pub fn check_radiance(view: ImageView<'a>) -> std::result::Result<Self, usize> {
        match crate::math::batch::first_bad_radiance(view.data) {
            None => Ok(Self { view }),
            Some(k) => Err(k),
        }
    }
}

/// A checked sphere map, the view it was made for and its texgen (see [`SphereMapInput`]).
#[derive(Clone, Copy, Debug)]
pub struct FiniteSphereMap<'a> {
    pub map: FiniteImage<'a>,
    pub view: Option<DMat3>,
    pub texgen: Texgen,
}

impl<'a> FiniteSphereMap<'a> {
    fn input(self) -> SphereMapInput<'a> {
        SphereMapInput {
            map: self.map.view,
            view: self.view,
            texgen: self.texgen,
        }
    }
}

/// [`render`] of inputs whose values were checked finite already: the same frame, and the
/// same errors but for the finiteness ones (the inputs cannot fail them).
pub fn render_checked(
    env: FiniteImage<'_>,
    camera: &Camera,
    object: Object<'_>,
    method: Method,
    map: Option<FiniteSphereMap<'_>>,
    samples: usize,
) -> Result<Frame> {
    let map = map.map(FiniteSphereMap::input);
    let (shape, mesh) = (object.shape, object.mesh);
    fresh(render_with(
        &env.view,
        camera,
        shape,
        mesh,
        method,
        map,
        samples,
        fast_level(),
        true,
        Target::Fresh,
    ))
}

/// [`render_checked`] into the caller's buffers `out` (every value written; on an error
/// their contents are unspecified). Returns the render's wall time in seconds.
pub fn render_checked_into(
    env: FiniteImage<'_>,
    camera: &Camera,
    object: Object<'_>,
    method: Method,
    map: Option<FiniteSphereMap<'_>>,
    samples: usize,
    out: FrameOut<'_>,
) -> Result<f64> {
    let map = map.map(FiniteSphereMap::input);
    let (shape, mesh) = (object.shape, object.mesh);
    let level = fast_level();
    let target = Target::Into(out);
    render_with(
        &env.view, camera, shape, mesh, method, map, samples, level, true, target,
    )
    .map(|(_, t)| t)
}

/// [`render_sphere`] of inputs whose values were checked finite already (see
/// [`render_checked`]).
pub fn render_sphere_checked(
    env: FiniteImage<'_>,
    camera: &Camera,
    sphere: &Sphere,
    method: Method,
    map: Option<FiniteSphereMap<'_>>,
    samples: usize,
) -> Result<Frame> {
    sphere.check_outside(camera.origin)?;
    let map = map.map(FiniteSphereMap::input);
    let level = fast_level();
    fresh(render_with(
        &env.view,
        camera,
        sphere,
        None,
        method,
        map,
        samples,
        level,
        true,
        Target::Fresh,
    ))
}

/// [`render_sphere_checked`] into the caller's buffers (see [`render_checked_into`]).
pub fn render_sphere_checked_into(
    env: FiniteImage<'_>,
    camera: &Camera,
    sphere: &Sphere,
    method: Method,
    map: Option<FiniteSphereMap<'_>>,
    samples: usize,
    out: FrameOut<'_>,
) -> Result<f64> {
    sphere.check_outside(camera.origin)?;
    let map = map.map(FiniteSphereMap::input);
    let (level, target) = (fast_level(), Target::Into(out));
    render_with(
        &env.view, camera, sphere, None, method, map, samples, level, true, target,
    )
    .map(|(_, t)| t)
}

/// [`render`] of the analytic mirror sphere, after checking it (positive finite radius,
/// finite centre) and that the camera is outside it (a one-sided mirror seen from inside
/// shows black).
pub fn render_sphere(
    env: &ImageView<'_>,
    camera: &Camera,
    sphere: &Sphere,
    method: Method,
    map: Option<SphereMapInput<'_>>,
    samples: usize,
) -> Result<Frame> {
    sphere.check_outside(camera.origin)?;
    let level = fast_level();
    fresh(render_with(
        env,
        camera,
        sphere,
        None,
        method,
        map,
        samples,
        level,
        false,
        Target::Fresh,
    ))
}

/// One pixel row's per-pixel outputs other than the colour.
struct RowOut<'a> {
    mask: &'a mut [bool],
    coverage: &'a mut [f32],
    normals: &'a mut [f32],
    depth: &'a mut [f32],
}

/// Where a frame goes: fresh buffers, made once the inputs are checked, or the caller's.
enum Target<'o> {
    Fresh,
    Into(FrameOut<'o>),
}

/// The level the sphere fast path ([`kernels`]) is compiled for on this CPU.
fn fast_level() -> Option<crate::math::simd::Level> {
    crate::math::simd::Level::detect().into()
}

/// The fresh frame of a [`Target::Fresh`] render, with its time.
fn fresh(r: Result<(Option<Frame>, f64)>) -> Result<Frame> {
    let (frame, t) = r?;
    let mut frame = frame.expect("a fresh target makes a frame");
    frame.time_s = t;
    Ok(frame)
}

/// Renders `shape` (of static type `S`: `dyn Shape` for meshes; `mesh` its triangles when the
/// method needs vertices) into `target`, `checked`: the inputs' values were checked finite by
/// the caller, with the sphere fast path ([`kernels`]) compiled for `fast` where it applies,
/// or never (`None`: the general path, which the tests compare it with). Returns the fresh
/// frame (for [`Target::Fresh`]) and the wall time in seconds.
#[allow(clippy::too_many_arguments)]
fn render_with<S: Shape + ?Sized>(
    env: &ImageView<'_>,
    camera: &Camera,
    shape: &S,
    mesh: Option<&Mesh>,
    method: Method,
    map: Option<SphereMapInput<'_>>,
    samples: usize,
    fast: Option<crate::math::simd::Level>,
    checked: bool,
    target: Target<'_>,
) -> Result<(Option<Frame>, f64)> {
    let start = Instant::now();
    let sh = shader(env, camera, shape, mesh, method, map, samples, checked)?;
    let (w, h, ch) = (camera.width, camera.height, env.channels);
    let mut made = None;
    // Fresh buffers are zero already; the caller's hold anything, and the general path
    // writes the mask, coverage, normals and depth of hits only.
    let (out, zero_first) = match target {
        Target::Fresh => (made.insert(Frame::zeros(w, h, ch)?).as_out(), false),
        Target::Into(out) => {
            out.check(w, h, ch)?;
            (out, true)
        }
    };
    let k = samples;
    let inv = 1.0 / (k * k) as f64;
    let cx: Vec<f64> = (0..w).map(|i| camera.film_x(i, 0.5)).collect();
    let fast = sh.map.and_then(|map| {
        let (level, sphere) = kernels::fast_case(fast, shape, method, env, &map)?;
        Some(kernels::SphereRows {
            env: sh.env,
            map,
            to_map: sh.to_map,
            camera,
            sphere: *sphere,
            rays: sphere.ray_constants(camera.origin),
            cx: &cx,
            level,
            texgen: sh.texgen,
            shading: kernels::Shading::Mirror,
        })
    });
    if let Some(f) = fast {
        fast_frame(&f, w, ch, k, out)?;
        return Ok((made, start.elapsed().as_secs_f64()));
    }
    let refused = AtomicUsize::new(0);
    out.color
        .par_chunks_mut(w * ch)
        .zip(out.mask.par_chunks_mut(w))
        .zip(out.coverage.par_chunks_mut(w))
        .zip(out.normals.par_chunks_mut(w * 3))
        .zip(out.depth.par_chunks_mut(w))
        .enumerate()
        .for_each_init(
            RowScratch::default,
            |sc, (j, ((((row, mrow), crow), nrow), drow))| {
                if zero_first {
                    row.fill(0.0);
                    mrow.fill(false);
                    crow.fill(0.0);
                    nrow.fill(0.0);
                    drow.fill(0.0);
                }
                let out = RowOut {
                    mask: mrow,
                    coverage: crow,
                    normals: nrow,
                    depth: drow,
                };
                let bad = if k == 1 {
                    sh.centre_row(camera, &cx, j, row, out, sc)
                } else {
                    sh.supersampled_row(camera, k, inv, j, row, out, sc)
                };
                if bad > 0 {
                    refused.fetch_add(bad, Ordering::Relaxed);
                }
            },
        );
    let bad = refused.into_inner();
    if bad > 0 {
        return Err(refused_error(bad));
    }
    Ok((made, start.elapsed().as_secs_f64()))
}

fn refused_error(bad: usize) -> crate::Error {
    invalid!(
        "render: {bad} ray(s) had a non-finite direction or no mesh triangle for their hit \
         (is the mesh the one the shape intersects?), or with texgen gl a reflection where \
         GL's float32 arithmetic divides by zero (-Z to float32 precision)"
    )
}

/// The sphere fast path ([`kernels`]) into `out`, `k`×`k` rays per pixel: every row writes
/// every value of its row (a refused lookup discards the frame), so the buffers need no
/// zeroing first.
fn fast_frame(
    f: &kernels::SphereRows<'_>,
    w: usize,
    ch: usize,
    k: usize,
    out: FrameOut<'_>,
) -> Result<()> {
    // The sub-columns' film coefficients, at the general paths' offsets (a + ½)/k (none for
    // one ray per pixel: the rows read `f.cx`).
    let cxs: Vec<Vec<f64>> = (0..k)
        .filter(|_| k > 1)
        .map(|a| {
            let fx = (a as f64 + 0.5) / k as f64;
            (0..w).map(|i| f.camera.film_x(i, fx)).collect()
        })
        .collect();
    let refused = AtomicUsize::new(0);
    out.color
        .par_chunks_mut(w * ch)
        .zip(out.mask.par_chunks_mut(w))
        .zip(out.coverage.par_chunks_mut(w))
        .zip(out.normals.par_chunks_mut(w * 3))
        .zip(out.depth.par_chunks_mut(w))
        .enumerate()
        .for_each_init(
            kernels::SuperScratch::default,
            |sc, (j, ((((color, mask), coverage), normals), depth))| {
                let row = kernels::Row {
                    color,
                    mask,
                    coverage,
                    normals,
                    depth,
                };
                let bad = if k == 1 {
                    f.row(j, row, sc.rows())
                } else {
                    f.supersampled_row(j, k, &cxs, row, sc)
                };
                if bad > 0 {
                    refused.fetch_add(bad, Ordering::Relaxed);
                }
            },
        );
    let bad = refused.into_inner();
    if bad > 0 {
        return Err(refused_error(bad));
    }
    Ok(())
}

#[cfg(test)]
mod tests;
