"""Speed of the reflection renderer (issue 4, issue 15), side by side in one run.

    .venv/bin/python benchmarks/render_speed.py [--size 1024] [--repeats 7] [--out BENCHMARKS.md]

Contenders, each the median of the repeats after one warm-up call, interleaved per round, all
on every core (the core's pool; Dr.Jit's thread pool, which Mitsuba's LLVM variant uses, is
all cores by default: the same count):

- ours, judged: the 1024² sphere map made for the view (today's 4x4 box build, and the
  footprint build) **plus** ``spheremap.render(method="spheremap-pixel")`` of a mirror
  sphere, size² pixels, one ray per pixel centre: what a frame costs when the view changes.
  Included: the input checks, every ray, colour + mask/coverage/normals/depth, fresh numpy
  outputs (not the previous frame's, ``out=``).
- ours, the render alone with the map prebuilt (not judged: a map reused across frames).
- ours, like for like: ``method="exact"`` (R looked up in the panorama, what Mitsuba
  computes), against
- Mitsuba 3, the same scene (perspective camera, envmap, conductor sphere, ``path`` with
  ``max_depth = 2``, 1 spp at pixel centres, box filter), variant as chosen by
  ``spheremap.mitsuba.variant``. Included: ``mi.render``, ``dr.eval`` and ``dr.sync_thread``
  and the copy of the film into numpy; excluded: ``mi.load_dict`` (the scene load), and the
  first render's JIT (the warm-up call).
- merely writing the frame: ``spheremap.write_exr`` of the size² x 3 float32 colour.

Beside each: its physical bound, the bytes it reads and writes (the panorama once, the map,
the frame's outputs) at the copy bandwidth measured in the same run.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import tempfile
from pathlib import Path

import numpy as np
from _common import (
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
from spheremap.mitsuba import variant as reference

TARGET_VS_MITSUBA = 3.0
TARGET_VS_WRITE = 10.0
CAM = {"origin": (0.0, 0.3, 3.2), "target": (0.0, 0.0, 0.0), "up": (0.0, 1.0, 0.0), "fov": 45.0}
#: The sphere map's size (texels a side).
MAP = 1024


def _mitsuba_scene(env: np.ndarray, size: int):
    mi = reference.mitsuba()
    return mi, mi.load_dict(
        {
            "type": "scene",
            "integrator": {"type": "path", "max_depth": 2},
            "sensor": {
                "type": "perspective",
                "fov": CAM["fov"],
                "fov_axis": "x",
                "to_world": mi.ScalarTransform4f().look_at(
                    origin=list(CAM["origin"]), target=list(CAM["target"]), up=list(CAM["up"])
                ),
                "film": {
                    "type": "hdrfilm",
                    "width": size,
                    "height": size,
                    "rfilter": {"type": "box"},
                    "pixel_format": "rgb",
                },
                "sampler": {"type": "stratified", "sample_count": 1, "jitter": False},
            },
            "env": {"type": "envmap", "bitmap": mi.Bitmap(env)},
            "sphere": {
                "type": "sphere",
                "center": [0, 0, 0],
                "radius": 1.0,
                "bsdf": {"type": "conductor"},
            },
        }
    )


def run(size: int, repeats: int) -> dict[str, object]:
    env = panoramas.embedded("courtyard").image
    res: dict[str, object] = {
        "date": now(),
        "machine": machine(),
        "versions": versions(),
        "load_start": load_average(),
        "size": size,
        "repeats": repeats,
        "env_shape": env.shape,
    }
    bw = memory_bandwidth()
    res["bandwidth"] = bw
    view = spheremap.camera_frame(CAM["origin"], CAM["target"], CAM["up"])
    smap = spheremap.latlong_to_spheremap(env, MAP, 4, view=view)
    kw = {**CAM, "width": size, "height": size}
    mi, scene = _mitsuba_scene(env, size)
    dr = importlib.import_module("drjit")
    frame = spheremap.render(env, method="spheremap-pixel", smap=smap, **kw)
    tmp = Path(tempfile.mkdtemp()) / "frame.exr"

    def mitsuba() -> np.ndarray:
        t = mi.render(scene, spp=1)
        dr.eval(t)
        dr.sync_thread()
        return np.array(t)

    def with_build(samples: object) -> None:
        m = spheremap.latlong_to_spheremap(env, MAP, samples, view=view)
        spheremap.render(env, method="spheremap-pixel", smap=m, **kw)

    variant = reference.choose_variant()
    names = {
        "box": f"ours: {MAP}² map (4x4 box build) + spheremap-pixel render",
        "fp": f"ours: {MAP}² map (footprint build) + spheremap-pixel render",
        "render": "ours: spheremap-pixel render, map prebuilt (not judged)",
        "exact": "ours: exact render (like for like)",
        "mitsuba": f"Mitsuba {variant} 1 spp",
        "write": "write_exr of the frame",
    }
    t = time_interleaved(
        {
            names["box"]: lambda: with_build(4),
            names["fp"]: lambda: with_build("footprint"),
            names["render"]: lambda: spheremap.render(
                env, method="spheremap-pixel", smap=smap, **kw
            ),
            names["exact"]: lambda: spheremap.render(env, method="exact", **kw),
            names["mitsuba"]: mitsuba,
            names["write"]: lambda: spheremap.write_exr(tmp, frame["color"]),
        },
        repeats,
    )
    tmp.unlink(missing_ok=True)
    tmp.parent.rmdir()
    # The mirror must agree with Mitsuba's (a benchmark of a wrong render would mean nothing).
    ex = spheremap.render(env, method="exact", **kw)["color"]
    ref = mitsuba()[..., :3]
    res["exact_vs_mitsuba_median_abs"] = float(np.median(np.abs(ex - ref)))
    res["variant"] = variant
    res["names"] = names
    res["timings"] = {k: {"median_s": v.median, "spread": v.spread} for k, v in t.items()}

    def rounds(a: str, b: str) -> float:
        return float(np.median([y / x for x, y in zip(t[a].times, t[b].times, strict=True)]))

    res["ratios"] = {
        "mitsuba_vs_box": rounds(names["box"], names["mitsuba"]),
        "mitsuba_vs_fp": rounds(names["fp"], names["mitsuba"]),
        "mitsuba_vs_exact": rounds(names["exact"], names["mitsuba"]),
        "mitsuba_vs_render": rounds(names["render"], names["mitsuba"]),
        "render_vs_write": rounds(names["write"], names["render"]),
    }
    px = size * size
    outputs = px * (12 + 1 + 4 + 12 + 4)  # colour, mask, coverage, normals, depth
    m_bytes = MAP * MAP * 3 * 4
    res["bytes"] = {
        names["box"]: env.nbytes + 2 * m_bytes + outputs,
        names["fp"]: env.nbytes + 2 * m_bytes + outputs,
        names["render"]: m_bytes + outputs,
        names["exact"]: env.nbytes + outputs,
        names["mitsuba"]: env.nbytes + px * 4 * 4,
        names["write"]: px * 12 + px * 6,
    }
    res["bound_s"] = {k: bound_s(v, bw) for k, v in res["bytes"].items()}  # type: ignore[union-attr]
    res["load_end"] = load_average()
    res["build_note"] = build_note(res["versions"]["core build"])  # type: ignore[index]
    return res


def render_markdown(res: dict[str, object], command: str) -> str:
    tm = res["timings"]  # type: ignore[assignment]
    rt = res["ratios"]  # type: ignore[assignment]
    bw = res["bandwidth"]
    L = report_header(
        f"## Reflection renderer speed ({res['size']}² mirror sphere)",
        command,
        res,
        {
            "method": (
                f"median of {res['repeats']} repeats after 1 warm-up call, contenders "
                "interleaved in each round, all on every core; ratios are medians of the "
                "per-round ratios; spread = fastest-slowest repeat"
            ),
            "scene": (
                f"camera {CAM}, unit mirror sphere, courtyard panorama "
                f"{res['env_shape'][1]}x{res['env_shape'][0]}, sphere map {MAP}² made for the view"  # type: ignore[index]
            ),
            "Mitsuba": (
                f"variant {res['variant']}; timed: mi.render + dr.eval + dr.sync_thread + copy "
                "to numpy; not timed: mi.load_dict (scene load) and the first render's JIT"
            ),
            "ours": (
                "spheremap.render from Python: input checks, all rays, colour + "
                "mask/coverage/normals/depth, fresh numpy outputs; the judged rows include "
                "building the map for the view"
            ),
            "memory bandwidth (measured)": (
                f"{bw['gb_s']:.1f} GB/s (numpy copy, {bw['threads']} threads, read + written); "  # type: ignore[index]
                "bound = each row's bytes read + written at it"
            ),
            "sanity": (
                f"median |exact - Mitsuba| over the frame {res['exact_vs_mitsuba_median_abs']:.2g}"
            ),
        },
    )
    bounds = res["bound_s"]  # type: ignore[assignment]
    rows = [
        [
            n,
            f"{tm[n]['median_s'] * 1e3:.1f}",  # type: ignore[index]
            tm[n]["spread"],  # type: ignore[index]
            f"{bounds[n] * 1e3:.1f} ({bounds[n] / tm[n]['median_s']:.0%})",  # type: ignore[index]
        ]
        for n in tm  # type: ignore[union-attr]
    ]
    L += [md_table(["contender", "median ms", "spread s", "bound ms (% of time)"], rows), ""]
    vs = rt["mitsuba_vs_box"]  # type: ignore[index]
    L += [
        f"- judged, the frame with its map build (4x4 box): Mitsuba / ours = **{vs:.2f}x** "
        f"(target >= {TARGET_VS_MITSUBA:.0f}x: {'met' if vs >= TARGET_VS_MITSUBA else 'NOT met'}); "
        f"with the footprint build **{rt['mitsuba_vs_fp']:.2f}x**",  # type: ignore[index]
        f"- like for like, exact against exact: Mitsuba / ours = **{rt['mitsuba_vs_exact']:.2f}x**",  # type: ignore[index]
        f"- the render alone, map prebuilt (not judged): **{rt['mitsuba_vs_render']:.2f}x**",  # type: ignore[index]
        f"- the render alone vs writing the image once: **{rt['render_vs_write']:.2f}x** its time "  # type: ignore[index]
        f"(target <= {TARGET_VS_WRITE:.0f}x: "
        f"{'met' if rt['render_vs_write'] <= TARGET_VS_WRITE else 'NOT met'})",  # type: ignore[index]
        "- load average start -> end: "
        f"{fmt_load(res['load_start'])} -> {fmt_load(res['load_end'])}",  # type: ignore[arg-type]
    ]
    return "\n".join(L) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=1024, help="frame width = height (default 1024)")
    ap.add_argument("--repeats", type=int, default=7, help="timed repeats (>= 5)")
    ap.add_argument("--out", type=Path, help="write the section into this markdown file")
    a = ap.parse_args(argv)
    pin_workers()
    if a.repeats < 5:
        ap.error("--repeats must be >= 5 (a median of fewer is not reported)")
    if a.size < 16:
        ap.error("--size must be >= 16")
    md = render_markdown(run(a.size, a.repeats), command_line())
    print(md)
    if a.out:
        write_section(a.out, "render-speed", md)
        print(f"wrote the render-speed section of {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
