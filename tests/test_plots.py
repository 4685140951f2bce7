"""The report's figures (spheremap.report.figures) and the numbers behind them
(spheremap.study.headline): the Pareto front on a hand-made table, the equal-error speed-up on
an analytic curve, and every figure checked for its content — the data its artists hold, read
back from the figure, its axes and labels — then written as a PNG."""

from __future__ import annotations

import math

import numpy as np
import pytest

from spheremap import metrics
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


def _line(ax, label):
    """The (x, y) data of the line labelled ``label`` (a legend entry) in ``ax``."""
    (line,) = [ln for ln in ax.get_lines() if ln.get_label() == label]
    return line.get_xydata()


def test_error_vs_size_plots_each_series_at_its_texel_counts_with_its_slope():
    fig = plots.figure_error_vs_size(_rows())
    (ax,) = fig.axes
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert ax.get_xlabel() == "texels (all faces)" and ax.get_ylabel() == "object relmse"
    labels = sorted(ln.get_label() for ln in ax.get_lines())
    # relMSE 1/s against texels s² (x6 for the cube): slope -1/2 for both series.
    assert labels == ["cube_gl (slope -0.50)", "sphere_gl (core mirror render) (slope -0.50)"]
    np.testing.assert_allclose(
        _line(ax, "cube_gl (slope -0.50)"), [[6 * s * s, 0.5 / s] for s in (16, 32, 64)]
    )
    np.testing.assert_allclose(
        _line(ax, "sphere_gl (core mirror render) (slope -0.50)"),
        [[s * s, 1.0 / s] for s in (16, 32, 64)],
    )


def test_pareto_plot_shows_every_point_the_front_and_the_highlight():
    rows = _rows()
    fig = plots.figure_pareto(
        rows, highlight=lambda r: r["method"] == "spheremap" and r["size"] == 32
    )
    rel, flip = fig.axes[:2]
    assert rel.get_ylabel() == "object relmse" and flip.get_ylabel() == "object flip"
    assert rel.get_xscale() == rel.get_yscale() == "log"
    mitsuba = _line(rel, "mitsuba")
    np.testing.assert_allclose(mitsuba, [[0.1 * k, 0.2 / k] for k in (2, 4, 8)])
    front = headline.pareto_front(rows, "time_s", "object_relmse")
    np.testing.assert_allclose(
        _line(rel, "Pareto front"), [[r["time_s"], r["object_relmse"]] for r in front]
    )
    # envmap rows have no FLIP: that panel shows only the other two methods
    assert {ln.get_label() for ln in flip.get_lines()} >= {"mitsuba", "spheremap"}
    assert "envmap" not in {ln.get_label() for ln in flip.get_lines()}
    rings = [ln.get_xydata() for ln in rel.get_lines() if ln.get_label().startswith("_")]
    assert any(np.allclose(r, [[0.032, 1 / 32]]) for r in rings)


def test_error_by_source_bars_are_the_table():
    table = [
        {"scene": "a", "source": "x", "error": 0.1},
        {"scene": "a", "source": "y", "error": 0.01},
        {"scene": "b", "source": "x", "error": 0.2},
        {"scene": "b", "source": "y", "error": 0.02},
    ]
    (ax,) = plots.figure_error_by_source(table).axes
    heights = [p.get_height() for p in ax.patches]
    assert heights == [0.1, 0.01, 0.2, 0.02]  # scene a's bars, then scene b's
    assert [t.get_text() for t in ax.get_xticklabels()] == ["x", "y"]
    assert ax.get_yscale() == "log"


def test_decomposition_panels_hold_each_scene_steps_in_chain_order():
    rows = [
        {"scene": "s1", "source": "nearby objects", "relmse": 0.0},
        {"scene": "s1", "source": "resolution", "relmse": 0.5},
        {"scene": "s1", "source": "total", "relmse": 0.6},
        {"scene": "s2", "source": "resolution", "relmse": 2.0},
        {"scene": "s2", "source": "total", "relmse": 2.0},
    ]
    fig = plots.figure_decomposition(rows, columns=2)
    a1, a2 = fig.axes[:2]
    assert (a1.get_title(), a2.get_title()) == ("s1", "s2")
    assert [t.get_text() for t in a1.get_yticklabels()] == ["nearby objects", "resolution", "total"]
    lo = a1.get_xlim()[0]
    widths = [p.get_width() for p in a1.patches]
    # bars start at the axis' left end; the zero step has no bar (NaN) and a "0" written
    assert np.isnan(widths[0]) and np.allclose(widths[1:], [0.5, 0.6])
    assert all(p.get_x() == lo for p in a1.patches)
    assert any(t.get_text() == "0" for t in a1.texts)


def test_image_grid_titles_carry_the_relmse_of_each_approximation():
    rng = np.random.default_rng(0)
    ref = rng.random((24, 32, 3)).astype(np.float32)
    mask = np.zeros((24, 32), bool)
    mask[4:20, 6:26] = True
    approx = [("a", ref * 1.1), ("b", ref + 0.01)]
    fig = plots.figure_image_grid(ref, mask, approx, title="t")
    titles = [ax.get_title() for ax in fig.axes if ax.get_title().startswith(("a\n", "b\n"))]
    want = [f"{n}\nobject relMSE {metrics.relmse(img, ref, mask):.3g}" for n, img in approx]
    assert titles == want


def test_diagnostics_bins_the_errors_by_angle_from_the_back_direction():
    angles = np.array([5.0, 6.0, 95.0, 96.0, 170.0])
    errors = np.array([1.0, 3.0, 10.0, 30.0, 100.0])
    fig = plots.figure_diagnostics(32, angles, errors, bins=18)
    a1 = fig.axes[1]
    mean = _line(a1, "mean")
    # 10-degree bins: 5 and 6 share the first, 95 and 96 the tenth, 170 the eighteenth
    np.testing.assert_allclose(mean, [[5.0, 2.0], [95.0, 20.0], [175.0, 100.0]])


def test_error_against_roughness_joins_spheres_only_and_marks_meshes_apart():
    """The spheres' points of each approximation are one line in alpha order; a mesh at an
    alpha the spheres also have is its own unjoined marker (joining it made the line jump
    vertically at alpha 0.2, mixing the torus's shape error into the roughness trend)."""
    from spheremap.report.glossy_section import figure_error_vs_roughness

    def row(scene, shape, alpha, what, err):
        return {
            "scene": scene,
            "shape": shape,
            "alpha": alpha,
            "approximation": what,
            "excess_rmse": err,
            "resolved": True,
        }

    rows = [
        row("g005", "sphere", 0.05, "prefiltered map", 0.10),
        row("g02", "sphere", 0.2, "prefiltered map", 0.06),
        row("g05", "sphere", 0.5, "prefiltered map", 0.23),
        row("torus", "torus", 0.2, "prefiltered map", 0.17),
        row("diffuse", "sphere", None, "prefiltered map", 0.004),
    ]
    fig = figure_error_vs_roughness(rows)
    lines = fig.axes[0].get_lines()
    joined = [ln for ln in lines if ln.get_linestyle() != "None" and len(ln.get_xdata())]
    assert len(joined) == 1
    assert list(joined[0].get_xdata()) == [0.05, 0.2, 0.5]
    assert list(joined[0].get_ydata()) == [0.10, 0.06, 0.23]
    apart = [ln for ln in lines if ln.get_linestyle() == "None" and len(ln.get_xdata())]
    assert [(list(ln.get_xdata()), list(ln.get_ydata())) for ln in apart] == [([0.2], [0.17])]
    assert apart[0].get_color() == joined[0].get_color()
    assert "torus" in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
