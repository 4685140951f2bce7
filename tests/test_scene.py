"""The scene file model: parsing, defaults, derived depths, error messages naming key and line,
environments (procedural, files with NaN or negative texels), and the environment-rotation
convention shared by both renderers."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

import spheremap as sm
from spheremap import scene as S
from spheremap.scene import SceneError, derived_depths, parse_scene
from spheremap.scene.library import LIBRARY
from spheremap.scene.model import MIRROR_CHAIN

HAVE_MITSUBA = importlib.util.find_spec("mitsuba") is not None
needs_mitsuba = pytest.mark.skipif(not HAVE_MITSUBA, reason="mitsuba is not installed")

MIRROR = '[[objects]]\ntype = "sphere"\n'


def err(text: str, **kw) -> SceneError:
    with pytest.raises(SceneError) as e:
        parse_scene(text, **kw)
    return e.value


# --- parsing and defaults --------------------------------------------------------------------


def test_an_empty_file_is_all_defaults():
    s = parse_scene("")
    assert s.camera == S.Camera()
    assert s.environment.file == "courtyard" and s.environment.scale == 1.0
    assert s.objects == ()
    assert s.approximation == S.Approximation()
    assert (s.reference.max_depth, s.reference.rr_depth) == (1, 1)


def test_a_file_states_only_what_differs():
    s = parse_scene("[camera]\nfov = 30\nwidth = 64\n" + MIRROR)
    assert (s.camera.fov, s.camera.width, s.camera.height) == (30.0, 64, 128)
    assert s.objects[0].material.is_mirror and s.objects[0].radius == 1.0
    assert s.camera.samples == 1  # delta content: pixel centres


def test_diffuse_content_defaults_to_supersampling():
    s = parse_scene(
        MIRROR + '[[objects]]\ntype = "sphere"\ncenter = [3, 0, 0]\nmaterial = "diffuse"\n'
    )
    assert s.camera.samples == 64
    assert s.objects[1].material.color == (0.5, 0.5, 0.5)


def test_every_scene_of_the_library_parses():
    names = sorted(p.stem for p in LIBRARY.glob("*.toml"))
    assert {
        "hdri_sphere",
        "hdr_sun",
        "torus",
        "bowl",
        "parallax",
        "lowpoly",
        "moved_camera",
    } <= set(names)
    for p in LIBRARY.glob("*.toml"):
        S.load_scene(p)
    assert S.load_scene(LIBRARY / "torus.toml").generators_needed() == ["torus"]
    assert S.load_scene(LIBRARY / "parallax.toml").generators_needed() == []


# --- derived depths --------------------------------------------------------------------------


def _objs(text: str):
    return parse_scene(text + "\n[camera]\nsamples = 4\n").objects


def test_a_convex_mirror_alone_needs_two_bounces():
    assert derived_depths(_objs(MIRROR)) == (2, 2)
    gen = '[[objects]]\ntype = "generated"\ngenerator = "cube"\n'
    assert derived_depths(_objs(gen)) == (2, 2)


def test_concave_or_several_mirrors_need_a_mirror_chain():
    torus = '[[objects]]\ntype = "generated"\ngenerator = "torus"\n'
    assert derived_depths(_objs(torus)) == (1 + MIRROR_CHAIN, 1 + MIRROR_CHAIN)
    two = MIRROR + '[[objects]]\ntype = "sphere"\ncenter = [3, 0, 0]\n'
    assert derived_depths(_objs(two))[0] == 1 + MIRROR_CHAIN


def test_diffuse_bounces_follow_the_albedo():
    def diffuse(a):
        return (
            f'[[objects]]\ntype = "sphere"\nmaterial = {{type = "diffuse", color = [{a}, 0, 0]}}\n'
        )

    # a = 0.5: 0.5^(n-1) <= 1e-3 first at n - 1 = 10.
    assert derived_depths(_objs(diffuse(0.5))) == (12, 12)
    assert derived_depths(_objs(diffuse(0.0))) == (2, 2)
    d_mixed = derived_depths(_objs(MIRROR + diffuse(0.5)))
    assert d_mixed == (1 + MIRROR_CHAIN + 11, 1 + MIRROR_CHAIN + 11)


def test_rr_depth_is_never_below_max_depth():
    s = parse_scene(MIRROR + "[reference]\nmax_depth = 40\n")
    assert (s.reference.max_depth, s.reference.rr_depth) == (40, 40)
    e = err(MIRROR + "[reference]\nmax_depth = 8\nrr_depth = 4\n")
    assert e.key == "reference.rr_depth" and e.line == 5


# --- errors name key and line ----------------------------------------------------------------


def test_malformed_toml_names_the_line():
    e = err("[camera]\nfov = 40\nwidth = = 3\n", file="bad.toml")
    assert e.line == 3 and str(e).startswith("bad.toml:3:") and "malformed TOML" in str(e)


def test_unknown_keys_name_key_and_line():
    e = err("# comment\n[camera]\nfov = 40\nfox = 3\n")
    assert (e.key, e.line) == ("camera.fox", 4) and "unknown key" in str(e)
    e = err(
        '[[objects]]\ntype = "sphere"\n\n[[objects]]\ntype = "sphere"\nradius = 1\ncolour = 2\n'
    )
    assert (e.key, e.line) == ("objects[1].colour", 7)
    e = err('[[objects]]\ntype = "sphere"\nmaterial = { type = "diffuse", colr = [1, 1, 1] }\n')
    assert (e.key, e.line) == ("objects[0].material.colr", 3)
    e = err("[camra]\nfov = 3\n")
    assert (e.key, e.line) == ("camra", 1)


def test_wrong_types_and_bad_values_name_key_and_line():
    cases = [
        ('[camera]\nfov = "wide"\n', "camera.fov", 2, "expected a number"),
        ("[camera]\nwidth = 1.5\n", "camera.width", 2, "expected an integer"),
        ("[camera]\nfov = 190\n", "camera.fov", 2, "(0, 180)"),
        ("[camera]\norigin = [1, 2]\n", "camera.origin", 2, "3 numbers"),
        ("[camera]\nup = [0, 0, -1]\n", "camera.up", 2, "parallel"),
        ('\n[approximation]\nbuild = "raytrace"\n', "approximation.build", 3, "one of"),
        ('[[objects]]\ntype = "cone"\n', "objects[0].type", 2, "one of"),
        ("[[objects]]\nradius = 2\n", "objects[0]", 1, "needs a type"),
        ('[[objects]]\ntype = "sphere"\nradius = -1\n', "objects[0].radius", 3, "positive"),
        (
            '[[objects]]\ntype = "sphere"\nmaterial = {type = "diffuse", color = [2, 0, 0]}\n',
            "objects[0].material.color",
            3,
            "[0, 1]",
        ),
        (
            '[environment]\nprocedural = "sun"\nsun_radius = 0.01\n',
            "environment.sun_radius",
            3,
            "no texel",
        ),
        (
            MIRROR + '[[objects]]\ntype = "sphere"\nmaterial = "diffuse"\n[camera]\nsamples = 1\n',
            "camera.samples",
            7,
            "stochastic",
        ),
    ]
    for text, key, line, words in cases:
        e = err(text)
        assert (e.key, e.line) == (key, line), (text, str(e))
        assert words in e.message, (text, str(e))


def test_missing_files_name_key_and_line(tmp_path):
    (tmp_path / "s.toml").write_text('[environment]\nfile = "nowhere.exr"\n')
    with pytest.raises(SceneError) as e:
        S.load_scene(tmp_path / "s.toml")
    assert (e.value.key, e.value.line) == ("environment.file", 2)
    assert "nowhere.exr" in str(e.value) and str(tmp_path / "s.toml") in str(e.value)
    e2 = err('[[objects]]\ntype = "mesh"\nfile = "gone.obj"\n', base=tmp_path)
    assert (e2.key, e2.line) == ("objects[0].file", 3)
    with pytest.raises(SceneError, match="scene file not found"):
        S.load_scene(tmp_path / "absent.toml")


def _write_raw_exr(path: Path, img: np.ndarray) -> None:
    """An EXR with whatever values (write_exr refuses non-finite ones): via OpenImageIO."""
    import OpenImageIO as oiio  # a declared dependency (report extra)

    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), oiio.ImageSpec(img.shape[1], img.shape[0], 3, oiio.FLOAT))
    assert out.write_image(img)
    out.close()


def test_an_environment_with_nan_is_an_error_and_negatives_are_clamped(tmp_path):
    img = np.full((8, 16, 3), 0.5, dtype=np.float32)
    img[2, 3, 1] = np.nan
    _write_raw_exr(tmp_path / "nan.exr", img)
    e = err('[environment]\nfile = "nan.exr"\n', base=tmp_path)
    assert (e.key, e.line) == ("environment.file", 2) and "NaN" in e.message
    img[2, 3, 1] = -0.25
    _write_raw_exr(tmp_path / "neg.exr", img)
    s = parse_scene('[environment]\nfile = "neg.exr"\n', base=tmp_path)
    with pytest.warns(UserWarning, match="clamped 1 negative"):
        out = s.environment.image(quiet=False)
    assert out.min() == 0.0 and out[2, 3, 1] == 0.0


def test_an_environment_is_loaded_once_and_read_again_when_its_file_changes(tmp_path):
    """image() keeps what it loaded (read-only: shared by every caller) until the file
    changes on disk; a pickled scene travels without it."""
    import os
    import pickle

    img = np.full((8, 16, 3), 0.5, dtype=np.float32)
    _write_raw_exr(tmp_path / "env.exr", img)
    s = parse_scene('[environment]\nfile = "env.exr"\nscale = 2\n', base=tmp_path)
    a = s.environment.image()
    assert a is s.environment.image() and not a.flags.writeable
    assert np.all(a == 1.0)  # the scale applied once
    with pytest.raises(ValueError, match="read-only"):
        a[0, 0, 0] = 7.0
    img[1, 2, 0] = 0.25
    _write_raw_exr(tmp_path / "env.exr", img)
    st = (tmp_path / "env.exr").stat()
    os.utime(tmp_path / "env.exr", ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    b = s.environment.image()
    assert b is not a and b[1, 2, 0] == 0.5 and np.all(np.delete(b.ravel(), 3 * (16 + 2)) == 1.0)
    moved = pickle.loads(pickle.dumps(s))
    assert len(pickle.dumps(s)) < img.nbytes  # the image is not in the pickle
    assert np.array_equal(moved.environment.image(), b)


def test_procedural_environments():
    s = parse_scene('[environment]\nprocedural = "constant"\ncolor = [0.1, 0.2, 0.3]\nscale = 2\n')
    img = s.environment.image()
    assert img.shape == (256, 512, 3) and np.allclose(img, np.float32([0.2, 0.4, 0.6]))
    sun = parse_scene(
        '[environment]\nprocedural = "sun"\nsun_direction = [0, 1, 0]\nresolution = 64\n'
    )
    sky = sun.environment.procedural
    img = sun.environment.image()
    assert img.shape == (64, 128, 3)
    assert img[0].min() > 1e4  # row 0 is +Y: every texel of it is inside the sun
    assert img[40].max() < 1.0  # the sky below the sun stays LDR
    # the sun disk: texel-centre directions within sun_radius of the sun, no others
    d = sky.texel_directions()
    inside = d[..., 1] >= math.cos(math.radians(sky.sun_radius))
    assert np.array_equal(img[..., 0] > 1e4, inside)


# --- the environment rotation convention -----------------------------------------------------


def test_rotation_matrix_convention():
    r = S.rotation_matrix((0, 90, 0))
    assert np.allclose(r @ [0, 0, -1], [-1, 0, 0])  # right-handed about +Y: -Z -> -X
    r = S.rotation_matrix((90, 90, 0))  # x first, then y
    ry, rx = S.rotation_matrix((0, 90, 0)), S.rotation_matrix((90, 0, 0))
    assert np.allclose(r, ry @ rx) and np.allclose(r @ r.T, np.eye(3))


@needs_mitsuba
def test_a_rotated_environment_in_mitsuba_is_the_image_at_rotated_directions():
    """Mitsuba's rotated envmap (to_world = R) along world d equals the core's lookup of the
    unrotated image at Rᵀ d: the convention both renderers share."""
    from spheremap.mitsuba import scene as mitsuba_scene
    from spheremap.mitsuba.variant import mitsuba as _mitsuba

    s = parse_scene('[environment]\nfile = "studio"\nrotation = [20, 70, -10]\n')
    img = s.environment.image()
    mi = _mitsuba()
    dr = __import__("drjit")
    emitter = mi.load_dict(mitsuba_scene.environment_emitter(mi, s))
    rng = np.random.default_rng(5)
    d = rng.standard_normal((2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    if mi.variant().startswith("scalar_"):
        d = d[:200]
        got = np.empty((len(d), 3), dtype=np.float32)
        for i in range(len(d)):
            si = dr.zeros(mi.SurfaceInteraction3f)
            si.wi = mi.Vector3f(*(-d[i]))
            got[i] = np.array(emitter.eval(si))
    else:
        si = dr.zeros(mi.SurfaceInteraction3f, len(d))
        si.wi = mi.Vector3f(np.ascontiguousarray(-d.T, dtype=np.float32))
        got = np.array(emitter.eval(si)).T
    want = sm.latlong_lookup(img, d @ s.environment.rotation_matrix())  # rows: (Rᵀ d)ᵀ
    unrotated = sm.latlong_lookup(img, d)
    # float32 directions and bilinear weights in both: Mitsuba's envmap matched a float64
    # replica to 4e-5 relative (mitsuba.md); 1e-3 relative leaves room for the float32 transform.
    scale = np.maximum(np.abs(want), 1e-2)
    assert np.max(np.abs(got - want) / scale) < 1e-3
    assert np.median(np.abs(got - unrotated) / scale) > 1e-2  # the rotation does act


def test_generator_names_are_the_cores():
    import spheremap as sm
    from spheremap.scene import GENERATORS

    native = {k for k, v in GENERATORS.items() if v.mitsuba_plugin is not None}
    assert set(GENERATORS) - native == set(sm.mesh_kinds())
    # Every parameter the scene model accepts is one the core's generator takes (values
    # valid for all of them: 3 segments/rings/subdivisions, torus radii 0.7/0.3, thickness 0.2).
    values = {"major": 0.7, "minor": 0.3, "thickness": 0.2}
    for kind in sm.mesh_kinds():
        params = {k: values.get(k, 3) for k in GENERATORS[kind].params}
        assert len(sm.generate_mesh(kind, **params)["faces"]) > 0


def test_texgen_is_stable_or_gl_for_the_pixel_and_vertex_methods():
    assert parse_scene("").approximation.texgen == "stable"
    s = parse_scene('[approximation]\nmethod = "spheremap-vertex"\ntexgen = "gl"\n')
    assert s.approximation.texgen == "gl"
    e = err('[approximation]\n\ntexgen = "fast"\n')
    assert (e.key, e.line) == ("approximation.texgen", 3) and "one of" in e.message
    e = err('[approximation]\nmethod = "spheremap-stale"\ntexgen = "gl"\n')
    assert (e.key, e.line) == ("approximation.texgen", 3)
    assert "takes texgen" in e.message
