//! Resampling between parametrizations, with k×k stratified supersampling per texel and a
//! reconstruction filter, multithreaded over rows. Building a sphere map from a lat-long
//! panorama (the seed's third route) and from a cube map by exact inverse (the second route,
//! per texel) are both this one operation; the seed's first route, "fire_ray" through a
//! radiance function, is [`build`] with that function as the source.
//!
//! A destination texel's value is the weighted mean of the source at its sample points'
//! directions: [`Recon::Box`] places k×k stratified points inside the texel, equal weights;
//! [`Recon::Tent`] places them over the 2×2-texel square around it, weighted by the tent
//! `(1-|dx|)(1-|dy|)`. Sample points where the destination face shows no direction (outside
//! a sphere map's disk) are left out, so a texel straddling the rim is averaged over its
//! in-domain part; a texel with no such point at all holds the value at the nearest in-domain
//! point ([`Parametrization::pixel_to_dir_nearest`]): for a sphere map that is the back
//! direction, the rim's own direction, so bilinear lookups next to the rim do not blend in
//! black.

use crate::envmap::param::{Dirs, Kind, Parametrization, Pixels};
use crate::envmap::{EnvMap, EnvView, Filter};
use crate::error::Result;
use crate::image::{Image, ImageView, Wrap};
use crate::util::limits::{check_image, check_samples};
use glam::{DMat3, DVec2, DVec3};
use rayon::prelude::*;

/// The reconstruction filter over a destination texel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Recon {
    /// k×k stratified points inside the texel, equal weights.
    Box,
    /// k×k stratified points over the 2×2 texels around it, tent weights.
    Tent,
}

impl Recon {
    /// The filter with this name (`"box"`, `"tent"`).
    pub fn from_name(name: &str) -> Option<Recon> {
        match name {
            "box" => Some(Recon::Box),
            "tent" => Some(Recon::Tent),
            _ => None,
        }
    }
}

/// What to build: the destination kind and size, samples per texel side, the filter, and the
/// rotation from the destination's frame to the source's (for a sphere map: eye → world).
#[derive(Clone, Copy, Debug)]
pub struct Plan {
    pub kind: Kind,
    pub size: usize,
    pub samples: usize,
    pub recon: Recon,
    pub view: DMat3,
}

impl Plan {
    /// Checks sizes against the memory guard.
    pub fn check(&self, channels: usize) -> Result<()> {
        let (w, h) = self.kind.face_dims(self.size);
        check_image(self.kind.name(), w, h * self.kind.faces(), channels)?;
        check_samples("resample", self.samples)
    }

    /// Calls `f(direction in the source frame, weight)` for each sample point of texel (i, j)
    /// of `face`, then returns the total weight (0 when the texel shows no direction).
    #[inline]
    fn texel_samples(&self, face: usize, i: usize, j: usize, mut f: impl FnMut(DVec3, f64)) -> f64 {
        let dims = self.kind.face_dims(self.size);
        let k = self.samples;
        let (span, shift) = match self.recon {
            Recon::Box => (1.0, -0.5),
            Recon::Tent => (2.0, -1.0),
        };
        let step = span / k as f64;
        let mut total = 0.0;
        for b in 0..k {
            let oy = shift + step * (b as f64 + 0.5);
            for a in 0..k {
                let ox = shift + step * (a as f64 + 0.5);
                let w = match self.recon {
                    Recon::Box => 1.0,
                    Recon::Tent => (1.0 - ox.abs()) * (1.0 - oy.abs()),
                };
                let p = DVec2::new(i as f64 + ox, j as f64 + oy);
                if let Some(d) = self.kind.pixel_to_dir(face, p, dims) {
                    f(self.rotate(d), w);
                    total += w;
                }
            }
        }
        total
    }

    /// The direction (source frame) filling a texel that shows none.
    fn fallback(&self, face: usize, i: usize, j: usize) -> Option<DVec3> {
        let dims = self.kind.face_dims(self.size);
        let p = DVec2::new(i as f64, j as f64);
        self.kind
            .pixel_to_dir_nearest(face, p, dims)
            .map(|d| self.rotate(d))
    }

    /// `view · d`, or `d` itself when `view` is the identity (the product would only turn
    /// -0 components into +0): the one rotation rule of [`build`] and [`resample`].
    #[inline]
    fn rotate(&self, d: DVec3) -> DVec3 {
        if self.view == DMat3::IDENTITY {
            d
        } else {
            self.view * d
        }
    }
}

/// The sample points of a block of rows of one face, materialised: for a radiance function
/// that must be called in batches (a Python callable, a Mitsuba scene), as the seed's
/// "fire_ray" route does. [`Plan::batch`] makes one; [`Batch::accumulate`] reduces the colours
/// the caller computed for its directions into the block's texels.
#[derive(Clone, Debug, Default)]
pub struct Batch {
    /// Sample directions in the source frame.
    pub dirs: Vec<DVec3>,
    /// Each sample's filter weight, already divided by its texel's total weight.
    pub weights: Vec<f64>,
    /// Each sample's texel, as an index into the block (row-major over its rows).
    pub texel: Vec<usize>,
}

impl Batch {
    /// Writes the weighted means of `colours` (`channels` per sample, in sample order) into
    /// `out`, the block's rows (`channels` per texel).
    pub fn accumulate(&self, colours: &[f32], channels: usize, out: &mut [f32]) {
        out.fill(0.0);
        let mut acc = vec![0.0_f64; out.len()];
        for (s, (&t, &w)) in self.texel.iter().zip(&self.weights).enumerate() {
            for c in 0..channels {
                acc[t * channels + c] += w * f64::from(colours[s * channels + c]);
            }
        }
        for (o, a) in out.iter_mut().zip(acc) {
            *o = a as f32;
        }
    }
}

impl Plan {
    /// The sample points of rows `rows` of `face`. A texel with no in-domain sample point gets
    /// one, at its nearest in-domain direction, weight 1 (the fill rule of [`build`]).
    pub fn batch(&self, face: usize, rows: std::ops::Range<usize>) -> Batch {
        let (w, _) = self.kind.face_dims(self.size);
        let mut b = Batch::default();
        for (r, j) in rows.enumerate() {
            for i in 0..w {
                let t = r * w + i;
                let start = b.dirs.len();
                let total = self.texel_samples(face, i, j, |d, wt| {
                    b.dirs.push(d);
                    b.weights.push(wt);
                    b.texel.push(t);
                });
                if total > 0.0 {
                    b.weights[start..].iter_mut().for_each(|x| *x /= total);
                } else if let Some(d) = self.fallback(face, i, j) {
                    b.dirs.push(d);
                    b.weights.push(1.0);
                    b.texel.push(t);
                }
            }
        }
        b
    }
}

/// Builds the map `plan` describes from a radiance function `source(direction, out) -> ok`
/// (`channels` values per direction). A direction the source refuses counts as 0.
///
/// Each texel is the weighted mean of its sample points' values, `(Σ w·v) · (1/Σ w)`, the
/// sums in the points' order ([`Plan::texel_samples`]); a texel with no in-domain point
/// takes the value of its fill direction ([`Plan::fallback`]). [`build_batched`] does the
/// work, calling `source` once per direction.
pub fn build<F>(plan: &Plan, channels: usize, source: F) -> Result<EnvMap>
where
    F: Fn(DVec3, &mut [f32]) -> bool + Sync,
{
    let ch = channels;
    build_batched(plan, channels, |dirs, out, ok| {
        for (k, &d) in dirs.iter().enumerate() {
            ok[k] = source(d, &mut out[k * ch..(k + 1) * ch]);
        }
    })
}

/// [`build`] from a radiance function that takes many directions at once:
/// `source(dirs, out, ok)` writes `channels` values per direction into `out` and whether
/// each is valid into `ok` (a refused direction counts as 0). It is called once per row with
/// the row's sample points in their order (and once per texel that shows no direction, with
/// its fill direction), on the row's worker thread: for a source that runs faster over many
/// directions (a prefilter's [`crate::envmap::prefilter::lanes`]). The values depend only
/// on what `source` returns, not on how it batches.
pub fn build_batched<F>(plan: &Plan, channels: usize, source: F) -> Result<EnvMap>
where
    F: Fn(&[DVec3], &mut [f32], &mut [bool]) + Sync,
{
    plan.check(channels)?;
    let (w, h) = plan.kind.face_dims(plan.size);
    let ch = channels;
    let mut faces = Vec::with_capacity(plan.kind.faces());
    for face in 0..plan.kind.faces() {
        let mut img = Image::zeros(w, h, ch)?;
        img.data.par_chunks_mut(w * ch).enumerate().for_each_init(
            RowPoints::default,
            |s, (j, row)| {
                s.dirs.clear();
                s.weights.clear();
                s.count.clear();
                s.totals.clear();
                for i in 0..w {
                    let before = s.dirs.len();
                    let total = plan.texel_samples(face, i, j, |d, wt| {
                        s.dirs.push(d);
                        s.weights.push(wt);
                    });
                    s.count.push(s.dirs.len() - before);
                    s.totals.push(total);
                }
                s.vals.resize(s.dirs.len() * ch, 0.0);
                s.ok.resize(s.dirs.len(), false);
                source(&s.dirs, &mut s.vals, &mut s.ok);
                let mut acc = vec![0.0_f64; ch];
                let mut k = 0;
                for i in 0..w {
                    acc.fill(0.0);
                    for e in k..k + s.count[i] {
                        if s.ok[e] {
                            let px = &s.vals[e * ch..(e + 1) * ch];
                            for c in 0..ch {
                                acc[c] += s.weights[e] * f64::from(px[c]);
                            }
                        }
                    }
                    k += s.count[i];
                    let dst = &mut row[i * ch..(i + 1) * ch];
                    if s.totals[i] > 0.0 {
                        let r = 1.0 / s.totals[i];
                        for c in 0..ch {
                            dst[c] = (acc[c] * r) as f32;
                        }
                    } else if let Some(d) = plan.fallback(face, i, j) {
                        let mut ok = [false];
                        source(&[d], dst, &mut ok);
                        if !ok[0] {
                            dst.fill(0.0);
                        }
                    }
                }
            },
        );
        faces.push(img);
    }
    EnvMap::new(plan.kind, faces)
}

/// A worker's arrays for [`build_batched`]: one row's sample points, their values and the
/// per-texel counts and total weights.
#[derive(Default)]
struct RowPoints {
    dirs: Vec<DVec3>,
    weights: Vec<f64>,
    count: Vec<usize>,
    totals: Vec<f64>,
    vals: Vec<f32>,
    ok: Vec<bool>,
}

/// Sample points per batch of [`resample`]'s kernel: enough to amortise the per-batch work
/// and let the source's batched conversion run long vectorised loops, few enough that the
/// batch's arrays (~60 bytes a point) stay in L1/L2.
const BATCH_POINTS: usize = 512;

impl Plan {
    /// The sample points of a texel as `(dx, dy, weight)` offsets from its centre, in the order
    /// and with the arithmetic of [`Plan::texel_samples`].
    pub(crate) fn offsets(&self) -> Vec<(f64, f64, f64)> {
        let k = self.samples;
        let (span, shift) = match self.recon {
            Recon::Box => (1.0, -0.5),
            Recon::Tent => (2.0, -1.0),
        };
        let step = span / k as f64;
        let mut out = Vec::with_capacity(k * k);
        for b in 0..k {
            let oy = shift + step * (b as f64 + 0.5);
            for a in 0..k {
                let ox = shift + step * (a as f64 + 0.5);
                let w = match self.recon {
                    Recon::Box => 1.0,
                    Recon::Tent => (1.0 - ox.abs()) * (1.0 - oy.abs()),
                };
                out.push((ox, oy, w));
            }
        }
        out
    }
}

/// A worker's reusable arrays for [`resample`]: one batch of sample points.
#[derive(Default)]
struct Scratch {
    /// Destination pixel coordinates of the points.
    px: Vec<f64>,
    py: Vec<f64>,
    /// Directions in the source frame; a point showing no direction holds a placeholder.
    dirs: Dirs,
    /// Whether each point shows a direction.
    ok: Vec<bool>,
    /// The source's pixel coordinates of `dirs`.
    pix: Pixels,
    /// One looked-up value (the generic path).
    px_val: Vec<f32>,
    /// One texel's weighted sums (the generic path).
    acc: Vec<f64>,
    /// The last fallback direction and its looked-up value (see [`Fill`]).
    fill: Fill,
}

/// The value of the last fallback direction looked up: the texels that show no direction
/// mostly share one (every such texel of a sphere map is filled from the back direction),
/// so a worker looks it up once per run of equal directions instead of once a texel. The
/// lookup it saves is the same call with the same direction, so the values are the same bits.
#[derive(Default)]
pub(crate) struct Fill {
    last: Option<(DVec3, Vec<f32>, bool)>,
}

impl Fill {
    /// `src.lookup(d, filter, dst)`, from the cache when `d` is the last direction looked up.
    pub(crate) fn lookup(
        &mut self,
        src: &EnvView<'_>,
        filter: Filter,
        d: DVec3,
        dst: &mut [f32],
    ) -> bool {
        if let Some((ld, v, ok)) = &self.last {
            // Bit equality: -0 and +0 differ, a NaN never matches (neither occurs here).
            if ld.to_array().map(f64::to_bits) == d.to_array().map(f64::to_bits) {
                dst.copy_from_slice(v);
                return *ok;
            }
        }
        let ok = src.lookup(d, filter, dst);
        self.last = Some((d, dst.to_vec(), ok));
        ok
    }
}

/// Resamples `src` (looked up with `filter`) into the map `plan` describes: the values of
/// [`build`] with [`EnvView::lookup`] as the source, bit for bit, computed in batches: a
/// batch's directions first ([`Parametrization::pixel_to_dir_batch`], then the rotation),
/// then all their source pixel coordinates at once
/// ([`Parametrization::dir_to_pixel_batch`]), then the fetches and the weighted sums in
/// `Plan::texel_samples`'s order (for 3 channels with a bilinear fetch inlined and
/// specialised for the source's wrap modes).
pub fn resample(src: &EnvView<'_>, filter: Filter, plan: &Plan) -> Result<EnvMap> {
    // Lat-long -> cube at one sample per texel: its own kernels (latlong_to_cube).
    let fused = fused_kernels();
    if let Some(m) = crate::envmap::convert::latlong_to_cube::try_resample(src, filter, plan, fused)
    {
        return m;
    }
    let ch = src.channels();
    plan.check(ch)?;
    let (w, h) = plan.kind.face_dims(plan.size);
    let mut faces = (0..plan.kind.faces())
        .map(|_| Image::zeros(w, h, ch))
        .collect::<Result<Vec<_>>>()?;
    {
        let mut slices: Vec<&mut [f32]> = faces.iter_mut().map(|f| &mut f.data[..]).collect();
        resample_into(src, filter, plan, &mut slices)?;
    }
    EnvMap::new(plan.kind, faces)
}

/// Whether [`resample`] may use the fused kernels (lat-long → rotated cube, → sphere map, →
/// equal-area octahedral map), and the prefiltered maps their batched evaluation
/// ([`crate::envmap::prefilter::lanes`]):
/// yes unless the environment variable `SPHEREMAP_GENERIC_KERNELS` is set to anything but
/// empty or `0`, read at each call. They give the same values as the generic path (pinned
/// bit for bit by their tests), so the switch changes only the speed: for timing the two side
/// by side (`benchmarks/speed.py`), and for ruling a fused kernel out when hunting a bug.
/// The unrotated lat-long → cube conversion
/// ([`crate::envmap::convert::cube_upright`]) is not switched: it is not the generic path's
/// bits (it is within f32 rounding of them), so a switch would change results.
pub fn fused_kernels() -> bool {
    std::env::var_os("SPHEREMAP_GENERIC_KERNELS").is_none_or(|v| v.is_empty() || v == "0")
}

/// [`resample`] into the caller's face buffers (`faces[f]` holds face `f`, `w·h·channels`
/// values, any contents; e.g. consecutive chunks of one allocation, which the bindings hand
/// to numpy without a copy): the same values.
pub fn resample_into(
    src: &EnvView<'_>,
    filter: Filter,
    plan: &Plan,
    faces: &mut [&mut [f32]],
) -> Result<()> {
    use crate::envmap::convert::latlong_to_cube::try_resample_into;
    let fused = fused_kernels();
    if let Some(r) = try_resample_into(src, filter, plan, fused, faces) {
        return r;
    }
    let ch = src.channels();
    plan.check(ch)?;
    let (w, h) = plan.kind.face_dims(plan.size);
    if faces.len() != plan.kind.faces() || faces.iter().any(|f| f.len() != w * h * ch) {
        return Err(crate::error::invalid!(
            "{} needs {} face buffer(s) of {w}x{h}x{ch} values",
            plan.kind.name(),
            plan.kind.faces()
        ));
    }
    // Lat-long -> sphere map or equal-area octahedral map: the same values from a fused kernel.
    if fused && crate::envmap::convert::latlong_to_square::covers(src, filter, plan) {
        return crate::envmap::convert::latlong_to_square::resample_square_into(
            src, plan, faces[0],
        );
    }
    let offsets = plan.offsets();
    let texels_per_batch = (BATCH_POINTS / offsets.len()).max(1);
    for (face, data) in faces.iter_mut().enumerate() {
        data.par_chunks_mut(w * ch)
            .enumerate()
            .for_each_init(Scratch::default, |s, (j, row)| {
                for (b, out) in row.chunks_mut(texels_per_batch * ch).enumerate() {
                    let i0 = b * texels_per_batch;
                    resample_batch(src, filter, plan, &offsets, face, i0, j, out, s);
                }
            });
    }
    Ok(())
}

/// Texels `i0..` of row `j` of `face` (as many as `out` holds, `channels` values each).
#[allow(clippy::too_many_arguments)]
fn resample_batch(
    src: &EnvView<'_>,
    filter: Filter,
    plan: &Plan,
    offsets: &[(f64, f64, f64)],
    face: usize,
    i0: usize,
    j: usize,
    out: &mut [f32],
    s: &mut Scratch,
) {
    let ch = src.channels();
    let dims = plan.kind.face_dims(plan.size);
    let texels = out.len() / ch;
    let n = offsets.len();
    let m = texels * n;
    s.px.resize(m, 0.0);
    s.py.resize(m, 0.0);
    for (t, (px, py)) in
        s.px.chunks_exact_mut(n)
            .zip(s.py.chunks_exact_mut(n))
            .enumerate()
    {
        let i = (i0 + t) as f64;
        for (k, &(ox, oy, _)) in offsets.iter().enumerate() {
            px[k] = i + ox;
            py[k] = j as f64 + oy;
        }
    }
    plan.kind
        .pixel_to_dir_batch(face, &s.px, &s.py, dims, &mut s.dirs, &mut s.ok);
    if plan.view != DMat3::IDENTITY {
        rotate_batch(&plan.view, &mut s.dirs, &s.ok);
    }
    src.kind.dir_to_pixel_batch(&s.dirs, src.dims(), &mut s.pix);
    let (wx, wy) = src.kind.wrap();
    if ch == 3 {
        // One monomorphised loop per filter and wrap-mode pair.
        macro_rules! go {
            ($($f:pat, $x:pat, $y:pat => $n:literal, $rx:literal, $ry:literal;)*) => {
                match (filter, wx, wy) {
                    $(($f, $x, $y) => {
                        return accumulate3::<$n, $rx, $ry>(src, filter, plan, offsets, face, i0, j, out, s)
                    })*
                }
            };
        }
        use Filter::{Bilinear, Nearest};
        use Wrap::{Clamp, Repeat};
        go! {
            Bilinear, Repeat, Clamp => false, true, false;
            Bilinear, Clamp, Clamp => false, false, false;
            Bilinear, Repeat, Repeat => false, true, true;
            Bilinear, Clamp, Repeat => false, false, true;
            Nearest, Repeat, Clamp => true, true, false;
            Nearest, Clamp, Clamp => true, false, false;
            Nearest, Repeat, Repeat => true, true, true;
            Nearest, Clamp, Repeat => true, false, true;
        }
    }
    s.px_val.resize(ch, 0.0);
    s.acc.resize(ch, 0.0);
    for (t, dst) in out.chunks_exact_mut(ch).enumerate() {
        s.acc.fill(0.0);
        let mut total = 0.0;
        for (k, &(_, _, wt)) in (t * n..(t + 1) * n).zip(offsets) {
            if !s.ok[k] {
                continue;
            }
            total += wt;
            if s.pix.ok[k] {
                let img = src.faces[s.pix.face[k]];
                let (x, y) = (s.pix.x[k], s.pix.y[k]);
                match filter {
                    Filter::Bilinear => img.bilinear(x, y, wx, wy, &mut s.px_val),
                    Filter::Nearest => img.bilinear(x.round(), y.round(), wx, wy, &mut s.px_val),
                }
                for (a, &v) in s.acc.iter_mut().zip(&s.px_val) {
                    *a += wt * f64::from(v);
                }
            }
        }
        finish(
            src,
            filter,
            plan,
            face,
            i0 + t,
            j,
            total,
            &s.acc,
            dst,
            &mut s.fill,
        );
    }
}

/// One fetch of [`accumulate3`]: a function rather than a closure so that it can be forced
/// inline (a closure called from two loops was left out of line).
#[allow(clippy::inline_always)]
#[inline(always)]
fn fetch_at<const NEAREST: bool>(img: &ImageView<'_>, x: f64, y: f64, w: (Wrap, Wrap)) -> [f32; 3] {
    if NEAREST {
        img.bilinear3(x.round(), y.round(), w.0, w.1)
    } else {
        img.bilinear3(x, y, w.0, w.1)
    }
}

/// The fetches and sums of [`resample_batch`] for 3 channels: [`ImageView::bilinear3`]
/// inlined with the wrap modes as constants (`RX`, `RY`: repeat, else clamp), `NEAREST`
/// rounding the coordinates first, sums in `[f64; 3]`.
#[allow(clippy::too_many_arguments)]
fn accumulate3<const NEAREST: bool, const RX: bool, const RY: bool>(
    src: &EnvView<'_>,
    filter: Filter,
    plan: &Plan,
    offsets: &[(f64, f64, f64)],
    face: usize,
    i0: usize,
    j: usize,
    out: &mut [f32],
    s: &mut Scratch,
) {
    let wrap = |r: bool| if r { Wrap::Repeat } else { Wrap::Clamp };
    let fill = &mut s.fill;
    let (wx, wy) = (wrap(RX), wrap(RY));
    let n = offsets.len();
    let m = out.len() / 3 * n;
    let (ok, pok) = (&s.ok[..m], &s.pix.ok[..m]);
    let (pf, px, py) = (&s.pix.face[..m], &s.pix.x[..m], &s.pix.y[..m]);
    let single = src.faces.len() == 1;
    let img0 = src.faces[0];
    macro_rules! fetch {
        ($k:expr) => {{
            let k = $k;
            let img = if single { &img0 } else { &src.faces[pf[k]] };
            fetch_at::<NEAREST>(img, px[k], py[k], (wx, wy))
        }};
    }
    if n == 1 && offsets[0].2 == 1.0 {
        // One point of weight 1 a texel (k = 1): the sum is `1 · v`, its total 1, and
        // `(1 · v) · (1/1)` rounds back to `v` exactly, so the value is stored as fetched.
        for (k, dst) in out.chunks_exact_mut(3).enumerate() {
            if !ok[k] {
                finish(
                    src,
                    filter,
                    plan,
                    face,
                    i0 + k,
                    j,
                    0.0,
                    &[0.0; 3],
                    dst,
                    fill,
                );
            } else if pok[k] {
                dst.copy_from_slice(&fetch!(k));
            } else {
                dst.fill(0.0);
            }
        }
        return;
    }
    for (t, dst) in out.chunks_exact_mut(3).enumerate() {
        let mut acc = [0.0_f64; 3];
        let mut total = 0.0;
        for (k, &(_, _, wt)) in (t * n..(t + 1) * n).zip(offsets) {
            if !ok[k] {
                continue;
            }
            total += wt;
            if pok[k] {
                let v = fetch!(k);
                for c in 0..3 {
                    acc[c] += wt * f64::from(v[c]);
                }
            }
        }
        finish(src, filter, plan, face, i0 + t, j, total, &acc, dst, fill);
    }
}

/// Writes texel (i, j) of `face` from its weighted sums `acc` and total weight, or, when
/// none of its points showed a direction, from the fallback direction (as [`build`] does).
#[allow(clippy::too_many_arguments)]
#[inline]
pub(crate) fn finish(
    src: &EnvView<'_>,
    filter: Filter,
    plan: &Plan,
    face: usize,
    i: usize,
    j: usize,
    total: f64,
    acc: &[f64],
    dst: &mut [f32],
    fill: &mut Fill,
) {
    if total > 0.0 {
        let r = 1.0 / total; // as in build
        for (o, &a) in dst.iter_mut().zip(acc) {
            *o = (a * r) as f32;
        }
    } else if let Some(d) = plan.fallback(face, i, j) {
        if !fill.lookup(src, filter, d, dst) {
            dst.fill(0.0);
        }
    }
}

/// `view · d` for the batch's directions in place, with glam's arithmetic (column by column,
/// left to right); placeholders (`!ok`) stay `-Z`.
pub(crate) fn rotate_batch(view: &DMat3, d: &mut Dirs, ok: &[bool]) {
    let n = d.len();
    let (xs, ys, zs) = (&mut d.x[..n], &mut d.y[..n], &mut d.z[..n]);
    let ok = &ok[..n];
    let (c0, c1, c2) = (view.x_axis, view.y_axis, view.z_axis);
    for i in 0..n {
        let (x, y, z) = (xs[i], ys[i], zs[i]);
        let rx = c0.x * x + c1.x * y + c2.x * z;
        let ry = c0.y * x + c1.y * y + c2.y * z;
        let rz = c0.z * x + c1.z * y + c2.z * z;
        xs[i] = if ok[i] { rx } else { 0.0 };
        ys[i] = if ok[i] { ry } else { 0.0 };
        zs[i] = if ok[i] { rz } else { -1.0 };
    }
}

/// Resamples the lat-long `env` into a `size`×`size` sphere map made for a viewer whose
/// eye→world rotation is `view` (columns: eye x, y, z in world; identity = a camera looking
/// down world -Z with +Y up), with `samples`×`samples` stratified samples per texel, box
/// filter, bilinear source lookups.
pub fn latlong_to_spheremap(
    env: &ImageView<'_>,
    size: usize,
    samples: usize,
    view: DMat3,
) -> Result<Image> {
    let src = EnvView::new(Kind::LatLongMitsuba, vec![*env])?;
    let plan = Plan {
        kind: Kind::SphereGl,
        size,
        samples,
        recon: Recon::Box,
        view,
    };
    let mut m = resample(&src, Filter::Bilinear, &plan)?;
    Ok(m.faces.remove(0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envmap::param::latlong_mitsuba::latlong_dir;
    use crate::envmap::param::sphere_gl::spheremap_lookup;

    /// A smooth environment: value = the direction's x, y, z mapped to [0, 1].
    fn direction_env(w: usize, h: usize) -> Image {
        let mut img = Image::zeros(w, h, 3).unwrap();
        for j in 0..h {
            for i in 0..w {
                let u = (i as f64 + 0.5) / w as f64;
                let v = j as f64 / (h as f64 - 1.0);
                let d = latlong_dir([u, v]).unwrap();
                let o = (j * w + i) * 3;
                for c in 0..3 {
                    img.data[o + c] = (0.5 + 0.5 * d[c]) as f32;
                }
            }
        }
        img
    }

    #[test]
    fn build_is_the_materialised_routes_weighted_mean_however_the_source_batches() {
        // A source with structure and refusals: values from the direction's components, with
        // directions of x > 0.9 refused (they count as 0), on every kind.
        let f = |d: DVec3, out: &mut [f32]| -> bool {
            for (c, o) in out.iter_mut().enumerate() {
                *o = ((c + 1) as f64 * d.x + d.y * d.z + 1.3).powi(3) as f32;
            }
            d.x <= 0.9
        };
        // The same source answering in chunks of 3, last chunk first.
        let chunky = |dirs: &[DVec3], out: &mut [f32], ok: &mut [bool]| {
            let n = dirs.len();
            for start in (0..n).step_by(3).rev() {
                for k in start..(start + 3).min(n) {
                    ok[k] = f(dirs[k], &mut out[k * 2..(k + 1) * 2]);
                }
            }
        };
        let view = DMat3::from_rotation_y(0.4) * DMat3::from_rotation_x(0.9);
        let mut refused = 0;
        for &kind in Kind::ALL {
            for (samples, recon) in [(1, Recon::Box), (2, Recon::Box), (3, Recon::Tent)] {
                for v in [DMat3::IDENTITY, view] {
                    let plan = Plan {
                        kind,
                        size: 13,
                        samples,
                        recon,
                        view: v,
                    };
                    let got = build(&plan, 2, f).unwrap();
                    let again = build_batched(&plan, 2, chunky).unwrap();
                    let (w, h) = kind.face_dims(13);
                    for (face, img) in got.faces.iter().enumerate() {
                        let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                        let ctx = format!("{kind:?} k={samples} {recon:?}");
                        assert_eq!(bits(&img.data), bits(&again.faces[face].data), "{ctx}");
                        // The materialised route (Plan::batch, Batch::accumulate): the same
                        // means, its weights normalised before the sum instead of after.
                        let b = plan.batch(face, 0..h);
                        let mut colours = vec![0.0_f32; b.dirs.len() * 2];
                        for (k, &d) in b.dirs.iter().enumerate() {
                            if !f(d, &mut colours[k * 2..k * 2 + 2]) {
                                colours[k * 2..k * 2 + 2].fill(0.0);
                                refused += 1;
                            }
                        }
                        let mut want = vec![0.0_f32; w * h * 2];
                        b.accumulate(&colours, 2, &mut want);
                        for (a, e) in img.data.iter().zip(&want) {
                            // 3e-7 relative: one f32 rounding apart at most (the two orders
                            // differ by a few f64 ulp before the rounding to f32).
                            assert!((a - e).abs() <= 3e-7 * e.abs().max(1e-30), "{ctx}: {a} {e}");
                        }
                    }
                }
            }
        }
        assert!(refused > 0);
    }

    #[test]
    fn constant_environment_gives_a_constant_map() {
        let env = Image {
            width: 8,
            height: 4,
            channels: 3,
            data: vec![0.25; 96],
        };
        let m = latlong_to_spheremap(&env.view(), 16, 2, DMat3::IDENTITY).unwrap();
        assert!(m.data.iter().all(|&v| v == 0.25));
    }

    #[test]
    fn the_map_shows_each_direction_where_the_gl_formula_says() {
        let env = direction_env(512, 256);
        let m = latlong_to_spheremap(&env.view(), 256, 2, DMat3::IDENTITY).unwrap();
        let mut out = [0.0_f32; 3];
        for d in [
            [0.0, 0.0, 1.0],
            [0.6, 0.0, 0.8],
            [0.0, 0.8, 0.6],
            [-0.48, -0.6, 0.64],
        ] {
            assert!(spheremap_lookup(&m.view(), d, &mut out));
            for c in 0..3 {
                let want = 0.5 + 0.5 * d[c];
                // 5e-3: the value changes by ~1/256 per texel of a 256² map; two resamplings.
                assert!(
                    (f64::from(out[c]) - want).abs() < 5e-3,
                    "{d:?} c{c}: {}",
                    out[c]
                );
            }
        }
    }

    #[test]
    fn a_view_frame_rotates_the_map() {
        let env = direction_env(256, 128);
        // A viewer looking down world +X: eye z (towards viewer) is world -X.
        let view = DMat3::from_cols(DVec3::Z, DVec3::Y, DVec3::NEG_X);
        let m = latlong_to_spheremap(&env.view(), 64, 1, view).unwrap();
        let centre = &m.data[(32 * 64 + 32) * 3..(32 * 64 + 32) * 3 + 3];
        // The map centre shows eye +Z = world -X: channel x ≈ 0. 0.05: a texel off centre.
        assert!(centre[0] < 0.05 && (centre[1] - 0.5).abs() < 0.05);
    }

    #[test]
    fn resampling_to_itself_converges_and_tent_is_smoother() {
        let env = direction_env(128, 64);
        let src = EnvView::new(Kind::LatLongMitsuba, vec![env.view()]).unwrap();
        for recon in [Recon::Box, Recon::Tent] {
            let plan = Plan {
                kind: Kind::LatLongMitsuba,
                size: 64,
                samples: 4,
                recon,
                view: DMat3::IDENTITY,
            };
            let m = resample(&src, Filter::Bilinear, &plan).unwrap();
            let worst = m.faces[0]
                .data
                .iter()
                .zip(&env.data)
                .skip(128 * 3) // row 0 is the pole: its texels average the polar cap.
                .take(128 * 62 * 3)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0_f32, f32::max);
            // 2e-3: the field is smooth (a linear function of the direction); averaging it
            // over a texel (box) or 2×2 texels (tent) moves a value by ~curvature·texel² ≈
            // (π/64)²/2 ≈ 1.2e-3.
            assert!(worst < 2e-3, "{recon:?}: {worst}");
        }
    }

    #[test]
    fn build_from_a_function_calls_it_in_the_source_frame() {
        // The function is +1 looking along world +X. A sphere map for a viewer looking down
        // +X has eye +Z = world -X at its centre, so the centre shows 0 and the rim (back
        // direction = world +X) shows 1.
        let view = DMat3::from_cols(DVec3::Z, DVec3::Y, DVec3::NEG_X);
        let plan = Plan {
            kind: Kind::SphereGl,
            size: 33,
            samples: 2,
            recon: Recon::Box,
            view,
        };
        let m = build(&plan, 1, |d, out| {
            out[0] = d.x.max(0.0) as f32;
            true
        })
        .unwrap();
        assert_eq!(m.faces[0].data[16 * 33 + 16], 0.0);
        // 1e-6: the outside-disk corner holds exactly the back direction's value, 1.
        assert!((m.faces[0].data[0] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn batches_reproduce_build() {
        let view = DMat3::from_cols(DVec3::Z, DVec3::Y, DVec3::NEG_X);
        for recon in [Recon::Box, Recon::Tent] {
            let plan = Plan {
                kind: Kind::SphereGl,
                size: 24,
                samples: 3,
                recon,
                view,
            };
            let f = |d: DVec3, out: &mut [f32]| {
                out[0] = (0.5 + 0.5 * d.x) as f32;
                out[1] = (d.y * d.z) as f32;
                true
            };
            let direct = build(&plan, 2, f).unwrap();
            let mut rows = vec![0.0_f32; 24 * 2 * 5];
            for r0 in (0..24).step_by(5) {
                let r1 = (r0 + 5).min(24);
                let b = plan.batch(0, r0..r1);
                let mut cols = vec![0.0_f32; b.dirs.len() * 2];
                for (k, d) in b.dirs.iter().enumerate() {
                    f(*d, &mut cols[2 * k..2 * k + 2]);
                }
                let out = &mut rows[..(r1 - r0) * 24 * 2];
                b.accumulate(&cols, 2, out);
                let want = &direct.faces[0].data[r0 * 48..r1 * 48];
                for (a, w) in out.iter().zip(want) {
                    // 1e-6: the same weighted sums in a different association order (the
                    // batch divides the weights first), rounded to f32.
                    assert!(
                        (a - w).abs() < 1e-6,
                        "{recon:?} rows {r0}..{r1}: {a} vs {w}"
                    );
                }
            }
        }
    }

    #[test]
    fn batched_resample_matches_build_with_lookup_exactly() {
        let env = direction_env(64, 32);
        let src = EnvView::new(Kind::LatLongMitsuba, vec![env.view()]).unwrap();
        let view = DMat3::from_rotation_y(0.3) * DMat3::from_rotation_x(-0.7);
        for &kind in Kind::ALL {
            for (recon, k, filter) in [
                (Recon::Box, 1, Filter::Bilinear),
                (Recon::Box, 3, Filter::Nearest),
                (Recon::Tent, 2, Filter::Bilinear),
            ] {
                for view in [DMat3::IDENTITY, view] {
                    let plan = Plan {
                        kind,
                        size: 12,
                        samples: k,
                        recon,
                        view,
                    };
                    let want = build(&plan, 3, |d, out| src.lookup(d, filter, out)).unwrap();
                    let got = resample(&src, filter, &plan).unwrap();
                    let upright = kind == Kind::CubeGl
                        && (k, filter, view) == (1, Filter::Bilinear, DMat3::IDENTITY);
                    if upright {
                        // The unrotated cube's own kernel (cube_upright), within f32 rounding
                        // of build's values: 6·2⁻²⁴ of the largest value (1 here) plus 1e-8
                        // for the coordinates, as its own test derives.
                        let bound = 6.0 * 2f32.powi(-24) + 1e-8;
                        let pairs = got.faces.iter().zip(&want.faces);
                        let worst = pairs
                            .flat_map(|(a, b)| a.data.iter().zip(&b.data))
                            .fold(0.0_f32, |m, (a, b)| m.max((a - b).abs()));
                        assert!(worst <= bound, "{recon:?}: {worst:e}");
                        continue;
                    }
                    assert_eq!(got.faces, want.faces, "{kind:?} {recon:?} k={k} {filter:?}");
                }
            }
        }
    }

    #[test]
    fn outside_texels_hold_the_back_direction_and_bad_sizes_fail() {
        let env = direction_env(64, 32);
        let m = latlong_to_spheremap(&env.view(), 16, 1, DMat3::IDENTITY).unwrap();
        // Corner texel: outside the disk, world -Z → channel z ≈ 0.
        assert!(m.data[2] < 0.05);
        assert!(latlong_to_spheremap(&env.view(), 0, 1, DMat3::IDENTITY).is_err());
        assert!(latlong_to_spheremap(&env.view(), 1 << 20, 1, DMat3::IDENTITY).is_err());
        assert!(latlong_to_spheremap(&env.view(), 16, 0, DMat3::IDENTITY).is_err());
    }
}
