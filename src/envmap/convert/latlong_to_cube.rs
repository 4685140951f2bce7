//! The lat-long (Mitsuba) → GL cube map conversion at one sample per texel, bilinear, RGB:
//! the conversion issue 3's target (b) and issue 15's time against `py360convert.e2c`.
//!
//! Unrotated (the cube's own frame), it goes to [`crate::envmap::convert::cube_upright`],
//! which models that case (the side faces' x taps per column, their y taps shared by four
//! faces, an f32 blend) and is within f32 rounding of the generic path. With a rotation it is
//! done here, by a fused kernel with the generic path's bits:
//!
//! [`crate::envmap::convert::resample::resample`] does this in four passes over a batch's arrays (the face's
//! sample directions, their lat-long pixel coordinates, the bilinear fetches, the weighted
//! sums) through the generic [`crate::envmap::param::Parametrization`] interface. Here one row of one face is
//! done in blocks of `BLOCK` texels: the directions and lat-long coordinates in one
//! branch-free loop over stack arrays (compiled for AVX-512 and AVX2 as well, chosen at run
//! time), then the fetches. The operations are those of the generic path, in the same order
//! (the cube face point and its normalisation of `CubeGl::face_batch`, the rotation of
//! `rotate_batch`, [`latlong_uv_lanes`] and the pixel rule of `LatLongMitsuba`, the blend of
//! [`ImageView::bilinear3`]), so the values are bit-identical to `resample`'s; a test pins
//! that on every face, with and without a rotation, and on panoramas of other sizes.

use crate::envmap::convert::cube_upright;
use crate::envmap::convert::resample::Plan;
use crate::envmap::param::latlong_mitsuba::{
    latlong_uv_fast, latlong_uv_lanes, latlong_uv_lanes_pair,
};
use crate::envmap::param::Kind;
use crate::envmap::{EnvMap, EnvView, Filter};
use crate::error::Result;
use crate::image::{Image, ImageView, Wrap};
use crate::math::simd::Level;
use glam::DMat3;
#[cfg(test)]
use glam::DVec3;
use rayon::prelude::*;
use std::mem::MaybeUninit;

/// Texels per block: the block's arrays (~60 bytes a texel) stay in L1.
pub(crate) const BLOCK: usize = 64;

/// The cube map `plan` describes, built from the lat-long `src`, when this module covers the
/// case (cube destination, lat-long source, one sample per texel, bilinear, 3 channels):
/// unrotated by [`cube_upright`] always, rotated by the fused kernel when `fused` (else
/// `None`, for the generic path, which gives the same bits); `None` otherwise.
pub fn try_resample(
    src: &EnvView<'_>,
    filter: Filter,
    plan: &Plan,
    fused: bool,
) -> Option<Result<EnvMap>> {
    if !covers(src, filter, plan) {
        return None;
    }
    if upright(src, plan) {
        return Some(resample_upright(src, plan));
    }
    fused.then(|| resample_cube(src, plan))
}

/// [`try_resample`] into the caller's six face buffers (`n·n·3` values each, any contents):
/// `None` where it does not apply.
pub fn try_resample_into(
    src: &EnvView<'_>,
    filter: Filter,
    plan: &Plan,
    fused: bool,
    faces: &mut [&mut [f32]],
) -> Option<Result<()>> {
    if !covers(src, filter, plan) {
        return None;
    }
    if upright(src, plan) {
        return Some(upright_into(src, plan, faces));
    }
    fused.then(|| resample_cube_into(src, plan, faces))
}

/// The face width of `plan`, checked (the plan, and an RGB face of that size).
fn checked_size(plan: &Plan) -> Result<usize> {
    plan.check(3)?;
    let n = plan.size;
    crate::util::limits::check_image("cube face", n, n, 3)?;
    Ok(n)
}

/// [`checked_size`], and the caller's buffers checked against it: six of `n·n·3` values.
fn checked_faces(plan: &Plan, faces: &[&mut [f32]]) -> Result<usize> {
    let n = checked_size(plan)?;
    if faces.len() != 6 || faces.iter().any(|f| f.len() != n * n * 3) {
        return Err(crate::error::invalid!(
            "a cube map needs 6 faces of {n}x{n}x3 values"
        ));
    }
    Ok(n)
}

/// [`cube_upright::fill`] into the caller's six face buffers.
fn upright_into(src: &EnvView<'_>, plan: &Plan, faces: &mut [&mut [f32]]) -> Result<()> {
    let n = checked_faces(plan, faces)?;
    let faces = faces.iter_mut().map(|f| {
        // SAFETY: MaybeUninit<f32> has f32's layout, and cube_upright::fill writes only
        // initialised values (so the caller's buffer stays initialised).
        unsafe { &mut *(std::ptr::from_mut::<[f32]>(f) as *mut [MaybeUninit<f32>]) }
    });
    cube_upright::fill(&src.faces[0], n, cube_upright::six(faces));
    Ok(())
}

/// The six faces of the unrotated cube `plan` describes in one fresh buffer (face `f` at
/// `f·n·n·3`), written once and never zeroed, where [`cube_upright`] covers the case; `None`
/// otherwise (then [`try_resample_into`] into a buffer of the caller's).
pub fn try_resample_contiguous(
    src: &EnvView<'_>,
    filter: Filter,
    plan: &Plan,
) -> Option<Result<Vec<f32>>> {
    if !(covers(src, filter, plan) && upright(src, plan)) {
        return None;
    }
    let n = plan.size;
    Some((|| {
        plan.check(3)?;
        crate::util::limits::check_image("cube face", n, 6 * n, 3)?;
        // SAFETY: cube_upright::fill writes every value of its six faces.
        let [data] = unsafe {
            crate::math::simd::written(6 * n * n * 3, |[data]| {
                let faces = cube_upright::six(data.chunks_exact_mut(n * n * 3));
                cube_upright::fill(&src.faces[0], n, faces);
            })
        };
        Ok(data)
    })())
}

/// Whether [`cube_upright`] does the conversion: no rotation, and a panorama it takes.
fn upright(src: &EnvView<'_>, plan: &Plan) -> bool {
    plan.view == DMat3::IDENTITY && cube_upright::covers(&src.faces[0])
}

/// [`resample_cube`] by [`cube_upright`], into fresh faces that are written once.
fn resample_upright(src: &EnvView<'_>, plan: &Plan) -> Result<EnvMap> {
    let n = checked_size(plan)?;
    // SAFETY: cube_upright::fill writes every value of its six faces.
    let faces = unsafe {
        crate::math::simd::written(n * n * 3, |faces| {
            cube_upright::fill(&src.faces[0], n, faces);
        })
    };
    let faces = faces.map(|data| Image {
        width: n,
        height: n,
        channels: 3,
        data,
    });
    EnvMap::new(Kind::CubeGl, faces.into())
}

fn covers(src: &EnvView<'_>, filter: Filter, plan: &Plan) -> bool {
    plan.kind == Kind::CubeGl
        && src.kind == Kind::LatLongMitsuba
        // One sample per texel: its offset is 0 and its weight 1 for both filters.
        && plan.samples == 1
        && filter == Filter::Bilinear
        && src.channels() == 3
}

/// One parallel task: a row of one face, or the same row of two opposite faces.
type RowTask<'a> = (RowGeom, &'a mut [f32], Option<&'a mut [f32]>);

fn resample_cube(src: &EnvView<'_>, plan: &Plan) -> Result<EnvMap> {
    let n = checked_size(plan)?;
    // Fresh zeroed faces (`calloc`, with the huge-page hint): every texel is written below.
    let mut faces: Vec<Image> = (0..6)
        .map(|_| Image {
            width: n,
            height: n,
            channels: 3,
            data: crate::math::simd::zeroed(n * n * 3),
        })
        .collect();
    {
        let mut slices: Vec<&mut [f32]> = faces.iter_mut().map(|f| &mut f.data[..]).collect();
        resample_cube_into(src, plan, &mut slices)?;
    }
    EnvMap::new(Kind::CubeGl, faces)
}

fn resample_cube_into(src: &EnvView<'_>, plan: &Plan, faces: &mut [&mut [f32]]) -> Result<()> {
    let n = checked_faces(plan, faces)?;
    let env = src.faces[0];
    let view = (plan.view != DMat3::IDENTITY).then_some(plan.view);
    // Without a rotation, opposite faces (+X/-X, +Y/-Y, +Z/-Z) are done together: at the same
    // texel their directions differ in signs only (see OPPOSITE), and latlong_uv_lanes_pair
    // shares the magnitude-only half of their atan2s.
    let mut tasks: Vec<RowTask<'_>> = Vec::new();
    let geom = |face: usize, j: usize| RowGeom { face, j, n, view };
    if view.is_none() {
        for (p, ab) in faces.chunks_mut(2).enumerate() {
            let (a, b) = ab.split_at_mut(1);
            let rows = a[0].chunks_mut(n * 3).zip(b[0].chunks_mut(n * 3));
            tasks.extend(
                rows.enumerate()
                    .map(|(j, (ra, rb))| (geom(2 * p, j), ra, Some(rb))),
            );
        }
    } else {
        for (f, a) in faces.iter_mut().enumerate() {
            let rows = a.chunks_mut(n * 3).enumerate();
            tasks.extend(rows.map(|(j, ra)| (geom(f, j), ra, None)));
        }
    }
    tasks
        .into_par_iter()
        .with_min_len(2)
        .for_each(|(g, ra, rb)| cube_row(&env, g, ra, rb));
    Ok(())
}

/// For each even face, the signs that turn its direction at a texel into the next (odd,
/// opposite) face's at the same texel: `CubeGl::face_point` of faces 0/1 are `(1, -tc, -sc)`
/// and `(-1, -tc, sc)`, of 2/3 `(sc, 1, tc)` and `(sc, -1, -tc)`, of 4/5 `(sc, -tc, 1)` and
/// `(-sc, -tc, -1)`; their squared lengths are the same sums in the same order, so the
/// normalised directions differ by exactly these signs too.
const OPPOSITE: [[f64; 3]; 3] = [[-1.0, 1.0, -1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0]];

/// Per-texel arrays of one block, for up to two faces (the second at `BLOCK..`): the lat-long
/// pixel coordinates, the bilinear taps (the offsets of the four texels into the panorama's
/// data, the second texel's weights, and whether a 4-float load at every offset stays inside
/// the data: not so only at its very last pixel), and the first face's directions (for the
/// rare texels that the branch-free pass leaves to the scalar rule).
pub(crate) struct Block {
    pub(crate) x: [f64; 2 * BLOCK],
    pub(crate) y: [f64; 2 * BLOCK],
    pub(crate) o: [[i64; 2 * BLOCK]; 4],
    pub(crate) fx: [f64; 2 * BLOCK],
    pub(crate) fy: [f64; 2 * BLOCK],
    pub(crate) wide: [bool; 2 * BLOCK],
    dx: [f64; BLOCK],
    dy: [f64; BLOCK],
    dz: [f64; BLOCK],
}

impl Block {
    pub(crate) fn new() -> Self {
        Block {
            x: [0.0; 2 * BLOCK],
            y: [0.0; 2 * BLOCK],
            o: [[0; 2 * BLOCK]; 4],
            fx: [0.0; 2 * BLOCK],
            fy: [0.0; 2 * BLOCK],
            wide: [false; 2 * BLOCK],
            dx: [0.0; BLOCK],
            dy: [0.0; BLOCK],
            dz: [0.0; BLOCK],
        }
    }
}

/// The geometry of one row: the face (the first of the pair when there are two), its row
/// index, the face width, and the rotation (pairs only without one).
#[derive(Clone, Copy)]
struct RowGeom {
    face: usize,
    j: usize,
    n: usize,
    view: Option<DMat3>,
}

/// Row `j` of cube face `f` (N texels, 3 channels each) from the lat-long `env`, and the same
/// row of the opposite face `f + 1` when `rb` is given, with the widest vector build the CPU
/// has ([`Level::detect`]).
fn cube_row(env: &ImageView<'_>, g: RowGeom, ra: &mut [f32], rb: Option<&mut [f32]>) {
    match Level::detect() {
        Level::Baseline => row_impl::<false>(env, g, ra, rb),
        // SAFETY: Level::detect chose these levels only where the CPU has the features.
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => unsafe { row_avx2(env, g, ra, rb) },
        #[cfg(target_arch = "x86_64")]
        Level::Avx512 => unsafe { row_avx512(env, g, ra, rb) },
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl")]
unsafe fn row_avx512(env: &ImageView<'_>, g: RowGeom, ra: &mut [f32], rb: Option<&mut [f32]>) {
    row_impl::<true>(env, g, ra, rb);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn row_avx2(env: &ImageView<'_>, g: RowGeom, ra: &mut [f32], rb: Option<&mut [f32]>) {
    row_impl::<true>(env, g, ra, rb);
}

/// The row(s) in blocks: [`geometry`], then the fetches, `AVX` with the 3-channel blend in
/// 4-lane f64 vectors (callers compiled with AVX only).
#[allow(clippy::inline_always)]
#[inline(always)]
fn row_impl<const AVX: bool>(
    env: &ImageView<'_>,
    g: RowGeom,
    ra: &mut [f32],
    mut rb: Option<&mut [f32]>,
) {
    // Software-pipelined by one block: block k + 1's geometry is computed (and its taps'
    // lines prefetched) before block k's fetches, so that the panorama's lines, most of them
    // cache misses when the panorama is cold, arrive while there is arithmetic to do.
    let (mut b0, mut b1) = (Block::new(), Block::new());
    let blocks = [&mut b0, &mut b1];
    let pair = rb.is_some();
    let n = ra.len() / 3;
    let count = n.div_ceil(BLOCK);
    let extent = |k: usize| (k * BLOCK, (n - k * BLOCK).min(BLOCK));
    let mut ok = [false; 2];
    if count > 0 {
        let (i0, m) = extent(0);
        ok[0] = geometry(env, g, pair, i0, m, blocks[0]);
        prefetch_taps(env, blocks[0], m, pair);
    }
    for k in 0..count {
        let (cur, next) = (k % 2, (k + 1) % 2);
        if k + 1 < count {
            let (i1, m1) = extent(k + 1);
            ok[next] = geometry(env, g, pair, i1, m1, blocks[next]);
            prefetch_taps(env, blocks[next], m1, pair);
        }
        let (i0, m) = extent(k);
        let b = &*blocks[cur];
        fetch_row::<AVX>(env, b, ok[cur], 0, None, &mut ra[i0 * 3..(i0 + m) * 3]);
        if let Some(rb) = rb.as_deref_mut() {
            let out_b = &mut rb[i0 * 3..(i0 + m) * 3];
            fetch_row::<AVX>(env, b, ok[cur], BLOCK, Some(OPPOSITE[g.face / 2]), out_b);
        }
    }
}

/// A prefetch of the panorama lines of the block's taps (both faces' when `pair`): a hint
/// only (an unused tap's offset is never dereferenced, and a prefetch cannot fault).
#[allow(clippy::inline_always)]
#[inline(always)]
fn prefetch_taps(env: &ImageView<'_>, b: &Block, m: usize, pair: bool) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let p = env.data.as_ptr();
        for half in 0..=usize::from(pair) {
            for t in half * BLOCK..half * BLOCK + m {
                // The first tap of each row: the second is the next pixel, in the same
                // line or the adjacent one (which the hardware fetches with it).
                for o in [&b.o[0], &b.o[2]] {
                    // wrapping_add: the address is only a hint, never dereferenced.
                    let a = p.wrapping_add(o[t] as usize).cast::<i8>();
                    // SAFETY: SSE is baseline on x86_64; a prefetch reads nothing and
                    // cannot fault, whatever the address.
                    unsafe { _mm_prefetch::<_MM_HINT_T0>(a) };
                }
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (env, b, m, pair);
}

/// The fetches of one face's block, its entries at `base..` of `b`; `signs` turn the stored
/// directions into this face's (the second of a pair).
#[allow(clippy::inline_always)]
#[inline(always)]
fn fetch_row<const AVX: bool>(
    env: &ImageView<'_>,
    b: &Block,
    ok: bool,
    base: usize,
    signs: Option<[f64; 3]>,
    out: &mut [f32],
) {
    if ok {
        for (t, dst) in out.chunks_exact_mut(3).enumerate() {
            fetch_one::<AVX>(env, b, base + t, dst);
        }
        return;
    }
    // Some texel off the common case of latlong_uv_lanes (an exact pole, say):
    // LatLongMitsuba::dir_to_pixel's scalar rule for those (`None` reads as 0). A texel
    // outside its face cannot occur here (texel centres are inside it).
    let (w, hm1) = (env.width as f64, env.height as f64 - 1.0);
    let s = signs.unwrap_or([1.0; 3]);
    for (t, dst) in out.chunks_exact_mut(3).enumerate() {
        let (dx, dy, dz) = (s[0] * b.dx[t], s[1] * b.dy[t], s[2] * b.dz[t]);
        let (x, y) = if latlong_uv_lanes(dx, dy, dz).2 {
            (b.x[base + t], b.y[base + t])
        } else if let Some([u, v]) = latlong_uv_fast([dx, dy, dz]) {
            (u * w - 0.5, v * hm1)
        } else {
            dst.fill(0.0);
            continue;
        };
        dst.copy_from_slice(&env.bilinear3(x, y, Wrap::Repeat, Wrap::Clamp));
    }
}

/// The bilinear fetch of entry `e` of the block into `dst` (3 values): from its taps with the
/// 4-lane blend where its loads are wide and the build has AVX, else by `bilinear3`.
#[allow(clippy::inline_always)]
#[inline(always)]
pub(crate) fn fetch_one<const AVX: bool>(
    env: &ImageView<'_>,
    b: &Block,
    e: usize,
    dst: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if AVX && b.wide[e] {
        // SAFETY: AVX only in builds with AVX enabled, and `wide` says each 4-float load
        // is inside env.data.
        unsafe { fetch_avx(env.data, b, e, dst) };
        return;
    }
    dst.copy_from_slice(&env.bilinear3(b.x[e], b.y[e], Wrap::Repeat, Wrap::Clamp));
}

/// [`ImageView::bilinear3`] with `Wrap::Repeat, Wrap::Clamp` at entry `t` of the block, from
/// its taps, the channels in one 4-lane f64 vector: the same products and sums per channel
/// (no FMA), the same conversions, so the same bits.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::inline_always)]
#[inline(always)]
unsafe fn fetch_avx(data: &[f32], b: &Block, t: usize, dst: &mut [f32]) {
    use std::arch::x86_64::{
        _mm256_add_pd, _mm256_cvtpd_ps, _mm256_cvtps_pd, _mm256_mul_pd, _mm256_set1_pd,
        _mm_loadu_ps, _mm_storeu_ps,
    };
    let p = data.as_ptr();
    // SAFETY (all four loads): `wide[t]` says o + 4 <= data.len() for each offset.
    let tap = |o: i64| unsafe { _mm256_cvtps_pd(_mm_loadu_ps(p.add(o as usize))) };
    let (a, bb, c, d) = (
        tap(b.o[0][t]),
        tap(b.o[1][t]),
        tap(b.o[2][t]),
        tap(b.o[3][t]),
    );
    let (fx, fy) = (b.fx[t], b.fy[t]);
    let (gx, gy) = (_mm256_set1_pd(1.0 - fx), _mm256_set1_pd(1.0 - fy));
    let (fx, fy) = (_mm256_set1_pd(fx), _mm256_set1_pd(fy));
    let top = _mm256_add_pd(_mm256_mul_pd(gx, a), _mm256_mul_pd(fx, bb));
    let bottom = _mm256_add_pd(_mm256_mul_pd(gx, c), _mm256_mul_pd(fx, d));
    let v = _mm256_cvtpd_ps(_mm256_add_pd(
        _mm256_mul_pd(gy, top),
        _mm256_mul_pd(fy, bottom),
    ));
    let mut tmp = [0.0_f32; 4];
    _mm_storeu_ps(tmp.as_mut_ptr(), v);
    dst.copy_from_slice(&tmp[..3]);
}

/// Fills `b` for texels `i0..i0 + m` of the row (of both faces when `pair`); true when every
/// texel was in the common case (inside its face, and in latlong_uv_lanes's, which is the
/// same for both faces of a pair).
#[allow(clippy::inline_always)]
#[inline(always)]
fn geometry(
    env: &ImageView<'_>,
    g: RowGeom,
    pair: bool,
    i0: usize,
    m: usize,
    b: &mut Block,
) -> bool {
    let m = m.min(BLOCK);
    // One loop per face, its row of CubeGl::face_point inlined (as CubeGl::face_batch).
    let ok = match (g.face, pair) {
        (0, false) => face_loop(env, g, i0, m, b, |sc, tc| (1.0, -tc, -sc)),
        (1, _) => face_loop(env, g, i0, m, b, |sc, tc| (-1.0, -tc, sc)),
        (2, false) => face_loop(env, g, i0, m, b, |sc, tc| (sc, 1.0, tc)),
        (3, _) => face_loop(env, g, i0, m, b, |sc, tc| (sc, -1.0, -tc)),
        (4, false) => face_loop(env, g, i0, m, b, |sc, tc| (sc, -tc, 1.0)),
        (0, true) => pair_loop(env, g, i0, m, b, OPPOSITE[0], |sc, tc| (1.0, -tc, -sc)),
        (2, true) => pair_loop(env, g, i0, m, b, OPPOSITE[1], |sc, tc| (sc, 1.0, tc)),
        (4, true) => pair_loop(env, g, i0, m, b, OPPOSITE[2], |sc, tc| (sc, -tc, 1.0)),
        _ => face_loop(env, g, i0, m, b, |sc, tc| (-sc, -tc, -1.0)),
    };
    taps(env, b, 0, m);
    if pair {
        taps(env, b, BLOCK, m);
    }
    ok
}

#[allow(clippy::inline_always)]
#[inline(always)]
fn face_loop(
    env: &ImageView<'_>,
    g: RowGeom,
    i0: usize,
    m: usize,
    b: &mut Block,
    fp: impl Fn(f64, f64) -> (f64, f64, f64),
) -> bool {
    match g.view {
        None => face_loop_with(env, g, i0, m, b, fp, |x, y, z| (x, y, z)),
        Some(v) => {
            let (c0, c1, c2) = (v.x_axis, v.y_axis, v.z_axis);
            // rotate_batch's arithmetic (glam's matrix-vector product, column by column).
            face_loop_with(env, g, i0, m, b, fp, |x, y, z| {
                (
                    c0.x * x + c1.x * y + c2.x * z,
                    c0.y * x + c1.y * y + c2.y * z,
                    c0.z * x + c1.z * y + c2.z * z,
                )
            })
        }
    }
}

/// The direction of texel `t` of the block (not rotated), CubeGl's arithmetic: `(x + ½)·(2/N)
/// - 1` at the texel centre `x = i` (plus the sample offset 0), and glam's `normalize`
///   (`d · (1/√(d·d))`). Also whether the texel is inside its face.
#[allow(clippy::inline_always)]
#[inline(always)]
fn texel_dir(
    base: f64,
    t: usize,
    r2: f64,
    tc: f64,
    fp: &impl Fn(f64, f64) -> (f64, f64, f64),
) -> (f64, f64, f64, bool) {
    // base + t: i0 + t as an f64, exactly (both are integers far below 2⁵³).
    let sc = (base + t as f64 + 0.5) * r2 - 1.0;
    let good = sc.abs() <= 1.0;
    let (x, y, z) = fp(sc, tc);
    let r = 1.0 / (x * x + y * y + z * z).sqrt();
    (x * r, y * r, z * r, good)
}

#[allow(clippy::inline_always)]
#[inline(always)]
fn face_loop_with(
    env: &ImageView<'_>,
    g: RowGeom,
    i0: usize,
    m: usize,
    b: &mut Block,
    fp: impl Fn(f64, f64) -> (f64, f64, f64),
    rot: impl Fn(f64, f64, f64) -> (f64, f64, f64),
) -> bool {
    let (w, hm1) = (env.width as f64, env.height as f64 - 1.0);
    let r2 = 2.0 / g.n as f64;
    let tc = (g.j as f64 + 0.5) * r2 - 1.0;
    let base = i0 as f64;
    let mut all_ok = tc.abs() <= 1.0;
    for t in 0..m {
        let (x, y, z, good) = texel_dir(base, t, r2, tc, &fp);
        let (x, y, z) = rot(x, y, z);
        let (u, v, ok) = latlong_uv_lanes(x, y, z);
        b.x[t] = u * w - 0.5;
        b.y[t] = v * hm1;
        b.dx[t] = x;
        b.dy[t] = y;
        b.dz[t] = z;
        all_ok &= good & ok;
    }
    all_ok
}

/// [`face_loop_with`] for a face and its opposite (no rotation): entries `..m` and
/// `BLOCK..BLOCK + m`.
#[allow(clippy::inline_always)]
#[inline(always)]
fn pair_loop(
    env: &ImageView<'_>,
    g: RowGeom,
    i0: usize,
    m: usize,
    b: &mut Block,
    signs: [f64; 3],
    fp: impl Fn(f64, f64) -> (f64, f64, f64),
) -> bool {
    let (w, hm1) = (env.width as f64, env.height as f64 - 1.0);
    let r2 = 2.0 / g.n as f64;
    let tc = (g.j as f64 + 0.5) * r2 - 1.0;
    let base = i0 as f64;
    let mut all_ok = tc.abs() <= 1.0;
    let (xa, xb) = b.x.split_at_mut(BLOCK);
    let (ya, yb) = b.y.split_at_mut(BLOCK);
    for t in 0..m {
        let (x, y, z, good) = texel_dir(base, t, r2, tc, &fp);
        let (ua, va, ub, vb, ok) = latlong_uv_lanes_pair(x, y, z, signs);
        xa[t] = ua * w - 0.5;
        ya[t] = va * hm1;
        xb[t] = ub * w - 0.5;
        yb[t] = vb * hm1;
        b.dx[t] = x;
        b.dy[t] = y;
        b.dz[t] = z;
        all_ok &= good & ok;
    }
    all_ok
}

/// The taps of bilinear3's `axis` for entries `base..base + m` of the block. Where the
/// lat-long rule's `ok` holds, u ∈ [0, 1), so x ∈ [-½, W - ½] and its floor kx ∈ [-1, W - 1],
/// which Repeat folds by one comparison (kx ≥ W is folded too, for safety); y ∈ [0, H - 1],
/// clamped as Clamp does (by max/min: `clamp` would assert its bounds in the loop, which
/// then no longer vectorises). Where it does not hold, the taps are not used.
// manual_clamp: `clamp` would keep a NaN (and assert its bounds in the loop).
#[allow(clippy::inline_always, clippy::manual_clamp)]
#[inline(always)]
pub(crate) fn taps(env: &ImageView<'_>, b: &mut Block, base: usize, m: usize) {
    // In f64, where this integer arithmetic is exact (every value an integer below 2⁵³:
    // x and y are clamped to ±1e15 first, which changes nothing where the taps are used),
    // so that the loop vectorises: `floor` is `floor_i64`'s value there, and the offsets
    // convert to integers without the saturating cast's checks.
    const BOUND: f64 = 1e15;
    let (wf, hf) = (env.width as f64, env.height as f64);
    let last = env.data.len() as f64 - 4.0;
    for t in base..base + m {
        // Rust's max/min return the number for a NaN (such a texel's taps are unused).
        let px = b.x[t].max(-BOUND).min(BOUND);
        let py = b.y[t].max(-BOUND).min(BOUND);
        let (kx, ky) = (px.floor(), py.floor());
        b.fx[t] = px - kx;
        b.fy[t] = py - ky;
        let ia = if kx < 0.0 { kx + wf } else { kx };
        let ia = if ia >= wf { ia - wf } else { ia };
        let ib = if ia + 1.0 == wf { 0.0 } else { ia + 1.0 };
        let ja = ky.max(0.0).min(hf - 1.0);
        let jb = (ky + 1.0).max(0.0).min(hf - 1.0);
        let (ra, rb) = (ja * wf, jb * wf);
        let o = [
            (ra + ia) * 3.0,
            (ra + ib) * 3.0,
            (rb + ia) * 3.0,
            (rb + ib) * 3.0,
        ];
        for (k, &ok) in o.iter().enumerate() {
            // SAFETY: |ok| < 3·(1e15 + W·H) < 2⁶³, an integer, finite (clamped inputs).
            b.o[k][t] = unsafe { ok.to_int_unchecked::<i64>() };
        }
        let hi_o = o[0].max(o[1]).max(o[2]).max(o[3]);
        let lo_o = o[0].min(o[1]).min(o[2]).min(o[3]);
        b.wide[t] = lo_o >= 0.0 && hi_o <= last;
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::envmap::convert::resample::{build, Recon};

    /// A 2h×h RGB panorama of deterministic, unstructured values (a hash of the index), so
    /// that any texel or weight out of place changes the result.
    pub(crate) fn panorama(h: usize) -> Image {
        let mut img = Image::zeros(2 * h, h, 3).unwrap();
        for (k, v) in img.data.iter_mut().enumerate() {
            let x = (k as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 40;
            *v = x as f32 / (1u64 << 24) as f32;
        }
        img
    }

    fn bits(m: &EnvMap) -> Vec<Vec<u32>> {
        m.faces
            .iter()
            .map(|f| f.data.iter().map(|v| v.to_bits()).collect())
            .collect()
    }

    #[test]
    fn the_fused_kernel_is_bit_identical_to_build_with_lookup() {
        let view = DMat3::from_rotation_y(0.3) * DMat3::from_rotation_x(-0.7);
        // A quarter turn about x maps the cube's +Z face centre exactly onto the pole.
        let quarter = DMat3::from_cols(DVec3::X, DVec3::Z, -DVec3::Y);
        // Sizes below, at and across the block length; odd sizes put texel centres exactly
        // on the face centres, i.e. exactly on the poles (the scalar fallback).
        for (h, size) in [(8, 1), (8, 3), (32, 12), (16, 64), (33, 65), (64, 131)] {
            let env = panorama(h);
            let src = EnvView::new(Kind::LatLongMitsuba, vec![env.view()]).unwrap();
            for v in [DMat3::IDENTITY, view, quarter] {
                for recon in [Recon::Box, Recon::Tent] {
                    let plan = Plan {
                        kind: Kind::CubeGl,
                        size,
                        samples: 1,
                        recon,
                        view: v,
                    };
                    let want = build(&plan, 3, |d, out| src.lookup(d, Filter::Bilinear, out));
                    // The fused kernel itself: resample sends the unrotated cube to
                    // cube_upright (tested there), and this kernel then serves rotated cubes
                    // and panoramas too large for cube_upright's 32-bit offsets.
                    let got = resample_cube(&src, &plan);
                    assert_eq!(bits(&got.unwrap()), bits(&want.unwrap()), "h={h} n={size}");
                }
            }
        }
    }
}
