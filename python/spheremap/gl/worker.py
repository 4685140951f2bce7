"""The GL worker: the child process that owns the OpenGL context (run as ``python -m
spheremap.gl.worker`` by :mod:`spheremap.gl.client`, never imported by the parent for use).

Why a process of its own: PyOpenGL picks its platform once per process from
``PYOPENGL_PLATFORM`` when it is first imported, and Mesa's llvmpipe brings its own libLLVM;
in a child, the platform is EGL without touching the user's process (which may have imported
PyOpenGL for a window of its own, or Dr.Jit with another libLLVM), and a driver crash ends
the child, not the caller.

The context: EGL's surfaceless platform (``EGL_MESA_platform_surfaceless``) with no config
(``EGL_KHR_no_config_context``), ``eglBindAPI(EGL_OPENGL_API)`` and no version requested, so
Mesa gives its compatibility profile (fixed-function texgen needs it); the client sets
``LIBGL_ALWAYS_SOFTWARE=1`` and ``GALLIUM_DRIVER=llvmpipe`` in this process's environment
only, so the reference is Mesa's software rasteriser on any machine. Everything renders into
framebuffer objects (float32 colour, float32 depth); nothing is shown.

Protocol: the parent writes pickled ``(operation, keyword arguments)`` tuples to stdin; each
gets one pickled reply on the original stdout, ``("ok", result)``, ``("unavailable",
message)`` (no usable GL: the client raises ``GLUnavailable``), ``("value", message)`` (bad
input, e.g. a shader that does not compile) or ``("error", message)``. File descriptor 1 is
pointed at stderr first, so nothing a library prints can corrupt the replies. End of input
ends the process.
"""

from __future__ import annotations

import ctypes
import os
import pickle
import sys
import traceback
from typing import Any

import numpy as np

__all__ = ["main"]

#: ``EGL_PLATFORM_SURFACELESS_MESA`` (EGL_MESA_platform_surfaceless).
_SURFACELESS = 0x31DD
#: Debian's packages of what this process loads, for the messages that say what is missing.
APT_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri"


class Unavailable(RuntimeError):
    """No usable OpenGL here (reported to the parent as such)."""


class BadInput(ValueError):
    """The request cannot be run as given (reported to the parent as a ValueError)."""


def _import_gl() -> tuple[Any, Any]:
    try:
        from OpenGL import EGL, GL
    except ImportError as e:
        raise Unavailable(
            f"PyOpenGL cannot be imported ({e}): pip install 'spheremap[gl]' (PyOpenGL)"
        ) from e
    except Exception as e:  # ctypes cannot load libEGL/libGL: PyOpenGL raises assorted errors
        raise Unavailable(
            f"PyOpenGL cannot load libEGL/libGL ({type(e).__name__}: {e}): on Debian/Ubuntu "
            f"apt-get install {APT_PACKAGES}"
        ) from e
    return EGL, GL


class Context:
    """The EGL context and the operations run in it (one per request kind)."""

    def __init__(self) -> None:
        EGL, GL = _import_gl()
        self.EGL, self.GL = EGL, GL
        try:
            from OpenGL.EGL.EXT.platform_base import eglGetPlatformDisplayEXT

            dpy = eglGetPlatformDisplayEXT(_SURFACELESS, EGL.EGL_DEFAULT_DISPLAY, None)
        except Exception as e:
            raise Unavailable(
                f"EGL has no surfaceless platform here ({type(e).__name__}: {e}): "
                f"apt-get install {APT_PACKAGES}"
            ) from e
        if not dpy:
            raise Unavailable(
                "no EGL driver offers a surfaceless display (libglvnd found no vendor "
                f"library, or it lacks EGL_MESA_platform_surfaceless): apt-get install "
                f"{APT_PACKAGES}"
            )
        major, minor = EGL.EGLint(), EGL.EGLint()
        try:
            ok = EGL.eglInitialize(dpy, ctypes.pointer(major), ctypes.pointer(minor))
        except Exception as e:
            raise Unavailable(
                f"eglInitialize failed ({type(e).__name__}: {e}): apt-get install {APT_PACKAGES}"
            ) from e
        if not ok:
            raise Unavailable(f"eglInitialize failed: apt-get install {APT_PACKAGES}")
        if not EGL.eglBindAPI(EGL.EGL_OPENGL_API):
            raise Unavailable("this EGL cannot bind desktop OpenGL (EGL_OPENGL_API)")
        ctx = EGL.eglCreateContext(dpy, EGL.EGLConfig(), EGL.EGL_NO_CONTEXT, None)
        if not ctx:
            raise Unavailable(
                "eglCreateContext without a config failed (EGL_KHR_no_config_context is "
                f"needed: Mesa has it): apt-get install {APT_PACKAGES}"
            )
        if not EGL.eglMakeCurrent(dpy, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, ctx):
            raise Unavailable("eglMakeCurrent without surfaces failed (EGL_KHR_surfaceless)")
        self.dpy, self.ctx = dpy, ctx
        profile = int(GL.glGetIntegerv(GL.GL_CONTEXT_PROFILE_MASK))
        version = tuple(
            int(x)
            for x in (GL.glGetIntegerv(GL.GL_MAJOR_VERSION), GL.glGetIntegerv(GL.GL_MINOR_VERSION))
        )
        if version < (3, 3) or not profile & GL.GL_CONTEXT_COMPATIBILITY_PROFILE_BIT:
            raise Unavailable(
                f"OpenGL {version[0]}.{version[1]} (profile mask {profile}) here; the "
                "reference needs a 3.3+ compatibility profile (Mesa's llvmpipe gives 4.5)"
            )
        n = int(GL.glGetIntegerv(GL.GL_NUM_EXTENSIONS))
        self.extensions = {GL.glGetStringi(GL.GL_EXTENSIONS, i).decode() for i in range(n)}
        GL.glClampColor(GL.GL_CLAMP_READ_COLOR, GL.GL_FALSE)
        GL.glClampColor(GL.GL_CLAMP_VERTEX_COLOR, GL.GL_FALSE)
        GL.glClampColor(GL.GL_CLAMP_FRAGMENT_COLOR, GL.GL_FALSE)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 1)

    # --- helpers --------------------------------------------------------------------------

    def _string(self, name: int) -> str:
        return self.GL.glGetString(name).decode()

    def max_anisotropy(self) -> float:
        GL = self.GL
        if "GL_ARB_texture_filter_anisotropic" not in self.extensions and (
            "GL_EXT_texture_filter_anisotropic" not in self.extensions
        ):
            return 0.0
        return float(GL.glGetFloatv(0x84FF))  # GL_MAX_TEXTURE_MAX_ANISOTROPY

    def _program(self, vert: str, frag: str, feedback: list[str] | None = None) -> int:
        GL = self.GL
        shaders = []
        for kind, src in ((GL.GL_VERTEX_SHADER, vert), (GL.GL_FRAGMENT_SHADER, frag)):
            sh = GL.glCreateShader(kind)
            GL.glShaderSource(sh, src)
            GL.glCompileShader(sh)
            if not GL.glGetShaderiv(sh, GL.GL_COMPILE_STATUS):
                log = GL.glGetShaderInfoLog(sh).decode(errors="replace")
                which = "vertex" if kind == GL.GL_VERTEX_SHADER else "fragment"
                raise BadInput(f"the {which} shader does not compile:\n{log}\n--- source:\n{src}")
            shaders.append(sh)
        prog = GL.glCreateProgram()
        for sh in shaders:
            GL.glAttachShader(prog, sh)
        if feedback:
            names = (ctypes.c_char_p * len(feedback))(*(f.encode() for f in feedback))
            GL.glTransformFeedbackVaryings(
                prog,
                len(feedback),
                ctypes.cast(names, ctypes.POINTER(ctypes.POINTER(GL.GLchar))),
                GL.GL_INTERLEAVED_ATTRIBS,
            )
        GL.glLinkProgram(prog)
        for sh in shaders:
            GL.glDeleteShader(sh)
        if not GL.glGetProgramiv(prog, GL.GL_LINK_STATUS):
            log = GL.glGetProgramInfoLog(prog).decode(errors="replace")
            GL.glDeleteProgram(prog)
            raise BadInput(f"the program does not link:\n{log}")
        return int(prog)

    def _framebuffer(self, width: int, height: int, depth: bool) -> tuple[int, list[int]]:
        """A bound FBO with a float32 RGBA colour (and float32 depth) renderbuffer."""
        GL = self.GL
        fbo = int(GL.glGenFramebuffers(1))
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, fbo)
        rbs = []
        for fmt, attach in ((GL.GL_RGBA32F, GL.GL_COLOR_ATTACHMENT0),) + (
            ((GL.GL_DEPTH_COMPONENT32F, GL.GL_DEPTH_ATTACHMENT),) if depth else ()
        ):
            rb = int(GL.glGenRenderbuffers(1))
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, fmt, width, height)
            GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, attach, GL.GL_RENDERBUFFER, rb)
            rbs.append(rb)
        status = GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER)
        if status != GL.GL_FRAMEBUFFER_COMPLETE:
            raise RuntimeError(f"framebuffer incomplete (status 0x{int(status):x})")
        GL.glViewport(0, 0, width, height)
        return fbo, rbs

    def _release_framebuffer(self, fbo: int, rbs: list[int]) -> None:
        GL = self.GL
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, 0)
        GL.glDeleteRenderbuffers(len(rbs), rbs)
        GL.glDeleteFramebuffers(1, [fbo])

    def _read(self, width: int, height: int) -> np.ndarray:
        """The bound framebuffer's RGBA as float32 (height, width, 4) in GL's row order
        (row 0 = the bottom; the client flips it once, :mod:`spheremap.gl.rows`)."""
        from OpenGL.raw.GL.VERSION.GL_1_0 import glReadPixels

        GL = self.GL
        out = np.empty((height, width, 4), dtype=np.float32)
        glReadPixels(
            0, 0, width, height, GL.GL_RGBA, GL.GL_FLOAT, out.ctypes.data_as(ctypes.c_void_p)
        )
        return out

    def _buffer(self, target: int, data: np.ndarray) -> int:
        GL = self.GL
        b = int(GL.glGenBuffers(1))
        GL.glBindBuffer(target, b)
        GL.glBufferData(target, data.nbytes, data, GL.GL_STATIC_DRAW)
        return b

    def _texture(self, image: np.ndarray, texture_filter: str) -> int:
        """A GL_RGB32F texture of ``image`` (uploaded row by row as given: its row 0 is the
        texture's t = 0 row), edges clamped, with ``texture_filter``: ``linear``
        (GL_LINEAR), ``mipmap`` (GL_LINEAR_MIPMAP_LINEAR over glGenerateMipmap's chain),
        ``anisotropic`` (that and the driver's largest anisotropy), ``nearest``."""
        GL = self.GL
        h, w, _ = image.shape
        tex = int(GL.glGenTextures(1))
        GL.glBindTexture(GL.GL_TEXTURE_2D, tex)
        data = np.ascontiguousarray(image, dtype=np.float32)
        GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, GL.GL_RGB32F, w, h, 0, GL.GL_RGB, GL.GL_FLOAT, data)
        GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_WRAP_S, GL.GL_CLAMP_TO_EDGE)
        GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_WRAP_T, GL.GL_CLAMP_TO_EDGE)
        mag = GL.GL_NEAREST if texture_filter == "nearest" else GL.GL_LINEAR
        if texture_filter in ("mipmap", "anisotropic"):
            minf = GL.GL_LINEAR_MIPMAP_LINEAR
            GL.glGenerateMipmap(GL.GL_TEXTURE_2D)
        else:
            minf = mag
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MAX_LEVEL, 0)
        GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MIN_FILTER, minf)
        GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MAG_FILTER, mag)
        if texture_filter == "anisotropic":
            top = self.max_anisotropy()
            if top <= 0.0:
                raise BadInput("this GL has no anisotropic filtering")
            GL.glTexParameterf(GL.GL_TEXTURE_2D, 0x84FE, top)  # GL_TEXTURE_MAX_ANISOTROPY
        return tex

    # --- operations -----------------------------------------------------------------------

    def op_info(self) -> dict[str, Any]:
        GL = self.GL
        return {
            "version": self._string(GL.GL_VERSION),
            "renderer": self._string(GL.GL_RENDERER),
            "vendor": self._string(GL.GL_VENDOR),
            "glsl": self._string(GL.GL_SHADING_LANGUAGE_VERSION),
            "profile": "compatibility",
            "max_anisotropy": self.max_anisotropy(),
            "max_texture_size": int(GL.glGetIntegerv(GL.GL_MAX_TEXTURE_SIZE)),
        }

    def op_texgen(self, positions: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """GL's fixed-function ``GL_SPHERE_MAP`` (s, t) of eye-space vertices (modelview and
        texture matrix the identity, ``GL_NORMALIZE`` on), read back through feedback mode
        (``glRenderMode(GL_FEEDBACK)``, ``GL_4D_COLOR_TEXTURE``: the vertices as the
        fixed-function vertex stage outputs them, before rasterisation). The projection puts
        every point inside the clip volume (clip w = 2 max |p| + 1), so none is dropped."""
        from OpenGL.raw.GL.VERSION.GL_1_0 import glFeedbackBuffer, glRenderMode

        GL = self.GL
        n = len(positions)
        fbo, rbs = self._framebuffer(1, 1, depth=False)  # feedback still needs a target
        GL.glUseProgram(0)
        GL.glMatrixMode(GL.GL_PROJECTION)
        w = 2.0 * float(np.abs(positions).max(initial=0.0)) + 1.0
        GL.glLoadMatrixf(np.diag([1.0, 1.0, 1.0, w]).astype(np.float32))
        GL.glMatrixMode(GL.GL_TEXTURE)
        GL.glLoadIdentity()
        GL.glMatrixMode(GL.GL_MODELVIEW)
        GL.glLoadIdentity()
        GL.glEnable(GL.GL_NORMALIZE)
        for coord, enable in ((GL.GL_S, GL.GL_TEXTURE_GEN_S), (GL.GL_T, GL.GL_TEXTURE_GEN_T)):
            GL.glTexGeni(coord, GL.GL_TEXTURE_GEN_MODE, GL.GL_SPHERE_MAP)
            GL.glEnable(enable)
        tex = self._texture(np.zeros((1, 1, 3), np.float32), "nearest")
        GL.glEnable(GL.GL_TEXTURE_2D)
        out = np.empty((n, 2), dtype=np.float32)
        chunk = 1 << 16
        record = 13  # GL_POINT_TOKEN, x y z w, r g b a, s t r q
        buf = (GL.GLfloat * (chunk * record))()
        GL.glEnableClientState(GL.GL_VERTEX_ARRAY)
        GL.glEnableClientState(GL.GL_NORMAL_ARRAY)
        try:
            for start in range(0, n, chunk):
                p = np.ascontiguousarray(positions[start : start + chunk], dtype=np.float32)
                q = np.ascontiguousarray(normals[start : start + chunk], dtype=np.float32)
                GL.glVertexPointer(3, GL.GL_FLOAT, 0, p)
                GL.glNormalPointer(GL.GL_FLOAT, 0, q)
                glFeedbackBuffer(len(buf), GL.GL_4D_COLOR_TEXTURE, buf)
                glRenderMode(GL.GL_FEEDBACK)
                GL.glDrawArrays(GL.GL_POINTS, 0, len(p))
                count = int(glRenderMode(GL.GL_RENDER))
                if count != len(p) * record:
                    raise RuntimeError(
                        f"feedback returned {count} values for {len(p)} points (want "
                        f"{len(p) * record}): points were clipped or the buffer overflowed"
                    )
                rec = np.frombuffer(buf, dtype=np.float32, count=count).reshape(-1, record)
                if not np.all(rec[:, 0] == float(GL.GL_POINT_TOKEN)):
                    raise RuntimeError("feedback returned records other than points")
                out[start : start + len(p)] = rec[:, 9:11]
        finally:
            GL.glDisableClientState(GL.GL_VERTEX_ARRAY)
            GL.glDisableClientState(GL.GL_NORMAL_ARRAY)
            GL.glDisable(GL.GL_TEXTURE_GEN_S)
            GL.glDisable(GL.GL_TEXTURE_GEN_T)
            GL.glDisable(GL.GL_TEXTURE_2D)
            GL.glDisable(GL.GL_NORMALIZE)
            GL.glDeleteTextures(1, [tex])
            self._release_framebuffer(fbo, rbs)
        return out

    def op_glsl_texgen(
        self, positions: np.ndarray, normals: np.ndarray, body: str, stage: str
    ) -> np.ndarray:
        """``texgen(p, n)`` of :func:`spheremap.gl.shaders.texgen_program` per input."""
        from spheremap.gl.shaders import texgen_program

        GL = self.GL
        n = len(positions)
        vert, frag = texgen_program(body, stage)
        prog = self._program(vert, frag, feedback=["st"] if stage == "vertex" else None)
        attribs = np.ascontiguousarray(np.concatenate([positions, normals], axis=1), np.float32)
        vbo = self._buffer(GL.GL_ARRAY_BUFFER, attribs)
        for loc, offset in ((0, 0), (1, 12)):
            GL.glEnableVertexAttribArray(loc)
            GL.glVertexAttribPointer(loc, 3, GL.GL_FLOAT, GL.GL_FALSE, 24, ctypes.c_void_p(offset))
        GL.glUseProgram(prog)
        try:
            if stage == "vertex":
                fbo, rbs = self._framebuffer(1, 1, depth=False)
                tfb = self._buffer(GL.GL_TRANSFORM_FEEDBACK_BUFFER, np.zeros((n, 2), np.float32))
                GL.glBindBufferBase(GL.GL_TRANSFORM_FEEDBACK_BUFFER, 0, tfb)
                GL.glEnable(GL.GL_RASTERIZER_DISCARD)
                GL.glBeginTransformFeedback(GL.GL_POINTS)
                GL.glDrawArrays(GL.GL_POINTS, 0, n)
                GL.glEndTransformFeedback()
                GL.glDisable(GL.GL_RASTERIZER_DISCARD)
                out = np.empty((n, 2), dtype=np.float32)
                GL.glGetBufferSubData(
                    GL.GL_TRANSFORM_FEEDBACK_BUFFER,
                    0,
                    out.nbytes,
                    out.ctypes.data_as(ctypes.c_void_p),
                )
                GL.glDeleteBuffers(1, [tfb])
            else:
                gw = min(n, 1024)
                gh = -(-n // gw)
                fbo, rbs = self._framebuffer(gw, gh, depth=False)
                GL.glUniform2i(GL.glGetUniformLocation(prog, "grid"), gw, gh)
                GL.glClearColor(0.0, 0.0, 0.0, 0.0)
                GL.glClear(GL.GL_COLOR_BUFFER_BIT)
                GL.glPointSize(1.0)
                GL.glDrawArrays(GL.GL_POINTS, 0, n)
                px = self._read(gw, gh).reshape(-1, 4)[:n]
                if not np.all(px[:, 3] == 1.0):
                    raise RuntimeError("some points were not rasterised onto their pixel")
                out = np.ascontiguousarray(px[:, :2])
            self._release_framebuffer(fbo, rbs)
        finally:
            GL.glUseProgram(0)
            for loc in (0, 1):
                GL.glDisableVertexAttribArray(loc)
            GL.glDeleteBuffers(1, [vbo])
            GL.glDeleteProgram(prog)
        return out

    def op_render(
        self,
        *,
        width: int,
        height: int,
        view: np.ndarray,
        projection: np.ndarray,
        positions: np.ndarray,
        normals: np.ndarray,
        faces: np.ndarray,
        sphere_map: np.ndarray,
        method: str,
        texture_filter: str,
        environment: np.ndarray | None,
        env_rotation: np.ndarray,
    ) -> np.ndarray:
        """The mirror mesh (world space) with the sphere map (given in GL's row order), by
        fixed-function texgen (``vertex``), the GLSL shader (``pixel``) or the matcap shader
        (``matcap``: the map is the lit sphere, indexed by the eye-space normal), over the
        environment (``None``: black); RGBA float32 in GL's row order, alpha 1 on the mesh."""
        from spheremap.gl.shaders import (
            BACKGROUND_FRAGMENT,
            BACKGROUND_VERTEX,
            MATCAP_FRAGMENT,
            PIXEL_FRAGMENT,
            PIXEL_VERTEX,
        )

        GL = self.GL
        fbo, rbs = self._framebuffer(width, height, depth=True)
        GL.glClearColor(0.0, 0.0, 0.0, 0.0)
        GL.glClearDepth(1.0)
        GL.glClear(GL.GL_COLOR_BUFFER_BIT | GL.GL_DEPTH_BUFFER_BIT)
        GL.glDisable(GL.GL_CULL_FACE)
        GL.glDisable(GL.GL_BLEND)
        GL.glDisable(GL.GL_DITHER)
        GL.glDisable(GL.GL_MULTISAMPLE)
        textures, buffers, programs = [], [], []
        try:
            if environment is not None:
                prog = self._program(BACKGROUND_VERTEX, BACKGROUND_FRAGMENT)
                programs.append(prog)
                GL.glActiveTexture(GL.GL_TEXTURE0)
                textures.append(self._texture(environment, "nearest"))
                GL.glUseProgram(prog)
                GL.glDisable(GL.GL_DEPTH_TEST)
                GL.glDepthMask(GL.GL_FALSE)
                u = lambda name: GL.glGetUniformLocation(prog, name)  # noqa: E731
                GL.glUniform1i(u("environment"), 0)
                GL.glUniform2f(u("viewport"), float(width), float(height))
                GL.glUniform2f(u("focal"), float(projection[0, 0]), float(projection[1, 1]))
                eye_to_world = np.ascontiguousarray(view[:3, :3].T, dtype=np.float32)
                GL.glUniformMatrix3fv(u("eye_to_world"), 1, GL.GL_TRUE, eye_to_world)
                to_env = np.ascontiguousarray(env_rotation.T, dtype=np.float32)
                GL.glUniformMatrix3fv(u("world_to_env"), 1, GL.GL_TRUE, to_env)
                GL.glDrawArrays(GL.GL_TRIANGLES, 0, 3)
                GL.glUseProgram(0)
                GL.glDepthMask(GL.GL_TRUE)
            GL.glEnable(GL.GL_DEPTH_TEST)
            GL.glDepthFunc(GL.GL_LESS)
            GL.glActiveTexture(GL.GL_TEXTURE0)
            textures.append(self._texture(sphere_map, texture_filter))
            vbo = self._buffer(
                GL.GL_ARRAY_BUFFER,
                np.ascontiguousarray(np.concatenate([positions, normals], axis=1), np.float32),
            )
            ibo = self._buffer(GL.GL_ELEMENT_ARRAY_BUFFER, np.ascontiguousarray(faces, np.uint32))
            buffers += [vbo, ibo]
            count = int(faces.size)
            if method == "vertex":
                self._draw_fixed_function(view, projection, count)
            else:
                frag = MATCAP_FRAGMENT if method == "matcap" else PIXEL_FRAGMENT
                prog = self._program(PIXEL_VERTEX, frag)
                programs.append(prog)
                GL.glUseProgram(prog)
                u = lambda name: GL.glGetUniformLocation(prog, name)  # noqa: E731
                GL.glUniform1i(u("sphere_map"), 0)
                GL.glUniformMatrix4fv(u("view"), 1, GL.GL_TRUE, view.astype(np.float32))
                GL.glUniformMatrix4fv(u("projection"), 1, GL.GL_TRUE, projection.astype(np.float32))
                for loc, offset in ((0, 0), (1, 12)):
                    GL.glEnableVertexAttribArray(loc)
                    GL.glVertexAttribPointer(
                        loc, 3, GL.GL_FLOAT, GL.GL_FALSE, 24, ctypes.c_void_p(offset)
                    )
                GL.glDrawElements(GL.GL_TRIANGLES, count, GL.GL_UNSIGNED_INT, ctypes.c_void_p(0))
                for loc in (0, 1):
                    GL.glDisableVertexAttribArray(loc)
                GL.glUseProgram(0)
            GL.glFinish()
            return self._read(width, height)
        finally:
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
            GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, 0)
            for b in buffers:
                GL.glDeleteBuffers(1, [b])
            for t in textures:
                GL.glDeleteTextures(1, [t])
            for p in programs:
                GL.glDeleteProgram(p)
            GL.glDisable(GL.GL_DEPTH_TEST)
            self._release_framebuffer(fbo, rbs)

    def _draw_fixed_function(self, view: np.ndarray, projection: np.ndarray, count: int) -> None:
        """The bound mesh through the fixed-function pipeline: modelview = view (world
        vertices -> eye space; normals by its inverse transpose, GL_NORMALIZE on),
        ``GL_SPHERE_MAP`` texgen for s and t, the texture by GL_REPLACE (no lighting)."""
        GL = self.GL
        GL.glUseProgram(0)
        GL.glMatrixMode(GL.GL_PROJECTION)
        GL.glLoadMatrixf(np.ascontiguousarray(projection.T, dtype=np.float32))
        GL.glMatrixMode(GL.GL_TEXTURE)
        GL.glLoadIdentity()
        GL.glMatrixMode(GL.GL_MODELVIEW)
        GL.glLoadMatrixf(np.ascontiguousarray(view.T, dtype=np.float32))
        GL.glDisable(GL.GL_LIGHTING)
        GL.glEnable(GL.GL_NORMALIZE)
        GL.glColor4f(1.0, 1.0, 1.0, 1.0)
        for coord, enable in ((GL.GL_S, GL.GL_TEXTURE_GEN_S), (GL.GL_T, GL.GL_TEXTURE_GEN_T)):
            GL.glTexGeni(coord, GL.GL_TEXTURE_GEN_MODE, GL.GL_SPHERE_MAP)
            GL.glEnable(enable)
        GL.glEnable(GL.GL_TEXTURE_2D)
        GL.glTexEnvi(GL.GL_TEXTURE_ENV, GL.GL_TEXTURE_ENV_MODE, GL.GL_REPLACE)
        GL.glEnableClientState(GL.GL_VERTEX_ARRAY)
        GL.glEnableClientState(GL.GL_NORMAL_ARRAY)
        GL.glVertexPointer(3, GL.GL_FLOAT, 24, ctypes.c_void_p(0))
        GL.glNormalPointer(GL.GL_FLOAT, 24, ctypes.c_void_p(12))
        GL.glDrawElements(GL.GL_TRIANGLES, count, GL.GL_UNSIGNED_INT, ctypes.c_void_p(0))
        GL.glDisableClientState(GL.GL_VERTEX_ARRAY)
        GL.glDisableClientState(GL.GL_NORMAL_ARRAY)
        GL.glDisable(GL.GL_TEXTURE_2D)
        GL.glDisable(GL.GL_TEXTURE_GEN_S)
        GL.glDisable(GL.GL_TEXTURE_GEN_T)
        GL.glDisable(GL.GL_NORMALIZE)


def main() -> int:
    """Serves requests until the parent closes the pipe (see the module docs)."""
    replies = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # anything printed from here on goes to stderr, not into the replies
    sys.stdout = sys.stderr
    requests = sys.stdin.buffer
    ctx: Context | None = None
    while True:
        try:
            op, kwargs = pickle.load(requests)
        except EOFError:
            return 0
        reply: tuple[str, Any]
        try:
            if ctx is None:
                ctx = Context()
            reply = ("ok", getattr(ctx, f"op_{op}")(**kwargs))
        except Unavailable as e:
            reply = ("unavailable", str(e))
        except BadInput as e:
            reply = ("value", str(e))
        except Exception as e:
            reply = ("error", f"{type(e).__name__}: {e}\n{traceback.format_exc()}")
        pickle.dump(reply, replies, protocol=pickle.HIGHEST_PROTOCOL)
        replies.flush()


if __name__ == "__main__":
    sys.exit(main())
