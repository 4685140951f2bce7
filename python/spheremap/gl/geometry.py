"""What the GL renderer draws for a scene's mirror: its mesh as it is, or the analytic sphere
tessellated finely (GL draws triangles), and the same scene with that mesh in place of the
sphere, so that the core renders exactly the geometry GL rasterises.

The tessellation: ``spheremap.generate_mesh("uv_sphere", rings, segments)`` (poles on +-Y,
vertices on the unit sphere with their exact normals), scaled by the radius and moved to the
centre. Its triangles lie inside the sphere: with ``rings = 256`` and ``segments = 512`` the
largest angle between a flat triangle's interpolated normal and the sphere's own normal at the
same ray is ~1e-4 rad, and the silhouette moves inwards by at most ``r (1 - cos(pi/512))``,
~2e-5 of the radius (``tests/test_gl.py`` measures what that does to a frame).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from spheremap import _core
from spheremap.scene.meshes import object_mesh
from spheremap.scene.model import Scene, SceneObject

__all__ = ["SPHERE_TESSELLATION", "mesh_scene", "mirror_mesh", "sphere_mesh"]

#: ``(rings, segments)`` of the analytic sphere's tessellation (see the module docs).
SPHERE_TESSELLATION = (256, 512)


def sphere_mesh(
    obj: SceneObject, tessellation: tuple[int, int] = SPHERE_TESSELLATION
) -> dict[str, Any]:
    """The world-space UV-sphere mesh of the analytic sphere ``obj`` (positions, normals,
    faces as the core's mesh gate returns them)."""
    if obj.kind != "sphere":
        raise ValueError(f"object {obj.name!r} is a {obj.kind}, not an analytic sphere")
    rings, segments = tessellation
    unit = dict(_core.generate_mesh("uv_sphere", rings=rings, segments=segments))
    n = np.asarray(unit["normals"], dtype=np.float64)
    p = np.asarray(obj.center, dtype=np.float64) + obj.radius * np.asarray(
        unit["positions"], dtype=np.float64
    )
    faces = np.asarray(unit["faces"], dtype=np.uint32)
    return dict(_core.make_mesh(p.astype(np.float32), n.astype(np.float32), faces))


def mirror_mesh(
    scene: Scene, tessellation: tuple[int, int] = SPHERE_TESSELLATION
) -> dict[str, Any]:
    """The world-space mesh of the scene's mirror object (:meth:`Scene.mirror_index`): its
    own mesh, or the tessellated sphere."""
    obj = scene.objects[scene.mirror_index()]
    return sphere_mesh(obj, tessellation) if obj.kind == "sphere" else object_mesh(obj)


def mesh_scene(scene: Scene, tessellation: tuple[int, int] = SPHERE_TESSELLATION) -> Scene:
    """``scene`` with an analytic mirror sphere replaced by its tessellation (an in-memory
    mesh object of the same name and material); a mesh mirror leaves it as it is."""
    i = scene.mirror_index()
    obj = scene.objects[i]
    if obj.kind != "sphere":
        return scene
    mesh = SceneObject.from_mesh(
        sphere_mesh(obj, tessellation), name=obj.name, material=obj.material
    )
    objects = (*scene.objects[:i], mesh, *scene.objects[i + 1 :])
    return replace(scene, objects=objects)
