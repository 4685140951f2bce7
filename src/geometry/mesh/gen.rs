//! Built-in meshes: deterministic, unit scale, centred at the origin, counter-clockwise
//! triangles seen from the side the normals face, smooth (analytic) vertex normals unless
//! stated. Every generator goes through [`Mesh::new`].
//!
//! | kind          | parameters (defaults)                                  | vertices            | triangles       |
//! |---------------|--------------------------------------------------------|---------------------|-----------------|
//! | `uv_sphere`   | `rings` ≥ 2 (32), `segments` ≥ 3 (64)                  | `s·(r−1) + 2`       | `2·s·(r−1)`     |
//! | `icosphere`   | `subdivisions` 0..=10 (3)                              | `10·4^k + 2`        | `20·4^k`        |
//! | `torus`       | `major` (0.7), `minor` (0.3), `rings` ≥ 3 (48), `segments` ≥ 3 (24) | `r·s`  | `2·r·s`         |
//! | `bowl`        | `rings` ≥ 1 (16), `segments` ≥ 3 (64), `thickness` in (0, 1) (0.1) | `2·r·s + 2·s + 2` | `4·r·s` |
//! | `flat_mirror` | `subdivisions` ≥ 1 (1)                                 | `(n+1)²`            | `2·n²`          |
//! | `faceted`     | `subdivisions` 0..=10 (0)                              | `60·4^k`            | `20·4^k`        |
//!
//! Shapes: `uv_sphere` and `icosphere` are the unit sphere (poles of the UV sphere on ±Y);
//! `torus` has its axis along +Y, tube centre circle of radius `major`; `bowl` is the lower
//! half (y ≤ 0) of a spherical shell, outer radius 1, inner radius `1 − thickness`, opening
//! towards +Y with its rim in the y = 0 plane: the inner surface (normals towards the centre)
//! is a concave mirror that sees itself; the outer surface faces away, the flat rim annulus
//! faces +Y (rim vertices are split from the curved surfaces, so its normals are +Y exactly).
//! `flat_mirror` is the square [−1, 1]² in the xy plane facing +Z. `faceted` is the icosphere
//! with flat shading: every triangle has its own three vertices carrying the face normal.
//! All but `flat_mirror` are closed: every edge (by position) is shared by two triangles.

use crate::error::{invalid, Error, Result};
use crate::geometry::mesh::{Mesh, MeshReport};
use std::collections::HashMap;
use std::f64::consts::PI;

/// The names [`generate`] accepts.
pub const KINDS: [&str; 6] = [
    "uv_sphere",
    "icosphere",
    "torus",
    "bowl",
    "flat_mirror",
    "faceted",
];

/// The most triangles a generator may make (64 Mi: about 2.5 GiB of mesh).
pub const MAX_TRIANGLES: usize = 1 << 26;

fn check_size(what: &str, tris: f64) -> Result<()> {
    if tris > MAX_TRIANGLES as f64 {
        return Err(Error::TooLarge(format!(
            "{what}: {tris} triangles is over the limit of {MAX_TRIANGLES}"
        )));
    }
    Ok(())
}

/// Collects f64 vertices and triangles, then hands them to the gate as f32.
#[derive(Default)]
struct Builder {
    p: Vec<[f64; 3]>,
    n: Vec<[f64; 3]>,
    t: Vec<[u32; 3]>,
}

impl Builder {
    fn vertex(&mut self, p: [f64; 3], n: [f64; 3]) -> u32 {
        self.p.push(p);
        self.n.push(n);
        (self.p.len() - 1) as u32
    }

    /// Triangles between two rings of `n` vertices starting at `a` and `b` (wrapping), with
    /// ring `a` at the smaller latitude parameter: `(a_j, b_j, a_j+1)` and
    /// `(a_j+1, b_j, b_j+1)`; `flip` reverses the winding.
    fn strip(&mut self, a: u32, b: u32, n: u32, flip: bool) {
        for j in 0..n {
            let j1 = (j + 1) % n;
            self.tri([a + j, b + j, a + j1], flip);
            self.tri([a + j1, b + j, b + j1], flip);
        }
    }

    /// A fan from `pole` to the ring at `b` (pole at the smaller parameter: `(pole, b_j,
    /// b_j+1)`), or to the ring at `a` (pole at the larger parameter: `(a_j, pole, a_j+1)`).
    fn fan(&mut self, pole: u32, ring: u32, n: u32, pole_first: bool, flip: bool) {
        for j in 0..n {
            let j1 = (j + 1) % n;
            let t = if pole_first {
                [pole, ring + j, ring + j1]
            } else {
                [ring + j, pole, ring + j1]
            };
            self.tri(t, flip);
        }
    }

    fn tri(&mut self, t: [u32; 3], flip: bool) {
        self.t.push(if flip { [t[0], t[2], t[1]] } else { t });
    }

    fn finish(self) -> Result<(Mesh, MeshReport)> {
        let f = |v: &[f64; 3]| v.map(|c| c as f32);
        Mesh::new(
            self.p.iter().map(f).collect(),
            Some(self.n.iter().map(f).collect()),
            self.t,
        )
    }
}

/// The unit-sphere point at polar angle `theta` from +Y and azimuth `phi`:
/// `(sin θ sin φ, cos θ, sin θ cos φ)`. With θ then φ increasing, `∂θ × ∂φ` points outward.
fn sphere_point(theta: f64, phi: f64) -> [f64; 3] {
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    [st * sp, ct, st * cp]
}

fn scale(v: [f64; 3], s: f64) -> [f64; 3] {
    v.map(|c| c * s)
}

/// A UV sphere: `rings` latitude bands (pole to pole on ±Y), `segments` around.
pub fn uv_sphere(rings: u32, segments: u32) -> Result<(Mesh, MeshReport)> {
    if rings < 2 || segments < 3 {
        return Err(invalid!(
            "uv_sphere: rings must be ≥ 2 and segments ≥ 3, got {rings} and {segments}"
        ));
    }
    check_size(
        "uv_sphere",
        2.0 * f64::from(segments) * f64::from(rings - 1),
    )?;
    let mut b = Builder::default();
    let north = b.vertex([0.0, 1.0, 0.0], [0.0, 1.0, 0.0]);
    for k in 1..rings {
        let theta = PI * f64::from(k) / f64::from(rings);
        for j in 0..segments {
            let p = sphere_point(theta, 2.0 * PI * f64::from(j) / f64::from(segments));
            b.vertex(p, p);
        }
    }
    let south = b.vertex([0.0, -1.0, 0.0], [0.0, -1.0, 0.0]);
    b.fan(north, 1, segments, true, false);
    for k in 0..rings - 2 {
        b.strip(1 + k * segments, 1 + (k + 1) * segments, segments, false);
    }
    b.fan(south, 1 + (rings - 2) * segments, segments, false, false);
    b.finish()
}

/// The icosphere's vertices (unit, f64) and outward triangles, before flat or smooth normals.
/// Vertices and triangles.
type Raw = (Vec<[f64; 3]>, Vec<[u32; 3]>);

fn icosphere_raw(subdivisions: u32) -> Result<Raw> {
    if subdivisions > 10 {
        return Err(invalid!(
            "icosphere: subdivisions must be in 0..=10, got {subdivisions}"
        ));
    }
    let g = f64::midpoint(1.0, 5.0_f64.sqrt());
    // The 12 vertices (0, ±1, ±g) and their cyclic permutations; edges have length 2.
    let mut p: Vec<[f64; 3]> = Vec::with_capacity(12);
    for s1 in [-1.0, 1.0] {
        for s2 in [-g, g] {
            p.push([0.0, s1, s2]);
            p.push([s1, s2, 0.0]);
            p.push([s2, 0.0, s1]);
        }
    }
    let d2 = |a: [f64; 3], b: [f64; 3]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>();
    let mut t: Vec<[u32; 3]> = Vec::with_capacity(20);
    for i in 0..12 {
        for j in i + 1..12 {
            for k in j + 1..12 {
                let edge = |a: usize, b: usize| (d2(p[a], p[b]) - 4.0).abs() < 1e-9;
                if edge(i, j) && edge(j, k) && edge(i, k) {
                    // Convex and centred: wind so the face normal points away from the centre.
                    let (a, b, c) = (p[i], p[j], p[k]);
                    let n = cross(sub(b, a), sub(c, a));
                    let out = n[0] * a[0] + n[1] * a[1] + n[2] * a[2] > 0.0;
                    let (i, j, k) = (i as u32, j as u32, k as u32);
                    t.push(if out { [i, j, k] } else { [i, k, j] });
                }
            }
        }
    }
    debug_assert_eq!(t.len(), 20);
    let mut p: Vec<[f64; 3]> = p.into_iter().map(unit).collect();
    for _ in 0..subdivisions {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut next = Vec::with_capacity(t.len() * 4);
        let mut m = |a: u32, b: u32, p: &mut Vec<[f64; 3]>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let (x, y) = (p[a as usize], p[b as usize]);
                p.push(unit([x[0] + y[0], x[1] + y[1], x[2] + y[2]]));
                (p.len() - 1) as u32
            })
        };
        for [a, b, c] in t {
            let (ab, bc, ca) = (m(a, b, &mut p), m(b, c, &mut p), m(c, a, &mut p));
            next.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
        }
        t = next;
    }
    Ok((p, t))
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn unit(v: [f64; 3]) -> [f64; 3] {
    crate::math::direction::normalize(v).expect("generator vectors are non-zero")
}

/// The subdivided icosahedron on the unit sphere; normals are the positions.
pub fn icosphere(subdivisions: u32) -> Result<(Mesh, MeshReport)> {
    let (p, t) = icosphere_raw(subdivisions)?;
    Builder { n: p.clone(), p, t }.finish()
}

/// A low-poly object with flat shading: the icosphere with every triangle given its own
/// three vertices carrying its unit face normal.
pub fn faceted(subdivisions: u32) -> Result<(Mesh, MeshReport)> {
    let (p, t) = icosphere_raw(subdivisions)?;
    let mut b = Builder::default();
    for [i, j, k] in t {
        let (x, y, z) = (p[i as usize], p[j as usize], p[k as usize]);
        let n = unit(cross(sub(y, x), sub(z, x)));
        let v = [x, y, z].map(|q| b.vertex(q, n));
        b.tri(v, false);
    }
    b.finish()
}

/// A torus around +Y: tube centre circle of radius `major`, tube radius `minor`; `rings`
/// around the axis, `segments` around the tube.
pub fn torus(major: f64, minor: f64, rings: u32, segments: u32) -> Result<(Mesh, MeshReport)> {
    if !(major.is_finite() && minor > 0.0 && minor < major) || rings < 3 || segments < 3 {
        return Err(invalid!(
            "torus: need 0 < minor < major (finite), rings ≥ 3 and segments ≥ 3; got \
             major={major}, minor={minor}, rings={rings}, segments={segments}"
        ));
    }
    check_size("torus", 2.0 * f64::from(rings) * f64::from(segments))?;
    let mut b = Builder::default();
    for i in 0..rings {
        let (su, cu) = (2.0 * PI * f64::from(i) / f64::from(rings)).sin_cos();
        for j in 0..segments {
            let (sv, cv) = (2.0 * PI * f64::from(j) / f64::from(segments)).sin_cos();
            // p(u, v) = ((R + r cos v) cos u, r sin v, (R + r cos v) sin u); ∂v × ∂u is
            // outward, so the strips below are wound (i,j), (i,j+1), (i+1,j).
            let n = [cv * cu, sv, cv * su];
            let rr = major + minor * cv;
            b.vertex([rr * cu, minor * sv, rr * su], n);
        }
    }
    for i in 0..rings {
        let i1 = (i + 1) % rings;
        b.strip(i * segments, i1 * segments, segments, true);
    }
    b.finish()
}

/// A hemispherical bowl (see the module docs): `rings` latitude bands from rim to bottom,
/// `segments` around, shell `thickness` (inner radius `1 − thickness`).
pub fn bowl(rings: u32, segments: u32, thickness: f64) -> Result<(Mesh, MeshReport)> {
    if rings < 1 || segments < 3 || !(thickness > 0.0 && thickness < 1.0) {
        return Err(invalid!(
            "bowl: need rings ≥ 1, segments ≥ 3 and 0 < thickness < 1; got rings={rings}, \
             segments={segments}, thickness={thickness}"
        ));
    }
    check_size("bowl", 4.0 * f64::from(rings) * f64::from(segments))?;
    let inner_r = 1.0 - thickness;
    let ring = |k: u32, j: u32| {
        sphere_point(
            PI / 2.0 + PI / 2.0 * f64::from(k) / f64::from(rings),
            2.0 * PI * f64::from(j) / f64::from(segments),
        )
    };
    let mut b = Builder::default();
    // The two curved surfaces: vertex rings k = 0 (rim) .. rings-1, then the bottom pole.
    let mut starts = [0_u32; 2];
    let mut poles = [0_u32; 2];
    for (s, (radius, sign)) in [(1.0, 1.0), (inner_r, -1.0)].into_iter().enumerate() {
        starts[s] = b.p.len() as u32;
        for k in 0..rings {
            for j in 0..segments {
                let d = ring(k, j);
                b.vertex(scale(d, radius), scale(d, sign));
            }
        }
        poles[s] = b.vertex([0.0, -radius, 0.0], [0.0, -sign, 0.0]);
    }
    for (s, flip) in [(0, false), (1, true)] {
        for k in 0..rings - 1 {
            let a = starts[s] + k * segments;
            b.strip(a, a + segments, segments, flip);
        }
        b.fan(
            poles[s],
            starts[s] + (rings - 1) * segments,
            segments,
            false,
            flip,
        );
    }
    // The rim annulus: its own copies of the rim rings (same positions), normals +Y; from the
    // inner ring to the outer one is the "smaller parameter first" order that faces +Y.
    let up = [0.0, 1.0, 0.0];
    let inner_rim = b.p.len() as u32;
    for j in 0..segments {
        b.vertex(scale(ring(0, j), inner_r), up);
    }
    let outer_rim = b.p.len() as u32;
    for j in 0..segments {
        b.vertex(ring(0, j), up);
    }
    b.strip(inner_rim, outer_rim, segments, false);
    b.finish()
}

/// The square [−1, 1]² in the xy plane facing +Z, `subdivisions` cells per side.
pub fn flat_mirror(subdivisions: u32) -> Result<(Mesh, MeshReport)> {
    if subdivisions < 1 {
        return Err(invalid!("flat_mirror: subdivisions must be ≥ 1, got 0"));
    }
    let n = subdivisions;
    check_size("flat_mirror", 2.0 * f64::from(n) * f64::from(n))?;
    let mut b = Builder::default();
    for j in 0..=n {
        for i in 0..=n {
            let c = |k: u32| 2.0 * f64::from(k) / f64::from(n) - 1.0;
            b.vertex([c(i), c(j), 0.0], [0.0, 0.0, 1.0]);
        }
    }
    let id = |i: u32, j: u32| j * (n + 1) + i;
    for j in 0..n {
        for i in 0..n {
            b.tri([id(i, j), id(i + 1, j), id(i + 1, j + 1)], false);
            b.tri([id(i, j), id(i + 1, j + 1), id(i, j + 1)], false);
        }
    }
    b.finish()
}

/// Parameters by name for [`generate`], each with its default.
struct Params<'a> {
    kind: &'a str,
    given: &'a [(&'a str, f64)],
    allowed: &'static [&'static str],
}

impl Params<'_> {
    fn real(&self, name: &str, default: f64) -> Result<f64> {
        let v = self
            .given
            .iter()
            .rev()
            .find(|(k, _)| *k == name)
            .map_or(default, |&(_, v)| v);
        if !v.is_finite() {
            return Err(invalid!(
                "{}: parameter {name} must be finite, got {v}",
                self.kind
            ));
        }
        Ok(v)
    }
    fn int(&self, name: &str, default: u32) -> Result<u32> {
        let v = self.real(name, f64::from(default))?;
        if v.fract() != 0.0 || v < 0.0 || v > f64::from(u32::MAX) {
            return Err(invalid!(
                "{}: parameter {name} must be a non-negative integer, got {v}",
                self.kind
            ));
        }
        Ok(v as u32)
    }
    fn check_names(&self) -> Result<()> {
        if let Some((k, _)) = self.given.iter().find(|(k, _)| !self.allowed.contains(k)) {
            return Err(invalid!(
                "mesh kind {:?} has no parameter {k:?} (it takes: {})",
                self.kind,
                self.allowed.join(", ")
            ));
        }
        Ok(())
    }
}

/// A built-in mesh by name ([`KINDS`]) with named parameters (missing ones take the
/// defaults in the module table; integers are given as integral floats).
pub fn generate(kind: &str, params: &[(&str, f64)]) -> Result<(Mesh, MeshReport)> {
    let allowed: &'static [&'static str] = match kind {
        "uv_sphere" => &["rings", "segments"],
        "icosphere" | "faceted" | "flat_mirror" => &["subdivisions"],
        "torus" => &["major", "minor", "rings", "segments"],
        "bowl" => &["rings", "segments", "thickness"],
        _ => {
            return Err(invalid!(
                "unknown mesh kind {kind:?}; choose from {}",
                KINDS.join(", ")
            ))
        }
    };
    let p = Params {
        kind,
        given: params,
        allowed,
    };
    p.check_names()?;
    match kind {
        "uv_sphere" => uv_sphere(p.int("rings", 32)?, p.int("segments", 64)?),
        "icosphere" => icosphere(p.int("subdivisions", 3)?),
        "faceted" => faceted(p.int("subdivisions", 0)?),
        "flat_mirror" => flat_mirror(p.int("subdivisions", 1)?),
        "torus" => torus(
            p.real("major", 0.7)?,
            p.real("minor", 0.3)?,
            p.int("rings", 48)?,
            p.int("segments", 24)?,
        ),
        _ => bowl(
            p.int("rings", 16)?,
            p.int("segments", 64)?,
            p.real("thickness", 0.1)?,
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f64v(v: [f32; 3]) -> [f64; 3] {
        v.map(f64::from)
    }
    fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }

    /// Every undirected edge (vertices identified by position bits, so split vertices weld)
    /// used by exactly two triangles, once in each direction (closed and consistently wound).
    fn assert_watertight(name: &str, m: &Mesh) {
        let key = |i: u32| m.positions[i as usize].map(f32::to_bits);
        let mut directed: HashMap<([u32; 3], [u32; 3]), usize> = HashMap::new();
        for t in &m.triangles {
            for e in 0..3 {
                *directed
                    .entry((key(t[e]), key(t[(e + 1) % 3])))
                    .or_default() += 1;
            }
        }
        for (&(a, b), &n) in &directed {
            assert_eq!(n, 1, "{name}: directed edge used {n} times");
            assert_eq!(
                directed.get(&(b, a)),
                Some(&1),
                "{name}: edge {a:?}-{b:?} is open"
            );
        }
    }

    /// Unit normals, and every triangle's winding (face normal) on the side of its vertex
    /// normals.
    fn assert_normals_match_winding(name: &str, m: &Mesh) {
        for n in &m.normals {
            // Unit to f32 rounding: the gate normalises in f64 and rounds each component.
            assert!(
                (dot(f64v(*n), f64v(*n)).sqrt() - 1.0).abs() < 1e-6,
                "{name}: {n:?}"
            );
        }
        for t in &m.triangles {
            let [a, b, c] = t.map(|i| f64v(m.positions[i as usize]));
            let f = cross(sub(b, a), sub(c, a));
            for &i in t {
                assert!(
                    dot(f, f64v(m.normals[i as usize])) > 0.0,
                    "{name}: triangle {t:?}"
                );
            }
        }
    }

    #[test]
    fn counts_are_as_documented() {
        type Case<'a> = (&'a str, &'a [(&'a str, f64)], usize, usize);
        let cases: [Case; 7] = [
            (
                "uv_sphere",
                &[("rings", 5.0), ("segments", 7.0)],
                7 * 4 + 2,
                2 * 7 * 4,
            ),
            ("icosphere", &[("subdivisions", 2.0)], 10 * 16 + 2, 20 * 16),
            ("faceted", &[("subdivisions", 1.0)], 60 * 4, 20 * 4),
            ("torus", &[("rings", 9.0), ("segments", 5.0)], 45, 90),
            (
                "bowl",
                &[("rings", 3.0), ("segments", 8.0)],
                2 * 24 + 16 + 2,
                4 * 24,
            ),
            (
                "bowl",
                &[("rings", 1.0), ("segments", 3.0)],
                2 * 3 + 6 + 2,
                4 * 3,
            ),
            ("flat_mirror", &[("subdivisions", 3.0)], 16, 18),
        ];
        for (kind, params, nv, nt) in cases {
            let (m, r) = generate(kind, params).unwrap();
            assert_eq!(
                (m.positions.len(), m.triangles.len()),
                (nv, nt),
                "{kind} {params:?}"
            );
            assert_eq!(r, MeshReport::default(), "{kind}: the gate changed nothing");
        }
    }

    #[test]
    fn every_kind_has_unit_normals_matching_its_winding_and_closed_ones_are_watertight() {
        for kind in KINDS {
            let (m, _) = generate(kind, &[]).unwrap();
            assert_normals_match_winding(kind, &m);
            if kind != "flat_mirror" {
                assert_watertight(kind, &m);
            }
            assert_eq!(generate(kind, &[]).unwrap().0, m, "{kind} is deterministic");
        }
        // Coarse tessellations too (the fans and single bands are the edge cases).
        for (kind, p) in [
            ("uv_sphere", [("rings", 2.0), ("segments", 3.0)]),
            ("bowl", [("rings", 1.0), ("segments", 3.0)]),
            ("torus", [("rings", 3.0), ("segments", 3.0)]),
        ] {
            let (m, _) = generate(kind, &p).unwrap();
            assert_normals_match_winding(kind, &m);
            assert_watertight(kind, &m);
        }
        let (m, _) = flat_mirror(4).unwrap();
        assert_normals_match_winding("flat_mirror", &m);
        assert!(m.normals.iter().all(|n| *n == [0.0, 0.0, 1.0]));
        assert!(m
            .positions
            .iter()
            .all(|p| p[2] == 0.0 && p[0].abs() <= 1.0 && p[1].abs() <= 1.0));
    }

    #[test]
    fn normals_point_outward_and_the_bowl_inside_inward() {
        for kind in ["uv_sphere", "icosphere", "faceted"] {
            let (m, _) = generate(kind, &[]).unwrap();
            for (p, n) in m.positions.iter().zip(&m.normals) {
                assert!(dot(f64v(*p), f64v(*n)) > 0.5, "{kind}: {p:?} {n:?}");
            }
        }
        let (m, _) = generate("icosphere", &[("subdivisions", 4.0)]).unwrap();
        for (p, n) in m.positions.iter().zip(&m.normals) {
            // On the unit sphere to f32 rounding of each component (|error| ≤ 2^-24 each,
            // so the length is within ~1e-7); the normal is the position, to the same level.
            assert!((dot(f64v(*p), f64v(*p)).sqrt() - 1.0).abs() < 2e-7, "{p:?}");
            assert!(
                (0..3).all(|k| (p[k] - n[k]).abs() <= 2.0 * f32::EPSILON),
                "{p:?} {n:?}"
            );
        }
        let (m, _) = torus(0.7, 0.3, 16, 8).unwrap();
        for (p, n) in m.positions.iter().zip(&m.normals) {
            let p = f64v(*p);
            let rho = p[0].hypot(p[2]);
            let c = [p[0] / rho * 0.7, 0.0, p[2] / rho * 0.7];
            let d = sub(p, c);
            assert!((dot(d, d).sqrt() - 0.3).abs() < 1e-6);
            assert!(
                dot(d, f64v(*n)) > 0.29,
                "torus normal points out of the tube"
            );
        }
        let (m, _) = bowl(8, 16, 0.2).unwrap();
        let (mut outer, mut inner, mut rim) = (0, 0, 0);
        for (p, n) in m.positions.iter().zip(&m.normals) {
            let (p, n) = (f64v(*p), f64v(*n));
            assert!(p[1] <= 1e-7, "bowl is below its rim plane");
            let r = dot(p, p).sqrt();
            if n == [0.0, 1.0, 0.0] && p[1].abs() < 1e-7 {
                rim += 1;
            } else if (r - 1.0).abs() < 1e-6 {
                assert!(dot(p, n) > 0.99);
                outer += 1;
            } else {
                assert!((r - 0.8).abs() < 1e-6);
                assert!(dot(p, n) < -0.79, "the inner side faces the centre");
                inner += 1;
            }
        }
        assert_eq!((outer, inner, rim), (8 * 16 + 1, 8 * 16 + 1, 32));
    }

    #[test]
    fn bad_names_and_parameters_are_clear_errors() {
        let msg = |r: Result<(Mesh, MeshReport)>| r.unwrap_err().to_string();
        assert!(msg(generate("cube", &[])).contains("unknown mesh kind \"cube\""));
        let m = msg(generate("torus", &[("radius", 1.0)]));
        assert!(m.contains("\"radius\"") && m.contains("major"), "{m}");
        assert!(msg(generate("icosphere", &[("subdivisions", 1.5)])).contains("integer"));
        assert!(msg(generate("icosphere", &[("subdivisions", 11.0)])).contains("0..=10"));
        assert!(msg(generate("uv_sphere", &[("rings", 1.0)])).contains("rings"));
        assert!(msg(generate("torus", &[("minor", 0.8)])).contains("minor < major"));
        assert!(msg(generate("bowl", &[("thickness", 1.0)])).contains("thickness"));
        assert!(msg(generate("flat_mirror", &[("subdivisions", f64::NAN)])).contains("finite"));
        assert!(matches!(
            generate("uv_sphere", &[("rings", 1e6), ("segments", 1e6)]),
            Err(Error::TooLarge(_))
        ));
    }
}
