"""Speed of the core against the issue's targets, each timed side by side in one run, each
contender as its users run it, with each kernel's physical bound beside it.

    .venv/bin/python benchmarks/speed.py [--quick] [--out BENCHMARKS.md]

(a) lat-long 1024x512 -> sphere map 1024²: today's build (4x4 box samples per texel) against
    the footprint-following build (``samples="footprint"``), each on all cores and on one;
    the error of both against a 16x16 box build of the same map (the answer both
    approximate), over the disk's texels and over those wholly inside it.
(b) lat-long -> cube map (face width 256 and 512), the six faces in numpy in the caller's
    hands (ours: ``EnvMap.resample(...).faces``, a zero-copy view), against
    ``py360convert.e2c(..., mode="bilinear", cube_format="list")`` with OpenCV installed
    (its ``cv2.remap`` path, OpenCV's threads) and without (scipy's ``map_coordinates``, one
    thread); ours on as many threads as each (both cores, and one). The results are compared
    after mapping py360convert's faces onto GL's (found, not assumed: :func:`face_mapping`).
(c) ``spheremap.sphere_uv`` over 10 M float32 unit directions against the GL formula in numpy
    (one thread), normalising (as ours does) and not; ours on both cores and on one.

Every figure is a median of >= 5 repeats after a warm-up, all contenders of a group
interleaved round by round (thread counts set untimed before each call:
``spheremap.set_num_threads``, ``cv2.setNumThreads``), with the load average beside it. Each
kernel's physical bound is its memory traffic (bytes read + written, counted from its inputs
and outputs) at the copy bandwidth measured in the same run (:func:`_common.memory_bandwidth`).
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from _common import (
    Timing,
    bound_s,
    build_note,
    command_line,
    fmt_load,
    load_average,
    machine,
    md_table,
    memory_bandwidth,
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
#: Issue 15: the cube faces in numpy vs py360convert with OpenCV, at equal threads.
TARGET_CUBE_RATIO = 5.0
TARGET_UV_RATIO = 10.0
#: Issue 15: the 1024² sphere-map build at (or below) the 4x4 build's error vs today's.
TARGET_BUILD_RATIO = 10.0

GL_FACES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")
PY360_FACES = ("F", "R", "B", "L", "U", "D")  # cube_format="list" order


@dataclass
class Config:
    sphere_size: int = 1024
    sphere_samples: int = 4
    cube_face_widths: tuple[int, ...] = (256, 512)
    uv_count: int = 10_000_000
    # 9: the short calls vary from round to round (caches cleared by the contender before
    # them; unpinned, both often ran on one CPU), and a median of 5 moved with them.
    repeats: int = 9
    # Groups of `repeats` interleaved rounds for (b), one after another (see bench_cube).
    cube_groups: int = 3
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


def _threads(n: int) -> object:
    """A setup hook: the core's pool at ``n`` threads, built now (untimed)."""

    def set_() -> None:
        if spheremap.num_threads() != n:
            spheremap.set_num_threads(n)
            spheremap.sphere_uv(np.array([[0.0, 0.0, 1.0]]))  # builds the pool, untimed

    return set_


def _ratio_rounds(a: Timing, b: Timing) -> list[float]:
    """``b / a`` round by round (the two were timed seconds apart in each round)."""
    return [y / x for x, y in zip(a.times, b.times, strict=True)]


def _disk_masks(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Texels of an n² sphere map with a corner inside the disk, and wholly inside it."""
    s = 2 * np.arange(n + 1) / n - 1
    x, y = np.meshgrid(s, -s)
    inside = x * x + y * y <= 1
    corners = (inside[:-1, :-1], inside[:-1, 1:], inside[1:, :-1], inside[1:, 1:])
    return corners[0] | corners[1] | corners[2] | corners[3], np.logical_and.reduce(corners)


def _map_err(a: np.ndarray, ref: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    d = (a - ref)[mask].astype(np.float64)
    r = ref[mask].astype(np.float64)
    return {"rmse": float(np.sqrt((d**2).mean())), "relmse": float((d**2 / (r**2 + 1e-2)).mean())}


GENERIC = "SPHEREMAP_GENERIC_KERNELS"


def _path(threads: int, generic: bool) -> object:
    """A setup hook: the core's pool at ``threads`` and the resampler's path (the generic one,
    the build as the issue timed it, or the fused kernel: the same values,
    ``src/envmap/convert/resample.rs::fused_kernels``), set untimed."""
    pool = _threads(threads)

    def set_() -> None:
        if generic:
            os.environ[GENERIC] = "1"
        else:
            os.environ.pop(GENERIC, None)
        pool()  # type: ignore[operator]

    return set_


def bench_sphere(cfg: Config, img: np.ndarray, bw: dict[str, float]) -> dict[str, object]:
    n, k = cfg.sphere_size, cfg.sphere_samples
    cores = os.cpu_count() or 1
    box = lambda: spheremap.latlong_to_spheremap(img, n, k)  # noqa: E731
    fp = lambda: spheremap.latlong_to_spheremap(img, n, "footprint")  # noqa: E731
    names = {
        "generic": f"{k}x{k} box, generic path (the issue's build)",
        "fused": f"{k}x{k} box, fused kernel",
        "footprint": "footprint build",
    }
    contenders: dict[str, object] = {}
    setup = {}
    for threads, tail in ((cores, f", {cores} threads"), (1, ", 1 thread")):
        for key, label in names.items():
            contenders[label + tail] = fp if key == "footprint" else box
            setup[label + tail] = _path(threads, key == "generic")
    try:
        t = time_interleaved(contenders, cfg.repeats, setup=setup)  # type: ignore[arg-type]
    finally:
        os.environ.pop(GENERIC, None)
    spheremap.set_num_threads(None)
    labels = list(contenders)
    ref = spheremap.latlong_to_spheremap(img, n, 16)
    anyin, whole = _disk_masks(n)
    fused_map = box()
    os.environ[GENERIC] = "1"
    try:
        generic_map = box()
    finally:
        os.environ.pop(GENERIC, None)
    errors = {}
    for key, m in (("fused", fused_map), ("footprint", fp())):
        errors[names[key]] = {"disk": _map_err(m, ref, anyin), "inside": _map_err(m, ref, whole)}
    traffic = n * n * 3 * 4 + img.nbytes  # the map written, the panorama read (once at best)
    per_round = {}
    for key in ("fused", "footprint"):
        per_round[key] = {
            "all": _ratio_rounds(t[labels[list(names).index(key)]], t[labels[0]]),
            "one": _ratio_rounds(t[labels[3 + list(names).index(key)]], t[labels[3]]),
        }
    return {
        "size": n,
        "samples": k,
        "source": list(img.shape),
        "counts": disk_sample_counts(n, k),
        "names": names,
        "timings": {name: _timing_dict(v) for name, v in t.items()},
        "ratios_vs_generic": per_round,
        "fused_equals_generic": bool(fused_map.tobytes() == generic_map.tobytes()),
        "errors": errors,
        "bytes": traffic,
        "bound_s": bound_s(traffic, bw),
    }


class _Py360Mode:
    """Switches py360convert between its OpenCV path and its scipy path (the module's ``cv2``
    global, as an ``import cv2`` that fails leaves it), clearing its cached samplers when the
    path changes and warming them (untimed): each contender's timed call is the cached one
    its users make."""

    def __init__(self, img: np.ndarray) -> None:
        import py360convert.utils as u

        self.u, self.img, self.cv2, self.mode = u, img, u.cv2, None

    def setup(self, use_cv2: bool, threads: int, fw: int) -> object:
        import py360convert

        def set_() -> None:
            if use_cv2 and self.cv2 is None:
                raise RuntimeError("OpenCV is not installed (pip install opencv-python-headless)")
            mode = (use_cv2, fw)
            if self.mode != mode:
                self.u.cv2 = self.cv2 if use_cv2 else None
                py360_clear_caches()
                py360convert.e2c(self.img, face_w=fw, mode="bilinear", cube_format="list")
                self.mode = mode
            if use_cv2:
                self.cv2.setNumThreads(threads)

        return set_

    def restore(self) -> None:
        self.u.cv2 = self.cv2
        py360_clear_caches()
        if self.cv2 is not None:
            self.cv2.setNumThreads(os.cpu_count() or 1)


def bench_cube(cfg: Config, img: np.ndarray, bw: dict[str, float]) -> dict[str, object]:
    import py360convert

    env = spheremap.EnvMap("latlong_mitsuba", img)
    mapping = face_mapping()
    reliable = all(float(m["margin"]) > 10.0 for m in mapping) and sorted(
        int(m["gl_face"]) for m in mapping
    ) == list(range(6))
    cores = os.cpu_count() or 1
    out: dict[str, object] = {
        "mapping": mapping,
        "mapping_reliable": reliable,
        "widths": {},
        "cores": cores,
    }
    mode = _Py360Mode(img)

    def theirs(fw: int) -> object:
        return py360convert.e2c(img, face_w=fw, mode="bilinear", cube_format="list")

    for fw in cfg.cube_face_widths:
        ours = lambda fw=fw: env.resample("cube_gl", fw, samples=1).faces  # noqa: E731
        contenders = {
            f"ours, {cores} threads": ours,
            f"py360convert + OpenCV, {cores} threads": lambda fw=fw: theirs(fw),
            "ours, 1 thread": ours,
            "py360convert + OpenCV, 1 thread": lambda fw=fw: theirs(fw),
            "py360convert without OpenCV (scipy, 1 thread)": lambda fw=fw: theirs(fw),
        }
        names = list(contenders)
        setup = {
            names[0]: _threads(cores),
            names[1]: mode.setup(True, cores, fw),
            names[2]: _threads(1),
            names[3]: mode.setup(True, 1, fw),
            names[4]: mode.setup(False, 1, fw),
        }
        # Several groups one after another: the machine's state drifts over seconds to
        # minutes, so one group's ratio is not the run's. The table pools every repeat;
        # each group's ratio is reported beside it.
        groups = [
            time_interleaved(contenders, cfg.repeats, setup=setup) for _ in range(cfg.cube_groups)
        ]
        spheremap.set_num_threads(None)
        mode.restore()
        t = {
            name: Timing(
                name,
                [x for g in groups for x in g[name].times],
                groups[0][name].load_before,
                groups[-1][name].load_after,
            )
            for name in contenders
        }
        ratios = {
            "cv2_equal_threads": [
                r for g in groups for r in _ratio_rounds(g[names[0]], g[names[1]])
            ],
            "cv2_one_thread": [r for g in groups for r in _ratio_rounds(g[names[2]], g[names[3]])],
            "scipy_one_thread": [
                r for g in groups for r in _ratio_rounds(g[names[2]], g[names[4]])
            ],
        }
        ours_faces = np.asarray(env.resample("cube_gl", fw, samples=1).faces)
        cmp: dict[str, float] = {}
        if reliable:
            mode.setup(mode.cv2 is not None, cores, fw)()
            th_gl = py360_to_gl(theirs(fw), mapping)
            # Our lookup at py360convert's own points against its exact bilinear path
            # (scipy): what differs besides where the samples are, without OpenCV's
            # fixed-point maps.
            mode.setup(False, 1, fw)()
            th_exact = py360_to_gl(theirs(fw), mapping)
            at_theirs = py360_to_gl(lookup_at_py360_points(env, fw), mapping)
            scale = float(np.abs(ours_faces).mean())
            cmp = {
                "mad_ours_py360cv2": float(np.abs(ours_faces - th_gl).mean()),
                "mad_ours_py360scipy": float(np.abs(ours_faces - th_exact).mean()),
                "mad_lookup_at_py360_points": float(np.abs(at_theirs - th_exact).mean()),
                **row_rule_check(img, fw, mapping),
                "mean_abs_ours": scale,
            }
            mode.restore()
        traffic = 6 * fw * fw * 3 * 4 + img.nbytes
        out["widths"][fw] = {  # type: ignore[index]
            "timings": {name: _timing_dict(v) for name, v in t.items()},
            "ratios": ratios,
            "compare": cmp,
            "bytes": traffic,
            "bound_s": bound_s(traffic, bw),
        }
    return out


def bench_uv(cfg: Config, bw: dict[str, float]) -> dict[str, object]:
    d = unit_directions(cfg.uv_count)
    cores = os.cpu_count() or 1
    ours = lambda: spheremap.sphere_uv(d)  # noqa: E731
    contenders = {
        f"spheremap.sphere_uv, {cores} threads": ours,
        "spheremap.sphere_uv, 1 thread": ours,
        "numpy, normalising (1 thread)": lambda: sphere_uv_numpy(d, True),
        "numpy, no normalisation (1 thread)": lambda: sphere_uv_numpy(d, False),
    }
    names = list(contenders)
    setup = {names[0]: _threads(cores), names[1]: _threads(1)}
    t = time_interleaved(contenders, cfg.repeats, setup=setup)
    spheremap.set_num_threads(None)
    res = spheremap.sphere_uv(d)
    ref = sphere_uv_numpy(d.astype(np.float64), True)
    away = d[:, 2] > -0.99  # the formula is ill-conditioned next to the back direction -Z
    traffic = d.nbytes + res.nbytes
    return {
        "count": cfg.uv_count,
        "dtype": str(d.dtype),
        "max_abs_diff_vs_float64_formula": float(np.abs(res[away] - ref[away]).max()),
        "timings": {name: _timing_dict(v) for name, v in t.items()},
        "ratio_rounds": _ratio_rounds(t[names[1]], t[names[2]]),
        "ratio_rounds_nonorm": _ratio_rounds(t[names[1]], t[names[3]]),
        "bytes": traffic,
        "bound_s": bound_s(traffic, bw),
    }


def run(cfg: Config) -> dict[str, object]:
    img = _panorama()
    res: dict[str, object] = {
        "config": asdict(cfg),
        "date": now(),
        "machine": machine(),
        "versions": versions(("py360convert", "scipy", "opencv-python-headless")),
        "load_start": load_average(),
    }
    bw = memory_bandwidth(os.cpu_count() or 1, mib=64 if cfg.quick else 256)
    res["bandwidth"] = bw
    res["sphere"] = bench_sphere(cfg, img, bw)
    res["cube"] = bench_cube(cfg, img, bw)
    res["uv"] = bench_uv(cfg, bw)
    res["load_end"] = load_average()
    res["build_note"] = build_note(res["versions"]["core build"])  # type: ignore[index]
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


def _med(xs: list[float]) -> float:
    return float(np.median(xs))


def targets(res: dict[str, object]) -> dict[str, bool]:
    """Each target, computed from the medians (ratios: medians of the per-round ratios)."""
    sph, cube, uv = res["sphere"], res["cube"], res["uv"]
    out = {"a_build": _best_build(sph)[1] >= TARGET_BUILD_RATIO}  # type: ignore[arg-type]
    for fw, w in cube["widths"].items():  # type: ignore[union-attr]
        out[f"b_{fw}"] = _med(w["ratios"]["cv2_equal_threads"]) >= TARGET_CUBE_RATIO
    out["c_normalising"] = _med(uv["ratio_rounds"]) >= TARGET_UV_RATIO  # type: ignore[index]
    out["c_no_normalisation"] = _med(uv["ratio_rounds_nonorm"]) >= TARGET_UV_RATIO  # type: ignore[index]
    return out


def _no_worse(sph: dict[str, object], key: str) -> bool:
    """Whether build ``key``'s error is at or below the issue's build's (both metrics, both
    regions): the fused kernel's is the same map (checked bit for bit), the footprint's is
    measured."""
    names, err = sph["names"], sph["errors"]
    box, mine = err[names["fused"]], err[names[key]]  # type: ignore[index]
    return all(
        mine[region][m] <= box[region][m]  # type: ignore[index]
        for region in ("disk", "inside")
        for m in ("rmse", "relmse")
    ) and bool(sph["fused_equals_generic"])


def _best_build(sph: dict[str, object]) -> tuple[str, float]:
    """The fastest build at or below the issue's build's error, and its speed-up over it (on
    all cores): the median of the per-round ratios."""
    best = ("none", 0.0)
    for key, r in sph["ratios_vs_generic"].items():  # type: ignore[union-attr]
        ratio = _med(r["all"])
        if _no_worse(sph, key) and ratio > best[1]:
            best = (key, ratio)
    return best


def _bound_cell(t: dict[str, object], bound: float) -> str:
    return f"{_ms(bound)} ({bound / float(t['median_s']):.0%})"  # type: ignore[arg-type]


def render_markdown(res: dict[str, object], command: str) -> str:
    cfg = res["config"]
    reps = cfg["repeats"]  # type: ignore[index]
    tg = targets(res)
    bw = res["bandwidth"]
    title = "## Speed" + (" (quick mode: smaller workloads)" if cfg["quick"] else "")  # type: ignore[index]
    L: list[str] = report_header(
        title,
        command,
        res,
        {
            "method": (
                f"median of {reps} repeats after 1 warm-up call, all contenders of a group "
                "interleaved in each round, thread counts set untimed before each call; "
                "ratios are medians of the per-round ratios; load average = 1/5/15-minute "
                "values before -> after each group; spread = fastest-slowest repeat"
            ),
            "memory bandwidth (measured)": (
                f"{bw['gb_s']:.1f} GB/s: numpy copying {bw['bytes'] / 2 / 2**20:.0f} MiB on "  # type: ignore[index]
                f"{bw['threads']} threads, bytes read + written, best of 5"  # type: ignore[index]
            ),
            "physical bound": (
                "each kernel's bytes read + written (its inputs once, its outputs) at that "
                "bandwidth: the time no implementation can beat on this machine; the % is "
                "that bound over the measured time"
            ),
        },
    )

    # (a)
    sph = res["sphere"]
    n, k, c = sph["size"], sph["samples"], sph["counts"]  # type: ignore[index]
    src = sph["source"]  # type: ignore[index]
    L.append(
        f"### (a) lat-long {src[1]}x{src[0]} -> sphere map {n}²: the issue's build against the "
        "fused kernel and the footprint build"
    )
    L.append("")
    L.append(
        f"The issue's build samples {k}x{k} points per texel ({c['all_points']:,} in all, "
        f"{c['in_disk_points']:,} inside the disk) through the generic resampler; the fused "
        "kernel (`src/envmap/convert/latlong_to_square.rs`) computes the same points and the "
        "same values (bit for bit: "
        f"{'checked here, equal' if sph['fused_equals_generic'] else 'checked here: NOT EQUAL'}"
        ") in vectorised passes; the generic path is timed in the same run through "
        "`SPHEREMAP_GENERIC_KERNELS=1`. The footprint build maps each texel corner once and "
        "takes a Gauss-Legendre rule over the texel's footprint in the panorama "
        "(`src/envmap/convert/footprint.rs`)."
    )
    L.append("")
    rows = []
    for name, t in sph["timings"].items():  # type: ignore[union-attr]
        m = t["median_s"]
        rows.append([name, _ms(m), _spread(t), _bound_cell(t, sph["bound_s"]), _tl(t)])  # type: ignore[arg-type]
    L.append(md_table(["build", "median ms", "spread ms", "bound ms (% of time)", "load"], rows))
    L.append("")
    rows = []
    for name, e in sph["errors"].items():  # type: ignore[union-attr]
        rows.append(
            [
                name,
                f"{e['disk']['rmse']:.4g}",
                f"{e['disk']['relmse']:.4g}",
                f"{e['inside']['rmse']:.4g}",
                f"{e['inside']['relmse']:.4g}",
            ]
        )
    L.append(
        md_table(
            [
                "build vs a 16x16 box build",
                "RMSE (disk)",
                "relMSE (disk)",
                "RMSE (texels wholly inside)",
                "relMSE (wholly inside)",
            ],
            rows,
        )
    )
    L.append("")
    rv = sph["ratios_vs_generic"]
    names = sph["names"]
    parts = [
        f"{names[key]} **{_med(rv[key]['all']):.2f}x** on all cores, "  # type: ignore[index]
        f"**{_med(rv[key]['one']):.2f}x** on one"  # type: ignore[index]
        for key in ("fused", "footprint")
    ]
    best, ratio = _best_build(sph)
    L.append(
        f"Against the issue's {k}x{k} build, same thread count: {'; '.join(parts)}. The "
        f"fastest build at or below its error (both metrics, both regions): "
        f"{names[best] if best in names else 'none'} at **{ratio:.2f}x**. "  # type: ignore[operator]
        f"Target >= {TARGET_BUILD_RATIO:.0f}x: {_yes(tg['a_build'])}."
    )
    L.append("")

    # (b)
    cube = res["cube"]
    cores = cube["cores"]  # type: ignore[index]
    L.append("### (b) lat-long -> cube map (6 faces as numpy arrays) vs py360convert.e2c")
    L.append("")
    L.append(
        "py360convert: `e2c(img, face_w=W, mode='bilinear', cube_format='list')`, one bilinear "
        "sample per texel, its face geometry and sampling maps cached per size (`lru_cache`), "
        "so each timed call is the cached one its users make. With OpenCV installed "
        "(`opencv-python-headless`) it remaps with `cv2.remap` (fixed-point maps, "
        f"`cv2.setNumThreads`: {cores} and 1); without, with scipy's `map_coordinates` (one "
        "thread). Ours: `EnvMap.resample('cube_gl', W, samples=1).faces`, geometry computed "
        "on every call (`src/envmap/convert/cube_upright.rs`: the side faces' x taps once per "
        "column, their y taps once for four faces and two columns, an f32 blend of the "
        "weights' x and y factors), into a fresh buffer written once (not zeroed first), "
        "the faces handed over as a zero-copy numpy view."
    )
    L.append("")
    rows = []
    for fw, w in cube["widths"].items():  # type: ignore[union-attr]
        tm = w["timings"]
        for name, t in tm.items():
            rows.append(
                [
                    str(fw),
                    name,
                    _ms(t["median_s"]),
                    _spread(t),
                    _bound_cell(t, w["bound_s"]),
                    _tl(t),
                ]
            )
    L.append(
        md_table(
            ["face width", "contender", "median ms", "spread ms", "bound ms (% of time)", "load"],
            rows,
        )
    )
    L.append("")
    lines = []
    for fw, w in cube["widths"].items():  # type: ignore[union-attr]
        rt = w["ratios"]
        lines.append(
            f"face width {fw}: **{_med(rt['cv2_equal_threads']):.2f}x** py360convert + OpenCV at "
            f"{cores} threads each; per core (1 thread each) **{_med(rt['cv2_one_thread']):.2f}x** "
            f"py360convert + OpenCV, **{_med(rt['scipy_one_thread']):.2f}x** py360convert without "
            f"OpenCV; target >= {TARGET_CUBE_RATIO:.0f}x against OpenCV at equal threads: "
            f"{_yes(tg[f'b_{fw}'])}"
        )
    L.append(
        "Speed-ups (medians of the per-round ratios over all groups): " + "; ".join(lines) + "."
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
            s_ = cm["mean_abs_ours"]
            rows.append(
                [
                    str(fw),
                    f"{cm['mad_ours_py360cv2']:.4g} ({cm['mad_ours_py360cv2'] / s_:.2%})",
                    f"{cm['mad_ours_py360scipy']:.4g} ({cm['mad_ours_py360scipy'] / s_:.2%})",
                    f"{cm['mad_lookup_at_py360_points']:.4g} "
                    f"({cm['mad_lookup_at_py360_points'] / s_:.2%})",
                    f"{cm['rel_mad_at_py360_points_u_only']:.1e}",
                    f"{cm['rel_mad_at_py360_points_v_only']:.1e}",
                    f"{s_:.4g}",
                ]
            )
        L.append(
            md_table(
                [
                    "face width",
                    "MAD(ours, py360 + OpenCV)",
                    "MAD(ours, py360 without OpenCV)",
                    "MAD(our lookup at py360's points, py360 without OpenCV)",
                    "rel. MAD there, u-only panorama",
                    "rel. MAD there, v-only panorama",
                    "mean(ours)",
                ],
                rows,
            )
        )
        L.append("")
        L.append(
            "MAD = mean absolute difference over texels and channels; % relative to mean(ours). "
            "The tools sample at different points (py360convert on `linspace(-1, 1, W)`, the "
            "outer samples on the face edges; GL's texel centres half a texel in) and read the "
            "panorama's rows texel-centred where Mitsuba's rule (ours) is align-corners in v; "
            "our lookup at py360convert's own directions, against its exact (scipy) path, "
            "isolates the row rule (the v-only column); OpenCV's fixed-point maps (1/32 "
            "texel) add the difference between the first two columns."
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
    L.append(f"### (c) sphere_uv over {uv['count']:,} {uv['dtype']} unit directions")  # type: ignore[index]
    L.append("")
    rows = []
    for name, t in tm.items():
        rows.append([name, _ms(t["median_s"]), _spread(t), _bound_cell(t, uv["bound_s"]), _tl(t)])  # type: ignore[arg-type]
    L.append(
        md_table(["contender", "median ms", "spread ms", "bound ms (% of time)", "load"], rows)
    )
    L.append("")
    rn, rr = _med(uv["ratio_rounds"]), _med(uv["ratio_rounds_nonorm"])  # type: ignore[arg-type]
    L.append(
        "Ours normalises (and checks finiteness, and uses a cancellation-free form near -Z), so "
        "the like-for-like numpy version normalises too; the one without is numpy's best case "
        "on inputs already unit length. Largest |ours - float64 formula| away from -Z (z > "
        f"-0.99): {uv['max_abs_diff_vs_float64_formula']:.2e}. Per core (ours on 1 thread, "  # type: ignore[index]
        f"numpy's one): **{rn:.2f}x** numpy normalising ({_yes(tg['c_normalising'])} for >= "
        f"{TARGET_UV_RATIO:.0f}x), **{rr:.2f}x** numpy without normalisation "
        f"({_yes(tg['c_no_normalisation'])})."
    )
    L.append("")
    return "\n".join(L)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller workloads (a few seconds)")
    ap.add_argument("--out", type=Path, help="write the section into this markdown file")
    ap.add_argument("--repeats", type=int, help="timed repeats per contender (>= 5)")
    a = ap.parse_args(argv)
    pin_workers()
    cfg = QUICK if a.quick else FULL
    if a.repeats is not None:
        if a.repeats < 5:
            ap.error("--repeats must be >= 5 (a median of fewer is not reported)")
        cfg.repeats = a.repeats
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
