"""Ground truth from Mitsuba 3: mirror-sphere renders and exact envmap lookups.

Everything here is the *reference* side of the harness: Mitsuba ray traces a perfect mirror
sphere in a distant lat-long environment, and :func:`envmap_eval` evaluates Mitsuba's own
``envmap`` emitter at arbitrary directions (used to pin the lat-long convention of the Rust
core). See ``docs/mitsuba.md`` for the verified facts this module relies on.

Mitsuba is optional for the package: it is imported lazily, inside the functions, so the
Rust-only parts of ``spheremap`` work without it. A missing install raises
:class:`MitsubaUnavailable`.

Variant choice (:func:`choose_variant`): ``llvm_ad_rgb`` is ~8x faster and vectorised, but
with a libLLVM older than 16 the *process aborts* (an uncatchable ``LLVM ERROR``). So the
LLVM variant is only used when a libLLVM >= 16 is found and a probe render in a
*subprocess* succeeds with it; otherwise ``scalar_rgb`` is used, with a warning.
``SPHEREMAP_VARIANT`` forces a variant.

Conventions (Mitsuba's, verified): the environment is a float32 ``(H, W, 3)`` linear-RGB
lat-long image, row 0 at the top (+Y); ``u = 0`` (the seam) is -Z, ``u = 0.25`` is +X, the
image centre is +Z; ``d(u, v) = (sin 2pi u sin pi v, cos pi v, -cos 2pi u sin pi v)``.
"""

from __future__ import annotations

import functools
import glob
import importlib
import importlib.util
import os
import re
import subprocess
import sys
import sysconfig
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "LLVM_VARIANT",
    "MIN_LLVM_MAJOR",
    "NEAR_CLIP",
    "SCALAR_VARIANT",
    "MitsubaUnavailable",
    "RenderResult",
    "VariantFallbackWarning",
    "choose_variant",
    "envmap_eval",
    "find_libllvm",
    "mitsuba_info",
    "render_mirror",
    "render_mirror_mesh",
    "render_mirror_sphere",
]

LLVM_VARIANT = "llvm_ad_rgb"
SCALAR_VARIANT = "scalar_rgb"
#: Oldest LLVM that Dr.Jit 1.x's LLVM backend survives (14/15 abort the process).
MIN_LLVM_MAJOR = 16
#: Forces a Mitsuba variant (e.g. ``scalar_rgb``), skipping the automatic choice.
VARIANT_ENV = "SPHEREMAP_VARIANT"
#: Dr.Jit reads this when its LLVM backend starts.
LIBLLVM_ENV = "DRJIT_LIBLLVM_PATH"
#: Seconds the subprocess probe may take (a cold LLVM JIT on 2 cores takes a few).
PROBE_TIMEOUT_S = 120.0

Vec3 = Sequence[float] | npt.NDArray[np.floating[Any]]


class MitsubaUnavailable(RuntimeError):
    """Mitsuba 3 (the ground-truth renderer) cannot be imported."""


class VariantFallbackWarning(UserWarning):
    """The fast ``llvm_ad_rgb`` variant is unusable here; ``scalar_rgb`` is used instead."""


# --------------------------------------------------------------------------------------------
# Importing Mitsuba and choosing a variant
# --------------------------------------------------------------------------------------------

_INSTALL_ADVICE = (
    "Mitsuba 3 is needed for the ground-truth renders (spheremap.reference). Install it with "
    "`pip install 'spheremap[reference]'` or `pip install mitsuba` (it brings drjit); "
    "the Rust-only parts of spheremap work without it."
)


def _import_mitsuba() -> ModuleType:
    """Import mitsuba (no variant set), or raise :class:`MitsubaUnavailable`."""
    if importlib.util.find_spec("mitsuba") is None:
        raise MitsubaUnavailable(_INSTALL_ADVICE)
    try:
        return importlib.import_module("mitsuba")
    except ImportError as exc:  # a broken install: a missing drjit, a bad wheel, ...
        raise MitsubaUnavailable(f"importing mitsuba failed ({exc}). {_INSTALL_ADVICE}") from exc


_LLVM_NAME = re.compile(r"^libLLVM(?:-(\d+)|\.so\.(\d+)|\.(\d+)\.dylib)")
_LLVM_DIR = re.compile(r"llvm[-@]?(\d+)")


def _llvm_major(path: str) -> int | None:
    """LLVM major version from a library path (file name, link target, or ``llvm-N`` dir)."""
    for candidate in (path, os.path.realpath(path)):
        match = _LLVM_NAME.match(os.path.basename(candidate))
        if match:
            return int(next(g for g in match.groups() if g is not None))
    for candidate in (path, os.path.realpath(path)):
        match = _LLVM_DIR.search(os.path.dirname(candidate))
        if match:
            return int(match.group(1))
    return None


def _llvm_search_dirs() -> list[str]:
    dirs = [d for d in os.environ.get("LD_LIBRARY_PATH", "").split(os.pathsep) if d]
    dirs.append(os.path.join(sys.prefix, "lib"))  # conda environments ship libLLVM here
    multiarch = sysconfig.get_config_var("MULTIARCH")
    if multiarch:
        dirs.append(f"/usr/lib/{multiarch}")
    dirs += ["/usr/lib64", "/usr/lib", "/usr/local/lib"]
    dirs += sorted(glob.glob("/usr/lib/llvm-*/lib"), reverse=True)
    dirs += sorted(glob.glob("/usr/lib64/llvm*/lib*"), reverse=True)
    dirs += ["/opt/homebrew/opt/llvm/lib", "/usr/local/opt/llvm/lib"]
    return dirs


def _libllvm_candidates() -> list[tuple[int, str]]:
    """``(major, path)`` of every shared libLLVM found, one path per major, newest first."""
    best: dict[int, str] = {}
    patterns = ("libLLVM.so*", "libLLVM-*.so*", "libLLVM*.dylib")
    for directory in _llvm_search_dirs():
        for pattern in patterns:
            for path in sorted(glob.glob(os.path.join(directory, pattern))):
                major = _llvm_major(path)
                if major is not None and os.path.isfile(path):
                    best.setdefault(major, path)  # first hit per major wins (search order)
    return sorted(best.items(), reverse=True)


def find_libllvm(min_major: int = MIN_LLVM_MAJOR) -> str | None:
    """Path of the newest shared libLLVM with major version >= ``min_major``, or None.

    An existing ``DRJIT_LIBLLVM_PATH`` is honoured as is (it is the user's choice; the probe
    in :func:`choose_variant` decides whether it works).
    """
    explicit = os.environ.get(LIBLLVM_ENV)
    if explicit:
        return explicit
    for major, path in _libllvm_candidates():
        if major >= min_major:
            return path
    return None


# The probe renders the real kind of scene (envmap + mirror sphere through aov/path), tiny.
_PROBE_SCRIPT = """
import sys
import mitsuba as mi
if sys.argv[1] not in mi.variants():
    sys.exit(f"variant {sys.argv[1]!r} is not in this Mitsuba build")
mi.set_variant(sys.argv[1])
import numpy as np
env = np.full((4, 8, 3), 0.5, dtype=np.float32)
scene = mi.load_dict({
    "type": "scene",
    "integrator": {"type": "aov", "aovs": "nn:sh_normal",
                   "img": {"type": "path", "max_depth": 2}},
    "sensor": {"type": "perspective", "fov": 40.0,
               "to_world": mi.ScalarTransform4f().look_at(
                   origin=[0, 0, 5], target=[0, 0, 0], up=[0, 1, 0]),
               "film": {"type": "hdrfilm", "width": 8, "height": 8,
                        "rfilter": {"type": "box"}},
               "sampler": {"type": "stratified", "sample_count": 1, "jitter": False}},
    "env": {"type": "envmap", "bitmap": mi.Bitmap(env)},
    "sphere": {"type": "sphere", "bsdf": {"type": "conductor"}},
})
img = np.array(mi.render(scene))
assert img.shape == (8, 8, 6), img.shape
assert np.allclose(img[..., :3], 0.5, atol=1e-3), img[..., :3]
print("SPHEREMAP_PROBE_OK")
"""


def _probe(variant: str, libllvm: str | None) -> tuple[bool, str]:
    """Render a tiny scene with ``variant`` in a subprocess: (ok, why-not)."""
    env = dict(os.environ)
    if libllvm is not None:
        env[LIBLLVM_ENV] = libllvm
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE_SCRIPT, variant],
            env=env,
            capture_output=True,
            text=True,
            timeout=PROBE_TIMEOUT_S,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"the probe did not run to the end ({exc})"
    if proc.returncode == 0 and "SPHEREMAP_PROBE_OK" in proc.stdout:
        return True, ""
    lines = (proc.stderr or proc.stdout).strip().splitlines()
    # An LLVM abort prints "LLVM ERROR: ..." followed by a long DAG dump: quote that line.
    fatal = [line.strip() for line in lines if "LLVM ERROR" in line][:1]
    detail = " | ".join(fatal or lines[-3:])
    return False, f"the probe exited with status {proc.returncode}: {detail}"


def _fallback(reason: str) -> tuple[str, str | None]:
    mi = _import_mitsuba()
    if SCALAR_VARIANT not in mi.variants():
        raise MitsubaUnavailable(f"this Mitsuba build has no {SCALAR_VARIANT!r} variant either")
    warnings.warn(
        f"spheremap.reference: using {SCALAR_VARIANT} (slow) instead of {LLVM_VARIANT}, "
        f"because {reason}. Install libLLVM >= {MIN_LLVM_MAJOR} (e.g. Debian/Ubuntu "
        f"`apt install libllvm19`) or point {LIBLLVM_ENV} at one.",
        VariantFallbackWarning,
        stacklevel=4,
    )
    return SCALAR_VARIANT, None


@functools.cache
def _variant_and_llvm() -> tuple[str, str | None]:
    # Dr.Jit loads libLLVM when it is *imported*, so nothing here imports mitsuba/drjit in
    # this process before DRJIT_LIBLLVM_PATH is settled; the LLVM checks run in subprocesses.
    if importlib.util.find_spec("mitsuba") is None:
        raise MitsubaUnavailable(_INSTALL_ADVICE)
    forced = os.environ.get(VARIANT_ENV, "").strip()
    if forced and not forced.startswith("llvm_"):
        available = _import_mitsuba().variants()
        if forced not in available:
            raise ValueError(
                f"{VARIANT_ENV}={forced!r} is not a variant of this Mitsuba build "
                f"(available: {', '.join(sorted(available))})"
            )
        return forced, None

    variant = forced or LLVM_VARIANT
    explicit = os.environ.get(LIBLLVM_ENV) or None
    candidates: list[str | None]
    if "drjit" in sys.modules:
        # Too late to choose: Dr.Jit has loaded whatever it found. Probe that same choice.
        candidates, settable = [explicit], False
        context = "drjit was imported before spheremap.reference chose a libLLVM, and "
    elif explicit:
        candidates, settable, context = [explicit], False, f"{LIBLLVM_ENV}={explicit} and "
    else:
        found = _libllvm_candidates()
        candidates = [path for major, path in found if major >= MIN_LLVM_MAJOR]
        settable, context = True, ""
        if not candidates:
            seen = ", ".join(f"{major} ({path})" for major, path in found) or "none"
            reason = f"no libLLVM >= {MIN_LLVM_MAJOR} was found (found: {seen})"
            if forced:
                raise RuntimeError(f"{VARIANT_ENV}={forced!r} cannot work here: {reason}")
            return _fallback(reason)

    failures = []
    for path in candidates:
        ok, why = _probe(variant, path)
        if ok:
            if settable and path is not None:
                os.environ[LIBLLVM_ENV] = path  # read by Dr.Jit when mitsuba is imported
            return variant, path
        failures.append(f"{path or 'the default libLLVM'}: {why}")
    reason = context + "the probe render failed with " + "; ".join(failures)
    if forced:  # forced: fail loudly rather than fall back behind the user's back
        raise RuntimeError(f"{VARIANT_ENV}={forced!r} does not work here: {reason}")
    return _fallback(reason)


def choose_variant() -> str:
    """The Mitsuba variant the reference uses in this process (chosen once, then cached).

    ``SPHEREMAP_VARIANT`` forces one (an LLVM one is still probed, and a failure raises).
    Otherwise ``llvm_ad_rgb`` if a libLLVM >= 16 is found and a probe render in a subprocess
    works with it (then ``DRJIT_LIBLLVM_PATH`` is set in this process), else ``scalar_rgb``
    with a :class:`VariantFallbackWarning` saying why.

    Dr.Jit loads libLLVM when it is imported, so call this (or any function of this module)
    before anything in the process imports mitsuba or drjit; if they came first, the library
    Dr.Jit already loaded is probed instead, and a failure falls back the same way.
    """
    return _variant_and_llvm()[0]


def _mitsuba() -> ModuleType:
    """mitsuba, with the chosen variant set (re-set if other code changed it)."""
    variant = choose_variant()
    mi = _import_mitsuba()
    if mi.variant() != variant:
        mi.set_variant(variant)
    return mi


def _loaded_libllvm() -> str | None:
    """The libLLVM this process has mapped (Linux: /proc/self/maps), or None."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as maps:
            for line in maps:
                path = line.rsplit(maxsplit=1)[-1] if line.strip() else ""
                if os.path.basename(path).startswith("libLLVM"):
                    return path
    except OSError:
        pass
    return None


def mitsuba_info() -> dict[str, Any]:
    """Versions, variant and libLLVM (path and version, None without LLVM) of the reference."""
    mi = _mitsuba()
    dr = importlib.import_module("drjit")
    variant, libllvm = _variant_and_llvm()
    uses_llvm = variant.startswith("llvm_")
    return {
        "mitsuba": mi.__version__,
        "drjit": dr.__version__,
        "variant": variant,
        "libllvm": (_loaded_libllvm() or libllvm) if uses_llvm else None,
        "llvm_version": ".".join(map(str, dr.detail.llvm_version())) if uses_llvm else None,
    }


# --------------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------------


def _check_env(env: Any) -> npt.NDArray[np.float32]:
    if not isinstance(env, np.ndarray):
        raise TypeError(f"env must be a numpy float32 array of shape (H, W, 3), got {type(env)}")
    if env.dtype != np.float32:
        # A uint8 array would be taken as sRGB and decoded by mi.Bitmap; float64 would be
        # silently rounded. Both are caller mistakes worth an error.
        raise TypeError(f"env must be float32 (linear RGB), got dtype {env.dtype}")
    if env.ndim != 3 or env.shape[2] != 3:
        raise ValueError(f"env must have shape (H, W, 3), got shape {env.shape}")
    if env.shape[0] < 2 or env.shape[1] < 2:
        raise ValueError(f"env must be at least 2x2 texels, got shape {env.shape}")
    if not np.isfinite(env).all():
        raise ValueError(f"env has {int((~np.isfinite(env)).sum())} non-finite values")
    return np.ascontiguousarray(env)


def _vec3(name: str, value: Vec3) -> list[float]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return [float(x) for x in arr]


def _envmap_emitter(mi: ModuleType, env: npt.NDArray[np.float32]) -> Any:
    return {"type": "envmap", "bitmap": mi.Bitmap(env)}


# --------------------------------------------------------------------------------------------
# Reference render
# --------------------------------------------------------------------------------------------


#: Mitsuba's ``perspective`` sensor's default ``near_clip`` (scene units), used as is here.
NEAR_CLIP = 1e-2


@dataclass(frozen=True, eq=False)
class RenderResult:
    """A Mitsuba render of a mirror object (sphere or mesh).

    ``mask`` is True where the pixel's rays hit the object (with ``spp == 1``: the pixel
    centre's ray; with more, any of them). ``time_s`` is the wall time of ``mi.render`` up to
    the finished, synchronised result (Dr.Jit's tracing/JIT of the first render in a process
    included; render twice to time a warm kernel); ``build_s`` is the scene build.
    ``depth`` is the ``aov`` integrator's ``depth`` (pixel-averaged like the image): ``si.t``
    of the camera ray, which Mitsuba's ``perspective`` sensor starts on the near-clip plane
    (:data:`NEAR_CLIP` / cos of the angle to the view axis from the eye), 0 on misses.
    """

    image: npt.NDArray[np.float32]
    mask: npt.NDArray[np.bool_]
    depth: npt.NDArray[np.float32]
    variant: str
    spp: int
    time_s: float
    build_s: float


def _check_camera(
    origin: Vec3, target: Vec3, up: Vec3, fov: float, width: int, height: int, spp: int
) -> tuple[list[float], list[float], list[float]]:
    origin_l, target_l, up_l = _vec3("origin", origin), _vec3("target", target), _vec3("up", up)
    forward = np.subtract(target_l, origin_l)
    if np.linalg.norm(forward) == 0.0:
        raise ValueError("origin and target coincide")
    if np.linalg.norm(np.cross(forward, up_l)) <= 1e-9 * np.linalg.norm(forward) * np.linalg.norm(
        up_l
    ):
        raise ValueError(f"up {up_l} is zero or parallel to the view direction {list(forward)}")
    if not 0.0 < fov < 180.0:
        raise ValueError(f"fov must be in (0, 180) degrees, got {fov}")
    for name, n in (("width", width), ("height", height), ("spp", spp)):
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"{name} must be a positive integer, got {n!r}")
    return origin_l, target_l, up_l


def render_mirror(
    env: npt.NDArray[np.float32],
    shape: Any,
    *,
    origin: Vec3,
    target: Vec3,
    up: Vec3 = (0.0, 1.0, 0.0),
    fov: float = 40.0,
    width: int = 256,
    height: int = 256,
    spp: int = 1,
    seed: int = 0,
) -> RenderResult:
    """Ray trace one mirror object in the lat-long environment ``env`` with Mitsuba.

    ``shape`` is a Mitsuba shape: a ``load_dict`` dict or an instantiated shape (e.g. an
    ``mi.Mesh`` from :func:`spheremap.mitsuba_mesh.mitsuba_mesh`); give it a mirror
    ``conductor`` bsdf (material ``none``: reflectance exactly 1) to match the core renderer.
    Camera: ``perspective`` looking from ``origin`` at ``target``, ``fov`` degrees along x,
    film row 0 at the top, box filter. ``spp == 1`` traces exactly one ray through each pixel
    centre (non-jittered stratified sampler): the reference to compare exact renders with.
    ``spp > 1`` jitters ``spp`` rays over each pixel (``independent`` sampler, ``seed``).
    Lit only by the environment; ``path`` with ``max_depth = 2`` (camera -> mirror ->
    environment: one bounce, so a reflected ray that hits the object again is black, as in the
    core's ``exact``) inside an ``aov`` integrator whose shading-normal channel gives the hit
    mask.
    """
    env = _check_env(env)
    origin_l, target_l, up_l = _check_camera(origin, target, up, fov, width, height, spp)

    mi = _mitsuba()
    dr = importlib.import_module("drjit")
    if spp == 1:
        sampler = {"type": "stratified", "sample_count": 1, "jitter": False}
    else:
        sampler = {"type": "independent", "sample_count": int(spp), "seed": int(seed)}

    t0 = time.perf_counter()
    scene = mi.load_dict(
        {
            "type": "scene",
            "integrator": {
                "type": "aov",
                "aovs": "nn:sh_normal,dd:depth",
                "img": {"type": "path", "max_depth": 2},
            },
            "sensor": {
                "type": "perspective",
                "fov": float(fov),
                "fov_axis": "x",
                "to_world": mi.ScalarTransform4f().look_at(
                    origin=origin_l, target=target_l, up=up_l
                ),
                "film": {
                    "type": "hdrfilm",
                    "width": int(width),
                    "height": int(height),
                    "rfilter": {"type": "box"},
                    "pixel_format": "rgb",
                },
                "sampler": sampler,
            },
            "env": _envmap_emitter(mi, env),
            "object": shape,
        }
    )
    build_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    tensor = mi.render(scene, spp=int(spp), seed=int(seed))
    dr.eval(tensor)
    dr.sync_thread()
    time_s = time.perf_counter() - t0

    out = np.array(tensor, dtype=np.float32)
    # Channels of the aov integrator (checked by experiment): R, G, B of the nested 'path'
    # integrator, then nn.X, nn.Y, nn.Z (world shading normal, exactly 0 on misses), then the
    # depth: si.t of a camera ray that starts on the near-clip plane (0 on misses).
    if out.shape != (height, width, 7):
        raise RuntimeError(f"unexpected Mitsuba output shape {out.shape}")
    image = np.ascontiguousarray(out[..., :3])
    mask = np.any(out[..., 3:6] != 0.0, axis=-1)
    depth = np.ascontiguousarray(out[..., 6])
    return RenderResult(
        image=image,
        mask=mask,
        depth=depth,
        variant=mi.variant(),
        spp=int(spp),
        time_s=time_s,
        build_s=build_s,
    )


def render_mirror_sphere(
    env: npt.NDArray[np.float32],
    *,
    origin: Vec3,
    target: Vec3,
    up: Vec3 = (0.0, 1.0, 0.0),
    fov: float = 40.0,
    width: int = 256,
    height: int = 256,
    center: Vec3 = (0.0, 0.0, 0.0),
    radius: float = 1.0,
    spp: int = 1,
    seed: int = 0,
) -> RenderResult:
    """Ray trace a perfect mirror sphere (Mitsuba's analytic ``sphere``, ``conductor`` with
    reflectance exactly 1) in ``env`` with Mitsuba: :func:`render_mirror` of that shape."""
    center_l = _vec3("center", center)
    if not (radius > 0.0 and np.isfinite(radius)):
        raise ValueError(f"radius must be positive and finite, got {radius}")
    if np.linalg.norm(np.subtract(_vec3("origin", origin), center_l)) <= radius:
        raise ValueError("the camera is inside the sphere (a one-sided mirror renders black)")
    sphere = {
        "type": "sphere",
        "center": center_l,
        "radius": float(radius),
        "bsdf": {"type": "conductor"},  # material 'none': reflectance exactly 1
    }
    return render_mirror(
        env, sphere, origin=origin, target=target, up=up, fov=fov, width=width,
        height=height, spp=spp, seed=seed,
    )  # fmt: skip


def render_mirror_mesh(
    env: npt.NDArray[np.float32],
    mesh: dict[str, Any],
    *,
    origin: Vec3,
    target: Vec3,
    up: Vec3 = (0.0, 1.0, 0.0),
    fov: float = 40.0,
    width: int = 256,
    height: int = 256,
    spp: int = 1,
    seed: int = 0,
) -> RenderResult:
    """Ray trace a perfect mirror triangle mesh in ``env`` with Mitsuba: :func:`render_mirror`
    of the ``mi.Mesh`` (vertex normals, ``conductor``) that
    :func:`spheremap.mitsuba_mesh.mitsuba_mesh_from` builds from ``mesh``, a mesh dict of
    :func:`spheremap.generate_mesh`, :func:`spheremap.load_mesh` or
    :func:`spheremap.make_mesh` (it warns when the gate changed the mesh)."""
    from spheremap.mitsuba_mesh import mitsuba_mesh_from  # it imports this module

    shape = mitsuba_mesh_from(mesh)
    return render_mirror(
        env, shape, origin=origin, target=target, up=up, fov=fov, width=width,
        height=height, spp=spp, seed=seed,
    )  # fmt: skip


# --------------------------------------------------------------------------------------------
# Exact envmap lookups
# --------------------------------------------------------------------------------------------


def envmap_eval(env: npt.NDArray[np.float32], directions: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """Mitsuba's ``envmap`` emitter evaluated at world ``directions`` (..., 3) -> float32 (..., 3).

    The radiance the environment sends *towards* a point from direction ``d`` (what a ray
    with direction ``d`` that misses everything sees). Directions are normalised (in float64)
    first. Vectorised in ``llvm_ad_rgb``; in ``scalar_rgb`` a Python loop (~15-20 us per
    direction), so keep N small there.
    """
    env = _check_env(env)
    d = np.asarray(directions, dtype=np.float64)
    if d.ndim == 0 or d.shape[-1] != 3:
        raise ValueError(f"directions must have shape (..., 3), got {d.shape}")
    lead_shape = d.shape[:-1]
    d = d.reshape(-1, 3)
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    if not (np.isfinite(d).all() and (norm > 0.0).all()):
        raise ValueError("directions must be finite and non-zero")
    wi = np.ascontiguousarray((-d / norm).astype(np.float32))  # si.wi points away from the env

    mi = _mitsuba()
    dr = importlib.import_module("drjit")
    emitter = mi.load_dict(_envmap_emitter(mi, env))
    n = wi.shape[0]
    if n == 0:
        return np.zeros((*lead_shape, 3), dtype=np.float32)
    if mi.variant().startswith("scalar_"):
        out = np.empty((n, 3), dtype=np.float32)
        si = dr.zeros(mi.SurfaceInteraction3f)
        for i in range(n):
            si.wi = mi.Vector3f(wi[i])
            out[i] = emitter.eval(si)
    else:
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.wi = mi.Vector3f(np.ascontiguousarray(wi.T))
        out = np.array(emitter.eval(si), dtype=np.float32).T  # Color3f -> (3, N)
    return np.ascontiguousarray(out).reshape(*lead_shape, 3)
