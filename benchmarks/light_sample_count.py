"""Light samples per camera sample at a fixed number of camera samples: what more light
samples buy (variance) and cost (time), and what the pilot (Light Samples 0) picks.

    .venv/bin/python benchmarks/light_sample_count.py [--scenes metal_sun character ...]
        [--strategies regions mis] [--light-samples 1 2 4 8 16] [--samples 8]
        [--resolution 640x480] [--threads 2] [--plot PATH]

Each configuration renders the scene twice, with seeds 1 and 2, at --samples camera
samples per pixel; the variance of the image is taken from the two renders' difference
(mean over pixels and channels of (a - b)^2 / 2 / (m^2 + 0.01), m their mean: relMSE's
normalisation, with no reference needed, since both estimates are unbiased). Time is the
render call's (the plan, built once per strategy, is not timed); the two seeds' faster one
counts. Efficiency is 1 / (variance x time), relative to the strategy's run at 2 light
samples (the old default), which is what relMSE at equal time is relative to it. Then
the plan is built with Light Samples 0 and the table says what its pilot chose for each
strategy. The precompute cache is on, so only the first plan of a scene builds maps.

What the efficiency column does not say: it divides a variance measured at one number
of camera samples by the time, as if the variance fell as 1 / N. A pixel's camera rays
and light directions are one stratified set, so it falls faster, and a count that wins
here at equal camera samples (16 on every benchmark scene) lost by 1.3-2.7x at equal
time to 4-8. Compare counts at equal time with benchmarks/equal_time.py's variants
(`--strategies auto auto:light-samples=16`; benchmarks/README.md, "Light samples at
equal time").
"""
from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def parse_args():
    from compare_cycles import _resolution
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", nargs="+", default=["metal_sun", "character", "clutter",
                                                    "window_room"])
    p.add_argument("--strategies", nargs="+", default=["regions", "mis"])
    p.add_argument("--light-samples", nargs="+", type=int, default=[1, 2, 4, 8, 16])
    p.add_argument("--samples", type=int, default=8, help="camera samples per pixel")
    p.add_argument("--resolution", type=_resolution, default=(640, 480), metavar="WxH")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--blends", default=os.path.join(os.path.dirname(HERE), "sample_blends"))
    p.add_argument("--plot", default=None, help="efficiency against light samples (PNG)")
    return p.parse_args()


def two_seed_variance(a, b) -> float:
    import numpy as np
    m = 0.5 * (a + b)
    return float(np.mean((a - b) ** 2 / 2 / (m * m + 1e-2)))


def main() -> int:
    args = parse_args()
    import numpy as np
    from tessera.core.integrator import Renderer
    from tessera.core.plan import plan_render
    from tessera.core.settings import RenderSettings
    from compare_cycles import exported_at, print_table
    if 2 not in args.light_samples:
        args.light_samples = sorted(set(args.light_samples) | {2})
    W, H = args.resolution
    print(f"# light_sample_count.py {time.strftime('%Y-%m-%d %H:%M')}, {W}x{H}, "
          f"{args.samples} spp, {args.threads} threads, {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.1f}", flush=True)
    rows, curves = [], {}
    for name in args.scenes:
        scene = exported_at(os.path.join(args.blends, name + ".blend"), (W, H))
        for strategy in args.strategies:
            base = dict(samples=args.samples, strategy=strategy, threads=args.threads)
            measured = {}
            for k in args.light_samples:
                images, seconds = [], []
                for seed in (1, 2):
                    r = Renderer(plan_render(scene, RenderSettings(seed=seed, light_samples=k,
                                                                   **base)))
                    t = time.perf_counter()
                    images.append(r.render().rgba[..., :3].astype(np.float64))
                    seconds.append(time.perf_counter() - t)
                measured[k] = (two_seed_variance(*images), min(seconds))
                print(f"# {name} {strategy} K={k}: variance {measured[k][0]:.3e}, "
                      f"{measured[k][1]:.2f} s", flush=True)
            # without the precompute cache: its time is then the pilot's own, not a read
            pilot = plan_render(scene, RenderSettings(seed=1, light_samples=0,
                                                      use_precompute_cache=False, **base))
            stage = pilot.log.find("strategy_choice")
            chosen = pilot.strategy.light_samples
            v2, t2 = measured[2]
            best = max(measured, key=lambda k: 1 / (measured[k][0] * measured[k][1]))
            for k, (v, t) in measured.items():
                efficiency = v2 * t2 / (v * t)
                curves.setdefault((name, strategy), []).append((k, efficiency))
                marks = ("pilot" if k == chosen else "") + (" best" if k == best else "")
                rows.append([name, strategy, k, f"{v:.3e}", f"{v / v2:.2f}", f"{t:.2f}",
                             f"{t / t2:.2f}", f"{efficiency:.2f}", marks.strip()])
            if chosen not in measured:
                rows.append([name, strategy, chosen, "", "", "", "", "", "pilot (not measured)"])
            # a render too short for the count's pilot has no such stage
            print(f"# {name} {strategy}: pilot chose {chosen} "
                  + (f"({stage.seconds:.2f} s): {stage.built}" if stage else "(no pilot)"),
                  flush=True)
    print_table(["scene", "strategy", "light samples", "variance", "÷ at 2", "render s",
                 "÷ at 2", "efficiency ÷ at 2", "pilot / best"], rows)
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(6, 4))
        for (name, strategy), pts in curves.items():
            ks, eff = zip(*pts)
            ax.plot(ks, eff, marker="o", label=f"{name} {strategy}")
        ax.set_xscale("log", base=2)
        ax.set_xlabel("light samples per camera sample")
        ax.set_ylabel("efficiency (1 / variance x time) ÷ at 2")
        ax.set_title(f"{W}x{H}, {args.samples} camera spp, {args.threads} threads")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
    return 0


if __name__ == "__main__":
    sys.exit(main())
