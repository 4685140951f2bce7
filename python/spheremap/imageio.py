"""Image files on the Python side: reading any format the project meets, and writing by the
file's extension (never another format than the name says).

Reading: EXR, Radiance HDR and PNG through the Rust core (``spheremap.read_image``: 8/16-bit
data sRGB-decoded to linear), anything else — or a feature the Rust readers lack, such as a
DWA-compressed EXR — through OpenImageIO (the ``report`` extra). Writing: ``.exr`` as float
EXR (the core, atomic), ``.png`` as an 8-bit sRGB preview (the core's tone map: x 2^exposure,
clamp, sRGB; atomic); any other extension is refused.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt

from spheremap import _core

__all__ = ["RUST_FORMATS", "WRITABLE", "read_image", "write_image"]

RUST_FORMATS = (".exr", ".hdr", ".png")
#: Extensions :func:`write_image` writes, and how.
WRITABLE = {".exr": "float EXR", ".png": "8-bit sRGB PNG preview"}


def read_image(path: str | Path, layer: str | None = None) -> npt.NDArray[np.float32]:
    """Reads an image file as float32 (H, W, 3) (see the module docs; ``layer``: an EXR layer
    such as a matcap's ``diffuse``/``specular``)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"image file not found: {path}")
    if path.suffix.lower() in RUST_FORMATS:
        try:
            return _core.read_image(path, layer)
        except _core.UnsupportedFormatError:
            pass
    try:
        import OpenImageIO as oiio
    except ImportError as e:
        raise ImportError(
            f"reading {path} needs OpenImageIO: pip install 'spheremap[report]'"
        ) from e
    buf = oiio.ImageBuf(str(path))
    if buf.has_error:
        raise _core.BadFileError(f"{path}: cannot read image: {buf.geterror()}")
    names = list(buf.spec().channelnames)
    want = [c if layer is None else f"{layer}.{c}" for c in ("R", "G", "B")]
    if all(w in names for w in want):
        idx = [names.index(w) for w in want]
    elif layer is None and len(names) >= 3 and not any("." in n for n in names[:3]):
        idx = [0, 1, 2]  # an RGB(A) image whose channels are not named R, G, B
    else:
        raise _core.BadFileError(
            f"{path}: no channels {', '.join(want)} (the file has: {', '.join(names)})"
        )
    px = buf.get_pixels(oiio.FLOAT)
    if px is None or buf.has_error:
        raise _core.BadFileError(f"{path}: cannot read pixels: {buf.geterror()}")
    px = px.reshape(buf.spec().height, buf.spec().width, -1)
    return np.ascontiguousarray(px[..., idx], dtype=np.float32)


def write_image(path: str | Path, image: npt.ArrayLike, *, exposure: float = 0.0) -> Path:
    """Writes ``image`` (H, W, 3) to ``path`` in the format its extension names (see
    :data:`WRITABLE`; ``exposure`` in stops applies to PNG previews); the parent folder is
    created. Raises ValueError for any other extension."""
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in WRITABLE:
        raise ValueError(
            f"{p}: cannot tell the format from the extension {p.suffix!r}; "
            f"use one of {', '.join(WRITABLE)}"
        )
    img = np.ascontiguousarray(image, dtype=np.float32)
    p.parent.mkdir(parents=True, exist_ok=True)
    if ext == ".exr":
        _core.write_exr(p, img)
    else:
        _core.write_png(p, img, exposure=exposure)
    return p
