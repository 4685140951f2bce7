"""Acceptance tests of the Rust core's Python API (``spheremap._core``, re-exported by
``spheremap``): the conventions of ``src/envmap/param/sphere_gl.rs``,
``src/envmap/param/latlong_mitsuba.rs``, ``src/image/mod.rs``, ``src/render/camera.rs`` and the
error mapping of ``src/bindings/``, checked from Python against numpy written from
``docs/sphere-mapping.md``.

Every tolerance says why it is that number. ``EPS[dtype]`` is numpy's machine epsilon (one ulp
of 1.0: 2^-23 for float32, 2^-52 for float64); a correctly rounded operation errs by at most
EPS/2 relative. Angles between unit vectors are ``atan2(|a x b|, a . b)`` (``angle``), never
``acos``, which loses all precision near 0.

Panics: pyo3's ``PanicException`` derives from ``BaseException``, and the core turns panics
into ``RuntimeError``; neither is caught by ``pytest.raises(ValueError | TypeError | ...)``, so
every error test below also proves that no panic crossed.

Core bugs found while writing this file are marked ``xfail(strict=True)`` with the bug in the
reason: the assertion is the correct behaviour, and once the core is fixed the test XPASSes,
which fails the run until the marker is removed.

Runs in a few seconds on 2 cores: renders are 96x96, maps at most 1024^2 with 2x2 samples.
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

import spheremap as sm
from spheremap import imageio
from spheremap.panoramas import DATA

DTYPES = [np.float32, np.float64]
EPS = {np.float32: float(np.finfo(np.float32).eps), np.float64: float(np.finfo(np.float64).eps)}
MINUS_Z = np.array([0.0, 0.0, -1.0])
REPO = Path(__file__).resolve().parents[1]
# The real two-layer matcap (diffuse.* and specular.*), DWAA-compressed as shipped
# (tests/data/LICENSE.txt).
MATCAP = REPO / "tests" / "data" / "matcap" / "fullmetal.exr"

# In-disk slack for sphere-map coordinates, (2u-1)^2 + (2v-1)^2 <= 1 + DISK_SLACK[dtype]. The
# core computes s = x/m, t = y/m with m = sqrt(x^2+y^2+p^2) in the input's precision: about
# 3.5 relative roundings of EPS/2 reach s and t (sum of squares, sqrt, divide), i.e. r^2 is
# off by <= 7 * EPS/2; storing u = s/2 + 1/2 adds one absolute rounding (<= EPS/2 on u, so
# <= EPS on s, <= 2*sqrt(2)*EPS/2 on r^2). Together < 5.5 EPS; 8 EPS leaves margin.
# Measured: float32 <= 2.9 EPS (grazing normals), float64 <= 2 EPS.
DISK_SLACK = {dt: 8 * EPS[dt] for dt in DTYPES}

# --------------------------------------------------------------------------- helpers


def unit_dirs(n: int, seed: int) -> np.ndarray:
    """n uniformly random unit vectors, float64 (n, 3)."""
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between vectors in radians, precise near 0 and pi (float64)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def gl_uv_literal(r: np.ndarray) -> np.ndarray:
    """GL_SPHERE_MAP exactly as the spec writes it, in float64."""
    r = np.asarray(r, np.float64)
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    m = 2.0 * np.sqrt(x**2 + y**2 + (z + 1.0) ** 2)
    return np.stack([x / m + 0.5, y / m + 0.5], axis=-1)


def disk_r2(uv: np.ndarray) -> np.ndarray:
    """(2u-1)^2 + (2v-1)^2 in float64 (exact from float32 uv)."""
    st = 2.0 * np.asarray(uv, np.float64) - 1.0
    return np.sum(st * st, axis=-1)


def direction_env(w: int = 256, h: int = 128) -> np.ndarray:
    """A lat-long env whose colour encodes the direction, c = 1/2 + 1/2 d, sampled exactly at
    Mitsuba's pixel positions (u = (i + 1/2)/W texel-centred, v = j/(H-1) align-corners)."""
    uu, vv = np.meshgrid((np.arange(w) + 0.5) / w, np.arange(h) / (h - 1))
    d = sm.latlong_dir(np.stack([uu, vv], axis=-1))
    return (0.5 + 0.5 * d).astype(np.float32)


def env_bilinear_bound(w: int, h: int) -> float:
    """Bound on |bilinear(direction_env) - (1/2 + 1/2 d)| anywhere: the bilinear error is
    <= (hx^2 max|f_xx| + hy^2 max|f_yy|)/8 with grid steps h_phi = 2 pi/W, h_theta = pi/(H-1)
    and |d^2 f/d phi^2|, |d^2 f/d theta^2| <= 1/2 for f = 1/2 + 1/2 d_c (sin/cos products);
    plus 2 float32 roundings of values <= 1 (the stored env, the returned lookup)."""
    return ((2 * math.pi / w) ** 2 + (math.pi / (h - 1)) ** 2) / 16 + 2 * EPS[np.float32]


def texel_centre_uv(n: int) -> np.ndarray:
    """(u, v) of the centres of an n x n map's texels, row 0 at the top: (n, n, 2) float64."""
    jj, ii = np.mgrid[0:n, 0:n]
    return np.stack([(ii + 0.5) / n, 1.0 - (jj + 0.5) / n], axis=-1)


def fortran(a: np.ndarray) -> np.ndarray:
    f = np.asfortranarray(a)
    assert f.flags.f_contiguous and not f.flags.c_contiguous
    return f


# Input layouts that must give the same result as the C-contiguous array (bindings.rs copies
# non-contiguous input once). Each takes a C-contiguous array and returns an equal array with
# another memory layout.
def _strided_rows(a: np.ndarray) -> np.ndarray:
    big = np.repeat(a, 2, axis=0)  # every row twice: big[::2] is a, with a doubled stride
    return big[::2]


def _column_window(a: np.ndarray) -> np.ndarray:
    pad = np.zeros((*a.shape[:-1], a.shape[-1] + 3), a.dtype)
    pad[..., 1 : 1 + a.shape[-1]] = a
    return pad[..., 1 : 1 + a.shape[-1]]


def _reversed_twice(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a[::-1])[::-1]  # a negative stride view


LAYOUTS = [
    pytest.param(_strided_rows, id="strided-rows"),
    pytest.param(_column_window, id="column-window"),
    pytest.param(_reversed_twice, id="negative-stride"),
    pytest.param(fortran, id="fortran-order"),
]


# --------------------------------------------------------------------------- 1. sphere_uv


# Agreement with the literal formula on 1e5 random directions. The core uses the same
# three-term m, scaled by the largest term before squaring: in float64 the two differ by a
# few roundings of values <= 1 (4 EPS, measured 1 EPS); in float32 the core's whole
# computation is float32 (normalisation, squares, sqrt, division, u = s/2 + 1/2: about four
# roundings of EPS/2 on u), against float64 on the same float32 input (4 EPS, measured 0.85).
@pytest.mark.parametrize("dtype", DTYPES)
def test_sphere_uv_matches_the_gl_formula(dtype):
    r = unit_dirs(100_000, seed=1).astype(dtype)
    uv = sm.sphere_uv(r)
    assert uv.dtype == dtype and uv.shape == (100_000, 2)
    err = np.abs(uv.astype(np.float64) - gl_uv_literal(r)).max()
    tol = 4 * EPS[dtype]
    assert err <= tol, f"{dtype.__name__}: worst |uv - GL| = {err:.3e} (tol {tol:.1e})"


@pytest.mark.parametrize(
    ("r", "uv"),
    [
        ([0.0, 0.0, 1.0], [0.5, 0.5]),  # towards the viewer: the map centre
        ([1.0, 0.0, 0.0], [0.5 + math.sqrt(2) / 4, 0.5]),  # +X: right, radius sin(45 deg)
        ([0.0, 1.0, 0.0], [0.5, 0.5 + math.sqrt(2) / 4]),  # +Y: up (v grows upwards, GL)
        ([-1.0, 0.0, 0.0], [0.5 - math.sqrt(2) / 4, 0.5]),
        ([0.0, -1.0, 0.0], [0.5, 0.5 - math.sqrt(2) / 4]),
    ],
)
@pytest.mark.parametrize("dtype", DTYPES)
def test_sphere_uv_axes(dtype, r, uv):
    got = sm.sphere_uv(np.array(r, dtype))
    # 2 EPS: sqrt(2)/4 is one rounding away in either precision, plus the sum with 1/2.
    np.testing.assert_allclose(got, uv, rtol=0, atol=2 * EPS[dtype])


ELEMENTWISE = [
    pytest.param(sm.sphere_uv, 3, 2, id="sphere_uv"),
    pytest.param(sm.sphere_dir, 2, 3, id="sphere_dir"),
    pytest.param(sm.latlong_uv, 3, 2, id="latlong_uv"),
    pytest.param(sm.latlong_dir, 2, 3, id="latlong_dir"),
]


def _elementwise_input(n_in: int, lead: tuple[int, ...], dtype, seed: int = 7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if n_in == 3:
        x = rng.normal(size=(*lead, 3))
    else:  # (u, v) pairs well inside the sphere-map disk and away from the lat-long poles
        x = rng.uniform(0.2, 0.8, size=(*lead, 2))
    return x.astype(dtype)


@pytest.mark.parametrize("lead", [(), (1,), (7,), (2, 5), (3, 1, 4), (0,)], ids=str)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize(("func", "n_in", "n_out"), ELEMENTWISE)
def test_elementwise_dtype_and_shape(func, n_in, n_out, dtype, lead):
    x = _elementwise_input(n_in, lead, dtype)
    y = func(x)
    assert y.dtype == dtype, "output dtype must be the input dtype"
    assert y.shape == (*lead, n_out)
    # Element-wise: the result does not depend on the leading shape (bit-exact).
    flat = func(x.reshape(-1, n_in))
    np.testing.assert_array_equal(y.reshape(-1, n_out), flat)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize(("func", "n_in", "n_out"), ELEMENTWISE)
def test_elementwise_layout_does_not_matter(func, n_in, n_out, dtype, layout):
    x = _elementwise_input(n_in, (9,), dtype)
    view = layout(x)
    np.testing.assert_array_equal(view, x)  # the same values, another memory layout
    # Bit-exact: the same numbers go through the same code whatever the layout.
    np.testing.assert_array_equal(func(view), func(x))


# Documented policy (src/math/direction.rs): directions are normalised first, so sphere_uv(k r) ==
# sphere_uv(r) for k > 0. Scaling rounds each component once (EPS/2 relative) and the
# normalisation adds a few more; on u in [0, 1] that is a few ulps: 4 EPS (measured 1 EPS).
# The extreme factors check the normalisation neither underflows nor overflows.
@pytest.mark.parametrize(
    ("dtype", "k"),
    [(np.float32, k) for k in (1e-30, 1e-3, 0.5, 7.0, 1e30, 1e38)]
    + [(np.float64, k) for k in (1e-300, 1e-3, 0.5, 7.0, 1e300)],
)
def test_sphere_uv_normalises_its_input(dtype, k):
    r = unit_dirs(2000, seed=2).astype(dtype)
    scaled = r * dtype(k)
    assert np.isfinite(scaled).all() and (np.abs(scaled) > 0).any()
    err = np.abs(sm.sphere_uv(scaled).astype(np.float64) - sm.sphere_uv(r)).max()
    assert err <= 4 * EPS[dtype], f"k={k}: |uv(k r) - uv(r)| = {err:.3e}"


# --------------------------------------------------------------------------- 2. sphere_dir


# Round trip away from the rim (> 5 deg from -Z) on 1e5 random directions. At 5 deg from -Z
# the disk radius is cos(2.5 deg), where the radial stretch is 2/sqrt(1-r^2) = 46 rad per unit
# of s: one ulp of u there (EPS/2 for u in [1/2, 1), EPS on s = 2u - 1) is 5.5e-6 rad in
# float32, so the 1e-5 rad bound is about two ulps of uv at the 5 deg edge (measured
# 5.8e-6 rad). The same stretch puts float64's floor near 1e-14 (bound 1e-12).
@pytest.mark.parametrize(("dtype", "bound"), [(np.float32, 1e-5), (np.float64, 1e-12)])
def test_sphere_dir_inverts_sphere_uv_away_from_the_rim(dtype, bound):
    d = unit_dirs(100_000, seed=3)
    d = d[angle(d, MINUS_Z) > math.radians(5.0)]
    back = sm.sphere_dir(sm.sphere_uv(d.astype(dtype)))
    assert back.dtype == dtype
    err = angle(back, d)
    worst = int(np.argmax(err))
    assert err[worst] < bound, (
        f"{dtype.__name__}: worst round-trip error {err[worst]:.3e} rad at d={d[worst]} "
        f"({math.degrees(angle(d[worst], MINUS_Z)):.2f} deg from -Z), bound {bound:.0e}"
    )


@pytest.mark.parametrize("dtype", DTYPES)
def test_sphere_dir_inverse_formula_and_rim_clamp(dtype):
    uv = np.array(
        [
            [0.5, 0.5],  # centre: towards the viewer
            [0.5, 0.0],  # bottom rim point: the documented image of -Z
            [1.0, 0.5],  # right rim point: also -Z (the whole rim is -Z)
            [1.0, 1.0],  # outside the disk: projected onto the rim, -Z
            [0.0, 0.0],  # outside too
            [0.5 + math.sqrt(2) / 4, 0.5],  # radius sin(45 deg): +X
        ],
        dtype,
    )
    want = [[0, 0, 1], [0, 0, -1], [0, 0, -1], [0, 0, -1], [0, 0, -1], [1, 0, 0]]
    got = sm.sphere_dir(uv)
    assert np.isfinite(got).all()
    # 8 EPS: R = (2 Pz s, 2 Pz t, 1 - 2 r^2) from a rounded uv; near +X the sqrt(1 - r^2) of
    # a rounded r^2 = 1/2 adds a few ulps.
    np.testing.assert_allclose(got, want, rtol=0, atol=8 * EPS[dtype])


# --------------------------------------------------------------------------- 3. hard cases


@pytest.mark.parametrize(
    "r",
    [
        [0.0, 0.0, -1.0],
        [-0.0, 0.0, -1.0],
        [0.0, -0.0, -1.0],
        [-0.0, -0.0, -1.0],
        [0.0, 0.0, -3.0],  # not unit: normalised first
        [-0.0, -0.0, -1e-30],
    ],
    ids=repr,
)
@pytest.mark.parametrize("dtype", DTYPES)
def test_back_direction_is_the_documented_rim_point(dtype, r):
    batch = np.array([[0.0, 0.0, 1.0], r, [1.0, 0.0, 0.0]], dtype)  # not special per batch
    uv = sm.sphere_uv(batch)[1]
    assert np.isfinite(uv).all()
    # Exact: the singular case is a defined constant (src/envmap/param/sphere_gl.rs BACK_ST),
    # not a limit.
    assert uv.tolist() == [0.5, 0.0], f"{r} -> {uv}, documented rim point is (0.5, 0.0)"


AZIMUTHS = np.linspace(0.0, 2 * math.pi, 16, endpoint=False) + 0.1


# Directions 1e-1 ... 1e-7 rad from -Z: finite, in the disk up to DISK_SLACK, on the circle of
# radius cos(phi/2) (phi = the angle from -Z) and at the input's azimuth, both within 8 EPS.
# Why 8 EPS on the radius: the error of p = z + 1 is absolute (<= EPS/2 after the rounded
# normalisation) but enters r^2 only through p^2/(x^2+y^2) ~ phi^2/4, i.e. <= EPS/2 on r^2,
# plus the DISK_SLACK roundings (measured <= 2.3 EPS). Why 8 EPS on the azimuth: x and y carry
# EPS/2 relative each and u, v one absolute rounding near radius 1 (measured <= 2 EPS).
@pytest.mark.parametrize("k", range(1, 8))
@pytest.mark.parametrize("dtype", DTYPES)
def test_directions_next_to_the_back_stay_finite_and_in_the_disk(dtype, k):
    phi = 10.0**-k
    r = np.stack(
        [
            np.sin(phi) * np.cos(AZIMUTHS),
            np.sin(phi) * np.sin(AZIMUTHS),
            np.full_like(AZIMUTHS, -np.cos(phi)),
        ],
        axis=-1,
    ).astype(dtype)
    uv = sm.sphere_uv(r)
    assert np.isfinite(uv).all()
    r2 = disk_r2(uv)
    assert r2.max() <= 1 + DISK_SLACK[dtype], f"outside the disk by {r2.max() - 1:.2e}"
    r64 = r.astype(np.float64)  # the direction actually given, after the cast
    want_r2 = np.cos(angle(r64, MINUS_Z) / 2) ** 2
    np.testing.assert_allclose(r2, want_r2, rtol=0, atol=8 * EPS[dtype])
    st = 2.0 * uv.astype(np.float64) - 1.0
    dazi = np.angle(
        np.exp(1j * (np.arctan2(st[:, 1], st[:, 0]) - np.arctan2(r64[:, 1], r64[:, 0])))
    )
    assert np.abs(dazi).max() <= 8 * EPS[dtype], f"azimuth lost: {np.abs(dazi).max():.2e} rad"


GRAZING_AZIMUTHS = np.linspace(0.0, 2 * math.pi, 64, endpoint=False)
# Normal z components 2^-k and 1.5 * 2^-k: exact powers of two round cleanly, 1.5 * 2^-k does
# not, which is what pushes the shortcut outside the disk.
GRAZING = [(k, f) for f in (1.0, 1.5) for k in range(1, 25)]


def grazing_reflections(k: int, f: float) -> np.ndarray:
    """R = reflect(V, N) in float32 for V = (0,0,-1) and unit normals with z = f 2^-k at 64
    azimuths: R is within ~2 f 2^-k rad of -Z (Rz = -1 + 2 Nz^2 rounds to -1 for small Nz)."""
    n = np.stack(
        [
            np.cos(GRAZING_AZIMUTHS),
            np.sin(GRAZING_AZIMUTHS),
            np.full_like(GRAZING_AZIMUTHS, f * 2.0**-k),
        ],
        axis=-1,
    )
    n = (n / np.linalg.norm(n, axis=-1, keepdims=True)).astype(np.float32)
    v = np.broadcast_to(np.array([0.0, 0.0, -1.0], np.float32), n.shape).copy()
    r = sm.reflect(v, n)
    assert r.dtype == np.float32
    return r


def shortcut_uv(r: np.ndarray) -> np.ndarray:
    """The matcap-shader shortcut m = 2 sqrt(2) sqrt(Rz + 1), in numpy float32."""
    r = r.astype(np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        m = np.float32(2 * math.sqrt(2)) * np.sqrt(r[:, 2] + np.float32(1))
        u = r[:, 0] / m + np.float32(0.5)
        v = r[:, 1] / m + np.float32(0.5)
    return np.stack([u, v], axis=-1)


def bad_uv(uv: np.ndarray) -> np.ndarray:
    """Per row: non-finite, or outside the disk by more than float32 rounding."""
    with np.errstate(invalid="ignore"):
        return ~np.isfinite(uv).all(axis=-1) | ~(disk_r2(uv) <= 1 + DISK_SLACK[np.float32])


@pytest.mark.parametrize(("k", "f"), GRAZING)
def test_grazing_normals_give_finite_in_disk_uv(k, f):
    uv = sm.sphere_uv(grazing_reflections(k, f))
    assert uv.dtype == np.float32
    bad = bad_uv(uv)
    assert not bad.any(), (
        f"Nz = {f}*2^-{k}: {bad.sum()} of 64 bad, worst r^2 - 1 = {disk_r2(uv).max() - 1:.2e}"
    )


def test_the_shortcut_m_fails_where_the_three_term_form_does_not():
    """Documents why the core uses m = 2 sqrt(Rx^2 + Ry^2 + (Rz+1)^2): on the same grazing
    float32 reflections the shortcut 2 sqrt(2) sqrt(Rz+1) divides by zero once Rz rounds to
    -1 (Nz < 2^-13, spec section 1) and lands outside the disk before that."""
    nonfinite, outside = [], []
    for k, f in GRAZING:
        r = grazing_reflections(k, f)
        assert not bad_uv(sm.sphere_uv(r)).any(), f"core bad at Nz = {f}*2^-{k}"
        uv = shortcut_uv(r)
        fin = np.isfinite(uv).all(axis=-1)
        if not fin.all():
            nonfinite.append((k, f))
        elif bad_uv(uv).any():
            outside.append((k, f, float(disk_r2(uv).max())))
    summary = f"shortcut non-finite at (k, f) {nonfinite}; outside the disk at {outside}"
    # Rz = -1 + 2 Nz^2 rounds to -1 when 2 Nz^2 is at most half an ulp below 1 (2^-25):
    # Nz = 2^-13 is the tie (to even: -1), Nz <= 1.5 * 2^-14 gives <= 0.5625 * 2^-25.
    must_be_nonfinite = {(k, f) for k, f in GRAZING if k >= 14} | {(13, 1.0)}
    assert must_be_nonfinite <= set(nonfinite), summary
    assert outside, "the shortcut never left the disk: " + summary


# --------------------------------------------------------------------------- 4. reflect


@pytest.mark.parametrize("lead", [(), (5,), (2, 3)], ids=str)
@pytest.mark.parametrize("dtype", DTYPES)
def test_reflect_matches_numpy(dtype, lead):
    n_rec = int(np.prod(lead, dtype=int))
    v = unit_dirs(n_rec, seed=4).reshape(*lead, 3).astype(dtype)
    n = unit_dirs(n_rec, seed=5).reshape(*lead, 3).astype(dtype)
    r = sm.reflect(v, n)
    assert r.dtype == dtype and r.shape == (*lead, 3)
    v64, n64 = v.astype(np.float64), n.astype(np.float64)
    want = v64 - 2 * np.sum(v64 * n64, axis=-1, keepdims=True) * n64
    # 8 EPS: a dot product (3 products, 2 sums) and a multiply-subtract on unit values.
    np.testing.assert_allclose(r, want, rtol=0, atol=8 * EPS[dtype])


def test_reflect_head_on_and_does_not_normalise():
    v = np.array([0.0, 0.0, -1.0])
    assert sm.reflect(v, np.array([0.0, 0.0, 1.0])).tolist() == [0.0, 0.0, 1.0]  # exact
    # Documented (src/math/reflect.rs): n is used as given. With n = 2 e_z the formula gives
    # V - 2 (V.n) n = (0, 0, -1) + 4 (0, 0, 2) = (0, 0, 7); normalising would give (0, 0, 1).
    assert sm.reflect(v, np.array([0.0, 0.0, 2.0])).tolist() == [0.0, 0.0, 7.0]


@pytest.mark.parametrize("layout", LAYOUTS)
def test_reflect_layout_does_not_matter(layout):
    v = unit_dirs(9, seed=6)
    n = unit_dirs(9, seed=7)
    np.testing.assert_array_equal(sm.reflect(layout(v), layout(n)), sm.reflect(v, n))


# --------------------------------------------------------------------------- 5. lat-long


@pytest.mark.parametrize(
    ("uv", "d"),
    [
        ((0.0, 0.5), (0, 0, -1)),  # the seam (left/right edge) is -Z
        ((0.25, 0.5), (1, 0, 0)),
        ((0.5, 0.5), (0, 0, 1)),  # the image centre is +Z
        ((0.75, 0.5), (-1, 0, 0)),
        ((0.1, 0.0), (0, 1, 0)),  # the top row is +Y, whatever u
        ((0.6, 1.0), (0, -1, 0)),  # the bottom row is -Y
    ],
)
@pytest.mark.parametrize("dtype", DTYPES)
def test_latlong_axes_follow_mitsuba(dtype, uv, d):
    got = sm.latlong_dir(np.array(uv, dtype))
    assert got.dtype == dtype
    # 4 EPS: sin/cos at multiples of pi/2 leave residues of ~1e-16 (e.g. sin(pi)), and the
    # float32 result is the float64 one rounded once.
    np.testing.assert_allclose(got, d, rtol=0, atol=4 * EPS[dtype])
    back = sm.latlong_uv(np.array(d, dtype))
    assert back.dtype == dtype
    # v everywhere; u only off the poles (there every u is the same direction).
    check = slice(None) if abs(d[1]) < 1 else slice(1, 2)
    np.testing.assert_allclose(back[check], np.array(uv)[check], rtol=0, atol=4 * EPS[dtype])


# Round trips on 1e5 random directions: u = atan2/2 pi and v = atan2/pi, then sin/cos of 2 pi u
# and pi v: each angle carries ~half an ulp of 2 pi (2 EPS) plus the rounding of u, v scaled by
# 2 pi; 16 EPS bounds the angle (measured 6.2 EPS in float64, 1.9 EPS in float32).
@pytest.mark.parametrize("dtype", DTYPES)
def test_latlong_round_trips(dtype):
    d = unit_dirs(100_000, seed=8).astype(dtype)
    uv = sm.latlong_uv(d)
    back = sm.latlong_dir(uv)
    assert back.dtype == dtype
    err = angle(back, d).max()
    assert err <= 16 * EPS[dtype], f"dir -> uv -> dir worst {err:.2e} rad"
    # uv -> dir -> uv away from the poles (v in [0.01, 0.99]), u compared modulo 1.
    rng = np.random.default_rng(9)
    uv0 = np.stack([rng.uniform(0, 1, 10_000), rng.uniform(0.01, 0.99, 10_000)], -1)
    uv0 = uv0.astype(dtype)
    du = sm.latlong_uv(sm.latlong_dir(uv0)).astype(np.float64) - uv0
    du[:, 0] = (du[:, 0] + 0.5) % 1.0 - 0.5
    assert np.abs(du).max() <= 16 * EPS[dtype], f"uv -> dir -> uv worst {np.abs(du).max():.2e}"


@pytest.mark.parametrize("dtype", [pytest.param(np.float32), pytest.param(np.float64)])
def test_latlong_u_stays_in_the_half_open_unit_interval(dtype):
    # Directions just clockwise of the seam (-Z) have u = 1 - tiny, which must wrap to [0, 1)
    # in the output precision (src/envmap/param/latlong_mitsuba.rs documents u in [0, 1)).
    d = np.array([[-1e-9, 0.0, -1.0], [-1e-20, 0.3, -1.0], [-1e-4, -0.2, -1.0]], dtype)
    u = sm.latlong_uv(d)[:, 0]
    assert ((u >= 0) & (u < 1)).all(), f"u = {u.tolist()}"


# --------------------------------------------------------------------------- 6. lat-long pixels

RAMP_W, RAMP_H = 16, 9


def column_row_ramp(dtype=np.float32) -> np.ndarray:
    """(H, W, 2): channel 0 is the column index, channel 1 the row index."""
    img = np.zeros((RAMP_H, RAMP_W, 2), dtype)
    img[..., 0] = np.arange(RAMP_W)[None, :]
    img[..., 1] = np.arange(RAMP_H)[:, None]
    return img


W_, H1 = RAMP_W, RAMP_H - 1


# Mitsuba's rule: x = u W - 1/2 (texel-centred, periodic), y = v (H - 1) (align-corners,
# clamped). Expected (column value, row value) worked out by hand from that rule.
@pytest.mark.parametrize(
    ("u", "v", "col", "row"),
    [
        ((3 + 0.5) / W_, 4 / H1, 3.0, 4.0),  # the centre of column 3 on row 4 exactly
        ((W_ - 0.5) / W_, 0.5, W_ - 1.0, 4.0),  # the centre of the last column
        (1 / W_, 0.5, 0.5, 4.0),  # x = 0.5: halfway between columns 0 and 1
        (0.0, 0.5, (W_ - 1) / 2, 4.0),  # the seam, x = -1/2: last and first, 1/2 each
        (0.25 / W_, 0.5, 0.25 * (W_ - 1), 4.0),  # x = -1/4: 1/4 last column + 3/4 first
        (0.3, 0.5, 0.3 * W_ - 0.5, 4.0),  # x = 4.3
        (0.5, 0.0, (W_ - 1) / 2, 0.0),  # v = 0 is row 0 exactly (+Y)
        (0.5, 1.0, (W_ - 1) / 2, H1),  # v = 1 is the last row exactly (-Y)
        (0.5, 2.5 / H1, (W_ - 1) / 2, 2.5),  # align-corners: rows 2 and 3 blended 1/2 each
        (0.5, 0.3, (W_ - 1) / 2, 0.3 * H1),  # y = 2.4 (texel-centred would be 0.3 H - 1/2)
    ],
)
@pytest.mark.parametrize("dtype", DTYPES)
def test_latlong_lookup_pixel_rule(dtype, u, v, col, row):
    d = sm.latlong_dir(np.array([u, v], np.float64))
    got = sm.latlong_lookup(column_row_ramp(dtype), d)
    assert got.dtype == np.float32 and got.shape == (2,)
    # 4 ulps at 16 (the largest value): the float32 result, with bilinear weights exact up to
    # the float64 trig round trip (~1e-15 relative).
    np.testing.assert_allclose(got, [col, row], rtol=0, atol=4 * EPS[np.float32] * RAMP_W)


def test_latlong_lookup_shapes_and_direction_scale():
    env = column_row_ramp()
    d = unit_dirs(6, seed=10).reshape(2, 3, 3)
    out = sm.latlong_lookup(env, d)
    assert out.shape == (2, 3, 2) and out.dtype == np.float32
    # Directions are normalised (src/math/direction.rs): scale does not matter, bit-exactly for
    # powers of two.
    np.testing.assert_array_equal(sm.latlong_lookup(env, 4.0 * d), out)
    np.testing.assert_array_equal(
        sm.latlong_lookup(env, d.astype(np.float32)),
        sm.latlong_lookup(env, d.astype(np.float32).astype(np.float64)),
    )


@pytest.mark.parametrize("layout", LAYOUTS)
def test_image_layout_does_not_matter(layout):
    env = direction_env(32, 16)
    d = unit_dirs(50, seed=11)
    want = sm.latlong_lookup(env, d)
    view = layout(env)
    np.testing.assert_array_equal(view, env)
    np.testing.assert_array_equal(sm.latlong_lookup(view, d), want)
    np.testing.assert_array_equal(
        sm.latlong_to_spheremap(view, 16, samples=1), sm.latlong_to_spheremap(env, 16, samples=1)
    )


# --------------------------------------------------------------------------- 7. sphere maps


@pytest.mark.parametrize("samples", [1, 3])
@pytest.mark.parametrize(
    "view",
    [None, np.array(sm.camera_frame((3.0, 2.0, 4.0), (0.0, 0.0, 0.0)))],
    ids=["identity", "rotated"],
)
@pytest.mark.parametrize("dtype", DTYPES)
def test_constant_environment_gives_a_constant_map(dtype, view, samples):
    c = np.array([0.25, 1.5, 3.0])
    env = np.broadcast_to(c, (8, 16, 3)).astype(dtype)
    m = sm.latlong_to_spheremap(env, 32, samples=samples, view=view)
    assert m.dtype == np.float32 and m.shape == (32, 32, 3)
    # Exact, inside the disk and out: a mean of equal float32 values accumulated in float64 is
    # off by ~1e-16 relative, 2^29 times below float32's half-ulp, so it rounds back exactly.
    np.testing.assert_array_equal(m, np.broadcast_to(c, m.shape).astype(np.float32))


def test_map_texels_show_the_direction_their_centre_shows():
    """With one sample per texel, texel (row j, col i) of an N x N map holds the env at
    sphere_dir(u, v) with u = (i + 1/2)/N and v = 1 - (j + 1/2)/N: row 0 is the top."""
    n = 64
    env = direction_env()
    m = sm.latlong_to_spheremap(env, n, samples=1)
    uv = texel_centre_uv(n)
    inside = disk_r2(uv) <= 1.0
    want = 0.5 + 0.5 * sm.sphere_dir(uv)
    err = np.abs(m - want).max(axis=-1)[inside].max()
    tol = env_bilinear_bound(*env.shape[1::-1])
    assert err <= tol, f"texel vs 1/2 + 1/2 d(texel centre): {err:.2e} > {tol:.2e}"
    # Spelled out: the brightest green (1/2 + 1/2 y) down the centre column is +Y, in the top
    # rows, at row (1 - v(+Y)) N - 1/2 = (1/2 - sqrt(2)/4) N - 1/2 = 8.9 (v grows upwards);
    # the darkest is -Y, mirrored into the bottom rows. (The rows above +Y show the back
    # hemisphere.) 1 row: the texel nearest the exact position either side.
    green = m[:, n // 2, 1]
    row_up = (0.5 - math.sqrt(2) / 4) * n - 0.5
    assert abs(int(np.argmax(green)) - row_up) <= 1, green
    assert abs(int(np.argmin(green)) - (n - 1 - row_up)) <= 1, green


def test_spheremap_lookup_pixel_rule():
    """Lookup is texel-centred and clamped on both axes: x = u N - 1/2, y = (1 - v) N - 1/2."""
    n = 8
    smap = np.zeros((n, n, 2), np.float32)
    smap[..., 0] = np.arange(n)[None, :]  # value = column
    smap[..., 1] = np.arange(n)[:, None]  # value = row
    uv = texel_centre_uv(n)
    inside = disk_r2(uv) < 1.0
    r = sm.sphere_dir(uv[inside])
    got = sm.spheremap_lookup(smap, r)
    jj, ii = np.nonzero(inside)
    # 1e-5: the sphere_dir -> sphere_uv round trip moves uv by ~1e-15 (x 8 texels), far below
    # the float32 result's rounding (<= 4e-7 at 7); 1e-5 is ~25 ulps at 7.
    np.testing.assert_allclose(got, np.stack([ii, jj], -1), rtol=0, atol=1e-5)
    # The back direction (u, v) = (0.5, 0): x = 3.5 between columns 3 and 4, y = N - 1/2
    # clamped to the bottom row; +Y reads the upper half, -Y the lower half.
    np.testing.assert_allclose(sm.spheremap_lookup(smap, MINUS_Z), [3.5, n - 1], atol=1e-6)
    up, down = sm.spheremap_lookup(smap, np.array([[0.0, 0.7, 0.7], [0.0, -0.7, 0.7]]))
    assert up[1] < n / 2 - 1 and down[1] > n / 2


def _front_directions(n: int, seed: int) -> np.ndarray:
    """Eye-space directions at least 90 deg from -Z (disk radius <= 1/sqrt(2))."""
    d = unit_dirs(n, seed)
    return d[d[:, 2] >= 0.0]


def map_lookup_tolerance(n: int, env: np.ndarray) -> float:
    """For |lookup - (1/2 + 1/2 R)| with R in the front hemisphere of an n x n map: one tenth of
    the colour change across one texel where texels are largest there (radius 1/sqrt(2):
    radial stretch 2/sqrt(1 - 1/2) rad per unit s, texel 2/n in s, colour 1/2 per rad, i.e.
    2 sqrt(2)/n), plus the env's own bilinear error. Bilinear reconstruction of a smooth
    signal is second order, so the error sits well below a texel step (measured 0.10-0.21 of
    this tolerance at n = 64 and 128, all views below), while a map misregistered by half a
    texel measured 5x over it, and a vertically flipped one 200x."""
    return 0.1 * 2 * math.sqrt(2) / n + env_bilinear_bound(env.shape[1], env.shape[0])


@pytest.mark.parametrize("n", [64, 128])
def test_direction_encoding_map_returns_its_direction(n):
    env = direction_env()
    m = sm.latlong_to_spheremap(env, n, samples=2)
    r = _front_directions(20_000, seed=12)
    got = sm.spheremap_lookup(m, r)
    assert got.dtype == np.float32 and got.shape == r.shape
    err = np.abs(got - (0.5 + 0.5 * r)).max()
    tol = map_lookup_tolerance(n, env)
    assert err <= tol, f"N={n}: worst |lookup(R) - (1/2 + R/2)| = {err:.2e} > {tol:.2e}"


CAMERAS = [
    ((0.0, 0.0, 5.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)),  # identity frame
    ((-5.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)),  # looking down +X
    ((3.0, 2.0, 4.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    ((0.0, 4.0, 0.5), (0.0, 0.0, 0.0), (0.0, 0.0, -1.0)),  # from above, up = -Z
]


@pytest.mark.parametrize(("origin", "target", "up"), CAMERAS)
def test_camera_frame_is_the_look_at_rotation(origin, target, up):
    f = np.array(sm.camera_frame(origin, target, up))
    assert f.shape == (3, 3)
    # 1e-14: products of float64 unit vectors.
    np.testing.assert_allclose(f.T @ f, np.eye(3), atol=1e-14)
    assert abs(np.linalg.det(f) - 1) < 1e-14
    fwd = np.subtract(target, origin) / np.linalg.norm(np.subtract(target, origin))
    np.testing.assert_allclose(f[:, 2], -fwd, atol=1e-14)  # eye +Z points at the viewer
    assert f[:, 1] @ np.array(up) > 0  # eye +Y is on the side of `up`
    right = np.cross(fwd, up)
    np.testing.assert_allclose(f[:, 0], right / np.linalg.norm(right), atol=1e-14)


@pytest.mark.parametrize(("origin", "target", "up"), CAMERAS)
def test_view_rotation_rotates_the_map(origin, target, up):
    n = 64
    env = direction_env()
    view = np.array(sm.camera_frame(origin, target, up))
    m = sm.latlong_to_spheremap(env, n, samples=2, view=view)
    r_eye = _front_directions(5000, seed=13)
    want = 0.5 + 0.5 * r_eye @ view.T  # the world direction view @ R_eye
    err = np.abs(sm.spheremap_lookup(m, r_eye) - want).max()
    tol = map_lookup_tolerance(n, env)
    assert err <= tol, f"view {view.tolist()}: {err:.2e} > {tol:.2e}"


def _no_sample_in_disk(n: int, k: int) -> np.ndarray:
    """Texels none of whose k x k stratified sample points is in the closed disk, computed
    with the same float64 operations as src/envmap/convert/resample.rs and
    src/envmap/param/sphere_gl.rs."""
    off = (np.arange(k) + 0.5) / k
    jj, ii = np.mgrid[0:n, 0:n]
    any_in = np.zeros((n, n), bool)
    for fy in off:
        for fx in off:
            s = 2.0 * ((ii + fx) / n) - 1.0
            t = 2.0 * (1.0 - (jj + fy) / n) - 1.0
            any_in |= s * s + t * t <= 1.0
    return ~any_in


@pytest.mark.parametrize("samples", [1, 2, 4])
@pytest.mark.parametrize(("origin", "target", "up"), CAMERAS[1:3])
def test_texels_outside_the_disk_hold_the_back_colour(origin, target, up, samples):
    n = 32
    env = direction_env(64, 32)
    view = np.array(sm.camera_frame(origin, target, up))
    m = sm.latlong_to_spheremap(env, n, samples=samples, view=view)
    back = sm.latlong_lookup(env, view @ MINUS_Z)  # world direction of eye -Z
    outside = _no_sample_in_disk(n, samples)
    assert outside[0, 0] and not outside[n // 2, n // 2] and outside.sum() > 0.1 * n * n
    # Exact: those texels are a copy of one lookup (src/envmap/convert/resample.rs).
    np.testing.assert_array_equal(m[outside], np.broadcast_to(back, m[outside].shape))
    # Not vacuous: the identity map's back colour (world -Z) differs from this view's.
    assert np.abs(back - sm.latlong_lookup(env, MINUS_Z)).max() > 0.1


def test_rim_texels_average_their_in_disk_samples_only():
    n, k = 16, 4
    env = direction_env(64, 32)
    m = sm.latlong_to_spheremap(env, n, samples=k)
    off = (np.arange(k) + 0.5) / k
    checked = 0
    for j, i in np.ndindex(n, n):
        uv = np.array([[(i + fx) / n, 1.0 - (j + fy) / n] for fy in off for fx in off])
        inside = disk_r2(uv) <= 1.0
        if inside.all() or not inside.any():
            continue  # not straddling the rim
        vals = sm.latlong_lookup(env, sm.sphere_dir(uv[inside])).astype(np.float64)
        want = np.float32(vals.mean(axis=0))
        # 1 float32 ulp of values <= 1: float64 sums in another order round the same way
        # except at a tie.
        np.testing.assert_allclose(m[j, i], want, rtol=0, atol=EPS[np.float32], err_msg=f"{j, i}")
        checked += 1
    # The rim circle, 16 pi = 50 texels long, straddles ~45 texels of a 16x16 map.
    assert checked >= 2 * n, checked


def test_spheremap_lookup_shapes_and_dtypes():
    smap = sm.latlong_to_spheremap(direction_env(32, 16), 16, samples=1)
    for r in (np.array([0.0, 0.0, 1.0]), unit_dirs(12, seed=14).reshape(3, 4, 3)):
        for dt in DTYPES:
            out = sm.spheremap_lookup(smap, r.astype(dt))
            assert out.dtype == np.float32 and out.shape == (*r.shape[:-1], 3)
    # A float64 map is the same map.
    r = unit_dirs(20, seed=15)
    np.testing.assert_array_equal(
        sm.spheremap_lookup(smap.astype(np.float64), r), sm.spheremap_lookup(smap, r)
    )


# --------------------------------------------------------------------------- 8. mirror sphere


@pytest.mark.parametrize("mode", ["exact", "spheremap"])
def test_constant_environment_renders_exactly_constant(mode):
    c = np.array([0.25, 1.5, 3.0], np.float32)
    env = np.broadcast_to(c, (16, 32, 3)).copy()
    kw = {}
    if mode == "spheremap":
        kw = {"smap": sm.latlong_to_spheremap(env, 32, samples=2)}
    img, mask = sm.render_mirror_sphere(
        env, origin=(3.0, 2.0, 4.0), target=(0.0, 0.0, 0.0), width=40, height=30, mode=mode, **kw
    )
    assert img.shape == (30, 40, 3) and img.dtype == np.float32
    assert mask.shape == (30, 40) and mask.dtype == np.bool_
    assert 0 < mask.sum() < mask.size  # the sphere and the background both appear
    # Exact everywhere (sphere and background): bilinear weights summing to 1 in float64 on
    # equal float32 values round back to the value.
    np.testing.assert_array_equal(img, np.broadcast_to(c, img.shape))


@pytest.mark.parametrize(
    ("dist", "radius", "fov", "width", "height"),
    [(5.0, 1.0, 30.0, 96, 96), (8.0, 1.5, 40.0, 96, 64), (3.0, 1.0, 60.0, 64, 80)],
)
def test_mask_area_matches_the_analytic_disk(dist, radius, fov, width, height):
    env = np.full((8, 16, 3), 0.5, np.float32)
    _, mask = sm.render_mirror_sphere(
        env,
        origin=(0.0, 0.0, dist),
        target=(0.0, 0.0, 0.0),
        radius=radius,
        fov=fov,
        width=width,
        height=height,
    )
    # Head on, the silhouette cone (half-angle asin(r/D)) cuts the film in a circle of radius
    # tan(asin(r/D)) / tan(fov/2) * W/2 pixels (fov spans x; pixels are square).
    rad = math.tan(math.asin(radius / dist)) / math.tan(math.radians(fov) / 2) * width / 2
    assert rad < min(width, height) / 2  # the disk fits on the film
    # Rigorous bounds: a pixel whose centre is inside lies in the disk of radius rad + sqrt(2)/2,
    # and pixels with centres inside cover the disk of radius rad - sqrt(2)/2.
    lo = math.pi * (rad - math.sqrt(0.5)) ** 2
    hi = math.pi * (rad + math.sqrt(0.5)) ** 2
    count = int(mask.sum())
    assert lo <= count <= hi, f"{count} hit pixels, analytic disk {math.pi * rad**2:.1f}"
    # Centred: the mask is symmetric under both flips (the camera is on the axis).
    assert (mask == mask[::-1]).all() and (mask == mask[:, ::-1]).all()


@pytest.fixture(scope="module")
def courtyard() -> np.ndarray:
    # The raw file holds 12 small negative values (lossy compression): radiance handed to the
    # core as an array must be clean, so it goes through the files' policy first.
    from spheremap import panoramas

    return panoramas.clean(sm.read_exr(DATA / "courtyard.exr"), "courtyard", quiet=True)[0]


@pytest.mark.parametrize(("origin", "target", "up"), CAMERAS[2:])
def test_spheremap_mode_approaches_exact_as_the_map_grows(courtyard, origin, target, up):
    """The skeleton's key claim: with a map made for the camera frame, per-pixel sphere-map
    shading converges to the exact lookup as the map resolution grows."""
    kw = {"origin": origin, "target": target, "up": up, "width": 96, "height": 96, "fov": 30.0}
    exact, mask = sm.render_mirror_sphere(courtyard, **kw)
    view = np.array(sm.camera_frame(origin, target, up))
    rmse = []
    for n in (64, 256, 1024):
        smap = sm.latlong_to_spheremap(courtyard, n, samples=2, view=view)
        img, m2 = sm.render_mirror_sphere(courtyard, mode="spheremap", smap=smap, **kw)
        np.testing.assert_array_equal(m2, mask)
        np.testing.assert_array_equal(img[~mask], exact[~mask])  # background: the env itself
        rmse.append(float(np.sqrt(np.mean((img[mask] - exact[mask]) ** 2))))
        if n == 64:  # the default smap_view is the camera frame
            same, _ = sm.render_mirror_sphere(
                courtyard, mode="spheremap", smap=smap, smap_view=view, **kw
            )
            np.testing.assert_array_equal(same, img)
    # Each 4x finer map must cut the object RMSE by at least 1.5x. Smooth regions converge
    # at first or second order in the texel size (4x-16x per step); the courtyard's sharp HDR
    # edges are blurred over a band ~1 texel wide with O(1) error, so their RMSE goes as the
    # square root of the band width: 2x per step. Measured 2.1-3.3x per step on these views;
    # 1.5x stays below the edge-limited rate but fails for stalled convergence.
    assert rmse[0] > 1.5 * rmse[1] > 1.5**2 * rmse[2], f"object RMSE at 64/256/1024: {rmse}"


# --------------------------------------------------------------------------- 9. bad input

ENV = np.full((8, 16, 3), 0.5, np.float32)
SMAP = np.full((8, 8, 3), 0.5, np.float32)
DIRS = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
CAM = {"origin": (0.0, 0.0, 5.0), "target": (0.0, 0.0, 0.0), "width": 8, "height": 8}


def _with(a: np.ndarray, index: tuple, value: float) -> np.ndarray:
    b = np.array(a, dtype=np.float64)
    b[index] = value
    return b


def _render(**kw):
    return sm.render_mirror_sphere(ENV, **{**CAM, **kw})


# One row per case: (id, exception type, regex the message must match, the call). Kept one
# case per two lines for reading as a table.
# fmt: off
BAD_INPUT = [
    # wrong last axis
    ("uv-last-axis", ValueError, r"r must have shape \(\.\.\., 3\), got \[4, 2\]",
     lambda: sm.sphere_uv(np.zeros((4, 2)))),
    ("dir-last-axis", ValueError, r"uv must have shape \(\.\.\., 2\)",
     lambda: sm.sphere_dir(np.zeros((4, 3)))),
    ("reflect-last-axis", ValueError, r"\(\.\.\., 3\)",
     lambda: sm.reflect(np.zeros((2, 4)), np.zeros((2, 4)))),
    ("lookup-dirs-last-axis", ValueError, r"directions must have shape \(\.\.\., 3\)",
     lambda: sm.latlong_lookup(ENV, np.zeros((3, 2)))),
    ("scalar", TypeError, r"numpy\.ndarray",
     lambda: sm.sphere_uv(np.float64(1.0))),
    # dtypes and non-arrays
    ("int-dtype", TypeError, "float32 or float64, got dtype int64",
     lambda: sm.sphere_uv(np.zeros((4, 3), np.int64))),
    ("float16", TypeError, "float16",
     lambda: sm.sphere_dir(np.zeros((4, 2), np.float16))),
    ("list", TypeError, r"got list \(use numpy\.asarray\)",
     lambda: sm.sphere_uv([0.0, 0.0, 1.0])),
    ("reflect-mixed-dtypes", TypeError, "same dtype",
     lambda: sm.reflect(np.zeros((2, 3)), np.zeros((2, 3), np.float32))),
    ("reflect-shapes", ValueError, "same shape",
     lambda: sm.reflect(np.zeros((2, 3)), np.zeros((3, 3)))),
    ("img-int", TypeError, "img must be float32 or float64",
     lambda: sm.latlong_lookup(np.zeros((8, 16, 3), np.int64), DIRS)),
    ("img-list", TypeError, r"img must be a numpy\.ndarray",
     lambda: sm.latlong_lookup([[[0.5, 0.5, 0.5]]], DIRS)),
    ("dirs-list", TypeError, r"directions must be a numpy\.ndarray",
     lambda: sm.latlong_lookup(ENV, [[0.0, 0.0, 1.0]])),
    # wrong ndim / empty images
    ("img-2d", ValueError, r"\(height, width, channels\), got \[8, 16\]",
     lambda: sm.latlong_lookup(np.zeros((8, 16)), DIRS)),
    ("img-4d", ValueError, r"\(height, width, channels\)",
     lambda: sm.latlong_to_spheremap(np.zeros((1, 8, 16, 3)), 8)),
    ("smap-2d", ValueError, r"\(height, width, channels\)",
     lambda: sm.spheremap_lookup(np.zeros((8, 8)), DIRS)),
    ("img-empty", ValueError, "non-empty",
     lambda: sm.latlong_lookup(np.zeros((0, 16, 3)), DIRS)),
    ("write-exr-1-channel", ValueError, "3 channels",
     lambda: sm.write_exr("/nonexistent-dir/x.exr", SMAP[..., :1])),
    # zero / non-finite directions name the index
    ("zero-dir", ValueError, r"r\[1\] is zero or non-finite",
     lambda: sm.sphere_uv(_with(DIRS, (1,), 0.0))),
    ("nan-dir", ValueError, r"r\[2\] is zero or non-finite",
     lambda: sm.sphere_uv(_with(DIRS, (2, 0), np.nan))),
    ("inf-dir-f32", ValueError, r"r\[1\]",
     lambda: sm.sphere_uv(_with(DIRS, (1, 2), np.inf).astype(np.float32))),
    ("nan-uv", ValueError, r"uv\[1\] is non-finite",
     lambda: sm.sphere_dir(np.array([[0.5, 0.5], [np.nan, 0.5]]))),
    ("latlong-zero", ValueError, r"d\[0\] is zero",
     lambda: sm.latlong_uv(np.zeros((2, 3)))),
    ("latlong-nan-uv", ValueError, r"uv\[1\]",
     lambda: sm.latlong_dir(np.array([[0.1, 0.2], [0.0, np.nan]]))),
    ("reflect-nan", ValueError, "n has a non-finite value at element 2",
     lambda: sm.reflect(DIRS, _with(DIRS, (2, 1), np.nan))),
    ("lookup-zero-dir", ValueError, r"directions\[2\] is zero",
     lambda: sm.latlong_lookup(ENV, _with(DIRS, (2,), 0.0))),
    ("smap-lookup-nan-dir", ValueError, r"directions\[0\]",
     lambda: sm.spheremap_lookup(SMAP, _with(DIRS, (0, 1), np.nan))),
    # non-finite pixels name row and column
    ("env-nan-pixel", ValueError, r"img has a non-finite pixel at \(row 5, col 7\)",
     lambda: sm.latlong_lookup(_with(ENV, (5, 7, 1), np.nan), DIRS)),
    ("env-inf-pixel-to-map", ValueError, r"row 2, col 11",
     lambda: sm.latlong_to_spheremap(_with(ENV, (2, 11, 0), np.inf), 8)),
    ("render-env-nan", ValueError, r"env has a non-finite pixel at \(row 0, col 3\)",
     lambda: sm.render_mirror_sphere(_with(ENV, (0, 3, 2), np.nan), **CAM)),
    ("smap-nan", ValueError, r"smap has a non-finite pixel at \(row 6, col 1\)",
     lambda: sm.spheremap_lookup(_with(SMAP, (6, 1, 0), np.nan), DIRS)),
    ("write-exr-nan", ValueError, r"row 1, col 2",
     lambda: sm.write_exr("/nonexistent-dir/x.exr", _with(SMAP, (1, 2, 0), np.nan))),
    # sizes
    ("size-0", ValueError, "size=0",
     lambda: sm.latlong_to_spheremap(ENV, 0)),
    ("size-negative", ValueError, "size=-4",
     lambda: sm.latlong_to_spheremap(ENV, -4)),
    ("size-absurd", MemoryError, "exceeds the limit of 16384",
     lambda: sm.latlong_to_spheremap(ENV, 1 << 20)),
    # 16384^2 x 5 float32 is 5 GiB: within the per-side limit, over the 4 GiB byte guard
    ("size-over-byte-guard", MemoryError, "MiB guard",
     lambda: sm.latlong_to_spheremap(np.zeros((4, 8, 5), np.float32), 16384)),
    ("size-float", TypeError, "integer",
     lambda: sm.latlong_to_spheremap(ENV, 16.0)),
    ("samples-0", ValueError, "samples=0",
     lambda: sm.latlong_to_spheremap(ENV, 8, samples=0)),
    ("samples-65", ValueError, r"1\.\.=64, got 65",
     lambda: sm.latlong_to_spheremap(ENV, 8, samples=65)),
    ("samples-float", TypeError, "integer",
     lambda: sm.latlong_to_spheremap(ENV, 8, samples=2.0)),
    ("render-width-0", ValueError, "must be positive, got 0x8",
     lambda: _render(width=0)),
    ("render-height-negative", ValueError, "got 8x-3",
     lambda: _render(height=-3)),
    ("render-width-absurd", MemoryError, "exceeds the limit",
     lambda: _render(width=1 << 20)),
    ("render-width-float", TypeError, "integer",
     lambda: _render(width=8.0)),
    # sphere maps must be square, views rotations
    ("smap-non-square", ValueError, "smap must be square",
     lambda: sm.spheremap_lookup(np.zeros((8, 16, 3)), DIRS)),
    ("render-smap-non-square", ValueError, "square",
     lambda: _render(mode="spheremap", smap=np.zeros((4, 8, 3)))),
    ("render-smap-channels", ValueError, "1 channels, environment 3",
     lambda: _render(mode="spheremap", smap=np.zeros((4, 4, 1)))),
    ("view-scaled", ValueError, "view is not a rotation",
     lambda: sm.latlong_to_spheremap(ENV, 8, view=2 * np.eye(3))),
    ("view-reflection", ValueError, r"not a rotation.*det = -1",
     lambda: sm.latlong_to_spheremap(ENV, 8, view=np.diag([1.0, 1.0, -1.0]))),
    ("view-sheared", ValueError, "not a rotation",
     lambda: sm.latlong_to_spheremap(ENV, 8, view=_with(np.eye(3), (0, 1), 1e-4))),
    ("view-shape", TypeError, "3x3",
     lambda: sm.latlong_to_spheremap(ENV, 8, view=np.eye(4))),
    pytest.param("view-nan", ValueError, "not a rotation",
                 lambda: sm.latlong_to_spheremap(ENV, 8, view=_with(np.eye(3), (0, 1), np.nan))),
    pytest.param("view-all-nan", ValueError, "not a rotation",
                 lambda: sm.latlong_to_spheremap(ENV, 8, view=np.full((3, 3), np.nan))),
    pytest.param("smap-view-nan", ValueError, "not a rotation",
                 lambda: _render(mode="spheremap", smap=SMAP,
                                 smap_view=_with(np.eye(3), (2, 2), np.nan))),
    ("smap-view-scaled", ValueError, "smap_view is not a rotation",
     lambda: _render(mode="spheremap", smap=SMAP, smap_view=3 * np.eye(3))),
    # cameras
    ("camera-inside", ValueError, "inside the mirror sphere",
     lambda: _render(origin=(0.0, 0.0, 0.5), target=(0.0, 0.0, -1.0))),
    ("camera-on-surface", ValueError, "inside the mirror sphere",
     lambda: _render(origin=(0.0, 0.0, 1.0))),
    ("up-parallel", ValueError, "parallel to the view direction",
     lambda: _render(origin=(0.0, 5.0, 0.0))),
    ("up-zero", ValueError, "zero or parallel",
     lambda: _render(up=(0.0, 0.0, 0.0))),
    ("camera-frame-up-parallel", ValueError, "parallel",
     lambda: sm.camera_frame((0.0, -5.0, 0.0), (0.0, 0.0, 0.0))),
    ("target-is-origin", ValueError, "target coincides with origin",
     lambda: _render(target=(0.0, 0.0, 5.0))),
    ("origin-nan", ValueError, "must be finite",
     lambda: _render(origin=(0.0, np.nan, 5.0))),
    ("fov-0", ValueError, r"fov must be in \(0, 180\) degrees, got 0",
     lambda: _render(fov=0.0)),
    ("fov-180", ValueError, "got 180",
     lambda: _render(fov=180.0)),
    ("fov-negative", ValueError, "got -10",
     lambda: _render(fov=-10.0)),
    ("fov-nan", ValueError, "got NaN",
     lambda: _render(fov=float("nan"))),
    ("radius-0", ValueError, "radius must be positive",
     lambda: _render(radius=0.0)),
    ("radius-inf", ValueError, "radius must be positive and finite",
     lambda: _render(radius=float("inf"))),
    # modes
    ("mode-typo", ValueError, r"mode must be 'exact' or 'spheremap', got \"spheremp\"",
     lambda: _render(mode="spheremp")),
    ("spheremap-without-smap", ValueError, "needs smap",
     lambda: _render(mode="spheremap")),
    ("exact-with-smap", ValueError, "only used with mode='spheremap'",
     lambda: _render(smap=SMAP)),
    # files
    ("read-missing", FileNotFoundError, r"file not found: .*none\.exr",
     lambda: sm.read_exr("/nonexistent-dir/none.exr")),
    ("write-into-missing-dir", OSError, "nonexistent-dir",
     lambda: sm.write_exr("/nonexistent-dir/x.exr", SMAP)),
    ("png-exposure-nan", ValueError, "exposure must be finite",
     lambda: sm.write_png("/nonexistent-dir/x.png", SMAP, exposure=np.nan)),
]
# fmt: on


def _named(case) -> object:
    """(name, exc, match, call) -> pytest.param(exc, match, call, id=name), keeping marks."""
    name, *rest = case.values if hasattr(case, "values") else case
    return pytest.param(*rest, id=name, marks=getattr(case, "marks", ()))


@pytest.mark.parametrize(("exc", "match", "call"), [_named(c) for c in BAD_INPUT])
def test_bad_input_raises_a_clear_python_exception(exc, match, call):
    # RuntimeError (a caught panic) and PanicException (BaseException) are not subclasses of
    # any expected type here, so they fail the test rather than satisfy it.
    assert not issubclass(exc, RuntimeError)
    with pytest.raises(exc, match=match):
        call()


def test_bad_file_error_is_a_value_error():
    assert issubclass(sm.BadFileError, ValueError)
    assert issubclass(sm.UnsupportedFormatError, ValueError)


# --------------------------------------------------------------------------- EXR files


def _exr_payload() -> np.ndarray:
    rng = np.random.default_rng(16)
    img = (rng.normal(size=(37, 53, 3)) * 10).astype(np.float32)
    img[0, 0] = [-0.0, 1e-40, 3e38]  # signed zero, a subnormal, near float32's max
    img[1, 1] = [-1e-30, 65504.0, np.float32(np.pi)]
    return img


def test_write_exr_is_atomic_and_reads_back_bit_exactly(tmp_path):
    img = _exr_payload()
    path = tmp_path / "out.exr"
    sm.write_exr(path, img)
    assert sorted(os.listdir(tmp_path)) == ["out.exr"], "a temporary file was left behind"
    back = sm.read_exr(path)
    assert back.dtype == np.float32 and back.shape == img.shape and back.flags.c_contiguous
    np.testing.assert_array_equal(back.view(np.uint32), img.view(np.uint32))  # bit-exact
    # Overwriting in place, from float64 (converted once to float32), str path.
    sm.write_exr(str(path), img[::-1].astype(np.float64))
    assert sorted(os.listdir(tmp_path)) == ["out.exr"]
    np.testing.assert_array_equal(sm.read_exr(path).view(np.uint32), img[::-1].view(np.uint32))


def test_failed_write_leaves_no_temporary(tmp_path):
    target = tmp_path / "taken.exr"
    target.mkdir()  # the rename onto a directory fails after the temporary is written
    with pytest.raises(OSError):
        sm.write_exr(target, _exr_payload())
    assert sorted(os.listdir(tmp_path)) == ["taken.exr"]
    assert target.is_dir() and not any(target.iterdir())


@pytest.mark.parametrize("layout", LAYOUTS)
def test_write_exr_layout_does_not_matter(tmp_path, layout):
    img = _exr_payload()
    sm.write_exr(tmp_path / "a.exr", layout(img))
    np.testing.assert_array_equal(sm.read_exr(tmp_path / "a.exr"), img)


@pytest.mark.parametrize("keep", [0, 4, 40, 300, 0.5, -1])
def test_truncated_exr_is_a_bad_file(tmp_path, keep):
    whole = tmp_path / "whole.exr"
    sm.write_exr(whole, _exr_payload())
    data = whole.read_bytes()
    n = int(len(data) * keep) if isinstance(keep, float) else keep % len(data)
    cut = tmp_path / "cut.exr"
    shutil.copyfile(whole, cut)
    with open(cut, "r+b") as fh:
        fh.truncate(n)
    assert cut.stat().st_size == n < len(data)
    with pytest.raises(sm.BadFileError, match=r"cut\.exr"):
        sm.read_exr(cut)


@pytest.fixture(scope="module")
def matcap_dwa() -> Path:
    return MATCAP


@pytest.fixture(scope="module")
def matcap(matcap_dwa, tmp_path_factory) -> Path:
    """The real matcap re-saved with ZIP compression (channels and half floats kept): the
    shared file is DWAA-compressed, which the Rust reader refuses on purpose."""
    oiio = pytest.importorskip("OpenImageIO")
    out = tmp_path_factory.mktemp("matcap") / "fullmetal_zip.exr"
    buf = oiio.ImageBuf(str(matcap_dwa))
    spec = buf.spec()
    spec.attribute("compression", "zip")
    o = oiio.ImageOutput.create(str(out))
    assert o.open(str(out), spec), o.geterror()
    assert o.write_image(buf.get_pixels(oiio.HALF)), o.geterror()
    o.close()
    return out


def test_read_exr_refuses_dwa_and_environments_read_falls_back_to_openimageio(matcap_dwa, matcap):
    with pytest.raises(
        sm.UnsupportedFormatError, match=r"dwaa compression is not read here.*OpenImageIO"
    ):
        sm.read_exr(matcap_dwa, layer="specular")
    via_oiio = imageio.read_image(matcap_dwa, layer="specular")
    # Bit-exact: the ZIP copy holds OpenEXR's own decode of the same half-float values.
    np.testing.assert_array_equal(via_oiio, sm.read_exr(matcap, layer="specular"))
    with pytest.raises(sm.BadFileError, match=r"no channels nope\.R.*specular\.R"):
        imageio.read_image(matcap_dwa, layer="nope")


def test_read_exr_layers_of_the_two_layer_matcap(matcap):
    spec = sm.read_exr(matcap, layer="specular")
    diff = sm.read_exr(matcap, layer="diffuse")
    for img in (spec, diff):
        assert img.dtype == np.float32 and img.ndim == 3 and img.shape[2] == 3
        assert np.isfinite(img).all()
    assert spec.shape == diff.shape
    assert not np.array_equal(spec, diff), "the layers are different pictures"


@pytest.mark.parametrize(
    ("layer", "match"),
    [
        # A missing layer names what the file does have.
        (
            "nope",
            r"no channels nope\.R, nope\.G, nope\.B \(the file has: .*diffuse\.R.*specular\.R",
        ),
        # No layer asks for plain R, G, B, which this file does not have.
        (None, r"no channels R, G, B \(the file has: .*specular\.G"),
    ],
)
def test_read_exr_missing_layer_is_a_bad_file_naming_the_channels(matcap, layer, match):
    with pytest.raises(sm.BadFileError, match=match):
        sm.read_exr(matcap, layer=layer)
