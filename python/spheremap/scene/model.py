"""The scene model: one validated description of what both renderers draw.

A :class:`Scene` comes from a TOML file (:mod:`spheremap.scene.parse`), from the packaged
library (:mod:`spheremap.scene.library`) or from Python: :meth:`Scene.mirror_sphere` is the
default scene (a perfect mirror sphere of radius 1 at the origin, seen from (0, 0, 4) with a
40 degree field of view, in a distant panorama), and :class:`Environment` and
:class:`SceneObject` also take in-memory arrays (a lat-long image, a mesh). Every default is
written once, here, as a field default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap import _core, panoramas
from spheremap.scene.errors import SceneError, dotted, locate

__all__ = [
    "BUILD_ROUTES",
    "DISTRIBUTIONS",
    "FILTERS",
    "FOV_AXES",
    "GENERATORS",
    "MATCAP_BUILDS",
    "MATERIALS",
    "PREFILTERS",
    "PROCEDURAL",
    "RENDER_METHODS",
    "TEXGENS",
    "Approximation",
    "Camera",
    "Environment",
    "GeneratorSpec",
    "Material",
    "ProceduralSky",
    "Reference",
    "Scene",
    "SceneObject",
    "derived_depths",
    "horizontal_fov",
    "rotation_matrix",
]

#: Methods of the Rust renderer a scene can name as the approximation under test.
RENDER_METHODS = (
    "exact",
    "spheremap-pixel",
    "spheremap-vertex",
    "spheremap-stale",
    "spheremap-eyelocked",
    "matcap",
)
#: Material types of an object (see :class:`Material`).
MATERIALS = ("mirror", "roughconductor", "diffuse", "matcap")
#: Microfacet distributions of ``roughconductor`` (Mitsuba's names).
DISTRIBUTIONS = ("ggx", "beckmann")
#: How a rough or diffuse object's map is prefiltered (``[approximation] prefilter``):
#: ``direction`` (the lobe on the sphere of directions, split sum; irradiance for diffuse),
#: ``texel`` (a blur of the sphere-map image in texel space, as naive tools do), ``sh9``
#: (9 spherical-harmonic coefficients per channel instead of a map), ``ball`` (a rough
#: conductor's sphere map as the picture of a rough ball: each texel the true lobe of its own
#: normal and the map's viewer, no N = V = R assumption; ``src/envmap/prefilter/ball.rs``).
PREFILTERS = ("direction", "texel", "sh9", "ball")
#: Who builds the matcap of method ``matcap`` (``[approximation] matcap``): ``prefilter``
#: (the core, split sum: prefiltered lobe x DFG), ``exact`` (the core's Monte-Carlo render of
#: the lit sphere) or ``mitsuba`` (Mitsuba rendering the sphere for the view).
MATCAP_BUILDS = ("prefilter", "exact", "mitsuba")
#: Routes that build the sphere map: from the panorama (distant environment only), or captured
#: inside the scene (spheremap.capture).
BUILD_ROUTES = ("latlong", "fire_ray", "cube")
FILTERS = ("nearest", "bilinear", "trilinear", "ewa")
#: How ``spheremap-pixel`` / ``-vertex`` compute the map's coordinates: the core's
#: cancellation-free formula, or GL's own float32 arithmetic
#: (``src/envmap/param/sphere_texgen.rs``).
TEXGENS = ("stable", "gl")
PROCEDURAL = ("constant", "gradient", "sun")
#: The film axis a camera's ``fov`` spans: ``x`` (Mitsuba's default, the core's) or ``y``
#: (OpenGL's ``gluPerspective``, three.js).
FOV_AXES = ("x", "y")


@dataclass(frozen=True)
class GeneratorSpec:
    """A built-in mesh generator: the parameters it takes (name -> int or float; a parameter
    not stated keeps the generator's own default, documented in ``src/geometry/mesh/gen.rs``) and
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


def rotation_matrix(degrees: tuple[float, float, float]) -> npt.NDArray[np.float64]:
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


def horizontal_fov(fov: float, axis: str, width: int, height: int) -> float:
    """The field of view along the film's x axis (degrees) of a camera whose ``fov`` spans
    ``axis`` on a ``width`` x ``height`` film: the one conversion between the conventions,
    ``tan(fov_x / 2) = tan(fov_y / 2) * width / height`` (pixels are square). Every renderer
    takes ``fov_x`` (the core and Mitsuba's sensor with ``fov_axis = "x"``; the GL projection
    of :mod:`spheremap.scene.gl_camera` converts it back to y once); a test checks it against
    Mitsuba's own ``fov_axis = "y"``."""
    if axis == "x":
        return float(fov)
    if axis != "y":
        raise ValueError(f"fov_axis must be one of {', '.join(FOV_AXES)}, got {axis!r}")
    half = math.tan(math.radians(float(fov)) / 2.0) * width / height
    return math.degrees(2.0 * math.atan(half))


@dataclass(frozen=True)
class Camera:
    origin: tuple[float, float, float] = (0.0, 0.0, 4.0)
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    #: Degrees, along the film axis ``fov_axis`` (see :func:`horizontal_fov`).
    fov: float = 40.0
    width: int = 128
    height: int = 128
    #: Rays per pixel (per pass). 1: one ray through each pixel centre (delta content).
    samples: int = 1
    fov_axis: str = "x"
    #: The near and far clip planes (scene units along the view axis): Mitsuba's
    #: ``perspective`` ``near_clip``/``far_clip`` (its own defaults) and GL's projection.
    near: float = 1e-2
    far: float = 1e4

    @property
    def fov_x(self) -> float:
        """The field of view along x (degrees), what every renderer takes
        (:func:`horizontal_fov`)."""
        return horizontal_fov(self.fov, self.fov_axis, self.width, self.height)

    @property
    def fov_y(self) -> float:
        """The field of view along y (degrees): GL's ``gluPerspective`` angle."""
        half = math.tan(math.radians(self.fov_x) / 2.0) * self.height / self.width
        return math.degrees(2.0 * math.atan(half))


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
        texel-centred, v align-corners: see ``src/envmap/param/latlong_mitsuba.rs``)."""
        h, w = self.resolution, 2 * self.resolution
        u = (np.arange(w) + 0.5) / w
        v = np.arange(h) / (h - 1)
        uv = np.stack(np.meshgrid(u, v), axis=-1)
        return np.asarray(_core.latlong_dir(uv), dtype=np.float64)

    def sun_mask(self) -> np.ndarray:
        d = self.texel_directions()
        s = np.asarray(self.sun_direction, dtype=np.float64)
        s = s / np.linalg.norm(s)
        return d @ s >= math.cos(math.radians(self.sun_radius))

    def image(self) -> np.ndarray:
        h, w = self.resolution, 2 * self.resolution
        if self.kind == "constant":
            return np.broadcast_to(np.asarray(self.color, dtype=np.float32), (h, w, 3)).copy()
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


@dataclass(frozen=True, eq=False)
class Environment:
    """A distant lat-long environment: ``file`` (an embedded panorama's name, or with ``path``
    a resolved file), ``procedural``, or ``array`` (an in-memory float32 (H, W, 3) lat-long
    image in Mitsuba's convention, see :meth:`from_array`); then rotated
    (:func:`rotation_matrix`) and scaled."""

    file: str | None = panoramas.DEFAULT
    path: Path | None = None  # the resolved file, None for embedded / procedural / array
    procedural: ProceduralSky | None = None
    rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scale: float = 1.0
    array: npt.NDArray[np.float32] | None = field(default=None, repr=False)
    #: The image :meth:`image` last loaded and its :meth:`core_image`, under the state of
    #: its source (see there).
    _loaded: dict[Any, tuple[npt.NDArray[np.float32], Any]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    def __getstate__(self) -> dict[str, Any]:
        # Pickled (to a Dask worker, a process pool) without the loaded image: the receiver
        # loads its own on first use.
        state = dict(self.__dict__)
        state["_loaded"] = {}
        return state

    @classmethod
    def from_array(cls, image: npt.ArrayLike, name: str = "array") -> Environment:
        """An environment of the lat-long ``image`` (float32 (H, W, 3), cleaned by the policy
        of :func:`spheremap.panoramas.clean`: NaN/Inf raise, negatives are clamped)."""
        img = np.asarray(image)
        if img.ndim != 3 or img.shape[2] != 3 or img.shape[0] < 2 or img.shape[1] < 2:
            raise ValueError(f"an environment image is (H, W, 3) with H, W >= 2, got {img.shape}")
        clean, _ = panoramas.clean(img.astype(np.float32, copy=False), name, quiet=True)
        if np.shares_memory(clean, img):
            clean = clean.copy()  # the scene owns its image: later edits of img cannot leak in
        clean.setflags(write=False)
        return cls(file=name, array=clean)

    @property
    def name(self) -> str:
        """A short name: the embedded panorama's, the file's stem, or the procedural kind."""
        if self.procedural is not None:
            return self.procedural.kind
        if self.path is not None:
            return self.path.stem
        return str(self.file)

    def image(self, quiet: bool = True) -> npt.NDArray[np.float32]:
        """The lat-long image both renderers use, ``scale`` applied (float32 (H, W, 3), finite,
        negatives clamped by :func:`spheremap.panoramas.clean`, with a warning unless
        ``quiet``).

        A file or procedural sky is loaded once per environment and kept, read-only (every
        render of a scene would otherwise read its panorama again, a map method twice): keyed
        by the file's path, modification time and size, so a file changed on disk is read
        again and the image is always the file's. ``quiet=False`` reads it anew (to warn)."""
        return self._load(quiet)[0]

    def core_image(self) -> npt.NDArray[np.float32] | _core.EnvMap:
        """:meth:`image` in the form the core's functions take best (their ``env``): for a
        kept image (a file or procedural sky, 2:1) the lat-long ``_core.EnvMap`` that holds
        it (:meth:`image` is a read-only view of its buffer), which cannot change, so the core
        checks its values once and keeps the answer instead of reading the whole panorama on
        every call (``src/bindings/mod.rs``, ``EnvArg``); otherwise the array itself, checked
        on every call. The same values either way."""
        return self._load(True)[1]

    def _load(self, quiet: bool) -> tuple[npt.NDArray[np.float32], Any]:
        key = self._source_key() if quiet else None
        if key is not None and key in self._loaded:
            return self._loaded[key]
        img = self._read(quiet)
        if key is None:
            return img, img
        entry: tuple[npt.NDArray[np.float32], Any]
        if img.shape[1] == 2 * img.shape[0]:
            kept = _core.EnvMap("latlong_mitsuba", img)
            entry = (kept.faces[0], kept)
        else:
            img.setflags(write=False)
            entry = (img, img)
        self._loaded.clear()
        self._loaded[key] = entry
        return entry

    def _source_key(self) -> tuple[Any, ...] | None:
        """What identifies the loaded image: None for an array (no loading to save)."""
        if self.array is not None:
            return None
        if self.procedural is not None:
            return ("procedural",)  # frozen parameters: the same sky every time
        path = self.path if self.path is not None else panoramas.DATA / f"{self.file}.exr"
        try:
            st = path.stat()
        except OSError:
            return None  # reading it says what is wrong
        return (str(path), st.st_mtime_ns, st.st_size)

    def _read(self, quiet: bool) -> npt.NDArray[np.float32]:
        if self.array is not None:
            img = self.array
        elif self.procedural is not None:
            img = self.procedural.image()
        elif self.path is not None:
            img = panoramas.load_environment(self.path, quiet=quiet).image
        else:
            img = panoramas.embedded(str(self.file), quiet=quiet).image
        if self.scale != 1.0:
            img = img * np.float32(self.scale)
        return np.ascontiguousarray(img, dtype=np.float32)

    def rotation_matrix(self) -> npt.NDArray[np.float64]:
        return rotation_matrix(self.rotation)

    @property
    def rotated(self) -> bool:
        return any(a != 0.0 for a in self.rotation)


@dataclass(frozen=True)
class Material:
    """An object's material (``kind`` in :data:`MATERIALS`), the same for both renderers:

    - ``mirror``: a perfect mirror (Mitsuba's ``conductor``, ``material = "none"``:
      reflectance 1);
    - ``roughconductor``: Mitsuba's ``roughconductor`` with ``material = "none"`` (Fresnel 1),
      ``distribution`` GGX or Beckmann of width ``alpha`` in (0, 1] in Mitsuba's convention
      (the distribution's own parameter, no roughness² remapping; written once in
      ``src/math/microfacet.rs``);
    - ``diffuse``: Lambertian of reflectance ``color`` (each in [0, 1]);
    - ``matcap``: a lit-sphere image (``file``, an EXR ``layer`` or None) used as the material,
      indexed by the eye-space normal (the core and GL draw it; Mitsuba has no such material).
    """

    kind: str = "mirror"
    color: tuple[float, float, float] = (0.5, 0.5, 0.5)  # diffuse reflectance
    #: Mitsuba's own default for ``roughconductor``.
    alpha: float = 0.1
    distribution: str = "ggx"
    file: Path | None = None
    layer: str | None = None

    @property
    def is_mirror(self) -> bool:
        return self.kind == "mirror"

    @property
    def is_rough(self) -> bool:
        return self.kind == "roughconductor"

    @property
    def is_diffuse(self) -> bool:
        return self.kind == "diffuse"

    @property
    def is_matcap(self) -> bool:
        return self.kind == "matcap"

    @property
    def reflectance_one(self) -> bool:
        """Mirror and rough conductor: reflectance (Fresnel) 1, so bounces lose no energy to
        absorption (``derived_depths`` counts them as mirror bounces)."""
        return self.kind in ("mirror", "roughconductor")

    @property
    def stochastic(self) -> bool:
        """Rendering it needs many rays per pixel (its lobe is not a delta)."""
        return self.kind in ("roughconductor", "diffuse")

    def core(self) -> dict[str, Any]:
        """The material as the core's renders take it (``_core.render_glossy``)."""
        if self.is_rough:
            return {
                "type": "roughconductor",
                "alpha": self.alpha,
                "distribution": self.distribution,
            }
        if self.is_diffuse:
            return {"type": "diffuse", "color": list(self.color)}
        if self.is_mirror:
            return {"type": "mirror"}
        raise ValueError("a matcap is a lookup, not a BSDF: it has no core material")

    def matcap_image(self) -> npt.NDArray[np.float32]:
        """A matcap material's lit-sphere image (float32 (N, N, 3), ``layer`` selected),
        cleaned by the environments' policy (:func:`spheremap.panoramas.clean`: NaN/Inf raise,
        negatives, e.g. from lossy DWA compression, are clamped to 0). ValueError for a
        non-square image, a missing layer (:class:`spheremap.BadFileError`) or no matcap."""
        from spheremap.imageio import read_image

        if not self.is_matcap or self.file is None:
            raise ValueError(f"a {self.kind} material has no matcap image")
        img = read_image(self.file, self.layer)
        if img.shape[0] != img.shape[1]:
            raise ValueError(
                f"{self.file.name}: a matcap is square (a lit sphere), got "
                f"{img.shape[1]}x{img.shape[0]}"
            )
        clean, _ = panoramas.clean(img, self.file.name, quiet=True)
        return clean

    def label(self) -> str:
        """A short description: ``GGX α=0.2``, ``diffuse (0.5, 0.5, 0.5)``, ``mirror``."""
        if self.is_rough:
            return f"{'GGX' if self.distribution == 'ggx' else 'Beckmann'} α={self.alpha:g}"
        if self.is_diffuse:
            return "diffuse (" + ", ".join(f"{c:g}" for c in self.color) + ")"
        if self.is_matcap:
            name = self.file.name if self.file is not None else "?"
            return f"matcap {name}" + (f" [{self.layer}]" if self.layer else "")
        return "mirror"


@dataclass(frozen=True, eq=False)
class SceneObject:
    """One object. ``kind`` "sphere" (analytic: ``center``, ``radius``), "mesh" (``path``: an
    OBJ or PLY file, or ``arrays``: an in-memory mesh dict of ``positions``, ``normals``,
    ``faces`` as :func:`spheremap.make_mesh` returns it, see :meth:`from_mesh`) or
    "generated" (``generator`` in :data:`GENERATORS`, ``params``); meshes and generated
    shapes are placed by ``to_world = T · R · S``."""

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
    arrays: dict[str, Any] | None = field(default=None, repr=False, compare=False)

    @classmethod
    def from_mesh(
        cls, mesh: dict[str, Any], name: str = "mesh", material: Material | None = None
    ) -> SceneObject:
        """A mesh object of the in-memory ``mesh`` (a dict of :func:`spheremap.load_mesh`,
        :func:`spheremap.generate_mesh` or :func:`spheremap.make_mesh`: world-space
        ``positions``, ``normals``, ``faces``), put through the core's mesh gate."""
        gated = dict(_core.make_mesh(mesh["positions"], mesh.get("normals"), mesh["faces"]))
        for key in ("normals_computed", "skipped_degenerate", "skipped_non_finite"):
            gated[key] = max(gated.get(key, 0), mesh.get(key, 0))
        return cls("mesh", name, material or Material(), arrays=gated)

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
    #: k (k x k points a texel) or "footprint" (src/envmap/convert/footprint.rs; the
    #: panorama route only).
    samples: int | str = 4
    cube_size: int = 128
    #: Where the camera stood when the sphere map was made (looking at the mirror object,
    #: +Y up), for the view-dependence methods ``spheremap-stale`` / ``-eyelocked``; ``None``:
    #: the scene's own camera (the map is up to date).
    map_from: tuple[float, float, float] | None = None
    #: The texgen of ``spheremap-pixel`` and ``spheremap-vertex`` (:data:`TEXGENS`).
    texgen: str = "stable"
    #: Rough and diffuse objects: how the map is prefiltered (:data:`PREFILTERS`).
    prefilter: str = "direction"
    #: Method ``matcap``: who builds the lit sphere (:data:`MATCAP_BUILDS`).
    matcap: str = "prefilter"


@dataclass(frozen=True)
class Reference:
    seed: int = 0
    passes: int = 4
    max_depth: int = 2
    rr_depth: int = 2


@dataclass(frozen=True, eq=False)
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
        return SceneError(file, locate(self.source, key), dotted(key), message)

    @classmethod
    def mirror_sphere(
        cls,
        environment: str | Path | Environment = panoramas.DEFAULT,
        *,
        name: str | None = None,
        center: tuple[float, float, float] = (0.0, 0.0, 0.0),
        radius: float = 1.0,
        **camera: Any,
    ) -> Scene:
        """The default scene: one perfect mirror sphere (``center``, ``radius``) in a distant
        ``environment`` (an embedded panorama's name, a lat-long image file, or an
        :class:`Environment`), seen by the default :class:`Camera` with ``camera``'s fields
        changed (e.g. ``width=512, height=512``). Named ``mirror-<environment>`` unless
        ``name`` is given."""
        if isinstance(environment, Environment):
            env = environment
        elif str(environment) in panoramas.EMBEDDED:
            env = Environment(file=str(environment))
        else:
            p = Path(environment).resolve()
            panoramas.load_environment(p, quiet=True)  # a clear error now, not at render time
            env = Environment(file=str(environment), path=p)
        unknown = set(camera) - set(Camera.__dataclass_fields__)
        if unknown:
            raise TypeError(f"mirror_sphere: unknown camera field(s) {sorted(unknown)}")
        cam = replace(Camera(), **camera)
        obj = SceneObject("sphere", "mirror", Material(), center=center, radius=radius)
        return cls(
            name=name or f"mirror-{env.name}",
            path=None,
            camera=cam,
            environment=env,
            objects=(obj,),
            approximation=Approximation(),
            reference=Reference(),
        )

    def with_camera(self, **changes: Any) -> Scene:
        """This scene with some camera fields changed."""
        return replace(self, camera=replace(self.camera, **changes))

    @property
    def delta_only(self) -> bool:
        """Only mirrors and the environment: pixel-centre renders are exact, not stochastic."""
        return all(o.material.is_mirror for o in self.objects)

    @property
    def stochastic(self) -> bool:
        """Some object is rough or diffuse: renders need many rays per pixel."""
        return any(o.material.stochastic for o in self.objects)

    @property
    def distant_only(self) -> bool:
        """One convex mirror alone in the environment: its sphere map is the panorama's."""
        return len(self.objects) == 1 and self.objects[0].material.is_mirror

    def mirror_index(self) -> int:
        """The index of the object the approximation is about (whose sphere map, prefiltered
        map or matcap shades it): the first mirror, rough conductor or matcap; in a scene of
        diffuse objects only, the first object. A SceneError-free ValueError if there is
        none."""
        for i, o in enumerate(self.objects):
            if not o.material.is_diffuse:
                return i
        if self.objects:
            return 0
        raise ValueError(f"scene {self.name!r} has no object")

    @property
    def material(self) -> Material:
        """The material of the object under test (:meth:`mirror_index`)."""
        return self.objects[self.mirror_index()].material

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
    environment. Mirror bounces (mirrors and rough conductors, whose reflectance is 1 too): 0
    without mirrors; 1 for a single convex mirror (its reflected ray cannot meet it again);
    :data:`MIRROR_CHAIN` when a mirror is not convex (torus, bowl, a mesh file) or there are
    several mirrors, or a mirror beside diffuse objects (paths can alternate). Diffuse bounces:
    0 without diffuse objects, else the ``n`` with ``a^(n-1) <= DIFFUSE_TAIL`` for the largest
    diffuse albedo ``a`` (the light left after ``n`` bounces relative to one bounce), at least
    1. ``rr_depth = max_depth`` always, so
    Russian roulette never starts: mirror paths stay deterministic and unbiased (with the
    default ``rr_depth = 5`` and a non-jittered sampler deep paths come out biased).
    """
    # Rough conductors (Fresnel 1) count as mirrors; a matcap is not drawn by Mitsuba.
    mirrors = [o for o in objects if o.material.reflectance_one]
    diffuse = [o for o in objects if o.material.is_diffuse]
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
