"""Handing the memory a finished render freed back to the system.

A render allocates and frees many arrays of a few MB. glibc's allocator keeps freed
memory in its heaps for reuse instead of returning it, so a Blender process that has
rendered holds on to 60-70 MB more than it uses, and how much varies from render to
render with the heaps' fragmentation (glossy.blend, 100 F12 renders on a fresh clone:
private memory 246-285 MiB and +13 MiB over the run; trimmed after each render in the
same way, 197-227 MiB and no growth). malloc_trim returns the free pages of every heap; elsewhere this does nothing.
"""
from __future__ import annotations

import ctypes
import sys


def release_freed_memory() -> None:
    """Return freed heap memory to the system (glibc only; a no-op elsewhere)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):       # not glibc (musl has no malloc_trim)
        return
    trim(0)
