"""Runs the Rust kernel benchmarks (criterion, ``benches/kernels.rs``) and writes their
medians and throughputs to BENCHMARKS.md (section ``kernels``), read from criterion's own
``target/criterion/**/new/estimates.json`` and ``benchmark.json`` files.

    .venv/bin/python benchmarks/criterion_table.py [--out BENCHMARKS.md] [--no-run]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from _common import (
    ROOT,
    build_note,
    core_build,
    load_average,
    machine,
    md_table,
    now,
    report_header,
    versions,
    write_section,
)

CRITERION = ROOT / "target" / "criterion"


def collect() -> list[dict[str, object]]:
    """One row per benchmark criterion measured: id, median and 95% interval (s), elements."""
    rows = []
    for est in sorted(CRITERION.glob("**/new/estimates.json")):
        meta = json.loads((est.parent / "benchmark.json").read_text())
        e = json.loads(est.read_text())["median"]
        thr = meta.get("throughput") or {}
        rows.append(
            {
                "id": meta["full_id"],
                "median_s": e["point_estimate"] * 1e-9,
                "low_s": e["confidence_interval"]["lower_bound"] * 1e-9,
                "high_s": e["confidence_interval"]["upper_bound"] * 1e-9,
                "elements": thr.get("Elements"),
            }
        )
    return rows


def markdown(rows: list[dict[str, object]], res: dict[str, object], command: str) -> str:
    lines = report_header(
        "## Rust kernels (criterion)",
        command,
        res,
        {"method": "criterion's median of its samples, with its 95% confidence interval"},
    )
    table = []
    for r in rows:
        med = float(r["median_s"])  # type: ignore[arg-type]
        n = r["elements"]
        table.append(
            [
                str(r["id"]),
                f"{med * 1e3:.2f}",
                f"{float(r['low_s']) * 1e3:.2f}-{float(r['high_s']) * 1e3:.2f}",  # type: ignore[arg-type]
                f"{int(n) / med / 1e6:.1f}" if n else "",  # type: ignore[call-overload]
            ]
        )
    lines += [md_table(["kernel", "median ms", "95% CI ms", "M elements/s"], table), ""]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="write the section into this markdown file")
    ap.add_argument("--no-run", action="store_true", help="only read criterion's last results")
    args = ap.parse_args()
    start = core_build()
    res: dict[str, object] = {
        "date": now(),
        "machine": machine(),
        "versions": versions(),
        "load_start": load_average(),
    }
    if not args.no_run:
        subprocess.run(["cargo", "bench", "--bench", "kernels"], cwd=ROOT, check=True)
    res["load_end"] = load_average()
    res["build_note"] = build_note(start)
    rows = collect()
    if not rows:
        print(f"no criterion results under {CRITERION}", file=sys.stderr)
        return 1
    md = markdown(rows, res, "make bench")
    print(md)
    if args.out:
        write_section(args.out, "kernels", md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
