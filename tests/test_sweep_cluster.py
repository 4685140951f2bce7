"""Sweeps into a folder (spheremap.study.distributed), serially and on a Dask LocalCluster of
worker processes on 127.0.0.1: one file per point, resume, identical deterministic columns,
and a worker killed mid-sweep that loses and duplicates nothing. The SPEC files and names of
``spheremap sweep`` (spheremap.study.sweep_spec) and the command itself."""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import pytest

from spheremap import cli
from spheremap.scene.errors import SceneError
from spheremap.study import distributed, sweep, sweep_spec

SCENE = sweep.SCENES[sweep.DEFAULT_SCENE].with_camera(width=48, height=40)


def _spec(reference: str | int = "exact", mitsuba: bool = False) -> sweep.SweepSpec:
    grids = [
        sweep.Grid(("exact", "spheremap"), scenes=(SCENE.name,), sizes=(8, 16, 32)),
        sweep.Grid(
            ("spheremap",), scenes=(SCENE.name,), sizes=(16,), samples=(1, "footprint"), flip=False
        ),
        sweep.Grid(
            ("envmap",),
            scenes=(SCENE.name,),
            parametrizations=("cube_gl", "octahedral"),
            sizes=(8,),
            filters=("nearest", "ewa"),
            flip=False,
        ),
    ]
    if mitsuba:
        grids.append(sweep.Grid(("mitsuba",), scenes=(SCENE.name,), spp=(1, 2)))
    return sweep.SweepSpec(tuple(grids), reference=reference, repeats=1, scenes={SCENE.name: SCENE})


def _quiet(_: str) -> None:
    pass


def test_serial_run_writes_one_file_per_point_and_resumes(tmp_path):
    spec = _spec()
    rows, _ = distributed.run_sweep_dir(spec, tmp_path, progress=False, log=_quiet)
    files = sorted((tmp_path / distributed.POINTS).glob("*.json"))
    assert len(files) == len(spec.points()) == len(rows)
    merged = json.loads((tmp_path / distributed.RESULTS).read_text())["rows"]
    assert len(merged) == len(rows)
    # Remove two point files: only those two run again, and the merge is whole again.
    for f in files[:2]:
        f.unlink()
    ran = []
    rows2, _ = distributed.run_sweep_dir(
        spec, tmp_path, progress=False, log=_quiet, on_point=ran.append
    )
    assert len(ran) == 2
    assert sweep.error_columns(rows2) == sweep.error_columns(rows)
    # A point's file name is its key's: no two points share one.
    names = {distributed.point_file(tmp_path, p, "exact").name for p in spec.points()}
    assert len(names) == len(spec.points())


def test_the_folder_runner_matches_the_table_runner(tmp_path):
    a, _ = distributed.run_sweep_dir(_spec(), tmp_path / "a", progress=False, log=_quiet)
    b, _ = sweep.run_sweep(_spec(), tmp_path / "b.json", progress=False, log=_quiet)
    assert sweep.error_columns(a) == sweep.error_columns(b)


@pytest.mark.slow  # two worker processes importing Mitsuba: ~30 s on 2 cores
@pytest.mark.mitsuba
def test_a_dask_sweep_equals_the_serial_sweep_on_every_deterministic_column(tmp_path):
    spec = _spec(reference=4, mitsuba=True)
    serial, _ = distributed.run_sweep_dir(spec, tmp_path / "serial", progress=False, log=_quiet)
    dask, _ = distributed.run_sweep_dir(
        spec, tmp_path / "dask", scheduler="local:2", progress=False, log=_quiet
    )
    assert len(dask) == len(serial) == len(spec.points())
    assert sweep.error_columns(dask) == sweep.error_columns(serial)
    # The Mitsuba points are there and scored (not a vacuous comparison).
    assert sum(r["method"] == "mitsuba" for r in dask) == 2
    assert all(r["object_relmse"] > 0 for r in dask if r["method"] == "mitsuba")


@pytest.mark.slow  # a 2-worker LocalCluster, one worker killed and restarted: ~20 s
def test_a_worker_killed_mid_sweep_loses_nothing_and_duplicates_nothing(tmp_path):
    from dask.distributed import Client, LocalCluster

    # Heavier points (a larger frame, repeats) so that tasks are in flight when one is killed.
    big = SCENE.with_camera(width=160, height=128)
    grids = (
        sweep.Grid(("exact", "spheremap"), scenes=(big.name,), sizes=(32, 64, 128, 256)),
        sweep.Grid(
            ("envmap",),
            scenes=(big.name,),
            parametrizations=tuple(sweep.TEXELS_PER_N2),
            sizes=(64,),
            filters=("bilinear", "ewa"),
            flip=False,
        ),
    )
    spec = sweep.SweepSpec(grids, reference="exact", repeats=3, scenes={big.name: big})
    serial, _ = distributed.run_sweep_dir(spec, tmp_path / "serial", progress=False, log=_quiet)
    killed: dict[str, object] = {}
    with (
        LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        Client(cluster) as client,
    ):
        pids = client.run(os.getpid)

        def killer() -> None:
            # After the first result, kill a worker that is running a point right now.
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not killed:
                if list((tmp_path / "dask" / distributed.POINTS).glob("*.json")):
                    busy = {w: ts for w, ts in client.processing().items() if ts}
                    for w, tasks in busy.items():
                        if any(str(t).startswith("_worker_point") for t in tasks):
                            os.kill(pids[w], signal.SIGKILL)
                            killed.update(worker=w, tasks=list(tasks))
                            return
                time.sleep(0.02)

        t = threading.Thread(target=killer, daemon=True)
        t.start()
        dask, _ = distributed.run_sweep_dir(
            spec,
            tmp_path / "dask",
            scheduler=cluster.scheduler_address,
            progress=False,
            log=_quiet,
        )
        t.join(timeout=5)
    assert killed, "no worker was killed while running a point (the test did not test)"
    files = list((tmp_path / "dask" / distributed.POINTS).glob("*.json"))
    assert len(files) == len(spec.points()) == len(dask)
    keys = [sweep._row_key(r) for r in dask]
    assert len(set(keys)) == len(keys)
    assert sweep.error_columns(dask) == sweep.error_columns(serial)


def test_spec_names_and_files(tmp_path):
    assert len(sweep_spec.load_spec("quick").points()) > 10
    lib = sweep_spec.load_spec("hdri_sphere,hdr_sun")
    assert set(lib.scenes) == {"hdri_sphere", "hdr_sun"}
    f = tmp_path / "s.toml"
    f.write_text(
        'reference = "exact"\nrepeats = 1\n[scenes]\nball = "hdri_sphere"\n'
        '[[grid]]\nmethods = ["spheremap"]\nsizes = [16, 32]\nsamples = [4, "footprint"]\n'
    )
    spec = sweep_spec.load_spec(f)
    assert spec.reference == "exact" and len(spec.points()) == 4
    f.write_text('[scenes]\nball = "hdri_sphere"\n[[grid]]\nmethods = ["nope"]\n')
    with pytest.raises(ValueError, match="unknown method"):
        sweep_spec.load_spec(f)
    f.write_text('[scenes]\nball = "no_such_scene"\n')
    with pytest.raises(ValueError, match="no_such_scene"):
        sweep_spec.load_spec(f)
    f.write_text('sizes = [1]\n[scenes]\nball = "hdri_sphere"\n')
    with pytest.raises(ValueError, match="unknown key"):
        sweep_spec.load_spec(f)
    with pytest.raises(ValueError, match="local:N"):
        distributed.parse_scheduler("local:x")


def test_a_scene_file_is_a_spec_and_every_scene_is_checked_when_read(tmp_path):
    """A scene file of one's own sweeps with the default grids, as a library scene's name
    does (it was refused for its scene keys); a scene the sweep's methods cannot render is
    refused when the SPEC is read, not after the sweep says how many points it will run."""
    mine = tmp_path / "my_ball.toml"
    mine.write_text('[camera]\nfov = 35\n[[objects]]\ntype = "sphere"\n')
    spec = sweep_spec.load_spec(mine)
    assert list(spec.scenes) == ["my_ball"] and spec.scenes["my_ball"].camera.fov == 35
    want = sweep_spec.load_spec("hdri_sphere").points()
    assert len(spec.points()) == len(want) > 10
    torus = tmp_path / "torus.toml"
    torus.write_text('[[objects]]\ntype = "generated"\ngenerator = "torus"\n')
    with pytest.raises(ValueError, match="one analytic mirror sphere"):
        sweep_spec.load_spec(torus)
    named = tmp_path / "s.toml"
    named.write_text(f'[scenes]\nt = "{torus}"\n')
    with pytest.raises(ValueError, match=r"s\.toml: \[scenes\] t: scene 'torus': the sweep's"):
        sweep_spec.load_spec(named)
    # A scene file's own errors name their key and line; a scene file's [reference] table
    # is not a SPEC's reference; a file of neither kind says so.
    mine.write_text("[camera]\nfovv = 35\n")
    with pytest.raises(SceneError, match=r"my_ball\.toml:2"):
        sweep_spec.load_spec(mine)
    mine.write_text('[reference]\npasses = 2\n[[objects]]\ntype = "sphere"\n')
    assert list(sweep_spec.load_spec(mine).scenes) == ["my_ball"]
    mine.write_text("foo = 1\n")
    with pytest.raises(ValueError, match=r"neither a sweep file .* nor a scene file"):
        sweep_spec.load_spec(mine)


def test_the_sweep_command(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(
        'reference = "exact"\nrepeats = 1\n[scenes]\nball = "hdri_sphere"\n'
        '[[grid]]\nmethods = ["exact", "spheremap"]\nsizes = [16]\n'
    )
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "out")]) == 0
    assert "2 point(s)" in capsys.readouterr().out
    assert (tmp_path / "out" / "sweep.csv").is_file()
    assert cli.main(["sweep", str(tmp_path / "missing.toml"), "--out", str(tmp_path)]) == 2
    assert cli.main(["sweep", "quick", "--out", str(tmp_path), "--scheduler", "x"]) == 2
