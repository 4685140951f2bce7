"""The error decomposition (spheremap.decomposition): the chain is consistent, and each step
isolates the source it claims.

Every decomposition here starts from the committed reference cache (S0), which must be fresh
for this machine's Mitsuba; the chains are computed once per session (``_chain``)."""

from __future__ import annotations

import csv
import functools
import json
from dataclasses import replace

import numpy as np
import pytest

from spheremap import metrics
from spheremap.mitsuba.cache import REPRODUCTION_PEAK, reproduction_error
from spheremap.scene.render import render_scene
from spheremap.study import decomposition as dec

pytestmark = pytest.mark.mitsuba

#: Delta-only scenes whose mirror is convex and alone: S0 = S1 = S2 by construction.
DISTANT = ("hdri_sphere", "hdr_sun", "moved_camera")
#: Scenes (and variants) the default run decomposes: pixel-centre spheres (< 1 s each) and
#: the parallax scene (~7 s: its supersampled Mitsuba renders and the fire_ray capture).
FAST = (*DISTANT, "moved_camera+stale", "moved_camera+eyelocked", "parallax")
MESHES = ("lowpoly", "torus", "bowl", "lowpoly+vertex")
#: Per-pixel agreement of the core's exact with Mitsuba (max_depth 2) at pixel centres,
#: relative to the brightest region value: float32 ray directions (~6e-8 relative) and
#: Mitsuba's float32 lat-long lookup, amplified by the environment's texel-scale gradients
#: at bright edges. Measured max 4.7e-5 (hdri_sphere), 3.0e-5 (moved_camera), 1.8e-5
#: (hdr_sun, at the sun's rim) with llvm_ad_rgb; 4x margin for another variant / CPU.
FLOAT32_PEAK = 2e-4
#: The sum of the steps' RMSEs may exceed the total (cancellations, e.g. nearby objects
#: removed in S1 and put back at infinity in S5), but not by orders of magnitude: measured
#: ratios 1.0 (one non-zero step), 1.1 (eyelocked), 1.5 (stale), 3.1 (parallax).
SUM_OVER_TOTAL = 10.0


@functools.cache
def _chain(name: str) -> dec.Decomposition:
    _, scene, ref, var = dec.variant_scene(name)
    return dec.decompose(scene, name=name, reference=ref, noise_var=var)


def _rows(name: str) -> dict[str, dict]:
    return {r["step"]: r for r in _chain(name).rows()}


def _register(request, d: dec.Decomposition) -> None:
    images = {f"{s.key}.exr": s.image for s in d.steps}
    images["region.exr"] = d.region.astype(np.float32)
    request.node.user_properties.append(("images", images))


def _scenes(names):
    return [pytest.param(n, marks=pytest.mark.slow) if n in MESHES else n for n in names]


@pytest.mark.parametrize("name", _scenes((*FAST, *MESHES)))
def test_chain_is_consistent(name, request):
    d = _chain(name)
    _register(request, d)
    rows = d.rows()
    steps, total = rows[:-1], rows[-1]
    assert total["source"] == "total"
    assert [r["step"] for r in steps] == [
        f"{a.key}->{b.key}" for a, b in zip(d.steps, d.steps[1:], strict=False)
    ]
    # The total is computed from the same images: S0 against the final render.
    direct = metrics.rmse(d.steps[-1].image, d.steps[0].image, d.region)
    assert total["rmse"] == pytest.approx(direct, rel=1e-12)
    s = sum(r["rmse"] for r in steps)
    assert total["steps_rmse_sum"] == pytest.approx(s, rel=1e-12)
    # Triangle inequality on one region (rounding of float64 sums: 1e-9 relative).
    assert total["rmse"] <= s * (1 + 1e-9)
    assert total["rmse"] > 0.0
    assert s <= SUM_OVER_TOTAL * total["rmse"]


@pytest.mark.parametrize("name", DISTANT)
def test_distant_scene_has_no_parallax_or_self_reflection(name, request):
    d = _chain(name)
    _register(request, d)
    r = _rows(name)
    # Same scene, same Mitsuba version and variant (load_reference checks both), pixel
    # centres: S0 is the committed render, S1 a fresh one, equal up to another CPU's JIT
    # (REPRODUCTION_PEAK, why that number: beside it)...
    s0, s1 = d.step("S0").image, d.step("S1").image
    assert reproduction_error(s1, s0, d.region) <= REPRODUCTION_PEAK
    # ...which is noise next to what is measured (measured at most 9e-5 of S3->S4's RMSE).
    assert r["S0->S1"]["rmse"] < 1e-3 * r["S3->S4"]["rmse"]
    # S1 and S2 are rendered here, in this process: Mitsuba is deterministic, bitwise equal.
    assert r["S1->S2"]["max_abs"] == 0.0
    assert r["S3->S4"]["rmse"] > 0.0


@pytest.mark.parametrize("name", DISTANT)
def test_renderers_agree_to_float32(name, request):
    d = _chain(name)
    _register(request, d)
    s0, s2, s3 = (d.step(k).image for k in ("S0", "S2", "S3"))
    peak = float(np.abs(s0[d.region]).max())
    diff = np.abs(s3 - s2)[d.region]
    assert diff.max() <= FLOAT32_PEAK * peak
    # ...and far below the sphere map's own error (the decomposition would be meaningless
    # if the renderers disagreed at the scale of what is being measured).
    r = _rows(name)
    assert r["S2->S3"]["rmse"] < 1e-2 * r["S3->S4"]["rmse"]


def test_region_excludes_and_counts_silhouettes():
    d = _chain("hdri_sphere")
    m1, m3 = d.step("S1").mask, d.step("S3").mask
    assert not (d.region & ~(m1 & m3)).any()
    # the one-pixel ring of the mirror's silhouette is out: about its perimeter (2 pi r for
    # a disc of r = sqrt(area / pi)), counted.
    area = int((m1 | m3).sum())
    ring = 2 * np.pi * np.sqrt(area / np.pi)
    assert d.excluded_pixels == area - int(d.region.sum())
    assert 0.7 * ring <= d.excluded_pixels <= 1.6 * ring


def test_erode():
    m = np.zeros((7, 7), dtype=bool)
    m[1:6, 1:6] = True
    e = dec.erode(m)
    assert e.sum() == 9 and e[2:5, 2:5].all()
    assert not dec.erode(np.ones((3, 3), dtype=bool))[[0, 0, 2], [0, 2, 2]].any()
    assert dec.erode(np.ones((3, 3), dtype=bool)).sum() == 1  # the frame edge is outside


def test_parallax_step_dominates(request):
    d = _chain("parallax")
    _register(request, d)
    r = _rows("parallax")
    objects, renderers, param = r["S0->S1"], r["S2->S3"], r["S3->S4"]
    assert r["S1->S2"]["max_abs"] == 0.0  # a convex mirror: max_depth changes nothing
    # relMSE weighs every pixel alike (RMSE is led by the sunset's sun): removing the nearby
    # objects is 3 decades above the sphere map's parametrization and Mitsuba's noise
    # (measured 0.14 against 1.2e-4 and 1.3e-4).
    assert objects["relmse"] > 100 * param["relmse"]
    assert objects["relmse"] > 100 * renderers["relmse"]
    # In RMSE the nearby objects still beat the parametrization (measured 0.16 vs 0.05).
    assert objects["rmse"] > 2 * param["rmse"]
    # The supersampled reference: the renderers agree to Mitsuba's noise (measured rmse 0.21,
    # noise 0.26); 1.5x for the estimate's own spread over 8 passes.
    assert renderers["rmse"] <= 1.5 * renderers["noise_rmse"]
    assert renderers["noise_rmse"] > 0.0
    # The fire_ray map brings the objects back at infinity.
    assert r["S4->S5"]["relmse"] > 100 * param["relmse"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["torus", "bowl"])
def test_self_reflection_step_on_concave_parts(name, request):
    d = _chain(name)
    _register(request, d)
    r = _rows(name)
    assert r["S1->S2"]["rmse"] > 0.0
    s1, s2, s3 = (d.step(k).image for k in ("S1", "S2", "S3"))
    changed = d.region & np.any(s1 != s2, axis=-1)
    # Where max_depth 2 changed the image, the reflected ray meets the mirror again: the
    # core's exact (which tests that occlusion) is black there too.
    occluded = d.region & np.all(s3 == 0.0, axis=-1)
    assert changed.sum() > 0 and d.occluded_pixels > 0
    assert (changed & ~occluded).sum() <= 0.01 * changed.sum()  # 1%: pixels at the rounding
    # of a grazing second hit may go either way between the two renderers


@pytest.mark.slow
def test_per_vertex_error_concentrates_at_silhouettes(request):
    d = _chain("lowpoly+vertex")
    _register(request, d)
    # Relative error |S6 - S4| / (|S4| + 0.01): the absolute error is led by the courtyard's
    # bright window wherever it is reflected (mean |error| by 4-pixel rings from the
    # silhouette inward, measured: 0.27/0.047 (first ring split 1+3 px), then 0.51, 0.55,
    # 0.76, 0.55, 0.11), so only a radiance-free measure shows where interpolation errs.
    err = metrics.error_map(d.step("S6").image, d.step("S4").image, "rel")
    band = d.region & ~dec.erode(d.region, 4)  # the 4 pixels inside the silhouette
    interior = dec.erode(d.region, 8)
    # Median relative error by 4-pixel rings, measured: 0.224 (the band), 0.154, 0.153,
    # 0.143, 0.096, 0.091, 0.110, 0.017 (centre); interior (beyond 8 px) 0.124: ratio 1.8.
    # The median: the mean is led by a few pixels of large relative error on dark texels.
    band_median, interior_median = np.median(err[band]), np.median(err[interior])
    assert band_median > 1.4 * interior_median, (band_median, interior_median)


def test_table_files_are_tidy(tmp_path):
    rows = _chain("hdri_sphere").rows()
    csv_path, json_path = dec.write_table(rows, tmp_path)
    with csv_path.open() as f:
        back = list(csv.DictReader(f))
    assert [r["step"] for r in back] == [r["step"] for r in rows]
    assert list(back[0]) == list(dec.COLUMNS)
    records = json.loads(json_path.read_text())
    assert records[-1]["source"] == "total"
    assert records[0]["rmse"] == rows[0]["rmse"]
    assert set(records[0]) == set(dec.COLUMNS)


def test_error_map_files(tmp_path):
    import spheremap as sm
    from spheremap.report.error_maps import write_error_map

    err = np.zeros((8, 10))
    err[2:6, 3:7] = np.linspace(1e-3, 1.0, 16).reshape(4, 4)
    mask = err > 0
    exr, png = write_error_map(tmp_path / "e", err, mask, title="t")
    back = sm.read_exr(exr)
    assert back.shape == (8, 10, 3)
    np.testing.assert_array_equal(back[..., 0], err.astype(np.float32))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="NaN"):
        write_error_map(tmp_path / "bad", np.full((2, 2), np.nan))


def test_decompose_command(tmp_path, capsys):
    from spheremap.cli import main

    assert main(["decompose", "no_such_scene", "--out", str(tmp_path)]) == 2
    assert "unknown scene" in capsys.readouterr().err
    assert main(["decompose", "hdri_sphere", "--out", str(tmp_path), "--maps"]) == 0
    text = capsys.readouterr().out
    assert "parametrization / resolution" in text and "total" in text
    records = json.loads((tmp_path / "decomposition.json").read_text())
    assert {r["scene"] for r in records} == {"hdri_sphere"}
    assert (tmp_path / "hdri_sphere" / "S3-S4.png").is_file()


@pytest.mark.parametrize("name", ("hdri_sphere", "moved_camera", "moved_camera+stale"))
def test_the_float32_texgen_step(name, request):
    d = _chain(name)
    _register(request, d)
    keys = [s.key for s in d.steps]
    rows = _rows(name)
    if d.scene.approximation.method not in ("spheremap-pixel", "spheremap-vertex"):
        assert "S6g" not in keys  # a rotated R has no GL texgen
        return
    assert keys[-1] == "S6g"
    step = rows[f"{keys[-2]}->S6g"]
    assert step["source"] == "float32 texgen (GL) near the rim"
    # GL's arithmetic does change the image (its float32 rounding), but inside the region
    # (the silhouette ring excluded) the reflection stays > ~0.1 rad from -Z, where GL's
    # (s, t) error is ~u/δ <= 1e-6: a 1e-4 texel shift of a 256² map, below 1e-3 of the
    # map's own error (measured 1.4e-5 to 2.7e-5 of S3->S4 on the three distant scenes).
    assert 0 < step["rmse"] < 1e-3 * rows["S3->S4"]["rmse"]
    # The bound can fail: the same step with a map of half the size in it (the wrong
    # input) is the resolution's error, of the order of S3->S4 itself.
    scene = d.scene
    half = replace(scene.approximation, size=scene.approximation.size // 2, texgen="gl")
    wrong = render_scene(replace(scene, approximation=half), samples=dec.core_samples(scene))
    base = d.step(keys[-2]).image
    assert metrics.rmse(wrong.color, base, d.region) > 1e-3 * rows["S3->S4"]["rmse"]
