"""The command line: ``spheremap report [--out DIR] [--env NAME|FILE] ...``,
``diagnostics [--size N] [--kind K]...``, ``convert IN OUT --to KIND --size N``,
``render SCENE --out FILE.exr [--renderer core|mitsuba|gl] [--method M]``,
``reference SCENE --out REF.exr`` (Mitsuba's render, mask, standard error and camera.json),
``compare TEST REF [--mask M] [--flip-rows] [--max METRIC=VALUE ...] [--error-map F]
[--flip-map F]`` (exit 0: the bounds hold, 1: one fails, 2: bad input),
``decompose [SCENE...] [--gl]`` (rough and diffuse scenes take the glossy chain,
:mod:`spheremap.study.glossy`), ``advise SCENE --max METRIC=VALUE``,
``sweep SPEC --out DIR [--scheduler local:N|ADDRESS]``, ``matcap SCENE --out M.exr
[--route prefilter|exact|mitsuba]`` (a lit sphere of the scene's material for its view) and
``references [--scene NAME]...``; ``spheremap --version``.

A SCENE is a library scene's name (``spheremap.scene.library``) or a scene file of the user's
own (a ``.toml`` path). Output files take the format their extension names (``.exr``, ``.png``);
another extension is refused.

Bad input (an unknown environment, a malformed size list, a non-positive count) ends with
exit status 2 and a one-line message on stderr, like argparse's own usage errors.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NoReturn

from spheremap import __version__, panoramas
from spheremap.report.main import DEFAULT_SIZES, REPORT_IMAGE, ReportConfig, parse_sizes

USAGE_ERROR = 2
RUNTIME_ERROR = 1
#: ``compare``: a ``--max`` bound does not hold.
BOUND_FAILED = 1


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line: ``prog: error: message (see --help)``."""

    def error(self, message: str) -> NoReturn:
        self.exit(USAGE_ERROR, f"{self.prog}: error: {message} (see --help)\n")


def _sizes(text: str) -> tuple[int, ...]:
    try:
        return parse_sizes(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _bounded_int(lo: int, hi: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not lo <= n <= hi:
            raise argparse.ArgumentTypeError(f"{n} is out of range {lo}..{hi}")
        return n

    parse.__name__ = "integer"
    return parse


def _samples_per_texel(text: str) -> int | str:
    """``convert --samples``: an integer k (k x k samples a texel) or ``footprint``."""
    if text == "footprint":
        return text
    try:
        return _bounded_int(1, 64)(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is neither an integer in 1..64 nor 'footprint'"
        ) from None


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="spheremap",
        description="How wrong is the sphere-map approximation, and how fast? "
        "Measured against Mitsuba 3.",
    )
    parser.add_argument("--version", action="version", version=f"spheremap {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    rep = sub.add_parser(
        "report",
        help="sweep sphere-map sizes on the default scene and write an HTML report",
        description="Render a mirror sphere with Mitsuba (the reference), the exact Rust "
        "render and sphere maps of several sizes; write index.html, results.json, "
        "results.csv and overview.png.",
    )
    rep.add_argument("--out", type=Path, default=Path("report"), help="output folder (report)")
    rep.add_argument(
        "--env",
        default=panoramas.DEFAULT,
        help=f"embedded panorama ({', '.join(panoramas.EMBEDDED)}) or a lat-long image "
        f"file (default {panoramas.DEFAULT})",
    )
    rep.add_argument(
        "--sizes",
        type=_sizes,
        default=DEFAULT_SIZES,
        help=f"comma-separated sphere-map sizes (default {','.join(map(str, DEFAULT_SIZES))})",
    )
    rep.add_argument("--width", type=_bounded_int(1, 16384), default=REPORT_IMAGE)
    rep.add_argument("--height", type=_bounded_int(1, 16384), default=REPORT_IMAGE)
    rep.add_argument(
        "--samples",
        type=_bounded_int(1, 64),
        default=4,
        help="samples per texel side when building a map (default 4: 4x4)",
    )
    rep.add_argument(
        "--repeats",
        type=_bounded_int(1, 1000),
        default=5,
        help="timed runs per measurement; the median is reported (default 5)",
    )
    rep.add_argument(
        "--reference",
        choices=("mitsuba", "exact"),
        default="mitsuba",
        help="ground truth: Mitsuba (default) or the Rust exact render (no Mitsuba needed)",
    )
    rep.add_argument(
        "--sweep",
        choices=("default", "quick", "none"),
        default="default",
        help="the speed-against-error sweep: default (what make report runs), quick, none",
    )
    rep.add_argument(
        "--glossy",
        choices=("default", "quick", "none"),
        default="default",
        help="the glossy study: the rough and diffuse library scenes' error by source, error "
        "against roughness, map convergence and speed against error (default), quick, none",
    )
    rep.add_argument(
        "--sweep-env",
        action="append",
        help="a panorama of the sweep's scenes (repeatable; default: --env)",
    )
    _references_option(rep)
    diag = sub.add_parser(
        "diagnostics",
        help="texel solid angle, anisotropy and round-trip error maps per parametrization",
    )
    diag.add_argument("--out", type=Path, default=Path("diagnostics"), help="output folder")
    diag.add_argument("--size", type=_bounded_int(2, 4096), default=128, help="nominal size n")
    diag.add_argument("--kind", action="append", help="a parametrization (repeatable; default all)")
    conv = sub.add_parser(
        "convert", help="resample an environment map into another parametrization"
    )
    conv.add_argument("input", type=Path, help="input image (a lat-long panorama unless --from)")
    conv.add_argument(
        "output", type=Path, help="output .exr file ('{face}' in it for multi-face kinds)"
    )
    conv.add_argument("--from", dest="src", default="latlong_mitsuba", help="input parametrization")
    conv.add_argument("--to", required=True, help="output parametrization")
    conv.add_argument("--size", type=_bounded_int(1, 16384), required=True, help="nominal size n")
    conv.add_argument(
        "--samples",
        type=_samples_per_texel,
        default=4,
        help="k: k x k stratified samples per texel (1..64, default 4), or 'footprint': a box "
        "filter that follows each texel's footprint on the sphere (box reconstruction only)",
    )
    conv.add_argument(
        "--recon", choices=("box", "tent"), default="box", help="reconstruction filter"
    )
    refs = sub.add_parser(
        "references",
        help="render the missing or stale Mitsuba references into the reference cache",
    )
    refs.add_argument(
        "--scene",
        action="append",
        help="a library scene or a scene file (repeatable; default every library scene)",
    )
    refs.add_argument("--force", action="store_true", help="regenerate fresh references too")
    _references_option(refs)
    rend = sub.add_parser(
        "render",
        help="render a scene file with the core (a method), Mitsuba or GL (Mesa's OpenGL)",
    )
    rend.add_argument("scene", help="a scene file (.toml) or a library scene's name")
    rend.add_argument(
        "--out", type=Path, required=True, help="output .exr (or .png preview), atomically"
    )
    rend.add_argument(
        "--renderer",
        choices=("core", "mitsuba", "gl"),
        default="core",
        help="the Rust core (a shading method, default), Mitsuba's ground truth, or the GL "
        "reference renderer (Mesa's OpenGL: spheremap-vertex is fixed-function GL_SPHERE_MAP "
        "texgen, spheremap-pixel a GLSL shader)",
    )
    rend.add_argument(
        "--method",
        help="the shading method of the core or of GL (default: the scene's; GL draws "
        "spheremap-vertex, spheremap-pixel and, for any material, matcap)",
    )
    rend.add_argument(
        "--texture-filter",
        default="linear",
        help="GL's sphere-map filter: linear (GL_LINEAR, default), mipmap "
        "(GL_LINEAR_MIPMAP_LINEAR, glGenerateMipmap), anisotropic, nearest",
    )
    rend.add_argument(
        "--mitsuba",
        dest="renderer",
        action="store_const",
        const="mitsuba",
        help="the same as --renderer mitsuba",
    )
    rend.add_argument("--png", type=Path, help="also a tone-mapped sRGB PNG")
    refc = sub.add_parser(
        "reference",
        help="write Mitsuba's reference of a scene, its hit mask, standard error and camera",
        description="Write OUT.exr (Mitsuba's render, from the reference cache or rendered), "
        "OUT.mask.png (the hit mask), OUT.stderr.exr (per-pixel standard error) and "
        "camera.json beside them (look-at, both fields of view, GL view and projection "
        "matrices, image size, row order): what a renderer of your own is compared against.",
    )
    refc.add_argument("scene", help="a scene file (.toml) or a library scene's name")
    refc.add_argument("--out", type=Path, required=True, help="the reference image, .exr")
    _references_option(refc)
    comp = sub.add_parser(
        "compare",
        help="HDR error metrics of one image against a reference, checked against bounds",
        description="Print the metrics as JSON. Exit status: 0 when every --max bound holds, "
        "1 when one does not (each named on stderr with its figure), 2 on bad input (images "
        "of different sizes, NaN/Inf, an unknown metric, a missing file).",
    )
    comp.add_argument("test", type=Path, help="the image under test (EXR/HDR/PNG)")
    comp.add_argument("reference", type=Path, help="the reference image")
    comp.add_argument("--mask", type=Path, help="an image whose non-zero pixels are the object")
    comp.add_argument(
        "--flip-rows",
        action="store_true",
        help="reverse the test image's rows first (glReadPixels output is bottom-up)",
    )
    comp.add_argument(
        "--max",
        action="append",
        default=[],
        metavar="METRIC=VALUE",
        help="a bound, e.g. object_relmse=1e-3 (repeatable); metrics: "
        "frame_/object_ rmse, relmse, mean_abs, max_abs, p99_abs, and flip",
    )
    comp.add_argument("--flip", action="store_true", help="also HDR-FLIP (slow: seconds)")
    comp.add_argument(
        "--error-map", type=Path, help="write |test - reference| per pixel: .png heatmap or .exr"
    )
    comp.add_argument(
        "--flip-map", type=Path, help="write HDR-FLIP's per-pixel map: .png heatmap or .exr"
    )
    deco = sub.add_parser(
        "decompose",
        help="the error of a scene's approximation (library scenes or scene files of your "
        "own), split by source (a chain of renders from Mitsuba's full scene to the "
        "approximation, one source per step)",
    )
    deco.add_argument(
        "scene",
        nargs="*",
        help="library scenes, variants or scene files (.toml) of your own (default: the library)",
    )
    deco.add_argument("--out", type=Path, default=Path("decomposition"), help="output folder")
    deco.add_argument("--flip", action="store_true", help="also HDR-FLIP per step")
    deco.add_argument("--maps", action="store_true", help="also each step's error map")
    deco.add_argument(
        "--gl",
        action="store_true",
        help="also the GL steps: Mesa's OpenGL drawing the method (S7, GL_LINEAR) and with "
        "mip-mapping (S8, GPU mip selection across the rim)",
    )
    _references_option(deco)
    adv = sub.add_parser(
        "advise",
        help="the cheapest approximation (parametrization, size, build, filter, per vertex "
        "or per pixel; for a rough or diffuse object its prefiltered map's form and size) "
        "that meets an error bound on a scene, and what Mitsuba needs there",
        description="Measure every candidate approximation of the scene's object (a mirror's "
        "sphere maps, a rough or diffuse object's prefiltered maps) against its "
        "Mitsuba reference (cached; rendered into the user's cache if missing) and print the "
        "cheapest within the bound, its error, build and frame time, what Mitsuba needs at "
        "that error, and write where on the object the error sits (a picture); or say why no "
        "sphere map meets the bound. Exit 0: answered; 1: no candidate meets it; 2: bad input.",
    )
    adv.add_argument("scene", help="a library scene's name or a scene file (.toml)")
    adv.add_argument(
        "--max",
        required=True,
        metavar="METRIC=VALUE",
        help="the bound, e.g. object_relmse=1e-3 or object_flip=0.05",
    )
    adv.add_argument(
        "--picture",
        type=Path,
        help="the error map of the answer (.png; default <scene>-advise.png beside a scene "
        "file, else in the current folder)",
    )
    adv.add_argument("--json", type=Path, help="also the answer and every candidate as JSON")
    _references_option(adv)
    swp = sub.add_parser(
        "sweep",
        help="the speed-against-error sweep into a folder, serially or on a Dask cluster "
        "(resumable: points already in the folder are not rerun)",
        description="Run a sweep (a named set: default, quick, embedded, or library scene "
        "names joined by commas; or a .toml file of scenes and grids, see "
        "spheremap.study.sweep_spec) into DIR: one result file per point under DIR/points/, "
        "merged into DIR/sweep.json and DIR/sweep.csv.",
    )
    swp.add_argument(
        "spec",
        help="default | quick | embedded | SCENE[,SCENE...] | FILE.toml (a sweep file of "
        "scenes and grids, or a scene file of your own: the default grids)",
    )
    swp.add_argument("--out", type=Path, required=True, help="the sweep folder")
    swp.add_argument(
        "--scheduler",
        help="local:N (a Dask LocalCluster of N worker processes on 127.0.0.1) or a Dask "
        "scheduler address (tcp://host:8786); default: serially in this process",
    )
    mcap = sub.add_parser(
        "matcap",
        help="write the matcap (lit sphere) of a scene's rough or diffuse material in its "
        "environment, for its view",
    )
    mcap.add_argument("scene", help="a scene file (.toml) or a library scene's name")
    mcap.add_argument("--out", type=Path, required=True, help="the matcap, .exr (or .png)")
    mcap.add_argument(
        "--route",
        choices=("prefilter", "exact", "mitsuba"),
        help="the core's split sum (default: the scene's approximation.matcap), the core's "
        "Monte-Carlo lit sphere, or Mitsuba's",
    )
    mcap.add_argument(
        "--size", type=_bounded_int(2, 8192), help="texels per side (default: the scene's)"
    )
    mcap.add_argument(
        "--spp", type=_bounded_int(1, 1 << 16), default=256, help="rays per texel (exact, mitsuba)"
    )
    return parser


def _references_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--references",
        type=Path,
        help="the reference cache folder (default: $SPHEREMAP_REFERENCES, the checkout's "
        "references/, or ~/.cache/spheremap/references)",
    )


def _matcap(args: argparse.Namespace) -> int:
    from spheremap.imageio import WRITABLE, write_image
    from spheremap.scene.errors import SceneError
    from spheremap.scene.library import resolve_scene
    from spheremap.scene.prefilter import build_matcap
    from spheremap.scene.render import map_view

    if args.out.suffix.lower() not in WRITABLE:
        return _fail(USAGE_ERROR, f"{args.out}: use one of {', '.join(WRITABLE)}")
    try:
        scene = resolve_scene(args.scene)
        route = args.route or scene.approximation.matcap
        view = map_view(scene, "matcap")
        if route == "mitsuba":
            from spheremap.mitsuba.matcap import mitsuba_matcap

            img, _, t = mitsuba_matcap(scene, size=args.size, view=view, spp=args.spp)
        else:
            img, t = build_matcap(scene, route, size=args.size, view=view, spp=args.spp)
        write_image(args.out, img)
    except (SceneError, ValueError, FileNotFoundError) as exc:
        return _fail(USAGE_ERROR, str(exc))
    except (OSError, MemoryError, RuntimeError) as exc:
        return _fail(RUNTIME_ERROR, str(exc))
    print(f"{scene.name}: matcap of {scene.material.label()} by {route} ({t:.2f} s) -> {args.out}")
    return 0


def _decompose_glossy(args: argparse.Namespace, names: list[str]) -> int:
    from spheremap.study import glossy

    rows, _ = glossy.glossy_table(
        names or None, root=args.references, render_missing=True, out=print
    )
    print(glossy.format_rows(rows))
    csv_path, json_path = glossy.write_rows(rows, args.out, "glossy_decomposition")
    print(f"wrote {csv_path} and {json_path}")
    return 0


def _is_glossy(name: str) -> bool:
    from spheremap.scene.library import resolve_scene

    return not resolve_scene(name).material.is_mirror


def _decompose(args: argparse.Namespace) -> int:
    from spheremap.mitsuba.cache import StaleReference
    from spheremap.scene.errors import SceneError
    from spheremap.scene.library import scene_names
    from spheremap.study import decomposition

    known = scene_names() + list(decomposition.VARIANTS)
    unknown = [n for n in args.scene if n not in known and not n.endswith(".toml")]
    if unknown:
        return _fail(
            USAGE_ERROR,
            f"unknown scene(s) {unknown}; known: {', '.join(known)}, or a .toml scene file",
        )
    missing = [n for n in args.scene if n.endswith(".toml") and not Path(n).is_file()]
    if missing:
        return _fail(USAGE_ERROR, f"no such scene file(s): {', '.join(missing)}")
    try:
        # Rough and diffuse scenes take the glossy chain (spheremap.study.glossy); with no
        # names, the library's mirror scenes take this one and its glossy scenes that one.
        glossy = [n for n in args.scene if n not in decomposition.VARIANTS and _is_glossy(n)]
        mirror = [n for n in args.scene if n not in glossy]
        if glossy or not args.scene:
            status = _decompose_glossy(args, glossy)
            if status or (args.scene and not mirror):
                return status
    except StaleReference as exc:
        return _fail(RUNTIME_ERROR, str(exc))
    except (SceneError, ValueError, FileNotFoundError) as exc:
        return _fail(USAGE_ERROR, str(exc))
    try:
        rows, chains = decomposition.decomposition_table(
            mirror or None,
            flip=args.flip,
            out=print,
            root=args.references,
            render_missing=True,
            gl=args.gl,
        )
        if args.maps:
            from spheremap.report.error_maps import write_decomposition_maps

            for d in chains:
                write_decomposition_maps(d, args.out)
    except StaleReference as exc:
        return _fail(RUNTIME_ERROR, str(exc))
    except (SceneError, ValueError, FileNotFoundError) as exc:
        return _fail(USAGE_ERROR, str(exc))
    except RuntimeError as exc:  # GLUnavailable for --gl without a GL
        return _fail(RUNTIME_ERROR, str(exc))
    print(decomposition.format_table(rows))
    csv_path, json_path = decomposition.write_table(rows, args.out)
    print(f"wrote {csv_path} and {json_path}")
    return 0


def _advise(args: argparse.Namespace) -> int:
    from spheremap._util.files import write_json
    from spheremap.mitsuba.cache import StaleReference
    from spheremap.mitsuba.variant import MitsubaUnavailable
    from spheremap.report.error_maps import write_map
    from spheremap.scene.errors import SceneError
    from spheremap.scene.library import scene_names
    from spheremap.study import advise

    try:
        metric, bound = advise.parse_bound(args.max)
    except ValueError as exc:
        return _fail(USAGE_ERROR, str(exc))
    name = args.scene
    if name.endswith(".toml"):
        if not Path(name).is_file():
            return _fail(USAGE_ERROR, f"no such scene file: {name}")
        picture = args.picture or Path(name).with_name(f"{Path(name).stem}-advise.png")
    elif name in scene_names():
        picture = args.picture or Path(f"{name}-advise.png")
    else:
        return _fail(
            USAGE_ERROR, f"unknown scene {name!r}; known: {', '.join(scene_names())}, or a .toml"
        )
    if picture.suffix.lower() != ".png":
        return _fail(USAGE_ERROR, f"{picture}: the picture is written as .png")
    try:
        a = advise.advise(name, metric, bound, root=args.references, log=print)
    except (SceneError, ValueError, FileNotFoundError) as exc:
        return _fail(USAGE_ERROR, str(exc))
    except (StaleReference, MitsubaUnavailable, OSError, RuntimeError) as exc:
        return _fail(RUNTIME_ERROR, str(exc))
    write_map(
        picture, a.error_map, a.region, title=f"{a.scene}: |error| of {a.best['candidate'].label}"
    )
    print(a.sentence())
    if a.met:
        keys = a.best["candidate"].approximation()
        print(
            "[approximation]  # for the scene file: "
            + ", ".join(f"{k} = {v!r}".replace("'", '"') for k, v in keys.items())
        )
    print(f"where the error sits: {picture} ({a.time_s:.1f} s in all)")
    if args.json:
        write_json(args.json, a.as_dict(), indent=2)
    return 0 if a.met else BOUND_FAILED


def _sweep(args: argparse.Namespace) -> int:
    from spheremap.scene.errors import SceneError
    from spheremap.study import distributed, sweep_spec

    try:
        distributed.parse_scheduler(args.scheduler)
        spec = sweep_spec.load_spec(args.spec)
    except (SceneError, ValueError, FileNotFoundError) as exc:
        return _fail(USAGE_ERROR, str(exc))
    try:
        rows, _ = distributed.run_sweep_dir(spec, args.out, scheduler=args.scheduler)
    except (ValueError, FileNotFoundError) as exc:
        return _fail(USAGE_ERROR, str(exc))
    except (OSError, RuntimeError, TimeoutError) as exc:
        return _fail(RUNTIME_ERROR, str(exc))
    print(f"{len(rows)} point(s) in {args.out / distributed.RESULTS} (and .csv)")
    return 0


def _render(args: argparse.Namespace) -> int:
    import numpy as np

    from spheremap.imageio import WRITABLE, write_image
    from spheremap.scene.errors import SceneError
    from spheremap.scene.library import resolve_scene

    for p in (args.out, args.png):
        if p is not None and p.suffix.lower() not in WRITABLE:
            return _fail(
                USAGE_ERROR,
                f"{p}: cannot tell the format from {p.suffix!r}; use {', '.join(WRITABLE)}",
            )
    if args.renderer == "mitsuba" and args.method:
        return _fail(USAGE_ERROR, "--method is the core's; Mitsuba renders the scene in full")
    if args.renderer != "gl" and args.texture_filter != "linear":
        return _fail(USAGE_ERROR, "--texture-filter is GL's (--renderer gl)")
    try:
        scene = resolve_scene(args.scene)
        if args.renderer == "mitsuba":
            from spheremap.mitsuba.scene import render_ground_truth

            gt = render_ground_truth(scene)
            image, what = gt.image, f"Mitsuba {gt.variant}"
        elif args.renderer == "gl":
            from spheremap.gl import GLUnavailable, render_gl

            method = args.method or scene.approximation.method
            smap = None
            if scene.approximation.build != "latlong":
                from spheremap.mitsuba.capture import build_map

                smap = build_map(scene, method)
            try:
                g = render_gl(scene, method, texture_filter=args.texture_filter, smap=smap)
            except GLUnavailable as exc:
                return _fail(RUNTIME_ERROR, str(exc))
            image = g.color
            what = f"GL {g.method}, {g.texture_filter} ({g.renderer}, {g.time_s * 1e3:.0f} ms)"
        else:
            from spheremap.scene.render import MAP_METHODS, render_scene

            method = args.method or scene.approximation.method
            smap = None
            if method in MAP_METHODS and scene.approximation.build != "latlong":
                from spheremap.mitsuba.capture import build_map

                smap = build_map(scene, method)
            r = render_scene(scene, method, smap=smap)
            image, what = r.color, f"core {r.method} ({r.time_s * 1e3:.1f} ms)"
        image = np.ascontiguousarray(image, dtype=np.float32)
        write_image(args.out, image)
        if args.png:
            write_image(args.png, image)
    except (SceneError, ValueError, FileNotFoundError) as exc:
        return _fail(USAGE_ERROR, str(exc))
    except (OSError, MemoryError, RuntimeError) as exc:
        return _fail(RUNTIME_ERROR, str(exc))
    print(f"{scene.name}: {what} -> {args.out}")
    return 0


def _compare(args: argparse.Namespace) -> int:
    import numpy as np

    from spheremap import metrics
    from spheremap.imageio import read_image
    from spheremap.study.harness import BadComparison, compare_images, failed_bounds, parse_bound

    maps = [p for p in (args.error_map, args.flip_map) if p is not None]
    for p in maps:
        if p.suffix.lower() not in (".png", ".exr"):
            return _fail(USAGE_ERROR, f"{p}: a map is written as .png (a heatmap) or .exr")
    try:
        bounds = [parse_bound(b) for b in args.max]
        test = read_image(args.test)
        ref = read_image(args.reference)
        mask = None
        if args.mask is not None:
            mask = np.any(read_image(args.mask) != 0, axis=-1)
        want_flip = args.flip or args.flip_map is not None or any(n == "flip" for n, _ in bounds)
        out = compare_images(test, ref, mask, flip_rows=args.flip_rows, flip=want_flip)
        failures = failed_bounds(out, bounds)
        if maps:
            from spheremap.report.error_maps import write_map

            shown = test[::-1] if args.flip_rows else test
            if args.error_map is not None:
                write_map(args.error_map, metrics.error_map(shown, ref), mask)
            if args.flip_map is not None:
                ex = metrics.flip_exposures(ref, mask)
                _, fmap = metrics.flip_hdr(shown, ref, **ex._asdict())
                write_map(args.flip_map, fmap, mask, log=False, label="HDR-FLIP per pixel")
    except (BadComparison, ValueError, FileNotFoundError) as exc:
        return _fail(USAGE_ERROR, str(exc))
    except (OSError, MemoryError) as exc:
        return _fail(RUNTIME_ERROR, str(exc))
    print(json.dumps(out, indent=2))
    if failures:
        for f in failures:
            print(f"spheremap: bound failed: {f}", file=sys.stderr)
        return BOUND_FAILED
    for name, bound in bounds:
        print(f"bound holds: {name} = {float(out[name]):.6g} <= {bound:.6g}", file=sys.stderr)
    return 0


def _reference(args: argparse.Namespace) -> int:
    from spheremap.mitsuba.cache import StaleReference
    from spheremap.mitsuba.variant import MitsubaUnavailable
    from spheremap.scene.errors import SceneError
    from spheremap.study.harness import reference_paths, write_reference

    try:
        reference_paths(args.out)
        paths = write_reference(args.scene, args.out, args.references)
    except (SceneError, ValueError, FileNotFoundError) as exc:
        return _fail(USAGE_ERROR, str(exc))
    except (StaleReference, MitsubaUnavailable, OSError) as exc:
        return _fail(RUNTIME_ERROR, str(exc))
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def _references(args: argparse.Namespace) -> int:
    from spheremap.mitsuba import cache
    from spheremap.scene.errors import SceneError

    try:
        cache.regenerate(args.scene, force=args.force, root=args.references)
    except (SceneError, FileNotFoundError) as exc:
        return _fail(USAGE_ERROR, str(exc))
    return 0


def _diagnostics(args: argparse.Namespace) -> int:
    from spheremap import _core
    from spheremap.report import diagnostics as diagnostics_plot

    unknown = [k for k in args.kind or [] if k not in _core.kinds()]
    if unknown:
        return _fail(USAGE_ERROR, f"unknown parametrization(s) {unknown}; see spheremap.kinds()")
    folder = diagnostics_plot.write_all(args.out, args.size, args.kind)
    for kind, row in json.loads((folder / "summary.json").read_text()).items():
        print(
            f"{kind:>22}: solid-angle ratio {row['solid_angle_ratio']:8.4f}, max anisotropy "
            f"{row['max_anisotropy']:9.3g}, max round trip {row['max_round_trip']:.2g} rad"
        )
    print(f"wrote {folder}/")
    return 0


def _convert(args: argparse.Namespace) -> int:
    from spheremap import _core
    from spheremap.envmap import EnvMap

    for k in (args.src, args.to):
        if k not in _core.kinds():
            return _fail(USAGE_ERROR, f"unknown parametrization {k!r}; see spheremap.kinds()")
    if args.output.suffix.lower() != ".exr":
        return _fail(
            USAGE_ERROR,
            f"{args.output}: environment maps are written as float EXR; name the output .exr",
        )
    try:
        env = EnvMap.load(args.input, kind=args.src)
        out = env.resample(args.to, args.size, samples=args.samples, recon=args.recon)
        args.output.parent.mkdir(parents=True, exist_ok=True)
        paths = out.save(args.output)
    except (ValueError, OSError, MemoryError) as exc:
        return _fail(USAGE_ERROR if isinstance(exc, ValueError) else RUNTIME_ERROR, str(exc))
    print(f"{env!r} -> {out!r}: wrote {', '.join(map(str, paths))}")
    return 0


def _fail(status: int, message: str) -> int:
    print(f"spheremap: error: {message}", file=sys.stderr)
    return status


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the command line; returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # usage errors (2) and --help (0), as a status, not a raise
        return exc.code if isinstance(exc.code, int) else USAGE_ERROR
    if args.command == "diagnostics":
        return _diagnostics(args)
    if args.command == "convert":
        return _convert(args)
    if args.command == "references":
        return _references(args)
    if args.command == "render":
        return _render(args)
    if args.command == "compare":
        return _compare(args)
    if args.command == "reference":
        return _reference(args)
    if args.command == "decompose":
        return _decompose(args)
    if args.command == "sweep":
        return _sweep(args)
    if args.command == "advise":
        return _advise(args)
    if args.command == "matcap":
        return _matcap(args)
    if args.command != "report":  # pragma: no cover - argparse rejects other commands
        return _fail(USAGE_ERROR, f"unknown command {args.command!r}")

    from spheremap.report.main import resolve_environment, run_report

    try:  # validate the environment before any rendering starts
        resolve_environment(args.env)
    except (ValueError, OSError) as exc:
        return _fail(USAGE_ERROR, str(exc).splitlines()[0] if str(exc) else repr(exc))
    config = ReportConfig(
        out=args.out,
        env=args.env,
        sizes=args.sizes,
        samples=args.samples,
        repeats=args.repeats,
        width=args.width,
        height=args.height,
        reference=args.reference,
        references=args.references,
        sweep=args.sweep,
        sweep_envs=tuple(args.sweep_env or ()),
        glossy=args.glossy,
    )
    if args.reference == "mitsuba":
        from spheremap.mitsuba.variant import MitsubaUnavailable, choose_variant

        try:
            choose_variant()
        except MitsubaUnavailable as exc:
            return _fail(
                RUNTIME_ERROR,
                f"{str(exc).splitlines()[0]} (or pass --reference exact for a report "
                "without Mitsuba ground truth)",
            )
    run_report(config)
    return 0
