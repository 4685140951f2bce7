"""The ``render`` and ``compare`` subcommands: what they write and print, and their errors."""

from __future__ import annotations

import json

import numpy as np

import spheremap as sm
from spheremap.cli import main
from spheremap.scene import load_scene
from spheremap.scene.library import scene_path
from spheremap.scene.render import render_scene


def test_render_writes_the_cores_image_and_compare_reports_it(tmp_path, capsys):
    out = tmp_path / "a.exr"
    assert main(["render", "hdri_sphere", "--method", "exact", "--out", str(out)]) == 0
    want = render_scene(load_scene(scene_path("hdri_sphere")), "exact").color
    # EXR float32 round trip: bit-exact.
    assert np.array_equal(sm.read_exr(out), want)
    ref = tmp_path / "b.exr"
    shifted = np.ascontiguousarray(want + np.float32(0.25))
    sm.write_exr(ref, shifted)
    capsys.readouterr()
    assert main(["compare", str(ref), str(out)]) == 0
    got = json.loads(capsys.readouterr().out)
    # A constant offset of 0.25 (exact in float32 for these magnitudes up to rounding of
    # the sum): RMSE and mean/max absolute error are 0.25 to float32 rounding.
    for key in ("frame_rmse", "frame_mean_abs", "frame_max_abs"):
        assert abs(got[key] - 0.25) < 1e-4, (key, got[key])


def test_bad_input_is_a_one_line_usage_error(tmp_path, capsys):
    assert main(["render", "no_such_scene", "--out", str(tmp_path / "x.exr")]) == 2
    assert "no library scene 'no_such_scene'" in capsys.readouterr().err
    assert not (tmp_path / "x.exr").exists()
    assert main(["compare", str(tmp_path / "missing.exr"), str(tmp_path / "m2.exr")]) == 2
    assert "not found" in capsys.readouterr().err
    nan = np.zeros((4, 4, 3), np.float32)
    sm.write_exr(tmp_path / "ok.exr", nan)
    nan[1, 2, 0] = np.nan
    import OpenImageIO as oiio  # the core refuses to write NaN; OIIO writes the bad file

    spec = oiio.ImageSpec(4, 4, 3, oiio.FLOAT)
    o = oiio.ImageOutput.create(str(tmp_path / "nan.exr"))
    o.open(str(tmp_path / "nan.exr"), spec)
    o.write_image(nan)
    o.close()
    assert main(["compare", str(tmp_path / "nan.exr"), str(tmp_path / "ok.exr")]) == 2
    err = capsys.readouterr().err
    assert "not finite: 1 NaN" in err and "(row 1, col 2)" in err, err
