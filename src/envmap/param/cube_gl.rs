//! The OpenGL cube map (`GL_TEXTURE_CUBE_MAP`) as a [`Parametrization`]: six N×N faces.
//!
//! # Convention (written once here)
//! World space. Faces in GL order: **0 = +X, 1 = -X, 2 = +Y, 3 = -Y, 4 = +Z, 5 = -Z**.
//! A direction `d` picks the face of its **major axis** (the component of largest magnitude,
//! the face on the side of its sign) and the face coordinates of the GL specification's
//! cube-map table (OpenGL 4.6 core profile, "Cube Map Texture Selection"):
//!
//! | face | ma | sc | tc |
//! |---|---|---|---|
//! | +X | +x | -z | -y |
//! | -X | -x | +z | -y |
//! | +Y | +y | +x | +z |
//! | -Y | -y | +x | -z |
//! | +Z | +z | +x | -y |
//! | -Z | -z | -x | -y |
//!
//! `s = (sc/|ma| + 1)/2`, `t = (tc/|ma| + 1)/2`, both texel-centred: `x = s·N - ½`,
//! `y = t·N - ½`. **Row 0 is `t = 0`** — the usual layout of cube-face images (the face as
//! seen from the centre of the cube, "up" at the top for the four side faces): the +X face's
//! row 0 shows +Y, its column 0 shows +Z; the +Y face's row 0 shows -Z; the -Y face's row 0
//! shows +Z. (GL itself calls `t = 0` the *first* row of the face image it was given, so an
//! image uploaded row 0 first reads back this way. Mitsuba renders of the faces match after a
//! vertical flip: see `docs/mitsuba.md`, "cube faces".)
//!
//! Ties (a direction exactly on a face edge or corner, `|x| = |y|` etc.) are implementation
//! dependent in GL; here the first axis wins in the order **x, y, z**: `(1, 1, 0)` → +X,
//! `(0, 1, 1)` → +Y, `(1, 1, 1)` → +X. Both choices land on the shared edge, at the same
//! direction, so this only matters for which face image a lookup reads.
//!
//! Wrap: clamp on both axes (GL's `TEXTURE_CUBE_MAP_SEAMLESS` off: bilinear lookups do not
//! blend across face edges). [`Parametrization::pixel_to_dir`] shows a direction anywhere
//! within the face extent `[-½, N-½]²` (the face square, edges included) and `None` beyond;
//! [`Parametrization::pixel_to_dir_nearest`] clamps a point to the face square first.

use super::{Dirs, Parametrization};
use crate::image::Wrap;
use glam::{DVec2, DVec3};

/// The six faces' names in GL order, e.g. for file names and tables.
pub const CUBE_FACE_NAMES: [&str; 6] = ["+X", "-X", "+Y", "-Y", "+Z", "-Z"];

/// One face of the table: the major axis, and which signed axis `sc` and `tc` read.
/// `(axis, sign)`: the coordinate is `sign · d[axis]`.
struct Face {
    ma: (usize, f64),
    sc: (usize, f64),
    tc: (usize, f64),
}

/// The GL table, in GL face order.
const FACES: [Face; 6] = [
    Face {
        ma: (0, 1.0),
        sc: (2, -1.0),
        tc: (1, -1.0),
    },
    Face {
        ma: (0, -1.0),
        sc: (2, 1.0),
        tc: (1, -1.0),
    },
    Face {
        ma: (1, 1.0),
        sc: (0, 1.0),
        tc: (2, 1.0),
    },
    Face {
        ma: (1, -1.0),
        sc: (0, 1.0),
        tc: (2, -1.0),
    },
    Face {
        ma: (2, 1.0),
        sc: (0, 1.0),
        tc: (1, -1.0),
    },
    Face {
        ma: (2, -1.0),
        sc: (0, -1.0),
        tc: (1, -1.0),
    },
];

/// `GL_TEXTURE_CUBE_MAP`, texel-centred, row 0 = `t = 0`, faces +X, -X, +Y, -Y, +Z, -Z.
#[derive(Clone, Copy, Debug, Default)]
pub struct CubeGl;

impl CubeGl {
    /// The face index (GL order) of direction `d`'s major axis, ties going to x, then y.
    /// `None` for a zero or non-finite `d`.
    pub fn face_of(d: DVec3) -> Option<usize> {
        if !d.is_finite() {
            return None;
        }
        let a = d.abs();
        let axis = if a.x >= a.y && a.x >= a.z {
            0
        } else if a.y >= a.z {
            1
        } else {
            2
        };
        let c = d[axis];
        if c == 0.0 {
            return None;
        }
        Some(2 * axis + usize::from(c < 0.0))
    }

    /// The direction (not normalised, major component ±1) at face coordinates
    /// `(sc, tc) ∈ [-1, 1]²` of `face`: the inverse of the table, one arm per row of it
    /// (written out rather than read from [`FACES`]: this is the resampling hot path).
    #[inline]
    fn face_point(face: usize, sc: f64, tc: f64) -> DVec3 {
        match face {
            0 => DVec3::new(1.0, -tc, -sc),
            1 => DVec3::new(-1.0, -tc, sc),
            2 => DVec3::new(sc, 1.0, tc),
            3 => DVec3::new(sc, -1.0, -tc),
            4 => DVec3::new(sc, -tc, 1.0),
            _ => DVec3::new(-sc, -tc, -1.0),
        }
    }

    /// `(sc, tc)` at continuous pixel coordinates `p`: `(x + ½)·(2/N) - 1`, a multiplication
    /// by the precomputed `2/N` rather than a division by `N` (the same bits for `N` a power
    /// of two; the batch below uses the same arithmetic).
    #[inline]
    fn sc_tc(p: DVec2, dims: (usize, usize)) -> (f64, f64) {
        let (rx, ry) = (2.0 / dims.0 as f64, 2.0 / dims.1 as f64);
        ((p.x + 0.5) * rx - 1.0, (p.y + 0.5) * ry - 1.0)
    }

    /// [`Parametrization::pixel_to_dir_batch`] for one face, its row of the table given as
    /// `fp` (so each face gets its own branch-free loop, which LLVM vectorises): the
    /// arithmetic of `pixel_to_dir` (glam's `normalize` is `d · (1/√(d·d))`) lane by lane.
    #[allow(clippy::inline_always)] // one copy per face, each with its table row inlined.
    #[inline(always)]
    fn face_batch(
        px: &[f64],
        py: &[f64],
        dims: (usize, usize),
        out: &mut Dirs,
        ok: &mut [bool],
        fp: impl Fn(f64, f64) -> (f64, f64, f64),
    ) {
        let n = px.len();
        let (rx, ry) = (2.0 / dims.0 as f64, 2.0 / dims.1 as f64);
        let (py, ok) = (&py[..n], &mut ok[..n]);
        let (ox, oy, oz) = (&mut out.x[..n], &mut out.y[..n], &mut out.z[..n]);
        for i in 0..n {
            let sc = (px[i] + 0.5) * rx - 1.0;
            let tc = (py[i] + 0.5) * ry - 1.0;
            // False for non-finite points too (their sc or tc is ±∞ or NaN).
            let good = sc.abs() <= 1.0 && tc.abs() <= 1.0;
            let (x, y, z) = fp(sc, tc);
            let r = 1.0 / (x * x + y * y + z * z).sqrt();
            ox[i] = if good { x * r } else { 0.0 };
            oy[i] = if good { y * r } else { 0.0 };
            oz[i] = if good { z * r } else { -1.0 };
            ok[i] = good;
        }
    }
}

impl Parametrization for CubeGl {
    fn name(&self) -> &'static str {
        "cube_gl"
    }
    fn faces(&self) -> usize {
        6
    }
    fn face_dims(&self, n: usize) -> (usize, usize) {
        (n, n)
    }
    fn dir_to_pixel(&self, d: DVec3, dims: (usize, usize)) -> Option<(usize, DVec2)> {
        // Only ratios of components enter: no normalisation needed, any scale works.
        let face = CubeGl::face_of(d)?;
        let f = &FACES[face];
        let ma = d[f.ma.0].abs();
        // |sc| ≤ |ma|, so the correctly rounded quotients stay within [-1, 1].
        let sc = f.sc.1 * d[f.sc.0] / ma;
        let tc = f.tc.1 * d[f.tc.0] / ma;
        let (s, t) = ((sc + 1.0) * 0.5, (tc + 1.0) * 0.5);
        Some((
            face,
            DVec2::new(s * dims.0 as f64 - 0.5, t * dims.1 as f64 - 0.5),
        ))
    }
    fn pixel_to_dir(&self, face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3> {
        if face >= 6 || !p.is_finite() {
            return None;
        }
        let (sc, tc) = CubeGl::sc_tc(p, dims);
        if !(sc.abs() <= 1.0 && tc.abs() <= 1.0) {
            return None;
        }
        Some(CubeGl::face_point(face, sc, tc).normalize())
    }
    fn pixel_to_dir_batch(
        &self,
        face: usize,
        px: &[f64],
        py: &[f64],
        dims: (usize, usize),
        out: &mut Dirs,
        ok: &mut Vec<bool>,
    ) {
        let n = px.len();
        out.resize(n);
        ok.resize(n, false);
        // face_point's arms, one loop each.
        match face {
            0 => CubeGl::face_batch(px, py, dims, out, ok, |sc, tc| (1.0, -tc, -sc)),
            1 => CubeGl::face_batch(px, py, dims, out, ok, |sc, tc| (-1.0, -tc, sc)),
            2 => CubeGl::face_batch(px, py, dims, out, ok, |sc, tc| (sc, 1.0, tc)),
            3 => CubeGl::face_batch(px, py, dims, out, ok, |sc, tc| (sc, -1.0, -tc)),
            4 => CubeGl::face_batch(px, py, dims, out, ok, |sc, tc| (sc, -tc, 1.0)),
            5 => CubeGl::face_batch(px, py, dims, out, ok, |sc, tc| (-sc, -tc, -1.0)),
            _ => {
                ok.fill(false);
                out.x.fill(0.0);
                out.y.fill(0.0);
                out.z.fill(-1.0);
            }
        }
    }
    fn pixel_to_dir_nearest(&self, face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3> {
        if face >= 6 || !p.is_finite() {
            return None;
        }
        let (sc, tc) = CubeGl::sc_tc(p, dims);
        Some(CubeGl::face_point(face, sc.clamp(-1.0, 1.0), tc.clamp(-1.0, 1.0)).normalize())
    }
    fn wrap(&self) -> (Wrap, Wrap) {
        (Wrap::Clamp, Wrap::Clamp)
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{assert_dir_close, fibonacci, max_round_trip, straddle};
    use super::*;

    const N: usize = 64;
    const DIMS: (usize, usize) = (N, N);

    fn v(x: f64, y: f64, z: f64) -> DVec3 {
        DVec3::new(x, y, z).normalize()
    }

    #[test]
    fn axes_land_on_their_face_centres() {
        let c = (N as f64 - 1.0) / 2.0;
        let axes = [
            DVec3::X,
            -DVec3::X,
            DVec3::Y,
            -DVec3::Y,
            DVec3::Z,
            -DVec3::Z,
        ];
        for (face, &a) in axes.iter().enumerate() {
            let (f, p) = CubeGl.dir_to_pixel(a, DIMS).unwrap();
            assert_eq!(
                (f, p),
                (face, DVec2::new(c, c)),
                "{}",
                CUBE_FACE_NAMES[face]
            );
        }
    }

    #[test]
    fn face_edges_show_what_the_gl_table_says() {
        // Per face: the direction at the midpoint of row 0's edge (t = 0) and of column 0's
        // edge (s = 0), worked out by hand from the table.
        let expect = [
            (v(1.0, 1.0, 0.0), v(1.0, 0.0, 1.0)),    // +X: top +Y, left +Z
            (v(-1.0, 1.0, 0.0), v(-1.0, 0.0, -1.0)), // -X: top +Y, left -Z
            (v(0.0, 1.0, -1.0), v(-1.0, 1.0, 0.0)),  // +Y: top -Z, left -X
            (v(0.0, -1.0, 1.0), v(-1.0, -1.0, 0.0)), // -Y: top +Z, left -X
            (v(0.0, 1.0, 1.0), v(-1.0, 0.0, 1.0)),   // +Z: top +Y, left -X
            (v(0.0, 1.0, -1.0), v(1.0, 0.0, -1.0)),  // -Z: top +Y, left +X
        ];
        let mid = (N as f64 - 1.0) / 2.0;
        for (face, &(top, left)) in expect.iter().enumerate() {
            let name = CUBE_FACE_NAMES[face];
            let d_top = CubeGl
                .pixel_to_dir(face, DVec2::new(mid, -0.5), DIMS)
                .unwrap();
            let d_left = CubeGl
                .pixel_to_dir(face, DVec2::new(-0.5, mid), DIMS)
                .unwrap();
            // 1e-15 rad: one normalisation of exactly representable components.
            assert_dir_close(d_top, top, 1e-15, &format!("{name} top"));
            assert_dir_close(d_left, left, 1e-15, &format!("{name} left"));
        }
        // Row 0 of the +X face is in the +Y half: texel (N/2, 0) shows y > 0.
        let d = CubeGl.pixel_to_dir(0, DVec2::new(mid, 0.0), DIMS).unwrap();
        assert!(d.y > 0.0 && d.z.abs() < 1e-15);
    }

    #[test]
    fn face_point_is_the_inverse_of_the_table() {
        for (face, f) in FACES.iter().enumerate() {
            for (sc, tc) in [(0.25, -0.5), (-1.0, 1.0), (0.0, 0.75)] {
                let mut d = DVec3::ZERO;
                d[f.ma.0] = f.ma.1;
                d[f.sc.0] = f.sc.1 * sc;
                d[f.tc.0] = f.tc.1 * tc;
                assert_eq!(
                    CubeGl::face_point(face, sc, tc),
                    d,
                    "{}",
                    CUBE_FACE_NAMES[face]
                );
            }
        }
    }

    #[test]
    fn ties_go_to_x_then_y() {
        assert_eq!(CubeGl::face_of(DVec3::new(1.0, 1.0, 0.0)), Some(0));
        assert_eq!(CubeGl::face_of(DVec3::new(-1.0, 1.0, 1.0)), Some(1));
        assert_eq!(CubeGl::face_of(DVec3::new(0.0, -1.0, 1.0)), Some(3));
        assert_eq!(CubeGl::face_of(DVec3::new(0.0, 0.0, -1e-300)), Some(5));
        assert_eq!(CubeGl::face_of(DVec3::ZERO), None);
        assert_eq!(CubeGl::face_of(DVec3::new(f64::NAN, 1.0, 0.0)), None);
    }

    /// The Fibonacci lattice, the axes, and points on all 12 edges and 8 corners.
    fn test_dirs() -> Vec<DVec3> {
        let mut d = fibonacci(20_000);
        d.extend([
            DVec3::X,
            -DVec3::X,
            DVec3::Y,
            -DVec3::Y,
            DVec3::Z,
            -DVec3::Z,
        ]);
        for (e, t) in edges() {
            for k in 0..=20 {
                d.push((e + t * (k as f64 / 10.0 - 1.0)).normalize());
            }
        }
        d
    }

    /// The 12 cube edges as (edge midpoint on the cube, unit direction along the edge).
    fn edges() -> Vec<(DVec3, DVec3)> {
        let mut out = Vec::new();
        for (i, j, k) in [(0, 1, 2), (1, 2, 0), (2, 0, 1)] {
            for si in [1.0, -1.0] {
                for sj in [1.0, -1.0] {
                    let mut m = DVec3::ZERO;
                    m[i] = si;
                    m[j] = sj;
                    let mut t = DVec3::ZERO;
                    t[k] = 1.0;
                    out.push((m, t));
                }
            }
        }
        out
    }

    #[test]
    fn round_trip_from_directions() {
        let worst = max_round_trip(&CubeGl, &test_dirs(), DIMS);
        // 1e-14 rad: a division, a scale to pixels and back and one normalisation in f64.
        assert!(worst < 1e-14, "worst {worst:e} rad");
    }

    #[test]
    fn twelve_edges_match_across_faces() {
        let eps = 1e-7;
        for (m, t) in edges() {
            for k in 1..20 {
                let d = (m + t * (k as f64 / 10.0 - 1.0)).normalize();
                // Across the edge: from one face's major axis towards the other's.
                let (i, j) = {
                    let a = m.abs();
                    let i = (0..3).find(|&c| a[c] == 1.0).unwrap();
                    (i, (i + 1..3).find(|&c| a[c] == 1.0).unwrap())
                };
                let mut across = DVec3::ZERO;
                across[i] = m[i];
                across[j] = -m[j];
                let s = straddle(&CubeGl, d, across.normalize(), eps, DIMS);
                assert_ne!(s.fa, s.fb, "edge {m} {t}: both sides on one face");
                // The pixel points lie on their faces' borders: 10·ε·N px, as a face spans at
                // most 1.5·N px per radian (its corners) and the points are ε from the edge.
                let border = |p: DVec2| {
                    let lo = (p + 0.5).min_element();
                    let hi = (N as f64 - 0.5 - p).min_element();
                    lo.min(hi)
                };
                assert!(border(s.pa) < 10.0 * eps * N as f64, "{s:?}");
                assert!(border(s.pb) < 10.0 * eps * N as f64, "{s:?}");
                // And show neighbouring directions: 2ε apart, up to f64 rounding (1e-14).
                assert!((s.gap - 2.0 * eps).abs() < 1e-14, "{s:?}");
            }
        }
    }

    #[test]
    fn continuous_inside_a_face() {
        // Pairs 1e-7 rad apart away from the edges stay on one face and within 10·ε·N px.
        let eps = 1e-7;
        for d in fibonacci(2000) {
            let t = d.any_orthonormal_vector();
            let s = straddle(&CubeGl, d, t, eps, DIMS);
            if s.fa == s.fb {
                assert!(s.pa.distance(s.pb) < 10.0 * eps * N as f64, "{s:?}");
            }
        }
    }

    #[test]
    fn extent_and_clamp() {
        let mid = (N as f64 - 1.0) / 2.0;
        for face in 0..6 {
            for p in [DVec2::new(-0.5, mid), DVec2::new(N as f64 - 0.5, -0.5)] {
                assert!(CubeGl.pixel_to_dir(face, p, DIMS).is_some());
            }
            for p in [DVec2::new(-0.51, mid), DVec2::new(mid, N as f64 - 0.49)] {
                assert!(CubeGl.pixel_to_dir(face, p, DIMS).is_none());
            }
            // Nearest: clamped onto the face square's edge.
            let far = CubeGl
                .pixel_to_dir_nearest(face, DVec2::new(-7.0, 1e9), DIMS)
                .unwrap();
            let edge = CubeGl
                .pixel_to_dir(face, DVec2::new(-0.5, N as f64 - 0.5), DIMS)
                .unwrap();
            assert_eq!(far, edge);
        }
        assert!(CubeGl.pixel_to_dir(6, DVec2::ZERO, DIMS).is_none());
        assert!(CubeGl
            .pixel_to_dir(0, DVec2::new(f64::NAN, 0.0), DIMS)
            .is_none());
    }
}
