"""The reference cache: Mitsuba ground truth of scenes, rendered once and kept on disk.

For a scene ``NAME`` the cache holds ``NAME.exr`` (the image), ``NAME.var.exr`` (the
per-sample variance, supersampled scenes only) and ``NAME.json`` (the manifest: Mitsuba/Dr.Jit
versions, variant, mode, spp, passes, seed, depths, sha256 of the scene file and of each
image, resolution, time taken). Images are written atomically by the core, the manifest last,
so a half-finished render reads as stale, never as fresh.

Where the cache is (:func:`default_root`, first that applies):

1. ``--references DIR`` on the command line / the ``root`` argument;
2. the environment variable ``SPHEREMAP_REFERENCES``;
3. in a source checkout (the package imported from ``python/spheremap`` of a clone), for a
   library scene: the repository's ``references/``, committed, so tests and the report read
   the same renders (a scene file of the user's never enters it: it takes 4.);
4. otherwise the user's cache folder, ``$XDG_CACHE_HOME/spheremap/references`` (default
   ``~/.cache/spheremap/references``). Never inside the installed package.

Library scenes (:mod:`spheremap.scene.library`) are cached under their name; a scene file of
the user's own under ``<stem>-<first 8 hex digits of its sha256>`` so two files of the same
name never share an entry.

Freshness: an entry is fresh when its scene file's hash, its images' hashes and this
machine's Mitsuba version and variant match the manifest. :func:`load_reference` never
renders: a missing or stale entry raises :class:`StaleReference` naming the command that
makes it (:data:`REGENERATE`). :func:`ensure_reference` renders a missing or stale entry
(printing what it does) — except in a committed cache (the checkout's), which is regenerated
only on purpose, with ``make references``.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap import _core
from spheremap._util.files import write_json
from spheremap.scene.library import LIBRARY, scene_names, scene_path
from spheremap.scene.model import Scene
from spheremap.scene.parse import load_scene

__all__ = [
    "ENV_VAR",
    "REGENERATE",
    "REPRODUCTION_PEAK",
    "CachedReference",
    "StaleReference",
    "checkout_root",
    "default_root",
    "ensure_reference",
    "entry_name",
    "generate",
    "is_committed",
    "load_reference",
    "regenerate",
    "reproduction_error",
]

#: The environment variable that names the cache folder.
ENV_VAR = "SPHEREMAP_REFERENCES"
REGENERATE = "spheremap references"
MANIFEST_VERSION = 2
#: How closely a committed reference is reproduced by a fresh render of its scene, as the
#: largest absolute difference over the brightest reference value compared
#: (:func:`reproduction_error`). Bitwise on the machine that rendered it. On another CPU
#: Dr.Jit's LLVM backend compiles for that CPU (other vector width, other multiply-add
#: fusion): ray directions move by a few float32 ulps and the bilinear lat-long weights with
#: them, which steep HDR texels make visible. Measured against the machine that rendered the
#: cache: on an AVX-512 Xeon at most 9.6e-5 (torus; hdri_sphere 1.8e-5, moved_camera 3.8e-5,
#: hdr_sun 7.8e-8), on an AVX2 AMD EPYC (no AVX-512) at most 3.0e-4 (torus; moved_camera
#: 5.9e-5, hdri_sphere 2.6e-5, lowpoly 1.8e-5, bowl 1.7e-5, hdr_sun 7.8e-8); 2x margin over
#: the larger. A wrong scene (camera nudged by 1e-3) exceeds it 37-fold (hdri_sphere, 0.022)
#: and 86-fold (moved_camera, 0.052).
REPRODUCTION_PEAK = 6e-4

Log = Callable[[str], None]


class StaleReference(RuntimeError):
    """A cached reference is missing or does not match its scene / this Mitsuba."""


def checkout_root() -> Path | None:
    """The repository's ``references/`` when the package runs from a source checkout (its
    ``pyproject.toml`` two folders above the package names the project), else None."""
    repo = Path(__file__).resolve().parents[3]
    py = repo / "pyproject.toml"
    try:
        ours = py.is_file() and 'name = "spheremap"' in py.read_text(encoding="utf-8")
    except OSError:
        ours = False
    return repo / "references" if ours and (repo / "references").is_dir() else None


def _user_cache() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "spheremap" / "references"


def default_root(scene: str | Path | None = None) -> Path:
    """The cache folder of ``scene`` (a library name or a scene file; None: the library's),
    see the module docs for the order."""
    explicit = os.environ.get(ENV_VAR)
    if explicit:
        return Path(explicit).expanduser()
    checkout = checkout_root()
    if checkout is not None and (scene is None or _is_library(_scene_file(scene))):
        return checkout
    return _user_cache()


def _is_library(file: Path) -> bool:
    return file.parent == LIBRARY.resolve()


def is_committed(root: Path) -> bool:
    """Whether ``root`` is the checkout's committed cache (regenerated only on purpose)."""
    c = checkout_root()
    return c is not None and c.resolve() == Path(root).resolve()


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def entry_name(scene_file: Path) -> str:
    """The cache entry of a scene file: a library scene's name, or ``<stem>-<hash8>``."""
    p = Path(scene_file).resolve()
    if p.parent == LIBRARY.resolve():
        return p.stem
    return f"{p.stem}-{sha256(p)[:8]}"


def reproduction_error(
    image: npt.ArrayLike, reference: npt.ArrayLike, region: npt.ArrayLike | None = None
) -> float:
    """max |image - reference| / max |reference| over ``region`` (a boolean mask of pixels,
    all pixels if None): what :data:`REPRODUCTION_PEAK` bounds. NaN anywhere raises."""
    a, b = np.asarray(image, dtype=np.float64), np.asarray(reference, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"shapes differ: {a.shape} vs {b.shape}")
    if region is not None:
        r = np.asarray(region, dtype=bool)
        a, b = a[r], b[r]
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("reproduction_error: non-finite values")
    peak = float(np.abs(b).max()) if b.size else 0.0
    if peak == 0.0:
        return 0.0 if np.array_equal(a, b) else float("inf")
    return float(np.abs(a - b).max()) / peak


@dataclass(frozen=True, eq=False)
class CachedReference:
    name: str
    scene: Scene
    image: npt.NDArray[np.float32]
    variance: npt.NDArray[np.float32] | None
    manifest: dict[str, Any]
    root: Path


def _scene_file(scene: str | Path) -> Path:
    """A library scene's file by name, or a scene file's path as given."""
    s = str(scene)
    if s.endswith(".toml") or Path(s).is_file():
        return Path(s).resolve()
    return scene_path(s)


def _command(name: str, root: Path) -> str:
    extra = "" if root == default_root(name) else f" --references {root}"
    return f"{REGENERATE} --scene {name}{extra}"


def _check(file: Path, root: Path, info: dict[str, Any] | None) -> dict[str, Any]:
    """The manifest of ``file``'s entry if fresh, else raises :class:`StaleReference`."""
    name = entry_name(file)
    manifest_path = root / f"{name}.json"
    arg = name if file.parent == LIBRARY.resolve() else str(file)
    fix = f"render it with `{_command(arg, root)}`" + (
        " (or `make references`)" if is_committed(root) else ""
    )
    if not manifest_path.is_file():
        raise StaleReference(f"reference {name!r} is missing ({manifest_path}); {fix}")
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise StaleReference(f"reference {name!r}: unreadable manifest ({e}); {fix}") from None
    if manifest.get("scene_sha256") != sha256(file):
        raise StaleReference(f"reference {name!r} is stale: {file} changed since; {fix}")
    for key, entry in manifest.get("images", {}).items():
        p = root / entry["path"]
        if not p.is_file() or sha256(p) != entry["sha256"]:
            raise StaleReference(
                f"reference {name!r}: {key} image {p} is missing or altered; {fix}"
            )
    if info is not None:
        for key in ("mitsuba", "variant"):
            if manifest.get(key) != info[key]:
                raise StaleReference(
                    f"reference {name!r} was made with {key} {manifest.get(key)!r}, this "
                    f"machine uses {info[key]!r}; {fix}"
                )
    return manifest


def load_reference(
    scene: str | Path, root: Path | None = None, *, check_mitsuba: bool = True
) -> CachedReference:
    """The cached reference of ``scene`` (a library scene's name or a scene file's path);
    raises :class:`StaleReference` (with the command that renders it) when missing or stale.
    ``check_mitsuba`` also requires this machine's Mitsuba version and variant (this chooses
    the variant, probing LLVM once per process)."""
    root = Path(root) if root is not None else default_root(scene)
    file = _scene_file(scene)
    info = None
    if check_mitsuba:
        from spheremap.mitsuba.variant import mitsuba_info

        info = mitsuba_info()
    manifest = _check(file, root, info)
    images = manifest["images"]
    variance = None
    if "variance" in images:
        variance = _core.read_exr(root / images["variance"]["path"])
    return CachedReference(
        name=entry_name(file),
        scene=load_scene(file),
        image=_core.read_exr(root / images["image"]["path"]),
        variance=variance,
        manifest=manifest,
        root=root,
    )


def generate(scene: str | Path, root: Path | None = None) -> dict[str, Any]:
    """Renders ``scene`` (a library name or a scene file) and writes its entry under ``root``
    (default :func:`default_root`); returns the manifest."""
    from spheremap.mitsuba.scene import render_ground_truth
    from spheremap.mitsuba.variant import mitsuba_info

    root = Path(root) if root is not None else default_root(scene)
    file = _scene_file(scene)
    name = entry_name(file)
    scene_hash = sha256(file)
    s = load_scene(file)
    info = mitsuba_info()
    t0 = time.perf_counter()
    truth = render_ground_truth(s)
    elapsed = time.perf_counter() - t0
    root.mkdir(parents=True, exist_ok=True)
    images = {"image": truth.image}
    if truth.variance is not None:
        images["variance"] = truth.variance
    entries = {}
    for key, img in images.items():
        p = root / (f"{name}.exr" if key == "image" else f"{name}.var.exr")
        _core.write_exr(p, img)
        entries[key] = {"path": p.name, "sha256": sha256(p)}
    manifest = {
        "manifest_version": MANIFEST_VERSION,
        "scene": name if file.parent == LIBRARY.resolve() else str(file),
        "scene_sha256": scene_hash,
        "mitsuba": info["mitsuba"],
        "drjit": info["drjit"],
        "variant": truth.variant,
        "llvm_version": info["llvm_version"],
        "mode": truth.mode,
        "spp": truth.spp,
        "passes": truth.passes,
        "seed": truth.seed,
        "max_depth": truth.max_depth,
        "rr_depth": truth.rr_depth,
        "width": s.camera.width,
        "height": s.camera.height,
        "time_s": round(elapsed, 3),
        "images": entries,
    }
    write_json(root / f"{name}.json", manifest, indent=2)
    return manifest


def ensure_reference(
    scene: str | Path, root: Path | None = None, log: Log = print
) -> CachedReference:
    """:func:`load_reference`, rendering the entry first when it is missing or stale (and
    saying so through ``log``), except in a committed cache, where a missing or stale entry
    raises :class:`StaleReference` as :func:`load_reference` does."""
    root = Path(root) if root is not None else default_root(scene)
    try:
        return load_reference(scene, root)
    except StaleReference as why:
        if is_committed(root):
            raise
        file = _scene_file(scene)
        # A scene that does not parse is that error (naming key and line), not a missing
        # reference announced first and then not rendered.
        load_scene(file)
        log(f"reference {entry_name(file)}: {why}".split("; render it")[0])
        t0 = time.perf_counter()
        m = generate(scene, root)
        log(
            f"  rendered it with Mitsuba ({m['variant']}, {m['mode']}, {m['spp']} spp x "
            f"{m['passes']} pass(es)) into {root} in {time.perf_counter() - t0:.1f} s"
        )
        return load_reference(scene, root)


def regenerate(
    names: list[str] | None = None,
    force: bool = False,
    root: Path | None = None,
    out: Log = print,
) -> dict[str, str]:
    """(Re)renders the references of ``names`` (library names or scene files; default every
    library scene) that are missing or stale (all of them with ``force``) into ``root``
    (default :func:`default_root`), printing progress and times. Returns name -> outcome
    ("fresh" or "generated")."""
    from spheremap.mitsuba.variant import mitsuba_info

    info = mitsuba_info()
    where = f"references in {root}" if root is not None else f"references in {default_root()}"
    out(f"Mitsuba {info['mitsuba']}, variant {info['variant']}; {where}")
    outcomes: dict[str, str] = {}
    t_all = time.perf_counter()
    for name in names or scene_names():
        file = _scene_file(name)
        load_scene(file)  # validates; SceneError names key and line
        key = entry_name(file)
        # A scene file of the user's goes to its own default (never the committed cache).
        r = Path(root) if root is not None else default_root(file)
        if r != (Path(root) if root is not None else default_root()):
            out(f"  {key}: a scene file of yours, cached in {r}")
        if not force:
            try:
                _check(file, r, info)
                outcomes[key] = "fresh"
                out(f"  {key}: fresh")
                continue
            except StaleReference:
                pass
        t0 = time.perf_counter()
        m = generate(file, r)
        outcomes[key] = "generated"
        out(
            f"  {key}: {m['mode']}, {m['width']}x{m['height']}, {m['spp']} spp x "
            f"{m['passes']} pass(es), depth {m['max_depth']}: {time.perf_counter() - t0:.2f} s"
        )
    out(f"total {time.perf_counter() - t_all:.2f} s")
    return outcomes
