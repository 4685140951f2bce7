"""The reference cache: Mitsuba ground truth of the scene library, committed under
``references/``.

For each scene ``references/scenes/NAME.toml`` the cache holds ``NAME.exr`` (the image),
``NAME.var.exr`` (the per-sample variance, supersampled scenes only) and ``NAME.json`` (the
manifest: Mitsuba/Dr.Jit versions, variant, mode, spp, passes, seed, depths, sha256 of the scene
file and of each image, resolution, time taken). Images are written atomically by the core, the
manifest last (temp file + rename), so a half-finished regeneration reads as stale, never as
fresh.

:func:`load_reference` never regenerates: a missing or stale entry (scene file changed, image
changed, another Mitsuba version or variant) raises :class:`StaleReference` naming the command
that regenerates it (:data:`REGENERATE`).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import spheremap as sm
from spheremap.scene import HookUnavailable, Scene, load_scene

__all__ = [
    "REFERENCES",
    "REGENERATE",
    "REPRODUCTION_PEAK",
    "CachedReference",
    "StaleReference",
    "load_reference",
    "regenerate",
    "reproduction_error",
    "scene_names",
    "scene_path",
]

REFERENCES = Path(__file__).resolve().parents[2] / "references"
SCENES = REFERENCES / "scenes"
REGENERATE = "python -m spheremap references"
MANIFEST_VERSION = 1
#: How closely a committed reference is reproduced by a fresh render of its scene, as the
#: largest absolute difference over the brightest reference value compared
#: (:func:`reproduction_error`). Bitwise on the machine that rendered it. On another CPU
#: Dr.Jit's LLVM backend compiles for that CPU (other vector width, other multiply-add
#: fusion): ray directions move by a few float32 ulps and the bilinear lat-long weights with
#: them, which steep HDR texels make visible. Measured between the machine that rendered the
#: cache and an AVX-512 Xeon: at most 9.6e-5 (torus; hdri_sphere 1.8e-5, moved_camera 3.8e-5,
#: hdr_sun 7.8e-8); 2x margin. A wrong scene (camera nudged by 1e-3) exceeds it ~100-fold.
REPRODUCTION_PEAK = 2e-4


class StaleReference(RuntimeError):
    """A cached reference is missing or does not match its scene / this Mitsuba."""


def scene_names(root: Path = REFERENCES) -> list[str]:
    return sorted(p.stem for p in (root / "scenes").glob("*.toml"))


def scene_path(name: str, root: Path = REFERENCES) -> Path:
    p = root / "scenes" / f"{name}.toml"
    if not p.is_file():
        raise FileNotFoundError(
            f"no scene {name!r} under {root / 'scenes'} (scenes: {', '.join(scene_names(root))})"
        )
    return p


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def reproduction_error(image: np.ndarray, reference: np.ndarray, region=None) -> float:
    """max |image - reference| / max |reference| over ``region`` (a boolean mask of pixels,
    all pixels if None): what :data:`REPRODUCTION_PEAK` bounds. NaN anywhere raises."""
    a, b = np.asarray(image, dtype=np.float64), np.asarray(reference, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"shapes differ: {a.shape} vs {b.shape}")
    if region is not None:
        a, b = a[region], b[region]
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
    image: np.ndarray
    variance: np.ndarray | None
    manifest: dict[str, Any]


def _command(name: str) -> str:
    return f"{REGENERATE} --scene {name}"


def _check(name: str, root: Path, info: dict[str, Any] | None) -> dict[str, Any]:
    """The manifest of ``name`` if fresh, else raises :class:`StaleReference` saying why."""
    manifest_path = root / f"{name}.json"
    fix = f"regenerate it with `{_command(name)}` (or `make references`)"
    if not manifest_path.is_file():
        raise StaleReference(f"reference {name!r} is missing ({manifest_path}); {fix}")
    manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    scene_file = scene_path(name, root)
    if manifest.get("scene_sha256") != sha256(scene_file):
        raise StaleReference(f"reference {name!r} is stale: {scene_file} changed since; {fix}")
    for key, file in manifest.get("images", {}).items():
        p = root / file["path"]
        if not p.is_file() or sha256(p) != file["sha256"]:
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
    name: str, root: Path = REFERENCES, *, check_mitsuba: bool = True
) -> CachedReference:
    """The cached reference of scene ``name``; raises :class:`StaleReference` (with the command
    to regenerate it) when missing or stale. ``check_mitsuba`` also requires this machine's
    Mitsuba version and variant (this chooses the variant, probing LLVM once per process)."""
    info = None
    if check_mitsuba:
        from spheremap.reference import mitsuba_info

        info = mitsuba_info()
    manifest = _check(name, root, info)
    images = manifest["images"]
    variance = sm.read_exr(root / images["variance"]["path"]) if "variance" in images else None
    return CachedReference(
        name=name,
        scene=load_scene(scene_path(name, root)),
        image=sm.read_exr(root / images["image"]["path"]),
        variance=variance,
        manifest=manifest,
    )


def _write_json(path: Path, data: dict[str, Any]) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=2, sort_keys=True)
            f.write("\n")
        os.chmod(tmp, 0o644)  # mkstemp makes it private; a cache file is for everyone
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def generate(name: str, root: Path = REFERENCES) -> dict[str, Any]:
    """Renders scene ``name`` and writes its cache entry; returns the manifest."""
    from spheremap.mitsuba_scene import render_ground_truth
    from spheremap.reference import mitsuba_info

    scene_file = scene_path(name, root)
    scene_hash = sha256(scene_file)
    scene = load_scene(scene_file)
    info = mitsuba_info()
    truth = render_ground_truth(scene)
    images = {"image": truth.image}
    if truth.variance is not None:
        images["variance"] = truth.variance
    entries = {}
    for key, img in images.items():
        p = root / (f"{name}.exr" if key == "image" else f"{name}.var.exr")
        sm.write_exr(p, img)
        entries[key] = {"path": p.name, "sha256": sha256(p)}
    manifest = {
        "manifest_version": MANIFEST_VERSION,
        "scene": str(scene_file.relative_to(root)),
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
        "width": scene.camera.width,
        "height": scene.camera.height,
        "time_s": round(truth.time_s, 3),
        "images": entries,
    }
    _write_json(root / f"{name}.json", manifest)
    return manifest


def regenerate(
    names: list[str] | None = None, force: bool = False, root: Path = REFERENCES, out: Any = print
) -> dict[str, str]:
    """(Re)generates the references of ``names`` (default all scenes) that are missing or stale
    (all of them with ``force``); prints progress and times. Returns name -> outcome
    ("fresh", "generated", or "skipped: why" for scenes this build cannot render yet)."""
    from spheremap.reference import mitsuba_info

    info = mitsuba_info()
    out(f"Mitsuba {info['mitsuba']}, variant {info['variant']}")
    outcomes: dict[str, str] = {}
    t_all = time.perf_counter()
    for name in names or scene_names(root):
        scene = load_scene(scene_path(name, root))  # validates; SceneError names key and line
        if not force:
            try:
                _check(name, root, info)
                outcomes[name] = "fresh"
                out(f"  {name}: fresh")
                continue
            except StaleReference:
                pass
        try:
            t0 = time.perf_counter()
            m = generate(name, root)
        except HookUnavailable as e:
            outcomes[name] = f"skipped: {e}"
            out(f"  {name}: SKIPPED ({e})")
            continue
        outcomes[name] = "generated"
        out(
            f"  {name}: {m['mode']}, {m['width']}x{m['height']}, {m['spp']} spp x "
            f"{m['passes']} pass(es), depth {m['max_depth']}: {time.perf_counter() - t0:.2f} s"
        )
        del scene
    out(f"total {time.perf_counter() - t_all:.2f} s")
    return outcomes
