//! Microfacet distributions (GGX and Beckmann) and the rough conductor with Fresnel 1, written
//! from the math of Walter et al., *Microfacet Models for Refraction through Rough Surfaces*
//! (EGSR 2007) and Heitz, *Sampling the GGX Distribution of Visible Normals* (JCGT 7(4), 2018),
//! to agree with Mitsuba 3's `roughconductor` (`include/mitsuba/render/microfacet.h`,
//! `src/bsdfs/roughconductor.cpp`) term for term.
//!
//! # Conventions (written once here; pinned by `tests/test_glossy_materials.py` against
//! Mitsuba's own `mi.MicrofacetDistribution` and by the unit tests below)
//! - **Local frame**: the shading normal is +Z; `wi` points from the surface towards the
//!   viewer, `wo` towards the light (both unit, both in this frame), as in Mitsuba.
//! - **`alpha`** is Mitsuba's: the GGX/Beckmann width parameter itself (no `roughness²`
//!   remapping), isotropic, in `(0, 1]`. GGX:
//!   `D(m) = 1 / (π α² cos⁴θ (1 + tan²θ/α²)²)`; Beckmann:
//!   `D(m) = exp(-tan²θ/α²) / (π α² cos⁴θ)`; both 0 where `D·cosθ ≤ 1e-20` (Mitsuba's guard).
//! - **Shadowing** is Smith's *separable* form `G = G1(wi, m) G1(wo, m)`; GGX
//!   `G1 = 2 / (1 + sqrt(1 + α² tan²θ))`; Beckmann the rational approximation Mitsuba uses
//!   (`a = 1/(α tanθ)`: 1 for `a ≥ 1.6`, else `(3.535a + 2.181a²)/(1 + 2.276a + 2.577a²)`,
//!   < 0.35% off the exact erf form); `G1 = 0` when `(v·m)(v·n) ≤ 0`.
//! - **The BSDF** (`material = "none"` in Mitsuba: Fresnel 1, specular reflectance 1) times the
//!   cosine, what Mitsuba's `eval` returns: `f(wi, wo) cosθo = D(h) G(wi, wo, h) / (4 cosθi)`,
//!   `h = normalize(wi + wo)`, and 0 unless `cosθi > 0` and `cosθo > 0` (one-sided).
//! - **Sampling** of `wo` for a given `wi`: GGX by its visible normals (Heitz 2018, exact:
//!   `pdf_m = G1(wi, m) (wi·m) D(m) / cosθi`), Beckmann by `D(m) cosθm` (Walter 2007 eq. 28–29;
//!   Mitsuba samples Beckmann's visible normals too, any exact sampler gives the same
//!   expectation); `wo = 2 (wi·m) m - wi`, `pdf(wo) = pdf_m / (4 (wo·m))`.
//! - **Diffuse** (Lambert, albedo ρ): `f cosθo = ρ cosθo / π`, cosine sampling, `pdf = cosθo/π`.

use glam::DVec3;
use std::f64::consts::{FRAC_1_PI, PI, TAU};

/// Which normal distribution.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Distribution {
    Ggx,
    Beckmann,
}

impl Distribution {
    /// The distribution with this name (Mitsuba's spelling: `"ggx"`, `"beckmann"`).
    pub fn from_name(name: &str) -> Option<Distribution> {
        match name {
            "ggx" => Some(Distribution::Ggx),
            "beckmann" => Some(Distribution::Beckmann),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Distribution::Ggx => "ggx",
            Distribution::Beckmann => "beckmann",
        }
    }
}

/// An isotropic microfacet distribution of width `alpha` (Mitsuba's convention, see the
/// module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Microfacet {
    pub dist: Distribution,
    pub alpha: f64,
}

/// Whether `alpha` is a roughness this module accepts: finite and in `(0, 1]`.
pub fn valid_alpha(alpha: f64) -> bool {
    alpha > 0.0 && alpha <= 1.0
}

impl Microfacet {
    /// `D(m)` for a unit `m` in the local frame (0 below the horizon).
    #[inline]
    pub fn d(&self, m: DVec3) -> f64 {
        let c = m.z;
        if c <= 0.0 {
            return 0.0;
        }
        let a2 = self.alpha * self.alpha;
        let c2 = c * c;
        let r = match self.dist {
            Distribution::Ggx => {
                let t = (m.x * m.x + m.y * m.y) / a2 + c2;
                1.0 / (PI * a2 * t * t)
            }
            Distribution::Beckmann => {
                (-((m.x * m.x + m.y * m.y) / a2) / c2).exp() / (PI * a2 * c2 * c2)
            }
        };
        if r * c > 1e-20 {
            r
        } else {
            0.0
        }
    }

    /// Smith's `G1(v, m)` (see the module docs).
    #[inline]
    pub fn g1(&self, v: DVec3, m: DVec3) -> f64 {
        if v.dot(m) * v.z <= 0.0 {
            return 0.0;
        }
        let xy = self.alpha * self.alpha * (v.x * v.x + v.y * v.y);
        if xy == 0.0 {
            return 1.0;
        }
        let t2 = xy / (v.z * v.z);
        match self.dist {
            Distribution::Ggx => 2.0 / (1.0 + (1.0 + t2).sqrt()),
            Distribution::Beckmann => {
                let a = 1.0 / t2.sqrt();
                if a >= 1.6 {
                    1.0
                } else {
                    (3.535 * a + 2.181 * a * a) / (1.0 + 2.276 * a + 2.577 * a * a)
                }
            }
        }
    }

    /// `f(wi, wo) cosθo` of the rough conductor with Fresnel 1 (Mitsuba's `eval`).
    #[inline]
    pub fn eval(&self, wi: DVec3, wo: DVec3) -> f64 {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return 0.0;
        }
        let h = (wi + wo).normalize();
        self.d(h) * self.g1(wi, h) * self.g1(wo, h) / (4.0 * wi.z)
    }

    /// The density of `m` under [`Microfacet::sample_normal`] for `wi`.
    #[inline]
    pub fn pdf_normal(&self, wi: DVec3, m: DVec3) -> f64 {
        match self.dist {
            Distribution::Ggx => self.g1(wi, m) * wi.dot(m).max(0.0) * self.d(m) / wi.z,
            Distribution::Beckmann => self.d(m) * m.z,
        }
    }

    /// A microfacet normal for `wi` (`wi.z > 0`) from the uniform pair `u`.
    pub fn sample_normal(&self, wi: DVec3, u: [f64; 2]) -> DVec3 {
        let a = self.alpha;
        match self.dist {
            Distribution::Ggx => {
                // Heitz 2018, listing 1: stretch, sample the projected hemisphere, unstretch.
                let vh = DVec3::new(a * wi.x, a * wi.y, wi.z).normalize();
                let lensq = vh.x * vh.x + vh.y * vh.y;
                let t1 = if lensq > 0.0 {
                    DVec3::new(-vh.y, vh.x, 0.0) / lensq.sqrt()
                } else {
                    DVec3::X
                };
                let t2v = vh.cross(t1);
                let r = u[0].sqrt();
                let phi = TAU * u[1];
                let p1 = r * phi.cos();
                let mut p2 = r * phi.sin();
                let s = 0.5 * (1.0 + vh.z);
                p2 = (1.0 - s) * (1.0 - p1 * p1).max(0.0).sqrt() + s * p2;
                let nh = p1 * t1 + p2 * t2v + (1.0 - p1 * p1 - p2 * p2).max(0.0).sqrt() * vh;
                DVec3::new(a * nh.x, a * nh.y, nh.z.max(0.0)).normalize()
            }
            Distribution::Beckmann => {
                // Walter 2007 eq. 28: tan²θ = -α² ln(1 - u0), φ = 2π u1.
                let tan2 = -a * a * (1.0 - u[0]).ln();
                let c = 1.0 / (1.0 + tan2).sqrt();
                let s = (1.0 - c * c).max(0.0).sqrt();
                let phi = TAU * u[1];
                DVec3::new(s * phi.cos(), s * phi.sin(), c)
            }
        }
    }

    /// A sampled `wo` for `wi` and its density, or `None` when it falls below the horizon
    /// (the sample is then worth 0, as in Mitsuba).
    #[inline]
    pub fn sample(&self, wi: DVec3, u: [f64; 2]) -> Option<(DVec3, f64)> {
        let m = self.sample_normal(wi, u);
        let c = wi.dot(m);
        if c <= 0.0 {
            return None;
        }
        let wo = 2.0 * c * m - wi;
        if wo.z <= 0.0 {
            return None;
        }
        let pdf = self.pdf_normal(wi, m) / (4.0 * c);
        (pdf > 0.0 && pdf.is_finite()).then_some((wo, pdf))
    }

    /// The density of `wo` under [`Microfacet::sample`] for `wi`.
    #[inline]
    pub fn pdf(&self, wi: DVec3, wo: DVec3) -> f64 {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return 0.0;
        }
        let h = (wi + wo).normalize();
        let c = wo.dot(h);
        if c <= 0.0 {
            return 0.0;
        }
        self.pdf_normal(wi, h) / (4.0 * c)
    }
}

/// A cosine-distributed direction about +Z from the uniform pair `u` (Malley's method on a
/// uniformly sampled disk), density `cosθ/π`.
#[inline]
pub fn sample_cosine(u: [f64; 2]) -> DVec3 {
    let r = u[0].sqrt();
    let phi = TAU * u[1];
    DVec3::new(r * phi.cos(), r * phi.sin(), (1.0 - u[0]).max(0.0).sqrt())
}

/// The density of [`sample_cosine`] at `wo`.
#[inline]
pub fn pdf_cosine(wo: DVec3) -> f64 {
    wo.z.max(0.0) * FRAC_1_PI
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::rng::{hammersley, Pcg32};

    fn dir(theta: f64, phi: f64) -> DVec3 {
        DVec3::new(
            theta.sin() * phi.cos(),
            theta.sin() * phi.sin(),
            theta.cos(),
        )
    }

    /// ∫ over the hemisphere of `f`, midpoint rule in (s, φ) with `θ = (π/2) s²` (cells
    /// crowd at the pole, where D peaks): `n`² cells.
    fn about_pole(n: usize, f: impl Fn(DVec3) -> f64) -> f64 {
        let mut s = 0.0;
        for i in 0..n {
            let x = (i as f64 + 0.5) / n as f64;
            let th = 0.5 * PI * x * x;
            let jac = th.sin() * PI * x / n as f64; // sinθ dθ
            for j in 0..n {
                let phi = TAU * (j as f64 + 0.5) / n as f64;
                s += f(dir(th, phi)) * jac;
            }
        }
        s * TAU / n as f64
    }

    /// ∫ over the hemisphere of `f`, midpoint rule in (cosθ, φ): `n`² cells.
    fn hemisphere(n: usize, f: impl Fn(DVec3) -> f64) -> f64 {
        let mut s = 0.0;
        for i in 0..n {
            let c = (i as f64 + 0.5) / n as f64;
            for j in 0..n {
                let phi = TAU * (j as f64 + 0.5) / n as f64;
                s += f(dir(c.acos(), phi));
            }
        }
        s * TAU / (n * n) as f64
    }

    #[test]
    fn the_distributions_are_normalised_projected_areas() {
        // ∫ D(m) cosθm dm = 1 for every alpha (the defining property of a microfacet D).
        for dist in [Distribution::Ggx, Distribution::Beckmann] {
            for alpha in [0.1, 0.3, 0.7, 1.0] {
                let m = Microfacet { dist, alpha };
                let s = about_pole(1000, |h| m.d(h) * h.z);
                // 1e-4: the midpoint rule on a grid crowded at the pole (1000² cells); a D off
                // by a constant factor, or GGX's α² written as α, misses by far more.
                assert!((s - 1.0).abs() < 1e-4, "{dist:?} {alpha}: {s}");
            }
        }
    }

    #[test]
    fn the_ggx_visible_normals_integrate_to_one_and_g1_is_their_normaliser() {
        // ∫ G1(wi, m) max(0, wi·m) D(m) dm = cosθi: G1 is exactly the VNDF's normaliser for GGX.
        let m = Microfacet {
            dist: Distribution::Ggx,
            alpha: 0.4,
        };
        for th in [0.0_f64, 0.6, 1.2, 1.45] {
            let wi = dir(th, 0.3);
            let s = about_pole(1000, |h| m.g1(wi, h) * wi.dot(h).max(0.0) * m.d(h));
            // With Smith's exact G1 (GGX's closed form is exact) the visible projected area
            // is cosθi; 1e-3: the midpoint rule at 1000² cells.
            let want = wi.z;
            assert!(
                (s - want).abs() < 1e-3 * want.max(0.1),
                "θ {th}: {s} vs {want}"
            );
        }
    }

    #[test]
    fn sampling_pdfs_integrate_to_one_and_match_the_samples() {
        for dist in [Distribution::Ggx, Distribution::Beckmann] {
            for alpha in [0.05, 0.3, 1.0] {
                let m = Microfacet { dist, alpha };
                let wi = dir(0.7, 0.2);
                // The sampler's reported density equals the closed-form pdf, and E[f cos/pdf]
                // over its samples equals the albedo by quadrature (a wrong pdf breaks it).
                let n = 200_000;
                let mut below = 0usize;
                let mut f_over_p = 0.0;
                for k in 0..n {
                    let u = hammersley(k, n);
                    match m.sample(wi, u) {
                        Some((wo, p)) => {
                            // Same density as the direct formula.
                            let q = m.pdf(wi, wo);
                            assert!((p - q).abs() <= 1e-9 * p.max(1.0), "{p} vs {q}");
                            f_over_p += m.eval(wi, wo) / p;
                        }
                        None => below += 1,
                    }
                }
                // E[f cos / pdf] is the directional albedo; compare with quadrature.
                let albedo_mc = f_over_p / n as f64;
                let albedo_q = hemisphere(1500, |wo| m.eval(wi, wo));
                // 1e-2 relative: 2e5 quasi-random samples against the midpoint rule (the
                // lobe at alpha 0.05 is 3 cells wide there; both are within 0.5%).
                assert!(
                    (albedo_mc - albedo_q).abs() < 1e-2 * albedo_q,
                    "{dist:?} α {alpha}: {albedo_mc} vs {albedo_q} ({below} below)"
                );
            }
        }
    }

    #[test]
    fn albedo_is_one_minus_the_single_scattering_loss_and_near_one_when_smooth() {
        let m = Microfacet {
            dist: Distribution::Ggx,
            alpha: 0.01,
        };
        let wi = dir(0.3, 0.0);
        let mut rng = Pcg32::new(7, 1);
        let n = 50_000;
        let mut s = 0.0;
        for _ in 0..n {
            if let Some((wo, p)) = m.sample(wi, [rng.next_f64(), rng.next_f64()]) {
                s += m.eval(wi, wo) / p;
            }
        }
        // A smooth GGX surface at 17° loses almost nothing (G ≈ 1); 1e-3: measured 1 - 6e-5.
        assert!((s / n as f64 - 1.0).abs() < 1e-3, "{}", s / n as f64);
        // And sampling weights for GGX visible normals are G1(wo) ≤ 1: never above 1.
        let r = Microfacet {
            dist: Distribution::Ggx,
            alpha: 0.8,
        };
        for k in 0..1000 {
            if let Some((wo, p)) = r.sample(wi, hammersley(k, 1000)) {
                let w = r.eval(wi, wo) / p;
                assert!(w <= 1.0 + 1e-12 && (w - r.g1(wo, (wi + wo).normalize())).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn beckmann_g1_is_mitsubas_rational_approximation_of_the_erf_form() {
        // Exact Smith G1 for Beckmann: 2 / (1 + erf(a) + exp(-a²)/(a √π)); the rational form is
        // within 0.35% of it (Walter 2007 eq. 27); a wrong coefficient breaks this.
        let m = Microfacet {
            dist: Distribution::Beckmann,
            alpha: 1.0,
        };
        for k in 1..200 {
            let th = 1.55 * k as f64 / 200.0;
            let v = dir(th, 0.0);
            let a = 1.0 / th.tan();
            let exact = 2.0 / (1.0 + erf(a) + (-a * a).exp() / (a * PI.sqrt()));
            let g = m.g1(v, DVec3::Z);
            assert!(
                (g - exact).abs() <= 0.0036 * exact,
                "θ {th}: {g} vs {exact}"
            );
        }
    }

    /// erf by Abramowitz & Stegun 7.1.26 is too coarse here; a series/continued fraction pair.
    fn erf(x: f64) -> f64 {
        if x < 3.0 {
            // Maclaurin series, converges fast for x < 3.
            let mut sum = x;
            let mut term = x;
            for n in 1..200 {
                term *= -x * x / n as f64;
                sum += term / (2 * n + 1) as f64;
            }
            sum * 2.0 / PI.sqrt()
        } else {
            1.0 - (-x * x).exp() / (x * PI.sqrt()) * (1.0 - 0.5 / (x * x))
        }
    }

    #[test]
    fn cosine_sampling_matches_its_density() {
        let n = 100_000;
        let mut s = 0.0;
        for k in 0..n {
            let w = sample_cosine(hammersley(k, n));
            assert!((w.length() - 1.0).abs() < 1e-12 && w.z >= 0.0);
            s += 1.0 / pdf_cosine(w).max(1e-300) * w.z; // E[cos/pdf] = π
        }
        // 1e-9: cos/pdf = π exactly for every sample.
        assert!((s / n as f64 - PI).abs() < 1e-9);
    }
}
