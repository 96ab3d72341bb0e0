"""Writing results: linear float EXR, or 8-bit PNG through the sRGB 'Standard' transform."""
from __future__ import annotations

import os

import numpy as np

from .color import linear_to_srgb

FORMATS = (".exr", ".png")


def check_writable(path: str, what: str = "output") -> None:
    """Refuse, before any work, a file that could not be written at the end: OSError
    naming the file and the reason. Its folder is created if missing (as Blender does)."""
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise OSError(f"cannot write {what} {path!r}: it is a folder")
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise OSError(f"cannot write {what} {path!r}: its folder cannot be created "
                      f"({exc.strerror or exc})") from None
    if not os.access(folder, os.W_OK):
        raise OSError(f"cannot write {what} {path!r}: its folder {folder!r} is not writable")
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise OSError(f"cannot write {what} {path!r}: the file is read-only")


def write_image(path: str, rgba: np.ndarray) -> None:
    """rgba: (H, W, 4) float32 linear, premultiplied, row 0 at the top. The format follows
    the extension (EXR keeps it premultiplied, as Blender's EXRs are)."""
    import OpenImageIO as oiio
    ext = os.path.splitext(path)[1].lower()
    if ext not in FORMATS:
        raise ValueError(f"output {path!r}: use a .exr or .png file name")
    if ext == ".png":
        # PNG alpha is straight: un-premultiply before the transfer curve, as Blender does
        alpha = np.clip(rgba[..., 3:4], 0, 1)
        straight = np.where(alpha > 0, rgba[..., :3] / np.maximum(alpha, 1e-12), 0.0)
        data = np.concatenate([linear_to_srgb(straight), alpha], axis=2)
        data = np.round(data * 255.0).astype(np.uint8)
        fmt = oiio.UINT8
    else:
        data = np.ascontiguousarray(rgba, np.float32)
        fmt = oiio.FLOAT
    h, w, c = data.shape
    spec = oiio.ImageSpec(w, h, c, fmt)
    spec.channelnames = ("R", "G", "B", "A")
    if ext == ".exr":
        spec.attribute("compression", "zip")
    else:       # the values are straight already: OpenImageIO must not divide them again
        spec.attribute("oiio:UnassociatedAlpha", 1)
    tmp = path + ".tmp" + ext
    try:
        out = oiio.ImageOutput.create(tmp)
        if out is None or not out.open(tmp, spec):
            raise OSError(f"cannot write {path!r}: {oiio.geterror() or 'no writer'}")
        ok = out.write_image(data)
        out.close()
        if not ok:
            raise OSError(f"cannot write {path!r}: {oiio.geterror() or 'write failed'}")
        try:
            os.replace(tmp, path)   # never leave a half-written image under the final name
        except OSError as exc:
            raise OSError(f"cannot write {path!r}: {exc.strerror or exc}") from None
    finally:
        if os.path.exists(tmp):     # a failed write or rename leaves nothing behind
            os.remove(tmp)


def read_image(path: str) -> np.ndarray:
    """(H, W, C) float32, row 0 at the top."""
    import OpenImageIO as oiio
    buf = oiio.ImageBuf(path)
    if buf.has_error:
        raise OSError(f"cannot read {path!r}: {buf.geterror()}")
    return np.asarray(buf.get_pixels(oiio.FLOAT), np.float32)
