"""How many directions each technique of a strategy should draw: the light samples
split unevenly between techniques (Strategy.shares).

    .venv/bin/python benchmarks/technique_shares.py [--scenes window_room clutter ...]
        [--samples 8] [--resolution 640x480] [--threads 2] [--plot PATH]

Each scene renders with the strategy and light samples its `auto` pilot picks, once per
split of those light samples between the techniques (the first share is the first
technique's: regions' region sampler, mis' environment sampling), at --samples camera
samples per pixel with adaptive sampling off (the plan is built once per scene and not
timed), twice, with seeds 1 and 2. The variance of the image is taken from the two
renders' difference (benchmarks/light_sample_count.py's measure: relMSE's
normalisation, no reference needed, since every split is unbiased); the time is the
faster seed's render call. Error at equal time ÷ the even split's is variance x time
÷ the even split's, measured and with the pilot's cost model (which a noisy machine
does not move). Both take the variance to fall as 1 / N with camera samples near
--samples. The pilot's own choice of split (Split Light Samples on) is listed for each
scene. A one-sample render before the timed ones warms each scene's caches.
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
    "regions": [(1, 1, 1), (1, 0.5, 0.5), (1, 0.25, 0.25), (1, 0.125, 0.125), (1, 0.5, 0.25),
                (1, 0.25, 0.5), (0.5, 1, 1)],
    "mis": [(1, 1), (1, 0.5), (0.5, 1), (1, 0.25), (0.25, 1), (1, 0.125)],
}


def parse_args():
    from compare_cycles import _resolution
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", nargs="+", default=["window_room", "clutter", "character",
                                                    "metal_sun"])
    p.add_argument("--samples", type=int, default=8, help="camera samples per pixel")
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
    from tessera.core.strategy_choice import relative_cost, tables_per_sample
    W, H = args.resolution
    print(f"# technique_shares.py {time.strftime('%Y-%m-%d %H:%M')}, {W}x{H}, "
          f"{args.samples} spp, {args.threads} threads, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f}", flush=True)
    rows, bars = [], {}
    for name in args.scenes:
        scene = exported_at(os.path.join(args.blends, name + ".blend"), (W, H))
        # the pilot searches the split too, so that its pick can be listed
        settings = RenderSettings(seed=1, samples=args.samples, threads=args.threads,
                                  use_adaptive_sampling=False, use_light_sample_split=True)
        plan = plan_render(scene, settings)
        strategy = plan.strategy
        chosen = strategy.counts()
        techniques = strategy.technique_names()
        stage = plan.log.find("strategy_choice")
        # a first render of one sample: the timed ones then start alike
        plan.settings = dataclasses.replace(settings, samples=1)
        Renderer(plan).render()
        even, done = None, set()
        for split in SPLITS[strategy.name]:
            strategy.shares = split
            if tuple(strategy.counts()) in done:     # rounds to a split already measured
                continue
            done.add(tuple(strategy.counts()))
            images, seconds = [], []
            for seed in (1, 2):
                plan.settings = dataclasses.replace(settings, seed=seed)
                t = time.perf_counter()
                result = Renderer(plan).render()
                seconds.append(time.perf_counter() - t)
                images.append(result.rgba[..., :3].astype(np.float64))
            variance, seconds = two_seed_variance(*images), min(seconds)
            model = relative_cost(strategy.name, _triangles(plan), tables_per_sample(
                settings.samples, settings.max_pass_samples, settings.use_pixel_region_tables),
                strategy.light_samples, len(techniques), split)
            even = even or (variance, seconds, model)
            counts = strategy.counts()
            measured = variance * seconds / (even[0] * even[1])
            modelled = variance * model / (even[0] * even[2])
            bars.setdefault(name, []).append(("/".join(map(str, counts)), measured, modelled))
            rows.append([name, f"{strategy.name} K={strategy.light_samples}",
                         " / ".join(f"{t} {k}" for t, k in zip(techniques, counts)),
                         f"{variance:.3e}", f"{variance / even[0]:.2f}", f"{seconds:.2f}",
                         f"{seconds / even[1]:.2f}", f"{measured:.2f}", f"{modelled:.2f}",
                         "pilot" if counts == chosen else ""])
            print(f"# {name} {counts}: variance {variance:.3e}, {seconds:.2f} s", flush=True)
        strategy.shares = None
        if stage:
            print(f"# {name}: pilot chose {chosen} ({stage.seconds:.2f} s)", flush=True)
    print_table(["scene", "strategy", "directions per camera sample", "variance",
                 "÷ even", "render s", "÷ even", "error at equal time ÷ even",
                 "the same, modelled cost", "pilot"], rows)
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(1, len(bars), figsize=(3.2 * len(bars), 3.4), squeeze=False)
        for ax, (name, pts) in zip(axes[0], bars.items()):
            labels, measured, modelled = zip(*pts)
            at = np.arange(len(labels))
            ax.bar(at - 0.2, measured, 0.4, label="measured time")
            ax.bar(at + 0.2, modelled, 0.4, label="modelled cost")
            ax.axhline(1.0, color="k", lw=0.8)
            ax.set_xticks(at, labels, rotation=60, fontsize=7)
            ax.set_title(name, fontsize=9)
            ax.set_ylabel("error at equal time ÷ even split", fontsize=7)
            ax.legend(fontsize=6)
        fig.suptitle(f"{W}x{H}, {args.samples} spp, {args.threads} threads", fontsize=9)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
    return 0


def _triangles(plan) -> int:
    return 0 if plan.region_plan is None else plan.region_plan.tessellation.triangles.shape[0]


if __name__ == "__main__":
    sys.exit(main())
