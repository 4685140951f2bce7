"""Per-pixel error maps as files: the float32 map as EXR (the numbers) and a heatmap PNG with a
colour bar (the picture), on the log colour scale the report's heatmaps use
(:func:`spheremap.report.heatmap_range`, :data:`spheremap.report.HEATMAP_CMAP`; pixels off the
object in :data:`spheremap.report.OFF_OBJECT`). Both are written atomically."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

import spheremap as sm
from spheremap.report import HEATMAP_CMAP, OFF_OBJECT, _atomic_write, heatmap_range

__all__ = ["write_error_map"]


def write_error_map(
    stem: str | Path,
    error: npt.NDArray[np.floating[Any]],
    mask: npt.NDArray[np.bool_] | None = None,
    *,
    vrange: tuple[float, float] | None = None,
    title: str = "",
    label: str = "|error| per pixel (mean over RGB, linear radiance)",
) -> tuple[Path, Path]:
    """Writes ``STEM.exr`` (``error`` as float32, 0 off ``mask``) and ``STEM.png`` (a heatmap
    with a colour bar; ``vrange`` default: :func:`~spheremap.report.heatmap_range` of the
    masked errors). Returns both paths. Raises ValueError on a non-2-D or non-finite map."""
    e = np.asarray(error, dtype=np.float64)
    if e.ndim != 2:
        raise ValueError(f"an error map is (H, W), got shape {e.shape}")
    if not np.isfinite(e).all():
        raise ValueError("the error map holds NaN or Inf")
    m = np.ones(e.shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if m.shape != e.shape:
        raise ValueError(f"mask shape {m.shape} differs from the error map's {e.shape}")
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    exr = stem.with_name(stem.name + ".exr")
    png = stem.with_name(stem.name + ".png")
    grey = np.where(m, e, 0.0).astype(np.float32)
    sm.write_exr(exr, np.repeat(grey[..., None], 3, axis=-1))  # the core writes RGB EXRs

    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    lo, hi = vrange or heatmap_range([e[m]])
    cmap = matplotlib.colormaps[HEATMAP_CMAP].with_extremes(bad=OFF_OBJECT, under="black")
    shown = np.ma.masked_array(np.clip(e, lo, None), mask=~m)
    fig, ax = plt.subplots(figsize=(5.2, 4.4), layout="constrained")
    im = ax.imshow(shown, cmap=cmap, norm=LogNorm(lo, hi), interpolation="nearest")
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)
    cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
    cb.set_label(label, fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    _atomic_write(png, buf.getvalue())
    return exr, png
