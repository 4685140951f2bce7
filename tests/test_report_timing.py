"""The report's header says how long each part of the run took (the same figures as
``meta["parts_s"]`` in results.json and the terminal's last line)."""

from __future__ import annotations

import html
import json
import re

from spheremap.report import ReportConfig, run_report
from spheremap.report.page import timing_line


def test_the_header_names_every_part_with_its_time(tmp_path):
    lines: list[str] = []
    run_report(
        ReportConfig(
            out=tmp_path, sizes=(16, 32), repeats=1, width=32, height=24, reference="exact"
        ),
        log=lines.append,
    )
    page = (tmp_path / "index.html").read_text(encoding="utf-8")
    meta = json.loads((tmp_path / "results.json").read_text(encoding="utf-8"))["meta"]
    parts = meta["parts_s"]
    assert set(parts) >= {"reference", "sizes", "pictures"}
    head = page[: page.index("<h2>")]  # the header: before the first section
    for name, seconds in parts.items():
        assert f"{html.escape(name)} {seconds:.1f} s" in head, name
    total = float(re.search(r"This run took ([0-9.]+) s", head).group(1))
    assert abs(total - meta["total_wall_s"]) < 0.06  # one decimal printed
    assert any(line.startswith("total wall time") for line in lines)


def test_no_parts_no_line():
    assert timing_line({}) == ""
    assert "x 1.0 s" in timing_line({"parts_s": {"x": 1.0}, "total_wall_s": 2.0})
