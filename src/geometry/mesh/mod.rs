//! Triangle meshes with vertex normals, as the reflection renderer and Mitsuba (`mi.Mesh`)
//! both take them: `f32` positions and normals (Mitsuba's storage precision), `u32` vertex
//! indices, counter-clockwise triangles seen from the side the normals face.
//!
//! [`Mesh::new`] is the one gate for every source (files, generators, Python): it rejects
//! what cannot be a mesh (out-of-range indices, wrong lengths) with a clear error, drops
//! degenerate (zero-area) and non-finite triangles and counts them, and computes
//! area-weighted vertex normals when none are given — each recorded in a [`MeshReport`].

pub mod bvh;
pub mod files;
pub mod gen;
pub mod obj;
pub mod ply;

use crate::error::{invalid, Result};

/// A validated triangle mesh.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals, one per position.
    pub normals: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

/// What [`Mesh::new`] changed to make its input a valid mesh.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MeshReport {
    /// No normals were given (or some were zero/non-finite): area-weighted face normals
    /// were averaged at the vertices.
    pub normals_computed: bool,
    /// Triangles dropped because two or more corners coincide or they have zero area.
    pub skipped_degenerate: usize,
    /// Triangles dropped because a corner position is NaN or infinite.
    pub skipped_non_finite: usize,
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f64; 3] {
    [
        f64::from(a[0]) - f64::from(b[0]),
        f64::from(a[1]) - f64::from(b[1]),
        f64::from(a[2]) - f64::from(b[2]),
    ]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Twice the area vector of triangle `t` (its direction is the face normal).
fn area2(p: &[[f32; 3]], t: [u32; 3]) -> [f64; 3] {
    let [a, b, c] = t.map(|i| p[i as usize]);
    cross(sub(b, a), sub(c, a))
}

impl Mesh {
    /// Validates and repairs a mesh (see the module docs). `normals`, when given, must have
    /// one entry per position; zero or non-finite normals make the whole set be recomputed.
    pub fn new(
        positions: Vec<[f32; 3]>,
        normals: Option<Vec<[f32; 3]>>,
        triangles: Vec<[u32; 3]>,
    ) -> Result<(Mesh, MeshReport)> {
        let nv = positions.len();
        if nv > u32::MAX as usize {
            return Err(invalid!(
                "mesh: {nv} vertices is more than u32 indices address"
            ));
        }
        if let Some(n) = &normals {
            if n.len() != nv {
                return Err(invalid!(
                    "mesh: {} normals for {nv} vertices (one per vertex needed)",
                    n.len()
                ));
            }
        }
        if let Some((k, t)) = triangles
            .iter()
            .enumerate()
            .find(|(_, t)| t.iter().any(|&i| i as usize >= nv))
        {
            return Err(invalid!(
                "mesh: triangle {k} {t:?} indexes past the {nv} vertices"
            ));
        }
        let mut report = MeshReport::default();
        let finite = |v: &[f32; 3]| v.iter().all(|c| c.is_finite());
        let mut kept = Vec::with_capacity(triangles.len());
        for t in triangles {
            if !t.iter().all(|&i| finite(&positions[i as usize])) {
                report.skipped_non_finite += 1;
                continue;
            }
            let a = area2(&positions, t);
            let len2 = a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || !(len2 > 0.0) {
                report.skipped_degenerate += 1;
                continue;
            }
            kept.push(t);
        }
        if kept.is_empty() {
            return Err(invalid!(
                "mesh: no usable triangles ({} degenerate, {} non-finite)",
                report.skipped_degenerate,
                report.skipped_non_finite
            ));
        }
        let given = normals.and_then(|n| unit_normals(&n));
        let normals = if let Some(n) = given {
            n
        } else {
            report.normals_computed = true;
            computed_normals(&positions, &kept)?
        };
        Ok((
            Mesh {
                positions,
                normals,
                triangles: kept,
            },
            report,
        ))
    }
}

/// The given normals normalised, or `None` if any is zero or non-finite.
fn unit_normals(n: &[[f32; 3]]) -> Option<Vec<[f32; 3]>> {
    n.iter()
        .map(|v| crate::math::direction::normalize(*v))
        .collect::<Option<Vec<_>>>()
}

/// Area-weighted averages of the face normals around each vertex. A vertex used by no
/// triangle gets +Z (it is never shaded); a vertex whose faces cancel exactly is an error.
fn computed_normals(p: &[[f32; 3]], tris: &[[u32; 3]]) -> Result<Vec<[f32; 3]>> {
    let mut acc = vec![[0.0_f64; 3]; p.len()];
    let mut used = vec![false; p.len()];
    for &t in tris {
        let a = area2(p, t);
        for &i in &t {
            let s = &mut acc[i as usize];
            s[0] += a[0];
            s[1] += a[1];
            s[2] += a[2];
            used[i as usize] = true;
        }
    }
    acc.iter()
        .zip(&used)
        .enumerate()
        .map(|(i, (s, &u))| {
            if !u {
                return Ok([0.0, 0.0, 1.0]);
            }
            crate::math::direction::normalize(*s)
                .map(|v| v.map(|c| c as f32))
                .ok_or_else(|| invalid!("mesh: the faces around vertex {i} cancel (no normal)"))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad() -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        (
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
    }

    #[test]
    fn missing_normals_are_computed_and_reported() {
        let (p, t) = quad();
        let (m, r) = Mesh::new(p, None, t).unwrap();
        assert!(r.normals_computed);
        assert!(m.normals.iter().all(|n| *n == [0.0, 0.0, 1.0]));
    }

    #[test]
    fn degenerate_and_non_finite_triangles_are_skipped_and_counted() {
        let (mut p, mut t) = quad();
        p.push([f32::NAN, 0.0, 0.0]);
        t.extend([[0, 0, 1], [0, 1, 4], [0, 1, 1], [0, 2, 0]]);
        p.push([2.0, 0.0, 0.0]); // collinear with 0 and 1
        t.push([0, 1, 5]);
        let (m, r) = Mesh::new(p, None, t).unwrap();
        assert_eq!(m.triangles.len(), 2);
        assert_eq!((r.skipped_degenerate, r.skipped_non_finite), (4, 1));
    }

    #[test]
    fn bad_indices_and_lengths_are_errors() {
        let (p, _) = quad();
        assert!(Mesh::new(p.clone(), None, vec![[0, 1, 9]]).is_err());
        assert!(Mesh::new(p.clone(), Some(vec![[0.0, 0.0, 1.0]]), vec![[0, 1, 2]]).is_err());
        assert!(Mesh::new(p, None, vec![[0, 0, 1]]).is_err());
    }

    #[test]
    fn given_normals_are_normalised_and_zero_ones_recomputed() {
        let (p, t) = quad();
        let n = vec![[0.0, 0.0, 2.0]; 4];
        let (m, r) = Mesh::new(p.clone(), Some(n), t.clone()).unwrap();
        assert!(!r.normals_computed && m.normals[0] == [0.0, 0.0, 1.0]);
        let mut n = vec![[0.0, 0.0, 2.0]; 4];
        n[2] = [0.0; 3];
        let (_, r) = Mesh::new(p, Some(n), t).unwrap();
        assert!(r.normals_computed);
    }
}
