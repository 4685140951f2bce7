"""Scenes and analytic helpers shared by the Mitsuba tests (not a test module itself)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
from numpy.lib.stride_tricks import sliding_window_view

REPO = Path(__file__).resolve().parents[1]


def smooth_env(height: int, width: int, noise: float = 0.0, seed: int = 0):
    """A smooth lat-long test environment in [0, 1], optionally with per-texel noise.

    Low-order spherical functions per channel (so the three channels differ, and the poles and
    the seam are continuous), plus Gaussian texel noise clipped to [0, 1].
    """
    v = (np.arange(height) / (height - 1))[:, None] + np.zeros((1, width))
    u = ((np.arange(width) + 0.5) / width)[None, :] + np.zeros((height, 1))
    th, ph = np.pi * v, 2 * np.pi * u
    env = np.stack(
        [
            0.5 + 0.4 * np.sin(ph) * np.sin(th),
            0.5 + 0.4 * np.cos(th),
            0.5 + 0.3 * np.cos(2 * ph) * np.sin(th) ** 2,
        ],
        axis=-1,
    )
    env += noise * np.random.default_rng(seed).standard_normal(env.shape)
    return np.clip(env, 0.0, 1.0).astype(np.float32)


def interior(mask: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
    """Pixels whose whole 3x3 neighbourhood is in ``mask`` (drops the silhouette band).

    The image border is not a silhouette: outside pixels count as copies of the edge ones.
    """
    return sliding_window_view(np.pad(mask, 1, mode="edge"), (3, 3)).all(axis=(-1, -2))


#: Test data kept in the repo (tests/data/LICENSE.txt says where each file comes from).
DATA = REPO / "tests" / "data"


def hdri_dir() -> Path:
    """The folder of the real (DWAB-compressed, as downloaded) HDR panoramas the tests read."""
    return DATA / "hdri"


def read_exr_oiio(path: Path) -> npt.NDArray[np.float32]:
    """RGB of an EXR as float32 (H, W, 3), row 0 at the top, via OpenImageIO."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise OSError(f"OpenImageIO cannot open {path}: {oiio.geterror()}")
    try:
        pixels = inp.read_image(0, 0, 0, 3, "float")
    finally:
        inp.close()
    return np.ascontiguousarray(pixels, dtype=np.float32)


def normalise01(img: npt.NDArray[np.float32], percentile: float = 99.9):
    """HDR -> [0, 1]: negatives (DWA compression noise) to 0, scaled by a high percentile and
    clipped, so that most of the image keeps its contrast instead of being crushed by the sun.
    """
    scale = float(np.percentile(img, percentile))
    return np.clip(img / scale, 0.0, 1.0).astype(np.float32)
