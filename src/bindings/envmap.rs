//! Bindings for environment maps: the `EnvMap` class (any parametrization, lookups with every
//! filter, resampling), building a map from a Python radiance function in batches (the seed's
//! "fire_ray" route), the tessellated cube → sphere route, per-texel diagnostics, and image
//! files. Conversion and errors follow the rules in the parent module.

use super::{
    env_arg, first_bad, floats, guard, image_arg, image_arg_any, mat3_arg, parallel, refuse_bad,
    scan, to_array3, to_py, values, Floats, ImageArg,
};
use crate::envmap::convert::cube_tessellated::{sphere_map_from_cube_tessellated, Tessellation};
use crate::envmap::convert::footprint::{resample_footprint_into, FootprintPlan};
use crate::envmap::convert::latlong_to_cube::try_resample_contiguous;
use crate::envmap::convert::resample::{resample_into, Plan, Recon};
use crate::envmap::filter::filtered::{lookup_filtered, FilterMode};
use crate::envmap::filter::mip::MipMap;
use crate::envmap::param::{
    diagnostics as param_diagnostics, latlong_mitsuba, sphere_gl, Kind, Parametrization,
};
use crate::envmap::prefilter::texel_blur as blur;
use crate::envmap::prefilter::{self, ball, chain, dfg, sh9, Lobe, Prefilter, Source};
use crate::envmap::{EnvMap, EnvView, Filter};
use crate::image::{Image, ImageView};
use crate::math::batch::try_map;
use crate::math::microfacet::Distribution;
use crate::render::material::Material;
use glam::DVec3;
use numpy::{IxDyn, PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString, PyTuple};
use std::borrow::Cow;
use std::sync::OnceLock;

fn kind_arg(name: &str) -> PyResult<Kind> {
    Kind::from_name(name).ok_or_else(|| {
        let all: Vec<&str> = Kind::ALL.iter().map(Parametrization::name).collect();
        PyValueError::new_err(format!(
            "unknown parametrization {name:?}; choose from {all:?}"
        ))
    })
}

fn image_of(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Image> {
    let a = image_arg_any(obj, name)?;
    let i = image_arg(&a, name)?;
    Ok(Image {
        width: i.width,
        height: i.height,
        channels: i.channels,
        data: i.data.into_owned(),
    })
}

/// Faces from one (H, W, C) array, an (F, H, W, C) array, or a list of (H, W, C) arrays.
fn faces_arg(obj: &Bound<'_, PyAny>) -> PyResult<Vec<Image>> {
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        return obj
            .try_iter()?
            .enumerate()
            .map(|(k, f)| image_of(&f?, &format!("faces[{k}]")))
            .collect();
    }
    let Ok(arr) = obj.cast::<PyUntypedArray>() else {
        return Err(PyTypeError::new_err(format!(
            "faces must be a numpy array (H, W, C) or (F, H, W, C), or a list of (H, W, C) \
             arrays, got {}",
            obj.get_type().name()?
        )));
    };
    match arr.ndim() {
        3 => Ok(vec![image_of(obj, "faces")?]),
        4 => {
            let n = arr.shape()[0];
            (0..n)
                .map(|k| image_of(&obj.get_item(k)?, &format!("faces[{k}]")))
                .collect()
        }
        d => Err(PyValueError::new_err(format!(
            "faces must have 3 or 4 dimensions ((H, W, C) or (F, H, W, C)), got {d}"
        ))),
    }
}

/// An environment map: face images of one size read through a named parametrization.
///
/// The faces live in one contiguous buffer (face-major, then rows, columns, channels), so
/// `faces` hands numpy a read-only view of them, without a copy: the map is immutable
/// (`frozen`), and the view keeps it alive.
#[pyclass(name = "EnvMap", module = "spheremap._core", frozen)]
pub struct PyEnvMap {
    kind: Kind,
    dims: (usize, usize),
    channels: usize,
    data: Vec<f32>,
    mip: OnceLock<MipMap>,
    /// The first non-finite value's index and the first bad radiance value's (NaN, ±∞ or
    /// negative), each found on first use and kept (the data never changes): see
    /// [`PyEnvMap::checked`].
    first_bad: [OnceLock<Option<usize>>; 2],
}

impl PyEnvMap {
    /// From the core's owned map: a one-face map's buffer is moved, several faces are joined.
    fn wrap(map: EnvMap) -> Self {
        let (kind, dims, channels) = (map.kind, map.dims(), map.channels());
        let data = if map.faces.len() == 1 {
            map.faces.into_iter().next().expect("one face").data
        } else {
            map.faces.into_iter().flat_map(|f| f.data).collect()
        };
        Self::contiguous(kind, dims, channels, data)
    }

    fn contiguous(kind: Kind, dims: (usize, usize), channels: usize, data: Vec<f32>) -> Self {
        debug_assert_eq!(data.len(), kind.faces() * dims.0 * dims.1 * channels);
        Self {
            kind,
            dims,
            channels,
            data,
            mip: OnceLock::new(),
            first_bad: [OnceLock::new(), OnceLock::new()],
        }
    }

    /// `Ok` for a lat-long map (Mitsuba's convention: what the `env` arguments take), else
    /// the error naming the argument `name`.
    pub(super) fn latlong(&self, name: &str) -> PyResult<()> {
        if self.kind == Kind::LatLongMitsuba {
            return Ok(());
        }
        Err(PyValueError::new_err(format!(
            "{name} must be a lat-long panorama: an array, or an EnvMap of kind \
             'latlong_mitsuba', not of kind '{}'",
            self.kind.name()
        )))
    }

    /// The first face's values as an image argument, checked finite, or as radiance
    /// (`radiance`: [`super::radiance_arg`]'s rule), with the errors the array arguments
    /// give. Each check reads the data once per map, on first use, and its answer is kept:
    /// the map is immutable, so the answer cannot change.
    pub(super) fn checked(
        &self,
        py: Python<'_>,
        name: &str,
        radiance: bool,
    ) -> PyResult<ImageArg<'_>> {
        let (w, h) = self.dims;
        let img = ImageArg {
            width: w,
            height: h,
            channels: self.channels,
            data: Cow::Borrowed(&self.data[..w * h * self.channels]),
        };
        let cell = &self.first_bad[usize::from(radiance)];
        let first = if let Some(k) = cell.get() {
            *k
        } else {
            let k = first_bad(py, &img.data, radiance)?;
            *cell.get_or_init(|| k)
        };
        refuse_bad(img, name, radiance, first)
    }

    /// A borrowed view of the faces, for lookups and resampling.
    fn view(&self) -> EnvView<'_> {
        let (w, h) = self.dims;
        let n = w * h * self.channels;
        EnvView {
            kind: self.kind,
            faces: self
                .data
                .chunks_exact(n)
                .map(|data| ImageView {
                    width: w,
                    height: h,
                    channels: self.channels,
                    data,
                })
                .collect(),
        }
    }

    fn mip(&self, py: Python<'_>) -> PyResult<&MipMap> {
        if let Some(m) = self.mip.get() {
            return Ok(m);
        }
        let view = self.view();
        let m = parallel(py, || MipMap::build(&view))?.map_err(to_py)?;
        Ok(self.mip.get_or_init(|| m))
    }
}

/// A map of `kind`, `size`, `channels` made by `fill` writing each face into its chunk of one
/// fresh buffer (zeroed by calloc, with the huge-page hint), which becomes the map's.
fn fill_contiguous<E>(
    kind: Kind,
    size: usize,
    channels: usize,
    fill: impl FnOnce(&mut [&mut [f32]]) -> Result<(), E>,
) -> Result<PyEnvMap, E> {
    let dims = kind.face_dims(size);
    let n = dims.0 * dims.1 * channels;
    let mut data = crate::math::simd::zeroed(n * kind.faces());
    {
        let mut faces: Vec<&mut [f32]> = data.chunks_exact_mut(n).collect();
        fill(&mut faces)?;
    }
    Ok(PyEnvMap::contiguous(kind, dims, channels, data))
}

/// The `samples` argument: k (k×k points per texel) or "footprint".
#[derive(Clone, Copy, Debug)]
enum Samples {
    Fixed(i64),
    Footprint,
}

fn samples_arg(obj: &Bound<'_, PyAny>) -> PyResult<Samples> {
    if let Ok(s) = obj.cast::<PyString>() {
        let s = s.to_str()?;
        return if s == "footprint" {
            Ok(Samples::Footprint)
        } else {
            Err(PyValueError::new_err(format!(
                "samples must be a positive integer or \"footprint\", got {s:?}"
            )))
        };
    }
    if obj.is_instance_of::<pyo3::types::PyBool>() {
        return Err(PyTypeError::new_err(
            "samples must be an integer or \"footprint\", got bool",
        ));
    }
    obj.extract::<i64>().map(Samples::Fixed).map_err(|_| {
        PyTypeError::new_err(format!(
            "samples must be a positive integer or \"footprint\", got {}",
            obj.get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_default()
        ))
    })
}

/// Directions (and optional differentials) as one f64 record stream: 3 or 9 values each.
fn records(
    d: &Bound<'_, PyAny>,
    dx: Option<&Bound<'_, PyAny>>,
    dy: Option<&Bound<'_, PyAny>>,
) -> PyResult<(Vec<usize>, Vec<f64>, usize)> {
    fn f64s(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<usize>, Vec<f64>)> {
        let shape = obj
            .cast::<PyUntypedArray>()
            .map(|a| a.shape().to_vec())
            .unwrap_or_default();
        let v = match floats(obj, name, 3)? {
            Floats::F32(x) => values(&x).iter().map(|&v| f64::from(v)).collect(),
            Floats::F64(x) => values(&x).into_owned(),
        };
        Ok((shape, v))
    }
    let (shape, d) = f64s(d, "d")?;
    match (dx, dy) {
        (None, None) => Ok((shape, d, 3)),
        (Some(x), Some(y)) => {
            let (sx, x) = f64s(x, "dd_dx")?;
            let (sy, y) = f64s(y, "dd_dy")?;
            if sx != shape || sy != shape {
                return Err(PyValueError::new_err(format!(
                    "dd_dx and dd_dy must have the shape of d {shape:?}, got {sx:?} and {sy:?}"
                )));
            }
            let mut r = Vec::with_capacity(d.len() * 3);
            for k in 0..d.len() / 3 {
                r.extend_from_slice(&d[3 * k..3 * k + 3]);
                r.extend_from_slice(&x[3 * k..3 * k + 3]);
                r.extend_from_slice(&y[3 * k..3 * k + 3]);
            }
            Ok((shape, r, 9))
        }
        _ => Err(PyValueError::new_err(
            "give both dd_dx and dd_dy, or neither",
        )),
    }
}

#[pymethods]
impl PyEnvMap {
    /// `EnvMap(kind, faces)`: faces as one (H, W, C) array, an (F, H, W, C) array or a list.
    #[new]
    fn new(kind: &str, faces: &Bound<'_, PyAny>) -> PyResult<Self> {
        guard(|| {
            let k = kind_arg(kind)?;
            let f = faces_arg(faces)?;
            if f.is_empty() {
                return Err(PyValueError::new_err("faces is empty"));
            }
            EnvMap::new(k, f).map(Self::wrap).map_err(to_py)
        })
    }

    /// The parametrization's name.
    #[getter]
    fn kind(&self) -> &'static str {
        self.kind.name()
    }

    /// The nominal size n (each face is `face_dims` = kind.face_dims(n)).
    #[getter]
    fn size(&self) -> usize {
        self.dims.1
    }

    /// `(width, height)` of each face.
    #[getter]
    fn face_dims(&self) -> (usize, usize) {
        self.dims
    }

    /// Channels per texel.
    #[getter]
    fn channels(&self) -> usize {
        self.channels
    }

    /// The faces as one float32 (F, H, W, C) array: a read-only view of the map's own buffer
    /// (no copy; it keeps the map alive). `numpy.array(m.faces)` copies it.
    #[getter]
    fn faces<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        let me = slf.get();
        let (w, h) = me.dims;
        let shape = [me.kind.faces(), h, w, me.channels];
        let view = numpy::ndarray::ArrayView4::from_shape(shape, &me.data[..])
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        // SAFETY: the container is this map, which owns `data` and never changes or moves it
        // (the class is frozen and `data` is never reallocated), so the array stays valid
        // while numpy holds it, and it is read-only below.
        let arr = unsafe { numpy::PyArray4::borrow_from_array(&view, slf.clone().into_any()) };
        let kw = PyDict::new(slf.py());
        kw.set_item("write", false)?;
        arr.call_method("setflags", (), Some(&kw))?;
        Ok(arr.into_any())
    }

    /// Values at directions `d` (..., 3) in the map's frame -> float32 (..., C). `filter`:
    /// "nearest", "bilinear", or — with the differentials `dd_dx`, `dd_dy` (..., 3), the
    /// change of the direction per screen pixel — "trilinear" or "ewa" (a mip pyramid is
    /// built on first use and kept).
    #[pyo3(signature = (d, filter = "bilinear", dd_dx = None, dd_dy = None))]
    fn lookup<'py>(
        &self,
        py: Python<'py>,
        d: &Bound<'py, PyAny>,
        filter: &str,
        dd_dx: Option<&Bound<'py, PyAny>>,
        dd_dy: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        guard(|| {
            let mode = FilterMode::from_name(filter).ok_or_else(|| {
                PyValueError::new_err(format!(
                    "unknown filter {filter:?}; choose nearest, bilinear, trilinear or ewa"
                ))
            })?;
            let needs = matches!(mode, FilterMode::Trilinear | FilterMode::Ewa);
            if needs && (dd_dx.is_none() || dd_dy.is_none()) {
                return Err(PyValueError::new_err(format!(
                    "filter {filter:?} needs the differentials dd_dx and dd_dy"
                )));
            }
            let (mut shape, rec, stride) = records(
                d,
                if needs { dd_dx } else { None },
                if needs { dd_dy } else { None },
            )?;
            let ch = self.channels;
            *shape.last_mut().unwrap() = ch;
            let out = PyArrayDyn::<f32>::zeros(py, IxDyn(&shape), false);
            {
                let mut w = out.readwrite();
                let dst = w
                    .as_slice_mut()
                    .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
                let view = self.view();
                let mip = if needs { Some(self.mip(py)?) } else { None };
                let r = parallel(py, || {
                    try_map(&rec, stride, dst, ch, |x, y| {
                        let v = DVec3::new(x[0], x[1], x[2]);
                        match mip {
                            None => view.lookup(
                                v,
                                if mode == FilterMode::Nearest {
                                    Filter::Nearest
                                } else {
                                    Filter::Bilinear
                                },
                                y,
                            ),
                            Some(m) => {
                                let g = |k: usize| DVec3::new(x[k], x[k + 1], x[k + 2]);
                                g(3).is_finite()
                                    && g(6).is_finite()
                                    && lookup_filtered(m, v, g(3), g(6), mode, y)
                            }
                        }
                    })
                })?;
                if let Err(k) = r {
                    return Err(PyValueError::new_err(format!(
                        "d[{k}] is zero or non-finite (or its differentials are non-finite): {:?}",
                        &rec[stride * k..stride * k + stride]
                    )));
                }
            }
            Ok(out.into_any())
        })
    }

    /// Resamples into another parametrization `to` of nominal size `size`, with
    /// `samples`² stratified samples per texel — or `samples="footprint"`, a filter that
    /// follows each texel's footprint on the sphere (`src/envmap/convert/footprint.rs`; box
    /// reconstruction only) — reconstruction filter `recon` ("box" or "tent"), source lookups
    /// with `filter` ("nearest" or "bilinear"), and `view` the rotation from the new map's
    /// frame to this one's (for a sphere map: eye → world).
    #[pyo3(signature = (to, size, samples = None, recon = "box", filter = "bilinear", view = None))]
    fn resample(
        &self,
        py: Python<'_>,
        to: &str,
        size: i64,
        samples: Option<&Bound<'_, PyAny>>,
        recon: &str,
        filter: &str,
        view: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        guard(|| {
            let samples = match samples {
                None => Samples::Fixed(4),
                Some(s) => samples_arg(s)?,
            };
            let f = Filter::from_name(filter).ok_or_else(|| {
                PyValueError::new_err(format!(
                    "resampling reads the source with 'nearest' or 'bilinear', got {filter:?}"
                ))
            })?;
            let src = self.view();
            let ch = self.channels;
            match samples {
                Samples::Fixed(k) => {
                    let plan = plan_arg(to, size, k, recon, view)?;
                    plan.check(ch).map_err(to_py)?;
                    let r = parallel(py, || {
                        // The unrotated cube is written into a buffer it never zeroes.
                        match try_resample_contiguous(&src, f, &plan) {
                            Some(data) => data.map(|data| {
                                let dims = plan.kind.face_dims(plan.size);
                                PyEnvMap::contiguous(plan.kind, dims, ch, data)
                            }),
                            None => fill_contiguous(plan.kind, plan.size, ch, |faces| {
                                resample_into(&src, f, &plan, faces)
                            }),
                        }
                    })?;
                    r.map_err(to_py)
                }
                Samples::Footprint => {
                    let plan = footprint_arg(to, size, recon, view)?;
                    plan.check(ch).map_err(to_py)?;
                    let r = parallel(py, || {
                        fill_contiguous(plan.kind, plan.size, ch, |faces| {
                            resample_footprint_into(&src, f, &plan, faces).map(|_| ())
                        })
                    })?;
                    r.map_err(to_py)
                }
            }
        })
    }

    fn __repr__(&self) -> String {
        let (w, h) = self.dims;
        format!(
            "EnvMap(kind={:?}, faces={}, face_dims={w}x{h}, channels={})",
            self.kind.name(),
            self.kind.faces(),
            self.channels
        )
    }
}

fn plan_arg(
    to: &str,
    size: i64,
    samples: i64,
    recon: &str,
    view: Option<&Bound<'_, PyAny>>,
) -> PyResult<Plan> {
    if size <= 0 || samples <= 0 {
        return Err(PyValueError::new_err(format!(
            "size and samples must be positive, got size={size}, samples={samples}"
        )));
    }
    let recon = Recon::from_name(recon).ok_or_else(|| {
        PyValueError::new_err(format!(
            "unknown reconstruction filter {recon:?}; choose box or tent"
        ))
    })?;
    let plan = Plan {
        kind: kind_arg(to)?,
        size: size as usize,
        samples: samples as usize,
        recon,
        view: mat3_arg(view, "view")?,
    };
    Ok(plan)
}

fn footprint_arg(
    to: &str,
    size: i64,
    recon: &str,
    view: Option<&Bound<'_, PyAny>>,
) -> PyResult<FootprintPlan> {
    if size <= 0 {
        return Err(PyValueError::new_err(format!(
            "size must be positive, got size={size}"
        )));
    }
    if recon != "box" {
        return Err(PyValueError::new_err(format!(
            "samples=\"footprint\" is a box filter over each texel's footprint; recon={recon:?} \
             needs a fixed sample count"
        )));
    }
    Ok(FootprintPlan {
        kind: kind_arg(to)?,
        size: size as usize,
        view: mat3_arg(view, "view")?,
    })
}

/// The names of every parametrization.
#[pyfunction]
pub fn kinds() -> Vec<&'static str> {
    Kind::ALL.iter().map(Parametrization::name).collect()
}

/// Builds a map of kind `kind` and size `size` from a radiance function `fn(directions)`:
/// `directions` is a float64 (M, 3) array of unit directions (in the frame `view` maps the
/// new map's frame to), and `fn` returns a float (M, C) array of finite colours. It is called
/// in batches of about `batch` samples, on the calling thread. The seed's "fire_ray" route.
#[pyfunction]
#[pyo3(signature = (func, kind, size, samples = 4, recon = "box", view = None, batch = 1 << 20))]
pub fn build_envmap(
    py: Python<'_>,
    func: &Bound<'_, PyAny>,
    kind: &str,
    size: i64,
    samples: i64,
    recon: &str,
    view: Option<&Bound<'_, PyAny>>,
    batch: i64,
) -> PyResult<PyEnvMap> {
    guard(|| {
        if !func.is_callable() {
            return Err(PyTypeError::new_err(
                "func must be callable: directions (M, 3) -> (M, C)",
            ));
        }
        if batch <= 0 {
            return Err(PyValueError::new_err(format!(
                "batch must be positive, got {batch}"
            )));
        }
        let plan = plan_arg(kind, size, samples, recon, view)?;
        plan.check(4).map_err(to_py)?;
        let (w, h) = plan.kind.face_dims(plan.size);
        let per_row = w * plan.samples * plan.samples;
        let rows_per_call = (batch as usize / per_row.max(1)).clamp(1, h);
        let mut channels = None;
        let mut faces = Vec::new();
        for face in 0..plan.kind.faces() {
            let mut data = Vec::new();
            for r0 in (0..h).step_by(rows_per_call) {
                let r1 = (r0 + rows_per_call).min(h);
                let b = parallel(py, || plan.batch(face, r0..r1))?;
                let dirs: Vec<f64> = b.dirs.iter().flat_map(DVec3::to_array).collect();
                let arr = numpy::PyArray1::from_vec(py, dirs).reshape(IxDyn(&[b.dirs.len(), 3]))?;
                let res = func.call1((arr,))?;
                let ch = match res.cast::<PyUntypedArray>() {
                    Ok(a) if a.ndim() == 2 && a.shape()[0] == b.dirs.len() => a.shape()[1],
                    _ => {
                        return Err(PyValueError::new_err(format!(
                            "func must return an array of shape ({}, C) for {} directions",
                            b.dirs.len(),
                            b.dirs.len()
                        )))
                    }
                };
                if *channels.get_or_insert(ch) != ch || ch == 0 {
                    return Err(PyValueError::new_err(format!(
                        "func returned {ch} channels, earlier {}",
                        channels.unwrap_or(0)
                    )));
                }
                let colours: Cow<'_, [f32]> = match floats(&res, "func(directions)", ch)? {
                    Floats::F32(x) => Cow::Owned(values(&x).into_owned()),
                    Floats::F64(x) => Cow::Owned(values(&x).iter().map(|&v| v as f32).collect()),
                };
                if let Some(k) = scan(py, &colours)? {
                    return Err(PyValueError::new_err(format!(
                        "func returned a non-finite colour for direction {:?}",
                        b.dirs[k / ch].to_array()
                    )));
                }
                let mut rows = vec![0.0_f32; (r1 - r0) * w * ch];
                b.accumulate(&colours, ch, &mut rows);
                data.extend(rows);
            }
            let ch = channels.unwrap_or(3);
            faces.push(Image {
                width: w,
                height: h,
                channels: ch,
                data,
            });
        }
        EnvMap::new(plan.kind, faces)
            .map(PyEnvMap::wrap)
            .map_err(to_py)
    })
}

/// The seed's tessellated route from a cube map (an `EnvMap` of kind "cube_gl") to a
/// `size`² sphere map for the viewer looking down world -Z: float32 (size, size, C).
#[pyfunction]
#[pyo3(signature = (cube, size, samples = 4, grid = None, rings = None, ring_ratio = None,
    segments_per_edge = None))]
pub fn sphere_map_from_cube_tessellated_py<'py>(
    py: Python<'py>,
    cube: &PyEnvMap,
    size: i64,
    samples: i64,
    grid: Option<usize>,
    rings: Option<usize>,
    ring_ratio: Option<f64>,
    segments_per_edge: Option<usize>,
) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        if size <= 0 || samples <= 0 {
            return Err(PyValueError::new_err(format!(
                "size and samples must be positive, got size={size}, samples={samples}"
            )));
        }
        let d = Tessellation::default();
        let t = Tessellation {
            grid: grid.unwrap_or(d.grid),
            rings: rings.unwrap_or(d.rings),
            ring_ratio: ring_ratio.unwrap_or(d.ring_ratio),
            segments_per_edge: segments_per_edge.unwrap_or(d.segments_per_edge),
        };
        let v = cube.view();
        let img = parallel(py, || {
            sphere_map_from_cube_tessellated(&v, size as usize, samples as usize, &t)
        })?
        .map_err(to_py)?;
        to_array3(py, img.height, img.width, img.channels, img.data)
    })
}

/// Per-texel diagnostics of a parametrization at size `size`: a dict of float32 (F, H, W)
/// arrays `solid_angle` (sr), `anisotropy`, `round_trip` (rad), bool arrays `shows` and
/// `wholly_in`, and the summary figures.
#[pyfunction]
pub fn diagnostics<'py>(py: Python<'py>, kind: &str, size: i64) -> PyResult<Bound<'py, PyDict>> {
    guard(|| {
        let k = kind_arg(kind)?;
        if size <= 0 {
            return Err(PyValueError::new_err(format!(
                "size must be positive, got {size}"
            )));
        }
        let (w, h) = k.face_dims(size as usize);
        crate::util::limits::check_image(k.name(), w, h * k.faces(), 5).map_err(to_py)?;
        let dg = parallel(py, || param_diagnostics(k, size as usize))?;
        let out = PyDict::new(py);
        let stack = |imgs: &[Image]| -> PyResult<Bound<'py, PyAny>> {
            let data: Vec<f32> = imgs.iter().flat_map(|i| i.data.iter().copied()).collect();
            Ok(numpy::PyArray1::from_vec(py, data)
                .reshape(IxDyn(&[imgs.len(), h, w]))?
                .into_any())
        };
        let masks = |m: &[Vec<bool>]| -> PyResult<Bound<'py, PyAny>> {
            let data: Vec<bool> = m.iter().flatten().copied().collect();
            Ok(numpy::PyArray1::from_vec(py, data)
                .reshape(IxDyn(&[m.len(), h, w]))?
                .into_any())
        };
        out.set_item("kind", k.name())?;
        out.set_item("size", size)?;
        out.set_item("solid_angle", stack(&dg.solid_angle)?)?;
        out.set_item("anisotropy", stack(&dg.anisotropy)?)?;
        out.set_item("round_trip", stack(&dg.round_trip)?)?;
        out.set_item("shows", masks(&dg.shows)?)?;
        out.set_item("wholly_in", masks(&dg.wholly_in)?)?;
        let s = &dg.summary;
        out.set_item("min_solid_angle", s.min_solid_angle)?;
        out.set_item("max_solid_angle", s.max_solid_angle)?;
        out.set_item("solid_angle_ratio", s.solid_angle_ratio)?;
        out.set_item("max_anisotropy", s.max_anisotropy)?;
        out.set_item("max_round_trip", s.max_round_trip)?;
        out.set_item("total_solid_angle", s.total_solid_angle)?;
        out.set_item("wholly_in_texels", s.wholly_in_texels)?;
        out.set_item("showing_texels", s.showing_texels)?;
        Ok(out)
    })
}

/// `f` at each direction of `d` (..., 3) into a fresh float32 (..., `ch`); a direction `f`
/// refuses (zero or non-finite) is a `ValueError` naming its index.
fn lookup_into<'py>(
    py: Python<'py>,
    d: &Bound<'py, PyAny>,
    ch: usize,
    f: impl Fn([f64; 3], &mut [f32]) -> bool + Sync,
) -> PyResult<Bound<'py, PyAny>> {
    let dirs: Cow<'_, [f64]> = match floats(d, "directions", 3)? {
        Floats::F32(x) => Cow::Owned(values(&x).iter().map(|&v| f64::from(v)).collect()),
        Floats::F64(x) => Cow::Owned(values(&x).into_owned()),
    };
    let mut shape = d.cast::<PyUntypedArray>()?.shape().to_vec();
    *shape.last_mut().unwrap() = ch;
    let out = PyArrayDyn::<f32>::zeros(py, IxDyn(&shape), false);
    {
        let mut w = out.readwrite();
        let dst = w
            .as_slice_mut()
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let r = parallel(py, || {
            try_map(&dirs, 3, dst, ch, |x, y| f([x[0], x[1], x[2]], y))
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
        let view = env.view();
        lookup_into(py, d, env.channels, |x, y| {
            latlong_mitsuba::latlong_lookup(&view, x, y)
        })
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
        let view = m.view();
        lookup_into(py, r, m.channels, |x, y| {
            sphere_gl::spheremap_lookup(&view, x, y)
        })
    })
}

/// Resamples a lat-long image into a `size`×`size` sphere map with `samples`² stratified
/// samples per texel (or `samples="footprint"`: the footprint-following filter), for a viewer
/// with eye→world rotation `view` (default identity: looking down world -Z, +Y up). Row 0 is
/// the top: the result looks like a photo of a mirror ball.
#[pyfunction]
#[pyo3(signature = (img, size, samples = None, view = None))]
fn latlong_to_spheremap<'py>(
    py: Python<'py>,
    img: &Bound<'py, PyAny>,
    size: i64,
    samples: Option<&Bound<'py, PyAny>>,
    view: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        let samples = match samples {
            None => Samples::Fixed(4),
            Some(s) => samples_arg(s)?,
        };
        let k = match samples {
            Samples::Fixed(k) => k,
            Samples::Footprint => 1,
        };
        if size <= 0 || k <= 0 {
            return Err(PyValueError::new_err(format!(
                "size and samples must be positive, got size={size}, samples={k}"
            )));
        }
        let a = env_arg(img, "img")?;
        let env = a.radiance("img")?;
        let m = mat3_arg(view, "view")?;
        let v = env.view();
        let out = parallel(py, || match samples {
            Samples::Fixed(k) => crate::envmap::convert::resample::latlong_to_spheremap(
                &v,
                size as usize,
                k as usize,
                m,
            ),
            Samples::Footprint => {
                let src = EnvView::new(Kind::LatLongMitsuba, vec![v])?;
                let plan = FootprintPlan {
                    kind: Kind::SphereGl,
                    size: size as usize,
                    view: m,
                };
                crate::envmap::convert::footprint::resample_footprint(&src, Filter::Bilinear, &plan)
                    .map(|(mut map, _)| map.faces.remove(0))
            }
        })?
        .map_err(to_py)?;
        to_array3(py, out.height, out.width, out.channels, out.data)
    })
}

/// Registers this file's classes and functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyEnvMap>()?;
    m.add_function(wrap_pyfunction!(kinds, m)?)?;
    m.add_function(wrap_pyfunction!(build_envmap, m)?)?;
    m.add_function(wrap_pyfunction!(sphere_map_from_cube_tessellated_py, m)?)?;
    m.add_function(wrap_pyfunction!(diagnostics, m)?)?;
    m.add_function(wrap_pyfunction!(latlong_lookup, m)?)?;
    m.add_function(wrap_pyfunction!(spheremap_lookup, m)?)?;
    m.add_function(wrap_pyfunction!(latlong_to_spheremap, m)?)?;
    register_prefilter(m)?;
    Ok(())
}

// --------------------------------------------------------------------------------------------
// Prefiltered maps for rough and diffuse materials (crate::envmap::prefilter)
// --------------------------------------------------------------------------------------------

/// The lobe of a material dict (see `render_glossy`): a rough conductor's specular lobe, a
/// diffuse object's cosine; the mirror has none.
pub(super) fn lobe_arg(material: &Bound<'_, PyAny>) -> PyResult<Lobe> {
    match super::render::material_arg(material)? {
        Material::RoughConductor(m) => Ok(Lobe::Specular(m)),
        Material::Diffuse(_) => Ok(Lobe::Cosine),
        Material::Mirror => Err(PyValueError::new_err(
            "a mirror has no lobe to prefilter: its map is the plain resampled one",
        )),
    }
}

fn positive(name: &str, v: i64) -> PyResult<usize> {
    if v <= 0 {
        return Err(PyValueError::new_err(format!(
            "{name} must be positive, got {v}"
        )));
    }
    Ok(v as usize)
}

/// The prefiltered map of the lat-long `env` for `material` (a rough conductor: its lobe
/// under N = V = R, Karis's split sum; diffuse: the cosine, irradiance / π): an `EnvMap` of
/// `kind` and `size` made for `view` (eye→world for a sphere map; default identity), with
/// `samples`² box samples per texel and `prefilter_samples` filtered-importance samples per
/// direction reading an equal-area source of `source_size` (default: matched to `env`).
/// `form="ball"` (a rough conductor's sphere map only): each texel the true lobe of its own
/// normal and the map's viewer, the albedo included (`src/envmap/prefilter/ball.rs`; render it
/// with `render_prefiltered(..., albedo_in_map=True)`); `albedo`: the caller's copy of
/// `albedo_curve(material)` (computed here when not given). Returns ``(map, time_s)``.
#[pyfunction]
#[pyo3(signature = (env, *, material, kind = "sphere_gl", size = 256, view = None, samples = 1,
    prefilter_samples = 64, source_size = None, form = "direction", albedo = None))]
#[allow(clippy::too_many_arguments)]
fn prefilter_map(
    py: Python<'_>,
    env: &Bound<'_, PyAny>,
    material: &Bound<'_, PyAny>,
    kind: &str,
    size: i64,
    view: Option<&Bound<'_, PyAny>>,
    samples: i64,
    prefilter_samples: i64,
    source_size: Option<i64>,
    form: &str,
    albedo: Option<Vec<f64>>,
) -> PyResult<(PyEnvMap, f64)> {
    guard(|| {
        let lobe = lobe_arg(material)?;
        let ball = match (form, lobe) {
            ("direction", _) if albedo.is_none() => None,
            ("direction", _) => {
                return Err(PyValueError::new_err(
                    "albedo is the ball form's (form=\"ball\")",
                ))
            }
            ("ball", Lobe::Specular(mf)) => Some((
                mf,
                match albedo {
                    Some(v) => super::render::albedo_arg(v)?,
                    None => dfg::albedo_curve(&mf),
                },
            )),
            ("ball", _) => {
                return Err(PyValueError::new_err(
                    "the ball form is a rough conductor's (a diffuse lobe about the normal \
                     is exact in the direction form)",
                ))
            }
            _ => {
                return Err(PyValueError::new_err(format!(
                    "form must be 'direction' or 'ball', got {form:?}"
                )))
            }
        };
        let plan = plan_arg(kind, size, samples, "box", view)?;
        let m = positive("prefilter_samples", prefilter_samples)?;
        let src_n = source_size
            .map(|n| positive("source_size", n))
            .transpose()?;
        let a = env_arg(env, "env")?;
        let e = a.finite("env")?;
        let v = e.view();
        let (map, t) = parallel(py, || {
            let t0 = std::time::Instant::now();
            let source = match src_n {
                Some(n) => Source::with_size(&v, n),
                None => Source::for_lobe(&v, &lobe, m),
            }?;
            let map = match &ball {
                Some((mf, curve)) => ball::ball_map(&source, *mf, curve, m, &plan)?,
                None => prefilter::prefilter_map(&Prefilter::new(&source, lobe, m)?, &plan)?,
            };
            Ok::<_, crate::Error>((map, t0.elapsed().as_secs_f64()))
        })?
        .map_err(to_py)?;
        Ok((PyEnvMap::wrap(map), t))
    })
}

/// A chain of `levels` prefiltered maps of `distribution` by roughness (level `l`: alpha
/// `(l/(levels-1))²`, size `max(size >> l, 8)`; level 0 the mirror map with `samples`² box
/// samples per texel), of `kind` for `view`. Returns ``(alphas, maps, time_s)``; read an
/// in-between roughness with `chain_lookup`.
#[pyfunction]
#[pyo3(signature = (env, *, distribution = "ggx", kind = "sphere_gl", size = 512, levels = 6,
    view = None, samples = 4, prefilter_samples = 64))]
#[allow(clippy::too_many_arguments)]
fn prefilter_chain(
    py: Python<'_>,
    env: &Bound<'_, PyAny>,
    distribution: &str,
    kind: &str,
    size: i64,
    levels: i64,
    view: Option<&Bound<'_, PyAny>>,
    samples: i64,
    prefilter_samples: i64,
) -> PyResult<(Vec<f64>, Vec<PyEnvMap>, f64)> {
    guard(|| {
        let dist = Distribution::from_name(distribution).ok_or_else(|| {
            PyValueError::new_err(format!(
                "distribution must be 'ggx' or 'beckmann', got {distribution:?}"
            ))
        })?;
        let plan = plan_arg(kind, size, samples, "box", view)?;
        let lv = positive("levels", levels)?;
        let m = positive("prefilter_samples", prefilter_samples)?;
        let a = env_arg(env, "env")?;
        let e = a.finite("env")?;
        let v = e.view();
        let (c, t) = parallel(py, || {
            let t0 = std::time::Instant::now();
            let c = chain::build_chain(
                &v,
                dist,
                plan.kind,
                plan.size,
                lv,
                m,
                plan.samples,
                plan.view,
            )?;
            Ok::<_, crate::Error>((c, t0.elapsed().as_secs_f64()))
        })?
        .map_err(to_py)?;
        let alphas = c.levels.iter().map(|(a, _)| *a).collect();
        let maps = c
            .levels
            .into_iter()
            .map(|(_, m)| PyEnvMap::wrap(m))
            .collect();
        Ok((alphas, maps, t))
    })
}

/// Looks a roughness chain (the maps `prefilter_chain` returned, in order) up at unit
/// directions `d` (N, 3) (the maps' frame) for roughness `alpha` by the chain's in-between
/// rule (fractional level `(levels-1)·sqrt(alpha)`, the two levels blended). float32 (N, C).
#[pyfunction]
fn chain_lookup<'py>(
    py: Python<'py>,
    maps: Vec<PyRef<'py, PyEnvMap>>,
    d: &Bound<'py, PyAny>,
    alpha: f64,
) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        if maps.len() < 2 {
            return Err(PyValueError::new_err("a chain has at least 2 levels"));
        }
        if !(0.0..=1.0).contains(&alpha) {
            return Err(PyValueError::new_err(format!(
                "alpha must be in [0, 1], got {alpha}"
            )));
        }
        let levels: Vec<EnvView<'_>> = maps.iter().map(|m| m.view()).collect();
        let ch = levels[0].channels();
        if let Some(l) = levels.iter().position(|v| v.channels() != ch) {
            return Err(PyValueError::new_err(format!(
                "level {l} has {} channels, level 0 {ch}",
                levels[l].channels()
            )));
        }
        lookup_into(py, d, ch, |x, y| {
            chain::lookup(&levels, DVec3::from(x), alpha, y)
        })
    })
}

/// The nine spherical-harmonic coefficients of the lat-long `env`'s radiance
/// (Ramamoorthi & Hanrahan 2001; basis and quadrature in `src/envmap/prefilter/sh9.rs`):
/// float64 (9, C).
#[pyfunction]
fn sh9_project<'py>(py: Python<'py>, env: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        let a = env_arg(env, "env")?;
        let e = a.finite("env")?;
        let v = e.view();
        let sh = parallel(py, || sh9::project(&v))?.map_err(to_py)?;
        let ch = sh.channels;
        let flat: Vec<f64> = sh.c.iter().flat_map(|r| r[..ch].to_vec()).collect();
        Ok(numpy::PyArray1::from_vec(py, flat)
            .reshape(IxDyn(&[9, ch]))?
            .into_any())
    })
}

/// The band factors `(g0, g1, g2)` of a material's lobe (diffuse: `(1, 2/3, 1/4)`).
#[pyfunction]
fn sh9_band_factors(py: Python<'_>, material: &Bound<'_, PyAny>) -> PyResult<[f64; 3]> {
    guard(|| {
        let lobe = lobe_arg(material)?;
        parallel(py, || sh9::band_factors(&lobe))
    })
}

/// The SH9 value (coefficients `coeffs` (9, C)) about unit directions `d` (N, 3) with band
/// factors `factors`: float32 (N, C).
#[pyfunction]
fn sh9_eval<'py>(
    py: Python<'py>,
    coeffs: &Bound<'py, PyAny>,
    d: &Bound<'py, PyAny>,
    factors: [f64; 3],
) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        let sh = sh9_arg(coeffs)?;
        lookup_into(py, d, sh.channels, |x, y| {
            let Some(n) = DVec3::from(x).try_normalize() else {
                return false;
            };
            sh9::eval(&sh, &factors, n, y);
            true
        })
    })
}

/// A (9, C) float array of SH coefficients (C in 1..=4, finite).
pub(super) fn sh9_arg(coeffs: &Bound<'_, PyAny>) -> PyResult<sh9::Sh9> {
    let arr = coeffs
        .cast::<PyUntypedArray>()
        .map_err(|_| PyTypeError::new_err("sh9 must be a numpy array of shape (9, C)"))?;
    let shape = arr.shape().to_vec();
    if shape.len() != 2 || shape[0] != 9 || !(1..=4).contains(&shape[1]) {
        return Err(PyValueError::new_err(format!(
            "sh9 must have shape (9, C) with C in 1..=4, got {shape:?}"
        )));
    }
    let ch = shape[1];
    let f = floats(coeffs, "sh9", ch)?;
    let flat: Vec<f64> = match &f {
        Floats::F32(x) => values(x).iter().map(|&v| f64::from(v)).collect(),
        Floats::F64(x) => values(x).into_owned(),
    };
    if !flat.iter().all(|v| v.is_finite()) {
        return Err(PyValueError::new_err("sh9 has a non-finite coefficient"));
    }
    let mut c = [[0.0; 4]; 9];
    for k in 0..9 {
        c[k][..ch].copy_from_slice(&flat[k * ch..(k + 1) * ch]);
    }
    Ok(sh9::Sh9 { c, channels: ch })
}

/// The rough conductor's directional albedo `E(μ)` at `μ_i = i/(n-1)` (the split sum's second
/// factor with Fresnel 1), as the renders use it: float64 (64,).
#[pyfunction]
fn albedo_curve(py: Python<'_>, material: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    guard(|| match super::render::material_arg(material)? {
        Material::RoughConductor(m) => Ok(parallel(py, || dfg::albedo_curve(&m).values)?),
        _ => Err(PyValueError::new_err(
            "the albedo curve is a rough conductor's (type roughconductor)",
        )),
    })
}

/// Karis's DFG table of `distribution`: float64 (n_alpha, n_mu, 2) of `(A, B)` at
/// `μ_i = (i+½)/n_mu`, `α_j = (j+½)/n_alpha`, `samples` Hammersley points each.
#[pyfunction]
#[pyo3(signature = (distribution = "ggx", n_mu = 32, n_alpha = 32, samples = 1024))]
fn dfg_table<'py>(
    py: Python<'py>,
    distribution: &str,
    n_mu: i64,
    n_alpha: i64,
    samples: i64,
) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        let dist = Distribution::from_name(distribution).ok_or_else(|| {
            PyValueError::new_err(format!(
                "distribution must be 'ggx' or 'beckmann', got {distribution:?}"
            ))
        })?;
        let (a, b, s) = (
            positive("n_mu", n_mu)?,
            positive("n_alpha", n_alpha)?,
            positive("samples", samples)?,
        );
        let t = parallel(py, || dfg::DfgTable::new(dist, a, b, s))?.map_err(to_py)?;
        let flat: Vec<f64> = t.data.iter().flatten().copied().collect();
        Ok(numpy::PyArray1::from_vec(py, flat)
            .reshape(IxDyn(&[b, a, 2]))?
            .into_any())
    })
}

/// The naive prefilter: `image` (H, W, C) blurred by a Gaussian of `sigma` texels, uniform in
/// texel space, clamp-to-edge (`src/envmap/prefilter/texel_blur.rs`).
#[pyfunction]
fn texel_blur<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
    sigma: f64,
) -> PyResult<Bound<'py, PyAny>> {
    guard(|| {
        let a = image_arg_any(image, "image")?;
        let e = image_arg(&a, "image")?;
        let img = Image {
            width: e.width,
            height: e.height,
            channels: e.channels,
            data: e.data.to_vec(),
        };
        let out = parallel(py, || blur::gaussian_blur(&img, sigma))?.map_err(to_py)?;
        to_array3(py, out.height, out.width, out.channels, out.data)
    })
}

/// A material's lobe width per axis in radians, `sqrt(E[θ²]/2)` (what the texel blur is
/// matched to: `sigma_texels = lobe_sigma · size / 4`).
#[pyfunction]
fn lobe_sigma(py: Python<'_>, material: &Bound<'_, PyAny>) -> PyResult<f64> {
    guard(|| {
        let lobe = lobe_arg(material)?;
        parallel(py, || blur::lobe_sigma(&lobe))
    })
}

pub(super) fn register_prefilter(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(prefilter_map, m)?)?;
    m.add_function(wrap_pyfunction!(prefilter_chain, m)?)?;
    m.add_function(wrap_pyfunction!(chain_lookup, m)?)?;
    m.add_function(wrap_pyfunction!(sh9_project, m)?)?;
    m.add_function(wrap_pyfunction!(sh9_band_factors, m)?)?;
    m.add_function(wrap_pyfunction!(sh9_eval, m)?)?;
    m.add_function(wrap_pyfunction!(albedo_curve, m)?)?;
    m.add_function(wrap_pyfunction!(dfg_table, m)?)?;
    m.add_function(wrap_pyfunction!(texel_blur, m)?)?;
    m.add_function(wrap_pyfunction!(lobe_sigma, m)?)?;
    Ok(())
}
