//! The naive way to prefilter a sphere map, measured here against the right one: a Gaussian
//! blur of the sphere-map *image*, uniform in texel space, as an image editor or a tool that
//! treats the map as a picture does.
//!
//! # The width (written once here)
//! The blur is matched to the lobe at the map's centre: the lobe's angular spread per axis,
//! `σ = sqrt(E[θ²] / 2)` (θ from the lobe's axis, [`Lobe::mean_of`]), in texels of an `n`²
//! sphere map, where a texel spans `4/n` rad at the centre (`dθ/dr = 2/sqrt(1 - r²)`, `r` in
//! half-widths, so 2 rad per half-width at `r = 0`): `σ_texels = σ · n / 4`. Towards the rim
//! the map stretches radially by `1/sqrt(1 - r²)` and shrinks tangentially by `sqrt(1 - r²)`
//! (anisotropy `1/(1 - r²)`, `docs/sphere-mapping.md`), so the same blur covers ever more
//! angle radially and ever less tangentially: the error the harness measures near the rim.
//!
//! The filter: weights `exp(-x²/2σ²)` over `|x| ≤ ⌈3σ⌉` texels, normalised to sum 1 (so a
//! constant image stays constant), separable (rows, then columns), clamp-to-edge; `σ = 0`
//! copies. Texels outside the disk hold the resampling's fill values and are blurred in.

use crate::envmap::prefilter::Lobe;
use crate::error::{invalid, Result};
use crate::image::Image;
use rayon::prelude::*;

/// The lobe's angular spread per axis in radians (module docs).
pub fn lobe_sigma(lobe: &Lobe) -> f64 {
    (lobe.mean_of(|c| {
        let t = c.clamp(-1.0, 1.0).acos();
        t * t
    }) / 2.0)
        .sqrt()
}

/// `σ` radians as texels of an `n`² sphere map at its centre.
pub fn sigma_texels(sigma: f64, n: usize) -> f64 {
    sigma * n as f64 / 4.0
}

fn kernel(sigma: f64) -> Vec<f64> {
    let r = (3.0 * sigma).ceil() as i64;
    let mut k: Vec<f64> = (-r..=r)
        .map(|x| (-(x * x) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    for w in &mut k {
        *w /= s;
    }
    k
}

/// `img` blurred by the Gaussian of `sigma` texels (module docs).
pub fn gaussian_blur(img: &Image, sigma: f64) -> Result<Image> {
    if !(sigma >= 0.0 && sigma.is_finite()) {
        return Err(invalid!("blur sigma must be finite and >= 0, got {sigma}"));
    }
    if sigma > 4.0 * img.width.max(img.height) as f64 {
        return Err(invalid!(
            "blur sigma {sigma} texels is wider than 4 images of {}x{}",
            img.width,
            img.height
        ));
    }
    if sigma == 0.0 {
        return Ok(img.clone());
    }
    let k = kernel(sigma);
    let r = (k.len() / 2) as i64;
    let (w, h, ch) = (img.width, img.height, img.channels);
    let mut tmp = Image::zeros(w, h, ch)?;
    tmp.data
        .par_chunks_mut(w * ch)
        .enumerate()
        .for_each(|(j, row)| {
            let src = &img.data[j * w * ch..(j + 1) * w * ch];
            for i in 0..w {
                for c in 0..ch {
                    let mut s = 0.0;
                    for (t, &kw) in k.iter().enumerate() {
                        let x = (i as i64 + t as i64 - r).clamp(0, w as i64 - 1) as usize;
                        s += kw * f64::from(src[x * ch + c]);
                    }
                    row[i * ch + c] = s as f32;
                }
            }
        });
    let mut out = Image::zeros(w, h, ch)?;
    out.data
        .par_chunks_mut(w * ch)
        .enumerate()
        .for_each(|(j, row)| {
            for i in 0..w {
                for c in 0..ch {
                    let mut s = 0.0;
                    for (t, &kw) in k.iter().enumerate() {
                        let y = (j as i64 + t as i64 - r).clamp(0, h as i64 - 1) as usize;
                        s += kw * f64::from(tmp.data[(y * w + i) * ch + c]);
                    }
                    row[i * ch + c] = s as f32;
                }
            }
        });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::microfacet::{Distribution, Microfacet};

    #[test]
    fn constants_stay_constant_and_a_point_spreads_by_sigma() {
        let mut img = Image::zeros(33, 33, 1).unwrap();
        img.data.fill(1.0);
        let b = gaussian_blur(&img, 2.5).unwrap();
        // 1e-6: normalised weights in f64, stored as f32.
        assert!(b.data.iter().all(|&v| (v - 1.0).abs() < 1e-6));
        img.data.fill(0.0);
        img.data[16 * 33 + 16] = 1.0;
        let b = gaussian_blur(&img, 2.5).unwrap();
        let var: f64 = (0..33)
            .map(|i| f64::from(b.data[16 * 33 + i]) * ((i as f64 - 16.0).powi(2)))
            .sum::<f64>()
            / (0..33).map(|i| f64::from(b.data[16 * 33 + i])).sum::<f64>();
        // The row through the point has the kernel's variance σ² (truncated at 3σ: -3%).
        assert!((var.sqrt() - 2.5).abs() < 0.1, "{}", var.sqrt());
        assert!(gaussian_blur(&img, f64::NAN).is_err());
    }

    #[test]
    fn the_lobe_width_grows_with_roughness_and_matches_the_cosine_lobe() {
        // Cosine lobe: E[θ²] = ∫₀^{π/2} θ² cosθ sinθ dθ / ∫ cos sin = (π² - 4)/8; σ² = half.
        let want = ((std::f64::consts::PI.powi(2) - 4.0) / 16.0).sqrt();
        // 1e-3: the 65536-point sample set's quadrature of θ².
        assert!((lobe_sigma(&Lobe::Cosine) - want).abs() < 1e-3);
        let s = |a| {
            lobe_sigma(&Lobe::Specular(Microfacet {
                dist: Distribution::Ggx,
                alpha: a,
            }))
        };
        assert!(s(0.05) < s(0.2) && s(0.2) < s(0.5));
        // A narrow GGX lobe: l is 2θm from R, and tanθm ~ α: σ ≈ α·√2·(a log factor).
        assert!(s(0.05) > 0.05 && s(0.05) < 0.3);
    }
}
