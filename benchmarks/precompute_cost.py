"""The cold precompute, stage by stage: what a first render of a scene pays before its
first pass, with the compiled kernels and with NumPy alone (TESSERA_JIT=0).

Each run is a whole `tessera render` process (1 sample, so the render stage stays short)
with an empty precompute cache of its own; the two variants take turns, scene by scene.
The stage times come from the render's stats JSON; `wall` is process start to image
written.

    .venv/bin/python benchmarks/precompute_cost.py [--scenes window_room metal_sun ...]
        [--strategies regions auto] [--resolution 640x480] [--rounds 2] [--out DIR]

Machines are noisy: compare the ratios of one run.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
TESSERA = os.path.join(os.path.dirname(sys.executable), "tessera")
STAGES = ("visibility_cache", "tessellation", "convolution_maps", "strategy_choice")
VARIANTS = {"kernels": {}, "numpy": {"TESSERA_JIT": "0"}}


def parse_args():
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", nargs="+",
                   default=["window_room", "metal_sun", "character", "clutter"])
    p.add_argument("--strategies", nargs="+", default=["regions", "auto"])
    p.add_argument("--resolution", default="640x480")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--blends", default=os.path.join(ROOT, "sample_blends"))
    p.add_argument("--out", default=os.path.join(HERE, "results", "precompute-cost"))
    return p.parse_args()


def cold_render(blend: str, strategy: str, resolution: str, env: dict) -> dict:
    """One whole process with an empty precompute cache: stage seconds and wall time."""
    with tempfile.TemporaryDirectory() as tmp:
        stats = os.path.join(tmp, "stats.json")
        command = [TESSERA, "render", blend, "-o", os.path.join(tmp, "out.exr"),
                   "--samples", "1", "--strategy", strategy, "--resolution", resolution,
                   "--precompute-cache-dir", os.path.join(tmp, "cache"),
                   "--stats-json", stats, "--quiet"]
        t = time.perf_counter()
        subprocess.run(command, check=True, env={**os.environ, **env},
                       stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t
        with open(stats) as fh:
            found = json.load(fh)
    times = found["time"]
    row = {stage: float(times.get(stage, 0.0)) for stage in STAGES}
    row["precompute"] = sum(row.values())
    row["wall"] = wall
    row["chose"] = found["strategy"]
    return row


def main() -> int:
    args = parse_args()
    os.makedirs(args.out, exist_ok=True)
    print(f"# precompute_cost.py {time.strftime('%Y-%m-%d %H:%M')}, {args.resolution}, "
          f"1 spp, median of {args.rounds} rounds, {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.1f}", flush=True)
    results = {}
    for name in args.scenes:
        blend = os.path.join(args.blends, name + ".blend")
        if not os.path.exists(blend):
            print(f"# {name}: no {blend}, skipped", flush=True)
            continue
        for strategy in args.strategies:
            runs = {v: [] for v in VARIANTS}
            for _ in range(args.rounds):
                for variant, env in VARIANTS.items():
                    runs[variant].append(cold_render(blend, strategy, args.resolution, env))
            for variant, rows in runs.items():
                results[(name, strategy, variant)] = {
                    k: (statistics.median(r[k] for r in rows) if k != "chose" else rows[0][k])
                    for k in rows[0]}

    header = ["scene", "strategy", "variant", *STAGES, "precompute", "wall", "renders with"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for (name, strategy, variant), r in results.items():
        cells = [name, strategy, variant] + [f"{r[k]:.2f}" for k in (*STAGES, "precompute", "wall")]
        lines.append("| " + " | ".join(cells + [r["chose"]]) + " |")
    for (name, strategy, variant), r in results.items():
        if variant == "kernels" and (name, strategy, "numpy") in results:
            slow = results[(name, strategy, "numpy")]
            maps = (f", maps {slow['convolution_maps'] / r['convolution_maps']:.2f}"
                    if r["convolution_maps"] > 0 else "")
            lines.append(f"# {name} {strategy}: precompute numpy / kernels = "
                         f"{slow['precompute'] / max(r['precompute'], 1e-9):.2f}{maps}")
    table = "\n".join(lines)
    print(table)
    with open(os.path.join(args.out, "precompute_cost.txt"), "w") as fh:
        fh.write(table + "\n")
    _plot(results, os.path.join(args.out, "precompute_cost.png"))
    return 0


def _plot(results: dict, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    keys = list(results)
    fig, ax = plt.subplots(figsize=(max(6, 0.9 * len(keys)), 4))
    bottom = [0.0] * len(keys)
    for stage in STAGES:
        heights = [results[k][stage] for k in keys]
        ax.bar(range(len(keys)), heights, bottom=bottom, label=stage)
        bottom = [b + h for b, h in zip(bottom, heights)]
    ax.set_xticks(range(len(keys)))
    ax.set_xticklabels([f"{n}\n{s}\n{v}" for n, s, v in keys], fontsize=7)
    ax.set_ylabel("cold precompute, seconds")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    sys.exit(main())
