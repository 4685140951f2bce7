"""The GL reference renderer: Mesa's OpenGL (llvmpipe, headless through EGL) renders the
approximation as applications ship it, beside Mitsuba's ground truth and the core's software
emulation (a layer beside :mod:`spheremap.mitsuba`).

- :mod:`.render` — :func:`render_gl`: a scene's mirror by fixed-function ``GL_SPHERE_MAP``
  texgen (``spheremap-vertex``) or a GLSL per-pixel shader (``spheremap-pixel``), with the
  texture filter a user would pick;
- :mod:`.texgen` — GL's own ``(s, t)``: :func:`fixed_function_texgen` of eye-space vertices,
  and :func:`glsl_texgen` of a GLSL formula (matcap shaders' formulas, run on Mesa);
- :mod:`.shaders` (the GLSL), :mod:`.geometry` (what is drawn: meshes, the tessellated
  sphere), :mod:`.rows` (GL's bottom-up rows, converted once), :mod:`.client` and
  :mod:`.worker` (the child process that owns the context).

The GL code is loaded lazily: importing this package imports no PyOpenGL and creates no
context; the first GL call starts the worker. Without PyOpenGL, libEGL or Mesa's driver the
call raises :class:`GLUnavailable` naming what to install (``pip install 'spheremap[gl]'``;
Debian: ``apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri``), and the rest of the
package works as before.
"""

from spheremap.gl.client import GLError, GLUnavailable, gl_info, shutdown
from spheremap.gl.render import GL_METHODS, TEXTURE_FILTERS, GLRender, render_gl
from spheremap.gl.texgen import fixed_function_texgen, glsl_texgen

__all__ = [
    "GL_METHODS",
    "TEXTURE_FILTERS",
    "GLError",
    "GLRender",
    "GLUnavailable",
    "fixed_function_texgen",
    "gl_info",
    "glsl_texgen",
    "render_gl",
    "shutdown",
]
