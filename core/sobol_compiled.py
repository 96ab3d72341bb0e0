"""core/sobol.py's pattern as one compiled loop (core/jit.py): the same numbers, bit for
bit (tests/test_compiled.py). Every integer constant is a uint64, so that numba never
mixes signed and unsigned integers, which it would do in floats; 32-bit arithmetic is
masked.
"""
from __future__ import annotations

import numpy as np

from . import jit

TO_UNIT = 1.0 / float(1 << 32)
_K_MASK32 = np.uint64(0xFFFFFFFF)
_K_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_K_SET = np.uint64(0xA0761D6478BD642F)
_K_M1 = np.uint64(0xBF58476D1CE4E5B9)
_K_M2 = np.uint64(0x94D049BB133111EB)
_K_LK = (np.uint64(0x6C50B47C), np.uint64(0xB82F1E52), np.uint64(0xC7AFE638),
         np.uint64(0x8D22F6E6))
_K_REV = ((np.uint64(1), np.uint64(0x55555555)), (np.uint64(2), np.uint64(0x33333333)),
          (np.uint64(4), np.uint64(0x0F0F0F0F)), (np.uint64(8), np.uint64(0x00FF00FF)))
_K_16 = np.uint64(16)
_K_BYTE = np.uint64(0xFF)
_K_32 = np.uint64(32)


@jit.kernel(inline=True)
def _k_mix64(x):
    x = (x ^ (x >> np.uint64(30))) * _K_M1
    x = (x ^ (x >> np.uint64(27))) * _K_M2
    return x ^ (x >> np.uint64(31))


@jit.kernel(inline=True)
def _k_reverse32(x):
    x = ((x >> _K_REV[0][0]) & _K_REV[0][1]) | ((x & _K_REV[0][1]) << _K_REV[0][0])
    x = ((x >> _K_REV[1][0]) & _K_REV[1][1]) | ((x & _K_REV[1][1]) << _K_REV[1][0])
    x = ((x >> _K_REV[2][0]) & _K_REV[2][1]) | ((x & _K_REV[2][1]) << _K_REV[2][0])
    x = ((x >> _K_REV[3][0]) & _K_REV[3][1]) | ((x & _K_REV[3][1]) << _K_REV[3][0])
    return ((x >> _K_16) | (x << _K_16)) & _K_MASK32


@jit.kernel(inline=True)
def _k_lk_permutation(x, seed):
    x = (x + seed) & _K_MASK32
    x = x ^ ((x * _K_LK[0]) & _K_MASK32)
    x = x ^ ((x * _K_LK[1]) & _K_MASK32)
    x = x ^ ((x * _K_LK[2]) & _K_MASK32)
    return x ^ ((x * _K_LK[3]) & _K_MASK32)


@jit.kernel
def pattern_kernel(keys, index, first_dim, count, set_size, reversed_sobol, out):
    """sobol._pattern_numpy into out (n, K, count) for index (n, K) uint32;
    reversed_sobol: sobol._REVERSED_SOBOL_BYTES."""
    n, K = index.shape
    first_set = first_dim // set_size
    sets = (first_dim + count - 1) // set_size - first_set + 1
    # a pixel's seeds depend on its key and the set only: hashed once for its K points
    seeds = np.empty((sets, 1 + set_size), np.uint64)
    for p in range(n):
        for s in range(sets):
            k = _k_mix64(keys[p] ^ (_K_SET * np.uint64(first_set + s + 1)))
            for i in range(1 + set_size):
                k = _k_mix64(k + _K_GOLDEN)
                seeds[s, i] = k >> _K_32
        for kk in range(K):
            reversed_index = _k_reverse32(np.uint64(index[p, kk]))
            shuffled = np.uint64(0)
            for d in range(first_dim, first_dim + count):
                set_index = d // set_size
                component = d - set_index * set_size
                s = set_index - first_set
                if d == first_dim or component == 0:
                    shuffled = _k_lk_permutation(reversed_index, seeds[s, 0])
                x = np.uint64(0)
                for b in range(4):
                    x ^= np.uint64(reversed_sobol[component, b,
                                                  (shuffled >> np.uint64(8 * b)) & _K_BYTE])
                x = _k_reverse32(_k_lk_permutation(x, seeds[s, 1 + component]))
                out[p, kk, d - first_dim] = np.float64(x) * TO_UNIT
