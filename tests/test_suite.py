"""The comparison suite over the scene library (``references/scenes``): scene x method x
sphere-map size against the committed Mitsuba references.

What it holds, each against theory or an independent answer:
- the reference cache is fresh for this checkout and this Mitsuba;
- self-validation: the core's ``exact`` matches Mitsuba (``max_depth = 2``, the mirror
  alone) to float32 level at pixel centres, and the cached reference itself on the distant
  scenes (silhouettes excluded and counted: :func:`spheremap.decomposition.metric_region`);
- every per-size case against an independent answer (``tests/independent.py``: the map and
  its lookup rebuilt in numpy from the documented formulas), so that a wrong map of the
  right magnitude fails — shown by injecting a flipped and a slightly rotated one;
- convergence from theory: on a smooth environment, on the smooth part of the map, the
  error of every converging method is second order in the texel size (e(N)/e(2N) -> 4),
  and a half-texel misregistration (first order) fails that;
- where the approximation has a floor, the error does not fall below it, and the floor is
  checked against an independent measurement of its cause: the rotated environment
  (eye-locked), the second bounce Mitsuba sees and the map cannot (torus, bowl), the
  per-vertex interpolation (the pixel method on the same map), the nearby objects that the
  captured map puts at infinity (parallax);
- on the library's own environments (real HDRIs, no closed form), every doubling of a
  converging method's map lowers its error; the measured log-log slopes are kept only as a
  labelled regression guard (:data:`SNAPSHOT_SLOPES`);
- the decomposition's expected ordering per scene.

On failure the images, the error map and the region are written under ``test-failures/``
(tests/conftest.py). The default run takes the pixel-centre sphere scenes at two sizes; the
``slow`` marker adds every library scene, method and size.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import replace

import numpy as np
import pytest

import independent as ind
import spheremap as sm
from spheremap import metrics
from spheremap.mitsuba import cache as references
from spheremap.mitsuba.capture import build_map
from spheremap.mitsuba.scene import render_ground_truth
from spheremap.report.style import loglog_slope
from spheremap.scene import render as sr
from spheremap.scene.library import mirror_scene_names
from spheremap.scene.model import Environment
from spheremap.study import decomposition as dec

pytestmark = pytest.mark.mitsuba

SIZES = (32, 64, 128, 256)
#: Default-run cases; everything else in the library is ``slow``.
FAST_SCENES = ("hdri_sphere", "hdr_sun", "moved_camera")
FAST_SIZES = (64, 256)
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
#: Methods whose error has a floor that does not fall with the map's size (the floor and its
#: cause are tested one by one below); every other case converges.
FLOORED = {
    ("moved_camera", "spheremap-eyelocked"),
    ("lowpoly", "spheremap-vertex"),
    ("torus", "spheremap-pixel"),
    ("bowl", "spheremap-pixel"),
}
#: REGRESSION GUARD, not a theory check: the log-log slopes of the object RMSE against the
#: map size over 32..256 measured at the commit that introduced them (llvm_ad_rgb):
#:   hdri_sphere pixel 1.24, 0.905, 0.623, 0.366 -> -0.58; hdr_sun pixel -> -0.59;
#:   moved_camera pixel -0.71, stale -0.68, eye-locked +0.12; parallax pixel -1.04;
#:   lowpoly pixel -0.58, vertex +0.08; torus pixel -0.16; bowl pixel +0.16.
#: Real HDRIs have detail at every scale and the mirror's outer pixels sample the map's
#: singular rim, so no closed form gives these; the theory checks are the smooth-environment
#: test (second order) and the floors. A slope leaving its band (+-0.15, about the spread
#: between scenes) means the parametrization, filter or sampling changed: look, then update.
SNAPSHOT_SLOPES = {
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
SNAPSHOT_BAND = 0.15
#: See tests/test_decomposition.py: the core's exact vs Mitsuba per pixel, relative to the
#: region's peak (measured max 4.7e-5, 4x margin).
FLOAT32_PEAK = 2e-4
#: The core's render against the independent numpy render of the same map, as a fraction of
#: the approximation's own error at that size. Both evaluate the same formulas; they differ
#: by float32 (the map's texels, the core's f32 mesh normals) against float64 and by the
#: rays' construction (GL matrices against the core's camera, ~1e-7 rad), which moves a
#: lookup by ~1e-5 texels: measured at most 2.1e-6 of the error (torus at 256, whose inner
#: side reflects towards the stretched rim), 50x below this. A wrong map of the right
#: magnitude differs from the right one by the order of the error itself (measured 1.3 and 2.8
#: of it for the injected maps of test_a_wrong_map_of_the_right_magnitude_fails).
AGREE = 1e-4


def _slow_unless(fast: bool):
    return () if fast else (pytest.mark.slow,)


def _scene_cases():
    # The mirror scenes: the glossy ones have their own suite (tests/test_glossy_*.py).
    return [pytest.param(n, marks=_slow_unless(n in FAST_SCENES)) for n in mirror_scene_names()]


def _method_cases(sizes=None, keep=lambda n, m: True):
    out = []
    for n in mirror_scene_names():
        for m in METHODS.get(n, ("spheremap-pixel",)):
            if not keep(n, m):
                continue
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


def _sized(scene, size: int | None):
    if size is None:
        return scene
    return replace(scene, approximation=replace(scene.approximation, size=size))


@functools.cache
def _mirror_alone(name: str, max_depth: int | None = None):
    scene, _ = _reference(name)
    s = dec.mirror_alone(scene)
    if max_depth is not None:
        s = dec.with_depth(s, max_depth)
    return render_ground_truth(s)


@functools.cache
def _map(name: str, method: str, size: int):
    scene, _ = _reference(name)
    return build_map(_sized(scene, size), method)


@functools.cache
def _render(name: str, method: str, size: int | None = None):
    scene, _ = _reference(name)
    smap = None if method == "exact" else _map(name, method, size or scene.approximation.size)
    return sr.render_scene(_sized(scene, size), method, smap=smap, samples=dec.core_samples(scene))


@functools.cache
def _region(name: str):
    return dec.metric_region(_mirror_alone(name).mask, _render(name, "exact").mask)


@functools.cache
def _errors(name: str, method: str) -> tuple[float, ...]:
    _, ref = _reference(name)
    region, _ = _region(name)
    return tuple(metrics.rmse(_render(name, method, s).color, ref, region) for s in SIZES)


def _register(request, **images):
    out = {}
    for k, v in images.items():
        out[f"{k}.exr"] = np.asarray(v, dtype=np.float32)
    request.node.user_properties.append(("images", out))


def _independent(name: str, method: str, size: int, smap: np.ndarray):
    """The independent render of ``smap`` (tests/independent.py) and its all-rays-hit mask."""
    scene, _ = _reference(name)
    view = sr.map_view(scene, method)
    return ind.render(scene, method, smap, view, dec.core_samples(scene))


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


# --- each per-size case against an independent answer ----------------------------------------


@pytest.mark.parametrize(("name", "method", "size"), _method_cases(SIZES))
def test_map_method_against_reference(name, method, size, request):
    scene, ref = _reference(name)
    region, _ = _region(name)
    out = _render(name, method, size)
    built = _map(name, method, size)
    err = metrics.error_map(out.color, ref)
    _register(request, reference=ref, test=out.color, error=np.where(region, err, 0), region=region)
    metrics.check_finite(out.color, method)
    e = metrics.rmse(out.color, ref, region)
    if scene.camera.samples == 1:
        # The approximation's error is measurable: far above the renderers' agreement
        # (supersampled scenes: the agreement is Mitsuba's noise, test_exact_matches_mitsuba).
        floor = metrics.rmse(_render(name, "exact").color, _mirror_alone(name, 2).image, region)
        assert e > 10 * floor
    if built.route == "latlong":
        # The map itself, texel by texel, against a numpy build from the documented formulas
        # (k² stratified points per texel inside the disk, Mitsuba's lat-long pixel rule):
        # float32 rounding of the core's texels (6e-8 relative) and its fast atan2 (2e-11
        # rad): 1e-6 of each texel's value plus 1e-8 of the map's largest (measured at most
        # 8.3e-8 relative over every scene and size).
        want = ind.sphere_map(
            scene.environment.image(), size, scene.approximation.samples, sr.map_view(scene, method)
        )
        got = built.map.image.astype(np.float64)
        assert np.all(np.abs(got - want) <= 1e-6 * np.abs(want) + 1e-8 * np.abs(want).max())
    # The render: the core's against numpy's lookup of the same map on the mirror's pixels.
    indep, full = _independent(name, method, size, built.map.image)
    where = region & full
    assert where.sum() > 0.8 * region.sum()
    assert metrics.rmse(out.color, indep, where) <= AGREE * e, (name, method, size)
    # Converging methods: each doubling helps (see test_error_falls_with_map_size).
    if size > SIZES[0] and (name, method) not in FLOORED:
        assert e < metrics.rmse(_render(name, method, size // 2).color, ref, region)


def test_a_wrong_map_of_the_right_magnitude_fails():
    """The injection: maps as wrong as a bug would make them — the right map with its rows
    flipped, and a map made for a view rotated by 1.5 texels — pass what the suite used to
    check (an error far above the renderers' floor), but not the independent answer."""
    name, method, size = "hdri_sphere", "spheremap-pixel", 64
    scene, ref = _reference(name)
    region, _ = _region(name)
    right = _map(name, method, size).map.image
    e = metrics.rmse(_render(name, method, size).color, ref, region)
    floor = metrics.rmse(_render(name, "exact").color, _mirror_alone(name, 2).image, region)
    angle = 1.5 * 4.0 / size  # 1.5 texels at the map's centre (4/N rad per texel)
    c, s = math.cos(angle), math.sin(angle)
    tilt = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    view = sr.map_view(scene, method)
    rotated = sm.latlong_to_spheremap(
        scene.environment.image(), size, samples=scene.approximation.samples, view=view @ tilt
    )
    indep, full = _independent(name, method, size, right)
    where = region & full
    for wrong, label in ((right[::-1].copy(), "flipped"), (rotated, "rotated")):
        smap = sr.MapBuild(sm.EnvMap("sphere_gl", wrong), "latlong", 0.0, 0)
        out = sr.render_scene(_sized(scene, size), method, smap=smap)
        ew = metrics.rmse(out.color, ref, region)
        assert ew > 10 * floor, label  # the old per-size check passes it
        if label == "rotated":
            assert ew < 2 * e  # the right magnitude: within 2x of the right map's (1.76x)
        # ...the independent answer does not: it differs by the order of the error itself
        # (measured 2.8 e flipped, 1.3 e rotated; the bound is 100 AGREE e = 0.01 e).
        assert metrics.rmse(out.color, indep, where) > 100 * AGREE * e, label


# --- convergence from theory: a smooth environment ---------------------------------------------


def _smooth_env(w: int = 2048) -> np.ndarray:
    """A lat-long image of a quadratic function of the direction (positive, smooth: spherical
    harmonics of degree <= 2), 2048 x 1024 so that its own texels (3e-3 rad) are 5x finer than
    the finest map's (0.016 rad at N = 256)."""
    h = w // 2
    u = (np.arange(w) + 0.5) / w
    v = np.arange(h) / (h - 1)
    d = sm.latlong_dir(np.stack(np.meshgrid(u, v), -1))
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack(
        [
            1 + 0.5 * x + 0.3 * y * y + 0.2 * x * z + 0.25 * z,
            1 + 0.4 * y - 0.3 * x * y + 0.2 * z * z,
            1.2 - 0.5 * z + 0.3 * x * x - 0.2 * y,
        ],
        -1,
    ).astype(np.float32)


#: The smooth part of the map: reflections more than 60° from the eye's -Z (disk radius
#: r = sin(θ/2) <= sin 60°, anisotropy 1/(1 - r²) <= 4), where the map's texel is at most
#: 8/N rad and the environment's second derivatives are bounded.
SMOOTH_FROM_BACK = math.radians(60.0)


@functools.cache
def _smooth(name: str):
    scene, _ = _reference(name)
    scene = dec.mirror_alone(scene)
    scene = replace(scene, environment=Environment.from_array(_smooth_env(), "smooth"))
    return replace(scene, camera=replace(scene.camera, samples=1))


def _smooth_errors(name: str, method: str, shift: bool = False) -> list[float]:
    scene = _smooth(name)
    truth = sr.render_scene(scene, "exact")
    # The reflected direction of each pixel centre in the map's eye space (where its rim is),
    # from the independent ray cast (tests/independent.py): Mᵀ R for the stale map made for
    # view M, Fᵀ R otherwise.
    g = ind.geometry(scene, 1)
    r = ind.reflect(g["d"], g["n"])[:, :, 0]
    f = ind._frame(scene)
    r_eye = r @ (sr.map_view(scene, method) if method == "spheremap-stale" else f)
    from_back = np.arctan2(np.hypot(r_eye[..., 0], r_eye[..., 1]), -r_eye[..., 2])
    region = dec.erode(truth.mask, 1) & g["hit"][:, :, 0] & (from_back > SMOOTH_FROM_BACK)
    region &= np.any(truth.color > 0, axis=-1)  # exact's black second bounces (concave)
    assert region.sum() > 2000
    env = scene.environment.image()
    if method == "spheremap-eyelocked":
        # Eye-locked converges to the environment rotated by M Fᵀ (the map's view M): its
        # truth is that lookup, not exact.
        m = sr.map_view(scene, method)
        want = ind.latlong_lookup(env, r @ f @ m.T)
    else:
        want = truth.color
    out = []
    for n in SIZES:
        s = replace(scene, approximation=replace(scene.approximation, size=n))
        smap = sr.latlong_map(s, n, s.approximation.samples, view=sr.map_view(s, method))
        if shift:
            # The wrong input: the map misregistered by half a texel along x (the mean of
            # neighbouring columns), an error of first order in the texel size.
            img = smap.map.image
            img = np.concatenate([0.5 * (img[:, :-1] + img[:, 1:]), img[:, -1:]], axis=1)
            smap = sr.MapBuild(sm.EnvMap("sphere_gl", img.astype(np.float32)), "latlong", 0, 0)
        got = sr.render_scene(s, method, smap=smap).color
        out.append(metrics.rmse(got, want, region))
    return out


#: Bilinear interpolation of box-filtered texels is second order: e(N) = K h² (1 + c h² + ...)
#: with h the texel size (no h³ term: both the box and the bilinear kernel are symmetric
#: about the texel centre, and the RMS averages the sub-texel phase), so e(N)/e(2N) = 4 (1 +
#: ¾ c h² + ...). For an environment of degree <= 2 (frequencies l <= 2) and texels of at most
#: 8/N rad on the smooth part, c h² ~ (l·8/N)²/12 <= 2% at N = 32 and 0.1% at N = 128: each
#: ratio within 4 ± 0.2 (±5%, 3x that), i.e. a local slope of -2 ± 0.07. Measured: 3.94-4.06
#: (fitted slopes -1.989 to -2.002) for every case; the half-texel-shifted map: 2.01-2.04.
#: The source panorama's own interpolation adds an N-independent term ~(3e-3/0.016)² = 3% of
#: the error at N = 256, in quadrature 0.1%.
RATIO = (3.8, 4.2)


@pytest.mark.parametrize(
    ("name", "method"),
    [
        pytest.param("hdri_sphere", "spheremap-pixel"),
        pytest.param("moved_camera", "spheremap-stale"),
        pytest.param("moved_camera", "spheremap-eyelocked"),
        pytest.param("lowpoly", "spheremap-pixel", marks=pytest.mark.slow),
        pytest.param("torus", "spheremap-pixel", marks=pytest.mark.slow),
    ],
)
def test_error_is_second_order_on_a_smooth_environment(name, method):
    e = _smooth_errors(name, method)
    ratios = [a / b for a, b in itertools.pairwise(e)]
    assert all(RATIO[0] <= r <= RATIO[1] for r in ratios), (e, ratios)
    assert abs(loglog_slope(SIZES, e) + 2.0) <= 0.07


def test_a_half_texel_misregistration_is_first_order_and_fails():
    e = _smooth_errors("hdri_sphere", "spheremap-pixel", shift=True)
    ratios = [a / b for a, b in itertools.pairwise(e)]
    # A shift of half a texel is an error ∝ h: the ratio tends to 2 (measured 2.01-2.04),
    # far outside 4 ± 0.2.
    assert all(r < RATIO[0] for r in ratios[1:]), ratios


# --- the library's own environments -------------------------------------------------------------


@pytest.mark.parametrize(("name", "method"), _method_cases(keep=lambda n, m: (n, m) not in FLOORED))
def test_error_falls_with_map_size(name, method):
    errors = _errors(name, method)
    # The map converges to the environment, so every doubling lowers the error towards the
    # renderers' floor (which test_map_method_against_reference shows is > 10x below).
    assert all(b < a for a, b in itertools.pairwise(errors)), errors
    # REGRESSION GUARD (see SNAPSHOT_SLOPES): not a law, a change detector.
    slope = loglog_slope(SIZES, errors)
    assert slope is not None and abs(slope - SNAPSHOT_SLOPES[(name, method)]) <= SNAPSHOT_BAND


@pytest.mark.parametrize(
    ("name", "method"),
    [pytest.param(n, m, marks=_slow_unless(n in FAST_SCENES)) for n, m in sorted(FLOORED)],
)
def test_floored_methods_keep_their_snapshot_slope(name, method):
    slope = loglog_slope(SIZES, _errors(name, method))
    # REGRESSION GUARD (see SNAPSHOT_SLOPES); the floors themselves are tested below.
    assert slope is not None and abs(slope - SNAPSHOT_SLOPES[(name, method)]) <= SNAPSHOT_BAND


def _floor_check(errors, floor, to_cause):
    """The floor argument: ``rmse(A, ref) >= rmse(C, ref) - rmse(A, C)`` (the triangle
    inequality on one region) for the approximation A and the floor's cause C; when A
    converges to C (``to_cause`` falls with size) while C's own error (``floor``) stays, the
    error cannot fall below ``floor - to_cause``: it does not fall with size."""
    assert all(b < a for a, b in itertools.pairwise(to_cause)), to_cause
    assert to_cause[-1] < 0.5 * floor, (to_cause, floor)  # the cause dominates at N = 256
    for e, c in zip(errors, to_cause, strict=True):
        assert e >= floor - c - 1e-9 * floor
    # Hence no convergence: the finest map's error is at least half the coarsest's.
    assert errors[-1] > 0.5 * errors[0], errors


def test_eyelocked_floor_is_the_rotated_environment():
    name, method = "moved_camera", "spheremap-eyelocked"
    scene, ref = _reference(name)
    region, _ = _region(name)
    # The cause, built independently: the environment at M Fᵀ R per pixel (the map was made
    # for view M and is looked up as if for this camera F), from the numpy ray cast.
    g = ind.geometry(scene, 1)
    r = ind.reflect(g["d"], g["n"])[:, :, 0]
    rotated = ind.latlong_lookup(
        scene.environment.image(), r @ ind._frame(scene) @ sr.map_view(scene, method).T
    )
    floor = metrics.rmse(rotated, ref, region)
    to_cause = [metrics.rmse(_render(name, method, s).color, rotated, region) for s in SIZES]
    # Measured: floor 24.2; to the cause 15.8, 11.9, 7.0, 3.2; errors 17.3, 19.0, 20.6, 22.5
    # (rising towards the floor as the map sharpens the rotated picture).
    _floor_check(_errors(name, method), floor, to_cause)
    # The wrong cause fails: the unrotated environment (the exact render), which eye-locked
    # lookups do not converge to.
    exact = _render(name, "exact").color
    to_wrong = [metrics.rmse(_render(name, method, s).color, exact, region) for s in SIZES]
    with pytest.raises(AssertionError):
        _floor_check(_errors(name, method), metrics.rmse(exact, ref, region), to_wrong)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["torus", "bowl"])
def test_self_reflection_floor_is_the_second_bounce(name, request):
    scene, ref = _reference(name)
    region, _ = _region(name)
    # What the map converges to: the environment at R on every hit (a sphere map has no
    # notion of the mirror seeing itself), from the numpy ray cast.
    g = ind.geometry(scene, 1)
    env_at_r = ind.latlong_lookup(scene.environment.image(), ind.reflect(g["d"], g["n"])[:, :, 0])
    floor = metrics.rmse(env_at_r, ref, region)
    # The cause, measured by Mitsuba: the same mirror with max_depth = 2 (one bounce; the two
    # renders are otherwise identical at pixel centres) is black where the reflected ray
    # meets the mirror again (or the shading normal faces away), and differs from the
    # reference where that second bounce shows something. Measured: 180 of 2996 pixels
    # (torus), 2138 of 4116 (bowl).
    depth2 = _mirror_alone(name, 2).image
    second = region & np.any(np.abs(depth2 - ref) > 1e-3 * np.abs(ref) + 1e-4, axis=-1)
    second |= region & np.all(depth2 == 0.0, axis=-1)
    assert second.sum() > 0.02 * region.sum()
    # The floor is the second bounce: off those pixels the environment at R is the reference
    # (to float32 level: measured 4.6e-5 of the floor on both), so the floor lives on them.
    assert metrics.rmse(env_at_r, ref, region & ~second) < 1e-3 * floor
    to_cause = [
        metrics.rmse(_render(name, "spheremap-pixel", s).color, env_at_r, region) for s in SIZES
    ]
    _register(request, reference=ref, env_at_r=env_at_r, second=second)
    _floor_check(_errors(name, "spheremap-pixel"), floor, to_cause)
    # The wrong cause fails: Mitsuba's one-bounce render (black where the mirror sees itself),
    # which the map, shading those pixels with the environment, does not converge to.
    to_wrong = [
        metrics.rmse(_render(name, "spheremap-pixel", s).color, depth2, region) for s in SIZES
    ]
    with pytest.raises(AssertionError):
        _floor_check(_errors(name, "spheremap-pixel"), metrics.rmse(depth2, ref, region), to_wrong)


@pytest.mark.slow
def test_per_vertex_floor_is_the_interpolation():
    name = "lowpoly"
    scene, ref = _reference(name)
    region, _ = _region(name)
    # The cause, built independently: the environment in the direction the interpolated
    # (u, v) of each pixel shows (what per-vertex texgen converges to as texels shrink: the
    # interpolation error is in (u, v), set by the triangles, not by the map).
    limit, hit = ind.vertex_limit(scene, scene.environment.image())
    assert hit[region].all()
    floor = metrics.rmse(limit, ref, region)
    to_cause = [
        metrics.rmse(_render(name, "spheremap-vertex", s).color, limit, region) for s in SIZES
    ]
    # Measured: floor 1.79; to the cause 1.28, 0.96, 0.69, 0.41; errors 1.43, 1.46, 1.56, 1.67.
    _floor_check(_errors(name, "spheremap-vertex"), floor, to_cause)
    # The wrong cause fails: the environment at each pixel's own R (what per-pixel lookups
    # converge to), which per-vertex lookups do not approach.
    g = ind.geometry(scene, 1)
    env_at_r = ind.latlong_lookup(scene.environment.image(), ind.reflect(g["d"], g["n"])[:, :, 0])
    to_wrong = [
        metrics.rmse(_render(name, "spheremap-vertex", s).color, env_at_r, region) for s in SIZES
    ]
    with pytest.raises(AssertionError):
        _floor_check(
            _errors(name, "spheremap-vertex"), metrics.rmse(env_at_r, ref, region), to_wrong
        )


@pytest.mark.slow
def test_parallax_floor_is_the_nearby_objects():
    name = "parallax"
    _, ref = _reference(name)
    region, _ = _region(name)
    # The cause, measured by Mitsuba: the pixels whose reflection shows a nearby object are
    # those where the full scene differs from the mirror alone by more than 5 standard
    # errors of the two renders' noise (a pure-noise pixel passes that with p ~ 6e-7 per
    # channel). A map captured at the sphere's centre shows those objects from there: the
    # parallax, which no resolution removes; elsewhere it is the distant environment.
    alone = _mirror_alone(name)
    cached = references.load_reference(name)
    m = cached.manifest
    var = cached.variance / (m["spp"] * m["passes"]) + alone.variance / (alone.spp * alone.passes)
    objects = region & np.any(np.abs(ref - alone.image) > 5 * np.sqrt(var), axis=-1)
    assert objects.sum() > 0.02 * region.sum()
    near = [metrics.rmse(_render(name, "spheremap-pixel", s).color, ref, objects) for s in SIZES]
    far = [metrics.rmse(_render(name, "spheremap-pixel", s).color, ref, region & ~objects)
           for s in SIZES]  # fmt: skip
    # Off the objects the captured map converges: each doubling helps, 8x in all (measured
    # 1.73 -> 0.21).
    assert all(b < a for a, b in itertools.pairwise(far)), far
    assert far[-1] < far[0] / 4
    # On them it does not fall (measured 0.153, 0.155, 0.156, 0.156): the floor, where its
    # cause is.
    assert min(near) > 0.9 * max(near), near
    # The wrong input: the cause's pixels mirrored top to bottom (as many pixels, the wrong
    # ones): the error there falls with size like the rest (measured 0.071 -> 0.027), so
    # the check fails on them.
    wrong = region & objects[::-1]
    off = [metrics.rmse(_render(name, "spheremap-pixel", s).color, ref, wrong) for s in SIZES]
    assert not min(off) > 0.9 * max(off), off


# --- the decomposition --------------------------------------------------------------------------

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
