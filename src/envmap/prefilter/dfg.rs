//! The split sum's second term: the rough conductor's directional albedo, tabulated.
//!
//! Karis (2013) writes it for a Schlick Fresnel `F = F0 + (1 - F0) Fc`, `Fc = (1 - v·h)⁵`, as
//! `F0·A + B` with `A = ∫ (1 - Fc) f cos / F`, `B = ∫ Fc f cos / F`; with Fresnel 1 (Mitsuba's
//! `material = "none"`) the albedo is `E(μ, α) = A + B = ∫ f(v, l) cosθl dl`, `μ = n·v`, which is
//! what multiplies the prefiltered environment at render time. It is below 1 where the
//! single-scattering microfacet model loses energy to shadowing (rough, grazing).
//!
//! # The table (written once here)
//! [`DfgTable::new`] tabulates `A` and `B` on `n_mu × n_alpha` nodes at `μ_i = (i + ½)/n_mu`,
//! `α_j = (j + ½)/n_alpha`, each by the `samples`-point Hammersley set through the BSDF's own
//! sampling (GGX: visible normals, whose weight is `G1(l)`; Beckmann: `D cosθ`) — the same
//! sampler and BSDF as the exact render. [`DfgTable::albedo`] reads it bilinearly, clamped to
//! the outer nodes. [`albedo_curve`] is one roughness's `E(μ)` alone (what a render of one
//! material needs), [`albedo`] one value.

use crate::error::{invalid, Result};
use crate::math::microfacet::{Distribution, Microfacet};
use crate::math::rng::hammersley;
use glam::DVec3;
use rayon::prelude::*;

/// `(A, B)` at `μ = n·v` for `mf`, by `samples` Hammersley points.
pub fn scale_bias(mf: &Microfacet, mu: f64, samples: usize) -> (f64, f64) {
    let mu = mu.clamp(1e-6, 1.0);
    let wi = DVec3::new((1.0 - mu * mu).max(0.0).sqrt(), 0.0, mu);
    let (mut a, mut b) = (0.0, 0.0);
    for k in 0..samples {
        if let Some((wo, p)) = mf.sample(wi, hammersley(k, samples)) {
            let w = mf.eval(wi, wo) / p;
            let h = (wi + wo).normalize();
            let fc = (1.0 - wi.dot(h).clamp(0.0, 1.0)).powi(5);
            a += (1.0 - fc) * w;
            b += fc * w;
        }
    }
    (a / samples as f64, b / samples as f64)
}

/// The directional albedo `E(μ) = A + B` of `mf`.
pub fn albedo(mf: &Microfacet, mu: f64, samples: usize) -> f64 {
    let (a, b) = scale_bias(mf, mu, samples);
    a + b
}

/// One roughness's albedo curve: `E` at `μ_i = i/(n - 1)` (the first node evaluated at
/// `μ = 10⁻³`: at exactly grazing view the albedo has no value), and its linear lookup.
#[derive(Clone, Debug)]
pub struct AlbedoCurve {
    pub values: Vec<f64>,
}

/// Nodes and samples of [`albedo_curve`]: 64 nodes in μ, 4096 samples each (measured: the
/// curve's linear interpolation is within 2e-4 of a direct 65536-sample value everywhere).
pub const CURVE_NODES: usize = 64;
pub const CURVE_SAMPLES: usize = 4096;

/// `E(μ)` of `mf` on [`CURVE_NODES`] nodes.
pub fn albedo_curve(mf: &Microfacet) -> AlbedoCurve {
    let values = (0..CURVE_NODES)
        .into_par_iter()
        .map(|i| {
            albedo(
                mf,
                (i as f64 / (CURVE_NODES - 1) as f64).max(1e-3),
                CURVE_SAMPLES,
            )
        })
        .collect();
    AlbedoCurve { values }
}

impl AlbedoCurve {
    /// The curve of 1s: the scale of a map whose texels already hold the albedo (the ball
    /// form, [`crate::envmap::prefilter::ball`]), so that a render multiplies by exactly 1.
    pub fn unit() -> AlbedoCurve {
        AlbedoCurve {
            values: vec![1.0; CURVE_NODES],
        }
    }

    /// `E(μ)` by linear interpolation between nodes (clamped at the ends).
    #[inline]
    pub fn at(&self, mu: f64) -> f64 {
        let n = self.values.len();
        let x = (mu * (n - 1) as f64).clamp(0.0, (n - 1) as f64);
        let i = (x.floor() as usize).min(n - 2);
        let t = x - i as f64;
        self.values[i] * (1.0 - t) + self.values[i + 1] * t
    }
}

/// The 2D table of `(A, B)` over `(μ, α)`.
#[derive(Clone, Debug)]
pub struct DfgTable {
    pub dist: Distribution,
    pub n_mu: usize,
    pub n_alpha: usize,
    /// Row-major over α (rows) then μ (columns): `(A, B)`.
    pub data: Vec<[f64; 2]>,
}

impl DfgTable {
    /// The table (module docs); `n_mu`, `n_alpha` in 2..=1024, `samples` in 1..=2^20.
    pub fn new(dist: Distribution, n_mu: usize, n_alpha: usize, samples: usize) -> Result<Self> {
        if !(2..=1024).contains(&n_mu) || !(2..=1024).contains(&n_alpha) {
            return Err(invalid!(
                "a DFG table is 2..=1024 nodes per axis, got {n_mu}x{n_alpha}"
            ));
        }
        if !(1..=1 << 20).contains(&samples) {
            return Err(invalid!("DFG samples must be in 1..=2^20, got {samples}"));
        }
        let data = (0..n_alpha * n_mu)
            .into_par_iter()
            .map(|k| {
                let (j, i) = (k / n_mu, k % n_mu);
                let mf = Microfacet {
                    dist,
                    alpha: (j as f64 + 0.5) / n_alpha as f64,
                };
                let (a, b) = scale_bias(&mf, (i as f64 + 0.5) / n_mu as f64, samples);
                [a, b]
            })
            .collect();
        Ok(DfgTable {
            dist,
            n_mu,
            n_alpha,
            data,
        })
    }

    /// `A + B` at `(μ, α)`, bilinear between nodes, clamped to the outer ones.
    pub fn albedo(&self, mu: f64, alpha: f64) -> f64 {
        let (i, tx) = Self::axis(mu, self.n_mu);
        let (j, ty) = Self::axis(alpha, self.n_alpha);
        let at = |jj: usize, ii: usize| {
            let v = self.data[jj * self.n_mu + ii];
            v[0] + v[1]
        };
        let top = at(j, i) * (1.0 - tx) + at(j, i + 1) * tx;
        let bottom = at(j + 1, i) * (1.0 - tx) + at(j + 1, i + 1) * tx;
        top * (1.0 - ty) + bottom * ty
    }

    /// The node below `v` on an axis of `n` nodes at `(i + ½)/n`, and the weight of the next.
    fn axis(v: f64, n: usize) -> (usize, f64) {
        let x = (v * n as f64 - 0.5).clamp(0.0, (n - 1) as f64);
        let i = (x.floor() as usize).min(n - 2);
        (i, x - i as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    /// E(μ) by brute-force quadrature of `f cos` over the hemisphere of `wo`, independent of
    /// the sampler.
    fn quadrature(mf: &Microfacet, mu: f64) -> f64 {
        let wi = DVec3::new((1.0 - mu * mu).sqrt(), 0.0, mu);
        let n = 1500;
        let mut s = 0.0;
        for a in 0..n {
            let c = (a as f64 + 0.5) / n as f64;
            let st = (1.0 - c * c).sqrt();
            for b in 0..n {
                let phi = TAU * (b as f64 + 0.5) / n as f64;
                s += mf.eval(wi, DVec3::new(st * phi.cos(), st * phi.sin(), c));
            }
        }
        s * TAU / (n * n) as f64
    }

    #[test]
    fn the_albedo_agrees_with_quadrature_and_shrinks_with_roughness() {
        for dist in [Distribution::Ggx, Distribution::Beckmann] {
            let mut last = 2.0;
            for alpha in [0.2, 0.5, 1.0] {
                let mf = Microfacet { dist, alpha };
                for mu in [0.15, 0.5, 0.95] {
                    let e = albedo(&mf, mu, 1 << 14);
                    let q = quadrature(&mf, mu);
                    // 4e-3: both integrals of a smooth lobe (1500² cells, 16384 points).
                    assert!(
                        (e - q).abs() < 4e-3,
                        "{dist:?} α {alpha} μ {mu}: {e} vs {q}"
                    );
                    assert!(e <= 1.0 + 1e-9);
                }
                let e = albedo(&mf, 0.5, 4096);
                assert!(e < last, "the loss grows with roughness");
                last = e;
            }
        }
    }

    #[test]
    fn the_table_and_the_curve_interpolate_the_albedo() {
        let t = DfgTable::new(Distribution::Ggx, 32, 32, 1024).unwrap();
        let mf = Microfacet {
            dist: Distribution::Ggx,
            alpha: 0.3,
        };
        let c = albedo_curve(&mf);
        for mu in [0.1, 0.37, 0.8, 1.0] {
            let direct = albedo(&mf, mu, 1 << 16);
            // 5e-3: a 32x32 table's bilinear error on E's curvature; 2e-4 for the 64-node curve.
            assert!((t.albedo(mu, 0.3) - direct).abs() < 5e-3, "table μ {mu}");
            assert!(
                (c.at(mu) - direct).abs() < 2e-4,
                "curve μ {mu}: {} vs {direct}",
                c.at(mu)
            );
        }
        assert!(DfgTable::new(Distribution::Ggx, 1, 32, 16).is_err());
    }
}
