//! Footprint-following resampling: a build whose per-texel filter follows the texel's
//! footprint on the sphere of directions, instead of a fixed k×k grid of exact samples per
//! texel ([`crate::envmap::convert::resample`]).
//!
//! # What a texel gets (written once here)
//! The value of destination texel (i, j) is, as in the box build, the mean of the source's
//! (bilinear) reconstruction over the texel's square `[i-½, i+½] × [j-½, j+½]`, pulled back
//! to the source through the two parametrizations (and the `view` rotation). Only the
//! quadrature differs:
//!
//! 1. **The footprint.** The texel's four corners are mapped exactly (destination pixel →
//!    direction → rotation → source pixel), once per corner and shared by the four texels
//!    around it: one exact mapping per texel instead of k². Their images, with the ring of
//!    corners around them (a 4×4 stencil), give the texel's footprint in source pixels: its
//!    two axes `e_a` (the mean of the two edges along x), `e_b` (along y) — its extent and
//!    anisotropy — and, through Catmull–Rom interpolation of the stencil, the source position
//!    of any point of the texel to third order, without further trigonometry.
//! 2. **The rule.** A tensor Gauss–Legendre rule with `m_a × m_b` nodes,
//!    `m = clamp(⌈NODES_PER_SOURCE_TEXEL · |e|∞⌉, MIN_NODES, MAX_NODES)` per axis: the node
//!    count follows the footprint's extent along each axis, so an anisotropic footprint (a
//!    sphere map's rim, a lat-long panorama's poles) gets nodes along its long axis only. Each
//!    node is one bilinear fetch of the source.
//! 3. **Where the stencil cannot be trusted** — a corner of the stencil shows no direction (a
//!    sphere map's rim, a face edge), the stencil straddles two source faces, or the mapping
//!    bends too much over it (second differences over [`MAX_BEND`] of the edge: close to a
//!    sphere map's rim, a lat-long pole) — the texel is sampled exactly instead:
//!    `k × k` midpoint points, `k = clamp(⌈NODES_PER_SOURCE_TEXEL · extent⌉, EXACT_MIN,
//!    EXACT_MAX)`, each mapped exactly, those outside the destination's domain left out and a
//!    texel with none filled as [`crate::envmap::convert::resample`] fills it (its nearest
//!    in-domain direction). These are a few percent of the texels (counted by
//!    [`FootprintStats`]).
//!
//! The constants were chosen by measuring, on the embedded panoramas and a procedural HDR sun
//! at sphere-map sizes 256…1024, the error against a 16×16 box build (the answer both builds
//! approximate; `benchmarks/speed.py` prints it beside the 4×4 build's, and
//! `tests/test_footprint.py` holds it at 512²): with them the error is at or below the 4×4
//! build's on every panorama, over the whole disk and over the texels wholly inside it (at
//! 1024², courtyard: RMSE 0.0020 against 0.0041, relMSE 1.1e-6 against 1.3e-5).
//!
//! # Cost
//! Both builds are bound by their fetches, not by the trigonometry this one saves: a bilinear
//! fetch costs about as much as a whole exact sample of the 4×4 build (measured: 16 nodes a
//! texel take as long as the 4×4 build's 16 samples). The footprint's nodes follow its extent,
//! so at 1024² (footprints of 0.6–1.3 panorama texels, four nodes an axis) the two cost about
//! the same, and where the footprints are larger (smaller maps) this build takes more nodes
//! and more time than the 4×4 build, for its lower error. With fewer nodes (2 an axis) it is
//! ~1.6× faster at 1024² with a lower whole-disk error but a higher error on the interior.
//!
//! Only the box reconstruction is offered (the tent's 2×2-texel support would be a second
//! stencil); lookups are bilinear or nearest as in [`crate::envmap::convert::resample`].

use crate::envmap::convert::resample::rotate_batch;
use crate::envmap::param::{Dirs, Kind, Parametrization, Pixels};
use crate::envmap::{EnvMap, EnvView, Filter};
use crate::error::{invalid, Result};
use crate::image::{Image, ImageView, Wrap};
use crate::util::limits::check_image;
use glam::{DMat3, DVec2, DVec3};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Gauss–Legendre nodes per axis per source texel of the footprint's extent: two nodes a
/// texel of a bilinear reconstruction (whose kinks are one texel apart) keep each kink
/// between nodes resolved to second order.
pub const NODES_PER_SOURCE_TEXEL: f64 = 2.0;
/// The fewest nodes per axis of the fast path. With 2 the error on the texels wholly inside a
/// 1024² sphere map (courtyard) is 1.5× the 4×4 box build's RMSE against a 16×16 build, with
/// 3 0.8×, with 4 0.5× (and at 512² with 3 the HDR sun's RMSE is 1.7× the 4×4's, with 4
/// 0.8×): 4 keeps every case at or below it.
pub const MIN_NODES: usize = 4;
/// The most nodes per axis of the fast path; a longer footprint is sampled more sparsely
/// (only texels within a few of a lat-long pole or a sphere map's rim reach it).
pub const MAX_NODES: usize = 16;
/// Points per axis of the exact path, at least and at most: as many as the 4×4 build takes
/// where the footprint is small, up to 12 where it spans much of the sphere (a sphere map's
/// rim texels, whose in-disk part covers a wide band around the back direction).
pub const EXACT_MIN: usize = 4;
pub const EXACT_MAX: usize = 12;
/// The largest second difference of the corner stencil, relative to the texel's edge, that
/// the fast path trusts (Catmull–Rom's error grows with the bend); above it the texel is
/// sampled exactly.
pub const MAX_BEND: f64 = 0.25;
/// Below this bend the texel's own four corners, interpolated bilinearly, place the nodes as
/// well as the Catmull–Rom stencil does (measured: the error against the 16×16 build is the
/// same to two digits), at a quarter of the arithmetic.
pub const AFFINE_BEND: f64 = 0.02;

/// Rows of texels per parallel block (their corners, plus a ring, are mapped together).
const BLOCK_ROWS: usize = 8;

/// What to build: the destination kind and size and the rotation from the destination's
/// frame to the source's (as [`crate::envmap::convert::resample::Plan::view`]).
#[derive(Clone, Copy, Debug)]
pub struct FootprintPlan {
    pub kind: Kind,
    pub size: usize,
    pub view: DMat3,
}

/// How a build's texels were filtered.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FootprintStats {
    /// Texels filtered by the Gauss–Legendre rule on the footprint.
    pub fast_texels: usize,
    /// Texels sampled exactly (stencil not trusted).
    pub exact_texels: usize,
    /// Texels far outside the destination's domain, filled from their nearest direction.
    pub fill_texels: usize,
    /// Source fetches in all (nodes plus exact points).
    pub fetches: usize,
}

/// Gauss–Legendre nodes and weights on `[0, 1]` for `m` points (Newton's method on the
/// Legendre polynomial from Chebyshev starting points; exact for polynomials of degree
/// `2m - 1`).
pub fn gauss_legendre(m: usize) -> (Vec<f64>, Vec<f64>) {
    let mut t = vec![0.0; m];
    let mut w = vec![0.0; m];
    for k in 0..m {
        let mut x = (std::f64::consts::PI * (k as f64 + 0.75) / (m as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for n in 2..=m {
                let p2 = ((2 * n - 1) as f64 * x * p1 - (n - 1) as f64 * p0) / n as f64;
                p0 = p1;
                p1 = p2;
            }
            // p1 = P_m(x), p0 = P_{m-1}(x); P_m' = m (x P_m - P_{m-1}) / (x² - 1).
            dp = m as f64 * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        t[k] = 0.5 * (1.0 - x);
        w[k] = 1.0 / ((1.0 - x * x) * dp * dp);
    }
    (t, w)
}

/// Catmull–Rom weights of the four stencil nodes for parameter `t ∈ [0, 1]` between the
/// middle two.
#[inline]
fn catmull_rom(t: f64) -> [f64; 4] {
    let (t2, t3) = (t * t, t * t * t);
    [
        0.5 * (-t3 + 2.0 * t2 - t),
        0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2),
    ]
}

/// One axis's rule for `m` nodes: Catmull–Rom weights of each node and its Gauss weight.
#[derive(Clone, Debug, Default)]
struct Rule {
    t: Vec<f64>,
    cr: Vec<[f64; 4]>,
    w: Vec<f64>,
}

/// The rules for 1..=MAX_NODES nodes (index m).
fn rules() -> Vec<Rule> {
    (0..=MAX_NODES)
        .map(|m| {
            if m == 0 {
                return Rule::default();
            }
            let (t, w) = gauss_legendre(m);
            Rule {
                cr: t.iter().map(|&x| catmull_rom(x)).collect(),
                t,
                w,
            }
        })
        .collect()
}

/// A block's mapped corners: for local corner (a, b) (texel corner (a-1, j0+b-1)), the
/// source face and pixel coordinates, and whether it shows a direction in both maps.
#[derive(Default)]
struct Corners {
    px: Vec<f64>,
    py: Vec<f64>,
    dirs: Dirs,
    ok: Vec<bool>,
    pix: Pixels,
    /// Each corner's source face, or -1 where it shows no direction.
    code: Vec<i64>,
    rx: Vec<f64>,
    ry: Vec<f64>,
    dx: Vec<f64>,
    dy: Vec<f64>,
    bend: Vec<f64>,
    /// The source's period and its reciprocal on each axis that wraps.
    periods: (Period, Period),
}

/// One fetch of the source at continuous pixel `(x, y)` of `face`, added with weight `w`.
#[inline]
fn fetch_add(
    src: &EnvView<'_>,
    filter: Filter,
    face: usize,
    x: f64,
    y: f64,
    w: f64,
    acc: &mut [f64],
    tmp: &mut [f32],
) {
    let img: ImageView<'_> = src.faces[face];
    let (wx, wy) = src.kind.wrap();
    let (x, y) = match filter {
        Filter::Bilinear => (x, y),
        Filter::Nearest => (x.round(), y.round()),
    };
    if img.channels == 3 {
        let v = img.bilinear3(x, y, wx, wy);
        for c in 0..3 {
            acc[c] += w * f64::from(v[c]);
        }
    } else {
        img.bilinear(x, y, wx, wy, tmp);
        for (a, &v) in acc.iter_mut().zip(tmp.iter()) {
            *a += w * f64::from(v);
        }
    }
}

/// Resamples `src` (looked up with `filter`) into the map `plan` describes with the
/// footprint-following filter (see the [module docs](self)); also how its texels were
/// filtered.
pub fn resample_footprint(
    src: &EnvView<'_>,
    filter: Filter,
    plan: &FootprintPlan,
) -> Result<(EnvMap, FootprintStats)> {
    let ch = src.channels();
    plan.check(ch)?;
    let (w, h) = plan.kind.face_dims(plan.size);
    let mut faces = (0..plan.kind.faces())
        .map(|_| Image::zeros(w, h, ch))
        .collect::<Result<Vec<_>>>()?;
    let stats = {
        let mut slices: Vec<&mut [f32]> = faces.iter_mut().map(|f| &mut f.data[..]).collect();
        resample_footprint_into(src, filter, plan, &mut slices)?
    };
    Ok((EnvMap::new(plan.kind, faces)?, stats))
}

impl FootprintPlan {
    /// Checks the size against the memory guard.
    pub fn check(&self, channels: usize) -> Result<()> {
        if self.size == 0 {
            return Err(invalid!("size must be positive"));
        }
        let (w, h) = self.kind.face_dims(self.size);
        check_image(self.kind.name(), w, h * self.kind.faces(), channels)
    }
}

/// [`resample_footprint`] into the caller's face buffers (as
/// [`crate::envmap::convert::resample::resample_into`]).
pub fn resample_footprint_into(
    src: &EnvView<'_>,
    filter: Filter,
    plan: &FootprintPlan,
    faces: &mut [&mut [f32]],
) -> Result<FootprintStats> {
    let ch = src.channels();
    plan.check(ch)?;
    let (w, h) = plan.kind.face_dims(plan.size);
    if faces.len() != plan.kind.faces() || faces.iter().any(|f| f.len() != w * h * ch) {
        return Err(invalid!(
            "{} needs {} face buffer(s) of {w}x{h}x{ch} values",
            plan.kind.name(),
            plan.kind.faces()
        ));
    }
    let rules = rules();
    let fast = AtomicUsize::new(0);
    let exact = AtomicUsize::new(0);
    let filled = AtomicUsize::new(0);
    let fetches = AtomicUsize::new(0);
    for (face, data) in faces.iter_mut().enumerate() {
        data.par_chunks_mut(BLOCK_ROWS * w * ch)
            .enumerate()
            .for_each_init(Corners::default, |c, (b, out)| {
                let j0 = b * BLOCK_ROWS;
                let rows = out.len() / (w * ch);
                let s = block(src, filter, plan, &rules, face, j0, rows, out, c);
                fast.fetch_add(s.fast_texels, Ordering::Relaxed);
                exact.fetch_add(s.exact_texels, Ordering::Relaxed);
                filled.fetch_add(s.fill_texels, Ordering::Relaxed);
                fetches.fetch_add(s.fetches, Ordering::Relaxed);
            });
    }
    Ok(FootprintStats {
        fast_texels: fast.into_inner(),
        exact_texels: exact.into_inner(),
        fill_texels: filled.into_inner(),
        fetches: fetches.into_inner(),
    })
}

/// A wrapping axis's period and its reciprocal; `None` for an axis that clamps.
type Period = Option<(f64, f64)>;

/// `d` folded by the period `p` into `(-p/2, p/2]` (unchanged without a period).
#[inline]
fn unwrap(d: f64, p: Period) -> f64 {
    match p {
        Some((p, inv)) => d - p * crate::math::fastmath::floor_i64(d * inv + 0.5) as f64,
        None => d,
    }
}

/// The max-norm of `(x, y)`.
#[inline]
fn norm(x: f64, y: f64) -> f64 {
    x.abs().max(y.abs())
}

/// Maps the corners of rows `j0..j0+rows` of `face` (with a ring of one more corner around
/// them) into `c`: local corner (a, b), a in 0..w+3, b in 0..rows+3, is texel corner
/// (a-1, j0+b-1) at destination pixel coordinates (a - 1.5, j0 + b - 1.5). Then, in passes
/// over the block, each corner's (unwrapped) step to its right and lower neighbours and its
/// bend (the second difference over the step, along either axis).
fn map_corners(
    src: &EnvView<'_>,
    plan: &FootprintPlan,
    face: usize,
    j0: usize,
    rows: usize,
    c: &mut Corners,
) {
    let dims = plan.kind.face_dims(plan.size);
    let (cw, chh) = (dims.0 + 3, rows + 3);
    let n = cw * chh;
    c.px.resize(n, 0.0);
    c.py.resize(n, 0.0);
    for b in 0..chh {
        let y = j0 as f64 + b as f64 - 1.5;
        for a in 0..cw {
            c.px[b * cw + a] = a as f64 - 1.5;
            c.py[b * cw + a] = y;
        }
    }
    plan.kind
        .pixel_to_dir_batch(face, &c.px, &c.py, dims, &mut c.dirs, &mut c.ok);
    if plan.view != DMat3::IDENTITY {
        rotate_batch(&plan.view, &mut c.dirs, &c.ok);
    }
    src.kind.dir_to_pixel_batch(&c.dirs, src.dims(), &mut c.pix);
    c.code.clear();
    for k in 0..n {
        c.ok[k] = c.ok[k] && c.pix.ok[k] && c.pix.x[k].is_finite() && c.pix.y[k].is_finite();
        c.code.push(if c.ok[k] { c.pix.face[k] as i64 } else { -1 });
    }
    let (ux, uy) = (c.periods.0, c.periods.1);
    for v in [&mut c.rx, &mut c.ry, &mut c.dx, &mut c.dy] {
        v.clear();
        v.resize(n, 0.0);
    }
    for k in 0..n - 1 {
        c.rx[k] = unwrap(c.pix.x[k + 1] - c.pix.x[k], ux);
        c.ry[k] = unwrap(c.pix.y[k + 1] - c.pix.y[k], uy);
    }
    for k in 0..n - cw {
        c.dx[k] = unwrap(c.pix.x[k + cw] - c.pix.x[k], ux);
        c.dy[k] = unwrap(c.pix.y[k + cw] - c.pix.y[k], uy);
    }
    c.bend.clear();
    c.bend.resize(n, f64::INFINITY);
    for k in (1..chh - 1).flat_map(|b| (1..cw - 1).map(move |a| b * cw + a)) {
        let f = c.code[k];
        if f < 0
            || [k - 1, k + 1, k - cw, k + cw]
                .iter()
                .any(|&q| c.code[q] != f)
        {
            continue;
        }
        let sa = norm(c.rx[k], c.ry[k]).max(norm(c.rx[k - 1], c.ry[k - 1]));
        let sb = norm(c.dx[k], c.dy[k]).max(norm(c.dx[k - cw], c.dy[k - cw]));
        let ba = norm(c.rx[k] - c.rx[k - 1], c.ry[k] - c.ry[k - 1]) / sa.max(1e-300);
        let bb = norm(c.dx[k] - c.dx[k - cw], c.dy[k] - c.dy[k - cw]) / sb.max(1e-300);
        c.bend[k] = ba.max(bb);
    }
}

/// The nodes per axis for a footprint extent `e` (source texels).
#[inline]
fn node_count(e: f64) -> usize {
    ((NODES_PER_SOURCE_TEXEL * e).ceil() as usize).clamp(MIN_NODES, MAX_NODES)
}

/// Rows `j0..j0+rows` of `face` into `out`.
#[allow(clippy::too_many_arguments)]
fn block(
    src: &EnvView<'_>,
    filter: Filter,
    plan: &FootprintPlan,
    rules: &[Rule],
    face: usize,
    j0: usize,
    rows: usize,
    out: &mut [f32],
    c: &mut Corners,
) -> FootprintStats {
    let ch = src.channels();
    let dims = plan.kind.face_dims(plan.size);
    let w = dims.0;
    let (sw, sh) = src.dims();
    let (wx, wy) = src.kind.wrap();
    let period =
        |wrap: Wrap, len: usize| (wrap == Wrap::Repeat).then_some((len as f64, 1.0 / len as f64));
    c.periods = (period(wx, sw), period(wy, sh));
    map_corners(src, plan, face, j0, rows, c);
    let cw = w + 3;
    let mut stats = FootprintStats::default();
    let mut acc = vec![0.0_f64; ch];
    let mut tmp = vec![0.0_f32; ch];
    let mut nodes: Vec<(f64, f64, f64)> = Vec::with_capacity(MAX_NODES * MAX_NODES);
    // The fill value of texels far outside the domain, for the last fill direction (a sphere
    // map's are all the back direction): looked up once, not once a texel.
    let mut fill: Option<(DVec3, Vec<f32>)> = None;
    for r in 0..rows {
        for i in 0..w {
            let dst = &mut out[(r * w + i) * ch..(r * w + i + 1) * ch];
            // The 4×4 stencil: local corners a = i..i+4, b = r..r+4; the texel's own corners
            // are the middle 2×2.
            let base = r * cw + i;
            let k00 = base + cw + 1;
            let (k10, k01, k11) = (k00 + 1, k00 + cw, k00 + cw + 1);
            let f0 = c.code[k00];
            let own_same = f0 >= 0 && [k10, k01, k11].iter().all(|&k| c.code[k] == f0);
            let own_bend = c.bend[k00]
                .max(c.bend[k10])
                .max(c.bend[k01])
                .max(c.bend[k11]);
            nodes.clear();
            if own_same && own_bend <= AFFINE_BEND {
                // Nearly affine around the texel: its own four corners, bilinearly.
                let (x0, y0) = (c.pix.x[k00], c.pix.y[k00]);
                let (bx, by) = (c.rx[k00], c.ry[k00]);
                let (cx, cy) = (c.dx[k00], c.dy[k00]);
                let (dx, dy) = (c.rx[k01] - bx, c.ry[k01] - by);
                let ea = norm(bx + 0.5 * dx, by + 0.5 * dy);
                let eb = norm(cx + 0.5 * (c.dx[k10] - cx), cy + 0.5 * (c.dy[k10] - cy));
                let (ra, rb) = (&rules[node_count(ea)], &rules[node_count(eb)]);
                for (&tb, &wb) in rb.t.iter().zip(&rb.w) {
                    let (px, py) = (x0 + tb * cx, y0 + tb * cy);
                    let (qx, qy) = (bx + tb * dx, by + tb * dy);
                    for (&ta, &wa) in ra.t.iter().zip(&ra.w) {
                        nodes.push((px + ta * qx, py + ta * qy, wa * wb));
                    }
                }
            } else if !(0..4).any(|b| (0..4).any(|a| c.code[base + b * cw + a] >= 0))
                && w >= 8
                && dims.1 >= 8
            {
                // No corner of the 3×3 texels around this one shows a direction: the domain
                // (a disk, a face, far larger than a texel) cannot reach into it.
                let p = DVec2::new(i as f64, (j0 + r) as f64);
                let d = plan
                    .kind
                    .pixel_to_dir_nearest(face, p, dims)
                    .map(|d| rotate(plan, d));
                match (&fill, d) {
                    (Some((fd, v)), Some(d)) if *fd == d => dst.copy_from_slice(v),
                    (_, Some(d)) => {
                        if !src.lookup(d, filter, dst) {
                            dst.fill(0.0);
                        }
                        fill = Some((d, dst.to_vec()));
                        stats.fetches += 1;
                    }
                    (_, None) => dst.fill(0.0),
                }
                stats.fill_texels += 1;
                continue;
            } else if !stencil_nodes(c, rules, base, cw, &mut nodes) {
                stats.exact_texels += 1;
                stats.fetches += exact_texel(src, filter, plan, face, i, j0 + r, dst, &mut tmp);
                continue;
            }
            finish_nodes(src, filter, f0 as usize, &nodes, dst, &mut acc, &mut tmp);
            stats.fast_texels += 1;
            stats.fetches += nodes.len();
        }
    }
    stats
}

/// The nodes of the texel whose 4×4 corner stencil starts at local corner `base`, placed by
/// Catmull–Rom interpolation of the stencil; false (no nodes) where the stencil is not
/// trusted (a corner shows no direction or lies on another source face, or the bend exceeds
/// [`MAX_BEND`]).
fn stencil_nodes(
    c: &Corners,
    rules: &[Rule],
    base: usize,
    cw: usize,
    nodes: &mut Vec<(f64, f64, f64)>,
) -> bool {
    let k00 = base + cw + 1;
    let f0 = c.code[k00];
    if f0 < 0 || (0..4).any(|b| (0..4).any(|a| c.code[base + b * cw + a] != f0)) {
        return false;
    }
    let (x0, y0) = (c.pix.x[k00], c.pix.y[k00]);
    let (ux, uy) = c.periods;
    let mut sx = [[0.0_f64; 4]; 4];
    let mut sy = [[0.0_f64; 4]; 4];
    for b in 0..4 {
        for a in 0..4 {
            let k = base + b * cw + a;
            sx[b][a] = unwrap(c.pix.x[k] - x0, ux);
            sy[b][a] = unwrap(c.pix.y[k] - y0, uy);
        }
    }
    let ea = norm(
        0.5 * (sx[1][2] - sx[1][1] + sx[2][2] - sx[2][1]),
        0.5 * (sy[1][2] - sy[1][1] + sy[2][2] - sy[2][1]),
    );
    let eb = norm(
        0.5 * (sx[2][1] - sx[1][1] + sx[2][2] - sx[1][2]),
        0.5 * (sy[2][1] - sy[1][1] + sy[2][2] - sy[1][2]),
    );
    // Second differences along each axis, over the texel's rows and columns.
    let (ia, ib) = (1.0 / ea.max(1e-300), 1.0 / eb.max(1e-300));
    let mut bend: f64 = 0.0;
    for q in 1..3 {
        for m in 1..3 {
            let da = norm(
                sx[q][m - 1] - 2.0 * sx[q][m] + sx[q][m + 1],
                sy[q][m - 1] - 2.0 * sy[q][m] + sy[q][m + 1],
            );
            let db = norm(
                sx[m - 1][q] - 2.0 * sx[m][q] + sx[m + 1][q],
                sy[m - 1][q] - 2.0 * sy[m][q] + sy[m + 1][q],
            );
            bend = bend.max(da * ia).max(db * ib);
        }
    }
    if !(bend <= MAX_BEND && ea.is_finite() && eb.is_finite()) {
        return false;
    }
    let (ra, rb) = (&rules[node_count(ea)], &rules[node_count(eb)]);
    for (cb, &wb) in rb.cr.iter().zip(&rb.w) {
        // The stencil's four columns interpolated to this row of nodes.
        let mut colx = [0.0; 4];
        let mut coly = [0.0; 4];
        for col in 0..4 {
            colx[col] = (0..4).map(|r| cb[r] * sx[r][col]).sum();
            coly[col] = (0..4).map(|r| cb[r] * sy[r][col]).sum();
        }
        for (ca, &wa) in ra.cr.iter().zip(&ra.w) {
            let x: f64 = (0..4).map(|k| ca[k] * colx[k]).sum();
            let y: f64 = (0..4).map(|k| ca[k] * coly[k]).sum();
            nodes.push((x0 + x, y0 + y, wa * wb));
        }
    }
    true
}

/// Writes the weighted sum of the fetches at `nodes` of source `face` into `dst`.
#[inline]
fn finish_nodes(
    src: &EnvView<'_>,
    filter: Filter,
    face: usize,
    nodes: &[(f64, f64, f64)],
    dst: &mut [f32],
    acc: &mut [f64],
    tmp: &mut [f32],
) {
    if src.channels() == 3 {
        let v = gather(src.faces[face], filter, src.kind.wrap(), nodes);
        for (d, &a) in dst.iter_mut().zip(&v) {
            *d = a as f32;
        }
    } else {
        acc.fill(0.0);
        for &(x, y, wt) in nodes {
            fetch_add(src, filter, face, x, y, wt, acc, tmp);
        }
        for (d, &a) in dst.iter_mut().zip(acc.iter()) {
            *d = a as f32;
        }
    }
}

/// `view · d` (`d` itself for the identity, as the box build rotates).
#[inline]
fn rotate(plan: &FootprintPlan, d: DVec3) -> DVec3 {
    if plan.view == DMat3::IDENTITY {
        d
    } else {
        plan.view * d
    }
}

/// The weighted sum of 3-channel bilinear (or nearest) fetches at `nodes` (x, y, weight):
/// one monomorphised loop per filter and wrap-mode pair, as in the box build.
fn gather(
    img: ImageView<'_>,
    filter: Filter,
    wrap: (Wrap, Wrap),
    nodes: &[(f64, f64, f64)],
) -> [f64; 3] {
    use Wrap::{Clamp, Repeat};
    let nearest = filter == Filter::Nearest;
    match (nearest, wrap) {
        (false, (Repeat, Clamp)) => gather3::<false, true, false>(&img, nodes),
        (false, (Clamp, Clamp)) => gather3::<false, false, false>(&img, nodes),
        (false, (Repeat, Repeat)) => gather3::<false, true, true>(&img, nodes),
        (false, (Clamp, Repeat)) => gather3::<false, false, true>(&img, nodes),
        (true, (Repeat, Clamp)) => gather3::<true, true, false>(&img, nodes),
        (true, (Clamp, Clamp)) => gather3::<true, false, false>(&img, nodes),
        (true, (Repeat, Repeat)) => gather3::<true, true, true>(&img, nodes),
        (true, (Clamp, Repeat)) => gather3::<true, false, true>(&img, nodes),
    }
}

#[inline(never)]
fn gather3<const NEAREST: bool, const RX: bool, const RY: bool>(
    img: &ImageView<'_>,
    nodes: &[(f64, f64, f64)],
) -> [f64; 3] {
    let wrap = |r: bool| if r { Wrap::Repeat } else { Wrap::Clamp };
    let (wx, wy) = (wrap(RX), wrap(RY));
    let mut acc = [0.0_f64; 3];
    for &(x, y, w) in nodes {
        let v = if NEAREST {
            img.bilinear3(x.round(), y.round(), wx, wy)
        } else {
            img.bilinear3(x, y, wx, wy)
        };
        for c in 0..3 {
            acc[c] += w * f64::from(v[c]);
        }
    }
    acc
}

/// The exact path for texel (i, j): k × k midpoint points mapped exactly (see the module
/// docs); returns the fetches made.
#[allow(clippy::too_many_arguments)]
fn exact_texel(
    src: &EnvView<'_>,
    filter: Filter,
    plan: &FootprintPlan,
    face: usize,
    i: usize,
    j: usize,
    dst: &mut [f32],
    tmp: &mut [f32],
) -> usize {
    let dims = plan.kind.face_dims(plan.size);
    let rotate = |d: DVec3| {
        if plan.view == DMat3::IDENTITY {
            d
        } else {
            plan.view * d
        }
    };
    // The extent from the texel's own corners where they map, else the most points.
    let corner = |dx: f64, dy: f64| {
        let p = DVec2::new(i as f64 + dx, j as f64 + dy);
        plan.kind
            .pixel_to_dir(face, p, dims)
            .and_then(|d| src.kind.dir_to_pixel(rotate(d), src.dims()))
    };
    let k = match (
        corner(-0.5, -0.5),
        corner(0.5, -0.5),
        corner(-0.5, 0.5),
        corner(0.5, 0.5),
    ) {
        (Some((fa, a)), Some((fb, b)), Some((fc, cc)), Some((fd, d)))
            if fa == fb && fb == fc && fc == fd =>
        {
            let (sw, sh) = src.dims();
            let (wx, wy) = src.kind.wrap();
            let span = |v: [f64; 4], n: usize, wrap: Wrap| {
                let v: Vec<f64> = if wrap == Wrap::Repeat {
                    v.iter()
                        .map(|&x| v[0] + unwrap(x - v[0], Some((n as f64, 1.0 / n as f64))))
                        .collect()
                } else {
                    v.to_vec()
                };
                let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                hi - lo
            };
            let e = span([a.x, b.x, cc.x, d.x], sw, wx).max(span([a.y, b.y, cc.y, d.y], sh, wy));
            ((NODES_PER_SOURCE_TEXEL * e).ceil() as usize).clamp(EXACT_MIN, EXACT_MAX)
        }
        // A texel none of whose corners maps (outside a sphere map's disk, but for the rim's
        // bulge between corners) is sampled as the 4×4 build samples it; one straddling the
        // rim covers a wide band of directions and gets the most points.
        (None, None, None, None) => EXACT_MIN,
        _ => EXACT_MAX,
    };
    let ch = dst.len();
    let mut acc = vec![0.0_f64; ch];
    let mut total = 0.0;
    let mut fetched = 0;
    let step = 1.0 / k as f64;
    for b in 0..k {
        let oy = -0.5 + step * (b as f64 + 0.5);
        for a in 0..k {
            let ox = -0.5 + step * (a as f64 + 0.5);
            let p = DVec2::new(i as f64 + ox, j as f64 + oy);
            let Some(d) = plan.kind.pixel_to_dir(face, p, dims) else {
                continue;
            };
            total += 1.0;
            if let Some((f, q)) = src.kind.dir_to_pixel(rotate(d), src.dims()) {
                fetch_add(src, filter, f, q.x, q.y, 1.0, &mut acc, tmp);
                fetched += 1;
            }
        }
    }
    if total > 0.0 {
        let r = 1.0 / total;
        for (o, &a) in dst.iter_mut().zip(&acc) {
            *o = (a * r) as f32;
        }
    } else {
        let p = DVec2::new(i as f64, j as f64);
        let ok = plan
            .kind
            .pixel_to_dir_nearest(face, p, dims)
            .is_some_and(|d| src.lookup(rotate(d), filter, dst));
        if !ok {
            dst.fill(0.0);
        }
        fetched += 1;
    }
    fetched
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envmap::convert::resample::{resample, Plan, Recon};
    use crate::envmap::param::latlong_mitsuba::latlong_dir;

    /// A lat-long image whose value is a smooth function of the texel's direction.
    fn smooth_env(w: usize, h: usize, f: impl Fn(DVec3) -> [f64; 3]) -> Image {
        let mut img = Image::zeros(w, h, 3).unwrap();
        for j in 0..h {
            for i in 0..w {
                let u = (i as f64 + 0.5) / w as f64;
                let v = j as f64 / (h as f64 - 1.0);
                let d = DVec3::from(latlong_dir([u, v]).unwrap());
                let o = (j * w + i) * 3;
                for (c, x) in f(d).iter().enumerate() {
                    img.data[o + c] = *x as f32;
                }
            }
        }
        img
    }

    #[test]
    fn gauss_legendre_integrates_polynomials_of_degree_2m_minus_1_exactly() {
        for m in 1..=MAX_NODES {
            let (t, w) = gauss_legendre(m);
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-14, "m={m}");
            for deg in 0..2 * m {
                let q: f64 = t.iter().zip(&w).map(|(x, w)| w * x.powi(deg as i32)).sum();
                let exact = 1.0 / (deg + 1) as f64;
                // 1e-13: m ≤ 16 nodes found to 1e-16 by Newton, summed in f64.
                assert!(
                    (q - exact).abs() < 1e-13,
                    "m={m} degree {deg}: {q} vs {exact}"
                );
            }
            // Degree 2m is not exact (so the test above could fail for a wrong rule); the
            // miss shrinks like (m!)⁴/(2m)!³, below rounding past m = 6.
            if m <= 6 {
                let q: f64 = t
                    .iter()
                    .zip(&w)
                    .map(|(x, w)| w * x.powi(2 * m as i32))
                    .sum();
                assert!((q - 1.0 / (2 * m + 1) as f64).abs() > 1e-12, "m={m}");
            }
        }
    }

    #[test]
    fn catmull_rom_reproduces_quadratics_between_the_middle_nodes() {
        // Catmull–Rom reproduces quadratics exactly (nodes at -1, 0, 1, 2; t between 0 and 1)
        // and interpolates the nodes themselves; a cubic is not reproduced.
        let g = |x: f64| 0.3 - 1.2 * x + 0.7 * x * x;
        for t in [0.0, 0.2, 0.5, 0.9, 1.0] {
            let w = catmull_rom(t);
            let v: f64 = (0..4).map(|k| w[k] * g(k as f64 - 1.0)).sum();
            // 1e-14: four products of O(1) values.
            assert!(
                (v - g(t)).abs() < 1e-14,
                "quadratic, t={t}: {v} vs {}",
                g(t)
            );
        }
        let f = |x: f64| x * x * x;
        let w = catmull_rom(0.25);
        let v: f64 = (0..4).map(|k| w[k] * f(k as f64 - 1.0)).sum();
        assert!((v - f(0.25)).abs() > 1e-3, "a cubic: {v}");
    }

    #[test]
    fn a_constant_environment_gives_a_constant_map_for_every_kind() {
        let env = Image {
            width: 16,
            height: 8,
            channels: 3,
            data: vec![0.25; 16 * 8 * 3],
        };
        let src = EnvView::new(Kind::LatLongMitsuba, vec![env.view()]).unwrap();
        for &kind in Kind::ALL {
            let plan = FootprintPlan {
                kind,
                size: 24,
                view: DMat3::from_rotation_y(0.4),
            };
            let (m, stats) = resample_footprint(&src, Filter::Bilinear, &plan).unwrap();
            for f in &m.faces {
                // Gauss weights sum to 1 to ~1e-15; the value is 0.25 to f32 rounding.
                assert!(f.data.iter().all(|&v| (v - 0.25).abs() < 1e-6), "{kind:?}");
            }
            let (w, h) = kind.face_dims(24);
            let all = stats.fast_texels + stats.exact_texels + stats.fill_texels;
            assert_eq!(all, w * h * kind.faces());
        }
    }

    #[test]
    fn it_agrees_with_a_dense_box_build_on_a_smooth_environment() {
        // A smooth field: the 16×16 box build is converged to ~1e-5 here, so both the 4×4
        // build and the footprint build are measured against the same answer.
        let env = smooth_env(256, 128, |d| {
            [0.5 + 0.5 * d.x, (d.y * d.z).abs(), 0.2 + d.z * d.z]
        });
        let src = EnvView::new(Kind::LatLongMitsuba, vec![env.view()]).unwrap();
        let view = DMat3::from_rotation_y(0.3) * DMat3::from_rotation_x(-0.5);
        for &kind in Kind::ALL {
            let box_plan = |k| Plan {
                kind,
                size: 48,
                samples: k,
                recon: Recon::Box,
                view,
            };
            let dense = resample(&src, Filter::Bilinear, &box_plan(16)).unwrap();
            let four = resample(&src, Filter::Bilinear, &box_plan(4)).unwrap();
            let plan = FootprintPlan {
                kind,
                size: 48,
                view,
            };
            let (fp, stats) = resample_footprint(&src, Filter::Bilinear, &plan).unwrap();
            let err = |m: &EnvMap| {
                let mut s = 0.0;
                let mut n = 0.0;
                for (a, b) in m.faces.iter().zip(&dense.faces) {
                    for (x, y) in a.data.iter().zip(&b.data) {
                        s += f64::from(x - y).powi(2);
                        n += 1.0;
                    }
                }
                (s / n).sqrt()
            };
            let (e_fp, e_4) = (err(&fp), err(&four));
            // At most the 4×4 build's error plus 2e-4 (its own level here is ~1e-4 to 1e-3:
            // texels straddling a sphere map's or paraboloid's rim, whose in-disk part the
            // two builds sample differently).
            assert!(
                e_fp <= e_4 + 2e-4,
                "{kind:?}: footprint {e_fp:.3e} vs 4x4 {e_4:.3e}"
            );
            assert!(stats.fast_texels > 0, "{kind:?}: {stats:?}");
        }
    }

    #[test]
    fn a_wrong_view_is_caught_by_the_dense_comparison() {
        // The comparison above can fail: the same build for another view is far off.
        let env = smooth_env(128, 64, |d| {
            [0.5 + 0.5 * d.x, 0.5 + 0.5 * d.y, 0.5 + 0.5 * d.z]
        });
        let src = EnvView::new(Kind::LatLongMitsuba, vec![env.view()]).unwrap();
        let plan = |view| FootprintPlan {
            kind: Kind::SphereGl,
            size: 32,
            view,
        };
        let (a, _) = resample_footprint(&src, Filter::Bilinear, &plan(DMat3::IDENTITY)).unwrap();
        let (b, _) =
            resample_footprint(&src, Filter::Bilinear, &plan(DMat3::from_rotation_y(0.2))).unwrap();
        let worst = a.faces[0]
            .data
            .iter()
            .zip(&b.faces[0].data)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0_f32, f32::max);
        assert!(worst > 0.05, "{worst}");
    }
}
