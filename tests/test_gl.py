"""The GL reference renderer (``spheremap.gl``) on Mesa's llvmpipe, headless: GL's own texgen
against ``sphere_uv``, GLSL formulas run as written, the row-order convention, the frames
against the core's emulation within ``spheremap.study.conformance.BOUNDS``, the issue's
grazing icosphere, the decomposition's GL steps, and the errors of a missing GL.

Each agreement is shown to be able to fail beside it: a half-texel offset of the texture
coordinates, a sphere map with its rows not reversed, and a missing GL driver are each
checked to break what the test asserts."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

import spheremap as sm
from spheremap.cli import main
from spheremap.envmap import EnvMap
from spheremap.gl import (
    GLUnavailable,
    client,
    fixed_function_texgen,
    gl_info,
    glsl_texgen,
    render_gl,
)
from spheremap.gl.geometry import mesh_scene, sphere_mesh
from spheremap.gl.rows import gl_rows
from spheremap.scene import Scene
from spheremap.scene.library import load_library_scene, mirror_scene_names
from spheremap.scene.model import Environment
from spheremap.scene.render import MapBuild, render_scene
from spheremap.study import conformance as conf

pytestmark = pytest.mark.gl

EPS = 2.0**-24
#: GL's float32 texgen error per vertex, |ds| <= EPS (8 + 4/theta) (theta: R's angle from -Z).
#: Why: each of texgen's ~20 float32 operations rounds by <= EPS relative; R's components
#: come out with absolute errors of a few EPS, and (s, t) - 1/2 = R_xy / m divides them by
#: m = 2|R + z| ~ 2 theta near the back direction, so the error grows as 1/theta. Measured on
#: 200 000 random vertices: |ds| <= 2.6 EPS for theta > 1 and |ds| theta <= 4.5 EPS
#: everywhere; the bound is twice that. A half texel of a 256² map is 2e-3: ~400x the bound
#: at the smallest theta tested.
THETA_MIN = 0.05


def _ff_bound(theta: np.ndarray) -> np.ndarray:
    return EPS * (8.0 + 4.0 / theta)


def _random_vertices(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    p = rng.uniform(-3.0, 3.0, size=(n, 3))
    p[:, 2] = -rng.uniform(0.5, 6.0, n)
    nn = rng.normal(size=(n, 3))
    return p.astype(np.float32), nn.astype(np.float32)


def _float64_texgen(p32: np.ndarray, n32: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``sphere_uv(reflect(normalize(p), normalize(n)))`` from the same float32 inputs, in
    float64, and R's angle from -Z."""
    p, n = p32.astype(np.float64), n32.astype(np.float64)
    v = p / np.linalg.norm(p, axis=1, keepdims=True)
    r = sm.reflect(v, n / np.linalg.norm(n, axis=1, keepdims=True))
    theta = np.arctan2(np.hypot(r[:, 0], r[:, 1]), -r[:, 2])
    return sm.sphere_uv(r), theta


def test_importing_the_gl_package_loads_no_opengl_and_starts_no_process():
    code = (
        "import sys, spheremap.gl, spheremap.cli, spheremap.study.conformance\n"
        "from spheremap.gl import client\n"
        "print('OpenGL' in sys.modules, client._shared is None)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True"], out


def test_the_reference_is_mesas_software_rasteriser_in_a_compatibility_profile():
    info = gl_info()
    assert "llvmpipe" in info["renderer"] and "Compatibility" in info["version"], info
    assert info["max_anisotropy"] >= 2.0


def test_fixed_function_texgen_agrees_with_sphere_uv_to_float32_level():
    p, n = _random_vertices(50_000, seed=14)
    want, theta = _float64_texgen(p, n)
    keep = theta >= THETA_MIN  # nearer the back direction float32 itself loses digits (#16)
    got = fixed_function_texgen(p, n)
    assert got.dtype == np.float32 and got.shape == (len(p), 2)
    err = np.abs(got.astype(np.float64) - want).max(axis=1)
    assert np.all(err[keep] <= _ff_bound(theta[keep])), float((err / _ff_bound(theta))[keep].max())
    # The bound can fail: a half-texel offset of a 256² map breaks it at every vertex.
    shifted = np.abs(got.astype(np.float64) + 0.5 / 256 - want).max(axis=1)
    assert np.all(shifted[keep] > _ff_bound(theta[keep]))


def test_fixed_function_texgen_normalises_normals_and_refuses_bad_input():
    p, n = _random_vertices(100, seed=3)
    a = fixed_function_texgen(p, n)
    b = fixed_function_texgen(p, n * np.float32(7.0))
    # GL_NORMALIZE: the length is irrelevant up to the renormalisation's rounding, which
    # texgen amplifies as any input error: both lie within the bound of the float64 truth.
    _, theta = _float64_texgen(p, n)
    assert np.all(np.abs(a - b).max(axis=1) <= 2 * _ff_bound(theta))
    with pytest.raises(ValueError, match=r"positions must be \(N, 3\)"):
        fixed_function_texgen(p[:, :2], n[:, :2])
    bad = p.copy()
    bad[5, 1] = np.nan
    with pytest.raises(ValueError, match=r"positions\[5\] is not finite"):
        fixed_function_texgen(bad, n)
    with pytest.raises(ValueError, match=r"normals\[0\] is zero"):
        fixed_function_texgen(p, np.zeros_like(n))


LITERAL = """
    vec3 r = reflect(normalize(p), normalize(n));
    float m = 2.0 * sqrt(r.x * r.x + r.y * r.y + (r.z + 1.0) * (r.z + 1.0));
    return r.xy / m + 0.5;
"""


@pytest.mark.parametrize("stage", ["vertex", "fragment"])
def test_glsl_formulas_run_as_written_in_either_stage(stage):
    p, n = _random_vertices(5000, seed=16)
    want, theta = _float64_texgen(p, n)
    keep = theta >= THETA_MIN
    got = glsl_texgen(p, n, LITERAL, stage=stage)
    err = np.abs(got.astype(np.float64) - want).max(axis=1)
    # The same float32 formula as fixed-function texgen: the same bound.
    assert np.all(err[keep] <= _ff_bound(theta[keep]))
    # An expression (no return) is returned as a vec2: here a constant, exactly.
    assert np.array_equal(glsl_texgen(p[:3], n[:3], "0.25, 0.75", stage=stage), [[0.25, 0.75]] * 3)


def test_a_glsl_formula_that_does_not_compile_is_a_value_error_with_gls_log():
    p, n = _random_vertices(4, seed=1)
    with pytest.raises(ValueError, match="does not compile") as e:
        glsl_texgen(p, n, "return undefined_thing(p);")
    assert "undefined_thing" in str(e.value)
    with pytest.raises(ValueError, match="stage must be one of vertex, fragment"):
        glsl_texgen(p, n, LITERAL, stage="geometry")


def test_the_row_order_is_converted_once():
    """A map red in its top half (t > 1/2: reflections upwards) and green in its bottom half,
    drawn on a mirror sphere: the top of the rendered sphere is red. Without the flip of
    ``gl_rows`` (a map passed in GL's order by mistake) the colours swap: the check fails."""
    n = 64
    top = np.zeros((n, n, 3), np.float32)
    top[: n // 2, :, 0] = 1.0  # rows 0..n/2-1: the top of the image, t > 1/2
    top[n // 2 :, :, 1] = 1.0
    scene = Scene.mirror_sphere("courtyard", width=48, height=48)
    good = MapBuild(EnvMap("sphere_gl", top), "test", 0.0, 0)
    wrong = MapBuild(EnvMap("sphere_gl", gl_rows(top)), "test", 0.0, 0)
    for method in ("spheremap-pixel", "spheremap-vertex"):
        g = render_gl(scene, method, smap=good, background=False)
        rows = np.flatnonzero(g.mask.any(axis=1))
        upper, lower = g.color[rows[2]], g.color[rows[-3]]
        hit_u, hit_l = g.mask[rows[2]], g.mask[rows[-3]]
        assert np.all(upper[hit_u] == [1, 0, 0]) and np.all(lower[hit_l] == [0, 1, 0]), method
        w = render_gl(scene, method, smap=wrong, background=False)
        assert np.all(w.color[rows[2]][hit_u] == [0, 1, 0]), method
    assert np.array_equal(gl_rows(gl_rows(top)), top)


QUICK = ["hdri_sphere", "lowpoly"]


@pytest.mark.parametrize("method", conf.METHODS)
@pytest.mark.parametrize(
    "name",
    [pytest.param(s, marks=[] if s in QUICK else pytest.mark.slow) for s in mirror_scene_names()],
)
def test_gl_frames_agree_with_the_cores_emulation_within_the_stated_bounds(name, method, request):
    c = conf.measure(load_library_scene(name), method, "linear", name=name)
    request.node.user_properties.append(
        ("images", {"gl.exr": c.gl.color, "core.exr": c.core.color})
    )
    assert not c.failures(), c.failures()
    assert c.renderer.startswith("llvmpipe")


def test_the_conformance_bounds_fail_on_a_map_with_its_rows_not_reversed():
    s = mesh_scene(conf.mirror_only(load_library_scene("hdri_sphere")))
    right = render_gl(s, "spheremap-pixel")
    wrong = MapBuild(EnvMap("sphere_gl", gl_rows(right.map.map.image)), "test", 0.0, 0)
    g = render_gl(s, "spheremap-pixel", smap=wrong)
    c = render_scene(s, "spheremap-pixel", smap=right.map)
    rel = conf.relative_difference(g.color, c.color)[g.mask & c.mask]
    assert np.quantile(rel, 0.99) > 100 * conf.BOUNDS["p99_rel"]
    assert (rel > conf.OUTLIER_REL).mean() > 10 * conf.BOUNDS["outlier_fraction"]


def test_the_issues_grazing_icosphere_differs_only_on_its_rim_triangles():
    """80 faces, a silhouette vertex reflecting to within ~1e-8 rad of -Z: GL's float32 texgen
    and the core's float64 one land on different rim points there, so those triangles differ
    by orders of magnitude; everywhere else the frames agree to the float32 level."""
    s = conf.grazing_icosphere()
    v = conf.measure(s, "spheremap-vertex")
    assert v.min_vertex_angle < 1e-7 and v.rim_pixels > 0
    assert v.rim_max_rel > 10.0  # whole triangles smeared across the map
    assert v.failures()  # the issue's case breaks the bound, as it should
    mesh, angles = conf.vertex_angles(mesh_scene(conf.mirror_only(s)))
    rim = conf._rim_pixels(mesh_scene(conf.mirror_only(s)), mesh, angles)
    both = v.gl.mask & v.core.mask
    rel = conf.relative_difference(v.gl.color, v.core.color)
    assert np.quantile(rel[both & ~rim], 0.99) <= conf.BOUNDS["p99_rel"]
    assert (rel[both & ~rim] > conf.OUTLIER_REL).mean() <= conf.BOUNDS["outlier_fraction"]
    # Per pixel there is no rim triangle: the GLSL shader agrees everywhere.
    assert not conf.measure(s, "spheremap-pixel").failures()


def test_texture_filters_and_the_tessellated_sphere():
    scene = Scene.mirror_sphere("studio", width=64, height=64)
    frames = {
        f: render_gl(scene, "spheremap-pixel", texture_filter=f)
        for f in ("linear", "mipmap", "anisotropic", "nearest")
    }
    masks = [f.mask for f in frames.values()]
    assert all(np.array_equal(m, masks[0]) for m in masks)
    lin = frames["linear"].color
    for f in ("mipmap", "anisotropic", "nearest"):
        assert not np.array_equal(frames[f].color, lin), f  # each filter is really applied
    with pytest.raises(ValueError, match="texture_filter must be one of"):
        render_gl(scene, "spheremap-pixel", texture_filter="trilinear")
    with pytest.raises(ValueError, match="'exact' is the core's alone"):
        render_gl(scene, "exact")
    # A rough object: GL draws it by the matcap method alone, and the error says how to ask.
    rough = load_library_scene("glossy_ggx05")
    with pytest.raises(ValueError, match=r"matcap method only .*--method matcap"):
        render_gl(rough, "spheremap-pixel")
    mesh = sphere_mesh(scene.objects[0], (16, 32))
    r = np.linalg.norm(mesh["positions"], axis=1)
    assert np.abs(r - 1.0).max() < 1e-6 and len(mesh["faces"]) == 2 * 32 * 15


def test_the_background_is_mitsubas_lat_long_lookup():
    """Misses show the environment at the pixel's ray (Mitsuba's pixel rule, in GLSL): within
    what Mesa's float32 atan (a polynomial, ~1e-6 rad) moves a lookup, 2e-5 texels of the
    smooth test environment here, so 1e-4 absolute on values in [0, 1]."""
    h, w = 32, 64
    v = (np.arange(h) / (h - 1))[:, None] + np.zeros((1, w))
    u = ((np.arange(w) + 0.5) / w)[None, :] + np.zeros((h, 1))
    env = np.stack([0.5 + 0.4 * np.sin(2 * np.pi * u), v, 0.5 + 0.4 * np.cos(2 * np.pi * u)], -1)
    scene = Scene.mirror_sphere(Environment.from_array(env.astype(np.float32)), width=40, height=30)
    scene = scene.with_camera(origin=(0.5, 1.5, 3.0), up=(0.1, 1.0, 0.0))
    g = render_gl(scene, "spheremap-pixel")
    c = render_scene(scene, "exact")
    miss = ~g.mask & ~c.mask
    assert miss.sum() > 300 and np.abs(g.color - c.color)[miss].max() < 1e-4


def test_render_cli_with_the_gl_renderer(tmp_path, capsys):
    out = tmp_path / "gl.exr"
    assert (
        main(
            [
                "render",
                "lowpoly",
                "--renderer",
                "gl",
                "--method",
                "spheremap-vertex",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    want = render_gl(load_library_scene("lowpoly"), "spheremap-vertex").color
    assert np.array_equal(sm.read_exr(out), want)
    assert "GL spheremap-vertex, linear (llvmpipe" in capsys.readouterr().out
    assert (
        main(["render", "lowpoly", "--renderer", "gl", "--method", "exact", "--out", str(out)]) == 2
    )
    assert main(["render", "lowpoly", "--texture-filter", "mipmap", "--out", str(out)]) == 2
    assert "--texture-filter is GL's" in capsys.readouterr().err


@pytest.fixture
def fresh_worker():
    """A private worker for tests that break GL on purpose; the shared one is left alone."""
    client.shutdown()
    yield
    client.shutdown()


def test_a_missing_gl_driver_is_a_clear_error_naming_the_packages(fresh_worker):
    # libglvnd finds no vendor library: what a machine without Mesa's EGL looks like.
    w = client.Worker(env={"__EGL_VENDOR_LIBRARY_FILENAMES": "/nonexistent/50_mesa.json"})
    try:
        with pytest.raises(GLUnavailable, match="apt-get install libegl1 libegl-mesa0"):
            w.call("info")
    finally:
        w.close()


def test_a_missing_pyopengl_is_a_clear_error_and_the_rest_keeps_working(
    tmp_path, monkeypatch, capsys, fresh_worker
):
    # In the worker: a PyOpenGL that cannot be imported.
    fake = tmp_path / "site" / "OpenGL"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('no OpenGL here (simulated)')\n")
    w = client.Worker(env={"PYTHONPATH": str(tmp_path / "site")})
    try:
        with pytest.raises(GLUnavailable, match=r"pip install 'spheremap\[gl\]'"):
            w.call("info")
    finally:
        w.close()
    # In the caller: PyOpenGL not installed at all. The GL command says what to install; the
    # core's render works as before.
    monkeypatch.setattr(client, "pyopengl_installed", lambda: False)
    out = tmp_path / "x.exr"
    assert main(["render", "hdri_sphere", "--renderer", "gl", "--out", str(out)]) == 1
    assert "pip install 'spheremap[gl]'" in capsys.readouterr().err and not out.exists()
    assert main(["render", "hdri_sphere", "--out", str(out)]) == 0 and out.exists()


@pytest.mark.mitsuba
def test_the_decomposition_gains_the_gl_steps():
    from spheremap.study import decomposition as dec

    _, scene, ref, var = dec.variant_scene("lowpoly+vertex")
    d = dec.decompose(scene, name="lowpoly+vertex", reference=ref, noise_var=var, gl=True)
    rows = {r["step"]: r for r in d.rows()}
    assert rows["S6->S6g"]["source"] == "float32 texgen (GL) near the rim"
    assert rows["S6g->S7"]["source"].startswith("GL vs the emulation")
    assert rows["S7->S8"]["source"] == "GPU mip selection across the rim"
    # Same method, mesh and map: GL_LINEAR is the emulation to the float32 level (measured
    # 1.3e-5 RMSE on values up to ~25), while mip-mapping is a source of its own (0.47).
    assert rows["S6g->S7"]["rmse"] < 1e-3 * rows["S4->S6"]["rmse"]
    assert rows["S7->S8"]["rmse"] > 1000 * rows["S6g->S7"]["rmse"]
    assert replace(scene).approximation.method == "spheremap-vertex"
