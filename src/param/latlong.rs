//! Mitsuba's lat-long envmap as a [`Parametrization`]: one 2N×N face, world space.
//! The convention and its pixel rule are documented in [`crate::latlong_mitsuba`].

use super::{Dirs, Parametrization, Pixels};
use crate::image::Wrap;
use crate::latlong_mitsuba::{latlong_dir, latlong_uv_fast, latlong_uv_lanes};
use glam::{DVec2, DVec3};

/// Mitsuba's `envmap`: u texel-centred and periodic (`x = u·W - ½`), v align-corners
/// (`y = v·(H - 1)`); a texel past a pole (`y < 0` or `y > H - 1`) shows no direction.
#[derive(Clone, Copy, Debug, Default)]
pub struct LatLongMitsuba;

impl Parametrization for LatLongMitsuba {
    fn name(&self) -> &'static str {
        "latlong_mitsuba"
    }
    fn faces(&self) -> usize {
        1
    }
    fn face_dims(&self, n: usize) -> (usize, usize) {
        (2 * n, n)
    }
    fn dir_to_pixel(&self, d: DVec3, dims: (usize, usize)) -> Option<(usize, DVec2)> {
        let [u, v] = latlong_uv_fast(d.to_array())?;
        Some((
            0,
            DVec2::new(u * dims.0 as f64 - 0.5, v * (dims.1 as f64 - 1.0)),
        ))
    }
    fn dir_to_pixel_batch(&self, d: &Dirs, dims: (usize, usize), out: &mut Pixels) {
        // One branch-free pass over the common case (see latlong_uv_lanes), then the rare
        // directions it leaves out (exact poles, non-finite, extreme magnitudes) one by one.
        let (w, hm1) = (dims.0 as f64, dims.1 as f64 - 1.0);
        out.resize(d.len());
        out.face.fill(0);
        let n = d.len();
        // Slices of one length up front: the loop then has no bounds checks and vectorises.
        let (xs, ys, zs) = (&d.x[..n], &d.y[..n], &d.z[..n]);
        let (px, py) = (&mut out.x[..n], &mut out.y[..n]);
        let all_ok = uv_pass(xs, ys, zs, px, py, w, hm1);
        out.ok.fill(true);
        if !all_ok {
            for i in 0..d.len() {
                if !latlong_uv_lanes(d.x[i], d.y[i], d.z[i]).2 {
                    out.set(i, self.dir_to_pixel(d.get(i), dims));
                }
            }
        }
    }
    fn pixel_to_dir(&self, _face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3> {
        let u = (p.x + 0.5) / dims.0 as f64;
        let v = p.y / (dims.1 as f64 - 1.0);
        if !(0.0..=1.0).contains(&v) {
            return None;
        }
        latlong_dir([u, v]).map(DVec3::from)
    }
    fn pixel_to_dir_nearest(&self, _face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3> {
        let u = (p.x + 0.5) / dims.0 as f64;
        let v = (p.y / (dims.1 as f64 - 1.0)).clamp(0.0, 1.0);
        latlong_dir([u, v]).map(DVec3::from)
    }
    fn wrap(&self) -> (Wrap, Wrap) {
        (Wrap::Repeat, Wrap::Clamp)
    }
}

/// The branch-free pass of `dir_to_pixel_batch`: pixel coordinates of every direction and
/// whether all were in the common case. Compiled twice, the second time for AVX2 (4 f64
/// lanes instead of SSE2's 2) and chosen at run time; the values are bit-identical, since
/// neither build contracts into FMA (Rust never does implicitly) and both use the same ops
/// (pinned by a test). Measured: lat-long → cube 512² faces, 66.7 vs 80.0 ms (median of 15,
/// interleaved, one run).
fn uv_pass(
    xs: &[f64],
    ys: &[f64],
    zs: &[f64],
    px: &mut [f64],
    py: &mut [f64],
    w: f64,
    hm1: f64,
) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::simd::Level::detect() >= crate::simd::Level::Avx2 {
            // SAFETY: the CPU supports AVX2 (Level::detect chose it only where it does).
            return unsafe { uv_pass_avx2(xs, ys, zs, px, py, w, hm1) };
        }
    }
    uv_pass_generic(xs, ys, zs, px, py, w, hm1)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn uv_pass_avx2(
    xs: &[f64],
    ys: &[f64],
    zs: &[f64],
    px: &mut [f64],
    py: &mut [f64],
    w: f64,
    hm1: f64,
) -> bool {
    uv_pass_generic(xs, ys, zs, px, py, w, hm1)
}

// Always inlined, so that each caller's target features (AVX2 or not) compile the loop.
#[allow(clippy::inline_always)]
#[inline(always)]
fn uv_pass_generic(
    xs: &[f64],
    ys: &[f64],
    zs: &[f64],
    px: &mut [f64],
    py: &mut [f64],
    w: f64,
    hm1: f64,
) -> bool {
    let n = xs
        .len()
        .min(ys.len())
        .min(zs.len())
        .min(px.len())
        .min(py.len());
    let (xs, ys, zs, px, py) = (&xs[..n], &ys[..n], &zs[..n], &mut px[..n], &mut py[..n]);
    let mut all_ok = true;
    for i in 0..n {
        let (u, v, ok) = latlong_uv_lanes(xs[i], ys[i], zs[i]);
        px[i] = u * w - 0.5;
        py[i] = v * hm1;
        all_ok &= ok;
    }
    all_ok
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_pass_is_bit_identical_to_the_generic_pass() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return; // nothing to compare on this CPU: the generic pass is the only one
        }
        // Directions over the sphere, poles, signed zeros and huge/tiny magnitudes.
        let mut d: Vec<[f64; 3]> = (0..4096)
            .map(|k| {
                let a = k as f64 * 0.618_034;
                let b = (k as f64 * 0.754_877).sin();
                [a.cos() * 3.0, b, a.sin() * -2.0]
            })
            .collect();
        d.extend([
            [0.0, 1.0, 0.0],
            [-0.0, -1.0, 0.0],
            [1e-200, 1.0, 0.0],
            [1e200, 0.0, -1e200],
        ]);
        let xs: Vec<f64> = d.iter().map(|v| v[0]).collect();
        let ys: Vec<f64> = d.iter().map(|v| v[1]).collect();
        let zs: Vec<f64> = d.iter().map(|v| v[2]).collect();
        let n = d.len();
        let (mut a, mut b, mut c, mut e) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let ok1 = uv_pass_generic(&xs, &ys, &zs, &mut a, &mut b, 1024.0, 511.0);
        // SAFETY: AVX2 is present (checked above).
        let ok2 = unsafe { uv_pass_avx2(&xs, &ys, &zs, &mut c, &mut e, 1024.0, 511.0) };
        assert_eq!(ok1, ok2);
        for k in 0..n {
            assert_eq!(a[k].to_bits(), c[k].to_bits(), "{:?}", d[k]);
            assert_eq!(b[k].to_bits(), e[k].to_bits(), "{:?}", d[k]);
        }
    }

    use super::super::tests::{fibonacci, max_round_trip, round_trip_tol, straddle};
    use super::*;

    const H: usize = 32;

    #[test]
    fn axes_land_on_the_documented_pixels() {
        let dims = LatLongMitsuba.face_dims(H);
        let (w, h) = (dims.0 as f64, dims.1 as f64);
        let mid = (h - 1.0) / 2.0;
        let cases = [
            (-DVec3::Z, DVec2::new(-0.5, mid)),
            (DVec3::X, DVec2::new(w / 4.0 - 0.5, mid)),
            (DVec3::Z, DVec2::new(w / 2.0 - 0.5, mid)),
            (-DVec3::X, DVec2::new(3.0 * w / 4.0 - 0.5, mid)),
            (DVec3::Y, DVec2::new(-0.5, 0.0)),
            (-DVec3::Y, DVec2::new(-0.5, h - 1.0)),
        ];
        for (d, p) in cases {
            let (f, q) = LatLongMitsuba.dir_to_pixel(d, dims).unwrap();
            // 1e-9 px: the fast atan2's 2e-11 rad error times W/2π px per radian.
            assert!(f == 0 && q.distance(p) < 1e-9, "{d}: {q} vs {p}");
        }
    }

    #[test]
    fn round_trip_from_directions() {
        let dims = LatLongMitsuba.face_dims(H);
        let mut dirs = fibonacci(20_000);
        // The seam meridian (x = ±0, z < 0) and the poles.
        for k in 1..64 {
            let (s, c) = (std::f64::consts::PI * k as f64 / 64.0).sin_cos();
            dirs.extend([DVec3::new(0.0, c, -s), DVec3::new(-0.0, c, -s)]);
        }
        dirs.extend([DVec3::Y, -DVec3::Y]);
        let worst = max_round_trip(&LatLongMitsuba, &dirs, dims);
        assert!(
            worst < round_trip_tol("latlong_mitsuba"),
            "worst {worst:e} rad"
        );
    }

    #[test]
    fn the_batch_matches_dir_to_pixel_bit_for_bit() {
        let dims = LatLongMitsuba.face_dims(H);
        let mut dirs = fibonacci(999);
        // The cases the branch-free pass leaves to the scalar one, and signed zeros.
        dirs.extend([
            DVec3::Y,
            -DVec3::Y,
            DVec3::new(-0.0, 2.0, 0.0),
            DVec3::new(0.0, -1.0, -0.0),
            DVec3::new(-0.0, 0.5, -1.0),
            DVec3::new(1e-200, 1.0, 1e-200),
            DVec3::new(1e200, 1.0, -1e200),
            DVec3::new(f64::NAN, 0.0, 1.0),
            DVec3::new(0.0, f64::INFINITY, 1.0),
            DVec3::ZERO,
        ]);
        let mut batch = Dirs::default();
        for &d in &dirs {
            batch.push(d);
        }
        let mut out = Pixels::default();
        LatLongMitsuba.dir_to_pixel_batch(&batch, dims, &mut out);
        for (i, &d) in dirs.iter().enumerate() {
            let want = LatLongMitsuba.dir_to_pixel(d, dims);
            let got = out.ok[i].then(|| (out.face[i], DVec2::new(out.x[i], out.y[i])));
            assert_eq!(got, want, "{d}");
        }
    }

    #[test]
    fn the_seam_u0_matches_across_the_wrap() {
        // Either side of the -Z meridian: x at -½ and at W - ½, which Wrap::Repeat joins.
        let dims = LatLongMitsuba.face_dims(H);
        let w = dims.0 as f64;
        let eps = 1e-7;
        for k in 1..200 {
            let th = std::f64::consts::PI * k as f64 / 200.0;
            let d = DVec3::new(0.0, th.cos(), -th.sin());
            let s = straddle(&LatLongMitsuba, d, DVec3::X, eps, dims);
            // 10·ε·W px over sin θ: the map spans W/2π px per radian of φ, and ε of arc is
            // ε/sin θ of φ; a jump would be O(W).
            let tol = 10.0 * eps * w / th.sin();
            assert!(
                (s.pa.x + 0.5).abs() < tol && (s.pb.x - (w - 0.5)).abs() < tol,
                "{s:?}"
            );
            assert!((s.pa.y - s.pb.y).abs() < tol, "{s:?}");
            // 2ε apart, up to the round-trip tolerance.
            assert!(
                (s.gap - 2.0 * eps).abs() < round_trip_tol("latlong_mitsuba"),
                "{s:?}"
            );
        }
    }

    #[test]
    fn continuous_away_from_the_seam() {
        let dims = LatLongMitsuba.face_dims(H);
        let eps = 1e-7;
        for d in fibonacci(2000) {
            // Skip the seam meridian's neighbourhood and the poles (tested above / singular).
            if (d.x.abs() < 1e-3 && d.z < 0.0) || d.y.abs() > 0.99 {
                continue;
            }
            let s = straddle(&LatLongMitsuba, d, d.any_orthonormal_vector(), eps, dims);
            // 10·ε·W/cos(lat) px: as above, with sin θ ≥ 0.14 here.
            let tol = 10.0 * eps * dims.0 as f64 / (1.0 - d.y * d.y).sqrt();
            assert!(s.pa.distance(s.pb) < tol, "{s:?}");
        }
    }
}
