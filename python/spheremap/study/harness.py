"""The harness for your renderer: the reference a renderer of your own is judged against
(Mitsuba's render of a scene, its hit mask, its per-pixel standard error and the camera in
GL's terms), and the judgement (metrics against bounds). Used by ``spheremap reference`` and
``spheremap compare`` and by the pytest plugin :mod:`spheremap.testing`.

Files of a reference written as ``OUT.exr`` (:func:`write_reference`):

- ``OUT.exr``: Mitsuba's image (float32 linear RGB, row 0 at the top);
- ``OUT.mask.png``: the hit mask, white where the pixel centre's ray hits an object (a
  pixel-centre Mitsuba render of the scene's geometry), black on the environment;
- ``OUT.stderr.exr``: the per-pixel standard error of ``OUT.exr`` (per channel): 0 for a
  pixel-centre render of mirrors (exact, deterministic), else
  ``sqrt(variance / (spp * passes))`` from the reference's independent passes;
- ``camera.json`` beside them: :func:`spheremap.scene.gl_camera.camera_json`.

Bounds (:func:`parse_bound`) name a metric of :func:`spheremap.metrics.compare`
(:data:`METRICS`, plus ``flip`` for HDR-FLIP's mean) and the largest value allowed:
``object_relmse=1e-3``. Every metric is an error (smaller is better); a bound holds when the
figure is at most the bound.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap import metrics
from spheremap._util.files import write_json
from spheremap.imageio import write_image
from spheremap.mitsuba.cache import ensure_reference
from spheremap.mitsuba.scene import render_ground_truth
from spheremap.scene.gl_camera import camera_json
from spheremap.scene.model import Scene

__all__ = [
    "METRICS",
    "BadComparison",
    "HarnessReference",
    "compare_images",
    "failed_bounds",
    "parse_bound",
    "reference",
    "reference_paths",
    "write_reference",
]

#: The metrics a bound may name: ``metrics.compare``'s error figures, and ``flip``.
METRICS = (
    *(
        f"{region}_{m}"
        for region in ("frame", "object")
        for m in ("rmse", "relmse", "mean_abs", "max_abs", "p99_abs")
    ),
    "flip",
)


class BadComparison(ValueError):
    """The images cannot be compared as given (sizes, NaN/Inf, an unknown metric)."""


@dataclass(frozen=True, eq=False)
class HarnessReference:
    """What a renderer is judged against: ``image`` (H, W, 3), ``mask`` (H, W) bool,
    ``stderr`` (H, W, 3), the scene (its camera: :attr:`Scene.camera`) and the cache's
    manifest."""

    scene: Scene
    image: npt.NDArray[np.float32]
    mask: npt.NDArray[np.bool_]
    stderr: npt.NDArray[np.float32]
    manifest: dict[str, Any]

    @property
    def camera(self) -> dict[str, Any]:
        """:func:`spheremap.scene.gl_camera.camera_json` of the scene's camera."""
        return camera_json(self.scene.camera)


def hit_mask(scene: Scene) -> npt.NDArray[np.bool_]:
    """Where the pixel centre's ray hits an object of ``scene`` (Mitsuba, one ray per pixel
    centre: the mask a rasteriser draws)."""
    return render_ground_truth(replace(scene, camera=replace(scene.camera, samples=1))).mask


def reference(
    scene: str | Path, root: Path | None = None, log: Callable[[str], None] = print
) -> HarnessReference:
    """The reference of ``scene`` (a library scene's name or a scene file): from the
    reference cache (:func:`spheremap.mitsuba.cache.ensure_reference`, which renders a
    missing or stale entry of a user's cache, saying so through ``log``), with its hit mask
    and standard error."""
    cached = ensure_reference(scene, root, log)
    m = cached.manifest
    if cached.variance is None:
        stderr = np.zeros_like(cached.image)
    else:
        stderr = np.sqrt(cached.variance / np.float32(m["spp"] * m["passes"]))
    return HarnessReference(
        scene=cached.scene,
        image=cached.image,
        mask=hit_mask(cached.scene),
        stderr=np.ascontiguousarray(stderr, dtype=np.float32),
        manifest=m,
    )


def reference_paths(out: str | Path) -> dict[str, Path]:
    """The files :func:`write_reference` writes for ``OUT.exr``: image, mask, stderr,
    camera."""
    p = Path(out)
    if p.suffix.lower() != ".exr":
        raise ValueError(f"{p}: the reference is a float image: name it .exr")
    stem = p.with_suffix("")
    return {
        "image": p,
        "mask": stem.with_name(stem.name + ".mask.png"),
        "stderr": stem.with_name(stem.name + ".stderr.exr"),
        "camera": p.with_name("camera.json"),
    }


def write_reference(
    scene: str | Path,
    out: str | Path,
    root: Path | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, Path]:
    """Writes the reference of ``scene`` as ``out`` (``.exr``) and its companions (see the
    module docs), each atomically; returns their paths."""
    paths = reference_paths(out)
    ref = reference(scene, root, log)
    write_image(paths["image"], ref.image)
    write_image(paths["mask"], np.repeat(ref.mask[..., None], 3, axis=-1).astype(np.float32))
    write_image(paths["stderr"], ref.stderr)
    camera = dict(ref.camera, scene=ref.scene.name, reference=dict(ref.manifest))
    write_json(paths["camera"], camera, indent=2)
    return paths


def parse_bound(text: str) -> tuple[str, float]:
    """``"object_relmse=1e-3"`` -> ``("object_relmse", 0.001)``; BadComparison naming the
    known metrics for an unknown one, and for a value that is not a finite number >= 0."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep:
        raise BadComparison(f"a bound is METRIC=VALUE (e.g. object_relmse=1e-3), got {text!r}")
    if name not in METRICS:
        raise BadComparison(f"unknown metric {name!r} in {text!r}; known: {', '.join(METRICS)}")
    try:
        bound = float(value)
    except ValueError:
        raise BadComparison(f"the bound of {name} is not a number: {value!r}") from None
    if not (math.isfinite(bound) and bound >= 0.0):
        raise BadComparison(f"the bound of {name} must be a finite number >= 0, got {value!r}")
    return name, bound


def compare_images(
    test: npt.ArrayLike,
    ref: npt.ArrayLike,
    mask: npt.ArrayLike | None = None,
    *,
    flip_rows: bool = False,
    flip: bool = False,
) -> dict[str, Any]:
    """:func:`spheremap.metrics.compare` of ``test`` against ``ref`` on ``mask``, after
    reversing ``test``'s rows if ``flip_rows`` (a ``glReadPixels`` image is bottom-up), with
    HDR-FLIP's mean (``flip``; exposures from the reference) as ``flip``. BadComparison for
    images of different sizes or with NaN/Inf, saying which and where."""
    t = np.asarray(test, dtype=np.float32)
    r = np.asarray(ref, dtype=np.float32)
    for name, a in (("test", t), ("reference", r)):
        if a.ndim != 3 or a.shape[2] != 3:
            raise BadComparison(f"the {name} image must be (H, W, 3), got shape {a.shape}")
    if t.shape != r.shape:
        raise BadComparison(
            f"the test image is {t.shape[1]}x{t.shape[0]}, the reference "
            f"{r.shape[1]}x{r.shape[0]}: render at the reference's size (camera.json)"
        )
    m = None
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != r.shape[:2]:
            raise BadComparison(f"the mask is {m.shape[::-1]}, the images {r.shape[1::-1]}")
    if flip_rows:
        t = np.ascontiguousarray(t[::-1])
    try:
        out: dict[str, Any] = dict(metrics.compare(t, r, m))
        if flip:
            ex = metrics.flip_exposures(r, m)
            mean, fmap = metrics.flip_hdr(t, r, **ex._asdict())
            out["flip"] = float(fmap[m].mean()) if m is not None else float(mean)
    except metrics.NonFiniteImageError as e:
        raise BadComparison(str(e)) from None
    return out


def failed_bounds(figures: dict[str, Any], bounds: Iterable[tuple[str, float]]) -> list[str]:
    """One line per bound that does not hold: ``object_relmse = 0.0023 > 0.001``."""
    out = []
    for name, bound in bounds:
        if name not in figures:
            raise BadComparison(
                f"{name} was not measured (object_* needs a mask; flip needs --flip-map or "
                "flip=True)"
            )
        value = float(figures[name])
        if not value <= bound:
            out.append(f"{name} = {value:.6g} > {bound:.6g}")
    return out
