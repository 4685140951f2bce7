"""The sweep's pictures (matplotlib's object API, see :mod:`spheremap.report.style`), each
written atomically as a PNG. The numbers they show come from :mod:`spheremap.study`
(:func:`~spheremap.study.headline.pareto_front` draws the front).

Every plot function takes tidy rows (dicts, as :func:`spheremap.study.sweep.run_sweep` returns them
or ``pandas.DataFrame.to_dict("records")`` gives them) and a path, and returns the path.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from spheremap import _core, metrics
from spheremap.report.style import (
    HEATMAP_CMAP,
    OFF_OBJECT,
    choose_exposure,
    cmap,
    figure,
    heatmap_range,
    loglog_slope,
    save_figure,
)
from spheremap.study.headline import pareto_front

if TYPE_CHECKING:
    from matplotlib.figure import Figure

Row = dict[str, Any]
__all__ = [
    "angle_from_back",
    "figure_decomposition",
    "figure_diagnostics",
    "figure_error_by_source",
    "figure_error_vs_size",
    "figure_image_grid",
    "figure_pareto",
    "figure_vertex_error",
    "label",
    "plot_decomposition",
    "plot_diagnostics",
    "plot_error_by_source",
    "plot_error_vs_size",
    "plot_image_grid",
    "plot_pareto",
    "plot_vertex_error",
]


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and math.isfinite(v)


def label(row: Row) -> str:
    """A short human name of a row's method and settings."""
    m = row["method"]
    if m == "mitsuba":
        return f"Mitsuba {row['spp']} spp"
    if m == "exact":
        return "exact lookups"
    if m == "spheremap":
        if row["samples"] == "footprint":
            return f"sphere map {row['size']}², footprint build"
        return f"sphere map {row['size']}², {row['samples']}² samples"
    if m == "spheremap-supersampled":
        return f"sphere map {row['size']}², {row['samples']}² samples, {row['spp']} rays/pixel"
    parts = [str(row.get(k)) for k in ("parametrization", "size", "filter") if row.get(k)]
    return f"{m} " + " ".join(parts)


# --------------------------------------------------------------------------------------------
# Image grid
# --------------------------------------------------------------------------------------------


def _tonemapped(img: npt.NDArray[Any], exposure: float) -> npt.NDArray[np.float64]:
    """Linear -> display: scale by 2^exposure, clamp, sRGB-ish gamma (metrics.tonemap)."""
    return metrics.tonemap(img, exposure)


def figure_image_grid(
    reference: npt.NDArray[Any],
    mask: npt.NDArray[np.bool_],
    approximations: Sequence[tuple[str, npt.NDArray[Any]]],
    title: str = "",
) -> Figure:
    """One row per approximation: reference | approximation | |error| heatmap (one shared log
    colour scale, colour bar per row; off-object pixels grey)."""
    from matplotlib.colors import LogNorm

    exposure = choose_exposure(reference)
    errs = [metrics.error_map(img, reference) for _, img in approximations]
    vrange = heatmap_range([e[mask] for e in errs])
    colours = cmap(HEATMAP_CMAP, bad=OFF_OBJECT)
    n = len(approximations)
    fig = figure(figsize=(11, 3.5 * n + 0.4), layout="constrained")
    axes = fig.subplots(n, 3, squeeze=False)
    ref_disp = _tonemapped(reference, exposure)
    for i, ((name, img), err) in enumerate(zip(approximations, errs, strict=True)):
        axes[i][0].imshow(ref_disp)
        axes[i][0].set_title("reference", fontsize=9)
        axes[i][1].imshow(_tonemapped(img, exposure))
        rel = metrics.relmse(img, reference, mask)
        axes[i][1].set_title(f"{name}\nobject relMSE {rel:.3g}", fontsize=9)
        shown = np.ma.masked_array(np.clip(err, *vrange), mask=~mask)
        im = axes[i][2].imshow(shown, norm=LogNorm(*vrange), cmap=colours, interpolation="nearest")
        axes[i][2].set_title("|error| (mean over RGB)", fontsize=9)
        fig.colorbar(im, ax=axes[i][2], fraction=0.046, pad=0.02)
        for ax in axes[i]:
            ax.set_axis_off()
    if title:
        fig.suptitle(f"{title} (previews x2^{exposure:g}, clamped, gamma 2.2)", fontsize=10)
    return fig


# --------------------------------------------------------------------------------------------
# Error vs size
# --------------------------------------------------------------------------------------------


def figure_error_vs_size(
    rows: Sequence[Row],
    metric: str = "object_relmse",
    scene: str | None = None,
    filter: str = "bilinear",
    samples: int = 4,
) -> Figure:
    """Error against map size, log-log, one line per parametrization (``envmap`` rows with
    ``filter`` and ``samples``; the core's ``spheremap`` render as its own line), with the
    least-squares log-log slope in the legend. The x axis is the texel count, so kinds with
    several faces are compared at equal memory."""
    sel = [r for r in rows if scene is None or r["scene"] == scene]
    series: dict[str, list[Row]] = {}
    for r in sel:
        if r["method"] == "envmap" and r["filter"] == filter and r["samples"] == samples:
            series.setdefault(str(r["parametrization"]), []).append(r)
        elif r["method"] == "spheremap" and r["samples"] == samples:
            series.setdefault("sphere_gl (core mirror render)", []).append(r)
    fig = figure(figsize=(7.5, 5), layout="constrained")
    ax = fig.subplots()
    for name, rs in sorted(series.items()):
        rs = sorted((r for r in rs if _finite(r.get(metric))), key=lambda r: r["texels"])
        if not rs:
            continue
        x = [r["texels"] for r in rs]
        y = [r[metric] for r in rs]
        slope = loglog_slope(x, y)
        lab = f"{name} (slope {slope:+.2f})" if slope is not None else f"{name} (one size)"
        ax.loglog(x, y, "o-", label=lab)
    ax.set_xlabel("texels (all faces)")
    ax.set_ylabel(metric.replace("_", " "))
    ax.set_title(
        f"Error vs map size{f' on {scene}' if scene else ''} ({filter}, {samples}² samples)"
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return fig


# --------------------------------------------------------------------------------------------
# Pareto
# --------------------------------------------------------------------------------------------


def figure_pareto(
    rows: Sequence[Row],
    scene: str | None = None,
    metrics_: Sequence[str] = ("object_relmse", "object_flip"),
    highlight: Callable[[Row], bool] | None = None,
) -> Figure:
    """Frame time against each error metric, one panel per metric: every row a point
    (coloured by method), Mitsuba's spp curve as a line, the Pareto front as a step line, and
    the rows ``highlight`` picks ringed."""
    sel = [r for r in rows if scene is None or r["scene"] == scene]
    fig = figure(figsize=(7 * len(metrics_), 5.4), layout="constrained")
    axes = fig.subplots(1, len(metrics_), squeeze=False)
    colours = {
        "mitsuba": "C3",
        "exact": "C2",
        "spheremap": "C0",
        "envmap": "C1",
        "spheremap-supersampled": "C4",
    }
    for ax, metric in zip(axes[0], metrics_, strict=True):
        pts = [r for r in sel if _finite(r.get(metric)) and _finite(r.get("time_s"))]
        for method in sorted({r["method"] for r in pts}):
            rs = sorted((r for r in pts if r["method"] == method), key=lambda r: r["time_s"])
            style = "o-" if method == "mitsuba" else "o"
            ax.plot(
                [r["time_s"] for r in rs],
                [r[metric] for r in rs],
                style,
                color=colours.get(method),
                label=method,
                alpha=0.85,
                ms=5,
            )
            if method in ("mitsuba", "spheremap", "spheremap-supersampled"):
                for r in rs:
                    txt = {"mitsuba": f"{r['spp']}", "spheremap": f"{r['size']}"}.get(
                        method, f"{r['size']} x{r['spp']}"
                    )
                    ax.annotate(
                        txt,
                        (r["time_s"], r[metric]),
                        fontsize=7,
                        xytext=(3, 3),
                        textcoords="offset points",
                    )
        front = pareto_front(pts, "time_s", metric)
        if front:
            xs = [r["time_s"] for r in front]
            ys = [r[metric] for r in front]
            ax.step(xs, ys, where="post", color="k", lw=1, ls="--", label="Pareto front")
        if highlight:
            for r in pts:
                if highlight(r):
                    ax.plot(r["time_s"], r[metric], "o", mfc="none", mec="k", ms=12, mew=1.5)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("frame time (s, median; map build included)")
        ax.set_ylabel(metric.replace("_", " "))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize="small")
    fig.suptitle(
        f"Speed against error{f' on {scene}' if scene else ''} "
        "(labels: map size, x rays per pixel; Mitsuba spp)"
    )
    return fig


# --------------------------------------------------------------------------------------------
# Error by source
# --------------------------------------------------------------------------------------------


def figure_error_by_source(
    table: Sequence[Row],
    value: str = "error",
) -> Figure:
    """Bars of ``value`` per ``source``, one group per ``scene``: a tidy decomposition table
    ``[{scene, source, error}, ...]`` (whatever sources it holds, in its order)."""
    scenes = list(dict.fromkeys(r["scene"] for r in table))
    sources = list(dict.fromkeys(r["source"] for r in table))
    fig = figure(figsize=(max(6.0, 1.8 * len(sources) * len(scenes)), 4.6), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / max(1, len(scenes))
    for k, sc in enumerate(scenes):
        vals = [
            next((r[value] for r in table if r["scene"] == sc and r["source"] == s), np.nan)
            for s in sources
        ]
        ax.bar(np.arange(len(sources)) + k * width, vals, width, label=sc)
    ax.set_xticks(np.arange(len(sources)) + 0.4 - width / 2, sources, rotation=12, fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel(value)
    ax.set_title("Error by source")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize="small")
    return fig


def figure_decomposition(
    rows: Sequence[Row],
    value: str = "relmse",
    columns: int = 4,
) -> Figure:
    """The error decomposition of many scenes as small multiples: one panel per scene, a
    horizontal bar of ``value`` per step of its chain (in chain order) and the total, on a
    log axis shared by all panels (relMSE is scale-free, so scenes compare). Steps whose
    error is exactly zero are written as "0" (a log axis cannot show them)."""
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    ncol = min(columns, max(1, len(scenes)))
    nrow = -(-len(scenes) // ncol)
    fig = figure(figsize=(4.2 * ncol, 2.4 * nrow), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False)
    positive = [float(r[value]) for r in rows if r.get(value) and float(r[value]) > 0]
    lo = min(positive, default=1e-8) / 3
    hi = max(positive, default=1.0) * 3
    for ax, sc in zip(axes.flat, scenes, strict=False):  # spare panels stay hidden
        mine = [r for r in rows if r["scene"] == sc]
        labels = [str(r["source"]) for r in mine]
        vals = [float(r[value]) if r.get(value) is not None else np.nan for r in mine]
        y = np.arange(len(mine))[::-1]
        colors = ["0.35" if r["source"] == "total" else "C0" for r in mine]
        ax.barh(y, [v if v > 0 else np.nan for v in vals], color=colors, left=lo)
        for yy, v in zip(y, vals, strict=True):
            if v == 0:
                ax.text(lo * 1.2, yy, "0", va="center", fontsize=7)
        ax.set_yticks(y, labels, fontsize=7)
        ax.set_xscale("log")
        ax.set_xlim(lo, hi)
        ax.set_title(sc, fontsize=9)
        ax.grid(True, axis="x", alpha=0.3)
    for ax in list(axes.flat)[len(scenes) :]:
        ax.set_visible(False)
    fig.suptitle(f"Error by source: {value} of each step of the chain (grey: total)")
    return fig


# --------------------------------------------------------------------------------------------
# Sphere-map diagnostics
# --------------------------------------------------------------------------------------------


def angle_from_back(r_eye: npt.NDArray[np.floating[Any]]) -> npt.NDArray[np.float64]:
    """Angle in degrees between eye-space directions and the back direction -Z (where the
    sphere map's rim is)."""
    r = np.asarray(r_eye, dtype=np.float64)
    r = r / np.linalg.norm(r, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(-r[..., 2], -1.0, 1.0)))


def figure_diagnostics(
    size: int,
    pixel_angles: npt.NDArray[np.float64],
    pixel_errors: npt.NDArray[np.float64],
    bins: int = 36,
    error_name: str = "|error|",
) -> Figure:
    """Two panels: the sphere map's texel anisotropy (from :func:`spheremap.diagnostics`)
    against the texel direction's angle from the back direction, and the per-pixel error of a
    render against the same angle of its reflected direction (binned mean and 90th pct)."""
    d = _core.diagnostics("sphere_gl", size)
    shows = d["shows"][0]
    n = shows.shape[0]
    c = (np.arange(n) + 0.5) / n
    uv = np.stack(np.meshgrid(c, c), axis=-1)[shows]
    ang = angle_from_back(_core.sphere_dir(uv))
    aniso = d["anisotropy"][0][shows]
    fig = figure(figsize=(13, 4.6), layout="constrained")
    a0, a1 = fig.subplots(1, 2)
    a0.scatter(ang, aniso, s=2, alpha=0.4)
    a0.set_yscale("log")
    a0.set_xlabel("texel direction's angle from the back direction -Z (deg)")
    a0.set_ylabel("texel anisotropy")
    a0.set_title(f"sphere map {size}²: texel anisotropy (max {d['max_anisotropy']:.3g})")
    a0.grid(True, which="both", alpha=0.3)
    edges = np.linspace(0.0, 180.0, bins + 1)
    idx = np.clip(np.digitize(pixel_angles, edges) - 1, 0, bins - 1)
    mids, means, p90 = [], [], []
    for b in range(bins):
        e = pixel_errors[idx == b]
        if e.size:
            mids.append(0.5 * (edges[b] + edges[b + 1]))
            means.append(float(e.mean()))
            p90.append(float(np.percentile(e, 90)))
    a1.semilogy(mids, means, "o-", label="mean")
    a1.semilogy(mids, p90, "s--", mfc="none", label="90th percentile")
    a1.set_xlabel("reflected direction's angle from the back direction -Z (deg)")
    a1.set_ylabel(error_name)
    a1.set_title("per-pixel error of the sphere-map render vs angle")
    a1.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize="small")
    return fig


# --------------------------------------------------------------------------------------------
# Per-vertex vs per-pixel texgen
# --------------------------------------------------------------------------------------------


def figure_vertex_error(
    rows: Sequence[Row],
    title: str = "",
) -> Figure:
    """The per-vertex error maps of :func:`spheremap.study.vertex.vertex_error_study`, one
    panel per tessellation, each with its own colour bar (the error falls ~4x per level, so
    a shared scale would show only the coarsest), off-object pixels blank."""
    n = len(rows)
    fig = figure(figsize=(3.6 * n, 3.4), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)
    for ax, r in zip(axes[0], rows, strict=True):
        m = np.asarray(r["error_map"], dtype=np.float64)
        im = ax.imshow(m, cmap="magma", vmin=0.0, vmax=float(np.nanmax(m)))
        ax.set_title(
            f"{r['rings']}x{r['segments']} ({r['triangles']} tris)\n"
            f"mean {r['mean']:.2g}, rim {r['rim']:.2g}, interior {r['core']:.2g}",
            fontsize="small",
        )
        ax.set_axis_off()
        fig.colorbar(im, ax=ax, shrink=0.8, label="|vertex - pixel| (max over RGB)")
    fig.suptitle(title or "spheremap-vertex minus spheremap-pixel, UV sphere")
    return fig


# --------------------------------------------------------------------------------------------
# The same figures, written as PNG files
# --------------------------------------------------------------------------------------------


def plot_image_grid(
    reference: npt.NDArray[Any],
    mask: npt.NDArray[np.bool_],
    approximations: Sequence[tuple[str, npt.NDArray[Any]]],
    path: str | Path,
    title: str = "",
) -> Path:
    """Writes :func:`figure_image_grid` as a PNG at ``path`` (atomically); returns the path."""
    return save_figure(figure_image_grid(reference, mask, approximations, title=title), path)


def plot_error_vs_size(
    rows: Sequence[Row],
    path: str | Path,
    metric: str = "object_relmse",
    scene: str | None = None,
    filter: str = "bilinear",
    samples: int = 4,
) -> Path:
    """Writes :func:`figure_error_vs_size` as a PNG at ``path`` (atomically); returns the path."""
    return save_figure(
        figure_error_vs_size(rows, metric=metric, scene=scene, filter=filter, samples=samples), path
    )


def plot_pareto(
    rows: Sequence[Row],
    path: str | Path,
    scene: str | None = None,
    metrics_: Sequence[str] = ("object_relmse", "object_flip"),
    highlight: Callable[[Row], bool] | None = None,
) -> Path:
    """Writes :func:`figure_pareto` as a PNG at ``path`` (atomically); returns the path."""
    return save_figure(
        figure_pareto(rows, scene=scene, metrics_=metrics_, highlight=highlight), path
    )


def plot_error_by_source(
    table: Sequence[Row],
    path: str | Path,
    value: str = "error",
) -> Path:
    """Writes :func:`figure_error_by_source` as a PNG at ``path`` (atomically); returns the path."""
    return save_figure(figure_error_by_source(table, value=value), path)


def plot_decomposition(
    rows: Sequence[Row],
    path: str | Path,
    value: str = "relmse",
    columns: int = 4,
) -> Path:
    """Writes :func:`figure_decomposition` as a PNG at ``path`` (atomically); returns the path."""
    return save_figure(figure_decomposition(rows, value=value, columns=columns), path)


def plot_diagnostics(
    size: int,
    pixel_angles: npt.NDArray[np.float64],
    pixel_errors: npt.NDArray[np.float64],
    path: str | Path,
    bins: int = 36,
    error_name: str = "|error|",
) -> Path:
    """Writes :func:`figure_diagnostics` as a PNG at ``path`` (atomically); returns the path."""
    return save_figure(
        figure_diagnostics(size, pixel_angles, pixel_errors, bins=bins, error_name=error_name), path
    )


def plot_vertex_error(
    rows: Sequence[Row],
    path: str | Path,
    title: str = "",
) -> Path:
    """Writes :func:`figure_vertex_error` as a PNG at ``path`` (atomically); returns the path."""
    return save_figure(figure_vertex_error(rows, title=title), path)
