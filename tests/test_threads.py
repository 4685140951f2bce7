"""The core's worker pool (``src/util/threads.rs``): no process-wide side effects.

Importing ``spheremap`` starts no thread; the pool starts on the first parallel call, and
only then; rayon's global pool is never started; a child forked after the parent used the
pool gets a fresh one (and one ``RuntimeWarning``) instead of hanging; pinning is opt-in,
so two single-thread processes each run at their solo speed. Each check runs in a fresh
interpreter (``_run``), with a timeout, so that a regression fails instead of hanging the
suite and no test changes the pool of the process running the suite.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time

import pytest

import spheremap as sm
from spheremap import _core

LINUX = sys.platform == "linux"
# numpy's BLAS may start threads of its own at import: one thread each, so that the thread
# counts below are spheremap's alone.
_ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

# Helpers the child scripts share: the threads of this process and their CPU masks (Linux).
_PRELUDE = textwrap.dedent(
    """
    import json, os, sys, time

    def tasks():
        out = {}
        for t in os.listdir("/proc/self/task"):
            try:
                with open(f"/proc/self/task/{t}/comm") as f:
                    name = f.read().strip()
                with open(f"/proc/self/task/{t}/status") as f:
                    key = "Cpus_allowed_list"
                    cpus = next(l.split(":")[1].strip() for l in f if l.startswith(key))
            except (FileNotFoundError, StopIteration):
                continue  # a thread that ended while we looked
            out[int(t)] = (name, cpus)
        return out

    def cpu_list(text):
        cpus = []
        for part in text.split(","):
            a, _, b = part.partition("-")
            cpus.extend(range(int(a), int(b or a) + 1))
        return cpus

    def workers():
        ours = [(n, c) for n, c in tasks().values() if n.startswith("spheremap-w")]
        return sorted((name, cpu_list(cpus)) for name, cpus in ours)
    """
)


def _run(script: str, timeout: float = 60, env: dict | None = None) -> dict:
    """Runs `script` (after the prelude) in a fresh interpreter; it prints one JSON line."""
    r = subprocess.run(
        [sys.executable, "-c", _PRELUDE + textwrap.dedent(script)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env or _ENV,
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not LINUX, reason="counts threads in /proc/self/task")
def test_importing_starts_no_thread_and_the_first_parallel_call_starts_the_pool() -> None:
    out = _run(
        """
        import numpy as np
        before = len(tasks())
        import spheremap as sm
        after_import = len(tasks())
        n = sm._core.num_threads()
        info = sm._core.thread_pool_info()
        sm._core.pin_workers(False)
        sm._core.set_num_threads(None)
        after_queries = len(tasks())
        sm.sphere_uv(np.array([[0.0, 0.0, 1.0]]))
        after_call = len(tasks())
        print(json.dumps(dict(before=before, after_import=after_import, n=n, info=info,
                              after_queries=after_queries, after_call=after_call,
                              info_after=sm._core.thread_pool_info(), pid=os.getpid())))
        """
    )
    assert out["after_import"] == out["before"]
    assert out["after_queries"] == out["before"]
    assert out["info"]["started"] is False and out["info"]["pid"] is None
    assert out["after_call"] == out["before"] + out["n"]
    assert out["info_after"]["started"] is True
    assert out["info_after"]["pid"] == out["pid"]
    assert out["info_after"]["threads"] == out["n"]


@pytest.mark.skipif(not LINUX, reason="reads thread names in /proc/self/task")
def test_every_parallel_call_runs_in_the_core_pool_never_in_rayons_global_one() -> None:
    """A thread of rayon's global pool would hang a forked child: after calls of every kind
    (element-wise, lookups, finiteness scans, maps, envmaps, renders, meshes, files), every
    thread but the main one is a worker of the core's pool (named ``spheremap-w<i>``)."""
    out = _run(
        """
        import tempfile
        import numpy as np
        import spheremap as sm
        rng = np.random.default_rng(1)
        d = rng.normal(size=(50_000, 3))
        sm.sphere_uv(d); sm.sphere_dir(sm.sphere_uv(d)); sm.latlong_uv(d); sm.reflect(d, d)
        env = rng.random((32, 64, 3), dtype=np.float32)
        sm.latlong_lookup(env, d)
        smap = sm.latlong_to_spheremap(env, 64, samples=2)
        sm.spheremap_lookup(smap, d)
        cam = dict(origin=(0, 0, 4), target=(0, 0, 0), fov=40, width=32, height=32)
        sm.render_mirror_sphere(env, **cam)
        sm.render(env, **cam, method="spheremap-pixel", smap=smap)
        mesh = sm.generate_mesh("icosphere")
        sm.render(env, **cam, mesh=mesh)
        sm.reflection_field(**cam)
        e = sm.EnvMap("latlong_mitsuba", env)
        cube = e.resample("cube_gl", 16, samples=2)
        cube.lookup(d, "bilinear")
        small = d[:1000] / np.linalg.norm(d[:1000], axis=1, keepdims=True)
        e.lookup(small, "ewa", dd_dx=small * 1e-3, dd_dy=small[:, ::-1] * 1e-3)
        sm.sphere_map_from_cube(cube, 32, method="tessellated")
        sm.sphere_map_from_function(e.lookup, 16, samples=2)
        sm.diagnostics("octahedral", 16)
        p, n, f = mesh["positions"], mesh["normals"], mesh["faces"]
        sm.make_mesh(p, n, f)
        sm.intersect_mesh(p, n, f, np.zeros((1000, 3)) + [0, 0, 4], -small)
        with tempfile.TemporaryDirectory() as t:
            sm.write_exr(t + "/a.exr", env); sm.read_exr(t + "/a.exr"); sm.read_image(t + "/a.exr")
            sm.write_png(t + "/a.png", env)
            sm.write_mesh_ply(t + "/m.ply", p, n, f)
            sm.load_mesh(t + "/m.ply")
        main = os.getpid()
        # The exr crate compresses and decompresses each file on a short-lived pool of its own
        # ("OpenEXR Block ..." threads, ended once the file is done, not always before this
        # line): not rayon's global pool, and nothing a forked child inherits a need for.
        others = sorted(
            name
            for tid, (name, _) in tasks().items()
            if tid != main and not name.startswith("OpenEXR Block")
        )
        print(json.dumps(dict(others=others, n=sm._core.num_threads())))
        """
    )
    assert out["others"] == sorted(f"spheremap-w{i}" for i in range(out["n"]))


@pytest.mark.skipif(not LINUX, reason="needs the fork start method")
def test_a_child_forked_after_the_parent_used_the_pool_gets_a_fresh_pool_and_one_warning() -> None:
    """Before the core had a pool of its own, this child hung forever in its first parallel
    call (rayon's global pool does not survive ``fork``). 2 M directions: several parallel
    tasks per worker. 60 s: the whole script takes about a second."""
    out = _run(
        """
        import multiprocessing as mp
        import warnings
        import numpy as np
        import spheremap as sm

        d = np.random.default_rng(2).normal(size=(2_000_000, 3))
        want = sm.sphere_uv(d)  # the parent starts its pool

        def child(q):
            with warnings.catch_warnings(record=True) as w:
                warnings.simplefilter("always")
                t0 = time.perf_counter()
                ok = bool(np.array_equal(sm.sphere_uv(d), want))
                ok2 = bool(np.array_equal(sm.sphere_uv(d), want))
                secs = time.perf_counter() - t0
            said = [f"{x.category.__name__}: {x.message}" for x in w]
            q.put(dict(ok=ok and ok2, secs=secs, info=sm._core.thread_pool_info(),
                       pid=os.getpid(), warnings=said))

        ctx = mp.get_context("fork")
        q = ctx.Queue()
        p = ctx.Process(target=child, args=(q,))
        p.start()
        try:
            res = q.get(timeout=30)
        except Exception:
            res = None
        p.join(5)
        if p.is_alive():
            p.kill()
        print(json.dumps(dict(res=res, parent=sm._core.thread_pool_info())))
        """
    )
    res = out["res"]
    assert res is not None, "the forked child did not answer within 30 s (a hung pool?)"
    assert res["ok"]
    assert res["info"]["started"] and res["info"]["rebuilt_after_fork"]
    assert res["info"]["pid"] == res["pid"]
    assert len(res["warnings"]) == 1, res["warnings"]
    assert res["warnings"][0].startswith("RuntimeWarning: spheremap: this process was forked")
    assert f"fresh pool of {res['info']['threads']} worker(s)" in res["warnings"][0]
    assert not out["parent"]["rebuilt_after_fork"]


# The workload of the two-process test: a 128² sphere map with 8x8 samples per texel from a
# 64x128 panorama (98 KB: in one core's L2), 10 times: ~0.25 s of pure compute on the worker
# (the calling thread's share is under 1%, so pinning both workers to one CPU halves each
# process's speed). sphere_uv on 100k directions was tried first: a quarter of its time is on
# the unpinned calling thread (allocating and freeing the output), which blurs the effect.
_WORKER = """
import numpy as np
import spheremap as sm
sm._core.set_num_threads(1)
env = np.random.default_rng(3).random((64, 128, 3), dtype=np.float32)
sm.latlong_to_spheremap(env, 128, samples=8)
print("ready", flush=True)
for line in sys.stdin:
    t0 = time.perf_counter()
    for _ in range(10):
        sm.latlong_to_spheremap(env, 128, samples=8)
    print(time.perf_counter() - t0, flush=True)
"""


def _busy_ticks(pids: list[int]) -> tuple[int, int]:
    """The CPU time the machine's processes took (user, nice and system time) and that of the
    processes `pids`, in clock ticks (``/proc/stat``, ``/proc/PID/stat``). Interrupt time is
    left out: it belongs to no process, and two workers pinned to one CPU make the idle one
    try to balance load in softirqs all the time."""
    with open("/proc/stat") as f:
        user, nice, system = map(int, f.readline().split()[1:4])
    ours = 0
    for pid in pids:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        ours += int(fields[11]) + int(fields[12])  # utime, stime
    return user + nice + system, ours


def _two_process_ratios(rounds: int = 5) -> tuple[float, float, float]:
    """Each process's solo time over its time beside the other, as medians of `rounds`
    interleaved rounds (A alone, B alone, both at once), and the CPU that anything else on
    the machine took during a round (the median over rounds, in CPUs)."""
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _PRELUDE + _WORKER],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=_ENV,
        )
        for _ in range(2)
    ]
    pids = [p.pid for p in procs]
    foreign: list[float] = []
    try:
        for p in procs:
            assert p.stdout.readline().strip() == "ready"

        def go(ps):
            (busy0, ours0), t0 = _busy_ticks(pids), time.perf_counter()
            for p in ps:
                p.stdin.write("go\n")
                p.stdin.flush()
            times = [float(p.stdout.readline()) for p in ps]
            (busy1, ours1), wall = _busy_ticks(pids), time.perf_counter() - t0
            other = (busy1 - busy0) - (ours1 - ours0)
            foreign.append(other / os.sysconf("SC_CLK_TCK") / wall)
            return times

        solo, both = [[], []], [[], []]
        for _ in range(rounds):
            solo[0] += go([procs[0]])
            solo[1] += go([procs[1]])
            for k, t in enumerate(go(procs)):
                both[k].append(t)
        med = lambda xs: sorted(xs)[len(xs) // 2]  # noqa: E731
        return med(solo[0]) / med(both[0]), med(solo[1]) / med(both[1]), med(foreign)
    finally:
        for p in procs:
            p.stdin.close()
            p.wait(10)


@pytest.mark.skipif(
    not LINUX or len(os.sched_getaffinity(0)) < 2,
    reason="two processes at full speed need two CPUs (and /proc to see the machine's load)",
)
def test_two_single_thread_processes_each_run_at_their_solo_speed() -> None:
    """Pinned by default, both single-worker pools went to CPU 0: each ran at 0.5x its solo
    speed (1.42 s against 0.71 s). Unpinned (the default now) the scheduler gives each its own
    CPU. 0.8: well above the 0.5 of a shared CPU, with room for what the two processes share
    (caches, memory bandwidth, on a 2-vCPU VM the hypervisor's neighbours). Another program
    busy on the machine would make the figures meaningless (a third runnable process leaves
    each of ours 2/3 of a CPU): an attempt during which anything else took more than 0.25 CPU
    (enough to pull ours to ~0.9, not to 0.8; the suite's own pytest process idles at well
    under that, and the tick counters' 10 ms steps read as ~0.1 CPU) is retried, up to 5;
    if the machine is never quiet, the test skips, saying so (in CI, where the machine runs
    nothing else, a skip fails the run)."""
    noisy = []
    for _attempt in range(5):
        a, b, foreign = _two_process_ratios()
        if foreign <= 0.25:
            break
        noisy.append(round(foreign, 2))
        time.sleep(2)
    else:
        pytest.skip(f"the machine was busy with other work in every attempt (CPUs: {noisy})")
    assert a >= 0.8 and b >= 0.8, (
        f"solo/together speed ratios {a:.2f}, {b:.2f} (want >= 0.8); other load {foreign:.2f} CPU"
    )


@pytest.mark.skipif(not LINUX, reason="reads the workers' CPU masks in /proc")
def test_pin_workers_pins_each_worker_to_a_cpu_of_its_own_and_false_unpins() -> None:
    out = _run(
        """
        import numpy as np
        import spheremap as sm
        allowed = sorted(os.sched_getaffinity(0))
        n = min(2, len(allowed))
        sm._core.set_num_threads(n)
        d = np.ones((100_000, 3))

        def settle(pred):
            # A replaced pool's workers end once idle: wait (at most 10 s) until only the new
            # pool's remain.
            for _ in range(200):
                w = workers()
                if len(w) == n and pred(w):
                    return w
                time.sleep(0.05)
            return workers()

        plan = sm._core.pin_workers(True)
        sm.sphere_uv(d)
        pinned = settle(lambda w: all(len(c) == 1 for _, c in w))
        info_pinned = sm._core.thread_pool_info()
        off = sm._core.pin_workers(False)
        sm.sphere_uv(d)
        unpinned = settle(lambda w: all(c == allowed for _, c in w))
        info_unpinned = sm._core.thread_pool_info()
        # More workers than CPUs: pinning is impossible, so it is not done.
        sm._core.set_num_threads(len(allowed) + 1)
        impossible = sm._core.pin_workers(True)
        print(json.dumps(dict(allowed=allowed, n=n, plan=plan, pinned=pinned, off=off,
                              unpinned=unpinned, info_pinned=info_pinned,
                              info_unpinned=info_unpinned, impossible=impossible)))
        """
    )
    n, allowed = out["n"], out["allowed"]
    assert out["plan"] == allowed[:n]
    assert out["pinned"] == [[f"spheremap-w{i}", [allowed[i]]] for i in range(n)]
    assert out["info_pinned"]["pinned_cpus"] == allowed[:n]
    assert out["off"] == []
    assert out["unpinned"] == [[f"spheremap-w{i}", allowed] for i in range(n)]
    assert out["info_unpinned"]["pinned_cpus"] == []
    assert out["impossible"] == []


def test_the_pinning_environment_variable_pins_when_the_pool_is_built() -> None:
    env = {**_ENV, "SPHEREMAP_PIN_WORKERS": "1", "RAYON_NUM_THREADS": "1"}
    out = _run(
        """
        import numpy as np
        import spheremap as sm
        before = sm._core.thread_pool_info()
        sm.sphere_uv(np.ones((10, 3)))
        print(json.dumps(dict(before=before, after=sm._core.thread_pool_info(),
                              first=sorted(os.sched_getaffinity(0))[0])))
        """,
        env=env,
    )
    assert out["before"]["started"] is False and out["before"]["threads"] == 1
    if LINUX:
        assert out["after"]["pinned_cpus"] == [out["first"]]


def test_set_num_threads_sets_what_the_next_call_uses_and_refuses_nonsense() -> None:
    out = _run(
        """
        import numpy as np
        import spheremap as sm
        default = sm._core.num_threads()
        sm._core.set_num_threads(3)
        three = sm._core.num_threads()
        sm.sphere_uv(np.ones((10, 3)))
        info = sm._core.thread_pool_info()
        sm._core.set_num_threads(None)
        print(json.dumps(dict(default=default, three=three, info=info,
                              back=sm._core.num_threads())))
        """,
        env={**_ENV, "RAYON_NUM_THREADS": "2"},
    )
    assert out["default"] == 2 and out["back"] == 2
    assert out["three"] == 3 and out["info"]["threads"] == 3 and out["info"]["started"]
    for bad in (0, -1):
        with pytest.raises(ValueError, match="n >= 1"):
            _core.set_num_threads(bad)
    with pytest.raises(ValueError, match="number of threads"):
        _core.set_num_threads(1_000_000)
    with pytest.raises(TypeError):
        _core.set_num_threads("2")  # type: ignore[arg-type]
    assert isinstance(sm._core.num_threads(), int)


def test_eight_threads_writing_one_path_all_succeed(tmp_path) -> None:
    """Every writer of the core writes atomically through one helper
    (``src/util/atomic.rs``) with a temporary name of its own per write: 8 threads writing
    one path 20 times each (the GIL is released while the core writes) all succeed, and the
    file holds one complete write. With the old shared ``.NAME.PID.tmp`` name this raised
    ``OSError: No such file or directory``. No temporary is left behind."""
    import threading

    import numpy as np

    path = tmp_path / "same.exr"
    images = [np.full((16, 24, 3), t, np.float32) for t in range(8)]
    errors: list[BaseException] = []

    def writer(t: int) -> None:
        try:
            for _ in range(20):
                sm.write_exr(path, images[t])
                sm.write_png(tmp_path / "same.png", images[t] / 8)
        except BaseException as e:  # reported below, with the others
            errors.append(e)

    threads = [threading.Thread(target=writer, args=(t,)) for t in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    back = sm.read_exr(path)
    assert any(np.array_equal(back, img) for img in images)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["same.exr", "same.png"]
