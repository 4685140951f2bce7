"""Parametrization diagnostics as images: per-texel solid angle, anisotropy and round-trip
error of each face, from :func:`spheremap.diagnostics` (the numbers come from the core)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from spheremap import _core
from spheremap._util.files import atomic_write, write_json
from spheremap.report.style import cmap, figure, figure_png


def summary(kind: str, size: int) -> dict[str, float | int | str]:
    """The scalar figures of :func:`spheremap.diagnostics` (no arrays)."""
    d = _core.diagnostics(kind, size)
    return {k: v for k, v in d.items() if not isinstance(v, np.ndarray)}


def plot(kind: str, size: int, path: str | Path) -> Path:
    """Writes a PNG with one row per face: solid angle relative to the mean (log), anisotropy
    (log) and round-trip angular error (rad); texels that show no direction are grey."""
    from matplotlib.colors import LogNorm

    d = _core.diagnostics(kind, size)
    shows = d["shows"]
    mean_sa = 4 * np.pi / max(int(d["showing_texels"]), 1)
    panels = [
        ("solid angle / mean", d["solid_angle"] / mean_sa, LogNorm(0.2, 5.0), "coolwarm"),
        ("anisotropy", np.maximum(d["anisotropy"], 1.0), LogNorm(1.0, 100.0), "magma"),
        (
            "round-trip error (rad)",
            np.maximum(d["round_trip"], 1e-17),
            LogNorm(1e-17, 1e-9),
            "viridis",
        ),
    ]
    faces = shows.shape[0]
    fig = figure(figsize=(10, 3.2 * faces))
    axes = fig.subplots(faces, 3, squeeze=False)
    for f in range(faces):
        for c, (title, data, norm, name) in enumerate(panels):
            ax = axes[f][c]
            img = np.ma.masked_where(~shows[f], data[f])
            cm = cmap(name, bad="0.6")
            im = ax.imshow(img, norm=norm, cmap=cm, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{title}" + (f", face {f}" if faces > 1 else ""), fontsize=9)
            fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    fig.suptitle(
        f"{kind} at n={size}: solid-angle ratio {d['solid_angle_ratio']:.3f}, "
        f"max anisotropy {d['max_anisotropy']:.3g}, max round trip {d['max_round_trip']:.2g} rad",
        fontsize=10,
    )
    fig.tight_layout()
    return atomic_write(Path(path), figure_png(fig, dpi=90))


def write_all(out: str | Path, size: int, kinds: list[str] | None = None) -> Path:
    """A PNG per kind and ``summary.json`` with every kind's figures, under ``out``."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    table = {}
    for kind in kinds or _core.kinds():
        plot(kind, size, folder / f"{kind}.png")
        table[kind] = summary(kind, size)
    write_json(folder / "summary.json", table, indent=2)
    return folder
