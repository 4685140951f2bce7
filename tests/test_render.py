"""The reflection renderer (``spheremap.render``) against Mitsuba 3 and its own contract.

- ``exact`` renders of the mirror sphere equal Mitsuba's pixel-centre renders to float32 level
  on interior pixels, silhouettes excluded and counted, for several cameras including a
  close-up with a wide fov; the hit normals and the depth equal Mitsuba's AOVs;
- the outputs' shapes, and the errors for bad input.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

import spheremap as sm
from mitsuba_helpers import interior, smooth_env

CAMERAS = {
    "head-on": {"origin": (0, 0, 5), "target": (0, 0, 0), "up": (0, 1, 0), "fov": 40.0,
                "center": (0, 0, 0), "radius": 1.0},
    "close-up-wide": {"origin": (0, 0.3, 1.6), "target": (0, 0, 0), "up": (0, 1, 0),
                      "fov": 100.0, "center": (0, 0, 0), "radius": 1.0},
    "off-axis": {"origin": (2.5, 1.8, 3.0), "target": (0.6, 0.1, 0.2), "up": (0.2, 1, -0.1),
                 "fov": 55.0, "center": (0.2, -0.3, -0.4), "radius": 0.8},
    "below": {"origin": (0.4, -4, 1), "target": (0, 0, 0), "up": (0, 0, -1), "fov": 35.0,
              "center": (0, 0, 0), "radius": 1.0},
}  # fmt: skip

ENV = smooth_env(96, 192, noise=0.05, seed=1)
W, H = 160, 120


def _cos_to_axis(cam: dict, width: int, height: int) -> np.ndarray:
    """V·forward of every pixel-centre ray of Mitsuba's camera (``src/render/camera.rs``)."""
    o, t, up = (np.asarray(cam[k], dtype=np.float64) for k in ("origin", "target", "up"))
    f = (t - o) / np.linalg.norm(t - o)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    th = np.tan(np.radians(cam["fov"]) / 2)
    sx = (np.arange(width) + 0.5) / width
    sy = (np.arange(height) + 0.5) / height
    a = (2 * sx - 1)[None, :, None] * th * r
    b = (1 - 2 * sy)[:, None, None] * th * (height / width) * u
    d = f + a + b
    return 1.0 / np.linalg.norm(d, axis=-1)


@pytest.mark.mitsuba
@pytest.mark.skipif(importlib.util.find_spec("mitsuba") is None, reason="needs mitsuba")
@pytest.mark.parametrize("cam_name", list(CAMERAS))
def test_exact_render_matches_mitsuba_with_normals_and_depth(cam_name):
    from spheremap.mitsuba import scene as reference

    cam = CAMERAS[cam_name]
    ref = reference.render_mirror_sphere(ENV, width=W, height=H, spp=1, **cam)
    out = sm.render(ENV, width=W, height=H, method="exact", **cam)
    img, mask = out["color"], out["mask"]
    assert img.shape == (H, W, 3) and mask.shape == (H, W)
    # Masks: the same pixel-centre hit test; float32 vs float64 can flip only a pixel centre
    # within ~1e-7 R of the rim (see test_against_mitsuba.py): more than 2 is a bug.
    assert int((mask != ref.mask).sum()) <= 2
    hits = interior(mask & ref.mask)
    misses = interior(~mask & ~ref.mask)
    band = ~(hits | misses)
    n_hit = int(mask.sum())
    perimeter = 2 * np.pi * np.sqrt(n_hit / np.pi)
    # 4x the silhouette length: the band is 2-3 px per px of rim (test_against_mitsuba.py).
    assert band.sum() <= 4 * perimeter, f"{cam_name}: band {int(band.sum())} px"
    assert hits.sum() > 0.5 * n_hit
    err = np.abs(img - ref.image).max(axis=-1)
    # The float32-level bounds of test_against_mitsuba.py (derived and measured there): 3e-4
    # on hits (float32 reflection vs float64), 2e-4 on misses, mean 1e-5.
    assert err[hits].max() <= 3e-4, f"{cam_name}: {err[hits].max():.3g}"
    assert err[misses].max(initial=0.0) <= 2e-4
    assert err[hits].mean() <= 1e-5

    # Normals: the world shading normal, 0 on misses, like Mitsuba's sh_normal AOV.
    assert np.all(out["normals"][~mask] == 0.0)
    nerr = np.abs(out["normals"] - _mitsuba_normals(reference, cam))[hits].max()
    # 1e-5: Mitsuba's float32 hit point (|p| ~ 1..5, ulp 5e-7) over the radius (>= 0.8),
    # amplified by float32 normalisation: a few 1e-7..1e-6 (measured max 1.4e-6, llvm_ad_rgb);
    # 1e-5 still catches any wrong sign or offset.
    assert nerr <= 1e-5, f"{cam_name}: normals differ by {nerr:.3g}"

    # Depth: ours is the distance from the eye; Mitsuba's starts at the near-clip plane.
    assert np.all(out["depth"][~mask] == 0.0) and np.all(ref.depth[~ref.mask] == 0.0)
    ours_as_mitsuba = out["depth"] - reference.NEAR_CLIP / _cos_to_axis(cam, W, H)
    derr = np.abs(ours_as_mitsuba - ref.depth)[hits]
    # 1e-5: float32 ray-sphere distances of ~1..5 units (ulp 2.4e-7..4.8e-7) with the
    # quadratic's cancellation costing a few bits in Mitsuba (measured max 1.6e-6,
    # llvm_ad_rgb); the unconverted near-clip offset is >= 1e-2 (measured), a wrong origin more.
    assert derr.max() <= 1e-5, f"{cam_name}: depth differs by {derr.max():.3g}"


def _mitsuba_normals(reference, cam: dict) -> np.ndarray:
    """Mitsuba's sh_normal AOV of the same scene (channels 3..5 of the aov render)."""
    from spheremap.mitsuba.variant import mitsuba as _mitsuba

    mi = _mitsuba()
    scene = mi.load_dict(
        {
            "type": "scene",
            "integrator": {"type": "aov", "aovs": "nn:sh_normal"},
            "sensor": {
                "type": "perspective",
                "fov": float(cam["fov"]),
                "fov_axis": "x",
                "to_world": mi.ScalarTransform4f().look_at(
                    origin=list(map(float, cam["origin"])),
                    target=list(map(float, cam["target"])),
                    up=list(map(float, cam["up"])),
                ),
                "film": {"type": "hdrfilm", "width": W, "height": H, "rfilter": {"type": "box"}},
                "sampler": {"type": "stratified", "sample_count": 1, "jitter": False},
            },
            "sphere": {
                "type": "sphere",
                "center": list(map(float, cam["center"])),
                "radius": float(cam["radius"]),
            },
        }
    )
    return np.array(mi.render(scene, spp=1), dtype=np.float32)[..., :3]


def test_render_matches_render_mirror_sphere_and_reports_its_outputs():
    cam = CAMERAS["off-axis"]
    out = sm.render(ENV, width=48, height=32, method="exact", samples=1, **cam)
    img, mask = sm.render_mirror_sphere(ENV, width=48, height=32, mode="exact", **cam)
    assert np.array_equal(out["color"], img) and np.array_equal(out["mask"], mask)
    assert out["coverage"].dtype == np.float32 and set(np.unique(out["coverage"])) <= {0.0, 1.0}
    assert out["time_s"] > 0.0
    view = sm.camera_frame(cam["origin"], cam["target"], cam["up"])
    smap = sm.latlong_to_spheremap(ENV, 64, 1, view=view)
    px = sm.render(ENV, width=48, height=32, method="spheremap-pixel", smap=smap, **cam)
    st = sm.render(
        ENV, width=48, height=32, method="spheremap-stale", smap=smap, smap_view=view, **cam
    )
    assert np.array_equal(px["color"], st["color"])
    k3 = sm.render(ENV, width=48, height=32, method="exact", samples=3, **cam)
    assert ((k3["coverage"] > 0) & (k3["coverage"] < 1)).any()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"method": "spheremap"}, "choose from exact, spheremap-pixel"),
        ({"method": "spheremap-vertex", "smap": np.zeros((8, 8, 3), np.float32)}, "mesh"),
        ({"method": "spheremap-pixel"}, "needs a sphere map"),
        ({"method": "spheremap-pixel", "smap": np.zeros((8, 4, 3), np.float32)}, "square"),
        ({"method": "spheremap-pixel", "smap": np.zeros((8, 8, 1), np.float32)}, "channels"),
        ({"method": "spheremap-stale", "smap": np.zeros((8, 8, 3), np.float32)}, "view"),
        ({"origin": (0, 0, 0.5)}, "inside"),
        ({"samples": 0}, "samples"),
        ({"samples": 1000}, "samples"),
    ],
)
def test_bad_input_is_a_value_error(kwargs, match):
    args = {"origin": (0, 0, 4), "target": (0, 0, 0), "width": 8, "height": 8, **kwargs}
    with pytest.raises(ValueError, match=match):
        sm.render(ENV, **args)


def test_non_finite_inputs_name_the_pixel():
    # The binding checks every value once and hands the core the checked images.
    env = ENV.copy()
    env[2, 5, 1] = np.nan
    args = {"origin": (0, 0, 4), "target": (0, 0, 0), "width": 8, "height": 8}
    with pytest.raises(ValueError, match=r"env has a non-finite pixel at \(row 2, col 5\)"):
        sm.render(env, **args)
    smap = np.ones((8, 8, 3), np.float32)
    smap[7, 6, 0] = np.inf
    with pytest.raises(ValueError, match=r"smap has a non-finite pixel at \(row 7, col 6\)"):
        sm.render(ENV, method="spheremap-pixel", smap=smap, **args)


OUT_KEYS = ("color", "mask", "coverage", "normals", "depth")


def _spoil(frame: dict) -> None:
    """Fills a frame's arrays with values no render writes (NaN, all True)."""
    for k in OUT_KEYS:
        frame[k][...] = True if k == "mask" else np.nan


@pytest.mark.parametrize(
    ("method", "samples", "mesh"),
    [
        ("spheremap-pixel", 1, False),  # the sphere fast path
        ("spheremap-pixel", 2, False),
        ("exact", 1, False),
        ("exact", 1, True),
        ("spheremap-vertex", 1, True),
    ],
)
def test_a_frame_rendered_into_out_is_the_fresh_frame_in_the_same_arrays(
    method, samples, mesh
) -> None:
    """``render(..., out=d)`` writes the frame into ``d``'s arrays (old contents and all:
    they are spoiled first) and returns those same array objects, with values equal to a
    fresh frame's bit for bit, on the fast path and on the general one."""
    env = smooth_env(64, 128, noise=0.05, seed=3)
    kw = {"origin": (0, 0.3, 3.2), "target": (0, 0, 0), "fov": 45.0, "width": 96, "height": 80}
    view = np.array(sm.camera_frame(kw["origin"], kw["target"]))
    smap = sm.latlong_to_spheremap(env, 64, 1, view=view)
    kw |= {"method": method, "samples": samples}
    if method != "exact":
        kw["smap"] = smap
    if mesh:
        kw["mesh"] = sm.generate_mesh("icosphere")
    fresh = sm.render(env, **kw)
    out = sm.render(env, **kw)
    _spoil(out)
    again = sm.render(env, **kw, out=out)
    for k in OUT_KEYS:
        assert again[k] is out[k], k
        assert again[k].dtype == fresh[k].dtype and again[k].shape == fresh[k].shape, k
        assert np.array_equal(again[k].view(np.uint8), fresh[k].view(np.uint8)), k
    assert again["time_s"] > 0
    if mesh:
        assert again["mesh_report"] == fresh["mesh_report"]


def test_render_refuses_an_out_it_cannot_write_naming_the_key() -> None:
    env = smooth_env(32, 64, noise=0.0, seed=1)
    kw = {"origin": (0, 0, 4), "target": (0, 0, 0), "width": 16, "height": 12}
    good = sm.render(env, **kw)

    def bad(key: str, value) -> dict:
        d = {k: good[k] for k in OUT_KEYS}
        if value is None:
            del d[key]
        else:
            d[key] = value
        return d

    readonly = good["depth"].copy()
    readonly.setflags(write=False)
    cases = [
        (bad("depth", None), ValueError, "out has no key 'depth'"),
        (bad("color", good["color"].astype(np.float64)), TypeError, "'color'.*dtype float32"),
        (bad("mask", good["mask"].astype(np.uint8)), TypeError, "'mask'.*dtype bool"),
        (bad("normals", np.zeros((12, 16, 4), np.float32)), ValueError, "'normals'.*shape"),
        (bad("coverage", np.zeros((12, 32), np.float32)[:, ::2]), ValueError, "C-contiguous"),
        (bad("depth", readonly), ValueError, "'depth'.*cannot be written"),
        (bad("depth", good["coverage"]), ValueError, "'depth'.*cannot be written"),
        (bad("color", [[0.0]]), TypeError, "'color'.*numpy.ndarray"),
        ([good[k] for k in OUT_KEYS], TypeError, "out must be a dict"),
    ]
    for out, err, match in cases:
        with pytest.raises(err, match=match):
            sm.render(env, **kw, out=out)
    # A refused out leaves the arrays it was given as they were.
    assert np.array_equal(readonly, good["depth"])


def test_texgen_argument_of_render():
    env = np.full((8, 16, 3), 0.5, np.float32)
    cam = {"origin": (0, 0, 4), "target": (0, 0, 0), "width": 16, "height": 16}
    smap = sm.latlong_to_spheremap(env, 16, samples=1)
    a = sm.render(env, method="spheremap-pixel", smap=smap, **cam)
    b = sm.render(env, method="spheremap-pixel", smap=smap, texgen="gl", **cam)
    # A constant environment: both texgens land on texels of the same value.
    assert np.array_equal(a["color"], b["color"]) and np.array_equal(a["mask"], b["mask"])
    with pytest.raises(ValueError, match="unknown texgen"):
        sm.render(env, method="spheremap-pixel", smap=smap, texgen="fast", **cam)
    with pytest.raises(ValueError, match="pass smap"):
        sm.render(env, method="exact", texgen="gl", **cam)
    with pytest.raises(ValueError, match="takes texgen stable"):
        sm.render(env, method="spheremap-eyelocked", smap=smap, texgen="gl", **cam)
