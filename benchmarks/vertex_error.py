"""Per-vertex texgen error against per-pixel at increasing tessellation (issue 4).

    .venv/bin/python benchmarks/vertex_error.py [--out BENCHMARKS.md] [--png PATH]

``spheremap-vertex`` minus ``spheremap-pixel`` renders of the UV sphere (128x96, one ray per
pixel centre, a 256² sphere map made for the view; both methods read the same map, so only
where the texture coordinates are computed differs), at 6x12 .. 48x96 rings x segments, in two
environments: the smooth analytic one of the test (``vertex_study.smooth_environment``) and
the courtyard HDR panorama: the mean error over the object, near the silhouette (|V·N| < 0.3)
and in the interior (|V·N| > 0.7), and a PNG of the error maps with colour bars (one row per
environment).
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

from _common import (
    ROOT,
    build_note,
    command_line,
    load_average,
    machine,
    md_table,
    now,
    report_header,
    versions,
    write_section,
)

from spheremap import panoramas
from spheremap.report.figures import plot_vertex_error
from spheremap.study.vertex import (
    CAMERA,
    CORE_COS,
    LEVELS,
    RIM_COS,
    smooth_environment,
    vertex_error_study,
)

DEFAULT_PNG_DIR = ROOT / "benchmarks"


def render_markdown(
    res: dict, studies: dict[str, list[dict]], pngs: list[Path], command: str
) -> str:
    shown = []
    for png in pngs:
        try:
            shown.append(f"`{png.resolve().relative_to(ROOT)}`")
        except ValueError:
            shown.append(f"`{png}`")
    L = report_header(
        "## Per-vertex texgen vs per-pixel (UV sphere)",
        command,
        res,
        {
            "scene": (
                f"camera {CAMERA}, 128x96, 256² sphere map for the view; "
                f"rim = hits with |V·N| < {RIM_COS}, interior = |V·N| > {CORE_COS}"
            ),
            "error": "max over RGB of |spheremap-vertex - spheremap-pixel|, mean over pixels",
            "pictures": ", ".join(shown),
        },
    )
    table = [
        [
            env_name,
            f"{r['rings']}x{r['segments']}",
            str(r["triangles"]),
            f"{r['mean']:.3g}",
            f"{r['rim']:.3g}",
            f"{r['core']:.3g}",
            f"{r['rim'] / r['core']:.1f}",
        ]
        for env_name, rows in studies.items()
        for r in rows
    ]
    L += [
        md_table(
            [
                "environment",
                "rings x segments",
                "triangles",
                "mean",
                "rim",
                "interior",
                "rim / interior",
            ],
            table,
        ),
        "",
    ]
    for env_name, rows in studies.items():
        falls = [a["mean"] / b["mean"] for a, b in itertools.pairwise(rows)]
        L.append(
            f"- {env_name}: mean error falls by "
            + ", ".join(f"{f:.1f}x" for f in falls)
            + " per doubling of rings and segments"
        )
    return "\n".join(L) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, help="write the section into this markdown file")
    ap.add_argument(
        "--png-dir", type=Path, default=DEFAULT_PNG_DIR, help="where vertex_error_*.png go"
    )
    a = ap.parse_args(argv)
    res = {
        "date": now(),
        "machine": machine(),
        "versions": versions(),
        "load_start": load_average(),
    }
    envs = {
        "smooth": smooth_environment(),
        "courtyard": panoramas.embedded("courtyard").image,
    }
    studies, pngs = {}, []
    for name, env in envs.items():
        print(f"{name}: rendering {len(LEVELS)} tessellations ...", file=sys.stderr)
        studies[name] = vertex_error_study(env)
        title = f"spheremap-vertex minus spheremap-pixel, UV sphere, {name} environment"
        pngs.append(plot_vertex_error(studies[name], a.png_dir / f"vertex_error_{name}.png", title))
    res["load_end"] = load_average()
    res["build_note"] = build_note(res["versions"]["core build"])
    md = render_markdown(res, studies, pngs, command_line())
    print(md)
    if a.out:
        write_section(a.out, "vertex-error", md)
        print(f"wrote the vertex-error section of {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
