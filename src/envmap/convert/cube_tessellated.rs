//! The seed's GPU route from a cube map to a sphere map (`docs/sphere-mapping.md` §2,
//! route 2), reproduced in software so that its error near the rim can be measured against
//! the exact per-texel inverse ([`crate::envmap::convert::resample`]).
//!
//! # What the GPU route does
//! The cube's faces are drawn, orthographically, onto the sphere map's disk as a triangle
//! mesh. Each vertex is a point `P` on the cube's surface: its **position** is the
//! sphere-map image of the direction `P` ([`sphere_uv`], in sphere-map pixel coordinates,
//! row 0 at the top), its **texture coordinates** are `P`'s pixel coordinates on the cube
//! face being drawn (the GL table of [`crate::envmap::param`]'s `cube_gl`). The rasterizer fills the
//! texels whose sample points fall inside a triangle, interpolating the face coordinates
//! **linearly** in sphere-map space (an orthographic draw has no perspective division), and
//! reads the face bilinearly there. The error of the route is that the map from sphere-map
//! position to face coordinates is not linear: small inside the disk, large at the rim.
//!
//! # The mesh
//! - The five faces other than the back face are regular `grid`×`grid` lattices of quads,
//!   each split into two triangles. Lattice points are built from exact integers, so a point
//!   on an edge shared by two faces is the same `f64` point on both: the mesh is watertight.
//! - The **back face** (the one facing away from the viewer, eye -Z; only the identity view
//!   is supported, so it is the cube's -Z face) becomes the outer ring of the disk, and its
//!   centre, the direction -Z, is the whole rim. As the seed says, it is split into four
//!   triangles (its centre to each edge). Each is cut by `rings` lines parallel to its edge
//!   at `λ = q, q², …, q^rings` of the way from the centre (`q` = `ring_ratio`; geometric,
//!   because the map's radial stretch near the rim grows like `1/ρ` with `ρ` the distance
//!   from the face centre, so equal ratios give bands of equal interpolation error relative to
//!   ρ). Each ring line carries `segments_per_edge` equal segments; the outer edge carries the
//!   side faces' `grid` vertices, and the band between the two is zipped together without
//!   T-junctions. The gap between the innermost ring and the disk edge is closed with
//!   vertices **on the rim** (radius 1) at the innermost ring vertices' azimuths, whose face
//!   coordinates are the back face's centre. `rings = 0` zips the edge straight to the rim
//!   (rim vertices at the grid vertices' azimuths; `segments_per_edge` unused).
//! - The rim is therefore a polygon of `4·segments_per_edge` vertices on the circle: too few
//!   and the disk edge is visibly not round (the seed's warning), the texels between the
//!   chords and the circle are not drawn.
//!
//! # Rasterization
//! Sample points are the `k`×`k` stratified points of each texel (the same points as
//! [`crate::envmap::convert::resample`]'s box filter). Vertex positions are snapped to `1/(512 k)` of a pixel,
//! as a GPU snaps to sub-pixel precision, so the edge functions are exact integers; a point
//! exactly on an edge or a vertex is owned by one triangle only by the top-left rule (for
//! the orientation used here: an edge owns its points when it runs downwards, or
//! horizontally to the left, which is a fixed symbolic perturbation of the sample point).
//! Shared edges are neither skipped nor doubled (tested). Only a mesh too coarse to be a
//! planar embedding in the map (a back face with a handful of segments, whose straight rings
//! cut across the side faces) folds over itself; a sample covered twice then averages both
//! draws, where a GPU would keep the last. A texel's value is the mean over
//! its covered samples; a texel with no covered sample (outside the disk, or between the rim
//! polygon and the circle) holds the back direction's value, as [`crate::envmap::convert::resample`] fills
//! texels outside the disk.
//!
//! **Threading:** triangles are binned by bands of [`BAND_ROWS`] texel rows and the bands
//! are rasterized in parallel with rayon (each band owns its output rows, so no locking).

use crate::envmap::param::sphere_gl::sphere_uv;
use crate::envmap::param::{Kind, Parametrization};
use crate::envmap::{EnvView, Filter};
use crate::error::{invalid, Error, Result};
use crate::image::Image;
use crate::util::limits::{check_image, check_samples};
use glam::{DVec2, DVec3};
use rayon::prelude::*;

/// How finely the cube is tessellated. See the module documentation for the mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tessellation {
    /// Quads per edge of the five grid faces. Default 32: the face coordinates' linear
    /// interpolation is then off by ≤ 6e-3 of a face half-width, and away from the rim the
    /// route agrees with the exact inverse to ~2e-4 RMSE on a smooth unit-range map (tests).
    pub grid: usize,
    /// Rings cut into each quarter of the back face towards its centre. Default 32.
    pub rings: usize,
    /// The ratio `q` of successive rings' distances from the back face's centre, in (0, 1).
    /// Default 0.8: a ring band's linear interpolation of the distance ρ from -Z, which goes
    /// like √(1 - r) in the map, is then off by `(1-q)²/(4(1+q))·ρ ≈ 0.5%` of ρ, and the
    /// innermost of 32 rings sits at `ρ = 0.8³² ≈ 8e-4` of the face's half width (0.05° from
    /// -Z), leaving a band `1 - r ≈ ρ²/8 ≈ 8e-8` of the radius wide to the rim: under a
    /// thousandth of a pixel even on a 16k² map.
    pub ring_ratio: f64,
    /// Segments of each ring line (and so rim vertices) per back-face edge. Default 128: the
    /// widest segment (mid-edge) spans 2/128 rad of azimuth, so the rim polygon's chords dip
    /// at most 3e-5 of the radius below the circle (0.008 px on a 512² map).
    pub segments_per_edge: usize,
}

impl Default for Tessellation {
    fn default() -> Self {
        Self {
            grid: 32,
            rings: 32,
            ring_ratio: 0.8,
            segments_per_edge: 128,
        }
    }
}

/// The most triangles a tessellation may have (a memory guard: ~100 bytes each).
pub const MAX_TRIANGLES: usize = 1 << 22;

/// Texel rows per band of the parallel rasterizer.
pub const BAND_ROWS: usize = 8;

impl Tessellation {
    /// The number of triangles of the mesh.
    pub fn triangles(&self) -> usize {
        let g = self.grid;
        let s = self.segments_per_edge;
        let back = if self.rings == 0 {
            2 * g
        } else {
            (g + s) + 2 * s * (self.rings - 1) + 2 * s
        };
        5 * 2 * g * g + 4 * back
    }

    /// Checks the parameters: `grid` and `segments_per_edge` at least 1, `ring_ratio` in
    /// (0, 1), the innermost ring not underflowing to the centre, the mesh under
    /// [`MAX_TRIANGLES`].
    pub fn check(&self) -> Result<()> {
        if self.grid == 0 || self.segments_per_edge == 0 {
            return Err(invalid!(
                "tessellation: grid and segments_per_edge must be at least 1, got {} and {}",
                self.grid,
                self.segments_per_edge
            ));
        }
        if !(self.ring_ratio > 0.0 && self.ring_ratio < 1.0) {
            return Err(invalid!(
                "tessellation: ring_ratio must be in (0, 1), got {}",
                self.ring_ratio
            ));
        }
        // Rings closer to -Z than 1e-100 of the face would carry no usable azimuth.
        if self.rings > 0 && !(self.ring_ratio.powi(self.rings as i32) > 1e-100) {
            return Err(invalid!(
                "tessellation: ring_ratio^rings = {}^{} underflows towards the back-face centre",
                self.ring_ratio,
                self.rings
            ));
        }
        // Bound the sizes before multiplying them, then the product.
        if self.grid > 4096 || self.segments_per_edge > 1 << 20 || self.rings > 1 << 20 {
            return Err(Error::TooLarge(format!(
                "tessellation: {self:?} is too fine"
            )));
        }
        let n = self.triangles();
        if n > MAX_TRIANGLES {
            return Err(Error::TooLarge(format!(
                "tessellation: {n} triangles, over the guard of {MAX_TRIANGLES}"
            )));
        }
        Ok(())
    }
}

/// The GL cube-map table (the same as `envmap/param/cube_gl.rs`; tested against it): per face,
/// `(axis, sign)` of the major axis, of `sc` and of `tc`.
const FACES: [[(usize, f64); 3]; 6] = [
    [(0, 1.0), (2, -1.0), (1, -1.0)],
    [(0, -1.0), (2, 1.0), (1, -1.0)],
    [(1, 1.0), (0, 1.0), (2, 1.0)],
    [(1, -1.0), (0, 1.0), (2, -1.0)],
    [(2, 1.0), (0, 1.0), (1, -1.0)],
    [(2, -1.0), (0, -1.0), (1, -1.0)],
];

/// The back face (eye -Z) for the identity view: the cube's -Z face.
const BACK: usize = 5;

/// The point on `face` at face coordinates `(sc, tc) ∈ [-1, 1]²` (major component ±1).
fn face_point(face: usize, sc: f64, tc: f64) -> DVec3 {
    let [ma, s, t] = FACES[face];
    let mut d = DVec3::ZERO;
    d[ma.0] = ma.1;
    d[s.0] = s.1 * sc;
    d[t.0] = t.1 * tc;
    d
}

/// Lattice coordinate `i` of `m`: `(2i - m)/m`, exactly antisymmetric (`c(m-i) = -c(i)`), so
/// the points of an edge shared by two faces come out bit-identical on both.
fn lattice(i: usize, m: usize) -> f64 {
    (2.0 * i as f64 - m as f64) / m as f64
}

/// One vertex of the mesh: its position in sphere-map pixel coordinates and its face pixel
/// coordinates on the face its triangle is drawn with.
#[derive(Clone, Copy, Debug)]
struct Vertex {
    pos: DVec2,
    tex: DVec2,
}

/// A mesh triangle, drawn with cube face `face`.
#[derive(Clone, Copy, Debug)]
struct MeshTri {
    v: [Vertex; 3],
    face: usize,
}

/// Builds the mesh for an `size`×`size` sphere map over cube faces of `cube_n`×`cube_n`.
struct MeshBuilder {
    size: f64,
    cube_n: f64,
    tris: Vec<MeshTri>,
}

impl MeshBuilder {
    /// Sphere-map pixel coordinates of `(u, v)` (row 0 at the top, texel-centred).
    fn pixel(&self, [u, v]: [f64; 2]) -> DVec2 {
        DVec2::new(u * self.size - 0.5, (1.0 - v) * self.size - 0.5)
    }

    /// The vertex for face coordinates `(sc, tc)` of `face`.
    fn vertex(&self, face: usize, sc: f64, tc: f64) -> Vertex {
        let p = face_point(face, sc, tc);
        let uv = sphere_uv(p.to_array()).expect("a cube point is a non-zero finite direction");
        Vertex {
            pos: self.pixel(uv),
            tex: DVec2::new(
                (sc + 1.0) * 0.5 * self.cube_n - 0.5,
                (tc + 1.0) * 0.5 * self.cube_n - 0.5,
            ),
        }
    }

    /// The rim vertex at the azimuth of back-face coordinates `(sc, tc)` (not both zero),
    /// showing the back face's centre.
    fn rim_vertex(&self, sc: f64, tc: f64) -> Vertex {
        // The sphere map keeps a direction's azimuth: (s, t) ∝ (x, y) of the direction.
        let p = face_point(BACK, sc, tc);
        let h = p.x.hypot(p.y);
        let (s, t) = (p.x / h, p.y / h);
        Vertex {
            pos: self.pixel([0.5 * s + 0.5, 0.5 * t + 0.5]),
            tex: DVec2::splat(0.5 * self.cube_n - 0.5),
        }
    }

    fn push(&mut self, face: usize, a: Vertex, b: Vertex, c: Vertex) {
        self.tris.push(MeshTri { v: [a, b, c], face });
    }

    /// Triangulates the band between two polylines over the same parameter range, with
    /// `outer.len() - 1` and `inner.len() - 1` equal segments: each triangle has two
    /// consecutive points of one polyline and one of the other, advancing whichever polyline's
    /// next point comes first (no T-junctions, no overlaps for monotone polylines).
    fn zip(&mut self, face: usize, outer: &[Vertex], inner: &[Vertex]) {
        let (no, ni) = (outer.len() - 1, inner.len() - 1);
        let (mut i, mut j) = (0, 0);
        while i < no || j < ni {
            // Parameters i/no and j/ni compared exactly: (i+1)/no <= (j+1)/ni.
            if j == ni || (i < no && (i + 1) * ni <= (j + 1) * no) {
                self.push(face, outer[i], inner[j], outer[i + 1]);
                i += 1;
            } else {
                self.push(face, outer[i], inner[j], inner[j + 1]);
                j += 1;
            }
        }
    }

    fn grid_face(&mut self, face: usize, m: usize) {
        let row = |b: &Self, j: usize| -> Vec<Vertex> {
            (0..=m)
                .map(|i| b.vertex(face, lattice(i, m), lattice(j, m)))
                .collect()
        };
        let mut prev = row(self, 0);
        for j in 1..=m {
            let cur = row(self, j);
            for i in 0..m {
                self.push(face, prev[i], prev[i + 1], cur[i + 1]);
                self.push(face, prev[i], cur[i + 1], cur[i]);
            }
            prev = cur;
        }
    }

    fn back_face(&mut self, t: &Tessellation) {
        let m = t.grid;
        let s = t.segments_per_edge;
        // The four edges of the back face, corner to corner, in lattice indices.
        let corners = [(0, 0), (m, 0), (m, m), (0, m), (0, 0)];
        for e in 0..4 {
            let (a, b) = (corners[e], corners[e + 1]);
            // The edge: the side faces' lattice points, bit-identical to theirs.
            let mut inner_coords: Vec<DVec2> = (0..=m)
                .map(|k| {
                    let i = (a.0 * (m - k) + b.0 * k) / m;
                    let j = (a.1 * (m - k) + b.1 * k) / m;
                    DVec2::new(lattice(i, m), lattice(j, m))
                })
                .collect();
            let mut inner: Vec<Vertex> = inner_coords
                .iter()
                .map(|c| self.vertex(BACK, c.x, c.y))
                .collect();
            // Face coordinates along the edge at parameter w ∈ [0, 1] (exact at the ends, so
            // the rings' end points are shared with the neighbouring quarter).
            let (ac, bc) = (inner_coords[0], inner_coords[m]);
            let along = |j: usize| {
                let w = j as f64 / s as f64;
                ac * (1.0 - w) + bc * w
            };
            let mut lambda = 1.0;
            for _ in 0..t.rings {
                lambda *= t.ring_ratio;
                let coords: Vec<DVec2> = (0..=s).map(|j| along(j) * lambda).collect();
                let ring: Vec<Vertex> =
                    coords.iter().map(|c| self.vertex(BACK, c.x, c.y)).collect();
                self.zip(BACK, &inner, &ring);
                inner = ring;
                inner_coords = coords;
            }
            let rim: Vec<Vertex> = inner_coords
                .iter()
                .map(|c| self.rim_vertex(c.x, c.y))
                .collect();
            self.zip(BACK, &inner, &rim);
        }
    }
}

/// The mesh of `tess` for a `size`×`size` sphere map over `cube_n`×`cube_n` faces.
fn build_mesh(tess: &Tessellation, size: usize, cube_n: usize) -> Vec<MeshTri> {
    let mut b = MeshBuilder {
        size: size as f64,
        cube_n: cube_n as f64,
        tris: Vec::with_capacity(tess.triangles()),
    };
    for face in (0..6).filter(|&f| f != BACK) {
        b.grid_face(face, tess.grid);
    }
    b.back_face(tess);
    b.tris
}

/// A triangle set up for exact rasterization: integer positions in units of `1/(512 k)`
/// pixel, positive orientation, and which edges own the points on them.
#[derive(Clone, Copy, Debug)]
struct RasterTri {
    p: [[i64; 2]; 3],
    tex: [DVec2; 3],
    face: usize,
    /// Twice the area, > 0.
    area: i64,
    /// Edge `e` runs from vertex `e+1` to `e+2` (opposite vertex `e`); owns its points?
    owns: [bool; 3],
    /// Bounding box `[xmin, xmax, ymin, ymax]` in fixed-point units.
    bbox: [i64; 4],
}

/// `(b - a) × (p - a)` in the y-down plane: > 0 left of a→b as drawn (inside for positive
/// triangles). Exactly antisymmetric in `a`, `b`: a shared edge classifies a point the same
/// way from both sides.
#[inline]
fn edge_fn(a: [i64; 2], b: [i64; 2], p: [i64; 2]) -> i64 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

impl RasterTri {
    fn new(t: &MeshTri, unit: f64) -> Option<Self> {
        let snap = |v: DVec2| [(v.x * unit).round() as i64, (v.y * unit).round() as i64];
        let mut p = t.v.map(|v| snap(v.pos));
        let mut tex = t.v.map(|v| v.tex);
        let mut area = edge_fn(p[0], p[1], p[2]);
        if area == 0 {
            return None;
        }
        if area < 0 {
            p.swap(1, 2);
            tex.swap(1, 2);
            area = -area;
        }
        let owns = [0, 1, 2].map(|e| {
            let (a, b) = (p[(e + 1) % 3], p[(e + 2) % 3]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            dy > 0 || (dy == 0 && dx < 0)
        });
        let xs = [p[0][0], p[1][0], p[2][0]];
        let ys = [p[0][1], p[1][1], p[2][1]];
        let bbox = [
            *xs.iter().min().unwrap(),
            *xs.iter().max().unwrap(),
            *ys.iter().min().unwrap(),
            *ys.iter().max().unwrap(),
        ];
        Some(Self {
            p,
            tex,
            face: t.face,
            area,
            owns,
            bbox,
        })
    }
}

/// The samples along an axis of `size` texels at `k` per texel (inclusive range; empty when
/// lo > hi) whose coordinates could lie in `[lo, hi]` fixed-point units, clamped to the
/// image: a conservative superset (one extra sample either side at most).
fn sample_range(size: usize, k: usize, lo: i64, hi: i64) -> (usize, usize) {
    let k = k as i64;
    let g = |x: i64| (x.div_euclid(256) + k - 1).div_euclid(2);
    let last = size as i64 * k - 1;
    let a = g(lo).clamp(0, last + 1);
    let b = (g(hi) + 1).clamp(-1, last);
    if a > b {
        (1, 0)
    } else {
        (a as usize, b as usize)
    }
}

/// The rasterizer: triangles binned by bands of [`BAND_ROWS`] texel rows.
struct Raster {
    tris: Vec<RasterTri>,
    bands: Vec<Vec<u32>>,
    size: usize,
    k: usize,
}

impl Raster {
    fn new(mesh: &[MeshTri], size: usize, k: usize) -> Self {
        let unit = 512.0 * k as f64;
        let tris: Vec<RasterTri> = mesh
            .iter()
            .filter_map(|t| RasterTri::new(t, unit))
            .collect();
        let mut bands = vec![Vec::new(); size.div_ceil(BAND_ROWS)];
        for (n, t) in tris.iter().enumerate() {
            let (lo, hi) = sample_range(size, k, t.bbox[2], t.bbox[3]);
            if lo > hi {
                continue;
            }
            for band in bands
                .iter_mut()
                .take(hi / k / BAND_ROWS + 1)
                .skip(lo / k / BAND_ROWS)
            {
                band.push(n as u32);
            }
        }
        Self {
            tris,
            bands,
            size,
            k,
        }
    }

    /// The fixed-point coordinate of sample `g` along an axis: sample `g` of `k` per texel
    /// sits at pixel `g/k - ½ + ½/k`, i.e. `256 (2g + 1 - k)` units of `1/(512 k)` px.
    #[inline]
    fn coord(&self, g: usize) -> i64 {
        256 * (2 * g as i64 + 1 - self.k as i64)
    }

    /// Calls `f(gx, gy, triangle, face coordinates)` for every sample of band `band` inside a
    /// triangle (sample indices `gx`, `gy` over the whole image, `k` per texel).
    fn band(&self, band: usize, mut f: impl FnMut(usize, usize, &RasterTri, DVec2)) {
        let k = self.k;
        let (row0, row1) = (
            band * BAND_ROWS * k,
            ((band + 1) * BAND_ROWS).min(self.size) * k,
        );
        for &n in &self.bands[band] {
            let t = &self.tris[n as usize];
            let (lo, hi) = sample_range(self.size, k, t.bbox[2], t.bbox[3]);
            let (lo, hi) = (lo.max(row0), hi.min(row1.saturating_sub(1)));
            if lo > hi {
                continue;
            }
            let inv = 1.0 / t.area as f64;
            for gy in lo..=hi {
                let y = self.coord(gy);
                // The exact x-span on this row, in f64 (then tested exactly per sample).
                let (mut xlo, mut xhi) = (t.bbox[0] as f64, t.bbox[1] as f64);
                let mut empty = false;
                for e in 0..3 {
                    let (a, b) = (t.p[(e + 1) % 3], t.p[(e + 2) % 3]);
                    let (dx, dy) = ((b[0] - a[0]) as f64, (b[1] - a[1]) as f64);
                    // E(x) = dx (y - ay) - dy (x - ax) ≥ 0.
                    let c = dx * (y - a[1]) as f64;
                    if dy > 0.0 {
                        xhi = xhi.min(a[0] as f64 + c / dy);
                    } else if dy < 0.0 {
                        xlo = xlo.max(a[0] as f64 + c / dy);
                    } else if c < 0.0 {
                        empty = true;
                    }
                }
                if empty || xlo > xhi + 1.0 {
                    continue;
                }
                let (gx0, gx1) =
                    sample_range(self.size, k, xlo.floor() as i64 - 1, xhi.ceil() as i64 + 1);
                for gx in gx0..=gx1 {
                    let q = [self.coord(gx), y];
                    let mut w = [0_i64; 3];
                    let mut inside = true;
                    for e in 0..3 {
                        w[e] = edge_fn(t.p[(e + 1) % 3], t.p[(e + 2) % 3], q);
                        if !(w[e] > 0 || (w[e] == 0 && t.owns[e])) {
                            inside = false;
                            break;
                        }
                    }
                    if inside {
                        let (b0, b1) = (w[0] as f64 * inv, w[1] as f64 * inv);
                        let tex = t.tex[0] * b0 + t.tex[1] * b1 + t.tex[2] * (1.0 - b0 - b1);
                        f(gx, gy, t, tex);
                    }
                }
            }
        }
    }
}

/// Builds a `size`×`size` GL sphere map from the cube map `cube` the way the seed's GPU
/// route does: the cube faces drawn onto the disk as the triangle mesh of `tess`, face
/// coordinates interpolated linearly across each triangle, then a bilinear lookup on that
/// face (no blending across face edges), with `samples`×`samples` stratified samples per
/// texel and a box filter (the points of [`crate::envmap::convert::resample`]'s box filter). Texels no
/// triangle covers (outside the disk, or between the rim polygon and the circle) hold the
/// back direction's value.
///
/// Only the **identity view** is supported: the sphere map is made for a viewer looking
/// down world -Z with +Y up, the seed's setup with the cube aligned with the viewer, so the
/// back face is the cube's -Z face. For any other view, use the exact route
/// ([`crate::envmap::convert::resample::resample`] with a view rotation).
///
/// Multithreaded over bands of [`BAND_ROWS`] rows (rayon).
///
/// Errors: `cube` not a `cube_gl` map, `size` or `samples` out of range, a bad `tess`.
pub fn sphere_map_from_cube_tessellated(
    cube: &EnvView<'_>,
    size: usize,
    samples: usize,
    tess: &Tessellation,
) -> Result<Image> {
    if cube.kind != Kind::CubeGl {
        return Err(invalid!(
            "cube-to-sphere tessellation needs a cube_gl map, got {}",
            cube.kind.name()
        ));
    }
    let ch = cube.channels();
    check_image("sphere map", size, size, ch)?;
    check_samples("cube_tessellated", samples)?;
    tess.check()?;
    let mesh = build_mesh(tess, size, cube.dims().1);
    let raster = Raster::new(&mesh, size, samples);
    let mut back = vec![0.0_f32; ch];
    cube.lookup(DVec3::NEG_Z, Filter::Bilinear, &mut back);
    let (wx, wy) = Kind::CubeGl.wrap();
    let mut img = Image::zeros(size, size, ch)?;
    let k = samples;
    img.data
        .par_chunks_mut(BAND_ROWS * size * ch)
        .enumerate()
        .for_each(|(band, out)| {
            let rows = out.len() / (size * ch);
            let mut acc = vec![0.0_f64; rows * size * ch];
            let mut cnt = vec![0_u32; rows * size];
            let mut px = vec![0.0_f32; ch];
            let row0 = band * BAND_ROWS;
            raster.band(band, |gx, gy, t, tex| {
                cube.faces[t.face].bilinear(tex.x, tex.y, wx, wy, &mut px);
                let o = (gy / k - row0) * size + gx / k;
                cnt[o] += 1;
                for c in 0..ch {
                    acc[o * ch + c] += f64::from(px[c]);
                }
            });
            for (o, &n) in cnt.iter().enumerate() {
                let dst = &mut out[o * ch..(o + 1) * ch];
                if n == 0 {
                    dst.copy_from_slice(&back);
                } else {
                    for c in 0..ch {
                        dst[c] = (acc[o * ch + c] / f64::from(n)) as f32;
                    }
                }
            }
        });
    Ok(img)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envmap::convert::resample::{resample, Plan, Recon};
    use crate::envmap::param::sphere_gl::sphere_dir;
    use crate::envmap::EnvMap;
    use glam::DMat3;

    /// A cube map with each face texel = ½ + ½·(its unit direction), 3 channels.
    fn smooth_cube(n: usize) -> EnvMap {
        let faces = (0..6)
            .map(|f| {
                let mut img = Image::zeros(n, n, 3).unwrap();
                for j in 0..n {
                    for i in 0..n {
                        let p = DVec2::new(i as f64, j as f64);
                        let d = Kind::CubeGl.pixel_to_dir(f, p, (n, n)).unwrap();
                        for c in 0..3 {
                            img.data[(j * n + i) * 3 + c] = (0.5 + 0.5 * d[c]) as f32;
                        }
                    }
                }
                img
            })
            .collect();
        EnvMap::new(Kind::CubeGl, faces).unwrap()
    }

    /// The exact inverse route: per sample, sphere texel -> direction -> cube lookup.
    fn exact(cube: &EnvMap, size: usize, samples: usize) -> Image {
        let plan = Plan {
            kind: Kind::SphereGl,
            size,
            samples,
            recon: Recon::Box,
            view: DMat3::IDENTITY,
        };
        resample(&cube.view(), Filter::Bilinear, &plan)
            .unwrap()
            .faces
            .remove(0)
    }

    /// Radius `|(2u-1, 2v-1)|` of the centre of texel (i, j) of an n×n sphere map.
    fn radius(i: usize, j: usize, n: usize) -> f64 {
        let s = 2.0 * (i as f64 + 0.5) / n as f64 - 1.0;
        let t = 1.0 - 2.0 * (j as f64 + 0.5) / n as f64;
        s.hypot(t)
    }

    /// (RMSE, max) of `a - b` over all channels of texels whose centre radius is in
    /// `[r0, r1)`.
    fn diff(a: &Image, b: &Image, r0: f64, r1: f64) -> (f64, f64) {
        let n = a.width;
        let (mut sum, mut max, mut cnt) = (0.0, 0.0_f64, 0usize);
        for j in 0..n {
            for i in 0..n {
                let r = radius(i, j, n);
                if !(r >= r0 && r < r1) {
                    continue;
                }
                for c in 0..a.channels {
                    let o = (j * n + i) * a.channels + c;
                    let d = f64::from(a.data[o]) - f64::from(b.data[o]);
                    sum += d * d;
                    max = max.max(d.abs());
                    cnt += 1;
                }
            }
        }
        ((sum / cnt as f64).sqrt(), max)
    }

    /// How many triangles cover each sample (`size·k` × `size·k`, row-major).
    fn coverage(tess: &Tessellation, size: usize, k: usize) -> Vec<u8> {
        let mesh = build_mesh(tess, size, 64);
        let raster = Raster::new(&mesh, size, k);
        let w = size * k;
        let mut cnt = vec![0_u8; w * w];
        for band in 0..raster.bands.len() {
            raster.band(band, |gx, gy, _, _| cnt[gy * w + gx] += 1);
        }
        cnt
    }

    /// Radius of sample (gx, gy) of an n×n map at k samples per texel side.
    fn sample_radius(gx: usize, gy: usize, n: usize, k: usize) -> f64 {
        let x = (gx as f64 + 0.5) / (n * k) as f64;
        let y = (gy as f64 + 0.5) / (n * k) as f64;
        (2.0 * x - 1.0).hypot(1.0 - 2.0 * y)
    }

    #[test]
    fn cube_tess_face_table_matches_cube_gl() {
        // Interior points of every face land where CubeGl's own table puts them.
        let n = 16;
        for face in 0..6 {
            for (sc, tc) in [(0.3, -0.4), (-0.7, 0.2), (0.0, 0.9)] {
                let d = face_point(face, sc, tc);
                let (f, p) = Kind::CubeGl.dir_to_pixel(d, (n, n)).unwrap();
                let want = DVec2::new((sc + 1.0) * 8.0 - 0.5, (tc + 1.0) * 8.0 - 0.5);
                // 1e-12 px: one division and a scale in f64.
                assert!(
                    f == face && (p - want).length() < 1e-12,
                    "face {face}: {f} {p}"
                );
            }
        }
    }

    #[test]
    fn cube_tess_constant_cube_gives_a_constant_map() {
        let faces = (0..6)
            .map(|_| Image {
                width: 8,
                height: 8,
                channels: 2,
                data: vec![0.3; 128],
            })
            .collect();
        let cube = EnvMap::new(Kind::CubeGl, faces).unwrap();
        let m = sphere_map_from_cube_tessellated(&cube.view(), 64, 2, &Tessellation::default())
            .unwrap();
        // Everywhere (inside the disk, and outside, which holds the back value = the same
        // constant). 1e-7: bilinear weights sum to 1 up to f64 rounding, then one f32 rounding
        // of 0.3 (half an ulp is 1.5e-8).
        for v in &m.data {
            assert!((v - 0.3).abs() < 1e-7, "{v}");
        }
    }

    #[test]
    fn cube_tess_every_sample_inside_the_rim_polygon_is_covered_once() {
        // The fill rule: no sample doubled, none skipped, over the whole disk up to the rim
        // polygon. Odd size and k = 1 put texel centres exactly on the mesh's symmetry lines
        // (s = 0, t = 0), where edges and vertices sit: the top-left rule must split them.
        for (size, k) in [(65, 1), (64, 2), (33, 3)] {
            let tess = Tessellation::default();
            let cnt = coverage(&tess, size, k);
            let w = size * k;
            let mut inside = 0;
            for gy in 0..w {
                for gx in 0..w {
                    let c = cnt[gy * w + gx];
                    assert!(
                        c <= 1,
                        "size {size} k {k}: sample ({gx},{gy}) covered {c} times"
                    );
                    // Inside the rim polygon: at 64 segments per edge its chords span at most
                    // 2/64 rad of azimuth (mid-edge), dipping 1 - cos(1/64) = 1.2e-4 below
                    // the circle; the innermost ring is at r > 1 - 1e-6. 0.99 is inside both.
                    if sample_radius(gx, gy, size, k) < 0.99 {
                        assert_eq!(c, 1, "size {size} k {k}: sample ({gx},{gy}) skipped");
                        inside += 1;
                    }
                }
            }
            assert!(inside > 0);
        }
    }

    /// The worst L1 error (face-coordinate units, sc and tc in [-1, 1]) of the linear
    /// interpolation of face coordinates over the grid faces' triangles, at the 153 points of
    /// a 16-step barycentric lattice per triangle.
    fn grid_interpolation_error(tess: &Tessellation, size: usize, cube_n: usize) -> f64 {
        let mesh = build_mesh(tess, size, cube_n);
        let to_face = |p: f64| 2.0 * (p + 0.5) / cube_n as f64 - 1.0;
        let mut worst = 0.0_f64;
        for t in mesh.iter().filter(|t| t.face != BACK) {
            let m = 16;
            for a in 0..=m {
                for b in 0..=(m - a) {
                    let (wa, wb) = (a as f64 / m as f64, b as f64 / m as f64);
                    let wc = 1.0 - wa - wb;
                    let pos = t.v[0].pos * wa + t.v[1].pos * wb + t.v[2].pos * wc;
                    let tex = t.v[0].tex * wa + t.v[1].tex * wb + t.v[2].tex * wc;
                    let uv = [
                        (pos.x + 0.5) / size as f64,
                        1.0 - (pos.y + 0.5) / size as f64,
                    ];
                    let d = DVec3::from(sphere_dir(uv).unwrap());
                    // The exact direction's coordinates on the triangle's own face.
                    let [ma, s, tt] = FACES[t.face];
                    let sc = s.1 * d[s.0] / (ma.1 * d[ma.0]);
                    let tc = tt.1 * d[tt.0] / (ma.1 * d[ma.0]);
                    let e = (sc - to_face(tex.x)).abs() + (tc - to_face(tex.y)).abs();
                    worst = worst.max(e);
                }
            }
        }
        worst
    }

    #[test]
    fn cube_tess_agrees_with_the_exact_route_away_from_the_rim() {
        let cube_n = 256;
        let cube = smooth_cube(cube_n);
        let (size, k) = (128, 2);
        let reference = exact(&cube, size, k);
        // r < 0.87: only the five grid faces show there. The back face starts at r = 0.888
        // (its corners, cos(½·atan √2)); a texel's samples reach √2/size = 0.011 past its
        // centre's radius.
        let r_max = 0.87;
        let mut rows = Vec::new();
        for grid in [4, 8, 16, 32] {
            let tess = Tessellation {
                grid,
                ..Tessellation::default()
            };
            let m = sphere_map_from_cube_tessellated(&cube.view(), size, k, &tess).unwrap();
            let (rmse, max) = diff(&m, &reference, 0.0, r_max);
            let delta = grid_interpolation_error(&tess, size, cube_n);
            // The bound: the smooth map changes by at most ½ per unit of sc or tc per channel
            // (|∂ normalize(P)/∂sc| ≤ 1/|P| ≤ 1, value = ½ + ½ d), and so does its bilinear
            // reconstruction, so the same face read δ apart differs by ≤ ½ δ (L1). Where the
            // two routes read different faces (within δ of a cube edge), each face's clamped
            // edge is off by ≤ half a cube texel, 1/(2·cube_n) in value: 1/cube_n for both.
            // ×1.1: the 16×16 barycentric points can miss the true maximum of δ slightly;
            // 1e-6: f32 storage.
            let tol = 1.1 * 0.5 * delta + 1.0 / cube_n as f64 + 1e-6;
            println!(
                "grid {grid:3}: δ = {delta:.2e}, RMSE {rmse:.2e}, max {max:.2e} (bound {tol:.2e})"
            );
            assert!(max <= tol, "grid {grid}: max {max:e} > {tol:e}");
            rows.push((grid, rmse, max));
        }
        // Linear interpolation error falls as h² = (2/grid)²: /4 per doubling of grid. /2.5
        // leaves room for the seam term and the cube's own texels, which do not improve.
        for w in rows.windows(2) {
            assert!(
                w[1].1 < w[0].1 / 2.5,
                "grid {} -> {}: RMSE {} -> {}",
                w[0].0,
                w[1].0,
                w[0].1,
                w[1].1
            );
        }
    }

    /// The ring-band interpolation error factor: linear interpolation of ρ ∝ √(1 - r) between
    /// rings at ρ and qρ is off by at most `(1-q)²/(4(1+q))·ρ` (the chord of √x on [q², 1]).
    fn ring_band_error(q: f64) -> f64 {
        (1.0 - q).powi(2) / (4.0 * (1.0 + q))
    }

    #[test]
    fn cube_tess_rim_error_falls_with_rings_and_segments() {
        let cube = smooth_cube(128);
        let (size, k) = (256, 2);
        let reference = exact(&cube, size, k);
        // The rim: r > 0.95 (all back face: it starts at r ≤ 0.924). "inner rim" leaves out
        // the outermost texels (r > 1 - 2/size), whose samples straddle the circle: there the
        // rim polygon's chords, not the interpolation, decide which samples count.
        let rim = |m: &Image| {
            let (rmse, max) = diff(m, &reference, 0.95, 1.0);
            let (irmse, imax) = diff(m, &reference, 0.95, 1.0 - 2.0 / size as f64);
            (rmse, max, irmse, imax)
        };
        // (a) More rings, the innermost kept at 1e-3 of the face half-width (q = 1e-3^(1/R)),
        // with 256 segments per edge so that the azimuthal error stays below the radial one.
        println!("rings    q      | rim RMSE  rim max  | inner-rim RMSE  max | theory ratio");
        let mut prev: Option<(f64, f64, f64)> = None;
        for rings in [2, 4, 8, 16, 32] {
            let q = 1e-3_f64.powf(1.0 / rings as f64);
            let tess = Tessellation {
                rings,
                ring_ratio: q,
                segments_per_edge: 256,
                ..Tessellation::default()
            };
            let m = sphere_map_from_cube_tessellated(&cube.view(), size, k, &tess).unwrap();
            let (rmse, max, irmse, imax) = rim(&m);
            let theory = prev.map_or(0.0, |p| p.2 / ring_band_error(q));
            println!(
                "{rings:5} {q:.4} | {rmse:.3e} {max:.3e} | {irmse:.3e} {imax:.3e} | {theory:.2}"
            );
            if let Some((p_rmse, p_imax, _)) = prev {
                // The ring bands' error is ρ·(1-q)²/(4(1+q)), ≈ (ln 1000/R)²/8 for large R:
                // ~4× per doubling of R once q is near 1, 1.6× from R = 2 to 4. The measured
                // factor must reach 3/4 of that ratio (the rest: the cube's texels and the
                // gap to the rim, which do not fall with the ring error) and be at least 1.5.
                let need = (0.75 * theory).max(1.5);
                assert!(
                    p_rmse / rmse >= need,
                    "rings {rings}: RMSE {p_rmse:e} -> {rmse:e}, need /{need:.2}"
                );
                assert!(
                    imax < p_imax,
                    "rings {rings}: inner-rim max {p_imax:e} -> {imax:e}"
                );
            }
            prev = Some((rmse, imax, ring_band_error(q)));
        }
        // At 32 rings the rim is good to ~2e-4 RMSE and ~6e-4 at worst in a unit-range map:
        // 1e-3 allows for the floor of the cube's own texels.
        let (rmse, imax, _) = prev.unwrap();
        assert!(rmse < 1e-3 && imax < 1e-3, "rings 32: {rmse:e} {imax:e}");

        // (b) More segments per edge at the default rings: the chord between ring vertices
        // dφ apart misplaces the radius by ~dφ²/8, i.e. ρ by dφ²/(2ρ): 4× per doubling, until
        // the ring error (~2e-4 here) is the floor. Asserted: at least 1.5× per doubling (the
        // outermost texels' sample sets, decided by the chords, fall more slowly).
        println!("segments | rim RMSE  rim max  | inner-rim RMSE  max");
        let mut prev: Option<f64> = None;
        for segments_per_edge in [2, 4, 8, 16, 32, 64, 128] {
            let tess = Tessellation {
                segments_per_edge,
                ..Tessellation::default()
            };
            let m = sphere_map_from_cube_tessellated(&cube.view(), size, k, &tess).unwrap();
            let (rmse, max, irmse, imax) = rim(&m);
            println!("{segments_per_edge:8} | {rmse:.3e} {max:.3e} | {irmse:.3e} {imax:.3e}");
            if let Some(p) = prev {
                assert!(
                    p / rmse >= 1.5,
                    "segments {segments_per_edge}: RMSE {p:e} -> {rmse:e}"
                );
            }
            prev = Some(rmse);
        }
    }

    /// The fraction of the annulus `a ≤ r ≤ 1` inside the rim polygon through the rim vertices
    /// of `segments` per back-face edge (vertices on the unit circle).
    fn rim_polygon_coverage(segments: usize, a: f64) -> f64 {
        let corners = [
            (-1.0, -1.0),
            (1.0, -1.0),
            (1.0, 1.0),
            (-1.0, 1.0),
            (-1.0, -1.0),
        ];
        let mut az = Vec::new();
        for e in 0..4 {
            let (p, q) = (DVec2::from(corners[e]), DVec2::from(corners[e + 1]));
            for j in 0..segments {
                let c = p.lerp(q, j as f64 / segments as f64);
                let d = face_point(BACK, c.x, c.y);
                az.push(d.y.atan2(d.x));
            }
        }
        az.sort_by(f64::total_cmp);
        az.push(az[0] + std::f64::consts::TAU);
        let (mut area, mut in_a) = (0.0, std::f64::consts::PI * a * a);
        for w in az.windows(2) {
            let dphi = w[1] - w[0];
            area += 0.5 * dphi.sin();
            // Each chord, at distance cos(dφ/2), cuts a segment off the disk of radius a.
            let d = (0.5 * dphi).cos();
            if d < a {
                in_a -= a * a * (d / a).acos() - d * (a * a - d * d).sqrt();
            }
        }
        (area - in_a) / (std::f64::consts::PI * (1.0 - a * a))
    }

    #[test]
    fn cube_tess_coarse_back_face_is_not_round() {
        // The fraction of in-disk texels (k = 1: texel centres) with r in [0.9, 1] that some
        // triangle covers, against the area of the annulus inside the rim polygon.
        let n = 512;
        let a = 0.9;
        println!("segments | rim coverage (measured, rim polygon) | samples covered twice");
        for segments_per_edge in [1, 2, 4, 8, 16, 128] {
            let tess = Tessellation {
                segments_per_edge,
                ..Tessellation::default()
            };
            let cnt = coverage(&tess, n, 1);
            let (mut total, mut covered, mut twice) = (0, 0, 0);
            for gy in 0..n {
                for gx in 0..n {
                    let c = cnt[gy * n + gx];
                    let r = sample_radius(gx, gy, n, 1);
                    if (a..=1.0).contains(&r) {
                        total += 1;
                        covered += usize::from(c > 0);
                    }
                    twice += usize::from(c > 1);
                }
            }
            let measured = covered as f64 / total as f64;
            let theory = rim_polygon_coverage(segments_per_edge, a);
            println!("{segments_per_edge:8} | {measured:.5} {theory:.5} | {twice}");
            if segments_per_edge >= 2 {
                // From 2 segments on, the polygon contains the disk r < cos(22.5°) = 0.924 and
                // so every side face: the uncovered part is exactly circle minus polygon.
                // 5e-3: counting texel centres, ~40k in the annulus, along two curves of
                // ~1600 texels perimeter each, off by a fraction of a texel per boundary texel
                // that largely cancels (observed < 1e-3).
                assert!(
                    (measured - theory).abs() < 5e-3,
                    "{segments_per_edge}: {measured} vs {theory}"
                );
            }
            match segments_per_edge {
                // The seed's warning: one segment per edge (the rim a square) leaves most of
                // the outer annulus empty; the side faces cover only its inner edge.
                1 => assert!(measured < 0.3, "{measured}"),
                // The default: round to within the chord dip 3e-5·256 px, far under a texel
                // (the polygon leaves 1.5e-4 of the annulus, ~6 texel centres at most).
                128 => assert!(measured > 0.999 && twice == 0, "{measured} {twice}"),
                _ => {}
            }
        }
    }

    #[test]
    fn cube_tess_outside_the_disk_holds_the_back_value() {
        let cube = smooth_cube(16);
        let m = sphere_map_from_cube_tessellated(&cube.view(), 32, 2, &Tessellation::default())
            .unwrap();
        let mut back = [0.0_f32; 3];
        assert!(cube
            .view()
            .lookup(DVec3::NEG_Z, Filter::Bilinear, &mut back));
        assert_eq!(&m.data[..3], &back);
        assert_eq!(&m.data[m.data.len() - 3..], &back);
    }

    #[test]
    fn cube_tess_triangle_count_matches_the_mesh() {
        for tess in [
            Tessellation::default(),
            Tessellation {
                rings: 0,
                ..Tessellation::default()
            },
            Tessellation {
                grid: 3,
                rings: 1,
                ring_ratio: 0.5,
                segments_per_edge: 5,
            },
        ] {
            assert_eq!(
                build_mesh(&tess, 64, 16).len(),
                tess.triangles(),
                "{tess:?}"
            );
        }
    }

    #[test]
    fn cube_tess_bad_input_is_an_error() {
        let cube = smooth_cube(8);
        let cv = cube.view();
        let t = Tessellation::default();
        let ll = Image::zeros(16, 8, 3).unwrap();
        let not_cube = EnvView::new(Kind::LatLongMitsuba, vec![ll.view()]).unwrap();
        assert!(matches!(
            sphere_map_from_cube_tessellated(&not_cube, 16, 1, &t),
            Err(Error::Invalid(_))
        ));
        assert!(matches!(
            sphere_map_from_cube_tessellated(&cv, 0, 1, &t),
            Err(Error::Invalid(_))
        ));
        assert!(matches!(
            sphere_map_from_cube_tessellated(&cv, 16, 0, &t),
            Err(Error::Invalid(_))
        ));
        assert!(matches!(
            sphere_map_from_cube_tessellated(&cv, 1 << 20, 1, &t),
            Err(Error::TooLarge(_))
        ));
        for bad in [
            Tessellation { grid: 0, ..t },
            Tessellation {
                segments_per_edge: 0,
                ..t
            },
            Tessellation {
                ring_ratio: 1.0,
                ..t
            },
            Tessellation {
                ring_ratio: 0.0,
                ..t
            },
            Tessellation {
                ring_ratio: f64::NAN,
                ..t
            },
            Tessellation {
                rings: 2000,
                ring_ratio: 0.5,
                ..t
            },
        ] {
            assert!(
                matches!(
                    sphere_map_from_cube_tessellated(&cv, 16, 1, &bad),
                    Err(Error::Invalid(_))
                ),
                "{bad:?}"
            );
        }
        assert!(matches!(
            sphere_map_from_cube_tessellated(&cv, 16, 1, &Tessellation { grid: 5000, ..t }),
            Err(Error::TooLarge(_))
        ));
    }
}
