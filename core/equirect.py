"""Directions and equirectangular coordinates, as Cycles maps one to the other
(kernel/camera/projection.h): u = 0.5 - atan2(y, x) / 2 pi, v = 1 - acos(z) / pi, so
phi = pi - 2 pi u; a zero vector gives (u, v) = (0, 0)."""
from __future__ import annotations

import numpy as np

from . import frames

FOUR_PI = 4.0 * np.pi


def safe_normalize(d: np.ndarray) -> np.ndarray:
    """Unit vectors (float64); zero (or non-finite) vectors give zero, as Cycles does."""
    return frames.safe_normalize(d, fallback=(0.0, 0.0, 0.0))


def direction_to_equirect(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cycles' direction_to_equirectangular for unit (or zero) map-space vectors."""
    zero = ~frames.any3(np.abs(m) > 0)
    u = 0.5 - np.arctan2(m[..., 1], m[..., 0]) / (2 * np.pi)
    v = 1.0 - np.arccos(np.clip(m[..., 2], -1.0, 1.0)) / np.pi
    return np.where(zero, 0.0, u), np.where(zero, 0.0, v)


def equirect_to_direction(phi: np.ndarray, cos_theta: np.ndarray) -> np.ndarray:
    z = np.clip(cos_theta, -1.0, 1.0)
    s = np.sqrt(np.maximum(0.0, (1.0 - z) * (1.0 + z)))
    return np.stack(np.broadcast_arrays(s * np.cos(phi), s * np.sin(phi), z), axis=-1)


def uniform_sphere(u: np.ndarray) -> np.ndarray:
    """u (..., 2) in [0, 1) -> directions uniform on the sphere."""
    z = 1.0 - 2.0 * u[..., 1]
    return equirect_to_direction(2 * np.pi * u[..., 0], z)
