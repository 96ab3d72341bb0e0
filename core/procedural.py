"""Procedural textures as Cycles evaluates them (kernel/svm): Noise (noisetex.h, over
`core.noise`), Voronoi (voronoi.h, over `core.voronoi`), Checker (checker.h), Brick
(brick.h), Gradient (gradient.h), Wave (wave.h), Magic (magic.h) and White Noise
(white_noise.h).

A procedural texture sits in the scene's texture list beside the images and reads its
vectors the same way (the render UV map, a named one, the Object or Generated
coordinates or the world Position, through an optional Mapping node); `lookup` gives its
Color output (n, 3) and `lookup_value` its Fac. Its inputs other than the Vector are
constants.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from . import jit, noise, noise_compiled
from .texture import mapped_vectors
from .voronoi import BOUND, FEATURES, METRICS, voronoi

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
class Procedural:
    """What every procedural texture has: the Mapping node in front of it and what its
    Vector reads (Generated when unlinked, as in Cycles)."""
    rotation: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    mapping_scale: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(3))
    location: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    name: str = "procedural"
    uv_map: str = ""
    coordinates: str = "Generated"
    has_alpha = False

    def mapped(self, vectors: np.ndarray) -> np.ndarray:
        """(n, 3) float64: the vectors through the Mapping node, non-finite ones at 0 and
        the rest within ±BOUND (past which float32 coordinates, Cycles', hold no
        pattern), so that no lattice index overflows."""
        with np.errstate(invalid="ignore", over="ignore"):
            p = mapped_vectors(vectors, self.rotation, self.mapping_scale, self.location)
        return np.clip(np.nan_to_num(p, nan=0.0, posinf=0.0, neginf=0.0), -BOUND, BOUND)

    def domain(self, vectors: np.ndarray, dimensions: int, scale: float = 1.0,
               w: float = 0.0) -> np.ndarray:
        """The (n, d) points of a 1D-4D texture: the mapped vector (its x, y for 2D; W
        alone for 1D; W as the fourth axis for 4D), times `scale`."""
        v = self.mapped(vectors) * scale
        wd = np.full((v.shape[0], 1), w * scale)
        return {1: wd, 2: v[:, :2], 3: v, 4: np.concatenate([v, wd], axis=1)}[dimensions]

    def lookup(self, vectors: np.ndarray) -> np.ndarray:
        """The Color output (n, 3); for textures whose colour is grey Fac."""
        return np.repeat(self.lookup_value(vectors)[:, None], 3, axis=1)

    def lookup_alpha(self, vectors: np.ndarray) -> np.ndarray:
        return np.ones(np.asarray(vectors).shape[0])


@dataclasses.dataclass
class NoiseTexture(Procedural):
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

    def __post_init__(self):
        if self.dimensions not in (1, 2, 3, 4) or self.noise_type not in NOISE_TYPES:
            raise ValueError(f"noise texture {self.name!r}: {self.dimensions}D "
                             f"{self.noise_type} is not a Noise Texture")
        # Cycles clamps these on evaluation (svm_node_tex_noise)
        self.detail = float(np.clip(self.detail, 0.0, 15.0))
        self.roughness = max(float(self.roughness), 0.0)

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
        p, d = self.domain(vectors, self.dimensions, self.scale, self.w), self.dimensions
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
        noise_compiled.noise_kernel(padded, int(d), int(_KIND[self.noise_type]),
                                    float(self.detail), float(self.roughness),
                                    float(self.lacunarity),
                                    float(self.offset), float(self.gain), bool(self.normalize),
                                    float(self.distortion), seeds, bool(color), out)
        return out if color else out[:, 0]

    def lookup_value(self, vectors: np.ndarray) -> np.ndarray:
        """The Fac output (n,)."""
        return self._evaluate(vectors, color=False)

    def lookup(self, vectors: np.ndarray) -> np.ndarray:
        """The Color output (n, 3)."""
        return self._evaluate(vectors, color=True)


def _unit_bias(p: np.ndarray) -> np.ndarray:
    """(p + 1e-6) x 0.999999: Cycles' nudge off integer coordinates (checker, wave)."""
    return (p + 0.000001) * 0.999999


@dataclasses.dataclass
class CheckerTexture(Procedural):
    color1: tuple = (0.8, 0.8, 0.8)
    color2: tuple = (0.2, 0.2, 0.2)
    scale: float = 5.0

    def lookup_value(self, vectors: np.ndarray) -> np.ndarray:
        with np.errstate(over="ignore", invalid="ignore"):
            cell = np.abs(np.floor(_unit_bias(self.mapped(vectors) * self.scale)))
        odd = np.fmod(np.nan_to_num(cell, posinf=0.0), 2.0)     # (exact on floats)
        return ((odd[:, 0] == odd[:, 1]) == (odd[:, 2] == 1.0)).astype(np.float64)

    def lookup(self, vectors: np.ndarray) -> np.ndarray:
        f = self.lookup_value(vectors)[:, None]
        return np.where(f == 1.0, np.asarray(self.color1, np.float64),
                        np.asarray(self.color2, np.float64))


GRADIENT_TYPES = ("LINEAR", "QUADRATIC", "EASING", "DIAGONAL", "SPHERICAL",
                  "QUADRATIC_SPHERE", "RADIAL")


@dataclasses.dataclass
class GradientTexture(Procedural):
    gradient_type: str = "LINEAR"

    def __post_init__(self):
        if self.gradient_type not in GRADIENT_TYPES:
            raise ValueError(f"gradient texture {self.name!r}: type {self.gradient_type!r}")

    def lookup_value(self, vectors: np.ndarray) -> np.ndarray:
        p = self.mapped(vectors)
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        kind = self.gradient_type
        if kind == "LINEAR":
            f = x
        elif kind == "QUADRATIC":
            f = np.maximum(x, 0.0) ** 2
        elif kind == "EASING":
            r = np.clip(x, 0.0, 1.0)
            f = 3.0 * r * r - 2.0 * r * r * r
        elif kind == "DIAGONAL":
            f = (x + y) * 0.5
        elif kind == "RADIAL":
            f = np.arctan2(y, x) / (2.0 * np.pi) + 0.5
        else:   # biased so that a unit vector gives exactly 0
            r = np.maximum(0.999999 - np.sqrt(x * x + y * y + z * z), 0.0)
            f = r * r if kind == "QUADRATIC_SPHERE" else r
        return np.clip(np.nan_to_num(f), 0.0, 1.0)


@dataclasses.dataclass
class WaveTexture(Procedural):
    wave_type: str = "BANDS"            # or RINGS
    bands_direction: str = "X"          # X, Y, Z, DIAGONAL
    rings_direction: str = "X"          # X, Y, Z, SPHERICAL
    wave_profile: str = "SIN"           # SIN, SAW, TRI
    scale: float = 5.0
    distortion: float = 0.0
    detail: float = 2.0
    detail_scale: float = 1.0
    detail_roughness: float = 0.5
    phase_offset: float = 0.0

    def lookup_value(self, vectors: np.ndarray) -> np.ndarray:
        p = _unit_bias(self.mapped(vectors) * self.scale)
        if self.wave_type == "BANDS":
            axis = {"X": 0, "Y": 1, "Z": 2}.get(self.bands_direction)
            n = p[:, axis] * 20.0 if axis is not None else p.sum(-1) * 10.0
        else:
            keep = {"X": (0, 1, 1), "Y": (1, 0, 1), "Z": (1, 1, 0)}.get(self.rings_direction,
                                                                        (1, 1, 1))
            n = np.sqrt(((p * np.asarray(keep, np.float64)) ** 2).sum(-1)) * 20.0
        n = n + self.phase_offset
        if self.distortion != 0.0:
            # Cycles' noise_fbm(p x detail scale, detail, detail roughness, 2, normalized)
            fbm = NoiseTexture(detail=self.detail, roughness=self.detail_roughness,
                               scale=self.detail_scale, coordinates="Object")
            n = n + self.distortion * (fbm.lookup_value(p) * 2.0 - 1.0)
        if self.wave_profile == "SIN":
            return 0.5 + 0.5 * np.sin(n - np.pi / 2)
        n = n / (2.0 * np.pi)
        if self.wave_profile == "SAW":
            return n - np.floor(n)
        return np.abs(n - np.floor(n + 0.5)) * 2.0


@dataclasses.dataclass
class VoronoiTexture(Procedural):
    """Fac is the Distance output (the Radius for N_SPHERE_RADIUS)."""
    dimensions: int = 3
    feature: str = "F1"
    distance: str = "EUCLIDEAN"         # the metric
    normalize: bool = False
    scale: float = 5.0
    detail: float = 0.0
    roughness: float = 0.5
    lacunarity: float = 2.0
    smoothness: float = 1.0
    exponent: float = 0.5
    randomness: float = 1.0
    w: float = 0.0

    def __post_init__(self):
        if (self.dimensions not in (1, 2, 3, 4) or self.feature not in FEATURES
                or self.distance not in METRICS):
            raise ValueError(f"voronoi texture {self.name!r}: {self.dimensions}D "
                             f"{self.feature} {self.distance} is not a Voronoi Texture")

    def _evaluate(self, vectors: np.ndarray):
        p = self.domain(vectors, self.dimensions, self.scale, self.w)
        return voronoi(p, self.feature, self.distance, self.detail, self.roughness,
                       self.lacunarity, self.smoothness, self.exponent, self.randomness,
                       self.normalize)

    def lookup_value(self, vectors: np.ndarray) -> np.ndarray:
        return self._evaluate(vectors)[0]

    def lookup(self, vectors: np.ndarray) -> np.ndarray:
        return self._evaluate(vectors)[1]

    def lookup_outputs(self, vectors: np.ndarray) -> dict:
        """Fac and Color at once: one search of the cells gives both."""
        fac, color = self._evaluate(vectors)
        return {"Fac": fac, "Color": color}


def _brick_noise(n: np.ndarray) -> np.ndarray:
    """Cycles' brick_noise: a fast integer hash of each brick to [0, 1), in float32."""
    with np.errstate(over="ignore"):
        n = (n.astype(np.uint32) + np.uint32(1013)) & np.uint32(0x7FFFFFFF)
        n = (n >> np.uint32(13)) ^ n
        nn = n * (n * n * np.uint32(60493) + np.uint32(19990303)) + np.uint32(1376312589)
        nn = nn & np.uint32(0x7FFFFFFF)
    half = np.float32(0.5) * (nn.astype(np.float32) / np.float32(1073741824.0))
    return half.astype(np.float64)


@dataclasses.dataclass
class BrickTexture(Procedural):
    """Fac is the mortar's share; the colour mixes the two brick colours by each brick's
    tint, then the mortar's."""
    color1: tuple = (0.8, 0.8, 0.8)
    color2: tuple = (0.2, 0.2, 0.2)
    mortar: tuple = (0.0, 0.0, 0.0)
    scale: float = 5.0
    mortar_size: float = 0.02
    mortar_smooth: float = 0.1
    bias: float = 0.0
    brick_width: float = 0.5
    row_height: float = 0.25
    offset: float = 0.5                 # the node's Offset and its frequency
    offset_frequency: int = 2
    squash: float = 1.0
    squash_frequency: int = 2

    def _tint_and_mortar(self, vectors: np.ndarray):
        p = self.mapped(vectors) * self.scale
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            row = np.clip(np.nan_to_num(np.floor(p[:, 1] / self.row_height)), -2**40, 2**40)
            width = np.full(row.shape, float(self.brick_width))
            shift = np.zeros(row.shape)
            if self.offset_frequency and self.squash_frequency:
                rows = row.astype(np.int64)
                width = np.where(rows % self.squash_frequency != 0, width, width * self.squash)
                shift = np.where(rows % self.offset_frequency != 0, 0.0, width * self.offset)
            brick = np.clip(np.nan_to_num(np.floor((p[:, 0] + shift) / width)), -2**40, 2**40)
            x = p[:, 0] + shift - width * brick
            y = p[:, 1] - self.row_height * row
            key = ((row.astype(np.int64) << 16) + (brick.astype(np.int64) & 0xFFFF)) & 0xFFFFFFFF
            tint = np.clip(_brick_noise(key) + self.bias, 0.0, 1.0)
            nearest = np.minimum(np.minimum(x, y), np.minimum(width - x, self.row_height - y))
            if self.mortar_smooth == 0.0:
                mortar = np.where(nearest >= self.mortar_size, 0.0, 1.0)
            else:
                t = np.clip((1.0 - nearest / self.mortar_size) / self.mortar_smooth, 0.0, 1.0)
                mortar = np.where(nearest >= self.mortar_size, 0.0, t * t * (3.0 - 2.0 * t))
        return tint, np.nan_to_num(mortar)

    def lookup_value(self, vectors: np.ndarray) -> np.ndarray:
        return self._tint_and_mortar(vectors)[1]

    def lookup(self, vectors: np.ndarray) -> np.ndarray:
        tint, f = (x[:, None] for x in self._tint_and_mortar(vectors))
        c1, c2, m = (np.asarray(c, np.float64) for c in (self.color1, self.color2, self.mortar))
        bricks = np.where(f != 1.0, (1.0 - tint) * c1 + tint * c2, c1)
        return bricks * (1.0 - f) + m * f


@dataclasses.dataclass
class MagicTexture(Procedural):
    """Fac is the colour's average."""
    turbulence_depth: int = 2
    scale: float = 5.0
    distortion: float = 1.0

    def lookup(self, vectors: np.ndarray) -> np.ndarray:
        turn = float(np.float32(2.0 * np.pi))           # Cycles' M_2PI_F
        p = np.fmod(self.mapped(vectors), turn)
        px, py, pz = p[:, 0], p[:, 1], p[:, 2]
        k, dist, n = 5.0 * self.scale, self.distortion, int(self.turbulence_depth)
        x = np.sin((px + py + pz) * k)
        y = np.cos((-px + py - pz) * k)
        z = -np.cos((-px - py + pz) * k)
        if n > 0:       # each level turns one of the three, as Cycles' svm_magic
            x, y, z = x * dist, y * dist, z * dist
            y = -np.cos(x - y + z) * dist
        if n > 1:
            x = np.cos(x - y - z) * dist
        if n > 2:
            z = np.sin(-x - y - z) * dist
        if n > 3:
            x = -np.cos(-x + y - z) * dist
        if n > 4:
            y = -np.sin(-x + y + z) * dist
        if n > 5:
            y = -np.cos(-x + y + z) * dist
        if n > 6:
            x = np.cos(x + y + z) * dist
        if n > 7:
            z = np.sin(x + y - z) * dist
        if n > 8:
            x = -np.cos(-x - y + z) * dist
        if n > 9:
            y = -np.sin(x - y + z) * dist
        if dist != 0.0:
            x, y, z = x / (2.0 * dist), y / (2.0 * dist), z / (2.0 * dist)
        return np.stack([0.5 - x, 0.5 - y, 0.5 - z], axis=-1)

    def lookup_value(self, vectors: np.ndarray) -> np.ndarray:
        return self.lookup(vectors).mean(axis=-1)


@dataclasses.dataclass
class WhiteNoiseTexture(Procedural):
    """A hash of the vector's float32 bits (and W's): the same numbers as Cycles only
    where the coordinates are the same to the bit, else the same distribution."""
    dimensions: int = 3
    w: float = 0.0

    def _keys(self, vectors: np.ndarray) -> list:
        p = self.domain(vectors, self.dimensions, w=self.w).astype(np.float32)
        return list(p.T)

    def lookup_value(self, vectors: np.ndarray) -> np.ndarray:
        return noise.hash_floats_to_unit(*self._keys(vectors)).astype(np.float64)

    def lookup(self, vectors: np.ndarray) -> np.ndarray:
        """hash_floatN_to_float3: the value and two more hashes (with 1 and 2 appended,
        or for 4D the components turned round)."""
        keys = self._keys(vectors)
        if len(keys) == 4:
            x, y, z, w = keys
            parts = [(x, y, z, w), (z, x, w, y), (w, z, y, x)]
        else:
            one = np.ones_like(keys[0])
            parts = [tuple(keys), (*keys, one), (*keys, 2 * one)]
        return np.stack([noise.hash_floats_to_unit(*p) for p in parts], axis=-1).astype(np.float64)

