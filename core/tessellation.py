"""Adaptive tessellation of the sphere of directions into spherical triangles.

The environment sphere is cut into M regions (patent claims 10, 11). The start is the
octahedron aligned with the world axes: one face per sign octant. Triangles are then split
one at a time: the first quarter of the splits go to the largest triangles (a near-uniform
base), the rest always to the one with the highest "variance measure" Omega_t * sigma_t
(solid angle times the solid-angle-weighted standard deviation of the environment's
luminance over the pixel centres inside t, roughly the L1 error a constant makes over t),
so a bright sun ends in small triangles and a flat sky in large ones. A split bisects
the longest edge (b, c) at its great-arc midpoint m, giving (a, b, m) and (a, m, c); this
keeps the shapes bounded. Neighbours split independently, so the result is a partition
of the sphere with T-junctions, not a conforming mesh. Where no triangle has a positive
measure (flat regions, a constant world, or more triangles than pixels) the triangle with
the largest solid angle is split, so every M >= 8 gives exactly M triangles.

For M < 8 (fewer than 4 proper spherical triangles cannot cover the sphere) the eight
octahedron faces are grouped into M regions along a fixed hierarchy: the sphere, then
hemispheres by the sign of z, quarters by the sign of x, octants by the sign of y; the
group split next is chosen by the same measure.

Every split records its cutting great circle, so `locate` walks a binary tree: the sign
octant first, then one plane test per level. A direction on a boundary goes one fixed
way (a zero coordinate counts as positive, a zero plane test picks the second child), so
every direction gets exactly one triangle, and that triangle's closed region holds it.
"""
from __future__ import annotations

import heapq
import math
import operator

import numpy as np

from . import jit, spherical_triangle, tessellation_compiled
from .color import luminance

MAX_REGIONS = 16384
FOUR_PI = 4.0 * np.pi
# bumped whenever the meaning of the arrays from to_arrays() changes
FORMAT_VERSION = 1

# the octahedron's corners; face f = 4 [z < 0] + 2 [x < 0] + [y < 0]
_AXES = [(1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0),
         (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)]
# share of the splits spent first on the largest triangles: a near-uniform base, so that
# lobes narrower than an octant find triangles of their size anywhere, even where the sky
# is flat; the variance measure alone would spend nearly all splits around a sun
UNIFORM_SHARE = 0.25
# standard deviations below this fraction of the mean are float32 rounding, not signal
_FLAT_RELATIVE_SIGMA = 1e-6


def _octant(d: np.ndarray) -> np.ndarray:
    """Octahedron face index of (n, 3) directions; zero coordinates count as positive."""
    return (4 * (d[:, 2] < 0) + 2 * (d[:, 0] < 0) + (d[:, 1] < 0)).astype(np.int64)


def _octant_face(f: int) -> tuple[int, int, int]:
    """Corner indices (into _AXES) of face f, counter-clockwise."""
    x = 1 if f & 2 else 0
    y = 3 if f & 1 else 2
    z = 5 if f & 4 else 4
    negatives = bin(f).count("1")
    # det(sx ex, sy ey, sz ez) = sx sy sz: an odd number of negative axes flips it
    return (x, z, y) if negatives % 2 else (x, y, z)


class Tessellation:
    """A partition of the sphere into T spherical triangles grouped into M regions.

    Arrays: triangles (T, 3, 3) counter-clockwise unit vertices; solid_angles (T,);
    region (T,) int64 region of each triangle (arange(T) when M >= 8); region_solid_angles
    (M,); vertices (V, 3) unique and tri_vertices (T, 3) int64 indexing them. `depth` is
    the largest number of plane tests `locate` makes below the octant level."""

    def __init__(self, *, regions: int, triangles: np.ndarray, solid_angles: np.ndarray,
                 region: np.ndarray, region_solid_angles: np.ndarray, vertices: np.ndarray,
                 tri_vertices: np.ndarray, depth: int, node_normals: np.ndarray,
                 node_children: np.ndarray, node_triangle: np.ndarray):
        self.regions = int(regions)
        self.triangles = triangles
        self.solid_angles = solid_angles
        self.region = region
        self.region_solid_angles = region_solid_angles
        self.vertices = vertices
        self.tri_vertices = tri_vertices
        self.depth = int(depth)
        # location tree: nodes 0..7 are the octant faces; a split node has children
        # (c0, c1) and a plane normal, w goes to c1 when normal . w >= 0; leaves name
        # their triangle (-1 in node_triangle for split nodes, -1 children for leaves)
        self._node_normals = node_normals
        self._node_children = node_children
        self._node_triangle = node_triangle
        # contiguous columns: gathers from them are what locate spends its time on
        self._nx, self._ny, self._nz = (np.ascontiguousarray(node_normals[:, k])
                                        for k in range(3))
        self._first = np.ascontiguousarray(node_children[:, 0])
        self._second = np.ascontiguousarray(node_children[:, 1])
        # the tree as the compiled kernels take it (core/tessellation_compiled.py)
        self._tree = (self._first.astype(np.int64), self._second.astype(np.int64), self._nx,
                      self._ny, self._nz, np.ascontiguousarray(node_triangle, np.int64))

    def locate(self, dirs) -> np.ndarray:
        """(..., 3) directions (any length) -> (...) int64 index of the triangle holding each.

        Zero or non-finite vectors still get some valid index."""
        d = np.asarray(dirs, np.float64)
        shape = d.shape[:-1]
        d = d.reshape(-1, 3)
        if jit.enabled:
            out = np.empty(d.shape[0], np.int64)
            tessellation_compiled.locate_kernel(np.ascontiguousarray(d), *self._tree, out)
            return out.reshape(shape)
        node = _octant(d)
        first, second = self._first, self._second
        nx, ny, nz = self._nx, self._ny, self._nz
        idx = np.flatnonzero(first[node] >= 0)
        at = node[idx]
        x, y, z = d[idx, 0], d[idx, 1], d[idx, 2]
        # one plane test per level on the points not yet at a leaf (columns: no einsum)
        while idx.size:
            upper = nx[at] * x + ny[at] * y + nz[at] * z >= 0
            at = np.where(upper, second[at], first[at])
            deeper = first[at] >= 0
            if not deeper.all():
                node[idx] = at
                idx, at, x, y, z = idx[deeper], at[deeper], x[deeper], y[deeper], z[deeper]
        return self._node_triangle[node].reshape(shape)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain numeric arrays (no objects), enough for from_arrays."""
        return {
            "format_version": np.array(FORMAT_VERSION, np.int64),
            "regions": np.array(self.regions, np.int64),
            "depth": np.array(self.depth, np.int64),
            "triangles": self.triangles,
            "solid_angles": self.solid_angles,
            "region": self.region,
            "region_solid_angles": self.region_solid_angles,
            "vertices": self.vertices,
            "tri_vertices": self.tri_vertices,
            "node_normals": self._node_normals,
            "node_children": self._node_children,
            "node_triangle": self._node_triangle,
        }

    @classmethod
    def from_arrays(cls, arrays) -> "Tessellation":
        """Rebuild from the dict of to_arrays (or an np.load of it); checks the layout."""
        version = int(np.asarray(arrays["format_version"]))
        if version != FORMAT_VERSION:
            raise ValueError(f"tessellation arrays have format {version}, "
                             f"expected {FORMAT_VERSION}")

        def get(name, dtype, ndim):
            a = np.asarray(arrays[name])
            if a.dtype != dtype or a.ndim != ndim:
                raise ValueError(f"tessellation array {name!r}: expected {ndim}-d {dtype}, "
                                 f"got {a.ndim}-d {a.dtype}")
            return np.ascontiguousarray(a) if ndim else a

        f8, i8 = np.dtype(np.float64), np.dtype(np.int64)
        tess = cls(regions=int(get("regions", i8, 0)), depth=int(get("depth", i8, 0)),
                   triangles=get("triangles", f8, 3), solid_angles=get("solid_angles", f8, 1),
                   region=get("region", i8, 1),
                   region_solid_angles=get("region_solid_angles", f8, 1),
                   vertices=get("vertices", f8, 2), tri_vertices=get("tri_vertices", i8, 2),
                   node_normals=get("node_normals", f8, 2),
                   node_children=get("node_children", i8, 2),
                   node_triangle=get("node_triangle", i8, 1))
        T = len(tess.triangles)
        if not (tess.triangles.shape == (T, 3, 3) and tess.solid_angles.shape == (T,)
                and tess.region.shape == (T,) and tess.tri_vertices.shape == (T, 3)
                and tess.region_solid_angles.shape == (tess.regions,)
                and T == max(tess.regions, 8)
                and len(tess._node_children) == len(tess._node_normals)
                == len(tess._node_triangle) >= 8):
            raise ValueError("tessellation arrays have inconsistent shapes")
        tess._check_contents()
        return tess

    def _check_contents(self) -> None:
        """Refuse arrays whose values (not only shapes) cannot be this tessellation's: a
        cache entry that passes is safe to index with and to sample from (ValueError)."""
        T, V, N = len(self.triangles), len(self.vertices), len(self._node_children)
        kids, leaf_tri = self._node_children, self._node_triangle
        leaf = (kids == -1).all(axis=1)
        split = ~leaf
        # children come after their parent (the builder appends them), so the tree has
        # no cycle and locate always ends at a leaf
        parent = np.arange(N)[:, None]
        if not (np.all((kids[split] > parent[split]) & (kids[split] < N))
                and np.all(leaf_tri[split] == -1) and kids.shape[1] == 2):
            raise ValueError("tessellation tree has children out of range")
        if not np.array_equal(np.sort(leaf_tri[leaf]), np.arange(T)):
            raise ValueError("tessellation tree's leaves do not name each triangle once")
        level = np.zeros(N, np.int64)
        for node in np.flatnonzero(split):          # parents first: children come later
            level[kids[node]] = level[node] + 1
        if self.depth != int(level[leaf].max(initial=0)):
            raise ValueError("tessellation depth does not match its tree")
        # the tree's planes put each triangle's own centre in that triangle
        if T and not np.array_equal(self.locate(self.triangles.sum(axis=1)), np.arange(T)):
            raise ValueError("tessellation tree does not locate its own triangles")
        if not (np.isfinite(self._node_normals).all() and np.isfinite(self.vertices).all()
                and np.allclose(np.linalg.norm(self.vertices, axis=1), 1.0, atol=1e-9)):
            raise ValueError("tessellation has non-finite or non-unit directions")
        if (self.tri_vertices.min(initial=0) < 0 or self.tri_vertices.max(initial=0) >= V
                or not np.array_equal(self.vertices[self.tri_vertices], self.triangles)):
            raise ValueError("tessellation triangles do not match their vertices")
        omega = self.solid_angles
        if (not np.all(np.isfinite(omega) & (omega > 0))
                or abs(omega.sum() - 4 * np.pi) > 1e-6
                or self.region.min(initial=0) < 0 or self.region.max(initial=0) >= self.regions
                or not np.allclose(np.bincount(self.region, weights=omega,
                                               minlength=self.regions),
                                   self.region_solid_angles, rtol=1e-9, atol=1e-12)):
            raise ValueError("tessellation solid angles or regions are inconsistent")


# -- building -------------------------------------------------------------------------

def _check_regions(regions) -> int:
    m = operator.index(regions)
    if not 1 <= m <= MAX_REGIONS:
        raise ValueError(f"regions must be in [1, {MAX_REGIONS}], got {m}")
    return m


def _latlong_grid(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Centres (height*width, 3) and solid angles of a world-space lat-long grid."""
    z_edges = np.cos(np.pi * np.arange(height + 1) / height)
    z_edges[0], z_edges[-1] = 1.0, -1.0
    theta = np.pi * (np.arange(height) + 0.5) / height
    phi = 2 * np.pi * (np.arange(width) + 0.5) / width
    s = np.sin(theta)[:, None]
    d = np.stack(np.broadcast_arrays(s * np.cos(phi), s * np.sin(phi),
                                     np.cos(theta)[:, None]), axis=-1)
    omega = (z_edges[:-1] - z_edges[1:]) * (2 * np.pi / width)
    return d.reshape(-1, 3), np.repeat(omega, width)


def _environment_samples(environment, max_pixels: int):
    """(directions (P, 3), solid angles (P,), luminance (P,)) float64 in world space, or
    None for a constant world."""
    if environment.image is None:
        return None
    max_pixels = max(1, int(max_pixels))
    if environment.is_rotation_only:
        env = environment
        H, W = env.height, env.width
        if H * W > max_pixels:
            # largest width whose downsampled map (height round(H Wt / W)) still fits
            wt = max(1, int(math.sqrt(max_pixels * W / H)))
            while wt > 1 and wt * max(1, int(round(H * wt / W))) > max_pixels:
                wt -= 1
            env = env.downsample(target_width=wt)
        dirs = env.pixel_directions(space="world").reshape(-1, 3)
        omega = np.ascontiguousarray(env.pixel_solid_angles(), np.float64).reshape(-1)
        lum = env.luminance_image().astype(np.float64).reshape(-1)
    else:
        # no inverse mapping on directions: sample the radiance on a world-space grid
        rows = max(1, int(math.sqrt(max_pixels / 2)))
        dirs, omega = _latlong_grid(rows, 2 * rows)
        chunk = 1 << 18
        lum = np.concatenate([
            luminance(np.asarray(environment.radiance(dirs[i:i + chunk]), np.float64))
            for i in range(0, len(dirs), chunk)])
    lum = np.where(np.isfinite(lum) & (lum > 0), lum, 0.0)
    return dirs, omega, lum


def _solid_angle_scalar(a, b, c) -> float:
    """Van Oosterom-Strackee on Python floats (the per-split loop stays off numpy)."""
    det = (a[0] * (b[1] * c[2] - b[2] * c[1]) + a[1] * (b[2] * c[0] - b[0] * c[2])
           + a[2] * (b[0] * c[1] - b[1] * c[0]))
    den = 1.0 + _dot(a, b) + _dot(b, c) + _dot(c, a)
    return 2.0 * math.atan2(abs(det), den)


def _dot(p, q) -> float:
    return p[0] * q[0] + p[1] * q[1] + p[2] * q[2]


class _Builder:
    """Greedy splitting. Pixels are kept permuted so that each leaf owns a contiguous
    slice of them; a split only partitions its own slice."""

    def __init__(self, samples):
        self.vertices = [tuple(v) for v in _AXES]
        self.vertex_ids = {v: i for i, v in enumerate(self.vertices)}
        self.corners = [_octant_face(f) for f in range(8)]     # per node
        self.children = [None] * 8
        self.normals = [None] * 8
        self.level = [0] * 8
        self.omega = [math.pi / 2] * 8
        if samples is None:
            self.dirs = self.weights = self.lum = None
            self.slices = [(0, 0)] * 8
        else:
            dirs, weights, lum = samples
            face = _octant(dirs)
            order = np.argsort(face, kind="stable")
            self.dirs = np.ascontiguousarray(dirs[order])
            self.weights = np.ascontiguousarray(weights[order])
            self.lum = np.ascontiguousarray(lum[order])
            ends = np.cumsum(np.bincount(face, minlength=8))
            starts = np.concatenate([[0], ends[:-1]])
            self.slices = [(int(s), int(e)) for s, e in zip(starts, ends)]

    # -- the variance measure ------------------------------------------------------------
    def measure(self, omega: float, start: int, end: int, resolvable: bool = True) -> float:
        """Omega * sigma of the luminance over the pixels in [start, end); 0 when there
        is nothing to resolve."""
        n = end - start
        if n < 2:
            return 0.0
        w = self.weights[start:end]
        lum = self.lum[start:end]
        total = float(w.sum())
        # a triangle smaller than its own pixels cannot resolve anything in them
        if total <= 0 or (resolvable and omega < total / n):
            return 0.0
        mean = float(w @ lum) / total
        dev = lum - mean                      # two passes: no E[L^2] - mu^2 cancellation
        sigma = math.sqrt(max(float(w @ (dev * dev)) / total, 0.0))
        if not sigma > _FLAT_RELATIVE_SIGMA * mean:
            return 0.0
        return omega * sigma

    # -- M >= 8: split triangles -----------------------------------------------------------
    def vertex(self, v) -> int:
        v = (v[0] + 0.0, v[1] + 0.0, v[2] + 0.0)      # one key for -0.0 and 0.0
        i = self.vertex_ids.get(v)
        if i is None:
            i = self.vertex_ids[v] = len(self.vertices)
            self.vertices.append(v)
        return i

    def split(self, node: int) -> tuple[int, int]:
        ia, ib, ic = self.corners[node]
        V = self.vertices
        # the longest edge has the smallest cosine; rotating keeps the orientation
        cos_a, cos_b, cos_c = _dot(V[ib], V[ic]), _dot(V[ic], V[ia]), _dot(V[ia], V[ib])
        if cos_b < cos_a and cos_b <= cos_c:
            ia, ib, ic = ib, ic, ia
        elif cos_c < cos_a and cos_c < cos_b:
            ia, ib, ic = ic, ia, ib
        a, b, c = V[ia], V[ib], V[ic]
        s = (b[0] + c[0], b[1] + c[1], b[2] + c[2])   # symmetric in b, c: neighbours agree
        length = math.sqrt(_dot(s, s))
        m = (s[0] / length, s[1] / length, s[2] / length)
        im = self.vertex(m)
        m = V[im]
        normal = (a[1] * m[2] - a[2] * m[1], a[2] * m[0] - a[0] * m[2],
                  a[0] * m[1] - a[1] * m[0])
        first, second = len(self.corners), len(self.corners) + 1
        self.corners += [(ia, ib, im), (ia, im, ic)]
        self.children += [None, None]
        self.normals += [None, None]
        self.level += [self.level[node] + 1] * 2
        self.omega += [_solid_angle_scalar(a, b, m), _solid_angle_scalar(a, m, c)]
        self.children[node] = (first, second)
        self.normals[node] = normal

        start, end = self.slices[node]
        cut = start
        if end > start:
            d = self.dirs[start:end]
            # the same side rule as locate: normal . w >= 0 goes to the second child
            upper = d[:, 0] * normal[0] + d[:, 1] * normal[1] + d[:, 2] * normal[2] >= 0
            order = np.argsort(upper, kind="stable")
            cut = start + int(np.count_nonzero(~upper))
            self.dirs[start:end] = d[order]
            self.weights[start:end] = self.weights[start:end][order]
            self.lum[start:end] = self.lum[start:end][order]
        self.slices += [(start, cut), (cut, end)]
        return first, second

    def refine(self, count: int) -> None:
        """Split leaves until there are `count` triangles."""
        by_measure = []             # (-measure, node) of leaves with a positive measure
        by_size = []                # (-solid angle, node) of every leaf
        stats = self.dirs is not None

        def push(node):
            heapq.heappush(by_size, (-self.omega[node], node))
            if stats:
                value = self.measure(self.omega[node], *self.slices[node])
                if value > 0:
                    heapq.heappush(by_measure, (-value, node))

        for node in range(8):
            push(node)
        base = max(8, int(count * UNIFORM_SHARE))
        for made in range(8, count):
            # entries of nodes split meanwhile are stale: drop them lazily
            while by_measure and self.children[by_measure[0][1]] is not None:
                heapq.heappop(by_measure)
            heap = by_measure if by_measure and made >= base else by_size
            while self.children[heap[0][1]] is not None:
                heapq.heappop(heap)
            node = heapq.heappop(heap)[1]
            for child in self.split(node):
                push(child)

    # -- M < 8: group the octants ----------------------------------------------------------
    def group(self, count: int) -> np.ndarray:
        """(8,) region of each octant face: `count` groups along the fixed hierarchy
        (face ranges [start, start + size) with size 8, 4, 2, 1)."""
        stats = self.dirs is not None

        def entry(start, size):
            omega = size * math.pi / 2
            value = 0.0
            if stats:
                value = self.measure(omega, self.slices[start][0],
                                     self.slices[start + size - 1][1], resolvable=False)
            # positive measures first (largest first), then largest area, then lowest start
            return (0 if value > 0 else 1, -value, -omega, start, size)

        heap = [entry(0, 8)]
        single = []                  # single faces: no further split in the hierarchy
        for _ in range(count - 1):     # count < 8, so the heap never runs dry
            _, _, _, start, size = heapq.heappop(heap)
            half = size // 2
            for part in (start, start + half):
                if half == 1:
                    single.append(part)
                else:
                    heapq.heappush(heap, entry(part, half))
        starts = sorted([e[3] for e in heap] + single)
        return np.searchsorted(np.asarray(starts), np.arange(8), side="right") - 1

    # -- output ----------------------------------------------------------------------------
    def finish(self, regions: int, face_region=None) -> Tessellation:
        # triangles in depth-first order: neighbours in the tree stay close in memory
        node_triangle = np.full(len(self.corners), -1, np.int64)
        leaves = []
        stack = list(range(7, -1, -1))
        while stack:
            node = stack.pop()
            kids = self.children[node]
            if kids is None:
                node_triangle[node] = len(leaves)
                leaves.append(node)
            else:
                stack += [kids[1], kids[0]]
        vertices = np.array(self.vertices, np.float64)
        tri_vertices = np.array([self.corners[n] for n in leaves], np.int64)
        triangles = vertices[tri_vertices]
        solid_angles = spherical_triangle.solid_angle(triangles[:, 0], triangles[:, 1],
                                                      triangles[:, 2])
        T = len(leaves)
        region = np.arange(T, dtype=np.int64) if face_region is None else \
            np.asarray(face_region, np.int64)[np.array(leaves)]
        node_children = np.array([k if k is not None else (-1, -1) for k in self.children],
                                 np.int64)
        node_normals = np.array([n if n is not None else (0.0, 0.0, 0.0)
                                 for n in self.normals], np.float64)
        return Tessellation(
            regions=regions, triangles=triangles, solid_angles=solid_angles, region=region,
            region_solid_angles=np.bincount(region, weights=solid_angles, minlength=regions),
            vertices=vertices, tri_vertices=tri_vertices,
            depth=max(self.level[n] for n in leaves), node_normals=node_normals,
            node_children=node_children, node_triangle=node_triangle)


def build_tessellation(environment, regions: int, max_pixels: int = 1 << 20) -> Tessellation:
    """Tessellate the sphere into `regions` (1..MAX_REGIONS) regions adapted to the
    environment's luminance, using at most `max_pixels` environment pixels (the map is
    downsampled first). Deterministic: the same inputs give identical arrays."""
    m = _check_regions(regions)
    builder = _Builder(_environment_samples(environment, max_pixels))
    if m >= 8:
        builder.refine(m)
        return builder.finish(m)
    return builder.finish(m, face_region=builder.group(m))
