//! The map methods for a rough or diffuse object: the prefiltered environment looked up once
//! per ray, times the split sum's second factor — what `spheremap-pixel` (and `-vertex`,
//! `-stale`, `-eyelocked`) mean for such a material.
//!
//! # What a hit's colour is (written once here; the mirror's methods are in [`crate::render`])
//! `colour = scale · P(q)` with, for the hit's shading normal `n` and the unit camera ray `d`:
//! - a **rough conductor**: `q = R = d - 2(d·n)n`, `scale = E(n·(-d), α)` (the albedo curve,
//!   [`crate::envmap::prefilter::dfg`]; `n·(-d)` clamped to [0, 1]: every hit is shaded, as a
//!   GL shader shades every fragment);
//! - a **diffuse** object: `q = n`, `scale = ρ` per channel (the irradiance map is indexed by
//!   the normal, as engines index theirs);
//!
//! and `P` one of the [`Prefiltered`] forms: a sphere map (bilinear, [`spheremap_lookup`]), the
//! nine SH coefficients with the lobe's band factors, or the prefilter itself evaluated at `q`
//! (the split sum without any map: the chain's step before the map's resolution enters).
//! The methods choose the frame of `q` as for the mirror: `spheremap-pixel` this camera's eye
//! space; `spheremap-stale` the eye space of the map's view `M` (`Mᵀ q`); `spheremap-eyelocked`
//! this camera's eye space for a map made for `M`, i.e. the environment rotated by `M Fᵀ`
//! (for the map-free forms, `q` is first rotated by `M Fᵀ`); `spheremap-vertex` GL texgen per
//! vertex (`q` of the vertex normal and eye vector), (u, v) interpolated — maps only.
//! Sampling, misses and outputs are as in [`crate::render`]: `k × k` stratified rays per pixel,
//! misses see the environment (exact lat-long lookup).

use crate::envmap::param::latlong_mitsuba::latlong_lookup;
use crate::envmap::param::sphere_gl::{sphere_uv, spheremap_lookup, spheremap_lookup_uv};
use crate::envmap::param::sphere_texgen::Texgen;
use crate::envmap::prefilter::dfg::AlbedoCurve;
use crate::envmap::prefilter::sh9::{self, Sh9};
use crate::envmap::prefilter::Prefilter;
use crate::error::{invalid, Result};
use crate::geometry::mesh::Mesh;
use crate::geometry::shape::{Hit, Shape};
use crate::image::ImageView;
use crate::math::reflect::reflect;
use crate::math::simd::Level;
use crate::render::camera::Camera;
use crate::render::kernels::{self, Shading};
use crate::render::method::Method;
use crate::render::{fast_frame, Frame, MAX_SAMPLES};
use glam::{DMat3, DVec3};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// The prefiltered environment a render reads (one per render, never stored in bulk: the SH
/// variant's size does not matter).
#[allow(clippy::large_enum_variant)]
pub enum Prefiltered<'a> {
    /// An N×N sphere map (row 0 at the top), made for the eye→world rotation `view`.
    Map(ImageView<'a>),
    /// Nine SH coefficients per channel and the lobe's band factors (world frame).
    Sh9(Sh9, [f64; 3]),
    /// The prefilter evaluated at each lookup direction (world frame).
    Direct(&'a Prefilter<'a>),
}

/// What multiplies the looked-up value, and which direction is looked up.
pub enum Scale {
    /// A rough conductor: `q = R`, times `E(n·v)`.
    Rough(AlbedoCurve),
    /// A diffuse object: `q = n`, times the albedo per channel.
    Diffuse([f64; 4]),
}

/// Renders `shape` with the prefiltered environment `pf` by `method` (module docs). `view` is
/// the eye→world rotation the map (or, for the map-free forms, the eye-locked frame) was made
/// for (`None`: this camera's; required by `spheremap-stale` and `-eyelocked`). `mesh` is
/// needed by `spheremap-vertex`. `samples` = k: k×k rays per pixel.
///
/// The analytic sphere at one ray per pixel with a map (`spheremap-pixel`, `-stale`,
/// `-eyelocked`) takes the renderer's sphere fast path ([`super::kernels`], [`Shading`]):
/// the same frame, bit for bit.
#[allow(clippy::too_many_arguments)]
pub fn render_prefiltered<S: Shape + ?Sized>(
    env: &ImageView<'_>,
    camera: &Camera,
    shape: &S,
    mesh: Option<&Mesh>,
    method: Method,
    pf: &Prefiltered<'_>,
    scale: &Scale,
    view: Option<DMat3>,
    samples: usize,
) -> Result<Frame> {
    let fast = Level::detect().into();
    render_prefiltered_with(
        env, camera, shape, mesh, method, pf, scale, view, samples, fast,
    )
}

/// [`render_prefiltered`] with the sphere fast path compiled for `fast` where it applies, or
/// never (`None`: the general path, which the tests compare it with).
#[allow(clippy::too_many_arguments)]
pub(super) fn render_prefiltered_with<S: Shape + ?Sized>(
    env: &ImageView<'_>,
    camera: &Camera,
    shape: &S,
    mesh: Option<&Mesh>,
    method: Method,
    pf: &Prefiltered<'_>,
    scale: &Scale,
    view: Option<DMat3>,
    samples: usize,
    fast: Option<Level>,
) -> Result<Frame> {
    let start = Instant::now();
    check_inputs(env, pf, samples)?;
    let ch = env.channels;
    let f = camera.frame();
    let m = match (method, view) {
        (Method::SpheremapStale | Method::SpheremapEyelocked, None) => {
            return Err(invalid!(
                "method {method} needs the view its map was made for"
            ))
        }
        (_, Some(v)) => v,
        (_, None) => f,
    };
    // World lookup direction → the frame `P` is read in. Maps: eye space of M (stale, pixel,
    // vertex) or of F (eye-locked). Map-free forms read world directions: identity, or M Fᵀ.
    let eyelocked = method == Method::SpheremapEyelocked;
    let to_frame = match (pf, eyelocked) {
        (Prefiltered::Map(_), true) => f.transpose(),
        (Prefiltered::Map(_), false) => m.transpose(),
        (_, true) => m * f.transpose(),
        (_, false) => DMat3::IDENTITY,
    };
    let vertex_uv = match method {
        Method::Exact => {
            return Err(invalid!(
                "exact is not a map method: the exact rough/diffuse render is render_glossy"
            ))
        }
        Method::SpheremapVertex => {
            let (Some(mesh), Prefiltered::Map(_)) = (mesh, pf) else {
                return Err(invalid!(
                    "spheremap-vertex interpolates per-vertex texture coordinates: it needs a \
                     mesh and a map"
                ));
            };
            vertex_uvs(camera, mesh, scale)?
        }
        _ => Vec::new(),
    };
    let k = samples;
    if let Some(mut frame) =
        fast_map_frame(env, camera, shape, method, pf, scale, to_frame, k, fast)?
    {
        frame.time_s = start.elapsed().as_secs_f64();
        return Ok(frame);
    }
    let shade = |d: DVec3, hit: Option<&Hit>, out: &mut [f32]| -> bool {
        let Some(hit) = hit else {
            return latlong_lookup(env, d.to_array(), out);
        };
        let n = hit.normal;
        let (q, s): (DVec3, [f64; 4]) = match scale {
            Scale::Rough(curve) => {
                let e = curve.at((-d.dot(n)).clamp(0.0, 1.0));
                (DVec3::from(reflect(d.to_array(), n.to_array())), [e; 4])
            }
            Scale::Diffuse(a) => (n, *a),
        };
        let ok = if method == Method::SpheremapVertex {
            let (Some(mesh), Prefiltered::Map(map)) = (mesh, pf) else {
                return false;
            };
            let Some(t) = mesh.triangles.get(hit.prim as usize) else {
                return false;
            };
            let [b1, b2] = hit.bary;
            let b0 = 1.0 - b1 - b2;
            let [a, b, c] = t.map(|i| vertex_uv[i as usize]);
            let uv = [
                b0 * a[0] + b1 * b[0] + b2 * c[0],
                b0 * a[1] + b1 * b[1] + b2 * c[1],
            ];
            spheremap_lookup_uv(map, uv, out);
            true
        } else {
            let qf = to_frame * q;
            match pf {
                Prefiltered::Map(map) => spheremap_lookup(map, qf.to_array(), out),
                Prefiltered::Sh9(c, g) => {
                    sh9::eval(c, g, qf.normalize(), out);
                    true
                }
                Prefiltered::Direct(p) => {
                    p.value(qf.normalize(), out);
                    true
                }
            }
        };
        for (c, o) in out.iter_mut().enumerate() {
            *o = (s[c.min(3)] * f64::from(*o)) as f32;
        }
        ok
    };
    let mut frame = shade_frame(camera, shape, ch, k, shade)?;
    frame.time_s = start.elapsed().as_secs_f64();
    Ok(frame)
}

/// The frame of the sphere fast path ([`super::kernels`]) where it applies
/// ([`kernels::fast_case`]), `to_map` the world → map-frame rotation; `None` elsewhere.
#[allow(clippy::too_many_arguments)]
fn fast_map_frame<S: Shape + ?Sized>(
    env: &ImageView<'_>,
    camera: &Camera,
    shape: &S,
    method: Method,
    pf: &Prefiltered<'_>,
    scale: &Scale,
    to_map: DMat3,
    k: usize,
    fast: Option<Level>,
) -> Result<Option<Frame>> {
    let Prefiltered::Map(map) = pf else {
        return Ok(None);
    };
    let Some((level, sphere)) = kernels::fast_case(fast, shape, method, env, map) else {
        return Ok(None);
    };
    let (w, h, ch) = (camera.width, camera.height, env.channels);
    let cx: Vec<f64> = (0..w).map(|i| camera.film_x(i, 0.5)).collect();
    let rows = kernels::SphereRows {
        env: *env,
        map: *map,
        to_map,
        camera,
        sphere: *sphere,
        rays: sphere.ray_constants(camera.origin),
        cx: &cx,
        level,
        texgen: Texgen::Stable,
        shading: match scale {
            Scale::Rough(curve) => Shading::Rough(curve),
            Scale::Diffuse(a) => Shading::Diffuse(*a),
        },
    };
    let mut frame = Frame::zeros(w, h, ch)?;
    fast_frame(&rows, w, ch, k, frame.as_out())?;
    check_finite(&frame)?;
    Ok(Some(frame))
}

/// The inputs' checks: sample count, finite environment and map, the map's shape.
fn check_inputs(env: &ImageView<'_>, pf: &Prefiltered<'_>, samples: usize) -> Result<()> {
    if !(1..=MAX_SAMPLES).contains(&samples) {
        return Err(invalid!(
            "samples must be in 1..={MAX_SAMPLES} (k×k rays per pixel), got {samples}"
        ));
    }
    if let Some(k) = crate::math::batch::first_non_finite(env.data) {
        return Err(invalid!(
            "environment has a non-finite value at element {k}"
        ));
    }
    let ch = env.channels;
    if ch > 4 {
        return Err(invalid!("1 to 4 channels, got {ch}"));
    }
    if let Prefiltered::Map(m) = pf {
        if m.width != m.height || m.channels != ch {
            return Err(invalid!(
                "the prefiltered map must be square with the environment's {ch} channels, got \
                 {}x{}x{}",
                m.width,
                m.height,
                m.channels
            ));
        }
        if let Some(k) = crate::math::batch::first_non_finite(m.data) {
            return Err(invalid!(
                "the prefiltered map has a non-finite value at element {k}"
            ));
        }
    }
    Ok(())
}

/// The frame of `shape` seen by `camera` with `ch` channels, `k`×`k` stratified rays per pixel
/// box-filtered, each ray's colour from `shade(direction, nearest hit or None, out)` (false:
/// the lookup was refused, an error); mask, normals and depth from the pixel-centre ray,
/// coverage the fraction of rays that hit (as [`crate::render`]). Shared by the rough/diffuse
/// map methods and the matcap method.
pub(crate) fn shade_frame<S: Shape + ?Sized>(
    camera: &Camera,
    shape: &S,
    ch: usize,
    k: usize,
    shade: impl Fn(DVec3, Option<&Hit>, &mut [f32]) -> bool + Sync,
) -> Result<Frame> {
    let (w, h) = (camera.width, camera.height);
    let mut frame = Frame::zeros(w, h, ch)?;
    let inv = 1.0 / (k * k) as f64;
    let refused = AtomicUsize::new(0);
    let out = frame.as_out();
    out.color
        .par_chunks_mut(w * ch)
        .zip(out.mask.par_chunks_mut(w))
        .zip(out.coverage.par_chunks_mut(w))
        .zip(out.normals.par_chunks_mut(w * 3))
        .zip(out.depth.par_chunks_mut(w))
        .enumerate()
        .for_each(|(j, ((((row, mrow), crow), nrow), drow))| {
            let mut px = vec![0.0_f32; ch];
            let mut acc = vec![0.0_f64; ch];
            let mut bad = 0usize;
            for i in 0..w {
                let centre = camera.ray_dir(i, j, 0.5, 0.5);
                let h0 = shape.intersect(camera.origin, centre, 0.0, f64::INFINITY);
                if let Some(hit) = &h0 {
                    mrow[i] = true;
                    nrow[i * 3..i * 3 + 3].copy_from_slice(&hit.normal.as_vec3().to_array());
                    drow[i] = hit.t as f32;
                }
                acc.fill(0.0);
                let mut hits = 0usize;
                for b in 0..k {
                    for a in 0..k {
                        let (fx, fy) = ((a as f64 + 0.5) / k as f64, (b as f64 + 0.5) / k as f64);
                        let d = camera.ray_dir(i, j, fx, fy);
                        let hs = if k == 1 {
                            h0
                        } else {
                            shape.intersect(camera.origin, d, 0.0, f64::INFINITY)
                        };
                        hits += usize::from(hs.is_some());
                        px.fill(0.0);
                        bad += usize::from(!shade(d, hs.as_ref(), &mut px));
                        for (s, &v) in acc.iter_mut().zip(&px) {
                            *s += f64::from(v);
                        }
                    }
                }
                for (o, s) in row[i * ch..(i + 1) * ch].iter_mut().zip(&acc) {
                    *o = (s * inv) as f32;
                }
                crow[i] = (hits as f64 * inv) as f32;
            }
            if bad > 0 {
                refused.fetch_add(bad, Ordering::Relaxed);
            }
        });
    let bad = refused.into_inner();
    if bad > 0 {
        return Err(invalid!(
            "render: {bad} ray(s) had a non-finite direction or no mesh triangle for their hit"
        ));
    }
    check_finite(&frame)?;
    Ok(frame)
}

/// No NaN leaves the core silently: a frame's colours are all finite, or an error.
fn check_finite(frame: &Frame) -> Result<()> {
    if let Some(k) = crate::math::batch::first_non_finite(&frame.color.data) {
        return Err(invalid!(
            "render: a non-finite value at element {k} (please report)"
        ));
    }
    Ok(())
}

/// Per-vertex `GL_SPHERE_MAP` coordinates of `q` (the reflection of the eye vector about the
/// vertex normal for a rough conductor, the eye-space normal itself for diffuse: the GL
/// texgen of the normal is the normal's own sphere-map point).
fn vertex_uvs(camera: &Camera, mesh: &Mesh, scale: &Scale) -> Result<Vec<[f64; 2]>> {
    let to_eye = camera.frame().transpose();
    // The first error in vertex order, as crate::render::vertex_texcoords.
    let each: Vec<Result<[f64; 2]>> = mesh
        .positions
        .par_iter()
        .zip(&mesh.normals)
        .enumerate()
        .map(|(k, (p, n))| {
            let e = to_eye * (DVec3::from(p.map(f64::from)) - camera.origin);
            let n = (to_eye * DVec3::from(n.map(f64::from))).normalize();
            let q = match scale {
                Scale::Rough(_) => DVec3::from(reflect((e / e.length()).to_array(), n.to_array())),
                Scale::Diffuse(_) => n,
            };
            sphere_uv(q.to_array())
                .ok_or_else(|| invalid!("spheremap-vertex: vertex {k} has no direction"))
        })
        .collect();
    each.into_iter().collect()
}
