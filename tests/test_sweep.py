"""The sweep runner (spheremap.study.sweep) on a tiny scene against the core's exact render (no
Mitsuba needed, ~1 s a run): resume, exact reproduction of the error columns, the Dask backend,
and the numpy mirror geometry pinned against the core's render."""

from __future__ import annotations

import dataclasses
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

import spheremap as sm
from spheremap import _core
from spheremap.scene.render import MapBuild, render_scene
from spheremap.study import sweep

SCENE = sweep.SCENES[sweep.DEFAULT_SCENE].with_camera(width=48, height=40)
SCENES = {SCENE.name: SCENE}


def _spec(repeats: int = 1) -> sweep.SweepSpec:
    return sweep.SweepSpec(
        (
            sweep.Grid(("exact", "spheremap"), sizes=(8, 16)),
            sweep.Grid(
                ("envmap",),
                parametrizations=("cube_gl", "octahedral"),
                sizes=(8,),
                filters=("nearest", "ewa"),
                flip=False,
            ),
        ),
        reference="exact",
        repeats=repeats,
        scenes=SCENES,
    )


@pytest.fixture(scope="module")
def ctxs():
    return {SCENE.name: sweep.prepare_scene(SCENE.name, SCENE, "exact")}


def test_resume_skips_done_points(tmp_path, ctxs, monkeypatch):
    path = tmp_path / "r.json"
    rows, _ = sweep.run_sweep(_spec(), path, progress=False, contexts=ctxs, log=lambda s: None)
    assert len(rows) == 1 + 2 + 4
    # Drop two rows from the file: only those two are computed again.
    data = json.loads(path.read_text())
    data["rows"] = data["rows"][2:]
    path.write_text(json.dumps(data))
    calls = []
    real = sweep.run_point
    monkeypatch.setattr(sweep, "run_point", lambda c, p, r: calls.append(p) or real(c, p, r))
    rows2, _ = sweep.run_sweep(_spec(), path, progress=False, contexts=ctxs, log=lambda s: None)
    assert len(calls) == 2
    assert len(rows2) == len(rows)
    assert path.with_suffix(".csv").read_text().count("\n") == len(rows) + 1


def test_rerun_reproduces_error_columns_exactly(tmp_path, ctxs):
    a, _ = sweep.run_sweep(
        _spec(2), tmp_path / "a.json", progress=False, contexts=ctxs, log=lambda s: None
    )
    b, _ = sweep.run_sweep(_spec(2), tmp_path / "b.json", progress=False, log=lambda s: None)
    assert sweep.error_columns(a) == sweep.error_columns(b)
    assert all(r["repeats"] == 2 and r["time_min_s"] <= r["time_s"] <= r["time_max_s"] for r in a)


@pytest.mark.slow  # starts a 2-worker Dask cluster: ~10 s on 2 cores
def test_dask_backend_gives_identical_errors(tmp_path, ctxs):
    a, _ = sweep.run_sweep(
        _spec(), tmp_path / "a.json", progress=False, contexts=ctxs, log=lambda s: None
    )
    b, _ = sweep.run_sweep(
        _spec(),
        tmp_path / "b.json",
        backend="dask",
        progress=False,
        contexts=ctxs,
        log=lambda s: None,
    )
    assert sweep.error_columns(a) == sweep.error_columns(b)


def test_rows_have_the_tidy_columns_and_null_unused_axes(tmp_path, ctxs):
    rows, _ = sweep.run_sweep(
        _spec(), tmp_path / "r.json", progress=False, contexts=ctxs, log=lambda s: None
    )
    exact = next(r for r in rows if r["method"] == "exact")
    assert exact["size"] is None and exact["filter"] is None and exact["spp"] is None
    # Against itself as the reference, the exact render's error is exactly zero.
    assert exact["object_relmse"] == 0.0 and exact["object_flip"] == 0.0
    assert set(sweep.COLUMNS) <= set(exact)
    env = next(r for r in rows if r["method"] == "envmap")
    assert env["object_flip"] is None
    header = (tmp_path / "r.csv").read_text().splitlines()[0].split(",")
    assert header[: len(sweep.COLUMNS)] == list(sweep.COLUMNS)


def test_texel_counts_match_the_core(ctxs):
    for kind, per in sweep.TEXELS_PER_N2.items():
        m = sm.EnvMap("latlong_mitsuba", ctxs[SCENE.name].env).resample(kind, 8, samples=1)
        assert m.faces.shape[0] * m.faces.shape[1] * m.faces.shape[2] == per * 64


def test_unknown_method_and_scene_are_named():
    with pytest.raises(ValueError, match="unknown method 'nope'"):
        sweep.Grid(("nope",)).points()
    with pytest.raises(ValueError, match="unknown scene 'elsewhere'"):
        sweep.SweepSpec((sweep.Grid(("exact",), scenes=("elsewhere",)),)).points()


def test_mirror_geometry_matches_the_core_render(ctxs):
    ctx = ctxs[SCENE.name]
    g = ctx.geometry
    assert np.array_equal(g.mask, ctx.mask)
    lat = sm.EnvMap("latlong_mitsuba", ctx.env).lookup(g.r[g.mask], "bilinear")
    # Same float64 ray, hit and reflection as src/geometry/sphere.rs up to rounding order: a
    # difference would be a lookup straddling a texel boundary, 1e-5 relative at most.
    np.testing.assert_allclose(lat, ctx.exact[g.mask], rtol=1e-5, atol=1e-6)
    # The envmap method with a sphere map and bilinear lookups is the core's sphere-map render.
    a = sweep.point_image(ctx, sweep.Point(SCENE.name, "envmap", "sphere_gl", 16, "bilinear", 4))
    b = sweep.point_image(ctx, sweep.Point(SCENE.name, "spheremap", size=16, samples=4))
    np.testing.assert_allclose(a.image, b.image, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("k", [2, 3])
def test_a_supersampled_frame_is_the_block_mean_of_a_k_times_finer_frame(ctxs, k):
    """k x k stratified rays per pixel at offsets (a + 1/2)/k are the pixel centres of a frame
    k times finer in each axis, so the supersampled frame (the sphere fast path's
    supersampled rows) must be that frame's k x k block means: an independent route."""
    ctx = ctxs[SCENE.name]
    p = sweep.Point(SCENE.name, "spheremap-supersampled", size=16, samples=2, spp=k * k)
    got = sweep.point_image(ctx, p).image
    smap = MapBuild(
        sm.EnvMap("sphere_gl", _core.latlong_to_spheremap(ctx.env, 16, 2, ctx.view)),
        "latlong",
        0.0,
        0,
    )
    c = SCENE.camera
    fine = render_scene(
        ctx.scene.with_camera(width=c.width * k, height=c.height * k),
        "spheremap-pixel",
        smap=smap,
        samples=1,
    ).color
    want = fine.reshape(c.height, k, c.width, k, 3).astype(np.float64).mean(axis=(1, 3))
    # The two routes' film coefficients round differently ((i + (a + 1/2)/k)/W against
    # (k i + a + 1/2)/(k W)): directions ~1e-16 apart, so the colours agree to float32
    # rounding (~1e-7 relative); 1e-5 leaves room for a lookup that lands on a texel edge.
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
    # ... and the frame is not the one-ray frame (the test can tell them apart).
    one = sweep.point_image(ctx, sweep.Point(SCENE.name, "spheremap", size=16, samples=2)).image
    assert np.abs(one - want).max() > 1e-3


def test_core_differentials_match_igehys_analytic_ones():
    scene = SCENE.with_camera(width=400, height=400)
    g, ref = sweep.mirror_geometry(scene), _igehy_geometry(SimpleNamespace(**sweep._sphere(scene)))
    assert np.array_equal(g.mask, ref.mask)
    # The same pixel-centre reflection up to float64 rounding order.
    np.testing.assert_allclose(g.r, ref.r, rtol=0, atol=1e-12)
    inner = g.mask.copy()
    for axis in (0, 1):
        inner &= np.roll(g.mask, 1, axis) & np.roll(g.mask, -1, axis)
    for got, want in ((g.dr_dx, ref.dr_dx), (g.dr_dy, ref.dr_dy)):
        rel = np.linalg.norm(got - want, axis=-1)[inner] / np.linalg.norm(want, axis=-1)[inner]
        # The core's central differences at ±1/4 pixel are O(step²) off the derivative; the
        # error grows towards the rim, where the reflection bends fastest (measured: median
        # 3.7e-6, worst 8.0e-3 on the pixels next to the silhouette at 400 px).
        assert np.median(rel) < 1e-3 and rel.max() < 5e-2, (np.median(rel), rel.max())


def _igehy_geometry(g):
    """Igehy's (1999) analytic ray differentials through the reflection off the sphere, in
    numpy: an independent check of the core's finite-difference field."""
    o, tgt, up = (np.asarray(v, dtype=np.float64) for v in (g.origin, g.target, g.up))
    c = np.asarray(g.center, dtype=np.float64)
    f = (tgt - o) / np.linalg.norm(tgt - o)
    right = np.cross(f, up)
    right /= np.linalg.norm(right)
    upp = np.cross(right, f)
    th = math.tan(math.radians(g.fov) / 2.0)
    aspect = g.height / g.width
    sx = (np.arange(g.width) + 0.5) / g.width
    sy = (np.arange(g.height) + 0.5) / g.height
    big_d = (
        f
        + ((2.0 * sx - 1.0) * th)[None, :, None] * right
        + ((1.0 - 2.0 * sy) * th * aspect)[:, None, None] * upp
    )
    length = np.linalg.norm(big_d, axis=-1, keepdims=True)
    d = big_d / length
    oc = o - c
    b = d @ oc
    ocl = np.linalg.norm(oc)
    cc = (ocl - g.radius) * (ocl + g.radius)
    disc = b * b - cc
    hit = disc >= 0.0
    q = -(b + np.sign(b) * np.sqrt(np.where(hit, disc, 0.0)))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.minimum(q, np.where(q != 0.0, cc / q, 0.0))
    mask = hit & (t > 0.0)
    t = np.where(mask, t, 0.0)[..., None]
    p = o + t * d
    n = (p - c) / g.radius
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)
    dn_ = np.sum(d * n, axis=-1, keepdims=True)
    r = d - 2.0 * dn_ * n

    def differential(d_big):
        dd = (d_big - np.sum(d * d_big, axis=-1, keepdims=True) * d) / length
        with np.errstate(divide="ignore", invalid="ignore"):
            dt = np.where(mask[..., None], -t * np.sum(dd * n, axis=-1, keepdims=True) / dn_, 0.0)
        dp = t * dd + dt * d
        dn = dp / g.radius
        return dd - 2.0 * (
            (np.sum(dd * n, -1, keepdims=True) + np.sum(d * dn, -1, keepdims=True)) * n + dn_ * dn
        )

    dr_dx = differential(np.broadcast_to((2.0 / g.width) * th * right, big_d.shape))
    dr_dy = differential(np.broadcast_to(-(2.0 / g.height) * th * aspect * upp, big_d.shape))
    zero = ~mask[..., None]
    return sweep.Geometry(
        mask=mask,
        r=np.where(zero, 0.0, r),
        dr_dx=np.where(zero, 0.0, dr_dx),
        dr_dy=np.where(zero, 0.0, dr_dy),
    )


def test_paired_times_rotate_the_order_and_time_every_point(ctxs, monkeypatch):
    pts = [
        sweep.Point(SCENE.name, "exact"),
        sweep.Point(SCENE.name, "spheremap", size=8, samples=1),
    ]
    calls = []
    for name in ("exact", "spheremap"):
        real = sweep.METHODS[name]
        fn = real.fn

        def wrapped(c, p, fn=fn):
            calls.append(p.method)
            return fn(c, p)

        monkeypatch.setitem(sweep.METHODS, name, dataclasses.replace(real, fn=wrapped))
    times = sweep.paired_times(ctxs[SCENE.name], pts, rounds=3)
    assert len(times) == 3 and all(len(t) == 2 and min(t) > 0 for t in times)
    # one warm-up each, then rounds in rotated order: (0, 1), (1, 0), (0, 1)
    warm_up, rounds = ["exact", "spheremap"], ["exact", "spheremap", "spheremap", "exact"] * 2
    assert calls == warm_up + rounds[:6]


def test_paired_headline_interpolates_each_round(monkeypatch):
    from spheremap.study import headline

    rows = [
        {"scene": "s", "method": "spheremap", "size": 512, "samples": 4,
         "object_relmse": math.sqrt(0.02 * 0.01), "object_flip": None},
        {"scene": "s", "method": "mitsuba", "spp": 4, "object_relmse": 0.02, "object_flip": None},
        {"scene": "s", "method": "mitsuba", "spp": 8, "object_relmse": 0.01, "object_flip": None},
        {"scene": "s", "method": "mitsuba", "spp": 16, "object_relmse": 0.005, "object_flip": None},
    ]  # fmt: skip
    # Round times: (sphere map, Mitsuba 4 spp, Mitsuba 8 spp). The map's error is the
    # geometric mean of the bracket's, so Mitsuba's time there is the geometric mean of its
    # two times: sqrt(0.1 * 0.2) / 0.05 = 2.83x, then sqrt(0.1 * 0.4) / 0.1 = 2x.
    rounds = [[0.05, 0.1, 0.2], [0.1, 0.1, 0.4], [0.05, 0.1, 0.4]]
    monkeypatch.setattr(sweep, "paired_times", lambda ctx, pts, n: rounds[:n])
    out = headline.paired_headline(None, rows, "s", 512, rounds=3)
    m = out["object_relmse"]
    assert out["rounds"] == 3 and m["spp"] == [4, 8] and "object_flip" not in out
    assert m["speedup_min"] == pytest.approx(2.0)
    assert m["speedup_median"] == pytest.approx(math.sqrt(0.02) / 0.05)
    assert m["speedup_max"] == pytest.approx(math.sqrt(0.04) / 0.05)


@pytest.mark.mitsuba
def test_the_mitsuba_arm_and_the_headline_run_for_real(tmp_path):
    """The sweep's Mitsuba arm on a tiny scene, really rendered: its error falls with the
    sample count as Monte Carlo's does, and the headline and its paired timing come out of
    real rows (not monkeypatched times)."""
    from spheremap.study import headline

    spec = sweep.SweepSpec(
        (
            sweep.Grid(("spheremap",), sizes=(64,)),
            sweep.Grid(("mitsuba",), spp=(1, 4, 16)),
        ),
        reference=64,
        repeats=1,
        scenes=SCENES,
    )
    rows, ctxs = sweep.run_sweep(spec, tmp_path / "r.json", progress=False, log=lambda s: None)
    curve = sorted((r for r in rows if r["method"] == "mitsuba"), key=lambda r: r["spp"])
    assert [r["spp"] for r in curve] == [1, 4, 16]
    assert all(r["time_s"] > 0 and r["reference"] == "mitsuba-64spp" for r in curve)
    # The RMSE of an n-sample estimate against a 64-sample reference: the two independent
    # noises add, ~ sqrt(c (1/n + 1/64)). From n = 1 to 16 that falls by sqrt(16 * 65/80) =
    # 3.6x if it were pure noise; the HDR panorama's few very bright texels make the per-pixel
    # noise heavy-tailed (measured with this seed: 0.99, 0.57, 0.39, i.e. 2.5x), so ask for a
    # fall at each step and >= 2x overall (a broken seed or sample count gives a flat curve).
    # relMSE is no good for this: one dark pixel that catches a bright texel dominates it
    # (measured 0.57, 0.084, 0.19).
    e = [r["object_rmse"] for r in curve]
    assert e[0] > e[1] > e[2] and e[0] > 2 * e[2], e
    # The map's FLIP lies between two measured Mitsuba points (errors depend on the seeds
    # only): the speed-up is interpolated from real timings. (Its relMSE lies below them all:
    # answering it needs a power law fitted to times that, on a 48x40 frame, are a few noisy
    # milliseconds; that one may come back unanswered, with the reason.)
    h = headline.headline(rows, SCENE.name, 64)
    flip = h["object_flip"]
    assert not flip["extrapolated"] and flip["speedup"] > 0 and flip["curve_time_s"] > 0
    assert "object_relmse" in h or "object_relmse" in h["unanswered"]
    paired = headline.paired_headline(ctxs[SCENE.name], rows, SCENE.name, 64, rounds=2)
    # Timed in pairs for each metric whose error a pair of Mitsuba points brackets (FLIP
    # here: measured 0.114 between 4 spp's 0.155 and 16 spp's 0.098).
    assert paired["rounds"] == 2 and paired["object_flip"]["spp"] == [4, 16]
    assert 0 < paired["object_flip"]["speedup_min"] <= paired["object_flip"]["speedup_max"]
