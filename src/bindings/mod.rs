//! The Python binding layer (`spheremap._core`): the only module that knows about pyo3.
//! This file holds the shared conversions and the element-wise and renderer functions;
//! `envmap.rs` the environment-map class and its companions.
//!
//! Each function converts its inputs (numpy arrays of float32/float64, checked for dtype,
//! shape and finiteness), releases the GIL around the core call, and maps the core's
//! [`Error`] kinds to Python exceptions: `Invalid` → `ValueError`, `NotFound` →
//! `FileNotFoundError`, `BadFile` → `BadFileError(ValueError)`, `Unsupported` →
//! `UnsupportedFormatError(ValueError)`, `TooLarge` → `MemoryError`, `Io` → `OSError`; a wrong
//! dtype or a non-array is a `TypeError`. A panic never crosses: [`guard`] turns one into a
//! `RuntimeError` that says it is a bug. Non-contiguous arrays are copied once, deliberately.

mod envmap;
mod field;
mod mesh;
mod render;
mod util;

use crate::batch::{first_non_finite, try_map, try_map_chunks};
use crate::camera::Camera;
use crate::direction::Real;
use crate::error::Error;
use crate::image::ImageView;
use crate::reflect::reflect as reflect_vec;
use crate::util::threads;
use crate::{exr_io, latlong_mitsuba, mirror_sphere, png_io, resample, sphere_gl};
use glam::{DMat3, DVec3};
use num_traits::Float;
use numpy::{
    Element, IxDyn, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{
    PyFileNotFoundError, PyMemoryError, PyOSError, PyRuntimeError, PyRuntimeWarning, PyTypeError,
    PyValueError,
};
use pyo3::prelude::*;
use std::borrow::Cow;
use std::ffi::CString;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

pyo3::create_exception!(
    _core,
    BadFileError,
    PyValueError,
    "A file exists but is unusable: truncated, corrupt, or missing the requested channels."
);
pyo3::create_exception!(
    _core,
    UnsupportedFormatError,
    PyValueError,
    "A valid file this reader does not support (e.g. a DWAB-compressed EXR in the Rust reader)."
);

fn to_py(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::Invalid(_) => PyValueError::new_err(msg),
        Error::NotFound(_) => PyFileNotFoundError::new_err(msg),
        Error::BadFile { .. } => BadFileError::new_err(msg),
        Error::Unsupported { .. } => UnsupportedFormatError::new_err(msg),
        Error::TooLarge(_) => PyMemoryError::new_err(msg),
        Error::Io { .. } => PyOSError::new_err(msg),
    }
}

/// Runs `f`, turning a panic into a `RuntimeError` instead of letting it cross into Python.
fn guard<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(p) => {
            let what = p
                .downcast_ref::<&str>()
                .map(ToString::to_string)
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            Err(PyRuntimeError::new_err(format!(
                "internal error in spheremap (please report): {what}"
            )))
        }
    }
}

/// Runs `f` with the GIL released, inside the core's worker pool
/// ([`crate::util::threads`]): every parallel call of the bindings goes through here. The
/// first call in a process forked after its parent had started the pool builds a fresh pool
/// and warns once (`RuntimeWarning`); an error if the pool's threads cannot be started.
fn parallel<T: Send>(py: Python<'_>, f: impl FnOnce() -> T + Send) -> PyResult<T> {
    let lease = threads::lease().map_err(to_py)?;
    if let Some(n) = lease.fresh_after_fork {
        let msg = format!(
            "spheremap: this process was forked after its parent had started spheremap's \
             worker pool; the child uses a fresh pool of {n} worker(s)"
        );
        let msg = CString::new(msg).expect("the message has no NUL");
        PyErr::warn(py, &py.get_type::<PyRuntimeWarning>(), &msg, 1)?;
    }
    Ok(py.detach(|| lease.install(f)))
}

/// A float array argument of either precision.
enum Floats<'py> {
    F32(PyReadonlyArrayDyn<'py, f32>),
    F64(PyReadonlyArrayDyn<'py, f64>),
}

impl<'py> Floats<'py> {
    fn py(&self) -> Python<'py> {
        match self {
            Floats::F32(a) => a.py(),
            Floats::F64(a) => a.py(),
        }
    }
}

/// Extracts `obj` as a float32/float64 array whose last axis has length `last`.
fn floats<'py>(obj: &Bound<'py, PyAny>, name: &str, last: usize) -> PyResult<Floats<'py>> {
    let Ok(arr) = obj.cast::<PyUntypedArray>() else {
        let ty = obj.get_type().name()?;
        return Err(PyTypeError::new_err(format!(
            "{name} must be a numpy.ndarray of float32 or float64 with shape (..., {last}), \
             got {ty} (use numpy.asarray)"
        )));
    };
    let shape = arr.shape();
    if shape.last() != Some(&last) {
        return Err(PyValueError::new_err(format!(
            "{name} must have shape (..., {last}), got {shape:?}"
        )));
    }
    if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'py, f32>>() {
        return Ok(Floats::F32(a));
    }
    if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'py, f64>>() {
        return Ok(Floats::F64(a));
    }
    Err(PyTypeError::new_err(format!(
        "{name} must be float32 or float64, got dtype {}",
        arr.dtype()
    )))
}

/// The array's values in C order: a view when contiguous, else one deliberate copy.
fn values<'a, T: Element + Copy>(a: &'a PyReadonlyArrayDyn<'_, T>) -> Cow<'a, [T]> {
    // `as_slice` also accepts Fortran-ordered arrays (in memory order): C order only.
    match a.as_slice() {
        Ok(s) if a.is_c_contiguous() => Cow::Borrowed(s),
        _ => Cow::Owned(a.as_array().iter().copied().collect()),
    }
}

/// The index of `data`'s first non-finite value ([`first_non_finite`], in the worker pool).
fn scan<T: Float + Sync>(py: Python<'_>, data: &[T]) -> PyResult<Option<usize>> {
    parallel(py, || first_non_finite(data))
}

fn check_finite<T: Float + Sync>(
    py: Python<'_>,
    name: &str,
    data: &[T],
    stride: usize,
) -> PyResult<()> {
    match scan(py, data)? {
        None => Ok(()),
        Some(k) => Err(PyValueError::new_err(format!(
            "{name} has a non-finite value at element {} (component {})",
            k / stride,
            k % stride
        ))),
    }
}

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

/// An image argument (H, W, C) as f32 values in C order (float64 is converted, once).
struct ImageArg<'a> {
    width: usize,
    height: usize,
    channels: usize,
    data: Cow<'a, [f32]>,
}

impl ImageArg<'_> {
    fn view(&self) -> ImageView<'_> {
        ImageView {
            width: self.width,
            height: self.height,
            channels: self.channels,
            data: &self.data,
        }
    }
}

/// An image argument (H, W, C) as f32 values, shape checked, finiteness not yet
/// ([`image_arg`] checks it; the renderer's binding checks it with the core's scan).
fn image_values<'a>(a: &'a Floats<'_>, name: &str) -> PyResult<ImageArg<'a>> {
    let shape = match a {
        Floats::F32(x) => x.shape().to_vec(),
        Floats::F64(x) => x.shape().to_vec(),
    };
    if shape.len() != 3 || shape.contains(&0) {
        return Err(PyValueError::new_err(format!(
            "{name} must be a non-empty image of shape (height, width, channels), got {shape:?}"
        )));
    }
    let data: Cow<'a, [f32]> = match a {
        Floats::F32(x) => values(x),
        Floats::F64(x) => Cow::Owned(values(x).iter().map(|&v| v as f32).collect()),
    };
    Ok(ImageArg {
        width: shape[1],
        height: shape[0],
        channels: shape[2],
        data,
    })
}

/// The error for `img`'s first non-finite value, at flat index `k`.
fn non_finite_error(name: &str, img: &ImageArg<'_>, k: usize) -> PyErr {
    let px = k / img.channels;
    PyValueError::new_err(format!(
        "{name} has a non-finite pixel at (row {}, col {}); clean it first \
         (spheremap.metrics.finiteness counts them)",
        px / img.width,
        px % img.width
    ))
}

/// [`image_values`] with every value checked finite.
fn image_arg<'a>(a: &'a Floats<'_>, name: &str) -> PyResult<ImageArg<'a>> {
    let img = image_values(a, name)?;
    match scan(a.py(), &img.data)? {
        Some(k) => Err(non_finite_error(name, &img, k)),
        None => Ok(img),
    }
}

fn image_arg_any<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Floats<'py>> {
    let Ok(arr) = obj.cast::<PyUntypedArray>() else {
        return Err(PyTypeError::new_err(format!(
            "{name} must be a numpy.ndarray of shape (height, width, channels), got {}",
            obj.get_type().name()?
        )));
    };
    let c = arr.shape().last().copied().unwrap_or(0);
    floats(obj, name, c)
}

fn lookup_into<'py>(
    py: Python<'py>,
    img: &ImageArg<'_>,
    d: &Bound<'py, PyAny>,
    f: fn(&ImageView<'_>, [f64; 3], &mut [f32]) -> bool,
) -> PyResult<Bound<'py, PyAny>> {
    let dirs: Cow<'_, [f64]> = match floats(d, "directions", 3)? {
        Floats::F32(x) => Cow::Owned(values(&x).iter().map(|&v| f64::from(v)).collect()),
        Floats::F64(x) => Cow::Owned(values(&x).into_owned()),
    };
    let mut shape = d.cast::<PyUntypedArray>()?.shape().to_vec();
    let ch = img.channels;
    *shape.last_mut().unwrap() = ch;
    let out = PyArrayDyn::<f32>::zeros(py, IxDyn(&shape), false);
    {
        let mut w = out.readwrite();
        let dst = w
            .as_slice_mut()
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let view = img.view();
        let r = parallel(py, || {
            try_map(&dirs, 3, dst, ch, |x, y| f(&view, [x[0], x[1], x[2]], y))
        })?;
        if let Err(k) = r {
            return Err(PyValueError::new_err(format!(
                "directions[{k}] is zero or non-finite: {:?}",
                &dirs[3 * k..3 * k + 3]
            )));
        }
    }
    Ok(out.into_any())
}

/// Bilinear lookup of a lat-long image (H, W, C) at world directions (..., 3), with
/// Mitsuba's envmap pixel rule. Returns float32 (..., C).
#[pyfunction]
fn latlong_lookup<'py>(
    py: Python<'py>,
    img: &Bound<'py, PyAny>,
    d: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        let a = image_arg_any(img, "img")?;
        let env = image_arg(&a, "img")?;
        lookup_into(py, &env, d, latlong_mitsuba::latlong_lookup)
    })
}

/// Bilinear lookup of a sphere map (N, N, C) at eye-space directions (..., 3) -> (..., C).
#[pyfunction]
fn spheremap_lookup<'py>(
    py: Python<'py>,
    smap: &Bound<'py, PyAny>,
    r: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        let a = image_arg_any(smap, "smap")?;
        let m = image_arg(&a, "smap")?;
        if m.width != m.height {
            return Err(PyValueError::new_err(format!(
                "smap must be square, got {}x{} (width x height)",
                m.width, m.height
            )));
        }
        lookup_into(py, &m, r, sphere_gl::spheremap_lookup)
    })
}

fn mat3_arg(obj: Option<&Bound<'_, PyAny>>, name: &str) -> PyResult<DMat3> {
    let Some(obj) = obj else {
        return Ok(DMat3::IDENTITY);
    };
    if obj.is_none() {
        return Ok(DMat3::IDENTITY);
    }
    let rows: [[f64; 3]; 3] = obj.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name} must be a 3x3 rotation matrix (eye -> world)"
        ))
    })?;
    if !rows.iter().flatten().all(|v| v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{name} is not a rotation: it has a non-finite entry"
        )));
    }
    let m = DMat3::from_cols_array_2d(&rows).transpose();
    // 1e-6: a rotation stored in float32 is orthonormal to about 1e-7; more is not a rotation.
    let err = (m.transpose() * m - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0_f64, |a, v| a.max(v.abs()));
    if !(err < 1e-6) || (m.determinant() - 1.0).abs() > 1e-6 {
        return Err(PyValueError::new_err(format!(
            "{name} is not a rotation (|MᵀM - I| = {err:.2e}, det = {:.6})",
            m.determinant()
        )));
    }
    Ok(m)
}

fn to_array3<'py>(
    py: Python<'py>,
    rows: usize,
    cols: usize,
    ch: usize,
    data: Vec<f32>,
) -> PyResult<Bound<'py, PyAny>> {
    let shape = if ch == 0 {
        vec![rows, cols]
    } else {
        vec![rows, cols, ch]
    };
    array(py, data, &shape)
}

/// `data` as a numpy array of `shape` (whose product is `data.len()`), without a copy: numpy
/// owns the Vec from now on.
fn array<'py, T: Element>(
    py: Python<'py>,
    data: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    debug_assert_eq!(shape.iter().product::<usize>(), data.len());
    Ok(numpy::PyArray1::from_vec(py, data)
        .reshape(IxDyn(shape))?
        .into_any())
}

/// Resamples a lat-long image into a `size`×`size` sphere map with `samples`² stratified
/// samples per texel, for a viewer with eye→world rotation `view` (default identity: looking
/// down world -Z, +Y up). Row 0 is the top: the result looks like a photo of a mirror ball.
#[pyfunction]
#[pyo3(signature = (img, size, samples = 4, view = None))]
fn latlong_to_spheremap<'py>(
    py: Python<'py>,
    img: &Bound<'py, PyAny>,
    size: i64,
    samples: i64,
    view: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        if size <= 0 || samples <= 0 {
            return Err(PyValueError::new_err(format!(
                "size and samples must be positive, got size={size}, samples={samples}"
            )));
        }
        let a = image_arg_any(img, "img")?;
        let env = image_arg(&a, "img")?;
        let m = mat3_arg(view, "view")?;
        let v = env.view();
        let out = parallel(py, || {
            resample::latlong_to_spheremap(&v, size as usize, samples as usize, m)
        })?
        .map_err(to_py)?;
        to_array3(py, out.height, out.width, out.channels, out.data)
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

/// Renders a mirror sphere in a lat-long environment with Mitsuba's camera, one ray per
/// pixel centre. `mode="exact"` looks R up in `env`; `mode="spheremap"` looks it up per pixel
/// in `smap`, made for the eye→world rotation `smap_view` (default: this camera's frame).
/// Returns (image float32 (H, W, C), mask bool (H, W)).
#[pyfunction]
#[pyo3(signature = (env, *, origin, target, up = [0.0, 1.0, 0.0], fov = 40.0, width = 256,
    height = 256, center = [0.0, 0.0, 0.0], radius = 1.0, mode = "exact", smap = None,
    smap_view = None))]
fn render_mirror_sphere<'py>(
    py: Python<'py>,
    env: &Bound<'py, PyAny>,
    origin: [f64; 3],
    target: [f64; 3],
    up: [f64; 3],
    fov: f64,
    width: i64,
    height: i64,
    center: [f64; 3],
    radius: f64,
    mode: &str,
    smap: Option<&Bound<'py, PyAny>>,
    smap_view: Option<&Bound<'py, PyAny>>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    guard(|| {
        if width <= 0 || height <= 0 {
            return Err(PyValueError::new_err(format!(
                "width and height must be positive, got {width}x{height}"
            )));
        }
        let a = image_arg_any(env, "env")?;
        let e = image_arg(&a, "env")?;
        let cam = Camera::look_at(origin, target, up, fov, width as usize, height as usize)
            .map_err(to_py)?;
        let sphere = mirror_sphere::Sphere {
            center: DVec3::from(center),
            radius,
        };
        let map_floats = match (mode, smap) {
            ("exact", None) => None,
            ("exact", Some(_)) => {
                return Err(PyValueError::new_err(
                    "smap is only used with mode='spheremap'",
                ))
            }
            ("spheremap", Some(s)) => Some(image_arg_any(s, "smap")?),
            ("spheremap", None) => {
                return Err(PyValueError::new_err("mode='spheremap' needs smap"))
            }
            (other, _) => {
                return Err(PyValueError::new_err(format!(
                    "mode must be 'exact' or 'spheremap', got {other:?}"
                )))
            }
        };
        let map = map_floats
            .as_ref()
            .map(|m| image_arg(m, "smap"))
            .transpose()?;
        let view = match smap_view {
            Some(v) if !v.is_none() => mat3_arg(Some(v), "smap_view")?,
            _ => cam.frame(),
        };
        let ev = e.view();
        let shading = match &map {
            None => mirror_sphere::Shading::Exact,
            Some(m) => mirror_sphere::Shading::SphereMap {
                map: m.view(),
                view,
            },
        };
        let r = parallel(py, || {
            mirror_sphere::render_mirror_sphere(&ev, &cam, &sphere, shading)
        })?
        .map_err(to_py)?;
        let img = to_array3(
            py,
            r.image.height,
            r.image.width,
            r.image.channels,
            r.image.data,
        )?;
        let mask = array(py, r.mask, &[height as usize, width as usize])?;
        Ok((img, mask))
    })
}

/// Reads the RGB channels of an OpenEXR file (optionally of `layer`, e.g. "specular") as a
/// float32 (H, W, 3) array, row 0 at the top.
#[pyfunction]
#[pyo3(signature = (path, layer = None))]
fn read_exr<'py>(
    py: Python<'py>,
    path: PathBuf,
    layer: Option<String>,
) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        let img = parallel(py, || exr_io::read_exr(&path, layer.as_deref()))?.map_err(to_py)?;
        to_array3(py, img.height, img.width, img.channels, img.data)
    })
}

/// Writes a float (H, W, 3) array as a float EXR, atomically (temporary file, then rename).
#[pyfunction]
fn write_exr(py: Python<'_>, path: PathBuf, img: &Bound<'_, PyAny>) -> PyResult<()> {
    guard(|| {
        let a = image_arg_any(img, "img")?;
        let i = image_arg(&a, "img")?;
        let v = i.view();
        parallel(py, || exr_io::write_exr(&path, &v))?.map_err(to_py)
    })
}

/// Writes a float (H, W, 3) or (H, W, 1) linear array as an 8-bit sRGB PNG preview,
/// scaled by 2^exposure and clamped, atomically.
#[pyfunction]
#[pyo3(signature = (path, img, exposure = 0.0))]
fn write_png(py: Python<'_>, path: PathBuf, img: &Bound<'_, PyAny>, exposure: f32) -> PyResult<()> {
    guard(|| {
        if !exposure.is_finite() {
            return Err(PyValueError::new_err("exposure must be finite"));
        }
        let a = image_arg_any(img, "img")?;
        let i = image_arg(&a, "img")?;
        let v = i.view();
        parallel(py, || png_io::write_png_srgb(&path, &v, exposure))?.map_err(to_py)
    })
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(reflect, m)?)?;
    m.add_function(wrap_pyfunction!(sphere_uv, m)?)?;
    m.add_function(wrap_pyfunction!(sphere_dir, m)?)?;
    m.add_function(wrap_pyfunction!(latlong_uv, m)?)?;
    m.add_function(wrap_pyfunction!(latlong_dir, m)?)?;
    m.add_function(wrap_pyfunction!(latlong_lookup, m)?)?;
    m.add_function(wrap_pyfunction!(spheremap_lookup, m)?)?;
    m.add_function(wrap_pyfunction!(latlong_to_spheremap, m)?)?;
    m.add_function(wrap_pyfunction!(camera_frame, m)?)?;
    m.add_function(wrap_pyfunction!(render_mirror_sphere, m)?)?;
    m.add_function(wrap_pyfunction!(read_exr, m)?)?;
    m.add_function(wrap_pyfunction!(write_exr, m)?)?;
    m.add_function(wrap_pyfunction!(write_png, m)?)?;
    m.add("BadFileError", m.py().get_type::<BadFileError>())?;
    m.add(
        "UnsupportedFormatError",
        m.py().get_type::<UnsupportedFormatError>(),
    )?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    envmap::register(m)?;
    render::register(m)?;
    mesh::register(m)?;
    field::register(m)?;
    util::register(m)?;
    Ok(())
}
