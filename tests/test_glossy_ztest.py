"""The core's exact render of rough and diffuse objects against Mitsuba, by the per-pixel
Z-test in Mitsuba's style (tests/test_ztest.py; Mitsuba's ``src/render/tests/test_renders.py``):
for every glossy scene of the library the core's Monte-Carlo render (its own per-pixel
variance) and Mitsuba's (the committed reference's 16 seeded passes, or for a concave mesh a
one-bounce render made here: the core draws one bounce) must agree within their noise, and a
10% error in the roughness or the albedo must not.

Per pixel and channel, ``z = (core - mitsuba) / sqrt(var_core + var_mitsuba)`` with each
variance that of the mean, judged as Student's t with ``passes - 1`` degrees of freedom
(Mitsuba's variance comes from its passes; the core's from 256 samples is nearly exact, which
makes the test conservative). Two criteria: the smallest p-value above the Šidák threshold
for a family-wise false-rejection rate of 0.01 (what Mitsuba's own tests use), and the share of
``|z| > 3`` below 1.5% (t with 15 dof puts 0.9% there; 1.5% allows the binomial spread of 5e4
tests and flags a bias confined to a few percent of the pixels, which the min-p test alone
misses)."""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from spheremap.mitsuba import cache
from spheremap.mitsuba.scene import render_ground_truth
from spheremap.scene import parse_scene
from spheremap.scene.library import glossy_scene_names
from spheremap.scene.render import render_material
from spheremap.study.decomposition import with_depth

pytestmark = pytest.mark.mitsuba

ALPHA = 0.01
TAIL = 0.015
#: Rays per pixel of the core's render (its variance is estimated from them).
CORE_SPP = 256
#: Mesh scenes (their reference has interreflections; the core draws one bounce).
SLOW = ("glossy_torus", "matcap_bowl")


@functools.cache
def _mitsuba_one_bounce(name: str):
    """The scene's Mitsuba render with the core's light transport: the committed reference
    when the object is convex (one bounce is all there is), else rendered here at
    ``max_depth = 2``. (mean, variance of the mean, degrees of freedom)."""
    ref = cache.load_reference(name)
    m = ref.manifest
    if ref.scene.objects[ref.scene.mirror_index()].convex:
        assert ref.variance is not None
        return ref.scene, ref.image, ref.variance / (m["spp"] * m["passes"]), m["passes"] - 1
    gt = render_ground_truth(with_depth(ref.scene, 2))
    assert gt.variance is not None
    return ref.scene, gt.image, gt.variance / (gt.spp * gt.passes), gt.passes - 1


def z_test(core, core_var, mean, var, dof):
    """(smallest p, Šidák threshold, share of |z| > 3) over pixels with some variance; pixels
    where both variances are 0 (nothing random reaches them) must agree to float32."""
    v = core_var.astype(np.float64) + var.astype(np.float64)
    zero = v == 0
    assert np.allclose(core[zero], mean[zero], rtol=1e-6, atol=1e-7)
    z = np.abs(core.astype(np.float64) - mean)[~zero] / np.sqrt(v[~zero])
    p = 2 * stats.t.sf(z, df=dof)
    return float(p.min()), 1 - (1 - ALPHA) ** (1 / p.size), float((z > 3).mean())


def _case(name):
    return pytest.param(name, marks=[pytest.mark.slow] if name in SLOW else [])


def test_the_library_has_the_issues_glossy_scenes():
    names = set(glossy_scene_names())
    assert {"glossy_ggx005", "glossy_ggx02_sun", "glossy_ggx05", "diffuse_sphere"} <= names
    assert {"glossy_torus", "matcap_bowl"} <= names
    assert len(names) >= 6


@pytest.mark.parametrize("name", [_case(n) for n in glossy_scene_names()])
def test_the_cores_exact_render_passes_mitsubas_z_test(name, request):
    scene, mean, var, dof = _mitsuba_one_bounce(name)
    out = render_material(scene, "exact", samples=CORE_SPP)
    assert out.variance is not None
    request.node.user_properties.append(
        ("images", {"core.exr": out.color, "mitsuba.exr": mean, "mitsuba_var.exr": var})
    )
    p, threshold, tail = z_test(out.color, out.variance, mean, var, dof)
    assert p > threshold, (p, threshold)
    assert tail < TAIL, tail


@pytest.mark.parametrize(
    ("name", "change", "spp"),
    [
        ("glossy_ggx02_sun", {"alpha": 0.25}, CORE_SPP),  # 25% rougher
        # 10% rougher needs the core's own noise lower to be seen under the sun (measured at
        # 256 spp: 0.8% of |z| > 3, at 1024: 2.5%).
        pytest.param("glossy_ggx02_sun", {"alpha": 0.22}, 1024, marks=pytest.mark.slow),
        ("glossy_ggx05", {"distribution": "beckmann"}, CORE_SPP),  # the other distribution
        ("diffuse_sphere", {"color": (0.7, 0.55, 0.3)}, CORE_SPP),  # 10% more green
    ],
)
def test_the_z_test_rejects_a_wrong_material(name, change, spp):
    scene, mean, var, dof = _mitsuba_one_bounce(name)
    obj = scene.objects[0]
    wrong = replace(scene, objects=(replace(obj, material=replace(obj.material, **change)),))
    out = render_material(wrong, "exact", samples=spp)
    p, threshold, tail = z_test(out.color, out.variance, mean, var, dof)
    assert p < threshold or tail > TAIL, (p, threshold, tail)


FURNACE = """
[camera]
width = 64
height = 64
samples = 64
[reference]
passes = 16
[environment]
procedural = "constant"
color = [1, 1, 1]
resolution = 16
[[objects]]
type = "sphere"
material = {type = "roughconductor", alpha = %s, distribution = "%s"}
"""


@pytest.mark.parametrize("alpha", [0.2, 0.6])
def test_mitsubas_white_furnace_is_the_split_sums_albedo_curve(alpha):
    """In a constant environment of 1 a rough conductor shows its directional albedo E(n·v):
    Mitsuba's render, per pixel, against the core's split-sum render (prefiltered value 1 times
    the DFG albedo curve, 8x8 stratified rays per pixel): an independent check of the albedo
    table, which the glossy map methods multiply by."""
    scene = parse_scene(FURNACE % (alpha, "ggx"))
    gt = render_ground_truth(scene)
    core = render_material(scene, "spheremap-pixel", samples=64)
    hit = gt.mask & (core.coverage == 1.0)
    var = gt.variance / (gt.spp * gt.passes)
    # The core's render is deterministic here (the albedo curve): only Mitsuba's variance.
    p, threshold, tail = z_test(
        core.color[hit], np.zeros_like(var[hit]), gt.image[hit], var[hit], gt.passes - 1
    )
    assert p > threshold and tail < TAIL, (p, threshold, tail)
    assert core.color[hit].max() <= 1.0 and core.color[hit].min() > 0.5
    # A 2% error in the curve is seen (the furnace's noise is small).
    p, threshold, tail = z_test(
        0.98 * core.color[hit], np.zeros_like(var[hit]), gt.image[hit], var[hit], gt.passes - 1
    )
    assert p < threshold or tail > TAIL
