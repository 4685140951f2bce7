"""Per-pixel error maps as files: the float32 map as EXR (the numbers) and a heatmap PNG with a
colour bar (the picture), on the log colour scale the report's heatmaps use
(:func:`spheremap.report.style.heatmap_range`; pixels off the object in
:data:`spheremap.report.style.OFF_OBJECT`). Both are written atomically."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap import _core
from spheremap._util.files import slug
from spheremap.report.style import (
    HEATMAP_CMAP,
    OFF_OBJECT,
    cmap,
    figure,
    heatmap_range,
    save_figure,
)
from spheremap.study.decomposition import Decomposition

__all__ = ["write_decomposition_maps", "write_error_map", "write_heatmap", "write_map"]


def _checked(
    error: npt.NDArray[np.floating[Any]], mask: npt.NDArray[np.bool_] | None
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    e = np.asarray(error, dtype=np.float64)
    if e.ndim != 2:
        raise ValueError(f"an error map is (H, W), got shape {e.shape}")
    if not np.isfinite(e).all():
        raise ValueError("the error map holds NaN or Inf")
    m = np.ones(e.shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if m.shape != e.shape:
        raise ValueError(f"mask shape {m.shape} differs from the error map's {e.shape}")
    return e, m


def write_heatmap(
    png: str | Path,
    error: npt.NDArray[np.floating[Any]],
    mask: npt.NDArray[np.bool_] | None = None,
    *,
    vrange: tuple[float, float] | None = None,
    log: bool = True,
    title: str = "",
    label: str = "|error| per pixel (mean over RGB, linear radiance)",
) -> Path:
    """Writes the heatmap PNG of ``error`` (H, W) with a colour bar, pixels off ``mask`` in
    :data:`~spheremap.report.style.OFF_OBJECT`: on the report's log scale (``vrange``
    default :func:`~spheremap.report.style.heatmap_range` of the masked errors), or linear
    on ``vrange`` (default [0, 1]: a FLIP map) with ``log=False``. Atomic; returns the path.
    ValueError on a non-2-D or non-finite map."""
    from matplotlib.colors import LogNorm, Normalize

    e, m = _checked(error, mask)
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    colours = cmap(HEATMAP_CMAP, bad=OFF_OBJECT, under="black")
    if log:
        lo, hi = vrange or heatmap_range([e[m]])
        norm: Any = LogNorm(lo, hi)
        shown = np.ma.masked_array(np.clip(e, lo, None), mask=~m)
    else:
        lo, hi = vrange or (0.0, 1.0)
        norm = Normalize(lo, hi)
        shown = np.ma.masked_array(e, mask=~m)
    fig = figure(figsize=(5.2, 4.4), layout="constrained")
    ax = fig.subplots()
    im = ax.imshow(shown, cmap=colours, norm=norm, interpolation="nearest")
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)
    cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
    cb.set_label(label, fontsize=8)
    save_figure(fig, png)
    return png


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
    with a colour bar; ``vrange`` default: :func:`~spheremap.report.style.heatmap_range` of
    the masked errors). Returns both paths. Raises ValueError on a non-2-D or non-finite
    map."""
    e, m = _checked(error, mask)
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    exr = stem.with_name(stem.name + ".exr")
    png = stem.with_name(stem.name + ".png")
    grey = np.where(m, e, 0.0).astype(np.float32)
    _core.write_exr(exr, np.repeat(grey[..., None], 3, axis=-1))  # the core writes RGB EXRs
    write_heatmap(png, e, m, vrange=vrange, title=title, label=label)
    return exr, png


def write_map(
    path: str | Path,
    values: npt.NDArray[np.floating[Any]],
    mask: npt.NDArray[np.bool_] | None = None,
    *,
    log: bool = True,
    title: str = "",
    label: str = "|error| per pixel (mean over RGB, linear radiance)",
) -> Path:
    """A per-pixel map (H, W) as the file ``path`` names: ``.exr`` the float32 values (grey
    RGB, 0 off ``mask``), ``.png`` the heatmap of :func:`write_heatmap`; any other extension
    is a ValueError. Atomic."""
    p = Path(path)
    ext = p.suffix.lower()
    if ext == ".png":
        return write_heatmap(p, values, mask, log=log, title=title, label=label)
    if ext != ".exr":
        raise ValueError(f"{p}: a map is written as .png (a heatmap) or .exr (the values)")
    e, m = _checked(values, mask)
    p.parent.mkdir(parents=True, exist_ok=True)
    grey = np.where(m, e, 0.0).astype(np.float32)
    _core.write_exr(p, np.repeat(grey[..., None], 3, axis=-1))
    return p


def write_decomposition_maps(d: Decomposition, folder: str | Path) -> list[Path]:
    """Each step's error map of the chain ``d`` (and the total's) under ``folder`` (a folder
    named by a slug of the scene's name) as ``Sa-Sb.exr`` and a heatmap ``Sa-Sb.png`` with a
    colour bar, all on one colour scale."""
    steps = d.steps
    pairs = [(a.key, b.key) for a, b in itertools.pairwise(steps)]
    pairs.append((steps[0].key, steps[-1].key))
    errs = {p: d.error_map(*p) for p in pairs}
    vrange = heatmap_range([e[d.region] for e in errs.values()])
    out = Path(folder) / slug(d.name)
    paths: list[Path] = []
    for (a, b), e in errs.items():
        what = d.source(b) if (a, b) != pairs[-1] else "total"
        title = f"{d.name}: {a} -> {b} ({what})"
        paths.extend(write_error_map(out / f"{a}-{b}", e, d.region, vrange=vrange, title=title))
    return paths
