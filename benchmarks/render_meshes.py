"""Rendering cost against triangle count (issue 4): the BVH keeps it sub-linear.

    .venv/bin/python benchmarks/render_meshes.py [--size 256] [--repeats 5] [--out BENCHMARKS.md]

``spheremap.render(method="spheremap-pixel", mesh=...)`` of a mirror UV sphere with
``segments = 2 (rings - 1)``, i.e. 4 (rings - 1)² = 1024 .. 1,048,576 triangles, size² pixels,
one ray per pixel centre, a 512² sphere map of the courtyard made for the view. Each level is
called ``repeats`` times after one warm-up call, the levels interleaved in each round. Reported
per level (medians): the core's render time (``time_s``: every ray, the shading, the outputs),
the BVH build (``bvh_build_s``, not part of ``time_s``), and the whole call from Python (the
mesh gate's conversion and checks, the build, the render, the numpy outputs). Mesh generation
is not timed. The analytic sphere is a reference row.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

from _common import (
    build_note,
    command_line,
    fmt_load,
    load_average,
    machine,
    md_table,
    now,
    report_header,
    time_interleaved,
    versions,
    write_section,
)

import spheremap
from spheremap import panoramas

CAM = {"origin": (0.0, 0.3, 3.2), "target": (0.0, 0.0, 0.0), "up": (0.0, 1.0, 0.0), "fov": 45.0}
#: rings - 1 of each level (segments = 2 (rings - 1)): 4 (rings - 1)² triangles.
STEPS = (16, 32, 64, 128, 256, 512)
SPHERE = "analytic sphere"


def run(size: int, repeats: int, steps: tuple[int, ...] = STEPS) -> dict[str, object]:
    env = panoramas.embedded("courtyard").image
    res: dict[str, object] = {
        "date": now(),
        "machine": machine(),
        "versions": versions(),
        "load_start": load_average(),
        "size": size,
        "repeats": repeats,
    }
    view = spheremap.camera_frame(CAM["origin"], CAM["target"], CAM["up"])
    smap = spheremap.latlong_to_spheremap(env, 512, 2, view=view)
    kw = {**CAM, "width": size, "height": size, "method": "spheremap-pixel", "smap": smap}
    meshes = {}
    for k in steps:
        print(f"generating the UV sphere {k + 1}x{2 * k} ...", file=sys.stderr)
        m = spheremap.generate_mesh("uv_sphere", rings=k + 1, segments=2 * k)
        meshes[f"{len(m['faces'])}"] = m
    core: dict[str, list[float]] = {n: [] for n in [SPHERE, *meshes]}
    build: dict[str, list[float]] = {n: [] for n in meshes}

    def call(name: str):
        def f() -> None:
            if name == SPHERE:
                out = spheremap.render(env, **kw)
            else:
                out = spheremap.render(env, mesh=meshes[name], **kw)
                build[name].append(out["bvh_build_s"])
            core[name].append(out["time_s"])

        return f

    print(f"timing {len(core)} contenders x {repeats} repeats ...", file=sys.stderr)
    t = time_interleaved({n: call(n) for n in core}, repeats)
    res["rows"] = [
        {
            "name": n,
            "triangles": None if n == SPHERE else int(n),
            # [1:]: the warm-up call is not a repeat
            "core_s": statistics.median(core[n][1:]),
            "build_s": statistics.median(build[n][1:]) if n in build else None,
            "call_s": t[n].median,
            "spread": t[n].spread,
        }
        for n in core
    ]
    res["load_end"] = load_average()
    res["build_note"] = build_note(res["versions"]["core build"])  # type: ignore[index]
    return res


def render_markdown(res: dict[str, object], command: str) -> str:
    rows = res["rows"]  # type: ignore[assignment]
    L = report_header(
        f"## Rendering cost vs triangle count ({res['size']}² spheremap-pixel, UV sphere)",
        command,
        res,
        {
            "method": (
                f"median of {res['repeats']} repeats after 1 warm-up call, levels interleaved "
                "in each round; spread = fastest-slowest whole call"
            ),
            "scene": (
                f"camera {CAM}, mirror UV sphere (rings - 1 = segments / 2), courtyard, "
                "512² sphere map for the view, 1 ray per pixel"
            ),
            "columns": (
                "render = the core's time_s (rays, shading, outputs); BVH build = bvh_build_s "
                "(binned SAH, single-threaded, not in time_s); whole call = from Python, "
                "gate + build + render + numpy outputs"
            ),
        },
    )
    table = [
        [
            r["name"] if r["triangles"] is None else f"{r['triangles']:,}",
            f"{r['core_s'] * 1e3:.1f}",
            "-" if r["build_s"] is None else f"{r['build_s'] * 1e3:.1f}",
            f"{r['call_s'] * 1e3:.1f}",
            r["spread"],
        ]
        for r in rows
    ]
    L += [
        md_table(
            ["triangles", "render ms", "BVH build ms", "whole call ms", "call spread s"], table
        ),
        "",
    ]
    mesh_rows = [r for r in rows if r["triangles"] is not None]
    lo, hi = mesh_rows[0], mesh_rows[-1]
    tri_ratio = hi["triangles"] / lo["triangles"]
    L += [
        f"- render time({hi['triangles']:,}) / time({lo['triangles']:,}) = "
        f"**{hi['core_s'] / lo['core_s']:.2f}** for {tri_ratio:,.0f}x the triangles "
        f"({'sub-linear' if hi['core_s'] / lo['core_s'] < tri_ratio else 'NOT sub-linear'})",
        f"- BVH build time ratio over the same range: {hi['build_s'] / lo['build_s']:.0f}x "
        f"for {tri_ratio:,.0f}x the triangles (built once per mesh, not per frame)",
        "- load average start -> end: "
        f"{fmt_load(res['load_start'])} -> {fmt_load(res['load_end'])}",  # type: ignore[arg-type]
    ]
    return "\n".join(L) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=256, help="frame width = height (default 256)")
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats (>= 5)")
    ap.add_argument("--out", type=Path, help="write the section into this markdown file")
    a = ap.parse_args(argv)
    if a.repeats < 5:
        ap.error("--repeats must be >= 5 (a median of fewer is not reported)")
    if a.size < 16:
        ap.error("--size must be >= 16")
    md = render_markdown(run(a.size, a.repeats), command_line())
    print(md)
    if a.out:
        write_section(a.out, "render-meshes", md)
        print(f"wrote the render-meshes section of {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
