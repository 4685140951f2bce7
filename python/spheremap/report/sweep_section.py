"""The report's speed-against-error part: runs the default sweep (:mod:`spheremap.study.sweep`)
on the report's scenes, draws :mod:`spheremap.report.figures`, and returns an HTML fragment,
a terminal summary and the answer to the question the Pareto plot is for (the numbers:
:mod:`spheremap.study.headline`), plus the error by source of every library scene
(:mod:`spheremap.study.decomposition`).
"""

from __future__ import annotations

import html
import math
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spheremap import metrics
from spheremap._util.files import slug
from spheremap.report import figures
from spheremap.report.style import data_uri
from spheremap.study import distributed, sweep
from spheremap.study.headline import (
    HEADLINE_SIZE,
    METRICS,
    headline,
    paired_headline,
    source_decomposition,
)

Row = dict[str, Any]


@dataclass
class SweepReport:
    html: str
    summary: str
    answer: dict[str, Any]
    rows: list[Row]
    files: list[Path]
    #: Wall time of each part (the sweep, its pictures, the library decomposition), seconds.
    parts_s: dict[str, float] = field(default_factory=dict)


def _uri(path: Path) -> str:
    return data_uri(path.read_bytes())


def _answer_sentence(a: dict[str, Any]) -> str:
    if not any(metric in a for metric, _ in METRICS):
        why = a.get("error") or "; ".join(f"{k}: {v}" for k, v in a.get("unanswered", {}).items())
        return f"No answer: {why or 'missing rows'}."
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


def sweep_scenes(envs: Sequence[str], width: int, height: int) -> dict[str, Any]:
    """The sweep's ``(name, Scene)`` pairs: the default mirror sphere in each panorama (an
    embedded name or a file), named ``mirror-<panorama>``; two panoramas of the same name
    (files in different folders) get ``-2``, ``-3``... so every name, and every figure named
    after it, is unique."""
    from spheremap.scene.model import Scene

    out: dict[str, Any] = {}
    for e in envs:
        scene = Scene.mirror_sphere(e, width=width, height=height)
        base = name = slug(scene.name)
        k = 2
        while name in out:
            name, k = f"{base}-{k}", k + 1
        out[name] = scene
    return out


def run(
    out: Path,
    envs: Sequence[str],
    default_env: str,
    *,
    width: int = sweep.SWEEP_IMAGE,
    height: int = sweep.SWEEP_IMAGE,
    quick: bool = False,
    resume: bool = False,
    log: Callable[[str], None] = print,
    progress: bool = True,
    library: bool = True,
    references: Path | None = None,
) -> SweepReport:
    t0 = time.perf_counter()
    parts: dict[str, float] = {}
    scenes = sweep_scenes(envs, width, height)
    default = (
        list(scenes)[list(envs).index(default_env)] if default_env in envs else next(iter(scenes))
    )
    base = sweep.default_spec(tuple(scenes), quick=quick)
    spec = sweep.SweepSpec(base.grids, base.reference, base.repeats, scenes)
    # The same path as `spheremap sweep`: one file per point under sweep/points/, merged
    # into sweep/sweep.json and .csv (spheremap.study.distributed), here serially.
    folder = out / "sweep"
    results = folder / distributed.RESULTS
    if not resume:
        shutil.rmtree(folder / distributed.POINTS, ignore_errors=True)
        results.unlink(missing_ok=True)
    rows, ctxs = distributed.run_sweep_dir(spec, folder, progress=progress, log=log)
    parts["sweep"] = time.perf_counter() - t0
    t0 = time.perf_counter()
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
        stem = slug(name)
        files.append(
            figures.plot_image_grid(
                ctx.reference, ctx.mask, approx, figs / f"grid-{stem}.png", title=name
            )
        )
        files.append(
            figures.plot_error_vs_size(rows, figs / f"error-vs-size-{stem}.png", scene=name)
        )
        files.append(
            figures.plot_pareto(
                rows,
                figs / f"pareto-{stem}.png",
                scene=name,
                highlight=lambda r: (
                    r["method"] == "spheremap" and r["size"] == size and r["samples"] == 4
                ),
            )
        )
        decomp += source_decomposition(ctx, size)
    files.append(figures.plot_error_by_source(decomp, figs / "error-by-source.png"))
    ctx = ctxs[default]
    g = ctx.geometry
    r_eye = g.r[g.mask] @ ctx.view
    smap_img = sweep.point_image(ctx, P(default, "spheremap", size=size, samples=4)).image
    err = np.asarray(metrics.error_map(smap_img, ctx.exact)[g.mask], dtype=np.float64)
    files.append(
        figures.plot_diagnostics(
            size,
            figures.angle_from_back(r_eye),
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
    parts["sweep pictures and headline"] = time.perf_counter() - t0
    if library:
        t0 = time.perf_counter()
        lib_html, lib_files, lib_rows = library_decomposition(out, log, references)
        sections.append(lib_html)
        files += lib_files
        summary += "\n" + _library_summary(lib_rows)
        parts["library decomposition"] = time.perf_counter() - t0
    return SweepReport("\n".join(sections), summary, answer, rows, files, parts)


def library_decomposition(
    out: Path, log: Callable[[str], None] = print, references: Path | None = None
) -> tuple[str, list[Path], list[Row]]:
    """The error decomposition (:mod:`spheremap.study.decomposition`) of every library scene
    and variant: its tidy table beside the report, a small-multiples plot and an HTML table.
    Missing references are rendered into the cache first unless it is the checkout's
    committed one (:func:`spheremap.mitsuba.cache.ensure_reference`)."""
    from spheremap.study import decomposition as dec

    rows, _ = dec.decomposition_table(out=log, root=references, render_missing=True)
    files: list[Path] = list(dec.write_table(rows, out))
    files.append(figures.plot_decomposition(rows, out / "figures" / "error-by-source-library.png"))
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
        "<code>sweep/sweep.csv</code> / <code>sweep/sweep.json</code> beside this page (one "
        "file per point in <code>sweep/points/</code>, as <code>spheremap sweep</code> "
        "writes them).</p>"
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
                f"{figures.label(r):<34} {r['object_relmse']:>10.4g} "
                f"{flip if flip is not None else float('nan'):>8.4f} "
                f"{r['time_s'] * 1e3:>9.1f}"
            )
    lines.append(sentence)
    return "\n".join(lines)
