"""The report's glossy part (:mod:`spheremap.study.glossy`): the error by source of every
rough and diffuse library scene (noise-aware), each approximation's error against roughness,
the convergence of direction-space maps against the texel-space blur (its error near the rim,
measured), and speed against error with the speed-up at equal error, map build included.

Figures are built by ``figure_*`` functions that return the matplotlib ``Figure`` (object API,
:mod:`spheremap.report.style`), written beside the page and embedded in it; the tidy tables
are ``glossy_decomposition.csv``, ``glossy_roughness.csv``, ``glossy_convergence.csv`` and
``glossy_speed.csv`` (with ``.json`` twins).
"""

from __future__ import annotations

import html
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spheremap.report.style import data_uri, figure, save_figure
from spheremap.scene.library import glossy_scene_names
from spheremap.study import glossy

Row = dict[str, Any]
Log = Callable[[str], None]

#: Rays per pixel of the chains' exact renders in the report (``spheremap decompose`` uses as
#: many as Mitsuba's reference traced, 1024): a quarter of the time, twice the noise, which
#: the chain's noise-aware rows account for.
REPORT_SPP = 256
#: The scenes of the quick part (tests): one glossy sphere, without the matcap branch.
QUICK_SCENES = ("glossy_ggx02_sun",)


@dataclass
class GlossyReport:
    html: str
    summary: str
    files: list[Path]
    rows: dict[str, list[Row]]
    parts_s: dict[str, float] = field(default_factory=dict)


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.3g}"
    return html.escape(str(x))


def figure_error_by_source(rows: Sequence[Row]) -> Any:
    """Per scene, each step's own share (``excess_rmse``) as a horizontal bar; steps at the
    renders' noise are drawn hollow and labelled so, not as a number."""
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    steps = [r for r in rows if not r["source"].startswith("total")]
    fig = figure(figsize=(7.5, 1.0 + 2.2 * len(scenes)))
    axes = fig.subplots(len(scenes), 1, squeeze=False)[:, 0]
    for ax, sc in zip(axes, scenes, strict=True):
        mine = [r for r in steps if r["scene"] == sc]
        y = range(len(mine))
        vals = [r["excess_rmse"] if r["resolved"] else r["noise_rmse"] for r in mine]
        bars = ax.barh(
            list(y), vals, color=["C0" if r["resolved"] else "none" for r in mine], edgecolor="C0"
        )
        for b, r in zip(bars, mine, strict=True):
            if not r["resolved"]:
                ax.text(
                    b.get_width(),
                    b.get_y() + b.get_height() / 2,
                    " at noise",
                    va="center",
                    fontsize=7,
                )
        ax.set_yticks(list(y), [f"{r['step']} {r['source'][:38]}" for r in mine], fontsize=7)
        ax.invert_yaxis()
        ax.set_xscale("log")
        ax.set_title(f"{sc} ({mine[0]['material']})", fontsize=9)
        ax.set_xlabel("the step's own RMSE (object interior)", fontsize=8)
    fig.tight_layout()
    return fig


def figure_error_vs_roughness(rows: Sequence[Row]) -> Any:
    """Each approximation's RMSE against Mitsuba's reference (noise taken out) against the
    scene's alpha: the rough spheres joined by a line per approximation (one shape, so the
    line is the roughness's effect), each mesh (torus, bowl) as unjoined markers of the same
    colour (its shape adds its own error); diffuse scenes are listed in the table."""
    fig = figure(figsize=(6.5, 4.2))
    ax = fig.add_subplot()
    meshes = sorted({r.get("shape", "sphere") for r in rows} - {"sphere"})
    markers = dict(zip(meshes, "s^vDP*X", strict=False))
    for what in dict.fromkeys(r["approximation"] for r in rows):
        mine = [
            r
            for r in rows
            if r["approximation"] == what and r["alpha"] is not None and r["resolved"]
        ]
        pts = sorted(
            (r["alpha"], r["excess_rmse"]) for r in mine if r.get("shape", "sphere") == "sphere"
        )
        (line,) = ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=what)
        for r in mine:
            if r.get("shape", "sphere") != "sphere":
                ax.plot(
                    [r["alpha"]],
                    [r["excess_rmse"]],
                    markers.get(r["shape"], "s"),
                    color=line.get_color(),
                    fillstyle="none",
                    linestyle="none",
                )
    for shape in meshes:
        ax.plot([], [], markers.get(shape, "s"), color="0.4", fillstyle="none", label=shape)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("roughness alpha (Mitsuba's convention)")
    ax.set_ylabel("RMSE against Mitsuba (its noise removed)")
    ax.set_title(
        "spheres: lines; meshes: hollow markers; at the reference's noise: not drawn", fontsize=9
    )
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def figure_convergence(rows: Sequence[Row]) -> Any:
    """RMSE against the map-free prefilter against the map's size, direction space and texel
    blur, over the whole object and near the rim."""
    fig = figure(figsize=(6.5, 4.2))
    ax = fig.add_subplot()
    for form, style in (("direction", "o-"), ("texel", "s--")):
        mine = sorted((r for r in rows if r["form"] == form), key=lambda r: r["size"])
        sizes = [r["size"] for r in mine]
        ax.plot(sizes, [r["vs_prefilter"] for r in mine], style, label=f"{form}: object")
        ax.plot(
            sizes,
            [r["vs_prefilter_rim"] for r in mine],
            style,
            alpha=0.5,
            label=f"{form}: near the rim (r > {glossy.RIM})",
        )
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("sphere-map size (texels per side)")
    ax.set_ylabel("RMSE against the map-free prefilter")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def figure_speed(rows: Sequence[Row]) -> Any:
    """Time against error: Mitsuba at rising spp and the prefiltered map at rising size
    (build + render), one panel per scene."""
    from matplotlib.ticker import NullFormatter

    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    fig = figure(figsize=(4.0 * len(scenes), 3.8))
    axes = fig.subplots(1, len(scenes), squeeze=False)[0]
    for ax, sc in zip(axes, scenes, strict=True):
        for method, form, style, label in (
            ("mitsuba", None, "o-", "mitsuba"),
            ("prefiltered map", "direction", "s-", "prefiltered map (split sum)"),
            ("prefiltered map", "ball", "^-", "ball map (true lobe per texel)"),
        ):
            mine = [
                r
                for r in rows
                if r["scene"] == sc and r["method"] == method and r.get("form") == form
            ]
            if not mine:
                continue
            ax.plot(
                [r["excess_rmse"] for r in mine], [r["time_s"] for r in mine], style, label=label
            )
            for r in mine:
                ax.annotate(str(r["spp"] or r["size"]), (r["excess_rmse"], r["time_s"]), fontsize=6)
        ax.set_xscale("log")
        ax.set_yscale("log")
        # Labels on the decades only: over less than a decade the minor labels overlap.
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("RMSE against Mitsuba's reference")
        ax.set_ylabel("seconds")
        ax.set_title(sc, fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _table(rows: Sequence[Row], cols: Sequence[str]) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join(
        "<tr>" + "".join(f"<td>{_fmt(r.get(c))}</td>" for c in cols) + "</tr>" for r in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"


def run(
    out: Path,
    *,
    quick: bool = False,
    references: Path | None = None,
    log: Log = print,
) -> GlossyReport:
    """Runs the glossy study (quick: :data:`QUICK_SCENES`, no matcap branch, fewer sizes)
    and returns the report's HTML fragment, a terminal summary and the files written."""
    from spheremap.mitsuba.cache import ensure_reference

    parts: dict[str, float] = {}
    files: list[Path] = []
    names = list(QUICK_SCENES) if quick else glossy_scene_names()
    t0 = time.perf_counter()
    chain_rows, chains = glossy.glossy_table(
        names,
        root=references,
        render_missing=True,
        out=log,
        spp=REPORT_SPP,
        matcap=not quick,
    )
    parts["glossy chains"] = time.perf_counter() - t0
    rough = glossy.roughness_rows(chains)
    t0 = time.perf_counter()
    sizes = (32, 64, 128) if quick else (32, 64, 128, 256, 512)
    # Speed against error from 16²: a wide lobe's map needs few texels (benchmarks/glossy.py).
    speed_sizes = (16, *sizes)
    conv: list[Row] = []
    speed: list[Row] = []
    spheres = [c for c in chains if c.scene.objects[c.scene.mirror_index()].kind == "sphere"]
    for c in spheres[:1] if quick else spheres:
        ref = ensure_reference(c.name, references, log)
        conv += glossy.convergence_rows(c.scene, sizes, reference=ref.image, name=c.name)
        var = ref.variance / (ref.manifest["spp"] * ref.manifest["passes"])
        speed += glossy.speed_rows(
            c.scene,
            ref.image,
            var,
            name=c.name,
            spps=(1, 4, 16) if quick else (1, 4, 16, 64, 256),
            sizes=speed_sizes,
            repeats=1 if quick else 3,
        )
        if c.scene.material.is_rough:
            # The ball form (src/envmap/prefilter/ball.rs) beside the split sum.
            speed += glossy.speed_rows(
                c.scene,
                ref.image,
                var,
                name=c.name,
                spps=(),
                sizes=speed_sizes[:5],
                repeats=1 if quick else 3,
                forms=("ball",),
            )
    equal: list[Row] = []  # per scene: Mitsuba's model is fitted to that scene's own rows
    for sc in dict.fromkeys(r["scene"] for r in speed):
        equal += glossy.speedup_at_equal_error([r for r in speed if r["scene"] == sc])
    parts["glossy convergence and speed"] = time.perf_counter() - t0
    tables = {
        "glossy_decomposition": chain_rows,
        "glossy_roughness": rough,
        "glossy_convergence": conv,
        "glossy_speed": speed + equal,
    }
    for stem, rows in tables.items():
        if rows:
            files += list(glossy.write_rows(rows, out, stem))
    figs = {
        "error-by-source-glossy": figure_error_by_source(chain_rows),
        "error-vs-roughness": figure_error_vs_roughness(rough),
    }
    if conv:
        figs["glossy-convergence"] = figure_convergence(conv)
    if speed:
        figs["glossy-speed"] = figure_speed(speed)
    uris = {}
    for name, fig in figs.items():
        p = save_figure(fig, out / "figures" / f"{name}.png")
        files.append(p)
        uris[name] = data_uri(p.read_bytes())
    img = lambda k: (  # noqa: E731
        f"<figure><img src='{uris[k]}' alt='{k}' style='max-width:100%'></figure>"
        if k in uris
        else ""
    )
    sections = [
        "<h2>Glossy and diffuse objects: prefiltered maps and matcaps</h2>",
        "<p>Rough conductors (Mitsuba's <code>roughconductor</code>, Fresnel 1) and diffuse "
        "objects of the scene library, from Mitsuba's full scene to each approximation, one "
        "source per step (<code>spheremap.study.glossy</code>). A step smaller than the two "
        "renders' own noise is reported as <em>at noise</em>, not as a number.</p>",
        img("error-by-source-glossy"),
        _table(
            chain_rows, ("scene", "step", "source", "rmse", "noise_rmse", "excess_rmse", "resolved")
        ),
        "<h3>Error against roughness</h3>",
        img("error-vs-roughness"),
        _table(rough, ("scene", "material", "approximation", "rmse", "excess_rmse", "resolved")),
        "<h3>Map size: direction space converges, the texel-space blur does not</h3>",
        img("glossy-convergence"),
        _table(
            conv,
            (
                "scene",
                "form",
                "size",
                "build_s",
                "vs_prefilter",
                "vs_prefilter_rim",
                "rel_rim",
                "rel_inner",
                "vs_reference",
            ),
        ),
        "<h3>Speed against error (map build included)</h3>",
        "<p><em>direction</em>: the split sum's map (the lobe under N = V = R, times the "
        "albedo at render time). <em>ball</em> (rough conductors): the sphere map as the "
        "picture of a rough ball, each texel the true lobe of its own normal and the map's "
        'viewer (<code>prefilter = "ball"</code>): no N = V = R assumption, a higher build '
        "cost.</p>",
        img("glossy-speed"),
        _table(
            equal,
            (
                "scene",
                "form",
                "size",
                "time_s",
                "excess_rmse",
                "mitsuba_spp_equal",
                "mitsuba_time_equal_s",
                "speedup",
                "extrapolated",
            ),
        ),
    ]
    lines = ["glossy study (RMSE against Mitsuba, noise removed):"]
    for r in rough:
        share = f"{r['excess_rmse']:.3g}" if r["resolved"] else "at noise"
        lines.append(f"  {r['scene']:18} {r['approximation']:22} {share}")
    for r in equal:
        lines.append(
            f"  {r['scene']:18} {r['form']:9} map {r['size']:4}: {r['speedup']:.1f}x faster "
            "than Mitsuba "
            f"at equal error ({r['mitsuba_spp_equal']:.0f} spp"
            + (", extrapolated" if r["extrapolated"] else "")
            + ")"
        )
    return GlossyReport("\n".join(sections), "\n".join(lines), files, tables, parts)
