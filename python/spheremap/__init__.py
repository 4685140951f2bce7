"""spheremap: how wrong is the sphere-map approximation, and how fast, against ray tracing.

The numeric work is the Rust core (``spheremap._core``); this package re-exports it and adds
what Python is the right home for, in layers that import only downwards (checked by
import-linter in ``make lint``):

- ``spheremap.cli`` — the command line;
- :mod:`spheremap.report` — the report, its page and pictures;
- :mod:`spheremap.study` — the analyses: error by source, the sweep, its headline;
- :mod:`spheremap.mitsuba` — Mitsuba 3 ground truth and the reference cache;
- :mod:`spheremap.scene` — the scene model, files, library and the core's render of a scene;
- :mod:`spheremap.envmap`, :mod:`spheremap.panoramas`, :mod:`spheremap.imageio`,
  :mod:`spheremap.metrics` — maps, panoramas, image files and error metrics over the core;
- ``spheremap._util`` — the atomic writer, provenance and timing helpers.

Importing the package imports no optional dependency and starts no thread: the core's worker
pool is built on its first parallel call (``set_num_threads``, ``num_threads``,
``pin_workers`` (opt-in), ``thread_pool_info``; ``src/util/threads.rs``), and a forked child
builds a fresh one.

Conventions (each written once beside its code in ``src/``):

- eye space is OpenGL's (looking down -Z, +Y up); ``sphere_uv`` is ``GL_SPHERE_MAP``, and the
  back direction -Z maps to the rim point (0.5, 0.0), never NaN (``src/envmap/param/sphere_gl.rs``);
- lat-long images follow Mitsuba's ``envmap`` exactly, pixel rule included
  (``src/envmap/param/latlong_mitsuba.rs``);
- image arrays are (height, width, channels) with row 0 at the top (``src/image/mod.rs``);
- cameras are Mitsuba's ``perspective`` + ``look_at``, fov along x (``src/render/camera.rs``).
"""

from spheremap._core import (
    BadFileError,
    UnsupportedFormatError,
    __version__,
    camera_frame,
    diagnostics,
    generate_mesh,
    intersect_mesh,
    kinds,
    latlong_dir,
    latlong_lookup,
    latlong_to_spheremap,
    latlong_uv,
    load_mesh,
    make_mesh,
    mesh_kinds,
    num_threads,
    pin_workers,
    read_exr,
    read_image,
    reflect,
    reflection_field,
    render,
    render_mirror_sphere,
    set_num_threads,
    sphere_dir,
    sphere_uv,
    spheremap_lookup,
    texgen,
    thread_pool_info,
    write_exr,
    write_mesh_ply,
    write_png,
)
from spheremap.envmap import (
    EnvMap,
    resample,
    sphere_map_from_cube,
    sphere_map_from_function,
)

__all__ = [
    "BadFileError",
    "EnvMap",
    "UnsupportedFormatError",
    "__version__",
    "camera_frame",
    "diagnostics",
    "generate_mesh",
    "intersect_mesh",
    "kinds",
    "latlong_dir",
    "latlong_lookup",
    "latlong_to_spheremap",
    "latlong_uv",
    "load_mesh",
    "make_mesh",
    "mesh_kinds",
    "num_threads",
    "pin_workers",
    "read_exr",
    "read_image",
    "reflect",
    "reflection_field",
    "render",
    "render_mirror_sphere",
    "resample",
    "set_num_threads",
    "sphere_dir",
    "sphere_map_from_cube",
    "sphere_map_from_function",
    "sphere_uv",
    "spheremap_lookup",
    "texgen",
    "thread_pool_info",
    "write_exr",
    "write_mesh_ply",
    "write_png",
]
