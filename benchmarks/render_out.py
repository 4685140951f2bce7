"""Fresh output arrays or ``out=`` reuse for the renderer: what a frame's allocation costs.

    .venv/bin/python benchmarks/render_out.py [--size 1024] [--repeats 15]

A size² frame of the unit mirror sphere, ``spheremap.render(method="spheremap-pixel")``,
with a 512² sphere map built for the view from the embedded courtyard panorama
(``spheremap.latlong_to_spheremap``). Two contenders, interleaved per round after one
warm-up call each, medians of the repeats (this machine is small and shared):

- fresh: each call returns newly allocated arrays (``calloc``: fresh pages from the kernel,
  zeroed when first written, plus their ``munmap`` when the previous frame is dropped,
  which happens inside the timed call because the result replaces the previous one);
- out=: each call writes into the arrays of the previous frame (``out=`` the dict it
  returned).

Both are timed from Python (the whole call) and by the core (``time_s``: the render itself,
allocation included for fresh outputs). The decision and the figures are written beside
``Frame::zeros`` in ``src/render/frame.rs``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from _common import fmt_load, load_average, machine, pin_workers

import spheremap
from spheremap import environments

CAM = {"origin": (0.0, 0.0, 4.0), "target": (0.0, 0.0, 0.0), "up": (0.0, 1.0, 0.0), "fov": 40.0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=1024, help="frame width = height (default 1024)")
    ap.add_argument("--repeats", type=int, default=15, help="timed rounds (>= 5)")
    a = ap.parse_args(argv)
    if a.repeats < 5:
        ap.error("--repeats must be >= 5 (a median of fewer is not reported)")
    pin_workers()
    env = environments.embedded("courtyard").image
    view = np.array(spheremap.camera_frame(CAM["origin"], CAM["target"], CAM["up"]))
    smap = spheremap.latlong_to_spheremap(env, 512, samples=4, view=view)
    kw = {**CAM, "width": a.size, "height": a.size, "method": "spheremap-pixel", "smap": smap}
    load0 = load_average()
    frame = spheremap.render(env, **kw)  # warm-up, and the arrays `out=` reuses
    reused = spheremap.render(env, **kw, out=frame)
    wall: dict[str, list[float]] = {"fresh": [], "out=": []}
    core: dict[str, list[float]] = {"fresh": [], "out=": []}
    for r in range(a.repeats):
        for name in ("fresh", "out=") if r % 2 == 0 else ("out=", "fresh"):
            t0 = time.perf_counter()
            if name == "fresh":
                frame = spheremap.render(env, **kw)  # drops the previous fresh frame
                res = frame
            else:
                res = spheremap.render(env, **kw, out=reused)
            wall[name].append(time.perf_counter() - t0)
            core[name].append(res["time_s"])
    for k in ("color", "mask", "coverage", "normals", "depth"):
        assert np.array_equal(frame[k], reused[k]), k  # the same frame either way
    print(f"{a.size}² spheremap-pixel frame, 512² map, {a.repeats} interleaved rounds")
    print(f"machine: {machine()}")
    print(f"load average: {fmt_load(load0)} -> {fmt_load(load_average())}")
    for name in wall:
        w, c = statistics.median(wall[name]), statistics.median(core[name])
        print(
            f"{name:6s} call median {w * 1e3:6.2f} ms (min {min(wall[name]) * 1e3:.2f}, "
            f"max {max(wall[name]) * 1e3:.2f}); core time_s median {c * 1e3:6.2f} ms"
        )
    ratio = statistics.median(wall["fresh"]) / statistics.median(wall["out="])
    print(f"fresh / out= (call medians): {ratio:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
