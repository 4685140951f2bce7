//! Bindings of image files ([`crate::image`]): EXR, PNG and the other formats the core reads.
//! Writes are atomic ([`crate::util::atomic`]). Conversion and errors follow the rules in the
//! parent module.

use super::{guard, image_arg, image_arg_any, parallel, to_array3, to_py};
use crate::image::exr;
use crate::image::files::read_image;
use crate::image::png;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::path::PathBuf;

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
        let img = parallel(py, || exr::read_exr(&path, layer.as_deref()))?.map_err(to_py)?;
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
        parallel(py, || exr::write_exr(&path, &v))?.map_err(to_py)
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
        parallel(py, || png::write_png_srgb(&path, &v, exposure))?.map_err(to_py)
    })
}

/// Reads an image file (EXR with optional `layer`, Radiance HDR, PNG: 8/16-bit data is
/// sRGB-decoded) as float32 (H, W, 3), row 0 at the top.
#[pyfunction]
#[pyo3(name = "read_image", signature = (path, layer = None))]
pub fn read_image_py<'py>(
    py: Python<'py>,
    path: PathBuf,
    layer: Option<String>,
) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        let img = parallel(py, || read_image(&path, layer.as_deref()))?.map_err(to_py)?;
        to_array3(py, img.height, img.width, img.channels, img.data)
    })
}

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(read_exr, m)?)?;
    m.add_function(wrap_pyfunction!(write_exr, m)?)?;
    m.add_function(wrap_pyfunction!(write_png, m)?)?;
    m.add_function(wrap_pyfunction!(read_image_py, m)?)?;
    Ok(())
}
