//! Binding of the reflection renderer ([`crate::render`]): `render(...)` of the analytic mirror
//! sphere with any shading method. (Meshes are wired once the BVH lands: the binding will
//! build a `Mesh` and its `Bvh` and pass both as the `Object`.) Conversion and errors follow
//! the rules in the parent module.

use super::{guard, image_arg, image_arg_any, mat3_arg, to_array3, to_py};
use crate::camera::Camera;
use crate::method::Method;
use crate::mirror_sphere::Sphere;
use crate::render::{render_sphere, SphereMapInput};
use glam::DVec3;
use numpy::IxDyn;
use numpy::PyArrayMethods;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Renders a mirror sphere in the lat-long environment `env` (H, W, C) with Mitsuba's camera
/// and `method` (``exact``, ``spheremap-pixel``, ``spheremap-vertex`` (meshes only),
/// ``spheremap-stale``, ``spheremap-eyelocked``). `smap` (N, N, C) is the sphere map the
/// spheremap methods read and `smap_view` the eye→world rotation of the view it was made for
/// (default: this camera's; required by ``spheremap-stale``). `samples` = k gives k×k
/// stratified rays per pixel, box-filtered. Returns a dict: ``color`` float32 (H, W, C),
/// ``mask`` bool (H, W) and ``normals`` float32 (H, W, 3) and ``depth`` float32 (H, W)
/// (distance from the camera origin along the ray, 0 on a miss) of the pixel-centre ray,
/// ``coverage`` float32 (H, W) (fraction of rays that hit), ``time_s`` (the core's render).
#[pyfunction]
#[pyo3(signature = (env, *, origin, target, up = [0.0, 1.0, 0.0], fov = 40.0, width = 256,
    height = 256, method = "exact", center = [0.0, 0.0, 0.0], radius = 1.0, smap = None,
    smap_view = None, samples = 1))]
fn render<'py>(
    py: Python<'py>,
    env: &Bound<'py, PyAny>,
    origin: [f64; 3],
    target: [f64; 3],
    up: [f64; 3],
    fov: f64,
    width: i64,
    height: i64,
    method: &str,
    center: [f64; 3],
    radius: f64,
    smap: Option<&Bound<'py, PyAny>>,
    smap_view: Option<&Bound<'py, PyAny>>,
    samples: i64,
) -> PyResult<Bound<'py, PyDict>> {
    guard(|| {
        if width <= 0 || height <= 0 {
            return Err(PyValueError::new_err(format!(
                "width and height must be positive, got {width}x{height}"
            )));
        }
        if samples <= 0 {
            return Err(PyValueError::new_err(format!(
                "samples must be positive, got {samples}"
            )));
        }
        let method: Method = method.parse().map_err(to_py)?;
        let a = image_arg_any(env, "env")?;
        let e = image_arg(&a, "env")?;
        let (w, h) = (width as usize, height as usize);
        let cam = Camera::look_at(origin, target, up, fov, w, h).map_err(to_py)?;
        let sphere = Sphere {
            center: DVec3::from(center),
            radius,
        };
        let map_floats = smap
            .filter(|s| !s.is_none())
            .map(|s| image_arg_any(s, "smap"))
            .transpose()?;
        let map = map_floats
            .as_ref()
            .map(|m| image_arg(m, "smap"))
            .transpose()?;
        let view = match smap_view {
            Some(v) if !v.is_none() => Some(mat3_arg(Some(v), "smap_view")?),
            _ => None,
        };
        if map.is_none() && view.is_some() {
            return Err(PyValueError::new_err("smap_view given without smap"));
        }
        let ev = e.view();
        let input = map.as_ref().map(|m| SphereMapInput {
            map: m.view(),
            view,
        });
        let k = usize::try_from(samples).unwrap_or(usize::MAX);
        let f = py
            .detach(|| render_sphere(&ev, &cam, &sphere, method, input, k))
            .map_err(to_py)?;
        let d = PyDict::new(py);
        let c = f.color;
        d.set_item(
            "color",
            to_array3(py, c.height, c.width, c.channels, c.data),
        )?;
        let mask = numpy::PyArray1::from_vec(py, f.mask)
            .reshape(IxDyn(&[h, w]))
            .expect("length matches shape");
        d.set_item("mask", mask)?;
        d.set_item("coverage", to_array3(py, h, w, 0, f.coverage))?;
        d.set_item("normals", to_array3(py, h, w, 3, f.normals))?;
        d.set_item("depth", to_array3(py, h, w, 0, f.depth))?;
        d.set_item("time_s", f.time_s)?;
        Ok(d)
    })
}

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(render, m)?)?;
    Ok(())
}
