"""Memory: the peak of a whole render process at 1920x1080 beside Cycles', and resident
memory over many F12 renders in one Blender process.

    .venv/bin/python benchmarks/memory.py [--scenes [occlusion metal_sun]]
        [--resolution 1920x1080] [--samples 4] [--renders 100] [--long-scene glossy]
        [--plot PATH]

Peak: each renderer runs as its own process (Tessera: `tessera render`; Cycles:
benchmarks/cycles_process.py, configured as the tests' harness configures it), timed and
measured from outside by equal_time.py's timed_process (the peak resident set from
wait4). Beside Tessera's peak stands what core/memory_budget.py expected of its buffers,
the figure a render too large for the machine is refused by.

Long run: tests/support/f12_memory_probe.py in one bpy process renders the scene with
F12 (bpy.ops.render.render) --renders times, at 1 sample and 50 %, reading its resident
set and the private part of it (/proc/self/status VmRSS and RssAnon, Linux only) after
each. The private part is what a render can hold on to; the rest is mapped library pages,
as many as the page cache happens to keep (see the probe). The table gives the first
renders, the spread after the first 10 and the growth from render 10 to the last, of
both; the plot draws the whole run.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)

PROBE = os.path.join(ROOT, "tests", "support", "f12_memory_probe.py")


def parse_args():
    from compare_cycles import _resolution
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", nargs="*", default=["occlusion", "metal_sun"],
                   help="scenes of the peak table (none: the long run only)")
    p.add_argument("--resolution", type=_resolution, default=(1920, 1080), metavar="WxH")
    p.add_argument("--samples", type=int, default=4)
    p.add_argument("--renders", type=int, default=100, help="F12 renders of the long run")
    p.add_argument("--long-scene", default="glossy")
    p.add_argument("--plot", default=os.path.join(HERE, "out", "memory.png"))
    return p.parse_args()


def peak_rows(a) -> list[dict]:
    from equal_time import timed_process
    from tessera.core.memory_budget import render_bytes
    from tessera.core.settings import RenderSettings
    w, h = a.resolution
    st = RenderSettings()
    budget = render_bytes(w, h, st.tile_size, st.max_pass_samples, st.worker_threads())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.scenes:
            blend = os.path.join(ROOT, "sample_blends", f"{name}.blend")
            for renderer in ("tessera", "cycles"):
                out = os.path.join(tmp, f"{name}_{renderer}.exr")
                if renderer == "tessera":
                    cmd = [os.path.join(os.path.dirname(sys.executable), "tessera"), "render",
                           blend, "-o", out, "--samples", str(a.samples), "--quiet",
                           "--resolution", f"{w}x{h}",
                           "--precompute-cache-dir", os.path.join(tmp, "cache")]
                else:
                    cmd = [sys.executable, os.path.join(HERE, "cycles_process.py"), blend, out,
                           "--samples", str(a.samples), "--resolution", f"{w}x{h}"]
                seconds, _, peak = timed_process(cmd, out, out + ".log")
                rows.append(dict(scene=name, renderer=renderer, seconds=seconds, peak=peak,
                                 budget=budget["total"] / 2**20 if renderer == "tessera" else None))
                print(f"  {name} {renderer}: {seconds:.1f} s, peak {peak:.0f} MiB", flush=True)
    return rows


def long_run(a) -> list[tuple[float, float]]:
    """(resident, private) MiB after each F12 render."""
    blend = os.path.join(ROOT, "sample_blends", f"{a.long_scene}.blend")
    done = subprocess.run([sys.executable, PROBE, blend, str(a.renders)],
                          capture_output=True, text=True, cwd=ROOT)
    if done.returncode != 0:
        raise RuntimeError(done.stderr[-2000:])
    return [(float(x.split()[1]), float(x.split()[2])) for x in done.stdout.splitlines()
            if x.startswith("RSS")]


def main() -> int:
    a = parse_args()
    rows = peak_rows(a)
    w, h = a.resolution
    if rows:
        print(f"\nPeak resident memory of a whole process, {w}x{h}, {a.samples} spp "
              "(budget: what core/memory_budget.py expects of Tessera's buffers)\n")
        print("| scene | renderer | wall s | peak MiB | budget MiB |")
        print("|---|---|---|---|---|")
    for r in rows:
        budget = f"{r['budget']:.0f}" if r["budget"] is not None else ""
        print(f"| {r['scene']} | {r['renderer']} | {r['seconds']:.1f} | {r['peak']:.0f} | {budget} |")
    if not os.path.exists("/proc/self/status"):
        print("\n(long run skipped: it reads Linux's /proc)")
        return 0
    runs = long_run(a)
    print(f"\nResident memory over {len(runs)} F12 renders of {a.long_scene}.blend in one "
          "Blender process (1 spp, 50 %)\n")
    print("| memory | renders 1-3 MiB | min after 10 | max after 10 | render 10 -> last |")
    print("|---|---|---|---|---|")
    for label, sizes in (("resident", [r for r, _ in runs]), ("private", [p for _, p in runs])):
        after = sizes[10:] or sizes
        print(f"| {label} | {', '.join(f'{s:.0f}' for s in sizes[:3])} | {min(after):.0f} | "
              f"{max(after):.0f} | {sizes[-1] - after[0]:+.0f} MiB |")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(no plot: matplotlib is not installed)")
        return 0
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.plot(range(1, len(runs) + 1), [r for r, _ in runs], marker=".", lw=1, label="resident")
    ax.plot(range(1, len(runs) + 1), [p for _, p in runs], marker=".", lw=1,
            label="private (RssAnon)")
    ax.set_xlabel("F12 render")
    ax.set_ylabel("MiB")
    ax.set_ylim(bottom=0)
    ax.legend()
    ax.set_title(f"{a.long_scene}.blend, {len(runs)} renders in one Blender process")
    ax.grid(alpha=0.3)
    os.makedirs(os.path.dirname(os.path.abspath(a.plot)), exist_ok=True)
    fig.tight_layout()
    fig.savefig(a.plot, dpi=110)
    print(f"plot: {a.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
