"""Per-vertex texgen against per-pixel (issue 4): ``spheremap-vertex`` (fixed-function GL:
``GL_SPHERE_MAP`` at the vertices, interpolated) minus ``spheremap-pixel`` (per-pixel R) on the
UV sphere at increasing tessellation, with the same sphere map, so only where the texture
coordinates are computed differs. Used by ``tests/test_render_mesh.py`` and
``benchmarks/vertex_error.py``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap import _core

__all__ = [
    "CAMERA",
    "CORE_COS",
    "LEVELS",
    "RIM_COS",
    "pixel_ray_dirs",
    "smooth_environment",
    "vertex_error_study",
]

#: Tessellation levels (UV sphere rings, segments), doubling.
LEVELS: tuple[tuple[int, int], ...] = ((6, 12), (12, 24), (24, 48), (48, 96))
#: The camera of the study (Mitsuba's ``look_at``, fov along x, degrees).
CAMERA: dict[str, Any] = {
    "origin": (0.0, 0.5, 3.5),
    "target": (0.0, 0.0, 0.0),
    "up": (0.0, 1.0, 0.0),
    "fov": 45.0,
}
#: A hit is "near the silhouette" where |V·N| < RIM_COS and "interior" where |V·N| > CORE_COS
#: (V the unit camera ray, N the shading normal): cos 0.3 is 72.5° from head-on.
RIM_COS, CORE_COS = 0.3, 0.7


def smooth_environment(height: int = 96, width: int = 192) -> npt.NDArray[np.float32]:
    """A smooth LDR lat-long environment in [0.1, 0.9] (float32 (H, W, 3)): each channel a
    low-order polynomial of the world direction of its texel (``_core.latlong_dir``), so the
    error the study measures is the texgen's, not a sun's or a texel's."""
    v, u = np.meshgrid(
        (np.arange(height) + 0.5) / height, (np.arange(width) + 0.5) / width, indexing="ij"
    )
    d = np.asarray(_core.latlong_dir(np.stack([u, v], axis=-1)), dtype=np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    env = np.stack([0.5 + 0.4 * x, 0.5 + 0.3 * y + 0.1 * z, 0.5 + 0.2 * z * x + 0.2 * y], -1)
    return env.astype(np.float32)


def pixel_ray_dirs(camera: dict[str, Any], width: int, height: int) -> npt.NDArray[np.float64]:
    """Unit pixel-centre ray directions (H, W, 3) of Mitsuba's camera (``src/render/camera.rs``:
    right = forward x up, row 0 at the top, fov along x)."""
    o, t, up = (np.asarray(camera[k], dtype=np.float64) for k in ("origin", "target", "up"))
    f = (t - o) / np.linalg.norm(t - o)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    th = np.tan(np.radians(camera["fov"]) / 2)
    sx = (2 * (np.arange(width) + 0.5) / width - 1)[None, :, None]
    sy = (1 - 2 * (np.arange(height) + 0.5) / height)[:, None, None]
    d = f + sx * th * r + sy * th * (height / width) * u
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def vertex_error_study(
    env: npt.NDArray[np.float32],
    levels: Sequence[tuple[int, int]] = LEVELS,
    *,
    width: int = 128,
    height: int = 96,
    map_size: int = 256,
    camera: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """One row per level: ``rings``, ``segments``, ``triangles``; the mean over the hits of the
    per-pixel error (max over channels of |vertex - pixel|) in ``mean``, near the silhouette
    in ``rim`` and in the interior in ``core`` (pixel counts ``rim_px``, ``core_px``); the
    error map ``error_map`` (H, W) float32, NaN off the object."""
    cam = dict(CAMERA if camera is None else camera)
    view = np.asarray(_core.camera_frame(cam["origin"], cam["target"], cam["up"]))
    smap = _core.latlong_to_spheremap(env, map_size, 1, view=view)
    dirs = pixel_ray_dirs(cam, width, height)
    rows = []
    for rings, segments in levels:
        mesh = _core.generate_mesh("uv_sphere", rings=rings, segments=segments)
        kw = {"mesh": mesh, "width": width, "height": height, "smap": smap, **cam}
        vert = _core.render(env, method="spheremap-vertex", **kw)
        pix = _core.render(env, method="spheremap-pixel", **kw)
        if not np.array_equal(vert["mask"], pix["mask"]):
            raise RuntimeError("spheremap-vertex and spheremap-pixel hit different pixels")
        mask = pix["mask"]
        err = np.abs(vert["color"] - pix["color"]).max(axis=-1)
        cos = np.abs((dirs * pix["normals"]).sum(axis=-1))
        rim, core = mask & (cos < RIM_COS), mask & (cos > CORE_COS)
        rows.append(
            {
                "rings": rings,
                "segments": segments,
                "triangles": len(mesh["faces"]),
                "mean": float(err[mask].mean()),
                "rim": float(err[rim].mean()) if rim.any() else float("nan"),
                "core": float(err[core].mean()) if core.any() else float("nan"),
                "rim_px": int(rim.sum()),
                "core_px": int(core.sum()),
                "error_map": np.where(mask, err, np.nan).astype(np.float32),
            }
        )
    return rows
