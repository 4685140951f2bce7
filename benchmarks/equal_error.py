"""Time to equal error against Mitsuba on the default mirror scene, the map build included.

    .venv/bin/python benchmarks/equal_error.py [--quick] [--out BENCHMARKS.md]

The sweep's machinery (:mod:`spheremap.study.sweep`) on its default scene (the mirror sphere
in the courtyard, 512², the reference Mitsuba at 256 jittered spp): every sphere-map build
(sizes 256/512/1024; 1x1, 2x2, 4x4 box or the footprint build), rendered with one ray per
pixel centre and, for the 1x1 and 2x2 builds, with k x k stratified rays per pixel (method
``spheremap-supersampled``, 4/9/16 rays), and Mitsuba's spp curve, each
point the median of repeats; for each build, Mitsuba's time at the build's object relMSE
(log-log interpolation between the curve's points, :func:`spheremap.study.headline.
speedup_at_error`) over the build's frame time (map build + render). The best build is then
timed again in alternating rounds against the two Mitsuba points that bracket its error
(:func:`spheremap.study.sweep.paired_times`), which gives the judged ratio. Both sides run on
every core (the core's pool; Dr.Jit's, Mitsuba's LLVM variant).
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import sys
from pathlib import Path

from _common import (
    build_note,
    command_line,
    load_average,
    machine,
    md_table,
    now,
    pin_workers,
    report_header,
    versions,
    write_section,
)

from spheremap.study import sweep
from spheremap.study.headline import speedup_at_error

TARGET = 20.0


def run(quick: bool) -> dict[str, object]:
    res: dict[str, object] = {
        "date": now(),
        "machine": machine(),
        "versions": versions(("mitsuba",)),
        "load_start": load_average(),
    }
    name = sweep.DEFAULT_SCENE
    scene = sweep.SCENES[name]
    reference = 64 if quick else 256
    repeats = 2 if quick else 5
    ctx = sweep.prepare_scene(name, scene, reference)
    P = sweep.Point
    sizes = (256, 512) if quick else (256, 512, 1024)
    builds: tuple[int | str, ...] = (1, 2, 4, "footprint")
    maps = [P(name, "spheremap", size=n, samples=b) for n in sizes for b in builds]  # type: ignore[arg-type]
    # The frame's own sampling: one ray per pixel centre aliases (the reference is the pixel's
    # box integral), so the same maps rendered with k x k rays per pixel.
    rays = (4,) if quick else (4, 9, 16)
    maps += [
        P(name, "spheremap-supersampled", size=n, samples=b, spp=s)
        for n in sizes
        for b in (1, 2)
        for s in rays
    ]
    # Up to 128 spp: the supersampled maps' errors lie below 64 spp's.
    spps = (1, 2, 4, 8, 16) if quick else (1, 2, 4, 8, 16, 32, 64, 128)
    mits = [P(name, "mitsuba", spp=s) for s in spps]
    rows = {p: sweep.run_point(ctx, p, repeats) for p in maps + mits}
    curve = [(rows[p]["time_s"], rows[p]["object_relmse"]) for p in mits]
    table = []
    for p in maps:
        r = rows[p]
        try:
            at = speedup_at_error(r["object_relmse"], r["time_s"], curve)
        except ValueError as why:
            at = {"speedup": float("nan"), "curve_time_s": float("nan"), "extrapolated": str(why)}
        table.append({"point": p, "row": r, "at": at})
    measured = [t for t in table if not t["at"]["extrapolated"]] or table
    best = max(measured, key=lambda t: t["at"]["speedup"])
    e = best["row"]["object_relmse"]
    pairs = sorted(zip(spps, (rows[p]["object_relmse"] for p in mits), strict=True))
    lo_hi = next(
        ((a, b) for a, b in itertools.pairwise(pairs) if min(a[1], b[1]) <= e <= max(a[1], b[1])),
        None,
    )
    paired = None
    if lo_hi is not None:
        pts = [
            best["point"],
            P(name, "mitsuba", spp=lo_hi[0][0]),
            P(name, "mitsuba", spp=lo_hi[1][0]),
        ]
        times = sweep.paired_times(ctx, pts, 5 if quick else 9)
        ratios = [
            speedup_at_error(e, t[0], [(t[1], lo_hi[0][1]), (t[2], lo_hi[1][1])])["speedup"]
            for t in times
        ]
        paired = {
            "spp": [lo_hi[0][0], lo_hi[1][0]],
            "median": statistics.median(ratios),
            "min": min(ratios),
            "max": max(ratios),
            "rounds": len(ratios),
        }
    res.update(
        scene=name,
        reference=ctx.reference_name,
        repeats=repeats,
        table=table,
        mitsuba=[rows[p] for p in mits],
        best=best,
        paired=paired,
        load_end=load_average(),
    )
    res["build_note"] = build_note(res["versions"]["core build"])  # type: ignore[index]
    return res


def render_markdown(res: dict[str, object], command: str) -> str:
    L = report_header(
        "## Time to equal error against Mitsuba (default mirror scene, map build included)",
        command,
        res,
        {
            "scene": f"{res['scene']} (512²; the core with one ray per pixel centre, or k x k "
            f"stratified rays per pixel where the row says so), reference {res['reference']}",
            "method": f"each point the median of {res['repeats']} runs after a warm-up (the "
            "sweep's run_point); the best build re-timed in alternating rounds against the two "
            "Mitsuba points that bracket its error (sweep.paired_times)",
        },
    )
    rows = []
    for r in res["mitsuba"]:  # type: ignore[union-attr]
        rows.append(
            [
                f"Mitsuba {r['spp']} spp",
                f"{r['object_relmse']:.4g}",
                f"{r['time_s'] * 1e3:.1f}",
                "",
                "",
            ]
        )
    for t in res["table"]:  # type: ignore[union-attr]
        r, at = t["row"], t["at"]
        how = (
            "extrapolated"
            if at["extrapolated"] is True
            else ("" if not at["extrapolated"] else "-")
        )
        rows.append(
            [
                _contender(r),
                f"{r['object_relmse']:.4g}",
                f"{r['time_s'] * 1e3:.1f} (build {r['build_s_median'] * 1e3:.1f})",
                f"{at['curve_time_s'] * 1e3:.1f}",
                f"{at['speedup']:.2f}x {how}".strip(),
            ]
        )
    L += [
        md_table(
            ["contender", "object relMSE", "frame ms", "Mitsuba ms at that error", "speed-up"],
            rows,
        ),
        "",
    ]
    b = res["best"]
    p = res["paired"]
    r = b["row"]  # type: ignore[index]
    desc = _contender(r).removeprefix("sphere map ")
    if p:
        ok = p["median"] >= TARGET  # type: ignore[index]
        L.append(
            f"Best: the sphere map {desc}: **{p['median']:.2f}x** faster than Mitsuba at its "  # type: ignore[index]
            f"error ({r['object_relmse']:.4g}), timed in {p['rounds']} alternating rounds "  # type: ignore[index]
            f"against {p['spp'][0]} and {p['spp'][1]} spp (range {p['min']:.2f}-{p['max']:.2f}x), "  # type: ignore[index]
            f"map build included. Target >= {TARGET:.0f}x: {'**yes**' if ok else '**no**'}."
        )
    else:
        L.append(f"Best: the sphere map {desc}; no two Mitsuba points bracket its error.")
    L.append("")
    return "\n".join(L)


def _contender(r: dict[str, object]) -> str:
    """A map row's name: size, build and, if supersampled, the rays per pixel."""
    b = r["samples"]
    build = "footprint" if b == "footprint" else f"{b}x{b} box build"
    rays = f", {r['spp']} rays per pixel" if r["method"] == "spheremap-supersampled" else ""
    return f"sphere map {r['size']}², {build}{rays}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer points, a 64 spp reference")
    ap.add_argument("--out", type=Path, help="write the section into this markdown file")
    a = ap.parse_args(argv)
    pin_workers()
    md = render_markdown(run(a.quick), command_line())
    print(md)
    if a.out:
        write_section(a.out, "equal-error", md)
        print(f"wrote the equal-error section of {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
