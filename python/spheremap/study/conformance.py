"""Conformance of the core's emulation with real OpenGL: the core's ``spheremap-vertex``
against Mesa's fixed-function ``GL_SPHERE_MAP`` texgen, and its ``spheremap-pixel`` against
the GLSL shader (:mod:`spheremap.gl`), frame against frame.

Both renderers get the same geometry (:func:`spheremap.gl.geometry.mesh_scene`: the analytic
sphere tessellated, meshes as they are), the same sphere map, the same camera (one ray per
pixel centre) and the mirror alone, so what is left is what differs between a float32 GPU
pipeline and the core's float64 emulation:

- **texgen and shader arithmetic**: GL computes ``(s, t)`` in float32; its error grows as
  ``1/theta`` towards the back direction (theta: the angle between R and -Z; measured
  ``|ds| <= eps (4 + 2/theta)``, ``eps = 2^-24``, ``tests/test_gl.py``);
- **texture-filter precision**: for ``GL_RGB32F`` textures llvmpipe filters in float32 (not
  with the 8-bit fixed-point weights it uses for 8-bit textures: the median difference is
  ~1e-6 relative, 8-bit weights would give ~4e-3);
- **rasterisation**: GL covers a pixel whose centre is inside a triangle by its own edge
  rules and interpolates in float32 (perspective-correct); at shared edges only which
  triangle wins differs (no visible difference, the attributes are continuous), and depth ties
  of nearly coincident surfaces (the bowl's split rim) may resolve differently;
- **mip selection**: with ``GL_LINEAR_MIPMAP_LINEAR`` (what a user picks against aliasing)
  GL blurs by its screen-space derivatives, and at the map's rim, where neighbouring texels
  show opposite directions, the derivatives are huge and the back direction is smeared over
  the band: not an emulation error but a source of its own, measured as the decomposition's
  step S8 (:mod:`spheremap.study.decomposition`).

The per-pixel figure is the relative difference ``max_c |gl - core| / (max_c |core| + 0.01)``
(the 0.01 keeps dark pixels from dominating, as :func:`spheremap.metrics.relmse` does) on the
pixels both renderers cover. :data:`BOUNDS` states what the GL_LINEAR frames must meet and why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap import _core, metrics
from spheremap.gl.geometry import SPHERE_TESSELLATION, mesh_scene
from spheremap.gl.render import GLRender, render_gl
from spheremap.scene.gl_camera import pixel_rays, projection_matrix, view_matrix
from spheremap.scene.library import load_library_scene, mirror_scene_names
from spheremap.scene.meshes import object_mesh
from spheremap.scene.model import Camera, Environment, Scene, SceneObject
from spheremap.scene.render import RustRender, render_scene

__all__ = [
    "BOUNDS",
    "METHODS",
    "OUTLIER_REL",
    "RIM_ANGLE",
    "Conformance",
    "conformance_table",
    "grazing_icosphere",
    "measure",
    "mirror_only",
    "relative_difference",
    "vertex_angles",
]

METHODS = ("spheremap-vertex", "spheremap-pixel")
#: A pixel differing by more than this (relative, see the module docs) is an outlier: 1e-3 is
#: ~10x the largest difference float32 coordinates make away from the rim (an (s, t) error of
#: ~6 eps is 1e-4 texels of a 256² map; times a contrast of ~2 between neighbouring texels of
#: an HDRI, 2e-4), and 1/4 of what a one-unit error in an 8-bit filter weight would give.
OUTLIER_REL = 1e-3
#: What a GL_LINEAR frame must meet against the core, on every library scene:
#: ``mask_mismatch``: 0 pixels whose centre one renderer covers and the other does not (the
#: same triangles rasterised at pixel centres: GL's edge rules decide only between adjacent
#: triangles); ``p99_rel`` <= 2e-4, the float32 level derived at :data:`OUTLIER_REL`
#: (measured at most 1.1e-4, the torus); ``outlier_fraction`` <= 0.3% of the pixels, which
#: holds those within ~1e-3 rad of the back direction, where float32 texgen loses its digits
#: (1/theta), and depth ties (measured at most 0.15%, the torus, whose inner side reflects
#: towards -Z). A half-texel shift or a flipped map gives p99 ~0.1: far outside.
BOUNDS: dict[str, float] = {"mask_mismatch": 0, "p99_rel": 2e-4, "outlier_fraction": 3e-3}
#: Vertices whose reflection (the core's float64 texgen) lies within this angle of -Z are at
#: the rim: float32 texgen there is off by ~2 eps / theta >= 1e-4 in (s, t), and below ~1e-7
#: rad it may land on the opposite side of the rim (the issue's 80x triangles).
RIM_ANGLE = 1e-3


def relative_difference(
    test: npt.NDArray[np.float32], reference: npt.NDArray[np.float32]
) -> npt.NDArray[np.float64]:
    """``max_c |test - reference| / (max_c |reference| + 0.01)`` per pixel (H, W)."""
    t = np.asarray(test, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)
    return np.asarray(np.abs(t - r).max(axis=-1) / (np.abs(r).max(axis=-1) + 1e-2))


def mirror_only(scene: Scene) -> Scene:
    """``scene`` reduced to what both renderers draw alike: the mirror alone, its sphere map
    from the panorama, one ray per pixel centre."""
    i = scene.mirror_index()
    return replace(
        scene,
        objects=(scene.objects[i],),
        approximation=replace(scene.approximation, build="latlong"),
        camera=replace(scene.camera, samples=1),
    )


def vertex_angles(scene: Scene) -> tuple[dict[str, Any], npt.NDArray[np.float64]]:
    """The mirror's mesh (of a :func:`mesh_scene`) and, per vertex, the angle (rad) between its
    reflected direction and -Z in eye space: the core's texgen inputs in float64, the angle by
    atan2 (accurate near 0, where acos is not)."""
    mesh = object_mesh(scene.objects[scene.mirror_index()])
    v = view_matrix(scene.camera)
    p = np.asarray(mesh["positions"], np.float64) @ v[:3, :3].T + v[:3, 3]
    n = np.asarray(mesh["normals"], np.float64) @ v[:3, :3].T
    e = p / np.linalg.norm(p, axis=1, keepdims=True)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    r = e - 2.0 * np.sum(e * n, axis=1, keepdims=True) * n
    return mesh, np.arctan2(np.hypot(r[:, 0], r[:, 1]), -r[:, 2])


def _rim_pixels(scene: Scene, mesh: dict[str, Any], angles: npt.NDArray[np.float64]) -> Any:
    """Pixels whose centre ray hits a triangle with a vertex within :data:`RIM_ANGLE` of
    -Z."""
    c = scene.camera
    dirs = pixel_rays(view_matrix(c), projection_matrix(c), c.width, c.height).reshape(-1, 3)
    origins = np.broadcast_to(np.asarray(c.origin, np.float64), dirs.shape)
    hits = _core.intersect_mesh(
        mesh["positions"], mesh["normals"], mesh["faces"], np.ascontiguousarray(origins), dirs
    )
    prim = np.asarray(hits["prim"]).reshape(c.height, c.width)
    rim_tri = (angles[np.asarray(mesh["faces"])] < RIM_ANGLE).any(axis=1)
    out = np.zeros(prim.shape, dtype=bool)
    hit = prim >= 0
    out[hit] = rim_tri[prim[hit]]
    return out


@dataclass(frozen=True, eq=False)
class Conformance:
    """GL against the core on one scene, method and texture filter (see the module docs)."""

    scene: str
    method: str
    texture_filter: str
    pixels: int
    mask_mismatch: int
    p50_rel: float
    p99_rel: float
    max_rel: float
    outlier_fraction: float
    object_relmse: float
    #: Vertex method: pixels of triangles with a vertex within RIM_ANGLE of -Z, the largest
    #: difference there and the smallest vertex angle (rad); zeros for the pixel method.
    rim_pixels: int
    rim_max_rel: float
    min_vertex_angle: float
    renderer: str
    gl: GLRender
    core: RustRender

    def failures(self, bounds: dict[str, float] | None = None) -> list[str]:
        """The bounds of :data:`BOUNDS` (or ``bounds``) this comparison breaks, each with its
        figure ([] when all hold)."""
        out = []
        for key, bound in (bounds or BOUNDS).items():
            value = float(getattr(self, key))
            if not value <= bound:
                out.append(
                    f"{self.scene} {self.method} {self.texture_filter}: {key} = "
                    f"{value:.3g} > {bound:.3g}"
                )
        return out

    def row(self) -> dict[str, Any]:
        keys = (
            "scene",
            "method",
            "texture_filter",
            "pixels",
            "mask_mismatch",
            "p50_rel",
            "p99_rel",
            "max_rel",
            "outlier_fraction",
            "object_relmse",
            "rim_pixels",
            "rim_max_rel",
            "min_vertex_angle",
            "renderer",
        )
        return {k: getattr(self, k) for k in keys}


def measure(
    scene: Scene,
    method: str,
    texture_filter: str = "linear",
    *,
    tessellation: tuple[int, int] = SPHERE_TESSELLATION,
    name: str | None = None,
    smap: Any = None,
) -> Conformance:
    """GL's render of ``scene`` (:func:`mirror_only`) against the core's on the same mesh and
    map (``smap``: a :class:`~spheremap.scene.render.MapBuild` for GL, default the panorama
    route's; the core reads the map GL was given)."""
    s = mesh_scene(mirror_only(scene), tessellation)
    g = render_gl(s, method, texture_filter=texture_filter, smap=smap)
    ref_map = smap if smap is not None else g.map
    c = render_scene(s, method, smap=ref_map)
    both = g.mask & c.mask
    rel = relative_difference(g.color, c.color)[both]
    rim_pixels, rim_max, min_angle = 0, 0.0, math.pi
    if method == "spheremap-vertex":
        mesh, angles = vertex_angles(s)
        rim = _rim_pixels(s, mesh, angles) & both
        rim_pixels = int(rim.sum())
        rim_max = float(relative_difference(g.color, c.color)[rim].max()) if rim_pixels else 0.0
        min_angle = float(angles.min())
    return Conformance(
        scene=name or scene.name,
        method=method,
        texture_filter=texture_filter,
        pixels=int(both.sum()),
        mask_mismatch=int((g.mask != c.mask).sum()),
        p50_rel=float(np.median(rel)),
        p99_rel=float(np.quantile(rel, 0.99)),
        max_rel=float(rel.max()),
        outlier_fraction=float((rel > OUTLIER_REL).mean()),
        object_relmse=float(metrics.compare(g.color, c.color, both)["object_relmse"]),
        rim_pixels=rim_pixels,
        rim_max_rel=rim_max,
        min_vertex_angle=min_angle,
        renderer=g.renderer,
        gl=g,
        core=c,
    )


def grazing_icosphere(environment: str = "courtyard", size: int = 256) -> Scene:
    """The issue's case: an 80-face mirror icosphere (``icosphere``, 1 subdivision) at
    ``size``² in the default camera (from (0, 0, 4)), rotated about x so that a vertex of a
    triangle on the silhouette reflects (nearly) to -Z. For the camera at distance ``d`` on
    the axis, the unit-sphere points whose normal reflects the eye ray to -Z have
    ``z = 1/(2d)`` (``n`` parallel to ``v + z``, ``|p - o| = d``): just behind the smooth
    sphere's horizon (``z = 1/d``), so only a low-poly mesh's silhouette triangles reach one.
    The vertex with the largest ``hypot(y, z)`` off the yz plane is rotated there."""
    mesh = dict(_core.generate_mesh("icosphere", subdivisions=1))
    p = np.asarray(mesh["positions"], np.float64)
    d = float(np.linalg.norm(Camera().origin))
    # Off the yz plane (|x| > 0.1), so that float32 rounding leaves the reflection a few
    # 1e-8 rad from -Z (in the plane it lands on -Z exactly, where GL's texgen is 0/0).
    k = int(np.argmax(np.where(np.abs(p[:, 0]) > 0.1, np.hypot(p[:, 1], p[:, 2]), 0.0)))
    a = math.hypot(p[k, 1], p[k, 2])
    # Rx(beta) takes z to y sin(beta) + z cos(beta) = a sin(beta + delta).
    beta = math.asin(1.0 / (2.0 * d * a)) - math.atan2(p[k, 2], p[k, 1])
    obj = SceneObject(
        "generated",
        "grazing icosphere",
        generator="icosphere",
        params={"subdivisions": 1},
        rotate=(math.degrees(beta), 0.0, 0.0),
    )
    base = Scene.mirror_sphere(Environment(file=environment), width=size, height=size)
    return replace(base, name=f"grazing-icosphere-{size}", objects=(obj,))


def conformance_table(
    names: list[str] | None = None, filters: tuple[str, ...] = ("linear",)
) -> list[Conformance]:
    """:func:`measure` for each library scene (default every mirror scene: GL draws the
    mirror's sphere map), both methods, each filter."""
    out = []
    for name in names or mirror_scene_names():
        scene = load_library_scene(name)
        for method in METHODS:
            for f in filters:
                out.append(measure(scene, method, f, name=name))
    return out
