//! Ray casting against a triangle [`Mesh`]: a bounding-volume hierarchy built with a binned
//! surface-area heuristic over a flat node array, and a watertight ray–triangle test.
//!
//! **Triangle test** (Woop, Benthin and Wald, "Watertight ray/triangle intersection", JCGT
//! 2013), in f64 on the mesh's f32 vertices: the ray is made the +z axis of a sheared frame,
//! each vertex is transformed the same way wherever it appears, and the three 2-D edge
//! functions `U, V, W` are evaluated as `a·b − c·d` products. For an edge shared by two
//! triangles (by index, or by equal positions of split vertices) the two triangles compute the
//! same function with the operands swapped, which in floating point gives exactly the
//! negated value. **Edge rule:** a ray hits when `U, V, W` are all ≥ 0 or all ≤ 0 (both
//! facings, zero included), so a ray exactly through a shared edge or vertex hits every
//! triangle there (at equal `t`) and never passes between them; `U + V + W = 0` (the ray in
//! the triangle's plane) is a miss. Barycentrics are `(U, V, W) / (U + V + W)`.
//!
//! **Nearest hit:** the smallest `t` in `(t_min, t_max)`; on an exact tie the first
//! triangle found keeps the hit. Rays with a zero or non-finite direction, a non-finite
//! origin, or an empty interval hit nothing.
//!
//! **Boxes** are the exact f32 bounds of their triangles; the slab test in f64 widens the
//! exit distance by `2·γ₃` (Ize, "Robust BVH ray traversal", JCGT 2013), so rounding cannot
//! cull a box the ray enters.

use crate::geometry::mesh::Mesh;
use crate::geometry::shape::{Hit, Shape};
use glam::DVec3;
use rayon::prelude::*;

/// Triangles per leaf at most, unless their centroids coincide.
const MAX_LEAF: usize = 8;
/// SAH bins per split.
const BINS: usize = 16;
/// The cost of visiting a node, relative to one triangle test.
const TRAVERSAL_COST: f64 = 1.0;

#[derive(Clone, Copy, Debug)]
struct Node {
    min: [f32; 3],
    max: [f32; 3],
    /// Interior: the left child (the right one follows it). Leaf: the first triangle.
    first: u32,
    /// 0 for an interior node, else the number of triangles.
    count: u32,
}

/// A BVH over a mesh it owns.
#[derive(Clone, Debug)]
pub struct Bvh {
    mesh: Mesh,
    nodes: Vec<Node>,
    /// Triangle vertices in leaf order (copied for locality).
    verts: Vec<[[f32; 3]; 3]>,
    /// The index into `mesh.triangles` of each entry of `verts`.
    prims: Vec<u32>,
}

#[derive(Clone, Copy)]
struct Aabb {
    min: [f32; 3],
    max: [f32; 3],
}

impl Aabb {
    const EMPTY: Aabb = Aabb {
        min: [f32::INFINITY; 3],
        max: [f32::NEG_INFINITY; 3],
    };
    fn grow(&mut self, o: &Aabb) {
        for k in 0..3 {
            self.min[k] = self.min[k].min(o.min[k]);
            self.max[k] = self.max[k].max(o.max[k]);
        }
    }
    fn grow_point(&mut self, p: [f32; 3]) {
        for k in 0..3 {
            self.min[k] = self.min[k].min(p[k]);
            self.max[k] = self.max[k].max(p[k]);
        }
    }
    /// Half the surface area (the SAH only compares ratios).
    fn half_area(&self) -> f64 {
        if self.min[0] > self.max[0] {
            return 0.0;
        }
        let d: [f64; 3] = std::array::from_fn(|k| f64::from(self.max[k]) - f64::from(self.min[k]));
        d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
    }
}

/// The per-ray constants of the watertight test and the slab test.
struct Ray {
    o: [f64; 3],
    inv: [f64; 3],
    k: [usize; 3],
    s: [f64; 3],
}

impl Ray {
    fn new(o: DVec3, d: DVec3) -> Option<Ray> {
        if !(o.is_finite() && d.is_finite()) || d == DVec3::ZERO {
            return None;
        }
        let (o, d) = (o.to_array(), d.to_array());
        let a = d.map(f64::abs);
        let kz = if a[0] >= a[1] && a[0] >= a[2] {
            0
        } else if a[1] >= a[2] {
            1
        } else {
            2
        };
        let mut kx = (kz + 1) % 3;
        let mut ky = (kx + 1) % 3;
        // Keep the winding (the sign of U, V, W) independent of the direction's sign.
        if d[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        Some(Ray {
            o,
            inv: d.map(|c| 1.0 / c),
            k: [kx, ky, kz],
            s: [d[kx] / d[kz], d[ky] / d[kz], 1.0 / d[kz]],
        })
    }

    /// Entry distance into `b` if the ray overlaps it within `(t_min, t_max)`.
    fn slab(&self, min: &[f32; 3], max: &[f32; 3], t_min: f64, t_max: f64) -> Option<f64> {
        // 1 + 2·γ₃ with γ₃ = 3u/(1 − 3u), u = 2⁻⁵³.
        const WIDEN: f64 =
            1.0 + 2.0 * (3.0 * f64::EPSILON / 2.0) / (1.0 - 3.0 * f64::EPSILON / 2.0);
        let (mut lo, mut hi) = (t_min, t_max);
        for k in 0..3 {
            let t0 = (f64::from(min[k]) - self.o[k]) * self.inv[k];
            let t1 = (f64::from(max[k]) - self.o[k]) * self.inv[k];
            // A NaN is 0·∞: a zero direction component with the origin on a slab plane, so
            // the ray lies in the (closed) slab and this axis constrains nothing.
            if t0.is_nan() || t1.is_nan() {
                continue;
            }
            lo = lo.max(t0.min(t1));
            hi = hi.min(t0.max(t1) * WIDEN);
        }
        (lo <= hi).then_some(lo)
    }

    /// The watertight test: `(t, b1, b2)` when the ray meets the triangle in `(t_min, t_max)`.
    #[inline]
    fn triangle(&self, tri: &[[f32; 3]; 3], t_min: f64, t_max: f64) -> Option<(f64, f64, f64)> {
        let [kx, ky, kz] = self.k;
        let [sx, sy, sz] = self.s;
        let rel = |p: [f32; 3]| {
            let q = [0, 1, 2].map(|k| f64::from(p[k]) - self.o[k]);
            [q[kx] - sx * q[kz], q[ky] - sy * q[kz], sz * q[kz]]
        };
        let [a, b, c] = tri.map(rel);
        let u = c[0] * b[1] - c[1] * b[0];
        let v = a[0] * c[1] - a[1] * c[0];
        let w = b[0] * a[1] - b[1] * a[0];
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v + w;
        if det == 0.0 {
            return None;
        }
        let t = (u * a[2] + v * b[2] + w * c[2]) / det;
        (t > t_min && t < t_max).then_some((t, v / det, w / det))
    }
}

impl Bvh {
    /// Builds the hierarchy (binned SAH, single-threaded, O(n log n)).
    pub fn new(mesh: Mesh) -> Bvh {
        let n = mesh.triangles.len();
        let tri_verts = |i: usize| mesh.triangles[i].map(|v| mesh.positions[v as usize]);
        let boxes: Vec<Aabb> = (0..n)
            .map(|i| {
                let mut b = Aabb::EMPTY;
                for p in tri_verts(i) {
                    b.grow_point(p);
                }
                b
            })
            .collect();
        let centroids: Vec<[f32; 3]> = boxes
            .iter()
            .map(|b| std::array::from_fn(|k| 0.5 * b.min[k] + 0.5 * b.max[k]))
            .collect();
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut nodes = Vec::with_capacity(2 * n.max(1));
        nodes.push(Node {
            min: [0.0; 3],
            max: [0.0; 3],
            first: 0,
            count: 0,
        });
        // (node index, start, end) still to split.
        let mut todo = vec![(0_usize, 0_usize, n)];
        while let Some((ni, start, end)) = todo.pop() {
            let mut bounds = Aabb::EMPTY;
            let mut cb = Aabb::EMPTY;
            for &i in &order[start..end] {
                bounds.grow(&boxes[i as usize]);
                cb.grow_point(centroids[i as usize]);
            }
            nodes[ni].min = bounds.min;
            nodes[ni].max = bounds.max;
            let count = end - start;
            let split = if count <= 2 {
                None
            } else {
                best_split(
                    &order[start..end],
                    &boxes,
                    &centroids,
                    &cb,
                    bounds.half_area(),
                )
            };
            let mid = match split {
                Some((axis, pos)) => {
                    let slice = &mut order[start..end];
                    let mut l = 0;
                    for r in 0..slice.len() {
                        if bin_of(centroids[slice[r] as usize][axis], &cb, axis) < pos {
                            slice.swap(l, r);
                            l += 1;
                        }
                    }
                    Some(start + l)
                }
                // Too many triangles with coincident centroids for one leaf: halve by index.
                None if count > 4 * MAX_LEAF => Some(start + count / 2),
                None => None,
            };
            match mid {
                Some(m) if m > start && m < end => {
                    let left = nodes.len();
                    for _ in 0..2 {
                        nodes.push(Node {
                            min: [0.0; 3],
                            max: [0.0; 3],
                            first: 0,
                            count: 0,
                        });
                    }
                    nodes[ni].first = left as u32;
                    todo.push((left, start, m));
                    todo.push((left + 1, m, end));
                }
                _ => {
                    nodes[ni].first = start as u32;
                    nodes[ni].count = count as u32;
                }
            }
        }
        let verts = order.iter().map(|&i| tri_verts(i as usize)).collect();
        Bvh {
            mesh,
            nodes,
            verts,
            prims: order,
        }
    }

    /// The mesh this BVH was built over.
    pub fn mesh(&self) -> &Mesh {
        &self.mesh
    }

    /// The number of nodes (interior and leaves).
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// Intersects many rays in parallel: `origins[i] + t·dirs[i]` over `(0, ∞)`.
    pub fn intersect_many(&self, origins: &[DVec3], dirs: &[DVec3]) -> Vec<Option<Hit>> {
        origins
            .par_iter()
            .zip(dirs.par_iter())
            .map(|(&o, &d)| self.intersect(o, d, 0.0, f64::INFINITY))
            .collect()
    }
}

/// The SAH bin of a centroid coordinate along `axis` of the centroid bounds `cb`.
fn bin_of(c: f32, cb: &Aabb, axis: usize) -> usize {
    let (lo, hi) = (f64::from(cb.min[axis]), f64::from(cb.max[axis]));
    let b = ((f64::from(c) - lo) / (hi - lo) * BINS as f64) as usize;
    b.min(BINS - 1)
}

/// The best binned-SAH split `(axis, first bin of the right side)`, or `None` when a leaf is
/// cheaper (and small enough) or the centroids coincide.
fn best_split(
    idx: &[u32],
    boxes: &[Aabb],
    centroids: &[[f32; 3]],
    cb: &Aabb,
    parent_area: f64,
) -> Option<(usize, usize)> {
    let mut best: Option<(f64, usize, usize)> = None;
    for axis in 0..3 {
        if !(cb.max[axis] > cb.min[axis]) {
            continue;
        }
        let mut bins = [(Aabb::EMPTY, 0_usize); BINS];
        for &i in idx {
            let b = &mut bins[bin_of(centroids[i as usize][axis], cb, axis)];
            b.0.grow(&boxes[i as usize]);
            b.1 += 1;
        }
        // Right-to-left sweep for the right sides' areas and counts.
        let mut right = [(0.0, 0_usize); BINS];
        let (mut acc, mut cnt) = (Aabb::EMPTY, 0);
        for k in (1..BINS).rev() {
            acc.grow(&bins[k].0);
            cnt += bins[k].1;
            right[k] = (acc.half_area(), cnt);
        }
        let (mut acc, mut cnt) = (Aabb::EMPTY, 0);
        for k in 1..BINS {
            acc.grow(&bins[k - 1].0);
            cnt += bins[k - 1].1;
            let (ra, rc) = right[k];
            if cnt == 0 || rc == 0 {
                continue;
            }
            let cost = acc.half_area() * cnt as f64 + ra * rc as f64;
            if best.is_none_or(|b| cost < b.0) {
                best = Some((cost, axis, k));
            }
        }
    }
    let (cost, axis, k) = best?;
    let n = idx.len();
    let split_cost = TRAVERSAL_COST + cost / parent_area.max(f64::MIN_POSITIVE);
    if split_cost >= n as f64 && n <= MAX_LEAF {
        return None;
    }
    Some((axis, k))
}

impl Shape for Bvh {
    fn intersect(&self, origin: DVec3, dir: DVec3, t_min: f64, t_max: f64) -> Option<Hit> {
        let ray = Ray::new(origin, dir)?;
        if !(t_min < t_max) || self.nodes.is_empty() {
            return None;
        }
        let mut best: Option<(u32, f64, f64, f64)> = None;
        let mut t_far = t_max;
        let root = &self.nodes[0];
        ray.slab(&root.min, &root.max, t_min, t_far)?;
        let mut stack = [0_u32; 64];
        let mut sp = 1;
        while sp > 0 {
            sp -= 1;
            let node = &self.nodes[stack[sp] as usize];
            if node.count > 0 {
                let first = node.first as usize;
                for i in first..first + node.count as usize {
                    if let Some((t, b1, b2)) = ray.triangle(&self.verts[i], t_min, t_far) {
                        t_far = t;
                        best = Some((self.prims[i], t, b1, b2));
                    }
                }
                continue;
            }
            let (l, r) = (node.first, node.first + 1);
            let hit = |c: u32| {
                let n = &self.nodes[c as usize];
                ray.slab(&n.min, &n.max, t_min, t_far)
            };
            match (hit(l), hit(r)) {
                (Some(tl), Some(tr)) => {
                    let (near, far) = if tl <= tr { (l, r) } else { (r, l) };
                    stack[sp] = far;
                    stack[sp + 1] = near;
                    sp += 2;
                }
                (Some(_), None) => {
                    stack[sp] = l;
                    sp += 1;
                }
                (None, Some(_)) => {
                    stack[sp] = r;
                    sp += 1;
                }
                (None, None) => {}
            }
        }
        best.map(|(prim, t, b1, b2)| hit_record(&self.mesh, origin, dir, prim, t, b1, b2))
    }
}

/// The nearest hit by testing every triangle in index order, with the same triangle test
/// and tie rule as the BVH (a reference for tests and tiny meshes).
pub fn intersect_brute(
    mesh: &Mesh,
    origin: DVec3,
    dir: DVec3,
    t_min: f64,
    t_max: f64,
) -> Option<Hit> {
    let ray = Ray::new(origin, dir)?;
    if !(t_min < t_max) {
        return None;
    }
    let mut best = None;
    let mut t_far = t_max;
    for (i, t) in mesh.triangles.iter().enumerate() {
        let tri = t.map(|v| mesh.positions[v as usize]);
        if let Some((t, b1, b2)) = ray.triangle(&tri, t_min, t_far) {
            t_far = t;
            best = Some((i as u32, t, b1, b2));
        }
    }
    let (prim, t, b1, b2) = best?;
    Some(hit_record(mesh, origin, dir, prim, t, b1, b2))
}

/// The hit record of triangle `prim` at `(t, b1, b2)`: the vertex normals interpolated with
/// the barycentrics and normalised (where they cancel exactly, the winding's face normal).
fn hit_record(m: &Mesh, o: DVec3, d: DVec3, prim: u32, t: f64, b1: f64, b2: f64) -> Hit {
    let tri = m.triangles[prim as usize];
    let nv = tri.map(|v| DVec3::from(m.normals[v as usize].map(f64::from)));
    let mut n = nv[0] * (1.0 - b1 - b2) + nv[1] * b1 + nv[2] * b2;
    if n.length_squared() == 0.0 || !n.is_finite() {
        let p = tri.map(|v| DVec3::from(m.positions[v as usize].map(f64::from)));
        n = (p[1] - p[0]).cross(p[2] - p[0]);
    }
    Hit {
        t,
        position: o + t * d,
        normal: n.normalize(),
        prim,
        bary: [b1, b2],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::gen;

    /// splitmix64: a small deterministic generator for test rays.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1_u64 << 53) as f64
        }
        fn unit(&mut self) -> DVec3 {
            loop {
                let v = DVec3::new(self.next(), self.next(), self.next()) * 2.0 - 1.0;
                let l = v.length_squared();
                if l > 1e-6 && l <= 1.0 {
                    return v / l.sqrt();
                }
            }
        }
    }

    /// Rays from a sphere of radius 3 towards random points within radius 1.2 (most hit,
    /// some miss, some graze).
    fn rays(rng: &mut Rng, n: usize) -> Vec<(DVec3, DVec3)> {
        (0..n)
            .map(|_| {
                let o = rng.unit() * 3.0;
                let target = rng.unit() * 1.2 * rng.next().cbrt();
                (o, (target - o).normalize())
            })
            .collect()
    }

    /// An independent reference: Möller–Trumbore in f64, nearest over all triangles, with
    /// barycentrics (b1, b2) of vertices 1 and 2.
    fn moller_trumbore(m: &Mesh, o: DVec3, d: DVec3) -> Option<(u32, f64, f64, f64)> {
        let mut best: Option<(u32, f64, f64, f64)> = None;
        for (i, t) in m.triangles.iter().enumerate() {
            let [a, b, c] = t.map(|v| DVec3::from(m.positions[v as usize].map(f64::from)));
            let (e1, e2) = (b - a, c - a);
            let p = d.cross(e2);
            let det = e1.dot(p);
            if det == 0.0 {
                continue;
            }
            let s = o - a;
            let u = s.dot(p) / det;
            let q = s.cross(e1);
            let v = d.dot(q) / det;
            let t = e2.dot(q) / det;
            if u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0 && best.is_none_or(|h| t < h.1) {
                best = Some((i as u32, t, u, v));
            }
        }
        best
    }

    fn meshes() -> Vec<(&'static str, Mesh)> {
        let g = |k: &str, p: &[(&str, f64)]| gen::generate(k, p).unwrap().0;
        vec![
            ("icosphere", g("icosphere", &[("subdivisions", 3.0)])),
            (
                "uv_sphere",
                g("uv_sphere", &[("rings", 12.0), ("segments", 24.0)]),
            ),
            ("torus", g("torus", &[])),
            ("bowl", g("bowl", &[("rings", 8.0), ("segments", 32.0)])),
            ("faceted", g("faceted", &[("subdivisions", 1.0)])),
            ("flat_mirror", g("flat_mirror", &[("subdivisions", 5.0)])),
        ]
    }

    #[test]
    fn bvh_equals_brute_force_with_the_same_test_exactly() {
        let mut rng = Rng(1);
        for (name, m) in meshes() {
            let bvh = Bvh::new(m.clone());
            for (o, d) in rays(&mut rng, 2000) {
                let a = bvh.intersect(o, d, 0.0, f64::INFINITY);
                let b = intersect_brute(&m, o, d, 0.0, f64::INFINITY);
                match (a, b) {
                    (None, None) => {}
                    // Same triangle test on the same data: t is bit-identical; the prim can
                    // differ only on an exact tie (a ray through a shared edge).
                    (Some(a), Some(b)) => {
                        assert_eq!(a.t, b.t, "{name}");
                        if a.prim != b.prim {
                            let near_edge = |h: &Hit| {
                                let w = [1.0 - h.bary[0] - h.bary[1], h.bary[0], h.bary[1]];
                                w.iter().any(|x| x.abs() < 1e-12)
                            };
                            assert!(near_edge(&a) && near_edge(&b), "{name}: {a:?} {b:?}");
                        }
                    }
                    _ => panic!("{name}: bvh {a:?} vs brute force {b:?}"),
                }
            }
        }
    }

    #[test]
    fn bvh_agrees_with_an_independent_moller_trumbore() {
        let mut rng = Rng(2);
        let (mut hits, mut edge_cases) = (0, 0);
        for (name, m) in meshes() {
            let bvh = Bvh::new(m.clone());
            for (o, d) in rays(&mut rng, 2000) {
                let a = bvh.intersect(o, d, 0.0, f64::INFINITY);
                let b = moller_trumbore(&m, o, d);
                // Two formulas in f64 on the same f32 vertices: each rounds at ~1e-16 of the
                // scene size; dividing by the hit's cosine (≥ ~1e-3 for all but a vanishing
                // fraction of random rays) leaves t agreeing to well under 1e-12 relative.
                // Hit/miss and prim may disagree only within rounding of an edge, where
                // Möller–Trumbore (not watertight) and the edge-function test can differ.
                let on_edge = |w: [f64; 3]| w.iter().any(|x| x.abs() < 1e-9);
                match (a, b) {
                    (None, None) => {}
                    (Some(h), Some((prim, t, u, v))) => {
                        hits += 1;
                        assert!((h.t - t).abs() <= 1e-12 * t, "{name}: t {} vs {t}", h.t);
                        if h.prim == prim {
                            assert!((h.bary[0] - u).abs() < 1e-9 && (h.bary[1] - v).abs() < 1e-9);
                        } else {
                            edge_cases += 1;
                            assert!(
                                on_edge([1.0 - u - v, u, v]),
                                "{name}: prim {} vs {prim}",
                                h.prim
                            );
                        }
                    }
                    (Some(h), None) => {
                        edge_cases += 1;
                        let w = [1.0 - h.bary[0] - h.bary[1], h.bary[0], h.bary[1]];
                        assert!(on_edge(w), "{name}: brute force misses {h:?}");
                    }
                    (None, Some(b)) => panic!("{name}: the BVH misses {b:?}"),
                }
            }
        }
        assert!(hits > 5000, "the rays must mostly hit ({hits})");
        assert!(
            edge_cases <= 3,
            "{edge_cases} edge cases: random rays rarely graze edges"
        );
    }

    #[test]
    fn rays_through_shared_edges_and_vertices_never_fall_through() {
        // Closed meshes: a ray from inside, or from outside aimed at the centre, through a
        // vertex or an edge midpoint, must hit (the line passes through the shared feature
        // to within rounding, exactly the case a non-watertight test can drop).
        for (name, m) in meshes()
            .into_iter()
            .filter(|(n, _)| *n != "flat_mirror" && *n != "bowl")
        {
            let bvh = Bvh::new(m.clone());
            let p = |i: u32| DVec3::from(m.positions[i as usize].map(f64::from));
            let mut targets: Vec<DVec3> = (0..m.positions.len() as u32).map(p).collect();
            for t in &m.triangles {
                for e in 0..3 {
                    targets.push((p(t[e]) + p(t[(e + 1) % 3])) * 0.5);
                }
            }
            let centre = DVec3::ZERO;
            for x in targets {
                // The torus's centre is outside it: go through the tube's centre circle.
                let inside = if name == "torus" {
                    DVec3::new(x.x, 0.0, x.z).normalize() * 0.7
                } else {
                    centre
                };
                let d = (x - inside).normalize();
                assert!(
                    bvh.intersect(inside, d, 0.0, f64::INFINITY).is_some(),
                    "{name}: {x}"
                );
                let o = inside + d * 5.0;
                assert!(
                    bvh.intersect(o, -d, 0.0, f64::INFINITY).is_some(),
                    "{name}: {x}"
                );
            }
        }
        // The grid of the flat mirror, hit straight on exactly at its vertices and edges:
        // the edge functions there are exactly zero.
        let m = gen::flat_mirror(8).unwrap().0;
        let bvh = Bvh::new(m);
        // Interior points only: the mesh's outer boundary is a true edge a ray may miss.
        for i in 1..32 {
            for j in 1..32 {
                let (x, y) = (f64::from(i) / 16.0 - 1.0, f64::from(j) / 16.0 - 1.0);
                for d in [DVec3::NEG_Z, DVec3::new(0.3, -0.2, -1.0).normalize()] {
                    let o = DVec3::new(x, y, 0.0) - d * 2.0;
                    let h = bvh.intersect(o, d, 0.0, f64::INFINITY);
                    assert!(h.is_some(), "flat mirror at ({x}, {y}) along {d}");
                }
            }
        }
    }

    #[test]
    fn interval_and_hit_fields() {
        let bvh = Bvh::new(gen::icosphere(4).unwrap().0);
        let (o, d) = (DVec3::new(0.1, 0.2, 5.0), DVec3::NEG_Z);
        let front = bvh.intersect(o, d, 0.0, f64::INFINITY).unwrap();
        // The icosphere's faces lie inside the unit sphere by at most 1 − cos(edge/2) ≈ 1e-3.
        assert!((front.t - (5.0 - (1.0 - 0.05_f64).sqrt())).abs() < 2e-3);
        let back = bvh.intersect(o, d, front.t, f64::INFINITY).unwrap();
        assert!(back.t > front.t + 1.5 && back.position.z < 0.0);
        assert!(
            bvh.intersect(o, d, 0.0, front.t).is_none(),
            "t_max is exclusive"
        );
        assert!(bvh.intersect(o, d, 0.0, 3.0).is_none());
        assert!(bvh.intersect(o, d, 7.0, 9.0).is_none());
        assert!(bvh.intersect(o, d, 1.0, 1.0).is_none());
        for h in [front, back] {
            assert!((h.normal.length() - 1.0).abs() < 1e-12);
            // Smooth normals on a sphere: the interpolated normal is the radial direction to
            // within the tessellation (subdivision 4: vertex spacing ~0.08 rad).
            assert!(h.normal.dot(h.position.normalize()) > 0.999);
            let w = [1.0 - h.bary[0] - h.bary[1], h.bary[0], h.bary[1]];
            assert!(w.iter().all(|x| (0.0..=1.0).contains(x)));
            let tri = bvh.mesh().triangles[h.prim as usize];
            let p = tri.map(|v| DVec3::from(bvh.mesh().positions[v as usize].map(f64::from)));
            let interp = p[0] * w[0] + p[1] * w[1] + p[2] * w[2];
            assert!(
                (interp - h.position).length() < 1e-12,
                "barycentrics locate the hit"
            );
        }
    }

    #[test]
    fn degenerate_rays_hit_nothing() {
        let bvh = Bvh::new(gen::icosphere(1).unwrap().0);
        let o = DVec3::new(0.0, 0.0, 3.0);
        for d in [
            DVec3::ZERO,
            DVec3::new(f64::NAN, 0.0, -1.0),
            DVec3::new(0.0, f64::INFINITY, -1.0),
        ] {
            assert!(bvh.intersect(o, d, 0.0, f64::INFINITY).is_none(), "{d}");
        }
        for o in [
            DVec3::new(f64::NAN, 0.0, 3.0),
            DVec3::new(0.0, 0.0, f64::INFINITY),
        ] {
            assert!(bvh.intersect(o, DVec3::NEG_Z, 0.0, f64::INFINITY).is_none());
        }
        assert!(bvh
            .intersect(o, DVec3::NEG_Z, f64::NAN, f64::INFINITY)
            .is_none());
        // Axis-aligned rays (zero direction components) still work.
        assert!(bvh.intersect(o, DVec3::NEG_Z, 0.0, f64::INFINITY).is_some());
    }

    /// `cargo test --release --lib bvh::tests::speed -- --ignored --nocapture`: build time
    /// and single-thread rays/s on UV spheres of 1k to 1M triangles.
    #[test]
    #[ignore = "benchmark: prints a table, takes ~a minute"]
    fn speed() {
        println!("| triangles | nodes | build (s) | rays/s (1 thread) | ns/ray |");
        println!("|---:|---:|---:|---:|---:|");
        let mut ns = Vec::new();
        for n in [16_u32, 50, 158, 500] {
            let m = gen::uv_sphere(n, 2 * n).unwrap().0;
            let tris = m.triangles.len();
            let t0 = std::time::Instant::now();
            let bvh = Bvh::new(m);
            let build = t0.elapsed().as_secs_f64();
            let rs = rays(&mut Rng(7), 200_000);
            let t0 = std::time::Instant::now();
            let mut hits = 0;
            for &(o, d) in &rs {
                hits += usize::from(bvh.intersect(o, d, 0.0, f64::INFINITY).is_some());
            }
            let dt = t0.elapsed().as_secs_f64();
            assert!(hits > rs.len() / 2);
            let per = dt / rs.len() as f64 * 1e9;
            ns.push(per);
            println!(
                "| {tris} | {} | {build:.3} | {:.3e} | {per:.0} |",
                bvh.node_count(),
                rs.len() as f64 / dt
            );
        }
        // 1000× the triangles: a linear cost would be ~1000×; the BVH's is logarithmic.
        let ratio = ns[3] / ns[0];
        println!("ns/ray 1M / 1k = {ratio:.2}");
        assert!(ratio < 30.0, "cost per ray grows sub-linearly ({ratio})");
    }
}
