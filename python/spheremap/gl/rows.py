"""GL's row order against the project's, converted in one place.

# Convention (written once here; pinned by ``tests/test_gl.py``)

The project's images store row 0 at the *top* (``src/image/mod.rs``). GL numbers rows from the
*bottom*: the first row given to ``glTexImage2D`` is the texture's ``t = 0`` row, and the first
row ``glReadPixels`` returns is the window's bottom row (window ``y`` from ``0`` to ``1``).

- A **sphere map** is sampled by ``(s, t)`` with ``t = 0`` at the bottom
  (``src/envmap/param/sphere_gl.rs``:
  row ``j`` of an N x N map holds ``v = 1 - (j + 1/2)/N``), so it is uploaded with its rows
  reversed: :func:`gl_rows` (GL's texel row ``k`` is the project's row ``N - 1 - k``).
- A **framebuffer** read back with ``glReadPixels`` is bottom-up: :func:`gl_rows` turns it
  into the project's top-down image (the pixel centres of ``spheremap.scene.gl_camera``).
- The **lat-long environment** of the background is read with ``texelFetch`` by the
  shader's own integer row index (``spheremap.gl.shaders``), so it is uploaded as stored.

Reversing the rows is its own inverse, so one function serves both directions.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["gl_rows"]


def gl_rows(image: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """``image`` (H, W, C) with its rows reversed, float32 and contiguous: a top-down image
    in GL's bottom-up order, or a ``glReadPixels`` result in the project's."""
    a = np.asarray(image, dtype=np.float32)
    if a.ndim != 3:
        raise ValueError(f"an image is (H, W, C), got shape {a.shape}")
    return np.ascontiguousarray(a[::-1])
