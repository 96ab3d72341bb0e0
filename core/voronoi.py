"""Cycles' Voronoi texture (kernel/svm/voronoi.h), vectorised over points, 1D to 4D.

Each lattice cell holds one point, the cell's corner plus a hash of the corner times
Randomness; the features are the distance to the nearest point (F1), to the second (F2),
a smooth minimum over the 5^d neighbourhood (Smooth F1), the distance to the nearest
cell edge, and half the distance between the nearest point and its own nearest (N-Sphere
Radius). F1, F2 and Smooth F1 add octaves (Detail, Roughness, Lacunarity) and may be
normalised; the Color is the hash of the chosen cell (blended for Smooth F1).

2D and 3D run compiled (core/voronoi_compiled.py) when the kernels are on. The cells'
corners are integers, so their hashes are exact (PCG on the integers in 2D-4D,
as Blender 4.1 and later; lookup3 on the float bits in 1D); the distances are float64
(Cycles: float32).
"""
from __future__ import annotations

import itertools

import numpy as np

from . import jit, voronoi_compiled
from .noise import hash_floats_to_unit

FEATURES = ("F1", "F2", "SMOOTH_F1", "DISTANCE_TO_EDGE", "N_SPHERE_RADIUS")
METRICS = ("EUCLIDEAN", "MANHATTAN", "CHEBYCHEV", "MINKOWSKI")
BOUND = 1e15


def _unit(*keys) -> np.ndarray:
    """hash_floatN_to_float (1D cells' hashes), as float64."""
    return hash_floats_to_unit(*keys).astype(np.float64)


def _pcg(c: list) -> list:
    """Cycles' hash_pcg2d_i / 3d / 4d of integer cells (int32 arithmetic, wrapping), each
    component then taken to [0, 1] in float32 as hash_intN_to_floatN does."""
    with np.errstate(over="ignore"):
        v = [(np.asarray(x, np.int64) & 0xFFFFFFFF).astype(np.uint32).view(np.int32) for x in c]
        v = [x * np.int32(1664525) + np.int32(1013904223) for x in v]
        d = len(v)
        for shift in (True, False):
            if d == 2:
                v[0] = v[0] + v[1] * np.int32(1664525)
                v[1] = v[1] + v[0] * np.int32(1664525)
            elif d == 3:
                v[0] = v[0] + v[1] * v[2]
                v[1] = v[1] + v[2] * v[0]
                v[2] = v[2] + v[0] * v[1]
            else:
                v[0] = v[0] + v[1] * v[3]
                v[1] = v[1] + v[2] * v[0]
                v[2] = v[2] + v[0] * v[1]
                v[3] = v[3] + v[1] * v[2]
            if shift:
                v = [x ^ (x >> np.int32(16)) for x in v]
    scale = np.float32(1.0 / 2147483648.0)
    return [((x & np.int32(0x7FFFFFFF)).astype(np.float32) * scale).astype(np.float64) for x in v]


def _point_hash(c: list) -> list:
    """The offset of cell c's point (one array per axis): hash_float_to_float in 1D,
    hash_intN_to_floatN (PCG) above."""
    if len(c) == 1:
        return [_unit(c[0])]
    return _pcg(c)


def _color_hash(c: list) -> np.ndarray:
    """Cell c's colour (n, 3): hash_float_to_float3 in 1D, hash_intN_to_float3 above (a
    2D cell hashed as (x, y, 0), a 4D one's first three)."""
    if len(c) == 1:
        one = np.ones_like(c[0])
        return np.stack([_unit(c[0]), _unit(c[0], one), _unit(c[0], 2 * one)], axis=-1)
    if len(c) == 2:
        c = [c[0], c[1], np.zeros_like(c[0])]
    return np.stack(_pcg(c)[:3], axis=-1)


def _cell_point(cell: np.ndarray, offset, randomness: float):
    """(the neighbour cell's corner, one array per axis; its point relative to the
    point's own cell (n, d)) for a neighbour at `offset` ((d,) or (n, d))."""
    offset = np.broadcast_to(np.asarray(offset, np.float64), cell.shape)
    corner = [cell[:, k] + offset[:, k] for k in range(cell.shape[1])]
    return corner, offset + np.stack(_point_hash(corner), -1) * randomness


def _bounded(p: np.ndarray) -> np.ndarray:
    """Points within ±BOUND (non-finite ones at 0): cells past it hold no pattern in
    float32, and the bound keeps the cell numbers in int64 over every octave."""
    with np.errstate(invalid="ignore", over="ignore"):
        return np.clip(np.nan_to_num(p, nan=0.0, posinf=0.0, neginf=0.0), -BOUND, BOUND)


def _distance(a: np.ndarray, b: np.ndarray, metric: str, exponent: float) -> np.ndarray:
    diff = np.abs(a - b)
    if diff.shape[1] == 1 or metric == "MANHATTAN":
        return diff.sum(-1)
    if metric == "EUCLIDEAN":
        return np.sqrt((diff * diff).sum(-1))
    if metric == "CHEBYCHEV":
        return diff.max(-1)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return (diff ** exponent).sum(-1) ** (1.0 / exponent)


def _cells(d: int, reach: int):
    """The neighbour offsets (each a tuple of d ints) within `reach`, x fastest."""
    return [tuple(reversed(o)) for o in itertools.product(range(-reach, reach + 1), repeat=d)]


class _Octave:
    """One octave's F1 / F2 / Smooth F1: distance (n,), colour (n, 3)."""

    def __init__(self, p: np.ndarray, feature: str, metric: str, exponent: float,
                 randomness: float, smoothness: float):
        n, d = p.shape
        cell = np.floor(p)
        local = p - cell
        if feature == "SMOOTH_F1":
            dist, color = np.full(n, 8.0), np.zeros((n, 3))
            for off in _cells(d, 2):
                corner, point = _cell_point(cell, off, randomness)
                to_point = _distance(point, local, metric, exponent)
                with np.errstate(divide="ignore", invalid="ignore"):
                    x = 0.5 + 0.5 * (dist - to_point) / smoothness
                t = np.clip(np.nan_to_num(x, nan=0.0), 0.0, 1.0)
                h = t * t * (3.0 - 2.0 * t)
                correction = smoothness * h * (1.0 - h)
                dist = (1 - h) * dist + h * to_point - correction
                correction = correction / (1.0 + 3.0 * smoothness)
                color = ((1 - h[:, None]) * color + h[:, None] * _color_hash(corner)
                         - correction[:, None])
            self.distance, self.color = dist, color
            return
        f1, f2 = np.full(n, 8.0), np.full(n, 8.0)
        o1, o2 = np.zeros((n, d)), np.zeros((n, d))
        for off in _cells(d, 1):
            point = _cell_point(cell, off, randomness)[1]
            to_point = _distance(point, local, metric, exponent)
            nearest = to_point < f1
            second = ~nearest & (to_point < f2)
            offset = np.asarray(off, np.float64)
            f2 = np.where(nearest, f1, np.where(second, to_point, f2))
            o2 = np.where(nearest[:, None], o1, np.where(second[:, None], offset, o2))
            f1 = np.where(nearest, to_point, f1)
            o1 = np.where(nearest[:, None], offset, o1)
        chosen = o1 if feature == "F1" else o2
        self.distance = f1 if feature == "F1" else f2
        self.color = _color_hash([cell[:, k] + chosen[:, k] for k in range(d)])


def _edge_distance(p: np.ndarray, randomness: float) -> np.ndarray:
    """One octave's distance to the nearest cell edge."""
    n, d = p.shape
    cell = np.floor(p)
    local = p - cell
    if d == 1:
        x = cell[:, 0]
        mid = _unit(x) * randomness
        left = -1.0 + _unit(x - 1.0) * randomness
        right = 1.0 + _unit(x + 1.0) * randomness
        return np.minimum(np.abs((mid + left) / 2 - local[:, 0]),
                          np.abs((mid + right) / 2 - local[:, 0]))
    vectors = []
    best, closest = np.full(n, 8.0), np.zeros((n, d))
    for off in _cells(d, 1):
        v = _cell_point(cell, off, randomness)[1] - local
        vectors.append(v)
        dd = (v * v).sum(-1)
        closer = dd < best
        best = np.where(closer, dd, best)
        closest = np.where(closer[:, None], v, closest)
    edge = np.full(n, 8.0)
    for v in vectors:
        perpendicular = v - closest
        length2 = (perpendicular * perpendicular).sum(-1)
        ok = length2 > 0.0001
        with np.errstate(divide="ignore", invalid="ignore"):
            along = ((closest + v) / 2.0 * perpendicular).sum(-1) / np.sqrt(length2)
        edge = np.where(ok, np.minimum(edge, along), edge)
    return edge


def _sphere_radius(p: np.ndarray, metric: str, randomness: float) -> np.ndarray:
    """Half the distance from the nearest point to its own nearest (Euclidean, as Cycles)."""
    n, d = p.shape
    cell = np.floor(p)
    local = p - cell
    best, closest, closest_off = np.full(n, 8.0), np.zeros((n, d)), np.zeros((n, d))
    for off in _cells(d, 1):
        point = _cell_point(cell, off, randomness)[1]
        dist = np.sqrt(((point - local) ** 2).sum(-1))
        closer = dist < best
        best = np.where(closer, dist, best)
        closest = np.where(closer[:, None], point, closest)
        closest_off = np.where(closer[:, None], np.asarray(off, np.float64), closest_off)
    best, other = np.full(n, 8.0), np.zeros((n, d))
    for off in _cells(d, 1):
        if not any(off):
            continue
        point = _cell_point(cell, closest_off + np.asarray(off, np.float64), randomness)[1]
        dist = np.sqrt(((closest - point) ** 2).sum(-1))
        closer = dist < best
        best = np.where(closer, dist, best)
        other = np.where(closer[:, None], point, other)
    return np.sqrt(((other - closest) ** 2).sum(-1)) / 2.0


def voronoi(p: np.ndarray, feature: str, metric: str = "EUCLIDEAN", detail: float = 0.0,
            roughness: float = 0.5, lacunarity: float = 2.0, smoothness: float = 1.0,
            exponent: float = 0.5, randomness: float = 1.0, normalize: bool = False):
    """(distance (n,) — the radius for N_SPHERE_RADIUS —, colour (n, 3)) at points p (n, d),
    already scaled; the inputs as the node's (clamped as Cycles clamps them)."""
    p = _bounded(np.asarray(p, np.float64))
    n, d = p.shape
    detail = float(np.clip(detail, 0.0, 15.0))
    roughness = float(np.clip(roughness, 0.0, 1.0))
    randomness = float(np.clip(randomness, 0.0, 1.0))
    smoothness = float(np.clip(smoothness / 2.0, 0.0, 0.5))
    corner = np.full((1, d), 0.5 + 0.5 * randomness)
    max_distance = _distance(corner, np.zeros((1, d)), metric, exponent)[0] * (
        2.0 if feature == "F2" else 1.0)
    if jit.enabled and d in (2, 3):
        points = np.zeros((n, 3))
        points[:, :d] = p
        out = np.empty((n, 4))
        voronoi_compiled.voronoi_kernel(
            points, int(d), FEATURES.index(feature), METRICS.index(metric), float(exponent),
            randomness, smoothness, detail, roughness, float(lacunarity), bool(normalize),
            float(max_distance), out)
        return out[:, 0], out[:, 1:]
    if feature == "N_SPHERE_RADIUS":
        return _sphere_radius(p, metric, randomness), np.zeros((n, 3))
    zero_input = detail == 0.0 or roughness == 0.0 or lacunarity == 0.0
    octaves = int(np.ceil(detail)) + 1
    rmd = detail - np.floor(detail)
    amplitude, scale = 1.0, 1.0
    if feature == "DISTANCE_TO_EDGE":
        top = 0.5 + 0.5 * randomness
        max_amplitude, dist = top, np.full(n, 8.0)
        for i in range(octaves):
            octave = _edge_distance(_bounded(p * scale), randomness)
            if zero_input:
                dist = octave
                break
            if i <= detail:
                max_amplitude = (1 - amplitude) * max_amplitude + amplitude * top / scale
                dist = (1 - amplitude) * dist + amplitude * np.minimum(dist, octave / scale)
                scale *= lacunarity
                amplitude *= roughness
            elif rmd != 0.0:
                lerp_amplitude = (1 - amplitude) * max_amplitude + amplitude * top / scale
                max_amplitude = (1 - rmd) * max_amplitude + rmd * lerp_amplitude
                lerp = (1 - amplitude) * dist + amplitude * np.minimum(dist, octave / scale)
                dist = (1 - rmd) * dist + rmd * np.minimum(dist, lerp)
        if normalize:
            dist = dist / max_amplitude
        return dist, np.zeros((n, 3))
    max_amplitude, dist, color = 0.0, np.zeros(n), np.zeros((n, 3))
    for i in range(octaves):
        octave = _Octave(_bounded(p * scale), feature, metric, exponent, randomness, smoothness)
        if zero_input:
            max_amplitude, dist, color = 1.0, octave.distance, octave.color
            break
        if i <= detail:
            max_amplitude += amplitude
            dist = dist + octave.distance * amplitude
            color = color + octave.color * amplitude
            scale *= lacunarity
            amplitude *= roughness
        elif rmd != 0.0:
            max_amplitude = (1 - rmd) * max_amplitude + rmd * (max_amplitude + amplitude)
            dist = (1 - rmd) * dist + rmd * (dist + octave.distance * amplitude)
            color = (1 - rmd) * color + rmd * (color + octave.color * amplitude)
    if normalize:
        dist = dist / (max_amplitude * max_distance)
        color = color / max_amplitude
    return dist, color
