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
import platform
import re
import shlex
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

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
    """The CPU model name from /proc/cpuinfo (``platform.processor()`` elsewhere)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:  # pragma: no cover - not on Linux
        return platform.processor() or "unknown"
    m = re.search(r"^model name\s*:\s*(.+)$", text, re.MULTILINE)
    return m.group(1).strip() if m else (platform.processor() or "unknown")


def git_revision() -> str:
    """``<short commit>`` plus ``+dirty`` when the working tree has changes."""
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def core_build() -> str:
    """Which compiled core is loaded: the first 12 hex digits of the extension's sha256 and
    its modification time (the core is rebuilt in place by ``make``; a figure belongs to a
    build)."""
    import hashlib

    from spheremap import _core

    p = Path(_core.__file__)
    digest = hashlib.sha256(p.read_bytes()).hexdigest()[:12]
    mtime = _dt.datetime.fromtimestamp(p.stat().st_mtime).astimezone()
    return f"{p.name} sha256 {digest}, built {mtime.strftime('%Y-%m-%d %H:%M:%S %Z')}"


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
    """Versions of Python, numpy, spheremap (with the git revision) and ``extra`` modules."""
    import importlib
    import importlib.metadata as md

    import numpy as np

    out = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "spheremap": f"{md.version('spheremap')} (git {git_revision()})",
        "core build": core_build(),
    }
    for name in extra:
        try:
            mod = importlib.import_module(name)
            out[name] = str(getattr(mod, "__version__", None) or md.version(name))
        except ImportError:
            out[name] = "not installed"
    return out


def pin_workers() -> list[int]:
    """A benchmark owns the machine, so it pins the core's workers one per CPU
    (``src/util/threads.rs``: opt-in for a library, which cannot know it owns the machine);
    ``SPHEREMAP_PIN_WORKERS=0`` leaves them unpinned. Returns the CPUs used."""
    from spheremap import _core

    return _core.pin_workers(os.environ.get("SPHEREMAP_PIN_WORKERS", "1") == "1")


def machine() -> dict[str, str]:
    cores = os.cpu_count() or 0
    rayon = os.environ.get("RAYON_NUM_THREADS")
    from spheremap import _core

    # Read after the timings: the pool the timed calls ran on.
    pinned = bool(_core.thread_pool_info()["pinned_cpus"])
    threads = rayon if rayon else f"{cores} (all cores; RAYON_NUM_THREADS unset)"
    return {
        "platform": platform.platform(),
        "cpu": cpu_model(),
        "logical cores": str(cores),
        "core threads (rayon)": threads
        + (", each pinned to a CPU (src/util/threads.rs)" if pinned else ", not pinned"),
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
    contenders: dict[str, Callable[[], object]], repeats: int, warmup: int = 1
) -> dict[str, Timing]:
    """Times each callable ``repeats`` times after ``warmup`` untimed calls, interleaved:
    round r runs every contender once (in a rotated order, so none is always first)."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    names = list(contenders)
    out = {n: Timing(n) for n in names}
    load0 = load_average()
    for _ in range(warmup):
        for n in names:
            contenders[n]()
    for r in range(repeats):
        order = names[r % len(names) :] + names[: r % len(names)]
        for n in order:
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
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)
