"""Nanoseconds per direction of the environment's compiled lookups, one thread: the
radiance, the sampler's density and its draws, each alone and fused as the estimator
calls them (core/strategies.py's estimate: environment sampling's draws with their
radiance, and another technique's directions with the radiance and the density).

    .venv/bin/python benchmarks/environment_cost.py [--scenes metal_sun character ...]
        [--directions 65536] [--repeats 30] [--out DIR]

The World of each sample scene, two sets of directions: the sampler's own draws (they
crowd where the map is bright) and uniform ones (a diffuse lobe's spread). Each figure is
the median over `--repeats` calls of the wrapper a render calls, arrays included.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def parse_args():
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", nargs="+", default=["metal_sun", "character", "clutter"])
    p.add_argument("--directions", type=int, default=1 << 16)
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--blends", default=os.path.join(os.path.dirname(HERE), "sample_blends"))
    p.add_argument("--out", default=os.path.join(HERE, "results", "environment-cost"))
    return p.parse_args()


def per_direction(call, n: int, repeats: int) -> float:
    """Median nanoseconds per direction of call()."""
    call()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        call()
        times.append(time.perf_counter() - t)
    return statistics.median(times) / n * 1e9


def main() -> int:
    args = parse_args()
    import numpy as np
    from tessera.core import jit
    from tessera.core.environment import Environment
    from compare_cycles import exported_at, markdown_table

    if not jit.prepare_render():
        print(f"# the compiled kernels are not cached: {jit.status()}")
        return 1
    os.makedirs(args.out, exist_ok=True)
    n = args.directions
    print(f"# environment_cost.py {time.strftime('%Y-%m-%d %H:%M')}, {n} directions, median "
          f"of {args.repeats}, 1 thread, load average {os.getloadavg()[0]:.1f}", flush=True)
    rows, plotted = [], {}
    for name in args.scenes:
        env = Environment(exported_at(os.path.join(args.blends, name + ".blend"), (32, 24)).world)
        sampler = env.sampler
        rng = np.random.default_rng(1)
        u = rng.random((n, 2))
        draws, _ = sampler.sample(u)
        uniform = rng.normal(size=(n, 3))
        uniform /= np.linalg.norm(uniform, axis=1, keepdims=True)
        for label, d in (("draws", draws), ("uniform", uniform)):
            apart = per_direction(lambda: (env.radiance(d), sampler.pdf(d)), n, args.repeats)
            fused = per_direction(lambda: env.radiance_and_pdf(d, sampler), n, args.repeats)
            rows.append([name, f"{env.width}x{env.height}", label, "radiance + pdf",
                         f"{per_direction(lambda: env.radiance(d), n, args.repeats):.0f}",
                         f"{apart:.0f}", f"{fused:.0f}", f"{fused / apart:.2f}"])
            plotted[(name, label, "radiance + pdf")] = (apart, fused)
        apart = per_direction(lambda: env.radiance(sampler.sample(u)[0]), n, args.repeats)
        fused = per_direction(lambda: env.sample_and_radiance(sampler, u), n, args.repeats)
        rows.append([name, f"{env.width}x{env.height}", "draws", "sample + radiance",
                     f"{per_direction(lambda: sampler.sample(u), n, args.repeats):.0f}",
                     f"{apart:.0f}", f"{fused:.0f}", f"{fused / apart:.2f}"])
        plotted[(name, "draws", "sample + radiance")] = (apart, fused)
        print("# " + " ".join(rows[-1]), flush=True)
    header = ["scene", "map", "directions", "pair", "first alone ns", "apart ns", "fused ns",
              "fused ÷ apart"]
    table = markdown_table(header, rows)
    print(table)
    with open(os.path.join(args.out, "environment_cost.txt"), "w") as fh:
        fh.write(table + "\n")
    _plot(plotted, os.path.join(args.out, "environment_cost.png"))
    return 0


def _plot(plotted: dict, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    keys = list(plotted)
    fig, ax = plt.subplots(figsize=(max(6, 0.8 * len(keys)), 4))
    x = range(len(keys))
    ax.bar([i - 0.2 for i in x], [plotted[k][0] for k in keys], 0.4, label="apart")
    ax.bar([i + 0.2 for i in x], [plotted[k][1] for k in keys], 0.4, label="fused")
    ax.set_xticks(list(x))
    ax.set_xticklabels(["\n".join(k) for k in keys], fontsize=7)
    ax.set_ylabel("ns per direction, 1 thread")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    sys.exit(main())
