//! A fused kernel for lat-long (Mitsuba) → a square one-face map, bilinear, RGB, any k×k
//! samples per texel (k ≤ 11) and either reconstruction filter. Two destinations ([`Face`]):
//! the GL sphere map, the product's main build (the seed's third route, what the sweep, the
//! report and `advise` build at every point), and Clarberg's equal-area octahedral map, the
//! source every prefilter reads ([`crate::envmap::prefilter::source`]).
//!
//! [`crate::envmap::convert::resample::resample`] does this through the generic
//! [`crate::envmap::param::Parametrization`] interface: the sample points' directions one by
//! one (`SphereGl::pixel_to_dir`), then the rotation, the lat-long coordinates and the
//! fetches in passes over a batch. Here one row is done in blocks of up to `2·BLOCK` sample
//! points, in branch-free passes over stack arrays of one length (compiled for AVX-512 and
//! AVX2 as well, chosen at run time): the points' directions, their rotation, their lat-long
//! coordinates; then the taps and fetches of the lat-long → cube kernel
//! ([`crate::envmap::convert::latlong_to_cube`]), then the weighted sums. The operations are
//! those of the generic path, in the same order (`SphereGl::pixel_to_dir` or
//! `OctahedralEqualArea::pixel_to_dir_lanes`, `rotate_batch`,
//! `latlong_uv_lanes` and `LatLongMitsuba`'s pixel rule, the blend of
//! [`ImageView::bilinear3`], the sums and the fill of `accumulate3`), so the values are
//! bit-identical to `resample`'s: a test pins that for both destinations, k = 1…5, both
//! filters, with and without a rotation, on panoramas and maps of several sizes, including
//! points exactly on a pole (the scalar rule).
//!
//! Measured against the generic path it replaces by `benchmarks/speed.py` (a), which times
//! both in one run (`SPHEREMAP_GENERIC_KERNELS=1` selects the generic one): at 66dd574,
//! courtyard 1024x512 → 1024² at 4x4 samples, 176.4 ms generic against 93.1 ms fused on 2
//! vCPUs (BENCHMARKS.md). During development a throwaway probe (not kept in the repo) found
//! that one pass computing directions and coordinates together, reading the points from
//! arrays filled just before, ran at a quarter of this speed (22 against 6.4 ms for 1 M points
//! on one thread): the passes are kept apart on purpose.

use crate::envmap::convert::latlong_to_cube::{fetch_one, taps, Block, BLOCK};
use crate::envmap::convert::resample::{finish, Fill, Plan};
use crate::envmap::param::latlong_mitsuba::latlong_uv_lanes;
use crate::envmap::param::{Kind, OctahedralEqualArea, Parametrization};
use crate::envmap::{EnvView, Filter};
use crate::error::Result;
use crate::image::{ImageView, Wrap};
use crate::math::simd::Level;
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// Sample points per block: the cube kernel's block arrays hold `2·BLOCK`.
const POINTS: usize = 2 * BLOCK;

/// Whether this kernel covers the case: a sphere-map or equal-area octahedral destination,
/// a lat-long source, bilinear, 3 channels, and at most [`POINTS`] sample points a texel
/// (k ≤ 11).
pub fn covers(src: &EnvView<'_>, filter: Filter, plan: &Plan) -> bool {
    matches!(plan.kind, Kind::SphereGl | Kind::OctahedralEqualArea)
        && src.kind == Kind::LatLongMitsuba
        && filter == Filter::Bilinear
        && src.channels() == 3
        && plan.samples >= 1
        && plan.samples * plan.samples <= POINTS
}

/// [`crate::envmap::convert::resample::resample_into`] for the case this kernel
/// [`covers`]: the same values into the caller's one face buffer (checked by the caller).
pub fn resample_square_into(src: &EnvView<'_>, plan: &Plan, out: &mut [f32]) -> Result<()> {
    if plan.kind == Kind::OctahedralEqualArea {
        resample_face_into::<EqualArea>(src, plan, out);
    } else {
        resample_face_into::<Sphere>(src, plan, out);
    }
    Ok(())
}

/// A destination of the kernel: where a sample point's direction comes from.
trait Face {
    /// The direction of sample point `(px, py)` of an `n`² map (the parametrization's
    /// `pixel_to_dir` arithmetic) and whether the point shows one; `(0, 0, -1)` (the generic
    /// path's placeholder) where it does not. Always inlined (see the module docs).
    fn point_dir(px: f64, py: f64, n: usize) -> (f64, f64, f64, bool);
}

/// The GL sphere map.
struct Sphere;

/// Clarberg's equal-area octahedral map.
struct EqualArea;

impl Face for Sphere {
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn point_dir(px: f64, py: f64, n: usize) -> (f64, f64, f64, bool) {
        point_dir(px, py, 2.0 / n as f64)
    }
}

impl Face for EqualArea {
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn point_dir(px: f64, py: f64, n: usize) -> (f64, f64, f64, bool) {
        let (d, inside) = OctahedralEqualArea::pixel_to_dir_lanes(px, py, (n, n));
        if inside {
            (d.x, d.y, d.z, true)
        } else {
            (0.0, 0.0, -1.0, false)
        }
    }
}

/// [`resample_square_into`] for destination `F`.
fn resample_face_into<F: Face>(src: &EnvView<'_>, plan: &Plan, out: &mut [f32]) {
    let n = plan.size;
    let offsets = plan.offsets();
    let g = Geom {
        n,
        view: (plan.view != DMat3::IDENTITY).then_some(plan.view),
    };
    out.par_chunks_mut(n * 3)
        .enumerate()
        .for_each_init(Fill::default, |fill, (j, row)| {
            face_row::<F>(src, plan, g, &offsets, j, row, fill);
        });
}

/// The map's size and the rotation (eye → world), `None` for the identity (which the generic
/// path does not apply).
#[derive(Clone, Copy)]
struct Geom {
    n: usize,
    view: Option<DMat3>,
}

/// What every row of one build reads: the source, the plan, its geometry and sample offsets.
#[derive(Clone, Copy)]
struct Rows<'a, 'b> {
    src: &'a EnvView<'b>,
    plan: &'a Plan,
    g: Geom,
    offsets: &'a [(f64, f64, f64)],
}

/// Row `j` of the map with the widest vector build the CPU has ([`Level::detect`]).
fn face_row<F: Face>(
    src: &EnvView<'_>,
    plan: &Plan,
    g: Geom,
    offsets: &[(f64, f64, f64)],
    j: usize,
    row: &mut [f32],
    fill: &mut Fill,
) {
    let r = Rows {
        src,
        plan,
        g,
        offsets,
    };
    match Level::detect() {
        Level::Baseline => row_impl::<F, false>(r, j, row, fill),
        // SAFETY: Level::detect chose these levels only where the CPU has the features.
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => unsafe { row_avx2::<F>(r, j, row, fill) },
        #[cfg(target_arch = "x86_64")]
        Level::Avx512 => unsafe { row_avx512::<F>(r, j, row, fill) },
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl")]
unsafe fn row_avx512<F: Face>(r: Rows<'_, '_>, j: usize, row: &mut [f32], fill: &mut Fill) {
    row_impl::<F, true>(r, j, row, fill);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn row_avx2<F: Face>(r: Rows<'_, '_>, j: usize, row: &mut [f32], fill: &mut Fill) {
    row_impl::<F, true>(r, j, row, fill);
}

/// The row in blocks of whole texels (`POINTS / k²` of them): [`geometry`], the taps, then
/// the fetches and sums.
#[allow(clippy::inline_always)]
#[inline(always)]
fn row_impl<F: Face, const AVX: bool>(r: Rows<'_, '_>, j: usize, row: &mut [f32], fill: &mut Fill) {
    let Rows {
        src,
        plan,
        g,
        offsets,
    } = r;
    let env = src.faces[0];
    let per = offsets.len();
    let texels = (POINTS / per).max(1);
    let mut b = Block::new();
    let mut inside = [false; POINTS];
    let mut lanes = [false; POINTS];
    for (k, out) in row.chunks_mut(texels * 3).enumerate() {
        let i0 = k * texels;
        let m = out.len() / 3;
        let all = geometry::<F>(&env, g, offsets, i0, j, m, &mut b, &mut inside, &mut lanes);
        taps(&env, &mut b, 0, m * per);
        sums::<F, AVX>(
            src,
            plan,
            g,
            offsets,
            (i0, j),
            all,
            &b,
            (&inside, &lanes),
            out,
            fill,
        );
    }
}

/// The direction of sample point `(px, py)` of an `n`² map, `SphereGl::pixel_to_dir`'s
/// arithmetic, and whether it is inside the disk; `(0, 0, -1)` (the generic path's
/// placeholder) outside.
#[allow(clippy::inline_always)]
#[inline(always)]
fn point_dir(px: f64, py: f64, k: f64) -> (f64, f64, f64, bool) {
    let s = (px + 0.5) * k - 1.0;
    let t = 1.0 - (py + 0.5) * k;
    let r2 = s * s + t * t;
    let inside = r2 <= 1.0;
    let pz2 = 2.0 * (1.0 - r2).max(0.0).sqrt();
    if inside {
        (pz2 * s, pz2 * t, 1.0 - 2.0 * r2, true)
    } else {
        (0.0, 0.0, -1.0, false)
    }
}

/// `rotate_batch`'s arithmetic for one in-disk direction (glam's product, column by column).
#[allow(clippy::inline_always)]
#[inline(always)]
fn rotate(v: &DMat3, x: f64, y: f64, z: f64) -> (f64, f64, f64) {
    let (c0, c1, c2) = (v.x_axis, v.y_axis, v.z_axis);
    (
        c0.x * x + c1.x * y + c2.x * z,
        c0.y * x + c1.y * y + c2.y * z,
        c0.z * x + c1.z * y + c2.z * z,
    )
}

/// The block's sample points (texels `i0..i0 + m` of row `j`, `offsets` each, in the generic
/// path's order): their lat-long pixel coordinates into `b.x`, `b.y`, whether each is inside
/// the disk and in `latlong_uv_lanes`'s common case; true when every in-disk point is.
#[allow(clippy::inline_always, clippy::too_many_arguments)]
#[inline(always)]
fn geometry<F: Face>(
    env: &ImageView<'_>,
    g: Geom,
    offsets: &[(f64, f64, f64)],
    i0: usize,
    j: usize,
    m: usize,
    b: &mut Block,
    inside: &mut [bool; POINTS],
    lanes: &mut [bool; POINTS],
) -> bool {
    let (w, hm1) = (env.width as f64, env.height as f64 - 1.0);
    let per = offsets.len();
    let count = m * per;
    let (mut px, mut py) = ([0.0_f64; POINTS], [0.0_f64; POINTS]);
    for t in 0..m {
        // As resample_batch: the texel index as an f64, plus the offset.
        let i = (i0 + t) as f64;
        for (q, &(ox, oy, _)) in offsets.iter().enumerate() {
            px[t * per + q] = i + ox;
            py[t * per + q] = j as f64 + oy;
        }
    }
    // Two passes over slices of one length (no bounds checks, so each vectorises): the
    // directions, then their lat-long coordinates (as the generic path's passes).
    let (mut xs, mut ys, mut zs) = ([0.0_f64; POINTS], [0.0_f64; POINTS], [0.0_f64; POINTS]);
    let (px, py, ins) = (&px[..count], &py[..count], &mut inside[..count]);
    let (xs, ys, zs) = (&mut xs[..count], &mut ys[..count], &mut zs[..count]);
    for e in 0..count {
        let (x, y, z, inside) = F::point_dir(px[e], py[e], g.n);
        (xs[e], ys[e], zs[e], ins[e]) = (x, y, z, inside);
    }
    if let Some(v) = &g.view {
        for e in 0..count {
            // rotate_batch leaves the placeholders at -Z.
            let (x, y, z) = rotate(v, xs[e], ys[e], zs[e]);
            let i = ins[e];
            xs[e] = if i { x } else { xs[e] };
            ys[e] = if i { y } else { ys[e] };
            zs[e] = if i { z } else { zs[e] };
        }
    }
    let (bx, by, lanes) = (&mut b.x[..count], &mut b.y[..count], &mut lanes[..count]);
    let mut all = true;
    for e in 0..count {
        let (u, v, ok) = latlong_uv_lanes(xs[e], ys[e], zs[e]);
        bx[e] = u * w - 0.5;
        by[e] = v * hm1;
        lanes[e] = ok;
        // Bitwise, not `||`: a branch in the loop would stop it vectorising.
        #[allow(clippy::needless_bitwise_bool)]
        let fine = ok | !ins[e];
        all &= fine;
    }
    all
}

/// The fetches and sums of the block's texels into `out`, as `accumulate3` does them (with
/// `Fill` for the texels outside the disk); `all`: every in-disk point was in the common case,
/// so none needs the scalar rule.
#[allow(clippy::inline_always, clippy::too_many_arguments)]
#[inline(always)]
fn sums<F: Face, const AVX: bool>(
    src: &EnvView<'_>,
    plan: &Plan,
    g: Geom,
    offsets: &[(f64, f64, f64)],
    (i0, j): (usize, usize),
    all: bool,
    b: &Block,
    (inside, lanes): (&[bool; POINTS], &[bool; POINTS]),
    out: &mut [f32],
    fill: &mut Fill,
) {
    let per = offsets.len();
    // fetch_point is called directly, not through a closure: closures do not inherit the
    // caller's target features, and it must inline into the AVX builds (measured: through a
    // closure the build was 7x slower).
    let single = per == 1 && offsets[0].2 == 1.0;
    for (t, dst) in out.chunks_exact_mut(3).enumerate() {
        if single {
            // One point of weight 1 (k = 1): stored as fetched (see accumulate3).
            if inside[t] {
                let v = fetch_point::<F, AVX>(src, g, offsets, b, all || lanes[t], (t, (i0, j)));
                dst.copy_from_slice(&v.unwrap_or([0.0; 3]));
            } else {
                finish(
                    src,
                    Filter::Bilinear,
                    plan,
                    0,
                    i0 + t,
                    j,
                    0.0,
                    &[0.0; 3],
                    dst,
                    fill,
                );
            }
            continue;
        }
        let mut acc = [0.0_f64; 3];
        let mut total = 0.0;
        for (e, &(_, _, wt)) in (t * per..(t + 1) * per).zip(offsets) {
            if !inside[e] {
                continue;
            }
            total += wt;
            if let Some(v) =
                fetch_point::<F, AVX>(src, g, offsets, b, all || lanes[e], (e, (i0, j)))
            {
                for c in 0..3 {
                    acc[c] += wt * f64::from(v[c]);
                }
            }
        }
        finish(
            src,
            Filter::Bilinear,
            plan,
            0,
            i0 + t,
            j,
            total,
            &acc,
            dst,
            fill,
        );
    }
}

/// The value at point `e` of the block (texel `e / k²` after `i0` in row `j`), or `None`
/// where the lat-long rule gives none (accumulate3's `pok`); `common`: the point is in
/// latlong_uv_lanes's common case, its taps in `b`.
#[allow(clippy::inline_always)]
#[inline(always)]
fn fetch_point<F: Face, const AVX: bool>(
    src: &EnvView<'_>,
    g: Geom,
    offsets: &[(f64, f64, f64)],
    b: &Block,
    common: bool,
    (e, (i0, j)): (usize, (usize, usize)),
) -> Option<[f32; 3]> {
    let env = src.faces[0];
    let mut v = [0.0_f32; 3];
    if common {
        fetch_one::<AVX>(&env, b, e, &mut v);
        return Some(v);
    }
    // Off the common case (an exact pole, say): LatLongMitsuba::dir_to_pixel's scalar rule on
    // the same direction, recomputed with the same arithmetic.
    let per = offsets.len();
    let (t, q) = (e / per, e % per);
    let (ox, oy, _) = offsets[q];
    let (x, y, z, _) = F::point_dir((i0 + t) as f64 + ox, j as f64 + oy, g.n);
    let (x, y, z) = g.view.map_or((x, y, z), |v| rotate(&v, x, y, z));
    let (_, p) = Kind::LatLongMitsuba.dir_to_pixel(DVec3::new(x, y, z), src.dims())?;
    Some(env.bilinear3(p.x, p.y, Wrap::Repeat, Wrap::Clamp))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envmap::convert::latlong_to_cube::tests::panorama;
    use crate::envmap::convert::resample::{build, resample, Recon};

    fn bits(img: &[f32]) -> Vec<u32> {
        img.iter().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn the_fused_kernel_is_bit_identical_to_build_with_lookup() {
        let view = DMat3::from_rotation_y(0.3) * DMat3::from_rotation_x(-0.7);
        // Turns eye +Z onto world +Y: an odd map's centre texel (direction exactly +Z, k = 1)
        // lands exactly on the pole, off latlong_uv_lanes's common case (the scalar rule).
        let pole = DMat3::from_cols(DVec3::X, DVec3::NEG_Z, DVec3::Y);
        let mut scalar_points = [0, 0];
        // Down to a 2x1 panorama (taps at its last pixel: the narrow loads).
        for (h, size) in [
            (1, 5),
            (2, 7),
            (8, 1),
            (8, 3),
            (32, 12),
            (16, 64),
            (33, 65),
            (64, 131),
        ] {
            let env = panorama(h);
            let src = EnvView::new(Kind::LatLongMitsuba, vec![env.view()]).unwrap();
            for (kind, v) in [Kind::SphereGl, Kind::OctahedralEqualArea]
                .into_iter()
                .flat_map(|k| [(k, DMat3::IDENTITY), (k, view), (k, pole)])
            {
                for recon in [Recon::Box, Recon::Tent] {
                    for samples in 1..=5 {
                        let plan = Plan {
                            kind,
                            size,
                            samples,
                            recon,
                            view: v,
                        };
                        let want =
                            build(&plan, 3, |d, out| src.lookup(d, Filter::Bilinear, out)).unwrap();
                        assert!(covers(&src, Filter::Bilinear, &plan));
                        let mut got = vec![f32::NAN; size * size * 3];
                        resample_square_into(&src, &plan, &mut got).unwrap();
                        let ctx = format!("{kind:?} h={h} n={size} k={samples} {recon:?} {v:?}");
                        assert_eq!(bits(&got), bits(&want.faces[0].data), "{ctx}");
                        // resample dispatches here: the same bits through the public path.
                        let r = resample(&src, Filter::Bilinear, &plan).unwrap();
                        assert_eq!(bits(&r.faces[0].data), bits(&got), "{ctx}");
                        scalar_points[usize::from(kind != Kind::SphereGl)] += off_lanes(&plan);
                    }
                }
            }
        }
        // The scalar rule was exercised for both: some in-domain points fell on the pole.
        assert!(scalar_points.iter().all(|&c| c > 0), "{scalar_points:?}");
    }

    /// The in-domain sample points of `plan` off latlong_uv_lanes's common case.
    fn off_lanes(plan: &Plan) -> usize {
        let n = plan.size;
        let dir = |px, py| match plan.kind {
            Kind::SphereGl => Sphere::point_dir(px, py, n),
            _ => EqualArea::point_dir(px, py, n),
        };
        let mut count = 0;
        for j in 0..plan.size {
            for i in 0..plan.size {
                for &(ox, oy, _) in &plan.offsets() {
                    let (x, y, z, ins) = dir(i as f64 + ox, j as f64 + oy);
                    let (x, y, z) = if plan.view == DMat3::IDENTITY {
                        (x, y, z)
                    } else {
                        rotate(&plan.view, x, y, z)
                    };
                    count += usize::from(ins && !latlong_uv_lanes(x, y, z).2);
                }
            }
        }
        count
    }

    #[test]
    fn it_does_not_cover_other_cases() {
        let env = panorama(8);
        let src = EnvView::new(Kind::LatLongMitsuba, vec![env.view()]).unwrap();
        let plan = |samples| Plan {
            kind: Kind::SphereGl,
            size: 8,
            samples,
            recon: Recon::Box,
            view: DMat3::IDENTITY,
        };
        assert!(covers(&src, Filter::Bilinear, &plan(11)));
        assert!(
            !covers(&src, Filter::Bilinear, &plan(12)),
            "k² over a block"
        );
        assert!(!covers(&src, Filter::Nearest, &plan(1)));
    }
}
