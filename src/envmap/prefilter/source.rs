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
//! samples per texel from the panorama's bilinear function. A lone lobe's source
//! ([`Source::for_lobe`]) is halved once for every whole level that none of its samples reads
//! ([`source_size_for`]: GGX 0.2 at 64 samples reads nothing finer than level 3 of 512², so
//! its source is 64²), from the panorama reduced by box means to match
//! ([`Source::with_size`]): the levels it reads, without building the ones it does not.

use crate::envmap::convert::resample::{resample, Plan, Recon};
use crate::envmap::filter::mip::MipMap;
use crate::envmap::param::Kind;
use crate::envmap::{EnvView, Filter};
use crate::error::Result;
use crate::image::{Image, ImageView, Wrap};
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

/// The source size for a `w`×`h` panorama read by `m` samples of a lobe whose densest sample
/// has density `max_pdf` (per sr): [`source_size`] halved once for every whole level that no
/// sample reads (the level of density `max_pdf` at that size, floored; module docs), never
/// below 16. A level no sample reads is only averaged into the levels above it, so leaving it
/// out models only what the lobe needs; the levels that are read are then built from the
/// panorama at 2×2 samples a texel of their own size.
pub fn source_size_for(w: usize, h: usize, max_pdf: f64, m: usize) -> usize {
    let n = source_size(w, h);
    if !(max_pdf.is_finite() && max_pdf > 0.0) || m == 0 {
        return n;
    }
    let texel_sr = 4.0 * PI / (n * n) as f64;
    let omega_s = 1.0 / (m as f64 * max_pdf);
    let unread = (0.5 * (omega_s / texel_sr).log2() + LEVEL_BIAS).floor();
    let max_skip = (n.trailing_zeros() as f64 - 4.0).max(0.0);
    let skip = if unread.is_finite() {
        unread.clamp(0.0, max_skip)
    } else {
        0.0
    };
    n >> (skip as u32)
}

/// `img` reduced by `f` in each axis: each pixel the mean of an `f`×`f` block (the last
/// row and column of blocks cut short where the size is not a multiple of `f`). A block row's
/// `f` image rows are first added column by column into one row of f64 sums (a loop over
/// contiguous values, which vectorises whatever the channel count), then each block's `f`
/// columns of that row are added: every value is read once, and the horizontal step, the
/// one with a stride, runs once per block row instead of once per image row.
fn box_reduce(img: &ImageView<'_>, f: usize) -> Image {
    use rayon::prelude::*;
    let (w, h, ch) = (img.width, img.height, img.channels);
    let (ow, oh) = (w.div_ceil(f).max(1), h.div_ceil(f).max(1));
    let mut data = vec![0.0_f32; ow * oh * ch];
    data.par_chunks_mut(ow * ch)
        .enumerate()
        .for_each(|(oj, row)| {
            let rows = oj * f..((oj + 1) * f).min(h);
            let nr = rows.len();
            let mut cols = vec![0.0_f64; w * ch];
            for j in rows {
                let src = &img.data[j * w * ch..(j + 1) * w * ch];
                for (s, &v) in cols.iter_mut().zip(src) {
                    *s += f64::from(v);
                }
            }
            for (oi, (o, block)) in row
                .chunks_exact_mut(ch)
                .zip(cols.chunks(f * ch))
                .enumerate()
            {
                let nc = ((oi + 1) * f).min(w) - oi * f;
                let inv = 1.0 / (nr * nc) as f64;
                for (c, o) in o.iter_mut().enumerate() {
                    let s: f64 = block.iter().skip(c).step_by(ch).sum();
                    *o = (s * inv) as f32;
                }
            }
        });
    Image {
        width: ow,
        height: oh,
        channels: ch,
        data,
    }
}

impl Source {
    /// The source of the lat-long panorama `env` (Mitsuba's convention; finite values).
    pub fn new(env: &ImageView<'_>) -> Result<Source> {
        Self::with_size(env, source_size(env.width, env.height))
    }

    /// The source of `env` for the samples of `lobe` at `m` per direction: at
    /// [`source_size_for`] its densest sample.
    pub fn for_lobe(env: &ImageView<'_>, lobe: &super::Lobe, m: usize) -> Result<Source> {
        super::check_samples(m)?;
        let max_pdf = lobe
            .samples(m)
            .iter()
            .map(|s| s.pdf)
            .fold(0.0_f64, f64::max);
        Self::with_size(env, source_size_for(env.width, env.height, max_pdf, m))
    }

    /// [`Source::new`] at an explicit size `n`. Below [`source_size`] the panorama is first
    /// reduced by the power of two `f` (box means of `f`×`f` pixels) that brings its pixels
    /// closest to the source's texels from below, as the full panorama's are to the full
    /// source's, so that 2×2 samples a texel still average the panorama rather than alias
    /// it (a sun).
    pub fn with_size(env: &ImageView<'_>, n: usize) -> Result<Source> {
        let full = source_size(env.width, env.height);
        let f = if n > 0 && n < full {
            1usize << (full / n).ilog2()
        } else {
            1
        };
        let reduced;
        let env = if f > 1 {
            reduced = box_reduce(env, f);
            &reduced.view()
        } else {
            env
        };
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
        self.level_by(pdf, m, f64::log2)
    }

    /// [`Source::level`] with [`fastmath::log2`] (within an ulp of the standard library's):
    /// for lobes that differ per texel ([`super::ball`]), whose every sample needs its level
    /// in a loop that vectorises.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    pub fn level_fast(&self, pdf: f64, m: usize) -> f64 {
        self.level_by(pdf, m, fastmath::log2)
    }

    /// The level rule (module docs) with the logarithm `log2`.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn level_by(&self, pdf: f64, m: usize, log2: impl Fn(f64) -> f64) -> f64 {
        // ½ log2(Ω_s/Ω_p) with Ω_s = 1/(m p), as one product (no division; a NaN or ∞ density
        // gives NaN or -∞, which the clamp makes level 0, as before).
        (LEVEL_BIAS - 0.5 * log2(m as f64 * pdf * self.texel_sr)).clamp(0.0, self.max_level())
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
    // At ±Z (ax = ay = 0) the angle is 0/0; r = 0 there, and the point is the centre or the
    // corners whatever the angle: 0 rather than r · NaN.
    let v = if r > 0.0 { r * phi * FRAC_2_PI } else { 0.0 };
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
    use crate::envmap::prefilter::Lobe;
    use crate::math::microfacet::{Distribution, Microfacet};

    /// The box reduction's pixels are the means of their blocks, partial blocks at the
    /// edges included (checked against sums computed here pixel by pixel).
    #[test]
    fn box_reduce_gives_the_block_means() {
        // Every channel count the sources take.
        for ch in 1..=4 {
            block_means(ch);
        }
    }

    fn block_means(ch: usize) {
        let (w, h) = (10, 7);
        let data: Vec<f32> = (0..w * h * ch)
            .map(|k| ((k * 37) % 101) as f32 * 0.25)
            .collect();
        let img = ImageView::new(w, h, ch, &data).unwrap();
        for f in [1, 2, 4] {
            let r = box_reduce(&img, f);
            assert_eq!((r.width, r.height), (w.div_ceil(f), h.div_ceil(f)));
            for (oj, oi, c) in (0..r.height)
                .flat_map(|j| (0..r.width).flat_map(move |i| (0..ch).map(move |c| (j, i, c))))
            {
                let (mut sum, mut cnt) = (0.0_f64, 0);
                for j in oj * f..((oj + 1) * f).min(h) {
                    for i in oi * f..((oi + 1) * f).min(w) {
                        sum += f64::from(data[(j * w + i) * ch + c]);
                        cnt += 1;
                    }
                }
                let got = r.data[(oj * r.width + oi) * ch + c];
                // f32 storage of an f64 mean: 1 ulp of values below 26.
                assert!(
                    (f64::from(got) - sum / f64::from(cnt)).abs() < 4e-6,
                    "f={f} ch={ch}"
                );
            }
        }
    }

    /// The size a lobe's source gets is the largest at which no sample asks for a level
    /// below 0 (finer than the source has) and one does ask for a level below 1 (else a
    /// halving would still do), within 16..=the panorama's size: for GGX lobes from sharp
    /// to wide and the cosine lobe, at 16 to 4096 samples.
    #[test]
    fn a_lobes_source_is_as_coarse_as_its_densest_sample_allows() {
        let ggx = |alpha| {
            Lobe::Specular(Microfacet {
                dist: Distribution::Ggx,
                alpha,
            })
        };
        let (w, h) = (1024, 512);
        let full = source_size(w, h);
        let mut coarser = 0;
        for lobe in [
            ggx(0.02),
            ggx(0.05),
            ggx(0.2),
            ggx(0.5),
            ggx(1.0),
            Lobe::Cosine,
        ] {
            for m in [16, 64, 1024, 4096] {
                let max_pdf = lobe.samples(m).iter().map(|s| s.pdf).fold(0.0, f64::max);
                let n = source_size_for(w, h, max_pdf, m);
                assert!(
                    n.is_power_of_two() && (16..=full).contains(&n),
                    "{lobe:?} {m}: {n}"
                );
                let raw = |n: usize| {
                    let texel = 4.0 * PI / (n * n) as f64;
                    0.5 * (1.0 / (m as f64 * max_pdf) / texel).log2() + LEVEL_BIAS
                };
                if n < full {
                    assert!(raw(n) >= 0.0, "{lobe:?} {m}: level {} at {n}", raw(n));
                    coarser += 1;
                }
                if n > 16 {
                    assert!(raw(n) < 1.0, "{lobe:?} {m}: {n} could be halved");
                }
            }
        }
        assert!(coarser >= 10, "{coarser} of the cases got a coarser source");
        // A degenerate density keeps the full size.
        assert_eq!(source_size_for(w, h, 0.0, 64), full);
        assert_eq!(source_size_for(w, h, f64::NAN, 64), full);
    }

    /// A coarse source (a reduced panorama at 2×2 samples a texel) reads like the full
    /// source's mip level of its size: both average the panorama over the same texels. On a
    /// panorama of smooth structure plus pixel noise, the coarse level 0 is much closer to
    /// the full source's level of the same size than that level is to the full source's
    /// next one (a reduction by twice the factor would blur like the next level).
    #[test]
    fn a_coarse_source_matches_the_full_sources_level_of_its_size() {
        let (w, h) = (256, 128);
        let mut data = vec![0.0_f32; w * h * 3];
        for (k, v) in data.iter_mut().enumerate() {
            let (i, j) = ((k / 3) % w, (k / 3) / w);
            let smooth = ((i as f64 * 0.05).sin() * (j as f64 * 0.09).cos()) as f32;
            let noise =
                ((k as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 40) as f32 / 16_777_216.0;
            *v = 1.0 + smooth + 0.5 * noise;
        }
        let env = ImageView::new(w, h, 3, &data).unwrap();
        let full = Source::with_size(&env, source_size(w, h)).unwrap();
        let rmse = |a: &ImageView<'_>, b: &ImageView<'_>| {
            assert_eq!((a.width, a.height), (b.width, b.height));
            let s: f64 = a
                .data
                .iter()
                .zip(b.data)
                .map(|(x, y)| f64::from(x - y).powi(2))
                .sum();
            (s / a.data.len() as f64).sqrt()
        };
        let levels = full.levels();
        for skip in [1, 2] {
            let n = source_size(w, h) >> skip;
            let coarse = Source::with_size(&env, n).unwrap();
            let c0 = coarse.levels()[0].0;
            let (same, next) = (levels[skip].0, levels[skip + 1].0);
            let d_same = rmse(&c0, &same);
            // The next level, upsampled by repeating texels, against the same level: how
            // far one level of blur moves the values.
            let up: Vec<f32> = (0..same.height)
                .flat_map(|j| (0..same.width).map(move |i| (i, j)))
                .flat_map(|(i, j)| {
                    let o = ((j / 2) * next.width + i / 2) * 3;
                    next.data[o..o + 3].to_vec()
                })
                .collect();
            let up = ImageView::new(same.width, same.height, 3, &up).unwrap();
            let d_level = rmse(&up, &same);
            // Measured ratios 0.36 (skip 1) and 0.21 (skip 2); reducing the panorama by twice
            // the factor gives 0.49 and 0.51. The bound sits between.
            assert!(
                d_same < 0.43 * d_level,
                "skip {skip}: {d_same} vs {d_level}"
            );
        }
    }

    /// A reduced panorama changes nothing for a constant environment (the white furnace at
    /// any source size), and keeps the mean of a varying one.
    #[test]
    fn a_coarse_source_reads_a_constant_panorama_as_that_constant() {
        let data = vec![1.5_f32; 256 * 128 * 3];
        let env = ImageView::new(256, 128, 3, &data).unwrap();
        for n in [16, 32, 64, 128] {
            let s = Source::with_size(&env, n).unwrap();
            let (mut acc, mut px) = ([0.0; 3], [0.0; 3]);
            s.add(
                DVec3::new(0.1, 0.7, -0.7).normalize(),
                0.3,
                1.0,
                &mut acc,
                &mut px,
            );
            // f32 storage of 1.5 and of its box means: exact; 1e-6 for the blend's rounding.
            assert!(acc.iter().all(|&a| (a - 1.5).abs() < 1e-6), "n={n} {acc:?}");
        }
    }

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
        let poles = [DVec3::Z, -DVec3::Z];
        for (k, d) in (0..2000)
            .map(|k| (k, None))
            .chain(poles.map(|p| (0, Some(p))))
        {
            let [a, b] = crate::math::rng::hammersley(k, 2000);
            let (z, phi) = (1.0 - 2.0 * a, std::f64::consts::TAU * b);
            let r = (1.0 - z * z).sqrt();
            // The poles too, where the angle of (x, y) is 0/0.
            let d = d.unwrap_or(DVec3::new(r * phi.cos(), r * phi.sin(), z));
            let (_, want) = Kind::OctahedralEqualArea.dir_to_pixel(d, (32, 32)).unwrap();
            // 1e-8 texels: the fast atan2's 1e-11 rad times a 32-texel face.
            assert!((s.pixel(d) - want).length() < 1e-8, "{d}");
        }
    }
}
