"""Did a change alter the results? Compares the deterministic numbers of two report folders
(``spheremap report --out A``, then again with the change, ``--out B``): every error column of
``results.json``'s rows and of the exact-vs-Mitsuba check, every non-timing column of
``sweep.json`` (image hashes included) and of ``decomposition.csv``. Timings are left out (they
differ from run to run). Exit status 0 when everything is equal, 1 otherwise.

    .venv/bin/python benchmarks/compare_reports.py /tmp/report-before /tmp/report-after
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

#: Substrings of the columns that hold times (or ratios of times): not compared.
TIME = ("_s", "time_spread", "times_s", "speedup", "repeats")
#: Columns that name where a run happened: not compared.
PLACE = ("path",)
KEY = ("scene", "method", "parametrization", "size", "filter", "samples", "spp")


def deterministic(row: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in row.items() if not any(t in k for t in TIME + PLACE)}


def _differences(a: dict[str, Any], b: dict[str, Any]) -> dict[str, tuple[Any, Any]]:
    da, db = deterministic(a), deterministic(b)
    return {k: (da.get(k), db.get(k)) for k in sorted(set(da) | set(db)) if da.get(k) != db.get(k)}


def _locate(folder: Path, name: str) -> Path:
    """``folder/name``, or ``folder/sweep/name`` where the report keeps its sweep now."""
    nested = folder / "sweep" / name
    return nested if nested.exists() else folder / name


def compare(a: Path, b: Path, out: Any = print) -> int:
    bad = 0
    ra = json.loads((a / "results.json").read_text(encoding="utf-8"))
    rb = json.loads((b / "results.json").read_text(encoding="utf-8"))
    rows = list(zip(ra["rows"], rb["rows"], strict=False))
    diff = [(x["size"], _differences(x, y)) for x, y in rows if _differences(x, y)]
    bad += len(diff) + abs(len(ra["rows"]) - len(rb["rows"]))
    out(f"results.json: {len(ra['rows'])} and {len(rb['rows'])} rows, {len(diff)} differ")
    for size, d in diff[:5]:
        out(f"  size {size}: {d}")
    ca, cb = ra["exact"].get("check", {}), rb["exact"].get("check", {})
    check = _differences(ca, cb)
    bad += bool(check)
    out(f"exact vs Mitsuba check: {'equal' if not check else check}")
    for name, reader in (("sweep.json", _sweep), ("decomposition.csv", _decomposition)):
        # The sweep's table is in sweep/ since the report writes it as `spheremap sweep` does.
        pa, pb = _locate(a, name), _locate(b, name)
        if not pa.exists() and not pb.exists():
            continue
        xa, xb = reader(pa), reader(pb)
        keys = sorted(set(xa) | set(xb))
        diff2 = [(k, _differences(xa.get(k, {}), xb.get(k, {}))) for k in keys]
        diff2 = [(k, d) for k, d in diff2 if d]
        bad += len(diff2)
        out(f"{name}: {len(xa)} and {len(xb)} rows, {len(diff2)} differ")
        for k, d in diff2[:5]:
            out(f"  {k}: {d}")
    out("EQUAL" if not bad else "DIFFERENT")
    return 0 if not bad else 1


def _sweep(path: Path) -> dict[tuple[str, ...], dict[str, Any]]:
    rows = json.loads(path.read_text(encoding="utf-8"))["rows"]
    return {tuple(str(r.get(k)) for k in KEY): r for r in rows}


def _decomposition(path: Path) -> dict[tuple[str, ...], dict[str, Any]]:
    with path.open(newline="", encoding="utf-8") as f:
        return {(r["scene"], r["step"]): r for r in csv.DictReader(f)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("a", type=Path, help="a report folder")
    p.add_argument("b", type=Path, help="another report folder")
    args = p.parse_args(argv)
    return compare(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
