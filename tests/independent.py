"""Independent answers for the comparison suite (tests/test_suite.py): the sphere-map
approximation rebuilt in numpy, float64, from the formulas of ``docs/sphere-mapping.md`` and
the conventions the core documents (not from its code): the map from a lat-long panorama,
GL's texgen, bilinear lookups, ray casts against the analytic sphere and against triangles,
and the renderer's k x k stratified pixel sampling.

A map or a render that agrees with these agrees with the documented formulas; a map of the
right magnitude but wrong (flipped, rotated, shifted by half a texel) does not."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from spheremap.scene.gl_camera import projection_matrix, view_matrix
from spheremap.scene.meshes import object_mesh
from spheremap.scene.model import Scene


def latlong_uv(d: np.ndarray) -> np.ndarray:
    """Mitsuba's lat-long coordinates: ``u = atan2(x, -z)/2π mod 1``, ``v = θ/π`` with θ from
    +Y (``src/envmap/param/latlong_mitsuba.rs``'s convention); at an exact pole ``u = 0``
    whatever the zeros' signs, as Mitsuba reads it (``tests/test_against_mitsuba.py``)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    u = np.mod(np.arctan2(x, -z) / (2 * np.pi), 1.0)
    u = np.where((x == 0) & (z == 0), 0.0, u)
    v = np.arctan2(np.hypot(x, z), y) / np.pi
    return np.stack([u, v], -1)


def bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray, wrap_x: bool) -> np.ndarray:
    """Bilinear lookup at continuous pixel coordinates (integers at texel centres), x periodic
    or clamped, y clamped."""
    h, w = img.shape[:2]
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    if wrap_x:
        xa, xb = np.mod(x0, w), np.mod(x0 + 1, w)
    else:
        xa, xb = np.clip(x0, 0, w - 1), np.clip(x0 + 1, 0, w - 1)
    ya, yb = np.clip(y0, 0, h - 1), np.clip(y0 + 1, 0, h - 1)
    im = img.astype(np.float64)
    top = (1 - fx) * im[ya, xa] + fx * im[ya, xb]
    bottom = (1 - fx) * im[yb, xa] + fx * im[yb, xb]
    return (1 - fy) * top + fy * bottom


def latlong_lookup(env: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Mitsuba's pixel rule: u texel-centred and periodic, v align-corners."""
    uv = latlong_uv(d)
    h, w = env.shape[:2]
    return bilinear(env, uv[..., 0] * w - 0.5, uv[..., 1] * (h - 1), wrap_x=True)


def cube_gl_dirs(n: int) -> np.ndarray:
    """The (6, n, n, 3) unit directions of a GL cube map's texel centres, faces in GL's order
    +X, -X, +Y, -Y, +Z, -Z, row 0 at the top: the OpenGL specification's major-axis table
    (§8.13, "Cube Map Texture Selection") inverted, ``s, t = 2 (i + ½)/n - 1``."""
    c = 2 * (np.arange(n) + 0.5) / n - 1
    s, t = np.meshgrid(c, c)  # s along a row (columns i), t down the rows j
    one = np.ones_like(s)
    faces = [
        (one, -t, -s),  # +X: s_c = -z, t_c = -y
        (-one, -t, s),  # -X: s_c = z, t_c = -y
        (s, one, t),  # +Y: s_c = x, t_c = z
        (s, -one, -t),  # -Y: s_c = x, t_c = -z
        (s, -t, one),  # +Z: s_c = x, t_c = -y
        (-s, -t, -one),  # -Z: s_c = -x, t_c = -y
    ]
    d = np.stack([np.stack(f, -1) for f in faces])
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def sphere_dir(s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The direction a mirror ball shows at ``(s, t)`` in the unit disk: ``P = (s, t, √(1 - r²))``,
    ``R = 2 (P·ẑ) P - ẑ``."""
    pz = np.sqrt(np.maximum(1.0 - s * s - t * t, 0.0))
    return np.stack([2 * pz * s, 2 * pz * t, 2 * pz * pz - 1], -1)


def sphere_map(env: np.ndarray, n: int, samples: int, view: np.ndarray) -> np.ndarray:
    """The ``n``² sphere map of lat-long ``env`` for the eye→world rotation ``view``: per texel
    the mean of ``env`` at its ``samples``² stratified points inside the disk (row 0 at the top,
    ``v = 1 - (j + ½)/n``); a texel with no point in the disk shows the back direction -Z."""
    k = samples
    off = (np.arange(k) + 0.5) / k
    i = np.arange(n)
    # Sub-texel sample coordinates: x = i + off, y = j + off (texel corners at integers).
    xs = (i[:, None] + off[None, :]).reshape(-1)  # (n k)
    u = xs / n
    v = 1.0 - xs / n
    s = 2 * u - 1
    t = 2 * v - 1
    ss, tt = np.meshgrid(s, t)  # rows: y samples, columns: x samples
    inside = ss * ss + tt * tt <= 1.0
    d = sphere_dir(ss, tt) @ np.asarray(view, np.float64).T
    val = latlong_lookup(env, d) * inside[..., None]
    c = env.shape[2]
    total = val.reshape(n, k, n, k, c).sum(axis=(1, 3))
    count = inside.reshape(n, k, n, k).sum(axis=(1, 3))
    back = latlong_lookup(env, (np.asarray(view, np.float64) @ np.array([0.0, 0.0, -1.0]))[None])
    out = np.where(count[..., None] > 0, total / np.maximum(count, 1)[..., None], back[0])
    return out


def gl_texgen(r: np.ndarray) -> np.ndarray:
    """``GL_SPHERE_MAP`` of unit eye-space ``r``: ``m = 2√(Rx² + Ry² + (Rz + 1)²)``, ``(u, v) =
    R_xy/m + ½`` (the literal formula, float64)."""
    m = 2 * np.sqrt(r[..., 0] ** 2 + r[..., 1] ** 2 + (r[..., 2] + 1) ** 2)
    return np.stack([r[..., 0] / m + 0.5, r[..., 1] / m + 0.5], -1)


def sphere_lookup(smap: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear, texel-centred, clamped: ``x = u N - ½``, ``y = (1 - v) N - ½``."""
    n = smap.shape[0]
    return bilinear(smap, uv[..., 0] * n - 0.5, (1 - uv[..., 1]) * n - 0.5, wrap_x=False)


def reflect(d: np.ndarray, n: np.ndarray) -> np.ndarray:
    return d - 2 * np.sum(d * n, axis=-1, keepdims=True) * n


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rays(scene: Scene, k: int) -> np.ndarray:
    """Unit world rays (H, W, k², 3) at the renderer's stratified offsets ``((a + ½)/k,
    (b + ½)/k)`` in each pixel (row 0 at the top), from the camera's GL matrices."""
    c = scene.camera
    inv = np.linalg.inv(projection_matrix(c) @ view_matrix(c))
    off = (np.arange(k) + 0.5) / k
    fx, fy = np.meshgrid(off, off)
    px = np.arange(c.width)[None, :, None] + fx.reshape(-1)[None, None, :]
    py = np.arange(c.height)[:, None, None] + fy.reshape(-1)[None, None, :]
    px, py = np.broadcast_arrays(px, py)
    x = 2.0 * px / c.width - 1.0
    y = 1.0 - 2.0 * py / c.height
    ends = []
    for z in (-1.0, 1.0):
        ndc = np.stack([x, y, np.full_like(x, z), np.ones_like(x)], axis=-1)
        w = ndc @ inv.T
        ends.append(w[..., :3] / w[..., 3:])
    return _unit(ends[1] - ends[0])


def hit_sphere(
    o: np.ndarray, d: np.ndarray, centre: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(hit, t, outward unit normal) of rays ``o + t d`` against a sphere."""
    oc = o - centre
    b = np.sum(oc * d, axis=-1)
    c = np.dot(oc, oc) - radius * radius
    disc = b * b - c
    hit = disc >= 0
    t = -b - np.sqrt(np.where(hit, disc, 0.0))
    p = o + t[..., None] * d
    return hit & (t > 0), t, _unit(p - centre)


def hit_triangles(
    o: np.ndarray, d: np.ndarray, pos: np.ndarray, faces: np.ndarray, chunk: int = 256
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest hit of rays ``d`` (N, 3) from ``o`` against every triangle (Moller-Trumbore,
    float64): (triangle index or -1, barycentrics b1, b2) per ray."""
    a, b, c = (pos[faces[:, m]].astype(np.float64) for m in range(3))
    e1, e2 = b - a, c - a
    n = len(d)
    prim = np.full(n, -1)
    b1s, b2s = np.zeros(n), np.zeros(n)
    s = o - a  # (T, 3)
    sxe1 = np.cross(s, e1)
    t_all = None
    for lo in range(0, n, chunk):
        dd = d[lo : lo + chunk, None, :]  # (C, 1, 3)
        q = np.cross(dd, e2[None])  # (C, T, 3)
        det = np.sum(e1[None] * q, -1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            u = np.sum(s[None] * q, -1) * inv
            v = np.sum(dd * sxe1[None], -1) * inv
            t_all = np.sum(e2[None] * sxe1[None], -1) * inv
        ok = (np.abs(det) > 1e-300) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t_all > 1e-9)
        t_all = np.where(ok, t_all, np.inf)
        best = np.argmin(t_all, axis=1)
        rows = np.arange(len(best))
        hit = np.isfinite(t_all[rows, best])
        prim[lo : lo + chunk] = np.where(hit, best, -1)
        b1s[lo : lo + chunk] = u[rows, best]
        b2s[lo : lo + chunk] = v[rows, best]
    return prim, b1s, b2s


@functools.cache
def _mesh(scene: Scene) -> dict[str, Any]:
    return dict(object_mesh(scene.objects[scene.mirror_index()]))


def _frame(scene: Scene) -> np.ndarray:
    """The camera's eye→world rotation (columns right, up, backwards) from its view matrix."""
    return np.asarray(view_matrix(scene.camera)[:3, :3], np.float64).T


@functools.cache
def geometry(scene: Scene, k: int) -> dict[str, np.ndarray]:
    """Per ray (H, W, k²): hit, world ray, world shading normal; for meshes also the triangle
    and barycentrics. The environment is unrotated here (the suite's scenes)."""
    d = rays(scene, k)
    o = np.asarray(scene.camera.origin, np.float64)
    obj = scene.objects[scene.mirror_index()]
    out: dict[str, np.ndarray] = {"d": d}
    if obj.kind == "sphere":
        hit, _, n = hit_sphere(o, d, np.asarray(obj.center, np.float64), obj.radius)
        out.update(hit=hit, n=n)
        return out
    mesh = _mesh(scene)
    pos, nrm, faces = (np.asarray(mesh[key]) for key in ("positions", "normals", "faces"))
    prim, b1, b2 = hit_triangles(o, d.reshape(-1, 3), pos, faces)
    hit = prim >= 0
    f = faces[np.maximum(prim, 0)]
    b0 = 1 - b1 - b2
    nn = nrm.astype(np.float64)
    n = _unit(b0[:, None] * nn[f[:, 0]] + b1[:, None] * nn[f[:, 1]] + b2[:, None] * nn[f[:, 2]])
    shape = d.shape[:-1]
    out.update(
        hit=hit.reshape(shape),
        n=n.reshape(*shape, 3),
        prim=prim.reshape(shape),
        bary=np.stack([b0, b1, b2], -1).reshape(*shape, 3),
    )
    return out


def vertex_uv(scene: Scene) -> np.ndarray:
    """Per-vertex ``GL_SPHERE_MAP`` coordinates: eye-space vertex and normal (the camera's
    frame), ``V = e/|e|``, ``R = V - 2(V·N)N``, the literal formula."""
    mesh = _mesh(scene)
    f = _frame(scene)
    e = (np.asarray(mesh["positions"], np.float64) - np.asarray(scene.camera.origin)) @ f
    n = _unit(np.asarray(mesh["normals"], np.float64) @ f)
    return gl_texgen(reflect(_unit(e), n))


def render(
    scene: Scene, method: str, smap: np.ndarray, map_view: np.ndarray, samples: int
) -> tuple[np.ndarray, np.ndarray]:
    """The image (H, W, 3) of the mirror shaded by ``smap`` (made for eye→world ``map_view``)
    with ``method``, k x k rays per pixel box-filtered (``samples = k²``), and the mask of pixels
    whose rays all hit the mirror (the only ones compared: misses show the environment)."""
    k = round(samples**0.5)
    g = geometry(scene, k)
    f = _frame(scene)
    if method == "spheremap-vertex":
        uvv = vertex_uv(scene)
        faces = np.asarray(_mesh(scene)["faces"])
        tri = faces[np.maximum(g["prim"], 0)]  # (H, W, k², 3)
        uv = np.sum(g["bary"][..., None] * uvv[tri], axis=-2)  # perspective-correct
    else:
        r = reflect(g["d"], g["n"])
        # Into the map's eye space: this camera's (pixel), the map's own view (stale), or
        # this camera's for a map made elsewhere (eye-locked: no rotation at all).
        to = map_view if method == "spheremap-stale" else f
        uv = gl_texgen(_unit(r @ to))
    colour = sphere_lookup(smap, uv)
    return colour.mean(axis=-2), g["hit"].all(axis=-1)


def vertex_limit(scene: Scene, env: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What ``spheremap-vertex`` converges to as the map's texels shrink: the environment in
    the direction the *interpolated* (u, v) of each pixel centre shows (``sphere_dir`` of it,
    into world space by the camera's frame), and the mask of pixels that hit."""
    g = geometry(scene, 1)
    uvv = vertex_uv(scene)
    faces = np.asarray(_mesh(scene)["faces"])
    tri = faces[np.maximum(g["prim"][:, :, 0], 0)]
    uv = np.sum(g["bary"][:, :, 0, :, None] * uvv[tri], axis=-2)
    s, t = 2 * uv[..., 0] - 1, 2 * uv[..., 1] - 1
    r = np.hypot(s, t)
    scale = np.where(r > 1, 1 / np.maximum(r, 1e-300), 1.0)  # outside the disk: the rim
    d = sphere_dir(s * scale, t * scale) @ _frame(scene).T
    return latlong_lookup(env, d), g["hit"][:, :, 0]
