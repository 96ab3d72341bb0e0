"""How far converged Tessera renders are from Cycles' on every sample scene; prints a table.

    .venv/bin/python benchmarks/converged_difference.py [--samples 256] [--resolution 160x120]
        [--reference-samples 2048] [--strategy regions]

Uses (and makes, if missing) the Cycles references of compare_cycles.py. The mean relative
difference of 8x8-pixel block means is what the tests bound at 2 % for Diffuse and Glossy;
for Principled it measures the approximation (see README, Matching Cycles).
"""
from __future__ import annotations

import sys

import numpy as np

from compare_cycles import benchmark_parser, print_table, sample_scene


def main() -> int:
    p = benchmark_parser(__doc__, samples=256)
    p.add_argument("--strategy", default="regions")
    args = p.parse_args()
    from tessera.core.integrator import Renderer
    from tessera.core.plan import plan_render
    from tessera.core.settings import RenderSettings
    from tessera.core.metrics import block_means, block_relative_difference
    w, h = args.resolution
    rows = []
    for name in args.scenes:
        scene, ref = sample_scene(name, (w, h), args.reference_samples)
        img = Renderer(plan_render(scene, RenderSettings(samples=args.samples, strategy=args.strategy,
                                             seed=7))).render().rgba
        a, b = block_means(img), block_means(ref)
        signed = float(np.mean(a - b) / np.mean(b))
        rows.append((name, block_relative_difference(img, ref), signed))
    print(f"\nTessera {args.strategy} {args.samples} spp vs Cycles {args.reference_samples} spp, {w}x{h}\n")
    print_table(["scene", "mean relative difference of 8x8 block means", "mean signed difference"],
                [(name, f"{100 * d:.2f} %", f"{100 * s:+.2f} %") for name, d, s in rows])
    return 0


if __name__ == "__main__":
    sys.exit(main())
