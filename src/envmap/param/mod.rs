//! Parametrizations of the sphere of directions: one concept, several maps.
//!
//! A [`Parametrization`] maps a unit direction to a point on one of its rectangular image
//! faces and back, in **continuous pixel coordinates**: `(x, y)` with integer values at texel
//! centres, x to the right, y down (row 0 at the top), as in [`crate::image`]. Working in
//! pixel coordinates lets each map carry its own pixel rule (Mitsuba's lat-long is
//! align-corners in v; everything else here is texel-centred). Texel (i, j) covers
//! `[i-½, i+½] × [j-½, j+½]`.
//!
//! Directions are in the map's own frame: world space for lat-long, cube, octahedral and
//! paraboloid maps; eye space (looking down -Z) for the GL sphere map. Every kind documents its
//! axes in its own file. From the trait alone, [`texel_solid_angle`], [`anisotropy`] and
//! [`round_trip_error`] are computed for every kind the same way, and [`diagnostics`] maps
//! them over every texel of a kind.
//!
//! | kind | file | faces | pole / centre |
//! |---|---|---|---|
//! | `sphere_gl` | `sphere_gl.rs` | 1 | eye +Z at the centre, -Z the whole rim |
//! | `latlong_mitsuba` | `latlong_mitsuba.rs` | 1 (2N×N) | +Y row 0, -Z the seam u = 0 |
//! | `cube_gl` | `cube_gl.rs` | 6, GL order +X, -X, +Y, -Y, +Z, -Z | row 0 = t = 0 |
//! | `octahedral` | `octahedral.rs` | 1 | +Z centre, -Z corners, +X right, +Y top |
//! | `octahedral_equal_area` | `octahedral_equal_area.rs` | 1 | as `octahedral` |
//! | `dual_paraboloid` | `dual_paraboloid.rs` | 2, +Z then -Z | +X right, +Y top on both |

mod cube_gl;
mod diagnostics;
mod dual_paraboloid;
pub mod latlong_mitsuba;
mod octahedral;
mod octahedral_equal_area;
mod soa;
pub mod sphere_gl;
pub mod sphere_texgen;

pub use cube_gl::{CubeGl, CUBE_FACE_NAMES};
pub use diagnostics::{
    diagnostics, Diagnostics, DiagnosticsSummary, DIAGNOSTICS_EDGE_POINTS, DIAGNOSTICS_SUBSAMPLES,
};
pub use dual_paraboloid::DualParaboloid;
pub use latlong_mitsuba::LatLongMitsuba;
pub use octahedral::Octahedral;
pub use octahedral_equal_area::OctahedralEqualArea;
pub use soa::{Dirs, Pixels};
pub use sphere_gl::SphereGl;

use crate::image::Wrap;
use crate::math::direction::angle_between;
use glam::{DVec2, DVec3};

/// A parametrization of the sphere of directions by `faces()` images.
pub trait Parametrization: Send + Sync {
    /// A short stable name, e.g. `"sphere_gl"`.
    fn name(&self) -> &'static str;
    /// How many face images the map has (a cube map 6, a dual paraboloid 2, most 1).
    fn faces(&self) -> usize;
    /// `(width, height)` of each face for the nominal size `n` (lat-long `(2n, n)`, most
    /// `(n, n)`).
    fn face_dims(&self, n: usize) -> (usize, usize);
    /// The face and continuous pixel coordinates showing direction `d` (any positive length)
    /// on faces of `dims`; `None` for a zero or non-finite `d`.
    fn dir_to_pixel(&self, d: DVec3, dims: (usize, usize)) -> Option<(usize, DVec2)>;
    /// [`Parametrization::dir_to_pixel`] over a batch, into `out` (resized to fit): the same
    /// values, entry by entry. The default calls it per direction; kinds on a resampling hot
    /// path override it with a branch-free, vectorisable loop.
    fn dir_to_pixel_batch(&self, d: &Dirs, dims: (usize, usize), out: &mut Pixels) {
        soa::dir_to_pixel_each(self, d, dims, out);
    }
    /// The unit direction shown at continuous pixel coordinates `p` of `face`; `None` where
    /// the face shows no direction (outside a sphere map's or paraboloid's disk, past a pole)
    /// or for non-finite `p`.
    fn pixel_to_dir(&self, face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3>;
    /// [`Parametrization::pixel_to_dir`] over a batch of points `(px[i], py[i])` of `face`
    /// (equal lengths), into `out` and `ok` (resized to fit): where it shows a direction,
    /// `ok[i]` and the same direction, bit for bit; elsewhere `!ok[i]` and `-Z` (a finite
    /// placeholder). The default calls it per point; kinds on a resampling hot path override
    /// it with a vectorisable loop.
    fn pixel_to_dir_batch(
        &self,
        face: usize,
        px: &[f64],
        py: &[f64],
        dims: (usize, usize),
        out: &mut Dirs,
        ok: &mut Vec<bool>,
    ) {
        soa::pixel_to_dir_each(self, face, px, py, dims, out, ok);
    }
    /// Like [`Parametrization::pixel_to_dir`], but a point where the face shows no direction
    /// is first moved to the nearest point that does (a sphere map's rim, a paraboloid's
    /// rim, a lat-long pole): the continuous extension used to fill such texels.
    fn pixel_to_dir_nearest(&self, face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3>;
    /// How bilinear lookups fold coordinates outside a face, per axis.
    fn wrap(&self) -> (Wrap, Wrap);
}

/// Every parametrization by name: static dispatch for the hot loops, one list for the tests,
/// the bindings and the diagnostics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kind {
    SphereGl,
    LatLongMitsuba,
    CubeGl,
    Octahedral,
    OctahedralEqualArea,
    DualParaboloid,
}

impl Kind {
    /// All kinds, in the order tables list them (the first two are the original pair).
    pub const ALL: &'static [Kind] = &[
        Kind::SphereGl,
        Kind::LatLongMitsuba,
        Kind::CubeGl,
        Kind::Octahedral,
        Kind::OctahedralEqualArea,
        Kind::DualParaboloid,
    ];

    /// The kind with this [`Parametrization::name`].
    pub fn from_name(name: &str) -> Option<Kind> {
        Kind::ALL.iter().copied().find(|k| k.name() == name)
    }

    /// The implementation.
    #[inline]
    pub fn get(self) -> &'static dyn Parametrization {
        match self {
            Kind::SphereGl => &SphereGl,
            Kind::LatLongMitsuba => &LatLongMitsuba,
            Kind::CubeGl => &CubeGl,
            Kind::Octahedral => &Octahedral,
            Kind::OctahedralEqualArea => &OctahedralEqualArea,
            Kind::DualParaboloid => &DualParaboloid,
        }
    }

    /// The nominal size `n` of faces of `dims`, if they fit this kind.
    pub fn size_of(self, dims: (usize, usize)) -> Option<usize> {
        let n = dims.1;
        (n > 0 && self.face_dims(n) == dims).then_some(n)
    }
}

macro_rules! forward {
    ($($f:ident($($a:ident: $t:ty),*) -> $r:ty;)*) => {
        impl Parametrization for Kind {
            $(#[inline] fn $f(&self, $($a: $t),*) -> $r {
                match self {
                    Kind::SphereGl => SphereGl.$f($($a),*),
                    Kind::LatLongMitsuba => LatLongMitsuba.$f($($a),*),
                    Kind::CubeGl => CubeGl.$f($($a),*),
                    Kind::Octahedral => Octahedral.$f($($a),*),
                    Kind::OctahedralEqualArea => OctahedralEqualArea.$f($($a),*),
                    Kind::DualParaboloid => DualParaboloid.$f($($a),*),
                }
            })*
        }
    };
}

forward! {
    name() -> &'static str;
    faces() -> usize;
    face_dims(n: usize) -> (usize, usize);
    dir_to_pixel(d: DVec3, dims: (usize, usize)) -> Option<(usize, DVec2)>;
    dir_to_pixel_batch(d: &Dirs, dims: (usize, usize), out: &mut Pixels) -> ();
    pixel_to_dir(face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3>;
    pixel_to_dir_batch(
        face: usize,
        px: &[f64],
        py: &[f64],
        dims: (usize, usize),
        out: &mut Dirs,
        ok: &mut Vec<bool>
    ) -> ();
    pixel_to_dir_nearest(face: usize, p: DVec2, dims: (usize, usize)) -> Option<DVec3>;
    wrap() -> (Wrap, Wrap);
}

/// Finite-difference step in pixels for Jacobians: small against a texel, large against f64
/// rounding of pixel coordinates up to 16k.
const H: f64 = 1e-4;

/// The Jacobian columns `∂d/∂x`, `∂d/∂y` (radians per pixel) at `p`, by central differences;
/// `None` if any of the four points shows no direction.
pub fn jacobian(
    param: &dyn Parametrization,
    face: usize,
    p: DVec2,
    dims: (usize, usize),
) -> Option<(DVec3, DVec3)> {
    let f = |q: DVec2| param.pixel_to_dir(face, q, dims);
    let dx = (f(p + DVec2::new(H, 0.0))? - f(p - DVec2::new(H, 0.0))?) / (2.0 * H);
    let dy = (f(p + DVec2::new(0.0, H))? - f(p - DVec2::new(0.0, H))?) / (2.0 * H);
    Some((dx, dy))
}

/// The solid angle (sr) of texel (i, j) of `face`: `|∂d/∂x × ∂d/∂y|` integrated over the
/// texel by the midpoint rule on `k`×`k` points; points that show no direction count 0.
///
/// Where a map has a kink along a texel diagonal (the octahedral map's folds run along
/// texel diagonals), the `k` points on the diagonal get the averaged (secant) Jacobian, and
/// the texel's value is off by up to ~3%/k. See also [`texel_polygon_solid_angle`], which
/// has no such error but needs the whole texel in the domain.
pub fn texel_solid_angle(
    param: &dyn Parametrization,
    face: usize,
    i: usize,
    j: usize,
    dims: (usize, usize),
    k: usize,
) -> f64 {
    let mut sum = 0.0;
    for b in 0..k {
        for a in 0..k {
            let p = DVec2::new(
                i as f64 - 0.5 + (a as f64 + 0.5) / k as f64,
                j as f64 - 0.5 + (b as f64 + 0.5) / k as f64,
            );
            if let Some((dx, dy)) = jacobian(param, face, p, dims) {
                sum += dx.cross(dy).length();
            }
        }
    }
    sum / (k * k) as f64
}

/// The solid angle (sr) of texel (i, j) of `face` from the spherical polygon through the
/// directions at `m` points per texel edge (corners included), summed as a fan of triangles
/// from the texel centre by Van Oosterom & Strackee's formula (IEEE Trans. Biomed. Eng.
/// 30(2), 1983): `tan(Ω/2) = a·(b×c) / (1 + a·b + b·c + c·a)`. `None` if any of those points
/// shows no direction (a texel the domain boundary cuts).
///
/// No derivatives: kinks inside the texel (fold lines) cost nothing, and kinks that cross its
/// edges do so at corners or edge midpoints, which are vertices. The error is the edges'
/// images bulging off their chords, a series in `1/m²`; for even `m` the polygon on every
/// other point is computed too and the two combined by Richardson extrapolation,
/// `(4Ω_m - Ω_{m/2})/3`, which cancels the leading term (no extra evaluations). Assumes the
/// texel's image is star-shaped from its centre's direction (true for every texel of the maps
/// here).
pub fn texel_polygon_solid_angle(
    param: &dyn Parametrization,
    face: usize,
    i: usize,
    j: usize,
    dims: (usize, usize),
    m: usize,
) -> Option<f64> {
    let c = DVec2::new(i as f64, j as f64);
    let a = param.pixel_to_dir(face, c, dims)?;
    let corner = [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)].map(DVec2::from);
    let m = m.max(1);
    let mut ring = Vec::with_capacity(4 * m);
    for e in 0..4 {
        for s in 0..m {
            let q = corner[e].lerp(corner[(e + 1) % 4], s as f64 / m as f64);
            ring.push(param.pixel_to_dir(face, c + q, dims)?);
        }
    }
    // The fan over every `step`-th ring point. Σ atan2(num, den) is taken as the argument of
    // Π (den + i·num), one atan2 per fan: the total, half the texel's solid angle, is far
    // below π for any texel smaller than a hemisphere. Each factor is divided by
    // |den| + |num|, so the product's modulus stays within [2^(-n/2), 1]: no underflow.
    let fan = |step: usize| {
        let n = ring.len() / step;
        let (mut re, mut im) = (1.0_f64, 0.0_f64);
        for k in 0..n {
            let (b, d) = (ring[k * step], ring[((k + 1) % n) * step]);
            // a·(b×d) = a·((b-a)×(d-a)): the differences keep the digits of tiny triangles.
            let num = a.dot((b - a).cross(d - a));
            let den = 1.0 + a.dot(b) + b.dot(d) + d.dot(a);
            let s = den.abs() + num.abs();
            if s > 0.0 {
                let (x, y) = (den / s, num / s);
                (re, im) = (re * x - im * y, re * y + im * x);
            }
        }
        (2.0 * im.atan2(re)).abs()
    };
    Some(if m.is_multiple_of(2) {
        (4.0 * fan(1) - fan(2)) / 3.0
    } else {
        fan(1)
    })
}

/// The local anisotropy at `p`: the ratio of the largest to the smallest stretch of a texel
/// (singular values of the Jacobian); 1 is a square texel, ∞ a degenerate one. `None` where
/// the face shows no direction.
pub fn anisotropy(
    param: &dyn Parametrization,
    face: usize,
    p: DVec2,
    dims: (usize, usize),
) -> Option<f64> {
    let (dx, dy) = jacobian(param, face, p, dims)?;
    let (a, b, c) = (dx.dot(dx), dx.dot(dy), dy.dot(dy));
    let mean = 0.5 * (a + c);
    let disc = (0.25 * (a - c) * (a - c) + b * b).sqrt();
    let (l1, l2) = (mean + disc, (mean - disc).max(0.0));
    Some(if l2 > 0.0 {
        (l1 / l2).sqrt()
    } else {
        f64::INFINITY
    })
}

/// The angle (rad) between the direction at `p` and the direction after a round trip through
/// [`Parametrization::dir_to_pixel`] and back; `None` where `p` shows no direction.
pub fn round_trip_error(
    param: &dyn Parametrization,
    face: usize,
    p: DVec2,
    dims: (usize, usize),
) -> Option<f64> {
    let d = param.pixel_to_dir(face, p, dims)?;
    let (f2, p2) = param.dir_to_pixel(d, dims)?;
    let d2 = param.pixel_to_dir(f2, p2, dims)?;
    Some(angle_between(d.to_array(), d2.to_array()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every kind implemented so far; each new kind is added here so the shared tests cover it.
    pub(crate) fn all() -> Vec<Box<dyn Parametrization>> {
        Kind::ALL
            .iter()
            .map(|&k| Box::new(k) as Box<dyn Parametrization>)
            .collect()
    }

    #[test]
    fn names_round_trip() {
        for &k in Kind::ALL {
            assert_eq!(Kind::from_name(k.name()), Some(k));
            assert_eq!(k.size_of(k.face_dims(17)), Some(17));
        }
        assert_eq!(Kind::from_name("nope"), None);
    }

    #[test]
    fn total_solid_angle_is_four_pi() {
        for p in all() {
            let dims = p.face_dims(32);
            let mut total = 0.0;
            for f in 0..p.faces() {
                for j in 0..dims.1 {
                    for i in 0..dims.0 {
                        total += texel_solid_angle(p.as_ref(), f, i, j, dims, 8);
                    }
                }
            }
            // 1e-2 relative: the midpoint rule on 8×8 points per texel of a 32-texel map
            // misses part of the rim texels' area (the sphere map's disk edge).
            let rel = (total - 4.0 * std::f64::consts::PI).abs() / (4.0 * std::f64::consts::PI);
            assert!(rel < 1e-2, "{}: total {total}", p.name());
        }
    }

    #[test]
    fn round_trip_at_texel_centres() {
        for p in all() {
            let dims = p.face_dims(64);
            for f in 0..p.faces() {
                for j in 0..dims.1 {
                    for i in 0..dims.0 {
                        let q = DVec2::new(i as f64, j as f64);
                        if let Some(e) = round_trip_error(p.as_ref(), f, q, dims) {
                            // 1e-9 rad: f64 trig and square roots, far from any singularity
                            // at texel centres.
                            assert!(e < 1e-9, "{} face {f} texel ({i},{j}): {e:e}", p.name());
                        }
                    }
                }
            }
        }
    }
    // ---- helpers shared by the kinds' own tests ----

    /// The round-trip tolerance (rad) for the shared tests: f64 level (1e-12), except the
    /// lat-long map, whose `atan2` is `crate::math::fastmath::atan2` (within 2e-11 rad of the
    /// standard one, so 1e-10 for its two angles together).
    pub(crate) fn round_trip_tol(name: &str) -> f64 {
        if name == "latlong_mitsuba" {
            1e-10
        } else {
            1e-12
        }
    }

    /// A deterministic, nearly uniform spread of `n` unit directions (a Fibonacci lattice).
    pub(crate) fn fibonacci(n: usize) -> Vec<DVec3> {
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let phi = i as f64 * 2.399_963_229_728_653; // the golden angle
                let r = (1.0 - z * z).sqrt();
                DVec3::new(r * phi.cos(), r * phi.sin(), z)
            })
            .collect()
    }

    /// Directions on the octahedral maps' folds: the equator (the inner diamond), the
    /// meridians x = 0 and y = 0 in both hemispheres (midlines and outer edges), the octant
    /// midpoints and the six axes — with exact zeros of both signs.
    pub(crate) fn octahedral_seam_dirs() -> Vec<DVec3> {
        let mut out = vec![
            DVec3::X,
            -DVec3::X,
            DVec3::Y,
            -DVec3::Y,
            DVec3::Z,
            -DVec3::Z,
        ];
        for k in 0..=64 {
            let (s, c) = (std::f64::consts::PI * k as f64 / 64.0).sin_cos();
            for z0 in [0.0, -0.0] {
                out.push(DVec3::new(c, s, z0));
                out.push(DVec3::new(c, -s, z0));
            }
            for x0 in [0.0, -0.0] {
                out.push(DVec3::new(x0, c, s));
                out.push(DVec3::new(x0, c, -s));
                out.push(DVec3::new(c, x0, s));
                out.push(DVec3::new(c, x0, -s));
            }
        }
        for sx in [1.0, -1.0] {
            for sy in [1.0, -1.0] {
                for sz in [1.0, -1.0] {
                    out.push(DVec3::new(sx, sy, sz).normalize());
                }
            }
        }
        out
    }

    /// Asserts that unit directions `a` and `b` are within `tol` rad, printing both.
    pub(crate) fn assert_dir_close(a: DVec3, b: DVec3, tol: f64, what: &str) {
        let e = angle_between(a.to_array(), b.to_array());
        assert!(e <= tol, "{what}: {a} vs {b}: {e:e} rad > {tol:e}");
    }

    /// The worst angle (rad) between each direction and the direction shown where
    /// `dir_to_pixel` puts it. Panics if a direction has no pixel or its pixel shows none:
    /// every direction must round-trip.
    pub(crate) fn max_round_trip(
        param: &dyn Parametrization,
        dirs: &[DVec3],
        dims: (usize, usize),
    ) -> f64 {
        let mut worst = 0.0_f64;
        for &d in dirs {
            let (f, p) = param
                .dir_to_pixel(d, dims)
                .unwrap_or_else(|| panic!("{}: {d} has no pixel", param.name()));
            let back = param
                .pixel_to_dir(f, p, dims)
                .unwrap_or_else(|| panic!("{}: {d} -> face {f} {p} shows nothing", param.name()));
            worst = worst.max(angle_between(d.normalize().to_array(), back.to_array()));
        }
        worst
    }

    /// Two directions a hair either side of a seam, where they land, and how far apart the
    /// directions shown at those two points are.
    #[derive(Debug)]
    pub(crate) struct Straddle {
        pub fa: usize,
        pub pa: DVec2,
        pub fb: usize,
        pub pb: DVec2,
        /// The angle (rad) between the directions shown at `pa` and `pb`: `2·atan(ε)` when
        /// both points show what they should.
        pub gap: f64,
    }

    /// Maps `normalize(d + ε t)` and `normalize(d - ε t)` to pixels (`t` ⟂ `d`, unit).
    pub(crate) fn straddle(
        param: &dyn Parametrization,
        d: DVec3,
        t: DVec3,
        eps: f64,
        dims: (usize, usize),
    ) -> Straddle {
        let side = |s: f64| {
            let q = (d + s * eps * t).normalize();
            let (f, p) = param.dir_to_pixel(q, dims).expect("a direction");
            let shown = param.pixel_to_dir(f, p, dims).expect("its pixel shows it");
            (f, p, shown)
        };
        let (fa, pa, da) = side(1.0);
        let (fb, pb, db) = side(-1.0);
        Straddle {
            fa,
            pa,
            fb,
            pb,
            gap: angle_between(da.to_array(), db.to_array()),
        }
    }

    // ---- shared tests over every kind ----

    #[test]
    fn every_texel_centre_that_shows_a_direction_round_trips() {
        // Stricter than `round_trip_at_texel_centres`: the direction's pixel must show a
        // direction again (no rim or edge rounding may lose it), at several sizes.
        for p in all() {
            for n in [7, 16, 33] {
                let dims = p.face_dims(n);
                for f in 0..p.faces() {
                    for j in 0..dims.1 {
                        for i in 0..dims.0 {
                            let q = DVec2::new(i as f64, j as f64);
                            let Some(d) = p.pixel_to_dir(f, q, dims) else {
                                continue;
                            };
                            let e = max_round_trip(p.as_ref(), &[d], dims);
                            // f64 level (see `round_trip_tol`); texel centres keep ≥ 1/N² of
                            // ρ² from the sphere map's singular rim.
                            assert!(
                                e < round_trip_tol(p.name()),
                                "{} n={n} face {f} ({i},{j}): {e:e}",
                                p.name()
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn round_trip_from_a_fibonacci_lattice() {
        let dirs = fibonacci(50_000);
        for p in all() {
            let worst = max_round_trip(p.as_ref(), &dirs, p.face_dims(256));
            // f64 level (see `round_trip_tol`); the sphere map's inverse loses a few digits
            // next to the -Z rim (~1/√50000 rad from -Z here), still far inside 1e-12.
            assert!(worst < round_trip_tol(p.name()), "{}: {worst:e}", p.name());
        }
    }

    #[test]
    fn nearest_agrees_with_pixel_to_dir_where_both_show() {
        for p in all() {
            let dims = p.face_dims(16);
            for f in 0..p.faces() {
                for j in -4..(dims.1 as i32 + 4) {
                    for i in -4..(dims.0 as i32 + 4) {
                        let q = DVec2::new(f64::from(i) * 0.5, f64::from(j) * 0.5);
                        let near = p.pixel_to_dir_nearest(f, q, dims);
                        assert!(near.is_some(), "{} face {f} {q}", p.name());
                        if let Some(d) = p.pixel_to_dir(f, q, dims) {
                            assert_eq!(Some(d), near, "{} face {f} {q}", p.name());
                        }
                        // Unit length everywhere: 1e-15, a few roundings.
                        assert!((near.unwrap().length() - 1.0).abs() < 1e-15);
                    }
                }
            }
        }
    }
}
