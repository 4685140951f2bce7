"""The harness for other people's renderers: ``spheremap reference`` (image, mask, standard
error, camera.json), ``spheremap compare`` against bounds (exit 0/1/2, the messages, the maps)
and the pytest plugin (``spheremap.testing``) used by a small outside project through
``pytester``.

Each check is shown to be able to fail: a bound just below the figure fails where the same
bound just above holds, a flipped row order fails until ``--flip-rows`` undoes it, and the
outside project's deliberately wrong render fails with the figures and the images."""

from __future__ import annotations

import json

import numpy as np
import pytest

import spheremap as sm
from spheremap.cli import main
from spheremap.scene.gl_camera import projection_matrix, view_matrix
from spheremap.scene.library import load_library_scene
from spheremap.study import harness

pytestmark = pytest.mark.mitsuba


@pytest.fixture(scope="module")
def ref_files(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ref.exr"
    assert main(["reference", "hdri_sphere", "--out", str(out)]) == 0
    return harness.reference_paths(out)


def test_reference_writes_the_image_mask_stderr_and_camera(ref_files):
    ref = harness.reference("hdri_sphere")
    assert np.array_equal(sm.read_exr(ref_files["image"]), ref.image)
    mask = sm.read_image(ref_files["mask"])
    assert np.array_equal(mask[..., 0] > 0.5, ref.mask) and set(np.unique(mask)) <= {0.0, 1.0}
    # A mirror at pixel centres is exact: no Monte-Carlo error.
    assert np.array_equal(sm.read_exr(ref_files["stderr"]), np.zeros_like(ref.image))
    cam = json.loads(ref_files["camera"].read_text())
    c = load_library_scene("hdri_sphere").camera
    assert np.allclose(cam["view"], view_matrix(c)) and np.allclose(
        cam["projection"], projection_matrix(c)
    )
    assert (cam["width"], cam["height"]) == (c.width, c.height)
    assert cam["fov_x_degrees"] == pytest.approx(c.fov_x) and "row 0" in cam["row_order"]
    # The mask is the object: the core's hit mask of the same camera agrees but for
    # silhouette pixels (a float32 ray vs a float64 one at the sphere's edge).
    from spheremap.scene.render import render_scene

    core = render_scene(load_library_scene("hdri_sphere"), "exact").mask
    assert (core != ref.mask).sum() <= 4


def test_reference_of_a_supersampled_scene_has_a_standard_error():
    ref = harness.reference("parallax")
    m = ref.manifest
    assert ref.stderr.shape == ref.image.shape and (ref.stderr > 0).mean() > 0.5
    from spheremap.mitsuba.cache import load_reference

    cached = load_reference("parallax")
    # stderr² x (spp x passes) is the cache's per-sample variance (float32 rounding: 1e-5).
    assert cached.variance is not None and m["passes"] > 1
    np.testing.assert_allclose(
        ref.stderr.astype(np.float64) ** 2 * m["spp"] * m["passes"], cached.variance, rtol=1e-5
    )


def test_reference_refuses_a_non_exr_output(tmp_path, capsys):
    assert main(["reference", "hdri_sphere", "--out", str(tmp_path / "r.png")]) == 2
    assert "name it .exr" in capsys.readouterr().err


def _core_image(tmp_path, scale: float = 1.0, flip: bool = False):
    from spheremap.scene.render import render_scene

    img = render_scene(load_library_scene("hdri_sphere"), "spheremap-pixel").color * scale
    img = np.ascontiguousarray(img[::-1] if flip else img, dtype=np.float32)
    p = tmp_path / "test.exr"
    sm.write_exr(p, img)
    return p


def test_compare_exit_codes_and_bound_messages(ref_files, tmp_path, capsys):
    test = _core_image(tmp_path)
    args = ["compare", str(test), str(ref_files["image"]), "--mask", str(ref_files["mask"])]
    assert main(args) == 0
    figures = json.loads(capsys.readouterr().out)  # the JSON output is kept
    relmse = figures["object_relmse"]
    # A bound above the figure holds (exit 0), one below it fails (exit 1), naming it.
    assert main([*args, "--max", f"object_relmse={relmse * 1.01}"]) == 0
    assert "bound holds: object_relmse" in capsys.readouterr().err
    assert main([*args, "--max", f"object_relmse={relmse * 0.99}", "--max", "frame_rmse=1e9"]) == 1
    err = capsys.readouterr().err
    assert f"bound failed: object_relmse = {relmse:.6g} > {relmse * 0.99:.6g}" in err
    assert "frame_rmse" not in err  # only the failing bound is named


def test_compare_flip_rows_undoes_a_bottom_up_image(ref_files, tmp_path, capsys):
    test = _core_image(tmp_path, flip=True)
    args = ["compare", str(test), str(ref_files["image"]), "--max", "frame_relmse=0.5"]
    assert main(args) == 1  # upside down: far off
    capsys.readouterr()
    assert main([*args, "--flip-rows"]) == 0


def test_compare_bad_input_is_exit_2(ref_files, tmp_path, capsys):
    test = _core_image(tmp_path)
    ref = str(ref_files["image"])
    assert main(["compare", str(test), ref, "--max", "object_sharpness=1"]) == 2
    assert "unknown metric 'object_sharpness'" in capsys.readouterr().err
    assert main(["compare", str(test), ref, "--max", "object_relmse=lots"]) == 2
    assert "not a number" in capsys.readouterr().err
    assert main(["compare", str(test), ref, "--max", "object_relmse=1"]) == 2  # no mask
    assert "needs a mask" in capsys.readouterr().err
    small = tmp_path / "small.exr"
    sm.write_exr(small, np.zeros((8, 8, 3), np.float32))
    assert main(["compare", str(small), ref]) == 2
    assert "the test image is 8x8, the reference 128x128" in capsys.readouterr().err
    nan = np.zeros((128, 128, 3), np.float32)
    nan[3, 4, 1] = np.nan
    with pytest.raises(harness.BadComparison, match=r"NaN"):
        harness.compare_images(nan, sm.read_exr(ref))
    assert main(["compare", str(test), ref, "--error-map", str(tmp_path / "e.jpg")]) == 2


def test_compare_writes_the_error_and_flip_maps(ref_files, tmp_path, capsys):
    test = _core_image(tmp_path)
    e_png, e_exr, f_png = tmp_path / "e.png", tmp_path / "e.exr", tmp_path / "f.png"
    base = ["compare", str(test), str(ref_files["image"]), "--mask", str(ref_files["mask"])]
    assert main([*base, "--error-map", str(e_png), "--flip-map", str(f_png)]) == 0
    assert "flip" in json.loads(capsys.readouterr().out)
    assert e_png.read_bytes()[:4] == b"\x89PNG" and f_png.read_bytes()[:4] == b"\x89PNG"
    assert main([*base, "--error-map", str(e_exr)]) == 0
    from spheremap import metrics

    want = metrics.error_map(sm.read_exr(test), sm.read_exr(ref_files["image"]))
    mask = sm.read_image(ref_files["mask"])[..., 0] > 0
    assert np.allclose(sm.read_exr(e_exr)[..., 0], np.where(mask, want, 0.0))


OUTSIDE_TEST = '''
import numpy as np
from spheremap.gl import render_gl
from spheremap.testing import assert_matches_reference


def my_renderer(scene, wrong=False):
    """The user's GL program: here the project's own GL renderer."""
    img = render_gl(scene, "spheremap-pixel").color
    return img * 3.0 if wrong else img


def test_matches(spheremap_reference):
    ref = spheremap_reference("hdri_sphere")
    assert ref.camera["width"] == 128
    figures = assert_matches_reference(my_renderer(ref.scene), "hdri_sphere", object_relmse=1.0)
    assert figures["object_relmse"] < 1.0


def test_wrong(spheremap_reference):
    ref = spheremap_reference("hdri_sphere")
    assert_matches_reference(my_renderer(ref.scene, wrong=True), ref, object_relmse=1.0)
'''


@pytest.mark.gl
def test_the_pytest_plugin_in_an_outside_project(pytester, monkeypatch):
    pytester.makepyfile(test_outside=OUTSIDE_TEST)
    monkeypatch.setenv("SPHEREMAP_FAILURES", str(pytester.path / "failures"))
    result = pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=1)
    text = result.stdout.str()
    assert "does not match the reference of 'hdri_sphere': object_relmse = " in text
    assert "> 1" in text and "figures: frame_rmse = " in text
    folder = pytester.path / "failures" / "hdri_sphere"
    for name in ("test.exr", "reference.exr", "error.exr", "mask.png"):
        assert (folder / name).is_file(), name
    assert str(folder) in text


def test_the_plugins_helper_refuses_bad_input():
    from spheremap.testing import assert_matches_reference

    ref = harness.reference("hdri_sphere")
    with pytest.raises(ValueError, match="give at least one bound"):
        assert_matches_reference(ref.image, ref)
    with pytest.raises(ValueError, match="unknown metric 'sharpness'"):
        assert_matches_reference(ref.image, ref, sharpness=1.0)
    with pytest.raises(ValueError, match="the test image is 64x128"):
        assert_matches_reference(ref.image[:, :64], ref, object_relmse=1.0)
    figures = assert_matches_reference(ref.image, ref, object_max_abs=0.0)  # itself: exact
    assert figures["object_max_abs"] == 0.0
