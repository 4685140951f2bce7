"""Environment maps in any parametrization, and the seed's three routes to a sphere map.

A thin layer over the core's ``_core.EnvMap`` (lookups, filtering, resampling run in Rust)
that adds what Python is the right home for: loading files with the documented clean-up
policy (:mod:`spheremap.panoramas`: NaN/Inf is an error, negatives are clamped and
counted), saving them atomically, and calling Python radiance functions.

Parametrizations (``spheremap.kinds()``), each documented in ``src/envmap/param/``:
``sphere_gl`` (eye space), ``latlong_mitsuba``, ``cube_gl`` (6 faces, GL order),
``octahedral``, ``octahedral_equal_area`` (Clarberg 2008), ``dual_paraboloid`` (2 faces).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from spheremap import _core, panoramas
from spheremap.imageio import read_image

FACE_NAMES = {
    "cube_gl": ("+X", "-X", "+Y", "-Y", "+Z", "-Z"),
    "dual_paraboloid": ("front", "back"),
}


class EnvMap:
    """Face image(s) of one size read through a named parametrization.

    ``EnvMap(kind, faces)`` takes one (H, W, C) array, an (F, H, W, C) array or a list of
    (H, W, C) arrays; the core checks them against the kind (count, size, channels). A
    ``latlong_mitsuba`` map is also an ``env`` for the core's functions (``sm.render``,
    ``sm.latlong_to_spheremap``, the prefilters): immutable, so its values are checked once,
    not on every call as an array's are.
    """

    def __init__(self, kind: str, faces: Any, *, clamped_negatives: int = 0) -> None:
        self._m = faces if isinstance(faces, _core.EnvMap) else _core.EnvMap(kind, faces)
        #: Negative values clamped to 0 when the map was loaded (see ``load``).
        self.clamped_negatives = clamped_negatives

    @classmethod
    def _wrap(cls, m: _core.EnvMap) -> EnvMap:
        return cls(m.kind, m)

    @property
    def core(self) -> _core.EnvMap:
        """The core object (for the core functions that take one)."""
        return self._m

    @property
    def kind(self) -> str:
        return self._m.kind

    @property
    def size(self) -> int:
        return self._m.size

    @property
    def face_dims(self) -> tuple[int, int]:
        return self._m.face_dims

    @property
    def channels(self) -> int:
        return self._m.channels

    @property
    def faces(self) -> npt.NDArray[np.float32]:
        """The faces, float32 (F, H, W, C): a read-only view of the map's own buffer, no copy
        (it keeps the map alive; ``numpy.array(m.faces)`` makes a writable copy)."""
        return self._m.faces

    @property
    def image(self) -> npt.NDArray[np.float32]:
        """The only face of a single-face kind, float32 (H, W, C)."""
        f = self._m.faces
        if f.shape[0] != 1:
            raise ValueError(f"{self.kind} has {f.shape[0]} faces; use .faces")
        return f[0]

    def lookup(
        self,
        d: npt.ArrayLike,
        filter: str = "bilinear",
        dd_dx: npt.ArrayLike | None = None,
        dd_dy: npt.ArrayLike | None = None,
    ) -> npt.NDArray[np.float32]:
        """Values at directions ``d`` (..., 3) -> (..., C); see ``_core.EnvMap.lookup``."""
        dx = None if dd_dx is None else np.asarray(dd_dx, dtype=np.float64)
        dy = None if dd_dy is None else np.asarray(dd_dy, dtype=np.float64)
        return self._m.lookup(np.asarray(d, dtype=np.float64), filter, dx, dy)

    def resample(
        self,
        to: str,
        size: int,
        samples: int | Literal["footprint"] = 4,
        recon: str = "box",
        filter: str = "bilinear",
        view: npt.ArrayLike | None = None,
    ) -> EnvMap:
        """This map in parametrization ``to`` (see ``_core.EnvMap.resample``): ``samples``²
        stratified points per texel, or ``samples="footprint"``, a filter that follows each
        texel's footprint on the sphere (``src/envmap/convert/footprint.rs``)."""
        v = None if view is None else np.asarray(view, dtype=np.float64)
        return EnvMap._wrap(self._m.resample(to, size, samples, recon, filter, v))

    @classmethod
    def load(
        cls,
        path: str | Path,
        kind: str = "latlong_mitsuba",
        layer: str | None = None,
        quiet: bool = False,
    ) -> EnvMap:
        """Loads a map from a file (a multi-face kind: a path with ``{face}``, one file per
        face named as in :data:`FACE_NAMES`), cleaned by the policy of
        :mod:`spheremap.panoramas`."""
        paths = _face_paths(Path(path), kind)
        faces, clamped = [], 0
        for p in paths:
            img, n = panoramas.clean(read_image(p, layer), str(p), quiet=quiet)
            faces.append(img)
            clamped += n
        try:
            return cls(kind, faces, clamped_negatives=clamped)
        except ValueError as e:  # wrong sizes for the kind: say which file(s)
            raise ValueError(f"{', '.join(map(str, paths))}: {e}") from e

    def save(self, path: str | Path) -> list[Path]:
        """Writes each face as a float EXR, atomically (a multi-face kind: ``path`` contains
        ``{face}``). Returns the paths written."""
        paths = _face_paths(Path(path), self.kind)
        faces = self.faces
        for p, f in zip(paths, faces, strict=True):
            if f.shape[2] != 3:
                raise ValueError(f"{p}: only 3-channel maps are saved as EXR, got {f.shape[2]}")
            _core.write_exr(p, np.ascontiguousarray(f))
        return paths

    def __repr__(self) -> str:
        return repr(self._m)


def _face_paths(path: Path, kind: str) -> list[Path]:
    names = FACE_NAMES.get(kind)
    if names is None:
        if "{face}" in str(path):
            raise ValueError(f"{kind} has one face; {path} should not contain '{{face}}'")
        return [path]
    if "{face}" not in str(path):
        raise ValueError(f"{kind} has {len(names)} faces: give a path with '{{face}}' in it")
    return [Path(str(path).replace("{face}", n)) for n in names]


def resample(
    env: EnvMap,
    to: str,
    size: int,
    samples: int | Literal["footprint"] = 4,
    recon: str = "box",
    filter: str = "bilinear",
    view: npt.ArrayLike | None = None,
) -> EnvMap:
    """``env`` in parametrization ``to``, ``samples``² stratified samples per texel (or
    ``"footprint"``)."""
    return env.resample(to, size, samples=samples, recon=recon, filter=filter, view=view)


def sphere_map_from_cube(
    faces: EnvMap | npt.ArrayLike | Sequence[npt.ArrayLike],
    size: int,
    method: str = "exact",
    samples: int = 4,
    view: npt.ArrayLike | None = None,
    **tessellation: Any,
) -> EnvMap:
    """The seed's second route: a ``size``² sphere map from a GL cube map (an ``EnvMap`` of
    kind ``cube_gl`` or its six faces). ``method="exact"`` inverts per texel (any ``view``);
    ``"tessellated"`` draws the cube faces onto the disk as a mesh, as the seed's GPU version
    does (the view looking down world -Z only; ``grid``, ``rings``, ``ring_ratio``,
    ``segments_per_edge`` tune the mesh)."""
    cube = faces if isinstance(faces, EnvMap) else EnvMap("cube_gl", _as_faces(faces))
    if cube.kind != "cube_gl":
        raise ValueError(f"sphere_map_from_cube needs a cube_gl map, got {cube.kind}")
    if method == "exact":
        if tessellation:
            raise ValueError(f"tessellation options {sorted(tessellation)} need 'tessellated'")
        return cube.resample("sphere_gl", size, samples=samples, view=view)
    if method == "tessellated":
        if view is not None and not np.allclose(np.asarray(view, dtype=float), np.eye(3)):
            raise ValueError("the tessellated route supports only the view down world -Z")
        img = _core.sphere_map_from_cube_tessellated_py(cube.core, size, samples, **tessellation)
        return EnvMap("sphere_gl", img)
    raise ValueError(f"method must be 'exact' or 'tessellated', got {method!r}")


def sphere_map_from_function(
    fn: Callable[[npt.NDArray[np.float64]], npt.ArrayLike],
    size: int,
    samples: int = 4,
    view: npt.ArrayLike | None = None,
    kind: str = "sphere_gl",
    batch: int = 1 << 20,
) -> EnvMap:
    """The seed's first route ("fire_ray"): a map built by calling the radiance function
    ``fn(directions (M, 3) float64) -> colours (M, C)`` at ``samples``² stratified points per
    texel, in batches of about ``batch`` directions. Directions are in the frame ``view``
    rotates the map's frame to (for a sphere map, eye → world; default identity)."""

    def call(d: npt.NDArray[np.float64]) -> npt.NDArray[np.float32]:
        return np.ascontiguousarray(fn(d), dtype=np.float32)

    v = None if view is None else np.asarray(view, dtype=np.float64)
    return EnvMap._wrap(_core.build_envmap(call, kind, size, samples, "box", v, batch))


def _as_faces(faces: npt.ArrayLike | Sequence[npt.ArrayLike]) -> Any:
    if isinstance(faces, list | tuple):
        return [np.ascontiguousarray(f, dtype=np.float32) for f in faces]
    return np.ascontiguousarray(faces, dtype=np.float32)
