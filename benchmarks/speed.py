"""Speed of the core against the issue's targets, each timed side by side in one run.

    .venv/bin/python benchmarks/speed.py [--quick] [--out BENCHMARKS.md]

(a) lat-long 1024x512 -> sphere map 1024² at 4x4 samples per texel: wall time and samples/s,
    counted over all 16·1024² stratified points and over only those inside the disk (the
    actual panorama lookups; counted exactly from the texel-sample geometry). Target >= 30 M/s.
(b) lat-long -> cube map (face width 256 and 512) against ``py360convert.e2c(...,
    mode="bilinear", cube_format="list")``: ours at ``samples=1`` (one bilinear lookup per
    texel, like py360convert) is the like-for-like figure, ``samples=4`` is extra. The two
    results are compared after mapping py360convert's faces onto GL's (found, not assumed:
    see :func:`face_mapping`). Target: ours >= 10x faster.
(c) ``spheremap.sphere_uv`` over 10 M float32 unit directions against the GL formula in numpy,
    with numpy normalising (as ours does) and without. Target >= 10x.

Every figure is a median of >= 5 repeats after a warm-up, contenders interleaved, with the
load average recorded beside it. The core runs on all cores (rayon); numpy and py360convert
(scipy ``map_coordinates``; OpenCV when installed) on one. A second process with
``RAYON_NUM_THREADS=1`` gives the core's single-thread times too, so the ratios can be read
per core as well as per machine.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from _common import (
    Timing,
    build_note,
    command_line,
    core_build,
    fmt_load,
    load_average,
    machine,
    md_table,
    now,
    pin_workers,
    report_header,
    time_interleaved,
    versions,
    write_section,
)

import spheremap
from spheremap import panoramas

#: The issue's targets.
TARGET_SAMPLES_PER_S = 30e6
TARGET_CUBE_RATIO = 10.0
TARGET_UV_RATIO = 10.0

GL_FACES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")
PY360_FACES = ("F", "R", "B", "L", "U", "D")  # cube_format="list" order


@dataclass
class Config:
    sphere_size: int = 1024
    sphere_samples: int = 4
    cube_face_widths: tuple[int, ...] = (256, 512)
    uv_count: int = 10_000_000
    # 9: the short calls vary from round to round (caches cleared by the contender before
    # them; unpinned, both often ran on one CPU), and a
    # median of 5 moved with them.
    repeats: int = 9
    # Groups of `repeats` interleaved rounds for (b), one after another (see bench_cube).
    cube_groups: int = 3
    single_thread: bool = True
    quick: bool = False


FULL = Config()
QUICK = Config(
    sphere_size=512,
    cube_face_widths=(128, 256),
    uv_count=2_000_000,
    repeats=5,
    cube_groups=1,
    quick=True,
)


# --------------------------------------------------------------------------- (a) geometry


def disk_sample_counts(n: int, k: int) -> dict[str, int]:
    """Exact counts for an n² sphere map with k x k box-stratified samples per texel.

    Sample point (a, b) of texel (i, j) sits at u = (i + (a + ½)/k)/n, v = 1 - (j + (b + ½)/k)/n
    (``src/envmap/convert/resample.rs``, ``src/envmap/param/sphere_gl.rs``), i.e. on a regular
    grid of kn points per axis, s = 2u - 1 = P/(kn) with P = 2m + 1 - kn, m = 0..kn-1 (same for
    t). It is looked up when s² + t² <= 1, i.e. P² + Q² <= (kn)²: counted here in integers,
    exactly. A texel none of whose points is inside gets one fallback lookup (its nearest rim
    direction).
    Also cross-checked against the float64 arithmetic the core uses; a mismatch raises.
    """
    kn = k * n
    p = 2 * np.arange(kn, dtype=np.int64) + 1 - kn
    p2 = p * p
    r2 = kn * kn
    inside_rows = np.searchsorted(np.sort(p2), r2 - p2, side="right")  # per Q: #P inside
    in_disk = int(inside_rows.sum())
    # The core's float arithmetic, row block by row block, and texels with no point inside.
    offs = -0.5 + (np.arange(k) + 0.5) / k
    px = (np.arange(n)[:, None] + offs[None, :]).reshape(-1)  # x of every sample column
    s = 2.0 * ((px + 0.5) / n) - 1.0
    s2 = s * s
    float_count, empty_texels = 0, 0
    block = max(1, (1 << 22) // (kn * k))  # texel rows per block, ~4 M points
    for j0 in range(0, n, block):
        j1 = min(n, j0 + block)
        py = (np.arange(j0, j1)[:, None] + offs[None, :]).reshape(-1)
        t = 2.0 * (1.0 - (py + 0.5) / n) - 1.0
        inside = (s2[None, :] + (t * t)[:, None]) <= 1.0
        float_count += int(inside.sum())
        per_texel = inside.reshape(j1 - j0, k, n, k).any(axis=(1, 3))
        empty_texels += int((~per_texel).sum())
    if float_count != in_disk:
        raise AssertionError(f"in-disk count: integer {in_disk} != float {float_count}")
    return {
        "all_points": kn * kn,
        "in_disk_points": in_disk,
        "fallback_texels": empty_texels,
        "lookups": in_disk + empty_texels,
    }


# --------------------------------------------------------------------------- (b) py360convert


def py360_clear_caches() -> None:
    """Empties py360convert's lru caches (face geometry, sampler), for a cold call."""
    import py360convert.utils as u

    for obj in vars(u).values():
        if hasattr(obj, "cache_clear"):
            obj.cache_clear()
    for obj in vars(u.EquirecSampler).values():
        f = getattr(obj, "__func__", None)
        if hasattr(f, "cache_clear"):
            f.cache_clear()


def direction_panorama(h: int) -> np.ndarray:
    """A 2h x h Mitsuba lat-long image whose colour is the unit direction of each texel
    (``src/envmap/param/latlong_mitsuba.rs``: u texel-centred, v align-corners)."""
    w = 2 * h
    u = (np.arange(w) + 0.5) / w
    v = np.arange(h) / (h - 1)
    phi, th = 2 * np.pi * u[None, :], np.pi * v[:, None]
    d = np.stack(
        [np.sin(phi) * np.sin(th), np.cos(th) * np.ones_like(phi), -np.cos(phi) * np.sin(th)],
        axis=-1,
    )
    return d.astype(np.float32)


def _dihedral(a: np.ndarray) -> list[tuple[str, np.ndarray]]:
    out = []
    for flip in (False, True):
        b = a[:, ::-1] if flip else a
        for k in range(4):
            out.append((("mirror-LR, " if flip else "") + f"rot90 x{k}", np.rot90(b, k)))
    return out


def face_mapping(face_w: int = 64) -> list[dict[str, object]]:
    """For each py360convert face: the GL face and the rotation/mirror that bring it onto GL's
    orientation, found by converting a direction-coloured panorama with both tools and taking
    the best of the 6 faces x 8 orientations. Reliable when the best is far below the second
    best (``margin``); :func:`bench_cube` refuses to compare images otherwise."""
    import py360convert

    pano = direction_panorama(128)
    gl = spheremap.EnvMap("latlong_mitsuba", pano).resample("cube_gl", face_w, samples=1).faces
    py = py360convert.e2c(pano, face_w=face_w, mode="bilinear", cube_format="list")
    out = []
    for name, f in zip(PY360_FACES, py, strict=True):
        scores = sorted(
            (float(np.abs(t - gl[g]).mean()), g, tn, k)
            for g in range(6)
            for k, (tn, t) in enumerate(_dihedral(f))
        )
        best, second = scores[0], scores[1]
        out.append(
            {
                "py360": name,
                "gl_face": best[1],
                "transform": best[3],
                "transform_name": best[2],
                "direction_mad": best[0],
                "margin": second[0] / max(best[0], 1e-12),
            }
        )
    return out


def py360_to_gl(faces: list[np.ndarray], mapping: list[dict[str, object]]) -> np.ndarray:
    """py360convert's list of faces reordered and reoriented as GL's (6, n, n, C)."""
    out: list[np.ndarray | None] = [None] * 6
    for f, m in zip(faces, mapping, strict=True):
        out[int(m["gl_face"])] = _dihedral(f)[int(m["transform"])][1]
    if any(o is None for o in out):
        raise ValueError("py360convert faces do not map one-to-one onto GL faces")
    return np.stack(out)  # type: ignore[arg-type]


def lookup_at_py360_points(env: spheremap.EnvMap, face_w: int) -> list[np.ndarray]:
    """Our bilinear lookup at py360convert's own sample directions, in its face list order:
    isolates what differs besides *where* the samples are (py360convert's frame has
    x = -Mitsuba's X: its u = atan2(x, z) puts +x at column 3W/4, Mitsuba puts -X there)."""
    from py360convert.utils import xyzcube

    xyz = xyzcube(face_w).astype(np.float64)  # (w, 6w, 3), faces F R B L U D side by side
    d = xyz * np.array([-1.0, 1.0, 1.0])
    vals = env.lookup(d)
    return [vals[:, f * face_w : (f + 1) * face_w] for f in range(6)]


def row_rule_check(img: np.ndarray, face_w: int, mapping: list[dict[str, object]]) -> dict:
    """Relative mean |our lookup at py360's points - py360| on two panoramas made from
    ``img``: one constant down each column (varies in u only), one constant along each row
    (v only). Where only the v one differs, the tools disagree on the *row* rule alone."""
    import py360convert

    out = {}
    for name, im in (
        ("u_only", np.repeat(img.mean(axis=0, keepdims=True), img.shape[0], axis=0)),
        ("v_only", np.repeat(img.mean(axis=1, keepdims=True), img.shape[1], axis=1)),
    ):
        im = np.ascontiguousarray(im, dtype=np.float32)
        env = spheremap.EnvMap("latlong_mitsuba", im)
        th = py360_to_gl(py360convert.e2c(im, face_w=face_w, cube_format="list"), mapping)
        at = py360_to_gl(lookup_at_py360_points(env, face_w), mapping)
        out[f"rel_mad_at_py360_points_{name}"] = float(np.abs(at - th).mean() / np.abs(th).mean())
    return out


# --------------------------------------------------------------------------- (c) numpy


def sphere_uv_numpy(d: np.ndarray, normalise: bool) -> np.ndarray:
    """The GL formula, m = 2 sqrt(x² + y² + (z + 1)²), u = x/m + ½, v = y/m + ½, in numpy
    (float32 in, float32 out), on ``d`` normalised first when ``normalise``."""
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    if normalise:
        inv = 1.0 / np.sqrt(x * x + y * y + z * z)
        x, y, z = x * inv, y * inv, z * inv
    zp = z + 1.0
    inv_m = 0.5 / np.sqrt(x * x + y * y + zp * zp)
    out = np.empty((d.shape[0], 2), dtype=d.dtype)
    out[:, 0] = x * inv_m + 0.5
    out[:, 1] = y * inv_m + 0.5
    return out


def unit_directions(count: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.standard_normal((count, 3), dtype=np.float32)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d


# --------------------------------------------------------------------------- runs


def _panorama() -> np.ndarray:
    return panoramas.embedded("courtyard").image


def _timing_dict(t: Timing) -> dict[str, object]:
    return {
        "median_s": t.median,
        "times_s": t.times,
        "load_before": t.load_before,
        "load_after": t.load_after,
    }


def bench_sphere(cfg: Config, img: np.ndarray) -> dict[str, object]:
    n, k = cfg.sphere_size, cfg.sphere_samples
    env = spheremap.EnvMap("latlong_mitsuba", img)
    t = time_interleaved(
        {
            "latlong_to_spheremap": lambda: spheremap.latlong_to_spheremap(img, n, k),
            "EnvMap.resample": lambda: env.resample("sphere_gl", n, samples=k),
        },
        cfg.repeats,
    )
    return {
        "size": n,
        "samples": k,
        "source": list(img.shape),
        "counts": disk_sample_counts(n, k),
        "timings": {name: _timing_dict(v) for name, v in t.items()},
    }


def bench_cube(cfg: Config, img: np.ndarray) -> dict[str, object]:
    import py360convert

    env = spheremap.EnvMap("latlong_mitsuba", img)
    mapping = face_mapping()
    reliable = all(float(m["margin"]) > 10.0 for m in mapping) and sorted(
        int(m["gl_face"]) for m in mapping
    ) == list(range(6))
    out: dict[str, object] = {"mapping": mapping, "mapping_reliable": reliable, "widths": {}}

    def cold(fw: int) -> object:
        py360_clear_caches()
        return py360convert.e2c(img, face_w=fw, mode="bilinear", cube_format="list")

    for fw in cfg.cube_face_widths:
        contenders = {
            "ours samples=1": lambda fw=fw: env.resample("cube_gl", fw, samples=1),
            "ours samples=4": lambda fw=fw: env.resample("cube_gl", fw, samples=4),
            "py360convert (cached geometry)": lambda fw=fw: py360convert.e2c(
                img, face_w=fw, mode="bilinear", cube_format="list"
            ),
            "py360convert (cold caches)": lambda fw=fw: cold(fw),
        }
        # Several groups one after another: the machine's state drifts over seconds to
        # minutes, so one group's ratio is not the run's. The table pools every repeat;
        # each group's ratio is reported beside it.
        groups = [time_interleaved(contenders, cfg.repeats) for _ in range(cfg.cube_groups)]
        t = {
            name: Timing(
                name,
                [x for g in groups for x in g[name].times],
                groups[0][name].load_before,
                groups[-1][name].load_after,
            )
            for name in contenders
        }
        group_ratios = [
            g["py360convert (cached geometry)"].median / g["ours samples=1"].median for g in groups
        ]
        ours = env.resample("cube_gl", fw, samples=1).faces
        ours4 = env.resample("cube_gl", fw, samples=4).faces
        theirs = py360convert.e2c(img, face_w=fw, mode="bilinear", cube_format="list")
        cmp: dict[str, float] = {}
        if reliable:
            th = py360_to_gl(theirs, mapping)
            at_theirs = py360_to_gl(lookup_at_py360_points(env, fw), mapping)
            scale = float(np.abs(ours).mean())
            cmp = {
                "mad_s1": float(np.abs(ours - th).mean()),
                "mad_s4": float(np.abs(ours4 - th).mean()),
                "mad_s1_vs_s4": float(np.abs(ours - ours4).mean()),
                "mad_lookup_at_py360_points": float(np.abs(at_theirs - th).mean()),
                **row_rule_check(img, fw, mapping),
                "mean_abs_ours": scale,
            }
        out["widths"][fw] = {  # type: ignore[index]
            "timings": {name: _timing_dict(v) for name, v in t.items()},
            "group_ratios": group_ratios,
            "compare": cmp,
        }
    return out


def bench_uv(cfg: Config) -> dict[str, object]:
    d = unit_directions(cfg.uv_count)
    t = time_interleaved(
        {
            "spheremap.sphere_uv": lambda: spheremap.sphere_uv(d),
            "numpy, normalising": lambda: sphere_uv_numpy(d, True),
            "numpy, no normalisation": lambda: sphere_uv_numpy(d, False),
        },
        cfg.repeats,
    )
    ours = spheremap.sphere_uv(d)
    ref = sphere_uv_numpy(d.astype(np.float64), True)
    away = d[:, 2] > -0.99  # the formula is ill-conditioned next to the back direction -Z
    return {
        "count": cfg.uv_count,
        "dtype": str(d.dtype),
        "max_abs_diff_vs_float64_formula": float(np.abs(ours[away] - ref[away]).max()),
        "timings": {name: _timing_dict(v) for name, v in t.items()},
    }


def single_thread_times(cfg: Config) -> dict[str, object] | None:
    """The core's figures re-timed in a child process with ``RAYON_NUM_THREADS=1``."""
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    args = [sys.executable, str(Path(__file__).resolve()), "--_single-thread-worker"]
    args += ["--_config", json.dumps(asdict(cfg))]
    r = subprocess.run(args, env=env, capture_output=True, text=True)
    if r.returncode != 0:
        print(f"single-thread worker failed:\n{r.stderr}", file=sys.stderr)
        return None
    return json.loads(r.stdout.strip().splitlines()[-1])


def _worker(cfg: Config) -> dict[str, object]:
    img = _panorama()
    env = spheremap.EnvMap("latlong_mitsuba", img)
    d = unit_directions(cfg.uv_count)
    n, k = cfg.sphere_size, cfg.sphere_samples
    cont = {"sphere": lambda: spheremap.latlong_to_spheremap(img, n, k)}
    for fw in cfg.cube_face_widths:
        cont[f"cube{fw}"] = lambda fw=fw: env.resample("cube_gl", fw, samples=1)
    cont["uv"] = lambda: spheremap.sphere_uv(d)
    t = time_interleaved(cont, cfg.repeats)
    return {"core_build": core_build(), **{name: _timing_dict(v) for name, v in t.items()}}


def run(cfg: Config) -> dict[str, object]:
    img = _panorama()
    res: dict[str, object] = {
        "config": asdict(cfg),
        "date": now(),
        "machine": machine(),
        "versions": versions(("py360convert", "scipy")),
        "load_start": load_average(),
    }
    res["sphere"] = bench_sphere(cfg, img)
    res["cube"] = bench_cube(cfg, img)
    res["uv"] = bench_uv(cfg)
    res["single_thread"] = single_thread_times(cfg) if cfg.single_thread else None
    res["load_end"] = load_average()
    st = res["single_thread"]
    children = {"the 1-thread rerun": st["core_build"]} if st else None  # type: ignore[index]
    res["build_note"] = build_note(res["versions"]["core build"], children)  # type: ignore[index]
    return res


# --------------------------------------------------------------------------- report


def _yes(ok: bool) -> str:
    return "**yes**" if ok else "**no**"


def _ms(s: float) -> str:
    return f"{s * 1e3:.1f}"


def _tl(t: dict[str, object]) -> str:
    return f"{fmt_load(t['load_before'])} -> {fmt_load(t['load_after'])}"  # type: ignore[arg-type]


def _spread(t: dict[str, object]) -> str:
    ts = t["times_s"]  # type: ignore[assignment]
    return f"{_ms(min(ts))}-{_ms(max(ts))}"  # type: ignore[type-var]


def targets(res: dict[str, object]) -> dict[str, bool]:
    """Each target, computed from the medians."""
    sph, cube, uv = res["sphere"], res["cube"], res["uv"]
    ts = sph["timings"]["latlong_to_spheremap"]["median_s"]  # type: ignore[index]
    out = {
        "a_all_points": sph["counts"]["all_points"] / ts >= TARGET_SAMPLES_PER_S,  # type: ignore[index]
        "a_in_disk": sph["counts"]["in_disk_points"] / ts >= TARGET_SAMPLES_PER_S,  # type: ignore[index]
    }
    for fw, w in cube["widths"].items():  # type: ignore[union-attr]
        tm = w["timings"]
        ratio = tm["py360convert (cached geometry)"]["median_s"] / tm["ours samples=1"]["median_s"]
        out[f"b_{fw}"] = ratio >= TARGET_CUBE_RATIO
    tm = uv["timings"]  # type: ignore[index]
    ours = tm["spheremap.sphere_uv"]["median_s"]
    out["c_normalising"] = tm["numpy, normalising"]["median_s"] / ours >= TARGET_UV_RATIO
    out["c_no_normalisation"] = tm["numpy, no normalisation"]["median_s"] / ours >= TARGET_UV_RATIO
    return out


def render_markdown(res: dict[str, object], command: str) -> str:
    cfg = res["config"]
    reps = cfg["repeats"]  # type: ignore[index]
    tg = targets(res)
    st = res["single_thread"]
    title = "## Speed" + (" (quick mode: smaller workloads)" if cfg["quick"] else "")  # type: ignore[index]
    L: list[str] = report_header(
        title,
        command,
        res,
        {
            "method": (
                f"median of {reps} repeats after 1 warm-up call, contenders interleaved "
                "in each round; load average = 1/5/15-minute values before -> after "
                "each group; spread = fastest-slowest repeat"
            ),
        },
    )

    # (a)
    sph = res["sphere"]
    n, k, c = sph["size"], sph["samples"], sph["counts"]  # type: ignore[index]
    src = sph["source"]  # type: ignore[index]
    L.append(f"### (a) lat-long {src[1]}x{src[0]} -> sphere map {n}² at {k}x{k} samples")
    L.append("")
    L.append(
        f"Sample points: {c['all_points']:,} stratified in all ({k * k}·{n}²); "
        f"{c['in_disk_points']:,} inside the disk ({c['in_disk_points'] / c['all_points']:.6f} "
        f"of them; π/4 = {math.pi / 4:.6f}), counted exactly in integers from the sample "
        f"grid; plus {c['fallback_texels']:,} fallback lookups for texels with no point inside."
    )
    L.append("")
    rows = []
    for name, t in sph["timings"].items():  # type: ignore[union-attr]
        m = t["median_s"]
        rows.append(
            [
                f"`{name}`",
                _ms(m),
                _spread(t),
                f"{c['all_points'] / m / 1e6:.1f}",
                f"{c['in_disk_points'] / m / 1e6:.1f}",
                _tl(t),
            ]
        )
    if st:
        m = st["sphere"]["median_s"]
        rows.append(
            [
                "`latlong_to_spheremap`, 1 thread",
                _ms(m),
                _spread(st["sphere"]),
                f"{c['all_points'] / m / 1e6:.1f}",
                f"{c['in_disk_points'] / m / 1e6:.1f}",
                _tl(st["sphere"]),
            ]
        )
    L.append(
        md_table(
            [
                "call",
                "median ms",
                "spread ms",
                "M samples/s (all)",
                "M samples/s (in disk)",
                "load",
            ],
            rows,
        )
    )
    L.append("")
    L.append(
        f"Target >= {TARGET_SAMPLES_PER_S / 1e6:.0f} M samples/s (`latlong_to_spheremap`, all "
        f"cores): met counting all points: {_yes(tg['a_all_points'])}; met counting in-disk "
        f"lookups only: {_yes(tg['a_in_disk'])}."
    )
    L.append("")

    # (b)
    cube = res["cube"]
    L.append("### (b) lat-long -> cube map vs py360convert.e2c")
    L.append("")
    L.append(
        "py360convert: `e2c(img, face_w=W, mode='bilinear', cube_format='list')`, one bilinear "
        "sample per texel (scipy `map_coordinates`, order 1, one thread; OpenCV is not used "
        "unless installed). It caches the face geometry and sampling maps per size "
        "(`lru_cache`), so after the warm-up a call is a remap only: that *cached* time is "
        "the one the target is judged on; *cold* clears its caches before every call. Ours "
        "computes the geometry on every call."
    )
    L.append("")
    rows = []
    for fw, w in cube["widths"].items():  # type: ignore[union-attr]
        tm = w["timings"]
        base = tm["ours samples=1"]["median_s"]
        py = tm["py360convert (cached geometry)"]["median_s"]
        for name, t in tm.items():
            m = t["median_s"]
            rows.append(
                [
                    str(fw),
                    name,
                    _ms(m),
                    _spread(t),
                    f"{py / m:.2f}x",
                    f"{m / base:.2f}",
                    _tl(t),
                ]
            )
        if st:
            t = st[f"cube{fw}"]
            m = t["median_s"]
            rows.append(
                [
                    str(fw),
                    "ours samples=1, 1 thread",
                    _ms(m),
                    _spread(t),
                    f"{py / m:.2f}x",
                    f"{m / base:.2f}",
                    _tl(t),
                ]
            )
    L.append(
        md_table(
            [
                "face width",
                "contender",
                "median ms",
                "spread ms",
                "speed-up vs py360 cached",
                "time / ours s=1",
                "load",
            ],
            rows,
        )
    )
    L.append("")
    groups = "; ".join(
        f"face width {fw}: " + ", ".join(f"{r:.2f}x" for r in w["group_ratios"])  # type: ignore[index]
        for fw, w in cube["widths"].items()  # type: ignore[union-attr]
    )
    L.append(
        f"The medians pool {cfg['cube_groups']} groups of {reps} interleaved rounds, run one "  # type: ignore[index]
        f"after another; each group's own speed-up (py360 cached / ours s=1): {groups}."
    )
    L.append("")
    verdicts = ", ".join(
        f"face width {fw}: {_yes(tg[f'b_{fw}'])}"
        for fw in cube["widths"]  # type: ignore[union-attr]
    )
    L.append(
        f"Target ours (samples=1) >= {TARGET_CUBE_RATIO:.0f}x faster than py360convert: {verdicts}."
    )
    L.append("")
    mp = cube["mapping"]
    if cube["mapping_reliable"]:
        desc = "; ".join(
            f"{m['py360']} -> {GL_FACES[int(m['gl_face'])]} ({m['transform_name']})" for m in mp
        )
        worst = min(float(m["margin"]) for m in mp)
        L.append(
            "Face order and orientation, found by converting a direction-coloured panorama "
            "with both tools and taking the best of 6 faces x 8 rotations/mirrors (the "
            f"runner-up is >= {worst:.0f}x worse for every face, so the match is unambiguous): "
            f"{desc}. The mirror is expected: py360convert's frame has x = -Mitsuba's X."
        )
        L.append("")
        rows = []
        for fw, w in cube["widths"].items():  # type: ignore[union-attr]
            cm = w["compare"]
            s = cm["mean_abs_ours"]
            rows.append(
                [
                    str(fw),
                    f"{cm['mad_s1']:.4g} ({cm['mad_s1'] / s:.2%})",
                    f"{cm['mad_s4']:.4g} ({cm['mad_s4'] / s:.2%})",
                    f"{cm['mad_s1_vs_s4']:.4g} ({cm['mad_s1_vs_s4'] / s:.2%})",
                    f"{cm['mad_lookup_at_py360_points']:.4g} "
                    f"({cm['mad_lookup_at_py360_points'] / s:.2%})",
                    f"{s:.4g}",
                ]
            )
        L.append(
            md_table(
                [
                    "face width",
                    "MAD(ours s=1, py360)",
                    "MAD(ours s=4, py360)",
                    "MAD(ours s=1, ours s=4)",
                    "MAD(our lookup at py360's points, py360)",
                    "mean(ours)",
                ],
                rows,
            )
        )
        L.append("")
        chk = "; ".join(
            f"face width {fw}: {w['compare']['rel_mad_at_py360_points_u_only']:.1e} on a "
            f"panorama varying in u only, {w['compare']['rel_mad_at_py360_points_v_only']:.1e} "
            "on one varying in v only"
            for fw, w in cube["widths"].items()  # type: ignore[union-attr]
        )
        L.append(
            "MAD(a, b) = mean absolute difference over texels and channels; percentages are "
            "relative to mean(ours). The tools differ in where they sample: "
            "py360convert samples each face on `linspace(-1, 1, W)` (the outer samples on the "
            "face edges, where GL's texel centres are half a texel in), and reads the "
            "panorama's rows texel-centred, where Mitsuba's rule (ours) is align-corners in v. "
            "Our own bilinear lookup at py360convert's sample directions (its `xyzcube`, x "
            "mirrored) isolates the row rule: relative mean differences "
            f"{chk}."
        )
    else:
        L.append(
            "The face orientation of py360convert could not be matched to GL's unambiguously "
            "(see `face_mapping`), so only times are compared."
        )
    L.append("")

    # (c)
    uv = res["uv"]
    tm = uv["timings"]  # type: ignore[index]
    ours = tm["spheremap.sphere_uv"]["median_s"]
    L.append(f"### (c) sphere_uv over {uv['count']:,} {uv['dtype']} unit directions")  # type: ignore[index]
    L.append("")
    rows = []
    for name, t in tm.items():
        m = t["median_s"]
        rows.append([name, _ms(m), _spread(t), f"{m / ours:.2f}", _tl(t)])
    if st:
        t = st["uv"]
        m = t["median_s"]
        rows.append(
            ["spheremap.sphere_uv, 1 thread", _ms(m), _spread(t), f"{m / ours:.2f}", _tl(t)]
        )
    L.append(md_table(["contender", "median ms", "spread ms", "time / ours", "load"], rows))
    L.append("")
    L.append(
        "Ours normalises (and checks finiteness, and uses a cancellation-free form near -Z), so "
        "the like-for-like numpy version normalises too; the one without is numpy's best case "
        "on inputs already unit length. Largest |ours - float64 formula| away from -Z (z > "
        f"-0.99): {uv['max_abs_diff_vs_float64_formula']:.2e}."  # type: ignore[index]
    )
    L.append("")
    rn = tm["numpy, normalising"]["median_s"] / ours
    rr = tm["numpy, no normalisation"]["median_s"] / ours
    L.append(
        f"Target >= {TARGET_UV_RATIO:.0f}x: against numpy normalising ({rn:.2f}x): "
        f"{_yes(tg['c_normalising'])}; against numpy without normalisation ({rr:.2f}x): "
        f"{_yes(tg['c_no_normalisation'])}."
    )
    L.append("")
    if st:
        L.append(
            "Rows marked *1 thread* come from a second process run with `RAYON_NUM_THREADS=1`, "
            "timed after the rows above (not interleaved with them): the per-core view, since "
            "numpy and py360convert use one thread."
        )
        L.append("")
    return "\n".join(L)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller workloads (a few seconds)")
    ap.add_argument("--out", type=Path, help="write the section into this markdown file")
    ap.add_argument("--repeats", type=int, help="timed repeats per contender (>= 5)")
    ap.add_argument("--no-single-thread", action="store_true", help="skip the 1-thread rerun")
    ap.add_argument("--_single-thread-worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--_config", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    pin_workers()
    if a._single_thread_worker:
        cfg = Config(**json.loads(a._config))
        cfg.cube_face_widths = tuple(cfg.cube_face_widths)
        print(json.dumps(_worker(cfg)))
        return 0
    cfg = QUICK if a.quick else FULL
    if a.repeats is not None:
        if a.repeats < 5:
            ap.error("--repeats must be >= 5 (a median of fewer is not reported)")
        cfg.repeats = a.repeats
    cfg.single_thread = not a.no_single_thread
    res = run(cfg)
    md = render_markdown(res, command_line())
    print(md)
    if a.out:
        out = a.out if a.out.is_absolute() else Path.cwd() / a.out
        write_section(out, "speed", md)
        print(f"\nwrote the speed section of {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
