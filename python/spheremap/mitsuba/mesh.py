"""Our meshes as Mitsuba shapes: an ``mi.Mesh`` built from the core's arrays (float32
positions and vertex normals, uint32 faces), so every mesh the renderer draws can be
rendered by Mitsuba as ground truth. Mitsuba is imported through
:func:`spheremap.mitsuba.variant.mitsuba` (which picks the variant)."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap.mitsuba.variant import mitsuba

__all__ = ["MeshGateWarning", "mitsuba_mesh", "mitsuba_mesh_from"]


class MeshGateWarning(UserWarning):
    """The mesh gate changed a mesh: normals computed or triangles skipped."""


def mitsuba_mesh(
    positions: npt.ArrayLike,
    normals: npt.ArrayLike,
    faces: npt.ArrayLike,
    bsdf: dict[str, Any] | None = None,
    name: str = "mesh",
) -> Any:
    """An ``mi.Mesh`` with these (N, 3) positions, (N, 3) unit vertex normals and (M, 3)
    faces (counter-clockwise seen from the side the normals face), and ``bsdf`` (a Mitsuba
    dict; default a perfect mirror, ``conductor`` with material ``none``). The arrays are
    used as given: pass them through :func:`spheremap.make_mesh` first to validate them
    (:func:`mitsuba_mesh_from` does)."""
    mi = mitsuba()
    p = np.ascontiguousarray(positions, dtype=np.float32)
    n = np.ascontiguousarray(normals, dtype=np.float32)
    f = np.ascontiguousarray(faces, dtype=np.uint32)
    if p.ndim != 2 or p.shape[1] != 3 or n.shape != p.shape:
        raise ValueError(
            f"positions and normals must both have shape (N, 3), got {p.shape} and {n.shape}"
        )
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
        raise ValueError(f"faces must have shape (M, 3) with M > 0, got {f.shape}")
    if f.size and int(f.max()) >= p.shape[0]:
        raise ValueError(f"faces index vertex {int(f.max())} of only {p.shape[0]}")
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf if bsdf is not None else {"type": "conductor"})
    mesh = mi.Mesh(
        name,
        vertex_count=p.shape[0],
        face_count=f.shape[0],
        props=props,
        has_vertex_normals=True,
        has_vertex_texcoords=False,
    )
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(p.ravel())
    params["vertex_normals"] = mi.Float(n.ravel())
    params["faces"] = mi.UInt32(f.ravel())
    params.update()
    return mesh


def mitsuba_mesh_from(
    mesh: dict[str, Any], bsdf: dict[str, Any] | None = None, name: str = "mesh"
) -> Any:
    """An ``mi.Mesh`` from a mesh dict of :func:`spheremap.load_mesh`,
    :func:`spheremap.generate_mesh` or :func:`spheremap.make_mesh`, warning
    (:class:`MeshGateWarning`) when the gate computed its normals or skipped triangles."""
    notes = []
    if mesh.get("normals_computed"):
        notes.append("vertex normals were missing or invalid and were computed")
    for key, what in (("skipped_degenerate", "degenerate"), ("skipped_non_finite", "non-finite")):
        if mesh.get(key, 0):
            notes.append(f"{mesh[key]} {what} triangles were skipped")
    if notes:
        warnings.warn(f"mesh {name!r}: " + "; ".join(notes), MeshGateWarning, stacklevel=2)
    return mitsuba_mesh(mesh["positions"], mesh["normals"], mesh["faces"], bsdf=bsdf, name=name)
