"""The GLSL programs of the GL reference renderer, as a user of sphere maps would write them.

- :data:`PIXEL_VERTEX` / :data:`PIXEL_FRAGMENT`: the per-pixel sphere-map shader
  (``spheremap-pixel`` on the GPU): the vertex stage moves the world-space position and normal
  into eye space (``view`` is rigid, so its 3x3 part moves normals too); the fragment stage
  reflects the normalised eye vector about the normalised interpolated normal (GLSL's
  ``reflect``) and applies the ``GL_SPHERE_MAP`` formula with its three-term ``m``
  (``src/envmap/param/sphere_gl.rs``), then samples the map with ``texture()`` and the
  texture's filter.
  The exact back direction (``m = 0``) is left to the GPU as a user's shader leaves it.
- :data:`MATCAP_FRAGMENT`: the matcap shader (method ``matcap``, with :data:`PIXEL_VERTEX`):
  the normalised interpolated eye-space normal indexes the lit sphere, ``st = n.xy/2 + 1/2``,
  as Blender's and three.js's matcap shaders do (``src/render/matcap.rs``; ``n.z`` ignored).
- :data:`BACKGROUND_VERTEX` / :data:`BACKGROUND_FRAGMENT`: the environment behind the mirror
  (camera rays that miss), Mitsuba's ``envmap`` looked up as
  ``src/envmap/param/latlong_mitsuba.rs`` does
  (u texel-centred and periodic, v align-corners, bilinear by hand with ``texelFetch``) at the
  pixel's ray ``d_eye = (x_ndc / P[0,0], y_ndc / P[1,1], -1)`` in world space and rotated by
  the environment's ``Rᵀ``. Alpha 0 marks these pixels (the hit mask is alpha > 0).
- :func:`texgen_program`: a user's GLSL formula for ``(s, t)`` from an eye-space position
  ``p`` and normal ``n``, run per vertex (transform feedback) or per fragment (one point per
  input, flat inputs), so that formulas found in matcap shaders run on Mesa as written.

Fixed-function texgen (``spheremap-vertex``) has no shader: it is GL's own pipeline.
"""

from __future__ import annotations

__all__ = [
    "BACKGROUND_FRAGMENT",
    "BACKGROUND_VERTEX",
    "MATCAP_FRAGMENT",
    "PIXEL_FRAGMENT",
    "PIXEL_VERTEX",
    "texgen_function",
    "texgen_program",
]

PIXEL_VERTEX = """#version 330 compatibility
layout(location = 0) in vec3 position;   // world space
layout(location = 1) in vec3 normal;     // world space, unit
uniform mat4 view;                       // world -> eye (rigid)
uniform mat4 projection;
out vec3 eye_position;
out vec3 eye_normal;
void main() {
    vec4 e = view * vec4(position, 1.0);
    eye_position = e.xyz;
    eye_normal = mat3(view) * normal;
    gl_Position = projection * e;
}
"""

PIXEL_FRAGMENT = """#version 330 compatibility
in vec3 eye_position;
in vec3 eye_normal;
uniform sampler2D sphere_map;
layout(location = 0) out vec4 colour;
void main() {
    vec3 r = reflect(normalize(eye_position), normalize(eye_normal));
    float m = 2.0 * sqrt(r.x * r.x + r.y * r.y + (r.z + 1.0) * (r.z + 1.0));
    vec2 st = r.xy / m + 0.5;
    colour = vec4(texture(sphere_map, st).rgb, 1.0);
}
"""

MATCAP_FRAGMENT = """#version 330 compatibility
in vec3 eye_position;
in vec3 eye_normal;
uniform sampler2D sphere_map;   // the matcap, in the sphere map's layout
layout(location = 0) out vec4 colour;
void main() {
    vec2 st = normalize(eye_normal).xy * 0.5 + 0.5;
    colour = vec4(texture(sphere_map, st).rgb, 1.0);
}
"""

BACKGROUND_VERTEX = """#version 330 compatibility
void main() {
    // One triangle covering the viewport (vertex ids 0, 1, 2), at the far plane.
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(p * 2.0 - 1.0, 1.0, 1.0);
}
"""

BACKGROUND_FRAGMENT = """#version 330 compatibility
uniform sampler2D environment;   // lat-long, row 0 = the top (+Y), uploaded as it is stored
uniform vec2 viewport;           // W, H
uniform vec2 focal;              // P[0,0], P[1,1]
uniform mat3 eye_to_world;       // the view's rotation, transposed
uniform mat3 world_to_env;       // the environment rotation, transposed
layout(location = 0) out vec4 colour;
const float PI = 3.14159265358979323846;
vec3 texel(ivec2 ij, ivec2 size) {
    ij.x = ((ij.x % size.x) + size.x) % size.x;   // u is periodic
    ij.y = clamp(ij.y, 0, size.y - 1);
    return texelFetch(environment, ij, 0).rgb;
}
void main() {
    vec2 ndc = gl_FragCoord.xy / viewport * 2.0 - 1.0;
    vec3 d = normalize(world_to_env * (eye_to_world * vec3(ndc / focal, -1.0)));
    float u = atan(d.x, -d.z) / (2.0 * PI);
    u = u - floor(u);
    float v = atan(length(d.xz), d.y) / PI;   // acos loses digits (and Mesa approximates it)
    ivec2 size = textureSize(environment, 0);
    float x = u * float(size.x) - 0.5;          // texel-centred
    float y = v * float(size.y - 1);            // align-corners
    vec2 f = vec2(x - floor(x), y - floor(y));
    ivec2 ij = ivec2(int(floor(x)), int(floor(y)));
    vec3 top = mix(texel(ij, size), texel(ij + ivec2(1, 0), size), f.x);
    vec3 bottom = mix(texel(ij + ivec2(0, 1), size), texel(ij + ivec2(1, 1), size), f.x);
    colour = vec4(mix(top, bottom, f.y), 0.0);
}
"""


def texgen_function(body: str) -> str:
    """``vec2 texgen(vec3 p, vec3 n)`` with the user's ``body``: GLSL statements that
    ``return`` a ``vec2``, or a single expression (no ``return``), which is returned."""
    text = body.strip()
    if "return" not in text:
        text = f"return vec2({text.rstrip(';')});"
    return f"vec2 texgen(vec3 p, vec3 n) {{\n{text}\n}}\n"


def texgen_program(body: str, stage: str) -> tuple[str, str]:
    """The (vertex, fragment) sources that evaluate ``texgen(p, n)`` per vertex (``stage =
    "vertex"``: the result is the transform-feedback varying ``st``) or per fragment
    (``"fragment"``: input ``k`` is drawn as a point on pixel ``(k % width, k / width)`` of a
    ``grid`` wide target, with flat inputs, and the result written to red and green)."""
    fn = texgen_function(body)
    if stage == "vertex":
        vert = (
            "#version 330 compatibility\n"
            "layout(location = 0) in vec3 p_in;\nlayout(location = 1) in vec3 n_in;\n"
            "out vec2 st;\n" + fn + "void main() {\n    st = texgen(p_in, n_in);\n"
            "    gl_Position = vec4(0.0, 0.0, 0.0, 1.0);\n}\n"
        )
        frag = (
            "#version 330 compatibility\nlayout(location = 0) out vec4 colour;\n"
            "void main() { colour = vec4(0.0); }\n"
        )
        return vert, frag
    if stage != "fragment":
        raise ValueError(f"stage must be 'vertex' or 'fragment', got {stage!r}")
    vert = """#version 330 compatibility
layout(location = 0) in vec3 p_in;
layout(location = 1) in vec3 n_in;
uniform ivec2 grid;
flat out vec3 p_flat;
flat out vec3 n_flat;
void main() {
    p_flat = p_in;
    n_flat = n_in;
    vec2 ij = vec2(float(gl_VertexID % grid.x), float(gl_VertexID / grid.x)) + 0.5;
    gl_Position = vec4(ij / vec2(grid) * 2.0 - 1.0, 0.0, 1.0);
}
"""
    frag = (
        "#version 330 compatibility\nflat in vec3 p_flat;\nflat in vec3 n_flat;\n"
        "layout(location = 0) out vec4 colour;\n" + fn + "void main() {\n"
        "    colour = vec4(texgen(p_flat, n_flat), 0.0, 1.0);\n}\n"
    )
    return vert, frag
