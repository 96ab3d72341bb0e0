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
    attributes = {"compression": "zip"} if ext == ".exr" else {
        # the values are straight already: OpenImageIO must not divide them again
        "oiio:UnassociatedAlpha": 1}
    _write(path, data, fmt, ("R", "G", "B", "A"), attributes)


def write_layers(path: str, layer: str, passes: dict) -> None:
    """A multilayer EXR as Blender writes one: channels "<layer>.<pass>.<channel>" for
    passes {name: (channel ids, (H, W, C) float32)}, linear, row 0 at the top."""
    import OpenImageIO as oiio
    names, planes = [], []
    for name, (channels, data) in passes.items():
        names += [f"{layer}.{name}.{c}" for c in channels]
        planes.append(np.asarray(data, np.float32).reshape(data.shape[:2] + (len(channels),)))
    _write(path, np.ascontiguousarray(np.concatenate(planes, axis=2)), oiio.FLOAT, names,
           {"compression": "zip"})


def _write(path: str, data: np.ndarray, fmt, channelnames, attributes: dict) -> None:
    """Write through a temporary file renamed at the end: never a half-written image under
    the final name, and nothing left behind by a failed write or rename."""
    import OpenImageIO as oiio
    h, w, c = data.shape
    spec = oiio.ImageSpec(w, h, c, fmt)
    spec.channelnames = tuple(channelnames)
    for key, value in attributes.items():
        spec.attribute(key, value)
    ext = os.path.splitext(path)[1].lower()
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
            os.replace(tmp, path)
        except OSError as exc:
            raise OSError(f"cannot write {path!r}: {exc.strerror or exc}") from None
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def read_image(path: str) -> np.ndarray:
    """(H, W, C) float32, row 0 at the top."""
    import OpenImageIO as oiio
    buf = oiio.ImageBuf(path)
    if buf.has_error:
        raise OSError(f"cannot read {path!r}: {buf.geterror()}")
    return np.asarray(buf.get_pixels(oiio.FLOAT), np.float32)
