"""The footprint-following build (``samples="footprint"``, ``src/envmap/convert/footprint.rs``)
and zero-copy face outputs: measured against a dense (16x16) box build of the same map, the
answer both the 4x4 box build and the footprint build approximate."""

from __future__ import annotations

import gc

import numpy as np
import pytest

import spheremap as sm
from spheremap import _core, panoramas
from spheremap.scene.model import ProceduralSky


def _err(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    d = (a - b)[mask].astype(np.float64)
    r = b[mask].astype(np.float64)
    return float(np.sqrt((d**2).mean())), float((d**2 / (r**2 + 1e-2)).mean())


def _disk(n: int) -> np.ndarray:
    """Texels of an n² sphere map that show a direction (a corner inside the disk)."""
    s = 2 * np.arange(n + 1) / n - 1
    x, y = np.meshgrid(s, -s)
    inside = x * x + y * y <= 1
    return inside[:-1, :-1] | inside[:-1, 1:] | inside[1:, :-1] | inside[1:, 1:]


VIEW = np.asarray(_core.camera_frame((0.0, 0.3, 3.2), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)))


@pytest.mark.parametrize("env_name", ["courtyard", "studio", "sun"])
def test_footprint_build_is_closer_to_the_dense_build_than_the_4x4_build(env_name):
    env = (
        ProceduralSky(kind="sun", sun_direction=(0.4, 0.5, 0.75)).image()
        if env_name == "sun"
        else panoramas.embedded(env_name).image
    )
    n = 512
    dense = _core.latlong_to_spheremap(env, n, 16, VIEW)
    four = _core.latlong_to_spheremap(env, n, 4, VIEW)
    fp = _core.latlong_to_spheremap(env, n, "footprint", VIEW)
    mask = _disk(n)
    e4, efp = _err(four, dense, mask), _err(fp, dense, mask)
    # Both metrics at or below the 4x4 build's: no tolerance, the claim of the build (its
    # constants were chosen for it, src/envmap/convert/footprint.rs; benchmarks/speed.py
    # prints the 1024² table).
    assert efp[0] <= e4[0] and efp[1] <= e4[1], (env_name, efp, e4)
    # The same comparison fails for a map made for another view (so it can fail at all).
    other = _core.latlong_to_spheremap(env, n, "footprint", np.eye(3))
    assert _err(other, dense, mask)[1] > 10 * e4[1]


def test_footprint_is_a_resample_option_for_every_kind():
    env = sm.EnvMap("latlong_mitsuba", panoramas.embedded("courtyard").image)
    for kind in sm.kinds():
        a = env.resample(kind, 64, samples="footprint")
        b = env.resample(kind, 64, samples=16)
        assert a.faces.shape == b.faces.shape
        # A coarse agreement check per kind: relative mean difference below 5% (the
        # panorama's texels span ~2 map texels at 64: both are close box averages).
        rel = np.abs(a.faces - b.faces).mean() / np.abs(b.faces).mean()
        assert rel < 0.05, (kind, rel)
    with pytest.raises(ValueError, match="footprint"):
        env.resample("sphere_gl", 64, samples="fast")
    with pytest.raises(ValueError, match="tent"):
        env.resample("sphere_gl", 64, samples="footprint", recon="tent")
    with pytest.raises(TypeError):
        env.resample("sphere_gl", 64, samples=2.5)  # type: ignore[arg-type]


def test_faces_are_a_read_only_view_that_keeps_the_map_alive():
    env = sm.EnvMap("latlong_mitsuba", panoramas.embedded("courtyard").image)
    cube = env.resample("cube_gl", 32, samples=1)
    f = cube.faces
    assert f.shape == (6, 32, 32, 3) and f.dtype == np.float32
    assert np.shares_memory(f, cube.faces)  # the same buffer each time: no copy
    assert not f.flags.writeable
    with pytest.raises(ValueError):
        f[0, 0, 0, 0] = 1.0
    with pytest.raises(ValueError):
        f.flags.writeable = True
    want = np.array(f)  # a copy, writable
    want[0, 0, 0, 0] += 1.0
    del cube
    gc.collect()
    assert np.array_equal(f[0, 0, 0, 1:], want[0, 0, 0, 1:])  # still valid after the map
    assert f[0, 0, 0, 0] != want[0, 0, 0, 0]
