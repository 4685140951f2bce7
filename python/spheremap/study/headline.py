"""The headline numbers of a sweep: the Pareto front of (time, error), the speed-up at equal
error against Mitsuba's spp curve, the same speed-up timed in alternating pairs, and the
sweep scene's error by source.

*At the error a 512² sphere map reaches on the default scene, how many times faster is it than
Mitsuba reaching the same error?* Mitsuba's (frame time, error) points at increasing spp are
interpolated in log-log (:func:`speedup_at_error`: a power law between the two measured points
that bracket the error, the fitted power law outside them), and the time found there is
divided by the sphere map's frame time (map build + render, median of repeats; also given
render-only, for a map built once and reused).
"""

from __future__ import annotations

import itertools
import math
import statistics
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from spheremap import metrics
from spheremap.study import sweep

__all__ = [
    "HEADLINE_SIZE",
    "METRICS",
    "PAIRED_ROUNDS",
    "headline",
    "loglog_solve",
    "paired_headline",
    "pareto_front",
    "source_decomposition",
    "speedup_at_error",
]

Row = dict[str, Any]
#: The map size the headline question is asked at.
HEADLINE_SIZE = 512
#: Rounds of the paired timing behind the headline (~2 s on the default scene). Two full
#: reports 1 min apart gave headlines of 2.18x and 1.46x from the sweep's medians, taken
#: minutes apart; alternating the sides within seconds is what makes the ratio repeatable.
PAIRED_ROUNDS = 9
METRICS = (("object_relmse", "relMSE"), ("object_flip", "FLIP"))


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and math.isfinite(v)


def pareto_front(rows: Sequence[Row], x: str = "time_s", y: str = "object_relmse") -> list[Row]:
    """The rows no other row beats on both ``x`` and ``y`` (lower is better on each), sorted
    by ``x``. Rows missing either value are ignored; of exact ties the first is kept."""
    pts = [r for r in rows if _finite(r.get(x)) and _finite(r.get(y))]
    pts.sort(key=lambda r: (r[x], r[y]))
    front: list[Row] = []
    best = math.inf
    for r in pts:
        if r[y] < best:
            front.append(r)
            best = r[y]
    return front


def loglog_solve(
    points: Sequence[tuple[float, float]], target: float, *, falling: bool = False
) -> dict[str, Any]:
    """The ``x`` at which the curve ``[(x, y), ...]`` (positive values) reaches ``y =
    target``: straight-line interpolation of log(y) against log(x) between the two
    consecutive points (in ``x`` order) whose ``y`` bracket it (a power law between measured
    points); outside the measured ``y`` the least-squares power law through all the points,
    extended (``extrapolated``, with its ``fit_slope``). Raises ValueError with fewer than two
    usable points, or when that law is flat (or, with ``falling``, does not fall: an error
    curve that never reaches a lower error)."""
    pts = sorted((x, y) for x, y in points if x > 0 and y > 0)
    if len(pts) < 2 or not target > 0:
        raise ValueError("need >= 2 curve points with positive values, and a positive target")
    lx, ly, t = np.log([p[0] for p in pts]), np.log([p[1] for p in pts]), math.log(target)
    for i in range(len(pts) - 1):
        y0, y1 = ly[i], ly[i + 1]
        if min(y0, y1) <= t <= max(y0, y1) and y0 != y1:
            w = (t - y0) / (y1 - y0)
            x = float(np.exp(lx[i] + w * (lx[i + 1] - lx[i])))
            return {"x": x, "extrapolated": False, "between": [pts[i], pts[i + 1]]}
    slope, icpt = np.polyfit(lx, ly, 1)
    if falling and slope >= 0:
        raise ValueError("the curve's error does not fall with time: no time reaches the error")
    if slope == 0:
        raise ValueError("the curve is flat: no x reaches the target")
    e = float((t - icpt) / slope)
    # Past float64's range (a target far beyond a nearly flat fit) x is infinite, which the
    # callers read as out of reach: said so, not with numpy's overflow warning.
    x = math.inf if e >= math.log(sys.float_info.max) else math.exp(e)
    return {"x": x, "extrapolated": True, "fit_slope": float(slope)}


def speedup_at_error(
    error: float, time_s: float, curve: Sequence[tuple[float, float]]
) -> dict[str, Any]:
    """How many times faster a method taking ``time_s`` at ``error`` is than the curve
    ``[(time, error), ...]`` (Mitsuba's at increasing spp) reaching the same error.

    The curve's time at ``error`` is found by :func:`loglog_solve`: straight-line
    interpolation of log(error) against log(time) between the two consecutive curve points
    whose errors bracket it (a power law between measured points). Outside the measured
    errors the least-squares power law through all the curve's points is extended, and
    ``extrapolated`` says so. Returns the ``speedup`` (curve time / ``time_s``), the curve's
    ``time_s`` at that error and how it was found; raises ValueError with fewer than two
    usable points.
    """
    if sum(t > 0 and e > 0 for t, e in curve) < 2 or not (error > 0 and time_s > 0):
        raise ValueError("need >= 2 curve points with positive time and error, and a target")
    at = loglog_solve(curve, error, falling=True)
    t = at.pop("x")
    return {"speedup": t / time_s, "curve_time_s": t, **at}


def _find(rows: Sequence[Row], **kv: Any) -> Row | None:
    return next((r for r in rows if all(r.get(k) == v for k, v in kv.items())), None)


def headline(rows: Sequence[Row], scene: str, size: int = HEADLINE_SIZE) -> dict[str, Any]:
    """The speed-up of the ``size``² sphere map (4² samples) over Mitsuba at equal error, per
    metric (object relMSE and object FLIP), on ``scene``."""
    sm_row = _find(rows, scene=scene, method="spheremap", size=size, samples=4)
    curve_rows = sorted(
        (r for r in rows if r["scene"] == scene and r["method"] == "mitsuba"),
        key=lambda r: r["spp"],
    )
    out: dict[str, Any] = {"scene": scene, "size": size}
    if sm_row is None or len(curve_rows) < 2:
        out["error"] = "the sweep has no such sphere-map row or fewer than 2 Mitsuba points"
        return out
    for metric in ("object_relmse", "object_flip"):
        e = sm_row.get(metric)
        curve = [(r["time_s"], r[metric]) for r in curve_rows if r.get(metric) is not None]
        if e is None or len(curve) < 2:
            continue
        try:
            full = speedup_at_error(e, sm_row["time_s"], curve)
            render = speedup_at_error(e, sm_row["render_s_median"], curve)
        except ValueError as why:  # Mitsuba's noisy curve does not fall: no time reaches e
            out.setdefault("unanswered", {})[metric] = f"{why} (errors {[c[1] for c in curve]})"
            continue
        out[metric] = {
            "error": e,
            "spheremap_time_s": sm_row["time_s"],
            "spheremap_render_s": sm_row["render_s_median"],
            **full,
            "speedup_render_only": render["speedup"],
            "mitsuba_spp_range": [curve_rows[0]["spp"], curve_rows[-1]["spp"]],
        }
    return out


def _bracket(curve_rows: Sequence[Row], metric: str, e: float) -> tuple[Row, Row] | None:
    """The two Mitsuba rows, consecutive by spp, whose errors bracket ``e`` (None if none)."""
    for a, b in itertools.pairwise(curve_rows):
        ea, eb = a.get(metric), b.get(metric)
        if ea is not None and eb is not None and ea != eb and min(ea, eb) <= e <= max(ea, eb):
            return a, b
    return None


def paired_headline(
    ctx: sweep.SceneContext,
    rows: Sequence[Row],
    scene: str,
    size: int = HEADLINE_SIZE,
    rounds: int = PAIRED_ROUNDS,
) -> dict[str, Any]:
    """The headline speed-up timed in pairs: the ``size``² sphere map (map build included)
    and the two Mitsuba spp points bracketing its error alternate for ``rounds`` rounds
    (:func:`sweep.paired_times`); per round, Mitsuba's time at the map's error is
    interpolated as in :func:`speedup_at_error`. Per metric: the median speed-up and
    its range over the rounds, and the bracketing spp. Empty where no Mitsuba pair brackets
    the error (the sweep's extrapolated figure stands alone then)."""
    sm_row = _find(rows, scene=scene, method="spheremap", size=size, samples=4)
    if sm_row is None:
        return {}
    curve_rows = sorted(
        (r for r in rows if r["scene"] == scene and r["method"] == "mitsuba"),
        key=lambda r: r["spp"],
    )
    brackets = {
        m: b
        for m, _ in METRICS
        if sm_row.get(m) is not None and (b := _bracket(curve_rows, m, sm_row[m])) is not None
    }
    if not brackets:
        return {}
    spps = sorted({r["spp"] for pair in brackets.values() for r in pair})
    P = sweep.Point
    points = [P(scene, "spheremap", size=size, samples=4)]
    points += [P(scene, "mitsuba", spp=k) for k in spps]
    times = sweep.paired_times(ctx, points, rounds)
    out: dict[str, Any] = {"rounds": len(times)}
    for m, (lo, hi) in brackets.items():
        ratios = []
        for t in times:
            at = dict(zip(spps, t[1:], strict=True))
            curve = [(at[lo["spp"]], lo[m]), (at[hi["spp"]], hi[m])]
            ratios.append(speedup_at_error(sm_row[m], t[0], curve)["speedup"])
        out[m] = {
            "speedup_median": statistics.median(ratios),
            "speedup_min": min(ratios),
            "speedup_max": max(ratios),
            "spp": [lo["spp"], hi["spp"]],
        }
    return out


def source_decomposition(ctx: sweep.SceneContext, size: int) -> list[Row]:
    """Error by source on one scene, each as the object relMSE between two renders that differ
    in that one factor only (so the sources are comparable, not additive): pixel sampling
    (exact pixel-centre render vs the converged reference), map resolution (``size``² sphere map
    vs exact lookups), build samples (4² vs 8² samples per texel) and filtering (bilinear vs
    EWA lookups in the same sphere map)."""
    P = sweep.Point
    name = ctx.name

    def img(p: sweep.Point) -> np.ndarray:
        return sweep.point_image(ctx, p).image

    base = img(P(name, "spheremap", size=size, samples=4))
    pairs = [
        ("pixel sampling (exact vs converged)", ctx.exact, ctx.reference),
        (f"map resolution ({size}² vs exact)", base, ctx.exact),
        ("build samples (4² vs 8²)", base, img(P(name, "spheremap", size=size, samples=8))),
        ("filtering (bilinear vs EWA)", base, img(P(name, "envmap", "sphere_gl", size, "ewa", 4))),
    ]
    return [
        {"scene": name, "source": s, "error": metrics.relmse(a, b, ctx.mask)} for s, a, b in pairs
    ]
