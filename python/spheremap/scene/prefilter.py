"""The prefiltered environment of a scene's rough or diffuse object, in the form the scene's
``[approximation] prefilter`` names, and its matcap: what the map methods and the ``matcap``
method of :func:`spheremap.scene.render.render_scene` read.

- ``direction`` (the default): the lobe integrated on the sphere of directions
  (``_core.prefilter_map``; a rough conductor's lobe under the split sum's N = V = R, a diffuse
  object's cosine: irradiance / π), resampled into a sphere map of ``approximation.size``;
- ``texel``: the plain (mirror) sphere map blurred in *texel* space by a Gaussian matched to
  the lobe's angular width at the map's centre (``_core.texel_blur``, ``_core.lobe_sigma``):
  the naive tool's prefilter, wrong towards the rim;
- ``sh9``: nine spherical-harmonic coefficients per channel (27 numbers), no map;
- ``ball`` (rough conductors): the sphere map as the picture of a rough ball of the material,
  each texel the true lobe of its own normal and the map's viewer with the albedo in it
  (``_core.prefilter_map(form="ball")``, ``src/envmap/prefilter/ball.rs``): no N = V = R
  assumption, so the map methods read it with a scale of 1 (``albedo_in_map``);
- ``direct`` (no scene key: the decomposition's step): the prefilter evaluated at every
  lookup, the split sum without any map.

Maps are made for a view (a sphere map is view-dependent) in the *unrotated* environment's
frame (the environment's rotation is folded into the view, ``Rᵀ · view``, as
:func:`spheremap.scene.render.latlong_map` does), which is the frame the core's renders of a
scene work in.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from spheremap import _core
from spheremap._util.timing import clock
from spheremap.scene.model import Material, Scene

__all__ = [
    "DEFAULT_SAMPLES",
    "FORMS",
    "Prefiltered",
    "albedo_curve",
    "build_matcap",
    "prefilter",
    "texel_sigma",
]

#: The forms :func:`prefilter` makes: the scene's ``PREFILTERS`` plus ``direct``.
FORMS = ("direction", "texel", "sh9", "ball", "direct")
#: Filtered-importance samples per direction by material, unless given. A rough lobe: 64
#: (``src/envmap/prefilter/mod.rs``). The cosine lobe is wide, so each sample reads a coarse
#: level and a small, bright source (the courtyard's sun) is seen by few of them: measured on
#: ``diffuse_sphere``, the irradiance map's RMSE against Mitsuba is 0.041 at 64 samples, 0.013
#: at 256, 0.0034 at 1024 (Mitsuba's own noise taken out), and a 64² map at 1024 builds in
#: about 0.2 s. A diffuse object's shading is smooth, so its maps can be small.
DEFAULT_SAMPLES = {"roughconductor": 64, "diffuse": 1024}


@dataclass(frozen=True, eq=False)
class Prefiltered:
    """A prefiltered environment: ``form`` (:data:`FORMS`), the sphere map ``image`` (N, N, 3)
    (``direction``, ``texel``) or the ``sh9`` coefficients (9, 3), the eye→world rotation
    ``view`` it was made for (unrotated-environment frame; None for the map-free forms) and the
    build's wall time."""

    form: str
    image: npt.NDArray[np.float32] | None
    sh9: npt.NDArray[np.float64] | None
    view: npt.NDArray[np.float64] | None
    size: int
    time_s: float
    material: Material
    #: Filtered-importance samples per direction (the maps' build; ``direct`` per lookup).
    prefilter_samples: int = 64

    @property
    def numbers(self) -> int:
        """How many numbers it stores (27 for SH9 of RGB; N²·3 for a map; 0 for ``direct``)."""
        if self.image is not None:
            return int(self.image.size)
        return 0 if self.sh9 is None else int(self.sh9.size)

    def core_args(self) -> dict[str, Any]:
        """The keywords of ``_core.render_prefiltered`` that pass this form."""
        if self.form == "direct":
            return {"direct": True, "prefilter_samples": self.prefilter_samples}
        if self.form == "sh9":
            return {"sh9": self.sh9}
        if self.albedo_in_map:
            return {"smap": self.image, "albedo_in_map": True}
        return {"smap": self.image}

    @property
    def albedo_in_map(self) -> bool:
        """Whether the texels hold the albedo already (``ball``): the render's scale is 1."""
        return self.form == "ball"


@functools.lru_cache(maxsize=256)
def albedo_curve(distribution: str, alpha: float) -> tuple[float, ...]:
    """A rough conductor's albedo curve ``E(mu)`` (the split sum's second factor,
    ``src/envmap/prefilter/dfg.rs``), computed once per (distribution, alpha) in a process:
    it depends on nothing else (not the environment, view or map), as a real-time renderer's
    DFG table does not, and costs ~18 ms. The core's value, unchanged (a pure function of its
    arguments, so keeping it changes no result); 256 materials at most (64 numbers each)."""
    material = {"type": "roughconductor", "alpha": alpha, "distribution": distribution}
    return tuple(_core.albedo_curve(material))


def _build_samples(scene: Scene) -> int | Literal["footprint"]:
    """The scene's map-build samples (k, or "footprint": the parser admits nothing else)."""
    k = scene.approximation.samples
    return "footprint" if k == "footprint" else int(k)


def texel_sigma(material: Material, size: int) -> float:
    """The texel-space blur of a ``size``² sphere map for ``material``: its lobe's angular
    width per axis (``_core.lobe_sigma``) in centre texels (``σ · size / 4``; see
    ``src/envmap/prefilter/texel_blur.rs``)."""
    return float(_core.lobe_sigma(material.core())) * size / 4.0


def _env_view(scene: Scene, view: npt.ArrayLike | None) -> npt.NDArray[np.float64]:
    if view is None:
        c = scene.camera
        view = _core.camera_frame(c.origin, c.target, c.up)
    return scene.environment.rotation_matrix().T @ np.asarray(view, dtype=np.float64)


def prefilter(
    scene: Scene,
    form: str | None = None,
    *,
    size: int | None = None,
    view: npt.ArrayLike | None = None,
    material: Material | None = None,
    prefilter_samples: int | None = None,
) -> Prefiltered:
    """The prefiltered environment of ``scene``'s object (``material`` overrides its
    material) in ``form`` (default ``approximation.prefilter``) at ``size`` (default
    ``approximation.size``), made for ``view`` (the world eye→world rotation; default the
    scene camera's), ``prefilter_samples`` per direction (default :data:`DEFAULT_SAMPLES`)."""
    mat = material or scene.material
    if not (mat.is_rough or mat.is_diffuse):
        raise ValueError(f"a {mat.kind} material has no prefiltered map (rough or diffuse only)")
    form = form or scene.approximation.prefilter
    if form not in FORMS:
        raise ValueError(f"prefilter form must be one of {', '.join(FORMS)}, got {form!r}")
    n = int(size or scene.approximation.size)
    env = scene.environment.core_image()
    rv = _env_view(scene, view)
    if prefilter_samples is None:
        prefilter_samples = DEFAULT_SAMPLES[mat.kind]
    if form == "direct":
        return Prefiltered(form, None, None, None, n, 0.0, mat, prefilter_samples)
    if form == "sh9":
        coeffs, t = clock(lambda: _core.sh9_project(env))
        return Prefiltered(form, None, np.asarray(coeffs), None, n, t, mat)
    if form == "texel":

        def texel() -> npt.NDArray[np.float32]:
            plain = _core.latlong_to_spheremap(env, n, samples=_build_samples(scene), view=rv)
            return np.asarray(_core.texel_blur(plain, texel_sigma(mat, n)))

        img, t = clock(texel)
        return Prefiltered(form, img, None, rv, n, t, mat)
    extra: dict[str, Any] = {}
    if form == "ball":
        if not mat.is_rough:
            raise scene.error(
                ("approximation", "prefilter"),
                "'ball' is a rough conductor's form (a diffuse object's lobe about the normal "
                "is exact in 'direction')",
            )
        # The material's albedo curve, kept per material as the render keeps it.
        extra = {"form": "ball", "albedo": albedo_curve(mat.distribution, mat.alpha)}
    (m, t) = _core.prefilter_map(
        env,
        material=mat.core(),
        kind="sphere_gl",
        size=n,
        view=rv,
        prefilter_samples=prefilter_samples,
        **extra,
    )
    return Prefiltered(form, np.asarray(m.faces[0]), None, rv, n, float(t), mat, prefilter_samples)


def build_matcap(
    scene: Scene,
    route: str | None = None,
    *,
    size: int | None = None,
    view: npt.ArrayLike | None = None,
    spp: int = 256,
) -> tuple[npt.NDArray[np.float32], float]:
    """The matcap of ``scene``'s object material, lit by its environment, for ``view`` (the
    world eye→world rotation, default the scene camera's), ``size``² (default
    ``approximation.size``), by the core: ``route`` (default ``approximation.matcap``)
    ``prefilter`` (split sum) or ``exact`` (the lit sphere by Monte Carlo, ``spp`` per
    texel). Mitsuba's route is :func:`spheremap.mitsuba.matcap.mitsuba_matcap`. Returns the
    image and the build time."""
    route = route or scene.approximation.matcap
    mat = scene.material
    if mat.is_matcap:
        return mat.matcap_image(), 0.0
    n = int(size or scene.approximation.size)
    env = scene.environment.core_image()
    rv = _env_view(scene, view)
    if mat.is_mirror:
        img, t = clock(
            lambda: _core.latlong_to_spheremap(env, n, samples=_build_samples(scene), view=rv)
        )
        return np.asarray(img), t
    if route not in ("prefilter", "exact"):
        raise ValueError(
            f"the core builds matcaps by 'prefilter' or 'exact', got {route!r} (Mitsuba's: "
            "spheremap.mitsuba.matcap.mitsuba_matcap)"
        )
    img, _, t = _core.build_matcap(
        env,
        material=mat.core(),
        size=n,
        view=rv,
        route=route,
        spp=spp,
        seed=scene.reference.seed,
        prefilter_samples=DEFAULT_SAMPLES.get(mat.kind, 64),
    )
    return np.asarray(img), float(t)
