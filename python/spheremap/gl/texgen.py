"""Sphere-map texture coordinates computed by GL itself, for the stability suite (issue 16):
Mesa's fixed-function ``GL_SPHERE_MAP`` texgen, and any GLSL formula for ``(s, t)``.

Inputs are eye-space positions and normals (float32 (N, 3)): not pre-normalised view vectors,
as GL normalises the position itself. Both return GL's own float32 ``(s, t)`` (N, 2).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from spheremap.gl.client import worker

__all__ = ["STAGES", "fixed_function_texgen", "glsl_texgen"]

#: Where :func:`glsl_texgen` evaluates a formula.
STAGES = ("vertex", "fragment")


def _inputs(
    positions: npt.ArrayLike, normals: npt.ArrayLike
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    p = np.ascontiguousarray(positions, dtype=np.float32)
    n = np.ascontiguousarray(normals, dtype=np.float32)
    for name, a in (("positions", p), ("normals", n)):
        if a.ndim != 2 or a.shape[1] != 3:
            raise ValueError(f"{name} must be (N, 3), got shape {a.shape}")
        bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
        if len(bad):
            raise ValueError(f"{name}[{bad[0]}] is not finite: {a[bad[0]].tolist()}")
    if p.shape != n.shape:
        raise ValueError(f"positions {p.shape} and normals {n.shape} differ in shape")
    if len(p) == 0:
        raise ValueError("no vertices given")
    zero = np.flatnonzero(~(np.abs(n).max(axis=1) > 0))
    if len(zero):
        raise ValueError(f"normals[{zero[0]}] is zero")
    return p, n


def fixed_function_texgen(
    positions: npt.ArrayLike, normals: npt.ArrayLike
) -> npt.NDArray[np.float32]:
    """GL's fixed-function ``GL_SPHERE_MAP`` ``(s, t)`` of eye-space ``positions`` and
    ``normals``, as the compatibility profile's vertex stage computes them: the modelview and
    texture matrices the identity, ``GL_NORMALIZE`` on (normals need not be unit), read back
    per vertex through GL's feedback mode (the vertices after fixed-function processing).
    On Mesa this is the vertex program Mesa builds from the fixed-function state."""
    p, n = _inputs(positions, normals)
    return np.asarray(worker().call("texgen", positions=p, normals=n), dtype=np.float32)


def glsl_texgen(
    positions: npt.ArrayLike, normals: npt.ArrayLike, body: str, *, stage: str = "vertex"
) -> npt.NDArray[np.float32]:
    """A GLSL formula's ``(s, t)`` per input, run by GL: ``body`` is the body of ``vec2
    texgen(vec3 p, vec3 n)`` (eye-space position and normal, as given: normalise them in the
    formula as a shader would), statements that ``return`` a ``vec2`` or a single
    expression, e.g. the literal ``GL_SPHERE_MAP``::

        vec3 r = reflect(normalize(p), normalize(n));
        float m = 2.0 * sqrt(r.x * r.x + r.y * r.y + (r.z + 1.0) * (r.z + 1.0));
        return r.xy / m + 0.5;

    ``stage="vertex"`` evaluates it in a vertex shader (captured by transform feedback),
    ``"fragment"`` in a fragment shader (one point per input, flat inputs). A formula that
    does not compile is a ValueError with GL's log."""
    if stage not in STAGES:
        raise ValueError(f"stage must be one of {', '.join(STAGES)}, got {stage!r}")
    if not isinstance(body, str) or not body.strip():
        raise ValueError("body must be GLSL text (an expression or statements returning a vec2)")
    p, n = _inputs(positions, normals)
    out = worker().call("glsl_texgen", positions=p, normals=n, body=body, stage=stage)
    return np.asarray(out, dtype=np.float32)
