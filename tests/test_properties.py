"""Property-based tests (hypothesis) over the whole input space of the direction functions,
the singular back direction included: no NaN or Inf out for any finite, non-zero input;
sphere-map coordinates always inside the disk; round trips wherever they are defined."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

import spheremap as sm

# Components across the whole finite float32 range, with the special values that matter:
# signed zeros, the tiniest subnormal, and values near the overflow edge.
F32 = st.floats(allow_nan=False, allow_infinity=False, width=32)
F64 = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e300, max_value=1e300)
# Examples per property, seeding and the example database: the profiles in conftest.py.


def _nonzero(v) -> bool:
    return any(c != 0 for c in v)


@given(st.tuples(F32, F32, F32).filter(_nonzero))
def test_sphere_uv_float32_is_finite_and_in_the_disk(v):
    uv = sm.sphere_uv(np.array(v, np.float32))
    assert np.isfinite(uv).all()
    s, t = 2 * float(uv[0]) - 1, 2 * float(uv[1]) - 1
    # 1e-6: s and t are each within a few float32 roundings of the unit disk (see
    # DISK_SLACK in test_core.py for the derivation).
    assert s * s + t * t <= 1 + 1e-6


@given(st.tuples(F64, F64, F64).filter(_nonzero))
def test_sphere_uv_float64_round_trips_to_the_input_direction(v):
    d = np.array(v, np.float64)
    uv = sm.sphere_uv(d)
    assert np.isfinite(uv).all()
    back = sm.sphere_dir(uv)
    assert np.isfinite(back).all()
    assert abs(np.linalg.norm(back) - 1) < 1e-12  # a unit vector up to f64 rounding
    n = d / np.linalg.norm(d / np.abs(d).max()) / np.abs(d).max()
    # Away from the back direction the round trip is exact to f64 level; within 1e-6 rad of
    # -Z one f64 ulp of uv spans up to ~1e-8 rad (the rim stretch), so only check beyond.
    if n[2] > -1 + 1e-12:
        cross = np.linalg.norm(np.cross(back, n))
        angle = np.arctan2(cross, back @ n)
        limit = 1e-9 if n[2] < -1 + 1e-6 else 1e-12 / max(1e-4, 1 + n[2]) ** 0.5
        assert angle <= max(limit, 1e-12), (n, angle)


@given(st.tuples(F32, F32))
def test_sphere_dir_is_finite_and_unit_for_any_uv(uv):
    d = sm.sphere_dir(np.array(uv, np.float32)).astype(np.float64)
    assert np.isfinite(d).all()
    # 1e-6: |d| = 1 up to float32 rounding of its three components.
    assert abs(np.linalg.norm(d) - 1) < 1e-6


@given(st.floats(0, 2 * np.pi), st.floats(1e-30, 1e-3))
def test_continuity_across_the_rim_near_the_back_direction(azimuth, eps):
    # Two directions a hair apart, both eps from -Z, land near each other on the rim:
    # the rim is continuous in azimuth (no jump to the centre, as Mesa's texgen has).
    a = np.array([eps * np.cos(azimuth), eps * np.sin(azimuth), -1.0])
    b = np.array([eps * np.cos(azimuth + 1e-6), eps * np.sin(azimuth + 1e-6), -1.0])
    ua, ub = sm.sphere_uv(np.stack([a, b]))
    # 1e-5: the rim points are 1e-6 rad of azimuth apart on a circle of radius 1/2 in uv.
    assert np.abs(ua - ub).max() < 1e-5
    assert abs(np.hypot(*(2 * ua - 1)) - 1) < 1e-6 + eps


@given(st.tuples(F64, F64, F64).filter(_nonzero))
def test_latlong_uv_is_in_range_and_round_trips(v):
    uv = sm.latlong_uv(np.array(v))
    assert 0 <= uv[0] < 1 and 0 <= uv[1] <= 1
    d = sm.latlong_dir(uv)
    n = np.array(v) / np.abs(v).max()
    n /= np.linalg.norm(n)
    angle = np.arctan2(np.linalg.norm(np.cross(d, n)), d @ n)
    # 1e-12 rad: atan2, sin and cos in f64 (measured ~1e-15).
    assert angle < 1e-12


@given(st.tuples(F64, F64, F64).filter(_nonzero), st.tuples(F64, F64, F64).filter(_nonzero))
def test_reflect_keeps_length_for_unit_normals(v, n):
    vv = np.array(v) / np.abs(v).max()
    # Scaled to a maximum of 1 first, then normalised: dividing the raw tuple by its norm
    # rounds subnormal components (n = (0, 5e-324, 5e-324) gave a normal of length 1.41).
    m = np.array(n) / np.abs(n).max()
    nn = m / np.linalg.norm(m)
    r = sm.reflect(vv, nn)
    assert np.isfinite(r).all()
    # 1e-12 relative: a handful of f64 roundings on components of size <= 1.
    assert abs(np.linalg.norm(r) - np.linalg.norm(vv)) <= 1e-12 * max(1.0, np.linalg.norm(vv))
