"""Compile and cache every kernel of core/jit.py, then write the marker that lets renders
use them. Run in a process of its own, at low priority, by jit.start_background_compile
(after a render, which never waits for it), and by `tessera compile-kernels`:

    python core/jit_warmup.py [PACKAGE [LOCK_FILE [SYS_PATH_ENTRY ...]]]

PACKAGE is the name the caller imported core/ by (tessera.core; inside Blender e.g.
bl_ext.user_default.tessera.core): numba's cached code names its module, so it must be
compiled under the name that will load it.

Each kernel is reached through the same wrapper a render calls, on a few points, so that
numba compiles (and caches) exactly the argument types a render passes.
"""
from __future__ import annotations

import importlib
import importlib.machinery
import importlib.util
import os
import sys


def compile_all() -> str:
    """Compile every kernel in this process and write the marker; returns its path."""
    import numpy as np

    from . import brdf, jit, sobol
    from .environment import Environment
    from .irradiance import Irradiance
    from .procedural import NoiseTexture, VoronoiTexture
    from .scene import DIFFUSE, GLOSSY, PRINCIPLED, World

    if jit.UNAVAILABLE:
        raise RuntimeError(f"numba cannot be used: {jit.UNAVAILABLE}")
    saved, jit.enabled = jit.enabled, True
    try:
        rng = np.random.default_rng(0)
        n, k = 6, 2
        params = brdf.SurfaceParams(kind=np.array([DIFFUSE, GLOSSY, PRINCIPLED] * 2),
                                    base_color=rng.random((n, 3)), roughness=rng.random(n),
                                    metallic=rng.random(n), ior=np.full(n, 1.5)).expand()
        normals = np.tile([[0.0, 0.0, 1.0]], (n, 1))[:, None, :]
        for unbent in (None, normals + 0.1):
            lobes = brdf.prepare(params, normals, normals, unbent)
            brdf.eval_pdf_prepared(lobes, rng.normal(size=(n, k, 3)))
            brdf.sample_prepared(lobes, rng.random((n, k, 3)))
        env = Environment(World(color=np.zeros(3, np.float32),
                                image=rng.random((8, 16, 3)).astype(np.float32), strength=1.0))
        env.radiance(rng.normal(size=(n, 3)))
        wi, _ = env.sampler.sample(rng.random((n, 2)))
        env.sampler.pdf(wi)
        env.radiance_and_pdf(wi, env.sampler)
        env.sample_and_radiance(env.sampler, rng.random((n, k, 2)))
        Irradiance(env)(rng.normal(size=(n, 3)))
        keys = sobol.pixel_keys(1, np.arange(n))
        sobol.pattern(keys, np.arange(n), 0, 4)
        _regions(env, params, normals[:, 0], rng)
        _light_samples(rng, n, k)
        _visibility_rays(rng, n)
        _film(rng, k)
        NoiseTexture().lookup(rng.random((n, 3)))
        VoronoiTexture().lookup(rng.random((n, 3)))
    finally:
        jit.enabled = saved
    marker = jit.marker_path()
    os.makedirs(os.path.dirname(marker), exist_ok=True)
    with open(marker + ".tmp", "w") as fh:
        fh.write("compiled\n")
    os.replace(marker + ".tmp", marker)
    return marker


def _regions(env, params, normals, rng) -> None:
    """The region sampler's kernels (table, sampling, density, point location)."""
    import numpy as np

    from .precompute_cache import PrecomputeCache
    from .region_plan import build_region_plan
    from .region_sampler import RegionTechnique
    from .scene import GLOSSY, Materials
    from .shading import ShadingPoints

    n = len(normals)
    materials = Materials.from_list([dict(kind=GLOSSY, roughness=0.5)])
    plan = build_region_plan(env, materials, np.zeros(1, np.int64), 16, 8,
                             PrecomputeCache(enabled=False))
    points = ShadingPoints(np.zeros((n, 3)), normals, normals, normals, params, np.arange(n))
    for split in (True, False):
        technique = RegionTechnique(plan, horizon_split=split)
        technique.prepare(points)
        samples = technique.sample(points, rng.random((n, 2, 2)))
        technique.pdf(points, samples.wi)


def _film(rng, k: int) -> None:
    """The film's accumulation, with the arrays the integrator passes."""
    import numpy as np

    from .film import Film
    film = Film(2, 3, (slice(0, 2), slice(0, 3)))
    rows, cols = np.nonzero(np.ones((2, 3), bool))
    film.add(rows, cols, *(rng.random((6, k, 3)) for _ in range(3)), rng.random((6, k)))


def _light_samples(rng, n: int, k: int) -> None:
    """The MIS combination and the shadow rays' kernels, with the arrays a render passes."""
    import numpy as np

    from . import light_samples_compiled as ls
    f, radiance = rng.random((n * k, 3)), rng.random((n * k, 3)).astype(np.float32)
    out = np.empty((n * k, 3))
    for power in (False, True):
        ls.contribution_kernel(f, radiance, rng.random((2, n * k)), 0, power, out)
    wi = rng.normal(size=(n, k, 3))
    origins, dirs = np.empty((n * k, 3), np.float32), np.empty((n * k, 3), np.float32)
    index = np.empty(n * k, np.int64)
    m = ls.shadow_rays_kernel(rng.random((n, 3)), rng.normal(size=(n, 3)), rng.random(n), wi,
                              out.reshape(n, k, 3), origins, dirs, index)
    ls.add_light_kernel(np.zeros((n, 3)), out.reshape(n, k, 3), index[:m],
                        np.zeros(m, bool), rng.random(n) < 0.5, np.zeros((n, 3)))


def _visibility_rays(rng, n: int) -> None:
    """The visibility pre-pass's rays, cast from a few points above one triangle."""
    import numpy as np

    from . import visibility_prepass as vp
    from .tracing import Tracer
    tracer = Tracer(np.array([[[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]]]))
    normal = rng.normal(size=(n, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    vp._cast(tracer, vp._Points(rng.random((n, 3)), normal, np.ones(n)), 0, 4, 8)


def _main(argv: list[str]) -> int:
    name = argv[0] if argv else "tessera.core"
    lock = argv[1] if len(argv) > 1 else None
    sys.path[:0] = [p for p in argv[2:] if p not in sys.path]   # the caller's packages
    # whatever else runs has the cores first: Linux's idle class, else the lowest nice
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        if hasattr(os, "nice"):
            os.nice(19)
    try:
        _import_core_as(name)
        print(importlib.import_module(f"{name}.jit_warmup").compile_all())
        return 0
    finally:
        if lock:
            try:
                os.remove(lock)
            except OSError:
                pass


def _import_core_as(name: str) -> None:
    """Import this folder as the package `name`, its parents as empty packages (core/
    imports nothing outside itself; the parents' own code, e.g. Blender's, is not run)."""
    here = os.path.dirname(os.path.abspath(__file__))
    parts = name.split(".")
    for i in range(1, len(parts)):
        parent = ".".join(parts[:i])
        if parent not in sys.modules:
            module = importlib.util.module_from_spec(
                importlib.machinery.ModuleSpec(parent, None, is_package=True))
            module.__path__ = []
            sys.modules[parent] = module
    spec = importlib.util.spec_from_file_location(name, os.path.join(here, "__init__.py"),
                                                  submodule_search_locations=[here])
    package = importlib.util.module_from_spec(spec)
    sys.modules[name] = package
    spec.loader.exec_module(package)

if __name__ == "__main__":
    # inside a Blender binary (`blender -b --python jit_warmup.py -- ARGS`) the script's
    # arguments follow "--"
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    sys.exit(_main(args))
