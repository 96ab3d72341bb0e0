"""The region sampler against `mis` and `pixel` at equal samples, across M; prints a table.

    .venv/bin/python benchmarks/regions.py [--samples 16] [--resolution 160x120]
        [--regions 16 64 256 1024 4096] [--map-res 64] [--seeds 3] [--scenes ...]

For every sample scene the reference is the cached high-sample Cycles render of
compare_cycles.py. Each configuration renders with several seeds; the table gives the
median relMSE (a sun makes single-seed errors heavy-tailed), its ratio to `mis`'s median,
the render time, the precompute time (tessellation + convolution maps, cache off) and the
memory the plan holds while rendering.
"""
from __future__ import annotations

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from compare_cycles import benchmark_parser, median_over_seeds, print_table, sample_scene  # noqa: E402


def parse_args():
    p = benchmark_parser(__doc__)
    p.add_argument("--regions", nargs="+", type=int, default=[16, 64, 256, 1024, 4096])
    p.add_argument("--map-res", type=int, default=64)
    p.add_argument("--light-samples", type=int, default=1,
                   help="1 as in the committed table (the renderer's default is now 2)")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--no-pixel", action="store_true", help="skip the (slow) pixel strategy")
    return p.parse_args()


def run(scene, ref, seeds: int, **settings):
    """Median relMSE over seeds, median render time, and the first renderer's report."""
    err, seconds, runs = median_over_seeds(scene, ref, seeds, **settings)
    r = runs[0].renderer
    first = dict(build=runs[0].build_seconds,
                 precompute=sum(r.plan.log.timings.get(k, 0.0) for k in ("tessellation", "convolution_maps")),
                 mbytes=r.plan.precompute.get("bytes", 0) / 2 ** 20)
    return err, seconds, first


def main() -> int:
    args = parse_args()
    w, h = args.resolution
    rows = []
    for name in args.scenes:
        scene, ref = sample_scene(name, (w, h), args.reference_samples)
        common = dict(samples=args.samples, light_samples=args.light_samples)
        base, t_mis, _ = run(scene, ref, args.seeds, strategy="mis", **common)
        rows.append((name, "mis", "", base, 1.0, t_mis, 0.0, 0.0))
        if not args.no_pixel:
            e, t, _ = run(scene, ref, 1, strategy="pixel", **common)
            rows.append((name, "pixel", "", e, e / base, t, 0.0, 0.0))
        for m in args.regions:
            e, t, info = run(scene, ref, args.seeds, strategy="regions", regions=m,
                             map_res=args.map_res, **common)
            rows.append((name, "regions", m, e, e / base, t, info["precompute"], info["mbytes"]))
            print(f"  {name} M={m}: relMSE {e:.3e} ({e / base:.2f} x mis)", file=sys.stderr)
    print(f"\nresolution {w}x{h}, {args.samples} spp, light samples {args.light_samples}, "
          f"map {2 * args.map_res}x{args.map_res}, median of {args.seeds} seeds "
          f"(pixel: 1), reference Cycles {args.reference_samples} spp, {os.cpu_count()} cores\n")
    print_table(["scene", "strategy", "M", "relMSE", "/ mis", "render s", "precompute s",
                 "plan MiB"],
                [(name, strategy, m, f"{e:.3e}", f"{ratio:.2f}", f"{t:.2f}", f"{pre:.2f}",
                  f"{mb:.1f}") for name, strategy, m, e, ratio, t, pre, mb in rows])
    return 0


if __name__ == "__main__":
    sys.exit(main())
