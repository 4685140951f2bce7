//! Mip pyramids of environment maps: per face, level 0 = the map itself, each next level half
//! the nominal size (rounded up) down to size 1, multithreaded over rows.
//!
//! # Convention (written once here)
//! Sizes: the nominal size `n` (see [`Parametrization::face_dims`]) halves with rounding up,
//! `n_{l+1} = ⌈n_l / 2⌉`, until `n = 1`, and every level's faces are `kind.face_dims(n_l)`, so
//! every level is a valid [`EnvMap`] of the same kind (lat-long stays 2:1, squares stay square).
//! A map of size `n` has `⌈log2 n⌉ + 1` levels.
//!
//! Coverage: a texel of level `l` covers exactly the part of its face that the same fraction
//! of the face covers at level 0. On each axis of `W_l` texels, level-`l` texel `i` spans
//! `[i, i+1]·W_0/W_l` in level-0 *edge* coordinates (level-0 texel `k` spans `[k, k+1]`), so a
//! continuous level-0 pixel coordinate `x_0` (integer = texel centre) is, at level `l`,
//!
//! `x_l = (x_0 + ½)·W_l/W_0 - ½`   (`= (x_0 + ½)/2^l - ½` for power-of-two sizes)
//!
//! ([`MipMap::to_level`]). This is the texel-centred rule of [`crate::image`] applied to the
//! face as a whole; for Mitsuba's lat-long, whose `v` is align-corners *at level 0*, it is the
//! level-0 coordinate that gets scaled — read a coarser level through
//! [`EnvView::lookup`] (the kind's own rule at that size) and its rows sit up to half a texel
//! of that level off. The filtered lookups of [`crate::envmap::filter::filtered`] always use this rule.
//!
//! Filter: the box filter over that coverage, weighting partial texels by overlap. Level
//! `l+1` is built from level `l` (the usual chain, linear total work): with `W_l` even a texel
//! is the plain mean of a 2×2 block; with `W_l` odd, the ratio `W_l/W_{l+1}` is just under 2 and
//! each destination texel takes 1 full and 2 partial source texels per axis (e.g. 3 → 2: the
//! first destination texel is `(2/3)·t_0 + (1/3)·t_1`). Each level's mean equals the previous
//! level's exactly (up to f32 storage), for any size. For odd sizes the chain is slightly
//! blurrier than box-filtering level 0 directly, and a linear ramp's level values sit up to a
//! fraction of a source texel off its texel centres (measured in the tests). The filter stays
//! inside each face: no blending across cube-face edges or the lat-long u seam (filtered
//! lookups fold their reads by the kind's wrap modes instead).
//!
//! Texels where a face shows no direction (outside a sphere map's disk) hold fill values
//! ([`crate::envmap::convert::resample`]) and are averaged like any other texel.

use crate::envmap::param::{Kind, Parametrization};
use crate::envmap::{EnvMap, EnvView};
use crate::error::{invalid, Error, Result};
use crate::image::{Image, ImageView};
use crate::util::limits::{check_image, MAX_BYTES};
use glam::DVec2;
use rayon::prelude::*;

/// A mip pyramid of one environment map; see the [module docs](self) for the conventions.
///
/// Invariant (kept by [`MipMap::build`]; the filtered lookups rely on it): at least one level,
/// all of one kind and channel count, sizes `n_0, ⌈n_0/2⌉, …, 1`.
#[derive(Clone, Debug)]
pub struct MipMap {
    pub levels: Vec<EnvMap>,
}

/// The nominal sizes of the levels of a map of size `n`: `n, ⌈n/2⌉, …, 1` (empty for 0).
pub fn level_sizes(n: usize) -> Vec<usize> {
    let mut sizes = Vec::new();
    let mut m = n;
    while m > 0 {
        sizes.push(m);
        if m == 1 {
            break;
        }
        m = m.div_ceil(2);
    }
    sizes
}

/// Checks the whole pyramid of a size-`n` map of `kind` with `channels` against the memory
/// guard: level 0 as one image ([`check_image`]), then all levels together against
/// [`MAX_BYTES`] (about 4/3 of level 0).
pub fn check_pyramid(kind: Kind, n: usize, channels: usize) -> Result<()> {
    let (w, h) = kind.face_dims(n);
    check_image(kind.name(), w, h * kind.faces(), channels)?;
    let texels: usize = level_sizes(n)
        .iter()
        .map(|&m| {
            let (w, h) = kind.face_dims(m);
            w * h * kind.faces()
        })
        .sum();
    let bytes = texels * channels * 4;
    if bytes > MAX_BYTES {
        return Err(Error::TooLarge(format!(
            "{} mip pyramid of size {n} with {channels} channels needs {} MiB, over the {} MiB \
             guard",
            kind.name(),
            bytes >> 20,
            MAX_BYTES >> 20
        )));
    }
    Ok(())
}

impl MipMap {
    /// Builds the pyramid of `src` (copied as level 0).
    ///
    /// Errors: faces that do not fit `src.kind` or whose buffers do not match their shape
    /// ([`Error::Invalid`]), a pyramid over the memory guard ([`Error::TooLarge`]).
    pub fn build(src: &EnvView<'_>) -> Result<MipMap> {
        let kind = src.kind;
        let src = EnvView::new(kind, src.faces.clone())?;
        let n = kind
            .size_of(src.dims())
            .ok_or_else(|| invalid!("faces do not fit {}", kind.name()))?;
        for f in &src.faces {
            if f.data.len() != f.width * f.height * f.channels {
                return Err(invalid!(
                    "face buffer has {} values, shape ({}, {}, {}) needs {}",
                    f.data.len(),
                    f.height,
                    f.width,
                    f.channels,
                    f.width * f.height * f.channels
                ));
            }
        }
        check_pyramid(kind, n, src.channels())?;
        let faces = src
            .faces
            .iter()
            .map(|f| Image {
                width: f.width,
                height: f.height,
                channels: f.channels,
                data: f.data.to_vec(),
            })
            .collect();
        let mut levels = vec![EnvMap::new(kind, faces)?];
        for &m in &level_sizes(n)[1..] {
            let next = downsample(levels.last().expect("level 0 exists"), m)?;
            levels.push(next);
        }
        Ok(MipMap { levels })
    }

    /// The kind of every level.
    pub fn kind(&self) -> Kind {
        self.levels[0].kind
    }

    /// Channels per texel.
    pub fn channels(&self) -> usize {
        self.levels[0].channels()
    }

    /// How many levels.
    pub fn len(&self) -> usize {
        self.levels.len()
    }

    /// True when there are no levels (never for a built pyramid).
    pub fn is_empty(&self) -> bool {
        self.levels.is_empty()
    }

    /// The continuous pixel coordinates at `level` of the point at level-0 coordinates `p0`
    /// (same face): `x_l = (x_0 + ½)·W_l/W_0 - ½` per axis; `p0` itself at level 0.
    #[inline]
    pub fn to_level(&self, level: usize, p0: DVec2) -> DVec2 {
        if level == 0 {
            return p0;
        }
        let (sx, sy) = self.scale(level);
        DVec2::new((p0.x + 0.5) * sx - 0.5, (p0.y + 0.5) * sy - 0.5)
    }

    /// The factors `(W_l/W_0, H_l/H_0)` of [`MipMap::to_level`] at `level`.
    #[inline]
    pub fn scale(&self, level: usize) -> (f64, f64) {
        let (w0, h0) = self.levels[0].dims();
        let (w, h) = self.levels[level].dims();
        (w as f64 / w0 as f64, h as f64 / h0 as f64)
    }
}

/// Box-filter weights from an axis of `src` texels to one of `dst ≤ src` texels: for each
/// destination texel, `(source texel, weight)` by overlap, weights summing to 1.
fn axis_weights(src: usize, dst: usize) -> Vec<Vec<(usize, f64)>> {
    (0..dst)
        .map(|i| {
            let lo = (i * src) as f64 / dst as f64;
            let hi = ((i + 1) * src) as f64 / dst as f64;
            let mut w: Vec<(usize, f64)> = (lo.floor() as usize..(hi.ceil() as usize).min(src))
                .map(|k| (k, (hi.min(k as f64 + 1.0) - lo.max(k as f64)).max(0.0)))
                .filter(|&(_, o)| o > 1e-12)
                .collect();
            let total: f64 = w.iter().map(|&(_, o)| o).sum();
            for (_, o) in &mut w {
                *o /= total;
            }
            w
        })
        .collect()
}

/// The level of nominal size `n` below `level`, per face, rows in parallel.
fn downsample(level: &EnvMap, n: usize) -> Result<EnvMap> {
    let kind = level.kind;
    let (sw, sh) = level.dims();
    let (dw, dh) = kind.face_dims(n);
    let ch = level.channels();
    let (wx, wy) = (axis_weights(sw, dw), axis_weights(sh, dh));
    let mut faces = Vec::with_capacity(level.faces.len());
    for face in &level.faces {
        let src: ImageView<'_> = face.view();
        let mut img = Image::zeros(dw, dh, ch)?;
        img.data
            .par_chunks_mut(dw * ch)
            .enumerate()
            .for_each(|(j, row)| {
                let mut acc = vec![0.0_f64; ch];
                for (i, dst) in row.chunks_exact_mut(ch).enumerate() {
                    acc.fill(0.0);
                    for &(b, wb) in &wy[j] {
                        for &(a, wa) in &wx[i] {
                            let w = wa * wb;
                            for (s, &v) in acc.iter_mut().zip(src.pixel(a, b)) {
                                *s += w * f64::from(v);
                            }
                        }
                    }
                    for (d, &s) in dst.iter_mut().zip(&acc) {
                        *d = s as f32;
                    }
                }
            });
        faces.push(img);
    }
    EnvMap::new(kind, faces)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A map of `kind` and size `n` whose texels hold `f(face, i, j, c)`.
    pub(crate) fn map_of(
        kind: Kind,
        n: usize,
        ch: usize,
        f: impl Fn(usize, usize, usize, usize) -> f32,
    ) -> EnvMap {
        let (w, h) = kind.face_dims(n);
        let faces = (0..kind.faces())
            .map(|face| {
                let mut img = Image::zeros(w, h, ch).unwrap();
                for j in 0..h {
                    for i in 0..w {
                        for c in 0..ch {
                            img.data[(j * w + i) * ch + c] = f(face, i, j, c);
                        }
                    }
                }
                img
            })
            .collect();
        EnvMap::new(kind, faces).unwrap()
    }

    /// A reproducible value in [0, 1) per texel (an integer hash, no rand dependency).
    pub(crate) fn noise(face: usize, i: usize, j: usize, c: usize) -> f32 {
        let mut x = ((face as u64) << 48) ^ ((i as u64) << 32) ^ ((j as u64) << 8) ^ c as u64;
        x = x.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        x ^= x >> 29;
        x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x ^= x >> 32;
        (x >> 40) as f32 / (1u64 << 24) as f32
    }

    fn mean(img: &Image, c: usize) -> f64 {
        let n = img.width * img.height;
        img.data
            .iter()
            .skip(c)
            .step_by(img.channels)
            .map(|&v| f64::from(v))
            .sum::<f64>()
            / n as f64
    }

    #[test]
    fn sizes_halve_rounding_up_and_every_level_fits_its_kind() {
        assert_eq!(level_sizes(8), vec![8, 4, 2, 1]);
        assert_eq!(level_sizes(13), vec![13, 7, 4, 2, 1]);
        assert_eq!(level_sizes(1), vec![1]);
        assert!(level_sizes(0).is_empty());
        for &kind in Kind::ALL {
            let m = MipMap::build(&map_of(kind, 13, 2, noise).view()).unwrap();
            assert_eq!(m.len(), 5);
            for (l, level) in m.levels.iter().enumerate() {
                assert_eq!(level.kind, kind);
                assert_eq!(level.faces.len(), kind.faces());
                assert_eq!(kind.size_of(level.dims()), Some(level_sizes(13)[l]));
            }
        }
    }

    #[test]
    fn a_constant_map_stays_constant_at_every_level() {
        for &kind in Kind::ALL {
            for n in [8, 13] {
                let m =
                    MipMap::build(&map_of(kind, n, 3, |_, _, _, c| 0.1 + 0.3 * c as f32).view())
                        .unwrap();
                for level in &m.levels {
                    for face in &level.faces {
                        for (k, &v) in face.data.iter().enumerate() {
                            // Exact: the weights are renormalised to sum to 1 in f64, so the
                            // f64 sum rounds back to the same f32.
                            assert_eq!(v, 0.1 + 0.3 * (k % 3) as f32, "{} n={n}", kind.name());
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn the_box_filter_preserves_the_mean_for_even_and_odd_sizes() {
        for n in [64, 13, 37] {
            let mut worst: f64 = 0.0;
            let m = MipMap::build(&map_of(Kind::LatLongMitsuba, n, 2, noise).view()).unwrap();
            for c in 0..2 {
                let m0 = mean(&m.levels[0].faces[0], c);
                for (l, level) in m.levels.iter().enumerate() {
                    let ml = mean(&level.faces[0], c);
                    worst = worst.max((ml - m0).abs());
                    // 1e-6: the area weights preserve the mean exactly; what is left is each
                    // level's f32 storage (~3e-8 relative per texel, at most 12 levels).
                    assert!((ml - m0).abs() < 1e-6, "n={n} level {l} c{c}: {ml} vs {m0}");
                }
            }
            eprintln!("lat-long n={n}: worst |level mean - level-0 mean| {worst:e}");
        }
    }

    #[test]
    fn odd_sizes_weight_partial_texels() {
        // 3×3 → 2×2: destination texel 0 covers source [0, 1.5] (weights 2/3, 1/3), texel 1
        // covers [1.5, 3] (1/3, 2/3). Row j of the source holds 3·i + 9·j.
        let m = MipMap::build(
            &map_of(Kind::SphereGl, 3, 1, |_, i, j, _| (3 * i + 9 * j) as f32).view(),
        )
        .unwrap();
        let l1 = &m.levels[1].faces[0].data;
        // Columns: 0·(2/3) + 3·(1/3) = 1 and 3·(1/3) + 6·(2/3) = 5; rows (steps of 9): 3
        // and 15. 1e-5: thirds are not exact in binary.
        for (got, want) in l1.iter().zip([4.0, 8.0, 16.0, 20.0]) {
            assert!((got - want).abs() < 1e-5, "{l1:?}");
        }
        // Even sizes: the plain mean of each 2×2 block (exact in binary for these values).
        let m =
            MipMap::build(&map_of(Kind::SphereGl, 4, 1, |_, i, j, _| (i + 4 * j) as f32).view())
                .unwrap();
        assert_eq!(m.levels[1].faces[0].data, vec![2.5, 4.5, 10.5, 12.5]);
        assert_eq!(m.levels[2].faces[0].data, vec![7.5]);
    }

    #[test]
    fn to_level_maps_texel_edges_to_texel_edges() {
        let m = MipMap::build(&map_of(Kind::LatLongMitsuba, 16, 1, noise).view()).unwrap();
        // Level-0 edge x = -½ (left face edge) stays the left edge; the centre of level-0
        // texels 0 and 1 (x = ½) is the centre of level-1 texel 0.
        assert_eq!(
            m.to_level(1, DVec2::new(-0.5, -0.5)),
            DVec2::new(-0.5, -0.5)
        );
        assert_eq!(m.to_level(1, DVec2::new(0.5, 0.5)), DVec2::new(0.0, 0.0));
        assert_eq!(m.to_level(4, DVec2::new(15.5, 7.5)), DVec2::new(0.5, 0.0));
        assert_eq!(m.to_level(0, DVec2::new(0.1, 0.2)), DVec2::new(0.1, 0.2));
    }

    #[test]
    fn the_memory_guard_counts_the_whole_pyramid() {
        // Level 0 alone is exactly at the guard (16384² × 4 × 4 bytes = 4 GiB); the pyramid,
        // ~4/3 of it, is not. Checked without allocating anything.
        assert!(check_image("l0", 16_384, 16_384, 4).is_ok());
        assert!(matches!(
            check_pyramid(Kind::SphereGl, 16_384, 4),
            Err(Error::TooLarge(_))
        ));
        assert!(check_pyramid(Kind::SphereGl, 4096, 4).is_ok());
        assert!(matches!(
            check_pyramid(Kind::SphereGl, 0, 3),
            Err(Error::Invalid(_))
        ));
        let bad = [0.0_f32; 5];
        let view = EnvView {
            kind: Kind::SphereGl,
            faces: vec![ImageView {
                width: 2,
                height: 2,
                channels: 1,
                data: &bad,
            }],
        };
        assert!(matches!(MipMap::build(&view), Err(Error::Invalid(_))));
    }
}
