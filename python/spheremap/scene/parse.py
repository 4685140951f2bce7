"""Reading a scene file (TOML) into the validated :class:`~spheremap.scene.model.Scene`.

The file format, keys and defaults are those of :mod:`spheremap.scene` (documented there, the
defaults written once in :mod:`spheremap.scene.model`). Errors (unknown keys, wrong types,
bad values, missing files) raise :class:`~spheremap.scene.errors.SceneError`, whose message
starts ``FILE:LINE: KEY:``.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from spheremap import panoramas
from spheremap.scene.errors import SceneError, dotted, locate
from spheremap.scene.gl_camera import camera_from_gl
from spheremap.scene.model import (
    BUILD_ROUTES,
    DISTRIBUTIONS,
    FILTERS,
    FOV_AXES,
    GENERATORS,
    MATCAP_BUILDS,
    MATERIALS,
    PREFILTERS,
    PROCEDURAL,
    RENDER_METHODS,
    TEXGENS,
    Approximation,
    Camera,
    Environment,
    Material,
    ProceduralSky,
    Reference,
    Scene,
    SceneObject,
    derived_depths,
)

__all__ = ["TOP_KEYS", "load_scene", "parse_scene"]

#: The top-level keys of a scene file.
TOP_KEYS = ("camera", "environment", "objects", "approximation", "reference")


class _Table:
    """A TOML table being read: typed getters that name the key and its line, and a check that
    every key was used."""

    def __init__(self, ctx: _Context, path: tuple[str | int, ...], data: Any) -> None:
        self.ctx, self.path = ctx, path
        if not isinstance(data, dict):
            raise ctx.error(path, f"must be a table, got {_tname(data)}")
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str) -> Any:
        self.used.add(key)
        return self.data[key]

    def error(self, key: str | None, message: str) -> SceneError:
        return self.ctx.error((*self.path, key) if key else self.path, message)

    def get(self, key: str, conv: Callable[[Any], Any], default: Any) -> Any:
        if key not in self.data:
            return default
        value = self.raw(key)
        try:
            return conv(value)
        except (TypeError, ValueError) as e:
            raise self.error(key, str(e)) from None

    def table(self, key: str) -> _Table:
        return _Table(self.ctx, (*self.path, key), self.raw(key) if key in self.data else {})

    def finish(self, allowed: str = "") -> None:
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            k = unknown[0]
            hint = f" (allowed here: {allowed})" if allowed else ""
            raise self.error(k, f"unknown key{hint}")


@dataclass
class _Context:
    file: str
    text: str
    base: Path

    def error(self, path: tuple[str | int, ...], message: str) -> SceneError:
        return SceneError(self.file, locate(self.text, path), dotted(path), message)


def _tname(v: Any) -> str:
    return {dict: "a table", list: "an array", str: "a string", bool: "a boolean"}.get(
        type(v), type(v).__name__
    )


def _number(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise TypeError(f"expected a number, got {_tname(v)} {v!r}")
    if not math.isfinite(v):
        raise ValueError(f"expected a finite number, got {v!r}")
    return float(v)


def _positive(v: Any) -> float:
    x = _number(v)
    if x <= 0.0:
        raise ValueError(f"must be positive, got {v!r}")
    return x


def _int_in(lo: int, hi: int) -> Callable[[Any], int]:
    def conv(v: Any) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise TypeError(f"expected an integer, got {_tname(v)} {v!r}")
        if not lo <= v <= hi:
            raise ValueError(f"must be in {lo}..{hi}, got {v}")
        return int(v)

    return conv


def _build_samples(v: Any) -> int | str:
    """``[approximation] samples``: k (k x k points a texel, 1..64) or "footprint" (the
    filter that follows each texel's footprint, the panorama route only)."""
    if v == "footprint":
        return "footprint"
    if isinstance(v, str):
        raise ValueError(f'must be an integer 1..64 or "footprint", got {v!r}')
    return _int_in(1, 64)(v)


def _vec3(v: Any) -> tuple[float, float, float]:
    if not isinstance(v, list) or len(v) != 3:
        raise TypeError(f"expected an array of 3 numbers, got {_tname(v)} {v!r}")
    x, y, z = (_number(c) for c in v)
    return (x, y, z)


def _color(v: Any) -> tuple[float, float, float]:
    c = _vec3(v)
    if min(c) < 0.0:
        raise ValueError(f"a colour cannot be negative, got {v!r}")
    return c


def _albedo(v: Any) -> tuple[float, float, float]:
    c = _color(v)
    if max(c) > 1.0:
        raise ValueError(f"a diffuse reflectance must lie in [0, 1], got {v!r}")
    return c


def _choice(options: tuple[str, ...]) -> Callable[[Any], str]:
    def conv(v: Any) -> str:
        if not isinstance(v, str):
            raise TypeError(f"expected a string, got {_tname(v)} {v!r}")
        if v not in options:
            raise ValueError(f"must be one of {', '.join(options)}; got {v!r}")
        return v

    return conv


def _string(v: Any) -> str:
    if not isinstance(v, str):
        raise TypeError(f"expected a string, got {_tname(v)} {v!r}")
    return v


def _scale3(v: Any) -> tuple[float, float, float]:
    if isinstance(v, list):
        s = _vec3(v)
    else:
        x = _number(v)
        s = (x, x, x)
    if min(s) <= 0.0:
        raise ValueError(f"scale factors must be positive, got {v!r}")
    return s


def _camera(t: _Table, stochastic: bool) -> Camera:
    d = Camera()
    size = dict(
        width=t.get("width", _int_in(1, 16384), d.width),
        height=t.get("height", _int_in(1, 16384), d.height),
        samples=t.get("samples", _int_in(1, 1 << 16), 64 if stochastic else 1),
    )
    if t.has("view") or t.has("projection"):
        cam = _gl_camera(t, size)
    else:
        cam = Camera(
            origin=t.get("origin", _vec3, d.origin),
            target=t.get("target", _vec3, d.target),
            up=t.get("up", _vec3, d.up),
            fov=t.get("fov", _number, d.fov),
            fov_axis=t.get("fov_axis", _choice(FOV_AXES), d.fov_axis),
            width=size["width"],
            height=size["height"],
            samples=size["samples"],
        )
    if not 0.0 < cam.fov < 180.0:
        raise t.error("fov", f"must be in (0, 180) degrees, got {cam.fov}")
    f = np.subtract(cam.target, cam.origin)
    if np.linalg.norm(f) == 0.0:
        raise t.error("target", "coincides with camera.origin")
    if np.linalg.norm(np.cross(f, cam.up)) <= 1e-9 * np.linalg.norm(f) * np.linalg.norm(cam.up):
        raise t.error("up", f"is zero or parallel to the view direction {f.tolist()}")
    if stochastic and cam.samples == 1:
        raise t.error(
            "samples",
            "rough or diffuse objects make the render stochastic: use samples > 1 (e.g. 64)",
        )
    t.finish("origin, target, up, fov, fov_axis, width, height, samples (or view, projection)")
    return cam


def _gl_camera(t: _Table, size: dict[str, int]) -> Camera:
    """A camera given as GL matrices (``view``, ``projection``: 4 rows of 4 numbers, see
    :mod:`spheremap.scene.gl_camera`); the look-at keys may not be given beside them."""
    for key in ("origin", "target", "up", "fov", "fov_axis"):
        if t.has(key):
            raise t.error(key, "give either view and projection, or origin/target/up/fov")
    for key in ("view", "projection"):
        if not t.has(key):
            raise t.error(
                None,
                f"a camera given as GL matrices needs both view and projection "
                f"(camera.{key} is missing)",
            )
    view, projection = t.raw("view"), t.raw("projection")
    try:
        fields = camera_from_gl(view, projection, size["width"], size["height"])
    except ValueError as e:
        key = "projection" if str(e).startswith("projection") else "view"
        raise t.error(key, str(e)) from None
    return Camera(**fields, width=size["width"], height=size["height"], samples=size["samples"])


def _procedural(t: _Table, kind: str) -> ProceduralSky:
    d = ProceduralSky()
    sky = ProceduralSky(
        kind=kind,
        color=t.get("color", _color, d.color),
        zenith=t.get("zenith", _color, d.zenith),
        horizon=t.get("horizon", _color, d.horizon),
        ground=t.get("ground", _color, d.ground),
        sun_direction=t.get("sun_direction", _vec3, d.sun_direction),
        sun_radius=t.get("sun_radius", _positive, d.sun_radius),
        sun_radiance=t.get("sun_radiance", _color, d.sun_radiance),
        resolution=t.get("resolution", _int_in(2, 8192), d.resolution),
    )
    if kind == "sun":
        if np.linalg.norm(sky.sun_direction) == 0.0:
            raise t.error("sun_direction", "must not be zero")
        if not sky.sun_mask().any():
            raise t.error(
                "sun_radius",
                f"{sky.sun_radius} degrees covers no texel centre at resolution "
                f"{sky.resolution}: raise sun_radius or resolution",
            )
    return sky


def _environment(t: _Table, ctx: _Context) -> Environment:
    if t.has("file") and t.has("procedural"):
        raise t.error("procedural", "give either environment.file or environment.procedural")
    rotation = t.get("rotation", _vec3, (0.0, 0.0, 0.0))
    scale = t.get("scale", _positive, 1.0)
    if t.has("procedural"):
        kind = t.get("procedural", _choice(PROCEDURAL), None)
        env = Environment(file=None, procedural=_procedural(t, kind), rotation=rotation)
        allowed = "procedural, rotation, scale, color, zenith, horizon, ground, sun_*, resolution"
    else:
        name = t.get("file", _string, panoramas.DEFAULT)
        path = None
        if name not in panoramas.EMBEDDED:
            path = (ctx.base / name).resolve()
            if not path.is_file():
                raise t.error(
                    "file",
                    f"no such file {path} (nor an embedded panorama: "
                    f"{', '.join(panoramas.EMBEDDED)})",
                )
            try:
                panoramas.load_environment(path, quiet=True)
            except (ValueError, OSError) as e:
                raise t.error("file", str(e)) from None
        env = Environment(file=name, path=path, rotation=rotation)
        allowed = "file, procedural, rotation, scale"
    t.finish(allowed)
    return Environment(
        file=env.file, path=env.path, procedural=env.procedural, rotation=rotation, scale=scale
    )


def _alpha(v: Any) -> float:
    a = _number(v)
    if not 0.0 < a <= 1.0:
        raise ValueError(f"alpha must lie in (0, 1] (Mitsuba's convention), got {v!r}")
    return a


def _material(t: _Table, ctx: _Context) -> Material:
    if not t.has("material"):
        return Material()
    raw = t.data["material"]
    simple = ("mirror", "diffuse", "roughconductor")
    if isinstance(raw, str):
        kind = t.get("material", _choice(simple), "mirror")
        return Material(kind)
    m = t.table("material")
    kind = m.get("type", _choice(MATERIALS), "mirror")
    d = Material()
    if kind == "mirror":
        m.finish("type")
        return Material("mirror")
    if kind == "roughconductor":
        alpha = m.get("alpha", _alpha, d.alpha)
        dist = m.get("distribution", _choice(DISTRIBUTIONS), d.distribution)
        m.finish("type, alpha, distribution")
        return Material("roughconductor", alpha=alpha, distribution=dist)
    if kind == "matcap":
        return _matcap(m, ctx)
    color = m.get("color", _albedo, d.color)
    m.finish("type, color")
    return Material("diffuse", color)


def _matcap(m: _Table, ctx: _Context) -> Material:
    """A matcap material: ``file`` (an image, relative to the scene file) and ``layer`` (an
    EXR layer such as ``diffuse`` or ``specular``), read now so that a missing file, a missing
    layer or non-finite values are errors naming the key and line."""
    if not m.has("file"):
        raise m.error(None, 'a matcap needs file = "PATH" (a lit-sphere image)')
    path = (ctx.base / m.get("file", _string, "")).resolve()
    layer = m.get("layer", _string, None)
    m.finish("type, file, layer")
    if not path.is_file():
        raise m.error("file", f"no such file {path}")
    mat = Material("matcap", file=path, layer=layer)
    try:
        mat.matcap_image()
    except (ValueError, OSError, ImportError) as e:
        if "no channels" in str(e):  # a missing or wrong layer: say which the file has
            hint = "" if layer is not None else " (give layer = one of the file's layers)"
            raise m.error("layer", f"{e}{hint}") from None
        raise m.error("file", str(e)) from None
    return mat


def _object(t: _Table, index: int, ctx: _Context) -> SceneObject:
    if not t.has("type"):
        raise t.error(None, "needs a type (sphere, mesh or generated)")
    kind = t.get("type", _choice(("sphere", "mesh", "generated")), None)
    name = t.get("name", _string, f"{kind}{index}")
    material = _material(t, ctx)
    if kind == "sphere":
        obj = SceneObject(
            kind,
            name,
            material,
            center=t.get("center", _vec3, (0.0, 0.0, 0.0)),
            radius=t.get("radius", _positive, 1.0),
        )
        t.finish("type, name, material, center, radius")
        return obj
    placement = dict(
        translate=t.get("translate", _vec3, (0.0, 0.0, 0.0)),
        rotate=t.get("rotate", _vec3, (0.0, 0.0, 0.0)),
        scale=t.get("scale", _scale3, (1.0, 1.0, 1.0)),
    )
    if kind == "mesh":
        if not t.has("file"):
            raise t.error(None, 'a mesh needs file = "PATH.obj" or "PATH.ply"')
        path = (ctx.base / t.get("file", _string, "")).resolve()
        if path.suffix.lower() not in (".obj", ".ply"):
            raise t.error("file", f"meshes are OBJ or PLY files, got {path.name}")
        if not path.is_file():
            raise t.error("file", f"no such file {path}")
        t.finish("type, name, material, file, translate, rotate, scale")
        return SceneObject(kind, name, material, path=path, **placement)
    gen = t.get("generator", _choice(tuple(GENERATORS)), None)
    if gen is None:
        raise t.error(None, f"a generated object needs generator = one of {', '.join(GENERATORS)}")
    spec = GENERATORS[gen]
    p = t.table("params")
    params: dict[str, float | int] = {}
    for key, typ in spec.params.items():
        conv = _int_in(0, 1 << 16) if typ is int else _positive
        value = p.get(key, conv, None)
        if value is not None:
            params[key] = value
    p.finish(", ".join(spec.params) or f"none for {gen}")
    t.finish("type, name, material, generator, params, translate, rotate, scale")
    return SceneObject(kind, name, material, generator=gen, params=params, **placement)


def _approximation(t: _Table) -> Approximation:
    d = Approximation()
    a = Approximation(
        size=t.get("size", _int_in(2, 16384), d.size),
        build=t.get("build", _choice(BUILD_ROUTES), d.build),
        method=t.get("method", _choice(RENDER_METHODS), d.method),
        filter=t.get("filter", _choice(FILTERS), d.filter),
        samples=t.get("samples", _build_samples, d.samples),
        cube_size=t.get("cube_size", _int_in(1, 8192), d.cube_size),
        map_from=t.get("map_from", _vec3, None),
        texgen=t.get("texgen", _choice(TEXGENS), d.texgen),
        prefilter=t.get("prefilter", _choice(PREFILTERS), d.prefilter),
        matcap=t.get("matcap", _choice(MATCAP_BUILDS), d.matcap),
    )
    if a.texgen != "stable" and a.method not in ("spheremap-pixel", "spheremap-vertex"):
        raise t.error(
            "texgen",
            f"texgen {a.texgen!r} is GL's own texgen of spheremap-pixel and spheremap-vertex; "
            f'method {a.method!r} takes texgen = "stable"',
        )
    t.finish("size, build, method, filter, samples, cube_size, map_from, texgen, prefilter, matcap")
    if a.samples == "footprint" and a.build != "latlong":
        raise t.error(
            "samples",
            f'"footprint" filters the panorama; the {a.build} route samples rays (give an integer)',
        )
    return a


def _reference(t: _Table, objects: tuple[SceneObject, ...]) -> Reference:
    max_d, rr_d = derived_depths(objects)
    max_depth = t.get("max_depth", _int_in(1, 1024), max_d)
    rr_depth = t.get("rr_depth", _int_in(1, 1 << 20), max(rr_d, max_depth))
    if rr_depth < max_depth:
        raise t.error("rr_depth", f"must be >= max_depth ({max_depth}), got {rr_depth}")
    r = Reference(
        seed=t.get("seed", _int_in(0, 2**31 - 1), 0),
        passes=t.get("passes", _int_in(2, 4096), 4),
        max_depth=max_depth,
        rr_depth=rr_depth,
    )
    t.finish("seed, passes, max_depth, rr_depth")
    return r


def parse_scene(
    text: str, *, name: str = "scene", file: str = "<scene>", base: Path | None = None
) -> Scene:
    """A :class:`Scene` from TOML ``text``; relative paths resolve against ``base`` (default:
    the current directory). Raises :class:`SceneError`."""
    ctx = _Context(file, text, base or Path.cwd())
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        m = re.search(r"\(at line (\d+), column \d+\)", str(e))
        line = int(m.group(1)) if m else None
        if line is None and "end of document" in str(e):
            line = max(1, len(text.splitlines()))
        raise SceneError(file, line, "", f"malformed TOML: {e}") from None
    root = _Table(ctx, (), data)
    raw_objects = root.raw("objects") if root.has("objects") else []
    if not isinstance(raw_objects, list):
        raise root.error("objects", "must be an array of tables ([[objects]])")
    objects = tuple(
        _object(_Table(ctx, ("objects", i), o), i, ctx) for i, o in enumerate(raw_objects)
    )
    stochastic = any(o.material.stochastic for o in objects)
    scene = Scene(
        name=name,
        path=None,
        camera=_camera(root.table("camera"), stochastic),
        environment=_environment(root.table("environment"), ctx),
        objects=objects,
        approximation=_approximation(root.table("approximation")),
        reference=_reference(root.table("reference"), objects),
        source=text,
    )
    root.finish(", ".join(TOP_KEYS))
    method_given = isinstance(data.get("approximation"), dict) and "method" in data["approximation"]
    return _matcap_method(scene, method_given)


def _matcap_method(scene: Scene, method_given: bool) -> Scene:
    """A matcap material is drawn by the matcap lookup: ``approximation.method`` defaults to
    ``matcap`` for it, and another method given in the file is an error."""
    if not scene.objects or not scene.material.is_matcap:
        return scene
    ap = scene.approximation
    if method_given and ap.method != "matcap":
        raise scene.error(
            ("approximation", "method"),
            f"a matcap material is drawn by the matcap method, not {ap.method}",
        )
    return replace(scene, approximation=replace(ap, method="matcap"))


def load_scene(path: str | Path) -> Scene:
    """The scene in TOML file ``path`` (named by its stem). Raises :class:`SceneError`."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError(str(p), None, "", "scene file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SceneError(str(p), None, "", f"cannot read the scene file: {e}") from None
    scene = parse_scene(text, name=p.stem, file=str(p), base=p.resolve().parent)
    return replace(scene, path=p.resolve())
