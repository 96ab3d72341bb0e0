"""The sky's irradiance E(n) = ∫ L(ω) max(0, n·ω) dω: what an unshadowed Lambert surface
of normal n receives from the World and the suns' cones, known before any ray is cast.

It is the control variate of core/camera_samples.py: on a Lambert point the light is
E(n)·ρ/π minus what the shadow rays find blocked, so an unshadowed point has no variance
left from its light samples, only from its camera ray.

E is built once per world, in map space (a rotation of the Mapping node turns the normal
instead), and read per point:

- the radiance of each texel, times its solid angle, summed as a vector Σ P ω over cells
  of about CELL_DEGREES: a cell's term n·(Σ P ω) is exact wherever all of its texels are
  above n's horizon, so only cells cut by the horizon are approximated;
- the brightest cells (each over BRIGHT_SHARE of the power: a sun) are kept as such
  vectors and read exactly per point: a sun's term has a kink at its terminator, which
  an interpolated table would blur;
- the rest is tabulated on a grid of normals (GRID_ROWS x GRID_COLUMNS over θ, φ) and
  read by a bicubic (Catmull-Rom): without the suns it is smooth.

Texels are taken as constant over their solid angle, as Environment.integral does: the
bilinear lookup differs from that only within half a texel of the poles. Test: the table
against a quadrature of the radiance itself (tests/test_irradiance.py).
"""
from __future__ import annotations

import numpy as np

from . import irradiance_compiled, jit
from .frames import safe_normalize
from .precompute_cache import content_key

CELL_DEGREES = 2.8
BRIGHT_SHARE = 2e-3         # of the whole power, for a cell to be read exactly
MAX_BRIGHT_CELLS = 32
GRID_ROWS, GRID_COLUMNS = 33, 64     # rows include both poles; columns wrap
# A Lambert point takes the control variate where less than this share of the sky's
# light on it is blocked: its light samples then estimate the blocked light instead of
# the unblocked, and with densities near f L the variance of either is about the share
# it samples times the densities' mismatch, plus b (1 - b) for a blocked share b alike.
CONTROL_BELOW_BLOCKED_SHARE = 0.5


class Irradiance:
    """E(n) of a core/environment.Environment plus the suns' cones (core/sun.py)."""

    def __init__(self, environment, suns=(), disk=None):
        """`disk`: a core.precompute_cache.PrecomputeCache for the World's tables (they
        depend on its pixels, colour and strength only: map space)."""
        self.environment = environment
        self._constant = None
        vectors = []                            # (3 channels, 3) Σ P ω read exactly
        for sun in suns:
            if not sun.is_delta:    # a cone's ∫ ω dω is π sin² θ times its axis
                power = sun.radiance * np.pi * np.sin(sun.half_angle) ** 2
                vectors.append(power[:, None] * np.asarray(sun.direction, np.float64)[None])
        if environment.image is None:
            self._constant = np.pi * environment.color * environment.strength
            bright = np.zeros((0, 3, 3))
            self._grid = None
        elif disk is None or not disk.enabled:
            bright, self._grid = _world_tables(environment)
        else:
            tables = disk.get_or_build("irradiance", _world_key(environment),
                                       lambda: _table_arrays(*_world_tables(environment)),
                                       _parse_tables)
            bright, self._grid = tables["bright"], tables["grid"]
        # the world's bright cells are in map space, the suns in world space: turn the
        # suns into map space too, so one normal serves both
        if vectors:
            suns_map = np.stack(vectors)
            if environment.image is not None:
                suns_map = _turn_to_map(environment, suns_map)
            bright = np.concatenate([bright, suns_map])
        self._bright = np.ascontiguousarray(bright.reshape(-1, 3).T)         # (3, 3C)

    @staticmethod
    def available(environment) -> bool:
        """E needs the normal in map space: a mapping that is a rotation (or none)."""
        return environment.image is None or environment.is_rotation_only

    def __call__(self, normals: np.ndarray) -> np.ndarray:
        """(n, 3) world unit normals -> (n, 3) float64 irradiance."""
        n = np.asarray(normals, np.float64).reshape(-1, 3)
        if jit.enabled and self._grid is not None:
            out = np.empty((n.shape[0], 3))
            matrix, _, identity = self.environment.mapping
            irradiance_compiled.lookup_kernel(
                np.ascontiguousarray(n), np.ascontiguousarray(matrix, np.float64), identity,
                self._grid, self._bright, out)
            return out
        out = np.zeros((n.shape[0], 3))
        if self._constant is not None:
            out += self._constant
            m = n
        else:
            m = self.environment.to_map(n)
            out += _bicubic(self._grid, m)
        # (n, 3C): cell by cell, its three channels' max(0, n·v)
        dots = np.maximum(m @ self._bright, 0.0)
        return out + dots.reshape(n.shape[0], self._bright.shape[1] // 3, 3).sum(axis=1)


def takes_control(known: np.ndarray, blocked: np.ndarray) -> np.ndarray:
    """bool, the shape of the inputs: where a pixel's Lambert points should take the
    control variate, from the luminances of their unshadowed light and of the part their
    light samples found blocked (sums or means over the same samples). The caller decides
    from other samples than those it applies to (a pixel's earlier passes), so that no
    sample chooses its own estimator."""
    return blocked < CONTROL_BELOW_BLOCKED_SHARE * known


def _world_tables(environment):
    """(the bright cells' Σ P ω (k, 3, 3), the padded grid of the rest) of an image world."""
    cells = _cell_vectors(environment)                      # (cells, 3, 3)
    power = np.linalg.norm(cells, axis=2).sum(axis=1)       # |Σ P ω| per cell
    order = np.argsort(-power)[:MAX_BRIGHT_CELLS]
    top = order[power[order] > BRIGHT_SHARE * max(power.sum(), 1e-300)]
    return cells[top], _padded(_grid(np.delete(cells, top, axis=0)))


def _world_key(environment) -> str:
    return content_key("irradiance", image=environment.pixels_digest,
                       color=np.asarray(environment.color, np.float64).reshape(-1),
                       strength=float(environment.strength),
                       layout=(CELL_DEGREES, BRIGHT_SHARE, MAX_BRIGHT_CELLS, GRID_ROWS,
                               GRID_COLUMNS))


_PADDED_SHAPE = (GRID_ROWS + 2, GRID_COLUMNS + 3, 3)


def _table_arrays(bright: np.ndarray, grid: np.ndarray) -> dict:
    """The cache entry: the tables and their sizes (which the reader checks them by)."""
    return {"bright": bright, "grid": grid,
            "layout": np.array([bright.shape[0], *grid.shape[:2]], np.int64)}


def _parse_tables(arrays: dict) -> dict:
    """The cached tables, refused (ValueError) unless they are what _world_tables makes:
    the recorded sizes, at most MAX_BRIGHT_CELLS cells, finite, the grid's E >= 0. The
    compiled lookup reads the grid without bounds checks."""
    bright = np.asarray(arrays["bright"], np.float64)
    grid = np.asarray(arrays["grid"], np.float64)
    layout = np.asarray(arrays["layout"])
    if (layout.shape != (3,) or layout.dtype.kind not in "iu"
            or tuple(layout[1:]) != _PADDED_SHAPE[:2] or not 0 <= layout[0] <= MAX_BRIGHT_CELLS
            or bright.shape != (layout[0], 3, 3) or grid.shape != _PADDED_SHAPE):
        raise ValueError("irradiance tables of the wrong shape")
    if not (np.isfinite(bright).all() and np.isfinite(grid).all() and (grid >= 0).all()):
        raise ValueError("irradiance tables with values no sky gives")
    return {"bright": bright, "grid": np.ascontiguousarray(grid)}


def _cell_vectors(environment) -> np.ndarray:
    """(cells, 3 channels, 3) Σ over each cell's texels of radiance x solid angle x
    direction, in map space. Separable: a texel's direction is (sin θ cos φ, sin θ sin φ,
    cos θ), so the columns are summed first with cos φ, sin φ and 1, then the rows with
    sin θ and cos θ."""
    H, W = environment.height, environment.width
    step = max(1, int(round(CELL_DEGREES / 360.0 * W)))
    theta = np.pi * (np.arange(H) + 0.5) / H
    phi = np.pi - 2 * np.pi * (np.arange(W) + 0.5) / W
    power = environment.image * (environment.pixel_solid_angles()[:, :1]
                                 * environment.strength).astype(np.float32)[..., None]
    rows, cols = np.arange(0, H, step), np.arange(0, W, step)
    out = np.empty((rows.size, cols.size, 3, 3))
    for axis, along_phi, along_theta in ((0, np.cos(phi), np.sin(theta)),
                                         (1, np.sin(phi), np.sin(theta)),
                                         (2, None, np.cos(theta))):
        weighted = power if along_phi is None else power * along_phi[None, :, None].astype(np.float32)
        by_cols = np.add.reduceat(weighted, cols, axis=1, dtype=np.float64)    # (H, Wc, 3)
        out[..., axis] = np.add.reduceat(by_cols * along_theta[:, None, None], rows, axis=0)
    return out.reshape(-1, 3, 3)


def _grid_normals() -> np.ndarray:
    theta = np.linspace(0.0, np.pi, GRID_ROWS)
    phi = 2 * np.pi * np.arange(GRID_COLUMNS) / GRID_COLUMNS
    s = np.sin(theta)[:, None]
    return np.stack(np.broadcast_arrays(s * np.cos(phi), s * np.sin(phi),
                                        np.cos(theta)[:, None]), axis=-1)


def _grid(cells: np.ndarray) -> np.ndarray:
    """(GRID_ROWS, GRID_COLUMNS, 3) Σ over the cells of max(0, n·v) per channel."""
    normals = _grid_normals().reshape(-1, 3).astype(np.float32)
    out = np.zeros((normals.shape[0], 3))
    for c in range(3):
        v = cells[:, c, :].T.astype(np.float32)                    # (3, cells)
        for a in range(0, normals.shape[0], 256):
            out[a:a + 256, c] = np.maximum(normals[a:a + 256] @ v, 0.0).sum(axis=1,
                                                                          dtype=np.float64)
    return out.reshape(GRID_ROWS, GRID_COLUMNS, 3)


def _padded(grid: np.ndarray) -> np.ndarray:
    """(R + 2, C + 3, 3): the grid with a row beyond each pole (the row next to it, half
    a turn round: θ -> -θ is φ -> φ + π there) and its columns wrapped, one before and two
    after, so that every 4 x 4 neighbourhood of a cell can be read without a test."""
    C = grid.shape[1]
    rows = np.concatenate([np.roll(grid[1:2], C // 2, axis=1), grid,
                           np.roll(grid[-2:-1], C // 2, axis=1)])
    return np.ascontiguousarray(np.concatenate([rows[:, -1:], rows, rows[:, :2]], axis=1))


def _catmull_rom(t: np.ndarray) -> np.ndarray:
    """(n, 4) the Catmull-Rom weights of the four nodes around a point t in [0, 1)."""
    t2, t3 = t * t, t * t * t
    return np.stack([-0.5 * t3 + t2 - 0.5 * t, 1.5 * t3 - 2.5 * t2 + 1.0,
                     -1.5 * t3 + 2.0 * t2 + 0.5 * t, 0.5 * t3 - 0.5 * t2], axis=-1)


def _bicubic(padded: np.ndarray, m: np.ndarray) -> np.ndarray:
    """The grid (padded by _padded) at map-space unit normals m (n, 3), Catmull-Rom in θ
    and φ: E without the bright cells is smooth, and a cubic's error falls as the
    fourth power of the spacing (a third of the bilinear one's at this grid)."""
    R, C = padded.shape[0] - 2, padded.shape[1] - 3
    theta = np.arccos(np.clip(m[:, 2], -1.0, 1.0))
    phi = np.arctan2(m[:, 1], m[:, 0]) % (2 * np.pi)
    y = theta / np.pi * (R - 1)
    x = phi / (2 * np.pi) * C
    y0 = np.minimum(y.astype(np.int64), R - 2)
    x0 = x.astype(np.int64)
    wy, wx = _catmull_rom(y - y0), _catmull_rom(x - x0)
    x0 = x0 % C
    out = np.zeros((m.shape[0], 3))
    for a in range(4):
        for b in range(4):
            out += (wy[:, a] * wx[:, b])[:, None] * padded[y0 + a, x0 + b]
    return out


def _turn_to_map(environment, vectors: np.ndarray) -> np.ndarray:
    """World-space vectors (..., 3) turned as Environment.to_map turns directions (a
    rotation: lengths kept)."""
    flat = vectors.reshape(-1, 3)
    length = np.linalg.norm(flat, axis=1, keepdims=True)
    turned = environment.to_map(safe_normalize(flat, fallback=(0.0, 0.0, 0.0))) * length
    return turned.reshape(vectors.shape)
