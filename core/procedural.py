"""Procedural textures as Cycles evaluates them: the Noise Texture node
(kernel/svm/noisetex.h) over `core.noise`.

A procedural texture sits in the scene's texture list beside the images and reads its
vectors the same way (the render UV map, a named one, or the Object or Generated
coordinates, through an optional Mapping node); `lookup` gives its Color output (n, 3)
and `lookup_value` its Fac. Its inputs other than the Vector are constants.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from . import jit, noise, noise_compiled
from .texture import mapped_vectors

_KIND = {"FBM": noise_compiled.FBM, "MULTIFRACTAL": noise_compiled.MULTIFRACTAL,
         "HYBRID_MULTIFRACTAL": noise_compiled.HYBRID_MULTIFRACTAL,
         "RIDGED_MULTIFRACTAL": noise_compiled.RIDGED_MULTIFRACTAL,
         "HETERO_TERRAIN": noise_compiled.HETERO_TERRAIN}
NOISE_TYPES = set(_KIND)


def _random_offset(seed: float, dimensions: int) -> np.ndarray:
    """Cycles' random_float[N]_offset: a per-seed shift of 100-200 on each axis (float32),
    which stands in for a seed the noise does not have."""
    if dimensions == 1:
        parts = [noise.hash_floats_to_unit(seed)]
    else:
        parts = [noise.hash_floats_to_unit(seed, float(k)) for k in range(dimensions)]
    return np.array([np.float32(100.0) + h * np.float32(100.0) for h in parts], np.float64)


@dataclasses.dataclass
class NoiseTexture:
    dimensions: int = 3
    noise_type: str = "FBM"
    normalize: bool = True
    scale: float = 5.0
    detail: float = 2.0
    roughness: float = 0.5
    lacunarity: float = 2.0
    offset: float = 0.0
    gain: float = 1.0
    distortion: float = 0.0
    w: float = 0.0
    rotation: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    mapping_scale: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(3))
    location: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    name: str = "noise"
    uv_map: str = ""
    coordinates: str = "Generated"    # Cycles' default for an unlinked Vector
    has_alpha = False

    def __post_init__(self):
        if self.dimensions not in (1, 2, 3, 4) or self.noise_type not in NOISE_TYPES:
            raise ValueError(f"noise texture {self.name!r}: {self.dimensions}D "
                             f"{self.noise_type} is not a Noise Texture")
        # Cycles clamps these on evaluation (svm_node_tex_noise)
        self.detail = float(np.clip(self.detail, 0.0, 15.0))
        self.roughness = max(float(self.roughness), 0.0)

    def _points(self, vectors: np.ndarray) -> np.ndarray:
        """The noise's (n, d) domain points: the mapped vector (and W) times Scale."""
        v = mapped_vectors(vectors, self.rotation, self.mapping_scale, self.location) * self.scale
        w = np.full((v.shape[0], 1), self.w * self.scale)
        return {1: w, 2: v[:, :2], 3: v, 4: np.concatenate([v, w], axis=1)}[self.dimensions]

    def _select(self, p: np.ndarray) -> np.ndarray:
        args = (p, self.detail, self.roughness, self.lacunarity)
        if self.noise_type == "FBM":
            return noise.fbm(*args, self.normalize)
        if self.noise_type == "MULTIFRACTAL":
            return noise.multi_fractal(*args)
        if self.noise_type == "HETERO_TERRAIN":
            return noise.hetero_terrain(*args, self.offset)
        if self.noise_type == "HYBRID_MULTIFRACTAL":
            return noise.hybrid_multi_fractal(*args, self.offset, self.gain)
        return noise.ridged_multi_fractal(*args, self.offset, self.gain)

    def _evaluate(self, vectors: np.ndarray, color: bool) -> np.ndarray:
        """Fac (n,), or with `color` the Color (n, 3): Fac and the noise at two seeded
        shifts (the seeds after the distortion's d)."""
        p, d = self._points(vectors), self.dimensions
        if jit.enabled:
            return self._compiled(p, color)
        if self.distortion != 0.0:
            shift = [noise.snoise(p + _random_offset(float(k), d)) * self.distortion
                     for k in range(d)]
            p = p + np.stack(shift, axis=-1)
        if not color:
            return self._select(p)
        return np.stack([self._select(p)] + [self._select(p + _random_offset(float(d + k), d))
                                             for k in range(2)], axis=-1)

    def _compiled(self, p: np.ndarray, color: bool) -> np.ndarray:
        n, d = p.shape
        padded = np.zeros((n, 4))
        padded[:, :d] = p
        seeds = np.zeros((d + 2, 4))
        for k in range(d + 2):
            seeds[k, :d] = _random_offset(float(k), d)
        out = np.empty((n, 3))
        noise_compiled.noise_kernel(padded, int(d), int(_KIND[self.noise_type]), float(self.detail),
                                    float(self.roughness), float(self.lacunarity),
                                    float(self.offset), float(self.gain), bool(self.normalize),
                                    float(self.distortion), seeds, bool(color), out)
        return out if color else out[:, 0]

    def lookup_value(self, vectors: np.ndarray) -> np.ndarray:
        """The Fac output (n,)."""
        return self._evaluate(vectors, color=False)

    def lookup(self, vectors: np.ndarray) -> np.ndarray:
        """The Color output (n, 3)."""
        return self._evaluate(vectors, color=True)

    def lookup_alpha(self, vectors: np.ndarray) -> np.ndarray:
        return np.ones(np.asarray(vectors).shape[0])
