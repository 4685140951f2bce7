"""Smoke tests of the benchmark scripts (``benchmarks/speed.py``, ``benchmarks/convergence.py``):
their core functions run on small workloads and their outputs hold honest properties. No
timing is asserted (the machines are shared and noisy); only what is deterministic is.
"""

from __future__ import annotations

import itertools
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

import spheremap
from spheremap import panoramas

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"
sys.path.insert(0, str(BENCH))

import convergence  # noqa: E402
import speed  # noqa: E402
from _common import write_section  # noqa: E402


def tables(md: str) -> list[list[list[str]]]:
    """The markdown tables of ``md``: each a list of rows, each a list of cell texts."""
    out, cur = [], []
    for line in [*md.splitlines(), ""]:
        if line.startswith("|"):
            cur.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif cur:
            out.append(cur)
            cur = []
    return out


def assert_well_formed(md: str, title: str) -> list[list[list[str]]]:
    assert md.startswith(f"## {title}"), md[:80]
    assert re.search(r"^Command: `.+`$", md, re.MULTILINE)
    for fact in ("date", "platform", "cpu", "logical cores", "load average", "versions"):
        assert re.search(rf"^- {fact}[^:]*: \S", md, re.MULTILINE), fact
    assert not re.search(r"\bnan\b", md, re.IGNORECASE), "a NaN figure"
    ts = tables(md)
    assert ts
    for t in ts:
        assert len(t) >= 3, t  # header, separator, at least one row
        assert all(re.fullmatch(r"-+", c) for c in t[1]), t[1]
        assert all(len(r) == len(t[0]) for r in t), t
    return ts


# --------------------------------------------------------------------------- speed


@pytest.mark.parametrize(("n", "k"), [(1, 1), (3, 2), (8, 3), (16, 4), (7, 5)])
def test_in_disk_count_matches_a_brute_force_count(n, k):
    # The sample points of the core (src/envmap/convert/resample.rs): texel (i, j), offsets
    # (a + ½)/k - ½.
    off = -0.5 + (np.arange(k) + 0.5) / k
    x = (np.arange(n)[:, None] + off).reshape(-1)
    u = (x + 0.5) / n
    v = 1.0 - (x + 0.5) / n
    s, t = np.meshgrid(2 * u - 1, 2 * v - 1)
    inside = s * s + t * t <= 1.0
    per_texel = inside.reshape(n, k, n, k).any(axis=(1, 3))
    c = speed.disk_sample_counts(n, k)
    assert c["all_points"] == (n * k) ** 2
    assert c["in_disk_points"] == int(inside.sum())
    assert c["fallback_texels"] == int((~per_texel).sum())


def test_in_disk_fraction_approaches_pi_over_4():
    c = speed.disk_sample_counts(1024, 4)
    # A lattice count of the disk: the error is O(perimeter / area) = O(1/(kn)) at most.
    assert abs(c["in_disk_points"] / c["all_points"] - math.pi / 4) < 1.0 / 4096


def test_py360_face_mapping_is_unambiguous_and_one_to_one():
    pytest.importorskip("py360convert")
    m = speed.face_mapping(32)
    assert sorted(int(f["gl_face"]) for f in m) == list(range(6))
    # The runner-up orientation is far worse than the best for every face.
    assert all(float(f["margin"]) > 10 for f in m), m


def test_numpy_formula_agrees_with_sphere_uv_away_from_the_back():
    d = speed.unit_directions(20_000, seed=1)
    d = d[d[:, 2] > -0.9]
    ours = spheremap.sphere_uv(d)
    # float32 arithmetic in both (a few ulps of values in [0, 1]).
    np.testing.assert_allclose(speed.sphere_uv_numpy(d, True), ours, atol=2e-6)
    np.testing.assert_allclose(speed.sphere_uv_numpy(d, False), ours, atol=2e-6)


def test_speed_script_writes_a_well_formed_section(tmp_path):
    pytest.importorskip("py360convert")
    cfg = speed.Config(sphere_size=32, cube_face_widths=(16,), uv_count=1000, repeats=1, quick=True)
    res = speed.run(cfg)
    md = speed.render_markdown(res, "python benchmarks/speed.py --test")
    ts = assert_well_formed(md, "Speed")
    for head in ("### (a)", "### (b)", "### (c)"):
        assert head in md
    # A computed verdict for each target: (a) one, (b) per face width, (c) two ways.
    assert len(re.findall(r"\*\*(yes|no)\*\*", md)) == 1 + 1 + 2
    # (a) times, (a) errors, (b) times, (b) image comparison, (c) times
    assert len(ts) == 5
    assert any("1 thread" in r[0] or "1 thread" in r[1] for r in ts[0] + ts[2])
    # Every timed row has its physical bound beside it: a time and its share of the measured.
    for t in (ts[0], ts[2], ts[4]):
        assert "bound ms" in " ".join(t[0])
        assert all(re.fullmatch(r"\d+\.\d \(\d+%\)", r[-2]) for r in t[2:]), t
    # py360convert ran both ways: with OpenCV (cv2.remap) and without (scipy).
    names = [r[1] for r in ts[2][2:]]
    assert any("without OpenCV" in x for x in names) and any("+ OpenCV" in x for x in names)
    # The cube images agree to a few % at this (heavily aliased) size once oriented alike.
    cmp = res["cube"]["widths"][16]["compare"]
    assert res["cube"]["mapping_reliable"] and cmp
    assert cmp["rel_mad_at_py360_points_u_only"] < 1e-4
    out = tmp_path / "B.md"
    write_section(out, "speed", md)
    write_section(out, "other", "## Other\n")
    write_section(out, "speed", md)  # replaced in place, not appended twice
    text = out.read_text()
    assert text.count("<!-- speed:start -->") == 1 and "## Other" in text


# --------------------------------------------------------------------------- convergence


def test_row_weights_are_the_sphere_in_align_corners_rows():
    for h in (2, 3, 64, 512):
        w = convergence.row_weights(h)
        assert w.shape == (h,) and (w > 0).all()
        assert abs(w.sum() - 2.0) < 1e-12  # ∫ sin θ dθ over [0, π]
        np.testing.assert_allclose(w, w[::-1], rtol=1e-12)  # symmetric about the equator
    # Pole rows cover half a v-step: (1 - cos(π/(2(H-1)))) = a cap of half an interval.
    h = 512
    assert abs(convergence.row_weights(h)[0] - (1 - math.cos(math.pi / (2 * (h - 1))))) < 1e-15


def test_weighted_errors_weight_by_solid_angle():
    ref = np.ones((33, 66, 3), dtype=np.float32)
    assert convergence.weighted_errors(ref, ref) == {"rmse": 0.0, "relmse": 0.0}
    pole = ref.copy()
    pole[0] += 1.0
    equator = ref.copy()
    equator[16] += 1.0
    # The same error on a pole row counts for far less than on the equator row.
    assert (
        convergence.weighted_errors(pole, ref)["rmse"]
        < 0.5 * convergence.weighted_errors(equator, ref)["rmse"]
    )


@pytest.mark.parametrize("kind", spheremap.kinds())
def test_nominal_size_is_closest_to_the_budget(kind):
    for budget in (1 << 8, 1 << 14, 1 << 20):
        n = convergence.nominal_size(kind, budget)
        best = min(range(1, 2000), key=lambda m: abs(convergence.texels(kind, m) - budget))
        assert abs(convergence.texels(kind, n) - budget) == abs(
            convergence.texels(kind, best) - budget
        )


#: Budgets for the convergence test, and the margins it asserts (see the test).
SMALL_BUDGETS = (1 << 8, 1 << 10, 1 << 12)
RMSE_MARGIN = 0.9
RELMSE_MARGIN = 0.8


@pytest.fixture(scope="module")
def courtyard_grid():
    # The courtyard averaged down to 256x128 (2^15 texels; bigger than every budget here),
    # so each round trip's final resampling is 16x cheaper than at 1024x512.
    img = panoramas.embedded("courtyard").image
    small = spheremap.EnvMap("latlong_mitsuba", img).resample("latlong_mitsuba", 128).image
    cfg = convergence.Config(hdris=("courtyard",), budgets=SMALL_BUDGETS, quick=True)
    return cfg, convergence.run(cfg, {"courtyard-256x128": small})


def test_convergence_error_falls_with_the_budget_for_every_kind(courtyard_grid):
    """Quadrupling the texel budget must cut the error by a margin, for every kind.

    Measured (courtyard at 256x128, budgets 2^6..2^12, before choosing the margins): each 4x
    step multiplied the weighted RMSE by 0.68-0.79 and the weighted relMSE by 0.31-0.68 for
    every parametrization. Everything here is deterministic (fixed stratified samples), so
    the margins are not for noise: they ask for a real fall (>= 10% in RMSE, >= 20% in
    relMSE per 4x budget) while leaving room for legitimate changes to the core's filters.
    """
    cfg, res = courtyard_grid
    h = res["hdris"][0]
    failures = []
    for kind in cfg.kinds:
        for metric, margin in (("rmse", RMSE_MARGIN), ("relmse", RELMSE_MARGIN)):
            vals = [h["cells"][kind][b][metric] for b in SMALL_BUDGETS]
            for a, b in itertools.pairwise(vals):
                if not b < margin * a:
                    failures.append(f"{kind} {metric}: {vals}")
    assert not failures, failures
    # And no round trip beats the final resampling alone.
    for kind in cfg.kinds:
        for b in SMALL_BUDGETS:
            assert h["cells"][kind][b]["rmse"] > h["baseline"]["rmse"]


def test_convergence_script_writes_a_well_formed_section(courtyard_grid):
    cfg, res = courtyard_grid
    md = convergence.render_markdown(res, "python benchmarks/convergence.py --test")
    ts = assert_well_formed(md, "Convergence")
    # sizes, then RMSE, relMSE and times per HDRI
    assert len(ts) == 1 + 3 * len(res["hdris"])
    for t in ts:
        assert len(t) - 2 >= len(cfg.kinds)
    assert "Weighted RMSE:" in md and "Weighted relMSE:" in md
    assert md.count("| yes |") + md.count("| **no** |") == 2 * len(cfg.kinds)
