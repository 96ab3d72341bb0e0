"""The render stage with glibc's heaps kept for reuse during a render (core/heap.py), and
with glibc's own thresholds: camera samples per second, system time and page faults.

mallopt's settings hold for a whole process, so each variant renders in processes of its
own, the two taking turns `--rounds` times per scene. A process exports the scene, builds
the plan once, renders once untimed, then `--repeats` times timed (`Renderer.render()`
only). The table gives, per scene and variant, medians over every timed render, and the
ratio of the two variants' rates, a median over the rounds' pairs (the processes of one
round ran one after the other, so the machine's drift cancels in it).

    .venv/bin/python benchmarks/page_faults.py [--scenes metal_sun character ...]
        [--strategy mis] [--light-samples 4] [--threads 2] [--samples 2] [--rounds 3]
        [--repeats 3] [--resolution 640x480] [--out DIR]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
VARIANTS = ("kept", "glibc")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", nargs="+", default=["metal_sun", "character", "clutter"])
    p.add_argument("--strategy", default="mis")
    p.add_argument("--light-samples", type=int, default=4)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--samples", type=int, default=2)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--resolution", default="640x480")
    p.add_argument("--blends", default=os.path.join(os.path.dirname(HERE), "sample_blends"))
    p.add_argument("--out", default=os.path.join(HERE, "results", "page-faults"))
    p.add_argument("--child", nargs=2, metavar=("SCENE", "VARIANT"), help=argparse.SUPPRESS)
    return p.parse_args(argv)


def child(args) -> int:
    """One process of one variant: its timed renders as a JSON line."""
    os.environ["OPENBLAS_NUM_THREADS"] = "1"     # as benchmarks/shading_cost.py, before NumPy
    import resource
    sys.path.insert(0, HERE)
    from tessera.core import heap
    from tessera.core.integrator import Renderer
    from tessera.core.plan import plan_render
    from tessera.core.settings import RenderSettings
    from compare_cycles import _resolution, exported_at

    name, variant = args.child
    if variant == "glibc":
        heap.keep_freed_memory = lambda: False
    scene = exported_at(os.path.join(args.blends, name + ".blend"), _resolution(args.resolution))
    renderer = Renderer(plan_render(scene, RenderSettings(
        samples=args.samples, strategy=args.strategy, threads=args.threads,
        light_samples=args.light_samples)))
    renderer.render()
    runs = []
    for _ in range(args.repeats):
        before, t = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
        result = renderer.render()
        wall, after = time.perf_counter() - t, resource.getrusage(resource.RUSAGE_SELF)
        n = int(result.samples.sum())
        runs.append({"rate": n / wall, "system": after.ru_stime - before.ru_stime,
                     "user": after.ru_utime - before.ru_utime,
                     "faults": (after.ru_minflt - before.ru_minflt) / n, "wall": wall})
    print("RUNS " + json.dumps(runs), flush=True)
    return 0


def run_child(args, name: str, variant: str) -> list:
    command = [sys.executable, os.path.abspath(__file__), "--child", name, variant,
               "--strategy", args.strategy, "--light-samples", str(args.light_samples),
               "--threads", str(args.threads), "--samples", str(args.samples),
               "--repeats", str(args.repeats), "--resolution", args.resolution,
               "--blends", args.blends]
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    line = next(x for x in done.stdout.splitlines() if x.startswith("RUNS "))
    return json.loads(line[5:])


def main() -> int:
    args = parse_args()
    if args.child:
        return child(args)
    sys.path.insert(0, HERE)
    from compare_cycles import markdown_table
    os.makedirs(args.out, exist_ok=True)
    head = (f"# page_faults.py {time.strftime('%Y-%m-%d %H:%M')}, {args.resolution}, "
            f"{args.samples} spp, {args.strategy} at {args.light_samples} light samples, "
            f"{args.threads} threads, {args.rounds} rounds x {args.repeats} renders, "
            f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    print(head, flush=True)
    rows, ratios = [], {}
    for name in args.scenes:
        if not os.path.exists(os.path.join(args.blends, name + ".blend")):
            print(f"# {name}: no .blend, skipped", flush=True)
            continue
        runs = {v: [] for v in VARIANTS}
        pairs = []
        for _ in range(args.rounds):
            rates = {}
            for variant in VARIANTS:
                found = run_child(args, name, variant)
                runs[variant] += found
                rates[variant] = statistics.median(r["rate"] for r in found)
            pairs.append(rates["kept"] / rates["glibc"])
            print(f"# {name} round: " + ", ".join(f"{v} {r / 1e6:.3f} M/s" for v, r in rates.items()),
                  flush=True)
        ratios[name] = pairs
        for variant, rs in runs.items():
            rows.append([name, variant,
                         f"{statistics.median(r['rate'] for r in rs) / 1e6:.3f}",
                         f"{statistics.median(r['system'] / r['wall'] for r in rs):.2f}",
                         f"{statistics.median(r['user'] / r['wall'] for r in rs):.2f}",
                         f"{statistics.median(r['faults'] for r in rs):.3f}",
                         f"{statistics.median(pairs):.2f}" if variant == "kept" else ""])
    header = ["scene", "heaps", "M camera samples/s", "system CPUs", "user CPUs",
              "page faults / camera sample", "kept ÷ glibc rate (median of rounds)"]
    lines = [head, markdown_table(header, rows)]
    lines += [f"# {n}: kept ÷ glibc per round " + ", ".join(f"{x:.2f}" for x in p)
              for n, p in ratios.items()]
    table = "\n".join(lines)
    print(table)
    with open(os.path.join(args.out, "page_faults.txt"), "w") as fh:
        fh.write(table + "\n")
    _plot(ratios, os.path.join(args.out, "page_faults.png"))
    return 0


def _plot(ratios: dict, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for i, (name, pairs) in enumerate(ratios.items()):
        ax.scatter([i] * len(pairs), pairs)
    ax.axhline(1.0, color="grey", lw=0.8)
    ax.set_xticks(range(len(ratios)))
    ax.set_xticklabels(list(ratios))
    ax.set_ylabel("camera samples/s, kept heaps ÷ glibc's")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    sys.exit(main())
