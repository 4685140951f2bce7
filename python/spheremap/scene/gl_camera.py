"""The scene's camera in OpenGL's terms: view and projection matrices, and back.

# Convention (written once here; pinned by ``tests/test_gl_camera.py``)

- A matrix is a 4x4 float64 numpy array in mathematical (row-major) order: a point ``p``
  (a column vector with ``w = 1``) maps to ``M @ p``. GL's ``glLoadMatrixf`` and
  ``glUniformMatrix4fv(..., transpose=GL_FALSE, ...)`` read column-major memory: hand them
  ``M.T`` (or pass ``transpose=GL_TRUE``). Scene files and ``camera.json`` write the rows.
- **view** ``V`` (world -> eye) is the inverse of the camera frame of Mitsuba's ``look_at``
  (``src/render/camera.rs``): its rotation rows are ``right``, ``up'`` and ``-forward`` (eye space
  looks down -Z with +Y up, ``src/envmap/param/sphere_gl.rs``), its translation ``-R @ origin``.
- **projection** ``P`` is ``gluPerspective``'s symmetric frustum: ``P[0,0] = 1/tan(fov_x/2)``,
  ``P[1,1] = 1/tan(fov_y/2)``, ``P[2,2] = -(f+n)/(f-n)``, ``P[2,3] = -2fn/(f-n)``,
  ``P[3,2] = -1``, with the camera's ``near``/``far`` (Mitsuba's clip planes too) and
  ``tan(fov_y/2) = tan(fov_x/2) * H/W`` (:func:`spheremap.scene.model.horizontal_fov`).
- **pixels**: the project's row 0 is the top (``src/image/mod.rs``), GL's window row 0 the bottom.
  The centre of pixel (row ``j``, column ``i``) of a W x H film is GL's window point
  ``(i + 1/2, H - j - 1/2)``, i.e. NDC ``x = 2(i + 1/2)/W - 1``, ``y = 1 - 2(j + 1/2)/H``:
  Mitsuba's ``(2 sx - 1)`` and ``(1 - 2 sy)`` with ``sx = (i + 1/2)/W``, ``sy = (j + 1/2)/H``,
  so the same pixel has the same ray (:func:`pixel_rays`; tested against Mitsuba to 1e-6).
  An image read back with ``glReadPixels`` is bottom-up: flip its rows once
  (:mod:`spheremap.gl.rows` does, for the project's GL renderer).

:func:`camera_from_gl` goes the other way, for a camera given as a user's GL matrices: it
accepts a rigid view and a symmetric perspective projection whose aspect is the film's, and
says precisely what is wrong with anything else.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap.scene.model import Camera

__all__ = [
    "RIGID_TOLERANCE",
    "camera_from_gl",
    "camera_json",
    "pixel_rays",
    "projection_matrix",
    "view_matrix",
]

#: How far a view matrix's 3x3 part may be from a rotation (``max |R Rᵀ - I|``) and its last
#: row from ``(0, 0, 0, 1)``, and how far a projection's aspect may be from the film's
#: (relative): 1e-6 accepts a matrix computed in float32 or printed with 7 significant
#: digits (errors ~1e-7), and refuses a real scale or shear (a 1.00001 scale is 2e-5).
RIGID_TOLERANCE = 1e-6

F64 = npt.NDArray[np.float64]


def _frame(camera: Camera) -> tuple[F64, F64, F64, F64]:
    """Mitsuba's ``look_at`` frame (``src/render/camera.rs``): origin, forward, right, up'."""
    o = np.asarray(camera.origin, dtype=np.float64)
    f = np.asarray(camera.target, dtype=np.float64) - o
    f = f / np.linalg.norm(f)
    r = np.cross(f, np.asarray(camera.up, dtype=np.float64))
    r = r / np.linalg.norm(r)
    return o, f, r, np.cross(r, f)


def view_matrix(camera: Camera) -> F64:
    """GL's view matrix (world -> eye) of ``camera`` (see the module docs)."""
    o, f, r, u = _frame(camera)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = r, u, -f
    m[:3, 3] = -m[:3, :3] @ o
    return m


def projection_matrix(camera: Camera) -> F64:
    """GL's projection matrix of ``camera`` (``gluPerspective`` with ``fov_y``, the film's
    aspect and the camera's ``near``/``far``; see the module docs)."""
    n, f = float(camera.near), float(camera.far)
    tx = math.tan(math.radians(camera.fov_x) / 2.0)
    ty = tx * camera.height / camera.width
    p = np.zeros((4, 4))
    p[0, 0], p[1, 1] = 1.0 / tx, 1.0 / ty
    p[2, 2], p[2, 3] = -(f + n) / (f - n), -2.0 * f * n / (f - n)
    p[3, 2] = -1.0
    return p


def pixel_rays(view: npt.ArrayLike, projection: npt.ArrayLike, width: int, height: int) -> F64:
    """The unit world-space ray directions (H, W, 3) through the pixel centres of a GL
    renderer with these matrices, row 0 at the top (GL's window row ``H - 1 - j``): the
    near-plane and far-plane points of each pixel unprojected by ``(P V)^-1``."""
    inv = np.linalg.inv(np.asarray(projection, np.float64) @ np.asarray(view, np.float64))
    x = 2.0 * (np.arange(width) + 0.5) / width - 1.0
    y = 1.0 - 2.0 * (np.arange(height) + 0.5) / height
    xx, yy = np.meshgrid(x, y)
    ends = []
    for z in (-1.0, 1.0):
        ndc = np.stack([xx, yy, np.full_like(xx, z), np.ones_like(xx)], axis=-1)
        w = ndc @ inv.T
        ends.append(w[..., :3] / w[..., 3:])
    d = ends[1] - ends[0]
    return np.asarray(d / np.linalg.norm(d, axis=-1, keepdims=True))


def _matrix(name: str, m: Any) -> F64:
    try:
        a = np.asarray(m, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 4x4 matrix of numbers, got {m!r}") from None
    if a.shape != (4, 4):
        raise ValueError(f"{name} must be a 4x4 matrix (4 rows of 4 numbers), got shape {a.shape}")
    bad = np.argwhere(~np.isfinite(a))
    if len(bad):
        r, c = (int(v) for v in bad[0])
        raise ValueError(f"{name} holds a non-finite value ({a[r, c]}) at row {r}, column {c}")
    return a


def camera_from_gl(
    view: npt.ArrayLike, projection: npt.ArrayLike, width: int, height: int
) -> dict[str, Any]:
    """The :class:`~spheremap.scene.model.Camera` fields (``origin``, ``target``, ``up``,
    ``fov`` along ``fov_axis = "y"``, ``near``, ``far``) of GL matrices for a ``width`` x
    ``height`` film. ValueError, saying what is wrong, for a matrix that is not 4x4 or not
    finite, a view that is not a rigid motion (a scale, shear, reflection or projective last
    row), a projection that is not a symmetric perspective one (orthographic, off-centre,
    skewed), whose aspect is not the film's, or whose clip planes are not ``0 < near < far``.
    ``target`` is ``origin + forward`` (any point ahead gives the same camera)."""
    v = _matrix("view", view)
    p = _matrix("projection", projection)
    if np.abs(v[3] - [0.0, 0.0, 0.0, 1.0]).max() > RIGID_TOLERANCE:
        raise ValueError(f"view: the last row must be (0, 0, 0, 1), got {v[3].tolist()}")
    rot = v[:3, :3]
    dev = float(np.abs(rot @ rot.T - np.eye(3)).max())
    if dev > RIGID_TOLERANCE:
        raise ValueError(
            "view is not a rigid motion: its 3x3 part is not a rotation (max |R Rᵀ - I| = "
            f"{dev:.3g}: a scale or shear); the camera is a rotation and a translation"
        )
    if np.linalg.det(rot) < 0.0:
        raise ValueError("view is not a rigid motion: its 3x3 part mirrors (determinant < 0)")
    if np.abs(p[3] - [0.0, 0.0, 0.0, 1.0]).max() <= RIGID_TOLERANCE:
        raise ValueError(
            "projection is orthographic (last row (0, 0, 0, 1)); the harness's cameras are "
            "perspective (last row (0, 0, -1, 0))"
        )
    if np.abs(p[3] - [0.0, 0.0, -1.0, 0.0]).max() > RIGID_TOLERANCE:
        raise ValueError(
            f"projection is not a perspective projection: its last row is {p[3].tolist()}, "
            "not (0, 0, -1, 0)"
        )
    off = {(0, 1), (0, 2), (0, 3), (1, 0), (1, 2), (1, 3), (2, 0), (2, 1)}
    skew = max(abs(p[r, c]) for r, c in off)
    if skew > RIGID_TOLERANCE * max(abs(p[0, 0]), abs(p[1, 1])):
        raise ValueError(
            "projection is off-centre or skewed (entries outside the diagonal, P[2,3] and "
            "P[3,2] must be 0; glFrustum with left != -right or bottom != -top gives this): "
            "only symmetric perspective projections (gluPerspective) are supported"
        )
    if not (p[0, 0] > 0.0 and p[1, 1] > 0.0):
        raise ValueError(
            f"projection: P[0,0] and P[1,1] must be positive, got {p[0, 0]} and {p[1, 1]}"
        )
    aspect, film = p[1, 1] / p[0, 0], width / height
    if abs(aspect / film - 1.0) > RIGID_TOLERANCE:
        raise ValueError(
            f"projection's aspect (P[1,1]/P[0,0] = {aspect:.6g}) is not the film's width/height "
            f"({width}/{height} = {film:.6g})"
        )
    near, far = p[2, 3] / (p[2, 2] - 1.0), p[2, 3] / (p[2, 2] + 1.0)
    if not (0.0 < near < far) or not math.isfinite(far):
        raise ValueError(
            f"projection: its clip planes (near {near:.6g}, far {far:.6g}) are not 0 < near < far"
        )
    # Normalise the rotation's rows (it is a rotation to RIGID_TOLERANCE) before reading the
    # frame, so the camera is exactly orthonormal.
    u_, _, vt = np.linalg.svd(rot)
    rot = u_ @ vt
    up, back = rot[1], rot[2]
    origin = -rot.T @ v[:3, 3]
    fov_y = math.degrees(2.0 * math.atan(1.0 / p[1, 1]))
    t3 = lambda a: (float(a[0]), float(a[1]), float(a[2]))  # noqa: E731
    return {
        "origin": t3(origin),
        "target": t3(origin - back),
        "up": t3(up),
        "fov": fov_y,
        "fov_axis": "y",
        "near": float(near),
        "far": float(far),
    }


def camera_json(camera: Camera) -> dict[str, Any]:
    """``camera`` for another renderer (``camera.json`` of ``spheremap reference``): the
    ``look_at`` triple, both fields of view, the clip planes, the GL matrices (rows, see the
    module docs), the film size and its row order."""
    return {
        "origin": list(camera.origin),
        "target": list(camera.target),
        "up": list(camera.up),
        "fov_x_degrees": camera.fov_x,
        "fov_y_degrees": camera.fov_y,
        "near": camera.near,
        "far": camera.far,
        "width": camera.width,
        "height": camera.height,
        "row_order": "top-down: row 0 of every image is the top (glReadPixels returns "
        "bottom-up rows: flip them, or pass --flip-rows to spheremap compare)",
        "matrix_layout": "rows (mathematical order, p' = M p); glUniformMatrix4fv with "
        "transpose=GL_FALSE wants the transpose",
        "view": view_matrix(camera).tolist(),
        "projection": projection_matrix(camera).tolist(),
        "pixel_centre": "pixel (row j, column i) is GL window point (i + 0.5, height - j - 0.5)",
    }
