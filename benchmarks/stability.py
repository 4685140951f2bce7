"""Numerical stability of GL sphere-map texgen near its singular back direction, measured on
real implementations against an exact answer.

Inputs are what GL is given: float32 eye-space vertex positions ``p`` (in a 60° frustum, 1 to
10 units deep) and normals ``n`` (random lengths: GL normalises both), the normal chosen so
that the reflection of the view ray lies at an angle δ from -Z at a random azimuth. δ is then
measured again on the float32 inputs themselves, and only that value counts.

The truth is the texgen of those float32 inputs in 50-digit decimal arithmetic (Python's
:mod:`decimal`, each float converted exactly): ``R = p - 2 (p·n)/(n·n) n``, ``R̂ = R/|R|``,
``m = 2 sqrt(R̂x² + R̂y² + (R̂z + 1)²)``, ``(s, t) = R̂_xy/m + ½`` — the literal formula, whose
cancellation costs at most ~12 of the 50 digits at δ = 1e-6. :func:`fraction_check` confirms
those digits with exact rational arithmetic (:mod:`fractions`). Nothing of the project's own
float64 path enters the truth.

The implementations, each in float32:

- ``spheremap.texgen``: the core's stable formulation (``src/envmap/param/sphere_texgen.rs``);
- ``spheremap.texgen(gl=True)``: the core's emulation of GL's fixed-function arithmetic;
- Mesa's fixed-function ``GL_SPHERE_MAP`` (llvmpipe, :func:`spheremap.gl.fixed_function_texgen`);
- GLSL on Mesa (:func:`spheremap.gl.glsl_texgen`), the formulas found in shaders: the literal
  three-term ``m`` (in the vertex and in the fragment stage), the matcap shortcut
  ``m = 2√2·√(Rz + 1)``, and ``normalize(R + e)``;
- the core's float32 composition ``sphere_uv(reflect(normalize(p), normalize(n)))``.

The error of a point is ``max(|Δs|, |Δt|)`` in texture coordinates ([0, 1]); a NaN/Inf
result counts as an infinite error (and is counted), a result outside the disk by more than
1e-6 is counted. Percentiles are order statistics (the value at or above the rank).

    .venv/bin/python benchmarks/stability.py [--out BENCHMARKS.md] [--points 100000]
"""

from __future__ import annotations

import argparse
import decimal
import sys
from collections.abc import Callable
from decimal import Decimal
from fractions import Fraction
from pathlib import Path

import numpy as np
import numpy.typing as npt

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (
    build_note,
    command_line,
    load_average,
    machine,
    md_table,
    now,
    report_header,
    versions,
    write_section,
)

import spheremap as sm

F32 = npt.NDArray[np.float32]
#: The acceptance range of the issue: δ from 1e-6 to 0.3 rad (log-uniform).
RANGE = (1e-6, 0.3)
#: The per-band table: δ within 10% of each value.
BANDS = (1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7)
#: Digits of the decimal truth.
DIGITS = 50
#: Units of the float32 error bound (2^-24).
U = 2.0**-24

#: GLSL bodies of ``vec2 texgen(vec3 p, vec3 n)``: the formulas found in use.
LITERAL = """
vec3 r = reflect(normalize(p), normalize(n));
float m = 2.0 * sqrt(r.x * r.x + r.y * r.y + (r.z + 1.0) * (r.z + 1.0));
return r.xy / m + 0.5;
"""
SHORTCUT = """
vec3 r = reflect(normalize(p), normalize(n));
float m = 2.8284271247461903 * sqrt(r.z + 1.0);
return r.xy / m + 0.5;
"""
HALF_VECTOR = """
vec3 r = reflect(normalize(p), normalize(n));
vec3 h = normalize(r + vec3(0.0, 0.0, 1.0));
return h.xy * 0.5 + 0.5;
"""


def stable_bound(delta: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """The error bound of ``spheremap.texgen`` derived in ``sphere_texgen.rs``, per
    coordinate: ``8u + 35u²/sin(δ/2)``, ``u = 2^-24``."""
    d = np.asarray(delta, dtype=np.float64)
    return 8 * U + 35 * U * U / np.sin(d / 2)


def points(n: int, lo: float, hi: float, seed: int = 0) -> tuple[F32, F32, np.ndarray]:
    """``n`` float32 (positions, normals) whose reflection is within ``lo`` … ``hi`` rad of
    -Z (log-uniform), and that angle (float64, of the float32 inputs)."""
    rng = np.random.default_rng(seed)
    ps, ns, ds = [], [], []
    got = 0
    while got < n:
        m = 2 * (n - got) + 100
        xy = rng.uniform(-0.5, 0.5, (m, 2))
        depth = rng.uniform(1.0, 10.0, m)
        p = np.stack([xy[:, 0] * depth, xy[:, 1] * depth, -depth], 1)
        v = p / np.linalg.norm(p, axis=1, keepdims=True)
        delta = 10 ** rng.uniform(np.log10(lo), np.log10(hi), m)
        az = rng.uniform(0, 2 * np.pi, m)
        r = np.stack([np.sin(delta) * np.cos(az), np.sin(delta) * np.sin(az), -np.cos(delta)], 1)
        nn = (v - r) * rng.uniform(0.3, 3.3, (m, 1))
        p32, n32 = p.astype(np.float32), nn.astype(np.float32)
        d = angle_from_back(p32, n32)
        keep = (d >= lo) & (d <= hi)
        ps.append(p32[keep])
        ns.append(n32[keep])
        ds.append(d[keep])
        got += int(keep.sum())
    return (
        np.concatenate(ps)[:n],
        np.concatenate(ns)[:n],
        np.concatenate(ds)[:n],
    )


def angle_from_back(p: F32, n: F32) -> np.ndarray:
    """The angle from -Z of the reflection of float32 ``p`` about ``n``, in float64 (products
    of float32 values are exact in float64: ~1e-16 absolute, enough to select points)."""
    p64, n64 = np.asarray(p, np.float64), np.asarray(n, np.float64)
    k = 2 * (p64 * n64).sum(1) / (n64 * n64).sum(1)
    r = p64 - k[:, None] * n64
    return np.arctan2(np.hypot(r[:, 0], r[:, 1]), -r[:, 2])


def _exact_one(a: list[float], b: list[float]) -> tuple[Decimal, Decimal]:
    px, py, pz = (Decimal(x) for x in a)
    nx, ny, nz = (Decimal(x) for x in b)
    k = 2 * (px * nx + py * ny + pz * nz) / (nx * nx + ny * ny + nz * nz)
    rx, ry, rz = px - k * nx, py - k * ny, pz - k * nz
    length = (rx * rx + ry * ry + rz * rz).sqrt()
    rx, ry, rz = rx / length, ry / length, rz / length
    h = rz + 1
    m = 2 * (rx * rx + ry * ry + h * h).sqrt()
    half = Decimal(1) / 2
    return rx / m + half, ry / m + half


def exact_texgen(p: F32, n: F32, digits: int = DIGITS) -> np.ndarray:
    """The (s, t) of float32 ``p``, ``n`` in ``digits``-digit decimal arithmetic (see the
    module docs), rounded to float64 at the end (N, 2)."""
    out = np.empty((len(p), 2), dtype=np.float64)
    with decimal.localcontext() as ctx:
        ctx.prec = digits
        for i, (a, b) in enumerate(
            zip(np.asarray(p).tolist(), np.asarray(n).tolist(), strict=True)
        ):
            s, t = _exact_one(a, b)
            out[i] = (float(s), float(t))
    return out


def fraction_check(p: F32, n: F32, digits: int = DIGITS) -> float:
    """The decimal truth checked by exact rational arithmetic: with ``R = p - k n`` exact
    (``k`` rational), the true ``c = 2s - 1`` satisfies ``c² · 2|R|(|R| + Rz) = Rx²``. From the
    decimal ``c``, ``L = (Rx²/(2c²) - |R|²)/Rz`` is exact; its square must equal ``|R|²``.
    Returns the largest relative deviation ``|L² - |R|²| / |R|²`` (x and y): ~10^-(digits - 12)
    when the decimal truth holds its digits; 1 or so for a wrong one."""
    worst = Fraction(0)
    with decimal.localcontext() as ctx:
        ctx.prec = digits
        for a, b in zip(np.asarray(p).tolist(), np.asarray(n).tolist(), strict=True):
            s, t = _exact_one(a, b)
            pf = [Fraction(x) for x in a]
            nf = [Fraction(x) for x in b]
            k = 2 * sum(x * y for x, y in zip(pf, nf, strict=True)) / sum(y * y for y in nf)
            r = [x - k * y for x, y in zip(pf, nf, strict=True)]
            r2 = sum(x * x for x in r)
            for c_dec, rc in ((2 * s - 1, r[0]), (2 * t - 1, r[1])):
                c = Fraction(c_dec)
                if c == 0 or rc == 0 or r[2] == 0:
                    continue
                length = (rc * rc / (2 * c * c) - r2) / r[2]
                worst = max(worst, abs(length * length - r2) / r2)
    return float(worst)


def own_float32(p: F32, n: F32) -> F32:
    """The core's float32 composition: ``sphere_uv(reflect(normalize(p), normalize(n)))``."""
    v = (p / np.linalg.norm(p, axis=1, keepdims=True)).astype(np.float32)
    nh = (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)
    return np.asarray(sm.sphere_uv(sm.reflect(v, nh)), dtype=np.float32)


def implementations(gl: bool = True) -> dict[str, Callable[[F32, F32], F32]]:
    """Name -> function of (positions, normals) -> float32 (s, t), the GL ones with ``gl``."""
    out: dict[str, Callable[[F32, F32], F32]] = {
        "spheremap.texgen (stable)": lambda p, n: sm.texgen(p, n),
        "spheremap.texgen(gl=True)": lambda p, n: sm.texgen(p, n, gl=True),
        "core float32 sphere_uv(reflect(...))": own_float32,
    }
    if gl:
        from spheremap.gl.texgen import fixed_function_texgen, glsl_texgen

        out.update(
            {
                "Mesa fixed-function GL_SPHERE_MAP": fixed_function_texgen,
                "GLSL literal three-term m (vertex)": lambda p, n: glsl_texgen(p, n, LITERAL),
                "GLSL literal three-term m (fragment)": lambda p, n: glsl_texgen(
                    p, n, LITERAL, stage="fragment"
                ),
                "GLSL shortcut 2√2·√(Rz+1)": lambda p, n: glsl_texgen(p, n, SHORTCUT),
                "GLSL normalize(R + e)": lambda p, n: glsl_texgen(p, n, HALF_VECTOR),
            }
        )
    return out


def errors(st: npt.ArrayLike, truth: np.ndarray) -> np.ndarray:
    """Per point ``max(|Δs|, |Δt|)``; ``inf`` where the result is not finite."""
    x = np.asarray(st, dtype=np.float64)
    e = np.abs(x - truth).max(axis=1)
    return np.where(np.isfinite(x).all(axis=1), e, np.inf)


def outside_disk(st: npt.ArrayLike) -> int:
    """Finite results outside the unit disk of (2s - 1, 2t - 1) by more than 1e-6 (float32
    rounding of s and t moves a rim point by ~1e-7)."""
    x = np.asarray(st, dtype=np.float64)
    ok = np.isfinite(x).all(axis=1)
    r2 = ((2 * x - 1) ** 2).sum(axis=1)
    return int((ok & (r2 > 1 + 1e-6)).sum())


def summary(name: str, st: npt.ArrayLike, truth: np.ndarray) -> dict[str, object]:
    e = errors(st, truth)
    # The order statistic at or above each rank (no interpolation between infinite errors).
    p50, p99 = (float(np.percentile(e, q, method="higher")) for q in (50, 99))
    return {
        "name": name,
        "p50": p50,
        "p99": p99,
        "max": float(e.max()),
        "nonfinite": int((~np.isfinite(e)).sum()),
        "outside": outside_disk(st),
        "n": len(e),
    }


def measure(n_points: int, gl: bool = True, seed: int = 0) -> dict[str, object]:
    """Everything the section shows: the acceptance set, the bands, the back direction."""
    p, nrm, d = points(n_points, *RANGE, seed=seed)
    truth = exact_texgen(p, nrm)
    impls = implementations(gl)
    results = {k: f(p, nrm) for k, f in impls.items()}
    rows = [summary(k, v, truth) for k, v in results.items()]
    stable = errors(results["spheremap.texgen (stable)"], truth)
    bound_ratio = float((stable / stable_bound(d)).max())
    bands = []
    for b in BANDS:
        bp, bn, _ = points(max(n_points // 50, 200), 0.9 * b, 1.1 * b, seed=seed + 1)
        bt = exact_texgen(bp, bn)
        bands.append({"delta": b, **{k: summary(k, f(bp, bn), bt) for k, f in impls.items()}})
    fcheck = fraction_check(p[:200], nrm[:200])
    back = {}
    pb = np.array([[0, 0, -1], [0.3, -0.2, -2.0]], np.float32)
    nb = np.array([[1, 0, 0], [0, 0, 0]], np.float32)
    nb[1] = pb[1] / np.linalg.norm(pb[1]) + np.float32([0, 0, 1])  # V - R with R = -Z
    for k, f in impls.items():
        vals: list[object] = []
        for i in range(len(pb)):
            try:
                vals.append(np.asarray(f(pb[i : i + 1], nb[i : i + 1]), np.float64)[0].tolist())
            except ValueError:
                vals.append("refused (ValueError)")
        back[k] = vals
    back["exact (50 digits)"] = ["any rim point", exact_texgen(pb[1:], nb[1:])[0].tolist()]
    back_delta = float(angle_from_back(pb[1:], nb[1:])[0])
    return {
        "back_delta": back_delta,
        "rows": rows,
        "bands": bands,
        "bound_ratio": bound_ratio,
        "fraction_check": fcheck,
        "back": back,
        "n": n_points,
    }


def _g(x: float) -> str:
    return "∞" if not np.isfinite(x) else f"{x:.2g}"


def render(res: dict[str, object]) -> str:
    rows: list[dict[str, object]] = res["rows"]  # type: ignore[assignment]
    stable_p99 = float(next(r["p99"] for r in rows if r["name"] == "spheremap.texgen (stable)"))
    table = md_table(
        ["implementation", "p50", "p99", "max", "NaN/Inf", "outside disk", "p99 / stable's"],
        [
            [
                str(r["name"]),
                _g(float(r["p50"])),  # type: ignore[arg-type]
                _g(float(r["p99"])),  # type: ignore[arg-type]
                _g(float(r["max"])),  # type: ignore[arg-type]
                str(r["nonfinite"]),
                str(r["outside"]),
                "1"
                if r["name"] == "spheremap.texgen (stable)"
                else _g(float(r["p99"]) / stable_p99),  # type: ignore[arg-type]
            ]
            for r in rows
        ],
    )
    bands: list[dict[str, object]] = res["bands"]  # type: ignore[assignment]
    names = [str(r["name"]) for r in rows]
    band_table = md_table(
        ["δ from -Z (rad)", *names],
        [
            [f"{b['delta']:g}"]
            + [
                f"{_g(b[k]['p99'])} / {_g(b[k]['max'])}"  # type: ignore[index]
                + (f" ({b[k]['nonfinite']} NaN)" if b[k]["nonfinite"] else "")  # type: ignore[index]
                for k in names
            ]
            for b in bands
        ],
    )
    back: dict[str, object] = res["back"]  # type: ignore[assignment]

    def fmt_one(v: object) -> str:
        if isinstance(v, str):
            return v
        return "(" + ", ".join("NaN" if np.isnan(c) else f"{c:.4g}" for c in v) + ")"  # type: ignore[attr-defined]

    lines = report_header(
        "## Numerical stability of texgen near the back direction",
        str(res["command"]),
        res,
        {"GL": str(res.get("gl", "not measured"))},
    )
    lines += [
        f"{res['n']} float32 (position, normal) pairs whose reflection lies 1e-6 … 0.3 rad "
        "from -Z (log-uniform, measured on the float32 inputs); the error of a point is "
        "max(|Δs|, |Δt|) in texture coordinates against the same float32 inputs in "
        f"{DIGITS}-digit decimal arithmetic (checked by exact rationals: largest relative "
        f"deviation {res['fraction_check']:.1e} on 200 points). NaN/Inf counts as an "
        "infinite error.",
        "",
        table,
        "",
        f"`spheremap.texgen` against its derived bound 8u + 35u²/sin(δ/2) (u = 2⁻²⁴, "
        f"`src/envmap/param/sphere_texgen.rs`): worst error / bound = {res['bound_ratio']:.2f}.",
        "",
        "### By distance from -Z",
        "",
        "p99 / max error, each band δ within ±10% of its value "
        f"({max(int(res['n']) // 50, 200)} points per band).",  # type: ignore[call-overload]
        "",
        band_table,
        "",
        "### At the back direction itself",
        "",
        "(s, t) each returns for R exactly -Z in float32 (V = -Z, N = +X) and for a vertex "
        "off-axis whose float32 normal reflects its view ray to "
        f"{res['back_delta']:.2g} rad of -Z (measured on the float32 inputs). Every "
        "rim point is right at -Z; the centre (0.5, 0.5) is the opposite direction.",
        "",
        md_table(
            ["implementation", "R = -Z exactly", "R near -Z"],
            [[k, *(fmt_one(x) for x in v)] for k, v in back.items()],  # type: ignore[attr-defined]
        ),
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, help="write the section into this markdown file")
    ap.add_argument("--points", type=int, default=100_000, help="points in the acceptance set")
    ap.add_argument("--no-gl", action="store_true", help="leave out the GL implementations")
    a = ap.parse_args(argv)
    gl = not a.no_gl
    extra = ("PyOpenGL",) if gl else ()
    res: dict[str, object] = {
        "date": now(),
        "machine": machine(),
        "versions": versions(extra),
        "load_start": load_average(),
        "command": command_line(),
    }
    if gl:
        from spheremap.gl import gl_info

        info = gl_info()
        res["gl"] = f"{info['version']}, {info['renderer']}"
    res.update(measure(a.points, gl=gl))
    res["load_end"] = load_average()
    res["build_note"] = build_note(str(res["versions"]["core build"]))  # type: ignore[index]
    md = render(res)
    print(md)
    if a.out:
        write_section(a.out if a.out.is_absolute() else Path.cwd() / a.out, "stability", md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
