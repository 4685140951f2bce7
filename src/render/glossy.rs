//! The exact render of a rough or diffuse object: its BSDF lobe integrated against the
//! lat-long environment, per pixel, by Monte Carlo — the core's answer that Mitsuba's `path`
//! integrator must agree with statistically (`tests/test_glossy_ztest.py`), and the
//! "renderers" step of the glossy chain.
//!
//! # What a pixel is (the estimator, written once here)
//! `spp` camera rays per pixel, each through a point drawn uniformly over the pixel's square
//! (Mitsuba's `independent` sampler with the `box` filter). A ray that misses sees the
//! environment; one that hits the object at `p` with shading normal `n` and `wi = -d` (or, with
//! [`View::Eye`], the camera's backward axis: the orthographic view a matcap assumes) gets
//! the one-bounce radiance `∫ L(wo) f(wi, wo) cosθo dwo`, estimated by two techniques, one
//! sample each, weighted by Veach's power heuristic (as Mitsuba's `path` integrator does):
//! the BSDF's own sampling ([`Material::sample`]: GGX visible normals, Beckmann `D cosθ`,
//! cosine) and the environment's brightness ([`EnvSampler`]). A ray towards `wo` that meets
//! the object again contributes 0 (one bounce, as Mitsuba with `max_depth = 2`; a convex
//! shape never does), unless `occlusion` is off (the matcap's assumption). `wi·n ≤ 0` is
//! black (one-sided, as Mitsuba's conductor). A mirror has only its delta.
//!
//! # Determinism and outputs
//! Pixel `(row j, column i)` draws from its own [`Pcg32`] stream `(seed, j·W + i)`, so the
//! image depends on `seed` alone (not on threads). The colour is the mean of the `spp` sample
//! values, `variance` the estimated variance *of that mean* (`s²/spp`, per channel; 0 for one
//! sample). `mask`, `normals`, `depth` come from the pixel-centre ray as in
//! [`crate::render`]; `coverage` is the fraction of the `spp` rays that hit. A non-finite
//! sample value is an error, never a silent pixel.

use crate::envmap::param::latlong_mitsuba::latlong_lookup;
use crate::envmap::sampling::EnvSampler;
use crate::error::{invalid, Result};
use crate::geometry::shape::Shape;
use crate::image::ImageView;
use crate::math::onb::Onb;
use crate::math::rng::Pcg32;
use crate::render::camera::Camera;
use crate::render::material::Material;
use crate::render::Frame;
use glam::DVec3;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// The most rays per pixel.
pub const MAX_SPP: usize = 1 << 20;

/// Which viewing direction the BSDF sees.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum View {
    /// The camera ray's own (perspective): the truth.
    Ray,
    /// The camera's backward axis for every pixel (an orthographic view along the camera's
    /// axis): what a matcap, made for one view direction, assumes.
    Eye,
}

/// How to render.
#[derive(Clone, Copy, Debug)]
pub struct GlossyOptions {
    pub spp: usize,
    pub seed: u64,
    /// Reflected rays that meet the object again are black (true) or see the environment.
    pub occlusion: bool,
    pub view: View,
}

/// A rendered frame and the variance of each pixel's mean.
#[derive(Debug)]
pub struct GlossyFrame {
    pub frame: Frame,
    /// H×W×channels, the estimated variance of `frame.color`'s values.
    pub variance: Vec<f32>,
}

/// Everything a sample needs.
struct Integrator<'a, S: ?Sized> {
    env: ImageView<'a>,
    sampler: &'a EnvSampler,
    shape: &'a S,
    material: Material,
    opts: GlossyOptions,
    backward: DVec3,
}

/// The power heuristic's weight of technique `a` against `b` (Veach 1997, β = 2).
#[inline]
fn power(a: f64, b: f64) -> f64 {
    if a.is_infinite() {
        return 1.0;
    }
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 {
        a2 / (a2 + b2)
    } else {
        0.0
    }
}

impl<S: Shape + ?Sized> Integrator<'_, S> {
    #[inline]
    fn occluded(&self, p: DVec3, r: DVec3) -> bool {
        if !self.opts.occlusion {
            return false;
        }
        let eps = 1e-7 * (1.0 + p.abs().max_element());
        self.shape.intersect(p, r, eps, f64::INFINITY).is_some()
    }

    /// One sample's value of the ray `d` from the camera into `out` (channels); true if it hit.
    fn sample(
        &self,
        origin: DVec3,
        d: DVec3,
        rng: &mut Pcg32,
        px: &mut [f32],
        out: &mut [f64],
    ) -> bool {
        out.fill(0.0);
        let Some(h) = self.shape.intersect(origin, d, 0.0, f64::INFINITY) else {
            if latlong_lookup(&self.env, d.to_array(), px) {
                for (o, &v) in out.iter_mut().zip(px.iter()) {
                    *o = f64::from(v);
                }
            }
            return false;
        };
        let frame = Onb::new(h.normal);
        let wi_world = match self.opts.view {
            View::Ray => -d,
            View::Eye => self.backward,
        };
        let wi = frame.to_local(wi_world);
        // Draw every number a sample may use, so that the stream's position does not depend on
        // which branch is taken (reproducible under any change of the branches' outcomes).
        let ub = [rng.next_f64(), rng.next_f64()];
        let ue = [rng.next_f64(), rng.next_f64(), rng.next_f64()];
        if wi.z <= 0.0 {
            return true;
        }
        let m = &self.material;
        let env = &self.env;
        // Adds `weight · tint · L(wo)` (the technique's lobe/pdf times its MIS weight).
        let add = |wo_world: DVec3, weight: f64, px: &mut [f32], out: &mut [f64]| {
            if weight > 0.0 && latlong_lookup(env, wo_world.to_array(), px) {
                for (c, (o, &v)) in out.iter_mut().zip(px.iter()).enumerate() {
                    *o += m.tint(c) * weight * f64::from(v);
                }
            }
        };
        if let Some((wo, pb, w)) = m.sample(wi, ub) {
            let wo_world = frame.to_world(wo);
            if !self.occluded(h.position, wo_world) {
                let pe = if pb.is_infinite() {
                    0.0
                } else {
                    self.sampler.pdf(wo_world)
                };
                add(wo_world, w * power(pb, pe), px, out);
            }
        }
        if *m != Material::Mirror {
            if let Some((wo_world, pe)) = self.sampler.sample(ue) {
                let wo = frame.to_local(wo_world);
                let f = m.eval(wi, wo);
                if f > 0.0 && !self.occluded(h.position, wo_world) {
                    let pb = m.pdf(wi, wo);
                    add(wo_world, f / pe * power(pe, pb), px, out);
                }
            }
        }
        true
    }
}

/// Renders `shape` in `material`, seen by `camera` in the lat-long environment `env` (finite,
/// checked here), by the estimator of the module docs.
pub fn render_glossy<S: Shape + ?Sized>(
    env: &ImageView<'_>,
    camera: &Camera,
    shape: &S,
    material: Material,
    opts: GlossyOptions,
) -> Result<GlossyFrame> {
    let start = Instant::now();
    if !(1..=MAX_SPP).contains(&opts.spp) {
        return Err(invalid!(
            "spp must be in 1..={MAX_SPP} rays per pixel, got {}",
            opts.spp
        ));
    }
    if let Some(k) = crate::math::batch::first_non_finite(env.data) {
        let px = k / env.channels;
        return Err(invalid!(
            "environment has a non-finite value at (row {}, col {})",
            px / env.width,
            px % env.width
        ));
    }
    if env.channels > 4 {
        return Err(invalid!(
            "the glossy render takes 1 to 4 channels, got {}",
            env.channels
        ));
    }
    let sampler = EnvSampler::new(env)?;
    let (w, h, ch) = (camera.width, camera.height, env.channels);
    let mut frame = Frame::zeros(w, h, ch)?;
    let mut variance = vec![0.0_f32; w * h * ch];
    let integ = Integrator {
        env: *env,
        sampler: &sampler,
        shape,
        material,
        opts,
        backward: -camera.forward,
    };
    let bad = AtomicUsize::new(0);
    let n = opts.spp;
    let out = frame.as_out();
    out.color
        .par_chunks_mut(w * ch)
        .zip(variance.par_chunks_mut(w * ch))
        .zip(out.mask.par_chunks_mut(w))
        .zip(out.coverage.par_chunks_mut(w))
        .zip(out.normals.par_chunks_mut(w * 3))
        .zip(out.depth.par_chunks_mut(w))
        .enumerate()
        .for_each(|(j, (((((row, vrow), mrow), crow), nrow), drow))| {
            let mut px = vec![0.0_f32; ch];
            let mut val = vec![0.0_f64; ch];
            let mut sum = vec![0.0_f64; ch];
            let mut sq = vec![0.0_f64; ch];
            let mut row_bad = 0usize;
            for i in 0..w {
                let centre = camera.ray_dir(i, j, 0.5, 0.5);
                if let Some(hit) = shape.intersect(camera.origin, centre, 0.0, f64::INFINITY) {
                    mrow[i] = true;
                    nrow[i * 3..i * 3 + 3].copy_from_slice(&hit.normal.as_vec3().to_array());
                    drow[i] = hit.t as f32;
                }
                let mut rng = Pcg32::new(opts.seed, (j * w + i) as u64);
                sum.fill(0.0);
                sq.fill(0.0);
                let mut hits = 0usize;
                for _ in 0..n {
                    let (fx, fy) = (rng.next_f64(), rng.next_f64());
                    let d = camera.ray_dir(i, j, fx, fy);
                    hits +=
                        usize::from(integ.sample(camera.origin, d, &mut rng, &mut px, &mut val));
                    for c in 0..ch {
                        sum[c] += val[c];
                        sq[c] += val[c] * val[c];
                    }
                }
                let nf = n as f64;
                for c in 0..ch {
                    let mean = sum[c] / nf;
                    let var = if n > 1 {
                        ((sq[c] / nf - mean * mean).max(0.0) * nf / (nf - 1.0)) / nf
                    } else {
                        0.0
                    };
                    if !(mean.is_finite() && var.is_finite()) {
                        row_bad += 1;
                    }
                    row[i * ch + c] = mean as f32;
                    vrow[i * ch + c] = var as f32;
                }
                crow[i] = (hits as f64 / nf) as f32;
            }
            if row_bad > 0 {
                bad.fetch_add(row_bad, Ordering::Relaxed);
            }
        });
    let bad = bad.into_inner();
    if bad > 0 {
        return Err(invalid!(
            "glossy render: {bad} pixel value(s) came out non-finite (a bug: please report)"
        ));
    }
    frame.time_s = start.elapsed().as_secs_f64();
    Ok(GlossyFrame { frame, variance })
}

/// The lit sphere of `material` in `env` seen from far away along the view whose eye→world
/// rotation is `view` (an orthographic view): an `n`×`n` image in the sphere map's layout
/// ([`crate::envmap::param::sphere_gl`]: texel (row j, column i) shows the sphere's point of
/// eye-space normal `P = (s, t, sqrt(1 - s² - t²))`, `s = 2u - 1`, `t = 2v - 1`, row 0 at the
/// top), each texel the mean of `spp` samples over its square (points outside the disk left
/// out; a texel with none holds its nearest point just inside the rim), each sample the
/// estimator of the module docs with `wi` the eye's +Z and no occlusion (a sphere cannot
/// shadow itself): the core's exact matcap. Returns the image and each texel's variance.
pub fn render_lit_sphere(
    env: &ImageView<'_>,
    material: Material,
    n: usize,
    view: glam::DMat3,
    spp: usize,
    seed: u64,
) -> Result<(crate::image::Image, Vec<f32>)> {
    if !(1..=MAX_SPP).contains(&spp) {
        return Err(invalid!("spp must be in 1..={MAX_SPP}, got {spp}"));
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
    let sampler = EnvSampler::new(env)?;
    let sphere = crate::geometry::sphere::Sphere {
        center: DVec3::ZERO,
        radius: 1.0,
    };
    let backward = view * DVec3::Z;
    let integ = Integrator {
        env: *env,
        sampler: &sampler,
        shape: &sphere,
        material,
        opts: GlossyOptions {
            spp,
            seed,
            occlusion: false,
            view: View::Eye,
        },
        backward,
    };
    let mut img = crate::image::Image::zeros(n, n, ch)?;
    let mut var = vec![0.0_f32; n * n * ch];
    let nf = n as f64;
    img.data
        .par_chunks_mut(n * ch)
        .zip(var.par_chunks_mut(n * ch))
        .enumerate()
        .for_each(|(j, (row, vrow))| {
            let mut px = vec![0.0_f32; ch];
            let mut val = vec![0.0_f64; ch];
            let (mut sum, mut sq) = (vec![0.0_f64; ch], vec![0.0_f64; ch]);
            for i in 0..n {
                let mut rng = Pcg32::new(seed, (j * n + i) as u64);
                sum.fill(0.0);
                sq.fill(0.0);
                let mut count = 0usize;
                for _ in 0..spp {
                    let (fx, fy) = (rng.next_f64(), rng.next_f64());
                    let s = 2.0 * (i as f64 + fx) / nf - 1.0;
                    let t = 1.0 - 2.0 * (j as f64 + fy) / nf;
                    let r2 = s * s + t * t;
                    if r2 >= 1.0 {
                        continue;
                    }
                    count += 1;
                    let p = DVec3::new(s, t, (1.0 - r2).sqrt());
                    // A ray from the eye side along -P hits the unit sphere at P.
                    let o = view * (2.0 * p);
                    integ.sample(o, -(view * p), &mut rng, &mut px, &mut val);
                    for c in 0..ch {
                        sum[c] += val[c];
                        sq[c] += val[c] * val[c];
                    }
                }
                if count == 0 {
                    // Outside the disk: the nearest point just inside the rim.
                    let (s, t) = (
                        2.0 * (i as f64 + 0.5) / nf - 1.0,
                        1.0 - 2.0 * (j as f64 + 0.5) / nf,
                    );
                    let r = (s * s + t * t).sqrt().max(1e-12);
                    let k = (1.0 - 1e-6) / r;
                    let (s, t) = (s * k, t * k);
                    let p = DVec3::new(s, t, (1.0 - s * s - t * t).max(0.0).sqrt());
                    for _ in 0..spp {
                        integ.sample(view * (2.0 * p), -(view * p), &mut rng, &mut px, &mut val);
                        for c in 0..ch {
                            sum[c] += val[c];
                            sq[c] += val[c] * val[c];
                        }
                    }
                    count = spp;
                }
                let cf = count as f64;
                for c in 0..ch {
                    let mean = sum[c] / cf;
                    row[i * ch + c] = mean as f32;
                    vrow[i * ch + c] = if count > 1 {
                        ((sq[c] / cf - mean * mean).max(0.0) * cf / (cf - 1.0) / cf) as f32
                    } else {
                        0.0
                    };
                }
            }
        });
    if let Some(k) = crate::math::batch::first_non_finite(&img.data) {
        return Err(invalid!(
            "lit sphere: a non-finite value at element {k} (please report)"
        ));
    }
    Ok((img, var))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::sphere::Sphere;
    use crate::math::microfacet::Distribution;

    fn camera(w: usize) -> Camera {
        Camera::look_at([0.0, 0.0, 4.0], [0.0; 3], [0.0, 1.0, 0.0], 40.0, w, w).unwrap()
    }

    fn constant_env(v: f32) -> Vec<f32> {
        vec![v; 64 * 32 * 3]
    }

    #[test]
    fn a_white_furnace_gives_the_albedo_and_diffuse_gives_exactly_rho() {
        let data = constant_env(1.0);
        let env = ImageView::new(64, 32, 3, &data).unwrap();
        let sphere = Sphere {
            center: DVec3::ZERO,
            radius: 1.0,
        };
        let opts = GlossyOptions {
            spp: 64,
            seed: 3,
            occlusion: true,
            view: View::Ray,
        };
        // Diffuse in a constant environment of 1 is ρ in expectation (each technique alone is
        // unbiased; their MIS-weighted sum is, sample by sample, only near ρ). Over the pixels
        // the object covers the mean's deviation from ρ is judged by the estimated variances.
        let d = Material::diffuse(&[0.25, 0.5, 0.75]).unwrap();
        let f = render_glossy(&env, &camera(32), &sphere, d, opts).unwrap();
        let (mut dev, mut var, mut n) = ([0.0; 3], [0.0; 3], 0.0);
        for p in 0..32 * 32 {
            if f.frame.coverage[p] == 1.0 {
                n += 1.0;
                for c in 0..3 {
                    dev[c] += f64::from(f.frame.color.data[p * 3 + c]) - [0.25, 0.5, 0.75][c];
                    var[c] += f64::from(f.variance[p * 3 + c]);
                }
            }
        }
        for c in 0..3 {
            // 4 standard errors of the mean over the object's pixels (each pixel's variance
            // from its own 64 samples): a 1% bias would be ~10 of them here.
            let z = (dev[c] / n) / (var[c].sqrt() / n);
            assert!(z.abs() < 4.0, "channel {c}: z {z}");
            assert!(var[c] > 0.0);
        }
        // A rough conductor's furnace value is its directional albedo (<= 1, ~1 when smooth):
        // the mean over the central pixels, within 4 standard errors of 1 - 1e-4.
        let r = Material::rough(Distribution::Ggx, 0.05).unwrap();
        let f = render_glossy(&env, &camera(32), &sphere, r, opts).unwrap();
        let (mut s, mut v) = (0.0, 0.0);
        for j in 14..18 {
            for i in 14..18 {
                s += f64::from(f.frame.color.data[(j * 32 + i) * 3]);
                v += f64::from(f.variance[(j * 32 + i) * 3]);
            }
        }
        let z = (s / 16.0 - (1.0 - 1e-4)) / (v.sqrt() / 16.0);
        assert!(z.abs() < 4.0, "z {z}: mean {}", s / 16.0);
    }

    #[test]
    fn renders_are_reproducible_and_depend_on_the_seed() {
        let mut data = constant_env(0.5);
        data[(10 * 64 + 20) * 3] = 1000.0; // a bright texel: a noisy integrand
        let env = ImageView::new(64, 32, 3, &data).unwrap();
        let sphere = Sphere {
            center: DVec3::ZERO,
            radius: 1.0,
        };
        let r = Material::rough(Distribution::Beckmann, 0.3).unwrap();
        let o = GlossyOptions {
            spp: 16,
            seed: 1,
            occlusion: true,
            view: View::Ray,
        };
        let a = render_glossy(&env, &camera(24), &sphere, r, o).unwrap();
        let b = render_glossy(&env, &camera(24), &sphere, r, o).unwrap();
        assert_eq!(a.frame.color.data, b.frame.color.data);
        assert_eq!(a.variance, b.variance);
        let c = render_glossy(
            &env,
            &camera(24),
            &sphere,
            r,
            GlossyOptions { seed: 2, ..o },
        )
        .unwrap();
        assert_ne!(a.frame.color.data, c.frame.color.data);
        assert!(a.variance.iter().any(|&v| v > 0.0));
    }

    #[test]
    fn bad_inputs_are_errors() {
        let mut data = constant_env(1.0);
        let sphere = Sphere {
            center: DVec3::ZERO,
            radius: 1.0,
        };
        let r = Material::rough(Distribution::Ggx, 0.3).unwrap();
        let o = GlossyOptions {
            spp: 4,
            seed: 0,
            occlusion: true,
            view: View::Ray,
        };
        data[7] = f32::NAN;
        let env = ImageView::new(64, 32, 3, &data).unwrap();
        let e = render_glossy(&env, &camera(8), &sphere, r, o).unwrap_err();
        assert!(e.to_string().contains("non-finite"), "{e}");
        let data = constant_env(1.0);
        let env = ImageView::new(64, 32, 3, &data).unwrap();
        assert!(
            render_glossy(&env, &camera(8), &sphere, r, GlossyOptions { spp: 0, ..o }).is_err()
        );
    }
}
