"""Image-error metrics for HDR renders (test image against a Mitsuba reference).

Rules this module enforces (see ``docs/metrics.md``):

1. **Finiteness is checked first, separately.** Every metric runs :func:`check_finite` on
   both images and raises :class:`NonFiniteImageError` on any NaN or +/-Inf *anywhere in the
   frame* (also outside a mask): a render with a NaN is a failed render, whatever the mean
   error says. FLIP, OpenImageIO's ``compare`` and SSIM silently absorb or propagate them.
   Negative values are counted (:class:`Finiteness`) but allowed: real HDR files carry small
   negatives from lossy compression.
2. Errors are computed on the whole frame and, given a boolean ``(H, W)`` mask, on the
   object's pixels (:func:`compare` reports both).
3. HDR errors: RMSE, relMSE, mean / max / 99th-percentile absolute error, HDR-FLIP with
   **fixed** exposures given by the caller (:func:`flip_exposures` computes them once per
   reference so every method compared on it shares them).
4. PSNR and SSIM only on tone-mapped values (:func:`tonemap`) with ``data_range = 1``.

Conventions: images are real arrays of shape ``(H, W, C)`` (``C >= 1``; FLIP needs
``C == 3``, linear RGB); all arithmetic is float64. Only numpy is imported at import time;
scikit-image and flip-evaluator are imported inside the functions that need them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "FLIP_DEFAULT_PPD",
    "RELMSE_EPS",
    "REL_ERROR_EPS",
    "Finiteness",
    "FlipExposures",
    "NonFiniteImageError",
    "angular_error",
    "check_finite",
    "compare",
    "error_map",
    "finiteness",
    "flip_exposures",
    "flip_hdr",
    "max_abs",
    "mean_abs",
    "p99_abs",
    "psnr_tonemapped",
    "relmse",
    "rmse",
    "ssim_tonemapped",
    "tonemap",
]

#: Denominator offset of relMSE, ``(x - y)^2 / (y^2 + RELMSE_EPS)`` (Monte-Carlo papers' form).
RELMSE_EPS = 0.01
#: Denominator offset of the relative error map, ``|x - y| / (|y| + REL_ERROR_EPS)``.
REL_ERROR_EPS = 0.01
#: flip-evaluator's default pixels per degree (0.7 m from a 0.7 m wide 3840-pixel display).
FLIP_DEFAULT_PPD = 67.02064514160156
#: Gamma of the fixed tone-mapping operator used before PSNR / SSIM.
TONEMAP_GAMMA = 2.2
#: Linear-sRGB (Rec. 709) luminance weights, as used by FLIP to pick exposures.
_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
#: FLIP's ACES fit ``t(x) = (a x^2 + b x + c) / (d x^2 + e x + f)`` (with its 0.6 pre-scale).
_ACES = (0.6 * 0.6 * 2.51, 0.6 * 0.03, 0.0, 0.6 * 0.6 * 2.43, 0.6 * 0.59, 0.14)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


# --------------------------------------------------------------------------- finiteness


@dataclass(frozen=True)
class Finiteness:
    """Pixel counts of non-finite and negative values in an image (or its masked part).

    A pixel is counted in a category when *any* of its channels falls in it, so one pixel
    can count in several categories (NaN in R and negative G). ``first_nonfinite`` is the
    (row, col) of the first pixel, in row-major order, holding a NaN or an Inf.
    """

    nan: int
    posinf: int
    neginf: int
    negative: int
    n_pixels: int
    first_nonfinite: tuple[int, int] | None = None

    @property
    def inf(self) -> int:
        """Pixels holding +Inf or -Inf (a pixel holding both counts twice)."""
        return self.posinf + self.neginf

    @property
    def ok(self) -> bool:
        """True when no pixel holds a NaN or an Inf (negatives are allowed)."""
        return self.nan == 0 and self.inf == 0


class NonFiniteImageError(ValueError):
    """An image holds NaN or Inf values; the comparison is refused."""

    def __init__(self, name: str, counts: Finiteness) -> None:
        self.name = name
        self.counts = counts
        where = counts.first_nonfinite
        first = f"; first at (row {where[0]}, col {where[1]})" if where is not None else ""
        super().__init__(
            f"{name} image is not finite: {counts.nan} NaN, {counts.posinf} +Inf, "
            f"{counts.neginf} -Inf pixel(s) out of {counts.n_pixels}{first}"
        )


def _as_real_array(img: ArrayLike, name: str) -> NDArray[np.generic]:
    arr = np.asarray(img)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must be a real numeric array, got dtype {arr.dtype}")
    return arr


def _validate_mask(
    mask: ArrayLike | None, hw: tuple[int, ...], name: str = "mask"
) -> BoolArray | None:
    if mask is None:
        return None
    m = np.asarray(mask)
    if m.dtype != np.bool_:
        raise TypeError(f"{name} must be a boolean array, got dtype {m.dtype}")
    if m.shape != hw:
        raise ValueError(f"{name} shape {m.shape} does not match image shape (H, W) = {hw}")
    if not m.any():
        raise ValueError(f"{name} is empty (no True pixel): nothing to measure")
    return m


def finiteness(img: ArrayLike, mask: ArrayLike | None = None) -> Finiteness:
    """Count NaN, +Inf, -Inf and negative pixels of an ``(H, W)`` or ``(H, W, C)`` image.

    With a boolean ``(H, W)`` mask only the masked pixels are counted (``n_pixels`` is the
    mask's size). Raises ``ValueError`` on a bad shape or mask, ``TypeError`` on a
    non-numeric dtype.
    """
    arr = _as_real_array(img, "image")
    if arr.ndim == 2:
        arr = arr[:, :, np.newaxis]
    if arr.ndim != 3:
        raise ValueError(f"image must have shape (H, W) or (H, W, C), got {arr.shape}")
    m = _validate_mask(mask, arr.shape[:2])
    px = arr.reshape(-1, arr.shape[2]) if m is None else arr[m]
    rows = np.arange(arr.shape[0] * arr.shape[1]) if m is None else np.flatnonzero(m)
    nan: NDArray[np.bool_]
    posinf: NDArray[np.bool_]
    neginf: NDArray[np.bool_]
    if arr.dtype.kind in "iu":
        nan = posinf = neginf = np.zeros(px.shape[0], dtype=bool)
    else:
        fpx = cast(NDArray[np.floating[Any]], px)  # a real float array (_as_real_array)
        nan = np.asarray(np.isnan(fpx).any(axis=1))
        posinf = np.asarray(np.isposinf(fpx).any(axis=1))
        neginf = np.asarray(np.isneginf(fpx).any(axis=1))
    negative = np.asarray(np.asarray(px) < 0).any(axis=1)
    bad = np.flatnonzero(nan | posinf | neginf)
    first = None
    if bad.size:
        r, c = divmod(int(rows[bad[0]]), arr.shape[1])
        first = (r, c)
    return Finiteness(
        nan=int(nan.sum()),
        posinf=int(posinf.sum()),
        neginf=int(neginf.sum()),
        negative=int(negative.sum()),
        n_pixels=int(px.shape[0]),
        first_nonfinite=first,
    )


def check_finite(img: ArrayLike, name: str) -> Finiteness:
    """Return :func:`finiteness` of the whole image, or raise :class:`NonFiniteImageError`.

    The message names the image, gives the NaN / +Inf / -Inf pixel counts and the first
    bad pixel as (row, col).
    """
    counts = finiteness(img)
    if not counts.ok:
        raise NonFiniteImageError(name, counts)
    return counts


# --------------------------------------------------------------------------- input checks


def _prepare(
    test: ArrayLike, reference: ArrayLike, mask: ArrayLike | None = None
) -> tuple[FloatArray, FloatArray, BoolArray | None, Finiteness]:
    """Validate shapes and mask, gate finiteness of both images, convert to float64."""
    t = _as_real_array(test, "test")
    r = _as_real_array(reference, "reference")
    if t.ndim != 3 or r.ndim != 3:
        raise ValueError(
            f"images must have shape (H, W, C); got test {t.shape}, reference {r.shape}"
        )
    if t.shape != r.shape:
        raise ValueError(f"test shape {t.shape} differs from reference shape {r.shape}")
    if 0 in t.shape:
        raise ValueError(f"images are empty: shape {t.shape}")
    m = _validate_mask(mask, t.shape[:2])
    counts = check_finite(t, "test")
    check_finite(r, "reference")
    return t.astype(np.float64, copy=False), r.astype(np.float64, copy=False), m, counts


def _region(a: FloatArray, mask: BoolArray | None) -> FloatArray:
    """Pixels of ``a`` (H, W, C) as an (N, C) array, all of them or the masked ones."""
    return a.reshape(-1, a.shape[2]) if mask is None else a[mask]


# --------------------------------------------------------------------------- HDR errors
# Each takes (x, y) = (test, reference) pixels of one region as (N, C) float64 arrays.


def _rmse(x: FloatArray, y: FloatArray) -> float:
    return math.sqrt(float(np.mean((x - y) ** 2)))


def _relmse(x: FloatArray, y: FloatArray) -> float:
    per_channel = np.mean((x - y) ** 2 / (y * y + RELMSE_EPS), axis=0)
    return float(np.mean(per_channel))


def _mean_abs(x: FloatArray, y: FloatArray) -> float:
    return float(np.mean(np.abs(x - y)))


def _max_abs(x: FloatArray, y: FloatArray) -> float:
    return float(np.max(np.abs(x - y)))


def _p99_abs(x: FloatArray, y: FloatArray) -> float:
    return float(np.percentile(np.mean(np.abs(x - y), axis=1), 99.0))


_METRICS = {
    "rmse": _rmse,
    "relmse": _relmse,
    "mean_abs": _mean_abs,
    "max_abs": _max_abs,
    "p99_abs": _p99_abs,
}


def rmse(test: ArrayLike, reference: ArrayLike, mask: ArrayLike | None = None) -> float:
    """Root-mean-square error ``sqrt(mean((x - y)^2))`` over pixels and channels.

    ``test`` and ``reference`` are ``(H, W, C)`` images; ``mask`` an optional non-empty
    boolean ``(H, W)`` restricting the pixels. Raises :class:`NonFiniteImageError` if either
    image holds a NaN/Inf anywhere, ``ValueError`` on shape or mask problems.
    """
    x, y, m, _ = _prepare(test, reference, mask)
    return _rmse(_region(x, m), _region(y, m))


def relmse(test: ArrayLike, reference: ArrayLike, mask: ArrayLike | None = None) -> float:
    """Relative MSE ``mean((x - y)^2 / (y^2 + 0.01))``, y the reference.

    Exactly: for each channel c the mean over the region's pixels of
    ``(x_c - y_c)^2 / (y_c^2 + RELMSE_EPS)``, then the plain mean of those C per-channel
    values (equal to the mean over all pixel-channel values, every channel having the same
    pixel count). Same arguments and errors as :func:`rmse`.
    """
    x, y, m, _ = _prepare(test, reference, mask)
    return _relmse(_region(x, m), _region(y, m))


def mean_abs(test: ArrayLike, reference: ArrayLike, mask: ArrayLike | None = None) -> float:
    """Mean absolute error ``mean(|x - y|)`` over pixels and channels (see :func:`rmse`)."""
    x, y, m, _ = _prepare(test, reference, mask)
    return _mean_abs(_region(x, m), _region(y, m))


def max_abs(test: ArrayLike, reference: ArrayLike, mask: ArrayLike | None = None) -> float:
    """Largest absolute error ``max(|x - y|)`` over pixels and channels (see :func:`rmse`)."""
    x, y, m, _ = _prepare(test, reference, mask)
    return _max_abs(_region(x, m), _region(y, m))


def p99_abs(test: ArrayLike, reference: ArrayLike, mask: ArrayLike | None = None) -> float:
    """99th percentile of the per-pixel absolute error.

    The per-pixel error is the mean over channels of ``|x_c - y_c|``; the percentile is
    numpy's default (``method="linear"``) over the region's pixels. See :func:`rmse`.
    """
    x, y, m, _ = _prepare(test, reference, mask)
    return _p99_abs(_region(x, m), _region(y, m))


def compare(
    test: ArrayLike, reference: ArrayLike, mask: ArrayLike | None = None
) -> dict[str, float | int]:
    """All HDR errors of ``test`` against ``reference`` as a flat JSON-serialisable dict.

    Keys: ``frame_<metric>`` and, with a mask, ``object_<metric>`` for metric in rmse,
    relmse, mean_abs, max_abs, p99_abs (Python floats); ``frame_pixels`` and, with a mask,
    ``object_pixels``; ``test_nan``, ``test_inf``, ``test_negative``: whole-frame pixel
    counts of the test image (see :class:`Finiteness`). Since a NaN/Inf raises
    :class:`NonFiniteImageError` first, ``test_nan`` and ``test_inf`` are 0 in any result.
    """
    x, y, m, counts = _prepare(test, reference, mask)
    out: dict[str, float | int] = {}
    regions: list[tuple[str, BoolArray | None]] = [("frame", None)]
    if m is not None:
        regions.append(("object", m))
    for region, rm in regions:
        xr, yr = _region(x, rm), _region(y, rm)
        for name, fn in _METRICS.items():
            out[f"{region}_{name}"] = fn(xr, yr)
    out["frame_pixels"] = int(x.shape[0] * x.shape[1])
    if m is not None:
        out["object_pixels"] = int(m.sum())
    out["test_nan"] = counts.nan
    out["test_inf"] = counts.inf
    out["test_negative"] = counts.negative
    return out


def error_map(
    test: ArrayLike, reference: ArrayLike, kind: Literal["abs", "rel"] = "abs"
) -> NDArray[np.float32]:
    """Per-pixel error as a float32 ``(H, W)`` map (computed in float64).

    ``"abs"``: mean over channels of ``|x - y|``; ``"rel"``: mean over channels of
    ``|x - y| / (|y| + REL_ERROR_EPS)``. Same gate and shape errors as :func:`rmse`.
    """
    if kind not in ("abs", "rel"):
        raise ValueError(f"kind must be 'abs' or 'rel', got {kind!r}")
    x, y, _, _ = _prepare(test, reference)
    e = np.abs(x - y)
    if kind == "rel":
        e = e / (np.abs(y) + REL_ERROR_EPS)
    return np.mean(e, axis=2).astype(np.float32)


# --------------------------------------------------------------------------- HDR-FLIP


class FlipExposures(NamedTuple):
    """A fixed HDR-FLIP exposure range; pass as ``flip_hdr(t, r, **e._asdict())``."""

    start_exposure: float
    stop_exposure: float
    num_exposures: int


def _flip_num_exposures(start: float, stop: float) -> int:
    """FLIP's own rule: one exposure per stop, at least two."""
    return max(2, math.ceil(stop - start))


def flip_exposures(reference: ArrayLike, mask: ArrayLike | None = None) -> FlipExposures:
    """Compute a fixed HDR-FLIP exposure range from a reference, once, to share across methods.

    Rule (FLIP's own automatic rule, Andersson et al. 2021, made robust to black
    backgrounds): clamp the reference to >= 0 as :func:`flip_hdr` does, take the luminance
    ``Y = 0.2126 R + 0.7152 G + 0.0722 B`` of its pixels (inside ``mask`` if given) and keep
    those **with Y > 0** (a black background is left out). With ``x85`` the input that
    FLIP's ACES tone mapper maps to 0.85 (~2.1189),

    - ``start = log2(x85 / max(Y))``
    - ``stop  = log2(x85 / median(Y))``, median being ``sorted(Y)[n // 2]`` as in FLIP
    - ``num   = max(2, ceil(stop - start))``.

    On a reference whose pixels all have Y > 0 this reproduces what flip-evaluator picks
    by itself (to float32 rounding); on a mostly black one FLIP's median is 0 and it runs
    ~25 exposures, this rule does not. Raises ``ValueError`` if the reference is not
    ``(H, W, 3)`` or has no pixel with positive luminance, :class:`NonFiniteImageError`
    on NaN/Inf.
    """
    r = _as_real_array(reference, "reference")
    if r.ndim != 3 or r.shape[2] != 3 or 0 in r.shape:
        raise ValueError(f"reference must have shape (H, W, 3) with H, W > 0, got {r.shape}")
    m = _validate_mask(mask, r.shape[:2])
    check_finite(r, "reference")
    lum = _region(np.maximum(r.astype(np.float64, copy=False), 0.0), m) @ _LUMINANCE
    lum = np.sort(lum[lum > 0])
    if lum.size == 0:
        raise ValueError("reference has no pixel with positive luminance: no exposure range")
    a, b, c, d, e, f = _ACES
    t = 0.85
    qa, qb, qc = a - t * d, b - t * e, c - t * f
    x85 = (-qb + math.sqrt(qb * qb - 4.0 * qa * qc)) / (2.0 * qa)
    start = math.log2(x85 / float(lum[-1]))
    stop = math.log2(x85 / float(lum[lum.size // 2]))
    return FlipExposures(start, stop, _flip_num_exposures(start, stop))


def flip_hdr(
    test: ArrayLike,
    reference: ArrayLike,
    *,
    start_exposure: float,
    stop_exposure: float,
    num_exposures: int | None = None,
    ppd: float = FLIP_DEFAULT_PPD,
) -> tuple[float, NDArray[np.float32]]:
    """HDR-FLIP (flip-evaluator, ACES tone mapper) with fixed exposures given by the caller.

    ``test`` and ``reference`` are linear-RGB ``(H, W, 3)`` images. ``num_exposures``
    defaults to FLIP's rule ``max(2, ceil(stop - start))``. Negative values (compression
    noise) are clamped to 0 first: HDR-FLIP is defined on non-negative radiance and
    flip-evaluator does not clamp them itself (a -0.01 block scores differently from 0).
    Returns ``(mean FLIP error, float32 (H, W) error map in [0, 1])``; average the map
    over a mask for an object-only score.

    Everything is validated *before* flip-evaluator runs, because it kills the process on
    bad arguments (``sys.exit(1)`` or a C++ ``exit``) and returns 0.0 silently for fewer
    than 2 exposures or a NaN exposure. Raises ``ValueError`` on bad shapes or parameters,
    :class:`NonFiniteImageError` on NaN/Inf (FLIP would silently absorb them).
    """
    t = _as_real_array(test, "test")
    r = _as_real_array(reference, "reference")
    if t.ndim != 3 or t.shape[2] != 3 or 0 in t.shape:
        raise ValueError(f"FLIP needs (H, W, 3) images with H, W > 0, got test {t.shape}")
    if t.shape != r.shape:
        raise ValueError(f"test shape {t.shape} differs from reference shape {r.shape}")
    start, stop = float(start_exposure), float(stop_exposure)
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise ValueError(f"exposures must be finite, got start={start}, stop={stop}")
    if start > stop:
        raise ValueError(f"start_exposure {start} must be <= stop_exposure {stop}")
    if num_exposures is None:
        num_exposures = _flip_num_exposures(start, stop)
    if isinstance(num_exposures, bool) or not isinstance(num_exposures, (int, np.integer)):
        raise ValueError(f"num_exposures must be an int, got {num_exposures!r}")
    if num_exposures < 2:
        raise ValueError(
            f"num_exposures must be >= 2 (FLIP returns 0 for fewer), got {num_exposures}"
        )
    ppd = float(ppd)
    if not (math.isfinite(ppd) and ppd > 0):
        raise ValueError(f"ppd must be positive and finite, got {ppd}")
    check_finite(t, "test")
    check_finite(r, "reference")

    import flip_evaluator

    params = {
        "ppd": ppd,
        "startExposure": start,
        "stopExposure": stop,
        "numExposures": int(num_exposures),
        "tonemapper": "ACES",
    }
    ref32 = np.ascontiguousarray(np.maximum(r, 0), dtype=np.float32)
    test32 = np.ascontiguousarray(np.maximum(t, 0), dtype=np.float32)
    emap, mean, _ = flip_evaluator.evaluate(
        ref32, test32, "HDR", applyMagma=False, computeMeanError=True, parameters=params
    )
    return float(mean), np.asarray(emap, dtype=np.float32).reshape(t.shape[:2])


# --------------------------------------------------------------------------- tone-mapped


def tonemap(img: ArrayLike, exposure: float = 0.0) -> FloatArray:
    """The fixed display operator for PSNR/SSIM: ``clip(x * 2**exposure, 0, 1) ** (1/2.2)``.

    Float64 result in [0, 1]. NaN is not checked here (the metrics gate it first).
    """
    x = _as_real_array(img, "image").astype(np.float64)
    return np.clip(x * 2.0 ** float(exposure), 0.0, 1.0) ** (1.0 / TONEMAP_GAMMA)


def psnr_tonemapped(
    test: ArrayLike,
    reference: ArrayLike,
    exposure: float = 0.0,
    *,
    mask: ArrayLike | None = None,
) -> float:
    """PSNR in dB of the :func:`tonemap`-ped images with peak 1: ``-10 log10(MSE)``.

    MSE over pixels (inside ``mask`` if given) and channels. Identical tone-mapped images
    give ``inf``. Gate and shape errors as :func:`rmse`.
    """
    x, y, m, _ = _prepare(test, reference, mask)
    mse = float(np.mean((_region(tonemap(x, exposure), m) - _region(tonemap(y, exposure), m)) ** 2))
    return math.inf if mse == 0.0 else -10.0 * math.log10(mse)


def ssim_tonemapped(
    test: ArrayLike,
    reference: ArrayLike,
    exposure: float = 0.0,
    *,
    mask: ArrayLike | None = None,
) -> float:
    """Mean SSIM (Wang et al. 2004) of the :func:`tonemap`-ped images.

    scikit-image ``structural_similarity`` with ``gaussian_weights=True, sigma=1.5,
    use_sample_covariance=False, data_range=1, channel_axis=-1`` in float64. Without a
    mask: its mean (over channels of the SSIM map cropped by the 5-pixel filter radius).
    With a mask: the mean of the SSIM map over the pixels that are both masked and inside
    that crop, and over channels (equal to the unmasked value for an all-True mask).
    Needs H, W >= 11 (the 11-tap Gaussian window) and, with a mask, a masked pixel at
    least 5 pixels from the border; ``ValueError`` otherwise.
    """
    x, y, m, _ = _prepare(test, reference, mask)
    win, pad = 11, 5  # skimage: r = int(3.5 * sigma + 0.5) = 5 for sigma = 1.5
    if min(x.shape[:2]) < win:
        raise ValueError(f"SSIM needs images of at least {win}x{win} pixels, got {x.shape[:2]}")
    interior = np.zeros(x.shape[:2], dtype=bool)
    interior[pad:-pad, pad:-pad] = True
    if m is not None and not (m & interior).any():
        raise ValueError(f"mask has no pixel at least {pad} pixels inside the border")

    from skimage.metrics import structural_similarity

    mssim, smap = structural_similarity(
        tonemap(x, exposure),
        tonemap(y, exposure),
        gaussian_weights=True,
        sigma=1.5,
        use_sample_covariance=False,
        data_range=1.0,
        channel_axis=-1,
        full=True,
    )
    if m is None:
        return float(mssim)
    return float(np.mean(smap[m & interior]))


# --------------------------------------------------------------------------- directions


def angular_error(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Angle in radians, in [0, pi], between direction arrays of shape ``(..., 3)``.

    Inputs are normalised, then ``atan2(|a x b|, a . b)`` is used: accurate at every angle,
    where ``acos(a . b)`` loses half the digits near 0 and pi. Shapes broadcast (numpy
    rules). Raises ``ValueError`` if the last axis is not 3, on a zero-length or
    non-finite vector.
    """
    u = np.asarray(a, dtype=np.float64)
    v = np.asarray(b, dtype=np.float64)
    if u.shape[-1:] != (3,) or v.shape[-1:] != (3,):
        raise ValueError(f"directions must have shape (..., 3), got {u.shape} and {v.shape}")
    if not (np.isfinite(u).all() and np.isfinite(v).all()):
        raise ValueError("directions must be finite")
    nu = np.linalg.norm(u, axis=-1, keepdims=True)
    nv = np.linalg.norm(v, axis=-1, keepdims=True)
    if (nu == 0).any() or (nv == 0).any():
        raise ValueError("zero-length direction: angle undefined")
    u, v = u / nu, v / nv
    cross = np.linalg.norm(np.cross(u, v), axis=-1)
    dot = np.sum(u * v, axis=-1)
    return np.arctan2(cross, dot)
