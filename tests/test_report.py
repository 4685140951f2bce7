"""Smoke tests of the report (``python -m spheremap report``) at tiny settings, and of its
command line's input checks.

The report itself is run twice, small (maps 16 and 32, a 64x64 image, one repeat, ~3 s each):
once against the Rust exact render (no Mitsuba needed) and once, through the command line,
against Mitsuba (marked ``mitsuba``).
"""

from __future__ import annotations

import base64
import csv
import importlib.util
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from spheremap import cli
from spheremap.report import ReportConfig, parse_sizes, run_report
from spheremap.report.style import heatmap_range, loglog_slope

HAVE_MITSUBA = importlib.util.find_spec("mitsuba") is not None
TINY = {"width": 64, "height": 64}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _check_outputs(out: Path, sizes: tuple[int, ...]) -> list[dict]:
    """The four files exist and hold what the report promises; returns the JSON rows."""
    page = (out / "index.html").read_text(encoding="utf-8")
    uris = re.findall(r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", page)
    # reference, exact, the map, the error plot, the colour bar, then 3 images per size
    assert len(uris) >= 5 + 3 * len(sizes), f"only {len(uris)} embedded images"
    assert all(base64.b64decode(u)[:8] == PNG_MAGIC for u in uris)
    # self-contained: nothing fetched from elsewhere
    assert "<script" not in page and "<link" not in page
    assert not re.search(r"(src|href)=['\"](?!data:)", page)

    payload = json.loads((out / "results.json").read_text(encoding="utf-8"))
    rows = payload["rows"]
    assert [r["size"] for r in rows] == list(sizes)
    metric_keys = [k for k in rows[0] if k.startswith(("object_", "frame_", "vs_exact_"))]
    assert "object_rmse" in metric_keys and "vs_exact_object_rmse" in metric_keys
    for r in rows:
        for k in [*metric_keys, "map_build_s", "render_s"]:
            assert isinstance(r[k], int | float) and math.isfinite(r[k]), (r["size"], k, r[k])
        assert r["test_nan"] == 0 and r["test_inf"] == 0
    assert payload["meta"]["total_wall_s"] > 0
    assert payload["meta"]["versions"]["spheremap"]

    with (out / "results.csv").open(newline="", encoding="utf-8") as f:
        table = list(csv.DictReader(f))
    assert [int(t["size"]) for t in table] == list(sizes)
    assert math.isclose(float(table[0]["object_rmse"]), rows[0]["object_rmse"], rel_tol=1e-12)

    assert (out / "overview.png").read_bytes()[:8] == PNG_MAGIC
    assert not list(out.glob(".*")), "temporary files left behind"
    return rows


def _assert_error_falls(rows: list[dict]) -> None:
    # Everything is deterministic (stratified non-jittered samples, pixel-centre rays), so
    # there is no noise to allow for. Measured 16 -> 32 on this 64x64 scene: object RMSE
    # 1.58 -> 1.20 (x0.76), the same against the exact render. Demanding a drop of >= 10%
    # leaves room for a legitimate change of the map filter without accepting "no change".
    a, b = rows
    assert b["object_rmse"] < 0.9 * a["object_rmse"], (a["object_rmse"], b["object_rmse"])
    assert b["vs_exact_object_rmse"] < 0.9 * a["vs_exact_object_rmse"]


def test_report_against_exact_render(tmp_path: Path) -> None:
    lines: list[str] = []
    result = run_report(
        ReportConfig(out=tmp_path, sizes=(16, 32), repeats=1, **TINY, reference="exact"),
        log=lines.append,
    )
    rows = _check_outputs(tmp_path, (16, 32))
    _assert_error_falls(rows)
    # with the exact render as the reference, both comparisons are the same one
    assert rows[0]["object_rmse"] == rows[0]["vs_exact_object_rmse"]
    assert result.trend["vs_reference"]["monotone_decreasing"]
    assert "No Mitsuba ground truth" in (tmp_path / "index.html").read_text(encoding="utf-8")
    assert any("size    32" in line for line in lines)  # progress lines


@pytest.mark.mitsuba
@pytest.mark.skipif(not HAVE_MITSUBA, reason="needs mitsuba")
def test_report_against_mitsuba(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = [
        "report",
        "--out",
        str(tmp_path),
        "--sizes",
        "32,16",
        "--width",
        "64",
        "--sweep",
        "none",
        "--glossy",
        "none",
    ]
    status = cli.main([*argv, "--height", "64", "--repeats", "1"])
    assert status == 0
    rows = _check_outputs(tmp_path, (16, 32))
    _assert_error_falls(rows)
    payload = json.loads((tmp_path / "results.json").read_text(encoding="utf-8"))
    assert payload["reference"]["renderer"] == "mitsuba"
    assert payload["reference"]["variant"]
    check = payload["exact"]["check"]
    assert check["agrees"], check  # the exact core render matches Mitsuba to float32 level
    assert check["silhouette_px_excluded"] > 0
    assert "total wall time" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["report", "--env", "no-such-env"], "unknown environment 'no-such-env'"),
        (["report", "--env", "missing/file.exr"], "not found"),
        (["report", "--sizes", "64,abc"], "'abc' is not an integer"),
        (["report", "--sizes", "0,64"], "out of range"),
        (["report", "--sizes", "64,,128"], "comma-separated"),
        (["report", "--repeats", "0"], "out of range"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_cli_bad_input(argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert needle in captured.err
    assert len(captured.err.strip().splitlines()) == 1, captured.err


def test_parse_sizes() -> None:
    assert parse_sizes("256, 64,128,64") == (64, 128, 256)
    for bad in ("", "64;128", "-1", "1.5", "99999"):
        with pytest.raises(ValueError):
            parse_sizes(bad)


def test_helpers() -> None:
    assert loglog_slope([1, 2, 4], [8, 4, 2]) == pytest.approx(-1.0)
    assert loglog_slope([64], [1.0]) is None
    lo, hi = heatmap_range([np.array([0.1, 0.3]), np.array([3.0, 4.2])])
    assert hi == 5.0 and lo == pytest.approx(5e-4)
