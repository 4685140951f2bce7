"""The Rust side of a scene: the scene's mirror object, seen by the scene's camera in its
distant environment, rendered by the core (:func:`spheremap.render`) with one of the shading
methods. Mitsuba renders the same scene in full (:mod:`spheremap.mitsuba`); the core models
only what the approximation needs: one mirror in a distant environment. Other objects
(diffuse props, floors) are Mitsuba's alone, so comparisons use the mirror's mask.

Environment rotation (the convention of :func:`spheremap.scene.model.rotation_matrix`:
radiance ``E(Rᵀ d)`` along world direction ``d``) is applied by rendering the whole scene
rotated by ``Rᵀ`` — camera, object and the sphere map's view — in the unrotated environment,
which gives the same image. Normals in the result are in that rotated frame (``Rᵀ n``).

Sphere maps: :func:`latlong_map` builds the scene's map from its panorama (the distant-
environment route, in the core); the routes that capture the map inside the scene
(``fire_ray``, ``cube``) need Mitsuba and live in :mod:`spheremap.mitsuba.capture`, whose
``build_map`` takes every route.

Rough and diffuse objects (``roughconductor``, ``diffuse``) and the ``matcap`` method take their
own path (:func:`render_material`): ``exact`` is the core's Monte-Carlo integral of the lobe
against the panorama (``_core.render_glossy``, ``camera.samples`` rays per pixel, any count,
with a per-pixel variance), the map methods read the prefiltered environment of
``approximation.prefilter`` (:mod:`spheremap.scene.prefilter`) times the split sum's albedo
(``_core.render_prefiltered``), and ``matcap`` indexes a lit sphere by the eye-space normal
(``_core.render_matcap``): the material's own image, or one the core builds for the view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap import _core
from spheremap._util.timing import clock
from spheremap.envmap import EnvMap
from spheremap.scene.meshes import object_mesh
from spheremap.scene.model import Scene
from spheremap.scene.prefilter import Prefiltered, albedo_curve, build_matcap, prefilter

__all__ = [
    "FOREIGN_VIEW",
    "MAP_METHODS",
    "MapBuild",
    "RustRender",
    "latlong_map",
    "map_view",
    "render_material",
    "render_scene",
    "scene_map",
]

#: The methods that look up a sphere map (all but ``exact`` and ``matcap``).
MAP_METHODS = ("spheremap-pixel", "spheremap-vertex", "spheremap-stale", "spheremap-eyelocked")
#: The methods whose map was made for another view (``approximation.map_from``); a matcap is
#: made for ``map_from`` too when it is given.
FOREIGN_VIEW = ("spheremap-stale", "spheremap-eyelocked")


@dataclass(frozen=True, eq=False)
class MapBuild:
    """A sphere map made for a scene: the map, the route that made it (``latlong``,
    ``fire_ray``, ``cube``), the wall time (a capture's scene build included) and the rays or
    samples it took."""

    map: EnvMap
    route: str
    time_s: float
    rays: int


@dataclass(frozen=True, eq=False)
class RustRender:
    """A core render of a scene: ``color`` float32 (H, W, 3), ``mask`` bool (H, W) (pixel
    centre hits the mirror), ``coverage``, ``normals`` (in the frame rotated by ``Rᵀ``, see the
    module docs), ``depth``, the core's ``time_s``, the method and the map used (if any)."""

    color: npt.NDArray[np.float32]
    mask: npt.NDArray[np.bool_]
    coverage: npt.NDArray[np.float32]
    normals: npt.NDArray[np.float32]
    depth: npt.NDArray[np.float32]
    time_s: float
    method: str
    map: MapBuild | None
    #: The estimated variance of each colour value (the Monte-Carlo ``exact`` render of a rough
    #: or diffuse object); None for deterministic renders.
    variance: npt.NDArray[np.float32] | None = None


def map_view(scene: Scene, method: str | None = None) -> npt.NDArray[np.float64]:
    """The eye→world rotation of the view the sphere map is made for (world frame): the
    scene's camera, or for ``spheremap-stale``/``-eyelocked`` a camera at
    ``approximation.map_from`` looking at the mirror object with +Y up."""
    method = method or scene.approximation.method
    c = scene.camera
    if method in FOREIGN_VIEW or (method == "matcap" and scene.approximation.map_from is not None):
        src = scene.approximation.map_from
        if src is None:
            raise scene.error(
                ("approximation", "method"),
                f"{method} needs approximation.map_from (where the map was made)",
            )
        target = scene.objects[scene.mirror_index()].centre()
        frame = _core.camera_frame(src, tuple(float(x) for x in target), (0.0, 1.0, 0.0))
        return np.asarray(frame, dtype=np.float64)
    return np.asarray(_core.camera_frame(c.origin, c.target, c.up), dtype=np.float64)


def latlong_map(
    scene: Scene, size: int, samples: int | str = 2, view: npt.ArrayLike | None = None
) -> MapBuild:
    """The panorama route (distant environment only): the scene's lat-long image resampled to
    a ``size``² sphere map with ``samples``² samples per texel by the core, made for ``view``
    (default the scene camera's frame), the environment rotation folded into the view
    (``Rᵀ · view``)."""
    if view is None:
        c = scene.camera
        view = _core.camera_frame(c.origin, c.target, c.up)
    rv = scene.environment.rotation_matrix().T @ np.asarray(view, dtype=np.float64)
    env = scene.environment.core_image()
    if samples != "footprint" and not isinstance(samples, int):
        raise ValueError(f'samples must be an integer or "footprint", got {samples!r}')
    k: Any = samples
    img, t = clock(lambda: _core.latlong_to_spheremap(env, size, samples=k, view=rv))
    # "footprint" (src/envmap/convert/footprint.rs) takes a footprint's nodes a texel.
    rays = size * size * samples * samples if isinstance(samples, int) else 0
    return MapBuild(EnvMap("sphere_gl", img), "latlong", t, rays)


def scene_map(scene: Scene, method: str, smap: MapBuild | None = None) -> MapBuild:
    """``smap`` if given, else the scene's sphere map for ``method`` by the panorama route
    (:func:`latlong_map` at ``approximation.size``/``samples``, made for :func:`map_view`); the
    capture routes (``fire_ray``, ``cube``) need Mitsuba, so for those a map must be given
    (``spheremap.mitsuba.capture.build_map``)."""
    if smap is not None:
        return smap
    a = scene.approximation
    if a.build != "latlong":
        raise scene.error(
            ("approximation", "build"),
            f"the {a.build} route captures the map in Mitsuba: pass "
            "smap=spheremap.mitsuba.capture.build_map(scene, method)",
        )
    return latlong_map(scene, a.size, a.samples, view=map_view(scene, method))


def _rotated(m: npt.NDArray[np.float64], v: Any) -> tuple[float, float, float]:
    x = m @ np.asarray(v, dtype=np.float64)
    return (float(x[0]), float(x[1]), float(x[2]))


def render_scene(
    scene: Scene,
    method: str | None = None,
    *,
    smap: MapBuild | None = None,
    samples: int | None = None,
) -> RustRender:
    """Renders the scene's mirror object with ``method`` (default ``approximation.method``).
    The map methods use ``smap`` (made for :func:`map_view`), or build one by the panorama
    route (:func:`latlong_map`; the capture routes are Mitsuba's:
    ``spheremap.mitsuba.capture.build_map``). ``samples`` (default ``camera.samples``) rays
    per pixel must be a square k²: k x k stratified sub-pixel rays, box-filtered."""
    method = method or scene.approximation.method
    c = scene.camera
    spp = c.samples if samples is None else samples
    if not scene.material.is_mirror or method == "matcap":
        return render_material(scene, method, samples=spp)
    k = _square(scene, spp)
    kwargs = _geometry(scene)
    kwargs["method"] = method
    kwargs["samples"] = k
    rt = scene.environment.rotation_matrix().T  # world → the unrotated environment's frame
    if method in MAP_METHODS:
        smap = scene_map(scene, method, smap)
        if scene.approximation.filter != "bilinear":
            raise scene.error(
                ("approximation", "filter"),
                "the renderer's sphere-map lookup is bilinear (GL_LINEAR); other filters are "
                "measured by the sweep's envmap method",
            )
        kwargs["smap"] = smap.map.image
        if method in ("spheremap-pixel", "spheremap-vertex"):
            kwargs["texgen"] = scene.approximation.texgen
        if method == "spheremap-stale":  # the others: this camera's view (or none)
            kwargs["smap_view"] = rt @ map_view(scene, method)
    out = _core.render(scene.environment.core_image(), **kwargs)
    return _result(out, method, smap if method in MAP_METHODS else None)


def _geometry(scene: Scene) -> dict[str, Any]:
    """The camera and the object under test as the core's keywords, in the frame rotated by
    the environment's ``Rᵀ`` (see the module docs)."""
    c = scene.camera
    obj = scene.objects[scene.mirror_index()]
    rt = scene.environment.rotation_matrix().T
    kw: dict[str, Any] = {
        "origin": _rotated(rt, c.origin),
        "target": _rotated(rt, c.target),
        "up": _rotated(rt, c.up),
        "fov": c.fov_x,  # the core takes fov along x (Camera.fov_x)
        "width": c.width,
        "height": c.height,
    }
    if obj.kind == "sphere":
        kw["center"] = _rotated(rt, obj.center)
        kw["radius"] = obj.radius
    else:
        mesh = object_mesh(obj)
        kw["mesh"] = {
            "positions": np.ascontiguousarray(mesh["positions"] @ rt.T.astype(np.float32)),
            "normals": np.ascontiguousarray(mesh["normals"] @ rt.T.astype(np.float32)),
            "faces": mesh["faces"],
        }
    return kw


def _square(scene: Scene, spp: int) -> int:
    k = math.isqrt(spp)
    if k * k != spp:
        raise scene.error(
            ("camera", "samples"),
            f"the core renders k x k stratified rays per pixel; {spp} is not a square",
        )
    return k


def render_material(
    scene: Scene,
    method: str | None = None,
    *,
    samples: int | None = None,
    prefiltered: Prefiltered | None = None,
    matcap: npt.NDArray[np.float32] | None = None,
    seed: int | None = None,
    occlusion: bool = True,
    eye_view: bool = False,
) -> RustRender:
    """The core's render of a scene whose object is rough or diffuse, or by the ``matcap``
    method (see the module docs). ``exact``: ``samples`` (default ``camera.samples``) rays per
    pixel over each pixel's square, seeded by ``seed`` (default ``reference.seed + 1``, so it
    is independent of Mitsuba's passes); ``occlusion=False`` lets reflected rays through the
    object and ``eye_view=True`` gives every pixel the camera axis as its view (the matcap's
    assumptions, for the decomposition). Map methods: ``prefiltered`` (default: built by
    :func:`spheremap.scene.prefilter.prefilter` for the method's view), ``samples`` = k²
    stratified rays. ``matcap``: the lit-sphere image (default: the material's own, or one
    the core builds by ``approximation.matcap``)."""
    method = method or scene.approximation.method
    spp = scene.camera.samples if samples is None else samples
    mat = scene.material
    env = scene.environment.core_image()
    geo = _geometry(scene)
    rt = scene.environment.rotation_matrix().T
    if method == "matcap":
        if matcap is None:
            if scene.approximation.matcap == "mitsuba" and not mat.is_matcap:
                raise scene.error(
                    ("approximation", "matcap"),
                    "Mitsuba's matcap is rendered by spheremap.mitsuba.matcap.mitsuba_matcap: "
                    "pass matcap=",
                )
            matcap, _ = build_matcap(scene, view=map_view(scene, method))
        out = _core.render_matcap(env, **geo, matcap=matcap, samples=_square(scene, spp))
        smap = MapBuild(EnvMap("sphere_gl", matcap), "matcap", 0.0, 0)
        return _result(out, method, smap)
    if mat.is_matcap:
        raise scene.error(
            ("approximation", "method"), f"a matcap material is drawn by matcap, not {method}"
        )
    if method == "exact":
        out = _core.render_glossy(
            env,
            **geo,
            material=mat.core(),
            spp=int(spp),
            seed=int(scene.reference.seed + 1 if seed is None else seed),
            occlusion=occlusion,
            view="eye" if eye_view else "ray",
        )
        return _result(out, method, None)
    if method not in MAP_METHODS:
        raise scene.error(("approximation", "method"), f"unknown method {method!r}")
    if prefiltered is None:
        prefiltered = prefilter(scene, view=map_view(scene, method))
    view = None
    if method in FOREIGN_VIEW:
        view = rt @ map_view(scene, method)
    out = _core.render_prefiltered(
        env,
        **geo,
        material=mat.core(),
        method=method,
        view=view,
        samples=_square(scene, spp),
        albedo=(
            albedo_curve(mat.distribution, mat.alpha)
            if mat.is_rough and not prefiltered.albedo_in_map
            else None
        ),
        **prefiltered.core_args(),
    )
    built: MapBuild | None = None
    if prefiltered.image is not None:
        route = f"prefilter:{prefiltered.form}"
        built = MapBuild(EnvMap("sphere_gl", prefiltered.image), route, prefiltered.time_s, 0)
    return _result(out, method, built)


def _result(out: dict[str, Any], method: str, smap: MapBuild | None) -> RustRender:
    return RustRender(
        color=out["color"],
        mask=out["mask"],
        coverage=out["coverage"],
        normals=out["normals"],
        depth=out["depth"],
        time_s=float(out["time_s"]),
        method=method,
        map=smap,
        variance=out.get("variance"),
    )
