"""Mitsuba's matcap of a scene's material: a unit sphere of that material, alone in the
scene's environment, rendered by an orthographic camera along the view direction — the seed's
capture route for a glossy object (the lit sphere is what a matcap *is*), and the ground truth
of the core's matcaps (:func:`spheremap.scene.prefilter.build_matcap`).

The image is in the sphere map's layout (``src/envmap/param/sphere_gl.rs``, ``src/render/
matcap.rs``): texel (row j, column i) covers ``s ∈ [2i/N - 1, 2(i+1)/N - 1]``, ``t`` from
``1 - 2j/N`` down, and shows the sphere's points of eye-space normal ``(s, t, sqrt(1 - s² -
t²))``. Mitsuba's ``orthographic`` sensor images exactly that square ``[-1, 1]²`` of its
camera plane (row 0 up, column 0 left), with ``spp`` jittered rays per pixel over the pixel's
square (box filter). The ``path`` integrator's ``hide_emitters`` makes the rays that miss the
sphere black, so a texel's value is ``c · (the mean over its part inside the disk)`` with ``c``
the fraction of its square inside the unit disk, computed here (32 x 32 points per texel) and
divided out; texels with no part inside hold their nearest texel's value (the rim). Passes
seeded as :func:`spheremap.mitsuba.scene.render_ground_truth` seeds them give the variance.
"""

from __future__ import annotations

import importlib
import time
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap.mitsuba.scene import SEED_STRIDE, _bsdf, environment_emitter
from spheremap.mitsuba.variant import mitsuba as _mi
from spheremap.scene.model import Scene

__all__ = ["disk_coverage", "mitsuba_matcap"]

#: Points per texel side of the coverage estimate (32² = 1024: a texel on the rim is off by
#: at most ~1/32 of its rim chord, 3e-2 of coverage, and only in the outermost ring).
COVERAGE_POINTS = 32


def disk_coverage(n: int, k: int = COVERAGE_POINTS) -> npt.NDArray[np.float64]:
    """Per texel of an ``n``² matcap, the fraction of its square inside the unit disk of
    ``(s, t)`` (``k``² points per texel)."""
    off = (np.arange(k) + 0.5) / k
    x = (np.arange(n)[:, None] + off[None, :]).ravel() / n * 2.0 - 1.0  # (n*k,)
    inside = (x[None, :] ** 2 + x[:, None] ** 2) < 1.0  # symmetric: rows = t, cols = s
    return inside.reshape(n, k, n, k).mean(axis=(1, 3))


def _fill_outside(img: np.ndarray, covered: np.ndarray) -> np.ndarray:
    """Texels with no coverage take the nearest covered texel's value (along their radius)."""
    n = img.shape[0]
    out = img.copy()
    c = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    ss, tt = np.meshgrid(c, -c)
    r = np.hypot(ss, tt)
    for j, i in zip(*np.nonzero(~covered), strict=True):
        k = (1.0 - 1.0 / n) / max(r[j, i], 1e-12)
        ii = int(np.clip(np.floor((ss[j, i] * k + 1.0) / 2.0 * n), 0, n - 1))
        jj = int(np.clip(np.floor((1.0 - tt[j, i] * k) / 2.0 * n), 0, n - 1))
        out[j, i] = img[jj, ii]
    return out


def mitsuba_matcap(
    scene: Scene,
    *,
    size: int | None = None,
    view: npt.ArrayLike | None = None,
    spp: int = 256,
    passes: int = 4,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], float]:
    """Mitsuba's matcap of ``scene``'s object material (rough or diffuse) in its environment
    for ``view`` (the world eye→world rotation, default the scene camera's), ``size``²
    (default ``approximation.size``), ``passes`` seeded passes of ``spp``. Returns the image,
    the variance of each texel's mean, and the render's wall time."""
    mi = _mi()
    dr = importlib.import_module("drjit")
    mat = scene.material
    if not (mat.is_rough or mat.is_diffuse or mat.is_mirror):
        raise ValueError(f"Mitsuba has no {mat.kind} material to render a matcap of")
    if passes < 2:
        raise ValueError(f"passes must be at least 2 (the variance), got {passes}")
    n = int(size or scene.approximation.size)
    if view is None:
        c = scene.camera
        view = np.asarray(
            importlib.import_module("spheremap._core").camera_frame(c.origin, c.target, c.up)
        )
    v = np.asarray(view, dtype=np.float64)
    eye, up = v @ np.array([0.0, 0.0, 5.0]), v @ np.array([0.0, 1.0, 0.0])
    sensor: dict[str, Any] = {
        "type": "orthographic",
        "near_clip": 0.1,
        "far_clip": 100.0,
        "to_world": mi.ScalarTransform4f().look_at(
            origin=eye.tolist(), target=[0.0, 0.0, 0.0], up=up.tolist()
        ),
        "film": {
            "type": "hdrfilm",
            "width": n,
            "height": n,
            "rfilter": {"type": "box"},
            "pixel_format": "rgb",
        },
        "sampler": {"type": "independent", "sample_count": int(spp)},
    }
    d = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 2, "rr_depth": 2, "hide_emitters": True},
        "env": environment_emitter(mi, scene),
        "sensor": sensor,
        "object": {"type": "sphere", "center": [0.0, 0.0, 0.0], "radius": 1.0, "bsdf": _bsdf(mat)},
    }
    t0 = time.perf_counter()
    ms = mi.load_dict(d)
    total = np.zeros((n, n, 3))
    sq = np.zeros_like(total)
    for k in range(passes):
        img = np.array(mi.render(ms, spp=int(spp), seed=scene.reference.seed * SEED_STRIDE + k))
        total += img
        sq += np.square(img, dtype=np.float64)
    dr.sync_thread()
    elapsed = time.perf_counter() - t0
    mean = total / passes
    var_mean = np.maximum(sq / passes - mean**2, 0.0) / (passes - 1)
    cov = disk_coverage(n)[..., None]
    covered = cov[..., 0] > 0.0
    safe = np.where(cov > 0.0, cov, 1.0)
    image = _fill_outside(mean / safe, covered).astype(np.float32)
    variance = _fill_outside(var_mean / safe**2, covered).astype(np.float32)
    return image, variance, elapsed
