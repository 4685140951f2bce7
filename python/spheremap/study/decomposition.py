"""The error of a scene's sphere-map approximation, split by source.

Per scene, a chain of renders goes from Mitsuba's full scene (the reference) to the
approximation under test, changing **one source per step**, so that each step's error (the
difference between consecutive renders) is that source's share:

====  =========================================================  ===============================
step  render                                                     the step into it removes
====  =========================================================  ===============================
S0    Mitsuba, the full scene (the cached reference)             --
S1    Mitsuba, the mirror alone in the environment               nearby objects (their
                                                                 reflections, i.e. parallax)
S2    Mitsuba, mirror alone, ``max_depth = 2``                   self-reflection (2nd+ bounce)
S3    the core's ``exact``                                       nothing: the renderers agree
S4    the core's ``spheremap-pixel``, panorama-route map at      parametrization / resolution /
      ``approximation.size``                                     resampling
S5    as S4 with the scene's build route (``fire_ray``/``cube``)  build route (nearby objects
                                                                 come back, at infinity)
S6    the scene's method (``spheremap-vertex``, ``-stale``,      per-vertex interpolation, or
      ``-eyelocked``)                                            view dependence
S6g   as the last of S4..S6 with ``texgen = "gl"``: GL's own     float32 texgen (GL) near the
      float32 arithmetic on the float32 eye-space positions and  rim: the digits GL's
      normals (``spheremap-pixel``/``-vertex`` only; the same    arithmetic loses where the
      map)                                                       reflection nears -Z
S7    (``gl=True``) Mesa's OpenGL drawing the same method        the emulation: GL's float32
      (``spheremap-vertex``: fixed-function texgen; otherwise    texgen near the rim, the
      the GLSL ``spheremap-pixel`` shader), GL_LINEAR, the same  sphere's tessellation
      map                                                        (:mod:`spheremap.gl`)
S8    (``gl=True``) as S7 with GL_LINEAR_MIPMAP_LINEAR           GPU mip selection across the
      (``glGenerateMipmap``), what a user picks against          rim: minification blur, and the
      aliasing                                                   back direction smeared over the
                                                                 rim, whose neighbouring texels
                                                                 show opposite directions
====  =========================================================  ===============================

Steps that change nothing for a scene are left out (S5 for the panorama route, S6 for
``spheremap-pixel``, S6g for the methods that look up a rotated R, which have no GL texgen);
S3..S6 use the stable texgen whatever the scene's ``texgen`` says, so that S6g is GL's
arithmetic's share alone; S1 and S2 are kept even where they are identical by construction (a
distant scene, a convex mirror) so the table shows the zero. Everything else is held fixed:
the camera and its sampling (for a supersampled reference, Mitsuba's passes stay as they are
and every core render uses ``k x k`` stratified rays with ``k = isqrt(samples * passes)``,
the same number of rays per pixel, so the S2 -> S3 step is at Mitsuba's noise there and at
float32 level at pixel centres), ``max_depth`` until S2, the map's size and samples.

On a concave mirror (torus, bowl) ``exact`` is black where the reflected ray meets the
mirror again, as Mitsuba's ``max_depth = 2`` is, while a sphere map shades every hit with
the environment: the S3 -> S4 step there also holds those pixels (the second half of the
self-reflection error). ``occluded_pixels`` in each row counts the region's pixels that
``exact`` leaves black while the sphere map does not (those, plus any whose interpolated
shading normal faces away from the ray).

**The metric region** is the mirror's interior: the pixel-centre hit masks of both
renderers on the mirror alone (Mitsuba's S1 and the core's S3) intersected, then eroded by
one pixel (8-neighbourhood; the frame's border counts as outside). Silhouette pixels, whose
value depends on which object a ray through the pixel's footprint hits, are excluded and
counted (``excluded_pixels``). Every step is measured on this one region, so the triangle
inequality ``rmse(S0, Sn) <= sum of the steps' rmse`` holds exactly.

Rows (:meth:`Decomposition.rows`, :func:`decomposition_table`) are tidy dicts with the
columns :data:`COLUMNS`: ``scene`` (the library scene or :data:`VARIANTS` entry decomposed),
``library_scene``, ``method``, ``build``, ``size``, ``step`` ("S3->S4"), ``source``, ``from``,
``to``, the region's ``rmse``, ``relmse``, ``mean_abs``, ``max_abs``, ``p99_abs``, ``error``
(= ``rmse``, the column :func:`spheremap.plots.plot_error_by_source` reads), ``flip`` (HDR-FLIP
on the region, exposures fixed from S0; None unless asked for), ``noise_rmse`` (what the two
renders' own Monte-Carlo noise alone would give if independent; 0 at pixel centres),
``time_s`` (of the step's render, map build included), ``region_pixels``,
``excluded_pixels``, ``occluded_pixels``. The last row of a scene is its ``total``
(S0 -> final), with ``steps_rmse_sum`` beside it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap import metrics
from spheremap._util.files import write_csv, write_json
from spheremap.mitsuba.cache import ensure_reference, load_reference
from spheremap.mitsuba.capture import build_map
from spheremap.mitsuba.scene import render_ground_truth
from spheremap.scene.library import mirror_scene_names as library_names
from spheremap.scene.model import Scene
from spheremap.scene.render import render_scene

__all__ = [
    "COLUMNS",
    "SOURCES",
    "VARIANTS",
    "Decomposition",
    "Step",
    "decompose",
    "decomposition_table",
    "erode",
    "format_table",
    "metric_region",
    "write_table",
]

#: What the step *into* each render removes (its source of error).
SOURCES = {
    "S1": "nearby objects (parallax)",
    "S2": "self-reflection",
    "S3": "renderers (Mitsuba vs core exact)",
    "S4": "parametrization / resolution",
    "S5": "build route",
    "S6": "method",
    "S6g": "float32 texgen (GL) near the rim",
    "S7": "GL vs the emulation (float32 texgen, tessellation)",
    "S8": "GPU mip selection across the rim",
}
#: Source names of S6 by method.
METHOD_SOURCES = {
    "spheremap-vertex": "per-vertex interpolation",
    "spheremap-stale": "view dependence (stale map)",
    "spheremap-eyelocked": "view dependence (eye-locked map)",
}
#: Variants decomposed beside the library scenes' own approximations (the library has no
#: scene whose own method is not spheremap-pixel): name -> (scene, approximation changes).
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "lowpoly+vertex": ("lowpoly", {"method": "spheremap-vertex"}),
    "moved_camera+stale": ("moved_camera", {"method": "spheremap-stale", "map_from": (0, 0, 4)}),
    "moved_camera+eyelocked": (
        "moved_camera",
        {"method": "spheremap-eyelocked", "map_from": (0, 0, 4)},
    ),
}
COLUMNS = (
    "scene",
    "library_scene",
    "method",
    "build",
    "size",
    "step",
    "source",
    "from",
    "to",
    "rmse",
    "relmse",
    "mean_abs",
    "max_abs",
    "p99_abs",
    "error",
    "flip",
    "noise_rmse",
    "time_s",
    "region_pixels",
    "excluded_pixels",
    "occluded_pixels",
    "steps_rmse_sum",
)


@dataclass(frozen=True, eq=False)
class Step:
    """One render of the chain: ``key`` (S0..S6), what it is, its image, its pixel-centre
    mask of the mirror (None for S0, the full scene), and its time (render, plus map build)."""

    key: str
    label: str
    image: npt.NDArray[np.float32]
    mask: npt.NDArray[np.bool_] | None
    time_s: float
    #: Per-pixel variance of the image's own Monte-Carlo noise (Mitsuba supersampled: the
    #: variance of the mean of its passes); None when deterministic (pixel centres, the core).
    noise_var: npt.NDArray[np.float32] | None = None


def erode(mask: npt.NDArray[np.bool_], pixels: int = 1) -> npt.NDArray[np.bool_]:
    """``mask`` eroded by ``pixels`` in the 8-neighbourhood (3x3 square); outside the frame
    counts as False, so pixels on the border are removed too."""
    m = np.asarray(mask, dtype=bool)
    for _ in range(pixels):
        p = np.pad(m, 1, constant_values=False)
        h, w = m.shape
        out = np.ones_like(m)
        for dy in (0, 1, 2):
            for dx in (0, 1, 2):
                out &= p[dy : dy + h, dx : dx + w]
        m = out
    return m


def metric_region(
    mitsuba_mask: npt.NDArray[np.bool_], core_mask: npt.NDArray[np.bool_]
) -> tuple[npt.NDArray[np.bool_], int]:
    """The region every step is measured on, and how many mirror pixels it leaves out: both
    pixel-centre masks intersected, eroded by one pixel (see the module docs)."""
    region = erode(mitsuba_mask & core_mask, 1)
    excluded = int((mitsuba_mask | core_mask).sum() - region.sum())
    return region, excluded


def mirror_alone(scene: Scene) -> Scene:
    """``scene`` without its other objects (``max_depth`` kept: one change per step)."""
    return replace(scene, objects=(scene.objects[scene.mirror_index()],))


def with_depth(scene: Scene, max_depth: int) -> Scene:
    """``scene`` with Mitsuba's ``max_depth`` (and ``rr_depth``) set to ``max_depth``."""
    return replace(
        scene, reference=replace(scene.reference, max_depth=max_depth, rr_depth=max_depth)
    )


def core_samples(scene: Scene) -> int:
    """Rays per pixel of the core's renders: 1 at pixel centres, else ``k²`` with
    ``k = isqrt(samples * passes)`` (as many as Mitsuba's reference traced)."""
    c = scene.camera
    if c.samples == 1:
        return 1
    k = math.isqrt(c.samples * scene.reference.passes)
    return k * k


@dataclass(frozen=True, eq=False)
class Decomposition:
    """The chain of one scene (or variant) and the region it is measured on."""

    name: str
    scene: Scene
    steps: list[Step]
    region: npt.NDArray[np.bool_]
    excluded_pixels: int
    occluded_pixels: int
    flip: bool = False

    def _row(self, a: Step, b: Step, step: str, source: str) -> dict[str, Any]:
        m = metrics.compare(b.image, a.image, self.region)
        flip = None
        if self.flip:
            ref = self.steps[0].image
            e = metrics.flip_exposures(ref, self.region)
            _, fmap = metrics.flip_hdr(
                b.image,
                a.image,
                start_exposure=e.start_exposure,
                stop_exposure=e.stop_exposure,
                num_exposures=e.num_exposures,
            )
            flip = float(fmap[self.region].mean())
        ap = self.scene.approximation
        return {
            "scene": self.name,
            "library_scene": self.scene.name,
            "method": ap.method,
            "build": ap.build,
            "size": ap.size,
            "step": step,
            "source": source,
            "from": a.label,
            "to": b.label,
            "rmse": m["object_rmse"],
            "relmse": m["object_relmse"],
            "mean_abs": m["object_mean_abs"],
            "max_abs": m["object_max_abs"],
            "p99_abs": m["object_p99_abs"],
            "error": m["object_rmse"],
            "flip": flip,
            "noise_rmse": self.noise_rmse(a, b),
            "time_s": b.time_s,
            "region_pixels": int(self.region.sum()),
            "excluded_pixels": self.excluded_pixels,
            "occluded_pixels": self.occluded_pixels,
            "steps_rmse_sum": None,
        }

    def rows(self) -> list[dict[str, Any]]:
        """One row per step, then the ``total`` row (S0 -> final, ``steps_rmse_sum`` set)."""
        out = []
        for a, b in zip(self.steps, self.steps[1:], strict=False):
            out.append(self._row(a, b, f"{a.key}->{b.key}", self.source(b.key)))
        first, last = self.steps[0], self.steps[-1]
        total = self._row(first, last, f"{first.key}->{last.key}", "total")
        total["time_s"] = sum(s.time_s for s in self.steps[1:])
        total["steps_rmse_sum"] = float(sum(r["rmse"] for r in out))
        return [*out, total]

    def noise_rmse(self, a: Step, b: Step) -> float:
        """The RMSE the two renders' own Monte-Carlo noise alone would give on the region,
        if independent: ``sqrt(mean(var_a + var_b))`` (0 when both are deterministic)."""
        v = np.zeros((*self.region.shape, 3), dtype=np.float64)
        for s in (a, b):
            if s.noise_var is not None:
                v += s.noise_var
        return float(np.sqrt(v[self.region].mean()))

    def source(self, key: str) -> str:
        if key == "S6":
            return METHOD_SOURCES.get(self.scene.approximation.method, SOURCES["S6"])
        return SOURCES[key]

    def step(self, key: str) -> Step:
        return next(s for s in self.steps if s.key == key)

    def error_map(self, a: str, b: str) -> npt.NDArray[np.float32]:
        """Per-pixel |S_b - S_a| (mean over RGB), 0 outside the region."""
        e = metrics.error_map(self.step(b).image, self.step(a).image)
        return np.where(self.region, e, 0.0).astype(np.float32)


def _mitsuba(scene: Scene, label: str, key: str) -> Step:
    gt = render_ground_truth(scene)
    var = None
    if gt.variance is not None:
        var = (gt.variance / np.float32(gt.spp * gt.passes)).astype(np.float32)
    return Step(key, label, gt.image, gt.mask, gt.time_s, var)


def _core(
    scene: Scene,
    key: str,
    label: str,
    method: str,
    route: str | None,
    spp: int,
    smap: Any = None,
) -> tuple[Step, Any]:
    t0 = time.perf_counter()
    if method != "exact" and smap is None:
        smap = build_map(scene, method, route)
    out = render_scene(scene, method, smap=smap, samples=spp)
    return Step(key, label, out.color, out.mask, time.perf_counter() - t0), out


def _gl_steps(scene: Scene, smap: Any) -> list[Step]:
    """S7 and S8: GL drawing the chain's last method (fixed-function texgen for
    ``spheremap-vertex``, else the GLSL per-pixel shader: GL has no stale or eye-locked
    mode of its own, the map is what makes those) with the same map, GL_LINEAR and then
    GL_LINEAR_MIPMAP_LINEAR. GL renders one ray per pixel centre, as the core's S3..S6 do at
    pixel centres (a supersampled scene's GL steps carry its aliasing on top)."""
    from spheremap.gl.render import render_gl

    method = scene.approximation.method
    gl_method = "spheremap-vertex" if method == "spheremap-vertex" else "spheremap-pixel"
    out = []
    for key, filt, what in (("S7", "linear", "GL_LINEAR"), ("S8", "mipmap", "GL mip-mapped")):
        g = render_gl(scene, gl_method, texture_filter=filt, smap=smap)
        label = f"GL {gl_method}, {what} ({g.renderer.split(' (')[0]})"
        out.append(Step(key, label, g.color, g.mask, g.time_s))
    return out


def _progress(out: Callable[[str], None] | None, msg: str) -> None:
    if out is not None:
        out(msg)


def decompose(
    scene: Scene | str,
    *,
    name: str | None = None,
    flip: bool = False,
    reference: npt.NDArray[np.float32] | None = None,
    noise_var: npt.NDArray[np.float32] | None = None,
    out: Callable[[str], None] | None = None,
    gl: bool = False,
) -> Decomposition:
    """The chain of ``scene`` (a :class:`Scene`, or a library scene's name, whose cached
    reference is S0 and must be fresh: :class:`spheremap.mitsuba.cache.StaleReference`
    otherwise). A :class:`Scene` object renders its own S0 unless ``reference`` is given.
    ``flip`` adds HDR-FLIP per step; ``out`` gets one progress line per render; ``gl`` adds
    the GL steps S7 and S8 (:class:`spheremap.gl.GLUnavailable` without a GL)."""
    if isinstance(scene, str):
        _, scene, reference, noise_var = variant_scene(scene)
    if not scene.material.is_mirror:
        raise ValueError(
            f"scene {scene.name!r}: a {scene.material.kind} object has the glossy chain "
            "(spheremap.study.glossy.decompose_glossy); this one is the mirror's"
        )
    name = name or scene.name
    t0 = time.perf_counter()
    if reference is None:
        s0 = _mitsuba(scene, "Mitsuba, full scene", "S0")
    else:
        s0 = Step("S0", "Mitsuba, full scene (cached reference)", reference, None, 0.0, noise_var)
    _progress(out, f"  {name}: S0 {s0.time_s:.2f} s")
    alone = mirror_alone(scene)
    s1 = _mitsuba(alone, "Mitsuba, mirror alone", "S1")
    _progress(out, f"  {name}: S1 mirror alone {s1.time_s:.2f} s")
    s2 = _mitsuba(with_depth(alone, 2), "Mitsuba, mirror alone, max_depth 2", "S2")
    _progress(out, f"  {name}: S2 max_depth 2 {s2.time_s:.2f} s")
    spp = core_samples(scene)
    given = scene
    scene = replace(scene, approximation=replace(scene.approximation, texgen="stable"))
    s3, _ = _core(scene, "S3", "core exact", "exact", None, spp)
    a = scene.approximation
    s4, out4 = _core(
        scene,
        "S4",
        f"core spheremap-pixel, panorama map {a.size}²",
        "spheremap-pixel",
        "latlong",
        spp,
    )
    steps = [s0, s1, s2, s3, s4]
    last_map = out4.map
    if a.build != "latlong":
        s5, out5 = _core(
            scene,
            "S5",
            f"core spheremap-pixel, {a.build} map {a.size}²",
            "spheremap-pixel",
            a.build,
            spp,
        )
        steps.append(s5)
        last_map = out5.map
    if a.method not in ("spheremap-pixel", "exact"):
        s6, out6 = _core(
            scene, "S6", f"core {a.method}, {a.build} map {a.size}²", a.method, a.build, spp
        )
        steps.append(s6)
        last_map = out6.map
    if a.method in ("spheremap-pixel", "spheremap-vertex"):
        gl_texgen = replace(scene, approximation=replace(a, texgen="gl"))
        s6g, _ = _core(
            gl_texgen,
            "S6g",
            f"core {a.method}, {a.build} map {a.size}², GL's float32 texgen",
            a.method,
            a.build,
            spp,
            smap=last_map,
        )
        steps.append(s6g)
    if gl:
        steps += _gl_steps(scene, last_map)
    _progress(out, f"  {name}: core S3..{steps[-1].key} {sum(s.time_s for s in steps[3:]):.2f} s")
    assert s1.mask is not None and s3.mask is not None
    region, excluded = metric_region(s1.mask, s3.mask)
    # Pixels ``exact`` leaves black and the sphere map does not: the reflected ray meets the
    # mirror again, or (meshes) the interpolated shading normal faces away from the ray.
    occluded = int(
        (region & np.all(s3.image == 0.0, axis=-1) & np.any(s4.image > 0.0, axis=-1)).sum()
    )
    _progress(out, f"  {name}: {time.perf_counter() - t0:.2f} s in all")
    return Decomposition(name, given, steps, region, excluded, occluded, flip)


def variant_scene(
    name: str, *, root: Path | None = None, log: Callable[[str], None] | None = None
) -> tuple[str, Scene, npt.NDArray[np.float32], npt.NDArray[np.float32] | None]:
    """A library scene, a :data:`VARIANTS` entry or a scene file of the user's own (a
    ``.toml`` path): (base scene name, scene, cached S0 and the variance of its mean, None at
    pixel centres). The reference comes from the cache at ``root``
    (:func:`spheremap.mitsuba.cache.default_root` by default); with ``log`` a missing or stale
    one is rendered first (:func:`~spheremap.mitsuba.cache.ensure_reference`), else it must be
    fresh."""
    base, changes = VARIANTS.get(name, (name, {}))
    if log is None:
        cached = load_reference(base, root)
    else:
        cached = ensure_reference(base, root, log)
    scene = cached.scene
    if changes:
        scene = replace(scene, approximation=replace(scene.approximation, **changes))
    var = None
    if cached.variance is not None:
        m = cached.manifest
        var = (cached.variance / np.float32(m["spp"] * m["passes"])).astype(np.float32)
    return cached.name, scene, cached.image, var


def decomposition_table(
    scene_names: Sequence[str] | None = None,
    *,
    flip: bool = False,
    variants: bool = True,
    out: Callable[[str], None] | None = None,
    root: Path | None = None,
    render_missing: bool = False,
    gl: bool = False,
) -> tuple[list[dict[str, Any]], list[Decomposition]]:
    """The tidy decomposition rows (see the module docs) of ``scene_names`` (library scenes,
    :data:`VARIANTS` names or scene files; default every library mirror scene — the rough
    and diffuse ones have their own chain, :mod:`spheremap.study.glossy` — then, with
    ``variants``, every variant), and each scene's :class:`Decomposition` (its renders, for
    pictures). Each scene's S0 is its cached reference under ``root``: with
    ``render_missing`` a missing or stale one is rendered first (into a cache that is not the
    checkout's committed one), else it must be fresh. ``gl`` adds the GL steps S7, S8."""
    names = (
        list(scene_names) if scene_names else library_names() + (list(VARIANTS) if variants else [])
    )
    rows: list[dict[str, Any]] = []
    chains: list[Decomposition] = []
    log = (out or print) if render_missing else None
    for n in names:
        _, scene, ref, var = variant_scene(n, root=root, log=log)
        label = Path(n).stem if n.endswith(".toml") else n
        d = decompose(scene, name=label, flip=flip, reference=ref, noise_var=var, out=out, gl=gl)
        rows.extend(d.rows())
        chains.append(d)
    return rows, chains


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """The rows as a fixed-width text table (for the terminal)."""
    head = f"{'scene':24} {'step':8} {'source':34} {'rmse':>10} {'relmse':>10} {'max_abs':>10}"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['scene']:24} {r['step']:8} {r['source'][:34]:34} {r['rmse']:10.3e} "
            f"{r['relmse']:10.3e} {r['max_abs']:10.3e}"
            + (f"   (sum of steps {r['steps_rmse_sum']:.3e})" if r["source"] == "total" else "")
        )
    return "\n".join(lines)


def write_table(rows: Sequence[dict[str, Any]], folder: str | Path) -> tuple[Path, Path]:
    """Writes ``decomposition.csv`` and ``decomposition.json`` (a list of records) under
    ``folder``, atomically; ``pandas.read_csv`` / ``pandas.read_json`` read them directly."""
    folder = Path(folder)
    records = [{k: r.get(k) for k in COLUMNS} for r in rows]
    csv_path = write_csv(folder / "decomposition.csv", records, COLUMNS)
    json_path = write_json(folder / "decomposition.json", records)
    return csv_path, json_path
