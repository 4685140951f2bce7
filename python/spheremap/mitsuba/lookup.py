"""Mitsuba's own ``envmap`` emitter evaluated at arbitrary directions: what pins the Rust
core's lat-long convention (pixel rule included) to Mitsuba's."""

from __future__ import annotations

import importlib

import numpy as np
import numpy.typing as npt

from spheremap.mitsuba.scene import _check_env
from spheremap.mitsuba.variant import mitsuba

__all__ = ["envmap_eval"]


def envmap_eval(env: npt.NDArray[np.float32], directions: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """Mitsuba's ``envmap`` emitter evaluated at world ``directions`` (..., 3) -> float32 (..., 3).

    The radiance the environment sends *towards* a point from direction ``d`` (what a ray
    with direction ``d`` that misses everything sees). Directions are normalised (in float64)
    first. Vectorised in ``llvm_ad_rgb``; in ``scalar_rgb`` a Python loop (~15-20 us per
    direction), so keep N small there.
    """
    env = _check_env(env)
    d = np.asarray(directions, dtype=np.float64)
    if d.ndim == 0 or d.shape[-1] != 3:
        raise ValueError(f"directions must have shape (..., 3), got {d.shape}")
    lead_shape = d.shape[:-1]
    d = d.reshape(-1, 3)
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    if not (np.isfinite(d).all() and (norm > 0.0).all()):
        raise ValueError("directions must be finite and non-zero")
    wi = np.ascontiguousarray((-d / norm).astype(np.float32))  # si.wi points away from the env

    mi = mitsuba()
    dr = importlib.import_module("drjit")
    emitter = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(env)})
    n = wi.shape[0]
    if n == 0:
        return np.zeros((*lead_shape, 3), dtype=np.float32)
    if mi.variant().startswith("scalar_"):
        out = np.empty((n, 3), dtype=np.float32)
        si = dr.zeros(mi.SurfaceInteraction3f)
        for i in range(n):
            si.wi = mi.Vector3f(wi[i])
            out[i] = emitter.eval(si)
    else:
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.wi = mi.Vector3f(np.ascontiguousarray(wi.T))
        out = np.array(emitter.eval(si), dtype=np.float32).T  # Color3f -> (3, N)
    return np.ascontiguousarray(out).reshape(*lead_shape, 3)
