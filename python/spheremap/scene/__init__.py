"""The scene file (TOML) that drives both renderers, and its validated model.

One file describes a scene once, so the Rust renderer and Mitsuba cannot disagree about it. A
file states only what differs from the defaults; every table and key is optional except what an
object needs to exist (its ``type``)::

    [camera]                       # defaults shown
    origin = [0, 0, 4]
    target = [0, 0, 0]
    up = [0, 1, 0]
    fov = 40.0                     # degrees, along fov_axis
    fov_axis = "x"                 # "x" (Mitsuba's default) | "y" (GL's gluPerspective,
                                   # three.js); the renderers take fov along x, converted once
                                   # by spheremap.scene.model.horizontal_fov
    # or, instead of origin/target/up/fov, GL matrices (4 rows of 4 numbers each; rows as in
    # math, p' = M p; see spheremap.scene.gl_camera): a rigid world->eye view and a symmetric
    # perspective projection whose aspect is width/height
    # view = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -4], [0, 0, 0, 1]]
    # projection = [[2.747, 0, 0, 0], [0, 2.747, 0, 0], [0, 0, -1.000002, -0.02], [0, 0, -1, 0]]
    width = 128
    height = 128
    samples = 1                    # rays per pixel; 1 = one ray through each pixel centre.
                                   # Default: 1 for delta-only content (mirrors + environment),
                                   # 64 when a rough or diffuse object is present.

    [environment]                  # one of `file` (default "courtyard") or `procedural`
    file = "courtyard"             # an embedded panorama (spheremap.panoramas.EMBEDDED) or
                                   # a lat-long image path, relative to the scene file
    procedural = "sun"             # "constant" | "gradient" | "sun" (see ProceduralSky)
    rotation = [0, 0, 0]           # degrees, see `rotation_matrix`
    scale = 1.0                    # radiance multiplier

    [[objects]]
    type = "sphere"                # "sphere" (center, radius) | "mesh" (file) |
                                   # "generated" (generator, params)
    material = "mirror"            # "mirror" | "diffuse" | {type = "diffuse", color = [r,g,b]}
                                   # | {type = "roughconductor", alpha = 0.1,   (Mitsuba's alpha,
                                   #    distribution = "ggx" | "beckmann"}      Fresnel 1)
                                   # | {type = "matcap", file = "m.exr", layer = "specular"}
    translate = [0, 0, 0]          # mesh/generated only: to_world = T · R · S
    rotate = [0, 0, 0]
    scale = 1.0                    # a number or [sx, sy, sz]

    [approximation]                # the sphere-map approximation under test
    size = 256                     # sphere-map size (texels per side)
    build = "latlong"              # "latlong" (from the panorama) | "fire_ray" | "cube"
    method = "spheremap-pixel"     # a method of the Rust renderer (RENDER_METHODS)
    filter = "bilinear"            # "nearest" | "bilinear" | "trilinear" | "ewa"
    samples = 4                    # samples per texel side when building the map
    cube_size = 128                # face size of the "cube" route
    texgen = "stable"              # "stable" | "gl" (GL's float32 arithmetic; pixel/vertex)
    prefilter = "direction"        # rough/diffuse objects: "direction" | "texel" | "sh9"
    matcap = "prefilter"           # method "matcap": "prefilter" | "exact" | "mitsuba"

    [reference]                    # Mitsuba ground truth
    seed = 0
    passes = 4                     # independent passes of `camera.samples` spp (variance)
    max_depth = <derived>          # see `derived_depths`
    rr_depth = <derived>

Errors (unknown keys, wrong types, bad values, missing files) raise :class:`SceneError`, whose
message starts ``FILE:LINE: KEY:`` (the line found by :func:`locate`, since ``tomllib`` keeps
no positions).

The package: :mod:`.model` (the dataclasses and their defaults), :mod:`.parse` (the file),
:mod:`.gl_camera` (the camera as GL view and projection matrices, and back),
:mod:`.errors`, :mod:`.library` (the scenes shipped with the package), :mod:`.meshes` (the
objects' world-space meshes) and :mod:`.render` (the core's render of a scene).
"""

from spheremap.scene.errors import SceneError, locate
from spheremap.scene.library import (
    LIBRARY,
    load_library_scene,
    resolve_scene,
    scene_names,
    scene_path,
)
from spheremap.scene.meshes import generated_mesh, object_mesh, transform_mesh
from spheremap.scene.model import (
    BUILD_ROUTES,
    FILTERS,
    GENERATORS,
    PROCEDURAL,
    RENDER_METHODS,
    TEXGENS,
    Approximation,
    Camera,
    Environment,
    GeneratorSpec,
    Material,
    ProceduralSky,
    Reference,
    Scene,
    SceneObject,
    derived_depths,
    rotation_matrix,
)
from spheremap.scene.parse import load_scene, parse_scene

__all__ = [
    "BUILD_ROUTES",
    "FILTERS",
    "GENERATORS",
    "LIBRARY",
    "PROCEDURAL",
    "RENDER_METHODS",
    "TEXGENS",
    "Approximation",
    "Camera",
    "Environment",
    "GeneratorSpec",
    "Material",
    "ProceduralSky",
    "Reference",
    "Scene",
    "SceneError",
    "SceneObject",
    "derived_depths",
    "generated_mesh",
    "load_library_scene",
    "load_scene",
    "locate",
    "object_mesh",
    "parse_scene",
    "resolve_scene",
    "rotation_matrix",
    "scene_names",
    "scene_path",
    "transform_mesh",
]
