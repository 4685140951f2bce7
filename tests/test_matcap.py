"""Matcaps (src/render/matcap.rs, spheremap.mitsuba.matcap, the GLSL matcap shader): the lit
sphere by the core's Monte-Carlo render against Mitsuba's orthographic render of it (a Z-test
per texel, which also pins the layout: a flip of rows or columns fails it); a mirror's matcap
is its sphere map and, seen from far away, the matcap method equals the sphere-map lookup (the
perspective view is what separates them); real GL's matcap shader against the core's; a
file's matcap (the real two-layer DWAA one) as a material."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from spheremap import _core
from spheremap.scene import Scene, SceneError, load_library_scene, parse_scene
from spheremap.scene.prefilter import build_matcap
from spheremap.scene.render import render_scene

MATCAP = Path(__file__).resolve().parent / "data" / "matcap" / "fullmetal.exr"
ALPHA = 0.01


def _eye_frame(scene: Scene) -> np.ndarray:
    c = scene.camera
    return np.asarray(_core.camera_frame(c.origin, c.target, c.up))


@pytest.mark.mitsuba
def test_the_cores_exact_matcap_is_mitsubas_lit_sphere():
    from spheremap.mitsuba.matcap import disk_coverage, mitsuba_matcap

    scene = load_library_scene("matcap_bowl")  # GGX 0.3 in the studio, seen from above
    n = 48
    mm, mv, _ = mitsuba_matcap(scene, size=n, spp=256, passes=8)
    env = scene.environment.image()
    cm, cv, _ = _core.build_matcap(
        env,
        material=scene.material.core(),
        size=n,
        view=_eye_frame(scene),
        route="exact",
        spp=2048,
    )
    inside = disk_coverage(n) > 0.5  # texels mostly inside the disk (rim ones: noisy ratios)
    z = (cm - mm)[inside] / np.sqrt(cv[inside] + mv[inside])
    p = 2 * stats.t.sf(np.abs(z), df=7)  # Mitsuba's 8 passes
    # Šidák at 0.01 over the texels, and t(7)'s share of |z| > 3 (2.0%) with margin.
    assert p.min() > 1 - (1 - ALPHA) ** (1 / p.size), p.min()
    assert (np.abs(z) > 3).mean() < 0.03
    # The layout is pinned: the same matcap mirrored left-right fails.
    zf = (cm[:, ::-1] - mm)[inside] / np.sqrt(cv[:, ::-1][inside] + mv[inside])
    assert (np.abs(zf) > 3).mean() > 0.1


def test_a_mirrors_matcap_is_its_sphere_map_and_far_away_the_two_lookups_agree():
    s = Scene.mirror_sphere("courtyard", width=64, height=64)
    img, _ = build_matcap(s, size=128)
    plain = _core.latlong_to_spheremap(s.environment.image(), 128, samples=s.approximation.samples)
    assert np.array_equal(img, plain)
    # Seen from 100x farther with a 100x narrower field, every pixel views the sphere along
    # nearly the camera axis: the matcap (by the normal) and the sphere map (by R) agree.
    far = s.with_camera(origin=(0.0, 0.0, 400.0), fov=0.4)
    mc = render_scene(far, "matcap").color
    sp = render_scene(far, "spheremap-pixel").color
    mask = render_scene(far, "exact").mask
    near_mc = render_scene(s, "matcap").color
    near_sp = render_scene(s, "spheremap-pixel").color
    far_err = float(np.abs(mc - sp)[mask].mean())
    near_err = float(np.abs(near_mc - near_sp)[render_scene(s, "exact").mask].mean())
    # Perspective is the matcap's error source here: 100x smaller angles, far smaller error.
    assert far_err < 0.1 * near_err, (far_err, near_err)


@pytest.mark.gl
def test_gl_matcap_shader_agrees_with_the_cores_matcap():
    from spheremap.gl.render import render_gl
    from spheremap.study import conformance as conf

    scene = load_library_scene("matcap_bowl").with_camera(samples=1)
    core = render_scene(scene, "matcap")
    g = render_gl(scene, "matcap", smap=core.map)
    assert int((g.mask != core.mask).sum()) == 0
    both = g.mask & core.mask
    rel = conf.relative_difference(g.color, core.color)[both]
    # The GL conformance bounds (study/conformance.py): float32 level.
    assert np.quantile(rel, 0.99) <= conf.BOUNDS["p99_rel"]
    assert (rel > conf.OUTLIER_REL).mean() <= conf.BOUNDS["outlier_fraction"]
    # A matcap turned upside down is caught.
    flipped = replace(core.map, map=type(core.map.map)("sphere_gl", core.map.map.image[::-1]))
    bad = render_gl(scene, "matcap", smap=flipped)
    assert np.quantile(conf.relative_difference(bad.color, core.color)[both], 0.99) > 0.1


def test_a_file_matcap_is_a_material_for_any_mesh():
    text = f"""
[camera]
origin = [0, 2.5, 4]
[[objects]]
type = "generated"
generator = "torus"
material = {{type = "matcap", file = "{MATCAP}", layer = "specular"}}
"""
    s = parse_scene(text)
    out = render_scene(s)
    assert out.method == "matcap" and out.mask.sum() > 1000
    img = s.material.matcap_image()
    hit = out.color[out.mask]
    # Every drawn value is a bilinear blend of the matcap's texels: within its range.
    assert np.isfinite(hit).all() and hit.min() >= img.min() - 1e-6
    assert hit.max() <= img.max() + 1e-6
    other = replace(s.objects[0], material=replace(s.material, layer="diffuse"))
    diffuse = render_scene(replace(s, objects=(other,)))
    assert not np.allclose(diffuse.color[out.mask], hit)  # the layer is really read


def test_mitsubas_matcap_route_is_asked_for_explicitly():
    s = load_library_scene("matcap_bowl")
    s = replace(s, approximation=replace(s.approximation, matcap="mitsuba"))
    with pytest.raises(SceneError, match="mitsuba_matcap"):
        render_scene(s, "matcap")
