//! Bindings of the renderers ([`crate::render`]): `render(...)` of the analytic mirror sphere
//! or of a triangle mesh (through the gate [`crate::geometry::mesh::Mesh::new`] and a
//! [`Bvh`], passed as the `Object`'s shape and mesh) with any shading method, into fresh
//! arrays or the caller's (`out=`); `render_mirror_sphere` (the exact/sphere-map API of
//! [`crate::render::mirror_sphere`]); and `reflection_field` ([`crate::render::field`]: the
//! per-pixel reflected directions and their differentials of a mirror sphere, for filtered
//! lookups in any parametrization). Conversion and errors follow the rules in the parent
//! module.

use super::geometry::gate;
use super::{
    array, env_arg, guard, image_arg_any, mat3_arg, parallel, radiance_arg, to_array3, to_py,
};
use crate::envmap::prefilter::{dfg, sh9, Lobe, Prefilter, Source};
use crate::geometry::mesh::bvh::Bvh;
use crate::geometry::mesh::{Mesh, MeshReport};
use crate::geometry::sphere::Sphere;
use crate::math::microfacet::Distribution;
use crate::render::camera::Camera;
use crate::render::field::reflection_field as field;
use crate::render::glossy::{self, GlossyOptions, View};
use crate::render::matcap;
use crate::render::material::Material;
use crate::render::method::Method;
use crate::render::mirror_sphere;
use crate::render::prefiltered::{self, Prefiltered, Scale};
use crate::render::{
    render_checked, render_checked_into, render_sphere_checked, render_sphere_checked_into,
    FiniteImage, FiniteSphereMap, Frame, FrameOut, Object, Texgen,
};
use glam::DVec3;
use numpy::IxDyn;
use numpy::{Element, PyArrayDyn, PyArrayMethods, PyReadwriteArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::time::Instant;

/// The camera of a `width` × `height` frame (both positive) from the look-at arguments
/// ([`Camera::look_at`]: Mitsuba's camera, `fov` along x).
fn camera_arg(
    origin: [f64; 3],
    target: [f64; 3],
    up: [f64; 3],
    fov: f64,
    width: i64,
    height: i64,
) -> PyResult<Camera> {
    if width <= 0 || height <= 0 {
        return Err(PyValueError::new_err(format!(
            "width and height must be positive, got {width}x{height}"
        )));
    }
    Camera::look_at(origin, target, up, fov, width as usize, height as usize).map_err(to_py)
}

/// `value` as a count, which must be positive (else a `ValueError` naming `name`).
fn positive(name: &str, value: i64) -> PyResult<usize> {
    if value <= 0 {
        return Err(PyValueError::new_err(format!(
            "{name} must be positive, got {value}"
        )));
    }
    Ok(usize::try_from(value).unwrap_or(usize::MAX))
}

/// The `mesh` argument through the gate: a mesh dict (`positions`, `normals` (may be None or
/// absent), `faces`, as `generate_mesh`/`load_mesh`/`make_mesh` return) or a
/// `(positions, normals, faces)` sequence.
fn mesh_arg(obj: &Bound<'_, PyAny>) -> PyResult<(Mesh, MeshReport)> {
    if let Ok(d) = obj.cast::<PyDict>() {
        let key = |k: &str| -> PyResult<Bound<'_, PyAny>> {
            d.get_item(k)?
                .ok_or_else(|| PyValueError::new_err(format!("mesh dict has no key {k:?}")))
        };
        let normals = d.get_item("normals")?;
        return gate(&key("positions")?, normals.as_ref(), &key("faces")?);
    }
    let items: Vec<Bound<'_, PyAny>> = obj.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "mesh must be a dict (positions, normals, faces) or a (positions, normals, faces) \
             sequence, got {}",
            obj.get_type()
                .name()
                .map_or_else(|_| "?".into(), |n| n.to_string())
        ))
    })?;
    let [p, n, f] = items.as_slice() else {
        return Err(PyValueError::new_err(format!(
            "mesh sequence must be (positions, normals, faces), got {} items",
            items.len()
        )));
    };
    gate(p, Some(n), f)
}

/// The keys of a frame's arrays, in `render`'s dict and in its `out` argument.
const OUT_KEYS: [&str; 5] = ["color", "mask", "coverage", "normals", "depth"];

/// The `out` argument of `render`: the dict's five arrays, checked (numpy array, dtype,
/// shape, C-contiguous, writable and not shared with another argument) and borrowed for
/// writing.
struct OutArrays<'py> {
    objects: Vec<Bound<'py, PyAny>>,
    color: PyReadwriteArrayDyn<'py, f32>,
    mask: PyReadwriteArrayDyn<'py, bool>,
    coverage: PyReadwriteArrayDyn<'py, f32>,
    normals: PyReadwriteArrayDyn<'py, f32>,
    depth: PyReadwriteArrayDyn<'py, f32>,
}

/// `out[key]` as a writable C-contiguous array of `T` with shape `shape`.
fn out_array<'py, T: Element>(
    out: &Bound<'py, PyDict>,
    key: &str,
    dtype: &str,
    shape: &[usize],
    objects: &mut Vec<Bound<'py, PyAny>>,
) -> PyResult<PyReadwriteArrayDyn<'py, T>> {
    let obj = out.get_item(key)?.ok_or_else(|| {
        PyValueError::new_err(format!(
            "out has no key '{key}' (it needs {}, e.g. the dict a previous render \
             returned)",
            OUT_KEYS.join(", ")
        ))
    })?;
    let Ok(arr) = obj.cast::<numpy::PyUntypedArray>() else {
        return Err(PyTypeError::new_err(format!(
            "out['{key}'] must be a numpy.ndarray of {dtype}, got {}",
            obj.get_type().name()?
        )));
    };
    let Ok(typed) = obj.cast::<PyArrayDyn<T>>() else {
        return Err(PyTypeError::new_err(format!(
            "out['{key}'] must have dtype {dtype}, got {}",
            arr.dtype()
        )));
    };
    if typed.shape() != shape {
        return Err(PyValueError::new_err(format!(
            "out['{key}'] must have shape {shape:?} for this frame, got {:?}",
            typed.shape()
        )));
    }
    if !typed.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "out['{key}'] must be C-contiguous (numpy.ascontiguousarray makes a copy that is)"
        )));
    }
    let rw = typed.try_readwrite().map_err(|e| {
        PyValueError::new_err(format!(
            "out['{key}'] cannot be written: {e} (read-only, or shared with another argument)"
        ))
    })?;
    objects.push(obj.clone());
    Ok(rw)
}

fn out_arg<'py>(
    obj: &Bound<'py, PyAny>,
    h: usize,
    w: usize,
    ch: usize,
) -> PyResult<OutArrays<'py>> {
    let Ok(d) = obj.cast::<PyDict>() else {
        return Err(PyTypeError::new_err(format!(
            "out must be a dict of the arrays {} (e.g. the dict a previous render \
             returned), got {}",
            OUT_KEYS.join(", "),
            obj.get_type().name()?
        )));
    };
    let mut objects = Vec::with_capacity(5);
    let f32s = "float32";
    Ok(OutArrays {
        color: out_array(d, "color", f32s, &[h, w, ch], &mut objects)?,
        mask: out_array(d, "mask", "bool", &[h, w], &mut objects)?,
        coverage: out_array(d, "coverage", f32s, &[h, w], &mut objects)?,
        normals: out_array(d, "normals", f32s, &[h, w, 3], &mut objects)?,
        depth: out_array(d, "depth", f32s, &[h, w], &mut objects)?,
        objects,
    })
}

impl OutArrays<'_> {
    fn frame(&mut self) -> PyResult<FrameOut<'_>> {
        let bad = |e: numpy::AsSliceError| PyValueError::new_err(e.to_string());
        Ok(FrameOut {
            color: self.color.as_slice_mut().map_err(bad)?,
            mask: self.mask.as_slice_mut().map_err(bad)?,
            coverage: self.coverage.as_slice_mut().map_err(bad)?,
            normals: self.normals.as_slice_mut().map_err(bad)?,
            depth: self.depth.as_slice_mut().map_err(bad)?,
        })
    }
}

/// A fresh frame's arrays into `d`.
fn set_frame(d: &Bound<'_, PyDict>, f: Frame) -> PyResult<()> {
    let py = d.py();
    let c = f.color;
    let (h, w) = (c.height, c.width);
    d.set_item("color", to_array3(py, h, w, c.channels, c.data)?)?;
    d.set_item("mask", array(py, f.mask, &[h, w])?)?;
    d.set_item("coverage", to_array3(py, h, w, 0, f.coverage)?)?;
    d.set_item("normals", to_array3(py, h, w, 3, f.normals)?)?;
    d.set_item("depth", to_array3(py, h, w, 0, f.depth)?)?;
    Ok(())
}

/// What the mesh gate changed, as the `mesh_report` dict.
fn report_dict<'py>(
    py: Python<'py>,
    triangles: usize,
    report: &MeshReport,
) -> PyResult<Bound<'py, PyDict>> {
    let rep = PyDict::new(py);
    rep.set_item("triangles", triangles)?;
    rep.set_item("normals_computed", report.normals_computed)?;
    rep.set_item("skipped_degenerate", report.skipped_degenerate)?;
    rep.set_item("skipped_non_finite", report.skipped_non_finite)?;
    Ok(rep)
}

/// The checked sphere map with its view (`smap_view`) and `texgen`, or `None` without a map
/// (then neither may be given).
fn map_input<'a>(
    map: Option<FiniteImage<'a>>,
    smap_view: Option<&Bound<'_, PyAny>>,
    texgen: Texgen,
) -> PyResult<Option<FiniteSphereMap<'a>>> {
    let view = match smap_view {
        Some(v) if !v.is_none() => Some(mat3_arg(Some(v), "smap_view")?),
        _ => None,
    };
    if map.is_none() && view.is_some() {
        return Err(PyValueError::new_err("smap_view given without smap"));
    }
    if map.is_none() && texgen != Texgen::Stable {
        return Err(PyValueError::new_err(
            "texgen applies to the sphere-map methods (it addresses smap); pass smap",
        ));
    }
    Ok(map.map(|m| FiniteSphereMap {
        map: m,
        view,
        texgen,
    }))
}

/// Renders a mirror object in the lat-long environment `env` (H, W, C) with Mitsuba's camera:
/// the sphere `center`, `radius` (default the unit sphere at the origin), or `mesh` (a mesh
/// dict as `generate_mesh`/`load_mesh`/`make_mesh` return, or `(positions, normals, faces)`;
/// passed through the mesh gate, then a BVH is built), with
/// `method` (``exact``, ``spheremap-pixel``, ``spheremap-vertex`` (meshes only),
/// ``spheremap-stale``, ``spheremap-eyelocked``). `smap` (N, N, C) is the sphere map the
/// spheremap methods read and `smap_view` the eye→world rotation of the view it was made for
/// (default: this camera's; required by ``spheremap-stale``). `samples` = k gives k×k
/// stratified rays per pixel, box-filtered. `texgen` (``stable``, ``gl``) is how
/// ``spheremap-pixel`` and ``spheremap-vertex`` compute the map's coordinates: the
/// cancellation-free formula, or GL's own float32 arithmetic (``src/render/mod.rs``). Returns a dict: ``color`` float32 (H, W, C),
/// ``mask`` bool (H, W) and ``normals`` float32 (H, W, 3) and ``depth`` float32 (H, W)
/// (distance from the camera origin along the ray, 0 on a miss) of the pixel-centre ray,
/// ``coverage`` float32 (H, W) (fraction of rays that hit), ``time_s`` (the core's render).
/// With a mesh also ``mesh_report`` (dict: ``triangles`` kept, and what the gate changed:
/// ``normals_computed``, ``skipped_degenerate``, ``skipped_non_finite``) and ``bvh_build_s``
/// (the BVH build, not part of ``time_s``).
///
/// ``out``: a dict with the five arrays ``color``, ``mask``, ``coverage``, ``normals``,
/// ``depth`` of this frame's dtypes and shapes, writable and C-contiguous (e.g. the dict a
/// previous ``render`` returned): the frame is written into them, and the returned dict
/// holds those same arrays (numpy's ``out=`` convention; on an error their contents are
/// unspecified). Without it the arrays are fresh.
#[pyfunction]
#[pyo3(signature = (env, *, origin, target, up = [0.0, 1.0, 0.0], fov = 40.0, width = 256,
    height = 256, method = "exact", center = None, radius = None, mesh = None, smap = None,
    smap_view = None, samples = 1, out = None, texgen = "stable"))]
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
    center: Option<[f64; 3]>,
    radius: Option<f64>,
    mesh: Option<&Bound<'py, PyAny>>,
    smap: Option<&Bound<'py, PyAny>>,
    smap_view: Option<&Bound<'py, PyAny>>,
    samples: i64,
    out: Option<&Bound<'py, PyAny>>,
    texgen: &str,
) -> PyResult<Bound<'py, PyDict>> {
    guard(|| {
        let texgen: Texgen = texgen.parse().map_err(to_py)?;
        let cam = camera_arg(origin, target, up, fov, width, height)?;
        let k = positive("samples", samples)?;
        let method: Method = method.parse().map_err(to_py)?;
        let a = env_arg(env, "env")?;
        let e = a.radiance("env")?;
        let ev = FiniteImage::checked_by_caller(e.view());
        let (w, h) = (cam.width, cam.height);
        let object = object_spec(center, radius, mesh)?;
        let map_floats = smap
            .filter(|s| !s.is_none())
            .map(|s| image_arg_any(s, "smap"))
            .transpose()?;
        let map = map_floats
            .as_ref()
            .map(|m| radiance_arg(m, "smap"))
            .transpose()?;
        let map_ok = map
            .as_ref()
            .map(|m| FiniteImage::checked_by_caller(m.view()));
        let input = map_input(map_ok, smap_view, texgen)?;
        let mut out = out
            .filter(|o| !o.is_none())
            .map(|o| out_arg(o, h, w, e.channels))
            .transpose()?;
        let d = PyDict::new(py);
        // Into the caller's arrays (`time_s` only comes back), or a fresh frame.
        let (time_s, fresh) = match object {
            ObjectSpec::Mesh(m, report) => {
                let triangles = m.triangles.len();
                let frame_out = out.as_mut().map(OutArrays::frame).transpose()?;
                let (r, build_s) = parallel(py, || {
                    let t0 = Instant::now();
                    let bvh = Bvh::new(m);
                    let build_s = t0.elapsed().as_secs_f64();
                    let object = Object {
                        shape: &bvh,
                        mesh: Some(bvh.mesh()),
                    };
                    let r = match frame_out {
                        Some(o) => render_checked_into(ev, &cam, object, method, input, k, o)
                            .map(|t| (t, None)),
                        None => render_checked(ev, &cam, object, method, input, k)
                            .map(|f| (f.time_s, Some(f))),
                    };
                    (r, build_s)
                })?;
                let r = r.map_err(to_py)?;
                d.set_item("mesh_report", report_dict(py, triangles, &report)?)?;
                d.set_item("bvh_build_s", build_s)?;
                r
            }
            ObjectSpec::Sphere(sphere) => {
                let frame_out = out.as_mut().map(OutArrays::frame).transpose()?;
                parallel(py, || match frame_out {
                    Some(o) => render_sphere_checked_into(ev, &cam, &sphere, method, input, k, o)
                        .map(|t| (t, None)),
                    None => render_sphere_checked(ev, &cam, &sphere, method, input, k)
                        .map(|f| (f.time_s, Some(f))),
                })?
                .map_err(to_py)?
            }
        };
        match (fresh, out) {
            (Some(f), _) => set_frame(&d, f)?,
            (None, Some(o)) => {
                for (key, obj) in OUT_KEYS.iter().zip(&o.objects) {
                    d.set_item(key, obj)?;
                }
            }
            (None, None) => unreachable!("a render without out makes a fresh frame"),
        }
        d.set_item("time_s", time_s)?;
        Ok(d)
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
        let cam = camera_arg(origin, target, up, fov, width, height)?;
        let a = env_arg(env, "env")?;
        let e = a.radiance("env")?;
        let sphere = Sphere {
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
            .map(|m| radiance_arg(m, "smap"))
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
        let cam = camera_arg(origin, target, up, fov, width, height)?;
        let (w, h) = (cam.width, cam.height);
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
    m.add_function(wrap_pyfunction!(render, m)?)?;
    m.add_function(wrap_pyfunction!(render_mirror_sphere, m)?)?;
    m.add_function(wrap_pyfunction!(reflection_field, m)?)?;
    register_glossy(m)?;
    Ok(())
}

// --------------------------------------------------------------------------------------------
// Rough and diffuse materials: the exact render (crate::render::glossy)
// --------------------------------------------------------------------------------------------

/// The `material` argument: a dict `{"type": "roughconductor", "alpha": a, "distribution":
/// "ggx" | "beckmann"}`, `{"type": "diffuse", "color": [r, g, b]}` or `{"type": "mirror"}`.
pub(super) fn material_arg(obj: &Bound<'_, PyAny>) -> PyResult<Material> {
    let Ok(d) = obj.cast::<PyDict>() else {
        return Err(PyTypeError::new_err(
            "material must be a dict with a 'type' (roughconductor, diffuse or mirror)",
        ));
    };
    let kind: String = d
        .get_item("type")?
        .ok_or_else(|| PyValueError::new_err("material dict has no 'type'"))?
        .extract()?;
    match kind.as_str() {
        "mirror" => Ok(Material::Mirror),
        "roughconductor" => {
            let alpha: f64 = d
                .get_item("alpha")?
                .ok_or_else(|| PyValueError::new_err("roughconductor needs 'alpha'"))?
                .extract()?;
            let dist: String = match d.get_item("distribution")? {
                Some(v) => v.extract()?,
                None => "ggx".into(),
            };
            let dist = Distribution::from_name(&dist).ok_or_else(|| {
                PyValueError::new_err(format!(
                    "distribution must be 'ggx' or 'beckmann', got {dist:?}"
                ))
            })?;
            Material::rough(dist, alpha).map_err(to_py)
        }
        "diffuse" => {
            let c: Vec<f64> = d
                .get_item("color")?
                .ok_or_else(|| PyValueError::new_err("diffuse needs 'color'"))?
                .extract()?;
            Material::diffuse(&c).map_err(to_py)
        }
        other => Err(PyValueError::new_err(format!(
            "material type must be roughconductor, diffuse or mirror, got {other:?}"
        ))),
    }
}

/// The object arguments of a render: `mesh` (through the gate) or else the sphere (`center`
/// 0 and `radius` 1 unless given); both is an error.
enum ObjectSpec {
    Sphere(Sphere),
    Mesh(Mesh, MeshReport),
}

fn object_spec(
    center: Option<[f64; 3]>,
    radius: Option<f64>,
    mesh: Option<&Bound<'_, PyAny>>,
) -> PyResult<ObjectSpec> {
    match mesh.filter(|m| !m.is_none()) {
        Some(_) if center.is_some() || radius.is_some() => Err(PyValueError::new_err(
            "give either mesh or center/radius (the sphere), not both",
        )),
        Some(m) => {
            let (m, report) = mesh_arg(m)?;
            Ok(ObjectSpec::Mesh(m, report))
        }
        None => Ok(ObjectSpec::Sphere(Sphere {
            center: DVec3::from(center.unwrap_or([0.0; 3])),
            radius: radius.unwrap_or(1.0),
        })),
    }
}

/// The object of a render: the analytic sphere or a mesh through the gate and its BVH.
pub(super) enum ObjectArg {
    Sphere(Sphere),
    Mesh(Box<Bvh>, MeshReport, usize),
}

impl ObjectArg {
    pub(super) fn new(
        center: Option<[f64; 3]>,
        radius: Option<f64>,
        mesh: Option<&Bound<'_, PyAny>>,
        eye: DVec3,
    ) -> PyResult<Self> {
        match object_spec(center, radius, mesh)? {
            ObjectSpec::Mesh(m, report) => {
                let n = m.triangles.len();
                Ok(ObjectArg::Mesh(Box::new(Bvh::new(m)), report, n))
            }
            ObjectSpec::Sphere(s) => {
                s.check_outside(eye).map_err(to_py)?;
                Ok(ObjectArg::Sphere(s))
            }
        }
    }

    pub(super) fn shape(&self) -> &dyn crate::geometry::shape::Shape {
        match self {
            ObjectArg::Sphere(s) => s,
            ObjectArg::Mesh(b, _, _) => b.as_ref(),
        }
    }

    pub(super) fn mesh(&self) -> Option<&Mesh> {
        match self {
            ObjectArg::Sphere(_) => None,
            ObjectArg::Mesh(b, _, _) => Some(b.mesh()),
        }
    }

    pub(super) fn report(&self, d: &Bound<'_, PyDict>) -> PyResult<()> {
        if let ObjectArg::Mesh(_, r, n) = self {
            d.set_item("mesh_report", report_dict(d.py(), *n, r)?)?;
        }
        Ok(())
    }
}

/// Renders an object of a rough or diffuse `material` (see `material_arg`; a mirror too) in
/// the lat-long environment `env` exactly: the BSDF lobe integrated against the environment
/// by Monte Carlo with `spp` rays per pixel over each pixel's square, seeded by `seed`
/// (reproducible), one bounce (`occlusion=False`: reflected rays never meet the object) with
/// the camera ray's view (`view="eye"`: the camera axis for every pixel). Returns a dict:
/// ``color`` float32 (H, W, C), ``variance`` (the estimated variance of each value),
/// ``mask``, ``coverage``, ``normals``, ``depth`` (as ``render``), ``time_s``, with a mesh
/// ``mesh_report``.
#[pyfunction]
#[pyo3(signature = (env, *, origin, target, up = [0.0, 1.0, 0.0], fov = 40.0, width = 256,
    height = 256, material, center = None, radius = None, mesh = None, spp = 64, seed = 0,
    occlusion = true, view = "ray"))]
fn render_glossy<'py>(
    py: Python<'py>,
    env: &Bound<'py, PyAny>,
    origin: [f64; 3],
    target: [f64; 3],
    up: [f64; 3],
    fov: f64,
    width: i64,
    height: i64,
    material: &Bound<'py, PyAny>,
    center: Option<[f64; 3]>,
    radius: Option<f64>,
    mesh: Option<&Bound<'py, PyAny>>,
    spp: i64,
    seed: u64,
    occlusion: bool,
    view: &str,
) -> PyResult<Bound<'py, PyDict>> {
    guard(|| {
        let cam = camera_arg(origin, target, up, fov, width, height)?;
        let spp = positive("spp", spp)?;
        let view = match view {
            "ray" => View::Ray,
            "eye" => View::Eye,
            other => {
                return Err(PyValueError::new_err(format!(
                    "view must be 'ray' or 'eye', got {other:?}"
                )))
            }
        };
        let mat = material_arg(material)?;
        let a = env_arg(env, "env")?;
        let e = a.radiance("env")?;
        let object = ObjectArg::new(center, radius, mesh, cam.origin)?;
        let opts = GlossyOptions {
            spp,
            seed,
            occlusion,
            view,
        };
        let ev = e.view();
        let shape = object.shape();
        let f =
            parallel(py, || glossy::render_glossy(&ev, &cam, shape, mat, opts))?.map_err(to_py)?;
        let d = PyDict::new(py);
        let (h, w, ch) = (cam.height, cam.width, e.channels);
        d.set_item("variance", to_array3(py, h, w, ch, f.variance)?)?;
        let time_s = f.frame.time_s;
        set_frame(&d, f.frame)?;
        d.set_item("time_s", time_s)?;
        object.report(&d)?;
        Ok(d)
    })
}

/// The split sum's scale of a material: a rough conductor's albedo curve (`albedo`, the
/// caller's copy of `albedo_curve(material)`, or computed here), a diffuse albedo.
fn scale_of(mat: Material, albedo: Option<Vec<f64>>) -> PyResult<Scale> {
    match (mat, albedo) {
        (Material::RoughConductor(m), None) => Ok(Scale::Rough(dfg::albedo_curve(&m))),
        (Material::RoughConductor(_), Some(values)) => Ok(Scale::Rough(albedo_arg(values)?)),
        (_, Some(_)) => Err(PyValueError::new_err(
            "albedo is a rough conductor's E(mu) curve; this material has none",
        )),
        (Material::Diffuse(a), None) => Ok(Scale::Diffuse(a)),
        (Material::Mirror, None) => Err(PyValueError::new_err(
            "a mirror's map methods are render(...)'s; this takes roughconductor or diffuse",
        )),
    }
}

/// An albedo curve given by the caller: `CURVE_NODES` values, each finite in [0, 1] (an
/// albedo with Fresnel 1 never exceeds 1).
pub(super) fn albedo_arg(values: Vec<f64>) -> PyResult<dfg::AlbedoCurve> {
    if values.len() != dfg::CURVE_NODES {
        return Err(PyValueError::new_err(format!(
            "albedo must hold {} values (albedo_curve(material)), got {}",
            dfg::CURVE_NODES,
            values.len()
        )));
    }
    if let Some(i) = values.iter().position(|v| !(0.0..=1.0).contains(v)) {
        return Err(PyValueError::new_err(format!(
            "albedo[{i}] = {} is not in [0, 1]",
            values[i]
        )));
    }
    Ok(dfg::AlbedoCurve { values })
}

fn lobe_of(mat: Material) -> Lobe {
    match mat {
        Material::RoughConductor(m) => Lobe::Specular(m),
        _ => Lobe::Cosine,
    }
}

/// Renders a rough or diffuse object with a map method (``spheremap-pixel``, ``-vertex``
/// (meshes, maps only), ``-stale``, ``-eyelocked``) reading one prefiltered form: ``smap``
/// (an (N, N, C) sphere map of the material's lobe, e.g. from ``prefilter_map``), ``sh9``
/// (a (9, C) coefficient array, with the lobe's band factors) or ``direct=True`` (the
/// prefilter evaluated at every lookup, ``prefilter_samples`` per direction: the split sum
/// without a map). The colour is the lookup (``R`` for a rough conductor, the normal for
/// diffuse) times ``E(n·v)`` or the albedo (``src/render/prefiltered.rs``). ``view``: the
/// eye→world rotation the map (or the eye-locked frame) was made for; ``samples`` = k: k×k
/// rays per pixel. ``albedo``: a rough conductor's ``albedo_curve(material)``, when the caller
/// keeps one per material (a real-time renderer's DFG table: the same for every frame and
/// environment); computed here when not given (~18 ms). ``albedo_in_map=True``: ``smap``'s
/// texels already hold the albedo (``prefilter_map(form="ball")``), so the scale is 1.
/// Returns the frame dict of ``render``.
#[pyfunction]
#[pyo3(signature = (env, *, origin, target, up = [0.0, 1.0, 0.0], fov = 40.0, width = 256,
    height = 256, material, method = "spheremap-pixel", center = None, radius = None,
    mesh = None, smap = None, sh9 = None, direct = false, view = None, samples = 1,
    prefilter_samples = 64, albedo = None, albedo_in_map = false))]
fn render_prefiltered<'py>(
    py: Python<'py>,
    env: &Bound<'py, PyAny>,
    origin: [f64; 3],
    target: [f64; 3],
    up: [f64; 3],
    fov: f64,
    width: i64,
    height: i64,
    material: &Bound<'py, PyAny>,
    method: &str,
    center: Option<[f64; 3]>,
    radius: Option<f64>,
    mesh: Option<&Bound<'py, PyAny>>,
    smap: Option<&Bound<'py, PyAny>>,
    sh9: Option<&Bound<'py, PyAny>>,
    direct: bool,
    view: Option<&Bound<'py, PyAny>>,
    samples: i64,
    prefilter_samples: i64,
    albedo: Option<Vec<f64>>,
    albedo_in_map: bool,
) -> PyResult<Bound<'py, PyDict>> {
    guard(|| {
        let cam = camera_arg(origin, target, up, fov, width, height)?;
        let k = positive("samples", samples)?;
        if albedo_in_map && (smap.is_none_or(PyAnyMethods::is_none) || albedo.is_some()) {
            return Err(PyValueError::new_err(
                "albedo_in_map=True takes an smap (a ball map) and no albedo",
            ));
        }
        let m = positive("prefilter_samples", prefilter_samples)?;
        let method: Method = method.parse().map_err(to_py)?;
        let mat = material_arg(material)?;
        let smap = smap.filter(|s| !s.is_none());
        let sh9 = sh9.filter(|s| !s.is_none());
        if usize::from(smap.is_some()) + usize::from(sh9.is_some()) + usize::from(direct) != 1 {
            return Err(PyValueError::new_err(
                "give exactly one of smap, sh9 or direct=True",
            ));
        }
        let a = env_arg(env, "env")?;
        let e = a.radiance("env")?;
        let object = ObjectArg::new(center, radius, mesh, cam.origin)?;
        let map_floats = smap.map(|s| image_arg_any(s, "smap")).transpose()?;
        let map = map_floats
            .as_ref()
            .map(|m| radiance_arg(m, "smap"))
            .transpose()?;
        let coeffs = sh9.map(super::envmap::sh9_arg).transpose()?;
        let view = match view {
            Some(v) if !v.is_none() => Some(mat3_arg(Some(v), "view")?),
            _ => None,
        };
        let ev = e.view();
        let (shape, mesh_ref) = (object.shape(), object.mesh());
        let frame = parallel(py, || {
            let scale = match (albedo_in_map, mat) {
                (true, Material::RoughConductor(_)) => Scale::Rough(dfg::AlbedoCurve::unit()),
                (true, _) => {
                    return Err(PyValueError::new_err(
                        "albedo_in_map=True is a rough conductor's (its ball map)",
                    ))
                }
                (false, _) => scale_of(mat, albedo)?,
            };
            let lobe = lobe_of(mat);
            let run = |pf: &Prefiltered<'_>| {
                prefiltered::render_prefiltered(
                    &ev, &cam, shape, mesh_ref, method, pf, &scale, view, k,
                )
                .map_err(to_py)
            };
            if let Some(mp) = &map {
                run(&Prefiltered::Map(mp.view()))
            } else if let Some(c) = coeffs {
                run(&Prefiltered::Sh9(c, sh9::band_factors(&lobe)))
            } else {
                let source = Source::for_lobe(&ev, &lobe, m).map_err(to_py)?;
                let pf = Prefilter::new(&source, lobe, m).map_err(to_py)?;
                run(&Prefiltered::Direct(&pf))
            }
        })??;
        let d = PyDict::new(py);
        let time_s = frame.time_s;
        set_frame(&d, frame)?;
        d.set_item("time_s", time_s)?;
        object.report(&d)?;
        Ok(d)
    })
}

/// Renders an object with a matcap (an (N, N, C) lit-sphere image in the sphere map's layout,
/// indexed by the eye-space normal: ``u = ½ + ½ n_x``, ``v = ½ + ½ n_y``;
/// ``src/render/matcap.rs``), ``samples`` = k: k×k rays per pixel; misses see ``env``.
/// Returns the frame dict of ``render``.
#[pyfunction]
#[pyo3(signature = (env, *, origin, target, up = [0.0, 1.0, 0.0], fov = 40.0, width = 256,
    height = 256, matcap, center = None, radius = None, mesh = None, samples = 1))]
fn render_matcap<'py>(
    py: Python<'py>,
    env: &Bound<'py, PyAny>,
    origin: [f64; 3],
    target: [f64; 3],
    up: [f64; 3],
    fov: f64,
    width: i64,
    height: i64,
    matcap: &Bound<'py, PyAny>,
    center: Option<[f64; 3]>,
    radius: Option<f64>,
    mesh: Option<&Bound<'py, PyAny>>,
    samples: i64,
) -> PyResult<Bound<'py, PyDict>> {
    guard(|| {
        let cam = camera_arg(origin, target, up, fov, width, height)?;
        let k = positive("samples", samples)?;
        let a = env_arg(env, "env")?;
        let e = a.radiance("env")?;
        let mf = image_arg_any(matcap, "matcap")?;
        let mc = radiance_arg(&mf, "matcap")?;
        let object = ObjectArg::new(center, radius, mesh, cam.origin)?;
        let (ev, mv) = (e.view(), mc.view());
        let shape = object.shape();
        let frame =
            parallel(py, || matcap::render_matcap(&ev, &cam, shape, &mv, k))?.map_err(to_py)?;
        let d = PyDict::new(py);
        let time_s = frame.time_s;
        set_frame(&d, frame)?;
        d.set_item("time_s", time_s)?;
        object.report(&d)?;
        Ok(d)
    })
}

/// A matcap of `material` (roughconductor or diffuse) lit by the lat-long `env` for the view
/// whose eye→world rotation is `view` (default identity), `size`² texels in the sphere map's
/// layout, built by the core: ``route="prefilter"`` the split sum (the prefiltered lobe times
/// ``E(n·v)``, ``prefilter_samples`` per direction, ``samples``² box samples per texel),
/// ``route="exact"`` the Monte-Carlo render of the lit sphere (``spp`` per texel, ``seed``;
/// ``src/render/glossy.rs``). Returns ``(image, variance or None, time_s)``.
#[pyfunction]
#[pyo3(signature = (env, *, material, size = 256, view = None, route = "prefilter",
    samples = 2, prefilter_samples = 64, spp = 256, seed = 0))]
#[allow(clippy::too_many_arguments)]
fn build_matcap<'py>(
    py: Python<'py>,
    env: &Bound<'py, PyAny>,
    material: &Bound<'py, PyAny>,
    size: i64,
    view: Option<&Bound<'py, PyAny>>,
    route: &str,
    samples: i64,
    prefilter_samples: i64,
    spp: i64,
    seed: u64,
) -> PyResult<(Bound<'py, PyAny>, Option<Bound<'py, PyAny>>, f64)> {
    guard(|| {
        for (name, v) in [
            ("size", size),
            ("samples", samples),
            ("prefilter_samples", prefilter_samples),
            ("spp", spp),
        ] {
            if v <= 0 {
                return Err(PyValueError::new_err(format!(
                    "{name} must be positive, got {v}"
                )));
            }
        }
        crate::util::limits::check_image("matcap", size as usize, size as usize, 4)
            .map_err(to_py)?;
        let mat = material_arg(material)?;
        let a = env_arg(env, "env")?;
        let e = a.radiance("env")?;
        let view = mat3_arg(view, "view")?;
        let ev = e.view();
        let n = size as usize;
        let ch = e.channels;
        match route {
            "prefilter" => {
                let (img, t) = parallel(py, || {
                    let t0 = Instant::now();
                    let scale = scale_of(mat, None)?;
                    let (lobe, m) = (lobe_of(mat), prefilter_samples as usize);
                    let source = Source::for_lobe(&ev, &lobe, m).map_err(to_py)?;
                    let pf = Prefilter::new(&source, lobe, m).map_err(to_py)?;
                    let img = matcap::matcap_split_sum(&pf, &scale, n, view, samples as usize)
                        .map_err(to_py)?;
                    Ok::<_, PyErr>((img, t0.elapsed().as_secs_f64()))
                })??;
                Ok((to_array3(py, n, n, ch, img.data)?, None, t))
            }
            "exact" => {
                let ((img, var), t) = parallel(py, || {
                    let t0 = Instant::now();
                    let r = glossy::render_lit_sphere(&ev, mat, n, view, spp as usize, seed);
                    r.map(|x| (x, t0.elapsed().as_secs_f64()))
                })?
                .map_err(to_py)?;
                Ok((
                    to_array3(py, n, n, ch, img.data)?,
                    Some(to_array3(py, n, n, ch, var)?),
                    t,
                ))
            }
            other => Err(PyValueError::new_err(format!(
                "route must be 'prefilter' or 'exact' (Mitsuba's is spheremap.mitsuba.matcap), \
                 got {other:?}"
            ))),
        }
    })
}

pub(super) fn register_glossy(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(render_glossy, m)?)?;
    m.add_function(wrap_pyfunction!(render_prefiltered, m)?)?;
    m.add_function(wrap_pyfunction!(render_matcap, m)?)?;
    m.add_function(wrap_pyfunction!(build_matcap, m)?)?;
    Ok(())
}
