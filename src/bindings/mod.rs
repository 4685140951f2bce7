//! The Python binding layer (`spheremap._core`): the only module that knows about pyo3. It
//! mirrors the core's folders, one file each: `math.rs` (element-wise direction functions),
//! `image.rs` (image files), `envmap.rs` (environment maps, lookups, conversions),
//! `geometry.rs` (meshes), `render.rs` (the renderers and the reflection field), `util.rs`
//! (the worker pool's settings). This file holds the module table, the error mapping, the
//! panic guard, the pool helper `parallel` and the argument conversions they share.
//!
//! Each function converts its inputs (numpy arrays of float32/float64, checked for dtype,
//! shape and finiteness; the images used *as radiance* — the renderers' environment and
//! sphere map, the panorama a sphere map is built from — also for negative values, refused:
//! [`radiance_arg`]; a lat-long `env` may also be an immutable `EnvMap`, checked once per map:
//! [`EnvArg`]), runs the core call through `parallel` (the GIL released, inside
//! the core's worker pool), and maps the core's [`Error`] kinds to Python exceptions:
//! `Invalid` → `ValueError`, `NotFound` → `FileNotFoundError`, `BadFile` →
//! `BadFileError(ValueError)`, `Unsupported` → `UnsupportedFormatError(ValueError)`,
//! `TooLarge` → `MemoryError`, `Io` → `OSError`; a wrong dtype or a non-array is a
//! `TypeError`. A panic never crosses: `guard` turns one into a `RuntimeError` that says it
//! is a bug. Non-contiguous arrays are copied once, deliberately.

mod envmap;
mod geometry;
mod image;
mod math;
mod render;
mod util;

use crate::error::Error;
use crate::image::ImageView;
use crate::math::batch::{first_bad_radiance, first_non_finite};
use crate::util::threads;
use glam::DMat3;
use num_traits::Float;
use numpy::{
    Element, IxDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::{
    PyFileNotFoundError, PyMemoryError, PyOSError, PyRuntimeError, PyRuntimeWarning, PyTypeError,
    PyValueError,
};
use pyo3::prelude::*;
use std::borrow::Cow;
use std::ffi::CString;
use std::panic::{catch_unwind, AssertUnwindSafe};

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

/// The error for `img`'s first NaN, ±∞ or negative value, at flat index `k` (the radiance
/// rule below).
fn bad_radiance_error(name: &str, img: &ImageArg<'_>, k: usize) -> PyErr {
    let v = img.data[k];
    if !v.is_finite() {
        return non_finite_error(name, img, k);
    }
    let px = k / img.channels;
    let count = img.data.iter().filter(|x| **x < 0.0).count();
    PyValueError::new_err(format!(
        "{name} has {count} negative value(s), the first {v:e} at (row {}, col {}): radiance \
         handed to the core must be >= 0; clean the array first with \
         spheremap.panoramas.clean (clamps negatives to 0 and counts them, as files are loaded)",
        px / img.width,
        px % img.width
    ))
}

/// [`image_values`] of an image used **as radiance**: the renderers' environment and sphere
/// map (`render`, `render_mirror_sphere`) and the panorama a sphere map is built from
/// (`latlong_to_spheremap`). The one rule for radiance handed to the core as an array is the
/// files' policy made strict: NaN/±∞ is an error, and so is a negative value (file loading
/// clamps and counts negatives before the core sees them, `spheremap.panoramas.clean`; an
/// array is the caller's to clean, with that same function). Both name the first bad pixel.
/// Containers of any data — `EnvMap` faces, lookups, resampling, a function's values (maps
/// of directions or differences are legitimate) — check finiteness only ([`image_arg`]);
/// what they hold is checked when it is rendered.
fn radiance_arg<'a>(a: &'a Floats<'_>, name: &str) -> PyResult<ImageArg<'a>> {
    let img = image_values(a, name)?;
    let first = first_bad(a.py(), &img.data, true)?;
    refuse_bad(img, name, true, first)
}

/// The index of `data`'s first value that breaks the rule: finiteness, or with `radiance`
/// the radiance rule of [`radiance_arg`] (one pass, in the worker pool).
fn first_bad(py: Python<'_>, data: &[f32], radiance: bool) -> PyResult<Option<usize>> {
    parallel(py, || {
        if radiance {
            first_bad_radiance(data)
        } else {
            first_non_finite(data)
        }
    })
}

/// `img`, or the rule's error naming `name` and the pixel of `first`, the index of its first
/// value that breaks the rule ([`first_bad`]).
fn refuse_bad<'a>(
    img: ImageArg<'a>,
    name: &str,
    radiance: bool,
    first: Option<usize>,
) -> PyResult<ImageArg<'a>> {
    match first {
        None => Ok(img),
        Some(k) if radiance => Err(bad_radiance_error(name, &img, k)),
        Some(k) => Err(non_finite_error(name, &img, k)),
    }
}

/// An environment argument (`env`): a numpy lat-long array, or a lat-long `EnvMap`
/// (`latlong_mitsuba`). An array can change between calls, so every call checks all of it;
/// a map cannot (the class is frozen, its buffer never reallocated, `faces` a read-only
/// view), so each check is done once per map and its answer kept
/// ([`envmap::PyEnvMap::first_bad`]): a renderer that loads its panorama once does not read
/// the whole of it again on every frame to check it. The same values, the same rules, the
/// same errors either way.
enum EnvArg<'py> {
    Array(Floats<'py>),
    Map(Bound<'py, envmap::PyEnvMap>),
}

/// `obj` as an [`EnvArg`]: the core's `EnvMap`, or the package's (`spheremap.EnvMap`, by
/// its `core`), of kind `latlong_mitsuba`; anything else is taken as an array.
fn env_arg<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<EnvArg<'py>> {
    let map = match obj.cast::<envmap::PyEnvMap>() {
        Ok(m) => Some(m.clone()),
        Err(_) if obj.cast::<PyUntypedArray>().is_err() => obj
            .getattr(pyo3::intern!(obj.py(), "core"))
            .ok()
            .and_then(|c| c.cast_into::<envmap::PyEnvMap>().ok()),
        Err(_) => None,
    };
    match map {
        Some(m) => {
            m.get().latlong(name)?;
            Ok(EnvArg::Map(m))
        }
        None => image_arg_any(obj, name).map(EnvArg::Array),
    }
}

impl EnvArg<'_> {
    /// The values, every one checked finite ([`image_arg`]'s rule).
    fn finite(&self, name: &str) -> PyResult<ImageArg<'_>> {
        match self {
            EnvArg::Array(a) => image_arg(a, name),
            EnvArg::Map(m) => m.get().checked(m.py(), name, false),
        }
    }

    /// The values, checked as radiance ([`radiance_arg`]'s rule).
    fn radiance(&self, name: &str) -> PyResult<ImageArg<'_>> {
        match self {
            EnvArg::Array(a) => radiance_arg(a, name),
            EnvArg::Map(m) => m.get().checked(m.py(), name, true),
        }
    }
}

/// [`image_values`] with every value checked finite.
fn image_arg<'a>(a: &'a Floats<'_>, name: &str) -> PyResult<ImageArg<'a>> {
    let img = image_values(a, name)?;
    let first = first_bad(a.py(), &img.data, false)?;
    refuse_bad(img, name, false, first)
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

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("BadFileError", m.py().get_type::<BadFileError>())?;
    m.add(
        "UnsupportedFormatError",
        m.py().get_type::<UnsupportedFormatError>(),
    )?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    math::register(m)?;
    image::register(m)?;
    envmap::register(m)?;
    geometry::register(m)?;
    render::register(m)?;
    util::register(m)?;
    Ok(())
}
