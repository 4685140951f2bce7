"""The scene file (TOML) that drives both renderers, and its validated model.

One file describes a scene once, so the Rust renderer and Mitsuba cannot disagree about it. A
file states only what differs from the defaults; every table and key is optional except what an
object needs to exist (its ``type``)::

    [camera]                       # defaults shown
    origin = [0, 0, 4]
    target = [0, 0, 0]
    up = [0, 1, 0]
    fov = 40.0                     # degrees, along x (Mitsuba's perspective, fov_axis = "x")
    width = 128
    height = 128
    samples = 1                    # rays per pixel; 1 = one ray through each pixel centre.
                                   # Default: 1 for delta-only content (mirrors + environment),
                                   # 64 when a diffuse object is present.

    [environment]                  # one of `file` (default "courtyard") or `procedural`
    file = "courtyard"             # an embedded panorama (spheremap.environments.EMBEDDED) or
                                   # a lat-long image path, relative to the scene file
    procedural = "sun"             # "constant" | "gradient" | "sun" (see ProceduralSky)
    rotation = [0, 0, 0]           # degrees, see `rotation_matrix`
    scale = 1.0                    # radiance multiplier

    [[objects]]
    type = "sphere"                # "sphere" (center, radius) | "mesh" (file) |
                                   # "generated" (generator, params)
    material = "mirror"            # "mirror" | "diffuse" | {type = "diffuse", color = [r,g,b]}
    translate = [0, 0, 0]          # mesh/generated only: to_world = T · R · S
    rotate = [0, 0, 0]
    scale = 1.0                    # a number or [sx, sy, sz]

    [approximation]                # the sphere-map approximation under test
    size = 256                     # sphere-map size (texels per side)
    build = "latlong"              # "latlong" (from the panorama) | "fire_ray" | "cube"
    method = "spheremap-pixel"     # a method of the Rust renderer (RENDER_METHODS)
    filter = "bilinear"            # "nearest" | "bilinear" | "trilinear" | "ewa"
    samples = 4                    # samples per texel side when building the map
    cube_size = 128                # face size of the "cube" route

    [reference]                    # Mitsuba ground truth
    seed = 0
    passes = 4                     # independent passes of `camera.samples` spp (variance)
    max_depth = <derived>          # see `derived_depths`
    rr_depth = <derived>

Errors (unknown keys, wrong types, bad values, missing files) raise :class:`SceneError`, whose
message starts ``FILE:LINE: KEY:`` (the line found by :func:`locate`, since ``tomllib`` keeps
no positions).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

from spheremap import environments

__all__ = [
    "BUILD_ROUTES",
    "FILTERS",
    "GENERATORS",
    "RENDER_METHODS",
    "Approximation",
    "Camera",
    "Environment",
    "Material",
    "ProceduralSky",
    "Reference",
    "Scene",
    "SceneError",
    "SceneObject",
    "derived_depths",
    "load_scene",
    "locate",
    "parse_scene",
    "rotation_matrix",
]

#: Methods of the Rust renderer a scene can name as the approximation under test.
RENDER_METHODS = (
    "exact",
    "spheremap-pixel",
    "spheremap-vertex",
    "spheremap-stale",
    "spheremap-eyelocked",
)
#: Routes that build the sphere map: from the panorama (distant environment only), or captured
#: inside the scene (spheremap.capture).
BUILD_ROUTES = ("latlong", "fire_ray", "cube")
FILTERS = ("nearest", "bilinear", "trilinear", "ewa")
PROCEDURAL = ("constant", "gradient", "sun")


@dataclass(frozen=True)
class GeneratorSpec:
    """A built-in mesh generator: the parameters it takes (name -> int or float; a parameter
    not stated keeps the generator's own default, documented in ``src/mesh_gen.rs``) and
    whether every shape it makes is convex (a convex mirror cannot see itself, which decides
    the bounce count)."""

    params: dict[str, type]
    convex: bool
    #: The Mitsuba shape plugin that makes this shape natively (no mesh needed), if any.
    mitsuba_plugin: str | None = None


#: Built-in generators. ``rectangle`` ([-1, 1]² in z = 0, normal +z) and ``cube`` ([-1, 1]³)
#: are Mitsuba's own shapes, for diffuse props (the Rust renderer draws only the mirror); the
#: others are the Rust core's (``spheremap.generate_mesh(kind, **params)``, ``mesh_kinds()``),
#: drawn the same by both renderers. The names here are the core's (a test pins them).
GENERATORS: dict[str, GeneratorSpec] = {
    "rectangle": GeneratorSpec({}, convex=True, mitsuba_plugin="rectangle"),
    "cube": GeneratorSpec({}, convex=True, mitsuba_plugin="cube"),
    "uv_sphere": GeneratorSpec({"rings": int, "segments": int}, convex=True),
    "icosphere": GeneratorSpec({"subdivisions": int}, convex=True),
    "faceted": GeneratorSpec({"subdivisions": int}, convex=True),
    "flat_mirror": GeneratorSpec({"subdivisions": int}, convex=True),
    "torus": GeneratorSpec(
        {"major": float, "minor": float, "rings": int, "segments": int}, convex=False
    ),
    "bowl": GeneratorSpec({"rings": int, "segments": int, "thickness": float}, convex=False),
}


class SceneError(ValueError):
    """A scene file is malformed, names an unknown key, a wrong type, a bad value or a missing
    file. ``str(e)`` is ``FILE:LINE: KEY: what is wrong``; the parts are attributes too."""

    def __init__(self, file: str, line: int | None, key: str, message: str) -> None:
        self.file, self.line, self.key, self.message = file, line, key, message
        where = f"{file}:{line}" if line is not None else file
        super().__init__(f"{where}: {key}: {message}" if key else f"{where}: {message}")


# --------------------------------------------------------------------------------------------
# Locating keys in the source text (tomllib gives no positions)
# --------------------------------------------------------------------------------------------

_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]=]+?)\s*\]\]?\s*$")


def _code(line: str) -> str:
    return line.split("#", 1)[0]


def locate(text: str, path: tuple[str | int, ...]) -> int | None:
    """The 1-based line of ``path`` (e.g. ``("objects", 1, "material", "color")``) in TOML
    ``text``: the line where its first key below the innermost table is set, else that table's
    header line, else None. Handles ``[table]``, ``[[array]]`` (an index counts the headers),
    ``[array.sub]`` (belongs to the array's last element), dotted keys and inline tables: a
    good guess for error messages, not a TOML parser."""
    lines = text.splitlines()
    sections: list[tuple[tuple[str | int, ...], int]] = [((), -1)]
    counts: dict[tuple[str | int, ...], int] = {}
    for i, line in enumerate(lines):
        m = _HEADER.match(_code(line))
        if not m:
            continue
        head: tuple[str | int, ...] = ()
        names = [n.strip().strip("\"'") for n in m.group(2).split(".")]
        for k, n in enumerate(names):
            head = (*head, n)
            last = k == len(names) - 1
            if last and m.group(1) == "[[":
                counts[head] = counts.get(head, -1) + 1
            if head in counts:
                head = (*head, counts[head])
        sections.append((head, i))
    starts = [s for _, s in sections[1:]] + [len(lines)]
    best = max(
        (k for k, (h, _) in enumerate(sections) if tuple(path[: len(h)]) == h),
        key=lambda k: len(sections[k][0]),
    )
    head, start = sections[best]
    end = next(s for s in starts if s > start)
    rest = [p for p in path[len(head) :] if isinstance(p, str)]
    if rest:
        key = re.escape(rest[0])
        pattern = re.compile(rf"^\s*(?:{key}|\"{key}\"|'{key}')\s*[=.]")
        for j in range(start + 1, end):
            if pattern.search(_code(lines[j])):
                return j + 1
    return start + 1 if start >= 0 else None


# --------------------------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------------------------


def rotation_matrix(degrees: tuple[float, float, float]) -> np.ndarray:
    """The rotation of Euler angles ``(rx, ry, rz)`` in degrees: ``R = Rz · Ry · Rx`` (first
    about x, then y, then z; each right-handed, counter-clockwise looking down the axis).

    The convention for environments, written once: a rotated environment sends radiance
    ``L(d) = E(Rᵀ d)`` along world direction ``d``, where ``E`` is the unrotated lat-long image
    (Mitsuba: the ``envmap`` emitter's ``to_world = R``; the Rust side looks ``E`` up at
    ``Rᵀ d``). For objects it is the ``R`` of ``to_world = T · R · S``.
    """
    rx, ry, rz = (math.radians(float(a)) for a in degrees)
    cx, sx, cy, sy, cz, sz = (
        math.cos(rx),
        math.sin(rx),
        math.cos(ry),
        math.sin(ry),
        math.cos(rz),
        math.sin(rz),
    )
    mx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    my = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    mz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return mz @ my @ mx


@dataclass(frozen=True)
class Camera:
    origin: tuple[float, float, float] = (0.0, 0.0, 4.0)
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov: float = 40.0
    width: int = 128
    height: int = 128
    #: Rays per pixel (per pass). 1: one ray through each pixel centre (delta content).
    samples: int = 1


@dataclass(frozen=True)
class ProceduralSky:
    """A procedural lat-long environment, rasterised once (:meth:`image`) so that both renderers
    read the same texels. ``constant``: ``color`` everywhere. ``gradient``: ``ground`` below the
    horizon, above it ``horizon`` blended linearly in ``dy`` to ``zenith``. ``sun``: the
    gradient sky plus a disk of ``sun_radius`` degrees around ``sun_direction`` whose texels
    (by their centre direction) get ``sun_radiance`` added. ``resolution`` is the image height
    (width = 2 x height)."""

    kind: str = "gradient"
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    zenith: tuple[float, float, float] = (0.15, 0.3, 0.8)
    horizon: tuple[float, float, float] = (0.8, 0.85, 0.9)
    ground: tuple[float, float, float] = (0.2, 0.18, 0.15)
    sun_direction: tuple[float, float, float] = (0.5, 0.6, 0.6)
    sun_radius: float = 2.0
    sun_radiance: tuple[float, float, float] = (5.0e4, 4.5e4, 4.0e4)
    resolution: int = 256

    def texel_directions(self) -> np.ndarray:
        """World directions (H, W, 3) of the texel centres under Mitsuba's pixel rule (u
        texel-centred, v align-corners: see ``src/latlong_mitsuba.rs``)."""
        import spheremap as sm

        h, w = self.resolution, 2 * self.resolution
        u = (np.arange(w) + 0.5) / w
        v = np.arange(h) / (h - 1)
        uv = np.stack(np.meshgrid(u, v), axis=-1)
        return np.asarray(sm.latlong_dir(uv), dtype=np.float64)

    def sun_mask(self) -> np.ndarray:
        d = self.texel_directions()
        s = np.asarray(self.sun_direction, dtype=np.float64)
        s = s / np.linalg.norm(s)
        return d @ s >= math.cos(math.radians(self.sun_radius))

    def image(self) -> np.ndarray:
        h, w = self.resolution, 2 * self.resolution
        if self.kind == "constant":
            return np.broadcast_to(np.float32(self.color), (h, w, 3)).copy()
        dy = self.texel_directions()[..., 1:2]
        t = np.clip(dy, 0.0, 1.0)
        sky = np.where(
            dy >= 0.0,
            (1.0 - t) * np.asarray(self.horizon) + t * np.asarray(self.zenith),
            np.asarray(self.ground),
        )
        if self.kind == "sun":
            sky = sky + self.sun_mask()[..., None] * np.asarray(self.sun_radiance)
        return np.ascontiguousarray(sky, dtype=np.float32)


@dataclass(frozen=True)
class Environment:
    """A distant lat-long environment: ``file`` (resolved path or embedded name) or
    ``procedural``; then rotated (:func:`rotation_matrix`) and scaled."""

    file: str | None = environments.DEFAULT
    path: Path | None = None  # the resolved file, None for embedded / procedural
    procedural: ProceduralSky | None = None
    rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scale: float = 1.0

    def image(self, quiet: bool = True) -> np.ndarray:
        """The lat-long image both renderers use, ``scale`` applied (float32 (H, W, 3), finite,
        negatives clamped by :func:`spheremap.environments.clean`, with a warning unless
        ``quiet``)."""
        if self.procedural is not None:
            img = self.procedural.image()
        elif self.path is not None:
            img = environments.load_environment(self.path, quiet=quiet).image
        else:
            img = environments.embedded(str(self.file), quiet=quiet).image
        if self.scale != 1.0:
            img = img * np.float32(self.scale)
        return np.ascontiguousarray(img, dtype=np.float32)

    def rotation_matrix(self) -> np.ndarray:
        return rotation_matrix(self.rotation)

    @property
    def rotated(self) -> bool:
        return any(a != 0.0 for a in self.rotation)


@dataclass(frozen=True)
class Material:
    kind: str = "mirror"  # "mirror" | "diffuse"
    color: tuple[float, float, float] = (0.5, 0.5, 0.5)  # diffuse reflectance

    @property
    def is_mirror(self) -> bool:
        return self.kind == "mirror"


@dataclass(frozen=True)
class SceneObject:
    """One object. ``kind`` "sphere" (analytic: ``center``, ``radius``), "mesh" (``path``: an
    OBJ or PLY file) or "generated" (``generator`` in :data:`GENERATORS`, ``params``);
    meshes and generated shapes are placed by ``to_world = T · R · S``."""

    kind: str
    name: str
    material: Material = field(default_factory=Material)
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 1.0
    path: Path | None = None
    generator: str | None = None
    params: dict[str, float | int] = field(default_factory=dict)
    translate: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotate: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)

    @property
    def convex(self) -> bool:
        """True when the shape is known convex (a mesh file is assumed not to be)."""
        if self.kind == "sphere":
            return True
        if self.kind == "generated":
            return GENERATORS[str(self.generator)].convex
        return False

    def to_world(self) -> np.ndarray:
        """4x4 ``T · R · S`` (the identity for spheres, which use center/radius)."""
        m = np.eye(4)
        if self.kind != "sphere":
            m[:3, :3] = rotation_matrix(self.rotate) @ np.diag(self.scale)
            m[:3, 3] = self.translate
        return m

    def centre(self) -> np.ndarray:
        """The point sphere maps of this object are captured from: the sphere's centre, else
        the origin of the object's frame (``translate``)."""
        return np.asarray(self.center if self.kind == "sphere" else self.translate, dtype=float)


@dataclass(frozen=True)
class Approximation:
    size: int = 256
    build: str = "latlong"
    method: str = "spheremap-pixel"
    filter: str = "bilinear"
    samples: int = 4
    cube_size: int = 128
    #: Where the camera stood when the sphere map was made (looking at the mirror object,
    #: +Y up), for the view-dependence methods ``spheremap-stale`` / ``-eyelocked``; ``None``:
    #: the scene's own camera (the map is up to date).
    map_from: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Reference:
    seed: int = 0
    passes: int = 4
    max_depth: int = 2
    rr_depth: int = 2


@dataclass(frozen=True)
class Scene:
    name: str
    path: Path | None
    camera: Camera
    environment: Environment
    objects: tuple[SceneObject, ...]
    approximation: Approximation
    reference: Reference
    #: The TOML text the scene came from (for error messages naming a line).
    source: str = field(default="", repr=False)

    def error(self, key: tuple[str | int, ...], message: str) -> SceneError:
        """A :class:`SceneError` about ``key`` of this scene, naming its line in the file."""
        file = str(self.path) if self.path is not None else "<scene>"
        return SceneError(file, locate(self.source, key), _dotted(key), message)

    @property
    def delta_only(self) -> bool:
        """Only mirrors and the environment: pixel-centre renders are exact, not stochastic."""
        return all(o.material.is_mirror for o in self.objects)

    @property
    def distant_only(self) -> bool:
        """One convex mirror alone in the environment: its sphere map is the panorama's."""
        return len(self.objects) == 1 and self.objects[0].material.is_mirror

    def mirror_index(self) -> int:
        """The index of the reflective object whose sphere map is the approximation (the first
        mirror); a SceneError-free ValueError if there is none."""
        for i, o in enumerate(self.objects):
            if o.material.is_mirror:
                return i
        raise ValueError(f"scene {self.name!r} has no mirror object")

    def generators_needed(self) -> list[str]:
        """Generators this scene uses that are not Mitsuba shapes (need the Rust core)."""
        return sorted(
            {
                str(o.generator)
                for o in self.objects
                if o.kind == "generated" and GENERATORS[str(o.generator)].mitsuba_plugin is None
            }
        )


#: Light left after the diffuse bounces that `derived_depths` keeps (fraction of the first).
DIFFUSE_TAIL = 1e-3
#: Mirror bounces kept when mirrors can see each other or themselves (reflectance 1 loses no
#: energy, so any cutoff is a truncation; 16 follows docs/mitsuba.md for torus/bowl).
MIRROR_CHAIN = 16


def derived_depths(objects: tuple[SceneObject, ...]) -> tuple[int, int]:
    """Mitsuba's ``(max_depth, rr_depth)`` from what the scene contains.

    Rule: ``max_depth = 1 + mirror bounces + diffuse bounces``; 1 is the camera seeing the
    environment. Mirror bounces: 0 without mirrors; 1 for a single convex mirror (its reflected
    ray cannot meet it again); :data:`MIRROR_CHAIN` when a mirror is not convex (torus, bowl, a
    mesh file) or there are several mirrors, or a mirror beside diffuse objects (paths can
    alternate). Diffuse bounces: 0 without diffuse objects, else the ``n`` with
    ``a^(n-1) <= DIFFUSE_TAIL`` for the largest diffuse albedo ``a`` (the light left after
    ``n`` bounces relative to one bounce), at least 1. ``rr_depth = max_depth`` always, so
    Russian roulette never starts: mirror paths stay deterministic and unbiased (with the
    default ``rr_depth = 5`` and a non-jittered sampler deep paths come out biased).
    """
    mirrors = [o for o in objects if o.material.is_mirror]
    diffuse = [o for o in objects if not o.material.is_mirror]
    if not mirrors:
        mirror_bounces = 0
    elif len(mirrors) == 1 and mirrors[0].convex and not diffuse:
        mirror_bounces = 1
    else:
        mirror_bounces = MIRROR_CHAIN
    diffuse_bounces = 0
    if diffuse:
        albedo = max(max(o.material.color) for o in diffuse)
        if albedo <= 0.0:
            diffuse_bounces = 1
        elif albedo >= 1.0:
            diffuse_bounces = MIRROR_CHAIN
        else:
            diffuse_bounces = 1 + max(0, math.ceil(math.log(DIFFUSE_TAIL) / math.log(albedo)))
    depth = 1 + mirror_bounces + diffuse_bounces
    return depth, depth


# --------------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------------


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
        return SceneError(self.file, locate(self.text, path), _dotted(path), message)


def _dotted(path: tuple[str | int, ...]) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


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


def _camera(t: _Table, has_diffuse: bool) -> Camera:
    d = Camera()
    cam = Camera(
        origin=t.get("origin", _vec3, d.origin),
        target=t.get("target", _vec3, d.target),
        up=t.get("up", _vec3, d.up),
        fov=t.get("fov", _number, d.fov),
        width=t.get("width", _int_in(1, 16384), d.width),
        height=t.get("height", _int_in(1, 16384), d.height),
        samples=t.get("samples", _int_in(1, 1 << 16), 64 if has_diffuse else 1),
    )
    if not 0.0 < cam.fov < 180.0:
        raise t.error("fov", f"must be in (0, 180) degrees, got {cam.fov}")
    f = np.subtract(cam.target, cam.origin)
    if np.linalg.norm(f) == 0.0:
        raise t.error("target", "coincides with camera.origin")
    if np.linalg.norm(np.cross(f, cam.up)) <= 1e-9 * np.linalg.norm(f) * np.linalg.norm(cam.up):
        raise t.error("up", f"is zero or parallel to the view direction {f.tolist()}")
    if has_diffuse and cam.samples == 1:
        raise t.error(
            "samples", "diffuse objects make the render stochastic: use samples > 1 (e.g. 64)"
        )
    t.finish("origin, target, up, fov, width, height, samples")
    return cam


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
        name = t.get("file", _string, environments.DEFAULT)
        path = None
        if name not in environments.EMBEDDED:
            path = (ctx.base / name).resolve()
            if not path.is_file():
                raise t.error(
                    "file",
                    f"no such file {path} (nor an embedded panorama: "
                    f"{', '.join(environments.EMBEDDED)})",
                )
            try:
                environments.load_environment(path, quiet=True)
            except (ValueError, OSError) as e:
                raise t.error("file", str(e)) from None
        env = Environment(file=name, path=path, rotation=rotation)
        allowed = "file, procedural, rotation, scale"
    t.finish(allowed)
    return Environment(
        file=env.file, path=env.path, procedural=env.procedural, rotation=rotation, scale=scale
    )


def _material(t: _Table) -> Material:
    if not t.has("material"):
        return Material()
    raw = t.data["material"]
    if isinstance(raw, str):
        kind = t.get("material", _choice(("mirror", "diffuse")), "mirror")
        return Material(kind)
    m = t.table("material")
    kind = m.get("type", _choice(("mirror", "diffuse")), "mirror")
    if kind == "mirror":
        m.finish("type")
        return Material("mirror")
    color = m.get("color", _albedo, Material().color)
    m.finish("type, color")
    return Material("diffuse", color)


def _object(t: _Table, index: int, ctx: _Context) -> SceneObject:
    if not t.has("type"):
        raise t.error(None, "needs a type (sphere, mesh or generated)")
    kind = t.get("type", _choice(("sphere", "mesh", "generated")), None)
    name = t.get("name", _string, f"{kind}{index}")
    material = _material(t)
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
        samples=t.get("samples", _int_in(1, 64), d.samples),
        cube_size=t.get("cube_size", _int_in(1, 8192), d.cube_size),
        map_from=t.get("map_from", _vec3, None),
    )
    t.finish("size, build, method, filter, samples, cube_size, map_from")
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
    has_diffuse = any(not o.material.is_mirror for o in objects)
    scene = Scene(
        name=name,
        path=None,
        camera=_camera(root.table("camera"), has_diffuse),
        environment=_environment(root.table("environment"), ctx),
        objects=objects,
        approximation=_approximation(root.table("approximation")),
        reference=_reference(root.table("reference"), objects),
        source=text,
    )
    root.finish("camera, environment, objects, approximation, reference")
    return scene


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
    return Scene(
        name=scene.name,
        path=p.resolve(),
        camera=scene.camera,
        environment=scene.environment,
        objects=scene.objects,
        approximation=scene.approximation,
        reference=scene.reference,
        source=scene.source,
    )


# --------------------------------------------------------------------------------------------
# Hooks into the Rust core's mesh work (wired by main when it lands)
# --------------------------------------------------------------------------------------------


class HookUnavailable(RuntimeError):
    """A part of the pipeline this build does not have yet (a mesh generator, a renderer)."""


def generated_mesh(obj: SceneObject) -> dict[str, np.ndarray]:
    """HOOK: the world-space mesh of a generated object, ``dict(positions, normals, faces)``,
    from ``spheremap.generate_mesh(obj.generator, **obj.params)`` (object space) moved by
    :meth:`SceneObject.to_world` (normals by its inverse transpose). Both renderers take their
    generated meshes from here. Raises :class:`HookUnavailable` while the core lacks it."""
    import spheremap

    generate = getattr(spheremap, "generate_mesh", None)
    if generate is None:
        raise HookUnavailable(
            f"object {obj.name!r} uses the generator {obj.generator!r}, but this build of "
            "spheremap has no generate_mesh (the Rust mesh generators)"
        )
    mesh = dict(generate(obj.generator, **obj.params))
    return transform_mesh(mesh, obj.to_world())


def transform_mesh(mesh: dict[str, Any], to_world: np.ndarray) -> dict[str, Any]:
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
