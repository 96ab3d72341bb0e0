"""How the light-sample pilot's pixels decide its choice (core/strategy_choice.py).

    .venv/bin/python benchmarks/pilot_pixels.py [--scenes metal_sun character clutter window_room]
        [--pilots 384x8 1536x2 3072x1] [--seed-pairs 3] [--resolution 640x480]
        [--tails metal_sun] [--tail-resolution 320x240]

For each scene and pilot (P pixels x S camera samples at 8 light samples: the same cost
for 384x8, 1536x2 and 3072x1), the pilot runs with several pairs of its own seeds
(`auto`, as a render chooses; no precompute cache), and the table gives the count it
chose with each pair and the equal-time errors it measured. A pilot whose choice follows
its seeds is measuring noise.

--tails: why. For one scene, two full renders per count at the pilot's budget (all
pixels, the pilot's two seeds) against the cached Tessera reference of
light_samples_equal_time.py: the relMSE, the share of it in the worst 1 % of pixels, and
the pilot's estimate (two renders' difference, times the modelled cost) over all pixels
and over the pilot's grid alone.
"""
from __future__ import annotations

import argparse
import glob
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
FIRST_SEEDS = (0x5EED, 11, 21, 31, 41)


def parse_args():
    from compare_cycles import _resolution
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", nargs="+",
                   default=["metal_sun", "character", "clutter", "window_room"])
    p.add_argument("--pilots", nargs="+", default=["384x8", "1536x2", "3072x1"],
                   help="pixels x camera samples at 8 light samples")
    p.add_argument("--seed-pairs", type=int, default=3)
    p.add_argument("--resolution", type=_resolution, default=(640, 480), metavar="WxH")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--tails", nargs="*", default=[], help="scenes for the full-render part")
    p.add_argument("--tail-resolution", type=_resolution, default=(320, 240), metavar="WxH")
    p.add_argument("--tail-reference-samples", type=int, default=128)
    p.add_argument("--blends", default=os.path.join(os.path.dirname(HERE), "sample_blends"))
    return p.parse_args()


def choices(args) -> list:
    from tessera.core import strategy_choice as sc
    from tessera.core.plan import plan_render
    from tessera.core.settings import RenderSettings
    from compare_cycles import exported_at
    rows = []
    for name in args.scenes:
        scene = exported_at(os.path.join(args.blends, name + ".blend"), args.resolution)
        for pilot in args.pilots:
            sc.PILOT_PIXELS, sc.PILOT_SAMPLES = (int(v) for v in pilot.split("x"))
            for first in FIRST_SEEDS[:args.seed_pairs]:
                sc.PILOT_SEEDS = (first, first + 1)
                plan = plan_render(scene, RenderSettings(samples=64, strategy="auto",
                                                         threads=args.threads,
                                                         use_precompute_cache=False))
                stage = plan.log.find("strategy_choice")
                errors = []
                for s, det in stage.details.items():
                    cost = _cost_of(sc, plan, scene, s)
                    errors.append(f"{s} " + ", ".join(
                        f"{k}: {m[0] * cost(int(k)):.3g}" for k, m in sorted(
                            det["pilot"].items(), key=lambda kv: int(kv[0]))))
                rows.append([name, pilot, f"{first:#x}",
                             f"{plan.strategy.name} {plan.strategy.light_samples}",
                             "; ".join(errors), f"{stage.seconds:.2f}"])
                print(f"# {' | '.join(rows[-1])}", flush=True)
    return rows


def _cost_of(sc, plan, scene, strategy_name):
    """The pilot's modelled cost per camera sample of `strategy_name` at k light samples
    (as core/plan.py's: its techniques, and a cone sun's)."""
    triangles = (0 if plan.region_plan is None
                 else plan.region_plan.tessellation.triangles.shape[0])
    st = plan.settings
    tables = sc.tables_per_sample(st.samples, st.max_pass_samples, st.use_pixel_region_tables)
    techniques = (3 if strategy_name == "regions" else 2) + bool(
        [s for s in scene.suns if not s.is_delta])
    return lambda k: sc.relative_cost(strategy_name, triangles, tables, k, techniques)


def tails(args, name: str) -> list:
    import numpy as np
    from tessera.core import strategy_choice as sc
    from tessera.core.integrator import Renderer
    from tessera.core.plan import plan_render
    from tessera.core.settings import RenderSettings
    from compare_cycles import exported_at
    W, H = args.tail_resolution
    found = glob.glob(os.path.join(HERE, "out", "light_samples_equal_time",
                                   f"ref_*_{W}x{H}_{args.tail_reference_samples}.npy"))
    if not found:
        raise SystemExit(f"no reference at {W}x{H}: run light_samples_equal_time.py "
                         f"--scenes {name} --resolution {W}x{H} --reference-samples "
                         f"{args.tail_reference_samples} first")
    ref = np.load(found[0]).astype(np.float64)
    scene = exported_at(os.path.join(args.blends, name + ".blend"), (W, H))
    grid = sc.pilot_pixels(W, H)
    rows = []
    for k in (16, 8, 4, 2):
        cost = lambda c: sc.relative_cost("mis", light_samples=c)
        n = max(1, round(8 * cost(8) / cost(k)))       # the old pilot's budget per pixel
        images = [Renderer(plan_render(scene, RenderSettings(
            seed=seed, light_samples=k, samples=n, strategy="mis", threads=args.threads,
            use_adaptive_sampling=False))).render().rgba[..., :3].astype(np.float64)
            for seed in sc.PILOT_SEEDS]
        a, b = images
        err = ((a - ref) ** 2 / (ref ** 2 + 1e-2)).mean(axis=2).ravel()
        pair = (0.5 * (a - b) ** 2 / ((0.5 * (a + b)) ** 2 + 1e-2)).mean(axis=2).ravel()
        worst = np.sort(err)[::-1][:max(1, err.size // 100)]
        rows.append([name, k, n, f"{err.mean():.3e}", f"{err.mean() * cost(k) * n:.3e}",
                     f"{worst.sum() / err.sum():.2f}", f"{pair.mean() * cost(k) * n:.3e}",
                     f"{pair[grid].mean() * cost(k) * n:.3e}"])
        print(f"# {' | '.join(str(v) for v in rows[-1])}", flush=True)
    return rows


def main() -> int:
    args = parse_args()
    from compare_cycles import print_table
    from tessera.core import strategy_choice as sc
    print(f"# pilot_pixels.py {time.strftime('%Y-%m-%d %H:%M')}, "
          f"{args.resolution[0]}x{args.resolution[1]}, {args.threads} threads, "
          f"load average {os.getloadavg()[0]:.1f}", flush=True)
    if args.scenes:
        print_table(["scene", "pilot P x S", "seeds from", "chose",
                     "its equal-time errors per count", "pilot s"], choices(args))
    for name in args.tails:
        sc.PILOT_PIXELS, sc.PILOT_SAMPLES, sc.PILOT_SEEDS = 384, 8, (0x5EED, 0x5EED + 1)
        print_table(["scene", "light samples", "camera spp", "relMSE", "E x cost",
                     "worst 1 % share", "pilot estimate, all pixels",
                     "pilot estimate, 384-pixel grid"], tails(args, name))
    return 0


if __name__ == "__main__":
    sys.exit(main())
