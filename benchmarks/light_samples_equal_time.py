"""Light samples per camera sample compared at equal render time: what the pilot
(core/strategy_choice.py) should choose.

    .venv/bin/python benchmarks/light_samples_equal_time.py [--scenes metal_sun character]
        [--configs 16x10 8x18 4x30] [--strategy mis] [--seeds 3] [--resolution 640x480]
        [--adaptive] [--reference-samples 96] [--plot PATH]

Each configuration K x N renders the scene with K light samples and N camera samples per
pixel; choose the N so that the configurations take about the same time (a camera
sample at 16 light samples costs about 3.5 times one at 4). The error is the relMSE
against a Tessera reference (`mis`, 16 light samples, --reference-samples spp, seed 99,
no adaptive sampling; unbiased, like the renders, and cached in
benchmarks/out/light_samples_equal_time/), averaged over the seeds; the time is the
render call's (the plan is not timed). "E x t", relMSE times time, is what equal time
compares: lower is better. Then the plan is built with Light Samples 0 at the largest N,
and the table says what its pilot chose. benchmarks/light_sample_count.py compares at
equal camera samples instead, which favours many light samples (see its docstring).
"""
from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
OUT = os.path.join(HERE, "out", "light_samples_equal_time")


def parse_args():
    from compare_cycles import _resolution
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", nargs="+", default=["metal_sun", "character", "clutter"])
    p.add_argument("--configs", nargs="+", default=["16x10", "8x18", "4x30"],
                   help="light samples x camera samples per pixel")
    p.add_argument("--strategy", default="mis")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--resolution", type=_resolution, default=(640, 480), metavar="WxH")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--adaptive", action="store_true", help="with adaptive sampling")
    p.add_argument("--reference-samples", type=int, default=96)
    p.add_argument("--blends", default=os.path.join(os.path.dirname(HERE), "sample_blends"))
    p.add_argument("--plot", default=None, help="E x t against light samples (PNG)")
    return p.parse_args()


def reference(scene, path: str, samples: int, threads: int):
    """The scene's reference image, rendered once and kept in OUT."""
    import numpy as np
    from tessera.core.integrator import render
    from tessera.core.settings import RenderSettings
    with open(path, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()[:16]
    cam = scene.camera
    cached = os.path.join(OUT, f"ref_{digest}_{cam.width}x{cam.height}_{samples}.npy")
    if not os.path.exists(cached):
        os.makedirs(OUT, exist_ok=True)
        image = render(scene, RenderSettings(seed=99, light_samples=16, samples=samples,
                                             strategy="mis", threads=threads,
                                             use_adaptive_sampling=False)).rgba[..., :3]
        np.save(cached, image.astype(np.float32))
    return np.load(cached).astype(np.float64)


def main() -> int:
    args = parse_args()
    import numpy as np
    from tessera.core.integrator import Renderer
    from tessera.core.metrics import relmse
    from tessera.core.plan import plan_render
    from tessera.core.settings import RenderSettings
    from compare_cycles import exported_at, print_table
    configs = [tuple(int(v) for v in c.lower().split("x")) for c in args.configs]
    W, H = args.resolution
    print(f"# light_samples_equal_time.py {time.strftime('%Y-%m-%d %H:%M')}, {W}x{H}, "
          f"{args.strategy}, adaptive {'on' if args.adaptive else 'off'}, {args.seeds} seeds, "
          f"{args.threads} threads, load average {os.getloadavg()[0]:.1f}", flush=True)
    rows, curves = [], {}
    for name in args.scenes:
        path = os.path.join(args.blends, name + ".blend")
        scene = exported_at(path, (W, H))
        ref = reference(scene, path, args.reference_samples, args.threads)
        measured = {}
        for k, n in configs:
            errors, seconds = [], []
            for seed in range(1, args.seeds + 1):
                plan = plan_render(scene, RenderSettings(
                    seed=seed, light_samples=k, samples=n, strategy=args.strategy,
                    threads=args.threads, use_adaptive_sampling=args.adaptive))
                t = time.perf_counter()
                image = Renderer(plan).render().rgba[..., :3].astype(np.float64)
                seconds.append(time.perf_counter() - t)
                errors.append(relmse(image, ref))
            e, t = float(np.mean(errors)), float(np.median(seconds))
            measured[k] = e * t
            print(f"# {name} {k}x{n}: relMSE {e:.3e} ({min(errors):.2e}..{max(errors):.2e}), "
                  f"{t:.2f} s", flush=True)
            rows.append([name, k, n, f"{e:.3e}", f"{t:.2f}", f"{e * t:.3e}"])
        # without the precompute cache: its time is then the pilot's own, not a read
        pilot = plan_render(scene, RenderSettings(seed=1, light_samples=0,
                                                  samples=max(n for _, n in configs),
                                                  strategy=args.strategy, threads=args.threads,
                                                  use_precompute_cache=False))
        stage = pilot.log.find("strategy_choice")
        best = min(measured, key=measured.get)
        for row in rows:
            if row[0] == name:
                marks = ("best" if row[1] == best else "") + (
                    " pilot" if row[1] == pilot.strategy.light_samples else "")
                row.append(marks.strip())
        curves[name] = sorted(measured.items())
        print(f"# {name}: pilot chose {pilot.strategy.light_samples} "
              f"({stage.seconds if stage else 0:.2f} s)", flush=True)
    print_table(["scene", "light samples", "camera spp", "relMSE", "render s", "E x t",
                 "best / pilot"], rows)
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(6, 4))
        for name, pts in curves.items():
            ks, et = zip(*pts)
            ax.plot(ks, np.array(et) / min(et), marker="o", label=name)
        ax.set_xscale("log", base=2)
        ax.set_xlabel("light samples per camera sample")
        ax.set_ylabel("relMSE x render time, / the scene's best")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=100)
    return 0


if __name__ == "__main__":
    sys.exit(main())
