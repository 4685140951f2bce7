"""The reference cache (fresh, stale detection with the command to run, reproducible renders),
Mitsuba ground truth against the Rust exact render, and the captured sphere maps (fire_ray and
cube routes) against the panorama's sphere map, without and with nearby objects."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import spheremap as sm
from mitsuba_helpers import interior
from spheremap.mitsuba import cache as references
from spheremap.mitsuba.cache import StaleReference, load_reference
from spheremap.scene import load_scene, parse_scene
from spheremap.scene.errors import SceneError
from spheremap.scene.library import scene_names, scene_path

HAVE_MITSUBA = importlib.util.find_spec("mitsuba") is not None
pytestmark = pytest.mark.skipif(not HAVE_MITSUBA, reason="mitsuba is not installed")

#: Scenes whose generators exist on this build (the others: listed in README of references).
RENDERABLE = scene_names()
DISTANT = ["hdri_sphere", "hdr_sun", "moved_camera"]


def test_the_committed_references_are_fresh():
    assert {"hdri_sphere", "hdr_sun", "parallax", "lowpoly", "moved_camera"} <= set(RENDERABLE)
    for name in RENDERABLE:
        ref = load_reference(name)
        c = ref.scene.camera
        assert ref.image.shape == (c.height, c.width, 3)
        assert ref.manifest["variant"] and ref.manifest["spp"] == c.samples
        assert (ref.variance is not None) == (c.samples > 1)


def _copy_cache(tmp_path: Path) -> Path:
    root = tmp_path / "references"
    committed = references.checkout_root()
    assert committed is not None  # the tests run from the checkout
    shutil.copytree(committed, root)
    return root


def test_a_scene_file_of_ones_own_is_cached_by_content(tmp_path):
    root = tmp_path / "cache"
    mine = tmp_path / "mine" / "hdri_sphere.toml"
    mine.parent.mkdir()
    mine.write_text(scene_path("hdri_sphere").read_text())
    with pytest.raises(StaleReference, match=r"missing.*spheremap references --scene .*mine"):
        load_reference(mine, root)
    references.generate(mine, root)
    entry = load_reference(mine, root)
    assert entry.name.startswith("hdri_sphere-") and entry.name != "hdri_sphere"
    # The same scene as the library's, so the same render: bitwise where the committed one was
    # made, within REPRODUCTION_PEAK elsewhere (why that number: beside it).
    lib = load_reference("hdri_sphere").image
    assert references.reproduction_error(entry.image, lib) <= references.REPRODUCTION_PEAK
    # Changed, it is stale under its old entry's manifest and gets an entry of its own.
    mine.write_text(mine.read_text() + "\n[camera]\nfov = 41\n")
    assert references.entry_name(mine) != entry.name
    with pytest.raises(StaleReference, match="missing"):
        load_reference(mine, root)
    # A manifest whose scene hash does not match is stale, and says the scene changed.
    old = root / f"{entry.name}.json"
    (root / f"{references.entry_name(mine)}.json").write_text(old.read_text())
    with pytest.raises(StaleReference, match=r"changed since"):
        load_reference(mine, root)


def test_ensure_renders_into_a_user_cache_but_never_into_the_committed_one(tmp_path):
    root = tmp_path / "cache"
    lines: list[str] = []
    got = references.ensure_reference("hdr_sun", root, log=lines.append)
    assert (root / "hdr_sun.json").is_file() and got.root == root
    assert any("missing" in s for s in lines) and any("rendered it" in s for s in lines)
    committed = references.checkout_root()
    assert committed is not None and references.is_committed(committed)
    assert not references.is_committed(root)


def test_ensure_names_a_bad_scene_files_error_and_announces_no_render(tmp_path):
    """A scene file with an error and no reference yet: the error names its key and line,
    and nothing is announced as missing and about to be rendered, nor written."""
    mine = tmp_path / "bad.toml"
    mine.write_text('[[objects]]\ntype = "generated"\nshape = "torus"\n')
    lines: list[str] = []
    with pytest.raises(SceneError, match=r"bad\.toml:1: objects\[0\]: a generated object"):
        references.ensure_reference(mine, tmp_path / "cache", log=lines.append)
    assert lines == []
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").iterdir())


def test_in_a_checkout_a_users_scene_file_is_cached_in_the_users_cache(tmp_path, monkeypatch):
    """Library scenes read the committed cache; a scene file of the user's never enters it
    (ensure_reference refuses to render into it): it goes to the user's cache, where
    `spheremap advise my.toml` renders it. (Before, the committed cache was every scene's
    default, so advise/decompose on a user's file from a checkout stopped at "missing".)"""
    monkeypatch.delenv(references.ENV_VAR, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    committed = references.checkout_root()
    assert committed is not None  # the tests run from the checkout
    assert references.default_root("hdr_sun") == committed
    assert references.default_root() == committed
    mine = tmp_path / "mine" / "my_sun.toml"
    mine.parent.mkdir()
    mine.write_text(scene_path("hdr_sun").read_text())
    user = tmp_path / "xdg" / "spheremap" / "references"
    assert references.default_root(mine) == user
    lines: list[str] = []
    got = references.ensure_reference(mine, log=lines.append)
    assert got.root == user and (user / f"{got.name}.json").is_file()
    assert not (committed / f"{got.name}.json").exists()
    assert load_reference(mine).name == got.name  # found again without naming the folder
    # SPHEREMAP_REFERENCES still wins for both.
    monkeypatch.setenv(references.ENV_VAR, str(tmp_path / "env"))
    assert references.default_root(mine) == references.default_root("hdr_sun") == tmp_path / "env"


def test_missing_altered_or_foreign_references_are_reported(tmp_path):
    root = _copy_cache(tmp_path)
    (root / "hdr_sun.json").unlink()
    with pytest.raises(StaleReference, match=r"missing.*spheremap references --scene hdr_sun"):
        load_reference("hdr_sun", root)
    (root / "moved_camera.exr").write_bytes(b"not an exr")
    with pytest.raises(StaleReference, match="altered"):
        load_reference("moved_camera", root)
    manifest = json.loads((root / "lowpoly.json").read_text())
    manifest["variant"] = "cuda_ad_rgb"
    (root / "lowpoly.json").write_text(json.dumps(manifest))
    with pytest.raises(StaleReference, match="variant 'cuda_ad_rgb'"):
        load_reference("lowpoly", root)
    # and the command regenerates exactly the stale ones, never silently on load
    out = references.regenerate(["hdr_sun", "hdri_sphere"], root=root, out=lambda *_: None)
    assert out == {"hdr_sun": "generated", "hdri_sphere": "fresh"}
    load_reference("hdr_sun", root)


def test_same_seed_gives_an_identical_render():
    from spheremap.mitsuba.scene import render_ground_truth

    text = (
        "[camera]\nwidth = 24\nheight = 16\nsamples = 4\n[reference]\nseed = 7\npasses = 2\n"
        '[[objects]]\ntype = "sphere"\n[[objects]]\ntype = "sphere"\ncenter = [1.5, 0, 0]\n'
        'radius = 0.5\nmaterial = "diffuse"\n'
    )
    a, b = render_ground_truth(parse_scene(text)), render_ground_truth(parse_scene(text))
    assert np.array_equal(a.image, b.image) and np.array_equal(a.variance, b.variance)
    c = render_ground_truth(parse_scene(text.replace("seed = 7", "seed = 8")))
    assert not np.array_equal(a.image, c.image)
    assert a.variance is not None and (a.variance[a.mask] > 0).mean() > 0.5
    # The committed pixel-centre references are reproduced: bitwise on the machine that made
    # them, elsewhere within REPRODUCTION_PEAK (why that number: beside it).
    for name in ("hdri_sphere", "moved_camera"):
        ref = load_reference(name)
        err = references.reproduction_error(render_ground_truth(ref.scene).image, ref.image)
        assert err <= references.REPRODUCTION_PEAK, name
    # ...and the bound tells a wrong scene apart: the camera nudged by 1e-3 (of a distance 4).
    cam = ref.scene.camera
    nudged = dataclasses.replace(cam, origin=(cam.origin[0] + 1e-3, *cam.origin[1:]))
    wrong = render_ground_truth(dataclasses.replace(ref.scene, camera=nudged)).image
    assert references.reproduction_error(wrong, ref.image) > 10 * references.REPRODUCTION_PEAK


@pytest.mark.parametrize("name", DISTANT)
def test_rust_exact_equals_mitsuba_at_pixel_centres(name, request):
    ref = load_reference(name)
    s, c = ref.scene, ref.scene.camera
    (o,) = s.objects
    assert not s.environment.rotated  # render_mirror_sphere has no environment rotation yet
    img, mask = sm.render_mirror_sphere(
        s.environment.image(),
        origin=c.origin,
        target=c.target,
        up=c.up,
        fov=c.fov,
        width=c.width,
        height=c.height,
        center=o.center,
        radius=o.radius,
        mode="exact",
    )
    request.node.user_properties.append(("images", {"rust.exr": img, "mitsuba.exr": ref.image}))
    m = interior(mask)  # silhouette pixels aside (a grazing ray may hit in one, miss in other)
    rel = np.abs(img - ref.image)[m] / np.maximum(np.abs(ref.image[m]), 1.0)
    # float32 level: both trace float32 rays and normals and interpolate bilinearly in float32;
    # measured max 7.8e-4 (99.9% below 1.4e-4) where a texel edge of high contrast amplifies a
    # last-bit difference of the direction. A convention error (half a texel) is >= 1e-2.
    assert rel.max() < 1e-3


# --- captured sphere maps --------------------------------------------------------------------


def test_captures_of_a_distant_environment_match_the_panorama_route():
    from spheremap.mitsuba import capture

    s = load_scene(scene_path("hdri_sphere"))
    size, samples = 64, 2
    pano = capture.latlong_map(s, size, samples).map.image
    fire = capture.capture_fire_ray(s, size, samples)
    cube = capture.capture_cube(s, size, samples, face_size=128)
    print(
        f"\nfire_ray {fire.time_s:.3f} s ({fire.rays} rays), cube {cube.time_s:.3f} s "
        f"({cube.rays} rays), {size}^2 map, {samples}^2 samples per texel"
    )
    rel = np.abs(fire.map.image - pano) / np.maximum(pano, 1e-2)
    # The same stratified directions evaluated by Mitsuba's envmap vs the core's bilinear
    # lookup: float32 agreement (measured mean 2.5e-6).
    assert rel.max() < 1e-3
    # The cube route interpolates twice (panorama -> face texel centres -> map samples), so it
    # equals the core's own panorama -> cube -> map conversion, not the direct map: same
    # faces (Mitsuba vs core bilinear, float32), same conversion.
    faces = (
        sm.EnvMap("latlong_mitsuba", s.environment.image())
        .resample("cube_gl", 128, samples=1)
        .faces
    )
    view = sm.camera_frame(s.camera.origin, s.camera.target, s.camera.up)
    via_core = sm.sphere_map_from_cube(list(faces), size, samples=samples, view=view).image
    rel_cube = np.abs(cube.map.image - via_core) / np.maximum(via_core, 1e-2)
    assert rel_cube.max() < 2e-3  # measured face texels agree to 1.4e-3 relative
    # ... and close to the direct route in the mean (the second interpolation only blurs).
    assert np.mean(np.abs(cube.map.image - pano)) / np.mean(pano) < 0.05


def _texel_dirs(s, size):
    """World direction of each texel centre of the scene's sphere map (zero outside the disk),
    taken from the core itself: the map of the function d -> d with one sample per texel."""
    view = sm.camera_frame(s.camera.origin, s.camera.target, s.camera.up)
    return sm.sphere_map_from_function(lambda d: d, size, samples=1, view=view).image


def _occluded(s, origin, d):
    """True where the ray origin + t d (t > 0) hits one of the scene's non-captured objects
    (spheres and axis-aligned generated boxes/rectangles of parallax.toml), analytically."""
    hit = np.zeros(d.shape[:-1], dtype=bool)
    for o in s.objects[1:]:
        if o.kind == "sphere":
            oc = origin - np.asarray(o.center)
            b = d @ oc
            disc = b * b - (oc @ oc - o.radius**2)
            hit |= (disc > 0) & (-b + np.sqrt(np.maximum(disc, 0)) > 0)
        elif o.generator == "cube":
            lo = np.asarray(o.translate) - np.asarray(o.scale)
            hi = np.asarray(o.translate) + np.asarray(o.scale)
            with np.errstate(divide="ignore", invalid="ignore"):
                t1, t2 = (lo - origin) / d, (hi - origin) / d
            tn = np.nanmax(np.minimum(t1, t2), axis=-1)
            tf = np.nanmin(np.maximum(t1, t2), axis=-1)
            hit |= (tn <= tf) & (tf > 0)
        else:  # the floor: y = translate.y, |x|, |z| <= scale
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (o.translate[1] - origin[1]) / d[..., 1]
            p = origin + t[..., None] * d
            hit |= (t > 0) & (np.abs(p[..., 0]) <= o.scale[0]) & (np.abs(p[..., 2]) <= o.scale[0])
    return hit


@pytest.mark.parametrize("route", ["fire_ray", "cube"])
def test_nearby_objects_change_the_capture_where_parallax_says(route):
    from spheremap.mitsuba import capture

    s = load_scene(scene_path("parallax"))
    size = 48
    d = _texel_dirs(s, size)
    disk = np.linalg.norm(d, axis=-1) > 0.5
    occ = _occluded(s, s.objects[0].centre(), d) & disk
    # texels whose 8 neighbours agree on occlusion (the boundary band mixes both)
    clear = interior(~occ & disk)
    blocked = interior(occ)
    assert clear.sum() > 300 and blocked.sum() > 300
    if route == "fire_ray":
        cap = capture.capture_fire_ray(s, size, 1)
        # without the objects: the panorama's map, the same directions
        free = capture.latlong_map(s, size, 1).map.image
    else:
        # 1 spp: face texel centres (the diffuse objects come out noisy, which is fine here)
        cap = capture.capture_cube(s, size, 1, face_size=128, cube_spp=1)
        # without the objects: the core's panorama -> cube -> map, the same interpolations
        faces = (
            sm.EnvMap("latlong_mitsuba", s.environment.image())
            .resample("cube_gl", 128, samples=1)
            .faces
        )
        view = sm.camera_frame(s.camera.origin, s.camera.target, s.camera.up)
        free = sm.sphere_map_from_cube(list(faces), size, samples=1, view=view).image
        # a map sample's bilinear footprint on a face reaches a face texel further out
        clear = interior(clear)
    print(f"\n{route}: {cap.time_s:.3f} s ({cap.rays} rays)")
    rel = np.abs(cap.map.image - free) / np.maximum(free, 1e-2)
    # Where nothing is in the way the capture is the environment itself, to the float32 level
    # of the distant test (Mitsuba's vs the core's bilinear lookups).
    assert rel[clear].max() < 2e-3
    # Where an object is in the way the capture shows it, not the sky behind it.
    assert np.median(rel[blocked].max(axis=-1)) > 0.3


def test_a_mesh_mitsuba_cannot_load_is_a_scene_error(tmp_path):
    from spheremap.mitsuba.scene import render_ground_truth
    from spheremap.scene import SceneError

    (tmp_path / "broken.obj").write_text("v 0 0 0\nf 1 2 3\n")  # faces name missing vertices
    s = parse_scene(
        '[camera]\nwidth = 8\nheight = 8\n[[objects]]\ntype = "mesh"\nfile = "broken.obj"\n',
        base=tmp_path,
    )
    with pytest.raises(SceneError, match=r"objects\[0\]\.file: Mitsuba cannot load"):
        render_ground_truth(s)
