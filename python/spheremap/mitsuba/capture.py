"""Sphere maps captured inside a Mitsuba scene: the seed's two routes.

Both capture what the reflective object would see from its centre, with the object itself
removed from the scene (a camera inside a one-sided conductor sees black, and Mitsuba has no
per-shape camera-invisibility flag), for the viewer whose eye→world rotation is ``view``
(default: the scene camera's frame, :func:`spheremap.camera_frame`).

- ``fire_ray``: ``samples``² stratified rays per texel from the centre along the texel's
  world direction (the core's :func:`spheremap.sphere_map_from_function` makes the directions:
  ``sphere_dir`` rotated by ``view``), traced by Mitsuba's integrator as one Dr.Jit batch.
- ``cube``: six 90° faces rendered from the centre (pixel centres, or ``cube_spp`` jittered
  rays with diffuse content), flipped to GL's face layout, converted by the Rust core
  (:func:`spheremap.sphere_map_from_cube`). Face up vectors: ±X, ±Z faces (0,-1,0), +Y
  (0,0,1), -Y (0,0,-1) (``docs/mitsuba.md``, "cube faces").

:func:`build_map` makes a scene's sphere map by any route: these two, or the panorama route
(``latlong``, :func:`spheremap.scene.render.latlong_map`, no Mitsuba).
"""

from __future__ import annotations

import importlib
import time
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from spheremap import _core
from spheremap.envmap import sphere_map_from_cube, sphere_map_from_function
from spheremap.mitsuba.scene import load, sensor_dict
from spheremap.mitsuba.variant import mitsuba
from spheremap.scene.model import Scene
from spheremap.scene.render import MapBuild, latlong_map, map_view

__all__ = ["CUBE_FACES", "build_map", "capture", "capture_cube", "capture_fire_ray"]

#: GL face order: (forward, up) of each face's Mitsuba camera (before the vertical flip).
CUBE_FACES = (
    ((1, 0, 0), (0, -1, 0)),
    ((-1, 0, 0), (0, -1, 0)),
    ((0, 1, 0), (0, 0, 1)),
    ((0, -1, 0), (0, 0, -1)),
    ((0, 0, 1), (0, -1, 0)),
    ((0, 0, -1), (0, -1, 0)),
)


def _setup(scene: Scene, obj: int | None, view: npt.ArrayLike | None) -> tuple[int, np.ndarray]:
    index = scene.mirror_index() if obj is None else obj
    if view is None:
        c = scene.camera
        view = _core.camera_frame(c.origin, c.target, c.up)
    return index, np.asarray(view, dtype=np.float64)


def capture_fire_ray(
    scene: Scene,
    size: int,
    samples: int = 2,
    *,
    obj: int | None = None,
    view: npt.ArrayLike | None = None,
    seed: int = 0,
) -> MapBuild:
    """The "fire_ray" route: a ``size``² sphere map of what object ``obj`` (default the first
    mirror) sees from its centre, ``samples``² rays per texel."""
    mi = mitsuba()
    dr = importlib.import_module("drjit")
    index, v = _setup(scene, obj, view)
    origin = scene.objects[index].centre()
    t0 = time.perf_counter()
    mscene = load(scene, exclude=(index,), aov=False, sensor=False)
    integrator = mscene.integrator()
    scalar = mi.variant().startswith("scalar_")
    calls = [0]

    def radiance(d: npt.NDArray[np.float64]) -> npt.NDArray[np.float32]:
        n = d.shape[0]
        sampler = mi.load_dict({"type": "independent"})
        if scalar:  # one ray at a time (~20 us each): scalar_rgb has no batches
            sampler.seed(seed + calls[0], 1)
            out = np.empty((n, 3), dtype=np.float32)
            for i in range(n):
                ray = mi.Ray3f(mi.Point3f(*origin), mi.Vector3f(*d[i]))
                out[i] = np.array(integrator.sample(mscene, sampler, ray)[0])
        else:
            sampler.seed(seed + calls[0], n)
            o = np.ascontiguousarray(np.broadcast_to(origin[:, None], (3, n)), dtype=np.float32)
            ray = mi.Ray3f(mi.Point3f(o), mi.Vector3f(np.ascontiguousarray(d.T, np.float32)))
            color = integrator.sample(mscene, sampler, ray)[0]
            dr.eval(color)
            out = np.array(color, dtype=np.float32).T
        calls[0] += 1
        return np.ascontiguousarray(out)

    smap = sphere_map_from_function(radiance, size, samples=samples, view=v)
    return MapBuild(smap, "fire_ray", time.perf_counter() - t0, size * size * samples * samples)


def capture_cube(
    scene: Scene,
    size: int,
    samples: int = 2,
    *,
    face_size: int | None = None,
    cube_spp: int | None = None,
    obj: int | None = None,
    view: npt.ArrayLike | None = None,
    seed: int = 0,
) -> MapBuild:
    """The "cube" route: six ``face_size``² faces (default ``approximation.cube_size``) from
    object ``obj``'s centre, then a ``size``² sphere map with ``samples``² samples per texel.
    ``cube_spp`` defaults to 1 (pixel centres) for delta-only scenes, else ``camera.samples``."""
    mi = mitsuba()
    dr = importlib.import_module("drjit")
    index, v = _setup(scene, obj, view)
    n = face_size or scene.approximation.cube_size
    spp = cube_spp or (1 if scene.delta_only else scene.camera.samples)
    p = scene.objects[index].centre()
    t0 = time.perf_counter()
    mscene = load(scene, exclude=(index,), aov=False, sensor=False)
    faces = []
    for k, (f, up) in enumerate(CUBE_FACES):
        cam = replace(scene.camera, fov=90.0, fov_axis="x", width=n, height=n, samples=spp)
        sensor = mi.load_dict(sensor_dict(mi, cam, origin=p, target=p + np.asarray(f), up=up))
        img = mi.render(mscene, sensor=sensor, spp=spp, seed=seed * 8 + k)
        dr.eval(img)
        faces.append(np.ascontiguousarray(np.array(img, dtype=np.float32)[::-1]))
    smap = sphere_map_from_cube(faces, size, samples=samples, view=v)
    return MapBuild(smap, "cube", time.perf_counter() - t0, 6 * n * n * spp)


def capture(scene: Scene, route: str | None = None, **kwargs: object) -> MapBuild:
    """The scene's sphere map by ``route`` (default ``approximation.build``; "latlong" is the
    panorama route, no Mitsuba) at ``approximation.size`` / ``samples``."""
    route = route or scene.approximation.build
    a = scene.approximation
    if route == "fire_ray":
        return capture_fire_ray(scene, a.size, a.samples, **kwargs)  # type: ignore[arg-type]
    if route == "cube":
        return capture_cube(scene, a.size, a.samples, **kwargs)  # type: ignore[arg-type]
    if route == "latlong":
        return latlong_map(scene, a.size, a.samples, **kwargs)  # type: ignore[arg-type]
    raise ValueError(f"unknown route {route!r}")


def build_map(scene: Scene, method: str | None = None, route: str | None = None) -> MapBuild:
    """The scene's sphere map for ``method`` by ``route`` (default ``approximation.build``:
    ``latlong`` from the panorama, ``fire_ray`` or ``cube`` captured in Mitsuba), made for
    :func:`spheremap.scene.render.map_view`."""
    return capture(scene, route, view=map_view(scene, method))
