"""What ``spheremap sweep SPEC`` sweeps: a named set of scenes, or a file of scenes and grids.

Named sets (:data:`SETS`): ``default`` (the report's sweep on the default mirror scene),
``quick`` (its short version), ``embedded`` (the default sweep on the mirror sphere in every
embedded panorama); a library scene's name, or several joined by commas
(``hdri_sphere,hdr_sun``), sweeps those scenes with the default grids, and so does a scene
file of one's own (a ``.toml`` with none of the SPEC file's own keys below; its scene is
named after the file). The sweep's methods take one analytic mirror sphere in an unrotated
distant environment: every scene is checked for that when the SPEC is read.

A SPEC file (TOML; unknown keys are errors naming the key):

.. code-block:: toml

    reference = 64          # Mitsuba spp of the reference, or "exact" (the core's exact render)
    repeats = 3
    quick = false           # the default grids' short version (when no [[grid]] is given)

    [scenes]                # name -> a library scene, a scene file (relative to this file)
    mine = "my_scene.toml"  #         or "mirror-<panorama>"
    ball = "hdri_sphere"

    [[grid]]                # any number; none: the default grids over every scene
    methods = ["spheremap"]
    scenes = ["mine"]       # default: every scene of the file
    sizes = [64, 128, 256]
    samples = [4, "footprint"]
    parametrizations = ["sphere_gl"]
    filters = ["bilinear"]
    spp = [4]
    flip = true
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from spheremap.scene.library import load_library_scene, scene_names
from spheremap.scene.model import Scene
from spheremap.scene.parse import TOP_KEYS, load_scene
from spheremap.study import sweep

__all__ = ["SETS", "load_spec"]

#: The named sets, with what each is.
SETS = {
    "default": "the report's sweep on the default mirror scene",
    "quick": "the report's short sweep on the default mirror scene",
    "embedded": "the default sweep on the mirror sphere in every embedded panorama",
}
_TOP = {"reference", "repeats", "quick", "scenes", "grid"}
_GRID = {"methods", "scenes", "sizes", "samples", "parametrizations", "filters", "spp", "flip"}


def _scene(value: str, base: Path) -> Scene:
    if value in sweep.SCENES:
        return sweep.SCENES[value]
    if value in scene_names():
        return load_library_scene(value)
    path = Path(value)
    if not path.is_absolute():
        path = base / path
    if path.suffix == ".toml" and path.is_file():
        return load_scene(path)
    raise ValueError(
        f"scene {value!r} is neither a sweep scene ({', '.join(sweep.SCENES)}), a library "
        f"scene ({', '.join(scene_names())}) nor a scene file"
    )


def _named(spec: str) -> sweep.SweepSpec:
    if spec in ("default", "quick"):
        base = sweep.default_spec(quick=spec == "quick")
        return sweep.SweepSpec(base.grids, base.reference, base.repeats)
    if spec == "embedded":
        base = sweep.default_spec(tuple(sweep.SCENES))
        return sweep.SweepSpec(base.grids, base.reference, base.repeats)
    names = [n.strip() for n in spec.split(",") if n.strip()]
    return _default_grids({n: _scene(n, Path.cwd()) for n in names})


def _default_grids(scenes: dict[str, Scene]) -> sweep.SweepSpec:
    """``scenes`` swept with the default grids, reference and repeats."""
    base = sweep.default_spec(tuple(scenes))
    return sweep.SweepSpec(base.grids, base.reference, base.repeats, scenes)


def _tuple(table: dict[str, Any], key: str, where: str) -> tuple[Any, ...] | None:
    if key not in table:
        return None
    v = table[key]
    if not isinstance(v, list) or not v:
        raise ValueError(f"{where}: {key} must be a non-empty list, got {v!r}")
    return tuple(v)


def _is_scene_file(data: dict[str, Any], path: Path) -> bool:
    """Whether the TOML ``data`` of ``path`` is a scene file rather than a SPEC file: none of
    a SPEC's own keys (``reference`` is both: a SPEC's is a value, a scene's a table). A
    file with the keys of neither is a ValueError naming both."""
    if set(data) & (_TOP - {"reference"}) or not isinstance(data.get("reference", {}), dict):
        return False
    if not set(data) & set(TOP_KEYS):
        raise ValueError(
            f"{path}: neither a sweep file (keys: {', '.join(sorted(_TOP))}) nor a scene "
            f"file (keys: {', '.join(TOP_KEYS)})"
        )
    return True


def _from_file(path: Path) -> sweep.SweepSpec:
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: {e}") from None
    if _is_scene_file(data, path):
        # A scene file (load_scene names any error's key and line), swept with the default
        # grids as a library scene's name is.
        return _default_grids({path.stem: load_scene(path)})
    unknown = set(data) - _TOP
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {sorted(unknown)}; known: {sorted(_TOP)}")
    raw = data.get("scenes")
    if not isinstance(raw, dict) or not raw:
        raise ValueError(f'{path}: [scenes] must name at least one scene (name = "scene")')
    scenes = {str(k): _scene(str(v), path.parent) for k, v in raw.items()}
    reference = data.get("reference", 64)
    if reference != "exact" and not (isinstance(reference, int) and reference > 0):
        raise ValueError(f'{path}: reference must be "exact" or a positive spp, got {reference!r}')
    repeats = data.get("repeats", 3)
    if not (isinstance(repeats, int) and repeats > 0):
        raise ValueError(f"{path}: repeats must be a positive integer, got {repeats!r}")
    grids_raw = data.get("grid", [])
    if not grids_raw:
        base = sweep.default_spec(tuple(scenes), quick=bool(data.get("quick", False)))
        return sweep.SweepSpec(base.grids, reference, repeats, scenes)
    grids = []
    for k, g in enumerate(grids_raw):
        where = f"{path}: grid[{k}]"
        bad = set(g) - _GRID
        if bad:
            raise ValueError(f"{where}: unknown key(s) {sorted(bad)}; known: {sorted(_GRID)}")
        methods = _tuple(g, "methods", where)
        if methods is None:
            raise ValueError(f"{where}: methods is required")
        kw: dict[str, Any] = {
            "methods": methods,
            "scenes": _tuple(g, "scenes", where) or tuple(scenes),
        }
        for key in ("sizes", "samples", "parametrizations", "filters", "spp"):
            v = _tuple(g, key, where)
            if v is not None:
                kw[key] = v
        if "flip" in g:
            kw["flip"] = bool(g["flip"])
        grids.append(sweep.Grid(**kw))
    return sweep.SweepSpec(tuple(grids), reference, repeats, scenes)


def load_spec(spec: str | Path) -> sweep.SweepSpec:
    """The sweep a SPEC names (see the module docs); ValueError for an unknown one. The
    spec's points are checked now (unknown methods or scenes are named)."""
    text = str(spec)
    path = Path(text)
    if text.endswith(".toml"):
        if not path.is_file():
            raise ValueError(f"no such sweep file: {path}")
        out = _from_file(path)
    else:
        out = _named(text)
    out.points()
    for key, scene in out.scenes.items():
        try:
            sweep.check_scene(scene)
        except ValueError as why:
            where = f"{path}: [scenes] {key}: " if key != scene.name else ""
            raise ValueError(f"{where}{why}") from None
    return out
