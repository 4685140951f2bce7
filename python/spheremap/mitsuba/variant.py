"""Importing Mitsuba 3 and choosing its variant, safely.

Mitsuba is optional for the package (the ``reference`` extra): it is imported lazily, inside
the functions, so the Rust-only parts of ``spheremap`` work without it. A missing install
raises :class:`MitsubaUnavailable`. See ``docs/mitsuba.md`` for the verified facts this
package relies on.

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
import warnings
from types import ModuleType
from typing import Any

__all__ = [
    "LLVM_VARIANT",
    "MIN_LLVM_MAJOR",
    "SCALAR_VARIANT",
    "MitsubaUnavailable",
    "VariantFallbackWarning",
    "choose_variant",
    "find_libllvm",
    "mitsuba",
    "mitsuba_info",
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


class MitsubaUnavailable(RuntimeError):
    """Mitsuba 3 (the ground-truth renderer) cannot be imported."""


class VariantFallbackWarning(UserWarning):
    """The fast ``llvm_ad_rgb`` variant is unusable here; ``scalar_rgb`` is used instead."""


# --------------------------------------------------------------------------------------------
# Importing Mitsuba and choosing a variant
# --------------------------------------------------------------------------------------------

_INSTALL_ADVICE = (
    "Mitsuba 3 is needed for the ground-truth renders (spheremap.mitsuba). Install it with "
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
        f"spheremap.mitsuba: using {SCALAR_VARIANT} (slow) instead of {LLVM_VARIANT}, "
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
        context = "drjit was imported before spheremap.mitsuba chose a libLLVM, and "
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


def mitsuba() -> ModuleType:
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
    mi = mitsuba()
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
