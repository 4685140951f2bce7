"""``spheremap advise``: the answer re-measured independently — the scene rebuilt with the
answer's ``[approximation]``, rendered by the public path (``render_scene`` with the
panorama-route map) and scored against the cached reference with the metrics module on the
mirror's interior — is within the bound, and the candidates cheaper than it are not (so the
re-measurement can fail, and does for them). A bound below what exact lookups reach is
answered "no sphere map meets this", with the decomposition's reason. A rough or diffuse
object's candidates are its prefiltered maps, re-measured the same way through the scene
file's ``[approximation] prefilter``."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from spheremap import cli, metrics
from spheremap.mitsuba.cache import load_reference
from spheremap.scene.library import load_library_scene
from spheremap.scene.render import latlong_map, render_material, render_scene
from spheremap.study import advise, decomposition, headline

pytestmark = [pytest.mark.mitsuba]


def _remeasure(name: str, approx: dict, metric: str) -> float:
    cached = load_reference(name)
    scene = cached.scene
    scene = replace(scene, approximation=replace(scene.approximation, **approx))
    a = scene.approximation
    smap = latlong_map(scene, a.size, a.samples)
    spp = decomposition.core_samples(scene)
    img = render_scene(scene, a.method, smap=smap, samples=spp).color
    region = decomposition.erode(render_scene(scene, "exact", samples=spp).mask, 1)
    return float(metrics.compare(img, cached.image, region)[metric])


def _remeasure_prefiltered(name: str, approx: dict, metric: str) -> float:
    """A rough or diffuse object's answer re-measured through the public path: the scene's
    ``[approximation]`` set to the answer's keys, ``render_material`` building the
    prefiltered map itself from them (its default), one ray a pixel centre (what advise
    renders such maps with: ``advise.PREFILTERED_RAYS``)."""
    cached = load_reference(name)
    scene = cached.scene
    scene = replace(scene, approximation=replace(scene.approximation, **approx))
    img = render_material(scene, scene.approximation.method, samples=1).color
    spp = decomposition.core_samples(scene)
    region = decomposition.erode(render_scene(scene, "exact", samples=spp).mask, 1)
    return float(metrics.compare(img, cached.image, region)[metric])


@pytest.mark.slow  # three scenes, ~50 candidates each: ~1.5 min on 2 cores
@pytest.mark.parametrize(
    ("name", "bound"),
    # Bounds between the cheapest candidate's error and the best's on each scene (lowpoly's
    # sphere maps reach relMSE ~1.5 at best: its interpolated normals reflect towards the
    # back direction, where the map is most stretched; the decomposition's S3->S4 says so).
    [("hdri_sphere", 0.02), ("moved_camera", 0.005), ("lowpoly", 2.5)],
)
def test_the_answer_is_within_its_bound_when_re_measured(name, bound):
    a = advise.advise(name, "object_relmse", bound, families=["sphere-map"], repeats=1)
    assert a.met, a.sentence()
    got = _remeasure(name, a.best["candidate"].approximation(), "object_relmse")
    assert got <= bound, (a.sentence(), got)
    # The same figure as advise measured (the same deterministic render).
    assert got == pytest.approx(a.best["error"], rel=1e-9)
    # Every candidate cheaper than the answer misses the bound when re-measured the same way
    # (the first few, as timed by advise): the check above is not one that always passes.
    cheaper = [r for r in a.rows if r["cost_s"] < a.best["cost_s"]][:3]
    for r in cheaper:
        e = _remeasure(name, r["candidate"].approximation(), "object_relmse")
        assert e > bound, (r["candidate"].label, e)
    assert a.error_map.shape == a.region.shape and np.all(a.error_map[~a.region] == 0)


@pytest.mark.slow  # the parallax scene's decomposition (Mitsuba renders): ~30 s
def test_a_bound_below_the_floor_is_no_sphere_map_with_the_parallax_reason():
    a = advise.advise("parallax", "object_relmse", 1e-6, families=["sphere-map"], repeats=1)
    assert not a.met
    assert a.floor > 1e-6
    assert "nearby objects" in (a.reason or "")
    assert a.sentence().startswith("no sphere map meets this")


def test_bad_input_is_named(tmp_path):
    with pytest.raises(ValueError, match="METRIC=VALUE"):
        advise.parse_bound("relmse=1")
    with pytest.raises(ValueError, match="finite"):
        advise.parse_bound("object_relmse=-1")
    assert cli.main(["advise", "no_such_scene", "--max", "object_relmse=1"]) == 2
    assert cli.main(["advise", "hdri_sphere", "--max", "bogus=1"]) == 2
    assert cli.main(["advise", str(tmp_path / "x.toml"), "--max", "object_relmse=1"]) == 2
    assert (
        cli.main(["advise", "hdri_sphere", "--max", "object_relmse=1", "--picture", "x.jpg"]) == 2
    )


def test_families_are_pluggable():
    seen = []

    def render(scene, c):
        seen.append(c)
        return advise.FAMILIES["sphere-map"].render(scene, c)

    advise.register_family("test-only", render)(
        lambda scene: [advise.Candidate("test-only", "spheremap-pixel", "sphere_gl", 16, 1)]
    )
    try:
        a = advise.advise("hdri_sphere", "object_relmse", 1e9, families=["test-only"], repeats=1)
        assert a.met and a.best["candidate"].family == "test-only" and seen
    finally:
        del advise.FAMILIES["test-only"]


@pytest.mark.slow  # 13 prefiltered candidates and Mitsuba's short spp curve: ~15 s
def test_a_glossy_answer_is_a_prefiltered_map_within_its_bound_when_re_measured():
    name = "glossy_ggx02_sun"
    # Between the split-sum maps' errors (relMSE ~0.008 at every size: the N = V = R lobe)
    # and the ball maps' (~0.0017): the answer must be a ball map, which the split sum's
    # N = V = R lobe cannot reach.
    bound = 0.004
    a = advise.advise(name, "object_relmse", bound, repeats=1)
    c = a.best["candidate"]
    assert a.met and c.family == "prefiltered" and c.prefilter == "ball", a.sentence()
    assert {r["candidate"].family for r in a.rows} == {"prefiltered"}
    got = _remeasure_prefiltered(name, c.approximation(), "object_relmse")
    assert got <= bound, (a.sentence(), got)
    # The same figure as advise measured (the same deterministic render).
    assert got == pytest.approx(a.best["error"], rel=1e-9)
    # The re-measurement can fail: the split-sum map of the same size misses the bound.
    split = c.approximation() | {"prefilter": "direction"}
    assert _remeasure_prefiltered(name, split, "object_relmse") > bound
    for r in [r for r in a.rows if r["cost_s"] < a.best["cost_s"]][:3]:
        e = _remeasure_prefiltered(name, r["candidate"].approximation(), "object_relmse")
        assert e > bound, (r["candidate"].label, e)
    # What Mitsuba needs there lies past its 32-spp curve: the spp is extrapolated along its
    # errors, not clamped to the curve's last point.
    assert a.mitsuba["spp"] > advise.SPP_CURVE[-1], a.mitsuba


@pytest.mark.slow  # the glossy chain without its matcap steps (Mitsuba S0 cached): ~10 s
def test_a_glossy_bound_below_the_floor_gives_the_glossy_chains_reason():
    a = advise.advise("glossy_ggx05", "object_relmse", 1e-6, repeats=1)
    assert not a.met and a.floor > 1e-6
    # One convex object: S0 = S1 = S2, so what no map removes is the renderers' step.
    assert "renderers" in (a.reason or "") and "by prefilter form" in (a.reason or ""), a.reason
    assert a.sentence().startswith("no sphere map meets this")


def test_each_family_applies_to_its_materials():
    mirror, rough = load_library_scene("hdri_sphere"), load_library_scene("glossy_ggx05")
    diffuse = load_library_scene("diffuse_sphere")
    assert advise.FAMILIES["prefiltered"].candidates(mirror) == []
    assert advise.FAMILIES["sphere-map"].candidates(rough) == []
    forms = {c.prefilter for c in advise.FAMILIES["prefiltered"].candidates(rough)}
    assert forms == {"direction", "texel", "ball", "sh9"}
    # The ball is a rough conductor's form only (prefilter() refuses it for diffuse).
    forms = {c.prefilter for c in advise.FAMILIES["prefiltered"].candidates(diffuse)}
    assert forms == {"direction", "texel", "sh9"}
    with pytest.raises(ValueError, match="no candidate applies"):
        advise.advise("glossy_ggx05", "object_relmse", 1.0, families=["sphere-map"], repeats=1)


# Warnings are errors here: a flat curve's fit puts the error at infinity, which is an answer
# ("no spp reaches it"), and must not reach the user as numpy's overflow warning.
@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_mitsubas_need_comes_from_its_errors_and_a_robust_time_per_sample():
    # errors 1/sqrt(spp) (Monte Carlo) and times 0.01 s per sample exactly: error 0.05 needs
    # 400 spp (past the curve: extended, not clamped) in 4 s; 0.25 is measured at 16 spp.
    curve = [(s, s / 100.0, 1.0 / math.sqrt(s)) for s in (1, 2, 4, 8, 16, 32)]
    for e, spp in [(0.05, 400.0), (0.25, 16.0)]:
        need = advise._need_on_curve(curve, e)
        assert need["spp"] == pytest.approx(spp, rel=1e-9)
        assert need["time_s"] == pytest.approx(spp / 100.0, rel=1e-9)
    # One render slowed 300-fold by a busy machine: the spp is the same (the errors are), and
    # the time within 1% (the median slope).
    slow = [(s, t * (300.0 if s == 1 else 1.0), e) for s, t, e in curve]
    need = advise._need_on_curve(slow, 0.05)
    assert need["spp"] == pytest.approx(400.0, rel=1e-9)
    assert need["time_s"] == pytest.approx(4.0, rel=0.01)
    # The same for the longest render slowed 3-fold (a mean of the slopes would give 7.5 s).
    slow32 = [(s, t * (3.0 if s == 32 else 1.0), e) for s, t, e in curve]
    assert advise._need_on_curve(slow32, 0.05)["time_s"] == pytest.approx(4.0, rel=0.01)
    # Where that can fail: the spp found from the times (their errors sorted by time) finds
    # no time at all on that curve.
    with pytest.raises(ValueError, match="does not fall"):
        headline.speedup_at_error(0.05, 1.0, [(t, e) for _, t, e in slow])
    # And an error curve that does not fall says so, with no spp.
    flat = [(s, s / 100.0, 0.3) for s in (1, 2, 4)]
    assert advise._need_on_curve(flat, 0.05)["spp"] is None
