"""Lat-long panoramas: the embedded defaults and a loader with a documented clean-up policy.

Policy for real HDR data (lossy EXR compression leaves small negative values):

- NaN or Inf pixels are an error (:class:`ValueError` naming the file and the counts): a
  radiance that is not a number cannot be resampled honestly.
- Negative values are clamped to 0, and the count is reported (a :class:`UserWarning` unless
  ``quiet``; always in the returned :class:`Environment`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spheremap.imageio import read_image

DATA = Path(__file__).resolve().parent / "data"
#: The embedded panoramas (CC0, see data/LICENSE.txt), lat-long in Mitsuba's convention.
EMBEDDED = ("courtyard", "studio", "sunset")
DEFAULT = "courtyard"


@dataclass(frozen=True)
class Environment:
    """A lat-long panorama (float32, (H, W, 3), row 0 = +Y) and where it came from."""

    name: str
    image: np.ndarray
    path: Path | None
    clamped_negatives: int


def clean(image: np.ndarray, name: str, quiet: bool = False) -> tuple[np.ndarray, int]:
    """Applies the policy above; returns the cleaned image and the number of clamped values."""
    bad = ~np.isfinite(image)
    if bad.any():
        nan = int(np.isnan(image).sum())
        raise ValueError(
            f"{name}: {nan} NaN and {int(bad.sum()) - nan} Inf values; "
            "an environment must be finite"
        )
    neg = int((image < 0).sum())
    if neg:
        if not quiet:
            warnings.warn(
                f"{name}: clamped {neg} negative values to 0 (min {float(image.min()):.3g})",
                stacklevel=3,
            )
        image = np.maximum(image, 0.0)
    return np.ascontiguousarray(image, dtype=np.float32), neg


def load_environment(path: str | Path, quiet: bool = False) -> Environment:
    """Loads a lat-long panorama from a file (EXR, HDR, PNG, ...), cleaned by the policy."""
    p = Path(path)
    img = read_image(p)
    h, w = img.shape[:2]
    if w != 2 * h:
        raise ValueError(f"{p}: a lat-long panorama is 2:1, got {w}x{h}")
    img, neg = clean(img, str(p), quiet=quiet)
    return Environment(p.stem, img, p, neg)


def embedded(name: str = DEFAULT, quiet: bool = True) -> Environment:
    """One of the embedded panoramas (:data:`EMBEDDED`), cleaned by the policy."""
    if name not in EMBEDDED:
        raise ValueError(f"unknown embedded environment {name!r}; choose from {EMBEDDED}")
    return load_environment(DATA / f"{name}.exr", quiet=quiet)
