"""A :class:`~spheremap.scene.Scene` as a Mitsuba 3 scene, and its ground-truth renders.

Two modes (chosen by ``camera.samples``):

- **pixel-centre** (``samples == 1``): one ray through each pixel centre (``stratified``
  sampler without jitter, box filter), as :func:`spheremap.reference.render_mirror_sphere`
  does; for delta content (mirrors in an environment) this is exact and deterministic.
- **supersampled** (``samples > 1``): ``reference.passes`` independent passes of ``samples``
  jittered rays per pixel (``independent`` sampler, pass ``k`` seeded ``seed * 65536 + k``);
  the result is the mean and a per-pixel variance (see :class:`GroundTruth`).

The variant is the one :func:`spheremap.reference.choose_variant` picks (recorded in the
result). The environment is the scene's lat-long image with ``scale`` applied, and its
rotation is the ``envmap`` emitter's ``to_world`` (the convention is written once, in
:func:`spheremap.scene.rotation_matrix`).
"""

from __future__ import annotations

import importlib
import time
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap import reference
from spheremap.scene import GENERATORS, Material, Scene, SceneObject, generated_mesh

__all__ = ["GroundTruth", "mitsuba_dict", "render_ground_truth", "sensor_dict"]

#: Pass ``k`` of a supersampled render with seed ``s`` uses Mitsuba seed ``s * SEED_STRIDE + k``
#: (passes are at most 4096, so two scene seeds never share a pass seed).
SEED_STRIDE = 65536


def _mi() -> ModuleType:
    return reference._mitsuba()


def _transform(mi: ModuleType, m: npt.ArrayLike) -> Any:
    return mi.ScalarTransform4f(np.asarray(m, dtype=np.float64).tolist())


def _bsdf(material: Material) -> dict[str, Any]:
    if material.is_mirror:
        return {"type": "conductor"}  # material 'none': reflectance exactly 1
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(material.color)}}


def environment_emitter(mi: ModuleType, scene: Scene) -> dict[str, Any]:
    """The ``envmap`` emitter: the scene's image (``scale`` applied, shared with the Rust
    side) and ``to_world = R`` (radiance along world ``d`` is ``E(Rᵀ d)``)."""
    env = scene.environment
    out: dict[str, Any] = {"type": "envmap", "bitmap": mi.Bitmap(env.image())}
    if env.rotated:
        r4 = np.eye(4)
        r4[:3, :3] = env.rotation_matrix()
        out["to_world"] = _transform(mi, r4)
    return out


def shape_dict(mi: ModuleType, scene: Scene, index: int) -> Any:
    """The Mitsuba shape of object ``index``: Mitsuba's own sphere, rectangle and cube, the
    ``obj``/``ply`` plugins for mesh files, and for the other generators the mesh from
    :func:`spheremap.scene.generated_mesh` through :func:`mitsuba_generated_mesh`."""
    obj = scene.objects[index]
    bsdf = _bsdf(obj.material)
    if obj.kind == "sphere":
        return {"type": "sphere", "center": list(obj.center), "radius": obj.radius, "bsdf": bsdf}
    if obj.kind == "mesh":
        assert obj.path is not None
        plugin = obj.path.suffix.lower().lstrip(".")
        return {
            "type": plugin,
            "filename": str(obj.path),
            "to_world": _transform(mi, obj.to_world()),
            "bsdf": bsdf,
        }
    plugin = GENERATORS[str(obj.generator)].mitsuba_plugin
    if plugin is not None:
        return {"type": plugin, "to_world": _transform(mi, obj.to_world()), "bsdf": bsdf}
    return mitsuba_generated_mesh(obj, bsdf)


def mitsuba_generated_mesh(obj: SceneObject, bsdf: dict[str, Any]) -> Any:
    """HOOK: a generated (non-Mitsuba) shape as an ``mi.Mesh``, through
    ``spheremap.mitsuba_mesh.mitsuba_mesh(positions, normals, faces, bsdf)`` (the mesh work);
    raises :class:`spheremap.scene.HookUnavailable` until that lands."""
    from spheremap.scene import HookUnavailable

    mesh = generated_mesh(obj)  # world space; raises HookUnavailable without generate_mesh
    try:
        module = importlib.import_module("spheremap.mitsuba_mesh")
    except ImportError as e:
        raise HookUnavailable(f"{obj.name}: spheremap.mitsuba_mesh is not available") from e
    return module.mitsuba_mesh(mesh["positions"], mesh["normals"], mesh["faces"], bsdf)


def sensor_dict(
    mi: ModuleType,
    origin: Any,
    target: Any,
    up: Any,
    fov: float,
    width: int,
    height: int,
    spp: int,
    seed: int = 0,
) -> dict[str, Any]:
    """Mitsuba's ``perspective`` sensor (fov along x, box filter, row 0 up): pixel centres
    (non-jittered ``stratified``) for ``spp == 1``, else ``independent`` with ``seed``."""
    if spp == 1:
        sampler = {"type": "stratified", "sample_count": 1, "jitter": False}
    else:
        sampler = {"type": "independent", "sample_count": int(spp), "seed": int(seed)}
    return {
        "type": "perspective",
        "fov": float(fov),
        "fov_axis": "x",
        "near_clip": 1e-3,
        "to_world": mi.ScalarTransform4f().look_at(
            origin=[float(x) for x in origin],
            target=[float(x) for x in target],
            up=[float(x) for x in up],
        ),
        "film": {
            "type": "hdrfilm",
            "width": int(width),
            "height": int(height),
            "rfilter": {"type": "box"},
            "pixel_format": "rgb",
        },
        "sampler": sampler,
    }


def mitsuba_dict(
    scene: Scene, *, exclude: tuple[int, ...] = (), aov: bool = True, sensor: bool = True
) -> dict[str, Any]:
    """The Mitsuba scene dict of ``scene`` without the objects in ``exclude``. With ``aov`` the
    integrator is ``aov`` (``nn:sh_normal``, the hit mask) around ``path``; ``max_depth`` and
    ``rr_depth`` come from ``scene.reference`` (derived by :func:`spheremap.scene.derived_depths`
    unless stated)."""
    mi = _mi()
    ref = scene.reference
    path = {"type": "path", "max_depth": ref.max_depth, "rr_depth": ref.rr_depth}
    out: dict[str, Any] = {
        "type": "scene",
        "integrator": {"type": "aov", "aovs": "nn:sh_normal", "img": path} if aov else path,
        "env": environment_emitter(mi, scene),
    }
    if sensor:
        c = scene.camera
        out["sensor"] = sensor_dict(
            mi, c.origin, c.target, c.up, c.fov, c.width, c.height, c.samples, ref.seed
        )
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
    ``variance``: None in pixel-centre mode; else the per-sample variance estimated from the
    passes, ``spp * var(pass means)`` (float32 (H, W, 3)): a ``n``-sample estimate ``x`` of a
    pixel has ``z = |x - image| * sqrt(n / variance)`` (Mitsuba's own test statistic), and the
    variance of ``image`` itself is ``variance / (spp * passes)``.
    ``mask``: True where a ray hit an object. ``spp`` is per pass.
    """

    image: npt.NDArray[np.float32]
    variance: npt.NDArray[np.float32] | None
    mask: npt.NDArray[np.bool_]
    mode: str
    variant: str
    spp: int
    passes: int
    seed: int
    max_depth: int
    rr_depth: int
    time_s: float


def _split(out: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    if out.shape != (h, w, 6):
        raise RuntimeError(f"unexpected Mitsuba output shape {out.shape}")
    return np.ascontiguousarray(out[..., :3]), np.any(out[..., 3:6] != 0.0, axis=-1)


def render_ground_truth(scene: Scene) -> GroundTruth:
    """Renders ``scene`` with Mitsuba in the mode ``camera.samples`` implies (see the module
    docs). Same scene (seed included) and variant → bitwise the same image."""
    mi = _mi()
    dr = importlib.import_module("drjit")
    c, ref = scene.camera, scene.reference
    t0 = time.perf_counter()
    mscene = load(scene)
    if c.samples == 1:
        tensor = mi.render(mscene, spp=1, seed=ref.seed)
        dr.eval(tensor)
        image, mask = _split(np.array(tensor, dtype=np.float32), c.height, c.width)
        variance, passes, mode = None, 1, "pixel-centre"
    else:
        total = np.zeros((c.height, c.width, 3), dtype=np.float64)
        total_sq = np.zeros_like(total)
        mask = np.zeros((c.height, c.width), dtype=bool)
        for k in range(ref.passes):
            tensor = mi.render(mscene, spp=c.samples, seed=ref.seed * SEED_STRIDE + k)
            dr.eval(tensor)
            img, m = _split(np.array(tensor, dtype=np.float32), c.height, c.width)
            total += img
            total_sq += np.square(img, dtype=np.float64)
            mask |= m
        mean = total / ref.passes
        var_means = np.maximum(total_sq / ref.passes - mean**2, 0.0) * (
            ref.passes / (ref.passes - 1)
        )
        image = mean.astype(np.float32)
        variance = (var_means * c.samples).astype(np.float32)
        passes, mode = ref.passes, "supersampled"
    dr.sync_thread()
    return GroundTruth(
        image=image,
        variance=variance,
        mask=mask,
        mode=mode,
        variant=mi.variant(),
        spp=c.samples,
        passes=passes,
        seed=ref.seed,
        max_depth=ref.max_depth,
        rr_depth=ref.rr_depth,
        time_s=time.perf_counter() - t0,
    )
