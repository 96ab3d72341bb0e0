"""A picture of a tessellation: the environment as an equirectangular image, tone-mapped,
each region tinted by its weight on a colour scale (the HDRI in grey beneath it) and
outlined; regions never sampled keep the HDRI's colours, dimmed. Show Tessellation
(operators/show_tessellation.py) puts it into a Blender image.

Pixels follow core/environment.py's (and Cycles') equirectangular convention in world
space: column j, row i from the top look along phi = pi - 2 pi (j + 0.5) / W,
theta = pi (i + 0.5) / H, so +X is the centre, +Y left of it, +Z the top row. With no
Mapping node this is the HDRI itself; a rotated world shows as the camera sees it, in
the space where the triangles live.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .color import luminance
from .equirect import equirect_to_direction

# Reinhard's "key": the log-average luminance maps to this before x / (1 + x)
KEY = 0.25
# share of the weight colour in a sampled region; the rest is the HDRI, in grey so the
# colour scale reads unambiguously
TINT_MIX = 0.6
# weights this many decades below the largest get the scale's first colour
TINT_DECADES = 3.0
# the colour scale, low to high weight: inferno's stops (sRGB / 255, decoded to linear)
_SCALE_SRGB = np.array([[0, 0, 4], [87, 16, 110], [188, 55, 84], [249, 142, 9],
                        [252, 255, 164]], np.float64) / 255.0
SCALE = np.where(_SCALE_SRGB <= 0.04045, _SCALE_SRGB / 12.92,
                 ((_SCALE_SRGB + 0.055) / 1.055) ** 2.4)
# regions the sampler never picks (below the horizon) are dimmed to this
UNUSED_DIM = 0.35
# edges are black over light pixels and white over dark ones (linear luminance)
EDGE_SWITCH = 0.18


@dataclasses.dataclass
class TessellationPicture:
    rgba: np.ndarray       # (H, W, 4) float32, row 0 at the top
    triangle: np.ndarray   # (H, W) int64 triangle seen by each pixel centre
    region: np.ndarray     # (H, W) int64 its region (differs from triangle for M < 8)
    edges: np.ndarray      # (H, W) bool pixels drawn as region boundaries


def pixel_directions(width: int, height: int) -> np.ndarray:
    """(H, W, 3) unit world directions of the pixel centres."""
    theta = np.pi * (np.arange(height) + 0.5) / height
    phi = np.pi - 2 * np.pi * (np.arange(width) + 0.5) / width
    return equirect_to_direction(phi[None, :], np.cos(theta)[:, None])


def tone_map(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) radiance -> [0, 1]: exposure from the log-average luminance (weighted by
    solid angle), then x / (1 + x) on luminance, so a sun stays a spot, not a glare."""
    rgb = np.maximum(np.nan_to_num(np.asarray(rgb, np.float64)), 0.0)
    lum = luminance(rgb)
    h = rgb.shape[0]
    weight = np.broadcast_to(np.sin(np.pi * (np.arange(h) + 0.5) / h)[:, None], lum.shape)
    log_mean = np.exp(np.average(np.log(1e-6 + lum), weights=weight))
    scaled = lum * (KEY / log_mean)
    ratio = np.where(lum > 0, (KEY / log_mean) / (1.0 + scaled), 0.0)
    return np.clip(rgb * ratio[..., None], 0.0, 1.0)


def weight_shade(probabilities: np.ndarray) -> np.ndarray:
    """(n,) positions on the colour scale in [0, 1]: log scale, 1 at the largest weight."""
    p = np.asarray(probabilities, np.float64)
    top = p.max() if p.size else 0.0
    if top <= 0:
        return np.zeros_like(p)
    with np.errstate(divide="ignore"):
        decades = np.log10(p / top)
    return np.clip(1.0 + decades / TINT_DECADES, 0.0, 1.0)


def weight_colour(shade: np.ndarray) -> np.ndarray:
    """(..., 3) linear colours of scale positions (...) in [0, 1]."""
    x = np.clip(np.asarray(shade, np.float64), 0.0, 1.0) * (len(SCALE) - 1)
    i = np.minimum(x.astype(np.int64), len(SCALE) - 2)
    f = (x - i)[..., None]
    return SCALE[i] * (1.0 - f) + SCALE[i + 1] * f


def region_edges(region: np.ndarray) -> np.ndarray:
    """Pixels whose right (wrapping in u) or lower neighbour is in another region."""
    edges = region != np.roll(region, -1, axis=1)
    edges[:-1] |= region[:-1] != region[1:]
    return edges


def tessellation_picture(environment, tessellation, probabilities: np.ndarray,
                         width: int = 1024) -> TessellationPicture:
    """The picture (width x width/2) of `tessellation` over `environment`, each region
    tinted by the summed `probabilities` (T,) of its triangles."""
    width = max(2, int(width) // 2 * 2)
    height = width // 2
    dirs = pixel_directions(width, height)
    # an area average, not point lookups: a sun smaller than a pixel must still show
    shown = environment
    if environment.image is not None and environment.width > width:
        shown = environment.downsample(target_width=width)
    base = tone_map(shown.radiance(dirs.reshape(-1, 3)).reshape(height, width, 3))
    grey = luminance(base)[..., None]
    triangle = tessellation.locate(dirs)
    region = tessellation.region[triangle]
    per_region = np.bincount(tessellation.region, weights=np.asarray(probabilities, np.float64),
                             minlength=tessellation.regions)
    tint = weight_colour(weight_shade(per_region))[region]
    sampled = (per_region[region] > 0)[..., None]
    rgb = np.where(sampled, grey * (1.0 - TINT_MIX) + tint * TINT_MIX, base * UNUSED_DIM)
    edges = region_edges(region)
    light = luminance(rgb) > EDGE_SWITCH
    rgb[edges] = np.where(light[edges], 0.0, 1.0)[:, None]
    rgba = np.ones((height, width, 4), np.float32)
    rgba[..., :3] = rgb
    return TessellationPicture(rgba, triangle, region, edges)
