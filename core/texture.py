"""Image textures on material inputs, looked up as Cycles' Image Texture node does.

An `ImageTexture` is linear float32 pixels (row 0 at the top, as OpenImageIO and the
exporter store them) read at UV coordinates (v = 0 at the bottom), after an optional
Mapping node in POINT form: (u, v, 0) -> R (uv * scale) + location. Cycles' conventions:

- Linear: bilinear between texel centres, x = u W - 0.5 (the environment's lookup);
- Closest: the texel floor(u W), floor(v H);
- Cubic: the uniform cubic B-spline over the 4 x 4 texels around x = u W - 0.5 (Cycles'
  CPU kernel, which smooths: it does not pass through the texel values);
- extension Repeat (wrap), Extend (clamp to the edge texels), Clip (taps outside the
  image are black), Mirror (reflect at the edges);
- an 8-bit sRGB image is blended in its encoding and decoded after;
- a UDIM image (`TiledTexture`) is one texture per tile: the mapped UV (u, v) falls on
  tile 1001 + floor(u) + 10 floor(v), read there at (u - floor(u), v - floor(v)) with
  the node's interpolation and extension; a UV on no tile reads Cycles' missing-image
  magenta.

Lookups are vectorised over the shading points and return (n, 3) float32.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .color import srgb_to_linear

INTERPOLATIONS = ("Linear", "Closest", "Cubic")
EXTENSIONS = ("REPEAT", "EXTEND", "CLIP", "MIRROR")


@dataclasses.dataclass
class ImageTexture:
    pixels: np.ndarray      # (H, W, 3) float32 linear RGB (or 4: RGBA), row 0 at the top
    interpolation: str = "Linear"
    extension: str = "REPEAT"
    rotation: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    scale: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(3))
    location: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    # pixels are sRGB-encoded (an 8-bit sRGB image): Cycles blends such texels first and
    # decodes the result, which is darker than blending decoded texels
    srgb_encoded: bool = False
    name: str = "texture"
    uv_map: str = ""        # the UV map a UV Map node names; "" for the render UV map
    # what the Vector reads: "UV", or the Texture Coordinate's "Object" or "Generated"
    # (then lookups take (n, 3) vectors, and the flat projection reads their x and y)
    coordinates: str = "UV"

    def __post_init__(self):
        px = np.asarray(self.pixels, np.float32)
        if px.ndim != 3 or px.shape[2] not in (3, 4) or px.shape[0] < 1 or px.shape[1] < 1:
            raise ValueError(f"texture {self.name!r}: pixels must be (H, W, 3 or 4), got {px.shape}")
        if self.interpolation not in INTERPOLATIONS:
            raise ValueError(f"texture {self.name!r}: interpolation {self.interpolation!r}")
        if self.extension not in EXTENSIONS:
            raise ValueError(f"texture {self.name!r}: extension {self.extension!r}")
        # textures of one image share its pixels: no copy here
        self.pixels = px
        self._flat = px.reshape(-1, px.shape[2])
        self._mapped = not (np.allclose(self.rotation, np.eye(3)) and np.allclose(self.scale, 1)
                            and np.allclose(self.location, 0))

    @property
    def height(self) -> int:
        return self.pixels.shape[0]

    @property
    def width(self) -> int:
        return self.pixels.shape[1]

    @property
    def has_alpha(self) -> bool:
        return self.pixels.shape[2] == 4

    def lookup(self, uv: np.ndarray) -> np.ndarray:
        """(n, 2) UV coordinates -> (n, 3) float32 linear RGB."""
        return self.lookup_rgba(uv)[:, :3]

    def lookup_alpha(self, uv: np.ndarray) -> np.ndarray:
        """(n,) float32 alpha (1 for an image without one)."""
        if not self.has_alpha:
            return np.ones(as_vectors(uv).shape[0], np.float32)
        return self.lookup_rgba(uv)[:, 3]

    def lookup_rgba(self, uv: np.ndarray) -> np.ndarray:
        """(n, 2) UV (or (n, 3) vectors) -> (n, C) float32: RGB linear (decoded after the
        blend), and alpha."""
        if self._mapped:
            u, v = _mapped(self, uv)
        else:                           # UVs, or vectors whose x and y the projection reads
            a = np.asarray(uv, np.float64)
            a = a.reshape(-1, a.shape[-1])
            u, v = a[:, 0], a[:, 1]
        bad = ~(np.isfinite(u) & np.isfinite(v))
        u, v = np.where(bad, 0.0, u), np.where(bad, 0.0, v)
        H, W = self.height, self.width
        if self.interpolation == "Closest":
            out = self._texels(np.floor(u * W), np.floor(v * H))
        elif self.interpolation == "Cubic":
            x, y = u * W - 0.5, v * H - 0.5
            x0, y0 = np.floor(x), np.floor(y)
            wx, wy = _bspline_weights(x - x0), _bspline_weights(y - y0)
            out = 0.0
            for j in range(4):
                row = sum(wx[i] * self._texels(x0 + (i - 1), y0 + (j - 1)) for i in range(4))
                out = out + wy[j] * row
        else:
            x, y = u * W - 0.5, v * H - 0.5
            x0, y0 = np.floor(x), np.floor(y)
            tx = (x - x0).astype(np.float32)[:, None]
            ty = (y - y0).astype(np.float32)[:, None]
            c00, c01 = self._texels(x0, y0), self._texels(x0 + 1, y0)
            c10, c11 = self._texels(x0, y0 + 1), self._texels(x0 + 1, y0 + 1)
            one = np.float32(1)
            out = (one - ty) * ((one - tx) * c00 + tx * c01) + ty * ((one - tx) * c10 + tx * c11)
        if self.srgb_encoded:
            out = np.concatenate([srgb_to_linear(out[:, :3]), out[:, 3:]], axis=1)
        return np.where(bad[:, None], np.float32(0), out).astype(np.float32, copy=False)

    def _texels(self, ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
        """Texels at integer (float) coordinates under the extension (Clip: black taps
        outside the image, so a bilinear read fades to black over its last half texel)."""
        H, W = self.height, self.width
        ix = ix.astype(np.int64)
        iy = iy.astype(np.int64)
        inside = (ix >= 0) & (ix < W) & (iy >= 0) & (iy < H)
        if self.extension == "REPEAT":
            ix, iy = np.mod(ix, W), np.mod(iy, H)
        elif self.extension == "MIRROR":
            ix, iy = _mirror(ix, W), _mirror(iy, H)
        else:                       # EXTEND; CLIP reads in range, then blacks out
            ix, iy = np.clip(ix, 0, W - 1), np.clip(iy, 0, H - 1)
        out = self._flat.take((H - 1 - iy) * W + ix, axis=0)    # Cycles counts rows from the bottom
        if self.extension == "CLIP":
            out = np.where(inside[:, None], out, np.float32(0))
        return out


MISSING_TILE = (1.0, 0.0, 1.0, 1.0)     # Cycles' TEX_IMAGE_MISSING colour


@dataclasses.dataclass
class TiledTexture:
    """A UDIM image: `tiles` {tile number: ImageTexture without a mapping}, and the Image
    Texture node's mapping (see the module docstring)."""
    tiles: dict
    rotation: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    scale: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(3))
    location: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    name: str = "texture"
    uv_map: str = ""
    coordinates: str = "UV"

    def __post_init__(self):
        if not self.tiles or any(not 1001 <= int(n) <= 1100 for n in self.tiles):
            raise ValueError(f"texture {self.name!r}: UDIM tiles must be numbered 1001-1100")

    @property
    def has_alpha(self) -> bool:
        return any(t.has_alpha for t in self.tiles.values())

    def lookup(self, uv: np.ndarray) -> np.ndarray:
        return self.lookup_rgba(uv)[:, :3]

    def lookup_alpha(self, uv: np.ndarray) -> np.ndarray:
        return self.lookup_rgba(uv)[:, 3] if self.has_alpha else np.ones(
            as_vectors(uv).shape[0], np.float32)

    def lookup_rgba(self, uv: np.ndarray) -> np.ndarray:
        u, v = _mapped(self, uv)
        channels = 4 if self.has_alpha else 3
        out = np.empty((u.shape[0], channels), np.float32)
        out[:] = MISSING_TILE[:channels]
        bad = ~(np.isfinite(u) & np.isfinite(v))
        u, v = np.where(bad, -1.0, u), np.where(bad, -1.0, v)
        fu, fv = np.floor(u), np.floor(v)
        number = np.where((fu >= 0) & (fu < 10) & (fv >= 0), 1001 + fu + 10 * fv, 0)
        for n, tile in self.tiles.items():
            on = np.flatnonzero(number == n)
            if on.size:
                local = np.stack([u[on] - fu[on], v[on] - fv[on]], axis=-1)
                got = tile.lookup_rgba(local)
                out[on, :got.shape[1]] = got
                if got.shape[1] < channels:
                    out[on, 3] = 1.0
        out[bad] = 0.0
        return out


def as_vectors(uv: np.ndarray) -> np.ndarray:
    """(n, 3) float64 texture vectors from (n, 2) UVs (w = 0) or (n, 3) vectors."""
    uv = np.asarray(uv, np.float64)
    if uv.ndim == 2 and uv.shape[1] == 3:
        return uv
    uv = uv.reshape(-1, 2)
    return np.concatenate([uv, np.zeros((uv.shape[0], 1))], axis=1)


def mapped_vectors(uv: np.ndarray, rotation, scale, location) -> np.ndarray:
    """(n, 3) float64 texture vectors after a Mapping node (POINT: R (v * scale) +
    location)."""
    p = as_vectors(uv) * scale
    return p @ np.asarray(rotation, np.float64).T + location


def _mapped(texture, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) float64 after the texture's Mapping node."""
    p = mapped_vectors(uv, texture.rotation, texture.scale, texture.location)
    return p[:, 0], p[:, 1]


def _bspline_weights(t: np.ndarray) -> list:
    """The four uniform cubic B-spline weights (n, 1) float32 of taps -1, 0, 1, 2 at
    fractions t (n,) (they sum to 1)."""
    t = t.astype(np.float32)[:, None]
    t2, t3 = t * t, t * t * t
    sixth = np.float32(1.0 / 6.0)
    return [sixth * (1 - t) ** 3, sixth * (3 * t3 - 6 * t2 + 4),
            sixth * (-3 * t3 + 3 * t2 + 3 * t + 1), sixth * t3]


def _mirror(i: np.ndarray, n: int) -> np.ndarray:
    """Reflect integer texel indices at both edges (period 2n)."""
    m = np.mod(i, 2 * n)
    return np.where(m < n, m, 2 * n - 1 - m)

