"""Image comparison: the numbers tests and benchmarks judge by."""
from __future__ import annotations

import numpy as np


def relmse(image: np.ndarray, reference: np.ndarray, eps: float = 1e-2) -> float:
    """Mean over pixels and channels of (x - ref)^2 / (ref^2 + eps)."""
    x, r = np.asarray(image, np.float64)[..., :3], np.asarray(reference, np.float64)[..., :3]
    return float(np.mean((x - r) ** 2 / (r * r + eps)))


def block_means(image: np.ndarray, block: int = 8) -> np.ndarray:
    """Means over block x block pixel squares (edges that don't fill a block are dropped)."""
    img = np.asarray(image, np.float64)[..., :3]
    h, w = (img.shape[0] // block) * block, (img.shape[1] // block) * block
    img = img[:h, :w]
    return img.reshape(h // block, block, w // block, block, 3).mean(axis=(1, 3))


def block_relative_difference(image: np.ndarray, reference: np.ndarray, block: int = 8,
                              floor: float = 1e-3) -> float:
    """Mean |a - b| / b over block means (luminance-free, per channel)."""
    a, b = block_means(image, block), block_means(reference, block)
    return float(np.mean(np.abs(a - b) / np.maximum(b, floor)))
