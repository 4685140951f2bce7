"""The GL reference render of a scene: the scene's mirror drawn by Mesa's OpenGL (llvmpipe,
headless) with the scene's sphere map, the way an application ships the approximation.

Two methods, named as the core's emulations of them (:mod:`spheremap.scene.render`):

- ``spheremap-vertex``: the compatibility profile's fixed-function ``GL_SPHERE_MAP`` texgen
  (per vertex, from the modelview's eye-space positions and normals), interpolated by the
  rasteriser (perspective-correct), the texture applied by ``GL_REPLACE``;
- ``spheremap-pixel``: a GLSL shader that reflects per fragment and looks the map up
  (:data:`spheremap.gl.shaders.PIXEL_FRAGMENT`);
- ``matcap``: a GLSL shader that looks a matcap up by the eye-space normal
  (:data:`spheremap.gl.shaders.MATCAP_FRAGMENT`), with the scene's matcap (a matcap
  material's image, or the core's for the scene's material: ``approximation.matcap``).

The sphere map is the core's (:func:`spheremap.scene.render.latlong_map`, or one given),
uploaded as a ``GL_RGB32F`` texture with the filter a user would pick
(:data:`TEXTURE_FILTERS`); the frame is read back from a float32 framebuffer, one sample per
pixel at its centre, and its rows put top-down once (:mod:`spheremap.gl.rows`). The camera is
the scene's, as GL matrices (:mod:`spheremap.scene.gl_camera`). Pixels whose ray misses the
mirror show the environment (Mitsuba's lat-long lookup in a shader), as the core's do; the
hit mask is where the mirror was drawn. An analytic sphere is tessellated
(:mod:`spheremap.gl.geometry`); other objects of the scene are not drawn (as in the core).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from spheremap.envmap import EnvMap
from spheremap.gl.client import worker
from spheremap.gl.geometry import SPHERE_TESSELLATION, mirror_mesh
from spheremap.gl.rows import gl_rows
from spheremap.scene.gl_camera import projection_matrix, view_matrix
from spheremap.scene.model import Scene
from spheremap.scene.prefilter import build_matcap
from spheremap.scene.render import MapBuild, map_view, scene_map

__all__ = ["GL_METHODS", "TEXTURE_FILTERS", "GLRender", "render_gl"]

#: The GL renderer's methods: fixed-function texgen, the per-pixel GLSL shader, and the
#: matcap shader (the texture is the lit sphere, indexed by the eye-space normal).
GL_METHODS = {"spheremap-vertex": "vertex", "spheremap-pixel": "pixel", "matcap": "matcap"}
#: Texture filters: ``linear`` = GL_LINEAR (bilinear on level 0, what the core emulates);
#: ``mipmap`` = GL_LINEAR_MIPMAP_LINEAR over ``glGenerateMipmap``'s chain; ``anisotropic`` =
#: that and the driver's largest ``GL_TEXTURE_MAX_ANISOTROPY`` (16 on llvmpipe);
#: ``nearest`` = GL_NEAREST.
TEXTURE_FILTERS = ("linear", "mipmap", "anisotropic", "nearest")


@dataclass(frozen=True, eq=False)
class GLRender:
    """A GL render of a scene: ``color`` float32 (H, W, 3) and ``mask`` bool (H, W) (the
    mirror covers the pixel centre), row 0 at the top; the method, texture filter, the GL
    that drew it (``GL_RENDERER``), the wall time of the GL work (upload, draw, read back) and
    the map and triangle count used."""

    color: npt.NDArray[np.float32]
    mask: npt.NDArray[np.bool_]
    method: str
    texture_filter: str
    renderer: str
    time_s: float
    map: MapBuild
    triangles: int


def render_gl(
    scene: Scene,
    method: str | None = None,
    *,
    texture_filter: str = "linear",
    smap: MapBuild | None = None,
    tessellation: tuple[int, int] = SPHERE_TESSELLATION,
    background: bool = True,
) -> GLRender:
    """Renders the scene's mirror with GL by ``method`` (default the scene's
    ``approximation.method``; one of :data:`GL_METHODS`) and ``texture_filter``, with
    ``smap`` or the panorama route's map of ``approximation.size`` (made for the scene's
    camera). ``background=False`` leaves the misses black. Raises
    :class:`~spheremap.gl.client.GLUnavailable` without a usable GL."""
    method = method or scene.approximation.method
    if method not in GL_METHODS:
        raise ValueError(
            f"the GL renderer draws {', '.join(GL_METHODS)}; {method!r} is the core's alone"
        )
    if texture_filter not in TEXTURE_FILTERS:
        raise ValueError(
            f"texture_filter must be one of {', '.join(TEXTURE_FILTERS)}, got {texture_filter!r}"
        )
    if method != "matcap" and not scene.material.is_mirror:
        raise ValueError(
            f"GL draws a {scene.material.kind} object by the matcap method only (method "
            "'matcap', --method matcap; the split sum's albedo factor is the core's: render it "
            "with --renderer core)"
        )
    c = scene.camera
    if smap is None and method == "matcap":
        # The scene's matcap: its material's image, or the core's for the view.
        img, t = build_matcap(scene, view=map_view(scene, "matcap"))
        smap = MapBuild(EnvMap("sphere_gl", img), "matcap", t, 0)
    smap = scene_map(scene, "spheremap-pixel", smap)
    mesh = mirror_mesh(scene, tessellation)
    env = scene.environment.image() if background else None
    t0 = time.perf_counter()
    w = worker()
    rgba = w.call(
        "render",
        width=c.width,
        height=c.height,
        view=view_matrix(c),
        projection=projection_matrix(c),
        positions=np.ascontiguousarray(mesh["positions"], dtype=np.float32),
        normals=np.ascontiguousarray(mesh["normals"], dtype=np.float32),
        faces=np.ascontiguousarray(mesh["faces"], dtype=np.uint32),
        sphere_map=gl_rows(smap.map.image),
        method=GL_METHODS[method],
        texture_filter=texture_filter,
        environment=env,
        env_rotation=scene.environment.rotation_matrix(),
    )
    elapsed = time.perf_counter() - t0
    image = gl_rows(rgba)
    info = w.call("info")
    return GLRender(
        color=np.ascontiguousarray(image[..., :3]),
        mask=image[..., 3] > 0.0,
        method=method,
        texture_filter=texture_filter,
        renderer=str(info["renderer"]),
        time_s=elapsed,
        map=smap,
        triangles=len(mesh["faces"]),
    )
