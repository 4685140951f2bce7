"""Texgen near the singular back direction, on real implementations against an exact truth
(``benchmarks/stability.py``): the float32 inputs GL is given (eye-space positions and
normals), their (s, t) in 50-digit decimal arithmetic (itself checked by exact rationals),
``spheremap.texgen`` against its derived error bound, ``texgen(gl=True)`` against Mesa's own
fixed-function output, and the GLSL formulas found in shaders run on Mesa.

Each check is shown to fail on a wrong input beside it: a normal one float32 ulp off, GL's
arithmetic in place of the stable one, a float64-rounded truth, the core's own float32
composition in place of GL's arithmetic."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import spheremap as sm

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import stability as st

U = st.U


@pytest.fixture(scope="module")
def near_back():
    """20 000 points 1e-6 … 0.3 rad from -Z (log-uniform) and their exact (s, t)."""
    p, n, d = st.points(20_000, *st.RANGE, seed=11)
    return p, n, d, st.exact_texgen(p, n)


def test_the_decimal_truth_holds_its_digits_by_exact_rationals(near_back):
    p, n, _, _ = near_back
    # 1e-30: 50 digits less the ~12 the literal formula's cancellation costs at 1e-6 rad,
    # and the squares in the check (measured 2e-50).
    assert st.fraction_check(p[:100], n[:100]) < 1e-30
    # Fails on a wrong truth: the same formula in 17 digits (float64's) is off by ~1e-16/δ
    # relative, far above 1e-30 (measured 2e-17).
    assert st.fraction_check(p[:100], n[:100], digits=17) > 1e-20


def test_stable_texgen_is_within_its_derived_bound_at_every_point(near_back):
    p, n, d, truth = near_back
    e = st.errors(sm.texgen(p, n), truth)
    # The bound derived in src/envmap/param/sphere_texgen.rs, point by point (measured: the
    # worst error is 0.2 of it).
    assert np.all(e <= st.stable_bound(d)), float((e / st.stable_bound(d)).max())
    # The acceptance: p99 <= 1e-4, aim 1e-6 (measured 6.7e-8).
    assert np.percentile(e, 99) <= 1e-6
    # Fails on a wrong input: a normal one float32 ulp off (in x) moves the reflection by
    # ~1e-7 across itself, i.e. (s, t) by ~1e-7/δ: over the bound on most points.
    bumped = n.copy()
    bumped[:, 0] = np.nextafter(bumped[:, 0], np.float32(np.inf))
    wrong = st.errors(sm.texgen(p, bumped), truth)
    assert np.mean(wrong > st.stable_bound(d)) > 0.5


def test_stable_texgen_is_far_better_than_gls_arithmetic(near_back):
    p, n, d, truth = near_back
    stable = np.percentile(st.errors(sm.texgen(p, n), truth), 99)
    gl = st.errors(sm.texgen(p, n, gl=True), truth)
    # At least 100x (the acceptance); measured ~2e5x (6.7e-8 against 1.3e-2).
    assert np.percentile(gl, 99) >= 100 * stable
    # GL's arithmetic fails the stable bound: its error is ~u/δ, not ~u.
    assert np.mean(gl > st.stable_bound(d)) > 0.5


@pytest.mark.gl
def test_gl_texgen_equals_mesas_fixed_function_output():
    from spheremap.gl.texgen import fixed_function_texgen

    rng = np.random.default_rng(5)
    p = rng.uniform(-3, 3, (50_000, 3))
    p[:, 2] = -rng.uniform(0.5, 6, len(p))
    n = rng.normal(size=(50_000, 3))
    p, n = p.astype(np.float32), n.astype(np.float32)
    d = st.angle_from_back(p, n)
    keep = d > 1e-3  # GL's own result within ~u/δ of anything below that
    p, n, d = p[keep], n[keep], d[keep]
    mesa = fixed_function_texgen(p, n).astype(np.float64)
    ours = sm.texgen(p, n, gl=True).astype(np.float64)
    diff = np.abs(ours - mesa).max(axis=1)
    well = d > 0.1  # (s, t) moves by at most 1/(2 sin(δ/2)) < 10 per unit change of R
    # Float32 level: within 4u where the formula is well conditioned (measured: 2u; the
    # rest of Mesa's compiler schedules a few roundings differently), and bit for bit on
    # most inputs (measured 88.5%).
    assert diff[well].max() <= 4 * U
    assert np.mean(diff == 0) > 0.8
    # Near the rim the difference grows as GL's own error does, ~u/sin(δ/2): measured
    # 1.8u / sin(δ/2) at most.
    assert np.all(diff * np.sin(d / 2) <= 4 * U)
    # Fails for another float32 formulation of the same formula: the core's float32
    # composition (normalise, reflect, sphere_uv) is off by up to 23u where it is well
    # conditioned and matches Mesa bit for bit on only ~40%.
    other = st.own_float32(p, n).astype(np.float64)
    odiff = np.abs(other - mesa).max(axis=1)
    assert odiff[well].max() > 4 * U and np.mean(odiff == 0) < 0.8


@pytest.mark.gl
def test_gl_texgen_near_the_rim_has_mesas_error(near_back):
    from spheremap.gl.texgen import fixed_function_texgen

    p, n, _, truth = near_back
    mesa = st.errors(fixed_function_texgen(p, n), truth)
    ours = st.errors(sm.texgen(p, n, gl=True), truth)
    # The same error distribution as Mesa's (measured p99 0.0133 both): within 10%.
    assert abs(np.percentile(ours, 99) / np.percentile(mesa, 99) - 1) < 0.1
    # The figure: GL's p99 error here is ~1.5e-2, max ~6e-2 (four orders of
    # magnitude above the float32 rounding of (s, t)).
    assert 5e-3 < np.percentile(mesa, 99) < 5e-2


@pytest.mark.gl
def test_glsl_formulas_on_mesa():
    from spheremap.gl.texgen import glsl_texgen

    rows = {}
    for delta in (1e-3, 1e-5):
        p, n, _ = st.points(2000, 0.9 * delta, 1.1 * delta, seed=3)
        truth = st.exact_texgen(p, n)
        for name, body in (
            ("literal", st.LITERAL),
            ("shortcut", st.SHORTCUT),
            ("half", st.HALF_VECTOR),
        ):
            rows[name, delta] = st.summary(name, glsl_texgen(p, n, body), truth)
    # The shortcut m = 2√2·√(Rz + 1): Rz + 1 rounds to 0 or below for most points at 1e-5
    # rad (Rz + 1 ~ δ²/2 = 5e-11, under float32's step 6e-8 at 1), so 0/0 or a negative
    # square root; at 1e-3 rad (Rz + 1 ~ 5e-7, 8 steps) it is finite but lands outside the
    # disk and far off (an error of ~u/δ² instead of ~u/δ). Measured: 1051 of 2000 NaN at
    # 1e-5, 983 of 2000 outside at 1e-3, p99 0.056 against the literal formula's 4.6e-5.
    assert rows["shortcut", 1e-5]["nonfinite"] > 1000
    assert rows["shortcut", 1e-3]["outside"] > 100
    assert rows["shortcut", 1e-3]["p99"] > 100 * rows["literal", 1e-3]["p99"]
    # The literal three-term m and normalize(R + e): finite, in the disk, and the error of
    # forming R in float32, an absolute error of a few u divided by 2 sin(δ/2) ≈ δ: ~u/δ
    # (p99 measured 0.78 u/δ at 1e-3 and 0.74 u/δ at 1e-5).
    for name in ("literal", "half"):
        for delta in (1e-3, 1e-5):
            r = rows[name, delta]
            assert r["nonfinite"] == 0 and r["outside"] == 0
            assert 0.1 * U / delta < r["p99"] < 10 * U / delta, (name, delta, r)


@pytest.mark.gl
def test_at_the_exact_back_direction():
    from spheremap.gl.texgen import fixed_function_texgen

    p = np.array([[0, 0, -1]], np.float32)
    n = np.array([[1, 0, 0]], np.float32)
    # The documented rim point (s, t) = (0.5, 0): right, as every rim point shows -Z.
    assert sm.texgen(p, n).tolist() == [[0.5, 0.0]]
    # GL divides 0 by 0 there: Mesa's llvmpipe returns NaN, and the emulation says so.
    assert np.isnan(fixed_function_texgen(p, n)).all()
    with pytest.raises(ValueError, match="divides by zero at index 0"):
        sm.texgen(p, n, gl=True)


def test_texgen_arguments():
    p = np.array([[0.1, 0.2, -1.0]] * 3, np.float32)
    n = np.array([[0.0, 0.0, 1.0]] * 3, np.float32)
    out = sm.texgen(p, n)
    assert out.dtype == np.float32 and out.shape == (3, 2)
    # float64 inputs are rounded to float32 (GL's vertex attributes): the same result.
    assert np.array_equal(sm.texgen(p.astype(np.float64), n.astype(np.float64)), out)
    # Any length: GL normalises positions and normals itself.
    assert np.array_equal(sm.texgen(p * 4, n * 0.25), out)
    with pytest.raises(ValueError, match=r"normals\[1\] is zero"):
        sm.texgen(p, np.array([[0, 0, 1], [0, 0, 0], [0, 0, 1]], np.float32))
    with pytest.raises(ValueError, match=r"positions\[2\] is zero or non-finite"):
        sm.texgen(np.array([[1, 0, -1], [1, 0, -1], [np.nan, 0, -1]], np.float32), n)
    with pytest.raises(ValueError, match="same shape"):
        sm.texgen(p, n[:2])


def test_the_markdown_section_is_well_formed():
    res = st.measure(300, gl=False)
    res.update(
        date="d",
        machine={"cpu": "x"},
        versions={"v": "1"},
        load_start=(0, 0, 0),
        load_end=(0, 0, 0),
        command="cmd",
    )
    md = st.render(res)
    assert md.startswith("## Numerical stability of texgen")
    assert "| spheremap.texgen (stable) |" in md and "| 1e-06 |" in md
