//! The prefiltered sphere map as the picture of a rough ball: each texel the rough
//! conductor's true lobe for the texel's own normal and the map's viewer, without the split
//! sum's `N = V = R` assumption.
//!
//! # Why a sphere map can hold the true lobe (written once here)
//! A sphere map is made for one viewer, `+Z` of its eye frame: texel `R` (its direction,
//! [`crate::envmap::param::sphere_gl`]) is where a mirror ball seen along `-Z` reflects `R`, at
//! the ball's point of normal `n = normalize(R + ẑ)`. So every texel has one normal and one
//! view, `μ = n·ẑ`, and the lobe `f(ẑ, l) cosθl` of that pair can be integrated exactly: the
//! texel then shows what a photograph of a ball of the material shows (the seed's capture
//! route, for a glossy ball), and a render that looks it up by the reflection vector, as
//! `spheremap-pixel` does, gets the lobe centred, stretched and shadowed as it is at that
//! view instead of the `N = V = R` lobe of [`super`]'s split sum. What it still assumes: the
//! hit's view is the map's (exact for an orthographic view of a sphere; a perspective view
//! or another shape sees other `(n, v)` pairs for the same `R`).
//!
//! # The value
//! `B(R) = E(μ) · Σ_k w_k L(l_k) / Σ_k w_k`, with `l_k` drawn by the BSDF's own sampling for
//! `wi = ẑ` about `n` (GGX visible normals, Beckmann `D cosθ`, [`Microfacet::sample`]) from
//! the `m`-point Hammersley set, `w_k = f cosθl / pdf` (Fresnel 1), each read from the source
//! at the mip level of its density as in [`super`] (filtered importance sampling), and
//! `E(μ)` the albedo curve ([`super::dfg`]): the ratio estimator with the albedo the render
//! would otherwise multiply in, so a constant environment gives exactly `c·E(μ)` (the white
//! furnace) and the render's scale is 1 ([`super::dfg::AlbedoCurve::unit`]). A texel whose
//! samples all fall below the horizon (μ → 0, the disk's edge) reads the source in `R`
//! itself. The back direction `R = -ẑ` (the rim, where every texel outside the disk is
//! filled from) has no single normal: it gets `E(0)·L(-ẑ)`, evaluated once.
//!
//! # Evaluation
//! A texel's lobe depends on its μ, i.e. on its distance from the map's centre, so the
//! samples (directions in the normal's frame, weights, levels) are shared only by the texels
//! of one orbit of the square's symmetries, the up to eight texels `(±a, ±b)`, `(±b, ±a)`
//! about the centre, which have the same μ to the bit: at one point per texel the map is
//! built orbit by orbit ([`by_orbits`]), the samples drawn once and turned into each texel's
//! frame for its reads; with more points per texel, point by point ([`by_points`]). Across
//! all texels only the Hammersley points are shared ([`Points`]). The levels come from
//! [`Source::level_fast`]; a sample denser than the source's finest texel (the callers size
//! the source for the `N = V = R` lobe, [`Source::for_lobe`]; a grazing view's lobe can be
//! denser) reads level 0. For GGX and an RGB source a texel's samples go [`LANES`] at a time
//! ([`Ball::value_rgb`]: the sampling without branches, the reads gathered from the levels in
//! one buffer, [`LevelAtlas`]), with the bits of one sample at a time ([`Ball::value`],
//! which `SPHEREMAP_GENERIC_KERNELS=1` selects, as for the other prefilters).

use crate::envmap::convert::resample::{build, fused_kernels, Plan, Recon};
use crate::envmap::param::{Kind, Parametrization};
use crate::envmap::prefilter::dfg::AlbedoCurve;
use crate::envmap::prefilter::source::pixel_at;
use crate::envmap::prefilter::{check_samples, Source};
use crate::envmap::EnvMap;
use crate::error::{invalid, Result};
use crate::image::lanes::LevelAtlas;
use crate::image::Image;
use crate::math::microfacet::{Distribution, Microfacet};
use crate::math::onb::Onb;
use crate::math::rng::hammersley;
use crate::math::simd::Level;
use glam::DVec3;

/// The Hammersley points of a map's samples, the parts of GGX's visible-normal sampling that
/// do not depend on the view (Heitz 2018, listing 1, as [`Microfacet::sample_normal`]): the
/// disk point `(p1, p2)` and `sqrt(1 - p1²)`, once per build instead of once per texel.
struct Points {
    p: Vec<[f64; 3]>,
}

impl Points {
    fn new(m: usize) -> Points {
        let p = (0..m)
            .map(|k| {
                let u = hammersley(k, m);
                let r = u[0].sqrt();
                let phi = std::f64::consts::TAU * u[1];
                let p1 = r * phi.cos();
                [p1, r * phi.sin(), (1.0 - p1 * p1).max(0.0).sqrt()]
            })
            .collect();
        Points { p }
    }
}

/// What one texel's samples share: the lobe, its albedo curve, the points, the source.
struct Ball<'a> {
    source: &'a Source,
    mf: Microfacet,
    curve: &'a AlbedoCurve,
    points: Points,
    /// The source's levels in one buffer (RGB sources) and their
    /// [`crate::envmap::filter::mip::MipMap::to_level`] factors, for [`Ball::value_rgb`].
    atlas: Option<LevelAtlas>,
    /// [`fused_kernels`], read once per build (not per texel: it reads the environment).
    lanes: bool,
}

impl<'a> Ball<'a> {
    fn new(source: &'a Source, mf: Microfacet, curve: &'a AlbedoCurve, m: usize) -> Self {
        Ball {
            source,
            mf,
            curve,
            points: Points::new(m),
            atlas: (source.channels() == 3 && mf.dist == Distribution::Ggx)
                .then(|| LevelAtlas::new(&source.levels())),
            lanes: fused_kernels(),
        }
    }

    /// The texel's value by [`Ball::value_rgb`] where it applies (GGX, RGB), else
    /// [`Ball::value`].
    fn eval(&self, d: DVec3, v: DVec3, out: &mut [f32]) {
        if self.atlas.is_some() && self.lanes {
            self.value_rgb(d, v, out);
        } else {
            self.value(d, v, out);
        }
    }
}

impl Ball<'_> {
    /// `m` samples of the lobe for `wi` (local frame, `wi.y = 0`, `wi.z > 0`): calls
    /// `f(wo, pdf, weight)` for each above the horizon. GGX: [`Microfacet::sample`]'s
    /// directions with the view-only parts hoisted, and its `f cos / pdf` in closed form
    /// (`G1(wo)`: the visible-normal density is `G1(wi) D / (4 wi.z)` in `wo`); Beckmann:
    /// [`Microfacet::sample`] and [`Microfacet::eval`] themselves.
    fn samples(&self, wi: DVec3, mut f: impl FnMut(DVec3, f64, f64)) {
        let (mf, m) = (&self.mf, self.points.p.len());
        if mf.dist == Distribution::Beckmann {
            for k in 0..m {
                if let Some((wo, pdf)) = mf.sample(wi, hammersley(k, m)) {
                    f(wo, pdf, mf.eval(wi, wo) / pdf);
                }
            }
            return;
        }
        let (a, lobe) = (mf.alpha, Lobe::new(mf, wi));
        for &[p1, p2, q] in &self.points.p {
            let (h, c, wo) = lobe_sample(&lobe, a, p1, p2, q);
            if c <= 0.0 || wo.z <= 0.0 {
                continue;
            }
            let pdf = lobe.pdf_scale * ggx_d(&lobe.d, h);
            if pdf > 0.0 && pdf.is_finite() {
                f(wo, pdf, ggx_g1(a, wo, h));
            }
        }
    }

    /// The texel-independent half of [`Ball::value`] for the view `wi` (see [`Local`]): the
    /// samples with a positive finite weight, in their order, each with its level.
    fn local(&self, wi: DVec3, out: &mut Local) {
        out.clear();
        let m = self.points.p.len();
        if wi.z > 0.0 {
            self.samples(wi, |wo, pdf, w| {
                if w > 0.0 && w.is_finite() {
                    out.push((wo, self.source.level_fast(pdf, m), w));
                }
            });
        }
    }

    /// The ball's value (module docs) for the texel of world direction `d` (unit), viewer
    /// `v` (unit, world), into `out`.
    fn value(&self, d: DVec3, v: DVec3, out: &mut [f32]) {
        let Some(fr) = Frame::new(d, v) else {
            // R = -v: no single normal (the rim). Its limit μ = 0.
            let ch = self.source.channels();
            let (mut acc, mut px) = ([0.0_f64; 4], [0.0_f32; 4]);
            self.source.add(d, 0.0, 1.0, &mut acc[..ch], &mut px[..ch]);
            let e = self.curve.at(0.0);
            for (o, a) in out.iter_mut().zip(&acc[..ch]) {
                *o = (e * a) as f32;
            }
            return;
        };
        let mut loc = Local::new();
        self.local(fr.wi, &mut loc);
        self.value_at(&fr, d, &loc, out);
    }

    /// The texel-dependent half of [`Ball::value`]: the samples `loc` of the texel's view
    /// (its [`Ball::local`]) turned into its frame `fr` and read from the source; with none,
    /// the source in the texel's direction `d` itself.
    fn value_at(&self, fr: &Frame, d: DVec3, loc: &Local, out: &mut [f32]) {
        let source = self.source;
        let ch = source.channels();
        let mut acc = [0.0_f64; 4];
        let mut px = [0.0_f32; 4];
        let mut total = 0.0;
        for &(wo, lod, w) in loc {
            let l = fr.x * wo.x + fr.y * wo.y + fr.n * wo.z;
            source.add(l, lod, w, &mut acc[..ch], &mut px[..ch]);
            total += w;
        }
        if total <= 0.0 {
            acc = [0.0; 4];
            source.add(d, 0.0, 1.0, &mut acc[..ch], &mut px[..ch]);
            total = 1.0;
        }
        let e = self.curve.at(fr.wi.z);
        for (o, a) in out.iter_mut().zip(&acc[..ch]) {
            *o = (e * a / total) as f32;
        }
    }
}

/// A view's samples for [`Ball::value_at`]: `(wo, level, weight)`.
type Local = Vec<(DVec3, f64, f64)>;

/// Samples evaluated side by side by [`Ball::value_rgb`].
const LANES: usize = 16;

/// A GGX texel's lobe, the parts its samples share (see [`Ball::samples`]).
#[derive(Clone, Copy)]
struct Lobe {
    wi: DVec3,
    vh: DVec3,
    t1: DVec3,
    t2v: DVec3,
    s: f64,
    /// The visible-normal density's factor, `G1(wi) / (4 wi.z)`: `pdf = pdf_scale · D(h)`.
    pdf_scale: f64,
    /// GGX's `1/α²` and `1/(π α²)`, for [`ggx_d`].
    d: GgxD,
}

impl Lobe {
    /// The shared parts for `wi` (local frame, `wi.y = 0`, `wi.z > 0`) of GGX `mf`: Heitz's
    /// stretched view and its tangents ([`Microfacet::sample_normal`]), and `G1(wi)`.
    fn new(mf: &Microfacet, wi: DVec3) -> Lobe {
        let vh = DVec3::new(mf.alpha * wi.x, 0.0, wi.z).normalize();
        let t1 = if vh.x > 0.0 { DVec3::Y } else { DVec3::X };
        Lobe {
            wi,
            vh,
            t1,
            t2v: vh.cross(t1),
            s: 0.5 * (1.0 + vh.z),
            // G1(wi, h) for any h with wi·h > 0 (checked per sample): Smith's G1 depends on
            // h only through that sign.
            pdf_scale: mf.g1(wi, wi) / (4.0 * wi.z),
            d: GgxD::new(mf.alpha),
        }
    }
}

/// The constants of GGX's `D` for one roughness `α` (so a sample divides once).
#[derive(Clone, Copy)]
struct GgxD {
    inv_a2: f64,
    inv_pi_a2: f64,
}

impl GgxD {
    fn new(a: f64) -> GgxD {
        let a2 = a * a;
        GgxD {
            inv_a2: 1.0 / a2,
            inv_pi_a2: 1.0 / (std::f64::consts::PI * a2),
        }
    }
}

/// A texel's local frame: its normal `n = normalize(R + v)` as +Z, the view in the x-z plane
/// (`x` its tangential part), and the view there, `wi = (v·x, 0, μ)`.
struct Frame {
    n: DVec3,
    x: DVec3,
    y: DVec3,
    wi: DVec3,
}

impl Frame {
    /// The frame of the texel of direction `d` for the viewer `v` (both unit, world), or
    /// `None` at `d = -v` (the rim: no single normal).
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn new(d: DVec3, v: DVec3) -> Option<Frame> {
        let n = (d + v).try_normalize()?;
        let mu = n.dot(v).clamp(0.0, 1.0);
        let x = (v - mu * n)
            .try_normalize()
            .unwrap_or_else(|| Onb::new(n).s);
        let wi = DVec3::new(v.dot(x).max(0.0), 0.0, mu);
        Some(Frame {
            n,
            x,
            y: n.cross(x),
            wi,
        })
    }
}

/// A view's samples for [`Ball::value_rgb_at`], [`LANES`] at a time (the first `k` real, the
/// rest copies of the first with weight 0): each one's `wo` (local), its weight (0 below the
/// horizon) and its two level reads (levels and weights, [`Source`]'s split rule).
#[derive(Clone, Copy)]
struct Chunk {
    k: usize,
    wo: [[f64; LANES]; 3],
    w: [f64; LANES],
    lv: [[f64; LANES]; 2],
    wl: [[f64; LANES]; 2],
}

impl Ball<'_> {
    /// [`Ball::value`] for a GGX lobe and an RGB source, [`LANES`] samples side by side:
    /// the same operations on every sample in the same order (a sample below the horizon is
    /// computed and given weight 0, which adds nothing), then the sums in the samples' order,
    /// so the same bits (pinned by `the_lanes_give_the_bits_of_value`).
    fn value_rgb(&self, d: DVec3, v: DVec3, out: &mut [f32]) {
        match Level::detect() {
            Level::Baseline => self.value_rgb_impl(d, v, out),
            // SAFETY: Level::detect chose these levels only where the CPU has them.
            #[cfg(target_arch = "x86_64")]
            Level::Avx2 => unsafe { self.value_rgb_avx2(d, v, out) },
            #[cfg(target_arch = "x86_64")]
            Level::Avx512 => unsafe { self.value_rgb_avx512(d, v, out) },
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512vl")]
    unsafe fn value_rgb_avx512(&self, d: DVec3, v: DVec3, out: &mut [f32]) {
        self.value_rgb_impl(d, v, out);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn value_rgb_avx2(&self, d: DVec3, v: DVec3, out: &mut [f32]) {
        self.value_rgb_impl(d, v, out);
    }

    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn value_rgb_impl(&self, d: DVec3, v: DVec3, out: &mut [f32]) {
        let Some(fr) = Frame::new(d, v).filter(|f| f.wi.z > 0.0) else {
            return self.value(d, v, out);
        };
        let mut chunks = Vec::new();
        self.lanes_local(fr.wi, &mut chunks);
        if !self.value_rgb_at(&fr, &chunks, out) {
            // No sample with weight (nor, then, in Ball::local): the texel's own direction.
            self.value_at(&fr, d, &Local::new(), out);
        }
    }

    /// [`Ball::local`] for the lanes: the samples of the view `wi` (`wi.z > 0`) in
    /// [`Chunk`]s.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn lanes_local(&self, wi: DVec3, chunks: &mut Vec<Chunk>) {
        let m = self.points.p.len();
        let top = self
            .atlas
            .as_ref()
            .map_or(0, LevelAtlas::len)
            .saturating_sub(1) as f64;
        let (a, lobe) = (self.mf.alpha, Lobe::new(&self.mf, wi));
        chunks.clear();
        let mut pdf = [0.0_f64; LANES];
        for chunk in self.points.p.chunks(LANES) {
            let k = chunk.len();
            let mut c = Chunk {
                k,
                wo: [[0.0; LANES]; 3],
                w: [0.0; LANES],
                lv: [[0.0; LANES]; 2],
                wl: [[0.0; LANES]; 2],
            };
            for i in 0..LANES {
                let [p1, p2, q] = chunk[if i < k { i } else { 0 }];
                let (h, cc, wo) = lobe_sample(&lobe, a, p1, p2, q);
                let p = lobe.pdf_scale * ggx_d(&lobe.d, h);
                let ok = i < k && cc > 0.0 && wo.z > 0.0 && p > 0.0 && p.is_finite();
                let g = ggx_g1(a, wo, h);
                let wt = if ok && g > 0.0 && g.is_finite() {
                    g
                } else {
                    0.0
                };
                c.w[i] = wt;
                pdf[i] = if wt > 0.0 { p } else { 1.0 };
                (c.wo[0][i], c.wo[1][i], c.wo[2][i]) = (wo.x, wo.y, wo.z);
            }
            for i in 0..LANES {
                let lod = self.source.level_fast(pdf[i], m);
                // Source::split's rule: one read, or two blended.
                let l0 = lod.floor();
                let t = lod - l0;
                let two = t > 0.0 && l0 < top;
                c.lv[0][i] = l0;
                c.lv[1][i] = if two { l0 + 1.0 } else { l0 };
                c.wl[0][i] = if two { c.w[i] * (1.0 - t) } else { c.w[i] };
                c.wl[1][i] = if two { c.w[i] * t } else { 0.0 };
            }
            chunks.push(c);
        }
    }

    /// [`Ball::value_at`] for the lanes: the view's `chunks` in the texel's frame `fr`, read
    /// from the levels. `false` (and `out` untouched) when no sample has weight: the caller
    /// then reads the texel's own direction, as [`Ball::value_at`] does.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn value_rgb_at(&self, fr: &Frame, chunks: &[Chunk], out: &mut [f32]) -> bool {
        let Some(atlas) = &self.atlas else {
            return false;
        };
        let n0 = self.source.dims();
        let mut acc = [0.0_f64; 3];
        let mut total = 0.0;
        let (mut px, mut py) = ([0.0_f64; LANES], [0.0_f64; LANES]);
        let mut rgb = [[[0.0_f32; LANES]; 3]; 2];
        for c in chunks {
            for i in 0..LANES {
                let wo = DVec3::new(c.wo[0][i], c.wo[1][i], c.wo[2][i]);
                let l = fr.x * wo.x + fr.y * wo.y + fr.n * wo.z;
                let q = pixel_at(l, n0);
                (px[i], py[i]) = (q.x, q.y);
            }
            for r in 0..2 {
                let [rr, gg, bb] = &mut rgb[r];
                atlas.bilinear3(&c.lv[r], &px, &py, rr, gg, bb);
            }
            for i in 0..c.k {
                if c.w[i] > 0.0 {
                    for r in 0..2 {
                        if r == 0 || c.wl[1][i] > 0.0 {
                            for ch in 0..3 {
                                acc[ch] += c.wl[r][i] * f64::from(rgb[r][ch][i]);
                            }
                        }
                    }
                    total += c.w[i];
                }
            }
        }
        if total <= 0.0 {
            return false;
        }
        let e = self.curve.at(fr.wi.z);
        for (o, a) in out.iter_mut().zip(&acc) {
            *o = (e * a / total) as f32;
        }
        true
    }

    /// The values of the texels `members` (frames and directions) that share the view `wi`
    /// (`wi.z > 0`: a [`ball_map`] orbit), into `outs`: the view's samples once, then each
    /// texel's reads. Each texel gets the bits [`Ball::value_at`] or [`Ball::value_rgb_at`]
    /// give it alone (the samples depend on `wi` only).
    fn orbit(&self, wi: DVec3, members: &[Member], s: &mut Scratch, outs: &mut [Out]) {
        if self.atlas.is_some() && self.lanes {
            match Level::detect() {
                Level::Baseline => self.orbit_rgb_impl(wi, members, s, outs),
                // SAFETY: Level::detect chose these levels only where the CPU has them.
                #[cfg(target_arch = "x86_64")]
                Level::Avx2 => unsafe { self.orbit_rgb_avx2(wi, members, s, outs) },
                #[cfg(target_arch = "x86_64")]
                Level::Avx512 => unsafe { self.orbit_rgb_avx512(wi, members, s, outs) },
            }
            return;
        }
        let ch = self.source.channels();
        self.local(wi, &mut s.local);
        for ((fr, d), o) in members.iter().zip(outs) {
            self.value_at(fr, *d, &s.local, &mut o[..ch]);
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512vl")]
    unsafe fn orbit_rgb_avx512(&self, wi: DVec3, m: &[Member], s: &mut Scratch, o: &mut [Out]) {
        self.orbit_rgb_impl(wi, m, s, o);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn orbit_rgb_avx2(&self, wi: DVec3, m: &[Member], s: &mut Scratch, o: &mut [Out]) {
        self.orbit_rgb_impl(wi, m, s, o);
    }

    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn orbit_rgb_impl(&self, wi: DVec3, members: &[Member], s: &mut Scratch, outs: &mut [Out]) {
        self.lanes_local(wi, &mut s.chunks);
        for ((fr, d), o) in members.iter().zip(outs) {
            if !self.value_rgb_at(fr, &s.chunks, &mut o[..3]) {
                self.value_at(fr, *d, &Local::new(), &mut o[..3]);
            }
        }
    }
}

/// A texel of an orbit: its frame and its direction (world).
type Member = (Frame, DVec3);
/// A texel's value, its first `channels` entries.
type Out = [f32; 4];

/// A worker's buffers for [`Ball::orbit`].
#[derive(Default)]
struct Scratch {
    local: Local,
    chunks: Vec<Chunk>,
}

/// One GGX visible-normal sample for the texel's `lobe` from the point `(p1, p2, q)`
/// ([`Points`]): the microfacet normal `h`, `wi·h` and the reflected `wo`, for
/// [`Ball::samples`] and [`Ball::value_rgb`] alike.
#[allow(clippy::inline_always)]
#[inline(always)]
fn lobe_sample(lobe: &Lobe, a: f64, p1: f64, p2: f64, q: f64) -> (DVec3, f64, DVec3) {
    let p2 = (1.0 - lobe.s) * q + lobe.s * p2;
    let nh = p1 * lobe.t1 + p2 * lobe.t2v + (1.0 - p1 * p1 - p2 * p2).max(0.0).sqrt() * lobe.vh;
    let h = DVec3::new(a * nh.x, a * nh.y, nh.z.max(0.0)).normalize();
    let c = lobe.wi.dot(h);
    (h, c, 2.0 * c * h - lobe.wi)
}

/// [`Microfacet::d`] for GGX (its constants `k`), without branches and with one division:
/// `D = 1/(π α² t²)`, `t = (x² + y²)/α² + c²` (to a few ulps of `Microfacet::d`).
#[allow(clippy::inline_always)]
#[inline(always)]
fn ggx_d(k: &GgxD, m: DVec3) -> f64 {
    let c = m.z;
    let t = (m.x * m.x + m.y * m.y) * k.inv_a2 + c * c;
    let r = k.inv_pi_a2 / (t * t);
    if c > 0.0 && r * c > 1e-20 {
        r
    } else {
        0.0
    }
}

/// [`Microfacet::g1`] for GGX of roughness `a`, without branches and with one division:
/// Smith's `2/(1 + √(1 + α² tan²θ))` as `2|c|/(|c| + √(c² + α² s²))` (`c = v.z`, `s²` its
/// tangential part; the same function for `c ≠ 0`, 0 at `c = 0` where `tan θ` is infinite).
#[allow(clippy::inline_always)]
#[inline(always)]
fn ggx_g1(a: f64, v: DVec3, m: DVec3) -> f64 {
    let xy = a * a * (v.x * v.x + v.y * v.y);
    let c = v.z.abs();
    let g = 2.0 * c / (c + (v.z * v.z + xy).sqrt());
    let g = if xy == 0.0 { 1.0 } else { g };
    if v.dot(m) * v.z <= 0.0 {
        0.0
    } else {
        g
    }
}

/// The ball sphere map (module docs) of the rough conductor `mf` with its albedo curve
/// `curve`, `m` samples per texel point reading `source`, for `plan` (a sphere map: its
/// `view` the eye→world rotation it is made for; `plan.samples`² box points per texel).
pub fn ball_map(
    source: &Source,
    mf: Microfacet,
    curve: &AlbedoCurve,
    m: usize,
    plan: &Plan,
) -> Result<EnvMap> {
    check_samples(m)?;
    if plan.kind != Kind::SphereGl {
        return Err(invalid!(
            "the ball form is a sphere map's (each texel one normal and one view), not {}",
            plan.kind.name()
        ));
    }
    let ch = source.channels();
    if ch > 4 {
        return Err(invalid!("prefiltered maps take 1 to 4 channels, got {ch}"));
    }
    let ball = Ball::new(source, mf, curve, m);
    let v = (plan.view * DVec3::Z).normalize();
    // The back direction, which the resampling fills a fifth of the texels from: once.
    let back = -v;
    let mut back_value = [0.0_f32; 4];
    ball.eval(back, v, &mut back_value[..ch]);
    if plan.samples == 1 && plan.recon == Recon::Box {
        return by_orbits(&ball, plan, &back_value[..ch]);
    }
    by_points(&ball, plan, v, &back_value[..ch])
}

/// [`ball_map`] through the resampling's texel points ([`build`]): each point's frame from
/// its direction ([`Frame::new`]) and the viewer `v`; `back_value` the back direction's.
fn by_points(ball: &Ball<'_>, plan: &Plan, v: DVec3, back_value: &[f32]) -> Result<EnvMap> {
    let back = -v;
    build(plan, back_value.len(), |d, out| {
        let Some(d) = d.try_normalize() else {
            return false;
        };
        if (d - back).length_squared() < 1e-24 {
            out.copy_from_slice(back_value);
        } else {
            ball.eval(d, v, out);
        }
        true
    })
}

/// [`ball_map`] at one point per texel (its centre), texel orbit by texel orbit.
///
/// Texel `(i, j)`'s disk point is `(s, t) = (a/n, b/n)` with the integers `a = 2i + 1 - n`,
/// `b = n - 2j - 1` (the sphere map's pixel rule, [`crate::envmap::param::sphere_gl`]'s
/// `pixel_to_dir`), so the eight texels `(±a, ±b)`, `(±b, ±a)` have the same `r² = s² + t²`
/// to the bit, hence the same `μ = √(1 - r²)`, the same view `wi = (r, 0, μ)` in their
/// normal's frame, and the same lobe samples: those are drawn once per orbit
/// ([`Ball::orbit`]) and only the reads are per texel. In the eye frame the texel's normal is
/// `(s, t, μ)` and the view's tangential direction `(-μs/r, -μt/r, r)` (what [`Frame::new`]
/// computes from its direction, in closed form); both go to the world by the plan's view.
/// A texel's value is the same whichever orbit member computes it. Texels at or outside the
/// disk's edge (`r² ≥ 1`) get the back direction's value, as the resampling fills them.
fn by_orbits(ball: &Ball<'_>, plan: &Plan, back_value: &[f32]) -> Result<EnvMap> {
    use rayon::prelude::*;
    let (n, ch) = (plan.size as i64, back_value.len());
    let mut img = Image::zeros(plan.size, plan.size, ch)?;
    // Orbit representatives (a, b), a ≥ b ≥ 0, among the numerators 2i + 1 - n.
    let pos: Vec<i64> = (0..n).map(|i| 2 * i + 1 - n).filter(|&a| a >= 0).collect();
    let reps: Vec<(i64, i64)> = pos
        .iter()
        .flat_map(|&a| pos.iter().filter(move |&&b| b <= a).map(move |&b| (a, b)))
        .collect();
    let orbits: Vec<Orbit> = reps
        .par_iter()
        .map_init(
            || (Scratch::default(), Vec::with_capacity(8)),
            |(s, members), &(a, b)| {
                let mut res: Orbit = ([(0, [0.0; 4]); 8], 0);
                let Some(wi) = orbit_of(plan, a, b, &mut res, members) else {
                    for r in &mut res.0[..res.1] {
                        r.1[..ch].copy_from_slice(back_value);
                    }
                    return res;
                };
                let mut outs = [[0.0_f32; 4]; 8];
                ball.orbit(wi, members, s, &mut outs[..res.1]);
                for (r, o) in res.0.iter_mut().zip(&outs[..res.1]) {
                    r.1 = *o;
                }
                res
            },
        )
        .collect();
    for (o, k) in &orbits {
        for (idx, val) in &o[..*k] {
            img.data[idx * ch..(idx + 1) * ch].copy_from_slice(&val[..ch]);
        }
    }
    EnvMap::new(Kind::SphereGl, vec![img])
}

/// An orbit's texels, `(index, value)`, the first `.1` of them.
type Orbit = ([(usize, [f32; 4]); 8], usize);

/// The orbit of the numerators `(a, b)` ([`by_orbits`]) of `plan`'s map: its texels'
/// indices into `res` and, inside the disk, their frames and directions into `members` and
/// the view they share (`None` at or outside the disk's edge).
fn orbit_of(
    plan: &Plan,
    a: i64,
    b: i64,
    res: &mut Orbit,
    members: &mut Vec<Member>,
) -> Option<DVec3> {
    let (n, nf) = (plan.size as i64, plan.size as f64);
    let mut pts = [(0_i64, 0_i64); 8];
    let mut np = 0;
    for (x, y) in [(a, b), (b, a)] {
        for (sx, sy) in [(1, 1), (-1, 1), (1, -1), (-1, -1)] {
            let p = (sx * x, sy * y);
            if !pts[..np].contains(&p) {
                pts[np] = p;
                np += 1;
            }
        }
    }
    res.1 = np;
    for (r, &(x, y)) in res.0.iter_mut().zip(&pts[..np]) {
        let (i, j) = ((x + n - 1) / 2, (n - 1 - y) / 2);
        r.0 = usize::try_from(j * n + i).expect("a texel of the map");
    }
    let (s0, t0) = (a as f64 / nf, b as f64 / nf);
    let r2 = s0 * s0 + t0 * t0;
    if r2 >= 1.0 {
        return None;
    }
    let mu = (1.0 - r2).sqrt();
    let rr = r2.sqrt();
    members.clear();
    for &(x, y) in &pts[..np] {
        let (s, t) = (x as f64 / nf, y as f64 / nf);
        let nw = plan.view * DVec3::new(s, t, mu);
        let xw = if rr > 0.0 {
            plan.view * DVec3::new(-mu * s / rr, -mu * t / rr, rr)
        } else {
            Onb::new(nw).s
        };
        // pixel_to_dir's direction, rotated as the resampling rotates it.
        let d = plan.view * DVec3::new(2.0 * mu * s, 2.0 * mu * t, 1.0 - 2.0 * r2);
        let fr = Frame {
            n: nw,
            x: xw,
            y: nw.cross(xw),
            wi: DVec3::new(rr, 0.0, mu),
        };
        members.push((fr, d));
    }
    Some(DVec3::new(rr, 0.0, mu))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envmap::convert::resample::Recon;
    use crate::envmap::param::sphere_gl::sphere_uv;
    use crate::envmap::prefilter::dfg::albedo_curve;
    use crate::image::ImageView;
    use glam::DMat3;

    fn plan(size: usize, view: DMat3) -> Plan {
        Plan {
            kind: Kind::SphereGl,
            size,
            samples: 1,
            recon: Recon::Box,
            view,
        }
    }

    /// The 64² source of a 128x64 RGB panorama of hashed values `((k·mul) % modulus)·scale`
    /// (`k` the value's index): rough, so that a misplaced read shows.
    fn hashed_source(mul: usize, modulus: usize, scale: f32) -> Source {
        let data: Vec<f32> = (0..128 * 64 * 3)
            .map(|k| ((k * mul) % modulus) as f32 * scale)
            .collect();
        Source::with_size(&ImageView::new(128, 64, 3, &data).unwrap(), 64).unwrap()
    }

    /// The texel centre's normal's μ for an N² sphere map (viewer +Z): `n_z` of
    /// `normalize(R + ẑ)`, i.e. `sqrt(1 - s² - t²)` of the texel's disk point (s, t).
    fn mu_at(n: usize, i: usize, j: usize) -> Option<f64> {
        let s = (i as f64 + 0.5) / n as f64 * 2.0 - 1.0;
        let t = 1.0 - (j as f64 + 0.5) / n as f64 * 2.0;
        let r2 = s * s + t * t;
        (r2 < 1.0).then(|| (1.0 - r2).sqrt())
    }

    #[test]
    fn a_white_furnace_gives_the_albedo_at_every_texel() {
        let data = vec![1.0_f32; 64 * 32 * 3];
        let env = ImageView::new(64, 32, 3, &data).unwrap();
        let src = Source::with_size(&env, 32).unwrap();
        let view = DMat3::from_rotation_y(0.4) * DMat3::from_rotation_x(-0.2);
        for (dist, alpha) in [
            (Distribution::Ggx, 0.05),
            (Distribution::Ggx, 0.5),
            (Distribution::Beckmann, 1.0),
        ] {
            let mf = Microfacet { dist, alpha };
            let curve = albedo_curve(&mf);
            let n = 16;
            let map = ball_map(&src, mf, &curve, 32, &plan(n, view)).unwrap();
            let img = &map.faces[0];
            for j in 0..n {
                for i in 0..n {
                    let Some(mu) = mu_at(n, i, j) else { continue };
                    let want = curve.at(mu);
                    for c in 0..3 {
                        let got = f64::from(img.data[(j * n + i) * 3 + c]);
                        // 1e-6: f32 storage of E(μ) times a weighted mean of f32 ones.
                        assert!((got - want).abs() < 1e-6, "{dist:?} {alpha} ({i},{j})");
                    }
                }
            }
        }
    }

    #[test]
    fn at_the_centre_the_ball_is_the_split_sum() {
        // At the map's centre (R = ẑ) n = v = R: the split sum's assumption holds, and the
        // ball's lobe is the split sum's (the same samples: with wi = +Z the visible-normal
        // density is D cosθm, and f cos/pdf = G1(l) there), so the two agree to the f32
        // storage and the albedo curve's interpolation.
        let src = hashed_source(37, 101, 0.05);
        let mf = Microfacet {
            dist: Distribution::Ggx,
            alpha: 0.3,
        };
        let curve = albedo_curve(&mf);
        let pf = super::super::Prefilter::new(&src, super::super::Lobe::Specular(mf), 64).unwrap();
        let mut want = [0.0_f32; 3];
        pf.value(DVec3::Z, &mut want);
        let mut got = [0.0_f32; 3];
        Ball::new(&src, mf, &curve, 64).value(DVec3::Z, DVec3::Z, &mut got);
        let e = curve.at(1.0);
        for c in 0..3 {
            let w = e * f64::from(want[c]);
            // 1e-5 relative: f32 storage of both values; the samples and weights are the same.
            assert!(
                (f64::from(got[c]) - w).abs() <= 1e-5 * w.abs(),
                "{got:?} {want:?}"
            );
        }
    }

    #[test]
    fn off_centre_the_ball_matches_a_direct_integral_of_the_lobe() {
        // An environment with one bright band: L = 1 + 9·[l.x > 0.5]. The ball's texel at
        // R = normalize(0.6, 0.2, 0.3) (viewer +Z) against a brute-force midpoint integral of
        // f(ẑ, l) cosθl L(l) over the sphere in the texel's normal frame; the split sum's
        // value there (its lobe about R, times E(μ)) differs by far more.
        let (w, h) = (512, 256);
        let mut data = vec![0.0_f32; w * h * 3];
        for j in 0..h {
            for i in 0..w {
                let u = (i as f64 + 0.5) / w as f64;
                let v = j as f64 / (h - 1) as f64;
                let d = crate::envmap::param::latlong_mitsuba::latlong_dir([u, v]).unwrap();
                let val = if d[0] > 0.5 { 10.0 } else { 1.0 };
                data[(j * w + i) * 3..(j * w + i) * 3 + 3].fill(val);
            }
        }
        let env = ImageView::new(w, h, 3, &data).unwrap();
        let src = Source::new(&env).unwrap();
        for dist in [Distribution::Ggx, Distribution::Beckmann] {
            band_case(&src, dist);
        }
    }

    fn band_case(src: &Source, dist: Distribution) {
        let mf = Microfacet { dist, alpha: 0.4 };
        let curve = albedo_curve(&mf);
        let r = DVec3::new(0.6, 0.2, 0.3).normalize();
        let v = DVec3::Z;
        let n = (r + v).normalize();
        let mut got = [0.0_f32; 3];
        Ball::new(src, mf, &curve, 1024).value(r, v, &mut got);
        // The direct integral, in n's frame (x: v's tangential part).
        let mu = n.dot(v);
        let x = (v - mu * n).normalize();
        let y = n.cross(x);
        let wi = DVec3::new(v.dot(x), 0.0, mu);
        let (nt, np) = (400, 800);
        let mut s = 0.0;
        for a in 0..nt {
            let ct = (a as f64 + 0.5) / nt as f64; // cosθ, uniform: dΩ = dcosθ dφ
            let st = (1.0 - ct * ct).sqrt();
            for b in 0..np {
                let phi = std::f64::consts::TAU * (b as f64 + 0.5) / np as f64;
                let wo = DVec3::new(st * phi.cos(), st * phi.sin(), ct);
                let l = x * wo.x + y * wo.y + n * wo.z;
                let lv = if l.x > 0.5 { 10.0 } else { 1.0 };
                s += mf.eval(wi, wo) * lv;
            }
        }
        let want = s * std::f64::consts::TAU / (nt * np) as f64;
        let rel = (f64::from(got[0]) - want).abs() / want;
        // 0.5%: 1024 filtered samples read a mip-mapped source (the band's edge blurred by
        // the levels the sparser samples read) and the albedo comes from the tabulated curve
        // (within 2e-4); measured 1.7e-4 (GGX) and 4.2e-4 (Beckmann).
        assert!(
            rel < 0.005,
            "{dist:?}: ball {} direct {want} ({rel})",
            got[0]
        );
        // The split sum at R (its lobe about R, times E(μ)) is what the ball improves on.
        let pf = super::super::Prefilter::new(src, super::super::Lobe::Specular(mf), 1024).unwrap();
        let mut ss = [0.0_f32; 3];
        pf.value(r, &mut ss);
        let ss = curve.at(mu) * f64::from(ss[0]);
        // The split sum's N = V = R lobe errs here by 5.5% (GGX) and 1.8% (Beckmann),
        // measured (the ball by 1.7e-4 and 4.2e-4): it fails three times the ball's bound.
        assert!(
            (ss - want).abs() / want > 0.015,
            "{dist:?}: split sum {ss} direct {want}"
        );
        // The sphere-map texel of R is where ball_map puts that value.
        let uv = sphere_uv(r.to_array()).unwrap();
        assert!(uv[0] > 0.5 && uv[1] > 0.5);
    }

    #[test]
    fn the_hoisted_ggx_samples_are_microfacet_samples() {
        // Ball::samples' GGX loop against Microfacet::sample and eval, sample by sample.
        let data = vec![1.0_f32; 16 * 8 * 3];
        let env = ImageView::new(16, 8, 3, &data).unwrap();
        let src = Source::with_size(&env, 8).unwrap();
        for alpha in [0.05, 0.3, 1.0] {
            let mf = Microfacet {
                dist: Distribution::Ggx,
                alpha,
            };
            let curve = albedo_curve(&mf);
            let m = 256;
            let b = Ball::new(&src, mf, &curve, m);
            for mu in [1.0_f64, 0.8, 0.3, 0.02] {
                let wi = DVec3::new((1.0 - mu * mu).sqrt(), 0.0, mu);
                let mut got = Vec::new();
                b.samples(wi, |wo, pdf, w| got.push((wo, pdf, w)));
                let want: Vec<_> = (0..m)
                    .filter_map(|k| mf.sample(wi, hammersley(k, m)))
                    .map(|(wo, pdf)| (wo, pdf, mf.eval(wi, wo) / pdf))
                    .collect();
                assert_eq!(got.len(), want.len(), "α {alpha} μ {mu}");
                for (g, w) in got.iter().zip(&want) {
                    // 1e-9 relative: the same formulas, regrouped (f64 rounding, amplified
                    // where pdf and eval are large and nearly cancel at grazing views).
                    assert!((g.0 - w.0).length() < 1e-9, "α {alpha} μ {mu}");
                    assert!((g.1 - w.1).abs() <= 1e-9 * w.1, "α {alpha} μ {mu}");
                    assert!(
                        (g.2 - w.2).abs() <= 1e-9 * w.2.max(1e-300),
                        "α {alpha} μ {mu}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_lanes_give_the_bits_of_value() {
        // Ball::value_rgb at every vector level against Ball::value (one sample at a time,
        // Source::add), over texels across the whole disk (grazing ones included) and views.
        let src = hashed_source(7919, 1013, 0.01);
        let mut reads = [0usize; 2];
        for alpha in [0.02, 0.2, 0.7] {
            let mf = Microfacet {
                dist: Distribution::Ggx,
                alpha,
            };
            let curve = albedo_curve(&mf);
            for m in [1, 17, 64] {
                let b = Ball::new(&src, mf, &curve, m);
                for k in 0..400 {
                    let [a, c] = hammersley(k, 400);
                    // R over the sphere (a sphere map's texels show all of it).
                    let (z, phi) = (1.0 - 2.0 * a, std::f64::consts::TAU * c);
                    let rr = (1.0 - z * z).sqrt();
                    let d = DVec3::new(rr * phi.cos(), rr * phi.sin(), z);
                    let v = DVec3::new(0.3, -0.1, 0.9).normalize();
                    let mut want = [0.0_f32; 3];
                    b.value(d, v, &mut want);
                    reads[usize::from(z < -0.9)] += 1;
                    for level in Level::available() {
                        let mut got = [0.0_f32; 3];
                        match level {
                            Level::Baseline => b.value_rgb_impl(d, v, &mut got),
                            #[cfg(target_arch = "x86_64")]
                            // SAFETY: Level::available lists only what the CPU has.
                            Level::Avx2 => unsafe { b.value_rgb_avx2(d, v, &mut got) },
                            #[cfg(target_arch = "x86_64")]
                            // SAFETY: as above.
                            Level::Avx512 => unsafe { b.value_rgb_avx512(d, v, &mut got) },
                        }
                        assert_eq!(
                            got.map(f32::to_bits),
                            want.map(f32::to_bits),
                            "{level:?} α {alpha} m {m} {d}"
                        );
                    }
                }
            }
        }
        assert!(reads.iter().all(|&r| r > 0), "{reads:?}");
    }

    #[test]
    fn the_orbits_give_each_texel_the_value_of_its_own_point() {
        // by_orbits (each orbit's lobe samples drawn once, the texels' frames in closed form)
        // against by_points (each texel's frame from its direction, Frame::new), for sharp
        // and wide GGX lobes (the lanes) and Beckmann (one sample at a time), an even size
        // and an odd one (whose centre texel and axes make orbits of one and four), views
        // along the eye axis and turned; then the orbits by the lanes and one sample at a
        // time, bit for bit.
        let src = hashed_source(7919, 1013, 0.01);
        let turned = DMat3::from_rotation_y(0.7) * DMat3::from_rotation_x(-0.4);
        let mut worst = 0.0_f64;
        for (dist, alpha) in [
            (Distribution::Ggx, 0.05),
            (Distribution::Ggx, 0.5),
            (Distribution::Beckmann, 0.3),
        ] {
            let mf = Microfacet { dist, alpha };
            let curve = albedo_curve(&mf);
            for (n, view) in [(16, DMat3::IDENTITY), (15, DMat3::IDENTITY), (16, turned)] {
                let mut b = Ball::new(&src, mf, &curve, 32);
                let p = plan(n, view);
                let v = (view * DVec3::Z).normalize();
                let mut back = [0.0_f32; 3];
                b.eval(-v, v, &mut back);
                let orbits = by_orbits(&b, &p, &back).unwrap();
                let points = by_points(&b, &p, v, &back).unwrap();
                let (o, q) = (&orbits.faces[0].data, &points.faces[0].data);
                for (k, (&x, &y)) in o.iter().zip(q).enumerate() {
                    let rel = f64::from((x - y).abs()) / f64::from(y.abs().max(1e-3));
                    worst = worst.max(rel);
                    // 1e-5: the two frames differ by f64 rounding (the closed form against
                    // normalize(R + v)), which moves each read by ~1e-13 texels; what is left
                    // is the f32 storage of the value (a few ulps, 6e-8 each) and the odd
                    // sample that the rounding moves across a level's floor or the horizon,
                    // where its weight is continuous. Measured: 0 (the same bits everywhere).
                    assert!(
                        rel < 1e-5,
                        "{dist:?} {alpha} n {n} texel {}: {x} {y}",
                        k / 3
                    );
                }
                b.lanes = !b.lanes;
                let other = by_orbits(&b, &p, &back).unwrap();
                assert_eq!(
                    other.faces[0]
                        .data
                        .iter()
                        .map(|v| v.to_bits())
                        .collect::<Vec<_>>(),
                    o.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    "{dist:?} {alpha} n {n}"
                );
            }
        }
        assert!(worst < 1e-5, "{worst:e}");
    }

    #[test]
    fn only_a_sphere_map_has_a_ball_form() {
        let data = vec![1.0_f32; 16 * 8 * 3];
        let env = ImageView::new(16, 8, 3, &data).unwrap();
        let src = Source::with_size(&env, 8).unwrap();
        let mf = Microfacet {
            dist: Distribution::Ggx,
            alpha: 0.3,
        };
        let curve = albedo_curve(&mf);
        let mut p = plan(8, DMat3::IDENTITY);
        p.kind = Kind::CubeGl;
        let e = ball_map(&src, mf, &curve, 16, &p).unwrap_err();
        assert!(e.to_string().contains("sphere map"), "{e}");
        assert!(ball_map(&src, mf, &curve, 0, &plan(8, DMat3::IDENTITY)).is_err());
    }
}
