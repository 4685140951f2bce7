//! Bindings for triangle meshes: loading OBJ/PLY files, the built-in generators, the
//! validation gate from numpy arrays, a binary PLY writer, and ray casting through the BVH.
//! Every mesh comes back as one dict: `positions` (N, 3) float32, `normals` (N, 3) float32,
//! `faces` (M, 3) uint32, and the gate's report `normals_computed`, `skipped_degenerate`,
//! `skipped_non_finite`. Conversion and errors follow the rules in the parent module.

use super::{check_finite, floats, guard, parallel, to_py, values, Floats};
use crate::geometry::mesh::bvh::Bvh;
use crate::geometry::mesh::{files as mesh_files, gen as mesh_gen, ply as mesh_ply};
use crate::geometry::mesh::{Mesh, MeshReport};
use glam::DVec3;
use numpy::{
    IxDyn, PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

fn reshape<'py, T: numpy::Element>(
    py: Python<'py>,
    data: Vec<T>,
    shape: &[usize],
) -> Bound<'py, PyAny> {
    PyArray1::from_vec(py, data)
        .reshape(IxDyn(shape))
        .expect("length matches shape")
        .into_any()
}

fn mesh_dict<'py>(py: Python<'py>, m: Mesh, r: MeshReport) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let (nv, nt) = (m.positions.len(), m.triangles.len());
    let flat = |v: Vec<[f32; 3]>| v.into_iter().flatten().collect::<Vec<f32>>();
    d.set_item("positions", reshape(py, flat(m.positions), &[nv, 3]))?;
    d.set_item("normals", reshape(py, flat(m.normals), &[nv, 3]))?;
    let faces: Vec<u32> = m.triangles.into_iter().flatten().collect();
    d.set_item("faces", reshape(py, faces, &[nt, 3]))?;
    d.set_item("normals_computed", r.normals_computed)?;
    d.set_item("skipped_degenerate", r.skipped_degenerate)?;
    d.set_item("skipped_non_finite", r.skipped_non_finite)?;
    Ok(d)
}

/// An (N, 3) float array as f32 triples (float64 is rounded to float32, Mitsuba's storage).
fn vec3s_f32(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<[f32; 3]>> {
    let a = floats(obj, name, 3)?;
    let (shape, data): (Vec<usize>, Vec<f32>) = match &a {
        Floats::F32(x) => (x.shape().to_vec(), values(x).into_owned()),
        Floats::F64(x) => (
            x.shape().to_vec(),
            values(x).iter().map(|&v| v as f32).collect(),
        ),
    };
    if shape.len() != 2 {
        return Err(PyValueError::new_err(format!(
            "{name} must have shape (N, 3), got {shape:?}"
        )));
    }
    Ok(data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

/// An (K, 3) float array as f64 triples, checked finite.
fn vec3s_f64(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<DVec3>> {
    let a = floats(obj, name, 3)?;
    let (shape, data): (Vec<usize>, Vec<f64>) = match &a {
        Floats::F32(x) => (
            x.shape().to_vec(),
            values(x).iter().map(|&v| f64::from(v)).collect(),
        ),
        Floats::F64(x) => (x.shape().to_vec(), values(x).into_owned()),
    };
    if shape.len() != 2 {
        return Err(PyValueError::new_err(format!(
            "{name} must have shape (K, 3), got {shape:?}"
        )));
    }
    check_finite(obj.py(), name, &data, 3)?;
    Ok(data
        .chunks_exact(3)
        .map(|c| DVec3::new(c[0], c[1], c[2]))
        .collect())
}

/// The values of an integer array of dtype `T` as i64 (out-of-range ones as i64::MAX).
fn get<T: numpy::Element + Copy + TryInto<i64>>(obj: &Bound<'_, PyAny>) -> Option<Vec<i64>> {
    let a = obj.extract::<PyReadonlyArrayDyn<'_, T>>().ok()?;
    Some(
        values(&a)
            .iter()
            .map(|&v| v.try_into().unwrap_or(i64::MAX))
            .collect(),
    )
}

/// An (M, 3) integer array of vertex indices (any signed or unsigned 32/64-bit dtype).
fn faces_arg(obj: &Bound<'_, PyAny>) -> PyResult<Vec<[u32; 3]>> {
    let Ok(arr) = obj.cast::<PyUntypedArray>() else {
        return Err(PyTypeError::new_err(format!(
            "faces must be a numpy.ndarray of integers with shape (M, 3), got {}",
            obj.get_type().name()?
        )));
    };
    let shape = arr.shape().to_vec();
    if shape.len() != 2 || shape[1] != 3 {
        return Err(PyValueError::new_err(format!(
            "faces must have shape (M, 3), got {shape:?}"
        )));
    }
    let v = get::<u32>(obj)
        .or_else(|| get::<i32>(obj))
        .or_else(|| get::<i64>(obj))
        .or_else(|| get::<u64>(obj))
        .ok_or_else(|| {
            PyTypeError::new_err(format!(
                "faces must be an integer array (uint32, int32, int64 or uint64), got dtype {}",
                arr.dtype()
            ))
        })?;
    if let Some(k) = v.iter().position(|&i| i < 0 || i > i64::from(u32::MAX)) {
        return Err(PyValueError::new_err(format!(
            "faces[{}][{}] = {} is not a valid vertex index",
            k / 3,
            k % 3,
            v[k]
        )));
    }
    Ok(v.chunks_exact(3)
        .map(|c| [c[0] as u32, c[1] as u32, c[2] as u32])
        .collect())
}

/// The mesh gate ([`Mesh::new`]) over numpy arrays (shared with the render binding).
pub(super) fn gate(
    positions: &Bound<'_, PyAny>,
    normals: Option<&Bound<'_, PyAny>>,
    faces: &Bound<'_, PyAny>,
) -> PyResult<(Mesh, MeshReport)> {
    let p = vec3s_f32(positions, "positions")?;
    let n = match normals {
        Some(n) if !n.is_none() => Some(vec3s_f32(n, "normals")?),
        _ => None,
    };
    let f = faces_arg(faces)?;
    Mesh::new(p, n, f).map_err(to_py)
}

/// Reads an OBJ or PLY file into a mesh dict (see the module docs).
#[pyfunction]
fn load_mesh(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    guard(|| {
        let (m, r) = parallel(py, || mesh_files::read_mesh(&path))?.map_err(to_py)?;
        mesh_dict(py, m, r)
    })
}

/// A built-in mesh by name with numeric keyword parameters (see `mesh_kinds()`).
#[pyfunction]
#[pyo3(signature = (kind, **params))]
fn generate_mesh<'py>(
    py: Python<'py>,
    kind: &str,
    params: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    guard(|| {
        let mut p: Vec<(String, f64)> = Vec::new();
        if let Some(d) = params {
            for (k, v) in d.iter() {
                let key: String = k.extract()?;
                let val: f64 = v.extract().map_err(|_| {
                    PyTypeError::new_err(format!("parameter {key:?} must be a number"))
                })?;
                p.push((key, val));
            }
        }
        let refs: Vec<(&str, f64)> = p.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        let (m, r) = parallel(py, || mesh_gen::generate(kind, &refs))?.map_err(to_py)?;
        mesh_dict(py, m, r)
    })
}

/// The names `generate_mesh` accepts.
#[pyfunction]
fn mesh_kinds() -> Vec<&'static str> {
    mesh_gen::KINDS.to_vec()
}

/// Passes numpy arrays through the mesh gate: (N, 3) positions, (N, 3) normals or None,
/// (M, 3) integer faces -> mesh dict.
#[pyfunction]
#[pyo3(signature = (positions, normals, faces))]
fn make_mesh<'py>(
    py: Python<'py>,
    positions: &Bound<'py, PyAny>,
    normals: Option<&Bound<'py, PyAny>>,
    faces: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    guard(|| {
        let (m, r) = gate(positions, normals, faces)?;
        mesh_dict(py, m, r)
    })
}

/// Writes a mesh (through the gate) as a binary little-endian PLY, atomically.
#[pyfunction]
#[pyo3(signature = (path, positions, normals, faces))]
fn write_mesh_ply<'py>(
    py: Python<'py>,
    path: PathBuf,
    positions: &Bound<'py, PyAny>,
    normals: Option<&Bound<'py, PyAny>>,
    faces: &Bound<'py, PyAny>,
) -> PyResult<()> {
    guard(|| {
        let (m, _) = gate(positions, normals, faces)?;
        parallel(py, || mesh_ply::write_ply(&path, &m))?.map_err(to_py)
    })
}

/// Casts rays `origins + t·dirs` (dirs normalised here; zero ones miss) against the mesh
/// through the BVH. The mesh must pass the gate unchanged (so `prim` indexes `faces`).
/// Returns dict(t (K,) float64, inf on a miss; prim (K,) int64, -1 on a miss; normal (K, 3)
/// float64, the interpolated unit vertex normal, zeros on a miss; bary (K, 2) float64).
#[pyfunction]
#[pyo3(signature = (positions, normals, faces, origins, dirs))]
fn intersect_mesh<'py>(
    py: Python<'py>,
    positions: &Bound<'py, PyAny>,
    normals: Option<&Bound<'py, PyAny>>,
    faces: &Bound<'py, PyAny>,
    origins: &Bound<'py, PyAny>,
    dirs: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    guard(|| {
        let (m, r) = gate(positions, normals, faces)?;
        if r.skipped_degenerate + r.skipped_non_finite > 0 {
            return Err(PyValueError::new_err(format!(
                "intersect_mesh: the mesh has {} degenerate and {} non-finite triangles; pass \
                 it through make_mesh first so prim indices refer to its faces",
                r.skipped_degenerate, r.skipped_non_finite
            )));
        }
        let o = vec3s_f64(origins, "origins")?;
        let d = vec3s_f64(dirs, "dirs")?;
        if o.len() != d.len() {
            return Err(PyValueError::new_err(format!(
                "origins and dirs must have the same length, got {} and {}",
                o.len(),
                d.len()
            )));
        }
        let d: Vec<DVec3> = d
            .iter()
            .map(|v| v.try_normalize().unwrap_or(DVec3::ZERO))
            .collect();
        let hits = parallel(py, || {
            let bvh = Bvh::new(m);
            bvh.intersect_many(&o, &d)
        })?;
        let k = hits.len();
        let mut t = Vec::with_capacity(k);
        let mut prim = Vec::with_capacity(k);
        let mut normal = Vec::with_capacity(3 * k);
        let mut bary = Vec::with_capacity(2 * k);
        for h in hits {
            if let Some(h) = h {
                t.push(h.t);
                prim.push(i64::from(h.prim));
                normal.extend(h.normal.to_array());
                bary.extend(h.bary);
            } else {
                t.push(f64::INFINITY);
                prim.push(-1);
                normal.extend([0.0; 3]);
                bary.extend([0.0; 2]);
            }
        }
        let out = PyDict::new(py);
        out.set_item("t", reshape(py, t, &[k]))?;
        out.set_item("prim", reshape(py, prim, &[k]))?;
        out.set_item("normal", reshape(py, normal, &[k, 3]))?;
        out.set_item("bary", reshape(py, bary, &[k, 2]))?;
        Ok(out)
    })
}

/// Adds this file's functions to the module.
pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(load_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(generate_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(mesh_kinds, m)?)?;
    m.add_function(wrap_pyfunction!(make_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(write_mesh_ply, m)?)?;
    m.add_function(wrap_pyfunction!(intersect_mesh, m)?)?;
    Ok(())
}
