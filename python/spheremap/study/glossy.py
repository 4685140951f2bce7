"""The glossy study: rough and diffuse objects, their prefiltered maps and matcaps, against
Mitsuba — the error by source (the chain), the error against roughness, the convergence of
the maps with their size, and speed against error.

The chain
---------
Per scene, renders from Mitsuba's full scene to each approximation, one source changed per
step (the mirror's chain is :mod:`spheremap.study.decomposition`, whose region and steps this
reuses). Two branches leave the core's exact render: the prefiltered maps and the matcap.

=====  =========================================================  ============================
step   render (from)                                              the step into it removes
=====  =========================================================  ============================
S0     Mitsuba, the full scene (the cached reference)             --
S1     Mitsuba, the object alone (S0 itself if it is alone)       nearby objects
S2     Mitsuba, object alone, ``max_depth = 2`` (S1 itself if      interreflection (shape)
       the object is convex)
S3     the core's exact render (Monte Carlo, as many rays per     nothing: the renderers agree
       pixel as Mitsuba traced)                                   (at their noise)
G1     (S3) the split sum per pixel: the direction-space          the split sum's lobe
       prefilter about R (N = V = R, 1024 FIS samples) times      assumption
       the albedo ``E(n·v)``; diffuse: the irradiance             (diffuse: the prefilter's
                                                                  sampling)
G2     (G1) the prefiltered sphere map at ``approximation.size``  parametrization / resolution
       (64 FIS samples per texel), ``spheremap-pixel``            (and 64 FIS samples)
G3     (G2) the texel-space blur of the plain sphere map in       texel-space blur (the rim's
       place of G2's map                                          1/(1-r²) stretch)
G4     (G1) nine SH coefficients (27 numbers) in place of a map   SH9 (bands above 2 dropped)
M1     (S3) the exact render, reflected rays never blocked        self-occlusion (shape)
M2     (M1) ... and every pixel viewed along the camera axis      perspective / view direction
M3     (M2) the matcap method, the core's exact lit sphere at     matcap resolution
       ``approximation.size``                                     (normal lookup, N² texels)
M4     (M3) the split-sum matcap (the core's prefilter route)     the matcap's split sum
=====  =========================================================  ============================

Every step is measured on the region of :func:`spheremap.study.decomposition.metric_region`
(the object's interior). Steps between two Monte-Carlo renders are **noise-aware**: beside the
RMSE each row gives ``noise_rmse`` (what the two renders' own variance alone would give) and
``excess_rmse = sqrt(max(mean(d² - var), 0))`` over the region's values (``d`` the two renders'
difference, ``var`` the sum of their variances: the step's own share, unbiased for the squared
bias), and ``resolved`` says whether that mean exceeds 0 by more than four of its standard
errors, estimated from the same values (HDR noise is heavy-tailed: no Gaussian formula); a
step that is not resolved is reported as "at the noise", not as a number.

Deterministic steps (G*, M3, M4) render 2 x 2 (G1) or 4 x 4 stratified rays per pixel: the
lobes are far wider than a pixel's footprint, so the footprint's averaging is the exact
render's; the region excludes the silhouettes, where it is not.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from spheremap import _core, metrics
from spheremap._util.files import write_csv, write_json
from spheremap.mitsuba.cache import ensure_reference, load_reference
from spheremap.mitsuba.scene import render_ground_truth, with_samples
from spheremap.scene.library import glossy_scene_names
from spheremap.scene.model import Scene
from spheremap.scene.prefilter import build_matcap, prefilter
from spheremap.scene.render import map_view, render_material
from spheremap.study.decomposition import (
    Step,
    core_samples,
    erode,
    metric_region,
    mirror_alone,
    with_depth,
)

__all__ = [
    "COLUMNS",
    "GLOSSY_SOURCES",
    "GlossyChain",
    "convergence_rows",
    "decompose_glossy",
    "format_rows",
    "glossy_table",
    "roughness_rows",
    "speed_rows",
    "speedup_at_equal_error",
    "write_rows",
]

Log = Callable[[str], None]

#: (from, to, source) of each step, in the module docs' order.
GLOSSY_SOURCES: tuple[tuple[str, str, str], ...] = (
    ("S0", "S1", "nearby objects"),
    ("S1", "S2", "interreflection (shape)"),
    ("S2", "S3", "renderers (Mitsuba vs core exact)"),
    ("S3", "G1", "split-sum lobe assumption (N = V = R)"),
    ("G1", "G2", "parametrization / resolution (64 FIS samples)"),
    ("G2", "G3", "texel-space blur instead of direction space"),
    ("G1", "G4", "SH9: 27 numbers instead of a map"),
    ("S3", "M1", "self-occlusion (shape)"),
    ("M1", "M2", "perspective / view direction"),
    ("M2", "M3", "matcap resolution"),
    ("M3", "M4", "the matcap's split sum"),
)
#: Standard errors by which a step's ``excess²`` must exceed 0 to count as resolved.
RESOLVE_SE = 4.0
#: The approximations whose total error (against S0) the roughness table shows.
FINALS = {
    "S3": "core exact",
    "G1": "split sum per pixel",
    "G2": "prefiltered map",
    "G3": "texel-space blur",
    "G4": "SH9",
    "M3": "matcap (exact)",
    "M4": "matcap (split sum)",
}
#: The tidy columns of the chain's rows.
COLUMNS = (
    "scene",
    "material",
    "alpha",
    "size",
    "step",
    "source",
    "from",
    "to",
    "rmse",
    "relmse",
    "mean_abs",
    "max_abs",
    "noise_rmse",
    "excess_rmse",
    "resolved",
    "time_s",
    "region_pixels",
)
#: Rays per texel of the core's exact lit sphere (M3): its texels' noise is then a tenth of a
#: 128²-pixel render's at 1024 rays per pixel over its footprint (measured: the M2 -> M3 step
#: resolves a resolution error of 8e-3 on glossy_ggx02_sun above the renders' noise).
MATCAP_SPP = 256
#: FIS samples of the per-pixel split sum (G1): enough that its own sampling error is below
#: the renders' noise at the sphere's centre (measured: 2.1-7.0% there against 2.9-9.7% at 64).
DIRECT_SAMPLES = 1024


@dataclass(frozen=True, eq=False)
class GlossyChain:
    """A glossy scene's renders (``steps`` by key), the region they are measured on, and the
    tidy rows (:meth:`rows`)."""

    name: str
    scene: Scene
    steps: dict[str, Step]
    region: npt.NDArray[np.bool_]
    excluded_pixels: int
    meta: dict[str, Any] = field(default_factory=dict)

    def compare(self, a: str, b: str, source: str) -> dict[str, Any]:
        """The row of step ``a`` → ``b`` (noise-aware; module docs)."""
        sa, sb = self.steps[a], self.steps[b]
        m = metrics.compare(sb.image, sa.image, self.region)
        v = np.zeros((*self.region.shape, 3), dtype=np.float64)
        if sa.image is not sb.image:  # a step onto the same render (S1 = S0) has no noise
            for st in (sa, sb):
                if st.noise_var is not None:
                    v += st.noise_var
        noise2 = float(v[self.region].mean())
        rmse = float(m["object_rmse"])
        # The step's own share: mean(d² - var) over the region's values, unbiased for the
        # squared bias when the variances are; its standard error from those same values
        # (HDR noise is heavy-tailed, so no Gaussian formula), and resolved past 4 of them.
        d = (sb.image.astype(np.float64) - sa.image)[self.region]
        x = d * d - v[self.region]
        excess2 = float(x.mean())
        se = float(x.std(ddof=1) / math.sqrt(max(x.size, 2))) if x.size > 1 else 0.0
        resolved = rmse > 0.0 and excess2 > RESOLVE_SE * se
        mat = self.scene.material
        return {
            "scene": self.name,
            "material": mat.label(),
            "alpha": mat.alpha if mat.is_rough else None,
            "size": self.scene.approximation.size,
            "step": f"{a}->{b}",
            "source": source,
            "from": sa.label,
            "to": sb.label,
            "rmse": rmse,
            "relmse": float(m["object_relmse"]),
            "mean_abs": float(m["object_mean_abs"]),
            "max_abs": float(m["object_max_abs"]),
            "noise_rmse": math.sqrt(noise2),
            "excess_rmse": math.sqrt(max(excess2, 0.0)),
            "resolved": bool(resolved),
            "time_s": sb.time_s,
            "region_pixels": int(self.region.sum()),
        }

    def rows(self) -> list[dict[str, Any]]:
        """One row per step (:data:`GLOSSY_SOURCES`, those rendered), then one ``total`` row
        per approximation of :data:`FINALS` (S0 → it)."""
        out = [self.compare(a, b, src) for a, b, src in GLOSSY_SOURCES if b in self.steps]
        for key, what in FINALS.items():
            if key in self.steps:
                r = self.compare("S0", key, f"total: {what}")
                out.append(r)
        return out


def _mitsuba(scene: Scene, key: str, label: str) -> Step:
    gt = render_ground_truth(scene)
    var = None
    if gt.variance is not None:
        var = (gt.variance / np.float32(gt.spp * gt.passes)).astype(np.float32)
    return Step(key, label, gt.image, gt.mask, gt.time_s, var)


def _core_step(key: str, label: str, out: Any, extra_s: float = 0.0) -> Step:
    return Step(key, label, out.color, out.mask, out.time_s + extra_s, out.variance)


def decompose_glossy(
    scene: Scene,
    *,
    name: str | None = None,
    reference: npt.NDArray[np.float32] | None = None,
    noise_var: npt.NDArray[np.float32] | None = None,
    spp: int | None = None,
    out: Log | None = None,
    matcap: bool = True,
) -> GlossyChain:
    """The chain of the module docs for a scene whose object is rough or diffuse (S0: the
    ``reference`` with the variance of its mean ``noise_var``, else rendered here). ``spp``:
    the core's exact renders' rays per pixel (default: as many as Mitsuba's reference traced,
    :func:`spheremap.study.decomposition.core_samples`). ``matcap=False`` leaves out M1..M4."""
    mat = scene.material
    if not (mat.is_rough or mat.is_diffuse):
        raise ValueError(
            f"the glossy chain is for rough or diffuse objects, not a {mat.kind} "
            "(mirrors: spheremap.study.decomposition)"
        )
    name = name or scene.name
    say = out or (lambda _m: None)
    t_all = time.perf_counter()
    steps: dict[str, Step] = {}
    if reference is None:
        steps["S0"] = _mitsuba(scene, "S0", "Mitsuba, full scene")
    else:
        steps["S0"] = Step(
            "S0", "Mitsuba, full scene (cached reference)", reference, None, 0.0, noise_var
        )
    alone = mirror_alone(scene)
    obj = scene.objects[scene.mirror_index()]
    if len(scene.objects) == 1:
        s0 = steps["S0"]
        steps["S1"] = Step(
            "S1", "Mitsuba, the object alone (= S0)", s0.image, s0.mask, 0.0, s0.noise_var
        )
        if s0.mask is None:
            steps["S1"] = _mitsuba(alone, "S1", "Mitsuba, the object alone")
    else:
        steps["S1"] = _mitsuba(alone, "S1", "Mitsuba, the object alone")
    if obj.convex and alone.reference.max_depth <= 2:
        s1 = steps["S1"]
        steps["S2"] = Step(
            "S2", "Mitsuba, one bounce (= S1: convex)", s1.image, s1.mask, 0.0, s1.noise_var
        )
    else:
        steps["S2"] = _mitsuba(with_depth(alone, 2), "S2", "Mitsuba, one bounce (max_depth 2)")
    say(f"  {name}: Mitsuba S0..S2 {time.perf_counter() - t_all:.1f} s")
    n_exact = int(spp or core_samples(scene))
    steps["S3"] = _core_step(
        "S3", f"core exact, {n_exact} rays/pixel", render_material(scene, "exact", samples=n_exact)
    )
    t0 = time.perf_counter()
    direct = prefilter(scene, "direct", prefilter_samples=DIRECT_SAMPLES)
    steps["G1"] = _core_step(
        "G1",
        f"split sum per pixel ({DIRECT_SAMPLES} FIS samples)",
        render_material(scene, "spheremap-pixel", samples=4, prefiltered=direct),
    )
    n = scene.approximation.size
    for key, form, label in (
        ("G2", "direction", f"prefiltered sphere map {n}² (direction space)"),
        ("G3", "texel", f"texel-space blur of the sphere map {n}²"),
        ("G4", "sh9", "SH9 (27 numbers)"),
    ):
        pf = prefilter(scene, form, view=map_view(scene, "spheremap-pixel"))
        r = render_material(scene, "spheremap-pixel", samples=16, prefiltered=pf)
        steps[key] = _core_step(key, label, r, pf.time_s)
    say(f"  {name}: core S3, G1..G4 {time.perf_counter() - t0:.1f} s")
    if matcap:
        t0 = time.perf_counter()
        steps["M1"] = _core_step(
            "M1",
            "core exact, reflected rays unblocked",
            render_material(scene, "exact", samples=n_exact, occlusion=False),
        )
        steps["M2"] = _core_step(
            "M2",
            "... and viewed along the camera axis",
            render_material(scene, "exact", samples=n_exact, occlusion=False, eye_view=True),
        )
        view = map_view(scene, "matcap")
        exact_mc, t_mc = build_matcap(scene, "exact", view=view, spp=MATCAP_SPP)
        steps["M3"] = _core_step(
            "M3",
            f"matcap {n}², the core's exact lit sphere",
            render_material(scene, "matcap", samples=16, matcap=exact_mc),
            t_mc,
        )
        split_mc, t_sp = build_matcap(scene, "prefilter", view=view)
        steps["M4"] = _core_step(
            "M4",
            f"matcap {n}², split sum",
            render_material(scene, "matcap", samples=16, matcap=split_mc),
            t_sp,
        )
        say(f"  {name}: core M1..M4 {time.perf_counter() - t0:.1f} s")
    s2, s3 = steps["S2"], steps["S3"]
    assert s2.mask is not None and s3.mask is not None
    region, excluded = metric_region(s2.mask, s3.mask)
    say(f"  {name}: {time.perf_counter() - t_all:.1f} s in all")
    return GlossyChain(
        name,
        scene,
        steps,
        region,
        excluded,
        {"exact_spp": n_exact, "wall_s": time.perf_counter() - t_all},
    )


def _reference(name: str, root: Path | None, log: Log | None):
    cached = load_reference(name, root) if log is None else ensure_reference(name, root, log)
    m = cached.manifest
    var = None
    if cached.variance is not None:
        var = (cached.variance / np.float32(m["spp"] * m["passes"])).astype(np.float32)
    return cached, var


def glossy_table(
    names: Sequence[str] | None = None,
    *,
    root: Path | None = None,
    render_missing: bool = False,
    out: Log | None = None,
    spp: int | None = None,
    matcap: bool = True,
) -> tuple[list[dict[str, Any]], list[GlossyChain]]:
    """The chain rows of ``names`` (library glossy scenes or scene files; default every glossy
    scene of the library), S0 from the reference cache at ``root`` (rendered first when
    missing with ``render_missing``)."""
    rows: list[dict[str, Any]] = []
    chains: list[GlossyChain] = []
    log = (out or print) if render_missing else None
    for n in list(names or glossy_scene_names()):
        cached, var = _reference(n, root, log)
        label = Path(n).stem if str(n).endswith(".toml") else str(n)
        c = decompose_glossy(
            cached.scene,
            name=label,
            reference=cached.image,
            noise_var=var,
            spp=spp,
            out=out,
            matcap=matcap,
        )
        rows += c.rows()
        chains.append(c)
    return rows, chains


def roughness_rows(chains: Sequence[GlossyChain]) -> list[dict[str, Any]]:
    """Per scene and approximation (:data:`FINALS`), its error against the reference S0 and
    the scene's roughness: what the report's error-against-roughness figure plots."""
    out = []
    for c in chains:
        mat = c.scene.material
        obj = c.scene.objects[c.scene.mirror_index()]
        shape = "sphere" if obj.kind == "sphere" else (obj.generator or obj.name or obj.kind)
        for key, what in FINALS.items():
            if key not in c.steps:
                continue
            r = c.compare("S0", key, what)
            out.append(
                {
                    "scene": c.name,
                    "material": mat.label(),
                    "alpha": mat.alpha if mat.is_rough else None,
                    "shape": shape,
                    "approximation": what,
                    "step": key,
                    "rmse": r["rmse"],
                    "relmse": r["relmse"],
                    "excess_rmse": r["excess_rmse"],
                    "noise_rmse": r["noise_rmse"],
                    "resolved": r["resolved"],
                }
            )
    return out


def _map_radius(scene: Scene) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.float64]]:
    """For a sphere scene: the pixel-centre hit mask and, per pixel, the sphere-map radius
    (0 centre, 1 rim) its reflection vector lands on."""
    c = scene.camera
    obj = scene.objects[scene.mirror_index()]
    f = _core.reflection_field(
        origin=c.origin,
        target=c.target,
        up=c.up,
        fov=c.fov_x,
        width=c.width,
        height=c.height,
        center=obj.center,
        radius=obj.radius,
    )
    frame = np.asarray(_core.camera_frame(c.origin, c.target, c.up))
    r_eye = np.where(f["mask"][..., None], f["r"] @ frame, [0.0, 0.0, 1.0])
    uv = np.asarray(_core.sphere_uv(r_eye))
    return f["mask"], np.hypot(2 * uv[..., 0] - 1, 2 * uv[..., 1] - 1)


#: The map radius beyond which a pixel counts as "near the rim" (the map's radial stretch
#: 1/sqrt(1 - r²) > 1.7, its anisotropy 1/(1 - r²) > 2.8).
RIM = 0.8


def convergence_rows(
    scene: Scene,
    sizes: Sequence[int] = (32, 64, 128, 256, 512),
    *,
    reference: npt.NDArray[np.float32] | None = None,
    name: str | None = None,
) -> list[dict[str, Any]]:
    """Direction-space maps and the texel-space blur at rising ``sizes`` on a sphere scene:
    each one's RMSE against the map-free prefilter of the same samples (``vs_prefilter``:
    what a map of growing size must converge to) and against ``reference`` (Mitsuba, if
    given), over the whole object and separately near the rim (map radius > :data:`RIM`) and
    inside (< 0.6)."""
    mask, radius = _map_radius(scene)
    direct = render_material(
        scene, "spheremap-pixel", samples=4, prefiltered=prefilter(scene, "direct")
    )
    region = erode(mask & (direct.coverage == 1.0), 1)
    rim, inner = region & (radius > RIM), region & (radius < 0.6)
    rows = []
    for form in ("direction", "texel"):
        for n in sizes:
            pf = prefilter(scene, form, size=n)
            r = render_material(scene, "spheremap-pixel", samples=4, prefiltered=pf)
            e = r.color - direct.color
            row = {
                "scene": name or scene.name,
                "material": scene.material.label(),
                "form": form,
                "size": int(n),
                "build_s": pf.time_s,
                "vs_prefilter": float(np.sqrt((e[region] ** 2).mean())),
                "vs_prefilter_rim": float(np.sqrt((e[rim] ** 2).mean())),
                "vs_prefilter_inner": float(np.sqrt((e[inner] ** 2).mean())),
                "rel_rim": float(np.abs(e[rim]).mean() / np.abs(direct.color[rim]).mean()),
                "rel_inner": float(np.abs(e[inner]).mean() / np.abs(direct.color[inner]).mean()),
            }
            if reference is not None:
                row["vs_reference"] = float(np.sqrt(((r.color - reference)[region] ** 2).mean()))
            rows.append(row)
    return rows


def speed_rows(
    scene: Scene,
    reference: npt.NDArray[np.float32],
    reference_var: npt.NDArray[np.float32],
    *,
    spps: Sequence[int] = (1, 4, 16, 64, 256),
    sizes: Sequence[int] = (32, 64, 128, 256, 512),
    samples: Sequence[int | None] = (None,),
    repeats: int = 3,
    name: str | None = None,
    seed: int = 7,
    forms: Sequence[str] = ("direction",),
) -> list[dict[str, Any]]:
    """Speed against error on one scene: Mitsuba at rising ``spps`` (one seeded pass each,
    the render's wall time, the median of ``repeats`` after a warm-up) against the prefiltered
    map at rising ``sizes`` and each of ``samples`` FIS samples per direction (None: the
    material's default; the map's build plus the render at one ray per pixel, as a real-time
    renderer draws it; medians of ``repeats``), each one's error against the
    reference on the object's interior with the reference's own noise taken out:
    ``excess_rmse = sqrt(max(mse - mean(reference_var), 0))``. ``forms``: the prefilter forms
    timed (``direction``; ``ball`` for a rough conductor: :mod:`spheremap.scene.prefilter`),
    each row's ``form``."""
    exact = render_material(scene, "exact", samples=16)
    region, _ = metric_region(exact.mask, exact.mask)
    nv = float(reference_var[region].mean())

    def excess(img: npt.NDArray[np.float32]) -> float:
        return math.sqrt(max(float(((img - reference)[region] ** 2).mean()) - nv, 0.0))

    rows: list[dict[str, Any]] = []
    if spps:
        render_ground_truth(with_samples(scene, 1, seed))  # warm-up: Dr.Jit's compilation
    for spp in spps:
        times, img = [], None
        for k in range(repeats):
            gt = render_ground_truth(with_samples(scene, int(spp), seed + k))
            times.append(gt.time_s)
            img = gt.image
        assert img is not None
        rows.append(
            {
                "scene": name or scene.name,
                "method": "mitsuba",
                "spp": int(spp),
                "size": None,
                "time_s": float(np.median(times)),
                "excess_rmse": excess(img),
            }
        )
    flat = scene.with_camera(samples=1)
    for form, m, n in ((f, m, n) for f in forms for m in samples for n in sizes):
        times, img, used = [], None, 0
        for _ in range(repeats):
            t0 = time.perf_counter()
            pf = prefilter(flat, form, size=int(n), prefilter_samples=m)
            r = render_material(flat, "spheremap-pixel", samples=1, prefiltered=pf)
            times.append(time.perf_counter() - t0)
            img, used = r.color, pf.prefilter_samples
        assert img is not None
        rows.append(
            {
                "scene": name or scene.name,
                "method": "prefiltered map",
                "form": form,
                "spp": None,
                "size": int(n),
                "prefilter_samples": used,
                "time_s": float(np.median(times)),
                "excess_rmse": excess(img),
            }
        )
    return rows


def speedup_at_equal_error(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per map row, the speed-up at equal error against Mitsuba: Mitsuba's error modelled as
    pure noise, ``mse = A/spp`` (least squares in log space over its rows), its time as
    ``t0 + c·spp`` (least squares), so the spp that matches the map's error is
    ``A / excess²`` and the speed-up ``(t0 + c·spp*) / t_map``. ``spp*`` beyond the measured
    range is an extrapolation (flagged)."""
    mit = [r for r in rows if r["method"] == "mitsuba" and r["excess_rmse"] > 0]
    maps = [r for r in rows if r["method"] != "mitsuba"]
    if len(mit) < 2:
        return []
    spp = np.array([r["spp"] for r in mit], dtype=np.float64)
    mse = np.array([r["excess_rmse"] ** 2 for r in mit])
    log_a = float(np.mean(np.log(mse) + np.log(spp)))  # mse = A/spp with slope fixed at -1
    t = np.array([r["time_s"] for r in mit])
    c, t0 = np.polyfit(spp, t, 1)
    t0 = max(float(t0), 0.0)
    out = []
    for r in maps:
        e = r["excess_rmse"]
        if e <= 0:
            continue
        s = math.exp(log_a) / (e * e)
        tm = t0 + float(c) * s
        out.append(
            {
                **r,
                "mitsuba_spp_equal": s,
                "mitsuba_time_equal_s": tm,
                "speedup": tm / r["time_s"],
                "extrapolated": bool(s > spp.max()),
            }
        )
    return out


def write_rows(rows: Sequence[dict[str, Any]], folder: str | Path, stem: str) -> tuple[Path, Path]:
    """``stem``.csv and ``stem``.json under ``folder`` (atomic)."""
    folder = Path(folder)
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    return (
        write_csv(folder / f"{stem}.csv", list(rows), cols),
        write_json(folder / f"{stem}.json", list(rows)),
    )


def format_rows(rows: Sequence[dict[str, Any]]) -> str:
    """The chain's rows as a fixed-width text table; unresolved steps read 'at noise'."""
    head = f"{'scene':18} {'step':8} {'source':46} {'rmse':>10} {'noise':>9} {'own share':>11}"
    lines = [head, "-" * len(head)]
    for r in rows:
        if r["rmse"] == 0.0:
            share = f"{'0 (same)':>11}"  # the same render (S1 = S0 reproduced bit for bit)
        elif r["resolved"]:
            share = f"{r['excess_rmse']:11.3e}"
        else:
            share = f"{'at noise':>11}"
        lines.append(
            f"{r['scene'][:18]:18} {r['step']:8} {r['source'][:46]:46} {r['rmse']:10.3e} "
            f"{r['noise_rmse']:9.2e} {share}"
        )
    return "\n".join(lines)
