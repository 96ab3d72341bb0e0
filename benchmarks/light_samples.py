"""Light samples per camera sample and the MIS heuristic, at an equal number of directions.

    .venv/bin/python benchmarks/light_samples.py [--directions 16] [--light-samples 1 2 4 8]
        [--heuristics power balance] [--strategy regions] [--seeds 3] [--scenes ...]

Every configuration draws the same number of directions per pixel per technique
(camera samples x light samples = --directions): more light samples share one camera
ray and one per-point setup (the region weights, the visibility query) among more
shadow rays, fewer camera samples resolve less of the pixel. The table gives the median
relMSE over seeds, the render time and the efficiency (relMSE x time) relative to the
first configuration, which is what an unbiased estimator's relMSE at equal time is
relative to it. Each render is timed right after the first configuration's render of the
same seed, so the machine's drift cancels in the ratios. Settings not varied are the
defaults (the visibility cache included: the occlusion scene keeps it, the others drop
it). The reference is compare_cycles.py's cached high-sample Cycles render.
"""
from __future__ import annotations

import os
import statistics
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from compare_cycles import benchmark_parser, measured_render, print_table, sample_scene  # noqa: E402


def parse_args():
    p = benchmark_parser(__doc__)
    p.add_argument("--directions", type=int, default=16,
                   help="camera samples x light samples, the same for every configuration")
    p.add_argument("--light-samples", nargs="+", type=int, default=[1, 2, 4, 8])
    p.add_argument("--heuristics", nargs="+", default=["power", "balance"])
    p.add_argument("--strategy", default="regions")
    p.add_argument("--seeds", type=int, default=3)
    return p.parse_args()


def render(scene, ref, seed: int, **settings):
    """(relMSE, render seconds) of one render; the precomputation is not timed."""
    m = measured_render(scene, ref, seed, **settings)
    return m.relmse, m.seconds


def main() -> int:
    args = parse_args()
    configs = [(h, k) for h in args.heuristics for k in args.light_samples
               if args.directions % k == 0]
    rows = []
    for name in args.scenes:
        scene, ref = sample_scene(name, args.resolution, args.reference_samples)

        def settings(heuristic, k):
            return dict(strategy=args.strategy, samples=args.directions // k, light_samples=k,
                        mis_heuristic=heuristic)
        results = {c: [] for c in configs}
        for seed in range(1, args.seeds + 1):
            first = render(scene, ref, seed, **settings(*configs[0]))
            results[configs[0]].append((*first, first[1]))
            for c in configs[1:]:
                paired = render(scene, ref, seed, **settings(*configs[0]))[1]
                results[c].append((*render(scene, ref, seed, **settings(*c)), paired))
        base_err = statistics.median(r[0] for r in results[configs[0]])
        for (heuristic, k), runs in results.items():
            err = statistics.median(r[0] for r in runs)
            seconds = statistics.median(r[1] for r in runs)
            efficiency = statistics.median(r[0] * r[1] / (base_err * r[2]) for r in runs)
            rows.append([name, heuristic, str(k), str(args.directions // k), f"{err:.3e}",
                         f"{err / base_err:.2f}", f"{seconds:.2f}", f"{efficiency:.2f}"])
            print(" | ".join(rows[-1]), file=sys.stderr, flush=True)
    w, h = args.resolution
    print(f"\n{args.strategy}, {w}x{h}, {args.directions} directions per technique per pixel, "
          f"median of {args.seeds} seeds, reference Cycles {args.reference_samples} spp, "
          f"{os.cpu_count()} cores\n")
    print_table(["scene", "heuristic", "light samples", "camera samples", "relMSE",
                 "/ first", "render s", "eq. time / first (efficiency)"], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
