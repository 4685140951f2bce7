"""Type stubs for the Rust core (src/bindings/). Arrays are float32 or float64 unless noted;
element-wise functions return the input's dtype, lookups and images are float32."""

from collections.abc import Sequence
from os import PathLike
from typing import Any, Literal, TypeAlias, TypedDict, final

import numpy as np
import numpy.typing as npt

__all__ = [
    "BadFileError",
    "EnvMap",
    "UnsupportedFormatError",
    "__version__",
    "albedo_curve",
    "build_envmap",
    "build_matcap",
    "camera_frame",
    "chain_lookup",
    "dfg_table",
    "diagnostics",
    "generate_mesh",
    "intersect_mesh",
    "kinds",
    "latlong_dir",
    "latlong_lookup",
    "latlong_to_spheremap",
    "latlong_uv",
    "load_mesh",
    "lobe_sigma",
    "make_mesh",
    "mesh_kinds",
    "microfacet_terms",
    "num_threads",
    "pin_workers",
    "prefilter_chain",
    "prefilter_map",
    "read_exr",
    "read_image",
    "reflect",
    "reflection_field",
    "render",
    "render_glossy",
    "render_matcap",
    "render_mirror_sphere",
    "render_prefiltered",
    "set_num_threads",
    "sh9_band_factors",
    "sh9_eval",
    "sh9_project",
    "sphere_dir",
    "sphere_map_from_cube_tessellated_py",
    "sphere_uv",
    "spheremap_lookup",
    "texel_blur",
    "texgen",
    "thread_pool_info",
    "write_exr",
    "write_mesh_ply",
    "write_png",
]

__version__: str

class BadFileError(ValueError): ...
class UnsupportedFormatError(ValueError): ...

_F = npt.NDArray[np.floating]
_Vec3 = Sequence[float] | npt.NDArray[np.floating]
# A lat-long panorama: an array (checked on every call) or a 'latlong_mitsuba' EnvMap (checked
# once per map: src/bindings/mod.rs, EnvArg).
_Env: TypeAlias = "npt.NDArray[np.floating] | EnvMap"

def reflect(v: _F, n: _F) -> _F: ...
def sphere_uv(r: _F) -> _F: ...
def texgen(positions: _F, normals: _F, *, gl: bool = False) -> npt.NDArray[np.float32]: ...
def sphere_dir(uv: _F) -> _F: ...
def latlong_uv(d: _F) -> _F: ...
def latlong_dir(uv: _F) -> _F: ...
def latlong_lookup(img: _F, d: _F) -> npt.NDArray[np.float32]: ...
def spheremap_lookup(smap: _F, r: _F) -> npt.NDArray[np.float32]: ...
def latlong_to_spheremap(
    img: _Env, size: int, samples: int | Literal["footprint"] | None = None, view: _F | None = None
) -> npt.NDArray[np.float32]: ...
def camera_frame(origin: _Vec3, target: _Vec3, up: _Vec3 = ...) -> list[list[float]]: ...
def render_mirror_sphere(
    env: _Env,
    *,
    origin: _Vec3,
    target: _Vec3,
    up: _Vec3 = ...,
    fov: float = 40.0,
    width: int = 256,
    height: int = 256,
    center: _Vec3 = ...,
    radius: float = 1.0,
    mode: str = "exact",
    smap: _F | None = None,
    smap_view: _F | None = None,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]: ...
def render(
    env: _Env,
    *,
    origin: _Vec3,
    target: _Vec3,
    up: _Vec3 = ...,
    fov: float = 40.0,
    width: int = 256,
    height: int = 256,
    method: str = "exact",
    center: _Vec3 | None = None,
    radius: float | None = None,
    mesh: dict[str, Any] | tuple[_F, _F | None, Any] | None = None,
    smap: _F | None = None,
    smap_view: _F | None = None,
    samples: int = 1,
    out: dict[str, Any] | None = None,
    texgen: str = "stable",
) -> dict[str, Any]: ...
def read_exr(path: str | PathLike[str], layer: str | None = None) -> npt.NDArray[np.float32]: ...
def write_exr(path: str | PathLike[str], img: _F) -> None: ...
def write_png(path: str | PathLike[str], img: _F, exposure: float = 0.0) -> None: ...
def read_image(path: str | PathLike[str], layer: str | None = None) -> npt.NDArray[np.float32]: ...
def kinds() -> list[str]: ...
def diagnostics(kind: str, size: int) -> dict[str, Any]: ...

@final
class EnvMap:
    def __new__(cls, kind: str, faces: object) -> EnvMap: ...
    @property
    def kind(self) -> str: ...
    @property
    def size(self) -> int: ...
    @property
    def face_dims(self) -> tuple[int, int]: ...
    @property
    def channels(self) -> int: ...
    @property
    def faces(self) -> npt.NDArray[np.float32]: ...
    def lookup(
        self, d: _F, filter: str = "bilinear", dd_dx: _F | None = None, dd_dy: _F | None = None
    ) -> npt.NDArray[np.float32]: ...
    def resample(
        self,
        to: str,
        size: int,
        samples: int | Literal["footprint"] | None = None,
        recon: str = "box",
        filter: str = "bilinear",
        view: _F | None = None,
    ) -> EnvMap: ...

def build_envmap(
    func: object,
    kind: str,
    size: int,
    samples: int = 4,
    recon: str = "box",
    view: _F | None = None,
    batch: int = ...,
) -> EnvMap: ...
def sphere_map_from_cube_tessellated_py(
    cube: EnvMap,
    size: int,
    samples: int = 4,
    grid: int | None = None,
    rings: int | None = None,
    ring_ratio: float | None = None,
    segments_per_edge: int | None = None,
) -> npt.NDArray[np.float32]: ...

class _MeshDict(TypedDict):
    positions: npt.NDArray[np.float32]
    normals: npt.NDArray[np.float32]
    faces: npt.NDArray[np.uint32]
    normals_computed: bool
    skipped_degenerate: int
    skipped_non_finite: int

class _Hits(TypedDict):
    t: npt.NDArray[np.float64]
    prim: npt.NDArray[np.int64]
    normal: npt.NDArray[np.float64]
    bary: npt.NDArray[np.float64]

def load_mesh(path: str | PathLike[str]) -> _MeshDict: ...
def generate_mesh(kind: str, **params: float) -> _MeshDict: ...
def mesh_kinds() -> list[str]: ...
def make_mesh(positions: _F, normals: _F | None, faces: npt.NDArray[np.integer]) -> _MeshDict: ...
def write_mesh_ply(
    path: str | PathLike[str], positions: _F, normals: _F | None, faces: npt.NDArray[np.integer]
) -> None: ...
def intersect_mesh(
    positions: _F, normals: _F | None, faces: npt.NDArray[np.integer], origins: _F, dirs: _F
) -> _Hits: ...
def reflection_field(
    *,
    origin: Sequence[float],
    target: Sequence[float],
    up: Sequence[float] = ...,
    fov: float = ...,
    width: int = ...,
    height: int = ...,
    center: Sequence[float] = ...,
    radius: float = ...,
) -> dict[str, npt.NDArray[Any]]: ...

# The core's worker pool (``src/util/threads.rs``): built by the first parallel call, never at
# import; unpinned unless asked; a forked child builds a fresh one (with a RuntimeWarning).
class _ThreadPoolInfo(TypedDict):
    started: bool
    threads: int
    pinned_cpus: list[int]
    pid: int | None
    rebuilt_after_fork: bool

def set_num_threads(n: int | None = None) -> None:
    """Worker count from the next parallel call on (None: ``RAYON_NUM_THREADS`` or the CPUs
    available to the process); n < 1 is a ValueError."""

def num_threads() -> int:
    """The worker count the next parallel call uses (does not start the pool)."""

def pin_workers(enable: bool = True) -> list[int]:
    """Pins worker i to the i-th allowed CPU (False: unpins) from the next parallel call on;
    returns the CPUs that will be used ([] when off or when there are too few CPUs)."""

def thread_pool_info() -> _ThreadPoolInfo: ...

# Rough and diffuse materials, prefiltered maps and matcaps (src/math/microfacet.rs,
# src/envmap/prefilter/, src/render/glossy.rs, prefiltered.rs, matcap.rs). A material is a dict:
# {"type": "roughconductor", "alpha": a, "distribution": "ggx" | "beckmann"},
# {"type": "diffuse", "color": [r, g, b]} or {"type": "mirror"}.
def microfacet_terms(
    wi: _F, wo: _F, *, alpha: float, distribution: str = "ggx"
) -> dict[str, npt.NDArray[np.float64]]: ...
def render_glossy(
    env: _Env,
    *,
    origin: _Vec3,
    target: _Vec3,
    up: _Vec3 = ...,
    fov: float = 40.0,
    width: int = 256,
    height: int = 256,
    material: dict[str, Any],
    center: _Vec3 | None = None,
    radius: float | None = None,
    mesh: dict[str, Any] | tuple[_F, _F | None, Any] | None = None,
    spp: int = 64,
    seed: int = 0,
    occlusion: bool = True,
    view: str = "ray",
) -> dict[str, Any]: ...
def render_prefiltered(
    env: _Env,
    *,
    origin: _Vec3,
    target: _Vec3,
    up: _Vec3 = ...,
    fov: float = 40.0,
    width: int = 256,
    height: int = 256,
    material: dict[str, Any],
    method: str = "spheremap-pixel",
    center: _Vec3 | None = None,
    radius: float | None = None,
    mesh: dict[str, Any] | tuple[_F, _F | None, Any] | None = None,
    smap: _F | None = None,
    sh9: _F | None = None,
    direct: bool = False,
    view: _F | None = None,
    samples: int = 1,
    prefilter_samples: int = 64,
    albedo: Sequence[float] | None = None,
    albedo_in_map: bool = False,
) -> dict[str, Any]: ...
def render_matcap(
    env: _Env,
    *,
    origin: _Vec3,
    target: _Vec3,
    up: _Vec3 = ...,
    fov: float = 40.0,
    width: int = 256,
    height: int = 256,
    matcap: _F,
    center: _Vec3 | None = None,
    radius: float | None = None,
    mesh: dict[str, Any] | tuple[_F, _F | None, Any] | None = None,
    samples: int = 1,
) -> dict[str, Any]: ...
def build_matcap(
    env: _Env,
    *,
    material: dict[str, Any],
    size: int = 256,
    view: _F | None = None,
    route: str = "prefilter",
    samples: int = 2,
    prefilter_samples: int = 64,
    spp: int = 256,
    seed: int = 0,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32] | None, float]: ...
def prefilter_map(
    env: _Env,
    *,
    material: dict[str, Any],
    kind: str = "sphere_gl",
    size: int = 256,
    view: _F | None = None,
    samples: int = 1,
    prefilter_samples: int = 64,
    source_size: int | None = None,
    form: str = "direction",
    albedo: Sequence[float] | None = None,
) -> tuple[EnvMap, float]: ...
def prefilter_chain(
    env: _Env,
    *,
    distribution: str = "ggx",
    kind: str = "sphere_gl",
    size: int = 512,
    levels: int = 6,
    view: _F | None = None,
    samples: int = 4,
    prefilter_samples: int = 64,
) -> tuple[list[float], list[EnvMap], float]: ...
def chain_lookup(maps: Sequence[EnvMap], d: _F, alpha: float) -> npt.NDArray[np.float32]: ...
def sh9_project(env: _Env) -> npt.NDArray[np.float64]: ...
def sh9_band_factors(material: dict[str, Any]) -> list[float]: ...
def sh9_eval(coeffs: _F, d: _F, factors: Sequence[float]) -> npt.NDArray[np.float32]: ...
def albedo_curve(material: dict[str, Any]) -> list[float]: ...
def dfg_table(
    distribution: str = "ggx", n_mu: int = 32, n_alpha: int = 32, samples: int = 1024
) -> npt.NDArray[np.float64]: ...
def texel_blur(image: _F, sigma: float) -> npt.NDArray[np.float32]: ...
def lobe_sigma(material: dict[str, Any]) -> float: ...
