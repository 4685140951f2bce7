//! The environment as the prefilters read it: an equal-area octahedral map
//! ([`crate::envmap::param::OctahedralEqualArea`], every texel `4π/n²` sr) and its mip pyramid
//! ([`crate::envmap::filter::mip`]: 2×2 box means, so level `l`'s texels are exactly
//! `4^l · 4π/n²` sr), looked up at a fractional level: the texture that *filtered importance
//! sampling* reads (Colbert & Křivánek, *GPU-Based Importance Sampling*, GPU Gems 3 ch. 20,
//! 2007).
//!
//! # The level of a sample (written once here)
//! A sample drawn with density `p` (per sr) out of `M` stands for the solid angle
//! `Ω_s = 1/(M p)`; it reads the level whose texels have that solid angle (Colbert and
//! Křivánek's eq. 20-2, `l = max(½ log2(Ω_s/Ω_p) + b, 0)`, `Ω_p` the level-0 texel),
//! trilinearly (bilinear in each of the two levels around `l`, blended). An equal-area source
//! is what makes `Ω_p` one number for the whole map. Their bias is `b = 1` (a blurrier read
//! hides the sample pattern); measured here against the exact render, `b = 0` is closer
//! ([`LEVEL_BIAS`]).
//!
//! The source's size: the power of two whose texels are closest to the panorama's equatorial
//! texels in solid angle (a 1024×512 panorama: 512), within 16..=2048, built with 2×2 box
//! samples per texel from the panorama's bilinear function.

use crate::envmap::convert::resample::{resample, Plan, Recon};
use crate::envmap::filter::mip::MipMap;
use crate::envmap::param::Kind;
use crate::envmap::{EnvView, Filter};
use crate::error::Result;
use crate::image::{ImageView, Wrap};
use crate::math::fastmath;
use glam::{DMat3, DVec2, DVec3};
use std::f64::consts::{FRAC_2_PI, PI};

/// The level bias `b` (module docs). Measured with 64 samples against the core's exact render
/// (GGX sphere, the courtyard and studio HDRIs, 1024 rays per pixel), mean relative error at
/// the sphere's centre (where the split sum's assumption holds): α 0.05: 2.9% with b = 0,
/// 5.3% with b = 1; α 0.2: 4.3% and 6.6%; α 0.3 (studio): 9.7% and 12.7%.
pub const LEVEL_BIAS: f64 = 0.0;

/// The prefilters' view of an environment.
#[derive(Clone, Debug)]
pub struct Source {
    mip: MipMap,
    /// The level-0 texel's solid angle, `4π/n²`.
    pub texel_sr: f64,
    channels: usize,
}

/// The source size for a `w`×`h` lat-long panorama (see the module docs).
pub fn source_size(w: usize, h: usize) -> usize {
    let eq = (2.0 * PI / w as f64) * (PI / (h.max(2) - 1) as f64);
    let n = (4.0 * PI / eq).sqrt();
    let p = n.log2().round().clamp(4.0, 11.0);
    1usize << (p as u32)
}

impl Source {
    /// The source of the lat-long panorama `env` (Mitsuba's convention; finite values).
    pub fn new(env: &ImageView<'_>) -> Result<Source> {
        Self::with_size(env, source_size(env.width, env.height))
    }

    /// [`Source::new`] at an explicit size `n`.
    pub fn with_size(env: &ImageView<'_>, n: usize) -> Result<Source> {
        let src = EnvView::new(Kind::LatLongMitsuba, vec![*env])?;
        let plan = Plan {
            kind: Kind::OctahedralEqualArea,
            size: n,
            samples: 2,
            recon: Recon::Box,
            view: DMat3::IDENTITY,
        };
        let level0 = resample(&src, Filter::Bilinear, &plan)?;
        let mip = MipMap::build(&level0.view())?;
        Ok(Source {
            mip,
            texel_sr: 4.0 * PI / (n * n) as f64,
            channels: env.channels,
        })
    }

    pub fn channels(&self) -> usize {
        self.channels
    }

    /// The highest level.
    pub fn max_level(&self) -> f64 {
        (self.mip.len() - 1) as f64
    }

    /// The level a sample of density `pdf` (per sr) out of `m` reads (module docs).
    #[inline]
    pub fn level(&self, pdf: f64, m: usize) -> f64 {
        let omega_s = 1.0 / (m as f64 * pdf);
        (0.5 * (omega_s / self.texel_sr).log2() + LEVEL_BIAS).clamp(0.0, self.max_level())
    }

    /// The level-0 pixel coordinates of unit direction `d`: the equal-area octahedral map's
    /// [`crate::envmap::param::OctahedralEqualArea::encode`] and pixel rule, with the fast `atan2` of
    /// [`crate::math::fastmath`] (within 1e-11 rad) and no normalisation (`d` is unit): the
    /// prefilters' hot loop. A test pins it to the parametrization's own `dir_to_pixel`.
    #[inline]
    fn pixel(&self, d: DVec3) -> DVec2 {
        pixel_at(d, self.mip.levels[0].dims())
    }

    /// The levels' RGB images with, per level, the factors of [`MipMap::to_level`]
    /// (`W_l/W_0`, `H_l/H_0`): what the batched evaluation ([`super::lanes`]) reads.
    pub(crate) fn levels(&self) -> Vec<(ImageView<'_>, f64, f64)> {
        (0..self.mip.len())
            .map(|l| {
                let (sx, sy) = self.mip.scale(l);
                (self.mip.levels[l].faces[0].view(), sx, sy)
            })
            .collect()
    }

    /// The level-0 dimensions.
    pub(crate) fn dims(&self) -> (usize, usize) {
        self.mip.levels[0].dims()
    }

    /// The reads of a sample of `weight` at fractional level `lod` (the trilinear rule of
    /// [`Source::add`]): `(level, weight)` of the first and, when it blends two levels, of
    /// the second.
    pub(crate) fn split(&self, lod: f64, weight: f64) -> ((usize, f64), Option<(usize, f64)>) {
        let l0 = lod.floor() as usize;
        let t = lod - l0 as f64;
        if t > 0.0 && l0 + 1 < self.mip.len() {
            ((l0, weight * (1.0 - t)), Some((l0 + 1, weight * t)))
        } else {
            ((l0.min(self.mip.len() - 1), weight), None)
        }
    }

    /// The value in unit direction `d` at fractional level `lod`, accumulated with `weight`
    /// into `acc` (`channels` values).
    #[inline]
    pub fn add(&self, d: DVec3, lod: f64, weight: f64, acc: &mut [f64], px: &mut [f32]) {
        let p0 = self.pixel(d);
        let mut read = |(level, w): (usize, f64), acc: &mut [f64]| {
            let p = self.mip.to_level(level, p0);
            let img: ImageView<'_> = self.mip.levels[level].faces[0].view();
            if img.channels == 3 {
                let v = img.bilinear3(p.x, p.y, Wrap::Clamp, Wrap::Clamp);
                for (a, &x) in acc.iter_mut().zip(&v) {
                    *a += w * f64::from(x);
                }
                return;
            }
            img.bilinear(p.x, p.y, Wrap::Clamp, Wrap::Clamp, px);
            for (a, &v) in acc.iter_mut().zip(px.iter()) {
                *a += w * f64::from(v);
            }
        };
        let (first, second) = self.split(lod, weight);
        read(first, acc);
        if let Some(second) = second {
            read(second, acc);
        }
    }
}

/// [`Source::pixel`] for a source of level-0 dimensions `n0`: always inlined, so that the
/// batched evaluation's loops over many directions vectorise.
#[allow(clippy::inline_always)]
#[inline(always)]
pub(crate) fn pixel_at(d: DVec3, n0: (usize, usize)) -> DVec2 {
    let (ax, ay, az) = (d.x.abs(), d.y.abs(), d.z.abs());
    let r = ((ax * ax + ay * ay) / (1.0 + az)).sqrt();
    let phi = fastmath::atan2_abs(ay, ax);
    let v = r * phi * FRAC_2_PI;
    let u = r - v;
    let (u, v) = if d.z < 0.0 {
        (1.0 - v, 1.0 - u)
    } else {
        (u, v)
    };
    let sx = if d.x < 0.0 { -u } else { u };
    let sy = if d.y < 0.0 { -v } else { v };
    DVec2::new(
        (sx + 1.0) * 0.5 * n0.0 as f64 - 0.5,
        (1.0 - sy) * 0.5 * n0.1 as f64 - 0.5,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envmap::param::Parametrization;

    #[test]
    fn sizes_follow_the_panorama_and_levels_the_density() {
        assert_eq!(source_size(1024, 512), 512);
        assert_eq!(source_size(512, 256), 256);
        assert_eq!(source_size(8, 4), 16);
        let data = vec![2.0_f32; 64 * 32 * 3];
        let env = ImageView::new(64, 32, 3, &data).unwrap();
        let s = Source::with_size(&env, 32).unwrap();
        // A sample standing for exactly one level-0 texel reads level 0 (+ the bias); four
        // times that solid angle one level higher.
        let p = 1.0 / s.texel_sr;
        assert!((s.level(p, 1) - LEVEL_BIAS).abs() < 1e-12);
        assert!((s.level(p / 4.0, 1) - 1.0 - LEVEL_BIAS).abs() < 1e-12);
        assert_eq!(s.level(1e9, 1), 0.0);
        let (mut acc, mut px) = ([0.0; 3], [0.0; 3]);
        s.add(
            DVec3::new(0.3, -0.2, 0.9).normalize(),
            2.5,
            0.5,
            &mut acc,
            &mut px,
        );
        // A constant environment reads back its value at any level (1e-6: f32 storage).
        assert!(acc.iter().all(|&a| (a - 1.0).abs() < 1e-6), "{acc:?}");
        // The hot loop's pixel rule is the parametrization's (wrap is clamp on both axes).
        assert_eq!(Kind::OctahedralEqualArea.wrap(), (Wrap::Clamp, Wrap::Clamp));
        for k in 0..2000 {
            let [a, b] = crate::math::rng::hammersley(k, 2000);
            let (z, phi) = (1.0 - 2.0 * a, std::f64::consts::TAU * b);
            let r = (1.0 - z * z).sqrt();
            let d = DVec3::new(r * phi.cos(), r * phi.sin(), z);
            let (_, want) = Kind::OctahedralEqualArea.dir_to_pixel(d, (32, 32)).unwrap();
            // 1e-8 texels: the fast atan2's 1e-11 rad times a 32-texel face.
            assert!((s.pixel(d) - want).length() < 1e-8, "{d}");
        }
    }
}
