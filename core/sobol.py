"""The camera samples' pattern: Owen-scrambled Sobol' points, as Cycles stratifies its own.

A pixel's samples are one sequence: sample i of pixel p in dimension d is a pure function
of (seed, p, i, d), like core/rng.py's numbers, so images do not depend on tiles, threads
or pass sizes. Dimensions go in sets of four (the first four Sobol' dimensions); every set
has its own seeds, which shuffle the sequence's order (a scramble of the index) and
Owen-scramble its values (Burley 2020, "Practical Hash-based Owen Scrambling", with the
Laine-Karras style hash). Within a set the first 2^k samples of any pixel are a
(0, k, 2)-net in dimensions (0, 1): every 2^-a x 2^-(k-a) cell holds one point, so a
pixel's direction samples cover the square evenly instead of clumping; across sets and
pixels the values are decorrelated by the seeds.
"""
from __future__ import annotations

import numpy as np

from . import jit, sobol_compiled
from .rng import mix64, stream_keys

SET_SIZE = 4
_TO_UNIT = 1.0 / float(1 << 32)
_U32 = np.uint32


def _direction_numbers(s: int, a: int, m: tuple) -> list[int]:
    """Sobol' direction numbers v_k (32-bit) from a primitive polynomial (degree s,
    coefficients a) and initial m_k (Joe and Kuo's table)."""
    v = []
    for k in range(32):
        if k < s:
            v.append(m[k] << (31 - k))
            continue
        x = v[k - s] ^ (v[k - s] >> s)
        for j in range(1, s):
            if (a >> (s - 1 - j)) & 1:
                x ^= v[k - j]
        v.append(x)
    return v


_DIRECTIONS = [
    [1 << (31 - k) for k in range(32)],           # van der Corput
    _direction_numbers(1, 0, (1,)),
    _direction_numbers(2, 1, (1, 3)),
    _direction_numbers(3, 1, (1, 3, 1)),
]


def _byte_tables(directions: list[int]) -> np.ndarray:
    """(4, 256) uint32: the XOR of the direction numbers each byte of an index selects."""
    tables = np.zeros((4, 256), np.uint32)
    for byte in range(4):
        for value in range(256):
            x = 0
            for bit in range(8):
                if (value >> bit) & 1:
                    x ^= directions[8 * byte + bit]
            tables[byte, value] = x
    return tables


_SOBOL_TABLES = np.stack([_byte_tables(d) for d in _DIRECTIONS])          # (4, 4, 256)


def _bytes(x: np.ndarray):
    return [(x >> _U32(8 * i)) & _U32(0xFF) for i in range(4)]


def reverse_bits(x: np.ndarray) -> np.ndarray:
    """The 32 bits of uint32 x in reverse order (by swapping ever smaller halves: five
    shift-and-mask passes, cheaper than gathering from a byte table)."""
    x = ((x >> _U32(1)) & _U32(0x55555555)) | ((x & _U32(0x55555555)) << _U32(1))
    x = ((x >> _U32(2)) & _U32(0x33333333)) | ((x & _U32(0x33333333)) << _U32(2))
    x = ((x >> _U32(4)) & _U32(0x0F0F0F0F)) | ((x & _U32(0x0F0F0F0F)) << _U32(4))
    x = ((x >> _U32(8)) & _U32(0x00FF00FF)) | ((x & _U32(0x00FF00FF)) << _U32(8))
    return (x >> _U32(16)) | (x << _U32(16))


def _reversed_tables(directions: list[int]) -> np.ndarray:
    """(2, 65536) uint32 tables of reverse_bits(sobol(reverse_bits(y))), read from y's low
    and high 16 bits: bit p of y is bit 31 - p of the index, which selects direction number
    31 - p, and the reversal of an XOR is the XOR of the reversals."""
    reversed_dirs = [int(f"{directions[31 - p]:032b}"[::-1], 2) for p in range(32)]
    tables = []
    for half in range(2):
        t = np.zeros(1, np.uint32)
        for p in range(16):     # entries with bit p set: those without it, XOR its number
            t = np.concatenate([t, t ^ _U32(reversed_dirs[16 * half + p])])
        tables.append(t)
    return np.stack(tables)


_REVERSED_SOBOL = np.stack([_reversed_tables(d) for d in _DIRECTIONS])   # (4, 2, 65536), 2 MB
# the same numbers from byte tables (4, 4, 256), 16 KB: in the compiled loop, where the
# 2 MB tables' cache misses cost four times the rest of the pattern
_REVERSED_SOBOL_BYTES = np.stack([_byte_tables([int(f"{d[31 - p]:032b}"[::-1], 2)
                                                for p in range(32)]) for d in _DIRECTIONS])


def _reversed_sobol(y: np.ndarray, dim: int) -> np.ndarray:
    """reverse_bits(sobol(reverse_bits(y), dim)) in two gathers: what the Owen scramble of
    a Sobol' point needs, without reversing the bits twice."""
    t = _REVERSED_SOBOL[dim]
    return t[0][y & _U32(0xFFFF)] ^ t[1][y >> _U32(16)]


def sobol(index: np.ndarray, dim: int) -> np.ndarray:
    """The unscrambled Sobol' point `index` (uint32) in dimension dim (0..3), as uint32."""
    t = _SOBOL_TABLES[dim]
    b = _bytes(index)
    return t[0, b[0]] ^ t[1, b[1]] ^ t[2, b[2]] ^ t[3, b[3]]


def _lk_permutation(x: np.ndarray, seed: np.ndarray) -> np.ndarray:
    # each output bit depends on the same and lower input bits only: after a bit
    # reversal, a random nested (Owen) permutation of the binary digits
    x = x + seed
    x ^= x * _U32(0x6C50B47C)
    x ^= x * _U32(0xB82F1E52)
    x ^= x * _U32(0xC7AFE638)
    x ^= x * _U32(0x8D22F6E6)
    return x


def owen_scramble(x: np.ndarray, seed: np.ndarray) -> np.ndarray:
    return reverse_bits(_lk_permutation(reverse_bits(x), seed))


def _seeds(keys: np.ndarray, set_index: int, count: int) -> list[np.ndarray]:
    """`count` 32-bit seeds per pixel key for one dimension set."""
    out = []
    with np.errstate(over="ignore"):
        k = mix64(keys ^ np.uint64(0xA0761D6478BD642F * (set_index + 1) & 0xFFFFFFFFFFFFFFFF))
        for i in range(count):
            k = mix64(k + np.uint64(0x9E3779B97F4A7C15))
            out.append((k >> np.uint64(32)).astype(np.uint32))
    return out


def pixel_keys(seed: int, pixel_ids: np.ndarray) -> np.ndarray:
    """The per-pixel keys the pattern's seeds come from (compute once, draw many times)."""
    return stream_keys(seed, np.asarray(pixel_ids), 0)


def sample_pattern(seed: int, pixel_ids: np.ndarray, sample_idx: np.ndarray,
                   first_dim: int, count: int) -> np.ndarray:
    """(n, count) float64 in [0, 1): dimensions first_dim.. of sample sample_idx[i] of pixel
    pixel_ids[i]. Sample indices (with K light samples: sample * K + j) must be below 2^32."""
    return pattern(pixel_keys(seed, pixel_ids), sample_idx, first_dim, count)


def pattern(keys: np.ndarray, sample_idx: np.ndarray, first_dim: int, count: int) -> np.ndarray:
    """sample_pattern for pixels given by their pixel_keys (n,). sample_idx is (n,), or
    (n, K) for K points of each pixel's sequence (its light samples): the result is then
    (n, K, count), each pixel's seeds hashed once for all K."""
    index = np.asarray(sample_idx, np.uint64).astype(np.uint32)
    if jit.enabled and index.ndim in (1, 2):
        keys = np.ascontiguousarray(keys, np.uint64)
        out = np.empty(index.shape + (count,))
        sobol_compiled.pattern_kernel(
            keys, np.ascontiguousarray(index.reshape(index.shape[0], -1)), first_dim, count,
            SET_SIZE, _REVERSED_SOBOL_BYTES, out.reshape(index.shape[0], -1, count))
        return out
    return _pattern_numpy(keys, index, first_dim, count)


def _pattern_numpy(keys: np.ndarray, index: np.ndarray, first_dim: int, count: int) -> np.ndarray:
    out = np.empty(index.shape + (count,))
    per_pixel = (slice(None),) + (None,) * (index.ndim - 1)     # seeds broadcast over K
    # owen_scramble(sobol(owen_scramble(index, shuffle)), seed) with the reversals that
    # cancel left out: the shuffled index stays bit-reversed and is read through the
    # reversed Sobol' tables (the same numbers as the definition, tested)
    reversed_index = reverse_bits(index)
    with np.errstate(over="ignore"):
        for d in range(first_dim, first_dim + count):
            set_index, component = divmod(d, SET_SIZE)
            if d == first_dim or component == 0:     # a new set: its shuffled index
                shuffle, *value_seeds = (s[per_pixel] for s in _seeds(keys, set_index, 1 + SET_SIZE))
                shuffled_reversed = _lk_permutation(reversed_index, shuffle)
            x = reverse_bits(_lk_permutation(_reversed_sobol(shuffled_reversed, component),
                                             value_seeds[component]))
            out[..., d - first_dim] = x.astype(np.float64) * _TO_UNIT
    return out

