"""Shared by the benchmark scripts: machine and version facts, load averages, a timer that
interleaves the contenders, and writing one named section of ``BENCHMARKS.md``.

The machine this project is measured on is small and shared (other people's builds run on
it), so every timing here is a *median of repeats*, contenders are timed *interleaved* in
the same run (A, B, A, B, ...: a burst of load hits both), and the 1-minute load average is
recorded next to each figure so a reader can judge how loaded the machine was.
"""

from __future__ import annotations

import datetime as _dt
import os
import re
import shlex
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from spheremap._util import provenance
from spheremap._util.files import atomic_write

ROOT = Path(__file__).resolve().parent.parent


def load_average() -> tuple[float, float, float]:
    """``os.getloadavg()`` (1, 5, 15 minutes); NaNs where the platform has none."""
    try:
        return os.getloadavg()
    except OSError:  # pragma: no cover - not on Linux
        nan = float("nan")
        return (nan, nan, nan)


def fmt_load(load: tuple[float, float, float]) -> str:
    return "/".join(f"{x:.2f}" for x in load)


def cpu_model() -> str:
    """The CPU model name (the package's one provenance collector)."""
    return provenance.cpu_model()


def git_revision() -> str:
    """``<short commit>`` plus ``+dirty`` when the working tree has changes other than
    BENCHMARKS.md itself (which ``make bench`` rewrites section by section: the code
    measured is the commit's)."""
    import subprocess

    rev = provenance.git_revision(ROOT) or "unknown"
    if rev.endswith("+dirty"):
        r = subprocess.run(
            ["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True
        )
        changed = [line[3:] for line in r.stdout.splitlines() if line.strip()]
        if r.returncode == 0 and changed and all(c == "BENCHMARKS.md" for c in changed):
            rev = rev.removesuffix("+dirty")
    return rev


def core_build() -> str:
    """Which compiled core is loaded (:func:`spheremap._util.provenance.core_build`)."""
    return provenance.core_build()


def build_note(start: str, children: dict[str, str] | None = None) -> str:
    """A note when the core on disk changed while the benchmark ran ("" otherwise). This
    process keeps the build it loaded at the start; a child process (``children``: what
    it ran -> the build it loaded) may have loaded another."""
    end = core_build()
    notes = []
    if end != start:
        notes.append(
            f"**Note: the compiled core was rebuilt on disk during this run** (loaded at "
            f"the start: {start}; on disk at the end: {end}). This process ran the build it "
            "loaded at the start throughout."
        )
    for what, build in (children or {}).items():
        if build != start:
            notes.append(
                f"**Warning: {what} ran in a child process that loaded a different build** "
                f"({build}): compare those rows with the others with care."
            )
    return " ".join(notes)


def versions(extra: tuple[str, ...] = ()) -> dict[str, str]:
    """Versions of Python, numpy, spheremap (with the git revision), the core's build and
    ``extra`` distributions (the package's one provenance collector)."""
    v = provenance.versions(extra)
    out = {
        "python": str(v["python"]),
        "numpy": str(v["numpy"]),
        "spheremap": f"{v['spheremap']} (git {git_revision()})",
        "core build": core_build(),
    }
    for name in extra:
        out[name] = str(v.get(name) or "not installed")
    return out


def pin_workers() -> list[int]:
    """A benchmark owns the machine, so it pins the core's workers one per CPU
    (``src/util/threads.rs``: opt-in for a library, which cannot know it owns the machine);
    ``SPHEREMAP_PIN_WORKERS=0`` leaves them unpinned. Returns the CPUs used."""
    from spheremap import _core

    return _core.pin_workers(os.environ.get("SPHEREMAP_PIN_WORKERS", "1") == "1")


def machine() -> dict[str, str]:
    """Platform, CPU, cores and the core's worker threads (without starting its pool)."""
    m = provenance.machine()
    rayon = os.environ.get("RAYON_NUM_THREADS")
    threads = str(m.get("core_threads", rayon or m["cpu_count"]))
    pinned = m.get("core_pinned_cpus") or []
    return {
        "platform": str(m["platform"]),
        "cpu": str(m["cpu"]),
        "logical cores": str(m["cpu_count"]),
        "core threads": threads
        + (f", pinned to CPUs {pinned} (spheremap.pin_workers)" if pinned else ", not pinned"),
    }


def command_line() -> str:
    """The command that ran this script, as a reader would type it from the repo root."""
    exe = sys.executable
    try:
        exe = os.path.relpath(exe, ROOT) if Path(exe).is_relative_to(ROOT) else exe
    except ValueError:  # pragma: no cover - another drive on Windows
        pass
    script = Path(sys.argv[0]).resolve()
    arg0 = os.path.relpath(script, ROOT) if script.is_relative_to(ROOT) else str(script)
    return shlex.join([exe, arg0, *sys.argv[1:]])


def now() -> str:
    return _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M:%S %Z")


@dataclass
class Timing:
    """Seconds per repeat of one contender, with the load average around the runs."""

    name: str
    times: list[float] = field(default_factory=list)
    load_before: tuple[float, float, float] = (0.0, 0.0, 0.0)
    load_after: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def median(self) -> float:
        return statistics.median(self.times)

    @property
    def spread(self) -> str:
        """min-max of the repeats, for a reader to see the noise."""
        return f"{min(self.times):.4g}-{max(self.times):.4g}"


def time_interleaved(
    contenders: dict[str, Callable[[], object]],
    repeats: int,
    warmup: int = 1,
    setup: dict[str, Callable[[], object]] | None = None,
) -> dict[str, Timing]:
    """Times each callable ``repeats`` times after ``warmup`` untimed calls, interleaved:
    round r runs every contender once (in a rotated order, so none is always first).
    ``setup[name]``, where given, runs untimed before each of that contender's calls (e.g.
    setting the thread count it runs with)."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    names = list(contenders)
    out = {n: Timing(n) for n in names}
    prep = setup or {}
    load0 = load_average()
    for _ in range(warmup):
        for n in names:
            if n in prep:
                prep[n]()
            contenders[n]()
    for r in range(repeats):
        order = names[r % len(names) :] + names[: r % len(names)]
        for n in order:
            if n in prep:
                prep[n]()
            t0 = time.perf_counter()
            contenders[n]()
            out[n].times.append(time.perf_counter() - t0)
    load1 = load_average()
    for t in out.values():
        t.load_before, t.load_after = load0, load1
    return out


def md_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def md_facts(facts: dict[str, str]) -> str:
    return "\n".join(f"- {k}: {v}" for k, v in facts.items())


def report_header(title: str, command: str, res: dict, extra: dict[str, str]) -> list[str]:
    """The opening lines every benchmark section shares: the title, the command, the note on
    a rebuilt core (if any), and the facts (date, machine, load, versions, then ``extra``)."""
    lines = [title, "", f"Command: `{command}`", ""]
    if res.get("build_note"):
        lines += [str(res["build_note"]), ""]
    facts = {
        "date": str(res["date"]),
        **res["machine"],
        "load average (1/5/15 min) at start -> end": (
            f"{fmt_load(res['load_start'])} -> {fmt_load(res['load_end'])}"
        ),
        "versions": ", ".join(f"{k} {v}" for k, v in res["versions"].items()),
        **extra,
    }
    return [*lines, md_facts(facts), ""]


def write_section(path: Path, name: str, body: str) -> None:
    """Writes ``body`` into ``path`` between ``<!-- name:start -->`` and ``<!-- name:end -->``,
    replacing that section if the file has it, appending it otherwise (other sections stay)."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    block = f"{start}\n{body.rstrip()}\n{end}\n"
    text = path.read_text() if path.exists() else "# Benchmarks\n\n"
    pat = re.compile(re.escape(start) + r".*?" + re.escape(end) + r"\n?", re.DOTALL)
    if pat.search(text):
        text = pat.sub(lambda _m: block, text)
    else:
        text = text.rstrip() + "\n\n" + block
    atomic_write(path, text)


def memory_bandwidth(threads: int = 2, mib: int = 256, repeats: int = 5) -> dict[str, float]:
    """The machine's measured copy bandwidth: ``threads`` threads each copying its share of
    a ``mib`` MiB float32 buffer into another (numpy's copy releases the GIL), best of
    ``repeats``; bytes counted read + written (a write-allocate cache reads the destination
    too, so this is a lower bound on what the memory moved). The physical bound of a kernel
    printed beside its time is its bytes at this rate."""
    import threading

    import numpy as np

    n = mib * (1 << 20) // 4
    src = np.ones(n, dtype=np.float32)
    dst = np.zeros(n, dtype=np.float32)
    parts = np.array_split(np.arange(n), threads)
    bounds = [(int(p[0]), int(p[-1]) + 1) for p in parts]

    def copy(lo: int, hi: int) -> None:
        np.copyto(dst[lo:hi], src[lo:hi])

    best = float("inf")
    for _ in range(repeats):
        ts = [threading.Thread(target=copy, args=b) for b in bounds]
        t0 = time.perf_counter()
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        best = min(best, time.perf_counter() - t0)
    return {
        "threads": threads,
        "bytes": 2.0 * n * 4,
        "seconds": best,
        "gb_s": 2.0 * n * 4 / best / 1e9,
    }


def bound_s(nbytes: float, bandwidth: dict[str, float]) -> float:
    """The time ``nbytes`` of memory traffic take at the measured ``bandwidth``."""
    return nbytes / (bandwidth["gb_s"] * 1e9)
