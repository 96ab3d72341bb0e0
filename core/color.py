"""Colour helpers shared by samplers and metrics."""
from __future__ import annotations

import numpy as np

# Rec.709 / sRGB primaries: Blender's default scene-linear space
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec.709 luminance of (..., 3) linear RGB; float32 stays float32 (8k maps), else float64.

    Three products and two sums rather than `rgb @ weights`: that is a BLAS
    matrix-vector product, whose OpenBLAS threads wake for it and then spin beside the
    render's own (2.2 s of system time in a 10 s render on 2 cores)."""
    rgb = np.asarray(rgb)
    w = LUMINANCE.astype(np.result_type(rgb.dtype, np.float32))
    return rgb[..., 0] * w[0] + rgb[..., 1] * w[1] + rgb[..., 2] * w[2]


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """The 'Standard' view transform: sRGB OETF on clipped linear values."""
    x = np.clip(np.nan_to_num(x, nan=0.0), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """The sRGB EOTF (encoded values in [0, 1] -> linear), float32."""
    x = np.asarray(x, np.float32)
    return np.where(x <= 0.04045, x / np.float32(12.92),
                    ((x + np.float32(0.055)) / np.float32(1.055)) ** np.float32(2.4)).astype(np.float32)
