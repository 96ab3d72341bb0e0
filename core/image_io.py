"""Writing results: linear float EXR, or 8-bit PNG through the sRGB 'Standard' transform."""
from __future__ import annotations

import os

import numpy as np

from .color import linear_to_srgb

FORMATS = (".exr", ".png")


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
    out = oiio.ImageOutput.create(tmp)
    if out is None or not out.open(tmp, spec):
        raise OSError(f"cannot write {path!r}: {oiio.geterror()}")
    ok = out.write_image(data)
    out.close()
    if not ok:
        raise OSError(f"cannot write {path!r}: {oiio.geterror()}")
    os.replace(tmp, path)   # never leave a half-written image under the final name


def read_image(path: str) -> np.ndarray:
    """(H, W, C) float32, row 0 at the top."""
    import OpenImageIO as oiio
    buf = oiio.ImageBuf(path)
    if buf.has_error:
        raise OSError(f"cannot read {path!r}: {buf.geterror()}")
    return np.asarray(buf.get_pixels(oiio.FLOAT), np.float32)
