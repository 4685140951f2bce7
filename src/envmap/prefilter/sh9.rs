//! Nine spherical-harmonic coefficients per channel (27 numbers for RGB) in place of a map:
//! Ramamoorthi & Hanrahan, *An Efficient Representation for Irradiance Environment Maps*
//! (SIGGRAPH 2001). "Model only what the scene needs": a diffuse object's shading is the
//! environment convolved with the clamped cosine, whose harmonics above band 2 are nearly 0.
//!
//! # Conventions (written once here)
//! - The real basis of bands 0..2, in world coordinates of unit `d = (x, y, z)`, in this order:
//!   `Y0 = √(1/4π)`; `Y1 = √(3/4π) y`, `Y2 = √(3/4π) z`, `Y3 = √(3/4π) x`;
//!   `Y4 = √(15/4π) xy`, `Y5 = √(15/4π) yz`, `Y6 = √(5/16π) (3z² - 1)`, `Y7 = √(15/4π) xz`,
//!   `Y8 = √(15/16π) (x² - y²)` (orthonormal on the sphere; tested).
//! - Projection [`project`]: `c_k = ∫ L(d) Y_k(d) dω` of the lat-long panorama's *bilinear*
//!   function (Mitsuba's, [`crate::envmap::param::latlong_mitsuba`]) on a `2H × 2W` grid of
//!   cells uniform in (θ, φ): the midpoint in φ, two-point Gauss–Legendre in `cosθ` inside each
//!   cell. Both are exact for the products of a band-≤2 environment with the basis (degree ≤ 3
//!   in `cosθ`, low-order trigonometric in φ), so a constant projects to `c₀ = √4π` and 0
//!   elsewhere to f64 rounding (the white furnace).
//! - Evaluation [`eval`]: a zonal kernel `h` about the lookup direction (normalised, ∫h = 1)
//!   multiplies band `l` by `g_l = E_h[P_l(cosθ)]` (Funk–Hecke): for the clamped cosine over π
//!   `g = (1, 2/3, 1/4)` (R&H's `Â_l/π`), for a rough lobe [`band_factors`] of its sample set;
//!   `value(n) = Σ_k g_{l(k)} c_k Y_k(n)`. Constant `L = 1` gives 1 for every kernel.

use crate::envmap::param::latlong_mitsuba::latlong_lookup;
use crate::envmap::prefilter::Lobe;
use crate::error::{invalid, Result};
use crate::image::ImageView;
use glam::DVec3;
use rayon::prelude::*;
use std::f64::consts::PI;

/// The band of each of the nine coefficients.
pub const BAND: [usize; 9] = [0, 1, 1, 1, 2, 2, 2, 2, 2];

/// The nine basis functions at unit `d` (module docs).
#[inline]
pub fn basis(d: DVec3) -> [f64; 9] {
    let k0 = (1.0 / (4.0 * PI)).sqrt();
    let k1 = (3.0 / (4.0 * PI)).sqrt();
    let k2 = (15.0 / (4.0 * PI)).sqrt();
    let k20 = (5.0 / (16.0 * PI)).sqrt();
    let k22 = (15.0 / (16.0 * PI)).sqrt();
    let (x, y, z) = (d.x, d.y, d.z);
    [
        k0,
        k1 * y,
        k1 * z,
        k1 * x,
        k2 * x * y,
        k2 * y * z,
        k20 * (3.0 * z * z - 1.0),
        k2 * x * z,
        k22 * (x * x - y * y),
    ]
}

/// Nine coefficients per channel (`c[k][channel]`, at most 4 channels).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sh9 {
    pub c: [[f64; 4]; 9],
    pub channels: usize,
}

/// The projection of the lat-long panorama `env` (module docs).
pub fn project(env: &ImageView<'_>) -> Result<Sh9> {
    let ch = env.channels;
    if !(1..=4).contains(&ch) {
        return Err(invalid!("SH9 projection takes 1 to 4 channels, got {ch}"));
    }
    if let Some(k) = crate::math::batch::first_non_finite(env.data) {
        return Err(invalid!(
            "environment has a non-finite value at element {k}: SH9 needs finite radiance"
        ));
    }
    let (nt, np) = (2 * env.height, 2 * env.width);
    let (dt, dp) = (PI / nt as f64, 2.0 * PI / np as f64);
    let g = 0.5 / 3.0_f64.sqrt(); // Gauss–Legendre nodes at the cell's mid ± Δμ/(2√3)
    let rows: Vec<[[f64; 4]; 9]> = (0..nt)
        .into_par_iter()
        .map(|a| {
            let (mu1, mu0) = ((a as f64 * dt).cos(), ((a + 1) as f64 * dt).cos());
            let (mid, dmu) = (0.5 * (mu0 + mu1), mu1 - mu0);
            let mut acc = [[0.0; 4]; 9];
            let mut px = [0.0_f32; 4];
            for ct in [mid - g * dmu, mid + g * dmu] {
                let st = (1.0 - ct * ct).max(0.0).sqrt();
                let w = 0.5 * dmu * dp;
                for b in 0..np {
                    let ph = (b as f64 + 0.5) * dp;
                    let (sp, cp) = ph.sin_cos();
                    // Mitsuba's lat-long axes: +Y up, φ from -Z towards +X.
                    let d = DVec3::new(sp * st, ct, -cp * st);
                    if !latlong_lookup(env, d.to_array(), &mut px[..ch]) {
                        continue;
                    }
                    let y = basis(d);
                    for k in 0..9 {
                        for c in 0..ch {
                            acc[k][c] += w * y[k] * f64::from(px[c]);
                        }
                    }
                }
            }
            acc
        })
        .collect();
    let mut c = [[0.0; 4]; 9];
    for r in rows {
        for k in 0..9 {
            for ci in 0..4 {
                c[k][ci] += r[k][ci];
            }
        }
    }
    Ok(Sh9 { c, channels: ch })
}

/// The band factors `g_l` of the clamped cosine over π: `(1, 2/3, 1/4)`.
pub const COSINE: [f64; 3] = [1.0, 2.0 / 3.0, 0.25];

/// The band factors `g_l = E[P_l(cosθ)]` of `lobe` (module docs).
pub fn band_factors(lobe: &Lobe) -> [f64; 3] {
    match lobe {
        Lobe::Cosine => COSINE,
        Lobe::Specular(_) => [
            1.0,
            lobe.mean_of(|x| x),
            lobe.mean_of(|x| 0.5 * (3.0 * x * x - 1.0)),
        ],
    }
}

/// The value about unit `n` with band factors `g` into `out` (module docs).
#[inline]
pub fn eval(sh: &Sh9, g: &[f64; 3], n: DVec3, out: &mut [f32]) {
    let y = basis(n);
    for c in 0..sh.channels {
        let mut s = 0.0;
        for k in 0..9 {
            s += g[BAND[k]] * sh.c[k][c] * y[k];
        }
        out[c] = s as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envmap::param::latlong_mitsuba::latlong_dir;

    fn env_of(w: usize, h: usize, f: impl Fn(DVec3) -> f64) -> Vec<f32> {
        let mut out = Vec::with_capacity(w * h * 3);
        for j in 0..h {
            for i in 0..w {
                let d =
                    latlong_dir([(i as f64 + 0.5) / w as f64, j as f64 / (h - 1) as f64]).unwrap();
                let v = f(DVec3::from(d)) as f32;
                out.extend([v, v, v]);
            }
        }
        out
    }

    #[test]
    fn the_basis_is_orthonormal() {
        // Midpoint rule on a fine (θ, φ) grid of the products.
        let (nt, np) = (400, 800);
        let mut g = [[0.0; 9]; 9];
        for a in 0..nt {
            let th = (a as f64 + 0.5) * PI / nt as f64;
            for b in 0..np {
                let ph = (b as f64 + 0.5) * 2.0 * PI / np as f64;
                let d = DVec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos());
                let y = basis(d);
                let w = th.sin() * (PI / nt as f64) * (2.0 * PI / np as f64);
                for i in 0..9 {
                    for j in 0..9 {
                        g[i][j] += w * y[i] * y[j];
                    }
                }
            }
        }
        for i in 0..9 {
            for j in 0..9 {
                let want = if i == j { 1.0 } else { 0.0 };
                // 1e-4: the midpoint rule at 400 x 800.
                assert!((g[i][j] - want).abs() < 1e-4, "({i}, {j}): {}", g[i][j]);
            }
        }
    }

    #[test]
    fn a_white_furnace_gives_one_and_a_quadratic_sky_its_closed_form_irradiance() {
        let (w, h) = (256, 128);
        let one = env_of(w, h, |_| 1.0);
        let sh = project(&ImageView::new(w, h, 3, &one).unwrap()).unwrap();
        let mut out = [0.0_f32; 3];
        for n in [DVec3::Y, DVec3::new(0.3, -0.8, 0.52).normalize()] {
            eval(&sh, &COSINE, n, &mut out);
            // 1e-6: exact cell solid angles make a constant's integral exact up to rounding
            // (f32 storage of the result).
            assert!(out.iter().all(|&v| (v - 1.0).abs() < 1e-6), "{out:?}");
        }
        // L = 1 + 2y + 3y²: band-limited to 2, so SH9 is exact and the irradiance over π is
        // 1 + (2/3)·2·n_y + 3·(n_y² + 1)/4 (the cosine's band factors applied by hand).
        let quad = env_of(w, h, |d| 1.0 + 2.0 * d.y + 3.0 * d.y * d.y);
        let sh = project(&ImageView::new(w, h, 3, &quad).unwrap()).unwrap();
        for n in [
            DVec3::Y,
            -DVec3::Y,
            DVec3::X,
            DVec3::new(0.2, 0.6, -0.77).normalize(),
        ] {
            eval(&sh, &COSINE, n, &mut out);
            let want = 1.0 + (4.0 / 3.0) * n.y + 0.75 * (n.y * n.y + 1.0);
            // 2e-4: the bilinear panorama's kinks between texel rows, at 128 rows.
            assert!(
                (f64::from(out[0]) - want).abs() < 2e-4,
                "{n}: {} vs {want}",
                out[0]
            );
        }
    }

    #[test]
    fn the_cosine_sky_projects_to_its_closed_form() {
        // L = max(0, d·y): by Funk–Hecke c_k = λ_l Y_k(+Y) with λ = (π, 2π/3, π/4).
        let (w, h) = (512, 256);
        let sky = env_of(w, h, |d| d.y.max(0.0));
        let sh = project(&ImageView::new(w, h, 3, &sky).unwrap()).unwrap();
        let y = basis(DVec3::Y);
        let lambda = [PI, 2.0 * PI / 3.0, PI / 4.0];
        for k in 0..9 {
            let want = lambda[BAND[k]] * y[k];
            // 5e-4: the horizon's kink falls between texel rows and is rounded off by the
            // bilinear panorama over one row (π/255 rad).
            assert!(
                (sh.c[k][0] - want).abs() < 5e-4,
                "c{k}: {} vs {want}",
                sh.c[k][0]
            );
        }
    }
}
