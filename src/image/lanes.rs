//! Bilinear lookups of many points at once, for the vectorised kernels (the renderer's
//! sphere fast path, the prefilters' batched evaluation): the values of
//! [`ImageView::bilinear3`], in loops without branches.

use super::ImageView;

/// Bilinear lookups of the RGB image `img` at `xy(u[i], v[i])` into `r`, `g`, `b`: the
/// values of [`ImageView::bilinear3`] (the same operations in the same order) with x folded
/// periodically (`REPEAT_X`) or clamped, y clamped, in a loop without branches. Where the
/// periodic fold would need more than one period (never for a `u` in [0, 1]), `fix[i]` is
/// set and the values are unspecified; elsewhere it is cleared.
#[allow(clippy::inline_always)]
#[inline(always)]
pub(crate) fn bilinear3_lanes<const REPEAT_X: bool>(
    img: &ImageView<'_>,
    xy: impl Fn(f64, f64) -> (f64, f64),
    u: &[f64],
    v: &[f64],
    fix: &mut [bool],
    r: &mut [f32],
    g: &mut [f32],
    b: &mut [f32],
) {
    let (w, h) = (img.width as f64, img.height as f64);
    let len = img.width * img.height * 3;
    let data = &img.data[..len];
    let n = u
        .len()
        .min(v.len())
        .min(fix.len())
        .min(r.len())
        .min(g.len())
        .min(b.len());
    // The texel arithmetic of `image::axis` in f64, where it is exact: the integer parts
    // (floor(x) is x rounded down, |x| < 2⁵³ for any finite (u, v) that reaches here within
    // the common case; elsewhere the lane is set aside by `fix`) and the index sums are
    // integers below 2⁵³, so `x - floor(x)` equals `x - floor_i64(x) as f64` and the clamps
    // and the fold give the same texels.
    for k in 0..n {
        let (x, y) = xy(u[k], v[k]);
        let kx = x.floor();
        let tx = x - kx;
        let ky = y.floor();
        let ty = y - ky;
        let (i0, i1, off) = if REPEAT_X {
            // `axis`'s Repeat fold for k in [-1, w): -1 is w - 1 (its rem_euclid).
            let inside = kx >= -1.0 && kx < w;
            let a = if kx < 0.0 { kx + w } else { kx };
            let a = if inside { a } else { 0.0 };
            let bb = if a + 1.0 == w { 0.0 } else { a + 1.0 };
            (a, bb, !inside)
        } else {
            // Rust's max/min return the number for a NaN lane (set aside by `fix`).
            (
                kx.max(0.0).min(w - 1.0),
                (kx + 1.0).max(0.0).min(w - 1.0),
                false,
            )
        };
        let j0 = ky.max(0.0).min(h - 1.0);
        let j1 = (ky + 1.0).max(0.0).min(h - 1.0);
        let at = |i: f64, j: f64, c: usize| -> f64 {
            // SAFETY: i and j are integers in [0, width) and [0, height) (clamped or folded
            // above, NaN mapped to 0), so the product is an exact integer below
            // width·height·3 ≤ 2⁵³ and converts without loss.
            let o: usize = unsafe { ((j * w + i) * 3.0).to_int_unchecked() };
            debug_assert!(o + c < len);
            // SAFETY: o + c < width·height·3 = data.len() (c < 3).
            f64::from(unsafe { *data.get_unchecked(o + c) })
        };
        let (gx, gy) = (1.0 - tx, 1.0 - ty);
        let mut out = [0.0_f32; 3];
        for (c, o) in out.iter_mut().enumerate() {
            let top = gx * at(i0, j0, c) + tx * at(i1, j0, c);
            let bottom = gx * at(i0, j1, c) + tx * at(i1, j1, c);
            *o = (gy * top + ty * bottom) as f32;
        }
        (r[k], g[k], b[k]) = (out[0], out[1], out[2]);
        fix[k] = off;
    }
}

/// A mip chain's RGB levels in one buffer, for lookups in which each lane reads its own
/// level (samples of different footprints): the loads of every lane come from one array, so
/// the lanes' loop has no branch and can gather. Coordinates are level 0's, taken to level
/// `l` by [`crate::envmap::filter::mip::MipMap::to_level`]'s rule (`(p + ½)·s_l - ½`, level 0
/// itself unchanged) with the factors given.
pub(crate) struct LevelAtlas {
    data: Vec<f32>,
    /// Per level: width, height, the offset of its first value (f64, exact: integers below
    /// 2⁵³, the forms the lanes' index arithmetic takes) and the factors from level 0.
    w: Vec<f64>,
    h: Vec<f64>,
    off: Vec<f64>,
    sx: Vec<f64>,
    sy: Vec<f64>,
}

impl LevelAtlas {
    /// The atlas of `levels` (each RGB, at least one) with their factors from level 0.
    pub(crate) fn new(levels: &[(ImageView<'_>, f64, f64)]) -> LevelAtlas {
        assert!(!levels.is_empty() && levels.iter().all(|l| l.0.channels == 3));
        let len = levels.iter().map(|l| l.0.width * l.0.height * 3).sum();
        let mut a = LevelAtlas {
            data: Vec::with_capacity(len),
            w: Vec::new(),
            h: Vec::new(),
            off: Vec::new(),
            sx: Vec::new(),
            sy: Vec::new(),
        };
        for (img, sx, sy) in levels {
            a.off.push(a.data.len() as f64);
            a.w.push(img.width as f64);
            a.h.push(img.height as f64);
            a.sx.push(*sx);
            a.sy.push(*sy);
            a.data
                .extend_from_slice(&img.data[..img.width * img.height * 3]);
        }
        a
    }

    /// The levels' count.
    pub(crate) fn len(&self) -> usize {
        self.w.len()
    }

    /// Bilinear lookups, level `level[k]` (an integer; clamped to the levels) at the level-0
    /// point `(x[k], y[k])`, into `r`, `g`, `b`: the values of [`ImageView::bilinear3`] with
    /// `Wrap::Clamp` on both axes at the point taken to that level (the operations of
    /// [`bilinear3_lanes`]'s clamped case), in a loop without branches.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    pub(crate) fn bilinear3(
        &self,
        level: &[f64],
        x: &[f64],
        y: &[f64],
        r: &mut [f32],
        g: &mut [f32],
        b: &mut [f32],
    ) {
        let n = level
            .len()
            .min(x.len())
            .min(y.len())
            .min(r.len())
            .min(g.len())
            .min(b.len());
        let last = (self.len() - 1) as f64;
        let data = &self.data[..];
        for k in 0..n {
            // max/min also map a NaN to 0.
            let lf = level[k].max(0.0).min(last);
            // SAFETY: lf is an integer in [0, last] (the caller's integer, clamped), so the
            // conversion is exact and the index inside the tables.
            let l: usize = unsafe { lf.to_int_unchecked() };
            let (w, h, off, sx, sy) = unsafe {
                (
                    *self.w.get_unchecked(l),
                    *self.h.get_unchecked(l),
                    *self.off.get_unchecked(l),
                    *self.sx.get_unchecked(l),
                    *self.sy.get_unchecked(l),
                )
            };
            let (x, y) = if l == 0 {
                (x[k], y[k])
            } else {
                ((x[k] + 0.5) * sx - 0.5, (y[k] + 0.5) * sy - 0.5)
            };
            let (kx, ky) = (x.floor(), y.floor());
            let (tx, ty) = (x - kx, y - ky);
            // Rust's max/min return the number for a NaN (bilinear3_lanes' clamps).
            let i0 = kx.max(0.0).min(w - 1.0);
            let i1 = (kx + 1.0).max(0.0).min(w - 1.0);
            let j0 = ky.max(0.0).min(h - 1.0);
            let j1 = (ky + 1.0).max(0.0).min(h - 1.0);
            let at = |i: f64, j: f64, c: usize| -> f64 {
                // SAFETY: i and j are integers in [0, w) and [0, h) (clamped above), so
                // off + (j·w + i)·3 + c is an exact integer below off + w·h·3 ≤ data.len().
                let o: usize = unsafe { (off + (j * w + i) * 3.0).to_int_unchecked() };
                debug_assert!(o + c < data.len());
                // SAFETY: as above.
                f64::from(unsafe { *data.get_unchecked(o + c) })
            };
            let (gx, gy) = (1.0 - tx, 1.0 - ty);
            let mut out = [0.0_f32; 3];
            for (c, o) in out.iter_mut().enumerate() {
                let top = gx * at(i0, j0, c) + tx * at(i1, j0, c);
                let bottom = gx * at(i0, j1, c) + tx * at(i1, j1, c);
                *o = (gy * top + ty * bottom) as f32;
            }
            (r[k], g[k], b[k]) = (out[0], out[1], out[2]);
        }
    }
}
