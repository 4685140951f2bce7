//! Bindings of the element-wise direction functions ([`crate::math`] and the conventions of
//! [`crate::envmap::param`]): `sphere_uv`, `sphere_dir`, `latlong_uv`, `latlong_dir`,
//! `reflect`, `camera_frame`, `texgen` ([`crate::envmap::param::sphere_texgen`]). Conversion
//! and errors follow the rules in the parent module.

use super::{check_finite, floats, guard, parallel, to_py, values, Floats};
use crate::envmap::param::sphere_texgen::{texgen_batch, Refusal, Texgen};
use crate::envmap::param::{latlong_mitsuba, sphere_gl};
use crate::math::batch::{try_map, try_map_chunks};
use crate::math::direction::Real;
use crate::math::reflect::reflect as reflect_vec;
use crate::render::camera::Camera;
use num_traits::Float;
use numpy::{
    Element, IxDyn, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;

/// Element-wise `kernel` over records of `I` values into records of `O` values, same dtype:
/// `kernel` maps a slice of records and returns the index of its first refused record
/// ([`per_record`] makes one from a function of one record).
fn elementwise<'py, T, const I: usize, const O: usize>(
    py: Python<'py>,
    a: &PyReadonlyArrayDyn<'py, T>,
    name: &str,
    what: &str,
    kernel: impl Fn(&[T], &mut [T]) -> Result<(), usize> + Sync,
) -> PyResult<Bound<'py, PyAny>>
where
    T: Element + Float + Send + Sync,
{
    let mut shape = a.shape().to_vec();
    *shape.last_mut().unwrap() = O;
    let out = PyArrayDyn::<T>::zeros(py, IxDyn(&shape), false);
    {
        let input = values(a);
        let mut w = out.readwrite();
        let dst = w
            .as_slice_mut()
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let r = parallel(py, || try_map_chunks(&input, I, dst, O, &kernel))?;
        if let Err(k) = r {
            return Err(PyValueError::new_err(format!(
                "{name}[{k}] is {what}: {:?}",
                &input[k * I..k * I + I]
                    .iter()
                    .map(|v| v.to_f64().unwrap())
                    .collect::<Vec<_>>()
            )));
        }
    }
    Ok(out.into_any())
}

/// A slice kernel from a function of one record.
fn per_record<T: Copy, const I: usize, const O: usize>(
    f: impl Fn([T; I]) -> Option<[T; O]> + Sync,
) -> impl Fn(&[T], &mut [T]) -> Result<(), usize> + Sync {
    move |x: &[T], y: &mut [T]| {
        for (k, (a, b)) in x.chunks_exact(I).zip(y.chunks_exact_mut(O)).enumerate() {
            b.copy_from_slice(&f(std::array::from_fn(|j| a[j])).ok_or(k)?);
        }
        Ok(())
    }
}

fn via_f64<T: Float, const I: usize, const O: usize>(
    f: impl Fn([f64; I]) -> Option<[f64; O]>,
) -> impl Fn([T; I]) -> Option<[T; O]> {
    move |x| f(x.map(|v| v.to_f64().unwrap())).map(|y| y.map(|v| T::from(v).unwrap()))
}

macro_rules! dispatch {
    ($py:expr, $arr:expr, $name:expr, $what:expr, $f:ident, $i:literal, $o:literal) => {
        match &$arr {
            Floats::F32(a) => elementwise::<_, $i, $o>($py, a, $name, $what, per_record($f::<f32>)),
            Floats::F64(a) => elementwise::<_, $i, $o>($py, a, $name, $what, per_record($f::<f64>)),
        }
    };
}

fn sphere_dir_t<T: Real>(uv: [T; 2]) -> Option<[T; 3]> {
    sphere_gl::sphere_dir(uv)
}
fn latlong_uv_t<T: Float>(d: [T; 3]) -> Option<[T; 2]> {
    // u just below 1 in f64 may round to 1 in f32: wrap again to keep u in [0, 1).
    via_f64(latlong_mitsuba::latlong_uv)(d)
        .map(|[u, v]| [if u >= T::one() { u - T::one() } else { u }, v])
}
fn latlong_dir_t<T: Float>(uv: [T; 2]) -> Option<[T; 3]> {
    via_f64(latlong_mitsuba::latlong_dir)(uv)
}

/// GL sphere-map coordinates (u, v) of eye-space directions `r` (..., 3) -> (..., 2).
#[pyfunction]
fn sphere_uv<'py>(py: Python<'py>, r: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        let a = floats(r, "r", 3)?;
        let what = "zero or non-finite (no direction)";
        match &a {
            Floats::F32(x) => elementwise::<_, 3, 2>(py, x, "r", what, sphere_gl::sphere_uv_batch),
            Floats::F64(x) => elementwise::<_, 3, 2>(py, x, "r", what, sphere_gl::sphere_uv_batch),
        }
    })
}

/// Eye-space unit directions shown at sphere-map coordinates `uv` (..., 2) -> (..., 3).
#[pyfunction]
fn sphere_dir<'py>(py: Python<'py>, uv: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        let a = floats(uv, "uv", 2)?;
        dispatch!(py, a, "uv", "non-finite", sphere_dir_t, 2, 3)
    })
}

/// Mitsuba lat-long coordinates of world directions `d` (..., 3) -> (..., 2).
#[pyfunction]
fn latlong_uv<'py>(py: Python<'py>, d: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        let a = floats(d, "d", 3)?;
        dispatch!(
            py,
            a,
            "d",
            "zero or non-finite (no direction)",
            latlong_uv_t,
            3,
            2
        )
    })
}

/// World directions at Mitsuba lat-long coordinates `uv` (..., 2) -> (..., 3).
#[pyfunction]
fn latlong_dir<'py>(py: Python<'py>, uv: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        let a = floats(uv, "uv", 2)?;
        dispatch!(py, a, "uv", "non-finite", latlong_dir_t, 2, 3)
    })
}

/// Mirror reflection `R = V - 2 (V·N) N` of `v` about unit normals `n`, both (..., 3).
#[pyfunction]
fn reflect<'py>(
    py: Python<'py>,
    v: &Bound<'py, PyAny>,
    n: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    fn go<'py, T: Element + Float + Send + Sync>(
        py: Python<'py>,
        v: &PyReadonlyArrayDyn<'py, T>,
        n: &PyReadonlyArrayDyn<'py, T>,
    ) -> PyResult<Bound<'py, PyAny>> {
        if v.shape() != n.shape() {
            return Err(PyValueError::new_err(format!(
                "v and n must have the same shape, got {:?} and {:?}",
                v.shape(),
                n.shape()
            )));
        }
        let (vs, ns) = (values(v), values(n));
        check_finite(py, "v", &vs, 3)?;
        check_finite(py, "n", &ns, 3)?;
        let out = PyArrayDyn::<T>::zeros(py, IxDyn(v.shape()), false);
        {
            let mut w = out.readwrite();
            let dst = w
                .as_slice_mut()
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
            // Pair v and n records by zipping the two inputs into one interleaved pass.
            let both: Vec<T> = vs
                .chunks_exact(3)
                .zip(ns.chunks_exact(3))
                .flat_map(|(a, b)| a.iter().chain(b).copied())
                .collect();
            let _ = parallel(py, || {
                try_map(&both, 6, dst, 3, |x, y| {
                    y.copy_from_slice(&reflect_vec([x[0], x[1], x[2]], [x[3], x[4], x[5]]));
                    true
                })
            })?;
        }
        Ok(out.into_any())
    }
    guard(|| match (floats(v, "v", 3)?, floats(n, "n", 3)?) {
        (Floats::F32(a), Floats::F32(b)) => go(py, &a, &b),
        (Floats::F64(a), Floats::F64(b)) => go(py, &a, &b),
        _ => Err(PyTypeError::new_err("v and n must have the same dtype")),
    })
}

/// GL sphere-map texture coordinates (s, t) float32 (..., 2) of eye-space vertex `positions`
/// and `normals` (..., 3), neither normalised (GL normalises both), rounded to float32 (GL's
/// vertex attributes) if given as float64: by the stable float32 formulation, or with `gl`
/// by GL's own fixed-function float32 arithmetic. A zero or non-finite position or normal is
/// a `ValueError` naming its index; so is, with `gl`, a vertex where GL's arithmetic divides
/// by zero (R is -Z to float32 precision: GL returns NaN there).
#[pyfunction]
#[pyo3(signature = (positions, normals, *, gl = false))]
fn texgen<'py>(
    py: Python<'py>,
    positions: &Bound<'py, PyAny>,
    normals: &Bound<'py, PyAny>,
    gl: bool,
) -> PyResult<Bound<'py, PyAny>> {
    fn as_f32(a: &Floats<'_>) -> Vec<f32> {
        match a {
            Floats::F32(x) => values(x).into_owned(),
            Floats::F64(x) => values(x).iter().map(|&v| v as f32).collect(),
        }
    }
    fn shape_of(a: &Floats<'_>) -> Vec<usize> {
        match a {
            Floats::F32(x) => x.shape().to_vec(),
            Floats::F64(x) => x.shape().to_vec(),
        }
    }
    guard(|| {
        let (p, n) = (
            floats(positions, "positions", 3)?,
            floats(normals, "normals", 3)?,
        );
        let shape = shape_of(&p);
        if shape != shape_of(&n) {
            return Err(PyValueError::new_err(format!(
                "positions and normals must have the same shape, got {shape:?} and {:?}",
                shape_of(&n)
            )));
        }
        let (ps, ns) = (as_f32(&p), as_f32(&n));
        // Records (p, n) interleaved, for one pass.
        let both: Vec<f32> = ps
            .chunks_exact(3)
            .zip(ns.chunks_exact(3))
            .flat_map(|(a, b)| a.iter().chain(b).copied())
            .collect();
        let kind = if gl { Texgen::Gl } else { Texgen::Stable };
        let mut out_shape = shape.clone();
        *out_shape.last_mut().unwrap() = 2;
        let out = PyArrayDyn::<f32>::zeros(py, IxDyn(&out_shape), false);
        {
            let mut w = out.readwrite();
            let dst = w
                .as_slice_mut()
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
            let r = parallel(py, || {
                try_map_chunks(&both, 6, dst, 2, |a: &[f32], o: &mut [f32]| {
                    texgen_batch(kind, a, o).map_err(|(k, _)| k)
                })
            })?;
            if let Err(k) = r {
                let (pk, nk) = (&ps[3 * k..3 * k + 3], &ns[3 * k..3 * k + 3]);
                let why = texgen_batch(kind, &both[6 * k..6 * k + 6], &mut [0.0; 2])
                    .err()
                    .map(|(_, why)| why);
                return Err(PyValueError::new_err(match why {
                    Some(Refusal::Position) => {
                        format!("positions[{k}] is zero or non-finite (no view direction): {pk:?}")
                    }
                    Some(Refusal::Normal) => {
                        format!("normals[{k}] is zero or non-finite: {nk:?}")
                    }
                    _ => format!(
                        "texgen(gl=True): GL's float32 arithmetic divides by zero at index {k} \
                         (position {pk:?}, normal {nk:?}: R is -Z to float32 precision, where \
                         GL returns NaN); the default texgen gives the rim point there"
                    ),
                }));
            }
        }
        Ok(out.into_any())
    })
}

/// The eye→world rotation of Mitsuba's `look_at(origin, target, up)` camera: columns are eye
/// x (right), y (up), z (towards the viewer) in world space.
#[pyfunction]
#[pyo3(signature = (origin, target, up = [0.0, 1.0, 0.0]))]
fn camera_frame(origin: [f64; 3], target: [f64; 3], up: [f64; 3]) -> PyResult<[[f64; 3]; 3]> {
    guard(|| {
        let c = Camera::look_at(origin, target, up, 45.0, 1, 1).map_err(to_py)?;
        Ok(c.frame().transpose().to_cols_array_2d())
    })
}

/// The rough conductor's terms at pairs of local-frame directions (normal +Z; ``wi`` towards
/// the viewer, ``wo`` towards the light; (N, 3) each, unit): a dict of float64 (N,) arrays
/// ``d`` (D of the half vector), ``g1_wi``, ``g1_wo`` (Smith G1 about the half vector),
/// ``eval`` (f·cosθo, Mitsuba's BSDF ``eval`` with Fresnel 1) and ``pdf`` (the density of
/// the core's sampling of ``wo``): the conventions of ``src/math/microfacet.rs``, for tests
/// against Mitsuba's own ``MicrofacetDistribution``.
#[pyfunction]
#[pyo3(signature = (wi, wo, *, alpha, distribution = "ggx"))]
fn microfacet_terms<'py>(
    py: Python<'py>,
    wi: &Bound<'py, PyAny>,
    wo: &Bound<'py, PyAny>,
    alpha: f64,
    distribution: &str,
) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
    use crate::math::microfacet::{valid_alpha, Distribution, Microfacet};
    use glam::DVec3;
    guard(|| {
        let dist = Distribution::from_name(distribution).ok_or_else(|| {
            PyValueError::new_err(format!(
                "distribution must be 'ggx' or 'beckmann', got {distribution:?}"
            ))
        })?;
        if !valid_alpha(alpha) {
            return Err(PyValueError::new_err(format!(
                "alpha must be in (0, 1], got {alpha}"
            )));
        }
        let mf = Microfacet { dist, alpha };
        let grab = |obj: &Bound<'py, PyAny>, name: &str| -> PyResult<Vec<f64>> {
            let a = floats(obj, name, 3)?;
            let v: Vec<f64> = match &a {
                Floats::F32(x) => values(x).iter().map(|&v| f64::from(v)).collect(),
                Floats::F64(x) => values(x).into_owned(),
            };
            check_finite(py, name, &v, 3)?;
            Ok(v)
        };
        let (a, b) = (grab(wi, "wi")?, grab(wo, "wo")?);
        if a.len() != b.len() {
            return Err(PyValueError::new_err("wi and wo must have the same shape"));
        }
        let n = a.len() / 3;
        let mut cols = [(); 5].map(|()| Vec::with_capacity(n));
        for k in 0..n {
            let i = DVec3::new(a[3 * k], a[3 * k + 1], a[3 * k + 2]);
            let o = DVec3::new(b[3 * k], b[3 * k + 1], b[3 * k + 2]);
            let h = (i + o).normalize_or_zero();
            cols[0].push(mf.d(h));
            cols[1].push(mf.g1(i, h));
            cols[2].push(mf.g1(o, h));
            cols[3].push(mf.eval(i, o));
            cols[4].push(mf.pdf(i, o));
        }
        let d = pyo3::types::PyDict::new(py);
        for (name, col) in ["d", "g1_wi", "g1_wo", "eval", "pdf"].iter().zip(cols) {
            d.set_item(name, numpy::PyArray1::from_vec(py, col))?;
        }
        Ok(d)
    })
}

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(microfacet_terms, m)?)?;
    m.add_function(wrap_pyfunction!(reflect, m)?)?;
    m.add_function(wrap_pyfunction!(sphere_uv, m)?)?;
    m.add_function(wrap_pyfunction!(sphere_dir, m)?)?;
    m.add_function(wrap_pyfunction!(latlong_uv, m)?)?;
    m.add_function(wrap_pyfunction!(latlong_dir, m)?)?;
    m.add_function(wrap_pyfunction!(camera_frame, m)?)?;
    m.add_function(wrap_pyfunction!(texgen, m)?)?;
    Ok(())
}
