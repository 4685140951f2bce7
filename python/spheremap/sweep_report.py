"""The report's speed-against-error part: runs the default sweep (:mod:`spheremap.sweep`) on
the report's scenes, draws :mod:`spheremap.plots`, and returns an HTML fragment, a terminal
summary and the answer to the question the Pareto plot is for:

*at the error a 512² sphere map reaches on the default scene, how many times faster is it than
Mitsuba reaching the same error?* Mitsuba's (frame time, error) points at increasing spp are
interpolated in log-log (:func:`spheremap.plots.speedup_at_error`: a power law between the two
measured points that bracket the error, the fitted power law outside them), and the time found
there is divided by the sphere map's frame time (map build + render, median of repeats; also
given render-only, for a map built once and reused).
"""

from __future__ import annotations

import base64
import html
import itertools
import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from spheremap import metrics, plots, sweep
from spheremap.report import MirrorSphereScene

Row = dict[str, Any]
#: The map size the headline question is asked at.
HEADLINE_SIZE = 512
#: Rounds of the paired timing behind the headline (~2 s on the default scene). Two full
#: reports 1 min apart gave headlines of 2.18x and 1.46x from the sweep's medians, taken
#: minutes apart; alternating the sides within seconds is what makes the ratio repeatable.
PAIRED_ROUNDS = 9
METRICS = (("object_relmse", "relMSE"), ("object_flip", "FLIP"))


@dataclass
class SweepReport:
    html: str
    summary: str
    answer: dict[str, Any]
    rows: list[Row]
    files: list[Path]


def _uri(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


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
        full = plots.speedup_at_error(e, sm_row["time_s"], curve)
        render = plots.speedup_at_error(e, sm_row["render_s_median"], curve)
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
    interpolated as in :func:`plots.speedup_at_error`. Per metric: the median speed-up and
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
    for m, (a, b) in brackets.items():
        ratios = []
        for t in times:
            at = dict(zip(spps, t[1:], strict=True))
            curve = [(at[a["spp"]], a[m]), (at[b["spp"]], b[m])]
            ratios.append(plots.speedup_at_error(sm_row[m], t[0], curve)["speedup"])
        out[m] = {
            "speedup_median": statistics.median(ratios),
            "speedup_min": min(ratios),
            "speedup_max": max(ratios),
            "spp": [a["spp"], b["spp"]],
        }
    return out


def _answer_sentence(a: dict[str, Any]) -> str:
    if "object_relmse" not in a:
        return f"No answer: {a.get('error', 'missing rows')}."
    parts = []
    for metric, name in METRICS:
        m = a.get(metric)
        if not m:
            continue
        pm = a.get("paired", {}).get(metric)
        paired = (
            f" (timed in {a['paired']['rounds']} alternating rounds against Mitsuba at "
            f"{pm['spp'][0]} and {pm['spp'][1]} spp: {pm['speedup_median']:.3g}x, range "
            f"{pm['speedup_min']:.3g}-{pm['speedup_max']:.3g})"
            if pm
            else ""
        )
        how = (
            "extrapolating Mitsuba's fitted power law"
            if m["extrapolated"]
            else "interpolating between measured Mitsuba points"
        )
        parts.append(
            f"at its object {name} of {m['error']:.3g} the {a['size']}² sphere map "
            f"({m['spheremap_time_s'] * 1e3:.1f} ms a frame with the map build, "
            f"{m['spheremap_render_s'] * 1e3:.1f} ms render only) is {m['speedup']:.3g}x "
            f"faster than Mitsuba reaching that error ({m['curve_time_s'] * 1e3:.1f} ms, {how})"
            f"{paired}; {m['speedup_render_only']:.3g}x counting the render only"
        )
    return f"On {a['scene']}: " + "; ".join(parts) + "."


def decomposition(ctx: sweep.SceneContext, size: int) -> list[Row]:
    """Error by source on one scene, each as the object relMSE between two renders that differ
    in that one factor only (so the sources are comparable, not additive): pixel sampling
    (exact pixel-centre render vs the converged reference), map resolution (``size``² sphere map
    vs exact lookups), build samples (4² vs 8² samples per texel) and filtering (bilinear vs
    EWA lookups in the same sphere map)."""
    P = sweep.Point
    name = ctx.spec.name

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


def run(
    out: Path,
    scene: MirrorSphereScene,
    envs: Sequence[str],
    default_env: str,
    quick: bool = False,
    resume: bool = False,
    log: Callable[[str], None] = print,
    progress: bool = True,
    library: bool = True,
) -> SweepReport:
    scenes = {f"mirror-{e}": sweep.SceneSpec(f"mirror-{e}", e, geometry=scene) for e in envs}
    default = f"mirror-{default_env}"
    base = sweep.default_spec(tuple(scenes), quick=quick)
    spec = sweep.SweepSpec(base.grids, base.reference, base.repeats, scenes)
    results = out / "sweep.json"
    if not resume:
        results.unlink(missing_ok=True)
    rows, ctxs = sweep.run_sweep(spec, results, progress=progress, log=log)
    size = max(
        (r["size"] for r in rows if r["method"] == "spheremap" and r["size"] <= HEADLINE_SIZE),
        default=HEADLINE_SIZE,
    )
    figs = out / "figures"
    files: list[Path] = [results, results.with_suffix(".csv")]
    sections: list[str] = []
    decomp: list[Row] = []
    P = sweep.Point
    for name, ctx in ctxs.items():
        shown = [
            ("exact lookups", P(name, "exact")),
            (f"sphere map {size}²", P(name, "spheremap", size=size, samples=4)),
            ("sphere map 128²", P(name, "spheremap", size=128, samples=4)),
            ("Mitsuba 4 spp", P(name, "mitsuba", spp=4)),
        ]
        approx = [(t, sweep.point_image(ctx, p).image) for t, p in shown]
        files.append(
            plots.plot_image_grid(
                ctx.reference, ctx.mask, approx, figs / f"grid-{name}.png", title=name
            )
        )
        files.append(plots.plot_error_vs_size(rows, figs / f"error-vs-size-{name}.png", scene=name))
        files.append(
            plots.plot_pareto(
                rows,
                figs / f"pareto-{name}.png",
                scene=name,
                highlight=lambda r: (
                    r["method"] == "spheremap" and r["size"] == size and r["samples"] == 4
                ),
            )
        )
        decomp += decomposition(ctx, size)
    files.append(plots.plot_error_by_source(decomp, figs / "error-by-source.png"))
    ctx = ctxs[default]
    g = ctx.geometry
    r_eye = g.r[g.mask] @ ctx.view
    smap_img = sweep.point_image(ctx, P(default, "spheremap", size=size, samples=4)).image
    err = metrics.error_map(smap_img, ctx.exact)[g.mask]
    files.append(
        plots.plot_diagnostics(
            size,
            plots.angle_from_back(r_eye),
            err,
            figs / "diagnostics-sphere_gl.png",
            error_name="|sphere map - exact| (mean over RGB)",
        )
    )
    answer = headline(rows, default, size)
    answer["paired"] = paired_headline(ctxs[default], rows, default, size)
    sentence = _answer_sentence(answer)
    answer["sentence"] = sentence
    sections.append(_html(rows, files, ctxs, sentence, decomp, spec))
    summary = _summary(rows, default, sentence)
    if library:
        lib_html, lib_files, lib_rows = library_decomposition(out, log)
        sections.append(lib_html)
        files += lib_files
        summary += "\n" + _library_summary(lib_rows)
    return SweepReport("\n".join(sections), summary, answer, rows, files)


def library_decomposition(
    out: Path, log: Callable[[str], None] = print
) -> tuple[str, list[Path], list[Row]]:
    """The error decomposition (:mod:`spheremap.decomposition`) of every library scene and
    variant: its tidy table beside the report, a small-multiples plot and an HTML table."""
    from spheremap import decomposition as dec

    rows = dec.decomposition_table(out=log)
    files: list[Path] = list(dec.write_table(rows, out))
    files.append(plots.plot_decomposition(rows, out / "figures" / "error-by-source-library.png"))
    e = html.escape
    parts = [
        "<h2>Error by source, per library scene</h2>",
        "<p>Each scene is rendered as a chain from Mitsuba's full scene to the approximation "
        "under test, one source changed per step (nearby objects, self-reflection, the two "
        "renderers, parametrization/resolution, build route, per-vertex or view-dependent "
        "lookups), so each step's error is that source's share; errors are on the mirror's "
        "pixels, silhouettes excluded. <code>decomposition.csv</code> / <code>.json</code> "
        "beside this page hold every column.</p>",
        f"<figure><img src='{_uri(files[-1])}' alt='error by source' style='max-width:100%'>"
        "</figure>",
        "<table><tr><th class='l'>scene</th><th class='l'>step</th><th class='l'>source</th>"
        "<th>RMSE</th><th>relMSE</th></tr>",
    ]
    for r in rows:
        parts.append(
            f"<tr><td class='l'>{e(r['scene'])}</td><td class='l'>{e(r['step'])}</td>"
            f"<td class='l'>{e(r['source'])}</td><td>{_fmt(r['rmse'])}</td>"
            f"<td>{_fmt(r['relmse'])}</td></tr>"
        )
    parts.append("</table>")
    return "\n".join(parts), files, rows


def _library_summary(rows: Sequence[Row]) -> str:
    """One line per library scene: its total relMSE and the step that contributes most."""
    lines = ["error by source (library scenes; relMSE, largest step):"]
    for sc in dict.fromkeys(r["scene"] for r in rows):
        mine = [r for r in rows if r["scene"] == sc]
        total = next(r for r in mine if r["source"] == "total")
        top = max((r for r in mine if r["source"] != "total"), key=lambda r: r["relmse"])
        lines.append(
            f"  {sc:<26} total {total['relmse']:.3g}; largest: {top['source']} "
            f"({top['relmse']:.3g})"
        )
    return "\n".join(lines)


def _fmt(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def _html(
    rows: list[Row],
    files: list[Path],
    ctxs: dict[str, sweep.SceneContext],
    sentence: str,
    decomp: list[Row],
    spec: sweep.SweepSpec,
) -> str:
    e = html.escape
    ref = next(iter(ctxs.values())).reference_name
    parts = ["<h2>Speed against error: the sweep</h2>"]
    parts.append(f"<p class='verdict'><b>{e(sentence)}</b></p>")
    parts.append(
        f"<p>Reference for this part: <code>{e(ref)}</code> (Mitsuba, jittered rays over each "
        "pixel: the box-filtered pixel integral every method tries to produce; its own noise "
        "adds about 1/ref-spp of a 1-spp render's variance to every error). Each point: one "
        f"untimed warm-up, then {spec.repeats} timed runs; times are medians, the spread is "
        "(max-min)/median. The sphere-map frame time includes building the map for the view. "
        "How the speed-up is found: Mitsuba's (time, error) points are interpolated linearly "
        "in log(time)-log(error) between the two points that bracket the sphere map's error "
        "(outside them, the least-squares power law through all points). The full table is "
        "<code>sweep.csv</code> / <code>sweep.json</code> beside this page.</p>"
    )
    for f in files:
        if f.suffix == ".png":
            parts.append(
                f"<figure><img src='{_uri(f)}' alt='{e(f.stem)}' style='max-width:100%'>"
                f"<figcaption>{e(f.stem)}</figcaption></figure>"
            )
    parts.append(
        "<h3>Error by source (object relMSE between renders differing in one factor)"
        "</h3><table><tr><th class='l'>scene</th><th class='l'>source</th>"
        "<th>relMSE</th></tr>"
    )
    for r in decomp:
        parts.append(
            f"<tr><td class='l'>{e(r['scene'])}</td><td class='l'>{e(r['source'])}"
            f"</td><td>{_fmt(r['error'])}</td></tr>"
        )
    parts.append("</table><h3>All sweep points</h3><table><tr>")
    cols = (
        "scene",
        "method",
        "parametrization",
        "size",
        "filter",
        "samples",
        "spp",
        "object_relmse",
        "object_flip",
        "object_rmse",
        "time_s",
        "time_spread",
    )
    parts.append("".join(f"<th>{c}</th>" for c in cols) + "</tr>")
    for r in rows:
        parts.append("<tr>" + "".join(f"<td>{_fmt(r.get(c))}</td>" for c in cols) + "</tr>")
    parts.append("</table>")
    return "\n".join(parts)


def _summary(rows: list[Row], scene: str, sentence: str) -> str:
    lines = [
        f"speed against error on {scene} (object relMSE / FLIP vs the converged reference)",
        f"{'method':<34} {'relMSE':>10} {'FLIP':>8} {'ms':>9}",
    ]
    for r in rows:
        if (
            r["scene"] == scene
            and r["method"] in ("exact", "spheremap", "mitsuba")
            and (r["method"] != "spheremap" or r["samples"] == 4)
        ):
            flip = r.get("object_flip")
            lines.append(
                f"{plots.label(r):<34} {r['object_relmse']:>10.4g} "
                f"{flip if flip is not None else float('nan'):>8.4f} "
                f"{r['time_s'] * 1e3:>9.1f}"
            )
    lines.append(sentence)
    return "\n".join(lines)
