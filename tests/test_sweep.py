"""The sweep runner (spheremap.sweep) on a tiny scene against the core's exact render (no
Mitsuba needed, ~1 s a run): resume, exact reproduction of the error columns, the Dask backend,
and the numpy mirror geometry pinned against the core's render."""

from __future__ import annotations

import json

import numpy as np
import pytest

import spheremap as sm
from spheremap import sweep

SCENE = sweep.replace_scene(sweep.SCENES[sweep.DEFAULT_SCENE], width=48, height=40)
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
    return {SCENE.name: sweep.prepare_scene(SCENE, "exact")}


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
    # Same float64 ray, hit and reflection as src/mirror_sphere.rs up to rounding order: a
    # difference would be a lookup straddling a texel boundary, 1e-5 relative at most.
    np.testing.assert_allclose(lat, ctx.exact[g.mask], rtol=1e-5, atol=1e-6)
    # The envmap method with a sphere map and bilinear lookups is the core's sphere-map render.
    a = sweep.point_image(ctx, sweep.Point(SCENE.name, "envmap", "sphere_gl", 16, "bilinear", 4))
    b = sweep.point_image(ctx, sweep.Point(SCENE.name, "spheremap", size=16, samples=4))
    np.testing.assert_allclose(a.image, b.image, rtol=1e-5, atol=1e-6)


def test_ray_differentials_match_finite_differences():
    g = sweep.mirror_geometry(sweep.replace_scene(SCENE, width=400, height=400).geometry)
    fd = (g.r[:, 2:] - g.r[:, :-2]) / 2
    ok = g.mask[:, 2:] & g.mask[:, :-2] & g.mask[:, 1:-1]
    rel = np.abs(fd[ok] - g.dr_dx[:, 1:-1][ok]).max(-1) / np.abs(g.dr_dx[:, 1:-1][ok]).max(-1)
    # Central differences are O(h²) off; near the rim the reflection bends fast, so the bound
    # is on the median (measured ~1e-3 at 96 px, smaller at 400).
    assert np.median(rel) < 1e-2
    fd = (g.r[2:] - g.r[:-2]) / 2
    ok = g.mask[2:] & g.mask[:-2] & g.mask[1:-1]
    rel = np.abs(fd[ok] - g.dr_dy[1:-1][ok]).max(-1) / np.abs(g.dr_dy[1:-1][ok]).max(-1)
    assert np.median(rel) < 1e-2
