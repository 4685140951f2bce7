"""The sweep: scene x method x map size x filter x samples (and Mitsuba at increasing spp),
each point timed as the median of repeats and scored with :mod:`spheremap.metrics` against a
converged Mitsuba reference, written to a tidy table (one row per point) that pandas reads
directly (``pd.read_csv(path)`` or ``pd.DataFrame(json.load(f)["rows"])``).

Plug-in points (data, not code paths):

- :data:`SCENES`: name -> :class:`~spheremap.scene.Scene` (today: the default mirror sphere,
  :meth:`~spheremap.scene.Scene.mirror_sphere`, at 512x512 in each embedded panorama). A
  sweep scene is a ``(name, Scene)`` pair: the name keys its rows.
- :data:`METHODS`: name -> :class:`Method`, registered with :func:`register_method`. A method
  is a function ``fn(ctx, point) -> MethodOutput`` (image, mask, per-phase wall times) and the
  set of axes it uses; axes it does not use are ``None`` in its rows.

The reference of a scene is Mitsuba at ``reference_spp`` jittered samples per pixel (seed
:data:`REFERENCE_SEED`): the pixel's box-filtered integral, the image every method is trying to
make. ``reference="exact"`` uses the Rust core's exact render instead (no Mitsuba; for tests).

Timing: every point runs once untimed (warm-up: Dr.Jit compiles, caches fill), then
``repeats`` timed runs; ``time_s`` is the median of the per-run totals (the sum of the method's
phases, e.g. map build + render), ``time_min_s``/``time_max_s`` the spread. Errors come from
the last run; every method here is deterministic (checked: all repeats give the same bytes,
else the point fails), so re-running reproduces the error columns exactly.

Resume: rows already in the results file with the same :data:`KEY` are kept, not redone.
Distributed: ``backend="dask"`` runs the points on a local Dask cluster (the scene contexts,
reference included, are computed once here and shipped to the workers); the error columns are
identical to a local run, the timings are taken on busy workers and are not comparable.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import statistics
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from spheremap import _core, metrics, panoramas
from spheremap._util.files import write_csv, write_json
from spheremap._util.timing import clock
from spheremap.envmap import EnvMap
from spheremap.scene.model import Environment, Scene
from spheremap.scene.render import MapBuild, render_scene

__all__ = [
    "KEY",
    "METHODS",
    "SCENES",
    "Grid",
    "Method",
    "MethodOutput",
    "Point",
    "SceneContext",
    "SweepSpec",
    "default_spec",
    "mirror_geometry",
    "prepare_scene",
    "read_results",
    "register_method",
    "run_sweep",
]

#: The columns that identify a point; a row with the same values is not redone on resume.
KEY = ("scene", "reference", "method", "parametrization", "size", "filter", "samples", "spp")
#: Seed of the Mitsuba reference; the spp curve uses SPP_SEED, so the two are independent.
REFERENCE_SEED = 0
SPP_SEED = 1
#: Texels of a parametrization at nominal size n, as a multiple of n² (faces x width x height /
#: n², as ``spheremap.EnvMap.face_dims`` gives them; pinned by tests/test_sweep.py).
TEXELS_PER_N2 = {"latlong_mitsuba": 2, "cube_gl": 6, "dual_paraboloid": 2}
TEXELS_PER_N2.update({k: 1 for k in ("sphere_gl", "octahedral", "octahedral_equal_area")})
FloatImage = npt.NDArray[np.float32]
BoolImage = npt.NDArray[np.bool_]
Row = dict[str, Any]


# --------------------------------------------------------------------------------------------
# Scenes
# --------------------------------------------------------------------------------------------


#: Image size of the sweep's scenes (the report's: large enough that the sphere map's error,
#: not the pixel sampling, dominates up to 1024² maps).
SWEEP_IMAGE = 512


def mirror_scene(env: str, size: int = SWEEP_IMAGE) -> Scene:
    """The sweep's scene ``mirror-<env>``: the default mirror sphere at ``size``² pixels."""
    return Scene.mirror_sphere(env, width=size, height=size)


#: The embedded default scenes, by name.
SCENES: dict[str, Scene] = {f"mirror-{e}": mirror_scene(e) for e in panoramas.EMBEDDED}
DEFAULT_SCENE = f"mirror-{panoramas.DEFAULT}"


@dataclass(frozen=True)
class Geometry:
    """Per-pixel mirror-sphere geometry: the hit mask and the world reflected direction with its
    screen-space differentials (per pixel step in x = column, y = row), zero off the object."""

    mask: BoolImage
    r: npt.NDArray[np.float64]
    dr_dx: npt.NDArray[np.float64]
    dr_dy: npt.NDArray[np.float64]


def check_scene(scene: Scene) -> None:
    """ValueError, naming the scene, unless the sweep's methods can render it: one analytic
    mirror sphere in an unrotated distant environment."""
    _sphere(scene)


def _sphere(scene: Scene) -> dict[str, Any]:
    """The camera and the analytic mirror sphere of a sweep scene, as the core's keywords."""
    obj = scene.objects[scene.mirror_index()]
    if obj.kind != "sphere" or len(scene.objects) != 1 or scene.environment.rotated:
        raise ValueError(
            f"scene {scene.name!r}: the sweep's methods take one analytic mirror sphere in an "
            "unrotated distant environment"
        )
    c = scene.camera
    return {
        "origin": c.origin,
        "target": c.target,
        "up": c.up,
        "fov": c.fov,
        "width": c.width,
        "height": c.height,
        "center": obj.center,
        "radius": obj.radius,
    }


def mirror_geometry(scene: Scene) -> Geometry:
    """The reflected directions of the pixel-centre rays of ``scene`` and their differentials,
    from the core (:func:`spheremap.reflection_field`, ``src/render/field.rs``): the
    directions the ``exact`` render looks up, for the parametrizations and filters the core's
    render does not shade with."""
    f = _core.reflection_field(**_sphere(scene))
    return Geometry(mask=f["mask"], r=f["r"], dr_dx=f["dr_dx"], dr_dy=f["dr_dy"])


@dataclass
class SceneContext:
    """What every point of a scene shares: the panorama, the reference and the geometry."""

    name: str
    scene: Scene
    reference_name: str
    env: FloatImage
    reference: FloatImage
    mask: BoolImage
    flip: metrics.FlipExposures
    exact: FloatImage
    geometry: Geometry
    reference_s: float

    @property
    def view(self) -> npt.NDArray[np.float64]:
        """The camera's eye->world rotation: the frame an up-to-date sphere map is made for."""
        c = self.scene.camera
        return np.asarray(_core.camera_frame(c.origin, c.target, c.up), dtype=np.float64)


def mitsuba_render(scene: Scene, spp: int, seed: int) -> tuple[FloatImage, BoolImage, float]:
    """Mitsuba's render of ``scene`` at ``spp`` jittered rays per pixel in one pass seeded by
    ``seed``: (image, hit mask, render time in seconds)."""
    from spheremap.mitsuba.scene import render_ground_truth, with_samples

    gt = render_ground_truth(with_samples(scene, spp, seed))
    return gt.image, gt.mask, gt.time_s


def prepare_scene(name: str, scene: Scene, reference: str | int) -> SceneContext:
    """Renders the reference (``"exact"`` or a Mitsuba spp count) and the shared geometry."""
    check_scene(scene)  # say so now, before the reference is rendered
    env = scene.environment.image()
    # The panorama in memory, so that timed renders do not read it from disk again.
    scene = dataclasses.replace(
        scene, environment=Environment.from_array(env, scene.environment.name)
    )
    ex = render_scene(scene, "exact")
    t0 = time.perf_counter()
    if reference == "exact":
        ref, mask, ref_name = ex.color, ex.mask, "exact"
    else:
        spp = int(reference)
        ref, mask, _ = mitsuba_render(scene, spp, REFERENCE_SEED)
        ref_name = f"mitsuba-{spp}spp"
    ref_s = time.perf_counter() - t0
    metrics.check_finite(ref, f"{name} reference")
    return SceneContext(
        name=name,
        scene=scene,
        reference_name=ref_name,
        env=env,
        reference=ref,
        mask=mask,
        flip=metrics.flip_exposures(ref, mask),
        exact=ex.color,
        geometry=mirror_geometry(scene),
        reference_s=ref_s,
    )


# --------------------------------------------------------------------------------------------
# Methods
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Point:
    """One sweep point; axes a method does not use are None."""

    scene: str
    method: str
    parametrization: str | None = None
    size: int | None = None
    filter: str | None = None
    samples: int | Literal["footprint"] | None = None
    spp: int | None = None
    flip: bool = True


@dataclass
class MethodOutput:
    image: FloatImage
    mask: BoolImage
    #: Wall time of each phase of one run in seconds; their sum is the run's time.
    phases: dict[str, float]


@dataclass(frozen=True)
class Method:
    name: str
    fn: Callable[[SceneContext, Point], MethodOutput]
    #: The axes of :class:`Point` this method reads (the others are None in its rows).
    uses: frozenset[str]
    description: str


METHODS: dict[str, Method] = {}


def register_method(
    name: str, uses: Iterable[str] = (), description: str = ""
) -> Callable[[Callable[[SceneContext, Point], MethodOutput]], Callable[..., MethodOutput]]:
    """Registers ``fn(ctx, point) -> MethodOutput`` under ``name`` (a decorator)."""
    axes = frozenset(uses)
    bad = axes - {"parametrization", "size", "filter", "samples", "spp"}
    if bad:
        raise ValueError(f"method {name!r}: unknown axes {sorted(bad)}")

    def deco(fn: Callable[[SceneContext, Point], MethodOutput]) -> Callable[..., MethodOutput]:
        METHODS[name] = Method(name, fn, axes, description or (fn.__doc__ or "").strip())
        return fn

    return deco


@register_method("exact", description="the core's mirror render, exact lat-long lookups")
def _exact(ctx: SceneContext, p: Point) -> MethodOutput:
    r, t = clock(lambda: render_scene(ctx.scene, "exact"))
    return MethodOutput(r.color, r.mask, {"render_s": t})


@register_method(
    "spheremap",
    uses=("size", "samples"),
    description="the core's mirror render with per-pixel bilinear lookups in a sphere map "
    "built for this view (build time included)",
)
def _spheremap(ctx: SceneContext, p: Point) -> MethodOutput:
    return _spheremap_frame(ctx, p, None)


@register_method(
    "spheremap-supersampled",
    uses=("size", "samples", "spp"),
    description="the spheremap method with spp = k² stratified rays per pixel (k x k, "
    "box-filtered like Mitsuba's box reconstruction filter; the sphere fast path's "
    "supersampled rows), build time included",
)
def _spheremap_supersampled(ctx: SceneContext, p: Point) -> MethodOutput:
    assert p.spp is not None
    return _spheremap_frame(ctx, p, p.spp)


def _spheremap_frame(ctx: SceneContext, p: Point, spp: int | None) -> MethodOutput:
    """A sphere map of ``p.size``² at ``p.samples`` built for the view, then the render with
    ``spp`` rays per pixel (None: the scene camera's)."""
    assert p.size is not None and p.samples is not None
    size, samples = p.size, p.samples
    smap, tb = clock(lambda: _core.latlong_to_spheremap(ctx.env, size, samples, ctx.view))
    # samples: k (k x k points a texel) or "footprint" (src/envmap/convert/footprint.rs).
    rays = size * size * samples**2 if isinstance(samples, int) else 0
    build = MapBuild(EnvMap("sphere_gl", smap), "latlong", tb, rays)
    r, tr = clock(lambda: render_scene(ctx.scene, "spheremap-pixel", smap=build, samples=spp))
    return MethodOutput(r.color, r.mask, {"build_s": tb, "render_s": tr})


@register_method(
    "envmap",
    uses=("parametrization", "size", "filter", "samples"),
    description="resample the panorama into the parametrization (a sphere map for this view), "
    "then look the reflected directions up with the filter; geometry precomputed per scene, "
    "so the time is build + lookups",
)
def _envmap(ctx: SceneContext, p: Point) -> MethodOutput:
    assert p.parametrization and p.size and p.samples and p.filter
    kind = p.parametrization
    view = ctx.view if kind == "sphere_gl" else None
    src = EnvMap("latlong_mitsuba", ctx.env)
    size, samples, filt = p.size, p.samples, p.filter
    m, tb = clock(lambda: src.resample(kind, size, samples=samples, view=view))
    g = ctx.geometry
    rot = view if view is not None else np.eye(3)
    # Row vectors: the map frame is eye space for a sphere map (r_eye = view^T r).
    r, dx, dy = (a[g.mask] @ rot for a in (g.r, g.dr_dx, g.dr_dy))
    diff = filt in ("trilinear", "ewa")
    vals, tr = clock(lambda: m.lookup(r, filt, dx if diff else None, dy if diff else None))
    img = ctx.exact.copy()  # off the object: the environment itself, as the renders show it
    img[g.mask] = vals
    return MethodOutput(img, g.mask, {"build_s": tb, "render_s": tr})


@register_method("mitsuba", uses=("spp",), description="Mitsuba 3, spp jittered rays per pixel")
def _mitsuba(ctx: SceneContext, p: Point) -> MethodOutput:
    assert p.spp is not None
    img, mask, t = mitsuba_render(ctx.scene, p.spp, SPP_SEED)
    return MethodOutput(img, mask, {"render_s": t})


# --------------------------------------------------------------------------------------------
# The spec
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Grid:
    """A cartesian product of axes; each method takes the axes it uses from it."""

    methods: tuple[str, ...]
    scenes: tuple[str, ...] = (DEFAULT_SCENE,)
    parametrizations: tuple[str, ...] = ("sphere_gl",)
    sizes: tuple[int, ...] = (512,)
    filters: tuple[str, ...] = ("bilinear",)
    samples: tuple[int | Literal["footprint"], ...] = (4,)
    spp: tuple[int, ...] = (4,)
    flip: bool = True

    def points(self) -> list[Point]:
        out = []
        for scene, name in itertools.product(self.scenes, self.methods):
            if name not in METHODS:
                raise ValueError(f"unknown method {name!r}; registered: {sorted(METHODS)}")
            uses = METHODS[name].uses
            axes = {
                "parametrization": self.parametrizations,
                "size": self.sizes,
                "filter": self.filters,
                "samples": self.samples,
                "spp": self.spp,
            }
            names = [a for a in axes if a in uses]
            for combo in itertools.product(*(axes[a] for a in names)):
                values: dict[str, Any] = dict(zip(names, combo, strict=True))
                out.append(Point(scene, name, flip=self.flip, **values))
        return out


@dataclass(frozen=True)
class SweepSpec:
    """The union of ``grids`` (duplicates dropped), scored against ``reference``."""

    grids: tuple[Grid, ...]
    reference: str | int = 256
    repeats: int = 3
    scenes: dict[str, Scene] = field(default_factory=lambda: dict(SCENES))

    def points(self) -> list[Point]:
        seen: dict[tuple[Any, ...], Point] = {}
        for grid in self.grids:
            for p in grid.points():
                if p.scene not in self.scenes:
                    raise ValueError(f"unknown scene {p.scene!r}; known: {sorted(self.scenes)}")
                k = _point_key(p, "")
                if k not in seen or (p.flip and not seen[k].flip):
                    seen[k] = p
        return list(seen.values())


def default_spec(scenes: Sequence[str] = (DEFAULT_SCENE,), quick: bool = False) -> SweepSpec:
    """The report's sweep: the sphere map over sizes, every parametrization at a few sizes,
    the filters and the build samples at 512, the largest map with k x k rays per pixel, and
    Mitsuba's spp curve. FLIP (~5 s a frame on
    2 cores) is computed for the Pareto methods (exact, spheremap, mitsuba) only."""
    sc = tuple(scenes)
    sizes = (64, 128, 256) if quick else (64, 128, 256, 512, 1024)
    kinds = tuple(_core.kinds())
    grids = (
        Grid(("exact",), sc),
        Grid(("spheremap",), sc, sizes=sizes),
        # Up to 128 spp: the supersampled sphere maps' errors lie below 64 spp's.
        Grid(("mitsuba",), sc, spp=(2, 4) if quick else (2, 4, 8, 16, 32, 64, 128)),
        Grid(
            ("envmap",),
            sc,
            parametrizations=kinds,
            sizes=(128,) if quick else (128, 512),
            flip=False,
        ),
        Grid(
            ("envmap",),
            sc,
            sizes=(sizes[-2],),
            filters=("nearest", "bilinear", "trilinear", "ewa"),
            flip=False,
        ),
        # The build's samples, and the footprint-following build (src/envmap/convert/
        # footprint.rs): measured, it does not win the headline (the same rendered error as
        # 4x4 at 512², a slower build there), so the headline stays on 4x4.
        Grid(("spheremap",), sc, sizes=(sizes[-2],), samples=(1, 2, 4, 8, "footprint"), flip=False),
        # The frame's own sampling: k x k rays per pixel on the largest map, 1x1 build (the
        # fastest way to low errors, BENCHMARKS.md "Time to equal error").
        Grid(
            ("spheremap-supersampled",),
            sc,
            sizes=(sizes[-1],),
            samples=(1,),
            spp=(4, 9) if quick else (4, 9, 16),
            flip=False,
        ),
    )
    # 5 repeats: with 3, single points moved by up to +-35% between two runs on a shared
    # 2-core machine (the medians of 5 halve the outliers' weight; the run stays ~1 min).
    return SweepSpec(grids, reference=64 if quick else 256, repeats=2 if quick else 5)


# --------------------------------------------------------------------------------------------
# Running a point
# --------------------------------------------------------------------------------------------


def _point_key(p: Point, reference: str) -> tuple[Any, ...]:
    return (p.scene, reference, p.method, p.parametrization, p.size, p.filter, p.samples, p.spp)


def _row_key(row: Row) -> tuple[Any, ...]:
    return tuple(row.get(k) for k in KEY)


def _texels(p: Point) -> int | None:
    if p.size is None:
        return None
    kind = p.parametrization or "sphere_gl"
    return TEXELS_PER_N2[kind] * p.size * p.size


def run_point(ctx: SceneContext, p: Point, repeats: int) -> Row:
    """Warm-up + ``repeats`` timed runs of one point; the row of its errors and times."""
    method = METHODS[p.method]
    outs: list[MethodOutput] = []
    method.fn(ctx, p)  # warm-up, untimed
    for _ in range(max(1, repeats)):
        outs.append(method.fn(ctx, p))
    last = outs[-1]
    digest = hashlib.sha256(last.image.tobytes()).hexdigest()
    for o in outs[:-1]:
        if hashlib.sha256(o.image.tobytes()).hexdigest() != digest:
            raise RuntimeError(f"{p}: the repeats gave different images (not deterministic)")
    totals = [sum(o.phases.values()) for o in outs]
    row: Row = {
        "scene": p.scene,
        "reference": ctx.reference_name,
        "method": p.method,
        "parametrization": p.parametrization,
        "size": p.size,
        "filter": p.filter,
        "samples": p.samples,
        "spp": p.spp,
        "texels": _texels(p),
        "width": int(last.image.shape[1]),
        "height": int(last.image.shape[0]),
    }
    metrics.check_finite(last.image, f"{p.method} render of {p.scene}")
    row.update(metrics.compare(last.image, ctx.reference, ctx.mask))
    if p.flip:
        mean, fmap = metrics.flip_hdr(last.image, ctx.reference, **ctx.flip._asdict())
        row["frame_flip"] = mean
        row["object_flip"] = float(fmap[ctx.mask].mean())
    else:
        row["frame_flip"] = row["object_flip"] = None
    row["image_sha256"] = digest[:16]
    row["time_s"] = statistics.median(totals)
    row["time_min_s"] = min(totals)
    row["time_max_s"] = max(totals)
    row["time_spread"] = (max(totals) - min(totals)) / row["time_s"] if row["time_s"] else 0.0
    for phase in last.phases:
        row[f"{phase}_median"] = statistics.median(o.phases[phase] for o in outs)
    row["repeats"] = len(outs)
    return row


def paired_times(ctx: SceneContext, points: Sequence[Point], rounds: int) -> list[list[float]]:
    """Each point's frame time (the sum of its phases) in each of ``rounds`` rounds, the points
    run one after another within a round, their order rotated from round to round, after one
    untimed warm-up each: ``times[round][i]`` for ``points[i]``. Ratios taken within a round
    compare runs made seconds apart, so a slow spell of a shared machine moves both sides;
    the sweep's per-point medians were taken minutes apart."""
    methods = [METHODS[p.method] for p in points]
    for m, p in zip(methods, points, strict=True):
        m.fn(ctx, p)
    times: list[list[float]] = []
    for r in range(max(1, rounds)):
        t = [0.0] * len(points)
        for k in range(len(points)):
            i = (k + r) % len(points)
            t[i] = sum(methods[i].fn(ctx, points[i]).phases.values())
        times.append(t)
    return times


def point_image(ctx: SceneContext, p: Point) -> MethodOutput:
    """One untimed run of a point (for the image grids)."""
    return METHODS[p.method].fn(ctx, p)


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------

#: Column order of the CSV (anything else a method adds follows, sorted).
COLUMNS = (
    *KEY,
    "texels",
    "width",
    "height",
    "object_rmse",
    "object_relmse",
    "object_mean_abs",
    "object_max_abs",
    "object_p99_abs",
    "object_flip",
    "frame_rmse",
    "frame_relmse",
    "frame_mean_abs",
    "frame_max_abs",
    "frame_p99_abs",
    "frame_flip",
    "time_s",
    "time_min_s",
    "time_max_s",
    "time_spread",
    "repeats",
)


def read_results(path: str | Path) -> list[Row]:
    """The rows of a results JSON written by :func:`run_sweep` ([] if there is none)."""
    p = Path(path)
    if not p.exists():
        return []
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
        rows = data["rows"]
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{p}: not a sweep results file ({e})") from None
    if not isinstance(rows, list):
        raise ValueError(f"{p}: 'rows' is not a list")
    return rows


def _sort_key(row: Row) -> tuple[Any, ...]:
    return tuple(
        "" if v is None else (f"{v:012d}" if isinstance(v, int) else str(v)) for v in _row_key(row)
    )


def write_results(path: str | Path, rows: list[Row], meta: dict[str, Any] | None = None) -> None:
    """``path`` (JSON: ``{"meta", "rows"}``) and ``path`` with ``.csv``, atomically."""
    p = Path(path)
    rows = sorted(rows, key=_sort_key)
    write_json(p, {"meta": meta or {}, "rows": rows})
    extra = sorted({k for r in rows for k in r} - set(COLUMNS))
    write_csv(p.with_suffix(".csv"), rows, [*COLUMNS, *extra])


# --------------------------------------------------------------------------------------------
# The runner
# --------------------------------------------------------------------------------------------


class _Progress:
    """Progress of a sweep: a tqdm bar on a terminal; elsewhere (a log file, CI) one line per
    point through ``log``, so that the log stays readable."""

    def __init__(self, total: int, enabled: bool, log: Callable[[str], None]) -> None:
        self.total, self.done, self.log = total, 0, log
        self.lines = enabled and not sys.stderr.isatty()
        self.bar: Any = None
        if enabled and not self.lines:
            from tqdm import tqdm

            self.bar = tqdm(total=total, file=sys.stderr, unit="pt", dynamic_ncols=True)
        self.what = ""

    def set_postfix_str(self, what: str) -> None:
        self.what = what
        if self.bar is not None:
            self.bar.set_postfix_str(what)

    def update(self, n: int = 1) -> None:
        self.done += n
        if self.bar is not None:
            self.bar.update(n)
        elif self.lines:
            self.log(f"  point {self.done}/{self.total} done {self.what}".rstrip())

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _reference_name(reference: str | int) -> str:
    return "exact" if reference == "exact" else f"mitsuba-{int(reference)}spp"


def run_sweep(
    spec: SweepSpec,
    results: str | Path,
    *,
    backend: str = "local",
    workers: int = 2,
    progress: bool = True,
    contexts: dict[str, SceneContext] | None = None,
    log: Callable[[str], None] = lambda s: print(s, file=sys.stderr),
) -> tuple[list[Row], dict[str, SceneContext]]:
    """Runs every point of ``spec`` not already in ``results`` (by :data:`KEY`), writing the
    table after each point; returns all rows (old and new) and the scene contexts."""
    if backend not in ("local", "dask"):
        raise ValueError(f"backend must be 'local' or 'dask', got {backend!r}")
    ref_name = _reference_name(spec.reference)
    old = read_results(results)
    done = {_row_key(r) for r in old}
    todo = [p for p in spec.points() if _point_key(p, ref_name) not in done]
    log(f"sweep: {len(todo)} point(s) to run, {len(done)} already in {results}")
    rows = list(old)
    ctxs = dict(contexts or {})
    for name in sorted({p.scene for p in spec.points()} - set(ctxs)):
        t0 = time.perf_counter()
        ctxs[name] = prepare_scene(name, spec.scenes[name], spec.reference)
        log(f"scene {name}: reference {ref_name} in {time.perf_counter() - t0:.1f} s")
    meta = {"reference": ref_name, "repeats": spec.repeats, "backend": backend}
    bar = _Progress(len(todo), progress, log)
    try:
        if backend == "local":
            for p in todo:
                bar.set_postfix_str(
                    f"{p.scene} {p.method} {p.parametrization or ''} "
                    f"{p.size or ''} {p.filter or ''} {p.spp or ''}".strip()
                )
                rows.append(run_point(ctxs[p.scene], p, spec.repeats))
                write_results(results, rows, meta)
                bar.update(1)
        else:
            rows += _run_dask(todo, ctxs, spec.repeats, workers, bar, results, rows, meta)
    finally:
        bar.close()
    write_results(results, rows, meta)
    return sorted(rows, key=_sort_key), ctxs


def _run_dask(
    todo: list[Point],
    ctxs: dict[str, SceneContext],
    repeats: int,
    workers: int,
    bar: Any,
    results: str | Path,
    rows: list[Row],
    meta: dict[str, Any],
) -> list[Row]:
    from dask.distributed import Client, LocalCluster, as_completed

    new: list[Row] = []
    with (
        LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0"
        ) as cluster,
        Client(cluster) as client,
    ):
        shipped = {name: client.scatter(c, broadcast=True) for name, c in ctxs.items()}
        futs = [client.submit(run_point, shipped[p.scene], p, repeats, pure=False) for p in todo]
        for fut in as_completed(futs):
            new.append(fut.result())
            write_results(results, rows + new, meta)
            bar.update(1)
    return new


def error_columns(rows: Sequence[Row]) -> list[tuple[Any, ...]]:
    """The key and error columns of ``rows`` (no times), sorted: what reruns must reproduce."""
    cols = [c for c in COLUMNS if c.startswith(("object_", "frame_"))] + ["image_sha256"]
    # Sorted by the values' reprs: a column may mix types (samples: 4 or "footprint").
    return sorted(((*_row_key(r), *(r.get(c) for c in cols)) for r in rows), key=repr)
