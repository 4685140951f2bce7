"""Scene errors that name the file, line and key, and the key locator behind them (``tomllib``
keeps no positions)."""

from __future__ import annotations

import re

__all__ = ["SceneError", "dotted", "locate"]


class SceneError(ValueError):
    """A scene file is malformed, names an unknown key, a wrong type, a bad value or a missing
    file. ``str(e)`` is ``FILE:LINE: KEY: what is wrong``; the parts are attributes too."""

    def __init__(self, file: str, line: int | None, key: str, message: str) -> None:
        self.file, self.line, self.key, self.message = file, line, key, message
        where = f"{file}:{line}" if line is not None else file
        super().__init__(f"{where}: {key}: {message}" if key else f"{where}: {message}")


_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]=]+?)\s*\]\]?\s*$")


def _code(line: str) -> str:
    return line.split("#", 1)[0]


def locate(text: str, path: tuple[str | int, ...]) -> int | None:
    """The 1-based line of ``path`` (e.g. ``("objects", 1, "material", "color")``) in TOML
    ``text``: the line where its first key below the innermost table is set, else that table's
    header line, else None. Handles ``[table]``, ``[[array]]`` (an index counts the headers),
    ``[array.sub]`` (belongs to the array's last element), dotted keys and inline tables: a
    good guess for error messages, not a TOML parser."""
    lines = text.splitlines()
    sections: list[tuple[tuple[str | int, ...], int]] = [((), -1)]
    counts: dict[tuple[str | int, ...], int] = {}
    for i, line in enumerate(lines):
        m = _HEADER.match(_code(line))
        if not m:
            continue
        head: tuple[str | int, ...] = ()
        names = [n.strip().strip("\"'") for n in m.group(2).split(".")]
        for k, n in enumerate(names):
            head = (*head, n)
            last = k == len(names) - 1
            if last and m.group(1) == "[[":
                counts[head] = counts.get(head, -1) + 1
            if head in counts:
                head = (*head, counts[head])
        sections.append((head, i))
    starts = [s for _, s in sections[1:]] + [len(lines)]
    best = max(
        (k for k, (h, _) in enumerate(sections) if tuple(path[: len(h)]) == h),
        key=lambda k: len(sections[k][0]),
    )
    head, start = sections[best]
    end = next(s for s in starts if s > start)
    rest = [p for p in path[len(head) :] if isinstance(p, str)]
    if rest:
        key = re.escape(rest[0])
        pattern = re.compile(rf"^\s*(?:{key}|\"{key}\"|'{key}')\s*[=.]")
        for j in range(start + 1, end):
            if pattern.search(_code(lines[j])):
                return j + 1
    return start + 1 if start >= 0 else None


def dotted(path: tuple[str | int, ...]) -> str:
    """``("objects", 1, "material")`` -> ``objects[1].material``."""
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out
