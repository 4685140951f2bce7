"""*Can I get away with a sphere map here, and what does it cost me?* — ``spheremap advise``.

:func:`advise` renders every candidate approximation of a scene's mirror, measures its error
against the scene's Mitsuba reference (from the cache, rendered into the user's cache if
missing) and its cost (map build + frame, medians of repeats), and answers with the cheapest
candidate whose error is within the bound, beside what Mitsuba needs for that error, where on
the object the error sits (the winner's error map), and — when no candidate meets the bound —
why, measured as the decomposition's steps (:mod:`spheremap.study.decomposition`).

**Candidates** come from *families* registered with :func:`register_family`: a family is a
function ``fn(scene) -> [Candidate, ...]`` (the candidates that apply to that scene) and a
renderer ``render(scene, candidate) -> Rendered``. Built in: ``sphere-map`` (the core's
renderer with a sphere map made for the view from the panorama, per pixel or per vertex on
meshes; sizes :data:`SIZES`; builds kxk box for k in :data:`BUILDS` or ``"footprint"``;
bilinear lookups, GL_LINEAR; the capture routes ``fire_ray``/``cube`` render in Mitsuba and
could be a family of their own) and, on an analytic sphere, ``envmap`` (every parametrization,
looked up per pixel with bilinear, trilinear or EWA filtering, as the sweep's ``envmap``
method); both for a mirror. For a rough or diffuse object, ``prefiltered``: the map of its
material (:mod:`spheremap.scene.prefilter`) in every form that applies — ``direction`` (the
split sum), ``texel`` (the plain map blurred), ``ball`` (rough conductors: each texel's true
lobe) at sizes 32..256, and ``sh9`` — at the material's default samples per direction (what a
scene file's ``[approximation] prefilter`` gives), its cost the prefilter's build (the whole
call) plus the frame. Another family plugs in the same way.

**Rays**: every mirror candidate renders as many rays a pixel as the reference traced (one per
pixel centre for delta-only scenes; ``k²`` stratified for a supersampled reference, as the
decomposition's core steps do); a prefiltered map renders one ray per pixel centre, as a
real-time renderer draws it (:data:`PREFILTERED_RAYS`), its error against the supersampled
reference measured with that. **The error** is measured on the mirror's interior: the core's
pixel-centre hit mask eroded by one pixel (silhouette pixels, whose value depends on which
object the pixel's footprint hits, are left out, as in the decomposition), with
:func:`spheremap.metrics.compare`'s ``object_*`` metrics or ``object_flip`` (HDR-FLIP's mean
there, exposures from the reference).

**Mitsuba at that error**: for a scene whose reference is one ray per pixel centre (every
delta-only library scene), that render *is* the reference: Mitsuba needs 1 ray per pixel, and
its time is measured. For a supersampled reference, a short spp curve (:data:`SPP_CURVE`,
seeded apart from the reference) is rendered; the spp at the answer's error is found on its
error against spp (log-log: :func:`spheremap.study.headline.loglog_solve`), which is the same
on every run (a seeded render), and the time at that spp on its measured times against spp
(which a busy machine moves).

**None meets the bound**: the reason is measured as the decomposition's steps (the glossy
chain's, :func:`spheremap.study.glossy.decompose_glossy`, for a rough or diffuse object): the
one that holds the most error among those no map removes (nearby objects' parallax S0→S1,
self-reflection or interreflection S1→S2, the renderers S2→S3), the mirror's pixels that see
the mirror itself (a concave mirror: any map shades them with the environment), and the best
error by map size beside the exact lookups' (an infinitely fine map, the core's ``exact``
method; for a rough or diffuse object the core's exact render, and the best by prefilter
form), which shows whether a finer map would help.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap import _core, metrics
from spheremap.envmap import EnvMap
from spheremap.scene.model import Scene
from spheremap.scene.render import latlong_map, map_view, render_scene
from spheremap.study import decomposition
from spheremap.study.headline import loglog_solve

__all__ = [
    "BUILDS",
    "FAMILIES",
    "METRICS",
    "PREFILTERED_RAYS",
    "SIZES",
    "SPP_CURVE",
    "Advice",
    "Candidate",
    "Family",
    "Rendered",
    "advise",
    "evaluate",
    "parse_bound",
    "register_family",
]

FloatImage = npt.NDArray[np.float32]
BoolImage = npt.NDArray[np.bool_]

#: Sphere-map sizes tried (texels a side).
SIZES = (32, 64, 128, 256, 512, 1024)
#: Builds tried: kxk box points a texel, or the footprint-following filter.
BUILDS: tuple[int | str, ...] = (1, 2, 4, "footprint")
#: Rays per pixel of the prefiltered family's renders: one, at the pixel centre, as a
#: real-time renderer draws a prefiltered map (the glossy speed study's rule,
#: :func:`spheremap.study.glossy.speed_rows`); the error against the supersampled reference
#: includes what that one ray misses of each pixel's footprint.
PREFILTERED_RAYS = 1
#: Mitsuba's short spp curve for supersampled references.
SPP_CURVE = (1, 2, 4, 8, 16, 32)
#: Seed of that curve (the cached references use other seeds: see the cache's manifests).
SPP_SEED = 7
#: The metrics a bound can name.
METRICS = (
    "object_relmse",
    "object_rmse",
    "object_mean_abs",
    "object_max_abs",
    "object_p99_abs",
    "object_flip",
)
#: Timed runs per candidate, the median taken ...
REPEATS = 3
#: ... or fewer once their times add up to this many seconds.
BUDGET_S = 0.3


@dataclass(frozen=True)
class Candidate:
    """One approximation: its family, shading method, parametrization, map size, build and
    lookup filter; for a rough or diffuse object also the prefiltered form and its samples
    per direction (the ``prefiltered`` family)."""

    family: str
    method: str
    parametrization: str
    size: int
    build: int | str
    filter: str = "bilinear"
    #: The ``[approximation] prefilter`` form (:data:`spheremap.scene.model.PREFILTERS`), or
    #: None for a mirror's plain map.
    prefilter: str | None = None
    #: Its samples per direction (the material's default, which a scene file implies).
    prefilter_samples: int | None = None

    @property
    def label(self) -> str:
        how = "per vertex" if self.method == "spheremap-vertex" else "per pixel"
        if self.prefilter == "sh9":
            return f"SH9 (27 numbers), {how}"
        if self.prefilter is not None:
            what = {"direction": "direction-space", "ball": "ball", "texel": "texel-blurred"}
            extra = (
                f"{self.build}x{self.build} box map blurred"
                if self.prefilter == "texel"
                else f"{self.prefilter_samples} samples a texel"
            )
            return f"{what[self.prefilter]} map {self.size}², {extra}, {how}"
        build = "footprint build" if self.build == "footprint" else f"{self.build}x{self.build} box"
        return f"{self.parametrization} {self.size}², {build}, {self.filter}, {how}"

    def approximation(self) -> dict[str, Any]:
        """The scene file's ``[approximation]`` keys that make this candidate."""
        keys: dict[str, Any] = {"method": self.method, "size": self.size}
        if self.prefilter is not None:
            return {**keys, "prefilter": self.prefilter}
        return {**keys, "samples": self.build, "build": "latlong"}


@dataclass(frozen=True, eq=False)
class Rendered:
    """A candidate's render: the image, its map build and frame times (seconds)."""

    image: FloatImage
    build_s: float
    frame_s: float


@dataclass(frozen=True)
class Family:
    name: str
    candidates: Callable[[Scene], list[Candidate]]
    render: Callable[[Scene, Candidate], Rendered]


FAMILIES: dict[str, Family] = {}


def register_family(
    name: str, render: Callable[[Scene, Candidate], Rendered]
) -> Callable[[Callable[[Scene], list[Candidate]]], Callable[[Scene], list[Candidate]]]:
    """Registers a candidate family: the decorated ``fn(scene) -> candidates`` and its
    ``render(scene, candidate)``."""

    def deco(fn: Callable[[Scene], list[Candidate]]) -> Callable[[Scene], list[Candidate]]:
        FAMILIES[name] = Family(name, fn, render)
        return fn

    return deco


# --------------------------------------------------------------------------------------------
# The built-in families
# --------------------------------------------------------------------------------------------


def _render_sphere_map(scene: Scene, c: Candidate) -> Rendered:
    s = replace(scene, approximation=replace(scene.approximation, size=c.size, samples=c.build))
    smap = latlong_map(s, c.size, c.build, view=map_view(s, c.method))
    t0 = time.perf_counter()
    out = render_scene(s, c.method, smap=smap, samples=decomposition.core_samples(s))
    return Rendered(out.color, smap.time_s, time.perf_counter() - t0)


def _map_methods(scene: Scene) -> list[str]:
    """The map methods for the scene's object: per pixel, and per vertex on a mesh."""
    obj = scene.objects[scene.mirror_index()]
    return ["spheremap-pixel"] + (["spheremap-vertex"] if obj.kind != "sphere" else [])


def _sphere_map_candidates(scene: Scene) -> list[Candidate]:
    if not scene.material.is_mirror:
        return []  # a rough or diffuse object's map is the prefiltered family's
    methods = _map_methods(scene)
    return [
        Candidate("sphere-map", m, "sphere_gl", n, b)
        for m in methods
        for n in SIZES
        for b in BUILDS
    ]


register_family("sphere-map", _render_sphere_map)(_sphere_map_candidates)


def _render_envmap(scene: Scene, c: Candidate) -> Rendered:
    from spheremap.study.sweep import mirror_geometry

    cam = scene.camera
    view = np.asarray(_core.camera_frame(cam.origin, cam.target, cam.up), dtype=np.float64)
    env = EnvMap("latlong_mitsuba", scene.environment.image())
    t0 = time.perf_counter()
    v = view if c.parametrization == "sphere_gl" else None
    m = env.resample(c.parametrization, c.size, samples=c.build, view=v)  # type: ignore[arg-type]
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    g = mirror_geometry(scene)
    rot = view if v is not None else np.eye(3)
    r, dx, dy = (a[g.mask] @ rot for a in (g.r, g.dr_dx, g.dr_dy))
    diff = c.filter in ("trilinear", "ewa")
    vals = m.lookup(r, c.filter, dx if diff else None, dy if diff else None)
    img = render_scene(scene, "exact", samples=1).color.copy()  # off the object: the panorama
    img[g.mask] = vals
    return Rendered(img, build_s, time.perf_counter() - t0)


def _envmap_candidates(scene: Scene) -> list[Candidate]:
    obj = scene.objects[scene.mirror_index()]
    if (
        obj.kind != "sphere"
        or len(scene.objects) != 1
        or scene.environment.rotated
        or scene.camera.samples != 1
    ):
        # mirror_geometry's: one analytic sphere in a distant environment, pixel centres.
        return []
    # Every other parametrization with bilinear lookups, and the sphere map with the
    # footprint-aware lookups (its bilinear one is the sphere-map family's), up to 256².
    others = [k for k in _core.kinds() if k != "sphere_gl"]
    return [
        Candidate("envmap", "spheremap-pixel", k, n, 4, "bilinear")
        for k in others
        for n in SIZES[:4]
    ] + [
        Candidate("envmap", "spheremap-pixel", "sphere_gl", n, 4, f)
        for n in SIZES[:4]
        for f in ("trilinear", "ewa")
    ]


register_family("envmap", _render_envmap)(_envmap_candidates)


def _render_prefiltered(scene: Scene, c: Candidate) -> Rendered:
    from spheremap.scene.prefilter import prefilter
    from spheremap.scene.render import render_material

    assert c.prefilter is not None, c
    t0 = time.perf_counter()
    pf = prefilter(scene, c.prefilter, size=c.size, view=map_view(scene, c.method))
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = render_material(scene, c.method, samples=PREFILTERED_RAYS, prefiltered=pf)
    return Rendered(out.color, build_s, time.perf_counter() - t0)


def _prefiltered_candidates(scene: Scene) -> list[Candidate]:
    from spheremap.scene.prefilter import DEFAULT_SAMPLES

    mat = scene.material
    if not (mat.is_rough or mat.is_diffuse):
        return []
    methods = _map_methods(scene)
    forms = ["direction", "texel"] + (["ball"] if mat.is_rough else [])
    m = DEFAULT_SAMPLES[mat.kind]
    k = scene.approximation.samples
    return [
        Candidate("prefiltered", meth, "sphere_gl", n, k, prefilter=f, prefilter_samples=m)
        for meth in methods
        for f in forms
        for n in SIZES[:4]
    ] + [
        # SH9 has no texture coordinates to interpolate: per pixel only.
        Candidate(
            "prefiltered",
            "spheremap-pixel",
            "sphere_gl",
            scene.approximation.size,
            k,
            prefilter="sh9",
        )
    ]


register_family("prefiltered", _render_prefiltered)(_prefiltered_candidates)


# --------------------------------------------------------------------------------------------
# Measuring
# --------------------------------------------------------------------------------------------


def parse_bound(text: str) -> tuple[str, float]:
    """``"object_relmse=1e-3"`` -> ``("object_relmse", 0.001)``; ValueError otherwise."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or name not in METRICS:
        raise ValueError(f"a bound is METRIC=VALUE with METRIC one of {', '.join(METRICS)}")
    try:
        bound = float(value)
    except ValueError:
        raise ValueError(f"the bound of {name} is not a number: {value!r}") from None
    if not (math.isfinite(bound) and bound >= 0.0):
        raise ValueError(f"the bound of {name} must be a finite number >= 0, got {value!r}")
    return name, bound


@dataclass
class _Ref:
    image: FloatImage
    region: BoolImage
    flip: metrics.FlipExposures


def _metric(img: FloatImage, ref: _Ref, metric: str) -> float:
    if metric == "object_flip":
        _, fmap = metrics.flip_hdr(img, ref.image, **ref.flip._asdict())
        return float(fmap[ref.region].mean())
    return float(metrics.compare(img, ref.image, ref.region)[metric])


def evaluate(
    scene: Scene, c: Candidate, ref: _Ref, metric: str, repeats: int = REPEATS
) -> dict[str, Any]:
    """One candidate: up to ``repeats`` timed runs (medians of build and frame times; fewer
    once they took :data:`BUDGET_S`), and its error against ``ref`` on the region."""
    fam = FAMILIES[c.family]
    # Up to `repeats` runs, fewer once they have taken BUDGET_S (a supersampled scene's
    # frames take ~1 s each): the core has no JIT to warm up, only its first allocation.
    runs = [fam.render(scene, c)]
    while len(runs) < max(1, repeats) and sum(r.build_s + r.frame_s for r in runs) < BUDGET_S:
        runs.append(fam.render(scene, c))
    last = runs[-1]
    metrics.check_finite(last.image, f"{c.label} render")
    build = statistics.median(r.build_s for r in runs)
    frame = statistics.median(r.frame_s for r in runs)
    return {
        "candidate": c,
        "build_s": build,
        "frame_s": frame,
        "cost_s": build + frame,
        "error": _metric(last.image, ref, metric),
        "image": last.image,
    }


@dataclass
class Advice:
    """The answer of :func:`advise` (see the module docs). ``met`` says whether a candidate
    is within the bound; ``best`` is the cheapest that is (or, when none is, the one with the
    lowest error), with its ``error``, ``build_s``, ``frame_s``; ``mitsuba`` what Mitsuba
    needs at that error; ``floor`` the exact lookups' error; ``reason`` why none meets;
    ``error_map`` where on the object the error sits; ``rows`` every candidate measured."""

    scene: str
    metric: str
    bound: float
    met: bool
    best: dict[str, Any]
    mitsuba: dict[str, Any]
    floor: float
    reason: str | None
    error_map: FloatImage
    region: BoolImage
    rows: list[dict[str, Any]] = field(default_factory=list)
    time_s: float = 0.0

    def sentence(self) -> str:
        b = self.best
        c: Candidate = b["candidate"]
        head = (
            f"{self.scene}: {c.label} ({c.family}): {self.metric} {b['error']:.4g} "
            f"(bound {self.bound:.4g}); map build {b['build_s'] * 1e3:.1f} ms, frame "
            f"{b['frame_s'] * 1e3:.1f} ms"
        )
        m = self.mitsuba
        mit = f"Mitsuba needs {m['spp']} spp ({m['time_s'] * 1e3:.1f} ms; {m['how']})"
        if self.met:
            return f"{head}. {mit}."
        return f"no sphere map meets this: {self.reason}. Closest: {head}."

    def as_dict(self) -> dict[str, Any]:
        """The answer as JSON-ready data (no images)."""

        def row(r: dict[str, Any]) -> dict[str, Any]:
            c: Candidate = r["candidate"]
            return {
                **dataclasses.asdict(c),
                "label": c.label,
                **{k: r[k] for k in ("build_s", "frame_s", "cost_s", "error")},
            }

        return {
            "scene": self.scene,
            "metric": self.metric,
            "bound": self.bound,
            "met": self.met,
            "answer": row(self.best),
            "approximation": self.best["candidate"].approximation(),
            "mitsuba": self.mitsuba,
            "floor": self.floor,
            "reason": self.reason,
            "sentence": self.sentence(),
            "candidates": [row(r) for r in self.rows],
            "time_s": self.time_s,
        }


def _mitsuba_need(scene: Scene, ref: _Ref, metric: str, error: float) -> dict[str, Any]:
    from spheremap.mitsuba.scene import render_ground_truth, with_samples

    if scene.camera.samples == 1:
        gt = render_ground_truth(scene)
        gt = render_ground_truth(scene)  # the second: Dr.Jit's compilation cached
        return {
            "spp": 1,
            "time_s": gt.time_s,
            "how": "the reference is one ray per pixel centre, so that render is exact",
        }
    curve = []
    for spp in SPP_CURVE:
        gt = render_ground_truth(with_samples(scene, spp, SPP_SEED))
        curve.append((spp, gt.time_s, _metric(gt.image, ref, metric)))
    return _need_on_curve(curve, error)


def _need_on_curve(curve: list[tuple[int, float, float]], error: float) -> dict[str, Any]:
    """What Mitsuba needs to reach ``error`` on its ``(spp, time, error)`` curve: the spp
    from the errors, which do not depend on the machine's load (a seeded render), then the
    time at that spp (:func:`_time_at_spp`); not the spp from the times, which a busy machine
    moves: sorted by a noisy time, a short curve's errors can stop falling, and then no time
    reaches the error."""
    try:
        at = loglog_solve([(s, e) for s, _, e in curve], error, falling=True)
        if not math.isfinite(at["x"]):
            # A fit that falls by rounding alone (a flat curve) puts the error at infinity.
            raise ValueError("the curve's error does not fall with spp: no spp reaches it")
    except ValueError as why:
        return {"spp": None, "time_s": math.nan, "how": f"{why}", "curve": curve}
    spp = at["x"]
    return {
        "spp": round(spp, 1),
        "time_s": _time_at_spp(curve, spp),
        "how": ("extrapolated from" if at["extrapolated"] else "interpolated in")
        + f" a {len(curve)}-point spp curve ({SPP_CURVE[0]}..{SPP_CURVE[-1]} spp)",
        "curve": curve,
    }


def _time_at_spp(curve: Sequence[tuple[int, float, float]], spp: float) -> float:
    """The time of the ``(spp, time, error)`` curve at ``spp``: a render's time is a fixed
    part plus a part per sample, ``a + b·spp``, fitted robustly (Theil-Sen: ``b`` the median
    of the slopes between every two points, ``a`` the median of ``time - b·spp``), so that
    one render slowed by a busy machine moves it little. Past the curve it is extended as a
    line, not as a power law through the short curve's fixed-cost-dominated points (which
    puts 12x the samples at 3.5x the time)."""
    pts = [(float(c[0]), float(c[1])) for c in curve]
    slopes = [(tj - ti) / (sj - si) for i, (si, ti) in enumerate(pts) for sj, tj in pts[i + 1 :]]
    b = statistics.median(slopes)
    if not b > 0:
        # All slopes noise: time in proportion to spp, from the median time per sample.
        return spp * statistics.median(t / s for s, t in pts)
    a = statistics.median(t - b * s for s, t in pts)
    return max(a, 0.0) + b * spp


def _reason(
    scene: Scene, reference: FloatImage, metric: str, floor: float, rows: list[dict[str, Any]]
) -> str:
    """Why no candidate meets the bound: the decomposition's steps that no map removes
    (nearby objects, self-reflection, the renderers), the pixels where the mirror sees
    itself (which every map shades with the environment), and whether the maps have
    stopped improving with size."""
    if scene.material.is_mirror:
        d = decomposition.decompose(scene, reference=reference)
        steps = [r for r in d.rows() if r["step"] in ("S0->S1", "S1->S2", "S2->S3")]
        seen_self = d.occluded_pixels
    else:
        from spheremap.study.glossy import decompose_glossy

        # The glossy chain's steps of the same names (no matcap steps: not asked here).
        g = decompose_glossy(scene, reference=reference, matcap=False)
        steps = [r for r in g.rows() if r["step"] in ("S0->S1", "S1->S2", "S2->S3")]
        seen_self = 0
    key = "relmse" if metric == "object_relmse" else "rmse"
    top = max(steps, key=lambda r: r[key])
    where = "mirror" if scene.material.is_mirror else "object"
    parts = [
        f"of the errors no map removes, the largest is {top['source']} ({top['step']}: "
        f"{key} {top[key]:.4g} on the {where}'s interior)"
    ]
    if seen_self:
        parts.append(
            f"{seen_self} pixels of the mirror see the mirror itself, which any map "
            "shades with the environment"
        )
    by_size: dict[int, float] = {}
    by_form: dict[str, float] = {}
    for r in rows:
        c: Candidate = r["candidate"]
        if not math.isfinite(r["error"]):
            continue
        if c.prefilter is not None:
            by_form[c.prefilter] = min(by_form.get(c.prefilter, math.inf), r["error"])
        if c.prefilter != "sh9":  # SH9 has no map size
            by_size[c.size] = min(by_size.get(c.size, math.inf), r["error"])
    sizes = sorted(by_size)
    trend = ", ".join(f"{n}²: {by_size[n]:.3g}" for n in sizes)
    exact = "exact lookups" if scene.material.is_mirror else "the core's exact render"
    parts.append(f"the best error by map size: {trend} ({exact}: {floor:.3g})")
    if by_form:
        forms = ", ".join(f"{f}: {e:.3g}" for f, e in sorted(by_form.items(), key=lambda x: x[1]))
        parts.append(f"by prefilter form: {forms}")
    return "; ".join(parts)


def advise(
    scene: Scene | str,
    metric: str,
    bound: float,
    *,
    root: Path | None = None,
    log: Callable[[str], None] | None = None,
    families: Sequence[str] | None = None,
    repeats: int = REPEATS,
) -> Advice:
    """The cheapest candidate meeting ``metric <= bound`` on ``scene`` (a :class:`Scene` with
    its reference rendered here, or a library scene's name or a scene file whose reference
    comes from the cache at ``root``, rendered first if missing; see the module docs)."""
    t_start = time.perf_counter()
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r}; choose from {', '.join(METRICS)}")
    if isinstance(scene, str):
        _, sc, ref_img, _ = decomposition.variant_scene(scene, root=root, log=log or print)
        name = Path(scene).stem if scene.endswith(".toml") else scene
    else:
        from spheremap.mitsuba.scene import render_ground_truth

        sc, name = scene, scene.name
        ref_img = render_ground_truth(scene).image
    exact = render_scene(sc, "exact", samples=decomposition.core_samples(sc))
    region = decomposition.erode(exact.mask, 1)
    ref = _Ref(ref_img, region, metrics.flip_exposures(ref_img, region))
    floor = _metric(exact.color, ref, metric)
    cands = [c for f in (families or list(FAMILIES)) for c in FAMILIES[f].candidates(sc)]
    if not cands:
        raise ValueError(
            f"scene {name!r}: no candidate applies to its {sc.material.kind} object (families "
            f"{', '.join(families or list(FAMILIES))}); a matcap material is its own approximation"
        )
    if log:
        what = "exact lookups'" if sc.material.is_mirror else "the core's exact render's"
        log(f"{name}: {len(cands)} candidates, {what} {metric} {floor:.4g}")
    # Cost first (all candidates); the error in order of cost, stopping at the first within
    # the bound when the metric is slow (FLIP); relMSE and the like for all (cheap).
    rows = []
    slow = metric == "object_flip"
    for c in cands:
        r = evaluate(sc, c, ref, "object_rmse" if slow else metric, repeats)
        if slow:
            r["error"] = math.nan
        rows.append(r)
    rows.sort(key=lambda r: r["cost_s"])
    best = None
    for r in rows:
        if slow:
            r["error"] = _metric(r["image"], ref, metric)
        if r["error"] <= bound:
            best = r
            break
    met = best is not None
    reason = None
    if best is None:
        done = [r for r in rows if math.isfinite(r["error"])]
        best = min(done, key=lambda r: r["error"])
        reason = _reason(sc, ref_img, metric, floor, rows)
    mitsuba = (
        _mitsuba_need(sc, ref, metric, best["error"])
        if met
        else {
            "spp": None,
            "time_s": math.nan,
            "how": "not asked: no candidate meets the bound",
        }
    )
    emap = metrics.error_map(best["image"], ref_img)
    emap = np.where(region, emap, 0.0).astype(np.float32)
    images_dropped = [{k: v for k, v in r.items() if k != "image"} for r in rows]
    return Advice(
        scene=name,
        metric=metric,
        bound=bound,
        met=met,
        best={k: v for k, v in best.items() if k != "image"},
        mitsuba=mitsuba,
        floor=floor,
        reason=reason,
        error_map=emap,
        region=region,
        rows=images_dropped,
        time_s=time.perf_counter() - t_start,
    )
