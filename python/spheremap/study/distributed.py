"""Running a sweep into a folder: one result file per point, then a merge; serially in this
process, or on a Dask cluster (``spheremap sweep SPEC --out DIR --scheduler ...``).

The folder ``DIR`` holds ``points/<slug>.json`` (one row each, written atomically by the
process that holds the result: this one) and the merged table ``sweep.json`` / ``sweep.csv``
(:func:`spheremap.study.sweep.write_results`), rewritten from the point files after every
point and at the end. So:

- **resumable**: a point whose file is in ``points/`` (same :data:`~spheremap.study.sweep.KEY`,
  same reference) is not run again;
- **a killed worker loses nothing and duplicates nothing**: a point's file is written once
  its result reached this process, atomically; a task lost with its worker is run again by
  Dask on another worker (its scheduler reschedules the tasks of a dead worker, and
  ``retries`` re-run a task that raised), and a point run twice writes the same file, whose
  deterministic columns are the same (:func:`spheremap.study.sweep.error_columns`);
- **identical to a serial run** in every deterministic column: a point's row depends on the
  scene context and the point only.

Workers: each task sets the core's pool to the worker's own thread count
(``spheremap.set_num_threads(nthreads)``, the threads the worker was given; unpinned: the
pool is pinned only by ``pin_workers``, which nothing here calls) and, for Mitsuba's points,
Dr.Jit's (``drjit.set_thread_count``), so a worker with ``nthreads`` threads runs at most
that many compute threads (its concurrent tasks share the one core pool of its process).
The scene contexts (the reference render among them) are computed as tasks on the cluster,
kept there and recomputed by Dask if the worker holding them dies.

``scheduler``: ``None`` (serial, in this process: the report's path), ``"local:N"`` (a
``LocalCluster`` of N worker processes on 127.0.0.1, the machine's cores shared between
them), or a scheduler address (``tcp://host:8786``).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from spheremap import _core
from spheremap._util.files import slug, write_json
from spheremap.study import sweep

__all__ = [
    "POINTS",
    "RESULTS",
    "parse_scheduler",
    "point_file",
    "read_points",
    "run_sweep_dir",
]

Row = dict[str, Any]
#: The per-point folder and the merged table inside a sweep folder.
POINTS = "points"
RESULTS = "sweep.json"
#: Re-runs of a task that raised on a worker (a dead worker's tasks are rescheduled by the
#: scheduler itself, up to its ``allowed-failures``).
RETRIES = 2


def point_file(folder: Path, p: sweep.Point, reference: str) -> Path:
    """The result file of point ``p`` against ``reference`` under ``folder/points``: a
    readable slug and a hash of the point's key (so no two points share a file)."""
    key = (p.scene, reference, p.method, p.parametrization, p.size, p.filter, p.samples, p.spp)
    digest = hashlib.sha256(json.dumps(key).encode()).hexdigest()[:12]
    what = "-".join(str(v) for v in key if v is not None and v != reference)
    return folder / POINTS / f"{slug(what, max_len=60)}-{digest}.json"


def read_points(folder: Path, reference: str) -> list[Row]:
    """The rows in ``folder/points`` scored against ``reference`` ([] if none)."""
    rows = []
    for f in sorted((Path(folder) / POINTS).glob("*.json")):
        try:
            row = json.loads(f.read_text(encoding="utf-8"))
        except ValueError as e:
            raise ValueError(f"{f}: not a sweep point file ({e})") from None
        if isinstance(row, dict) and row.get("reference") == reference:
            rows.append(row)
    return rows


def parse_scheduler(text: str | None) -> tuple[str, int | str | None]:
    """``None`` -> ("serial", None); ``"local:N"`` -> ("local", N); else ("address", text).
    A ValueError names what is wrong."""
    if text is None or text == "serial":
        return "serial", None
    if text.startswith("local"):
        _, _, n = text.partition(":")
        try:
            workers = int(n) if n else 2
        except ValueError:
            raise ValueError(f"--scheduler local:N needs a worker count, got {text!r}") from None
        if not 1 <= workers <= 256:
            raise ValueError(f"--scheduler local:N: N must be 1..256, got {workers}")
        return "local", workers
    if "://" not in text and ":" not in text:
        raise ValueError(
            f"--scheduler must be local:N or a scheduler address (tcp://host:port), got {text!r}"
        )
    return "address", text


def _worker_point(ctx: sweep.SceneContext, p: sweep.Point, repeats: int) -> Row:
    """A point on a Dask worker: the core's (and Dr.Jit's) threads set to the worker's own."""
    from distributed import get_worker

    n = int(get_worker().state.nthreads)
    if _core.num_threads() != n:
        _core.set_num_threads(n)
    if p.method == "mitsuba":
        import drjit

        drjit.set_thread_count(n)
    return sweep.run_point(ctx, p, repeats)


def _worker_context(name: str, scene: Any, reference: str | int) -> sweep.SceneContext:
    from distributed import get_worker

    n = int(get_worker().state.nthreads)
    if _core.num_threads() != n:
        _core.set_num_threads(n)
    if reference != "exact":
        import drjit

        drjit.set_thread_count(n)
    return sweep.prepare_scene(name, scene, reference)


def run_sweep_dir(
    spec: sweep.SweepSpec,
    folder: str | Path,
    *,
    scheduler: str | None = None,
    progress: bool = True,
    contexts: dict[str, sweep.SceneContext] | None = None,
    log: Callable[[str], None] = lambda s: print(s, file=sys.stderr),
    on_point: Callable[[Row], None] | None = None,
) -> tuple[list[Row], dict[str, sweep.SceneContext]]:
    """Runs the points of ``spec`` not yet in ``folder`` (see the module docs) and merges
    every point file of its reference into ``folder/sweep.json`` and ``.csv``. Returns all
    rows and the scene contexts computed here (serially; none for a cluster, whose contexts
    stay on it). ``on_point(row)`` is called after each new point's file is written."""
    kind, arg = parse_scheduler(scheduler)
    folder = Path(folder)
    ref = sweep._reference_name(spec.reference)
    points = spec.points()
    done = {sweep._row_key(r) for r in read_points(folder, ref)}
    todo = [p for p in points if sweep._point_key(p, ref) not in done]
    log(f"sweep: {len(todo)} point(s) to run, {len(points) - len(todo)} already in {folder}")
    meta = {"reference": ref, "repeats": spec.repeats, "scheduler": scheduler or "serial"}
    bar = sweep._Progress(len(todo), progress, log)

    def finished(row: Row, p: sweep.Point) -> None:
        write_json(point_file(folder, p, ref), row)
        merge(folder, ref, meta)
        if on_point is not None:
            on_point(row)
        bar.update(1)

    ctxs = dict(contexts or {})
    try:
        if kind == "serial":
            for name in sorted({p.scene for p in todo} - set(ctxs)):
                t0 = time.perf_counter()
                ctxs[name] = sweep.prepare_scene(name, spec.scenes[name], spec.reference)
                log(f"scene {name}: reference {ref} in {time.perf_counter() - t0:.1f} s")
            for p in todo:
                bar.set_postfix_str(f"{p.scene} {p.method} {p.size or ''} {p.spp or ''}".strip())
                finished(sweep.run_point(ctxs[p.scene], p, spec.repeats), p)
        elif todo:
            _run_dask(kind, arg, spec, todo, ctxs, finished, log)
    finally:
        bar.close()
    rows = merge(folder, ref, meta)
    return rows, ctxs


def merge(folder: Path, reference: str, meta: dict[str, Any]) -> list[Row]:
    """The point files of ``reference`` merged into ``folder/sweep.json`` and ``.csv``, one
    row per key (the files are named by key, so there is one file per key)."""
    rows = read_points(folder, reference)
    keys = [sweep._row_key(r) for r in rows]
    if len(set(keys)) != len(keys):  # pragma: no cover - the file names are keyed
        raise RuntimeError(f"{folder}: two point files hold the same point")
    sweep.write_results(folder / RESULTS, rows, meta)
    return sorted(rows, key=sweep._sort_key)


def _run_dask(
    kind: str,
    arg: int | str | None,
    spec: sweep.SweepSpec,
    todo: Sequence[sweep.Point],
    ctxs: dict[str, sweep.SceneContext],
    finished: Callable[[Row, sweep.Point], None],
    log: Callable[[str], None],
) -> None:
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if kind == "local":
        assert isinstance(arg, int)
        cores = os.cpu_count() or 1
        cluster = LocalCluster(
            n_workers=arg,
            threads_per_worker=max(1, cores // arg),
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        )
        address: Any = cluster
    else:
        address = arg
    try:
        with Client(address) as client:
            info = client.scheduler_info()
            log(
                f"dask: {len(info['workers'])} worker(s), "
                + ", ".join(f"{w['nthreads']} thread(s)" for w in info["workers"].values())
            )
            shipped = {
                name: (
                    client.scatter(ctxs[name], broadcast=True)
                    if name in ctxs
                    else client.submit(
                        _worker_context, name, spec.scenes[name], spec.reference, pure=False
                    )
                )
                for name in sorted({p.scene for p in todo})
            }
            futures = {
                client.submit(
                    _worker_point, shipped[p.scene], p, spec.repeats, pure=False, retries=RETRIES
                ): p
                for p in todo
            }
            for fut in as_completed(futures):
                finished(fut.result(), futures[fut])
    finally:
        if cluster is not None:
            cluster.close()
