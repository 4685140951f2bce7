"""The one provenance collector: what produced a result (versions, machine, threads, the build
of the core, the source revision) so that every table, report and benchmark section carries
the same facts, gathered the same way.

Nothing here starts the core's worker pool or imports Mitsuba: Mitsuba's own facts (variant,
libLLVM) come from :func:`spheremap.mitsuba.mitsuba_info` and are added by the callers that
rendered with it.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import importlib.metadata as md
import os
import platform
import re
import subprocess
from pathlib import Path
from typing import Any

__all__ = [
    "core_build",
    "cpu_model",
    "git_revision",
    "load_average",
    "machine",
    "now",
    "provenance",
    "versions",
]

#: Distributions whose versions a result may depend on (absent ones are reported as None).
DISTRIBUTIONS = (
    "spheremap",
    "numpy",
    "mitsuba",
    "drjit",
    "matplotlib",
    "openimageio",
    "flip-evaluator",
    "moderngl",
)


def now() -> str:
    """The local time, to the second, with its UTC offset (ISO 8601)."""
    return dt.datetime.now(dt.UTC).astimezone().isoformat(timespec="seconds")


def _dist(name: str) -> str | None:
    try:
        return md.version(name)
    except md.PackageNotFoundError:
        return None


def versions(extra: tuple[str, ...] = ()) -> dict[str, str | None]:
    """Python's version and each of :data:`DISTRIBUTIONS` (and ``extra``) installed, or
    None."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in (*DISTRIBUTIONS, *extra):
        out[name] = _dist(name)
    return out


def cpu_model() -> str:
    """The CPU model name (Linux: /proc/cpuinfo; elsewhere ``platform.processor()``)."""
    try:
        text = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
        m = re.search(r"^model name\s*:\s*(.+)$", text, re.MULTILINE)
        if m:
            return m.group(1).strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def load_average() -> tuple[float, float, float] | None:
    """The 1/5/15-minute load averages, or None where the platform has none."""
    try:
        return os.getloadavg()
    except (OSError, AttributeError):
        return None


def machine() -> dict[str, Any]:
    """Platform, CPU model, logical CPUs and the CPUs this process may use, and the core's
    worker threads (without starting its pool)."""
    from spheremap import _core

    allowed = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "affinity_cpus": allowed,
    }
    pool = getattr(_core, "thread_pool_info", None)
    if pool is not None:
        p = pool()
        info["core_threads"] = p["threads"]
        info["core_pinned_cpus"] = list(p["pinned_cpus"])
    return info


def core_build() -> str:
    """Which compiled core is loaded: its file name, the first 12 hex digits of its sha256 and
    its modification time (a figure belongs to a build)."""
    from spheremap import _core

    p = Path(str(_core.__file__))
    digest = hashlib.sha256(p.read_bytes()).hexdigest()[:12]
    mtime = dt.datetime.fromtimestamp(p.stat().st_mtime).astimezone()
    return f"{p.name} sha256 {digest}, built {mtime.strftime('%Y-%m-%d %H:%M:%S %Z')}"


def git_revision(folder: Path | None = None) -> str | None:
    """The short commit of the checkout the package runs from (``+dirty`` with uncommitted
    changes), or None outside a git checkout (an installed wheel)."""
    root = folder or Path(__file__).resolve().parents[3]
    if not (root / ".git").exists():
        return None
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=root, capture_output=True, text=True, check=True, timeout=10,
        ).stdout.strip()  # fmt: skip
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root, capture_output=True, text=True, check=False, timeout=10,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return rev + ("+dirty" if dirty else "")


def provenance(extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Everything above in one dict: ``date``, ``versions``, ``machine``, ``core_build``,
    ``git``, ``load_average``, then ``extra``."""
    out: dict[str, Any] = {
        "date": now(),
        "versions": versions(),
        "machine": machine(),
        "core_build": core_build(),
        "git": git_revision(),
        "load_average": load_average(),
    }
    out.update(extra or {})
    return out
