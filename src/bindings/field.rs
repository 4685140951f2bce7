//! Binding of [`crate::reflection_field`]: the per-pixel reflected directions and their
//! differentials of a mirror sphere seen by Mitsuba's camera, for filtered lookups in any
//! parametrization. Conversion and errors follow the rules in the parent module.

use super::{guard, parallel, to_py};
use crate::camera::Camera;
use crate::mirror_sphere::Sphere;
use crate::reflection_field::reflection_field as field;
use glam::DVec3;
use numpy::{IxDyn, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The reflection field of a mirror sphere (``center``, ``radius``) seen by the camera
/// (``origin``, ``target``, ``up``, ``fov`` along x, ``width`` × ``height``): a dict with
/// ``mask`` bool (H, W), and float64 (H, W, 3) ``r`` (world reflected direction of the
/// pixel-centre ray, what the ``exact`` method looks up), ``dr_dx`` and ``dr_dy`` (its change
/// per pixel step along a row and down a column; zero off the object).
#[pyfunction]
#[pyo3(signature = (*, origin, target, up = [0.0, 1.0, 0.0], fov = 40.0, width = 256,
    height = 256, center = [0.0, 0.0, 0.0], radius = 1.0))]
#[allow(clippy::too_many_arguments)]
fn reflection_field<'py>(
    py: Python<'py>,
    origin: [f64; 3],
    target: [f64; 3],
    up: [f64; 3],
    fov: f64,
    width: i64,
    height: i64,
    center: [f64; 3],
    radius: f64,
) -> PyResult<Bound<'py, PyDict>> {
    guard(|| {
        if width <= 0 || height <= 0 {
            return Err(PyValueError::new_err(format!(
                "width and height must be positive, got {width}x{height}"
            )));
        }
        let (w, h) = (width as usize, height as usize);
        let cam = Camera::look_at(origin, target, up, fov, w, h).map_err(to_py)?;
        let sphere = Sphere {
            center: DVec3::from(center),
            radius,
        };
        sphere.check_outside(cam.origin).map_err(to_py)?;
        let f = parallel(py, || field(&cam, &sphere))?.map_err(to_py)?;
        let d = PyDict::new(py);
        let mask = numpy::PyArray1::from_vec(py, f.mask)
            .reshape(IxDyn(&[h, w]))
            .expect("length matches shape");
        d.set_item("mask", mask)?;
        for (name, v) in [("r", f.r), ("dr_dx", f.dr_dx), ("dr_dy", f.dr_dy)] {
            let flat: Vec<f64> = v.into_iter().flatten().collect();
            let a = numpy::PyArray1::from_vec(py, flat)
                .reshape(IxDyn(&[h, w, 3]))
                .expect("length matches shape");
            d.set_item(name, a)?;
        }
        Ok(d)
    })
}

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(reflection_field, m)?)?;
    Ok(())
}
