//! Prefiltered environment maps for rough and diffuse materials: the lobe integrated over the
//! sphere of directions ahead of time, so that a render looks it up once per pixel, as
//! real-time engines and matcaps do.
//!
//! # Direction-space prefiltering (the split sum, written once here)
//! Karis, *Real Shading in Unreal Engine 4* (SIGGRAPH 2013 course), splits the rough
//! conductor's integral `∫ L f cos` into a product of two terms. The first is the environment
//! filtered by the lobe *under the assumption that the normal, the view and the reflection
//! coincide* (`N = V = R`), so that it depends on the lookup direction `R` alone:
//!
//! `PF(R) = Σ_k L(l_k) G1(l_k, m_k) / Σ_k G1(l_k, m_k)`,
//!
//! with microfacet normals `m_k` drawn from `D(m) cosθm` about `R` and `l_k = 2(R·m_k) m_k - R`
//! (samples with `R·l_k ≤ 0` dropped): the lobe about `R` with its exact weight at `N = V`
//! (`f cosθl / pdf ∝ G1(l)` there), so that `PF · E` *is* the integral where the assumption
//! holds (Karis weights by `R·l` instead, a heuristic: measured against the exact render at a
//! GGX sphere's centre it errs by 19% at α = 0.3 in the studio, this by 6%, at its noise).
//! The second term, the lobe's directional albedo `E(n·v, α)` (the *DFG table*,
//! [`dfg`]; with Fresnel 1 it is `A + B` of Karis's scale and bias), multiplies `PF` at render
//! time. For a diffuse object the lobe is the cosine about the normal
//! (`Lobe::Cosine`): `PF(N) = (1/π) ∫ L(l) max(0, N·l) dl`, the irradiance over π, looked up
//! with the normal, times the albedo; exact, no split sum.
//!
//! Every weighted mean here is normalised by its own weights, so a constant environment gives
//! back its constant for every lobe and roughness (the white furnace,
//! `tests/test_prefilter.py`).
//!
//! # Evaluation: filtered importance sampling
//! `M` samples per direction ([`Prefilter::new`]) from the `M`-point Hammersley set
//! ([`crate::math::rng::hammersley`]), the same points about every direction (a smooth map,
//! not noise), each reading the source ([`source`]) at the mip level of its density (Colbert &
//! Křivánek 2007). A map is the prefilter evaluated at its texels' directions by the shared
//! resampling ([`crate::envmap::convert::resample::build`]), so every parametrization gets
//! one ([`prefilter_map`]).
//!
//! The rest: [`ball`] (a sphere map's texels with the true lobe of their own normal and
//! view, no split sum), [`chain`] (a chain of levels by roughness, and the rule for the roughness in
//! between), [`dfg`], [`sh9`] (nine spherical-harmonic coefficients instead of a map,
//! Ramamoorthi & Hanrahan 2001), [`texel_blur`] (the naive blur of the sphere-map image in
//! texel space, for comparison).

pub mod ball;
pub mod chain;
pub mod dfg;
pub mod lanes;
pub mod sh9;
pub mod source;
pub mod texel_blur;

use crate::envmap::convert::resample::{build, build_batched, fused_kernels, Plan};
use crate::envmap::param::Kind;
use crate::envmap::EnvMap;
use crate::error::{invalid, Result};
use crate::math::microfacet::{pdf_cosine, sample_cosine, Microfacet};
use crate::math::onb::Onb;
use crate::math::rng::hammersley;
use glam::DVec3;
pub use source::Source;

/// The kernel about the lookup direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Lobe {
    /// A rough conductor's lobe under `N = V = R` (Karis's cosine weighting).
    Specular(Microfacet),
    /// The clamped cosine about the normal (irradiance / π).
    Cosine,
}

/// Samples per direction of the maps, unless the caller says otherwise: 64 (Colbert &
/// Křivánek use 20-40). Against the exact render at a GGX sphere's centre, 64 errs by 2.9%
/// (α 0.05) to 9.7% (α 0.3, studio), 1024 by 2.1% to 7.0% (`LEVEL_BIAS`'s measurement).
pub const DEFAULT_SAMPLES: usize = 64;

/// One sample of a lobe in its local frame (axis +Z): direction, weight, density.
#[derive(Clone, Copy, Debug)]
pub struct LobeSample {
    pub dir: DVec3,
    pub weight: f64,
    pub pdf: f64,
}

impl Lobe {
    /// The `m`-point sample set of the lobe about +Z (samples of zero weight dropped).
    pub fn samples(&self, m: usize) -> Vec<LobeSample> {
        (0..m)
            .filter_map(|k| {
                let u = hammersley(k, m);
                match self {
                    Lobe::Specular(mf) => {
                        // With wi = +Z the visible-normal density is D(m) cosθm for either
                        // distribution (G1(+Z, m) = 1), so l's density is D(m)/4.
                        let h = mf.sample_normal(DVec3::Z, u);
                        let l = 2.0 * h.z * h - DVec3::Z;
                        (l.z > 0.0).then(|| LobeSample {
                            dir: l,
                            weight: mf.g1(l, h),
                            pdf: mf.d(h) / 4.0,
                        })
                    }
                    Lobe::Cosine => {
                        let l = sample_cosine(u);
                        let p = pdf_cosine(l);
                        (p > 0.0).then_some(LobeSample {
                            dir: l,
                            weight: 1.0,
                            pdf: p,
                        })
                    }
                }
            })
            .collect()
    }

    /// The weighted mean of `f(cosθ)` over the lobe (θ from its axis), from a dense sample
    /// set: the lobe's statistics that the SH9 band factors and the texel blur's width use.
    pub fn mean_of(&self, f: impl Fn(f64) -> f64) -> f64 {
        let s = self.samples(1 << 16);
        let w: f64 = s.iter().map(|x| x.weight).sum();
        s.iter().map(|x| x.weight * f(x.dir.z)).sum::<f64>() / w
    }
}

/// The prefilters' sample count per direction: 1..=65536.
pub(crate) fn check_samples(m: usize) -> Result<()> {
    if !(1..=1 << 16).contains(&m) {
        return Err(invalid!("prefilter samples must be in 1..=65536, got {m}"));
    }
    Ok(())
}

/// A lobe's prefilter of one source: the sample set, each with its mip level.
#[derive(Clone, Debug)]
pub struct Prefilter<'a> {
    source: &'a Source,
    samples: Vec<(DVec3, f64, f64)>,
    /// For an RGB source, the same samples for many directions at once ([`lanes`]).
    lanes: Option<lanes::Lanes<'a>>,
}

impl<'a> Prefilter<'a> {
    /// The prefilter of `lobe` with `m` samples per direction reading `source`.
    pub fn new(source: &'a Source, lobe: Lobe, m: usize) -> Result<Self> {
        check_samples(m)?;
        let samples: Vec<(DVec3, f64, f64)> = lobe
            .samples(m)
            .into_iter()
            .map(|s| (s.dir, s.weight, source.level(s.pdf, m)))
            .collect();
        if samples.is_empty() {
            return Err(invalid!("the lobe has no sample of positive weight"));
        }
        let lanes = (source.channels() == 3).then(|| lanes::Lanes::new(source, &samples));
        Ok(Prefilter {
            source,
            samples,
            lanes,
        })
    }

    pub fn channels(&self) -> usize {
        self.source.channels()
    }

    /// The prefiltered value about unit direction `r` (world frame) into `out`.
    pub fn value(&self, r: DVec3, out: &mut [f32]) {
        let ch = self.source.channels();
        let mut acc = [0.0_f64; 4];
        let mut px = [0.0_f32; 4];
        let frame = Onb::new(r);
        let mut total = 0.0;
        for &(l, w, lod) in &self.samples {
            self.source
                .add(frame.to_world(l), lod, w, &mut acc[..ch], &mut px[..ch]);
            total += w;
        }
        for (o, a) in out.iter_mut().zip(&acc[..ch]) {
            *o = (a / total) as f32;
        }
    }
}

/// The map `plan` describes (any kind; `plan.view` rotates its frame into the source's, eye
/// → world for a sphere map) of the prefilter `pf`, through the shared resampling.
pub fn prefilter_map(pf: &Prefilter<'_>, plan: &Plan) -> Result<EnvMap> {
    let ch = pf.channels();
    if ch > 4 {
        return Err(invalid!("prefiltered maps take 1 to 4 channels, got {ch}"));
    }
    // The shared resampling fills every texel with no in-domain point from the nearest
    // in-domain direction; for a sphere map that is the rim's, -Z for all of them: one value,
    // evaluated once here rather than once per texel (a fifth of a sphere map's texels).
    let back = (plan.kind == Kind::SphereGl).then(|| {
        let d = (plan.view * -DVec3::Z).normalize();
        let mut v = [0.0_f32; 4];
        pf.value(d, &mut v[..ch]);
        (d, v)
    });
    let is_back = |d: DVec3| matches!(back, Some((b, _)) if (d - b).length_squared() < 1e-24);
    if let Some(lanes) = pf.lanes().filter(|_| fused_kernels()) {
        // The same values, many directions at once (lanes.rs; build_batched is build);
        // SPHEREMAP_GENERIC_KERNELS=1 takes the one-direction path below instead.
        return build_batched(plan, ch, |dirs, out, ok| {
            // The directions left to evaluate (after the refused and the back ones) and where
            // their values go.
            let (mut at, mut todo) = (Vec::with_capacity(dirs.len()), Vec::new());
            for (k, &d) in dirs.iter().enumerate() {
                let d = d.try_normalize();
                ok[k] = d.is_some();
                match (d, back) {
                    (None, _) => {}
                    (Some(d), Some((_, v))) if is_back(d) => {
                        out[k * ch..(k + 1) * ch].copy_from_slice(&v[..ch]);
                    }
                    (Some(d), _) => {
                        at.push(k);
                        todo.push(d);
                    }
                }
            }
            let mut vals = vec![0.0_f32; todo.len() * ch];
            lanes.values(&todo, &mut vals);
            for (&k, v) in at.iter().zip(vals.chunks_exact(ch)) {
                out[k * ch..(k + 1) * ch].copy_from_slice(v);
            }
        });
    }
    build(plan, ch, |d, out| {
        let Some(d) = d.try_normalize() else {
            return false;
        };
        match back {
            Some((_, v)) if is_back(d) => out.copy_from_slice(&v[..ch]),
            _ => pf.value(d, out),
        }
        true
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envmap::convert::resample::Recon;
    use crate::image::ImageView;
    use crate::math::microfacet::Distribution;
    use glam::DMat3;

    #[test]
    fn a_white_furnace_gives_one_for_every_lobe_and_kind() {
        let data = vec![1.0_f32; 64 * 32 * 3];
        let env = ImageView::new(64, 32, 3, &data).unwrap();
        let src = Source::with_size(&env, 32).unwrap();
        let lobes = [
            Lobe::Cosine,
            Lobe::Specular(Microfacet {
                dist: Distribution::Ggx,
                alpha: 0.05,
            }),
            Lobe::Specular(Microfacet {
                dist: Distribution::Beckmann,
                alpha: 1.0,
            }),
        ];
        for lobe in lobes {
            let pf = Prefilter::new(&src, lobe, 32).unwrap();
            for &kind in Kind::ALL {
                let plan = Plan {
                    kind,
                    size: 8,
                    samples: 1,
                    recon: Recon::Box,
                    view: DMat3::IDENTITY,
                };
                let m = prefilter_map(&pf, &plan).unwrap();
                for f in &m.faces {
                    // 1e-6: f32 storage of means of f32 ones.
                    assert!(
                        f.data.iter().all(|&v| (v - 1.0).abs() < 1e-6),
                        "{lobe:?} {kind:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_sphere_maps_fill_is_computed_once_and_is_what_the_resampling_would_give() {
        let data: Vec<f32> = (0..64 * 32 * 3).map(|k| (k % 97) as f32 * 0.1).collect();
        let env = ImageView::new(64, 32, 3, &data).unwrap();
        let src = Source::with_size(&env, 32).unwrap();
        let lobe = Lobe::Specular(Microfacet {
            dist: Distribution::Ggx,
            alpha: 0.3,
        });
        let pf = Prefilter::new(&src, lobe, 16).unwrap();
        assert!(pf.lanes().is_some(), "RGB: the batched evaluation");
        let view = glam::DMat3::from_rotation_y(0.7) * glam::DMat3::from_rotation_x(-0.3);
        // Every kind, one and four points a texel: the batched build (lanes.rs and
        // build_batched) gives the bits of build with value one direction at a time.
        for &kind in Kind::ALL {
            for samples in [1, 2] {
                let plan = Plan {
                    kind,
                    size: 24,
                    samples,
                    recon: Recon::Box,
                    view,
                };
                let fast = prefilter_map(&pf, &plan).unwrap();
                let plain = build(&plan, 3, |d, out| {
                    pf.value(d.normalize(), out);
                    true
                })
                .unwrap();
                for (a, b) in fast.faces.iter().zip(&plain.faces) {
                    let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&a.data), bits(&b.data), "{kind:?} k={samples}");
                }
            }
        }
    }

    #[test]
    fn lobe_statistics_match_closed_forms() {
        // The cosine lobe: E[cosθ] = 2/3, E[P2(cosθ)] = 1/4 (Ramamoorthi & Hanrahan's Â_l/π).
        let c = Lobe::Cosine;
        // 1e-4: a 65536-point Hammersley set integrates these polynomials to ~1e-5.
        assert!((c.mean_of(|x| x) - 2.0 / 3.0).abs() < 1e-4);
        assert!((c.mean_of(|x| 0.5 * (3.0 * x * x - 1.0)) - 0.25).abs() < 1e-4);
        // A narrow lobe is nearly a delta: E[cosθ] → 1. Beckmann: θl ≈ 2θm, E[tan²θm] = α², so
        // E[1 - cosθl] ≈ 2α² = 2e-4 at α = 0.01; GGX's tail is long (its mass beyond θm falls
        // like α²/tan²θm: measured 1 - 1.3e-3).
        let m = |dist, alpha| Lobe::Specular(Microfacet { dist, alpha }).mean_of(|x| x);
        assert!(m(Distribution::Beckmann, 0.01) > 1.0 - 3e-4);
        assert!(m(Distribution::Ggx, 0.01) > 1.0 - 2e-3);
        assert!(m(Distribution::Ggx, 0.05) > m(Distribution::Ggx, 0.2));
    }
}
