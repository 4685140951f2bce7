"""The glossy study (spheremap.study.glossy) and its report part: the chain's noise-aware
steps (a step between two renders of the same thing is "at noise", a real error is resolved),
the speed-up at equal error against a closed-form case, the convergence rows, the CLI's
``matcap`` and glossy ``decompose``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from spheremap import _core, cli
from spheremap.scene import parse_scene
from spheremap.study import glossy
from spheremap.study.decomposition import Step

SMALL = """
[camera]
width = 48
height = 48
samples = 16
[reference]
passes = 8
[environment]
file = "courtyard"
[approximation]
size = 64
[[objects]]
type = "sphere"
material = {type = "roughconductor", alpha = 0.2}
"""


def test_the_speedup_at_equal_error_of_a_closed_form_case():
    # Mitsuba: mse = 1/spp, time = 0.01 s per spp. A map of RMSE 0.1 (mse 0.01) matches
    # 100 spp = 1 s; at 0.01 s it is 100x faster.
    rows = [
        {"method": "mitsuba", "spp": s, "time_s": 0.01 * s, "excess_rmse": 1 / math.sqrt(s)}
        for s in (1, 4, 16, 64)
    ]
    rows.append({"method": "prefiltered map", "size": 64, "time_s": 0.01, "excess_rmse": 0.1})
    (r,) = glossy.speedup_at_equal_error(rows)
    assert r["mitsuba_spp_equal"] == pytest.approx(100.0)
    assert r["speedup"] == pytest.approx(100.0)
    assert r["extrapolated"]  # beyond the measured 64 spp
    # A map as noisy as Mitsuba at 4 spp gains only its time ratio at 4 spp.
    rows[-1] = {**rows[-1], "excess_rmse": 0.5}
    (r,) = glossy.speedup_at_equal_error(rows)
    assert r["speedup"] == pytest.approx(4.0) and not r["extrapolated"]


def _chain_of(steps: dict[str, Step], region: np.ndarray) -> glossy.GlossyChain:
    scene = parse_scene(SMALL)
    return glossy.GlossyChain("t", scene, steps, region, 0)


def test_a_step_below_the_noise_is_reported_as_such():
    truth = np.full((48, 48, 3), 0.5, np.float32)
    var = np.full_like(truth, 1e-4)  # variance of each render's mean
    region = np.ones((48, 48), bool)

    def noisy(seed: int) -> np.ndarray:
        r = np.random.default_rng(seed)
        return (truth + r.normal(0, 1e-2, truth.shape)).astype(np.float32)

    a, b = noisy(1), noisy(2)
    steps = {
        "A": Step("A", "a", a, region, 0.0, var),
        "B": Step("B", "b", b, region, 0.0, var),
        "C": Step("C", "c", (b * 1.01).astype(np.float32), region, 0.0, var),
        "D": Step("D", "same", a, region, 0.0, var),
    }
    c = _chain_of(steps, region)
    same = c.compare("A", "B", "two renders of one thing")
    assert not same["resolved"] and same["rmse"] == pytest.approx(same["noise_rmse"], rel=0.05)
    biased = c.compare("A", "C", "a 1% brighter render")
    # The 1% bias (0.005) shows above the noise (sqrt(2e-4) = 0.014): resolved, and its own
    # share is the bias.
    assert biased["resolved"] and biased["excess_rmse"] == pytest.approx(0.005, rel=0.2)
    ident = c.compare("A", "D", "the same render")
    assert ident["rmse"] == 0.0 and ident["noise_rmse"] == 0.0 and not ident["resolved"]


@pytest.mark.mitsuba
def test_the_glossy_chain_of_a_small_scene():
    scene = parse_scene(SMALL)
    c = glossy.decompose_glossy(scene, spp=256)
    rows = {r["step"]: r for r in c.rows()}
    assert rows["S0->S1"]["rmse"] == 0.0  # alone already: S1 re-renders S0 bit for bit
    assert rows["S1->S2"]["rmse"] == 0.0  # convex: one bounce is all there is
    assert not rows["S2->S3"]["resolved"]  # the renderers agree at their noise
    assert rows["S3->G1"]["resolved"]  # the split sum's assumption is a real error
    assert rows["G2->G3"]["resolved"] and rows["G2->G3"]["rmse"] > 2 * rows["G1->G2"]["rmse"]
    assert rows["M1->M2"]["resolved"]  # perspective: the matcap's view assumption
    assert rows["S3->M1"]["rmse"] <= rows["S3->M1"]["noise_rmse"] * 1.1  # a sphere: no shadow
    totals = [r for r in c.rows() if r["source"].startswith("total")]
    assert {r["step"] for r in totals} >= {"S0->G2", "S0->G3", "S0->G4", "S0->M4"}
    text = glossy.format_rows(c.rows())
    assert "at noise" in text and "0 (same)" in text


def test_convergence_rows_of_a_small_sphere():
    scene = parse_scene(SMALL.replace("samples = 16", "samples = 4"))
    rows = glossy.convergence_rows(scene, (32, 64, 128))
    d = [r["vs_prefilter"] for r in rows if r["form"] == "direction"]
    t = [r["vs_prefilter"] for r in rows if r["form"] == "texel"]
    assert d[0] > d[1] > d[2] and t[2] > 10 * d[2]
    assert all(r["rel_rim"] > r["rel_inner"] for r in rows if r["form"] == "texel")


def test_the_cli_writes_a_matcap(tmp_path: Path):
    out = tmp_path / "m.exr"
    assert cli.main(["matcap", "glossy_ggx02_sun", "--out", str(out), "--size", "32"]) == 0
    img = _core.read_exr(out)
    assert img.shape == (32, 32, 3) and np.isfinite(img).all() and img.max() > 0
    assert cli.main(["matcap", "glossy_ggx02_sun", "--out", str(tmp_path / "m.tif")]) == 2
    assert (
        cli.main(["matcap", "hdri_sphere", "--out", str(tmp_path / "x.exr"), "--size", "16"]) == 0
    )


@pytest.mark.mitsuba
@pytest.mark.slow
def test_the_cli_decomposes_a_glossy_scene(tmp_path: Path, capsys):
    assert cli.main(["decompose", "diffuse_sphere", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "renderers (Mitsuba vs core exact)" in text and "at noise" in text
    assert (tmp_path / "glossy_decomposition.csv").is_file()


@pytest.mark.mitsuba
def test_the_reports_glossy_part(tmp_path: Path):
    from spheremap.report import glossy_section

    r = glossy_section.run(tmp_path, quick=True, log=lambda _m: None)
    names = {p.name for p in r.files}
    assert {"glossy_decomposition.csv", "glossy_roughness.csv", "glossy_speed.csv"} <= names
    assert {"error-by-source-glossy.png", "error-vs-roughness.png", "glossy-speed.png"} <= names
    assert "at noise" in r.html and "faster than Mitsuba" in r.summary
    fig = glossy_section.figure_convergence(r.rows["glossy_convergence"])
    lines = fig.axes[0].get_lines()
    # The plotted series are the rows' numbers (not a stand-in).
    direction = sorted(
        (x["size"], x["vs_prefilter"])
        for x in r.rows["glossy_convergence"]
        if x["form"] == "direction"
    )
    assert list(lines[0].get_ydata()) == [v for _, v in direction]


def test_bad_glossy_input_on_the_command_line_writes_nothing(tmp_path: Path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[[objects]]\ntype = "sphere"\nmaterial = {type = "roughconductor", alpha = 0}\n'
    )
    for argv in (
        ["matcap", str(bad), "--out", str(tmp_path / "m.exr")],
        ["render", str(bad), "--out", str(tmp_path / "r.exr")],
    ):
        assert cli.main(argv) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]
    mc = tmp_path / "mc.toml"
    matcap = Path(__file__).resolve().parent / "data" / "matcap" / "fullmetal.exr"
    mc.write_text(
        f'[[objects]]\ntype = "sphere"\nmaterial = {{type = "matcap", file = "{matcap}", '
        'layer = "diffuse"}\n'
    )
    # A matcap is no Mitsuba material: a clear error, no file.
    assert cli.main(["render", str(mc), "--mitsuba", "--out", str(tmp_path / "x.exr")]) == 2
    assert not (tmp_path / "x.exr").exists()
    # The core draws it.
    assert cli.main(["render", str(mc), "--out", str(tmp_path / "y.exr")]) == 0
    assert np.isfinite(_core.read_exr(tmp_path / "y.exr")).all()
