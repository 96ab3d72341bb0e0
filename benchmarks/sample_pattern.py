"""Owen-scrambled Sobol' camera samples against independent random numbers; prints a table.

    .venv/bin/python benchmarks/sample_pattern.py [--counts 4 16 64] [--seeds 3]
        [--strategies mis regions] [--resolution 160x120] [--scenes ...]

For every sample scene, strategy and sample count: the median relMSE over seeds (against
the cached high-sample Cycles render of compare_cycles.py) with each pattern, their
ratio, and the render times side by side (the pattern's own cost).
"""
from __future__ import annotations

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from compare_cycles import benchmark_parser, median_over_seeds, print_table, sample_scene  # noqa: E402


def parse_args():
    p = benchmark_parser(__doc__, reference_samples=4096)   # --samples is unused here
    p.add_argument("--counts", nargs="+", type=int, default=[4, 16, 64],
                   help="samples per pixel to compare at")
    p.add_argument("--strategies", nargs="+", default=["mis", "regions"])
    p.add_argument("--seeds", type=int, default=3)
    return p.parse_args()


def main() -> int:
    args = parse_args()
    w, h = args.resolution
    rows = []
    for name in args.scenes:
        scene, ref = sample_scene(name, (w, h), args.reference_samples)
        for strategy in args.strategies:
            for spp in args.counts:
                out = {}
                for pattern in ("random", "sobol"):
                    out[pattern] = median_over_seeds(
                        scene, ref, args.seeds, samples=spp, strategy=strategy,
                        sample_pattern=pattern, use_precompute_cache=True)[:2]
                (er, tr), (es, ts) = out["random"], out["sobol"]
                rows.append((name, strategy, spp, er, es, es / er, tr, ts))
                print(f"  {name} {strategy} {spp} spp: sobol/random relMSE {es / er:.2f}",
                      file=sys.stderr)
    print(f"\nresolution {w}x{h}, median of {args.seeds} seeds, reference Cycles "
          f"{args.reference_samples} spp, {os.cpu_count()} cores\n")
    print_table(["scene", "strategy", "spp", "relMSE random", "relMSE sobol", "sobol / random",
                 "render s random", "render s sobol"],
                [(name, strategy, spp, f"{er:.3e}", f"{es:.3e}", f"{ratio:.2f}", f"{tr:.2f}",
                  f"{ts:.2f}") for name, strategy, spp, er, es, ratio, tr, ts in rows])
    return 0


if __name__ == "__main__":
    sys.exit(main())
