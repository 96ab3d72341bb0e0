"""Compiled inner loops: numba's `njit`, when numba can be loaded, and the switch that
says whether the NumPy code or the compiled kernels run.

Why a JIT at all: after the NumPy-level speed-ups, a camera sample still cost 4-5 µs of
CPU in `mis`, of which Embree took under 10 %; the rest was dozens of whole-array passes
(benchmarks/README.md, "Compiled kernels"). A kernel does each point's work in one pass,
in registers, and releases Python's lock, so that two render threads run side by side.

Every kernel has a NumPy twin, which stays the reference (the tests compare the two) and
the fallback: `TESSERA_JIT=0` in the environment, or a numba that cannot be imported,
renders with NumPy alone, as fast as before the kernels. Compiled code is cached on disk
beside the modules (numba's `cache=True`), so a process compiles a kernel only once per
machine and version.
"""
from __future__ import annotations

import os

try:
    if os.environ.get("TESSERA_JIT", "1").strip().lower() in ("0", "off", "false", "no"):
        raise ImportError("turned off by TESSERA_JIT")
    import numba as _numba
except Exception as exc:     # a broken wheel must not break rendering
    _numba = None
    UNAVAILABLE = f"{type(exc).__name__}: {exc}"
else:
    UNAVAILABLE = ""

enabled = _numba is not None


def kernel(function=None, *, inline: bool = False):
    """Compile `function` (no Python objects inside, only arrays and numbers), without
    Python's lock, cached on disk; NumPy's rules for division by zero (inf and NaN, no
    exceptions). `inline`: a helper that is pasted into its callers (a call that passes
    a dozen arrays costs more than the arithmetic). Without numba the function is
    returned unchanged: it is then only ever called by the tests that compare it with
    its NumPy twin."""
    if function is None:
        return lambda f: kernel(f, inline=inline)
    if _numba is None:
        return function
    return _numba.njit(cache=True, nogil=True, error_model="numpy",
                       inline="always" if inline else "never")(function)

