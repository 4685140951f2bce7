"""The core's emulation against real OpenGL (Mesa's llvmpipe): conformance figures (issue 14).

    .venv/bin/python benchmarks/gl_conformance.py [--out BENCHMARKS.md] [--scene NAME ...]

For every library scene (the mirror alone, one ray per pixel centre, the analytic sphere
tessellated 256 x 512 for both renderers), ``spheremap-vertex`` against GL's fixed-function
``GL_SPHERE_MAP`` texgen and ``spheremap-pixel`` against the GLSL shader, with GL_LINEAR and,
for comparison, GL_LINEAR_MIPMAP_LINEAR (``glGenerateMipmap``) and anisotropic filtering: the
pixels both cover, mask mismatches, the median, 99th percentile and largest relative
difference, the fraction above 1e-3, and (vertex method) the pixels of triangles with a vertex
within 1e-3 rad of the back direction. Then the issue's own case, an 80-face icosphere with a
vertex reflecting to -Z (``spheremap.study.conformance.grazing_icosphere``), with GL's and the
core's (s, t) at that vertex. The bounds (``spheremap.study.conformance.BOUNDS``) are checked
for GL_LINEAR and their verdict printed beside each row.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from _common import (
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

import spheremap as sm
from spheremap.gl import fixed_function_texgen, gl_info
from spheremap.gl.geometry import mesh_scene
from spheremap.scene.gl_camera import view_matrix
from spheremap.scene.library import mirror_scene_names
from spheremap.study.conformance import (
    BOUNDS,
    OUTLIER_REL,
    RIM_ANGLE,
    Conformance,
    conformance_table,
    grazing_icosphere,
    measure,
    mirror_only,
    vertex_angles,
)

FILTERS = ("linear", "mipmap", "anisotropic")


def _row(c: Conformance, expected: str = "") -> list[str]:
    verdict = ""
    if c.texture_filter == "linear":
        broken = [f.split(": ", 1)[1] for f in c.failures()]
        verdict = "holds" if not broken else (expected or "FAILS") + ": " + "; ".join(broken)
    rim = f"{c.rim_pixels} (max {c.rim_max_rel:.3g})" if c.method == "spheremap-vertex" else "-"
    return [
        c.scene,
        c.method,
        c.texture_filter,
        str(c.pixels),
        str(c.mask_mismatch),
        f"{c.p50_rel:.2g}",
        f"{c.p99_rel:.2g}",
        f"{c.max_rel:.3g}",
        f"{100 * c.outlier_fraction:.2f}%",
        rim,
        verdict,
    ]


def grazing_vertex() -> dict[str, object]:
    """The issue's vertex: its angle from -Z (float64 texgen), and GL's and the core's (s, t)."""
    s = mesh_scene(mirror_only(grazing_icosphere()))
    mesh, angles = vertex_angles(s)
    k = int(np.argmin(angles))
    v = view_matrix(s.camera)
    p = np.asarray(mesh["positions"], np.float64)[k] @ v[:3, :3].T + v[:3, 3]
    n = np.asarray(mesh["normals"], np.float64)[k] @ v[:3, :3].T
    gl = fixed_function_texgen(p[None].astype(np.float32), n[None].astype(np.float32))[0]
    e = p / np.linalg.norm(p)
    r = sm.reflect(e[None], (n / np.linalg.norm(n))[None])
    core = sm.sphere_uv(r)[0]
    return {"vertex": k, "angle": float(angles[k]), "gl": gl.tolist(), "core": core.tolist()}


def render_markdown(res: dict, rows: list[Conformance], graze: list[Conformance], gv: dict) -> str:
    lines = report_header(
        "## GL conformance: the core's emulation against Mesa's OpenGL",
        res["command"],
        res,
        {"GL": f"{res['gl']['version']}, {res['gl']['renderer']}"},
    )
    lines += [
        "Both renderers draw the same mesh (the analytic sphere tessellated 256 x 512) with the "
        "same sphere map and camera, one ray per pixel centre, the mirror alone. Relative "
        "difference per pixel: `max_c |gl - core| / (max_c |core| + 0.01)` on the pixels both "
        f"cover; outliers: above {OUTLIER_REL:g}. Bounds for GL_LINEAR "
        f"(`spheremap.study.conformance.BOUNDS`): mask mismatch {BOUNDS['mask_mismatch']:g}, "
        f"p99 <= {BOUNDS['p99_rel']:g} (the float32 level: an (s, t) error of ~6 eps is 1e-4 "
        f"texels of a 256² map, times the contrast of neighbouring HDRI texels), outliers <= "
        f"{100 * BOUNDS['outlier_fraction']:g}% (pixels within ~1e-3 rad of the back direction, "
        "where float32 texgen loses digits as 1/theta, and depth ties). Mip-mapped and "
        "anisotropic rows have no bound: they are what GPU filtering does, measured as the "
        "decomposition's step S8. Rim pixels: of triangles with a vertex within "
        f"{RIM_ANGLE:g} rad of -Z.",
        "",
    ]
    header = [
        "scene",
        "method",
        "filter",
        "pixels",
        "mask mismatch",
        "median",
        "p99",
        "max",
        f"> {OUTLIER_REL:g}",
        "rim pixels",
        "GL_LINEAR bound",
    ]
    lines += [md_table(header, [_row(c) for c in rows]), ""]
    lines += [
        "### The issue's case: an 80-face icosphere whose silhouette vertex reflects to -Z",
        "",
        f"`grazing_icosphere()` (256², courtyard, camera from (0, 0, 4)): vertex {gv['vertex']} "
        f"reflects to {gv['angle']:.2g} rad of -Z in float64. GL's float32 texgen puts it at "
        f"(s, t) = ({gv['gl'][0]:.4f}, {gv['gl'][1]:.4f}), the core's float64 texgen at "
        f"({gv['core'][0]:.4f}, {gv['core'][1]:.4f}): "
        + (
            "GL's is not even a number there (0/0)."
            if not np.isfinite(gv["gl"]).all()
            else "opposite sides of the rim, so GL interpolates across the whole map over that "
            "vertex's triangles (the per-vertex sparkle) while the core shows a smooth band."
            if abs(gv["gl"][0] - gv["core"][0]) + abs(gv["gl"][1] - gv["core"][1]) > 0.1
            else "the same rim point."
        ),
        "",
        md_table(
            header, [_row(c, "outside the bound, as expected (rim triangles)") for c in graze]
        ),
        "",
        "The pixel method has no such triangles (it reflects per fragment), and the vertex "
        "method agrees to the float32 level outside them: the per-vertex error the harness "
        "reports is GL's except on the rim triangles, which issue 16's GL-faithful texgen "
        "(`spheremap.texgen(..., gl=True)`) closes.",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, help="write the section into this markdown file")
    ap.add_argument("--scene", action="append", help="a library scene (default all)")
    a = ap.parse_args(argv)
    res = {
        "date": now(),
        "machine": machine(),
        "versions": versions(("PyOpenGL",)),
        "load_start": load_average(),
        "command": command_line(),
        "gl": gl_info(),
    }
    names = a.scene or mirror_scene_names()
    print(f"{len(names)} scenes x 2 methods x {len(FILTERS)} filters ...", file=sys.stderr)
    rows = conformance_table(names, FILTERS)
    s = grazing_icosphere()
    graze = [measure(s, m, "linear") for m in ("spheremap-vertex", "spheremap-pixel")]
    gv = grazing_vertex()
    res["load_end"] = load_average()
    res["build_note"] = build_note(res["versions"]["core build"])
    md = render_markdown(res, rows, graze, gv)
    print(md)
    if a.out:
        write_section(a.out, "gl-conformance", md)
        print(f"wrote the gl-conformance section of {a.out}", file=sys.stderr)
    failing = [f for c in rows if c.texture_filter == "linear" for f in c.failures()]
    return 1 if failing else 0


if __name__ == "__main__":
    sys.exit(main())
