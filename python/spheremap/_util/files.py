"""Writing files: one atomic writer for the whole package, and output names derived safely.

:func:`atomic_write` is the only way the Python side writes a file (the Rust core has its own
twin for the formats it writes, ``src/util/atomic.rs``): the bytes go to a temporary file in
the target's folder whose name no other writer can share (``tempfile.mkstemp``: ``O_EXCL``
with a random suffix, so threads and processes writing one path at once never collide), are
flushed and ``fsync``ed, the file gets the permissions a plain ``open()`` would give it under
the current umask (``mkstemp`` makes it 0600), and ``os.replace`` puts it in place: a reader
sees the old file or the complete new one, never a part. The folder is ``fsync``ed after the
rename where the platform allows, so the new name survives a crash. On any error the
temporary file is removed.

:func:`slug` turns user input (a scene or environment name, a path) into one safe file-name
component, so that nothing the project writes lands outside the folder the user named.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import re
import tempfile
import unicodedata
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["atomic_write", "slug", "umask", "write_csv", "write_json"]


def umask() -> int:
    """The process's current umask (read without changing it for longer than a call)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fsync_dir(folder: Path) -> None:
    if os.name != "posix":  # Windows cannot open a folder for fsync
        return
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_write(path: str | Path, data: bytes | str, *, mkdir: bool = True) -> Path:
    """Writes ``data`` (``str`` is encoded as UTF-8) to ``path`` atomically (see the module
    docs); creates the parent folder if ``mkdir``. Returns the path."""
    p = Path(path)
    if mkdir:
        p.parent.mkdir(parents=True, exist_ok=True)
    payload = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(payload)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~umask())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(p.parent)
    return p


def write_json(path: str | Path, data: Any, *, indent: int | None = 1) -> Path:
    """``data`` as strict JSON (NaN/Inf are an error, not ``NaN`` tokens), atomically."""
    text = json.dumps(data, indent=indent, allow_nan=False, sort_keys=False) + "\n"
    return atomic_write(path, text)


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)  # round-trips exactly
    return v


def write_csv(path: str | Path, rows: Iterable[Mapping[str, Any]], columns: Sequence[str]) -> Path:
    """Tidy ``rows`` as CSV with ``columns`` in that order (a key a row lacks: empty; a key
    not in ``columns``: an error), atomically. Floats are written with ``repr`` (exact)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n", extrasaction="raise")
    w.writeheader()
    for r in rows:
        w.writerow({k: _cell(v) for k, v in r.items()})
    return atomic_write(path, buf.getvalue())


_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def slug(text: str, *, default: str = "unnamed", max_len: int = 80) -> str:
    """One safe file-name component from user input: the last path component's stem when
    ``text`` looks like a path (``/some/dir/night.exr`` -> ``night``), accents folded to
    ASCII, every run of other characters (spaces, slashes, ``..``) -> ``-``, no leading dot
    or dash, at most ``max_len`` characters. Never empty, never ``.`` or ``..``."""
    t = str(text)
    if "/" in t or "\\" in t:
        t = re.split(r"[\\/]+", t.rstrip("/\\"))[-1] or t
    if re.search(r"\.[A-Za-z0-9]{1,5}$", t) and not t.startswith("."):
        t = t.rsplit(".", 1)[0]
    t = unicodedata.normalize("NFKD", t).encode("ascii", "ignore").decode("ascii")
    t = _UNSAFE.sub("-", t)
    t = re.sub(r"\.{2,}", "-", t).strip(".-")[:max_len].strip(".-")
    return t or default
