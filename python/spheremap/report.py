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

import base64
import csv
import dataclasses
import datetime as dt
import functools
import html
import importlib.metadata
import io
import itertools
import json
import math
import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar

import numpy as np
import numpy.typing as npt
from numpy.lib.stride_tricks import sliding_window_view

import spheremap as sm
from spheremap import environments, metrics

__all__ = [
    "DEFAULT_SIZES",
    "MirrorSphereScene",
    "ReportConfig",
    "ReportResult",
    "choose_exposure",
    "heatmap_range",
    "interior",
    "loglog_slope",
    "parse_sizes",
    "resolve_environment",
    "run_report",
]

DEFAULT_SIZES = (64, 128, 256, 512, 1024)
#: The largest map side accepted (the core's own limit, ``src/limits.rs``).
MAX_SIZE = 16_384
#: Luminance weights (linear Rec. 709) for the exposure choice.
_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
#: Decades shown by the error heatmaps below their top value.
HEATMAP_DECADES = 4
#: Colour map of the heatmaps; pixels off the object are drawn in OFF_OBJECT.
HEATMAP_CMAP = "magma"
OFF_OBJECT = (0.22, 0.24, 0.27)
#: Exact core vs Mitsuba on interior pixels: float32 level, relative to the brightest value
#: (tests/test_against_mitsuba.py uses 5e-4 on [0, 1] panoramas; measured ~7e-5 here).
EXACT_TOLERANCE = 5e-4
#: Pixels whose hit/miss may differ (a pixel centre within float32 rounding of the rim).
EXACT_MAX_MASK_MISMATCH = 2

Vec3 = tuple[float, float, float]
FloatImage = npt.NDArray[np.float32]
BoolImage = npt.NDArray[np.bool_]
T = TypeVar("T")
Log = Callable[[str], None]
Row = dict[str, Any]


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MirrorSphereScene:
    """A mirror sphere in a distant environment, seen by Mitsuba's ``perspective`` camera.

    The defaults are the report's scene: a sphere of radius 1 at the origin, the camera at
    (0, 0, 4) looking at it with +Y up, 40 degrees field of view along x, 512x512 pixels.
    """

    origin: Vec3 = (0.0, 0.0, 4.0)
    target: Vec3 = (0.0, 0.0, 0.0)
    up: Vec3 = (0.0, 1.0, 0.0)
    fov: float = 40.0
    center: Vec3 = (0.0, 0.0, 0.0)
    radius: float = 1.0
    width: int = 512
    height: int = 512

    def render_args(self) -> dict[str, Any]:
        """Keyword arguments shared by the core's and Mitsuba's ``render_mirror_sphere``."""
        return {
            "origin": self.origin,
            "target": self.target,
            "up": self.up,
            "fov": self.fov,
            "width": self.width,
            "height": self.height,
            "center": self.center,
            "radius": self.radius,
        }

    def view(self) -> npt.NDArray[np.float64]:
        """The camera's eye->world rotation: the frame an up-to-date sphere map is made for."""
        return np.array(sm.camera_frame(self.origin, self.target, self.up), dtype=np.float64)


@dataclass(frozen=True)
class ReportConfig:
    """What :func:`run_report` does. ``reference="exact"`` uses the core's exact render as
    the reference (no Mitsuba needed; then the ground-truth check is skipped)."""

    out: Path = Path("report")
    env: str = environments.DEFAULT
    sizes: tuple[int, ...] = DEFAULT_SIZES
    samples: int = 4
    repeats: int = 5
    scene: MirrorSphereScene = field(default_factory=MirrorSphereScene)
    reference: Literal["mitsuba", "exact"] = "mitsuba"
    #: The speed-against-error sweep (spheremap.sweep_report): "none", "quick" or "default".
    sweep: Literal["none", "quick", "default"] = "none"
    #: Panoramas of the sweep's scenes (default: the report's own ``env``).
    sweep_envs: tuple[str, ...] = ()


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


def resolve_environment(spec: str) -> environments.Environment:
    """An embedded panorama by name, or a lat-long image file by path.

    Raises :class:`ValueError` (or :class:`FileNotFoundError`) with a one-line message.
    """
    if spec in environments.EMBEDDED:
        return environments.embedded(spec)
    path = Path(spec)
    if path.suffix == "" and not path.exists():
        raise ValueError(
            f"unknown environment {spec!r}: not an embedded one "
            f"({', '.join(environments.EMBEDDED)}) and no such file"
        )
    if not path.is_file():
        raise FileNotFoundError(f"environment file not found: {spec}")
    return environments.load_environment(path)


# --------------------------------------------------------------------------------------------
# Small numeric helpers
# --------------------------------------------------------------------------------------------


def interior(mask: BoolImage) -> BoolImage:
    """Pixels whose whole 3x3 neighbourhood is in ``mask`` (the image border counts as
    copies of the edge pixels, so it is not a silhouette)."""
    padded = np.pad(mask, 1, mode="edge")
    return np.asarray(sliding_window_view(padded, (3, 3)).all(axis=(-1, -2)))


def timed(fn: Callable[[], T], repeats: int) -> tuple[T, list[float]]:
    """The last result of ``repeats`` calls of ``fn`` and each call's wall time in seconds."""
    times = []
    result: T | None = None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    assert result is not None
    return result, times


def loglog_slope(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Least-squares slope of log(y) against log(x); None with fewer than 2 usable points."""
    pts = [(a, b) for a, b in zip(x, y, strict=True) if a > 0 and b > 0]
    if len({a for a, _ in pts}) < 2:
        return None
    lx, ly = np.log([a for a, _ in pts]), np.log([b for _, b in pts])
    return float(np.polyfit(lx, ly, 1)[0])


def choose_exposure(reference: FloatImage) -> float:
    """The one preview exposure of a report, in stops, from the reference image: its 90th
    percentile luminance maps to 1 (brighter pixels clip), rounded to half a stop."""
    lum = np.asarray(reference, dtype=np.float64) @ _LUMINANCE
    key = float(np.percentile(lum, 90.0))
    if not (key > 0.0 and math.isfinite(key)):
        return 0.0
    return round(-2.0 * math.log2(key)) / 2.0


def heatmap_range(errors: Sequence[npt.NDArray[np.floating[Any]]]) -> tuple[float, float]:
    """A log colour range shared by every heatmap: the top is the largest 99.9th percentile of
    the given (object-pixel) errors, rounded up to 1, 2 or 5 times a power of ten; the bottom
    is :data:`HEATMAP_DECADES` decades lower."""
    tops = [float(np.percentile(e, 99.9)) for e in errors if e.size]
    top = max([t for t in tops if t > 0.0 and math.isfinite(t)], default=1.0)
    decade = 10.0 ** math.floor(math.log10(top))
    vmax = next(m * decade for m in (1.0, 2.0, 5.0, 10.0) if m * decade >= top * (1 - 1e-12))
    return vmax * 10.0**-HEATMAP_DECADES, vmax


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic_write(path: Path, data: bytes) -> None:
    """Writes ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class _Previews:
    """Tone-mapped PNG previews (the core's ``write_png``, one exposure) as bytes."""

    def __init__(self, exposure: float, workdir: Path) -> None:
        self.exposure = exposure
        self._dir = workdir
        self._n = 0

    def png(self, img: FloatImage) -> bytes:
        self._n += 1
        path = self._dir / f"preview-{self._n}.png"
        sm.write_png(path, img, exposure=self.exposure)
        return path.read_bytes()


def _decode_png(data: bytes) -> npt.NDArray[np.float32]:
    import matplotlib.image as mpimg

    return np.asarray(mpimg.imread(io.BytesIO(data), format="png"), dtype=np.float32)


def _heatmap_rgb(
    err: npt.NDArray[np.floating[Any]], mask: BoolImage, vrange: tuple[float, float]
) -> FloatImage:
    """``err`` coloured on the shared log scale; pixels off the object in OFF_OBJECT."""
    import matplotlib
    from matplotlib.colors import LogNorm

    norm = LogNorm(vmin=vrange[0], vmax=vrange[1], clip=True)
    cmap = matplotlib.colormaps[HEATMAP_CMAP]
    clipped = np.clip(np.asarray(err, dtype=np.float64), vrange[0], vrange[1])
    rgb = np.asarray(cmap(norm(clipped))[..., :3], dtype=np.float32)
    rgb[~mask] = OFF_OBJECT
    return rgb


def _png_bytes(rgb: npt.NDArray[np.floating[Any]]) -> bytes:
    import matplotlib.image as mpimg

    buf = io.BytesIO()
    mpimg.imsave(buf, np.clip(rgb, 0.0, 1.0), format="png")
    return buf.getvalue()


def _figure_png(fig: Any, dpi: int = 100) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


def _data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


# --------------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------------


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


def _versions() -> dict[str, str | None]:
    def dist(name: str) -> str | None:
        try:
            return importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            return None

    return {
        "spheremap": sm.__version__,
        "mitsuba": dist("mitsuba"),
        "drjit": dist("drjit"),
        "numpy": np.__version__,
        "matplotlib": dist("matplotlib"),
        "python": platform.python_version(),
    }


def _machine() -> dict[str, Any]:
    cpu = platform.processor() or platform.machine()
    try:  # the model name, where Linux tells it
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "platform": platform.platform(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "affinity_cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
    }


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


def run_report(config: ReportConfig, log: Log = print) -> ReportResult:
    """Runs the sweep and writes the report files into ``config.out``."""
    t_start = time.perf_counter()
    started = dt.datetime.now(dt.timezone.utc).astimezone()

    def progress(msg: str) -> None:
        log(f"[{time.perf_counter() - t_start:6.1f} s] {msg}")

    if not config.sizes:
        raise ValueError("no map sizes given")
    scene = config.scene
    env = resolve_environment(config.env)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    args = scene.render_args()
    view = scene.view()
    progress(
        f"environment {env.name} {env.image.shape[1]}x{env.image.shape[0]}; "
        f"image {scene.width}x{scene.height}; sizes {', '.join(map(str, config.sizes))}; "
        f"{config.samples}x{config.samples} samples per texel; {config.repeats} repeats"
    )

    # The reference.
    ref_info: dict[str, Any]
    if config.reference == "mitsuba":
        from spheremap import reference as mref

        variant = mref.choose_variant()
        progress(f"Mitsuba reference render ({variant}) ...")
        rr = mref.render_mirror_sphere(env.image, **args, spp=1)
        ref_img, ref_mask = rr.image, rr.mask
        info = mref.mitsuba_info()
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

    # The exact core render.
    (exact_img, exact_mask), t_exact = timed(
        lambda: sm.render_mirror_sphere(env.image, **args, mode="exact"), config.repeats
    )
    metrics.check_finite(exact_img, "exact render")
    exact_info: dict[str, Any] = {
        "render_s": statistics.median(t_exact),
        "render_s_min": min(t_exact),
        "render_times_s": t_exact,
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

    # The sweep.
    rows: list[dict[str, Any]] = []
    renders: dict[int, FloatImage] = {}
    maps: dict[int, FloatImage] = {}
    for size in config.sizes:
        smap, t_build = timed(
            functools.partial(sm.latlong_to_spheremap, env.image, size, config.samples, view),
            config.repeats,
        )
        (img, mask), t_render = timed(
            functools.partial(
                sm.render_mirror_sphere,
                env.image,
                **args,
                mode="spheremap",
                smap=smap,
                smap_view=view,
            ),
            config.repeats,
        )
        metrics.check_finite(smap, f"sphere map {size}")
        vs_ref = metrics.compare(img, ref_img, ref_mask)
        vs_exact = metrics.compare(img, exact_img, exact_mask)
        row: dict[str, Any] = {
            "size": size,
            "samples": config.samples,
            "map_build_s": statistics.median(t_build),
            "map_build_s_min": min(t_build),
            "render_s": statistics.median(t_render),
            "render_s_min": min(t_render),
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
    _use_agg()
    exposure = choose_exposure(ref_img)
    errors = {s: metrics.error_map(renders[s], ref_img, kind="abs") for s in config.sizes}
    vrange = heatmap_range([errors[s][ref_mask] for s in config.sizes])
    with tempfile.TemporaryDirectory(dir=out, prefix=".previews-") as tmp:
        previews = _Previews(exposure, Path(tmp))
        ref_png = previews.png(ref_img)
        exact_png = previews.png(exact_img)
        approx_png = {s: previews.png(renders[s]) for s in config.sizes}
        map_size = min(config.sizes, key=lambda s: (abs(math.log2(s / 256.0)), -s))
        map_png = previews.png(maps[map_size])
    heat_png = {s: _png_bytes(_heatmap_rgb(errors[s], ref_mask, vrange)) for s in config.sizes}
    colorbar_png = _colorbar_png(vrange)
    trend_fig = _figure_png(_error_plot(rows, trend, against, figsize=(7.0, 4.6)))

    meta = {
        "date": started.isoformat(timespec="seconds"),
        "versions": _versions(),
        "machine": _machine(),
        "environment": {
            "name": env.name,
            "path": str(env.path) if env.path else None,
            "shape": list(env.image.shape),
            "clamped_negatives": env.clamped_negatives,
        },
        "scene": dataclasses.asdict(scene),
        "config": {
            "sizes": list(config.sizes),
            "samples": config.samples,
            "repeats": config.repeats,
            "reference": config.reference,
        },
        "exposure": exposure,
        "heatmap": {"kind": "abs", "vmin": vrange[0], "vmax": vrange[1], "cmap": HEATMAP_CMAP},
        "sphere_map_shown": map_size,
    }

    # Files. overview.png first, then the tables; index.html last, with the wall time so far.
    files: list[Path] = []
    overview = _overview_figure(
        env.name, config.sizes, ref_png, approx_png, errors, ref_mask, vrange, rows, trend, against
    )
    _atomic_write(out / "overview.png", _figure_png(overview, dpi=100))
    files.append(out / "overview.png")
    sweep_part = None
    if config.sweep != "none":
        from spheremap import sweep_report

        progress(f"speed-against-error sweep ({config.sweep}) ...")
        sweep_part = sweep_report.run(
            out,
            scene,
            config.sweep_envs or (config.env,),
            config.sweep_envs[0] if config.sweep_envs else config.env,
            quick=config.sweep == "quick",
            library=config.sweep == "default",  # the quick sweep (tests) skips the library
        )
        files += sweep_part.files
    meta["total_wall_s"] = time.perf_counter() - t_start
    payload = {
        "meta": meta,
        "reference": ref_info,
        "exact": exact_info,
        "trend": trend,
        "rows": rows,
        "sweep_answer": sweep_part.answer if sweep_part else None,
    }
    _atomic_write(
        out / "results.json",
        (json.dumps(payload, indent=2, allow_nan=False) + "\n").encode("utf-8"),
    )
    _atomic_write(out / "results.csv", _csv_bytes(rows))
    files += [out / "results.json", out / "results.csv"]
    page = _html(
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
            "colorbar": colorbar_png,
            "map": map_png,
            "trend": trend_fig,
        },
        extra_html=sweep_part.html if sweep_part else "",
    )
    _atomic_write(out / "index.html", page.encode("utf-8"))
    files.append(out / "index.html")
    progress(f"wrote {', '.join(str(f) for f in files)}")
    log(_summary_table(rows, against))
    log(trend["sentence"])
    if sweep_part:
        log(sweep_part.summary)
    log(f"total wall time {time.perf_counter() - t_start:.1f} s")
    return ReportResult(out, meta, ref_info, exact_info, trend, rows, files)


def _use_agg() -> None:
    import matplotlib

    matplotlib.use("Agg", force=True)


def _csv_bytes(rows: list[dict[str, Any]]) -> bytes:
    buf = io.StringIO()
    fields = list(rows[0].keys())
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue().encode("utf-8")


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


def _colorbar_png(vrange: tuple[float, float]) -> bytes:
    """The heatmaps' shared colour scale as a horizontal bar."""
    import matplotlib
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import LogNorm

    fig = plt.figure(figsize=(6.4, 0.95), dpi=100)
    cax = fig.add_axes((0.04, 0.52, 0.92, 0.3))
    mappable = ScalarMappable(norm=LogNorm(*vrange), cmap=matplotlib.colormaps[HEATMAP_CMAP])
    cb = fig.colorbar(mappable, cax=cax, orientation="horizontal")
    cb.set_label("|error| per pixel (mean over RGB, linear radiance)", fontsize=9)
    cb.ax.tick_params(labelsize=8)
    return _figure_png(fig, dpi=100)


def _error_plot(
    rows: list[Row],
    trend: dict[str, Any],
    against: str,
    figsize: tuple[float, float],
    ax: Any = None,
) -> Any:
    import matplotlib.pyplot as plt

    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=figsize, layout="constrained")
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
    import matplotlib
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    if len(sizes) <= 3:
        shown = list(sizes)
    else:
        shown = [sizes[0], sizes[len(sizes) // 2], sizes[-1]]
    n = len(shown)
    fig = plt.figure(figsize=(16, 4.2 * n + 0.6), layout="constrained")
    grid = fig.add_gridspec(n, 4, width_ratios=(1, 1, 1.12, 1.7))
    ref_rgb = _decode_png(ref_png)
    norm = LogNorm(*vrange)
    cmap = matplotlib.colormaps[HEATMAP_CMAP].with_extremes(bad=OFF_OBJECT)
    im = None
    for i, s in enumerate(shown):
        row = next(r for r in rows if r["size"] == s)
        panels = [
            (ref_rgb, "Mitsuba reference" if against == "Mitsuba" else "reference (exact)"),
            (_decode_png(approx_png[s]), f"sphere map {s}x{s}"),
        ]
        for j, (rgb, title) in enumerate(panels):
            ax = fig.add_subplot(grid[i, j])
            ax.imshow(rgb, interpolation="nearest")
            ax.set_title(title)
            ax.set_axis_off()
        ax = fig.add_subplot(grid[i, 2])
        err = np.ma.masked_array(np.clip(errors[s], *vrange), mask=~mask)
        im = ax.imshow(err, norm=norm, cmap=cmap, interpolation="nearest")
        ax.set_title(f"|error|, object RMSE {row['object_rmse']:.3g}")
        ax.set_axis_off()
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
    _error_plot(rows, trend, against, figsize=(0, 0), ax=fig.add_subplot(grid[:, 3]))
    fig.suptitle(f"Sphere map vs ray tracing: a mirror sphere in the {env_name} panorama")
    return fig


# --------------------------------------------------------------------------------------------
# HTML
# --------------------------------------------------------------------------------------------

_CSS = """
body { font-family: system-ui, -apple-system, 'Segoe UI', sans-serif; margin: 24px auto;
       max-width: 1480px; padding: 0 16px; color: #1d2125; background: #fbfbfc; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { margin-top: 1.6em; font-size: 1.25em; }
p.lead { color: #444; margin-top: 0; }
.verdict { font-size: 1.05em; padding: 10px 14px; border-left: 4px solid #2b7a4b;
           background: #eef7f1; } .verdict.bad { border-color: #b03a2e; background: #fbeeec; }
table { border-collapse: collapse; font-variant-numeric: tabular-nums; }
th, td { padding: 4px 10px; border-bottom: 1px solid #dde; text-align: right; }
th { background: #eef0f4; } td.l, th.l { text-align: left; }
.row { display: grid; grid-template-columns: repeat(3, minmax(0, 1fr)); gap: 8px;
       align-items: start; margin-bottom: 18px; }
.row figure, .pair figure { margin: 0; } .row img, .pair img { width: 100%; display: block; }
img.px { image-rendering: pixelated; }
figcaption { font-size: 0.85em; color: #444; padding: 2px 0 0; }
.pair { display: grid; grid-template-columns: repeat(3, minmax(0, 420px)); gap: 12px; }
.cbar { position: sticky; top: 0; z-index: 1; background: #fbfbfc; padding: 4px 0;
        margin-bottom: 8px; border-bottom: 1px solid #dde; }
.cbar img { display: block; width: 640px; max-width: 100%; }
.meta td, .meta th { text-align: left; }
code { background: #eef0f4; padding: 0 3px; border-radius: 3px; }
"""


def _fmt(v: float, digits: int = 4) -> str:
    return f"{v:.{digits}g}"


def _html(
    *,
    meta: dict[str, Any],
    ref_info: dict[str, Any],
    exact_info: dict[str, Any],
    trend: dict[str, Any],
    rows: list[Row],
    images: dict[str, Any],
    extra_html: str = "",
) -> str:
    e = html.escape
    env_name = e(meta["environment"]["name"])
    env_h, env_w = meta["environment"]["shape"][:2]
    scene = meta["scene"]
    versions = meta["versions"]
    machine = meta["machine"]
    against = "Mitsuba" if ref_info["renderer"] == "mitsuba" else "the exact render"
    ref_title = "Mitsuba reference" if ref_info["renderer"] == "mitsuba" else "reference: exact"
    ok = (
        trend["vs_reference"]["monotone_decreasing"]
        and (trend["vs_reference"]["loglog_slope"] or 0) < 0
    )
    parts: list[str] = []
    add = parts.append
    add("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>")
    add("<meta name='viewport' content='width=device-width, initial-scale=1'>")
    add("<title>spheremap report: sphere map vs ray tracing</title>")
    add(f"<style>{_CSS}</style></head><body>")
    add("<h1>How wrong is the sphere map? A mirror sphere, ray traced vs sphere-mapped</h1>")
    add(
        f"<p class='lead'>A perfect mirror sphere (radius {scene['radius']:g} at "
        f"{tuple(scene['center'])}) in the distant environment <b>{env_name}</b> "
        f"({env_w}x{env_h} lat-long), seen from "
        f"{tuple(scene['origin'])} looking at {tuple(scene['target'])}, up {tuple(scene['up'])}, "
        f"fov {scene['fov']:g} deg, {scene['width']}x{scene['height']} pixels, one ray per pixel "
        f"centre. The sphere map is resampled from the panorama for this very view "
        f"({meta['config']['samples']}x{meta['config']['samples']} samples per texel, box filter) "
        f"and looked up per pixel (bilinear), so the error measured is the map's own: "
        f"parametrization and resampling.</p>"
    )
    if ref_info["renderer"] != "mitsuba":
        add(
            "<p class='verdict bad'><b>No Mitsuba ground truth in this report:</b> the "
            "reference is the Rust core's exact render (<code>--reference exact</code>).</p>"
        )
    add(
        f"<p class='verdict{'' if ok else ' bad'}'>{e(trend['sentence'])}<br>"
        f"{e(trend['sentence_vs_exact'])}</p>"
    )

    # Ground-truth check.
    add("<h2>Reference and ground-truth check</h2>")
    if ref_info["renderer"] == "mitsuba":
        c = exact_info["check"]
        add(
            f"<p>Mitsuba {e(str(versions['mitsuba']))} (<code>{e(ref_info['variant'])}</code>) "
            f"rendered the reference in {ref_info['render_s']:.2f} s (the first render in this "
            "process: Dr.Jit's tracing and JIT, or its kernel cache, included; scene build "
            f"{ref_info['build_s']:.2f} s). The Rust core's exact render "
            f"takes {exact_info['render_s'] * 1e3:.1f} ms (median of {meta['config']['repeats']}). "
            f"<b>Exact vs Mitsuba</b> on the {c['interior_px']} interior object pixels (3x3 "
            f"neighbourhood inside both masks): max |difference| "
            f"<b>{c['interior_max_abs']:.3g}</b> (mean {c['interior_mean_abs']:.2g}; the "
            f"reference's brightest interior value is {c['interior_ref_max']:.3g}); "
            f"{c['silhouette_px_excluded']} silhouette pixels excluded; the hit masks differ on "
            f"{c['mask_mismatch_px']} pixels; background max |difference| "
            f"{c['background_max_abs']:.3g}. "
            + (
                f"That is within the float32 tolerance ({c['tolerance']:.3g}), so the "
                "differences below are the sphere map's, not Mitsuba's.</p>"
                if c["agrees"]
                else f"</p><p class='verdict bad'><b>The exact render DISAGREES with Mitsuba</b> "
                f"beyond the float32 tolerance ({c['tolerance']:.3g}): the numbers below mix "
                "a core or reference bug into the sphere-map error.</p>"
            )
        )
    add("<div class='pair'>")
    add(_figure(images["reference"], f"{ref_title} ({scene['width']}x{scene['height']})"))
    add(_figure(images["exact"], "Rust core, exact lookups"))
    add(
        _figure(
            images["map"],
            f"the sphere map itself, {meta['sphere_map_shown']}x"
            f"{meta['sphere_map_shown']}, row 0 at the top (a mirror ball seen from far away; "
            "the rim is the direction behind the sphere, and texels outside the disk hold "
            "that direction's colour)",
            pixelated=True,
        )
    )
    add("</div>")
    add(
        f"<p>Previews: linear radiance x 2^{meta['exposure']:g} (one exposure for every image "
        "on this page), clamped, sRGB.</p>"
    )

    # Table.
    add("<h2>Error and time per map size</h2>")
    add(
        f"<p>Errors on the object's {ref_info['object_px']} pixels against {e(against)}, in "
        "linear radiance (the panorama's own units); relMSE = mean((x-y)^2/(y^2+0.01)). "
        "'vs exact' is the object RMSE against the Rust exact render. Times are medians of "
        f"{meta['config']['repeats']} runs on {machine['cpu_count']} CPUs.</p>"
    )
    add(
        "<table><tr><th>map size</th><th>RMSE</th><th>relMSE</th><th>mean |err|</th>"
        "<th>max |err|</th><th>p99 |err|</th><th>RMSE vs exact</th><th>frame RMSE</th>"
        "<th>map build</th><th>render</th></tr>"
    )
    for r in rows:
        add(
            f"<tr><td>{r['size']}</td><td>{_fmt(r['object_rmse'])}</td>"
            f"<td>{_fmt(r['object_relmse'])}</td><td>{_fmt(r['object_mean_abs'])}</td>"
            f"<td>{_fmt(r['object_max_abs'])}</td><td>{_fmt(r['object_p99_abs'])}</td>"
            f"<td>{_fmt(r['vs_exact_object_rmse'])}</td><td>{_fmt(r['frame_rmse'])}</td>"
            f"<td>{r['map_build_s'] * 1e3:.1f} ms</td><td>{r['render_s'] * 1e3:.1f} ms</td></tr>"
        )
    add(
        "<tr><td class='l'>exact lookups</td><td colspan='7' class='l'>no map: the core's "
        "exact render (for the speed comparison)</td><td>-</td>"
        f"<td>{exact_info['render_s'] * 1e3:.1f} ms</td></tr>"
    )
    if ref_info["renderer"] == "mitsuba":
        add(
            f"<tr><td class='l'>Mitsuba</td><td colspan='7' class='l'>the reference, "
            f"{e(str(ref_info['variant']))}, one render (the first in the process; scene "
            f"build {ref_info['build_s'] * 1e3:.1f} ms)</td><td>-</td>"
            f"<td>{ref_info['render_s'] * 1e3:.1f} ms</td></tr>"
        )
    add("</table>")
    add(
        f"<p><img src='{_data_uri(images['trend'])}' alt='error vs map size' "
        "style='max-width:720px;width:100%'></p>"
    )

    # Per-size images.
    hm = meta["heatmap"]
    add("<h2>Per size: reference | sphere map | error</h2>")
    add(
        f"<p>Heatmap: |sphere map - {e(against)}| per pixel (mean over RGB), on one log scale "
        f"for all sizes, {hm['vmin']:.3g} to {hm['vmax']:.3g} (clipped at both ends); off-object "
        "pixels in grey.</p>"
    )
    add("<div class='sizes'>")
    add(f"<div class='cbar'><img src='{_data_uri(images['colorbar'])}' alt='colour scale'></div>")
    for r in rows:
        s = r["size"]
        add("<div class='row'>")
        add(_figure(images["reference"], ref_title))
        add(
            _figure(
                images["approx"][s],
                f"sphere map {s}x{s}: RMSE {_fmt(r['object_rmse'])}, "
                f"max {_fmt(r['object_max_abs'])}",
            )
        )
        add(_figure(images["heat"][s], f"|error|, size {s}", pixelated=True))
        add("</div>")
    add("</div>")

    add(extra_html)

    # Provenance.
    llvm = f"libLLVM {ref_info['llvm_version']}" if ref_info.get("llvm_version") else ""
    add("<h2>Run</h2><table class='meta'>")
    rows_meta = [
        ("date", meta["date"]),
        ("versions", ", ".join(f"{k} {v}" for k, v in versions.items() if v)),
        (
            "reference",
            f"{ref_info['renderer']} {ref_info.get('variant') or ''} {llvm}",
        ),
        ("machine", f"{machine['platform']}; {machine['cpu']}; {machine['cpu_count']} CPUs"),
        (
            "environment",
            f"{meta['environment']['name']} ({meta['environment']['path']}), "
            f"{meta['environment']['clamped_negatives']} negative values clamped",
        ),
        (
            "settings",
            f"sizes {meta['config']['sizes']}, {meta['config']['samples']}x"
            f"{meta['config']['samples']} samples per texel, {meta['config']['repeats']} "
            "repeats",
        ),
        (
            "total wall time",
            f"{meta['total_wall_s']:.1f} s (the whole run, up to writing this page)",
        ),
    ]
    for k, v in rows_meta:
        add(f"<tr><th>{e(k)}</th><td>{e(str(v))}</td></tr>")
    add("</table></body></html>\n")
    return "\n".join(parts)


def _figure(png: bytes, caption: str, pixelated: bool = False) -> str:
    cls = " class='px'" if pixelated else ""
    cap = html.escape(caption)
    img = f"<img{cls} src='{_data_uri(png)}' alt='{cap}'>"
    return f"<figure>{img}<figcaption>{cap}</figcaption></figure>"
