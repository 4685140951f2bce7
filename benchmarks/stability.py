"""Numerical stability of the GL sphere-map formula near its singular back direction.

For directions at 1e-1 ... 1e-7 rad from -Z (random azimuths), the worst angular error of
``spheremap.sphere_uv`` in float32 against the exact answer, beside the error of merely
rounding the exact (float64) answer to float32, and beside the common shortcut
``m = 2*sqrt(2)*sqrt(Rz + 1)`` computed in float32. Every error is the angle between the input
direction and the direction its uv shows (``sphere_dir`` in float64), measured with atan2.

    .venv/bin/python benchmarks/stability.py [--out BENCHMARKS.md]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import command_line, md_facts, md_table, now, versions, write_section

import spheremap as sm

BANDS = (1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7)


def angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between unit vectors by atan2(|a x b|, a.b): precise near 0 (acos is not)."""
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), (a * b).sum(-1))


def shortcut_uv(d32: np.ndarray) -> np.ndarray:
    """The shortcut m = 2 sqrt(2) sqrt(Rz + 1) (many matcap shaders), in float32."""
    x, y, z = d32[:, 0], d32[:, 1], d32[:, 2]
    with np.errstate(all="ignore"):
        m = np.float32(2 * np.sqrt(2)) * np.sqrt(z + np.float32(1))
        return np.stack([x / m + np.float32(0.5), y / m + np.float32(0.5)], -1)


def band(eps: float, n: int = 20_000, seed: int = 0) -> dict[str, float]:
    """Worst errors (rad) for ``n`` directions at angle ``eps`` from -Z."""
    phi = np.random.default_rng(seed).uniform(0, 2 * np.pi, n)
    d = np.stack([np.sin(eps) * np.cos(phi), np.sin(eps) * np.sin(phi), -np.cos(eps) + 0 * phi], -1)
    d32 = d.astype(np.float32)
    d64 = d32.astype(np.float64)  # the exact answer is for the float32 input itself
    d64 /= np.linalg.norm(d64, axis=1, keepdims=True)
    uv64 = sm.sphere_uv(d64)
    uv32 = sm.sphere_uv(d32).astype(np.float64)
    rounded = uv64.astype(np.float32).astype(np.float64)
    short = shortcut_uv(d32).astype(np.float64)
    finite = np.isfinite(short).all(axis=1)
    s, t = 2 * short[:, 0] - 1, 2 * short[:, 1] - 1
    outside = finite & (s * s + t * t > 1 + 1e-6)
    err_short = angle(sm.sphere_dir(np.where(finite[:, None], short, 0.5)), d64)
    return {
        "eps": eps,
        "f32": float(angle(sm.sphere_dir(uv32), d64).max()),
        "rounding": float(angle(sm.sphere_dir(rounded), d64).max()),
        "f64": float(angle(sm.sphere_dir(uv64), d64).max()),
        "f32_finite": bool(np.isfinite(uv32).all()),
        "shortcut": float(err_short[finite].max()) if finite.any() else float("nan"),
        "shortcut_nonfinite": int((~finite).sum()),
        "shortcut_outside": int(outside.sum()),
    }


def _literal(d32: np.ndarray) -> np.ndarray:
    """The three-term GL formula exactly as written, in float32 (no scaling, no guard)."""
    x, y, z = d32[:, 0], d32[:, 1], d32[:, 2]
    with np.errstate(all="ignore"):
        m = np.float32(2) * np.sqrt(x * x + y * y + (z + np.float32(1)) ** 2)
        return np.stack([x / m + np.float32(0.5), y / m + np.float32(0.5)], -1)


def _mesa(d32: np.ndarray) -> np.ndarray:
    """Mesa's software texgen rule: the literal formula, and the map centre where m = 0."""
    uv = _literal(d32)
    x, y, z = d32[:, 0], d32[:, 1], d32[:, 2]
    m = np.float32(2) * np.sqrt(x * x + y * y + (z + np.float32(1)) ** 2)
    return np.where((m == 0)[:, None], np.float32(0.5), uv)


def _half_vector(d32: np.ndarray) -> np.ndarray:
    """The equivalent form xy of normalize(R + (0,0,1)), in float32."""
    h = d32 + np.array([0, 0, 1], np.float32)
    with np.errstate(all="ignore"):
        h = h / np.linalg.norm(h, axis=1, keepdims=True)
    return h[:, :2] * np.float32(0.5) + np.float32(0.5)


IMPLEMENTATIONS = {
    "spheremap.sphere_uv": lambda d: sm.sphere_uv(d),
    "literal three-term m": _literal,
    "Mesa rule (centre at m = 0)": _mesa,
    "normalize(R + e)": _half_vector,
    "shortcut 2*sqrt(2)*sqrt(Rz+1)": shortcut_uv,
}


def disagreements(n: int = 4000, seed: int = 1) -> list[dict[str, object]]:
    """Each implementation on the exact back direction (both signs of zero) and at 1e-5 and
    1e-8 rad from it: the uv it returns there, and its worst angular error in float32."""
    phi = np.random.default_rng(seed).uniform(0, 2 * np.pi, n)
    rows = []
    for name, f in IMPLEMENTATIONS.items():
        exact = f(np.array([[0, 0, -1], [-0.0, -0.0, -1]], np.float32)).astype(np.float64)
        row: dict[str, object] = {"name": name, "at -Z": exact[0].tolist()}
        for eps in (1e-5, 1e-8):
            d = np.stack(
                [np.sin(eps) * np.cos(phi), np.sin(eps) * np.sin(phi), -np.cos(eps) + 0 * phi], -1
            )
            d32 = d.astype(np.float32)
            d64 = d32.astype(np.float64)
            d64 /= np.linalg.norm(d64, axis=1, keepdims=True)
            uv = f(d32).astype(np.float64)
            ok = np.isfinite(uv).all(axis=1)
            err = angle(sm.sphere_dir(np.where(ok[:, None], uv, 0.5)), d64)
            row[f"{eps:g}"] = float(err[ok].max()) if ok.any() else float("nan")
            row[f"{eps:g} nonfinite"] = int((~ok).sum())
        exact_ok = np.isfinite(exact).all()
        row["error at -Z"] = (
            float(angle(sm.sphere_dir(exact[:1]), np.array([[0.0, 0, -1]]))[0])
            if exact_ok
            else float("nan")
        )
        rows.append(row)
    return rows


def render_disagreements(rows: list[dict[str, object]]) -> str:
    def f(v: object) -> str:
        return "NaN" if isinstance(v, float) and np.isnan(v) else f"{v:.3g}"

    return md_table(
        [
            "implementation",
            "uv at R = -Z",
            "error at -Z (rad)",
            "worst at 1e-5 rad",
            "NaN/Inf at 1e-5",
            "worst at 1e-8 rad",
            "NaN/Inf at 1e-8",
        ],
        [
            [
                str(r["name"]),
                "(" + ", ".join("NaN" if np.isnan(c) else f"{c:g}" for c in r["at -Z"]) + ")",
                f(r["error at -Z"]),
                f(r["1e-05"]),
                str(r["1e-05 nonfinite"]),
                f(r["1e-08"]),
                str(r["1e-08 nonfinite"]),
            ]
            for r in rows
        ],
    )


def render(rows: list[dict[str, float]], command: str) -> str:
    table = md_table(
        [
            "angle from -Z (rad)",
            "f32 worst (rad)",
            "rounding f64 -> f32 (rad)",
            "ratio",
            "f64 worst (rad)",
            "shortcut f32 worst (rad)",
            "shortcut NaN/Inf",
            "shortcut outside disk",
        ],
        [
            [
                f"{r['eps']:g}",
                f"{r['f32']:.3g}",
                f"{r['rounding']:.3g}",
                f"{r['f32'] / r['rounding']:.2f}",
                f"{r['f64']:.2g}",
                "-" if np.isnan(r["shortcut"]) else f"{r['shortcut']:.3g}",
                str(r["shortcut_nonfinite"]),
                str(r["shortcut_outside"]),
            ]
            for r in rows
        ],
    )
    worst = max(r["f32"] / r["rounding"] for r in rows)
    return "\n".join(
        [
            "## Numerical stability of `sphere_uv` near the back direction",
            "",
            f"Command: `{command}`",
            "",
            md_facts(
                {"date": now(), "versions": ", ".join(f"{k} {v}" for k, v in versions().items())}
            ),
            "",
            "20 000 directions per band at random azimuths; errors are angles between the input "
            "direction and the direction its uv shows (float64 `sphere_dir`), by atan2. "
            "'rounding' is the error of the exact float64 answer merely rounded to float32: the "
            "best any float32 result can do. Near -Z it is large because the rim stretches a "
            "float32 step of uv over a wide angle.",
            "",
            table,
            "",
            f"Worst ratio f32 / rounding: {worst:.2f} (the issue's bound: 4). The shortcut's "
            "NaN/Inf count is out of 20 000; its worst error is over its finite results only.",
            "",
            "### Where implementations of the same formula disagree",
            "",
            "All in float32, 4000 azimuths per distance; 'error' is the angle between the "
            "direction and the one the returned uv shows. At exactly -Z every rim point is "
            "right (error 0) and the centre is the opposite direction (error π).",
            "",
            render_disagreements(disagreements()),
        ]
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, help="write the section into this markdown file")
    a = ap.parse_args(argv)
    md = render([band(e) for e in BANDS], command_line())
    print(md)
    if a.out:
        write_section(a.out if a.out.is_absolute() else Path.cwd() / a.out, "stability", md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
