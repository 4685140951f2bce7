"""How the round-trip error of each parametrization falls with its texel budget.

    .venv/bin/python benchmarks/convergence.py [--quick] [--out BENCHMARKS.md]

For each embedded HDRI (lat-long, Mitsuba convention, 1024x512), each parametrization X of
``spheremap.kinds()`` and each total texel budget T in {2^14, 2^16, 2^18, 2^20}: X's nominal
size n is the one whose total texel count (faces x width x height) is closest to T; the
panorama is converted lat-long -> X (n) -> lat-long at the panorama's own size, 4x4 box
samples per texel each way, and compared with the original panorama. The baseline is the
direct lat-long -> lat-long (same size) resampling: the error of the final step alone, a
floor no round trip can go below.

Errors are **solid-angle weighted**: lat-long rows are not equal areas. Row j of an H-row Mitsuba
panorama sits at v_j = j/(H-1) (align-corners: rows 0 and H-1 lie on the poles, see
``src/envmap/param/latlong_mitsuba.rs``); it stands for the v-interval [v_j - ½/(H-1), v_j +
½/(H-1)] clipped to [0, 1], whose solid angle is 2π (cos θ_a - cos θ_b), θ = πv, shared by the W
texels of the row. Weighted RMSE = sqrt(Σ w (x-y)² / Σ w) and weighted relMSE = Σ w (x-y)²/(y² +
0.01) / Σ w (the relMSE of ``spheremap.metrics``, y the original), over texels and channels.

``--quick``: one HDRI (courtyard), T up to 2^16.
"""

from __future__ import annotations

import argparse
import itertools
import math
import statistics
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from _common import (
    build_note,
    command_line,
    fmt_load,
    load_average,
    machine,
    md_table,
    now,
    report_header,
    versions,
    write_section,
)

import spheremap
from spheremap import metrics, panoramas

#: Texels of a kind at nominal size n, as a multiple of n² (faces x width/n x height/n).
TEXELS_PER_N2 = {
    "sphere_gl": 1,
    "latlong_mitsuba": 2,
    "cube_gl": 6,
    "octahedral": 1,
    "octahedral_equal_area": 1,
    "dual_paraboloid": 2,
}
LATLONG = "latlong_mitsuba"


@dataclass
class Config:
    hdris: tuple[str, ...] = panoramas.EMBEDDED
    budgets: tuple[int, ...] = (1 << 14, 1 << 16, 1 << 18, 1 << 20)
    kinds: tuple[str, ...] = field(default_factory=lambda: tuple(spheremap.kinds()))
    samples: int = 4
    recon: str = "box"
    repeats: int = 1
    quick: bool = False


FULL = Config()
QUICK = Config(hdris=("courtyard",), budgets=(1 << 14, 1 << 16), quick=True)


def texels(kind: str, n: int) -> int:
    return TEXELS_PER_N2[kind] * n * n


def nominal_size(kind: str, budget: int) -> int:
    """The n >= 1 whose texel count is closest to ``budget`` (the smaller n on a tie)."""
    c = TEXELS_PER_N2[kind]
    n0 = max(1, math.isqrt(budget // c))
    return min(
        (n for n in (n0 - 1, n0, n0 + 1, n0 + 2) if n >= 1),
        key=lambda n: (abs(texels(kind, n) - budget), n),
    )


def row_weights(h: int) -> np.ndarray:
    """Solid angle of each texel of row j of an H-row Mitsuba lat-long panorama, per unit
    width (multiply by 2π/W for steradians): cos θ_a - cos θ_b over the row's v-interval
    [j - ½, j + ½]/(H-1), clipped at the poles. They sum to 2 (the sphere's 4π / 2π)."""
    j = np.arange(h, dtype=np.float64)
    va = np.clip((j - 0.5) / (h - 1), 0.0, 1.0)
    vb = np.clip((j + 0.5) / (h - 1), 0.0, 1.0)
    return np.cos(np.pi * va) - np.cos(np.pi * vb)


def weighted_errors(test: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    """Solid-angle weighted RMSE and relMSE of lat-long ``test`` against ``ref`` (H, W, C);
    NaN/Inf in either is refused (:func:`spheremap.metrics.check_finite`)."""
    metrics.check_finite(test, "test")
    metrics.check_finite(ref, "reference")
    if test.shape != ref.shape:
        raise ValueError(f"shapes differ: {test.shape} vs {ref.shape}")
    x = test.astype(np.float64)
    y = ref.astype(np.float64)
    w = row_weights(x.shape[0])
    se = ((x - y) ** 2).mean(axis=(1, 2))  # per row: mean over columns and channels
    rel = ((x - y) ** 2 / (y * y + metrics.RELMSE_EPS)).mean(axis=(1, 2))
    return {
        "rmse": float(math.sqrt((w * se).sum() / w.sum())),
        "relmse": float((w * rel).sum() / w.sum()),
    }


def _timed(fn, repeats: int):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, statistics.median(times)


def round_trip(
    src: spheremap.EnvMap, kind: str, n: int, cfg: Config
) -> tuple[np.ndarray, float, float, int]:
    """lat-long -> ``kind`` (n) -> lat-long at the source's size: the image, the median
    times of the two conversions, and the texel count of the intermediate map."""
    h = src.face_dims[1]
    mid, t_fwd = _timed(
        lambda: src.resample(kind, n, samples=cfg.samples, recon=cfg.recon), cfg.repeats
    )
    back, t_back = _timed(
        lambda: mid.resample(LATLONG, h, samples=cfg.samples, recon=cfg.recon), cfg.repeats
    )
    f = mid.faces
    count = f.shape[0] * f.shape[1] * f.shape[2]
    if count != texels(kind, n):
        raise AssertionError(f"{kind} at n={n}: {count} texels, expected {texels(kind, n)}")
    return back.image, t_fwd, t_back, count


def run_one(name: str, img: np.ndarray, cfg: Config) -> dict[str, object]:
    """The grid for one panorama ``img`` (float32 (H, 2H, 3), Mitsuba lat-long)."""
    src = spheremap.EnvMap(LATLONG, img)
    h = img.shape[0]
    load0 = load_average()
    base, t_base = _timed(
        lambda: src.resample(LATLONG, h, samples=cfg.samples, recon=cfg.recon), cfg.repeats
    )
    res: dict[str, object] = {
        "name": name,
        "shape": list(img.shape),
        "baseline": {**weighted_errors(base.image, img), "time_s": t_base},
        "cells": {},
    }
    for kind in cfg.kinds:
        row = {}
        for budget in cfg.budgets:
            n = nominal_size(kind, budget)
            back, t_fwd, t_back, count = round_trip(src, kind, n, cfg)
            row[budget] = {
                "n": n,
                "texels": count,
                **weighted_errors(back, img),
                "time_forward_s": t_fwd,
                "time_back_s": t_back,
            }
        res["cells"][kind] = row  # type: ignore[index]
    res["load"] = (load0, load_average())
    return res


def run(cfg: Config, images: dict[str, np.ndarray] | None = None) -> dict[str, object]:
    """The whole grid; ``images`` (name -> panorama) replaces the embedded HDRIs if given."""
    if images is None:
        images = {n: panoramas.embedded(n).image for n in cfg.hdris}
    t0 = time.perf_counter()
    out = {
        "config": asdict(cfg),
        "date": now(),
        "machine": machine(),
        "versions": versions(),
        "load_start": load_average(),
        "hdris": [run_one(n, img, cfg) for n, img in images.items()],
    }
    out["load_end"] = load_average()
    out["build_note"] = build_note(out["versions"]["core build"])  # type: ignore[index]
    out["wall_s"] = time.perf_counter() - t0
    return out


def decreasing(values: list[float]) -> bool:
    return all(b < a for a, b in itertools.pairwise(values))


def _log2(t: int) -> str:
    k = round(math.log2(t))
    return f"2^{k}" if 1 << k == t else str(t)


def render_markdown(res: dict[str, object], command: str) -> str:
    cfg = res["config"]
    budgets = cfg["budgets"]  # type: ignore[index]
    kinds = cfg["kinds"]  # type: ignore[index]
    title = "## Convergence" + (" (quick mode)" if cfg["quick"] else "")  # type: ignore[index]
    L: list[str] = report_header(
        title,
        command,
        res,
        {
            "round trip": (
                f"lat-long -> X (nominal n) -> lat-long at the panorama's size, "
                f"{cfg['samples']}x{cfg['samples']} {cfg['recon']} samples per texel each way, "  # type: ignore[index]
                "bilinear lookups"
            ),
            "error": (
                "solid-angle weighted over the panorama's texels (rows weighted by the solid "
                "angle of their align-corners v-interval, clipped at the poles) and channels; "
                "relMSE = (x-y)²/(y²+0.01), y the original"
            ),
            "times": (
                f"median of {cfg['repeats']} run(s) per conversion"  # type: ignore[index]
                + (" (single runs: indicative only)" if cfg["repeats"] == 1 else "")  # type: ignore[index]
            ),
            "total wall time": f"{res['wall_s']:.0f} s",
        },
    )
    # Sizes: the same for every HDRI.
    first = res["hdris"][0]  # type: ignore[index]
    rows = []
    for kind in kinds:
        cells = first["cells"][kind]
        rows.append(
            [f"`{kind}`"] + [f"n={cells[b]['n']} ({cells[b]['texels']:,})" for b in budgets]
        )
    L.append("Nominal size n (total texels) chosen for each budget T:")
    L.append("")
    L.append(md_table(["X"] + [f"T={_log2(b)}" for b in budgets], rows))
    L.append("")
    for h in res["hdris"]:  # type: ignore[union-attr]
        shp = h["shape"]
        b0 = h["baseline"]
        L.append(f"### {h['name']} ({shp[1]}x{shp[0]})")
        L.append("")
        L.append(
            f"Baseline, lat-long -> lat-long {shp[1]}x{shp[0]} (the final resampling alone): "
            f"weighted RMSE {b0['rmse']:.4g}, weighted relMSE {b0['relmse']:.4g} "
            f"({b0['time_s'] * 1e3:.0f} ms). Load average at start -> end of this HDRI: "
            f"{fmt_load(h['load'][0])} -> {fmt_load(h['load'][1])}."
        )
        L.append("")
        for metric, label in (("rmse", "weighted RMSE"), ("relmse", "weighted relMSE")):
            rows = []
            for kind in kinds:
                vals = [h["cells"][kind][b][metric] for b in budgets]
                rows.append(
                    [f"`{kind}`"]
                    + [f"{v:.4g}" for v in vals]
                    + ["yes" if decreasing(vals) else "**no**"]
                )
            rows.append(
                ["baseline (no intermediate map)"] + [f"{b0[metric]:.4g}"] * len(budgets) + ["-"]
            )
            L.append(f"{label[0].upper()}{label[1:]}:")
            L.append("")
            L.append(md_table(["X"] + [f"T={_log2(b)}" for b in budgets] + ["decreasing"], rows))
            L.append("")
        rows = []
        for kind in kinds:
            rows.append(
                [f"`{kind}`"]
                + [
                    f"{h['cells'][kind][b]['time_forward_s'] * 1e3:.0f} + "
                    f"{h['cells'][kind][b]['time_back_s'] * 1e3:.0f}"
                    for b in budgets
                ]
            )
        L.append("Conversion times, ms (lat-long -> X + X -> lat-long):")
        L.append("")
        L.append(md_table(["X"] + [f"T={_log2(b)}" for b in budgets], rows))
        L.append("")
    return "\n".join(L)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="one HDRI, T up to 2^16")
    ap.add_argument("--out", type=Path, help="write the section into this markdown file")
    ap.add_argument("--repeats", type=int, default=None, help="timed runs per conversion")
    a = ap.parse_args(argv)
    cfg = QUICK if a.quick else FULL
    if a.repeats is not None:
        if a.repeats < 1:
            ap.error("--repeats must be >= 1")
        cfg.repeats = a.repeats
    res = run(cfg)
    md = render_markdown(res, command_line())
    print(md)
    if a.out:
        out = a.out if a.out.is_absolute() else Path.cwd() / a.out
        write_section(out, "convergence", md)
        print(f"\nwrote the convergence section of {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
