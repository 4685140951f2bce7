"""How the report draws: one exposure for every preview, one logarithmic colour scale for every
error heatmap, and figures made with matplotlib's object API (``matplotlib.figure.Figure``,
never ``pyplot``), so drawing never switches a user's matplotlib backend or touches its global
state. Every PNG is written with the package's one atomic writer.
"""

from __future__ import annotations

import base64
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap._util.files import atomic_write

__all__ = [
    "HEATMAP_CMAP",
    "HEATMAP_DECADES",
    "OFF_OBJECT",
    "choose_exposure",
    "colorbar_png",
    "data_uri",
    "decode_png",
    "figure",
    "figure_png",
    "heatmap_range",
    "heatmap_rgb",
    "loglog_slope",
    "png_bytes",
    "save_figure",
]

#: Luminance weights (linear Rec. 709) for the exposure choice.
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
#: Decades shown by the error heatmaps below their top value.
HEATMAP_DECADES = 4
#: Colour map of the heatmaps; pixels off the object are drawn in OFF_OBJECT.
HEATMAP_CMAP = "magma"
OFF_OBJECT = (0.22, 0.24, 0.27)


def figure(**kwargs: Any) -> Any:
    """A new ``matplotlib.figure.Figure`` (object API: no pyplot, no backend switch)."""
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def figure_png(fig: Any, dpi: int = 100) -> bytes:
    """The figure as PNG bytes (Agg, through the figure's own canvas)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def save_figure(fig: Any, path: str | Path, dpi: int = 100) -> Path:
    """Writes the figure as a PNG at ``path`` (atomically; the folder is created)."""
    return atomic_write(Path(path), figure_png(fig, dpi))


def cmap(name: str, **extremes: Any) -> Any:
    """A colour map from matplotlib's registry, with ``bad``/``under``/``over`` colours."""
    import matplotlib

    cm = matplotlib.colormaps[name]
    return cm.with_extremes(**extremes) if extremes else cm


def loglog_slope(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Least-squares slope of log(y) against log(x); None with fewer than 2 usable points."""
    pts = [(a, b) for a, b in zip(x, y, strict=True) if a > 0 and b > 0]
    if len({a for a, _ in pts}) < 2:
        return None
    lx, ly = np.log([a for a, _ in pts]), np.log([b for _, b in pts])
    return float(np.polyfit(lx, ly, 1)[0])


def choose_exposure(reference: npt.ArrayLike) -> float:
    """The one preview exposure of a report, in stops, from the reference image: its 90th
    percentile luminance maps to 1 (brighter pixels clip), rounded to half a stop."""
    lum = np.asarray(reference, dtype=np.float64) @ LUMINANCE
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


def decode_png(data: bytes) -> npt.NDArray[np.float32]:
    """PNG bytes -> float32 RGB(A) in [0, 1]."""
    import matplotlib.image as mpimg

    return np.asarray(mpimg.imread(io.BytesIO(data), format="png"), dtype=np.float32)


def png_bytes(rgb: npt.NDArray[np.floating[Any]]) -> bytes:
    """A float RGB image in [0, 1] (clipped) as PNG bytes."""
    import matplotlib.image as mpimg

    buf = io.BytesIO()
    mpimg.imsave(buf, np.clip(rgb, 0.0, 1.0), format="png")
    return buf.getvalue()


def data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def heatmap_rgb(
    err: npt.NDArray[np.floating[Any]],
    mask: npt.NDArray[np.bool_],
    vrange: tuple[float, float],
) -> npt.NDArray[np.float32]:
    """``err`` coloured on the shared log scale; pixels off the object in OFF_OBJECT."""
    from matplotlib.colors import LogNorm

    norm = LogNorm(vmin=vrange[0], vmax=vrange[1], clip=True)
    clipped = np.clip(np.asarray(err, dtype=np.float64), vrange[0], vrange[1])
    rgb = np.asarray(cmap(HEATMAP_CMAP)(norm(clipped))[..., :3], dtype=np.float32)
    rgb[~mask] = OFF_OBJECT
    return rgb


def colorbar_png(
    vrange: tuple[float, float],
    label: str = "|error| per pixel (mean over RGB, linear radiance)",
) -> bytes:
    """The heatmaps' shared colour scale as a horizontal bar."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import LogNorm

    fig = figure(figsize=(6.4, 0.95), dpi=100)
    cax = fig.add_axes((0.04, 0.52, 0.92, 0.3))
    mappable = ScalarMappable(norm=LogNorm(*vrange), cmap=cmap(HEATMAP_CMAP))
    cb = fig.colorbar(mappable, cax=cax, orientation="horizontal")
    cb.set_label(label, fontsize=9)
    cb.ax.tick_params(labelsize=8)
    return figure_png(fig, dpi=100)
