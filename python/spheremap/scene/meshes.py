"""The world-space meshes of a scene's objects, shared by both renderers: generated shapes
(``spheremap.generate_mesh`` in object space, moved by the object's ``to_world``), mesh files
(``spheremap.load_mesh``, moved likewise) and in-memory meshes (already in world space)."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap import _core
from spheremap.scene.model import SceneObject

__all__ = ["generated_mesh", "object_mesh", "transform_mesh"]


def transform_mesh(mesh: dict[str, Any], to_world: npt.ArrayLike) -> dict[str, Any]:
    """``mesh`` with positions moved by the 4x4 ``to_world`` and normals by the inverse
    transpose of its 3x3 part, renormalised (other entries kept)."""
    out = dict(mesh)
    m = np.asarray(to_world, dtype=np.float64)
    p = np.asarray(mesh["positions"], dtype=np.float64)
    out["positions"] = p @ m[:3, :3].T + m[:3, 3]
    if mesh.get("normals") is not None:
        n = np.asarray(mesh["normals"], dtype=np.float64) @ np.linalg.inv(m[:3, :3])
        out["normals"] = n / np.linalg.norm(n, axis=-1, keepdims=True)
    return out


def generated_mesh(obj: SceneObject) -> dict[str, Any]:
    """The world-space mesh of a generated object, ``dict(positions, normals, faces, ...)``:
    ``spheremap.generate_mesh(obj.generator, **obj.params)`` (object space) moved by
    :meth:`SceneObject.to_world` (normals by its inverse transpose)."""
    mesh = dict(_core.generate_mesh(str(obj.generator), **obj.params))
    return transform_mesh(mesh, obj.to_world())


def object_mesh(obj: SceneObject) -> dict[str, Any]:
    """The world-space mesh of a mesh or generated object: ``dict(positions, normals, faces,
    ...)`` with the gate's report keys (``normals_computed``, ``skipped_*``)."""
    if obj.kind == "generated":
        return generated_mesh(obj)
    if obj.kind == "mesh":
        if obj.arrays is not None:
            return dict(obj.arrays)
        return transform_mesh(dict(_core.load_mesh(str(obj.path))), obj.to_world())
    raise ValueError(f"object {obj.name!r} is an analytic {obj.kind}, not a mesh")
