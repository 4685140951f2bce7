"""float32 ``sphere_uv`` near the singular back direction: within 4x of the rounding error
of the exact answer in every band (the issue's bound), and always finite; the shortcut
m = 2 sqrt(2) sqrt(Rz + 1) is not."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import stability


@pytest.mark.parametrize("eps", stability.BANDS)
def test_float32_error_is_within_four_times_the_rounding_error(eps):
    r = stability.band(eps, n=4000)
    assert r["f32_finite"]
    # 4x: the acceptance bound of the stability issue (measured worst: 2.5x, at 1e-3 rad).
    assert r["f32"] <= 4 * r["rounding"], r


def test_shortcut_breaks_down_where_the_core_does_not():
    rows = [stability.band(e, n=4000) for e in (1e-3, 1e-4, 1e-5)]
    # At 1e-4 rad and closer Rz + 1 rounds to 0 in float32 for every direction: 0/0.
    assert rows[1]["shortcut_nonfinite"] == 4000 and rows[2]["shortcut_nonfinite"] == 4000
    assert all(r["f32_finite"] for r in rows)


def test_the_markdown_section_is_well_formed():
    md = stability.render([stability.band(1e-2, n=100)], "cmd")
    assert md.startswith("## Numerical stability") and "| 0.01 |" in md


def test_disagreement_report_at_the_back_direction():
    rows = {r["name"]: r for r in stability.disagreements(n=200)}
    # Ours: the documented rim point, exactly right (every rim point shows -Z).
    assert rows["spheremap.sphere_uv"]["at -Z"] == [0.5, 0.0]
    assert rows["spheremap.sphere_uv"]["error at -Z"] == 0.0
    # Mesa's rule returns the centre there: the opposite direction, pi off (to f64 rounding).
    assert abs(rows["Mesa rule (centre at m = 0)"]["error at -Z"] - np.pi) < 1e-12
    # The literal formula is 0/0 exactly at -Z, and the shortcut is 0/0 near it too.
    assert np.isnan(rows["literal three-term m"]["at -Z"]).all()
    assert rows["shortcut 2*sqrt(2)*sqrt(Rz+1)"]["1e-05 nonfinite"] == 200
