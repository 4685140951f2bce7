//! Lat-long (Mitsuba) → GL cube map, unrotated, one sample per texel, bilinear, RGB: the
//! conversion issue 15's cube target times against `py360convert.e2c` with OpenCV. It models
//! what this case needs and no more:
//!
//! - **Side faces** (+X, -X, +Z, -Z). At texel `(sc, tc)` their directions are `(±1, -tc, ∓sc)`
//!   and `(±sc, -tc, ±1)` (`CubeGl::face_point`, before normalising: the lat-long angles are
//!   `atan2`s, which do not see the length). So the lat-long `u = atan2(x, -z)/2π` of a side
//!   face depends on the column alone, and `v = atan2(√(x² + z²), y)/π = atan2(√(1 + sc²),
//!   -tc)/π` on the column's `√(1 + sc²)` and the row, and is the same on all four faces.
//!   The x taps are computed once per column and call ([`Columns`]), the y taps once per texel
//!   for the four faces, and columns `i` and `n - 1 - i` (`±sc`) have the same `v`: an eighth
//!   of an `atan2` a texel.
//! - **Top and bottom faces**, rows `j` and `n - 1 - j` together: `(±sc, 1, ±tc)` and
//!   `(±sc, -1, ±tc)` have the same component magnitudes, so the eight texels of columns `i`
//!   and `n - 1 - i` share their `atan2`s' polynomials, a quarter of an `atan2` a texel
//!   ([`caps_impl`]). The x taps of one `u` serve two of the four rows, the y taps of one `v`
//!   two.
//! - **The fetch**: a bilinear weight is the product of an x factor and a y factor, so the
//!   blend takes the factors, rounded to f32 once (per column on a side face, per texel on a
//!   cap), not the four products: `(gy·(gx·A) + fy·(gx·C)) + (gy·(fx·B) + fy·(fx·D))` in f32
//!   ([`blend`]). The two taps on a panorama row are adjacent pixels (but at the wrap
//!   column), so each row is one 8-lane load ([`blend_avx2`]); the texel's 3 values and one
//!   more are stored at once (the extra one is the next texel's, written after).
//!
//! Its values are not the generic resampler's bits (which normalises each direction, uses the
//! fast `atan2` for `u` too, and blends in f64), but within a bound a test pins
//! (`the_upright_kernel_is_the_generic_path_within_f32_rounding`): the lat-long coordinates
//! agree to ~1e-9 texels, and the f32 blend is within `6·2⁻²⁴·max|tap|` of the exact one. So
//! `SPHEREMAP_GENERIC_KERNELS` does not apply here (it switches only kernels with the generic
//! path's bits: see [`crate::envmap::convert::resample::fused_kernels`]); a rotated cube goes
//! through [`crate::envmap::convert::latlong_to_cube`], which has them.
//!
//! `benchmarks/speed.py` times the whole call against py360convert (BENCHMARKS.md (b)).
//! Tried and dropped, measured side by side on its 2-core Xeon: non-temporal stores (1.6x
//! slower), one face's whole row at a time (1.15x slower), AVX-512 gathers (slower than
//! one 4-value load per tap), blocks of 32 or 128 texels (64 is the fastest). On its 2-core
//! EPYC, side by side: the factored blend with one 8-lane load a row, with the caps' taps
//! shared by two rows, 1.25x faster on one thread (1.18x on two) than four 4-value loads,
//! four f32 weights and taps per row; non-temporal stores of whole blocks from an L1 buffer,
//! 1.7x slower; the per-texel load checks made once per block, no faster. Sharing the `v`
//! of columns `i` and `n - 1 - i` (sides) and the polynomials of their `atan2`s (caps): 1.10x
//! faster on one thread and on two; pairing the side faces' rows `j` and `n - 1 - j` as
//! well (their `atan2`s' polynomials): no faster again; the caps in bands of 1 to 8 row
//! pairs, their column blocks outside (so that a block's panorama lines serve the band's
//! rows): 1.05–1.12x slower; the per-row tables not zeroed before they are written: no
//! faster.

// inline(always) throughout: the row functions and their helpers must be inlined into the
// `#[target_feature]` wrappers of side_row and caps_row to be compiled for that level (a
// closure or a plain call was tried: not inlined, `floor` became a libm call, 2x slower).
#![allow(clippy::inline_always)]

use crate::envmap::param::latlong_mitsuba::u_of_angle;
use crate::image::ImageView;
use crate::math::fastmath;
use crate::math::simd::Level;
use rayon::prelude::*;
use std::mem::MaybeUninit;

/// Texels per block: a block's taps (24 bytes a texel) stay in L1.
const BLOCK: usize = 64;

/// Whether this kernel takes a panorama (RGB, which `latlong_to_cube` checks first): every
/// tap's offset, plus the 4 values a load reads, below 2³¹ (so offsets are 32-bit).
pub(crate) fn covers(env: &ImageView<'_>) -> bool {
    env.width >= 1 && env.data.len() < (i32::MAX as usize) - 4
}

/// The six `n×n` RGB faces (GL order: +X, -X, +Y, -Y, +Z, -Z) of the unrotated cube map of
/// the lat-long `env` into `faces` (`n·n·3` values each, contents ignored: every value is
/// written). The caller checked [`covers`] and the sizes.
pub(crate) fn fill(env: &ImageView<'_>, n: usize, faces: [&mut [MaybeUninit<f32>]; 6]) {
    fill_at(Level::detect(), env, n, faces);
}

/// [`fill`] compiled for vector level `level` (one the CPU has).
fn fill_at(level: Level, env: &ImageView<'_>, n: usize, faces: [&mut [MaybeUninit<f32>]; 6]) {
    let cols = Columns::new(env, n);
    let [f0, f1, f2, f3, f4, f5] = faces;
    let row = n * 3;
    let sides = f0
        .chunks_mut(row)
        .zip(f1.chunks_mut(row))
        .zip(f4.chunks_mut(row).zip(f5.chunks_mut(row)))
        .enumerate()
        .map(|(j, ((a, b), (c, d)))| Task::Side(j, [a, b, c, d]));
    // The top and bottom faces' rows j and n - 1 - j together (see caps_impl); the middle
    // row of an odd size alone.
    let (mut tops, mut bottoms) = (f2.chunks_mut(row), f3.chunks_mut(row));
    let mut caps = Vec::with_capacity(n.div_ceil(2));
    for j in 0..n / 2 {
        let (t, b) = (tops.next(), bottoms.next());
        let (tm, bm) = (tops.next_back(), bottoms.next_back());
        caps.push(Task::Caps(j, [t, b, tm, bm]));
    }
    if n % 2 == 1 {
        caps.push(Task::Caps(n / 2, [tops.next(), bottoms.next(), None, None]));
    }
    let tasks: Vec<Task<'_>> = sides.chain(caps).collect();
    tasks.into_par_iter().with_min_len(2).for_each(|t| match t {
        Task::Side(j, rows) => side_row(level, env, &cols, j, rows),
        Task::Caps(j, rows) => caps_row(level, env, n, j, rows),
    });
}

/// The six faces `fill` takes from an iterator of them (its first six; empty ones if it has
/// fewer, which `fill`'s size check upstream rules out).
pub(crate) fn six<'a>(
    mut faces: impl Iterator<Item = &'a mut [MaybeUninit<f32>]>,
) -> [&'a mut [MaybeUninit<f32>]; 6] {
    std::array::from_fn(|_| faces.next().unwrap_or_default())
}

/// One parallel task: row `j` of the four side faces (+X, -X, +Z, -Z), or rows `j` and
/// `n - 1 - j` of the top and bottom faces ([`CapRows`]).
enum Task<'a> {
    Side(usize, [&'a mut [MaybeUninit<f32>]; 4]),
    Caps(usize, CapRows<'a>),
}

/// Row `j` of the top face, of the bottom face, then row `n - 1 - j` of each (`None` for the
/// middle row of an odd size, which is its own mirror).
type CapRows<'a> = [Option<&'a mut [MaybeUninit<f32>]>; 4];

/// Row `j` of the four side faces, compiled for `level` (one the CPU has: [`Level::detect`]
/// or [`Level::available`]). The values do not depend on the level.
fn side_row(
    level: Level,
    env: &ImageView<'_>,
    cols: &Columns,
    j: usize,
    rows: [&mut [MaybeUninit<f32>]; 4],
) {
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512vl")]
    unsafe fn avx512(e: &ImageView<'_>, c: &Columns, j: usize, r: [&mut [MaybeUninit<f32>]; 4]) {
        side_impl::<true>(e, c, j, r);
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn avx2(e: &ImageView<'_>, c: &Columns, j: usize, r: [&mut [MaybeUninit<f32>]; 4]) {
        side_impl::<true>(e, c, j, r);
    }
    match level {
        Level::Baseline => side_impl::<false>(env, cols, j, rows),
        // SAFETY: the caller's level is one the CPU has.
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => unsafe { avx2(env, cols, j, rows) },
        #[cfg(target_arch = "x86_64")]
        Level::Avx512 => unsafe { avx512(env, cols, j, rows) },
    }
}

/// Rows `j` and `n - 1 - j` of the top and bottom faces, compiled for `level` (as
/// [`side_row`]).
fn caps_row(level: Level, env: &ImageView<'_>, n: usize, j: usize, rows: CapRows<'_>) {
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512vl")]
    unsafe fn avx512(e: &ImageView<'_>, n: usize, j: usize, r: CapRows<'_>) {
        caps_impl::<true>(e, n, j, r);
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn avx2(e: &ImageView<'_>, n: usize, j: usize, r: CapRows<'_>) {
        caps_impl::<true>(e, n, j, r);
    }
    match level {
        Level::Baseline => caps_impl::<false>(env, n, j, rows),
        // SAFETY: the caller's level is one the CPU has.
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => unsafe { avx2(env, n, j, rows) },
        #[cfg(target_arch = "x86_64")]
        Level::Avx512 => unsafe { avx512(env, n, j, rows) },
    }
}

/// The side faces' per-column tables, faces +X, -X, +Z, -Z in that order.
struct Columns {
    /// `√(1 + sc²)` of each column.
    rho: Vec<f64>,
    /// Per face and column: the offsets (×3) of the x taps' two panorama columns, and their
    /// weights `1 - fx` and `fx` (rounded to f32).
    ia: [Vec<u32>; 4],
    ib: [Vec<u32>; 4],
    gx: [Vec<f32>; 4],
    fx: [Vec<f32>; 4],
}

impl Columns {
    fn new(env: &ImageView<'_>, n: usize) -> Columns {
        let w = env.width as f64;
        let sc: Vec<f64> = (0..n).map(|i| texel_centre(i, n)).collect();
        // From signed_centre, exactly antisymmetric, so that rho is exactly the same at
        // columns i and n - 1 - i (side_impl computes half a row's y and mirrors it); within
        // an ulp of sc (texel_centre, what the x taps use).
        let rho = (0..n)
            .map(|i| {
                let s = signed_centre(i, n);
                (1.0 + s * s).sqrt()
            })
            .collect();
        // (x, -z) of each side face's direction at column sc (y = -tc on all four).
        let xz: [fn(f64) -> (f64, f64); 4] = [
            |s| (1.0, s),   // +X: (1, -tc, -sc)
            |s| (-1.0, -s), // -X: (-1, -tc, sc)
            |s| (s, -1.0),  // +Z: (sc, -tc, 1)
            |s| (-s, 1.0),  // -Z: (-sc, -tc, -1)
        ];
        let mut c = Columns {
            rho,
            ia: Default::default(),
            ib: Default::default(),
            gx: Default::default(),
            fx: Default::default(),
        };
        for (k, f) in xz.iter().enumerate() {
            for &s in &sc {
                let (a, b) = f(s);
                // LatLongMitsuba's u (libm's atan2: once per column) and pixel rule.
                let (ia, ib, fx) = x_taps(u_of_angle(a.atan2(b)) * w - 0.5, w);
                let (g, f) = factors(fx);
                c.ia[k].push(ia);
                c.ib[k].push(ib);
                c.gx[k].push(g);
                c.fx[k].push(f);
            }
        }
        c
    }
}

/// `CubeGl::face_point`'s coordinate of texel `i`'s centre on a face `n` texels wide, in the
/// same arithmetic: `(i + ½)·(2/n) - 1`.
#[inline(always)]
fn texel_centre(i: usize, n: usize) -> f64 {
    // i as f64 is exact (i < 2⁵³).
    (i as f64 + 0.5) * (2.0 / n as f64) - 1.0
}

/// The x taps of pixel coordinate `x = u·W - ½` (u in `[0, 1)`, so `x ∈ [-½, W - ½)`) on a
/// panorama `w` pixels wide, `Wrap::Repeat`: the two columns' offsets (×3) and the second
/// one's weight.
#[inline(always)]
fn x_taps(x: f64, w: f64) -> (u32, u32, f64) {
    let kx = x.floor();
    let ia = if kx < 0.0 { kx + w } else { kx };
    let ia = if ia >= w { ia - w } else { ia };
    let ib = if ia + 1.0 == w { 0.0 } else { ia + 1.0 };
    (offset(3.0 * ia), offset(3.0 * ib), x - kx)
}

/// The y taps of pixel coordinate `y = v·(H - 1)` (v in `[0, 1]`) on a panorama `w × h`,
/// `Wrap::Clamp`: the two rows' offsets (×3W) and the second one's weight.
// manual_clamp: `clamp` would assert its bounds in the loop, which then no longer vectorises.
#[allow(clippy::manual_clamp)]
#[inline(always)]
fn y_taps(y: f64, w: f64, h: f64) -> (u32, u32, f64) {
    let ky = y.floor();
    let ja = ky.max(0.0).min(h - 1.0);
    let jb = (ky + 1.0).max(0.0).min(h - 1.0);
    (offset(3.0 * w * ja), offset(3.0 * w * jb), y - ky)
}

/// An offset into the panorama's data from its exact f64 value.
#[inline(always)]
fn offset(v: f64) -> u32 {
    // NaN and negatives to 0, the rest clamped below 2³¹: a no-op on the values that reach
    // here (integers in [0, len), len < 2³¹ by `covers`), and it makes the unchecked
    // conversion sound for any input. (`as` saturates too, but does not vectorise.)
    let v = v.max(0.0).min(f64::from(i32::MAX));
    // SAFETY: v is finite and in [0, 2³¹ - 1].
    unsafe { v.to_int_unchecked::<i32>() as u32 }
}

/// A bilinear weight's two factors `1 - f` and `f` (f in `[0, 1]`, exact in f64), each
/// rounded to f32 once.
#[inline(always)]
fn factors(f: f64) -> (f32, f32) {
    ((1.0 - f) as f32, f as f32)
}

/// A block's bilinear taps in the form the fetch reads, one array per quantity (so that the
/// loops filling them vectorise): per texel the offsets of its two taps on row a (columns a
/// and b), the step from row a to row b, and its y weights `1 - fy` and `fy`. Its x weights
/// go to [`fetch_block`] beside it (per column on the side faces, per texel on the top and
/// bottom ones).
struct Taps {
    oa: [u32; BLOCK],
    ob: [u32; BLOCK],
    dr: [u32; BLOCK],
    gy: [f32; BLOCK],
    fy: [f32; BLOCK],
}

impl Taps {
    fn new() -> Taps {
        Taps {
            oa: [0; BLOCK],
            ob: [0; BLOCK],
            dr: [0; BLOCK],
            gy: [0.0; BLOCK],
            fy: [0.0; BLOCK],
        }
    }

    /// Texel `t`'s y taps (row offsets `ra`, `rb`, weight `fy`), with the x taps' column
    /// offsets `ia`, `ib`.
    #[inline(always)]
    fn set(&mut self, t: usize, (ia, ib): (u32, u32), (ra, rb, fy): (u32, u32, f64)) {
        self.set_y(t, (ra, rb, fy));
        self.set_x(t, ra, (ia, ib));
    }

    /// Texel `t`'s y taps: the step between its rows and its y weights.
    #[inline(always)]
    fn set_y(&mut self, t: usize, (ra, rb, fy): (u32, u32, f64)) {
        self.dr[t] = rb - ra;
        (self.gy[t], self.fy[t]) = factors(fy);
    }

    /// Texel `t`'s offsets on its row a (`ra`) from its x taps' column offsets.
    #[inline(always)]
    fn set_x(&mut self, t: usize, ra: u32, (ia, ib): (u32, u32)) {
        self.oa[t] = ra + ia;
        self.ob[t] = ra + ib;
    }
}

/// [`side_row`] (`rows` in the order of [`Columns`]): the row's y (one `atan2` for the four
/// faces' texels of two columns, `i` and `n - 1 - i`), then in blocks of `BLOCK` texels the
/// y taps, and each face's offsets from its column tables and its fetches; `AVX`: the build
/// has AVX2 (for the fetch's 8-lane loads).
#[inline(always)]
fn side_impl<const AVX: bool>(
    env: &ImageView<'_>,
    cols: &Columns,
    j: usize,
    mut rows: [&mut [MaybeUninit<f32>]; 4],
) {
    let n = cols.rho.len();
    let (wf, hf) = (env.width as f64, env.height as f64);
    // The direction's y is -tc on every side face.
    let y_dir = -texel_centre(j, n);
    // LatLongMitsuba's v, as latlong_uv_lanes computes it (rho >= 1, so always its common
    // case), and pixel rule y = v·(H - 1), for the row's columns: rho is the same at columns
    // i and n - 1 - i (Columns), so their y is too, and half the row is computed.
    let mut ys = vec![0.0_f64; n];
    let half = n.div_ceil(2);
    for (y, &rho) in ys[..half].iter_mut().zip(&cols.rho) {
        *y = fastmath::atan2(rho, y_dir) * std::f64::consts::FRAC_1_PI * (hf - 1.0);
    }
    mirror(&mut ys);
    let mut ra = [0_u32; BLOCK];
    let mut taps = Taps::new();
    for i0 in (0..n).step_by(BLOCK) {
        let m = (n - i0).min(BLOCK);
        for (t, &y) in ys[i0..i0 + m].iter().enumerate() {
            let yt = y_taps(y, wf, hf);
            ra[t] = yt.0;
            taps.set_y(t, yt);
        }
        for (k, row) in rows.iter_mut().enumerate() {
            let (ia, ib) = (&cols.ia[k][i0..i0 + m], &cols.ib[k][i0..i0 + m]);
            for t in 0..m {
                taps.set_x(t, ra[t], (ia[t], ib[t]));
            }
            let x = (&cols.gx[k][i0..i0 + m], &cols.fx[k][i0..i0 + m]);
            fetch_block::<AVX>(env.data, &taps, x, row, i0);
        }
    }
}

/// Values `v[i]` for `i < ⌈n/2⌉` copied to `v[n - 1 - i]`: the second half of a row whose
/// values are symmetric under `i → n - 1 - i`.
#[inline(always)]
fn mirror(v: &mut [f64]) {
    let n = v.len();
    let (lo, hi) = v.split_at_mut(n.div_ceil(2));
    for (d, s) in hi.iter_mut().rev().zip(&*lo) {
        *d = *s;
    }
}

/// [`caps_row`] in blocks of `BLOCK` texels. At texel `(sc, tc)` of row `j` the top face's
/// direction is `(sc, 1, tc)` and the bottom's `(sc, -1, -tc)` (`CubeGl::face_point`, not
/// normalised: the lat-long angles are `atan2`s, which do not see the length); at the same
/// column of row `n - 1 - j`, whose `tc` is exactly the negative (`signed_centre`), they are
/// `(sc, 1, -tc)` and `(sc, -1, tc)`. All four have the same component magnitudes, so they
/// share the `atan2`s' polynomials ([`fastmath::atan2_abs`]), and differ in their signs
/// ([`fastmath::atan2_signs`]): the top row and the mirrored bottom row have one `u`, the
/// bottom row and the mirrored top row the other; the two top rows one `v`, the two bottom
/// rows the other. So each `u`'s x taps serve two rows, and each `v`'s y taps two. Column
/// `n - 1 - i` (`-sc`, exactly) has the same magnitudes again, so the polynomials are
/// computed for half the row.
#[inline(always)]
fn caps_impl<const AVX: bool>(env: &ImageView<'_>, n: usize, j: usize, mut rows: CapRows<'_>) {
    use std::f64::consts::FRAC_1_PI;
    let (wf, hf) = (env.width as f64, env.height as f64);
    let tc = signed_centre(j, n);
    // An odd size's middle row holds the pole (the face centre), where Mitsuba reads u = 0
    // (latlong_uv's rule) and atan2(0, 0) is not defined.
    let pole = (n % 2 == 1 && 2 * j + 1 == n).then_some(n / 2);
    // Per column of a block: u of (sc, ·, tc) and of (sc, ·, -tc) as x (LatLongMitsuba's
    // pixel rule).
    let mut xs = [[0.0_f64; BLOCK]; 2];
    // The x taps of each u (column offsets and weights) and the y taps of each v (row
    // offsets and weight), one array per quantity (so that the loops filling them vectorise).
    let (mut ia, mut ib) = ([[0_u32; BLOCK]; 2], [[0_u32; BLOCK]; 2]);
    let (mut gx, mut fx) = ([[0.0_f32; BLOCK]; 2], [[0.0_f32; BLOCK]; 2]);
    let (mut ra, mut rb) = ([[0_u32; BLOCK]; 2], [[0_u32; BLOCK]; 2]);
    let mut fy = [[0.0_f64; BLOCK]; 2];
    // Per column, the atan2s' first halves: the same at columns i and n - 1 - i, whose sc
    // is exactly the negative (signed_centre), so half the row is computed and mirrored:
    // the angle of (|sc|, |tc|), and the top and bottom rows' y (their v is the same there).
    let half = n.div_ceil(2);
    let mut tus = vec![0.0_f64; n];
    let mut ys = [vec![0.0_f64; n], vec![0.0_f64; n]];
    let [yts, ybs] = &mut ys;
    for i in 0..half {
        let sc = signed_centre(i, n);
        tus[i] = fastmath::atan2_abs(sc.abs(), tc.abs());
        let rxz = (sc * sc + tc * tc).sqrt();
        let tv = fastmath::atan2_abs(rxz, 1.0);
        yts[i] = fastmath::atan2_signs(tv, rxz, 1.0) * FRAC_1_PI * (hf - 1.0);
        ybs[i] = fastmath::atan2_signs(tv, rxz, -1.0) * FRAC_1_PI * (hf - 1.0);
    }
    for v in [&mut tus, yts, ybs] {
        mirror(v);
    }
    let mut taps = Taps::new();
    for i0 in (0..n).step_by(BLOCK) {
        let m = (n - i0).min(BLOCK);
        let [xa, xb] = &mut xs;
        let tu = &tus[i0..i0 + m];
        for t in 0..m {
            let sc = signed_centre(i0 + t, n);
            xa[t] = u_of_angle(fastmath::atan2_signs(tu[t], sc, -tc)) * wf - 0.5;
            xb[t] = u_of_angle(fastmath::atan2_signs(tu[t], sc, tc)) * wf - 0.5;
        }
        if let Some(p) = pole.filter(|p| (i0..i0 + m).contains(p)) {
            xs[0][p - i0] = -0.5;
            xs[1][p - i0] = -0.5;
        }
        for k in 0..2 {
            for t in 0..m {
                let f;
                (ia[k][t], ib[k][t], f) = x_taps(xs[k][t], wf);
                (gx[k][t], fx[k][t]) = factors(f);
            }
            for t in 0..m {
                (ra[k][t], rb[k][t], fy[k][t]) = y_taps(ys[k][i0 + t], wf, hf);
            }
        }
        // (x, y) of top j, bottom j, top n-1-j, bottom n-1-j.
        let pick = [(0, 0), (1, 1), (1, 0), (0, 1)];
        for (row, (kx, ky)) in rows.iter_mut().zip(pick) {
            let Some(row) = row else { continue };
            let (ia, ib, ra) = (&ia[kx], &ib[kx], &ra[ky]);
            for t in 0..m {
                taps.set(t, (ia[t], ib[t]), (ra[t], rb[ky][t], fy[ky][t]));
            }
            fetch_block::<AVX>(env.data, &taps, (&gx[kx][..m], &fx[kx][..m]), row, i0);
        }
    }
}

/// The centre of texel `i` on a face `n` texels wide as `(2i + 1 - n)/n`: the numerator is
/// exact (an integer far below 2⁵³), so the value is exactly antisymmetric under `i → n - 1 -
/// i`, and within an ulp of `CubeGl::face_point`'s `(i + ½)·(2/n) - 1` ([`texel_centre`]).
#[inline(always)]
fn signed_centre(i: usize, n: usize) -> f64 {
    ((2 * i + 1) as f64 - n as f64) / n as f64
}

/// The blend of one texel, 3 channels, from its four taps' offsets (row a column a, row a
/// column b, row b column a, row b column b) and its weights' factors `1 - fx`, `fx`, `1 -
/// fy`, `fy` in f32: `(gy·(gx·A) + fy·(gx·C)) + (gy·(fx·B) + fy·(fx·D))`, unfused, in this
/// order at every vector level ([`blend_avx2`] computes the same, lane by lane).
#[inline(always)]
fn blend(data: &[f32], o: [usize; 4], [gx, fx, gy, fy]: [f32; 4], dst: &mut [f32]) {
    let [a, b, c, d] = o;
    for k in 0..3 {
        dst[k] = (gy * (gx * data[a + k]) + fy * (gx * data[c + k]))
            + (gy * (fx * data[b + k]) + fy * (fx * data[d + k]));
    }
}

/// [`blend`] into a texel's 3 values of an output not yet written.
#[inline(always)]
fn blend_into(data: &[f32], o: [usize; 4], w: [f32; 4], dst: &mut [MaybeUninit<f32>]) {
    let mut v = [0.0; 3];
    blend(data, o, w, &mut v);
    for (d, v) in dst.iter_mut().zip(v) {
        d.write(v);
    }
}

/// [`blend`] for a texel whose two taps on each row are adjacent pixels (`B = A + 3`, all but
/// the panorama's wrap column): each row's two taps in one 8-lane load (`A`, `B` and two
/// values more, never used), weighted `(gx, gx, gx, fx, …)`, the rows' sums added, then
/// lanes 0–2 to lanes 3–5; its 3 values and one more stored at `dst`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn blend_avx2(
    p: *const f32,
    oa: usize,
    dr: usize,
    [gx, fx, gy, fy]: [f32; 4],
    dst: *mut f32,
) {
    use std::arch::x86_64::{
        _mm256_add_ps, _mm256_blend_ps, _mm256_castps256_ps128, _mm256_loadu_ps, _mm256_mul_ps,
        _mm256_permutevar8x32_ps, _mm256_set1_ps, _mm256_setr_epi32, _mm_add_ps, _mm_storeu_ps,
    };
    // SAFETY (both loads): the caller checked oa + dr + 8 <= data.len().
    let (ab, cd) = unsafe { (_mm256_loadu_ps(p.add(oa)), _mm256_loadu_ps(p.add(oa + dr))) };
    let wx = _mm256_blend_ps::<0b1111_1000>(_mm256_set1_ps(gx), _mm256_set1_ps(fx));
    let s = _mm256_add_ps(
        _mm256_mul_ps(_mm256_set1_ps(gy), _mm256_mul_ps(ab, wx)),
        _mm256_mul_ps(_mm256_set1_ps(fy), _mm256_mul_ps(cd, wx)),
    );
    let hi = _mm256_permutevar8x32_ps(s, _mm256_setr_epi32(3, 4, 5, 6, 7, 7, 7, 7));
    let r = _mm_add_ps(_mm256_castps256_ps128(s), _mm256_castps256_ps128(hi));
    // SAFETY: the caller's dst has room for 4 values.
    unsafe { _mm_storeu_ps(dst, r) };
}

/// The texels `..m` of `taps` (x weights `gx`, `fx`, `m` of each) into `row` at texels
/// `i0..` (3 values each), by [`blend`]'s sums. Where an f32 sum overflows (values within an
/// ulp or two of f32::MAX: the f32 weights may sum to a little over 1), the texel is redone
/// in f64 with the weights divided by their sum: a convex combination of finite values,
/// which cannot.
#[inline(always)]
fn fetch_block<const AVX: bool>(
    data: &[f32],
    taps: &Taps,
    (gx, fx): (&[f32], &[f32]),
    row: &mut [MaybeUninit<f32>],
    i0: usize,
) {
    let m = gx.len();
    // The texels with a 4-value store inside the row (all but its last).
    let wide = if AVX && cfg!(target_arch = "x86_64") {
        m.min((row.len() - 3 * i0 - 1) / 3)
    } else {
        0
    };
    let out = &mut row[3 * i0..3 * (i0 + m)];
    let at = |t: usize| {
        let (oa, ob, dr) = (
            taps.oa[t] as usize,
            taps.ob[t] as usize,
            taps.dr[t] as usize,
        );
        (
            [oa, ob, oa + dr, ob + dr],
            [gx[t], fx[t], taps.gy[t], taps.fy[t]],
        )
    };
    #[cfg(target_arch = "x86_64")]
    for t in 0..wide {
        let (o, w) = at(t);
        if o[1] == o[0] + 3 && o[2] + 8 <= data.len() {
            // SAFETY: AVX2 builds only (`AVX`); the loads are inside data (o[2] + 8 <= len,
            // o[0] <= o[2]) and the store inside the row (3(i0 + t) + 4 <= row.len()); its
            // 4th value is the next texel's first, which is written after this one.
            unsafe {
                let dst = out.as_mut_ptr().add(3 * t).cast::<f32>();
                blend_avx2(data.as_ptr(), o[0], o[2] - o[0], w, dst);
            }
        } else {
            blend_into(data, o, w, &mut out[3 * t..3 * t + 3]);
        }
    }
    for t in wide..m {
        let (o, w) = at(t);
        blend_into(data, o, w, &mut out[3 * t..3 * t + 3]);
    }
    // SAFETY: every value of `out` was written above (texel t's 3 values by its blend).
    let out = unsafe { &mut *(std::ptr::from_mut(out) as *mut [f32]) };
    // A fold, not `any`: no early exit, so the check vectorises.
    if out.iter().fold(false, |bad, v| bad | !v.is_finite()) {
        for (t, dst) in out.chunks_exact_mut(3).enumerate() {
            if dst.iter().all(|v| v.is_finite()) {
                continue;
            }
            let ([a, b, c, d], [gx, fx, gy, fy]) = at(t);
            let [gx, fx, gy, fy] = [gx, fx, gy, fy].map(f64::from);
            let [wa, wb, wc, wd] = [gx * gy, fx * gy, gx * fy, fx * fy];
            let sum = (wa + wc) + (wb + wd);
            for k in 0..3 {
                let f = |i: usize| f64::from(data[i + k]);
                dst[k] = (((wa * f(a) + wc * f(c)) + (wb * f(b) + wd * f(d))) / sum) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envmap::convert::latlong_to_cube::tests::panorama;
    use crate::envmap::convert::resample::{build, Plan, Recon};
    use crate::envmap::param::Kind;
    use crate::envmap::{EnvView, Filter};
    use crate::image::Image;
    use glam::DMat3;

    /// The six faces by `fill_at(level)`, in one buffer.
    fn upright(env: &Image, n: usize, level: Level) -> Vec<f32> {
        let mut data = vec![f32::NAN; 6 * n * n * 3];
        {
            let faces = data.chunks_exact_mut(n * n * 3).map(|f| {
                // SAFETY: MaybeUninit<f32> has f32's layout; only f32s are written.
                unsafe { &mut *(std::ptr::from_mut::<[f32]>(f) as *mut [MaybeUninit<f32>]) }
            });
            fill_at(level, &env.view(), n, six(faces));
        }
        data
    }

    /// The generic resampler's cube (`build` with `EnvView::lookup`, in f64 throughout).
    fn generic(env: &Image, n: usize) -> Vec<f32> {
        let src = EnvView::new(Kind::LatLongMitsuba, vec![env.view()]).unwrap();
        let plan = Plan {
            kind: Kind::CubeGl,
            size: n,
            samples: 1,
            recon: Recon::Box,
            view: DMat3::IDENTITY,
        };
        let m = build(&plan, 3, |d, out| src.lookup(d, Filter::Bilinear, out)).unwrap();
        m.faces
            .iter()
            .flat_map(|f| f.data.iter().copied())
            .collect()
    }

    #[test]
    fn the_upright_kernel_is_the_generic_path_within_f32_rounding() {
        // Sizes below, at and across the block length; odd sizes put a texel centre exactly
        // on each pole (the top and bottom faces' centres), and their middle row and column
        // on sc = 0 or tc = 0. Unstructured panorama values (a hash), so a tap or weight out
        // of place shows; scaled by 1 and by 1e4 (the bound scales with the values).
        for (h, n) in [
            (8, 1),
            (8, 3),
            (32, 12),
            (16, 64),
            (33, 65),
            (64, 131),
            (128, 256),
        ] {
            for scale in [1.0_f32, 1e4] {
                let mut env = panorama(h);
                env.data.iter_mut().for_each(|v| *v *= scale);
                let max = env.data.iter().fold(0.0_f32, |a, v| a.max(v.abs()));
                let (got, want) = (upright(&env, n, Level::detect()), generic(&env, n));
                // The bound: each tap's term gy·(gx·v) carries the two factors' rounding to
                // f32 and its two products' (4 roundings of ≤ 2⁻²⁴ relative), and two sums
                // follow it (2 more), so the f32 blend is within 6·2⁻²⁴·Σw|v| <= 6·2⁻²⁴·max
                // of the exact blend (the weights sum to 1), and the generic path's final
                // rounding to f32 adds ½ ulp, 2⁻²⁴·max: 7·2⁻²⁴·max (first order; the
                // second-order terms, ~30·2⁻⁴⁸, are inside the 1e-8 below). Plus the
                // coordinates: the two paths' u and v differ by the fast
                // atan2's 2e-11 rad and a few f64 ulps, < 1e-9 texels on panoramas this
                // small, times neighbour differences <= max: 1e-8·max is ten times that.
                let bound = (7.0 * 2f64.powi(-24) + 1e-8) * f64::from(max);
                let worst = got
                    .iter()
                    .zip(&want)
                    .map(|(a, b)| (f64::from(*a) - f64::from(*b)).abs())
                    .fold(0.0, f64::max);
                assert!(
                    worst <= bound,
                    "h={h} n={n} scale={scale}: {worst:e} > {bound:e}"
                );
            }
        }
    }

    #[test]
    fn every_vector_level_gives_the_same_bits() {
        // The blend's products and sums are the same unfused f32 operations in the same
        // order at every level (blend, blend_avx2), and the geometry the same f64 operations.
        // n = 7 on h = 16 and n = 65 on h = 33 reach the panorama's last row (the scalar
        // path near its end) and every size its wrap column.
        for (h, n) in [(16, 7), (33, 65), (64, 130)] {
            let env = panorama(h);
            let want = upright(&env, n, Level::Baseline);
            for level in Level::available() {
                let got = upright(&env, n, level);
                let same = got
                    .iter()
                    .zip(&want)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "h={h} n={n} {level:?}");
            }
        }
    }

    #[test]
    fn extreme_values_stay_finite() {
        // f32::MAX everywhere: the f32 weights can sum to a little over 1, and their sums
        // then overflow; those texels are redone in f64 with normalised weights. The exact
        // answer is f32::MAX; the f32 blend is within the 6·2⁻²⁴ relative bound of the test
        // above (where it does not overflow), the f64 redo within ½ ulp (it rounds to MAX).
        // And neighbours of opposite signs near f32::MAX: a finite convex combination.
        let mut env = panorama(32);
        env.data.iter_mut().for_each(|v| *v = f32::MAX);
        let bound = 6.0 * 2f64.powi(-24) * f64::from(f32::MAX);
        for level in Level::available() {
            let got = upright(&env, 48, level);
            let near = |v: f32| v.is_finite() && (f64::from(f32::MAX) - f64::from(v)) <= bound;
            assert!(got.iter().all(|&v| near(v)), "{level:?}");
        }
        for (k, v) in env.data.iter_mut().enumerate() {
            *v = if (k / 3) % 2 == 0 {
                f32::MAX
            } else {
                -f32::MAX
            };
        }
        for level in Level::available() {
            let got = upright(&env, 48, level);
            assert!(got.iter().all(|v| v.is_finite()), "{level:?}");
        }
    }
}
