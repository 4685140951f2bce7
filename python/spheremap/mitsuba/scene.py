"""A :class:`~spheremap.scene.Scene` as a Mitsuba 3 scene, and its ground-truth renders.

:func:`mitsuba_dict` is the one place a Mitsuba scene is built, for every render the project
makes: the scene's ground truth, the sweeps' Mitsuba arm, the captures of
:mod:`spheremap.mitsuba.capture` (which leave the mirror out and bring their own sensors) and
the conveniences :func:`render_mirror_sphere` / :func:`render_mirror_mesh`, which build a
:class:`~spheremap.scene.Scene` and render it.

Two modes (chosen by ``camera.samples``):

- **pixel-centre** (``samples == 1``): one ray through each pixel centre (``stratified``
  sampler without jitter, box filter); for delta content (mirrors in an environment) this is
  exact and deterministic;
- **supersampled** (``samples > 1``): ``reference.passes`` independent passes of ``samples``
  jittered rays per pixel (``independent`` sampler). A single pass is seeded with
  ``reference.seed`` itself; pass ``k`` of several with ``seed * 65536 + k``. With two or more
  passes the result carries a per-pixel variance (see :class:`GroundTruth`).

The variant is the one :func:`spheremap.mitsuba.variant.choose_variant` picks (recorded in the
result). The environment is the scene's lat-long image with ``scale`` applied, and its
rotation is the ``envmap`` emitter's ``to_world`` (the convention is written once, in
:func:`spheremap.scene.model.rotation_matrix`). The integrator is ``path`` (``max_depth`` and
``rr_depth`` from ``scene.reference``) inside an ``aov`` integrator whose shading-normal
channel gives the hit mask and whose ``depth`` channel the hit distance.
"""

from __future__ import annotations

import importlib
import time
from dataclasses import dataclass, replace
from types import ModuleType
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap.mitsuba.mesh import mitsuba_mesh_from
from spheremap.mitsuba.variant import mitsuba as _mi
from spheremap.scene.meshes import object_mesh
from spheremap.scene.model import (
    GENERATORS,
    Approximation,
    Camera,
    Environment,
    Material,
    Reference,
    Scene,
    SceneObject,
)

__all__ = [
    "NEAR_CLIP",
    "SEED_STRIDE",
    "GroundTruth",
    "environment_emitter",
    "load",
    "mitsuba_dict",
    "render_ground_truth",
    "render_mirror_mesh",
    "render_mirror_sphere",
    "sensor_dict",
    "shape_dict",
]

#: Pass ``k`` of a render of several passes with seed ``s`` uses Mitsuba seed
#: ``s * SEED_STRIDE + k`` (passes are at most 4096, so two scene seeds never share a pass
#: seed).
SEED_STRIDE = 65536
#: The ``perspective`` sensor's default ``near_clip`` (scene units; Mitsuba's own default,
#: :attr:`Camera.near <spheremap.scene.model.Camera>`, which a scene's camera may change):
#: camera rays start this far along the view axis, so Mitsuba's ``depth`` AOV is ``si.t``
#: from there (tests convert). It moves the rays' float32 origins, so the renders depend on
#: it in the last bits (measured on the report's 512² scene: 1e-3 instead changes 38% of the
#: values, by up to 0.013 on a peak of 31): one value for every render.
NEAR_CLIP = Camera().near

Vec3 = tuple[float, float, float]


def _transform(mi: ModuleType, m: npt.ArrayLike) -> Any:
    return mi.ScalarTransform4f(np.asarray(m, dtype=np.float64).tolist())


def _bsdf(material: Material) -> dict[str, Any]:
    if material.is_mirror:
        return {"type": "conductor"}  # material 'none': reflectance exactly 1
    if material.is_rough:
        # material 'none' (the default): Fresnel 1; alpha in Mitsuba's own convention, and
        # visible-normal sampling (its default), as the scene model states.
        return {
            "type": "roughconductor",
            "material": "none",
            "distribution": material.distribution,
            "alpha": float(material.alpha),
        }
    if material.is_matcap:
        raise ValueError("a matcap material has no Mitsuba equivalent")
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(material.color)}}


def environment_emitter(mi: ModuleType, scene: Scene) -> dict[str, Any]:
    """The ``envmap`` emitter: the scene's image (``scale`` applied, shared with the Rust
    side) and ``to_world = R`` (radiance along world ``d`` is ``E(Rᵀ d)``)."""
    env = scene.environment
    img = env.image()
    if not img.flags.writeable:  # mi.Bitmap takes writable arrays only (it does not write)
        img = img.copy()
    out: dict[str, Any] = {"type": "envmap", "bitmap": mi.Bitmap(img)}
    if env.rotated:
        r4 = np.eye(4)
        r4[:3, :3] = env.rotation_matrix()
        out["to_world"] = _transform(mi, r4)
    return out


def shape_dict(mi: ModuleType, scene: Scene, index: int) -> Any:
    """The Mitsuba shape of object ``index``: Mitsuba's own sphere, rectangle and cube, the
    ``obj``/``ply`` plugins for mesh files, and an ``mi.Mesh`` of the world-space mesh
    (:func:`spheremap.scene.meshes.object_mesh`) for in-memory meshes and the core's
    generators."""
    obj = scene.objects[index]
    if obj.material.is_matcap:
        raise scene.error(
            ("objects", index, "material"),
            "a matcap is an image, not a material Mitsuba can render: give the material it "
            'stands for (e.g. roughconductor) and approximation.method = "matcap"',
        )
    bsdf = _bsdf(obj.material)
    if obj.kind == "sphere":
        return {"type": "sphere", "center": list(obj.center), "radius": obj.radius, "bsdf": bsdf}
    if obj.kind == "mesh" and obj.arrays is None:
        assert obj.path is not None
        plugin = obj.path.suffix.lower().lstrip(".")
        return {
            "type": plugin,
            "filename": str(obj.path),
            "to_world": _transform(mi, obj.to_world()),
            "bsdf": bsdf,
        }
    if obj.kind == "generated":
        native = GENERATORS[str(obj.generator)].mitsuba_plugin
        if native is not None:
            return {"type": native, "to_world": _transform(mi, obj.to_world()), "bsdf": bsdf}
    return mitsuba_mesh_from(object_mesh(obj), bsdf, name=obj.name)


def sensor_dict(
    mi: ModuleType,
    camera: Camera,
    seed: int = 0,
    *,
    origin: Any = None,
    target: Any = None,
    up: Any = None,
) -> dict[str, Any]:
    """Mitsuba's ``perspective`` sensor of ``camera`` (``camera.fov_x`` along x, box filter,
    row 0 up, the camera's near and far clip planes): pixel centres (non-jittered
    ``stratified``) for ``camera.samples == 1``, else ``independent`` with ``seed``.
    ``origin``/``target``/``up`` override the camera's (the captures' cube faces)."""
    spp = camera.samples
    if spp == 1:
        sampler = {"type": "stratified", "sample_count": 1, "jitter": False}
    else:
        sampler = {"type": "independent", "sample_count": int(spp), "seed": int(seed)}
    pick = lambda v, d: [float(x) for x in (d if v is None else v)]  # noqa: E731
    return {
        "type": "perspective",
        "fov": float(camera.fov_x),  # one conversion for every renderer (Camera.fov_x)
        "fov_axis": "x",
        "near_clip": float(camera.near),
        "far_clip": float(camera.far),
        "to_world": mi.ScalarTransform4f().look_at(
            origin=pick(origin, camera.origin),
            target=pick(target, camera.target),
            up=pick(up, camera.up),
        ),
        "film": {
            "type": "hdrfilm",
            "width": int(camera.width),
            "height": int(camera.height),
            "rfilter": {"type": "box"},
            "pixel_format": "rgb",
        },
        "sampler": sampler,
    }


#: The AOVs the ground truth asks for: the shading normal (0 on misses: the hit mask) and the
#: depth (``si.t`` from the near-clip plane, 0 on misses).
AOVS = "nn:sh_normal,dd:depth"


def mitsuba_dict(
    scene: Scene, *, exclude: tuple[int, ...] = (), aov: bool = True, sensor: bool = True
) -> dict[str, Any]:
    """The Mitsuba scene dict of ``scene`` without the objects in ``exclude``. With ``aov`` the
    integrator is ``aov`` (:data:`AOVS`) around ``path``; ``max_depth`` and ``rr_depth`` come
    from ``scene.reference`` (derived by :func:`spheremap.scene.model.derived_depths` unless
    stated)."""
    mi = _mi()
    ref = scene.reference
    path = {"type": "path", "max_depth": ref.max_depth, "rr_depth": ref.rr_depth}
    out: dict[str, Any] = {
        "type": "scene",
        "integrator": {"type": "aov", "aovs": AOVS, "img": path} if aov else path,
        "env": environment_emitter(mi, scene),
    }
    if sensor:
        out["sensor"] = sensor_dict(mi, scene.camera, ref.seed)
    for i in range(len(scene.objects)):
        if i not in exclude:
            out[f"object{i}"] = shape_dict(mi, scene, i)
    return out


def load(scene: Scene, **kwargs: Any) -> Any:
    """``mi.load_dict(mitsuba_dict(scene, **kwargs))``; a file Mitsuba cannot load (a mesh) is
    a :class:`spheremap.scene.SceneError` naming the object and its line."""
    mi = _mi()
    d = mitsuba_dict(scene, **kwargs)
    try:
        return mi.load_dict(d)
    except RuntimeError as e:
        for i, o in enumerate(scene.objects):
            if o.path is not None and o.path.name in str(e):
                raise scene.error(
                    ("objects", i, "file"), f"Mitsuba cannot load {o.path}: {e}"
                ) from None
        raise


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """A Mitsuba render of a scene.

    ``image``: float32 (H, W, 3), the pixel-centre render or the mean of the passes.
    ``variance``: None in pixel-centre mode and for a single pass; else the per-sample
    variance estimated from the passes, ``spp * var(pass means)`` (float32 (H, W, 3)): a
    ``n``-sample estimate ``x`` of a pixel has ``z = |x - image| * sqrt(n / variance)``
    (Mitsuba's own test statistic), and the variance of ``image`` itself is
    ``variance / (spp * passes)``.
    ``mask``: True where a ray hit an object (any of the pixel's rays). ``depth``: the
    ``depth`` AOV (pixel-averaged like the image): ``si.t`` of the camera ray, which starts on
    the near-clip plane (:data:`NEAR_CLIP` / cos of the angle to the view axis from the
    eye), 0 on misses. ``spp`` is per pass. ``time_s``: the renders (every pass, up to the
    synchronised result; Dr.Jit's tracing/JIT of the first render in a process included);
    ``build_s``: loading the scene.
    """

    image: npt.NDArray[np.float32]
    variance: npt.NDArray[np.float32] | None
    mask: npt.NDArray[np.bool_]
    depth: npt.NDArray[np.float32]
    mode: str
    variant: str
    spp: int
    passes: int
    seed: int
    max_depth: int
    rr_depth: int
    time_s: float
    build_s: float


def _split(out: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if out.shape != (h, w, 7):
        raise RuntimeError(f"unexpected Mitsuba output shape {out.shape}")
    image = np.ascontiguousarray(out[..., :3])
    mask = np.any(out[..., 3:6] != 0.0, axis=-1)
    return image, mask, np.ascontiguousarray(out[..., 6])


def render_ground_truth(scene: Scene) -> GroundTruth:
    """Renders ``scene`` with Mitsuba in the mode ``camera.samples`` implies (see the module
    docs). Same scene (seed included) and variant → bitwise the same image."""
    mi = _mi()
    dr = importlib.import_module("drjit")
    c, ref = scene.camera, scene.reference
    t0 = time.perf_counter()
    mscene = load(scene)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    passes = 1 if c.samples == 1 else ref.passes
    seeds = [ref.seed] if passes == 1 else [ref.seed * SEED_STRIDE + k for k in range(passes)]
    total = np.zeros((c.height, c.width, 3), dtype=np.float64)
    total_sq = np.zeros_like(total)
    depth_sum = np.zeros((c.height, c.width), dtype=np.float64)
    mask = np.zeros((c.height, c.width), dtype=bool)
    for s in seeds:
        tensor = mi.render(mscene, spp=c.samples, seed=s)
        dr.eval(tensor)
        img, m, d = _split(np.array(tensor, dtype=np.float32), c.height, c.width)
        if passes == 1:
            image, mask, depth = img, m, d
            break
        total += img
        total_sq += np.square(img, dtype=np.float64)
        depth_sum += d
        mask |= m
    variance = None
    if passes > 1:
        mean = total / passes
        var_means = np.maximum(total_sq / passes - mean**2, 0.0) * (passes / (passes - 1))
        image = mean.astype(np.float32)
        variance = (var_means * c.samples).astype(np.float32)
        depth = (depth_sum / passes).astype(np.float32)
    dr.sync_thread()
    return GroundTruth(
        image=image,
        variance=variance,
        mask=mask,
        depth=depth,
        mode="pixel-centre" if c.samples == 1 else "supersampled",
        variant=mi.variant(),
        spp=c.samples,
        passes=passes,
        seed=ref.seed,
        max_depth=ref.max_depth,
        rr_depth=ref.rr_depth,
        time_s=time.perf_counter() - t0,
        build_s=build_s,
    )


# --------------------------------------------------------------------------------------------
# Conveniences: one mirror in a lat-long array (the scene is built, then rendered as above)
# --------------------------------------------------------------------------------------------


def _check_env(env: Any) -> npt.NDArray[np.float32]:
    if not isinstance(env, np.ndarray):
        raise TypeError(f"env must be a numpy float32 array of shape (H, W, 3), got {type(env)}")
    if env.dtype != np.float32:
        # A uint8 array would be taken as sRGB and decoded by mi.Bitmap; float64 would be
        # silently rounded. Both are caller mistakes worth an error.
        raise TypeError(f"env must be float32 (linear RGB), got dtype {env.dtype}")
    if env.ndim != 3 or env.shape[2] != 3:
        raise ValueError(f"env must have shape (H, W, 3), got shape {env.shape}")
    if env.shape[0] < 2 or env.shape[1] < 2:
        raise ValueError(f"env must be at least 2x2 texels, got shape {env.shape}")
    if not np.isfinite(env).all():
        raise ValueError(f"env has {int((~np.isfinite(env)).sum())} non-finite values")
    return np.ascontiguousarray(env)


def _vec3(name: str, value: Any) -> Vec3:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _camera(
    origin: Any, target: Any, up: Any, fov: float, width: int, height: int, spp: int
) -> Camera:
    o, t, u = _vec3("origin", origin), _vec3("target", target), _vec3("up", up)
    forward = np.subtract(t, o)
    if np.linalg.norm(forward) == 0.0:
        raise ValueError("origin and target coincide")
    if np.linalg.norm(np.cross(forward, u)) <= 1e-9 * np.linalg.norm(forward) * np.linalg.norm(u):
        raise ValueError(f"up {list(u)} is zero or parallel to the view direction {list(forward)}")
    if not 0.0 < fov < 180.0:
        raise ValueError(f"fov must be in (0, 180) degrees, got {fov}")
    for name, n in (("width", width), ("height", height), ("spp", spp)):
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"{name} must be a positive integer, got {n!r}")
    return Camera(o, t, u, float(fov), int(width), int(height), int(spp))


def _one_bounce(env: npt.NDArray[np.float32], camera: Camera, obj: SceneObject, seed: int) -> Scene:
    """A scene of ``obj`` alone in the lat-long ``env``, one bounce (camera -> mirror ->
    environment: a reflected ray that hits the object again is black, as in the core's
    ``exact``), one pass seeded by ``seed``."""
    return Scene(
        name=obj.name,
        path=None,
        camera=camera,
        environment=Environment.from_array(env),
        objects=(obj,),
        approximation=Approximation(),
        reference=Reference(seed=int(seed), passes=1, max_depth=2, rr_depth=2),
    )


def render_mirror_sphere(
    env: npt.NDArray[np.float32],
    *,
    origin: Any,
    target: Any,
    up: Any = (0.0, 1.0, 0.0),
    fov: float = 40.0,
    width: int = 256,
    height: int = 256,
    center: Any = (0.0, 0.0, 0.0),
    radius: float = 1.0,
    spp: int = 1,
    seed: int = 0,
) -> GroundTruth:
    """Ray traces a perfect mirror sphere (Mitsuba's analytic ``sphere``, ``conductor`` with
    reflectance exactly 1) in the lat-long ``env`` (float32 (H, W, 3)), one bounce:
    :func:`render_ground_truth` of that scene. ``spp == 1`` traces exactly one ray through
    each pixel centre; ``spp > 1`` jitters ``spp`` rays over each pixel (one pass, ``seed``)."""
    env = _check_env(env)
    cam = _camera(origin, target, up, fov, width, height, spp)
    c = _vec3("center", center)
    if not (radius > 0.0 and np.isfinite(radius)):
        raise ValueError(f"radius must be positive and finite, got {radius}")
    if np.linalg.norm(np.subtract(cam.origin, c)) <= radius:
        raise ValueError("the camera is inside the sphere (a one-sided mirror renders black)")
    obj = SceneObject("sphere", "mirror", Material(), center=c, radius=float(radius))
    return render_ground_truth(_one_bounce(env, cam, obj, seed))


def render_mirror_mesh(
    env: npt.NDArray[np.float32],
    mesh: dict[str, Any],
    *,
    origin: Any,
    target: Any,
    up: Any = (0.0, 1.0, 0.0),
    fov: float = 40.0,
    width: int = 256,
    height: int = 256,
    spp: int = 1,
    seed: int = 0,
) -> GroundTruth:
    """Ray traces a perfect mirror triangle mesh (world space: a mesh dict of
    :func:`spheremap.generate_mesh`, :func:`spheremap.load_mesh` or
    :func:`spheremap.make_mesh`) in ``env`` with Mitsuba, one bounce, as
    :func:`render_mirror_sphere` does (it warns when the mesh gate changed the mesh)."""
    env = _check_env(env)
    cam = _camera(origin, target, up, fov, width, height, spp)
    obj = SceneObject.from_mesh(mesh, name="mesh")
    return render_ground_truth(_one_bounce(env, cam, obj, seed))


def with_samples(scene: Scene, spp: int, seed: int, passes: int = 1) -> Scene:
    """``scene`` rendered with ``spp`` jittered rays per pixel in ``passes`` pass(es) seeded
    by ``seed`` (the sweeps' Mitsuba arm)."""
    return replace(
        scene,
        camera=replace(scene.camera, samples=int(spp)),
        reference=replace(scene.reference, seed=int(seed), passes=int(passes)),
    )
