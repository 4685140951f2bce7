//! Per-texel diagnostics of a parametrization: texel solid angle, anisotropy and round-trip
//! error as face images, plus the summary figures the parametrization table reports.
//!
//! "Wholly in the domain": a texel whose **four corners** all show a direction
//! ([`Parametrization::pixel_to_dir`] is `Some`). Every domain here is convex in pixel
//! space — the whole face square (cube, octahedral maps), a disk (sphere map, paraboloid
//! faces) or a band of rows (lat-long, `0 ≤ y ≤ H-1`) — so the corners decide: rim texels
//! that the disk edge cuts and the lat-long pole rows 0 and H-1 (half past the pole) are out.
//! The solid-angle ratio and the maximum anisotropy are taken over those texels; the total
//! solid angle over all texels.

use super::{anisotropy, texel_polygon_solid_angle, texel_solid_angle, Kind, Parametrization};
use crate::image::Image;
use crate::math::direction::angle_between;
use glam::DVec2;
use rayon::prelude::*;
use std::f64::consts::PI;

/// Points per texel edge of the spherical polygon that gives a texel's solid angle
/// ([`texel_polygon_solid_angle`]'s `m`, Richardson-extrapolated with the 16-point polygon).
/// Measured against closed forms: ≤ 2e-6 relative on every texel of every kind at N ≤ 256,
/// except the sphere map's outermost rim texels (slivers of anisotropy ∝ N), 6e-7 at N = 64
/// and 9e-6 at N = 256; the error falls as m⁻⁴.
pub const DIAGNOSTICS_EDGE_POINTS: usize = 32;

/// Midpoint-rule points per texel side ([`texel_solid_angle`]'s `k`) for the texels the
/// domain boundary cuts, where the polygon is not available.
pub const DIAGNOSTICS_SUBSAMPLES: usize = 8;

/// Summary figures of one [`Diagnostics`] run. Extremes over an empty set are 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DiagnosticsSummary {
    /// Smallest and largest texel solid angle (sr) over texels wholly in the domain.
    pub min_solid_angle: f64,
    pub max_solid_angle: f64,
    /// `max_solid_angle / min_solid_angle` (1 for an equal-area map).
    pub solid_angle_ratio: f64,
    /// Largest anisotropy at the centre of a texel wholly in the domain.
    pub max_anisotropy: f64,
    /// Largest round-trip error (rad) at a texel centre that shows a direction.
    pub max_round_trip: f64,
    /// Sum of every texel's solid angle (≈ 4π).
    pub total_solid_angle: f64,
    /// How many texels are wholly in the domain, and how many centres show a direction.
    pub wholly_in_texels: usize,
    pub showing_texels: usize,
}

/// Per-texel diagnostics of `kind` at size `n`. Images are one-channel, row 0 at the top,
/// one per face, each [`Parametrization::face_dims`]`(n)`; every value is finite (no NaN,
/// no Inf) and texels that show no direction hold 0.
#[derive(Clone, Debug)]
pub struct Diagnostics {
    pub kind: Kind,
    pub n: usize,
    pub dims: (usize, usize),
    /// Texel solid angle (sr): the spherical polygon of [`DIAGNOSTICS_EDGE_POINTS`] points per
    /// edge for texels wholly in the domain; for the texels its boundary cuts, the midpoint
    /// rule on [`DIAGNOSTICS_SUBSAMPLES`]² points (points that show no direction count 0, so
    /// such texels hold their in-domain part).
    pub solid_angle: Vec<Image>,
    /// Anisotropy at the texel centre ([`anisotropy`]); 0 where the centre, or a point of the
    /// Jacobian's stencil 1e-4 px away, shows no direction; a degenerate Jacobian (∞) is
    /// stored as `f32::MAX`. On an octahedral fold line the stencil straddles the kink and the
    /// value is that of the averaged (secant) Jacobian.
    pub anisotropy: Vec<Image>,
    /// Angle (rad) between the direction at the texel centre and the direction shown where
    /// [`Parametrization::dir_to_pixel`] puts it (read with
    /// [`Parametrization::pixel_to_dir_nearest`], so a point rounded just off the domain
    /// still counts); 0 where the centre shows no direction.
    pub round_trip: Vec<Image>,
    /// Per face, row-major: the texel centre shows a direction.
    pub shows: Vec<Vec<bool>>,
    /// Per face, row-major: the texel is wholly in the domain (its four corners show one).
    pub wholly_in: Vec<Vec<bool>>,
    pub summary: DiagnosticsSummary,
}

/// One texel's figures.
#[derive(Clone, Copy, Default)]
struct Texel {
    solid_angle: f64,
    anisotropy: f64,
    round_trip: f64,
    shows: bool,
    wholly_in: bool,
}

fn texel(
    param: &dyn Parametrization,
    face: usize,
    i: usize,
    j: usize,
    dims: (usize, usize),
) -> Texel {
    let c = DVec2::new(i as f64, j as f64);
    let solid_angle = texel_polygon_solid_angle(param, face, i, j, dims, DIAGNOSTICS_EDGE_POINTS)
        .unwrap_or_else(|| texel_solid_angle(param, face, i, j, dims, DIAGNOSTICS_SUBSAMPLES));
    let wholly_in = [(-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5)]
        .iter()
        .all(|&(dx, dy)| {
            param
                .pixel_to_dir(face, c + DVec2::new(dx, dy), dims)
                .is_some()
        });
    let Some(d) = param.pixel_to_dir(face, c, dims) else {
        return Texel {
            solid_angle,
            wholly_in,
            ..Texel::default()
        };
    };
    let anisotropy = anisotropy(param, face, c, dims).unwrap_or(0.0);
    let round_trip = param
        .dir_to_pixel(d, dims)
        .and_then(|(f2, p2)| param.pixel_to_dir_nearest(f2, p2, dims))
        .map_or(PI, |d2| angle_between(d.to_array(), d2.to_array()));
    Texel {
        solid_angle,
        anisotropy,
        round_trip,
        shows: true,
        wholly_in,
    }
}

/// f32 for an image: finite values as they are, ∞ as `f32::MAX`, NaN (never expected) as 0.
fn to_f32(v: f64) -> f32 {
    if v.is_nan() {
        0.0
    } else {
        (v as f32).clamp(f32::MIN, f32::MAX)
    }
}

/// Texel solid angle, anisotropy and round-trip error of every texel of `kind` at size `n`,
/// computed in parallel over rows (rayon), with their summary (see [`DiagnosticsSummary`]
/// and the module's note on "wholly in the domain").
///
/// # Panics
/// If `n` is 0.
pub fn diagnostics(kind: Kind, n: usize) -> Diagnostics {
    assert!(n > 0, "diagnostics: size 0");
    let dims = kind.face_dims(n);
    let (w, h) = dims;
    let faces = kind.faces();
    let rows: Vec<Vec<Texel>> = (0..faces * h)
        .into_par_iter()
        .map(|fj| {
            let (face, j) = (fj / h, fj % h);
            (0..w).map(|i| texel(&kind, face, i, j, dims)).collect()
        })
        .collect();

    let image = |f: &dyn Fn(&Texel) -> f64, face: usize| Image {
        width: w,
        height: h,
        channels: 1,
        data: rows[face * h..(face + 1) * h]
            .iter()
            .flatten()
            .map(|t| to_f32(f(t)))
            .collect(),
    };
    let mask = |f: &dyn Fn(&Texel) -> bool, face: usize| -> Vec<bool> {
        rows[face * h..(face + 1) * h]
            .iter()
            .flatten()
            .map(f)
            .collect()
    };

    let all = || rows.iter().flatten();
    let inside = || all().filter(|t| t.wholly_in);
    let (mut lo, mut hi) = (f64::INFINITY, 0.0_f64);
    for t in inside() {
        lo = lo.min(t.solid_angle);
        hi = hi.max(t.solid_angle);
    }
    let wholly_in_texels = inside().count();
    if wholly_in_texels == 0 {
        lo = 0.0;
    }
    let summary = DiagnosticsSummary {
        min_solid_angle: lo,
        max_solid_angle: hi,
        solid_angle_ratio: if lo > 0.0 { hi / lo } else { 0.0 },
        max_anisotropy: inside().map(|t| t.anisotropy).fold(0.0, f64::max),
        max_round_trip: all().map(|t| t.round_trip).fold(0.0, f64::max),
        total_solid_angle: all().map(|t| t.solid_angle).sum(),
        wholly_in_texels,
        showing_texels: all().filter(|t| t.shows).count(),
    };
    Diagnostics {
        kind,
        n,
        dims,
        solid_angle: (0..faces).map(|f| image(&|t| t.solid_angle, f)).collect(),
        anisotropy: (0..faces).map(|f| image(&|t| t.anisotropy, f)).collect(),
        round_trip: (0..faces).map(|f| image(&|t| t.round_trip, f)).collect(),
        shows: (0..faces).map(|f| mask(&|t| t.shows, f)).collect(),
        wholly_in: (0..faces).map(|f| mask(&|t| t.wholly_in, f)).collect(),
        summary,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;
    use std::f64::consts::TAU;

    /// Van Oosterom & Strackee: the solid angle of the geodesic polygon `pts` (unit vectors,
    /// in order), as a fan from `pts[0]`.
    fn geodesic_polygon(pts: &[DVec3]) -> f64 {
        let a = pts[0];
        let mut total = 0.0;
        for k in 1..pts.len() - 1 {
            let (b, c) = (pts[k], pts[k + 1]);
            total += 2.0
                * a.dot(b.cross(c))
                    .atan2(1.0 + a.dot(b) + b.dot(c) + c.dot(a));
        }
        total.abs()
    }

    /// The solid angle of texel (i, j) of `face` from each map's own geometry (closed forms
    /// where they exist), not from its code: the independent reference for the measured
    /// texel solid angles.
    fn reference_solid_angle(kind: Kind, i: usize, j: usize, dims: (usize, usize)) -> f64 {
        let (w, h) = (dims.0 as f64, dims.1 as f64);
        // Square maps: texel (i, j) spans a ∈ [2i/N - 1, 2(i+1)/N - 1], likewise b (here
        // counted downwards; every map below is symmetric under b → -b).
        let lo = DVec2::new(2.0 * i as f64 / w - 1.0, 2.0 * j as f64 / h - 1.0);
        let hi = DVec2::new(
            2.0 * (i + 1) as f64 / w - 1.0,
            2.0 * (j + 1) as f64 / h - 1.0,
        );
        match kind {
            // Lambert azimuthal (equal-area): 4π over the unit disk's area π.
            Kind::SphereGl => 4.0 * (hi - lo).element_product(),
            // Equal-area: 4π over the square's area 4.
            Kind::OctahedralEqualArea => PI * (hi - lo).element_product(),
            // Gnomonic: the rectangle [x0,x1]×[y0,y1] on the plane at distance 1 subtends
            // Σ ±atan(xy / sqrt(1 + x² + y²)) over its corners.
            Kind::CubeGl => {
                let f = |x: f64, y: f64| (x * y / (1.0 + x * x + y * y).sqrt()).atan();
                f(hi.x, hi.y) - f(lo.x, hi.y) - f(hi.x, lo.y) + f(lo.x, lo.y)
            }
            // Rows are bands of θ = π y/(H-1), columns 2π/W of φ: (2π/W)(cos θ0 - cos θ1).
            Kind::LatLongMitsuba => {
                let t = |y: f64| (PI * y / (h - 1.0)).clamp(0.0, PI);
                (TAU / w) * (t(j as f64 - 0.5).cos() - t(j as f64 + 0.5).cos())
            }
            // Straight lines in (a, b) are straight on the octahedron |x|+|y|+|z| = 1 (the
            // fold is a reflection), so a texel's image is the geodesic polygon through its
            // corners and edge midpoints (where the kinks x = 0, y = 0 cross for odd N).
            Kind::Octahedral => {
                let oct = |a: f64, b: f64| {
                    let z = 1.0 - a.abs() - b.abs();
                    let (x, y) = if z < 0.0 {
                        ((1.0 - b.abs()).copysign(a), (1.0 - a.abs()).copysign(b))
                    } else {
                        (a, b)
                    };
                    DVec3::new(x, y, z).normalize()
                };
                let m = (lo + hi) / 2.0;
                let ring = [
                    (lo.x, lo.y),
                    (m.x, lo.y),
                    (hi.x, lo.y),
                    (hi.x, m.y),
                    (hi.x, hi.y),
                    (m.x, hi.y),
                    (lo.x, hi.y),
                    (lo.x, m.y),
                ];
                let mut pts = vec![oct(m.x, m.y)];
                pts.extend(ring.iter().map(|&(a, b)| oct(a, b)));
                pts.push(pts[1]);
                // A fan from the centre over the closed ring.
                (0..8)
                    .map(|k| geodesic_polygon(&[pts[0], pts[k + 1], pts[k + 2]]))
                    .sum()
            }
            // Stereographic: dω = 4 ds dt / (1 + ρ²)², smooth and slowly varying on a texel:
            // 4×4-point Gauss–Legendre (exact for degree 7 per axis; ~1e-12 here).
            Kind::DualParaboloid => {
                const X: [f64; 4] = [
                    -0.861_136_311_594_052_6,
                    -0.339_981_043_584_856_3,
                    0.339_981_043_584_856_3,
                    0.861_136_311_594_052_6,
                ];
                const W: [f64; 4] = [
                    0.347_854_845_137_453_9,
                    0.652_145_154_862_546_1,
                    0.652_145_154_862_546_1,
                    0.347_854_845_137_453_9,
                ];
                let (m, half) = ((lo + hi) / 2.0, (hi - lo) / 2.0);
                let mut sum = 0.0;
                for (xb, wb) in X.iter().zip(W) {
                    for (xa, wa) in X.iter().zip(W) {
                        let st = m + half * DVec2::new(*xa, *xb);
                        sum += wa * wb * 4.0 / (1.0 + st.length_squared()).powi(2);
                    }
                }
                sum * half.element_product()
            }
        }
    }

    /// The domain, from the geometry: is continuous pixel point `p` shown by the map?
    fn in_domain(kind: Kind, p: DVec2, dims: (usize, usize)) -> bool {
        let (w, h) = (dims.0 as f64, dims.1 as f64);
        let ab = DVec2::new(2.0 * (p.x + 0.5) / w - 1.0, 2.0 * (p.y + 0.5) / h - 1.0);
        match kind {
            Kind::SphereGl | Kind::DualParaboloid => ab.length_squared() <= 1.0,
            Kind::LatLongMitsuba => (0.0..=h - 1.0).contains(&p.y),
            Kind::CubeGl | Kind::Octahedral | Kind::OctahedralEqualArea => true,
        }
    }

    /// max/min over texels wholly in the domain (four corners in it) of the texel integral of
    /// [`reference_solid_angle`]: the reference ratio.
    fn reference_ratio(kind: Kind, n: usize) -> f64 {
        let dims = kind.face_dims(n);
        // Every face of a kind has the same texel solid angles (cube, paraboloid by symmetry).
        let (mut lo, mut hi) = (f64::INFINITY, 0.0_f64);
        for j in 0..dims.1 {
            for i in 0..dims.0 {
                let c = DVec2::new(i as f64, j as f64);
                let corners = [(-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5)];
                if !corners
                    .iter()
                    .all(|&(x, y)| in_domain(kind, c + DVec2::new(x, y), dims))
                {
                    continue;
                }
                let sa = reference_solid_angle(kind, i, j, dims);
                lo = lo.min(sa);
                hi = hi.max(sa);
            }
        }
        hi / lo
    }

    /// Where each ratio goes as the size grows (metrics.md's table).
    fn limit(kind: Kind) -> &'static str {
        match kind {
            Kind::SphereGl | Kind::OctahedralEqualArea => "1",
            Kind::CubeGl | Kind::Octahedral => "3√3 = 5.196",
            Kind::DualParaboloid => "4",
            Kind::LatLongMitsuba => "(H-1)/π, unbounded",
        }
    }

    #[test]
    fn solid_angle_ratio() {
        println!();
        println!(
            "| kind | N | max/min texel solid angle | reference | limit | max anisotropy | \
             max round trip (rad) | total/4π |"
        );
        println!("|---|---|---|---|---|---|---|---|");
        for &kind in Kind::ALL {
            let mut last_ratio = 0.0;
            let mut last_aniso = 0.0;
            for n in [16, 64, 256] {
                let s = diagnostics(kind, n).summary;
                let reference = reference_ratio(kind, n);
                println!(
                    "| {} | {n} | {:.5} | {reference:.5} | {} | {:.4} | {:.1e} | {:.5} |",
                    kind.name(),
                    s.solid_angle_ratio,
                    limit(kind),
                    s.max_anisotropy,
                    s.max_round_trip,
                    s.total_solid_angle / (4.0 * PI)
                );
                // 2e-5 relative: twice `texel_solid_angles_match_the_geometry`'s per-texel
                // bound (a ratio of two such texels).
                let rel = (s.solid_angle_ratio / reference - 1.0).abs();
                assert!(
                    rel < 2e-5,
                    "{} n={n}: {} vs {reference}",
                    kind.name(),
                    s.solid_angle_ratio
                );
                // f64 round trips at texel centres (the lat-long's fast atan2: 1e-10).
                let tol = crate::envmap::param::tests::round_trip_tol(kind.name());
                assert!(s.max_round_trip < tol, "{} n={n}", kind.name());
                // Every kind's ratio and anisotropy grow (or stay) with N towards the limit.
                assert!(s.solid_angle_ratio >= last_ratio * (1.0 - 1e-6));
                assert!(s.max_anisotropy >= last_aniso * (1.0 - 1e-6));
                last_ratio = s.solid_angle_ratio;
                last_aniso = s.max_anisotropy;
                let (r, a) = (s.solid_angle_ratio, s.max_anisotropy);
                let rr3 = 3.0 * 3f64.sqrt();
                match kind {
                    // 1e-4: equal area up to the quadrature's rounding and stencil error.
                    Kind::SphereGl | Kind::OctahedralEqualArea => assert!((r - 1.0).abs() < 1e-4),
                    // Below the limit and, at 256, within 2% of it (the extreme texels'
                    // centres sit half a texel inside the extreme points).
                    Kind::CubeGl | Kind::Octahedral => {
                        assert!(r < rr3 && (n < 256 || r > 0.98 * rr3), "{r}");
                    }
                    Kind::DualParaboloid => assert!(r < 4.0 && (n < 256 || r > 0.98 * 4.0), "{r}"),
                    // Row 1 against the equator: sin(π/(H-1))-ish, i.e. ≈ (H-1)/π; 2%.
                    Kind::LatLongMitsuba => {
                        let expect = (n as f64 - 1.0) / PI;
                        assert!((r / expect - 1.0).abs() < 0.02, "{r} vs {expect}");
                    }
                }
                match kind {
                    // Unbounded: 1/(1 - r²) at the sphere map's outermost wholly-in texel
                    // centre, ≈ 1/sin θ at the lat-long's row 1 (≈ (H-1)/π): both grow ∝ N.
                    Kind::SphereGl | Kind::LatLongMitsuba => assert!(a > 0.25 * n as f64),
                    // Bounded: √3 (cube corners), φ² = (3+√5)/2 (octahedron at ±X, ±Y),
                    // ≈ 2.998 (Clarberg at ±X, ±Y), 1 (stereographic is conformal). 1e-6:
                    // the finite-difference Jacobian's error.
                    Kind::CubeGl => assert!(a <= 3f64.sqrt() + 1e-6),
                    Kind::Octahedral => assert!(a <= f64::midpoint(3.0, 5f64.sqrt()) + 1e-6),
                    Kind::OctahedralEqualArea => assert!(a <= 3.0),
                    Kind::DualParaboloid => assert!((a - 1.0).abs() < 1e-6),
                }
            }
        }
    }

    #[test]
    fn texel_solid_angles_match_the_geometry() {
        // Every wholly-in texel, fold and seam texels included, against the geometry.
        for &kind in Kind::ALL {
            for n in [16, 17, 64] {
                let d = diagnostics(kind, n);
                let mut worst = 0.0_f64;
                for face in 0..kind.faces() {
                    for t in (0..d.dims.0 * d.dims.1).filter(|&t| d.wholly_in[face][t]) {
                        let exact = reference_solid_angle(kind, t % d.dims.0, t / d.dims.0, d.dims);
                        let got = f64::from(d.solid_angle[face].data[t]);
                        worst = worst.max((got / exact - 1.0).abs());
                    }
                }
                // 1e-5 relative: the Richardson-extrapolated 32-point polygon is good to ~2e-6
                // here (worst: Clarberg's pole texel at odd N; the sphere map's rim), the
                // paraboloid's Gauss–Legendre reference to ~1e-12; f32 storage adds 6e-8.
                assert!(
                    worst < 1e-5,
                    "{} n={n}: worst relative {worst:e}",
                    kind.name()
                );
            }
        }
    }

    #[test]
    fn midpoint_helper_agrees_with_polygons_off_the_folds() {
        for &kind in Kind::ALL {
            let dims = kind.face_dims(16);
            let (mut worst, mut worst_fold) = (0.0_f64, 0.0_f64);
            for face in 0..kind.faces() {
                for j in 0..dims.1 {
                    for i in 0..dims.0 {
                        let Some(poly) = texel_polygon_solid_angle(&kind, face, i, j, dims, 32)
                        else {
                            continue;
                        };
                        let mid = texel_solid_angle(&kind, face, i, j, dims, 8);
                        let rel = (mid / poly - 1.0).abs();
                        // The octahedral map's folds run along the diagonals of the texels
                        // with i - j = ±N/2 or i + j = N/2 - 1, 3N/2 - 1.
                        let (i, j) = (i as i64, j as i64);
                        let fold = kind == Kind::Octahedral
                            && ((i - j).abs() == 8 || i + j == 7 || i + j == 23);
                        if fold {
                            worst_fold = worst_fold.max(rel);
                        } else {
                            worst = worst.max(rel);
                        }
                    }
                }
            }
            // 2e-3: the 8×8 midpoint rule on the most curved texels (lat-long row 1).
            assert!(worst < 2e-3, "{}: worst relative {worst:e}", kind.name());
            // 1e-2: on a fold, 8 of the 64 points get the secant Jacobian (documented).
            assert!(
                worst_fold < 1e-2,
                "{}: worst on folds {worst_fold:e}",
                kind.name()
            );
        }
    }

    #[test]
    fn images_are_finite_and_masks_consistent() {
        for &kind in Kind::ALL {
            let d = diagnostics(kind, 12);
            assert_eq!(d.dims, kind.face_dims(12));
            assert_eq!(d.solid_angle.len(), kind.faces());
            for face in 0..kind.faces() {
                for img in [
                    &d.solid_angle[face],
                    &d.anisotropy[face],
                    &d.round_trip[face],
                ] {
                    assert_eq!(
                        (img.width, img.height, img.channels),
                        (d.dims.0, d.dims.1, 1)
                    );
                    assert!(img.data.iter().all(|v| v.is_finite() && *v >= 0.0));
                }
                for t in 0..d.dims.0 * d.dims.1 {
                    // Wholly in implies the centre shows a direction (convex domains).
                    assert!(!d.wholly_in[face][t] || d.shows[face][t]);
                    if !d.shows[face][t] {
                        assert_eq!(d.anisotropy[face].data[t], 0.0);
                        assert_eq!(d.round_trip[face].data[t], 0.0);
                    }
                }
            }
            let s = d.summary;
            for v in [
                s.min_solid_angle,
                s.max_solid_angle,
                s.solid_angle_ratio,
                s.max_anisotropy,
            ] {
                assert!(v.is_finite() && v > 0.0, "{}: {s:?}", kind.name());
            }
            // 1e-2: as `total_solid_angle_is_four_pi`, the rim texels' midpoint points.
            assert!(
                (s.total_solid_angle / (4.0 * PI) - 1.0).abs() < 1e-2,
                "{s:?}"
            );
        }
    }

    #[test]
    fn tiny_sizes_are_nan_free() {
        for &kind in Kind::ALL {
            for n in [1, 2, 3] {
                let d = diagnostics(kind, n);
                let s = d.summary;
                for v in [
                    s.min_solid_angle,
                    s.max_solid_angle,
                    s.solid_angle_ratio,
                    s.max_anisotropy,
                    s.max_round_trip,
                    s.total_solid_angle,
                ] {
                    assert!(!v.is_nan(), "{} n={n}: {s:?}", kind.name());
                }
                for img in d
                    .solid_angle
                    .iter()
                    .chain(&d.anisotropy)
                    .chain(&d.round_trip)
                {
                    assert!(img.data.iter().all(|v| v.is_finite()));
                }
            }
        }
    }
}
