"""The comparison suite over the scene library (``references/scenes``): scene x method x
sphere-map size against the committed Mitsuba references.

What it holds:
- the reference cache is fresh for this checkout and this Mitsuba;
- self-validation: the core's ``exact`` matches Mitsuba (``max_depth = 2``, the mirror
  alone) to float32 level at pixel centres, and the cached reference itself on the distant
  scenes (silhouettes excluded and counted: :func:`spheremap.decomposition.metric_region`);
- each map method's error against the reference falls with the map size at the measured
  log-log rate (or, eye-locked, does not fall), and is always above the renderers' agreement;
- the decomposition's expected ordering per scene.

On failure the images, the error map and the region are written under ``test-failures/``
(tests/conftest.py). The default run takes the pixel-centre sphere scenes at two sizes; the
``slow`` marker adds every library scene, method and size.
"""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pytest

from spheremap import metrics
from spheremap.mitsuba import cache as references
from spheremap.mitsuba.capture import build_map
from spheremap.mitsuba.scene import render_ground_truth
from spheremap.report.style import loglog_slope
from spheremap.scene import render as sr
from spheremap.scene.library import mirror_scene_names
from spheremap.study import decomposition as dec

pytestmark = pytest.mark.mitsuba

SIZES = (32, 64, 128, 256)
#: Default-run cases; everything else in the library is ``slow``.
FAST_SCENES = ("hdri_sphere", "hdr_sun", "moved_camera")
FAST_SIZES = (64, 256)
MESH_SCENES = ("lowpoly", "torus", "bowl")
#: The view the stale / eye-locked maps were made from (the default camera, on the +Z axis).
MAP_FROM = (0.0, 0.0, 4.0)
#: Map methods measured per scene (spheremap-vertex needs a mesh; the view-dependence ones
#: a camera off the map's view).
METHODS = {
    "hdri_sphere": ("spheremap-pixel",),
    "hdr_sun": ("spheremap-pixel",),
    "moved_camera": ("spheremap-pixel", "spheremap-stale", "spheremap-eyelocked"),
    "parallax": ("spheremap-pixel",),
    "lowpoly": ("spheremap-pixel", "spheremap-vertex"),
    "torus": ("spheremap-pixel",),
    "bowl": ("spheremap-pixel",),
}
#: Log-log slope of the object RMSE against the map size over 32..256 (against the cached
#: reference, 4 map samples per texel side), measured (llvm_ad_rgb, this commit):
#:   hdri_sphere pixel   1.24, 0.905, 0.623, 0.366  -> -0.58
#:   hdr_sun pixel       715, 577, 377, 211         -> -0.59
#:   moved_camera pixel  14.3, 9.7, 6.15, 3.2       -> -0.71
#:   moved_camera stale  14.7, 11.5, 6.21, 3.72     -> -0.68
#:   moved_camera eyelocked 17.3, 19.0, 20.6, 22.5  -> +0.12 (the rotated environment: no
#:                                                    convergence, the error grows as the
#:                                                    map sharpens)
#:   parallax pixel      1.36, 1.23, 0.341, 0.189     -> -1.04 (fire_ray map: noisy small maps)
#:   lowpoly pixel       1.28, 0.957, 0.635, 0.38   -> -0.58
#:   lowpoly vertex      1.43, 1.46, 1.56, 1.67     -> +0.08 (per-vertex interpolation across
#:                                                    80 faces does not converge with size)
#:   torus pixel         1.35, 1.17, 1.05, 0.978    -> -0.16 (a floor: the self-reflection
#:                                                    the sphere map cannot show)
#:   bowl pixel          11.9, 13.0, 15.5, 16.4     -> +0.16 (self-reflection dominates and a
#:                                                    sharper map sharpens the wrong image)
#: Far slower than bilinear's second order: the rim of a sphere map (directions near -Z)
#: is singular, and the mirror's outer pixels sample it, so the error is led by the rim.
#: The band (+-0.15) is about the spread of the slope between scenes; a change of
#: parametrization, filter or sampling moves it by more.
SLOPES = {
    ("hdri_sphere", "spheremap-pixel"): -0.58,
    ("hdr_sun", "spheremap-pixel"): -0.59,
    ("moved_camera", "spheremap-pixel"): -0.71,
    ("moved_camera", "spheremap-stale"): -0.68,
    ("moved_camera", "spheremap-eyelocked"): 0.12,
    ("parallax", "spheremap-pixel"): -1.04,
    ("lowpoly", "spheremap-pixel"): -0.58,
    ("lowpoly", "spheremap-vertex"): 0.08,
    ("torus", "spheremap-pixel"): -0.16,
    ("bowl", "spheremap-pixel"): 0.16,
}
SLOPE_BAND = 0.15
#: See tests/test_decomposition.py: the core's exact vs Mitsuba per pixel, relative to the
#: region's peak (measured max 4.7e-5, 4x margin).
FLOAT32_PEAK = 2e-4


def _slow_unless(fast: bool):
    return () if fast else (pytest.mark.slow,)


def _scene_cases():
    # The mirror scenes: the glossy ones have their own suite (tests/test_glossy_*.py).
    return [pytest.param(n, marks=_slow_unless(n in FAST_SCENES)) for n in mirror_scene_names()]


def _method_cases(sizes=None):
    out = []
    for n in mirror_scene_names():
        for m in METHODS.get(n, ("spheremap-pixel",)):
            fast = n in FAST_SCENES
            if sizes is None:
                out.append(pytest.param(n, m, marks=_slow_unless(fast)))
            else:
                for s in sizes:
                    out.append(pytest.param(n, m, s, marks=_slow_unless(fast and s in FAST_SIZES)))
    return out


@functools.cache
def _reference(name: str):
    cached = references.load_reference(name)
    scene = cached.scene
    scene = replace(scene, approximation=replace(scene.approximation, map_from=MAP_FROM))
    return scene, cached.image


@functools.cache
def _mirror_alone(name: str, max_depth: int | None = None):
    scene, _ = _reference(name)
    s = dec.mirror_alone(scene)
    if max_depth is not None:
        s = dec.with_depth(s, max_depth)
    return render_ground_truth(s)


@functools.cache
def _render(name: str, method: str, size: int | None = None):
    scene, _ = _reference(name)
    if size is not None:
        scene = replace(scene, approximation=replace(scene.approximation, size=size))
    smap = None if method == "exact" else build_map(scene, method)
    return sr.render_scene(scene, method, smap=smap, samples=dec.core_samples(scene))


@functools.cache
def _region(name: str):
    return dec.metric_region(_mirror_alone(name).mask, _render(name, "exact").mask)


def _register(request, **images):
    out = {}
    for k, v in images.items():
        out[f"{k}.exr"] = np.asarray(v, dtype=np.float32)
    request.node.user_properties.append(("images", out))


@pytest.mark.parametrize("name", references.scene_names())
def test_reference_is_fresh(name):
    # check_mitsuba: the manifest's Mitsuba version and variant are this machine's.
    cached = references.load_reference(name, check_mitsuba=True)
    assert cached.image.shape == (cached.scene.camera.height, cached.scene.camera.width, 3)
    assert metrics.finiteness(cached.image).ok


@pytest.mark.parametrize("name", _scene_cases())
def test_exact_matches_mitsuba(name, request):
    scene, ref = _reference(name)
    exact = _render(name, "exact")
    depth2 = _mirror_alone(name, 2)
    region, excluded = _region(name)
    _register(request, mitsuba=depth2.image, exact=exact.color, region=region)
    metrics.check_finite(exact.color, "exact")
    assert region.sum() > 1000  # the mirror covers a good part of a 128² frame
    assert 0 < excluded < 0.2 * region.sum()  # only the silhouette ring is left out
    diff = np.abs(exact.color - depth2.image)[region]
    if scene.camera.samples == 1:
        peak = float(np.abs(depth2.image[region]).max())
        assert diff.max() <= FLOAT32_PEAK * peak
        if scene.distant_only and scene.objects[0].convex:
            # distant scene: the cached reference itself is what exact reproduces
            assert np.abs(exact.color - ref)[region].max() <= FLOAT32_PEAK * peak
    else:
        # supersampled (diffuse props): the same rays per pixel, agreement at Mitsuba's
        # noise: the error is within 1.5x the noise's RMSE (measured 0.21 vs 0.26, parallax).
        var = depth2.variance / (depth2.spp * depth2.passes)
        noise = float(np.sqrt(var[region].mean()))
        assert metrics.rmse(exact.color, depth2.image, region) <= 1.5 * noise


@pytest.mark.parametrize(("name", "method", "size"), _method_cases(SIZES))
def test_map_method_against_reference(name, method, size, request):
    _, ref = _reference(name)
    region, _ = _region(name)
    out = _render(name, method, size)
    err = metrics.error_map(out.color, ref)
    _register(request, reference=ref, test=out.color, error=np.where(region, err, 0), region=region)
    metrics.check_finite(out.color, method)
    e = metrics.rmse(out.color, ref, region)
    scene, _ = _reference(name)
    if scene.camera.samples == 1:
        # The approximation's error is measurable: far above the renderers' agreement
        # (supersampled scenes: the agreement is Mitsuba's noise, test_exact_matches_mitsuba).
        floor = metrics.rmse(_render(name, "exact").color, _mirror_alone(name, 2).image, region)
        assert e > 10 * floor
    if size > SIZES[0] and SLOPES[(name, method)] < -0.3:  # converging: each doubling helps
        assert e < metrics.rmse(_render(name, method, size // 2).color, ref, region)


@pytest.mark.parametrize(("name", "method"), _method_cases())
def test_error_falls_with_map_size(name, method, request):
    _, ref = _reference(name)
    region, _ = _region(name)
    errors = [metrics.rmse(_render(name, method, s).color, ref, region) for s in SIZES]
    slope = loglog_slope(SIZES, errors)
    assert slope is not None
    expected = SLOPES[(name, method)]  # a new scene or method needs its measured slope
    assert abs(slope - expected) <= SLOPE_BAND, (
        f"{name} {method}: errors {errors}, slope {slope:.3f}, expected {expected}"
    )


#: The decomposition's expected ordering: (larger step, smaller step) pairs of RMSE, steps
#: that must be exactly zero (both renders made here), and ``reproduced``: S0 (the committed
#: reference) equals a fresh S1 up to another CPU's JIT (references.REPRODUCTION_PEAK).
ORDERING = {
    "hdri_sphere": {"zero": ("S1->S2",), "reproduced": True, "above": [("S3->S4", "S2->S3")]},
    "hdr_sun": {"zero": ("S1->S2",), "reproduced": True, "above": [("S3->S4", "S2->S3")]},
    "moved_camera": {"zero": ("S1->S2",), "reproduced": True, "above": [("S3->S4", "S2->S3")]},
    "parallax": {"zero": ("S1->S2",), "above": [("S0->S1", "S3->S4"), ("S4->S5", "S3->S4")]},
    "torus": {"reproduced": True, "above": [("S1->S2", "S2->S3")]},
    "bowl": {"reproduced": True, "above": [("S1->S2", "S2->S3")]},
    "lowpoly": {"reproduced": True, "above": [("S3->S4", "S2->S3")]},
}


@pytest.mark.parametrize("name", _scene_cases())
def test_decomposition_ordering(name):
    d = dec.decompose(name)
    rows = {r["step"]: r for r in d.rows()}
    want = ORDERING[name]
    for step in want.get("zero", ()):
        assert rows[step]["max_abs"] == 0.0, step
    if want.get("reproduced"):
        err = references.reproduction_error(d.step("S1").image, d.step("S0").image, d.region)
        assert err <= references.REPRODUCTION_PEAK
    for big, small in want["above"]:
        assert rows[big]["rmse"] > rows[small]["rmse"], (big, small)
