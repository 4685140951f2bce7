"""Smoke tests of ``benchmarks/render_meshes.py`` and ``benchmarks/vertex_error.py`` on tiny
workloads: the sections are well formed and hold what is deterministic (no timing asserted)."""

from __future__ import annotations

import sys
from pathlib import Path

from test_benchmarks_smoke import assert_well_formed

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"
sys.path.insert(0, str(BENCH))

import render_meshes  # noqa: E402
import vertex_error  # noqa: E402

from spheremap.study.vertex import smooth_environment, vertex_error_study  # noqa: E402


def test_render_meshes_section_is_well_formed():
    res = render_meshes.run(24, 5, steps=(2, 4))
    md = render_meshes.render_markdown(res, "cmd")
    (table,) = assert_well_formed(md, "Rendering cost vs triangle count")
    assert [r[0] for r in table[2:]] == ["analytic sphere", "16", "64"]
    assert "time(64) / time(16)" in md


def test_vertex_error_section_and_picture(tmp_path):
    from spheremap.report.figures import plot_vertex_error

    rows = vertex_error_study(smooth_environment(), [(4, 8), (8, 16)], width=32, height=24)
    png = plot_vertex_error(rows, tmp_path / "v.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    res = {
        "date": "d",
        "machine": {"platform": "p", "cpu": "c", "logical cores": "2"},
        "versions": {"v": "1"},
        "load_start": (0.0, 0.0, 0.0),
        "load_end": (0.0, 0.0, 0.0),
    }
    md = vertex_error.render_markdown(res, {"smooth": rows}, [png], "cmd")
    (table,) = assert_well_formed(md, "Per-vertex texgen vs per-pixel")
    assert [r[1] for r in table[2:]] == ["4x8", "8x16"]
