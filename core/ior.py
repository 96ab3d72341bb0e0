"""A dielectric's index of refraction and its reflectance at normal incidence (F0), and
the Principled BSDF's Specular IOR Level, which scales F0 (Cycles' svm_node_closure)."""
from __future__ import annotations

import numpy as np


def f0_from_ior(ior: np.ndarray) -> np.ndarray:
    ior = np.asarray(ior, np.float64)
    return ((ior - 1.0) / (ior + 1.0)) ** 2


def ior_from_f0(f0: np.ndarray) -> np.ndarray:
    s = np.sqrt(np.clip(f0, 0.0, 0.99))
    return (1.0 + s) / (1.0 - s)


def ior_with_specular_level(ior, level):
    """The IOR a Principled BSDF's dielectric layer takes at Specular IOR Level `level`:
    Cycles scales its F0 by 2 x level and turns it back into an IOR (0.5 keeps it; 0
    leaves no specular layer). Floats give a float, arrays (a textured level) an array."""
    ior_a, level_a = np.asarray(ior, np.float64), np.asarray(level, np.float64)
    keep = (level_a == 0.5) | ~np.isfinite(level_a)
    eta = ior_from_f0(f0_from_ior(ior_a) * 2.0 * np.maximum(np.where(keep, 0.5, level_a), 0.0))
    eta = np.where(keep, ior_a, np.where(ior_a < 1.0, 1.0 / eta, eta))
    return float(eta) if eta.ndim == 0 else eta
