//! Matcaps ("material captures", lit spheres): a picture of a sphere of some material, lit by
//! some environment, seen from one view direction, used to shade any object by its normal, as
//! Blender's viewport, ZBrush and three.js's `MeshMatcapMaterial` do.
//!
//! # The lookup (written once here)
//! The matcap is an N×N image in the sphere map's layout ([`crate::envmap::param::sphere_gl`],
//! row 0 at the top): texel `(u, v)` shows the sphere's point whose **eye-space normal** is
//! `(s, t, sqrt(1 - s² - t²))`, `s = 2u - 1`, `t = 2v - 1`. A hit with world shading normal `n`
//! seen by a camera with eye→world rotation `F` reads it at
//!
//! `u = ½ + ½ n_e.x`, `v = ½ + ½ n_e.y`, `n_e = Fᵀ n`,
//!
//! bilinearly (clamped). `n_e.z` is ignored, as matcap shaders ignore it: a normal turned away
//! from the eye (possible in perspective) reads the front-facing point of the same (x, y). The
//! matcap knows nothing of the object's shape (no self-occlusion, no interreflection), nor of
//! the perspective view (it was made for one orthographic view direction): those are the error
//! sources the harness splits ([`crate::render::glossy::View::Eye`], `occlusion = false`).
//!
//! # Building one from the prefilter (the split sum)
//! [`matcap_split_sum`]: texel normal `P` (eye space), viewer `+Z`, so `R = 2 P_z P - ẑ` is the
//! sphere map's own direction of that texel, and the value is `E(P_z, α)·PF(view·R)` for a rough
//! conductor, `ρ·PF_cos(view·P)` for diffuse, through the shared resampling (box samples per
//! texel, in-disk points only). For the mirror this is exactly the sphere map: a mirror
//! ball's picture *is* a matcap of the mirror.

use crate::envmap::convert::resample::{build, Plan, Recon};
use crate::envmap::param::latlong_mitsuba::latlong_lookup;
use crate::envmap::param::sphere_gl::spheremap_lookup_uv;
use crate::envmap::param::Kind;
use crate::envmap::prefilter::Prefilter;
use crate::error::{invalid, Result};
use crate::geometry::shape::Shape;
use crate::image::{Image, ImageView};
use crate::render::camera::Camera;
use crate::render::prefiltered::{shade_frame, Scale};
use crate::render::{Frame, MAX_SAMPLES};
use glam::{DMat3, DVec3};
use std::time::Instant;

/// The matcap (u, v) of eye-space normal `n_e` (module docs).
#[inline]
pub fn matcap_uv(n_e: DVec3) -> [f64; 2] {
    [0.5 + 0.5 * n_e.x, 0.5 + 0.5 * n_e.y]
}

/// Renders `shape` seen by `camera` with the matcap `matcap` (module docs), `samples` = k:
/// k×k rays per pixel; misses see the lat-long `env`.
pub fn render_matcap<S: Shape + ?Sized>(
    env: &ImageView<'_>,
    camera: &Camera,
    shape: &S,
    matcap: &ImageView<'_>,
    samples: usize,
) -> Result<Frame> {
    let start = Instant::now();
    if !(1..=MAX_SAMPLES).contains(&samples) {
        return Err(invalid!(
            "samples must be in 1..={MAX_SAMPLES} (k×k rays per pixel), got {samples}"
        ));
    }
    let ch = env.channels;
    if matcap.width != matcap.height || matcap.channels != ch {
        return Err(invalid!(
            "a matcap is square with the environment's {ch} channels, got {}x{}x{}",
            matcap.width,
            matcap.height,
            matcap.channels
        ));
    }
    for (name, data) in [("environment", env.data), ("matcap", matcap.data)] {
        if let Some(k) = crate::math::batch::first_non_finite(data) {
            return Err(invalid!("{name} has a non-finite value at element {k}"));
        }
    }
    let to_eye = camera.frame().transpose();
    let mut frame = shade_frame(camera, shape, ch, samples, |d, hit, px| match hit {
        Some(hit) => {
            spheremap_lookup_uv(matcap, matcap_uv(to_eye * hit.normal), px);
            true
        }
        None => latlong_lookup(env, d.to_array(), px),
    })?;
    frame.time_s = start.elapsed().as_secs_f64();
    Ok(frame)
}

/// The split-sum matcap of size `n` made for the view `view` (eye→world) from the prefilter
/// `pf` of the material's lobe and its `scale` (module docs), `samples`² box samples per texel.
pub fn matcap_split_sum(
    pf: &Prefilter<'_>,
    scale: &Scale,
    n: usize,
    view: DMat3,
    samples: usize,
) -> Result<Image> {
    let ch = pf.channels();
    let plan = Plan {
        kind: Kind::SphereGl,
        size: n,
        samples,
        recon: Recon::Box,
        view,
    };
    let to_eye = view.transpose();
    let m = build(&plan, ch, |d, out| {
        // d = view · R(P): back to the eye's R, then the texel's normal P = normalize(R + ẑ).
        let r = to_eye * d;
        let Some(p) = (r + DVec3::Z).try_normalize() else {
            // R = -ẑ exactly: the rim (P_z = 0).
            match scale {
                Scale::Rough(c) => {
                    pf.value(d, out);
                    let e = c.at(0.0);
                    for o in out.iter_mut() {
                        *o = (e * f64::from(*o)) as f32;
                    }
                }
                Scale::Diffuse(a) => {
                    pf.value(view * DVec3::Y, out);
                    for (c, o) in out.iter_mut().enumerate() {
                        *o = (a[c.min(3)] * f64::from(*o)) as f32;
                    }
                }
            }
            return true;
        };
        match scale {
            Scale::Rough(c) => {
                pf.value(d, out);
                let e = c.at(p.z.clamp(0.0, 1.0));
                for o in out.iter_mut() {
                    *o = (e * f64::from(*o)) as f32;
                }
            }
            Scale::Diffuse(a) => {
                pf.value(view * p, out);
                for (c, o) in out.iter_mut().enumerate() {
                    *o = (a[c.min(3)] * f64::from(*o)) as f32;
                }
            }
        }
        true
    })?;
    let mut faces = m.faces;
    Ok(faces.remove(0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envmap::param::sphere_gl::sphere_uv;

    #[test]
    fn the_matcap_of_a_normal_is_the_sphere_map_point_of_that_normal() {
        // A mirror ball's texel at (s, t) has normal (s, t, ·): the matcap lookup of a normal
        // and the sphere-map lookup of the reflection about it land on the same point.
        for n in [
            DVec3::Z,
            DVec3::new(0.3, -0.5, 0.81).normalize(),
            DVec3::new(-0.9, 0.1, 0.42).normalize(),
        ] {
            let r = 2.0 * n.z * n - DVec3::Z; // viewer on +Z
            let a = matcap_uv(n);
            let b = sphere_uv(r.to_array()).unwrap();
            // 1e-12: f64 rounding of the two formulas.
            assert!(
                (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12,
                "{n}"
            );
        }
    }
}
