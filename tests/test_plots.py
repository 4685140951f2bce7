"""spheremap.plots: the Pareto front on a hand-made table, the equal-error speed-up on an
analytic curve, and every plot written as a non-empty PNG."""

from __future__ import annotations

import math

import numpy as np
import pytest

from spheremap.report import figures as plots
from spheremap.study import headline

PNG = b"\x89PNG\r\n\x1a\n"


def test_pareto_front_hand_made():
    rows = [
        {"n": "a", "time_s": 1.0, "e": 5.0},
        {"n": "b", "time_s": 2.0, "e": 3.0},
        {"n": "c", "time_s": 3.0, "e": 4.0},  # dominated by b
        {"n": "d", "time_s": 4.0, "e": 1.0},
        {"n": "e", "time_s": 0.5, "e": None},  # no error: ignored
        {"n": "f", "time_s": 5.0, "e": 1.0},  # tie on error, slower: dominated
    ]
    assert [r["n"] for r in headline.pareto_front(rows, "time_s", "e")] == ["a", "b", "d"]


def test_speedup_on_an_analytic_power_law():
    # Monte Carlo: error = 0.1 / t. At error 0.004 the curve takes t = 25 s; the method 0.5 s.
    curve = [(t, 0.1 / t) for t in (1.0, 4.0, 16.0, 64.0)]
    got = headline.speedup_at_error(0.004, 0.5, curve)
    assert not got["extrapolated"]
    assert got["curve_time_s"] == pytest.approx(25.0, rel=1e-12)  # exact in log-log
    assert got["speedup"] == pytest.approx(50.0, rel=1e-12)
    # Beyond the measured errors: the fitted power law is extended, and says so.
    far = headline.speedup_at_error(1e-4, 1.0, curve)
    assert far["extrapolated"] and far["curve_time_s"] == pytest.approx(1000.0, rel=1e-9)
    with pytest.raises(ValueError):
        headline.speedup_at_error(0.01, 1.0, [(1.0, 0.1)])


def _rows():
    rows = []
    for s in (16, 32, 64):
        rows.append(
            {
                "scene": "s",
                "method": "spheremap",
                "size": s,
                "samples": 4,
                "texels": s * s,
                "time_s": 1e-3 * s,
                "object_relmse": 1.0 / s,
                "object_flip": 0.5 / math.sqrt(s),
                "parametrization": None,
                "filter": None,
                "spp": None,
            }
        )
        rows.append(
            {
                "scene": "s",
                "method": "envmap",
                "parametrization": "cube_gl",
                "size": s,
                "samples": 4,
                "filter": "bilinear",
                "texels": 6 * s * s,
                "time_s": 2e-3 * s,
                "object_relmse": 0.5 / s,
                "object_flip": None,
                "spp": None,
            }
        )
    for spp in (2, 4, 8):
        rows.append(
            {
                "scene": "s",
                "method": "mitsuba",
                "spp": spp,
                "time_s": 0.1 * spp,
                "object_relmse": 0.2 / spp,
                "object_flip": 0.3 / math.sqrt(spp),
                "size": None,
                "samples": None,
                "parametrization": None,
                "filter": None,
            }
        )
    return rows


def test_plots_are_written(tmp_path):
    rng = np.random.default_rng(0)
    ref = rng.random((24, 32, 3)).astype(np.float32)
    mask = np.zeros((24, 32), bool)
    mask[4:20, 6:26] = True
    paths = [
        plots.plot_image_grid(
            ref, mask, [("a", ref * 1.1), ("b", ref + 0.01)], tmp_path / "grid.png", title="t"
        ),
        plots.plot_error_vs_size(_rows(), tmp_path / "size.png"),
        plots.plot_pareto(_rows(), tmp_path / "pareto.png"),
        plots.plot_error_by_source(
            [
                {"scene": "s", "source": "x", "error": 0.1},
                {"scene": "s", "source": "y", "error": 0.01},
            ],
            tmp_path / "src.png",
        ),
        plots.plot_diagnostics(32, rng.random(100) * 180, rng.random(100), tmp_path / "d.png"),
    ]
    for p in paths:
        data = p.read_bytes()
        assert data.startswith(PNG) and len(data) > 2000, p
