//! Importance sampling of a lat-long environment (Mitsuba's convention,
//! [`crate::envmap::param::latlong_mitsuba`]) by its brightness: the light-sampling technique
//! of the core's glossy and diffuse renders ([`crate::render::glossy`]), combined there with
//! BSDF sampling by multiple importance sampling.
//!
//! # The density (written once here)
//! Mitsuba's environment is the *bilinear* interpolation of its texels with its pixel rule
//! (`x = u·W - ½` periodic, `y = v·(H-1)`), so it is bilinear on the `W × (H-1)` cells whose
//! corners are texel centres: cell `(i, j)` spans `u ∈ [(i+½)/W, (i+1½)/W]` (wrapping) and
//! `θ = πv ∈ [πj/(H-1), π(j+1)/(H-1)]`. A cell is chosen with probability proportional to
//! `w = max(corner luminance) · Ω_cell` (`Ω_cell = (2π/W)(cos θ₀ - cos θ₁)`; the max of the
//! four corners bounds the bilinear function on the cell), then a direction uniformly in solid
//! angle inside it (φ uniform, cosθ uniform). So the density is piecewise constant in solid
//! angle, `p(d) = (w_cell / Σw) / Ω_cell`, finite everywhere including the poles, and 0 only on
//! cells whose four corners are black (where the integrand is 0 too). Luminance is Rec. 709's
//! `0.2126 R + 0.7152 G + 0.0722 B` for 3 channels, the channels' mean otherwise.

use crate::envmap::param::latlong_mitsuba::latlong_uv_fast;
use crate::error::{invalid, Result};
use crate::image::ImageView;
use glam::DVec3;
use std::f64::consts::{PI, TAU};

/// The brightness distribution of one lat-long image.
#[derive(Clone, Debug)]
pub struct EnvSampler {
    width: usize,
    height: usize,
    /// Cumulative row weights, `H-1` + 1 entries from 0 to 1.
    rows: Vec<f64>,
    /// Per row, cumulative column weights (`W` + 1 entries, 0 to 1; all 0 for a black row).
    cols: Vec<f64>,
    /// Per cell, its probability divided by its solid angle: the density in it.
    density: Vec<f64>,
    /// Whether anything is bright (an all-black environment cannot be sampled).
    pub any: bool,
}

fn luminance(p: &[f32]) -> f64 {
    if p.len() == 3 {
        0.2126 * f64::from(p[0]) + 0.7152 * f64::from(p[1]) + 0.0722 * f64::from(p[2])
    } else {
        p.iter().map(|&x| f64::from(x)).sum::<f64>() / p.len() as f64
    }
}

impl EnvSampler {
    /// The distribution of `env` (finite, non-negative values; at least 2 rows).
    pub fn new(env: &ImageView<'_>) -> Result<Self> {
        let (w, h) = (env.width, env.height);
        if h < 2 || w < 1 {
            return Err(invalid!(
                "environment sampling needs at least 2 rows, got {w}x{h}"
            ));
        }
        let lum: Vec<f64> = (0..h)
            .flat_map(|j| (0..w).map(move |i| (i, j)))
            .map(|(i, j)| luminance(env.pixel(i, j)).max(0.0))
            .collect();
        let cells_y = h - 1;
        let mut weight = vec![0.0; w * cells_y];
        let mut omega = vec![0.0; cells_y];
        for j in 0..cells_y {
            let t0 = PI * j as f64 / cells_y as f64;
            let t1 = PI * (j + 1) as f64 / cells_y as f64;
            omega[j] = TAU / w as f64 * (t0.cos() - t1.cos());
            for i in 0..w {
                let i1 = (i + 1) % w;
                let m = lum[j * w + i]
                    .max(lum[j * w + i1])
                    .max(lum[(j + 1) * w + i])
                    .max(lum[(j + 1) * w + i1]);
                weight[j * w + i] = m * omega[j];
            }
        }
        let total: f64 = weight.iter().sum();
        let any = total > 0.0 && total.is_finite();
        let mut rows = vec![0.0; cells_y + 1];
        let mut cols = vec![0.0; cells_y * (w + 1)];
        let mut density = vec![0.0; w * cells_y];
        if any {
            let mut acc = 0.0;
            for j in 0..cells_y {
                let row = &weight[j * w..(j + 1) * w];
                let rs: f64 = row.iter().sum();
                let c = &mut cols[j * (w + 1)..(j + 1) * (w + 1)];
                let mut a = 0.0;
                for i in 0..w {
                    a += row[i];
                    c[i + 1] = if rs > 0.0 { a / rs } else { 0.0 };
                    density[j * w + i] = row[i] / total / omega[j];
                }
                if rs > 0.0 {
                    c[w] = 1.0;
                }
                acc += rs;
                rows[j + 1] = acc / total;
            }
            rows[cells_y] = 1.0;
        }
        Ok(EnvSampler {
            width: w,
            height: h,
            rows,
            cols,
            density,
            any,
        })
    }

    /// The index `k` with `cdf[k] <= x < cdf[k+1]` skipping empty bins (`cdf` non-decreasing
    /// from 0 to 1, `x` in `[0, 1)`).
    fn find(cdf: &[f64], x: f64) -> usize {
        let n = cdf.len() - 1;
        let k = cdf.partition_point(|&c| c <= x);
        k.clamp(1, n) - 1
    }

    /// A direction drawn from the density and the density there, from the uniform triple
    /// `u`; `None` for an environment with nothing bright.
    pub fn sample(&self, u: [f64; 3]) -> Option<(DVec3, f64)> {
        if !self.any {
            return None;
        }
        let (w, cells_y) = (self.width, self.height - 1);
        let j = Self::find(&self.rows, u[0]);
        let c = &self.cols[j * (w + 1)..(j + 1) * (w + 1)];
        let i = Self::find(c, u[1]);
        let p = self.density[j * w + i];
        if !(p > 0.0) {
            return None;
        }
        // Inside the cell: u across its column range, cosθ uniform between its rows.
        let uu = (i as f64 + 0.5 + u[2]) / w as f64;
        let t0 = PI * j as f64 / cells_y as f64;
        let t1 = PI * (j + 1) as f64 / cells_y as f64;
        // A second uniform for θ from the low bits of u[1]'s position inside its bin.
        let span = c[i + 1] - c[i];
        let f = if span > 0.0 {
            ((u[1] - c[i]) / span).clamp(0.0, 1.0)
        } else {
            0.5
        };
        let ct = t0.cos() + f * (t1.cos() - t0.cos());
        let st = (1.0 - ct * ct).max(0.0).sqrt();
        let (sp, cp) = (TAU * uu).sin_cos();
        Some((DVec3::new(sp * st, ct, -cp * st), p))
    }

    /// The density of direction `d` (unit).
    pub fn pdf(&self, d: DVec3) -> f64 {
        if !self.any {
            return 0.0;
        }
        let Some([u, v]) = latlong_uv_fast(d.to_array()) else {
            return 0.0;
        };
        let (w, cells_y) = (self.width, self.height - 1);
        let x = u * w as f64 - 0.5;
        let i = (x.floor() as i64).rem_euclid(w as i64) as usize;
        let j = ((v * cells_y as f64).floor() as i64).clamp(0, cells_y as i64 - 1) as usize;
        self.density[j * w + i]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envmap::param::latlong_mitsuba::latlong_lookup;
    use crate::math::rng::Pcg32;

    fn env(w: usize, h: usize, f: impl Fn(usize, usize) -> f32) -> Vec<f32> {
        (0..h)
            .flat_map(|j| (0..w).map(move |i| (i, j)))
            .flat_map(|(i, j)| {
                let v = f(i, j);
                [v, v, v]
            })
            .collect()
    }

    #[test]
    fn the_density_integrates_to_one_and_sampled_densities_match_pdf() {
        let (w, h) = (32, 17);
        let data = env(w, h, |i, j| {
            ((i * 7 + j * 3) % 11) as f32 + if i == 5 { 500.0 } else { 0.0 }
        });
        let view = ImageView::new(w, h, 3, &data).unwrap();
        let s = EnvSampler::new(&view).unwrap();
        // ∫ p dω over the sphere by a fine (cosθ, φ) midpoint grid: 1.
        let n = 800;
        let mut total = 0.0;
        for a in 0..n {
            let ct = -1.0 + 2.0 * (a as f64 + 0.5) / n as f64;
            let st = (1.0 - ct * ct).sqrt();
            for b in 0..2 * n {
                let phi = PI * (b as f64 + 0.5) / n as f64;
                total += s.pdf(DVec3::new(phi.sin() * st, ct, -phi.cos() * st));
            }
        }
        total *= 4.0 * PI / (2 * n * n) as f64;
        // 2e-3: the grid's cells straddle the density's cell edges (800 x 1600 points).
        assert!((total - 1.0).abs() < 2e-3, "{total}");
        let mut r = Pcg32::new(3, 0);
        for _ in 0..10_000 {
            let (d, p) = s
                .sample([r.next_f64(), r.next_f64(), r.next_f64()])
                .unwrap();
            assert!((d.length() - 1.0).abs() < 1e-12);
            let q = s.pdf(d);
            // Equal unless the sample fell on a cell edge (measure zero; 1e-9 relative).
            assert!((p - q).abs() <= 1e-9 * p, "{p} vs {q} at {d}");
        }
    }

    #[test]
    fn an_unbiased_estimate_of_the_environment_integral() {
        // E[L(d)/p(d)] = ∫ L dω: sampling is exact for the bilinear environment it describes.
        let (w, h) = (24, 13);
        let data = env(w, h, |i, j| 1.0 + ((i * 5 + j) % 7) as f32 * 3.0);
        let view = ImageView::new(w, h, 3, &data).unwrap();
        let s = EnvSampler::new(&view).unwrap();
        let mut r = Pcg32::new(11, 4);
        let (mut est, mut uni) = (0.0, 0.0);
        let n = 400_000;
        let mut px = [0.0f32; 3];
        for _ in 0..n {
            let (d, p) = s
                .sample([r.next_f64(), r.next_f64(), r.next_f64()])
                .unwrap();
            latlong_lookup(&view, d.to_array(), &mut px);
            est += f64::from(px[0]) / p;
            // Uniform sphere sampling as the independent answer.
            let ct = 1.0 - 2.0 * r.next_f64();
            let st = (1.0 - ct * ct).sqrt();
            let phi = TAU * r.next_f64();
            latlong_lookup(&view, [phi.sin() * st, ct, -phi.cos() * st], &mut px);
            uni += f64::from(px[0]) * 4.0 * PI;
        }
        let (est, uni) = (est / n as f64, uni / n as f64);
        // 1e-2 relative: both estimators' standard errors are ~2e-3 at 4e5 samples.
        assert!((est - uni).abs() < 1e-2 * uni, "{est} vs {uni}");
    }

    #[test]
    fn a_black_environment_cannot_be_sampled() {
        let data = vec![0.0f32; 8 * 4 * 3];
        let view = ImageView::new(8, 4, 3, &data).unwrap();
        let s = EnvSampler::new(&view).unwrap();
        assert!(!s.any && s.sample([0.1, 0.2, 0.3]).is_none() && s.pdf(DVec3::Y) == 0.0);
    }
}
