"""The camera's view of a world in latitude bands finer than its map (scene.FineBand).

A baked map's bilinear lookup spreads a sharp horizontal step (a Sky Texture's horizon)
over a texel row, 0.35 degrees at 1024 x 512: a soft horizon at 1920 x 1080, and pixel
rows across it up to 10 % off Cycles' at any size. Inside a band the camera reads the
band's rows instead, bilinear in the same way: columns wrap, and rows extend at the
band's edges (its rows are a finer sampling of the map's, so nothing lies beyond them).
"""
from __future__ import annotations

import numpy as np


def overlay(bands, u: np.ndarray, v: np.ndarray, radiance: np.ndarray, strength: float) -> None:
    """Replace, in place, `radiance` (n, 3) at Cycles' (u, v) (n,) by the bands' lookups
    (times `strength`) wherever a band covers v."""
    for band in bands:
        inside = np.flatnonzero((v >= band.v_min) & (v < band.v_max))
        if inside.size:
            radiance[inside] = lookup(band, u[inside], v[inside]) * np.float32(strength)


def lookup(band, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(n, 3) float32: the band's bilinear value at (u, v)."""
    img = band.image
    h, w = img.shape[:2]
    x = np.asarray(u, np.float64) * w - 0.5
    # rows from the top (v_max), texel centres at (i + 0.5) rows
    y = (band.v_max - np.asarray(v, np.float64)) / (band.v_max - band.v_min) * h - 0.5
    y = np.clip(y, 0.0, h - 1.0)
    x0, y0 = np.floor(x), np.floor(y)
    tx = (x - x0).astype(np.float32)[:, None]
    ty = (y - y0).astype(np.float32)[:, None]
    ix = np.mod(x0.astype(np.int64), w)
    nix = np.mod(ix + 1, w)
    iy = y0.astype(np.int64)
    niy = np.minimum(iy + 1, h - 1)
    one = np.float32(1)
    top = (one - tx) * img[iy, ix] + tx * img[iy, nix]
    bottom = (one - tx) * img[niy, ix] + tx * img[niy, nix]
    return (one - ty) * top + ty * bottom
