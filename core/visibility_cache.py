"""The visibility cache (claims 17-18): low-resolution visibility images at cache points,
queried by position and normal, turned into one visibility estimate per spherical triangle.

A cache point holds an R x R image over the whole sphere of directions, in equal-area
texels (rows uniform in z, columns uniform in azimuth), each texel the share of the rays
cast into it that escaped to the world. Texels no ray went into (below the point's
horizon, or missed by chance) are "unknown". Images are stored as uint8 codes (0..254 for
visibility 0..1, 255 for unknown): 256 bytes per point at 16 x 16 texels. Queries blend a
float32 copy (or, with few triangles, a float32 table per point and triangle).

A shading point blends the images of the cache points near it whose normals agree
(claim 18); weights fall to zero at each cache point's radius, at a normal difference of
NORMAL_COS, and at a radius of distance off its tangent plane (so a table top and the
floor under it never mix), and are normalised per point. Unknown texels count as visible
(they lie below a neighbour's horizon, near the point's own); a point with no neighbour
gets 1 everywhere, i.e. the regions without the cache. Each triangle's estimate is the
blend's mean over the triangle (a fixed sparse overlap of triangles with texels), and
the region weights are scaled by floor + (1 - floor) * estimate (claim 17): a floored
weight never hides a visible direction, and the sampler's pdf is the one its weights
make, so a wrong cache costs variance, never the mean.
"""
from __future__ import annotations

import dataclasses
import threading

import numpy as np

from . import spherical_triangle as sph

# scipy (its k-d tree and sparse matrices) is imported where a cache is built or queried,
# not when Tessera loads: the extension registers, and renders without a visibility
# cache, even if the bundled scipy wheel cannot load on a machine

MIN_RES, MAX_RES = 1, 64          # texels per side of a cache image
UNKNOWN = 255                      # code of a texel that no ray went into
_CODE_SCALE = 254.0
NEIGHBOURS = 4                     # cache points a query blends at most (8 measured no better, 2x the query time)
NORMAL_COS = 0.8                   # normals further apart than ~37 degrees do not blend
TABLE_BYTES = 256 << 20            # per-triangle tables of the cache points, at most
VISIBILITY_FLOOR = 0.01            # a triangle keeps this share of its weight if "occluded"
# directions per triangle (a fixed 8 x 8 stratified grid through Arvo's map) that
# measure its overlap with texels
_OVERLAP_GRID = 8


# -- texels ---------------------------------------------------------------------------

def texel_index(dirs: np.ndarray, res: int) -> np.ndarray:
    """Equal-area texel (row * res + column) of unit directions (..., 3)."""
    z = np.clip(dirs[..., 2], -1.0, 1.0)
    row = np.minimum(((1.0 - z) * 0.5 * res).astype(np.int64), res - 1)
    phi = np.arctan2(dirs[..., 1], dirs[..., 0])
    col = np.minimum(((phi / (2.0 * np.pi)) % 1.0 * res).astype(np.int64), res - 1)
    return row * res + col


def texel_directions(res: int) -> np.ndarray:
    """(res * res, 3) direction at the centre of each texel."""
    row, col = np.meshgrid(np.arange(res), np.arange(res), indexing="ij")
    z = 1.0 - 2.0 * (row.reshape(-1) + 0.5) / res
    phi = 2.0 * np.pi * (col.reshape(-1) + 0.5) / res
    s = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)


def encode(unoccluded: np.ndarray, total: np.ndarray) -> np.ndarray:
    """uint8 image codes from ray counts per texel."""
    vis = np.divide(unoccluded, total, out=np.zeros(total.shape), where=total > 0)
    code = np.rint(np.clip(vis, 0.0, 1.0) * _CODE_SCALE).astype(np.uint8)
    return np.where(total > 0, code, np.uint8(UNKNOWN))


def decode(codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(visibility float32, known bool) of image codes."""
    known = codes != UNKNOWN
    return np.where(known, codes.astype(np.float32) * np.float32(1.0 / _CODE_SCALE), 1.0).astype(
        np.float32), known


# -- the cache ------------------------------------------------------------------------

@dataclasses.dataclass
class VisibilityCache:
    """Cache points and their images; `blend` answers queries (claim 18)."""
    resolution: int
    position: np.ndarray      # (C, 3) float64
    normal: np.ndarray        # (C, 3) float64, unit, on the side the camera saw
    radius: np.ndarray        # (C,) float64, how far a point's image is used
    images: np.ndarray        # (C, R * R) uint8 codes
    stats: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        self.position = np.asarray(self.position, np.float64).reshape(-1, 3)
        self.normal = np.asarray(self.normal, np.float64).reshape(-1, 3)
        self.radius = np.asarray(self.radius, np.float64).reshape(-1)
        self.images = np.ascontiguousarray(self.images, np.uint8).reshape(
            self.position.shape[0], self.resolution ** 2)
        n = self.position.shape[0]
        if self.normal.shape[0] != n or self.radius.shape[0] != n:
            raise ValueError("cache point arrays differ in length")
        # (written so that a NaN anywhere fails: every comparison with NaN is False)
        if n and not (np.all((self.radius > 0) & np.isfinite(self.radius))
                      and np.all(np.isfinite(self.position))
                      and np.all(np.abs(np.linalg.norm(self.normal, axis=1) - 1.0) <= 1e-3)):
            raise ValueError("cache points need finite positions, unit normals and radii > 0")
        self._max_radius = float(self.radius.max()) if n else 0.0
        self._tree = None
        self._decoded = None
        self._lock = threading.Lock()

    def _kd_tree(self):
        """scipy.spatial.cKDTree over the points."""
        from scipy.spatial import cKDTree
        with self._lock:      # built once, on first query, whichever tile thread asks
            if self._tree is None:
                self._tree = cKDTree(self.position)
            return self._tree

    def __len__(self) -> int:
        return self.position.shape[0]

    @property
    def nbytes(self) -> int:
        return int(self.position.nbytes + self.normal.nbytes + self.radius.nbytes + self.images.nbytes)

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"resolution": np.array(self.resolution, np.int64), "position": self.position,
                "normal": self.normal.astype(np.float32), "radius": self.radius,
                "images": self.images}

    @classmethod
    def from_arrays(cls, arrays, stats=None) -> "VisibilityCache":
        res = int(np.asarray(arrays["resolution"]))
        images = np.asarray(arrays["images"])
        n = np.asarray(arrays["position"]).shape[0]
        if (not MIN_RES <= res <= MAX_RES or images.dtype != np.uint8
                or images.shape != (n, res * res)
                or np.shape(arrays["position"]) != (n, 3) or np.shape(arrays["normal"]) != (n, 3)
                or np.shape(arrays["radius"]) != (n,)):
            raise ValueError("visibility cache arrays do not fit together")
        return cls(res, arrays["position"], arrays["normal"], arrays["radius"], images,
                   dict(stats or {}))

    def neighbour_weights(self, positions: np.ndarray, normals: np.ndarray):
        """(n, k) cache point indices and blend weights (0 where a neighbour doesn't count)."""
        n = positions.shape[0]
        k = min(NEIGHBOURS, len(self))
        if k == 0 or n == 0:
            return np.zeros((n, 0), np.int64), np.zeros((n, 0))
        dist, idx = self._kd_tree().query(positions, k=k, distance_upper_bound=self._max_radius)
        dist, idx = dist.reshape(n, k), idx.reshape(n, k)
        found = idx < len(self)
        idx = np.where(found, idx, 0)
        r = self.radius[idx]
        cos = np.einsum("nj,nkj->nk", normals, self.normal[idx])
        off_plane = np.abs(np.einsum("nkj,nkj->nk", positions[:, None, :] - self.position[idx],
                                     self.normal[idx]))
        with np.errstate(invalid="ignore"):
            w = (np.maximum(0.0, 1.0 - (dist / r) ** 2)
                 * np.maximum(0.0, (cos - NORMAL_COS) / (1.0 - NORMAL_COS))
                 * np.maximum(0.0, 1.0 - off_plane / r))
        w = np.where(found & np.isfinite(w), w, 0.0)
        return idx, w

    def decoded(self) -> np.ndarray:
        """(C, R*R) float32 visibility images, unknown texels counted as visible."""
        with self._lock:
            if self._decoded is None:
                self._decoded = decode(self.images)[0]
            return self._decoded

    def blend_matrix(self, positions: np.ndarray, normals: np.ndarray):
        """Sparse (n, C) rows of normalised blend weights, and (n,) whether a point has any
        neighbour (a row of zeros otherwise)."""
        positions = np.asarray(positions, np.float64).reshape(-1, 3)
        normals = np.asarray(normals, np.float64).reshape(-1, 3)
        n = positions.shape[0]
        idx, w = self.neighbour_weights(positions, normals)
        total = w.sum(axis=1)
        covered = total > 0
        w = np.where(covered[:, None], w / np.where(covered, total, 1.0)[:, None], 0.0)
        import scipy.sparse
        k = idx.shape[1]
        if k == 0:
            return scipy.sparse.csr_matrix((n, len(self)), dtype=np.float32), covered
        m = scipy.sparse.csr_matrix((w.reshape(-1).astype(np.float32), idx.reshape(-1),
                                     np.arange(0, n * k + 1, k)), shape=(n, len(self)))
        return m, covered

    def blend(self, positions: np.ndarray, normals: np.ndarray):
        """(n, R*R) float32 blended visibility (1 where nothing is known) and (n,) whether
        any cache point contributed."""
        m, covered = self.blend_matrix(positions, normals)
        out = np.asarray(m @ self.decoded(), np.float32)
        out[~covered] = 1.0
        return out, covered


class TriangleVisibility:
    """Per-triangle visibility factors for one tessellation (claim 17)."""

    def __init__(self, cache: VisibilityCache, triangles: np.ndarray, floor: float = VISIBILITY_FLOOR):
        if not 0.0 < floor <= 1.0:
            raise ValueError("the visibility floor must be in (0, 1]")
        self.cache = cache
        self.floor = float(floor)
        self.overlap = triangle_overlap(triangles, cache.resolution)   # (T, X), rows sum to 1
        T, X = self.overlap.shape
        # blending is linear, so the cache points' own per-triangle visibilities can be
        # blended instead of their images: k*T work per query instead of k*X + the
        # overlap's nonzeros, worth it (and memory permitting) when triangles are few
        use_table = (NEIGHBOURS * T <= NEIGHBOURS * X + self.overlap.nnz
                     and 4 * len(cache) * T <= TABLE_BYTES and len(cache) > 0)
        self._table = None
        if use_table:
            # C order: a sparse-times-dense product would copy an F-ordered table per call
            table = np.empty((len(cache), T), np.float32)
            step = max(1, (1 << 22) // max(X, T))
            for a in range(0, len(cache), step):
                codes = cache.images[a:a + step]
                table[a:a + step] = (self.overlap @ decode(codes)[0].T).T
            # floored here, once: the visibilities are in [0, 1] and a blend's weights sum
            # to 1, so the blend of floored values is the floored blend and queries need
            # no pass over their (n, T) result
            np.clip(table, 0.0, 1.0, out=table)
            table *= np.float32(1.0 - self.floor)
            table += np.float32(self.floor)
            self._table = table
        else:
            cache.decoded()       # now, not in the tile threads that query it

    @property
    def nbytes(self) -> int:
        """Memory the queries hold: the images (and their float32 copy, or the table)."""
        held = self._table.nbytes if self._table is not None else 4 * self.cache.images.size
        return int(self.cache.nbytes + held + self.overlap.data.nbytes + self.overlap.indices.nbytes)

    def factors(self, positions: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """(n, T) float32 multipliers floor + (1 - floor) * V_t for the region weights."""
        m, covered = self.cache.blend_matrix(positions, normals)
        # sparse-times-dense products sum each row in a fixed order: the factors of a
        # point do not depend on the batch it came in
        if self._table is not None:
            v = np.asarray(m @ self._table, np.float32)
        else:
            blend = np.asarray(m @ self.cache.decoded(), np.float32)
            v = np.ascontiguousarray((self.overlap @ blend.T).T, np.float32)
            v = np.float32(self.floor) + np.float32(1.0 - self.floor) * np.clip(v, 0.0, 1.0)
        v[~covered] = 1.0
        return v


def triangle_overlap(triangles: np.ndarray, res: int):
    """Sparse (T, R*R) share of each spherical triangle's solid angle in each texel,
    measured with an 8 x 8 stratified grid of directions through Arvo's map."""
    T = triangles.shape[0]
    g = (np.arange(_OVERLAP_GRID) + 0.5) / _OVERLAP_GRID
    u = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)    # (S, 2)
    S = u.shape[0]
    a = np.repeat(triangles[:, 0], S, axis=0)
    b = np.repeat(triangles[:, 1], S, axis=0)
    c = np.repeat(triangles[:, 2], S, axis=0)
    dirs = sph.sample_uniform(a, b, c, np.tile(u, (T, 1)))
    texel = texel_index(dirs, res)
    rows = np.repeat(np.arange(T), S)
    import scipy.sparse
    m = scipy.sparse.coo_matrix((np.full(T * S, 1.0 / S), (rows, texel)), shape=(T, res * res))
    return m.tocsr().astype(np.float32)       # duplicates summed
