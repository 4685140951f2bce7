"""The Python environment-map API: ``EnvMap`` in every parametrization, the seed's three
routes to a sphere map, diagnostics, image files and the clean-up policy."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import independent
import spheremap as sm
from spheremap import panoramas

KINDS = sm.kinds()


def direction_env(w: int = 256) -> sm.EnvMap:
    """A smooth lat-long panorama whose colour encodes the direction: c = 1/2 + d/2."""
    h = w // 2
    u = (np.arange(w) + 0.5) / w
    v = np.arange(h) / (h - 1)
    uv = np.stack(np.meshgrid(u, v), -1)
    d = sm.latlong_dir(uv)
    return sm.EnvMap("latlong_mitsuba", (0.5 + 0.5 * d).astype(np.float32))


def unit_dirs(n: int, seed: int = 0) -> np.ndarray:
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_kinds_are_the_six_parametrizations():
    assert KINDS == [
        "sphere_gl",
        "latlong_mitsuba",
        "cube_gl",
        "octahedral",
        "octahedral_equal_area",
        "dual_paraboloid",
    ]


@pytest.mark.parametrize("kind", KINDS)
def test_constant_environment_resamples_to_a_constant_in_every_kind(kind):
    env = sm.EnvMap("latlong_mitsuba", np.full((16, 32, 3), 0.375, np.float32))
    m = env.resample(kind, 16, samples=2)
    assert m.kind == kind and m.channels == 3
    # Every texel is a weighted mean of 0.375s: exact up to one f32 rounding of the mean.
    np.testing.assert_allclose(m.faces, 0.375, rtol=0, atol=1e-7)
    np.testing.assert_allclose(m.lookup(unit_dirs(100)), 0.375, rtol=0, atol=1e-7)


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def _texel_error(m: sm.EnvMap, d: np.ndarray) -> np.ndarray:
    """Per direction: the angle between it and the direction its looked-up colour encodes
    (the environment's colour is 1/2 + d/2), in units of the local texel angle √Ω, Ω the
    solid angle of the texel that holds the direction (``spheremap.diagnostics``)."""
    c = m.lookup(d).astype(np.float64)
    shown = 2 * c - 1
    shown /= np.linalg.norm(shown, axis=1, keepdims=True)
    diag = sm.diagnostics(m.kind, m.size)
    omega = sm.EnvMap(m.kind, np.repeat(diag["solid_angle"][..., None], 3, -1).astype(np.float32))
    return _angle(shown, d) / np.sqrt(omega.lookup(d, "nearest")[:, 0].astype(np.float64))


def _shifted(m: sm.EnvMap) -> sm.EnvMap:
    """``m`` misregistered by half a texel along x on every face (each texel the mean of it
    and its right neighbour; the last column kept)."""
    f = m.faces
    g = np.concatenate([0.5 * (f[..., :-1, :] + f[..., 1:, :]), f[..., -1:, :]], axis=-2)
    return sm.EnvMap(m.kind, g.astype(np.float32))


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_reproduces_a_smooth_environment(kind):
    env = direction_env(256)
    m = env.resample(kind, 128 if kind != "latlong_mitsuba" else 64, samples=2)
    d = unit_dirs(2000, seed=1)
    if kind == "sphere_gl":
        # The sphere map's frame is eye space; with the default view eye = world. Stay away
        # from the back direction, where a texel spans up to ~4/sqrt(N) rad.
        d = d[d[:, 2] > -0.9]
    e = _texel_error(m, d)
    # Registration below a quarter texel: 95% of lookups within 0.2 texel angles. Box-filtered
    # texels of a smooth field, looked up bilinearly, are off by ~κh²/8 rad, a few thousandths
    # of a texel here (measured median 0.001-0.007); the 95th percentile takes in the sphere
    # map's outer disk (measured at most 0.073, sphere_gl). The last 5% are directions within
    # a texel of a seam that bilinear lookups do not cross (cube face edges, octahedral folds,
    # the paraboloids' seam, lat-long poles, the sphere map's rim): up to 0.7 texel there.
    assert np.quantile(e, 0.95) <= 0.2, f"{kind}: p95 {np.quantile(e, 0.95):.3f} texels"
    # A half-texel misregistration fails it: at least 95% of its lookups are off by more than
    # a quarter texel (measured 5th percentile 0.27-0.50)...
    es = _texel_error(_shifted(m), d)
    assert np.quantile(es, 0.05) > 0.25, f"{kind}: shifted p5 {np.quantile(es, 0.05):.3f}"
    # ...while the colour bound this test used to have (0.01) let it pass on most kinds
    # (measured 0.004 cube_gl, 0.008 dual_paraboloid): what the texel unit adds.
    old = np.abs(_shifted(m).lookup(d) - (0.5 + 0.5 * d)).max()
    if kind in ("cube_gl", "dual_paraboloid"):
        assert old < 0.01


def test_filters_agree_on_smooth_content_and_differ_on_fine_detail():
    env = direction_env(256).resample("cube_gl", 64)
    d = unit_dirs(500, seed=2)
    near = env.lookup(d, "nearest")
    bil = env.lookup(d, "bilinear")
    small = np.zeros_like(d) + 1e-7
    tri = env.lookup(d, "trilinear", dd_dx=small, dd_dy=small)
    ewa = env.lookup(d, "ewa", dd_dx=small, dd_dy=small)
    # Nearest is at most half a texel off on a field that changes ~0.5*(pi/2)/64 per texel.
    assert np.abs(near - bil).max() < 0.01
    # A footprint of 1e-7 rad selects level 0: trilinear is bilinear there.
    np.testing.assert_allclose(tri, bil, rtol=0, atol=1e-6)
    # EWA averages ~1 texel around the point: within a texel's change of the smooth field.
    assert np.abs(ewa - bil).max() < 0.01
    with pytest.raises(ValueError, match="needs the differentials"):
        env.lookup(d, "ewa")
    with pytest.raises(ValueError, match="unknown filter"):
        env.lookup(d, "cubic")


def test_seed_route_from_a_function_equals_resampling_the_same_source():
    env = direction_env(128)
    a = sm.sphere_map_from_function(env.lookup, 64, samples=3)
    b = env.resample("sphere_gl", 64, samples=3)
    # The same sample points and weights, summed in another order: f32 rounding.
    np.testing.assert_allclose(a.image, b.image, rtol=0, atol=1e-6)
    calls = []

    def counting(dirs):
        calls.append(len(dirs))
        return env.lookup(dirs)

    sm.sphere_map_from_function(counting, 64, samples=3, batch=5000)
    assert len(calls) > 1 and max(calls) <= 5000 + 64 * 9


def test_seed_route_from_a_cube_exact_and_tessellated_agree_away_from_the_rim():
    cube = direction_env(256).resample("cube_gl", 64)
    exact = sm.sphere_map_from_cube(cube, 128)
    tess = sm.sphere_map_from_cube(cube, 128, method="tessellated")
    n = 128
    s = (np.arange(n) + 0.5) / n * 2 - 1
    r = np.hypot(*np.meshgrid(s, -s))
    inner = r < 0.85
    # Away from the rim the mesh's linear interpolation of face coordinates is within ~6e-3
    # of a face half-width at the default grid of 32 (src/envmap/convert/cube_tessellated.rs):
    # ~2e-3 here.
    assert np.abs(exact.image - tess.image)[inner].max() < 5e-3
    with pytest.raises(ValueError, match="only the view down world -Z"):
        sm.sphere_map_from_cube(cube, 64, method="tessellated", view=np.diag([-1.0, 1, -1]))
    with pytest.raises(ValueError, match="method must be"):
        sm.sphere_map_from_cube(cube, 64, method="fast")


@pytest.mark.parametrize(
    ("kind", "ratio", "tol"),
    [
        # Equal-area maps: the ratio is 1 up to the polygon quadrature of the solid angle.
        ("sphere_gl", 1.0, 1e-3),
        ("octahedral_equal_area", 1.0, 1e-3),
        # The paraboloid's ratio tends to 4 (centre vs. rim of each disk), minus the rim
        # texels that are not wholly inside the disk.
        ("dual_paraboloid", 4.0, 0.05),
    ],
)
def test_diagnostics_solid_angle_ratios_match_the_analytic_figures(kind, ratio, tol):
    dg = sm.diagnostics(kind, 128)
    got = dg["solid_angle_ratio"]
    assert abs(got - ratio) <= tol * ratio, f"{kind}: {got}"
    # The texels of every map cover the sphere once: 4 pi within the quadrature error.
    assert abs(dg["total_solid_angle"] - 4 * np.pi) < 1e-2
    for key in ("solid_angle", "anisotropy", "round_trip"):
        assert np.isfinite(dg[key]).all()


def test_cube_solid_angle_ratio_tends_to_three_root_three():
    limit = 3 * np.sqrt(3)
    deficits = [limit - sm.diagnostics("cube_gl", n)["solid_angle_ratio"] for n in (64, 128, 256)]
    assert all(d > 0 for d in deficits), deficits
    # The corner texel's solid angle approaches the limit like 1/N (measured deficits
    # 0.166, 0.082, 0.041): each doubling of N halves the deficit, within 10%.
    for a, b in itertools.pairwise(deficits):
        assert 1.8 < a / b < 2.2, deficits


def test_save_and_load_round_trip_for_single_and_multi_face_kinds(tmp_path):
    env = direction_env(64)
    p = tmp_path / "env.exr"
    assert env.save(p) == [p]
    back = sm.EnvMap.load(p)
    np.testing.assert_array_equal(back.image, env.image)
    cube = env.resample("cube_gl", 16)
    paths = cube.save(tmp_path / "cube_{face}.exr")
    assert [x.name for x in paths] == [
        f"cube_{f}.exr" for f in ("+X", "-X", "+Y", "-Y", "+Z", "-Z")
    ]
    again = sm.EnvMap.load(tmp_path / "cube_{face}.exr", kind="cube_gl")
    np.testing.assert_array_equal(again.faces, cube.faces)
    assert not [x for x in tmp_path.iterdir() if x.name.startswith(".")]


def test_loading_real_panoramas_clamps_and_counts_negatives():
    with pytest.warns(UserWarning, match="clamped 4 negative values"):
        env = sm.EnvMap.load(panoramas.DATA / "sunset.exr")
    assert env.clamped_negatives == 4
    assert env.image.min() >= 0


@pytest.mark.parametrize(
    ("make", "exc", "match"),
    [
        (
            lambda: sm.EnvMap("mercator", np.zeros((4, 8, 3), np.float32)),
            ValueError,
            r'unknown parametrization "mercator"; choose from \["sphere_gl"',
        ),
        (
            lambda: sm.EnvMap("cube_gl", np.zeros((5, 4, 4, 3), np.float32)),
            ValueError,
            "cube_gl needs 6 face image",
        ),
        (
            lambda: sm.EnvMap("latlong_mitsuba", np.zeros((4, 4, 3), np.float32)),
            ValueError,
            "latlong_mitsuba faces must be 8x4",
        ),
        (
            lambda: sm.EnvMap("sphere_gl", np.zeros((4, 4), np.float32)),
            ValueError,
            "3 or 4 dimensions",
        ),
        (lambda: sm.EnvMap("sphere_gl", [[1, 2]]), TypeError, "numpy.ndarray"),
        (lambda: direction_env(16).resample("cube_gl", 0), ValueError, "must be positive"),
        (lambda: direction_env(16).resample("cube_gl", 1 << 20), MemoryError, "exceeds"),
        (
            lambda: direction_env(16).resample("cube_gl", 8, recon="gauss"),
            ValueError,
            "unknown reconstruction filter",
        ),
        (
            lambda: direction_env(16).lookup(np.zeros((2, 3))),
            ValueError,
            r"d\[0\] is zero or non-finite",
        ),
        (
            lambda: sm.sphere_map_from_function(lambda d: np.zeros((len(d), 3, 1)), 8),
            ValueError,
            "must return an array of shape",
        ),
        (
            lambda: sm.sphere_map_from_function(lambda d: np.full((len(d), 3), np.nan), 8),
            ValueError,
            "non-finite colour",
        ),
        (lambda: sm.EnvMap.load("/nonexistent/env.exr"), FileNotFoundError, "env.exr"),
        (lambda: sm.EnvMap.load("x.exr", kind="cube_gl"), ValueError, r"'\{face\}'"),
    ],
)
def test_bad_input_raises_a_clear_exception(make, exc, match):
    with pytest.raises(exc, match=match):
        make()


def test_nan_pixels_are_an_error_naming_the_file(tmp_path):
    img = np.full((8, 16, 3), 0.5, np.float32)
    img[3, 4, 1] = np.nan
    p = tmp_path / "nan.exr"
    oiio = pytest.importorskip("OpenImageIO")
    # write_exr refuses non-finite pixels, so the bad file is made with OpenImageIO.
    out = oiio.ImageOutput.create(str(p))
    assert out.open(str(p), oiio.ImageSpec(16, 8, 3, oiio.FLOAT))
    assert out.write_image(img)
    out.close()
    with pytest.raises(ValueError, match=r"nan\.exr: 1 NaN and 0 Inf"):
        sm.EnvMap.load(p)


def test_wrong_aspect_ratio_panorama_is_an_error(tmp_path):
    p = tmp_path / "square.exr"
    sm.write_exr(p, np.zeros((8, 8, 3), np.float32))
    with pytest.raises(ValueError, match=r"square\.exr: latlong_mitsuba faces must be 16x8"):
        sm.EnvMap.load(p)


def test_cli_diagnostics_writes_a_picture_and_the_figures_per_kind(tmp_path, capsys):
    from spheremap import cli

    assert (
        cli.main(
            [
                "diagnostics",
                "--size",
                "16",
                "--out",
                str(tmp_path),
                "--kind",
                "sphere_gl",
                "--kind",
                "cube_gl",
            ]
        )
        == 0
    )
    assert (tmp_path / "sphere_gl.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = __import__("json").loads((tmp_path / "summary.json").read_text())
    assert set(table) == {"sphere_gl", "cube_gl"}
    # The sphere map is equal-area: ratio 1 up to the polygon quadrature (see diagnostics.rs).
    assert abs(table["sphere_gl"]["solid_angle_ratio"] - 1) < 1e-3
    assert cli.main(["diagnostics", "--kind", "mercator", "--out", str(tmp_path)]) == 2
    assert "unknown parametrization" in capsys.readouterr().err


def test_cli_convert_round_trips_through_a_cube(tmp_path):
    from spheremap import cli

    src = tmp_path / "env.exr"
    direction_env(64).save(src)
    out = tmp_path / "sub" / "cube_{face}.exr"
    assert cli.main(["convert", str(src), str(out), "--to", "cube_gl", "--size", "16"]) == 0
    cube = sm.EnvMap.load(out, kind="cube_gl")
    want = direction_env(64).resample("cube_gl", 16)
    np.testing.assert_array_equal(cube.faces, want.faces)
    assert (
        cli.main(
            ["convert", str(tmp_path / "none.exr"), str(out), "--to", "cube_gl", "--size", "8"]
        )
        == 1
    )


def test_cli_convert_takes_the_footprint_build(tmp_path, capsys):
    """``--samples footprint`` builds with the footprint filter (the same map as
    ``resample(samples="footprint")``, not the 4x4 build's); a word that is neither, and the
    footprint with the tent, are usage errors that write nothing."""
    from spheremap import cli

    src = tmp_path / "env.exr"
    direction_env(64).save(src)
    out = tmp_path / "sub" / "sphere.exr"
    argv = ["convert", str(src), str(out), "--to", "sphere_gl", "--size", "32"]
    assert cli.main([*argv, "--samples", "footprint"]) == 0
    got = sm.EnvMap.load(out, kind="sphere_gl").faces
    np.testing.assert_array_equal(
        got, direction_env(64).resample("sphere_gl", 32, "footprint").faces
    )
    # The two builds differ on this map, so the check above tells them apart.
    assert not np.array_equal(got, direction_env(64).resample("sphere_gl", 32, 4).faces)
    bad = tmp_path / "bad" / "x.exr"
    bad_argv = ["convert", str(src), str(bad), "--to", "sphere_gl", "--size", "32"]
    assert cli.main([*bad_argv, "--samples", "foot"]) == 2
    assert "neither an integer in 1..64 nor 'footprint'" in capsys.readouterr().err
    assert cli.main([*bad_argv, "--samples", "footprint", "--recon", "tent"]) == 2
    assert "needs a fixed sample count" in capsys.readouterr().err
    assert not bad.parent.exists()


def test_cube_faces_are_fresh_arrays_and_a_conversion_repeats_bit_for_bit() -> None:
    """The fused lat-long -> cube kernel writes fresh faces (no buffer is recycled between
    maps, so nothing a dropped map held can show through): converting again after dropping
    the first map gives the same faces, bit for bit, in memory of their own."""
    env = direction_env(512)
    first = env.resample("cube_gl", 256, samples=1)
    want = first.faces
    del first
    again = env.resample("cube_gl", 256, samples=1)
    other = env.resample("cube_gl", 256, samples=1)
    assert np.array_equal(again.faces, want)
    assert not np.shares_memory(again.faces, other.faces)


def test_radiance_arrays_handed_to_the_core_follow_the_files_policy_strictly():
    """One rule: radiance reaching the core is finite and >= 0. Files are cleaned on loading
    (negatives clamped and counted, ``panoramas.clean``); an array handed straight to the
    renderer or the map builder is refused when it is not, naming the first bad pixel, and
    the same array cleaned by that function is accepted."""
    env = np.full((16, 32, 3), 0.25, np.float32)
    env[3, 7, 1] = -1e-3  # what lossy EXR compression leaves
    env[9, 2, 0] = -2e-3
    cam = {"origin": (0, 0, 4), "target": (0, 0, 0), "width": 16, "height": 16}
    with pytest.raises(ValueError, match=r"env has 2 negative value\(s\).*\(row 3, col 7\)"):
        sm.render(env, **cam)
    with pytest.raises(ValueError, match=r"img has 2 negative.*panoramas\.clean"):
        sm.latlong_to_spheremap(env, 16)
    with pytest.raises(ValueError, match="env has 2 negative"):
        sm.render_mirror_sphere(env, **cam)
    clean, count = panoramas.clean(env, "array", quiet=True)
    assert count == 2 and clean.min() == 0.0
    smap = sm.latlong_to_spheremap(clean, 16)
    sm.render(clean, method="spheremap-pixel", smap=smap, **cam)
    bad_map = smap.copy()
    bad_map[5, 5, 2] = -1.0
    with pytest.raises(ValueError, match=r"smap has 1 negative.*\(row 5, col 5\)"):
        sm.render(clean, method="spheremap-pixel", smap=bad_map, **cam)
    nan = clean.copy()
    nan[1, 1, 1] = np.nan
    with pytest.raises(ValueError, match=r"non-finite pixel at \(row 1, col 1\)"):
        sm.render(nan, **cam)
    # Containers of any data (maps of directions, differences) hold negatives: what they hold
    # is checked when it is rendered.
    directions = sm.EnvMap("latlong_mitsuba", env - 0.5)
    assert directions.lookup(np.array([[0.0, 0.0, 1.0]]))[0, 0] < 0
    with pytest.raises(ValueError, match="negative"):
        sm.render(directions.image, **cam)


@pytest.mark.parametrize(
    "kind, samples, view",
    [
        ("sphere_gl", 1, None),
        ("sphere_gl", 3, sm.camera_frame((1.0, 2.0, 3.0), (0.0, 0.0, 0.0))),
        # A rotated cube: the unrotated one has its own kernel (src/envmap/convert/
        # cube_upright.rs), within f32 rounding of the generic path, and not switched.
        ("cube_gl", 1, sm.camera_frame((1.0, 2.0, 3.0), (0.0, 0.0, 0.0))),
        ("cube_gl", 1, None),
        ("octahedral_equal_area", 2, None),
    ],
)
def test_generic_kernels_switch_changes_the_path_not_the_values(monkeypatch, kind, samples, view):
    """SPHEREMAP_GENERIC_KERNELS=1 sends the lat-long -> sphere-map / rotated cube / equal-area
    octahedral conversions through the generic resampler instead of the fused kernels: the
    same bits (the Rust tests pin it kernel by kernel; this pins the switch the benchmark
    times them with). The unrotated cube is not switched at all, so it too is the same with
    the switch on or off. A real panorama,
    and one with a hot texel, so that a wrong weight anywhere would show."""
    img = panoramas.embedded("courtyard").image.copy()
    img[100, 300] = 5e4  # an HDR spike: any misplaced tap changes many bits
    env = sm.EnvMap("latlong_mitsuba", img)
    fused = np.asarray(env.resample(kind, 96, samples=samples, view=view).faces)
    monkeypatch.setenv("SPHEREMAP_GENERIC_KERNELS", "1")
    generic = np.asarray(env.resample(kind, 96, samples=samples, view=view).faces)
    monkeypatch.setenv("SPHEREMAP_GENERIC_KERNELS", "0")
    again = np.asarray(env.resample(kind, 96, samples=samples, view=view).faces)
    assert fused.tobytes() == generic.tobytes()
    assert again.tobytes() == fused.tobytes()
    if kind == "sphere_gl":
        # The function route of the README goes through the same switch.
        monkeypatch.setenv("SPHEREMAP_GENERIC_KERNELS", "1")
        g2 = sm.latlong_to_spheremap(img, 96, samples, view)
        monkeypatch.delenv("SPHEREMAP_GENERIC_KERNELS")
        assert g2.tobytes() == sm.latlong_to_spheremap(img, 96, samples, view).tobytes()


@pytest.mark.parametrize("n", [64, 65])
def test_the_unrotated_cube_at_one_sample_is_the_independent_lookup_within_f32_rounding(n):
    """The unrotated lat-long -> cube conversion at one sample per texel (its own kernel,
    ``src/envmap/convert/cube_upright.rs``) against numpy in float64 from the GL table and
    Mitsuba's lat-long rule (``tests/independent.py``), on a real HDR panorama; an odd size
    puts texels exactly on the poles and on the faces' middle lines."""
    img = panoramas.embedded("courtyard").image
    got = np.asarray(sm.EnvMap("latlong_mitsuba", img).resample("cube_gl", n, samples=1).faces)
    want = independent.latlong_lookup(img, independent.cube_gl_dirs(n))
    # The kernel's f32 blend against float64: per tap its two weight factors' rounding to f32
    # and two products, then two sums, within 6 * 2^-24 of the largest tap (the weights sum
    # to 1); its coordinates (the fast atan2, 2e-11 rad) against numpy's, below 1e-8 texels
    # times a neighbour difference <= the largest value. Measured: 0.19 (n = 64) and 0.19
    # (n = 65) of this bound.
    peak = float(np.abs(img).max())
    bound = (6 * 2.0**-24 + 1e-8) * peak
    assert np.abs(got - want).max() <= bound
    # The bound can fail: half a texel's shift in u (an x rule off by ½) is far beyond it.
    h, w = img.shape[:2]
    uv = independent.latlong_uv(independent.cube_gl_dirs(n))
    shifted = independent.bilinear(img, uv[..., 0] * w, uv[..., 1] * (h - 1), wrap_x=True)
    assert np.abs(got - shifted).max() > 1e3 * bound


def test_a_latlong_envmap_is_an_env_with_the_arrays_values_and_errors_checked_once():
    """Every core function that takes a lat-long ``env`` (``img``) also takes a
    ``latlong_mitsuba`` EnvMap (the package's or the core's): the same values bit for bit and
    the same errors as the array. The map's data cannot change, so its checks are done once
    and their answer kept (``src/bindings/mod.rs``, ``EnvArg``): a map holding a negative
    value is refused on every call, not only the first. A kept scene environment hands the
    core its map (``Environment.core_image``), of which ``image()`` is a read-only view."""
    from spheremap import _core
    from spheremap.scene.model import Environment, Scene

    arr = np.ascontiguousarray(direction_env(64).image)
    m = sm.EnvMap("latlong_mitsuba", arr)
    cam = {"origin": (0, 0, 4), "target": (0, 0, 0), "width": 16, "height": 16}
    for env in (m, m.core):
        assert np.array_equal(sm.render(env, **cam)["color"], sm.render(arr, **cam)["color"])
        mirror = sm.render_mirror_sphere(env, **cam)[0]
        assert np.array_equal(mirror, sm.render_mirror_sphere(arr, **cam)[0])
        assert np.array_equal(sm.latlong_to_spheremap(env, 16), sm.latlong_to_spheremap(arr, 16))
        assert np.array_equal(_core.sh9_project(env), _core.sh9_project(arr))
        rough = {"type": "roughconductor", "alpha": 0.3}
        a, _ = _core.prefilter_map(env, material=rough, size=16, prefilter_samples=16)
        b, _ = _core.prefilter_map(arr, material=rough, size=16, prefilter_samples=16)
        assert np.array_equal(a.faces, b.faces)

    neg = arr.copy()
    neg[3, 7, 1] = -1e-3
    held = sm.EnvMap("latlong_mitsuba", neg)  # a container may hold negatives
    for _ in range(2):  # the kept answer, on the second call too
        with pytest.raises(ValueError, match=r"env has 1 negative value\(s\).*\(row 3, col 7\)"):
            sm.render(held, **cam)
        with pytest.raises(ValueError, match=r"img has 1 negative value\(s\)"):
            sm.latlong_to_spheremap(held, 16)
    with pytest.raises(ValueError, match=r"env must be a lat-long panorama.*'cube_gl'"):
        sm.render(m.resample("cube_gl", 8), **cam)

    kept = Scene.mirror_sphere("courtyard", width=16, height=16).environment
    core = kept.core_image()
    assert isinstance(core, _core.EnvMap) and core.kind == "latlong_mitsuba"
    img = kept.image()
    assert np.shares_memory(img, core.faces) and not img.flags.writeable
    own = Environment.from_array(arr)
    assert own.core_image() is own.image()  # an array: checked on every call
