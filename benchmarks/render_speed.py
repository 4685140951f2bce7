"""Speed of the reflection renderer (issue 4), side by side in one run.

    .venv/bin/python benchmarks/render_speed.py [--size 1024] [--repeats 7] [--out BENCHMARKS.md]

Three contenders, each the median of the repeats after one warm-up call, interleaved per round:

- ours: ``spheremap.render(method="spheremap-pixel")`` of a mirror sphere, size² pixels, one
  ray per pixel centre, with a 1024² sphere map made for the view. Included: the input checks
  (shapes, and every value of the env and the map checked finite: once per call, by the
  binding, which hands the core the checked images), every ray, the colour and the
  mask/coverage/normals/depth outputs, their numpy arrays, fresh for each frame (newly
  mapped and page-faulted; ``src/render/frame.rs``'s ``Frame::zeros`` says why). Excluded:
  making the sphere map.
- ours into the previous frame's arrays: the same call with ``out=`` the dict the previous
  call returned (numpy's ``out=`` convention; ``benchmarks/render_out.py`` measures it on
  its own). Reported, not judged.
- Mitsuba 3, the same scene (perspective camera, envmap, conductor sphere, ``path`` with
  ``max_depth = 2``, 1 spp at pixel centres, box filter), variant as chosen by
  ``spheremap.reference`` (named in the output). Included: ``mi.render``, ``dr.eval`` and
  ``dr.sync_thread`` and the copy of the film into numpy; excluded: ``mi.load_dict`` (the
  scene load), and the first render's JIT (the warm-up call).
- merely writing the frame: ``spheremap.write_exr`` of the size² x 3 float32 colour to a
  temporary file (atomic write: temp file + rename).

Targets: ours >= 3x faster than Mitsuba, and within 10x of the image write.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import tempfile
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
    view = spheremap.camera_frame(CAM["origin"], CAM["target"], CAM["up"])
    smap = spheremap.latlong_to_spheremap(env, 1024, 2, view=view)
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

    core_times: list[float] = []

    def ours() -> None:
        core_times.append(
            spheremap.render(env, method="spheremap-pixel", smap=smap, **kw)["time_s"]
        )

    reused = spheremap.render(env, method="spheremap-pixel", smap=smap, **kw)

    def ours_out() -> None:
        spheremap.render(env, method="spheremap-pixel", smap=smap, **kw, out=reused)

    t = time_interleaved(
        {
            "ours: spheremap-pixel": ours,
            f"Mitsuba {reference.choose_variant()} 1 spp": mitsuba,
            "write_exr of the frame": lambda: spheremap.write_exr(tmp, frame["color"]),
            "ours, out= the previous frame (not judged)": ours_out,
        },
        repeats,
    )
    tmp.unlink(missing_ok=True)
    tmp.parent.rmdir()
    # The mirror must agree with Mitsuba's (a benchmark of a wrong render would mean nothing).
    ex = spheremap.render(env, method="exact", **kw)["color"]
    ref = mitsuba()[..., :3]
    res["exact_vs_mitsuba_median_abs"] = float(np.median(np.abs(ex - ref)))
    res["variant"] = reference.choose_variant()
    res["timings"] = {k: {"median_s": v.median, "spread": v.spread} for k, v in t.items()}
    res["core_time_s_median"] = float(np.median(core_times[1:])) if len(core_times) > 1 else None
    res["load_end"] = load_average()
    res["build_note"] = build_note(res["versions"]["core build"])  # type: ignore[index]
    return res


def render_markdown(res: dict[str, object], command: str) -> str:
    tm = res["timings"]  # type: ignore[assignment]
    names = list(tm)  # type: ignore[arg-type]
    ours, mit, wr = (tm[n]["median_s"] for n in names[:3])  # type: ignore[index]
    vs_m, vs_w = mit / ours, ours / wr
    L = report_header(
        f"## Reflection renderer speed ({res['size']}² mirror sphere)",
        command,
        res,
        {
            "method": (
                f"median of {res['repeats']} repeats after 1 warm-up call, contenders "
                "interleaved in each round; spread = fastest-slowest repeat"
            ),
            "scene": (
                f"camera {CAM}, unit mirror sphere, courtyard panorama "
                f"{res['env_shape'][1]}x{res['env_shape'][0]}, sphere map 1024² made for the view"
            ),
            "Mitsuba": (
                f"variant {res['variant']}; timed: mi.render + dr.eval + dr.sync_thread + copy "
                "to numpy; not timed: mi.load_dict (scene load) and the first render's JIT"
            ),
            "ours": (
                "spheremap.render(method='spheremap-pixel'), timed from Python: input checks, "
                "all rays, colour + mask/coverage/normals/depth, fresh numpy outputs; the "
                "core's own "
                f"time_s median {res['core_time_s_median'] * 1e3:.1f} ms"
            ),
            "sanity": (
                f"median |exact - Mitsuba| over the frame {res['exact_vs_mitsuba_median_abs']:.2g}"
            ),
        },
    )
    rows = [[n, f"{tm[n]['median_s'] * 1e3:.1f}", tm[n]["spread"]] for n in names]  # type: ignore[index]
    L += [md_table(["contender", "median ms", "spread s"], rows), ""]
    L += [
        f"- ours vs Mitsuba: **{vs_m:.1f}x faster** (target >= {TARGET_VS_MITSUBA:.0f}x: "
        f"{'met' if vs_m >= TARGET_VS_MITSUBA else 'NOT met'})",
        f"- ours vs writing the image once: **{vs_w:.2f}x** its time (target <= "
        f"{TARGET_VS_WRITE:.0f}x: {'met' if vs_w <= TARGET_VS_WRITE else 'NOT met'})",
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
