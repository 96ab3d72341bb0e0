"""Compiled inner loops: numba's `njit` when numba can be loaded, and the switch that
says whether the NumPy code or the compiled kernels run.

Why a JIT at all: after the NumPy-level speed-ups, a camera sample still cost 4-5 µs of
CPU in `mis`, of which Embree took under 10 %; the rest was dozens of whole-array passes
(benchmarks/README.md, "Compiled kernels"). A kernel does each point's work in one pass,
in registers, and releases Python's lock, so that two render threads run side by side.

Every kernel has a NumPy twin, which stays the reference (tests/test_compiled.py holds
the two together) and the fallback. Compiling the kernels takes several seconds, once
per machine and version: numba caches them on disk beside the modules (`cache=True`). A
render never waits for that. Until a cache is complete (its marker file is written), a
process renders with NumPy, and when that render is done it has the kernels compiled
by a separate, low-priority process (core/jit_warmup.py); a later render, in this
process or another, then uses them. Registering the extension in Blender starts the
compile too, so that the first F12 usually finds them ready. `TESSERA_JIT=0` in the environment turns the kernels off.
"""
from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import threading
import time


def _import_numba():
    """numba, imported with scipy hidden unless something loaded it already: numba
    imports scipy only to check its version, and registering the extension must not load
    scipy (a bad scipy wheel must not break it; core/plan.py imports it where it is used)."""
    hide = "scipy" not in sys.modules
    if hide:
        sys.modules["scipy"] = None          # `import scipy` then raises ImportError
    try:
        import numba
    finally:
        if hide and sys.modules.get("scipy", 0) is None:
            del sys.modules["scipy"]
    return numba


try:
    if os.environ.get("TESSERA_JIT", "1").strip().lower() in ("0", "off", "false", "no"):
        raise ImportError("turned off by TESSERA_JIT=0")
    _numba = _import_numba()
except Exception as exc:     # a broken wheel must not break rendering
    _numba = None
    UNAVAILABLE = f"{type(exc).__name__}: {exc}"
else:
    UNAVAILABLE = ""

HERE = os.path.dirname(os.path.abspath(__file__))
# the modules whose kernels the marker vouches for (any change to them recompiles)
KERNEL_MODULES = ("jit.py", "jit_warmup.py", "frames_compiled.py", "brdf_compiled.py",
                  "environment_compiled.py", "sobol_compiled.py", "tessellation_compiled.py",
                  "region_sampler_compiled.py", "light_samples_compiled.py",
                  "convolution_maps_compiled.py", "visibility_prepass_compiled.py",
                  "irradiance_compiled.py", "noise_compiled.py",
                  "voronoi_compiled.py", "film_compiled.py")
WARMUP_STALE_SECONDS = 600      # a warm-up lock older than this is from a process that died

# whether the wrappers call the kernels; True only once the compiled code is cached (or
# while core/jit_warmup.py compiles it, or a test compares the two paths)
enabled = False
_spawned = False
_blocked = ""                   # why no background compile could start, if one could not
_lock = threading.Lock()


def kernel(function=None, *, inline: bool = False):
    """Compile `function` (no Python objects inside, only arrays and numbers), without
    Python's lock, cached on disk; NumPy's rules for division by zero (inf and NaN, no
    exceptions). `inline`: a small helper pasted into its callers by numba (LLVM does not
    inline across numba functions, and a call costs more than a few multiplications).
    Without numba the function is returned unchanged, as plain Python: only the tests
    that compare it with its NumPy twin ever call it then."""
    if function is None:
        return lambda f: kernel(f, inline=inline)
    if _numba is None:
        return function
    return _numba.njit(cache=True, nogil=True, error_model="numpy",
                       inline="always" if inline else "never")(function)


def cache_folder() -> str:
    """Where numba caches the kernels (NUMBA_CACHE_DIR, else __pycache__ beside them),
    and so where the marker goes."""
    return os.environ.get("NUMBA_CACHE_DIR") or os.path.join(HERE, "__pycache__")


def marker_path() -> str:
    digest = hashlib.sha256(getattr(_numba, "__version__", "").encode())
    for name in KERNEL_MODULES:
        with open(os.path.join(HERE, name), "rb") as fh:
            digest.update(fh.read())
    return os.path.join(cache_folder(), f"tessera-kernels-{digest.hexdigest()[:16]}.ready")


def compiled() -> bool:
    """Whether every kernel is compiled and cached (its marker is there)."""
    return _numba is not None and os.path.exists(marker_path())


def status() -> str:
    """One line for the build log: whether this process shades with the kernels."""
    if _numba is None:
        return f"compiled kernels unavailable ({UNAVAILABLE}): shading with NumPy"
    if enabled:
        return "compiled kernels (numba, cached)"
    if _blocked:
        return f"compiled kernels not cached, and cannot be ({_blocked}): shading with NumPy"
    return ("compiled kernels not cached yet: shading with NumPy; a background process "
            "compiles them after this render, for the next one")


def prepare_render() -> bool:
    """Called before a render: turn the kernels on if their compiled code is cached.
    Returns whether they are on."""
    global enabled
    if _numba is not None and not enabled and compiled():
        enabled = True
    return enabled


def after_render() -> None:
    """Called when a render has written its image: if the kernels are not cached yet,
    start compiling them now, for the next render. Not before or during the render:
    on two cores a compiler beside it slowed a first render by a third (benchmarks/
    README.md, "Compiled kernels")."""
    if _numba is not None and not enabled and not compiled():
        start_background_compile()


def start_background_compile() -> bool:
    """Start core/jit_warmup.py in a separate low-priority process, unless one is at work
    (its lock file is fresh) or this process started one already. True if started."""
    global _spawned, _blocked
    with _lock:
        if _numba is None or _spawned:
            return False
        folder = cache_folder()
        lock = marker_path() + ".lock"
        try:
            os.makedirs(folder, exist_ok=True)
            if os.path.exists(lock) and time.time() - os.path.getmtime(lock) < WARMUP_STALE_SECONDS:
                return False
            with open(lock, "w") as fh:
                fh.write(str(os.getpid()))
        except OSError as exc:  # no writable cache folder: numba could not cache either
            _blocked = f"{folder} is not writable: {exc.strerror}; set NUMBA_CACHE_DIR"
            return False
        _spawned = True
        script = os.path.join(HERE, "jit_warmup.py")
        args = [__name__.rpartition(".")[0], lock, *(p for p in sys.path if p and os.path.isdir(p))]
        if os.path.basename(sys.executable).lower().startswith("blender"):
            # a Blender whose sys.executable is itself: its Python runs the script
            command = [sys.executable, "-b", "--factory-startup", "--python", script, "--", *args]
        else:
            command = [sys.executable, script, *args]
        kwargs = {}
        if os.name == "nt":
            kwargs["creationflags"] = (subprocess.CREATE_NO_WINDOW
                                       | subprocess.BELOW_NORMAL_PRIORITY_CLASS)
        else:
            kwargs["start_new_session"] = True
        try:
            subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, **kwargs)
        except OSError as exc:
            _remove(lock)
            _blocked = f"the compiler process could not start: {exc.strerror}"
            return False
        return True


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass
