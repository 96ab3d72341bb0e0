"""glibc's heaps during and after a render: freed arrays kept for reuse while it runs, and
handed back to the system when it is done.

During a render (`keep_freed_memory`): every tile allocates and frees arrays of a few MB.
glibc maps each one fresh from the system and unmaps it when freed, or trims its heap
as soon as the top is free, so the next tile's arrays fault their pages in again. With
two render threads that cost metal_sun.blend (640×480, `mis`) 0.3-0.6 s of system time
per 2.2 s render, and 7x the page faults of one thread (each thread has its own heap);
keeping freed memory in the heaps cut them 4x and the system time to 0.02-0.15 s
(benchmarks/README.md, "Page faults"). The memory a render peaks at is the same: it is
only not returned between tiles.

After a render (`release_freed_memory`): a Blender process that has rendered would hold
on to 60-70 MB more than it uses, and how much would vary from render to render with the
heaps' fragmentation (glossy.blend, 100 F12 renders on a fresh clone: private memory
246-285 MiB and +13 MiB over the run; trimmed after each render in the same way, 197-227
MiB and no growth). malloc_trim returns the free pages of every heap; between renders a
heap keeps at most 64 MiB free at its top, the limit glibc's own adaptive thresholds
reach after freeing one 32 MiB array (once set, they no longer adapt).

Elsewhere than glibc (macOS, Windows, musl, or a Blender built with jemalloc, which
replaces malloc) both do nothing.
"""
from __future__ import annotations

import ctypes
import functools
import sys
import threading

# mallopt's parameters (malloc.h)
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
# during a render: arrays up to 32 MiB (glibc's largest mmap threshold on 64 bits) come
# from the heaps, and a heap is trimmed only past 1 GiB free at its top
RENDER_MMAP_THRESHOLD = 32 << 20
RENDER_TRIM_THRESHOLD = 1 << 30
# after a render: what glibc's adaptive trim threshold becomes beside that mmap threshold
IDLE_TRIM_THRESHOLD = 2 * RENDER_MMAP_THRESHOLD

_lock = threading.Lock()
_keeping = False


@functools.cache
def _glibc():
    """The process's C library if it is glibc (has mallopt and malloc_trim), else None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None)
        libc.mallopt, libc.malloc_trim      # noqa: B018 -- musl lacks malloc_trim
    except (OSError, AttributeError):
        return None
    return libc


def keep_freed_memory() -> bool:
    """Keep freed arrays in glibc's heaps for reuse until release_freed_memory (called at
    the start of a render's build and of its passes; once is enough). True if set."""
    global _keeping
    with _lock:
        if _keeping:
            return True
        libc = _glibc()
        if libc is None:
            return False
        # the mmap threshold first: setting the trim threshold alone turns glibc's
        # dynamic mmap threshold off at 128 kB, and every array is mapped afresh
        # (measured: 3x the page faults of the defaults)
        _keeping = bool(libc.mallopt(M_MMAP_THRESHOLD, RENDER_MMAP_THRESHOLD)
                        and libc.mallopt(M_TRIM_THRESHOLD, RENDER_TRIM_THRESHOLD))
        return _keeping


def release_freed_memory() -> None:
    """Return freed heap memory to the system, and let the heaps trim themselves again
    (glibc only; a no-op elsewhere)."""
    global _keeping
    libc = _glibc()
    if libc is None:
        return
    with _lock:
        if _keeping:
            libc.mallopt(M_TRIM_THRESHOLD, IDLE_TRIM_THRESHOLD)
            _keeping = False
        libc.malloc_trim(0)
