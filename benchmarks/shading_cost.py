"""Cost per camera sample: camera samples per second and CPU microseconds per camera sample
of the render stage, for each strategy, scene and thread count.

    .venv/bin/python benchmarks/shading_cost.py [--scenes glossy diffuse ...]
        [--strategies regions mis] [--threads 1 2] [--samples 2] [--repeats 3]
        [--resolution 640x480] [--blends DIR] [--blas-threads 1] [--light-samples 0]

The plan (BVH, tessellation, maps, visibility pass) is built once per scene and strategy
and not timed; only `Renderer.render()` is, `--repeats` times, the thread counts taking
turns so that the machine's drift spreads over all of them. The table gives medians:
camera samples over wall time, process CPU time (all threads) over camera samples, rays
per camera sample, the share of the render's wall time spent inside the tracer's Embree
calls (1 thread only: with 2 the calls overlap each other and the GIL), and the rate
Embree alone would allow at DESIGN.md's measured 3.2 M closest-hit and 4.5 M occlusion
rays/s on 2 cores. Machines are noisy: compare the rows of one run, not runs.

OpenBLAS gets `--blas-threads` threads (OPENBLAS_NUM_THREADS, default 1, set before NumPy
loads; 0 leaves its default, a thread per core): its own threads, in the few matrix
products of a render, otherwise spin on a free core and add CPU time that the renderer's
`threads` do not account for, more of it the quieter the machine.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

EMBREE_CLOSEST_HIT = 3.2e6     # rays/s on 2 cores (DESIGN.md, "Measuring against Cycles")
EMBREE_OCCLUSION = 4.5e6


def parse_args():
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", nargs="+",
                   default=["glossy", "diffuse", "occlusion", "principled", "metal_sun"])
    p.add_argument("--strategies", nargs="+", default=["regions", "mis"])
    p.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    p.add_argument("--samples", type=int, default=2, help="samples per pixel of each render")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--resolution", default="640x480", metavar="WxH")
    p.add_argument("--blends", default=os.path.join(os.path.dirname(HERE), "sample_blends"),
                   help="folder of the sample .blend files")
    p.add_argument("--blas-threads", type=int, default=1,
                   help="OpenBLAS threads (0: its default)")
    p.add_argument("--pixel-tables", nargs="+", default=["on"], choices=["on", "off"],
                   help="regions: one region table per pixel and pass (on), or per sample "
                        "(off); compare with --samples 16 or more (passes of 1 sample share "
                        "nothing)")
    p.add_argument("--light-samples", type=int, default=0,
                   help="light samples per camera sample; 0: the pilot's choice, as renders "
                        "make it (the table says which)")
    return p.parse_args()


class _EmbreeClock:
    """Wall time spent inside a tracer's intersect and occluded calls."""

    def __init__(self, tracer):
        self.seconds = 0.0
        for name in ("intersect", "occluded"):
            setattr(tracer, name, self._timed(getattr(tracer, name)))

    def _timed(self, call):
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return call(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - t0
        return timed


@dataclasses.dataclass
class Run:
    wall: float
    cpu: float
    camera_samples: int
    camera_rays: int
    shadow_rays: int
    embree: float


def measure(renderer, clock: _EmbreeClock) -> Run:
    clock.seconds = 0.0
    w0, c0 = time.perf_counter(), time.process_time()
    result = renderer.render()
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    rays = result.stats.rays
    return Run(wall, cpu, int(result.samples.sum()), int(rays["camera_rays"]),
               int(rays["shadow_rays"]), clock.seconds)


def main() -> int:
    args = parse_args()
    if args.blas_threads > 0:       # before NumPy (and so OpenBLAS) is loaded
        os.environ["OPENBLAS_NUM_THREADS"] = str(args.blas_threads)
    import numpy as np
    import tessera
    from tessera.core.integrator import Renderer
    from tessera.core.plan import plan_render
    from tessera.core.settings import RenderSettings
    from compare_cycles import _resolution, exported_at, print_table

    W, H = _resolution(args.resolution)
    print(f"# shading_cost.py {time.strftime('%Y-%m-%d %H:%M')}, {W}x{H}, {args.samples} spp, "
          f"median of {args.repeats}; tessera {os.path.dirname(tessera.__file__)}, numpy "
          f"{np.__version__}, OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}",
          flush=True)
    rows = []
    for name in args.scenes:
        blend = os.path.join(args.blends, name + ".blend")
        if not os.path.exists(blend):
            print(f"# {name}: no {blend}, skipped", flush=True)
            continue
        scene = exported_at(blend, (W, H))
        variants = [(s, t) for s in args.strategies
                    for t in (args.pixel_tables if s == "regions" else ["on"])]
        for strategy, tables in variants:
            renderers = {}
            for threads in args.threads:
                r = Renderer(plan_render(scene, RenderSettings(
                    samples=args.samples, strategy=strategy, threads=threads,
                    light_samples=args.light_samples, use_pixel_region_tables=tables == "on")))
                renderers[threads] = (r, _EmbreeClock(r.tracer))
            runs = {threads: [] for threads in args.threads}
            for _ in range(args.repeats):
                for threads, (r, clock) in renderers.items():
                    runs[threads].append(measure(r, clock))
            label = strategy if len(args.pixel_tables) == 1 or strategy != "regions" else \
                f"{strategy} (pixel tables {tables})"
            for threads, rs in runs.items():
                n = rs[0].camera_samples
                cam, shadow = rs[0].camera_rays / n, rs[0].shadow_rays / n
                embree_bound = 1.0 / (cam / EMBREE_CLOSEST_HIT + shadow / EMBREE_OCCLUSION)
                share = (f"{100 * statistics.median(x.embree / x.wall for x in rs):.0f} %"
                         if threads == 1 else "")
                rows.append([name, label, renderers[threads][0].strategy.light_samples, threads,
                             f"{statistics.median(n / x.wall for x in rs) / 1e6:.3f}",
                             f"{statistics.median(1e6 * x.cpu / n for x in rs):.1f}",
                             f"{cam + shadow:.2f}", share, f"{embree_bound / 1e6:.2f}"])
                print("# " + " ".join(str(x) for x in rows[-1]), flush=True)
    print(f"# load average at the end {os.getloadavg()[0]:.1f}")
    print_table(["scene", "strategy", "light samples", "threads", "M camera samples/s",
                 "CPU µs / camera sample",
                 "rays / camera sample", "Embree share of wall (1 thread)",
                 "Embree-bound M/s (2 cores)"], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
