"""Acceptance tests: the Rust core against Mitsuba 3's own answers.

(a) ``spheremap.latlong_lookup`` against Mitsuba's ``envmap`` emitter at arbitrary directions
    (this pins the lat-long convention, pixel rule included);
(b) ``spheremap.render_mirror_sphere(mode="exact")`` against a Mitsuba pixel-centre render of
    the mirror sphere, pixel by pixel, silhouettes excluded and counted.

The reference side (spheremap.mitsuba) is itself checked against analytic answers in
test_reference.py, so a failure here is the core's.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import numpy.typing as npt
import pytest

import spheremap as sm
from mitsuba_helpers import hdri_dir, interior, normalise01, read_exr_oiio, smooth_env
from spheremap.mitsuba import lookup
from spheremap.mitsuba import scene as reference

pytestmark = [
    pytest.mark.mitsuba,
    pytest.mark.skipif(importlib.util.find_spec("mitsuba") is None, reason="needs mitsuba"),
]


def _courtyard() -> npt.NDArray[np.float32]:
    if importlib.util.find_spec("OpenImageIO") is None:
        pytest.skip("needs OpenImageIO to read the panorama")
    return normalise01(read_exr_oiio(hdri_dir() / "courtyard_dwab.exr"))


@pytest.fixture(scope="module", params=["synthetic", "courtyard"])
def env(request) -> npt.NDArray[np.float32]:
    """Test environments with values in [0, 1]."""
    if request.param == "synthetic":
        # Smooth low-order content plus per-texel noise: smooth parts test the geometry,
        # the noise makes any sub-texel misalignment visible.
        return smooth_env(96, 192, noise=0.05, seed=1)
    return _courtyard()  # 1024x512 real panorama, normalised by its 99.9th percentile


def special_directions() -> npt.NDArray[np.float64]:
    """Axes, the seam (u = 0 is -Z) from both sides, and the poles' neighbourhoods.

    The exact poles (x = z = 0) are tested on their own: see test_latlong_lookup_exact_poles.
    """
    eps = [1e-7, 1e-5, 1e-3, 1e-2]
    dirs = [(1, 0, 0), (-1, 0, 0), (0, 0, 1), (0, 0, -1), (0, 0, -1e-30)]
    for e in eps:
        dirs += [(e, 0, -1), (-e, 0, -1), (e, 0.5, -1), (-e, -0.5, -1)]  # across the seam
        dirs += [(e, 1, 0), (0, 1, e), (-e, 1, -e), (e, -1, 0), (0, -1, -e)]  # near the poles
    dirs += [(0, 0.5, -1), (0, -0.7, -1), (0, 1, -1), (0, -1, -1)]  # on the seam, off-equator
    d = np.array(dirs, dtype=np.float64)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_latlong_lookup_matches_mitsuba_envmap(env):
    rng = np.random.default_rng(2024)
    d = rng.standard_normal((20_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = np.concatenate([special_directions(), d])
    # Both sides get the same float32 directions: Mitsuba works in float32 anyway.
    d = d.astype(np.float32)
    ours = sm.latlong_lookup(env, d)
    theirs = lookup.envmap_eval(env, d)
    assert ours.shape == theirs.shape == (len(d), 3)
    err = np.abs(ours - theirs).max(axis=1)
    worst = int(err.argmax())
    # Mitsuba evaluates u = atan2(x, -z)/2pi and v = acos(y)/pi and the texel coordinates
    # u*W - 1/2, v*(H-1) in float32; the core does it in float64. The texel coordinate then
    # differs by ~1e-7 * W (~1e-4 texel at W = 1024), times a texel-to-texel step of at most 1
    # on these [0, 1] images (plus float32 acos near the poles); measured max 5.7e-5
    # (synthetic, W = 192), 1.1e-4 (courtyard, W = 1024), mean <= 7e-7. 2e-4 allows that; an
    # off-by-half-texel or a flipped axis shows up as >= 1e-2.
    assert err.max() <= 2e-4, (
        f"latlong_lookup vs Mitsuba envmap: max |diff| = {err.max():.3g} at d = {d[worst]} "
        f"(ours {ours[worst]}, Mitsuba {theirs[worst]}); mean {err.mean():.2g}"
    )
    # The special directions on their own (listed first): seam and poles must not be outliers.
    n_special = len(special_directions())
    assert err[:n_special].max() <= 2e-4, f"special directions: {err[:n_special].max():.3g}"


@pytest.mark.parametrize("y", [1.0, -1.0])
def test_latlong_lookup_exact_poles(env, y):
    # At an exact pole u is undefined; Mitsuba (llvm and scalar alike, whatever the signs of
    # the zero x and z) reads u = 0, i.e. the seam texels of row 0 / row H-1. The rows of a
    # real panorama are nearly constant there, but the core must still make the same choice.
    d = np.array([[sx, y, sz] for sx in (0.0, -0.0) for sz in (0.0, -0.0)], dtype=np.float32)
    ours = sm.latlong_lookup(env, d)
    theirs = lookup.envmap_eval(env, d)
    err = np.abs(ours - theirs).max(axis=1)
    # Same 2e-4 as the bulk test (here both read the same texels, so ~1e-7 is expected).
    assert err.max() <= 2e-4, (
        f"exact pole y={y}: max |diff| {err.max():.3g}; per (sign x, sign z) = (+,+), (+,-), "
        f"(-,+), (-,-): ours {ours[:, 0]}, Mitsuba {theirs[:, 0]} (red channel)"
    )


CAMERAS = {
    # Straight on, moderate fov: the textbook view.
    "head-on": {"origin": (0, 0, 5), "target": (0, 0, 0), "up": (0, 1, 0), "fov": 40.0,
                "center": (0, 0, 0), "radius": 1.0},
    # Close-up wide-angle perspective: the sphere fills the frame, strong perspective.
    "close-up": {"origin": (0, 0.3, 1.7), "target": (0, 0, 0), "up": (0, 1, 0), "fov": 90.0,
                 "center": (0, 0, 0), "radius": 1.0},
    # Off-axis: oblique camera, tilted up vector, sphere off the image centre, other radius.
    "off-axis": {"origin": (2.5, 1.8, 3.0), "target": (0.6, 0.1, 0.2), "up": (0.2, 1, -0.1),
                 "fov": 55.0, "center": (0.2, -0.3, -0.4), "radius": 0.8},
    # From below, looking up: the reflections sweep across both poles and the seam.
    "below": {"origin": (0.4, -4, 1), "target": (0, 0, 0), "up": (0, 0, -1), "fov": 35.0,
              "center": (0, 0, 0), "radius": 1.0},
}  # fmt: skip


@pytest.mark.parametrize("cam_name", list(CAMERAS))
def test_exact_render_matches_mitsuba(env, cam_name, request):
    cam = CAMERAS[cam_name]
    width, height = 160, 120
    ref = reference.render_mirror_sphere(env, width=width, height=height, spp=1, **cam)
    image, mask = sm.render_mirror_sphere(env, width=width, height=height, mode="exact", **cam)
    # On failure, the images and the error map are written to failure_dir (see conftest.py).
    request.node.user_properties.append(
        (
            "images",
            {
                "core.exr": image,
                "mitsuba.exr": ref.image,
                "abs_error.exr": np.abs(image - ref.image),
            },
        )
    )
    assert image.shape == (height, width, 3) and image.dtype == np.float32
    assert mask.shape == (height, width) and mask.dtype == np.bool_

    # Masks: both are "the pixel-centre ray hits the sphere", so they may differ only where a
    # pixel centre lies within float32 rounding (~1e-7 R) of the silhouette - i.e. ~never
    # (measured: 0 on all 8 renders). More than a couple is a real bug, not noise.
    n_hit = int(mask.sum())
    perimeter = 2 * np.pi * np.sqrt(n_hit / np.pi)  # of a disk of the same area (a lower bound)
    mask_diff = int((mask != ref.mask).sum())
    assert mask_diff <= 2, (
        f"{cam_name}: masks differ on {mask_diff} pixels (core hits {n_hit}, Mitsuba "
        f"{int(ref.mask.sum())}, silhouette ~{perimeter:.0f} px long)"
    )

    # Silhouette band: pixels whose 3x3 neighbourhood is neither all-hit nor all-miss in both
    # masks. They mix directions ~1 pixel apart across the rim (where R swings fastest), so
    # they are excluded from the value comparison and counted: about 2-3 pixels per pixel of
    # silhouette length (one ring inside, one outside; measured 2.1-2.6x); 4x bounds that.
    hits = interior(mask & ref.mask)
    misses = interior(~mask & ~ref.mask)
    band = ~(hits | misses)
    assert band.sum() <= 4 * perimeter, (
        f"{cam_name}: silhouette band of {int(band.sum())} px for a ~{perimeter:.0f} px rim"
    )
    assert hits.sum() > 0.5 * n_hit  # the comparison covers most of the sphere

    err = np.abs(image - ref.image).max(axis=-1)
    hit_max, miss_max = float(err[hits].max()), float(err[misses].max(initial=0.0))
    j, i = np.unravel_index(np.where(hits, err, -1).argmax(), err.shape)
    # Hits, "float32 level": Mitsuba intersects, builds the normal and reflects in float32; the
    # core in float64. The reflected direction's error (~1e-7 rad at the centre) grows like
    # 1/cos(incidence) towards the rim and is turned into value error by the env's gradient:
    # measured max 3e-5..1.1e-4 over these 8 renders, mean 3e-7..2.4e-6; mitsuba.md saw
    # 1.3e-4 on other scenes. 3e-4 is that float32 level with margin, still 30x below a
    # half-texel shift or a wrong normal (>= 1e-2).
    assert hit_max <= 3e-4, (
        f"{cam_name}: hit pixels max |core - Mitsuba| = {hit_max:.3g} at (row {j}, col {i}); "
        f"mean {err[hits].mean():.2g}; {int(band.sum())} silhouette px excluded"
    )
    # Misses: the same lookup of the camera ray, float32 vs float64 ray generation (~1e-7 rad),
    # no reflection to amplify it (measured max 3.2e-5): same bound as the lookup test (a).
    assert miss_max <= 2e-4, f"{cam_name}: miss pixels max |core - Mitsuba| = {miss_max:.3g}"
    # Mean error: float32 rounding is small almost everywhere (measured <= 2.4e-6); 1e-5 would
    # catch a systematic offset that stays under the max bound (e.g. a 1e-3-texel shift).
    assert err[hits].mean() <= 1e-5, f"{cam_name}: mean hit error {err[hits].mean():.3g}"


def test_exact_render_looking_down_the_pole(env):
    # Looking straight down -Y on an odd film, the centre pixel's ray is exactly (0, -1, 0)
    # and its reflection exactly +Y (x = z = 0): the exact-pole case of
    # test_latlong_lookup_exact_poles, reached through a render.
    cam = {"origin": (0, 5, 0), "target": (0, 0, 0), "up": (0, 0, -1), "fov": 40.0}
    ref = reference.render_mirror_sphere(env, width=33, height=33, **cam)
    image, mask = sm.render_mirror_sphere(env, width=33, height=33, mode="exact", **cam)
    assert np.array_equal(mask, ref.mask)
    hits = interior(mask)
    err = np.abs(image - ref.image).max(axis=-1)
    j, i = np.unravel_index(np.where(hits, err, -1).argmax(), err.shape)
    # The same float32-level bound as test_exact_render_matches_mitsuba.
    assert err[hits].max() <= 3e-4, (
        f"max |core - Mitsuba| = {err[hits].max():.3g} at (row {j}, col {i}) of 33x33"
    )
