//! The renderer's fast path for its most common frame: the analytic mirror sphere
//! ([`Sphere`]), one ray per pixel centre (or k×k per pixel, below), shaded by a sphere map
//! (`spheremap-pixel`, `-stale`, `-eyelocked`). It computes exactly what
//! [`super::Shader::centre_row`] computes, bit for bit (pinned by
//! `fast_sphere_rows_equal_the_general_path_bit_for_bit`), organised for throughput:
//!
//! 1. one branch-free pass over the row: ray direction ([`Camera::dir_at`]), ray–sphere hit
//!    ([`Sphere::hit_lanes`]), reflection and rotation into the map's eye space, the mask,
//!    coverage, normal and depth outputs, and the lookup direction (the eye-space reflection
//!    on a hit, the ray itself on a miss);
//! 2. the (u, v) of every lookup direction: the sphere's hits in a row form one run of
//!    pixels (the sphere is convex), so [`sphere_uv_lanes`] runs over the span from the
//!    row's first hit to its last and [`latlong_uv_lanes`] over the rest, both without
//!    branches and without gathering the pixels into lists first (a miss inside the span,
//!    which rounding could make at the disk's edge, is looked up on its own);
//! 3. the bilinear lookups, in pixel order.
//!
//! With [`Texgen::Gl`] (`spheremap-pixel` only) step 2's sphere-map run is GL's float32
//! arithmetic on each hit's eye-space position and normal instead ([`super::gl_pixel_uv`],
//! the function the general path calls), in a pass of its own over the row's hits.
//!
//! For a rough or diffuse object's prefiltered sphere map ([`Shading`], the map methods of
//! [`super::prefiltered`]) the same row computes what that module's general path computes, bit
//! for bit (pinned by `fast_prefiltered_rows_equal_the_general_path_bit_for_bit`): a diffuse
//! hit looks up its normal instead of the reflection in step 1, and a last pass over the
//! row's hits multiplies their colour by the split sum's second factor (a rough conductor's
//! `E(n·v)`, a diffuse object's albedo), in that module's arithmetic.
//!
//! With `k`×`k` rays per pixel ([`SphereRows::supersampled_row`]) each sub-ray row (the
//! sub-pixel offsets `((a + ½)/k, (b + ½)/k)`) is one such row pass into scratch rows; the
//! passes' colours are summed per pixel in f64 in the general paths' order and scaled by
//! `1/k²`, which gives their box-filtered pixels bit for bit (pinned by the same two tests at
//! k = 1, 2, 3).
//!
//! The whole row is compiled three times, for AVX-512, AVX2 and the baseline, and chosen at
//! run time ([`Level::detect`], [`crate::math::simd`]). The values do not
//! depend on the choice: Rust never contracts into FMA implicitly, and every build runs the
//! same IEEE operations in the same order (pinned by the same test, which runs every level
//! the CPU has).

use crate::envmap::param::latlong_mitsuba::{latlong_lookup, latlong_lookup_uv, latlong_uv_lanes};
use crate::envmap::param::sphere_gl::{sphere_uv_lanes, spheremap_lookup, spheremap_lookup_uv};
use crate::envmap::prefilter::dfg::AlbedoCurve;
use crate::geometry::shape::Shape;
use crate::geometry::sphere::{RayConstants, Sphere};
use crate::image::lanes::bilinear3_lanes;
use crate::image::ImageView;
use crate::math::reflect::reflect;
use crate::math::simd::{interleave3, Level};
use crate::render::camera::Camera;
use crate::render::method::Method;
use crate::render::Texgen;
use glam::{DMat3, DVec3};

/// One pixel row's outputs, with any old values: the fast path writes every value.
pub(super) struct Row<'a> {
    pub color: &'a mut [f32],
    pub mask: &'a mut [bool],
    pub coverage: &'a mut [f32],
    pub normals: &'a mut [f32],
    pub depth: &'a mut [f32],
}

/// Everything the fast rows need, fixed for the frame.
pub(super) struct SphereRows<'a> {
    pub env: ImageView<'a>,
    pub map: ImageView<'a>,
    /// World → the eye space the map is looked up in.
    pub to_map: DMat3,
    pub camera: &'a Camera,
    pub sphere: Sphere,
    pub rays: RayConstants,
    /// Per-column film coefficients ([`Camera::film_x`] at the pixel centre).
    pub cx: &'a [f64],
    pub level: Level,
    /// How the hits' sphere-map coordinates are computed (see the module docs).
    pub texgen: Texgen,
    /// What a hit's colour is: the mirror's map value, or a prefiltered map's scaled.
    pub shading: Shading<'a>,
}

/// Whether a frame takes the fast rows: the analytic sphere (`shape`), any `k`×`k` rays per
/// pixel (one pass per sub-ray row for `k` ≥ 2, [`SphereRows::supersampled_row`]), a map
/// read per pixel (`spheremap-pixel`, `-stale`, `-eyelocked`), contiguous environment and
/// map images, and a vector level (`fast`; `None` forces the general path).
/// Returns the level and the sphere.
pub(super) fn fast_case<'s, S: Shape + ?Sized>(
    fast: Option<Level>,
    shape: &'s S,
    method: Method,
    env: &ImageView<'_>,
    map: &ImageView<'_>,
) -> Option<(Level, &'s Sphere)> {
    let pixelwise = matches!(
        method,
        Method::SpheremapPixel | Method::SpheremapStale | Method::SpheremapEyelocked
    );
    let ch = env.channels;
    let contiguous = env.data.len() == env.width * env.height * ch
        && map.data.len() == map.width * map.height * ch;
    match (fast, shape.as_sphere()) {
        (Some(level), Some(sphere)) if pixelwise && contiguous => Some((level, sphere)),
        _ => None,
    }
}

/// What a hit looks up and what multiplies the value (module docs; the rules are
/// [`super::prefiltered`]'s).
#[derive(Clone, Copy)]
pub(crate) enum Shading<'a> {
    /// The reflection's map value, as it is.
    Mirror,
    /// A rough conductor: the reflection's value times `E(clamp(n·(-d), 0, 1))`.
    Rough(&'a AlbedoCurve),
    /// A diffuse object: the normal's value times the albedo per channel.
    Diffuse([f64; 4]),
}

/// Per-thread scratch of the fast rows, reused from row to row.
#[derive(Default)]
pub(super) struct SphereScratch {
    /// Lookup direction (SoA): the eye-space reflection on a hit, the ray on a miss.
    lx: Vec<f64>,
    ly: Vec<f64>,
    lz: Vec<f64>,
    u: Vec<f64>,
    v: Vec<f64>,
    ok: Vec<bool>,
    /// `n·(-d)` of each hit, clamped to [0, 1] (for [`Shading::Rough`]).
    mu: Vec<f64>,
    /// The shading normal (SoA), interleaved into the output at the end of the row.
    nx: Vec<f32>,
    ny: Vec<f32>,
    nz: Vec<f32>,
    /// The colour (SoA) of the RGB passes, and where they did not apply.
    r: Vec<f32>,
    g: Vec<f32>,
    b: Vec<f32>,
    fix: Vec<bool>,
    hit: Vec<bool>,
}

/// Per-thread scratch of the supersampled fast rows ([`SphereRows::supersampled_row`]).
#[derive(Default)]
pub(super) struct SuperScratch {
    rows: SphereScratch,
    /// The pixels' colour sums and hit counts.
    acc: Vec<f64>,
    hits: Vec<u32>,
    /// One sub-ray row's outputs.
    color: Vec<f32>,
    mask: Vec<bool>,
    coverage: Vec<f32>,
    normals: Vec<f32>,
    depth: Vec<f32>,
}

impl SuperScratch {
    /// The scratch of the one-ray rows.
    pub(super) fn rows(&mut self) -> &mut SphereScratch {
        &mut self.rows
    }
}

impl SphereRows<'_> {
    /// Row `j` into `out`, every value of it written, compiled for `self.level`. Returns the
    /// number of refused lookups (non-finite directions: never for a finite scene; the
    /// caller reports them and discards the frame).
    pub(super) fn row(&self, j: usize, out: Row<'_>, sc: &mut SphereScratch) -> usize {
        self.row_at(self.cx, self.camera.film_y(j, 0.5), out, sc)
    }

    /// The rays of film coefficients `cx[i]` ([`Camera::film_x`]) and `cy`
    /// ([`Camera::film_y`]) into `out`, as [`SphereRows::row`] does for the pixel centres.
    fn row_at(&self, cx: &[f64], cy: f64, out: Row<'_>, sc: &mut SphereScratch) -> usize {
        match self.level {
            Level::Baseline => self.row_impl(cx, cy, out, sc),
            // SAFETY: `Level::detect` / `Level::available` chose these levels only where the
            // CPU has the features.
            #[cfg(target_arch = "x86_64")]
            Level::Avx2 => unsafe { self.row_avx2(cx, cy, out, sc) },
            #[cfg(target_arch = "x86_64")]
            Level::Avx512 => unsafe { self.row_avx512(cx, cy, out, sc) },
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn row_avx2(&self, cx: &[f64], cy: f64, out: Row<'_>, sc: &mut SphereScratch) -> usize {
        self.row_impl(cx, cy, out, sc)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx512bw,avx2")]
    unsafe fn row_avx512(
        &self,
        cx: &[f64],
        cy: f64,
        out: Row<'_>,
        sc: &mut SphereScratch,
    ) -> usize {
        self.row_impl(cx, cy, out, sc)
    }

    /// Row `j` with `k`×`k` stratified rays per pixel (`k` ≥ 2), box-filtered: what the
    /// general paths' supersampled rows compute (`Shader::supersampled_row`,
    /// [`super::prefiltered`]'s `shade_frame`), bit for bit. `cxs[a]` holds the film
    /// coefficients of sub-column `a` (offset `(a + ½)/k`). Each sub-ray row is a
    /// [`SphereRows::row_at`] pass; their colours are summed in f64 in the general paths'
    /// order (sub-row `b` outer, sub-column `a` inner) and scaled by `1/k²`; the coverage is
    /// the fraction of hits; the mask, normals and depth are the pixel-centre ray's (for an
    /// odd `k` one of the sub-rays: `((k-1)/2 + ½)/k` is ½ exactly; for an even `k` a pass of
    /// its own, whose colour, not part of the pixel's, is dropped with its refusals).
    /// Returns the number of refused lookups.
    pub(super) fn supersampled_row(
        &self,
        j: usize,
        k: usize,
        cxs: &[Vec<f64>],
        out: Row<'_>,
        sc: &mut SuperScratch,
    ) -> usize {
        let n = self.cx.len();
        let ch = out.color.len() / n.max(1);
        sc.acc.clear();
        sc.acc.resize(n * ch, 0.0);
        sc.hits.clear();
        sc.hits.resize(n, 0);
        sc.color.resize(n * ch, 0.0);
        sc.mask.resize(n, false);
        sc.coverage.resize(n, 0.0);
        sc.normals.resize(3 * n, 0.0);
        sc.depth.resize(n, 0.0);
        let centre = (k % 2 == 1).then_some(k / 2);
        if centre.is_none() {
            let row = Row {
                color: &mut sc.color,
                mask: &mut *out.mask,
                coverage: &mut sc.coverage,
                normals: &mut *out.normals,
                depth: &mut *out.depth,
            };
            self.row_at(self.cx, self.camera.film_y(j, 0.5), row, &mut sc.rows);
        }
        let mut bad = 0usize;
        for b in 0..k {
            let cy = self.camera.film_y(j, (b as f64 + 0.5) / k as f64);
            for (a, cx) in cxs.iter().enumerate().take(k) {
                let is_centre = centre == Some(a) && centre == Some(b);
                let row = if is_centre {
                    Row {
                        color: &mut sc.color,
                        mask: &mut *out.mask,
                        coverage: &mut sc.coverage,
                        normals: &mut *out.normals,
                        depth: &mut *out.depth,
                    }
                } else {
                    Row {
                        color: &mut sc.color,
                        mask: &mut sc.mask,
                        coverage: &mut sc.coverage,
                        normals: &mut sc.normals,
                        depth: &mut sc.depth,
                    }
                };
                bad += self.row_at(cx, cy, row, &mut sc.rows);
                let hit: &[bool] = if is_centre { out.mask } else { &sc.mask };
                for (s, &v) in sc.acc.iter_mut().zip(&sc.color) {
                    *s += f64::from(v);
                }
                for (h, &m) in sc.hits.iter_mut().zip(hit) {
                    *h += u32::from(m);
                }
            }
        }
        let inv = 1.0 / (k * k) as f64;
        for (o, &s) in out.color.iter_mut().zip(&sc.acc) {
            *o = (s * inv) as f32;
        }
        for (c, &h) in out.coverage.iter_mut().zip(&sc.hits) {
            *c = (f64::from(h) * inv) as f32;
        }
        bad
    }

    // Always inlined, so that each caller's target features compile the loops. One
    // function: the passes share the row's slices and read best in order.
    #[allow(clippy::inline_always, clippy::too_many_lines)]
    #[inline(always)]
    fn row_impl(&self, cx: &[f64], cy: f64, out: Row<'_>, sc: &mut SphereScratch) -> usize {
        let n = cx.len();
        for v in [
            &mut sc.lx, &mut sc.ly, &mut sc.lz, &mut sc.u, &mut sc.v, &mut sc.mu,
        ] {
            v.resize(n, 0.0);
        }
        for v in [&mut sc.nx, &mut sc.ny, &mut sc.nz] {
            v.resize(n, 0.0);
        }
        sc.ok.resize(n, false);
        sc.hit.resize(n, false);
        let (mask, cov, depth) = (
            &mut out.mask[..n],
            &mut out.coverage[..n],
            &mut out.depth[..n],
        );
        let normals = &mut out.normals[..3 * n];
        let (lx, ly, lz) = (&mut sc.lx[..n], &mut sc.ly[..n], &mut sc.lz[..n]);
        let mu = &mut sc.mu[..n];
        let (nx, ny, nz) = (&mut sc.nx[..n], &mut sc.ny[..n], &mut sc.nz[..n]);
        let (u, v, ok, hit) = (
            &mut sc.u[..n],
            &mut sc.v[..n],
            &mut sc.ok[..n],
            &mut sc.hit[..n],
        );

        // 1. Rays, hits, per-pixel outputs and lookup directions, without branches: first
        // every ray and whether it can hit (`disc >= 0`), then the hit itself only over the
        // span of those (outside it every ray misses).
        let b = self.camera.row_term(cy);
        for i in 0..n {
            let d = self.camera.dir_at(cx[i], b);
            (lx[i], ly[i], lz[i]) = (d.x, d.y, d.z);
            hit[i] = Sphere::discriminant(&self.rays, d).1 >= 0.0;
        }
        let (c0, c1) = span(hit);
        // A diffuse hit looks up its normal (a select, so the loop stays branch-free); only a
        // rough conductor needs n·(-d) (a test on a constant, hoisted out of the loop).
        let by_normal = matches!(self.shading, Shading::Diffuse(_));
        let rough = matches!(self.shading, Shading::Rough(_));
        for i in c0..c1 {
            let d = DVec3::new(lx[i], ly[i], lz[i]);
            let h = self.sphere.hit_lanes(&self.rays, d, 0.0, f64::INFINITY);
            let refl = DVec3::from(reflect(d.to_array(), h.normal.to_array()));
            let q = if by_normal { h.normal } else { refl };
            let r = self.to_map * q;
            let l = if h.hit { r } else { d };
            (lx[i], ly[i], lz[i]) = (l.x, l.y, l.z);
            if rough {
                mu[i] = (-d.dot(h.normal)).clamp(0.0, 1.0);
            }
            hit[i] = h.hit;
            cov[i] = if h.hit { 1.0 } else { 0.0 };
            depth[i] = if h.hit { h.t as f32 } else { 0.0 };
            let nf = h.normal.as_vec3();
            nx[i] = if h.hit { nf.x } else { 0.0 };
            ny[i] = if h.hit { nf.y } else { 0.0 };
            nz[i] = if h.hit { nf.z } else { 0.0 };
        }
        // Outside the span every ray misses: plain fills (no per-pixel loop).
        for r in [0..c0, c1..n] {
            hit[r.clone()].fill(false);
            cov[r.clone()].fill(0.0);
            depth[r.clone()].fill(0.0);
            for c in [&mut *nx, &mut *ny, &mut *nz] {
                c[r.clone()].fill(0.0);
            }
        }
        mask.copy_from_slice(hit);
        interleave3(self.level, nx, ny, nz, normals);
        let mask = &*hit;

        // 2. (u, v): the sphere map over the span of hits, the lat-long image elsewhere.
        let (lo, hi) = span(mask);
        let split = lo;
        let gl = self.texgen == Texgen::Gl;
        uv_run(latlong_uv_lanes, lx, ly, lz, u, v, ok, 0, split);
        if gl {
            // GL's texgen from each hit's eye-space position and normal: the ray and the hit
            // again (the same values as pass 1), then `gl_pixel_uv`, as the general path does.
            for i in lo..hi {
                ok[i] = false;
                if !mask[i] {
                    continue; // a miss in the span: looked up on its own, below
                }
                let d = self.camera.dir_at(cx[i], b);
                let h = self.sphere.hit_lanes(&self.rays, d, 0.0, f64::INFINITY);
                if let Some([uu, vv]) = super::gl_pixel_uv(&self.to_map, d, h.t, h.normal) {
                    (u[i], v[i], ok[i]) = (uu, vv, true);
                }
            }
        } else {
            uv_run(sphere_uv_lanes, lx, ly, lz, u, v, ok, split, hi);
        }
        uv_run(latlong_uv_lanes, lx, ly, lz, u, v, ok, hi, n);

        // 3. The lookups: for RGB, branch-free bilinear passes over the span (sphere map) and
        // the rest (lat-long), then the per-pixel lookup wherever those passes do not apply.
        let ch = self.env.channels;
        let row = &mut out.color[..n * ch];
        let mut bad = 0usize;
        if ch == 3 {
            for c in [&mut sc.r, &mut sc.g, &mut sc.b] {
                c.resize(n, 0.0);
            }
            sc.fix.resize(n, false);
            let (cr, cg, cb, fix) = (
                &mut sc.r[..n],
                &mut sc.g[..n],
                &mut sc.b[..n],
                &mut sc.fix[..n],
            );
            let (mw, mh) = (self.map.width as f64, self.map.height as f64);
            let (ew, eh) = (self.env.width as f64, self.env.height as f64);
            // The coordinates of `spheremap_lookup_uv` and `latlong_lookup_uv`.
            let smap_xy = |u: f64, v: f64| (u * mw - 0.5, (1.0 - v) * mh - 0.5);
            let env_xy = |u: f64, v: f64| (u * ew - 0.5, v * (eh - 1.0));
            let env = &self.env;
            let runs = [(0, split, false), (split, hi, true), (hi, n, false)];
            for (a, b, on_map) in runs {
                if a >= b {
                    continue;
                }
                let run = a..b;
                let (uu, vv, f) = (&u[run.clone()], &v[run.clone()], &mut fix[run.clone()]);
                let (r, g, bl) = (
                    &mut cr[run.clone()],
                    &mut cg[run.clone()],
                    &mut cb[run.clone()],
                );
                // Where the pass does not apply: a (u, v) outside its kernel's common case,
                // and in the span a miss (its (u, v) came from the sphere-map kernel).
                let (okr, hr) = (&ok[run.clone()], &mask[run]);
                if on_map {
                    bilinear3_lanes::<false>(&self.map, smap_xy, uu, vv, f, r, g, bl);
                    for ((f, &o), &h) in f.iter_mut().zip(okr).zip(hr) {
                        *f |= !(o && h);
                    }
                } else {
                    bilinear3_lanes::<true>(env, env_xy, uu, vv, f, r, g, bl);
                    for (f, &o) in f.iter_mut().zip(okr) {
                        *f |= !o;
                    }
                }
            }
            interleave3(self.level, cr, cg, cb, row);
            if fix.iter().fold(false, |a, &f| a | f) {
                for i in (0..n).filter(|&i| fix[i]) {
                    if gl && mask[i] && !ok[i] {
                        bad += 1; // GL's arithmetic divides by zero: refused, as in general
                        continue;
                    }
                    let uv_ok = ok[i] && (mask[i] || !(lo..hi).contains(&i));
                    let (dir, px) = ([lx[i], ly[i], lz[i]], &mut row[3 * i..3 * i + 3]);
                    bad += self.lookup_one(mask[i], uv_ok, dir, [u[i], v[i]], px);
                }
            }
            self.scale_hits(row, ch, &mask[lo..hi], &mu[lo..hi], lo);
            return bad;
        }
        row.fill(0.0);
        for (i, px) in row.chunks_exact_mut(ch).enumerate() {
            if gl && mask[i] && !ok[i] {
                bad += 1;
                continue;
            }
            let uv_ok = ok[i] && (mask[i] || !(lo..hi).contains(&i));
            bad += self.lookup_one(mask[i], uv_ok, [lx[i], ly[i], lz[i]], [u[i], v[i]], px);
        }
        self.scale_hits(row, ch, &mask[lo..hi], &mu[lo..hi], lo);
        bad
    }

    /// The split sum's second factor on the row's hits (`hit[t]`, `mu[t]` for pixel
    /// `lo + t`): `(s · value) as f32` per channel, the general path's arithmetic
    /// ([`super::prefiltered`]); nothing for a mirror.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn scale_hits(&self, row: &mut [f32], ch: usize, hit: &[bool], mu: &[f64], lo: usize) {
        let px = row[lo * ch..].chunks_exact_mut(ch);
        match self.shading {
            Shading::Mirror => {}
            Shading::Rough(curve) => {
                for ((p, &h), &m) in px.zip(hit).zip(mu) {
                    if h {
                        let e = curve.at(m);
                        for o in p {
                            *o = (e * f64::from(*o)) as f32;
                        }
                    }
                }
            }
            Shading::Diffuse(a) => {
                for (p, &h) in px.zip(hit) {
                    if h {
                        for (c, o) in p.iter_mut().enumerate() {
                            *o = (a[c.min(3)] * f64::from(*o)) as f32;
                        }
                    }
                }
            }
        }
    }

    /// One pixel's lookup as the general path does it: the sphere map on a hit, the lat-long
    /// image on a miss, from `uv` where `uv_ok` (it came from the right `*_lanes` kernel, in
    /// its common case), else from the direction. Returns 1 for a refused lookup.
    #[inline]
    fn lookup_one(
        &self,
        hit: bool,
        uv_ok: bool,
        dir: [f64; 3],
        uv: [f64; 2],
        px: &mut [f32],
    ) -> usize {
        match (hit, uv_ok) {
            (true, true) => {
                spheremap_lookup_uv(&self.map, uv, px);
                0
            }
            (true, false) => usize::from(!spheremap_lookup(&self.map, dir, px)),
            (false, true) => {
                latlong_lookup_uv(&self.env, uv, px);
                0
            }
            (false, false) => usize::from(!latlong_lookup(&self.env, dir, px)),
        }
    }
}

/// The range from the first true flag to the last (`(n, n)` when none is).
fn span(flags: &[bool]) -> (usize, usize) {
    let n = flags.len();
    match (
        flags.iter().position(|&m| m),
        flags.iter().rposition(|&m| m),
    ) {
        (Some(a), Some(b)) => (a, b + 1),
        _ => (n, n),
    }
}

/// `(u[i], v[i], ok[i]) = f(x[i], y[i], z[i])` for `i` in `a..b` (a loop without branches).
#[allow(clippy::inline_always)]
#[inline(always)]
fn uv_run(
    f: impl Fn(f64, f64, f64) -> (f64, f64, bool),
    x: &[f64],
    y: &[f64],
    z: &[f64],
    u: &mut [f64],
    v: &mut [f64],
    ok: &mut [bool],
    a: usize,
    b: usize,
) {
    if a >= b {
        return;
    }
    let (x, y, z) = (&x[a..b], &y[a..b], &z[a..b]);
    let (u, v, ok) = (&mut u[a..b], &mut v[a..b], &mut ok[a..b]);
    for i in 0..x.len() {
        (u[i], v[i], ok[i]) = f(x[i], y[i], z[i]);
    }
}
