"""core/tessellation.py's point location as a compiled loop (core/jit.py): the octant,
then one plane test per level of the tree down to a leaf. The same answers as
Tessellation.locate's NumPy walk, direction for direction (tests/test_compiled.py)."""
from __future__ import annotations

from . import jit


@jit.kernel(inline=True)
def locate_one(x, y, z, first, second, nx, ny, nz, node_triangle):
    """The triangle holding direction (x, y, z); zero coordinates count as positive, and
    NaN takes the first child (as every comparison with NaN is false)."""
    node = 4 * (z < 0.0) + 2 * (x < 0.0) + (y < 0.0)
    while first[node] >= 0:
        if nx[node] * x + ny[node] * y + nz[node] * z >= 0.0:
            node = second[node]
        else:
            node = first[node]
    return node_triangle[node]


@jit.kernel
def locate_kernel(d, first, second, nx, ny, nz, node_triangle, out):
    """locate_one for every row of d (N, 3) into out (N,)."""
    for k in range(d.shape[0]):
        out[k] = locate_one(d[k, 0], d[k, 1], d[k, 2], first, second, nx, ny, nz, node_triangle)
