//! The prefilter of an RGB source evaluated for many directions at once: what a map build
//! ([`super::prefilter_map`]) runs, [`LANES`] texel directions side by side.
//!
//! For each sample of the lobe in turn, every lane computes its world direction (the
//! lane's frame, [`Onb`]), its level-0 pixel ([`super::source::pixel_at`]), then the one or
//! two mip reads of the sample ([`Source::split`], bilinear by
//! [`crate::image::lanes::bilinear3_lanes`]) and adds them into its own sums. Each lane does
//! the operations of [`Prefilter::value`] in the same order, so the values are the same bits
//! (pinned by `the_lanes_give_the_bits_of_value`); the loops run across the lanes, without
//! branches, compiled for AVX-512, AVX2 and the baseline and chosen at run time
//! ([`Level::detect`]).

use super::source::{pixel_at, Source};
use super::Prefilter;
use crate::image::lanes::bilinear3_lanes;
use crate::image::ImageView;
use crate::math::onb::Onb;
use crate::math::simd::Level;
use glam::DVec3;

/// Directions evaluated side by side.
pub const LANES: usize = 16;

/// One sample of the lobe: its direction in the lobe's frame, its weight, and its reads
/// (`(level, weight)`, the second where it blends two levels).
#[derive(Clone, Copy, Debug)]
struct Read {
    dir: DVec3,
    weight: f64,
    first: (usize, f64),
    second: Option<(usize, f64)>,
}

/// A prefilter's samples resolved into reads, and the source's levels.
#[derive(Clone, Debug)]
pub struct Lanes<'a> {
    levels: Vec<(ImageView<'a>, f64, f64)>,
    n0: (usize, usize),
    reads: Vec<Read>,
}

impl<'a> Lanes<'a> {
    /// The lanes' form of `samples` (direction, weight, level) reading `source` (RGB).
    pub fn new(source: &'a Source, samples: &[(DVec3, f64, f64)]) -> Self {
        Lanes {
            levels: source.levels(),
            n0: source.dims(),
            reads: samples
                .iter()
                .map(|&(dir, weight, lod)| {
                    let (first, second) = source.split(lod, weight);
                    Read {
                        dir,
                        weight,
                        first,
                        second,
                    }
                })
                .collect(),
        }
    }

    /// [`Prefilter::value`] of each unit direction of `dirs` (any number) into `out`, three
    /// values a direction.
    pub fn values(&self, dirs: &[DVec3], out: &mut [f32]) {
        let level = Level::detect();
        for (d, o) in dirs.chunks(LANES).zip(out.chunks_mut(3 * LANES)) {
            match level {
                Level::Baseline => self.block(d, o),
                // SAFETY: Level::detect chose these levels only where the CPU has them.
                #[cfg(target_arch = "x86_64")]
                Level::Avx2 => unsafe { self.block_avx2(d, o) },
                #[cfg(target_arch = "x86_64")]
                Level::Avx512 => unsafe { self.block_avx512(d, o) },
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512vl")]
    unsafe fn block_avx512(&self, dirs: &[DVec3], out: &mut [f32]) {
        self.block(dirs, out);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn block_avx2(&self, dirs: &[DVec3], out: &mut [f32]) {
        self.block(dirs, out);
    }

    /// Up to [`LANES`] directions (the unused lanes repeat the first; their values are not
    /// written). Always inlined, so that each caller's target features compile the loops.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn block(&self, dirs: &[DVec3], out: &mut [f32]) {
        let n = dirs.len().min(LANES);
        if n == 0 {
            return;
        }
        // The lanes' frames (Onb::new per lane), as components.
        let mut f = [[0.0_f64; 9]; LANES];
        for (i, fi) in f.iter_mut().enumerate() {
            let o = Onb::new(dirs[if i < n { i } else { 0 }]);
            *fi = [
                o.s.x, o.s.y, o.s.z, o.t.x, o.t.y, o.t.z, o.n.x, o.n.y, o.n.z,
            ];
        }
        let (mut px, mut py) = ([0.0_f64; LANES], [0.0_f64; LANES]);
        let (mut x, mut y) = ([0.0_f64; LANES], [0.0_f64; LANES]);
        let (mut r, mut g, mut b) = ([0.0_f32; LANES], [0.0_f32; LANES], [0.0_f32; LANES]);
        let mut fix = [false; LANES];
        let mut acc = [[0.0_f64; LANES]; 3];
        let mut total = 0.0;
        for s in &self.reads {
            let l = s.dir;
            for i in 0..LANES {
                let fi = &f[i];
                // Onb::to_world: l.x·s + l.y·t + l.z·n, glam's order.
                let d = DVec3::new(
                    l.x * fi[0] + l.y * fi[3] + l.z * fi[6],
                    l.x * fi[1] + l.y * fi[4] + l.z * fi[7],
                    l.x * fi[2] + l.y * fi[5] + l.z * fi[8],
                );
                let p = pixel_at(d, self.n0);
                (px[i], py[i]) = (p.x, p.y);
            }
            for (level, w) in std::iter::once(s.first).chain(s.second) {
                let (img, sx, sy) = &self.levels[level];
                // MipMap::to_level: level 0 is p0 itself.
                for i in 0..LANES {
                    let lx = (px[i] + 0.5) * sx - 0.5;
                    let ly = (py[i] + 0.5) * sy - 0.5;
                    x[i] = if level == 0 { px[i] } else { lx };
                    y[i] = if level == 0 { py[i] } else { ly };
                }
                let xy = |u: f64, v: f64| (u, v);
                bilinear3_lanes::<false>(img, xy, &x, &y, &mut fix, &mut r, &mut g, &mut b);
                for i in 0..LANES {
                    acc[0][i] += w * f64::from(r[i]);
                    acc[1][i] += w * f64::from(g[i]);
                    acc[2][i] += w * f64::from(b[i]);
                }
            }
            total += s.weight;
        }
        for (i, o) in out.chunks_exact_mut(3).take(n).enumerate() {
            for c in 0..3 {
                o[c] = (acc[c][i] / total) as f32;
            }
        }
    }
}

impl Prefilter<'_> {
    /// The lanes' form of this prefilter (RGB sources only).
    pub(crate) fn lanes(&self) -> Option<&Lanes<'_>> {
        self.lanes.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envmap::prefilter::Lobe;
    use crate::math::microfacet::{Distribution, Microfacet};
    use crate::math::rng::hammersley;

    #[test]
    fn the_lanes_give_the_bits_of_value() {
        let data: Vec<f32> = (0..96 * 48 * 3)
            .map(|k| ((k * 7919) % 1013) as f32 * 0.01)
            .collect();
        let env = ImageView::new(96, 48, 3, &data).unwrap();
        let src = Source::with_size(&env, 64).unwrap();
        let lobes = [
            Lobe::Cosine,
            Lobe::Specular(Microfacet {
                dist: Distribution::Ggx,
                alpha: 0.05,
            }),
            Lobe::Specular(Microfacet {
                dist: Distribution::Beckmann,
                alpha: 0.6,
            }),
        ];
        // Directions over the whole sphere, the poles and the octahedral map's folds.
        let mut dirs: Vec<DVec3> = (0..301)
            .map(|k| {
                let [a, b] = hammersley(k, 301);
                let (z, phi) = (1.0 - 2.0 * a, std::f64::consts::TAU * b);
                let rr = (1.0 - z * z).sqrt();
                DVec3::new(rr * phi.cos(), rr * phi.sin(), z)
            })
            .collect();
        dirs.extend([DVec3::Z, -DVec3::Z, DVec3::X, -DVec3::Y]);
        // Reads of one level, and of two blended.
        let mut kinds = [0, 0];
        for lobe in lobes {
            for m in [1, 16, 64] {
                let pf = Prefilter::new(&src, lobe, m).unwrap();
                let lanes = pf.lanes().unwrap();
                for r in &lanes.reads {
                    kinds[usize::from(r.second.is_some())] += 1;
                }
                let mut got = vec![0.0_f32; dirs.len() * 3];
                lanes.values(&dirs, &mut got);
                for (k, &d) in dirs.iter().enumerate() {
                    let mut want = [0.0_f32; 3];
                    pf.value(d, &mut want);
                    let g = &got[k * 3..k * 3 + 3];
                    assert_eq!(
                        g.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                        want.map(f32::to_bits).to_vec(),
                        "{lobe:?} m={m} {d}"
                    );
                }
            }
        }
        assert!(kinds.iter().all(|&k| k > 0), "{kinds:?}");
    }
}
