"""The pytest plugin for other people's renderers (entry point ``pytest11: spheremap``, loaded by
pytest wherever ``spheremap`` is installed).

- fixture ``spheremap_reference``: a function ``spheremap_reference(scene)`` (a library scene's
  name or a ``.toml`` scene file) returning its
  :class:`~spheremap.study.harness.HarnessReference` (image, hit mask, standard error, the
  scene and its camera as ``camera.json`` has it), loaded from the reference cache or
  rendered by Mitsuba into the user's cache, once per test session;
- :func:`assert_matches_reference`: ``assert_matches_reference(image, scene, **bounds)``
  compares a rendered image with the scene's reference on its hit mask and fails, naming each
  bound that does not hold with its figure, after writing the test image, the reference and
  the error map under ``test-failures/<scene>/`` (the folder: ``out_dir``, else
  ``$SPHEREMAP_FAILURES``, else ``test-failures`` in the working folder), as the project's
  own suite does. Bounds are metrics of :data:`spheremap.study.harness.METRICS`:
  ``assert_matches_reference(img, "hdri_sphere", object_relmse=1e-3)``.

Importing this module imports pytest and the harness, not Mitsuba: the first reference does.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from spheremap import metrics
from spheremap._util.files import slug
from spheremap.imageio import write_image
from spheremap.study.harness import (
    HarnessReference,
    compare_images,
    failed_bounds,
    parse_bound,
    reference,
)

__all__ = ["assert_matches_reference", "spheremap_reference"]

_CACHE: dict[tuple[str, str], HarnessReference] = {}


def _reference(scene: str | Path, references: Path | None = None) -> HarnessReference:
    key = (str(scene), str(references))
    if key not in _CACHE:
        _CACHE[key] = reference(scene, references)
    return _CACHE[key]


def assert_matches_reference(
    image: npt.ArrayLike,
    scene: str | Path | HarnessReference,
    *,
    mask: bool | npt.ArrayLike = True,
    flip_rows: bool = False,
    out_dir: str | Path | None = None,
    references: Path | None = None,
    **bounds: float,
) -> dict[str, Any]:
    """Fails (AssertionError) unless every bound holds for ``image`` (H, W, 3, row 0 at the
    top, or bottom-up with ``flip_rows``) against the reference of ``scene``; returns the
    figures. ``mask``: True (the reference's hit mask), False (the whole frame) or an (H, W)
    array. ``bounds``: ``metric=largest value``. On failure the images are written first
    (see the module docs) and the message names them. Images of the wrong size or with
    NaN/Inf are a ValueError naming what is wrong."""
    if not bounds:
        raise ValueError("give at least one bound, e.g. object_relmse=1e-3")
    checked = [parse_bound(f"{k}={v}") for k, v in bounds.items()]
    ref = scene if isinstance(scene, HarnessReference) else _reference(scene, references)
    if mask is True:
        m = ref.mask
    elif mask is False:
        m = None
    else:
        m = np.asarray(mask, dtype=bool)
    img = np.asarray(image, dtype=np.float32)
    figures = compare_images(
        img, ref.image, m, flip_rows=flip_rows, flip=any(n == "flip" for n, _ in checked)
    )
    failures = failed_bounds(figures, checked)
    if failures:
        folder = Path(out_dir or os.environ.get("SPHEREMAP_FAILURES", "test-failures"))
        folder = folder / slug(ref.scene.name)
        shown = img[::-1] if flip_rows else img
        written = [
            write_image(folder / "test.exr", shown),
            write_image(folder / "reference.exr", ref.image),
            write_image(
                folder / "error.exr",
                np.repeat(metrics.error_map(shown, ref.image)[..., None], 3, axis=-1),
            ),
        ]
        if m is not None:
            written.append(
                write_image(folder / "mask.png", np.repeat(m[..., None], 3, -1).astype(np.float32))
            )
        figs = ", ".join(
            f"{k} = {float(v):.6g}"
            for k, v in figures.items()
            if k.startswith(("object", "frame", "flip"))
        )
        raise AssertionError(
            f"the image does not match the reference of {ref.scene.name!r}: "
            + "; ".join(failures)
            + f"\n  figures: {figs}\n  images written to {folder}: "
            + ", ".join(p.name for p in written)
        )
    return figures


@pytest.fixture(scope="session")
def spheremap_reference() -> Callable[..., HarnessReference]:
    """``spheremap_reference(scene, references=None)``: the reference of a scene (see the
    module docs), loaded or rendered once per session."""
    return _reference
