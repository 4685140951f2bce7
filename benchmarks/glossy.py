"""Prefiltered maps for rough and diffuse materials (issue 13): their build times, and speed
against error against Mitsuba, map build included.

    .venv/bin/python benchmarks/glossy.py [--repeats 5] [--frames 128,512] [--out BENCHMARKS.md]

(a) Build times on the courtyard (1024x512), the contenders interleaved in each round, medians
of ``repeats``: the full GGX chain of a 512² sphere map (6 levels by roughness, sizes 512 ..
16, ``spheremap.prefilter_chain``: level 0 the mirror map at 4x4 box samples per texel, levels
1-5 64 FIS samples per texel), one direction-space level at 512² and 256² (GGX 0.2), the
ball map of 64² (``form="ball"``: each texel the true lobe of its own normal and the map's
view, ``src/envmap/prefilter/ball.rs``), the texel-space blur of a 512² map, an irradiance
map (64², 1024 samples), SH9's projection, the full-size prefilter source (the 512²
equal-area octahedral map of the panorama, which the chain reads; a lone lobe's is smaller,
``Source::for_lobe``) by the fused kernel and by the generic resampler, and the 512² level
again by the generic path (its source by the generic resampler, one direction at a time;
``SPHEREMAP_GENERIC_KERNELS=1``, set untimed before each call).

(b) Speed against error on the library's glossy spheres: Mitsuba at 1..256 spp (one seeded
pass, its render's wall time, median of 3 after a warm-up) against the direction-space
prefiltered map at sizes 16..256 and 64 or 1024 FIS samples per direction, and for the rough
spheres the ball map at sizes 16..128 and 64 or 256 samples per texel (build + a render
at one ray per pixel, medians of 3), each one's RMSE against a converged Mitsuba reference on
the object's interior with the reference's own noise taken out. At the library's 128² frames
the reference is the committed one (1024 spp); at larger frames it is rendered here (64 spp x
16 seeded passes). The speed-up at equal error models Mitsuba's error as noise (``mse =
A/spp``) and its time as ``t0 + c·spp``, both fitted to its rows
(:func:`spheremap.study.glossy.speedup_at_equal_error`); the table gives, per scene, the
fastest map configuration and the largest speed-up.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from collections.abc import Callable
from pathlib import Path

from _common import (
    build_note,
    command_line,
    fmt_load,
    load_average,
    machine,
    md_table,
    now,
    report_header,
    time_interleaved,
    versions,
    write_section,
)

from spheremap import _core, panoramas
from spheremap.mitsuba import cache
from spheremap.mitsuba.scene import render_ground_truth, with_samples
from spheremap.scene.prefilter import albedo_curve
from spheremap.study import glossy

SCENES = ("diffuse_sphere", "glossy_ggx005", "glossy_ggx02_sun", "glossy_ggx05")
CHAIN_TARGET_S = 1.0


GENERIC = "SPHEREMAP_GENERIC_KERNELS"
SOURCE_FUSED = "prefilter source 512² (equal-area octahedral, 2x2), fused kernel"
SOURCE_GENERIC = "prefilter source 512², generic resampler"
LEVEL = "one level 512² (GGX 0.2)"
BALL = "ball map 64² (GGX 0.2, the true lobe per texel), 64 samples"
LEVEL_GENERIC = "one level 512² (GGX 0.2), generic path (SPHEREMAP_GENERIC_KERNELS=1)"


def _generic(on: bool) -> Callable[[], None]:
    """A setup hook: the resampler's generic path on or off (the same values either way,
    ``src/envmap/convert/resample.rs::fused_kernels``)."""

    def set_() -> None:
        if on:
            os.environ[GENERIC] = "1"
        else:
            os.environ.pop(GENERIC, None)

    return set_


def build_times(repeats: int) -> dict[str, object]:
    env = panoramas.embedded("courtyard").image
    rough = {"type": "roughconductor", "alpha": 0.2}
    plain = _core.latlong_to_spheremap(env, 512, samples=4)
    # The material's albedo curve, kept per material as the scenes' renders keep it.
    curve = albedo_curve("ggx", 0.2)
    timings: dict[str, list[float]] = {}

    def own(name, f):
        def g() -> None:
            timings.setdefault(name, []).append(f())

        return g

    contenders = {
        "GGX chain, 6 levels, 512²": own(
            "GGX chain, 6 levels, 512²", lambda: _core.prefilter_chain(env, size=512, levels=6)[2]
        ),
        LEVEL: own(
            LEVEL,
            lambda: _core.prefilter_map(env, material=rough, size=512)[1],
        ),
        "one level 256² (GGX 0.2)": own(
            "one level 256² (GGX 0.2)",
            lambda: _core.prefilter_map(env, material=rough, size=256)[1],
        ),
        BALL: own(
            BALL,
            lambda: _core.prefilter_map(env, material=rough, size=64, form="ball", albedo=curve)[1],
        ),
        "texel-space blur of a 512² map": lambda: _core.texel_blur(plain, 12.0),
        "irradiance map 64², 1024 samples": own(
            "irradiance map 64², 1024 samples",
            lambda: _core.prefilter_map(
                env,
                material={"type": "diffuse", "color": [1, 1, 1]},
                size=64,
                prefilter_samples=1024,
            )[1],
        ),
        "SH9 projection (27 numbers)": lambda: _core.sh9_project(env),
    }
    # The prefilters' source (src/envmap/prefilter/source.rs): the 512² equal-area octahedral
    # map at 2x2 samples, by the fused kernel and by the generic resampler (the same values,
    # SPHEREMAP_GENERIC_KERNELS=1, set untimed before each call).
    latlong = _core.EnvMap("latlong_mitsuba", [env])
    source = lambda: latlong.resample("octahedral_equal_area", 512, samples=2)  # noqa: E731
    paths = {SOURCE_FUSED: False, SOURCE_GENERIC: True}
    contenders.update({name: source for name in paths})
    # One level again through the generic path: the generic source and one direction at a
    # time, which the batched evaluation replaces (src/envmap/prefilter/lanes.rs; the same
    # values).
    contenders[LEVEL_GENERIC] = own(
        LEVEL_GENERIC, lambda: _core.prefilter_map(env, material=rough, size=512)[1]
    )
    paths[LEVEL_GENERIC] = True
    # Every contender sets the path it runs on (the others: the default, batched one).
    setup = {name: _generic(paths.get(name, False)) for name in contenders}
    try:
        t = time_interleaved(contenders, repeats, setup=setup)
    finally:
        os.environ.pop(GENERIC, None)
    rows = []
    for name, tm in t.items():
        core = timings.get(name)
        rows.append(
            {
                "name": name,
                "call_s": tm.median,
                "spread": tm.spread,
                # the core's own time (the call minus Python's conversions), warm-up excluded
                "core_s": statistics.median(core[1:]) if core else None,
            }
        )
    return {"rows": rows}


def speed_study(frames: tuple[int, ...]) -> list[dict[str, object]]:
    out: list[dict[str, object]] = []
    for frame in frames:
        for name in SCENES:
            ref = cache.load_reference(name)
            scene = ref.scene
            if frame == scene.camera.width:
                image = ref.image
                m = ref.manifest
                var = ref.variance / (m["spp"] * m["passes"])
                how = "committed reference, 64 spp x 16 passes"
            else:
                scene = scene.with_camera(width=frame, height=frame)
                print(f"{name} {frame}²: rendering the reference ...", file=sys.stderr)
                gt = render_ground_truth(with_samples(scene, 64, seed=11, passes=16))
                image, var = gt.image, gt.variance / (gt.spp * gt.passes)
                how = "rendered here, 64 spp x 16 passes"
            print(f"{name} {frame}²: timing ...", file=sys.stderr)
            rows = glossy.speed_rows(
                scene,
                image,
                var,
                name=name,
                sizes=(16, 32, 64, 128, 256),
                samples=(64, 1024),
            )
            if scene.material.is_rough:
                # The ball form (the true lobe per texel): slower per sample than the
                # batched split sum, so smaller maps and fewer samples.
                rows += glossy.speed_rows(
                    scene,
                    image,
                    var,
                    name=name,
                    spps=(),
                    sizes=(16, 32, 64, 128),
                    samples=(64, 256),
                    forms=("ball",),
                )
            equal = glossy.speedup_at_equal_error(rows)
            out.append(
                {
                    "scene": name,
                    "frame": frame,
                    "reference": how,
                    "rows": rows,
                    "equal": equal,
                    "material": scene.material.label(),
                }
            )
    return out


def render_markdown(res: dict[str, object], command: str) -> str:
    L = report_header(
        "## Glossy and diffuse: prefiltered maps against Mitsuba",
        command,
        res,
        {
            "method": (
                f"(a) median of {res['repeats']} interleaved repeats after 1 warm-up; "
                "(b) medians of 3 after a warm-up, see the script's docstring"
            ),
        },
    )
    b = res["build"]["rows"]  # type: ignore[index]
    chain = next(r for r in b if r["name"].startswith("GGX chain"))
    fused = next(r for r in b if r["name"] == SOURCE_FUSED)
    gen = next(r for r in b if r["name"] == SOURCE_GENERIC)
    lv = next(r for r in b if r["name"] == LEVEL)
    lg = next(r for r in b if r["name"] == LEVEL_GENERIC)
    L += [
        "### (a) Build times (courtyard 1024x512)",
        "",
        md_table(
            ["what", "whole call ms", "core ms", "spread s"],
            [
                [
                    r["name"],
                    f"{r['call_s'] * 1e3:.1f}",
                    "-" if r["core_s"] is None else f"{r['core_s'] * 1e3:.1f}",
                    r["spread"],
                ]
                for r in b
            ],
        ),
        "",
        f"Target: the full GGX chain of a 512² sphere map in under {CHAIN_TARGET_S:.0f} s: "
        f"**{'yes' if chain['call_s'] < CHAIN_TARGET_S else 'NO'}** "
        f"({chain['call_s']:.3f} s, median).",
        "",
        f"The prefilters' source by the fused kernel: {gen['call_s'] / fused['call_s']:.2f}x "
        "the generic resampler's speed, the same values (pinned bit for bit by "
        "`src/envmap/convert/latlong_to_square.rs`'s test and `tests/test_envmap.py`). "
        "One level (from its own source, sized for its lobe: `Source::for_lobe`) by the "
        "fused kernel and the batched evaluation: "
        f"{lg['call_s'] / lv['call_s']:.2f}x the speed of the generic path (the generic "
        "source, one direction at a time), the same values "
        "(`src/envmap/prefilter/lanes.rs`'s and `mod.rs`'s tests, `tests/test_prefilter.py`).",
        "",
        "### (b) Speed against error, map build included",
        "",
    ]
    summary = []
    for st in res["speed"]:  # type: ignore[union-attr]
        rows, equal = st["rows"], st["equal"]
        L += [
            f"**{st['scene']}** ({st['material']}), {st['frame']}² frame, reference: "
            f"{st['reference']}",
            "",
            md_table(
                [
                    "contender",
                    "time s",
                    "RMSE (noise removed)",
                    "Mitsuba spp at equal error",
                    "Mitsuba s at equal error",
                    "speed-up",
                ],
                [
                    [
                        f"Mitsuba {r['spp']} spp",
                        f"{r['time_s']:.3f}",
                        f"{r['excess_rmse']:.4g}",
                        "",
                        "",
                        "",
                    ]
                    for r in rows
                    if r["method"] == "mitsuba"
                ]
                + [
                    [
                        _label(r),
                        f"{r['time_s']:.3f}",
                        f"{r['excess_rmse']:.4g}",
                        f"{r['mitsuba_spp_equal']:.0f}"
                        + (" (extrapolated)" if r["extrapolated"] else ""),
                        f"{r['mitsuba_time_equal_s']:.2f}",
                        f"**{r['speedup']:.1f}x**",
                    ]
                    for r in equal
                ],
            ),
            "",
        ]
        if equal:
            best = max(equal, key=lambda r: r["speedup"])
            summary.append(
                [
                    st["scene"],
                    f"{st['frame']}²",
                    _label(best),
                    f"{best['excess_rmse']:.3g}",
                    f"{best['speedup']:.1f}x",
                    "yes" if best["speedup"] >= 100 else "no",
                ]
            )
    L += [
        "Summary: the largest speed-up at equal error per scene and frame (aim: >= 100x):",
        "",
        md_table(["scene", "frame", "map", "its RMSE", "speed-up", ">= 100x"], summary),
        "",
        "Mitsuba's time grows with the frame's pixels, the map's build does not: the speed-up "
        "grows with the frame. Where the split sum's own error is large (GGX 0.5: the lobe's "
        "stretch at grazing view), Mitsuba reaches it at a few spp and the split-sum map is "
        'not faster. The ball maps (`prefilter = "ball"`, `src/envmap/prefilter/ball.rs`) '
        "hold each texel's true lobe for its own normal and the map's view instead, at a "
        "higher cost per sample (the samples are drawn per orbit of up to eight texels of "
        "the same μ, and read per texel).",
        "",
        "- load average start -> end: "
        f"{fmt_load(res['load_start'])} -> {fmt_load(res['load_end'])}",  # type: ignore[arg-type]
    ]
    return "\n".join(L) + "\n"


def _label(r: dict[str, object]) -> str:
    """A map row's contender: its form (the split sum's ``direction`` unnamed), size and
    samples per direction."""
    form = "" if r.get("form", "direction") == "direction" else f"{r['form']} "
    return f"{form}map {r['size']}², {r['prefilter_samples']} samples"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats of (a) (>= 5)")
    ap.add_argument("--frames", default="128,512", help="frame sizes of (b), comma-separated")
    ap.add_argument("--out", type=Path, help="write the section into this markdown file")
    a = ap.parse_args(argv)
    if a.repeats < 5:
        ap.error("--repeats must be >= 5 (a median of fewer is not reported)")
    frames = tuple(int(x) for x in a.frames.split(","))
    res: dict[str, object] = {
        "date": now(),
        "machine": machine(),
        "versions": versions(),
        "load_start": load_average(),
        "repeats": a.repeats,
    }
    res["build"] = build_times(a.repeats)
    res["speed"] = speed_study(frames)
    res["load_end"] = load_average()
    res["build_note"] = build_note(res["versions"]["core build"])  # type: ignore[index]
    md = render_markdown(res, command_line())
    print(md)
    if a.out:
        write_section(a.out, "glossy", md)
        print(f"wrote the glossy section of {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
