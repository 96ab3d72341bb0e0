"""How much memory a render will take, known before it starts, so that one too large for
the machine is refused up front with the size it needs instead of failing half way.

Figures measured with tracemalloc (2026-12-18, 640x480 sample scenes): the film and the
result images hold 200 bytes per pixel; a batch in flight holds at most 1.8 kB per camera
sample (mis; the regions 0.6-1.3 kB) plus its region-table chunk (core/camera_samples.py
caps it near 2 M entries, under 128 MB).
"""
from __future__ import annotations

import os
from typing import Optional

FILM_BYTES_PER_PIXEL = 200
BATCH_BYTES_PER_CAMERA_SAMPLE = 2048
REGION_CHUNK_BYTES = 128 << 20


class RenderTooLarge(ValueError):
    """A render whose buffers would not fit in this machine's memory."""


def render_bytes(width: int, height: int, tile_size: int, pass_samples: int,
                 threads: int) -> dict:
    """Bytes a render needs: its image buffers and its threads' batches."""
    film = width * height * FILM_BYTES_PER_PIXEL
    tile_pixels = min(tile_size, width) * min(tile_size, height)
    batches = threads * (tile_pixels * pass_samples * BATCH_BYTES_PER_CAMERA_SAMPLE
                         + REGION_CHUNK_BYTES)
    return {"film": film, "batches": batches, "total": film + batches}


def available_bytes() -> Optional[int]:
    """Memory available to a new allocation (Linux: MemAvailable; elsewhere the physical
    memory), or None where the system does not say."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        return None


def _gb(n: float) -> str:
    return f"{n / 1e9:.1f} GB"


def check_fits(width: int, height: int, tile_size: int, pass_samples: int, threads: int,
               available: Optional[int] = None) -> dict:
    """render_bytes(...), or RenderTooLarge when the total exceeds what is available."""
    need = render_bytes(width, height, tile_size, pass_samples, threads)
    free = available_bytes() if available is None else available
    if free is not None and need["total"] > free:
        raise RenderTooLarge(
            f"a {width}x{height} render needs about {_gb(need['total'])} of memory (image "
            f"buffers {_gb(need['film'])}, {threads} threads' batches of {tile_size} px tiles "
            f"{_gb(need['batches'])}) and {_gb(free)} is available: lower the resolution "
            "or the tile size")
    return need
