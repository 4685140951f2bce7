"""The main job: how wrong and how fast is the sphere map, on the embedded default scene.

:func:`run_report` renders a mirror sphere in a distant lat-long environment three ways:

- the **reference**: Mitsuba 3 ray traces it, one ray through each pixel centre
  (:func:`spheremap.reference.render_mirror_sphere`);
- **exact**: the Rust core's analytic render with exact lookups of the panorama. It must equal
  the reference up to float32 noise; the report checks that on interior pixels (whose 3x3
  neighbourhood is inside both masks) and counts the excluded silhouette pixels;
- **sphere map**: for each map size, the map is resampled from the panorama for this camera's
  view, and the sphere is shaded by per-pixel lookups in it: the approximation under test.

Each sphere-map render is compared with the reference (:func:`spheremap.metrics.compare`, on
the object mask and on the frame) and with the exact render, which isolates the sphere-map
error (parametrization + resampling) from Mitsuba-vs-core float noise. Map build and render
times are medians of ``repeats`` runs.

Outputs, each written atomically (a temporary file in the same folder, then ``os.replace``):
``index.html`` (self-contained: PNGs as data URIs, inline CSS, no scripts), ``results.json``,
``results.csv`` (one row per map size) and ``overview.png`` (a figure for the README).

Previews are tone-mapped by the core's :func:`spheremap.write_png` (scale by 2^exposure,
clamp, sRGB) with **one** exposure for every image of a report, chosen once from the
reference (:func:`choose_exposure`). Error heatmaps share one fixed logarithmic colour scale
across sizes (:func:`heatmap_range`).
"""

from __future__ import annotations

import functools
import itertools
import math
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from numpy.lib.stride_tricks import sliding_window_view

from spheremap import _core, metrics, panoramas
from spheremap._util.files import atomic_write, write_csv, write_json
from spheremap._util.provenance import provenance
from spheremap._util.timing import timed
from spheremap.report.page import main_page
from spheremap.report.style import (
    HEATMAP_CMAP,
    OFF_OBJECT,
    choose_exposure,
    cmap,
    colorbar_png,
    decode_png,
    figure,
    figure_png,
    heatmap_range,
    heatmap_rgb,
    loglog_slope,
    png_bytes,
)
from spheremap.scene.model import Environment, Scene
from spheremap.scene.render import MapBuild, render_scene

__all__ = [
    "DEFAULT_SIZES",
    "EXACT_TOLERANCE",
    "ReportConfig",
    "ReportResult",
    "interior",
    "parse_sizes",
    "report_scene",
    "resolve_environment",
    "run_report",
]

DEFAULT_SIZES = (64, 128, 256, 512, 1024)
#: The largest map side accepted (the core's own limit, ``src/util/limits.rs``).
MAX_SIZE = 16_384
#: The report's image size (pixels per side): large enough that the map's error, not the
#: pixel sampling, dominates up to 1024² maps.
REPORT_IMAGE = 512
#: Exact core vs Mitsuba on interior pixels: float32 level, relative to the brightest value
#: (tests/test_against_mitsuba.py uses 5e-4 on [0, 1] panoramas; measured ~7e-5 here).
EXACT_TOLERANCE = 5e-4
#: Pixels whose hit/miss may differ (a pixel centre within float32 rounding of the rim).
EXACT_MAX_MASK_MISMATCH = 2

FloatImage = npt.NDArray[np.float32]
BoolImage = npt.NDArray[np.bool_]
Log = Callable[[str], None]
Row = dict[str, Any]


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ReportConfig:
    """What :func:`run_report` does. ``reference="exact"`` uses the core's exact render as
    the reference (no Mitsuba needed; then the ground-truth check is skipped)."""

    out: Path = Path("report")
    env: str = panoramas.DEFAULT
    sizes: tuple[int, ...] = DEFAULT_SIZES
    samples: int = 4
    repeats: int = 5
    width: int = REPORT_IMAGE
    height: int = REPORT_IMAGE
    reference: Literal["mitsuba", "exact"] = "mitsuba"
    #: The reference cache of the library decomposition (None: the default folder,
    #: :func:`spheremap.mitsuba.cache.default_root`).
    references: Path | None = None
    #: The speed-against-error sweep (spheremap.report.sweep_section): "none", "quick" or
    #: "default".
    sweep: Literal["none", "quick", "default"] = "none"
    #: Panoramas of the sweep's scenes (default: the report's own ``env``).
    sweep_envs: tuple[str, ...] = ()
    #: The glossy study (spheremap.report.glossy_section): "none", "quick" or "default".
    glossy: Literal["none", "quick", "default"] = "none"


def parse_sizes(text: str) -> tuple[int, ...]:
    """``"64,128"`` -> ``(64, 128)``: positive integers, sorted, duplicates dropped.

    Raises :class:`ValueError` with a one-line message for anything else.
    """
    parts = [p.strip() for p in text.split(",")]
    if not text.strip() or any(not p for p in parts):
        raise ValueError(f"sizes must be a comma-separated list of integers, got {text!r}")
    sizes = []
    for p in parts:
        try:
            n = int(p)
        except ValueError:
            raise ValueError(f"map size {p!r} is not an integer (in sizes {text!r})") from None
        if not 1 <= n <= MAX_SIZE:
            raise ValueError(f"map size {n} is out of range 1..{MAX_SIZE}")
        sizes.append(n)
    return tuple(sorted(set(sizes)))


def resolve_environment(spec: str) -> panoramas.Environment:
    """An embedded panorama by name, or a lat-long image file by path.

    Raises :class:`ValueError` (or :class:`FileNotFoundError`) with a one-line message.
    """
    if spec in panoramas.EMBEDDED:
        return panoramas.embedded(spec)
    path = Path(spec)
    if path.suffix == "" and not path.exists():
        raise ValueError(
            f"unknown environment {spec!r}: not an embedded one "
            f"({', '.join(panoramas.EMBEDDED)}) and no such file"
        )
    if not path.is_file():
        raise FileNotFoundError(f"environment file not found: {spec}")
    return panoramas.load_environment(path)


def report_scene(config: ReportConfig, env: panoramas.Environment) -> Scene:
    """The report's scene: the default mirror sphere (:meth:`Scene.mirror_sphere`) in the
    panorama ``env`` (held in memory, so timed renders do not read it again), at the
    configured image size."""
    environment = Environment.from_array(env.image, env.name)
    return Scene.mirror_sphere(environment, width=config.width, height=config.height)


def _scene_facts(scene: Scene) -> dict[str, Any]:
    """The camera and sphere of the report's scene, as the page and results.json show them."""
    c, obj = scene.camera, scene.objects[0]
    return {
        "origin": c.origin,
        "target": c.target,
        "up": c.up,
        "fov": c.fov,
        "center": obj.center,
        "radius": obj.radius,
        "width": c.width,
        "height": c.height,
    }


def _view(scene: Scene) -> npt.NDArray[np.float64]:
    c = scene.camera
    return np.asarray(_core.camera_frame(c.origin, c.target, c.up), dtype=np.float64)


# --------------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------------


def interior(mask: BoolImage) -> BoolImage:
    """Pixels whose whole 3x3 neighbourhood is in ``mask`` (the image border counts as
    copies of the edge pixels, so it is not a silhouette)."""
    padded = np.pad(mask, 1, mode="edge")
    return np.asarray(sliding_window_view(padded, (3, 3)).all(axis=(-1, -2)))


@dataclass
class ReportResult:
    """What :func:`run_report` measured and where it wrote it."""

    out: Path
    meta: dict[str, Any]
    reference: dict[str, Any]
    exact: dict[str, Any]
    trend: dict[str, Any]
    rows: list[dict[str, Any]]
    files: list[Path]


def _check_exact(
    exact: FloatImage, exact_mask: BoolImage, ref: FloatImage, ref_mask: BoolImage
) -> dict[str, Any]:
    """Exact core render vs the reference on interior pixels; the silhouette band counted."""
    hits = interior(exact_mask & ref_mask)
    misses = interior(~exact_mask & ~ref_mask)
    either = exact_mask | ref_mask
    err = np.abs(exact.astype(np.float64) - ref.astype(np.float64)).max(axis=-1)
    ref_peak = float(np.abs(ref[hits]).max(initial=0.0))
    max_abs = float(err[hits].max(initial=0.0))
    tolerance = EXACT_TOLERANCE * max(1.0, ref_peak)
    mismatch = int((exact_mask != ref_mask).sum())
    return {
        "agrees": bool(max_abs <= tolerance and mismatch <= EXACT_MAX_MASK_MISMATCH),
        "tolerance": tolerance,
        "mask_mismatch_px": mismatch,
        "interior_px": int(hits.sum()),
        "silhouette_px_excluded": int((either & ~hits).sum()),
        "interior_max_abs": max_abs,
        "interior_mean_abs": float(err[hits].mean()) if hits.any() else 0.0,
        "interior_ref_max": ref_peak,
        "background_max_abs": float(err[misses].max(initial=0.0)),
    }


def _trend(rows: list[dict[str, Any]], key: str) -> dict[str, Any]:
    sizes = [r["size"] for r in rows]
    vals = [r[key] for r in rows]
    steps = list(itertools.pairwise(vals))
    rises = [
        {"from_size": sizes[i], "to_size": sizes[i + 1], "from": a, "to": b}
        for i, (a, b) in enumerate(steps)
        if not b < a
    ]
    return {
        "metric": key,
        "loglog_slope": loglog_slope(sizes, vals),
        "monotone_decreasing": bool(steps) and not rises,
        "rises": rises,
        "first": vals[0] if vals else None,
        "last": vals[-1] if vals else None,
    }


def _trend_sentence(tr: dict[str, Any], sizes: Sequence[int], against: str) -> str:
    if len(sizes) < 2:
        return f"Only one map size ({sizes[0]}): no trend against {against} to measure."
    slope = tr["loglog_slope"]
    ratio = tr["first"] / tr["last"] if tr["last"] else math.inf
    head = (
        f"Object RMSE against {against} from {sizes[0]} to {sizes[-1]}: "
        f"{tr['first']:.4g} -> {tr['last']:.4g} ({ratio:.3g}x), "
        f"fitted log-log slope {slope:+.2f}"
    )
    if tr["monotone_decreasing"]:
        return f"{head}; it falls with map size at every step (monotone)."
    bad = ", ".join(
        f"{r['from_size']}->{r['to_size']}: {r['from']:.4g}->{r['to']:.4g}" for r in tr["rises"]
    )
    return f"{head}; it does NOT fall at every step (rises at {bad})."


def _png(img: FloatImage, exposure: float) -> bytes:
    """A tone-mapped preview (the core's ``write_png``: x 2^exposure, clamp, sRGB) as bytes."""
    with tempfile.TemporaryDirectory(prefix="spheremap-preview-") as tmp:
        path = Path(tmp) / "preview.png"
        _core.write_png(path, np.ascontiguousarray(img, dtype=np.float32), exposure=exposure)
        return path.read_bytes()


def run_report(config: ReportConfig, log: Log = print) -> ReportResult:
    """Runs the sweep and writes the report files into ``config.out``."""
    t_start = time.perf_counter()
    parts: dict[str, float] = {}
    t_part = [t_start]

    def progress(msg: str) -> None:
        log(f"[{time.perf_counter() - t_start:6.1f} s] {msg}")

    def part_done(name: str) -> None:
        now = time.perf_counter()
        parts[name] = now - t_part[0]
        t_part[0] = now

    if not config.sizes:
        raise ValueError("no map sizes given")
    env = resolve_environment(config.env)
    scene = report_scene(config, env)
    cam = scene.camera
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    view = _view(scene)
    progress(
        f"environment {env.name} {env.image.shape[1]}x{env.image.shape[0]}; "
        f"image {cam.width}x{cam.height}; sizes {', '.join(map(str, config.sizes))}; "
        f"{config.samples}x{config.samples} samples per texel; {config.repeats} repeats"
    )

    # The reference.
    ref_info: dict[str, Any]
    if config.reference == "mitsuba":
        from spheremap.mitsuba.scene import render_ground_truth
        from spheremap.mitsuba.variant import choose_variant, mitsuba_info

        variant = choose_variant()
        progress(f"Mitsuba reference render ({variant}) ...")
        rr = render_ground_truth(scene)
        ref_img, ref_mask = rr.image, rr.mask
        info = mitsuba_info()
        ref_info = {
            "renderer": "mitsuba",
            "variant": rr.variant,
            "spp": rr.spp,
            "render_s": rr.time_s,
            "build_s": rr.build_s,
            "libllvm": info.get("libllvm"),
            "llvm_version": info.get("llvm_version"),
        }
        progress(f"  done in {rr.time_s:.2f} s (scene build {rr.build_s:.2f} s)")
    else:
        ref_info = {"renderer": "rust-exact", "variant": None, "spp": 1}
    metrics.check_finite(env.image, "environment")
    part_done("reference")

    # The exact core render.
    exact, t_exact = timed(lambda: render_scene(scene, "exact"), config.repeats)
    exact_img, exact_mask = exact.color, exact.mask
    metrics.check_finite(exact_img, "exact render")
    exact_info: dict[str, Any] = {
        "render_s": t_exact.median,
        "render_s_min": t_exact.min,
        "render_times_s": list(t_exact.runs),
    }
    progress(f"exact core render: {exact_info['render_s'] * 1e3:.1f} ms (median)")
    if config.reference == "mitsuba":
        check = _check_exact(exact_img, exact_mask, ref_img, ref_mask)
        exact_info["check"] = check
        progress(
            f"  exact vs Mitsuba on {check['interior_px']} interior pixels: max |diff| "
            f"{check['interior_max_abs']:.3g} (mean {check['interior_mean_abs']:.2g}, "
            f"reference peak {check['interior_ref_max']:.3g}); "
            f"{check['silhouette_px_excluded']} silhouette px excluded; "
            f"{check['mask_mismatch_px']} mask mismatches"
        )
        if not check["agrees"]:
            progress(
                f"  WARNING: exact vs Mitsuba beyond the tolerance {check['tolerance']:.3g} "
                f"(or more than {EXACT_MAX_MASK_MISMATCH} mask mismatches)"
            )
    else:
        ref_img, ref_mask = exact_img, exact_mask
    ref_info["object_px"] = int(ref_mask.sum())

    # The sizes.
    rows: list[dict[str, Any]] = []
    renders: dict[int, FloatImage] = {}
    maps: dict[int, FloatImage] = {}
    for size in config.sizes:
        smap, t_build = timed(
            functools.partial(_core.latlong_to_spheremap, env.image, size, config.samples, view),
            config.repeats,
        )
        build = MapBuild(_sphere_map(smap), "latlong", t_build.median, 0)
        render, t_render = timed(
            functools.partial(render_scene, scene, "spheremap-pixel", smap=build),
            config.repeats,
        )
        img, mask = render.color, render.mask
        metrics.check_finite(smap, f"sphere map {size}")
        vs_ref = metrics.compare(img, ref_img, ref_mask)
        vs_exact = metrics.compare(img, exact_img, exact_mask)
        row: dict[str, Any] = {
            "size": size,
            "samples": config.samples,
            "map_build_s": t_build.median,
            "map_build_s_min": t_build.min,
            "render_s": t_render.median,
            "render_s_min": t_render.min,
            "mask_mismatch_px": int((mask != ref_mask).sum()),
        }
        row.update(vs_ref)
        row.update(
            {f"vs_exact_{k}": v for k, v in vs_exact.items() if k.startswith(("object", "frame"))}
        )
        rows.append(row)
        renders[size] = img
        maps[size] = smap
        progress(
            f"size {size:5d}: map {row['map_build_s'] * 1e3:8.1f} ms, render "
            f"{row['render_s'] * 1e3:6.1f} ms; object RMSE {row['object_rmse']:.4g} "
            f"(vs exact {row['vs_exact_object_rmse']:.4g}), relMSE {row['object_relmse']:.4g}"
        )
    part_done("sizes")

    against = "Mitsuba" if config.reference == "mitsuba" else "the exact render"
    trend: dict[str, Any] = {
        "vs_reference": _trend(rows, "object_rmse"),
        "vs_exact": _trend(rows, "vs_exact_object_rmse"),
    }
    trend["sentence"] = _trend_sentence(trend["vs_reference"], config.sizes, against)
    trend["sentence_vs_exact"] = _trend_sentence(
        trend["vs_exact"], config.sizes, "the Rust exact render"
    )

    # Pictures.
    progress("drawing ...")
    exposure = choose_exposure(ref_img)
    errors = {s: metrics.error_map(renders[s], ref_img, kind="abs") for s in config.sizes}
    vrange = heatmap_range([errors[s][ref_mask] for s in config.sizes])
    ref_png = _png(ref_img, exposure)
    exact_png = _png(exact_img, exposure)
    approx_png = {s: _png(renders[s], exposure) for s in config.sizes}
    map_size = min(config.sizes, key=lambda s: (abs(math.log2(s / 256.0)), -s))
    map_png = _png(maps[map_size], exposure)
    heat_png = {s: png_bytes(heatmap_rgb(errors[s], ref_mask, vrange)) for s in config.sizes}
    bar_png = colorbar_png(vrange)
    trend_fig = figure_png(_error_plot(rows, trend, against, figsize=(7.0, 4.6)))

    meta = provenance(
        {
            "environment": {
                "name": env.name,
                "path": str(env.path) if env.path else None,
                "shape": list(env.image.shape),
                "clamped_negatives": env.clamped_negatives,
            },
            "scene": _scene_facts(scene),
            "config": {
                "sizes": list(config.sizes),
                "samples": config.samples,
                "repeats": config.repeats,
                "reference": config.reference,
            },
            "exposure": exposure,
            "heatmap": {
                "kind": "abs",
                "vmin": vrange[0],
                "vmax": vrange[1],
                "cmap": HEATMAP_CMAP,
            },
            "sphere_map_shown": map_size,
        }
    )

    # Files. overview.png first, then the tables; index.html last, with the wall time so far.
    files: list[Path] = []
    overview = _overview_figure(
        env.name, config.sizes, ref_png, approx_png, errors, ref_mask, vrange, rows, trend, against
    )
    files.append(atomic_write(out / "overview.png", figure_png(overview, dpi=100)))
    part_done("pictures")
    sweep_part = None
    if config.sweep != "none":
        from spheremap.report import sweep_section

        progress(f"speed-against-error sweep ({config.sweep}) ...")
        sweep_part = sweep_section.run(
            out,
            config.sweep_envs or (config.env,),
            config.sweep_envs[0] if config.sweep_envs else config.env,
            width=config.width,
            height=config.height,
            quick=config.sweep == "quick",
            library=config.sweep == "default",  # the quick sweep (tests) skips the library
            references=config.references,
            log=progress,
        )
        files += sweep_part.files
        parts.update(sweep_part.parts_s)
        t_part[0] = time.perf_counter()
    glossy_part = None
    if config.glossy != "none":
        from spheremap.report import glossy_section

        progress(f"glossy study ({config.glossy}) ...")
        glossy_part = glossy_section.run(
            out, quick=config.glossy == "quick", references=config.references, log=progress
        )
        files += glossy_part.files
        parts.update(glossy_part.parts_s)
        t_part[0] = time.perf_counter()
    meta["total_wall_s"] = time.perf_counter() - t_start
    meta["parts_s"] = dict(parts)
    payload = {
        "meta": meta,
        "reference": ref_info,
        "exact": exact_info,
        "trend": trend,
        "rows": rows,
        "sweep_answer": sweep_part.answer if sweep_part else None,
    }
    files.append(write_json(out / "results.json", payload, indent=2))
    files.append(write_csv(out / "results.csv", rows, list(rows[0].keys())))
    page = main_page(
        meta=meta,
        ref_info=ref_info,
        exact_info=exact_info,
        trend=trend,
        rows=rows,
        images={
            "reference": ref_png,
            "exact": exact_png,
            "approx": approx_png,
            "heat": heat_png,
            "colorbar": bar_png,
            "map": map_png,
            "trend": trend_fig,
        },
        extra_html=(sweep_part.html if sweep_part else "")
        + (glossy_part.html if glossy_part else ""),
    )
    files.append(atomic_write(out / "index.html", page))
    progress(f"wrote {', '.join(str(f) for f in files)}")
    log(_summary_table(rows, against))
    log(trend["sentence"])
    if sweep_part:
        log(sweep_part.summary)
    if glossy_part:
        log(glossy_part.summary)
    log(
        f"total wall time {time.perf_counter() - t_start:.1f} s ("
        + ", ".join(f"{k} {v:.1f} s" for k, v in parts.items())
        + ")"
    )
    return ReportResult(out, meta, ref_info, exact_info, trend, rows, files)


def _sphere_map(img: FloatImage) -> Any:
    from spheremap.envmap import EnvMap

    return EnvMap("sphere_gl", img)


def _summary_table(rows: list[dict[str, Any]], against: str) -> str:
    head = (
        f"{'size':>6} {'obj RMSE':>10} {'relMSE':>10} {'mean abs':>10} {'max abs':>9} "
        f"{'p99 abs':>9} {'vs exact':>10} {'build ms':>9} {'render ms':>9}"
    )
    lines = [
        f"sphere map vs {against} (object pixels; 'vs exact' = RMSE vs the Rust exact render)",
        head,
    ]
    for r in rows:
        lines.append(
            f"{r['size']:>6} {r['object_rmse']:>10.4g} {r['object_relmse']:>10.4g} "
            f"{r['object_mean_abs']:>10.4g} {r['object_max_abs']:>9.4g} "
            f"{r['object_p99_abs']:>9.4g} "
            f"{r['vs_exact_object_rmse']:>10.4g} {r['map_build_s'] * 1e3:>9.1f} "
            f"{r['render_s'] * 1e3:>9.1f}"
        )
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------


def _error_plot(
    rows: list[Row],
    trend: dict[str, Any],
    against: str,
    figsize: tuple[float, float],
    ax: Any = None,
) -> Any:
    fig = None
    if ax is None:
        fig = figure(figsize=figsize, layout="constrained")
        ax = fig.subplots()
    sizes = np.array([r["size"] for r in rows], dtype=float)
    ax.loglog(sizes, [r["object_rmse"] for r in rows], "o-", label=f"RMSE vs {against}")
    ax.loglog(
        sizes,
        [r["vs_exact_object_rmse"] for r in rows],
        "s--",
        mfc="none",
        label="RMSE vs Rust exact",
    )
    ax.loglog(sizes, [r["object_mean_abs"] for r in rows], "^-", label="mean |error|")
    ax.loglog(sizes, [r["object_p99_abs"] for r in rows], "v-", label="99th pct |error|")
    slope = trend["vs_reference"]["loglog_slope"]
    if slope is not None:
        ax.set_title(f"Sphere-map error on the object (RMSE slope {slope:+.2f})")
    else:
        ax.set_title("Sphere-map error on the object")
    ax.set_xscale("log", base=2)
    ax.set_xticks(sizes, [str(int(s)) for s in sizes])
    ax.minorticks_off()
    ax.set_xlabel("sphere map size (texels per side)")
    ax.set_ylabel("error (linear radiance)")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize="small")
    return fig if fig is not None else ax


def _overview_figure(
    env_name: str,
    sizes: Sequence[int],
    ref_png: bytes,
    approx_png: dict[int, bytes],
    errors: dict[int, FloatImage],
    mask: BoolImage,
    vrange: tuple[float, float],
    rows: list[Row],
    trend: dict[str, Any],
    against: str,
) -> Any:
    from matplotlib.colors import LogNorm

    if len(sizes) <= 3:
        shown = list(sizes)
    else:
        shown = [sizes[0], sizes[len(sizes) // 2], sizes[-1]]
    n = len(shown)
    fig = figure(figsize=(16, 4.2 * n + 0.6), layout="constrained")
    grid = fig.add_gridspec(n, 4, width_ratios=(1, 1, 1.12, 1.7))
    ref_rgb = decode_png(ref_png)
    norm = LogNorm(*vrange)
    colours = cmap(HEATMAP_CMAP, bad=OFF_OBJECT)
    im = None
    for i, s in enumerate(shown):
        row = next(r for r in rows if r["size"] == s)
        panels = [
            (ref_rgb, "Mitsuba reference" if against == "Mitsuba" else "reference (exact)"),
            (decode_png(approx_png[s]), f"sphere map {s}x{s}"),
        ]
        for j, (rgb, title) in enumerate(panels):
            ax = fig.add_subplot(grid[i, j])
            ax.imshow(rgb, interpolation="nearest")
            ax.set_title(title)
            ax.set_axis_off()
        ax = fig.add_subplot(grid[i, 2])
        err = np.ma.masked_array(np.clip(errors[s], *vrange), mask=~mask)
        im = ax.imshow(err, norm=norm, cmap=colours, interpolation="nearest")
        ax.set_title(f"|error|, object RMSE {row['object_rmse']:.3g}")
        ax.set_axis_off()
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
    _error_plot(rows, trend, against, figsize=(0, 0), ax=fig.add_subplot(grid[:, 3]))
    fig.suptitle(f"Sphere map vs ray tracing: a mirror sphere in the {env_name} panorama")
    return fig
