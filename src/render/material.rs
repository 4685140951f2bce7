//! The reflective object's material, as the core's renders see it: a perfect mirror, Mitsuba's
//! `roughconductor` with Fresnel 1 (GGX or Beckmann, [`crate::math::microfacet`]), or a
//! Lambertian `diffuse` of per-channel albedo. The scene model (`spheremap.scene.Material`)
//! names them `mirror`, `roughconductor` and `diffuse`; a matcap is a lookup method, not a
//! BSDF ([`crate::render::matcap`]).
//!
//! Every BSDF here is a scalar lobe times a per-channel `tint` (1 for the conductor, the
//! albedo for diffuse), so one sample serves every channel: `f(wi, wo) cosθo =
//! tint · lobe(wi, wo)`. Directions are in the local shading frame (normal +Z, `wi` towards
//! the viewer), the convention of [`crate::math::microfacet`].

use crate::error::{invalid, Result};
use crate::math::microfacet::{pdf_cosine, sample_cosine, valid_alpha, Distribution, Microfacet};
use glam::DVec3;
use std::f64::consts::FRAC_1_PI;

/// A material of the reflective object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Material {
    Mirror,
    RoughConductor(Microfacet),
    /// Lambertian, albedo per channel (at most 4 channels).
    Diffuse([f64; 4]),
}

impl Material {
    /// Mitsuba's `roughconductor`: errors for an `alpha` outside `(0, 1]`.
    pub fn rough(dist: Distribution, alpha: f64) -> Result<Material> {
        if !valid_alpha(alpha) {
            return Err(invalid!(
                "roughconductor: alpha must be in (0, 1] (Mitsuba's convention), got {alpha}"
            ));
        }
        Ok(Material::RoughConductor(Microfacet { dist, alpha }))
    }

    /// A Lambertian material: errors for a negative, non-finite or above-1 albedo.
    pub fn diffuse(albedo: &[f64]) -> Result<Material> {
        if albedo.is_empty() || albedo.len() > 4 {
            return Err(invalid!(
                "diffuse: 1 to 4 albedo values, got {}",
                albedo.len()
            ));
        }
        if !albedo.iter().all(|a| (0.0..=1.0).contains(a)) {
            return Err(invalid!(
                "diffuse: an albedo lies in [0, 1], got {albedo:?}"
            ));
        }
        let mut a = [0.0; 4];
        a[..albedo.len()].copy_from_slice(albedo);
        if albedo.len() == 1 {
            a = [albedo[0]; 4];
        }
        Ok(Material::Diffuse(a))
    }

    /// The per-channel factor of the lobe.
    #[inline]
    pub fn tint(&self, channel: usize) -> f64 {
        match self {
            Material::Diffuse(a) => a[channel.min(3)],
            _ => 1.0,
        }
    }

    /// `lobe(wi, wo)`: `f cosθo / tint` (0 for the mirror, a delta).
    #[inline]
    pub fn eval(&self, wi: DVec3, wo: DVec3) -> f64 {
        match self {
            Material::Mirror => 0.0,
            Material::RoughConductor(m) => m.eval(wi, wo),
            Material::Diffuse(_) => {
                if wi.z <= 0.0 || wo.z <= 0.0 {
                    0.0
                } else {
                    wo.z * FRAC_1_PI
                }
            }
        }
    }

    /// A sampled `wo`, its density and `lobe/pdf` (for the mirror: the reflection, density
    /// infinite, written as `(R, ∞, 1)`).
    #[inline]
    pub fn sample(&self, wi: DVec3, u: [f64; 2]) -> Option<(DVec3, f64, f64)> {
        if wi.z <= 0.0 {
            return None;
        }
        match self {
            Material::Mirror => Some((DVec3::new(-wi.x, -wi.y, wi.z), f64::INFINITY, 1.0)),
            Material::RoughConductor(m) => {
                let (wo, p) = m.sample(wi, u)?;
                let w = m.eval(wi, wo) / p;
                Some((wo, p, w))
            }
            Material::Diffuse(_) => {
                let wo = sample_cosine(u);
                let p = pdf_cosine(wo);
                (p > 0.0).then_some((wo, p, 1.0))
            }
        }
    }

    /// The density of `wo` under [`Material::sample`].
    #[inline]
    pub fn pdf(&self, wi: DVec3, wo: DVec3) -> f64 {
        match self {
            Material::Mirror => 0.0,
            Material::RoughConductor(m) => m.pdf(wi, wo),
            Material::Diffuse(_) => {
                if wi.z <= 0.0 {
                    0.0
                } else {
                    pdf_cosine(wo)
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn out_of_range_parameters_are_errors() {
        assert!(Material::rough(Distribution::Ggx, 0.0).is_err());
        assert!(Material::rough(Distribution::Ggx, 1.0001).is_err());
        assert!(Material::rough(Distribution::Beckmann, f64::NAN).is_err());
        assert!(Material::rough(Distribution::Ggx, 1.0).is_ok());
        assert!(Material::diffuse(&[0.5, -0.1, 0.2]).is_err());
        assert!(Material::diffuse(&[0.5, 1.5, 0.2]).is_err());
        assert!(Material::diffuse(&[0.5, f64::INFINITY, 0.2]).is_err());
        assert_eq!(
            Material::diffuse(&[0.25]).unwrap(),
            Material::Diffuse([0.25; 4])
        );
    }

    #[test]
    fn diffuse_weights_are_one_and_the_lobe_integrates_to_one() {
        let m = Material::diffuse(&[0.5, 0.5, 0.5]).unwrap();
        let wi = DVec3::new(0.3, 0.1, 0.9).normalize();
        let n = 4096;
        let mut s = 0.0;
        for k in 0..n {
            let u = crate::math::rng::hammersley(k, n);
            let (wo, p, w) = m.sample(wi, u).unwrap();
            // 1e-12: lobe/pdf = (cos/π)/(cos/π).
            assert!((w - 1.0).abs() < 1e-12 && (m.pdf(wi, wo) - p).abs() < 1e-12);
            s += m.eval(wi, wo) / p;
        }
        assert!((s / n as f64 - 1.0).abs() < 1e-12);
    }
}
