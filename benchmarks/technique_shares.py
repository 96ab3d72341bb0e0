"""How many directions each technique of a strategy should draw: the light samples
split unevenly between techniques (Strategy.shares), at equal render time.

    .venv/bin/python benchmarks/technique_shares.py [--scenes window_room clutter ...]
        [--seconds 8] [--resolution 640x480] [--threads 2] [--plot PATH]

Each scene renders with the strategy and light samples its `auto` pilot picks, once per
split of those light samples between the techniques (the first share is the first
technique's: regions' region sampler, mis' environment sampling), with a time limit of
--seconds for the render call (the plan is built once per scene and not timed), twice,
with seeds 1 and 2. The variance of the image is taken from the two renders' difference
(benchmarks/light_sample_count.py's measure: relMSE's normalisation, no reference
needed, since every split is unbiased). At equal time, variance ÷ the even split's is
the relMSE ratio a user would see; the camera samples each render reached are listed
beside it.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

# per strategy, the splits tried: each technique's share of the light samples
SPLITS = {
    "regions": [(1, 1, 1), (1, 0.5, 0.5), (1, 0.25, 0.25), (1, 0.5, 0.25), (1, 0.25, 0.5),
                (0.5, 1, 1)],
    "mis": [(1, 1), (1, 0.5), (0.5, 1), (1, 0.25), (0.25, 1)],
}


def parse_args():
    from compare_cycles import _resolution
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", nargs="+", default=["window_room", "clutter", "character",
                                                    "metal_sun"])
    p.add_argument("--seconds", type=float, default=8.0, help="render time per render")
    p.add_argument("--resolution", type=_resolution, default=(640, 480), metavar="WxH")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--blends", default=os.path.join(os.path.dirname(HERE), "sample_blends"))
    p.add_argument("--plot", default=None, help="variance ratio per split (PNG)")
    return p.parse_args()


def main() -> int:
    args = parse_args()
    import numpy as np
    from tessera.core.integrator import Renderer
    from tessera.core.plan import plan_render
    from tessera.core.settings import RenderSettings
    from compare_cycles import exported_at, print_table
    from light_sample_count import two_seed_variance
    W, H = args.resolution
    print(f"# technique_shares.py {time.strftime('%Y-%m-%d %H:%M')}, {W}x{H}, "
          f"{args.seconds:g} s renders, {args.threads} threads, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f}", flush=True)
    rows, bars = [], {}
    for name in args.scenes:
        scene = exported_at(os.path.join(args.blends, name + ".blend"), (W, H))
        settings = RenderSettings(seed=1, samples=0, time_limit=args.seconds,
                                  threads=args.threads)
        plan = plan_render(scene, settings)
        strategy = plan.strategy
        techniques = [getattr(t, "name", type(t).__name__) for t in strategy.techniques]
        even = None
        for split in SPLITS[strategy.name]:
            strategy.shares = split
            images, samples = [], []
            for seed in (1, 2):
                plan.settings = dataclasses.replace(settings, seed=seed)
                result = Renderer(plan).render()
                images.append(result.rgba[..., :3].astype(np.float64))
                samples.append(result.stats.samples_per_pixel["mean"])
            variance = two_seed_variance(*images)
            even = variance if even is None else even
            counts = strategy.counts()
            bars.setdefault(name, []).append(("/".join(map(str, counts)), variance / even))
            rows.append([name, f"{strategy.name} K={strategy.light_samples}",
                         " / ".join(f"{t} {k}" for t, k in zip(techniques, counts)),
                         f"{np.mean(samples):.1f}", f"{variance:.3e}", f"{variance / even:.2f}"])
            print(f"# {name} {counts}: {np.mean(samples):.1f} spp, variance {variance:.3e}",
                  flush=True)
        strategy.shares = None
    print_table(["scene", "strategy", "directions per camera sample", "camera spp",
                 "variance", "÷ even split"], rows)
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(1, len(bars), figsize=(3.2 * len(bars), 3.4), squeeze=False)
        for ax, (name, pts) in zip(axes[0], bars.items()):
            labels, ratio = zip(*pts)
            ax.bar(range(len(ratio)), ratio)
            ax.axhline(1.0, color="k", lw=0.8)
            ax.set_xticks(range(len(ratio)), labels, rotation=60, fontsize=7)
            ax.set_title(name, fontsize=9)
            ax.set_ylabel("variance at equal time ÷ even split", fontsize=7)
        fig.suptitle(f"{W}x{H}, {args.seconds:g} s renders, {args.threads} threads", fontsize=9)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
    return 0


if __name__ == "__main__":
    sys.exit(main())
