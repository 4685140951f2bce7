//! A chain of prefiltered maps by roughness, as real-time engines keep them (one texture, a
//! roughness per mip level), and the rule for a roughness between two levels.
//!
//! # The chain (written once here)
//! `L` levels; level `l` has perceptual roughness `r_l = l/(L-1)` (`α_l = r_l²`, Mitsuba's
//! alpha), so level 0 is the mirror (the plain resampled map) and level `L-1` is `α = 1`; its
//! nominal size is `max(n >> l, 8)` (a rougher lobe needs fewer texels: the lobe narrows as
//! fast as the texels do, Karis 2013). Levels 1.. are [`prefilter_map`] of the lobe at `α_l`,
//! one sample point per texel (the prefiltered function is smooth at its level's size); level
//! 0 is the mirror map with `samples`² box samples per texel.
//!
//! # An in-between roughness
//! `α` reads the fractional level `λ = (L-1)·sqrt(α)`: the two levels around it, each looked
//! up bilinearly, blended linearly in λ (a lerp of two lobes, not the lobe at α: its error is
//! measured in the tests against a map built at α itself).

use crate::envmap::convert::resample::{resample, Plan, Recon};
use crate::envmap::param::Kind;
use crate::envmap::prefilter::{prefilter_map, Lobe, Prefilter, Source};
use crate::envmap::{EnvMap, EnvView, Filter};
use crate::error::{invalid, Result};
use crate::image::ImageView;
use crate::math::microfacet::{Distribution, Microfacet};
use glam::{DMat3, DVec3};

/// The roughness of level `l` of `levels`.
pub fn level_alpha(l: usize, levels: usize) -> f64 {
    let r = l as f64 / (levels - 1) as f64;
    r * r
}

/// The nominal size of level `l` of a chain of size `n`.
pub fn level_size(l: usize, n: usize) -> usize {
    (n >> l).max(8)
}

/// The fractional level of roughness `alpha` in a chain of `levels`.
pub fn level_of(alpha: f64, levels: usize) -> f64 {
    (levels - 1) as f64 * alpha.clamp(0.0, 1.0).sqrt()
}

/// A built chain: each level's roughness and map.
#[derive(Clone, Debug)]
pub struct Chain {
    pub levels: Vec<(f64, EnvMap)>,
}

/// Builds the chain of `levels` (2..=16) of `dist` for `kind` at size `n` from the lat-long
/// `env`, `view` rotating the maps' frame into the environment's (eye → world for a sphere
/// map), `m` prefilter samples per direction, `samples`² box samples per texel of level 0.
pub fn build_chain(
    env: &ImageView<'_>,
    dist: Distribution,
    kind: Kind,
    n: usize,
    levels: usize,
    m: usize,
    samples: usize,
    view: DMat3,
) -> Result<Chain> {
    if !(2..=16).contains(&levels) {
        return Err(invalid!(
            "a roughness chain has 2..=16 levels, got {levels}"
        ));
    }
    // One source for every FIS level, at the panorama's full size (the levels span every
    // roughness; [`Source::for_lobe`] sizes a single lobe's).
    let source = Source::new(env)?;
    let src = EnvView::new(Kind::LatLongMitsuba, vec![*env])?;
    let mut out = Vec::with_capacity(levels);
    for l in 0..levels {
        let alpha = level_alpha(l, levels);
        let size = level_size(l, n);
        let map = if l == 0 {
            let plan = Plan {
                kind,
                size,
                samples,
                recon: Recon::Box,
                view,
            };
            resample(&src, Filter::Bilinear, &plan)?
        } else {
            let lobe = Lobe::Specular(Microfacet { dist, alpha });
            let pf = Prefilter::new(&source, lobe, m)?;
            let plan = Plan {
                kind,
                size,
                samples: 1,
                recon: Recon::Box,
                view,
            };
            prefilter_map(&pf, &plan)?
        };
        out.push((alpha, map));
    }
    Ok(Chain { levels: out })
}

impl Chain {
    /// Borrowed views of the levels, in order (what [`lookup`] reads).
    pub fn views(&self) -> Vec<EnvView<'_>> {
        self.levels.iter().map(|(_, m)| m.view()).collect()
    }

    /// The chain's value for roughness `alpha` in direction `d` ([`lookup`]).
    pub fn lookup(&self, d: DVec3, alpha: f64, out: &mut [f32]) -> bool {
        lookup(&self.views(), d, alpha, out)
    }
}

/// The value of the chain whose levels (level `l` at [`level_alpha`]`(l, levels.len())`) are
/// `levels` for roughness `alpha` in direction `d` (the maps' frame) by the rule of the module
/// docs, into `out` (the levels' channels); false for a zero or non-finite `d`.
pub fn lookup(levels: &[EnvView<'_>], d: DVec3, alpha: f64, out: &mut [f32]) -> bool {
    let lam = level_of(alpha, levels.len());
    let l0 = (lam.floor() as usize).min(levels.len() - 1);
    let t = lam - l0 as f64;
    if !levels[l0].lookup(d, Filter::Bilinear, out) {
        return false;
    }
    if t > 0.0 && l0 + 1 < levels.len() {
        let mut b = vec![0.0_f32; out.len()];
        levels[l0 + 1].lookup(d, Filter::Bilinear, &mut b);
        for (o, b) in out.iter_mut().zip(&b) {
            *o = ((1.0 - t) * f64::from(*o) + t * f64::from(*b)) as f32;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_sizes_and_the_in_between_rule() {
        assert_eq!(level_alpha(0, 6), 0.0);
        assert_eq!(level_alpha(5, 6), 1.0);
        assert!((level_alpha(1, 6) - 0.04).abs() < 1e-12);
        assert_eq!(level_size(0, 512), 512);
        assert_eq!(level_size(5, 512), 16);
        assert_eq!(level_size(7, 512), 8);
        assert!((level_of(0.04, 6) - 1.0).abs() < 1e-12);
        assert!((level_of(0.25, 6) - 2.5).abs() < 1e-12);
    }

    #[test]
    fn a_white_furnace_chain_is_one_at_every_roughness() {
        let data = vec![1.0_f32; 64 * 32 * 3];
        let env = ImageView::new(64, 32, 3, &data).unwrap();
        let c = build_chain(
            &env,
            Distribution::Ggx,
            Kind::SphereGl,
            32,
            4,
            16,
            2,
            DMat3::IDENTITY,
        )
        .unwrap();
        let mut out = [0.0_f32; 3];
        for alpha in [0.0, 0.03, 0.2, 0.7, 1.0] {
            assert!(c.lookup(DVec3::new(0.2, 0.3, -0.9).normalize(), alpha, &mut out));
            // 1e-6: f32 storage of normalised means and of the lerp.
            assert!(
                out.iter().all(|&v| (v - 1.0).abs() < 1e-6),
                "{alpha}: {out:?}"
            );
        }
    }
}
