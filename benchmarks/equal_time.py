"""Equal time, whole process: Tessera against Cycles as a user runs them.

    .venv/bin/python benchmarks/equal_time.py [--scenes metal_sun window_room ...]
        [--resolution 640x480] [--reference-samples 1024]
        [--cycles-samples 16 32 64 128 256] [--tessera-samples 2 4 8 16 32]
        [--strategies regions mis] [--repeats 1] [--hd-scene NAME] [--quick]
        [--results DIR]

For every scene:

- a Cycles reference (default 1024 spp) rendered with the tests' harness
  (tests/support/cycles_reference.py, in its own process, seed 12345), cached under
  benchmarks/out/equal_time/ref/ by the .blend's content hash, the resolution and the
  samples;
- Cycles as a whole process (benchmarks/cycles_process.py: import bpy, open the .blend,
  configure Cycles as the harness does, render N spp to an EXR, exit), at several N;
- Tessera as a whole process (`tessera render SCENE.blend -o OUT.exr --samples N
  --strategy S ...`), at several N, each cold (a fresh, empty --precompute-cache-dir)
  and then warm (the same folder again, so everything cacheable is read back).

Time is wall time from spawning the process to the image file's last write (its mtime);
the time to the process's exit is kept too. relMSE = mean((x - ref)^2 / (ref^2 + 0.01))
over RGB (tessera.core.metrics.relmse). Each Tessera variant's relMSE at Cycles' time T is
interpolated linearly on log(relMSE) against log(time) between the two measured renders
around T; outside the measured times it is not extrapolated: the table says "< range" or
"> range". A second table does the same the other way round (each Tessera render's relMSE
over Cycles' interpolated at its time), which still says something when the two ranges
barely overlap.

Camera samples per second: Tessera's as its stats report (`samples_per_second`: camera
samples over the time of its render stage); for both renderers also the slope of a
least-squares line of whole-process time against spp, W*H / slope (what a sample costs
once the fixed start-up, the intercept, is paid). Cycles has no stats, so its figure is
that slope only.

Writes to benchmarks/out/equal_time/<tag>/: table.md, results.json, one log-log plot per
scene (plot_<scene>.png) and one equal-time crop strip per scene (crops_<scene>.png);
--results DIR copies table.md and the PNGs there. Never part of pytest's default run.
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime
import hashlib
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
OUT = os.path.join(HERE, "out", "equal_time")
BLENDS = os.path.join(ROOT, "sample_blends")
PY = sys.executable
TESSERA = os.path.join(os.path.dirname(PY), "tessera")
BENCH_SCENES = ["metal_sun", "window_room", "character", "clutter",
                "diffuse", "glossy", "occlusion", "principled"]
REF_SEED = 12345
MAX_CROP = (200, 150)     # pixels of each equal-time crop


def _resolution(text: str) -> tuple[int, int]:
    w, h = (int(x) for x in text.lower().split("x"))
    return w, h


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__)
    p.add_argument("--scenes", nargs="*", default=BENCH_SCENES[:4],
                   help="sample_blends/NAME.blend or paths to .blend files")
    p.add_argument("--resolution", type=_resolution, default=(640, 480), metavar="WxH")
    p.add_argument("--reference-samples", type=int, default=1024)
    p.add_argument("--cycles-samples", type=int, nargs="+", default=[16, 32, 64, 128, 256])
    p.add_argument("--tessera-samples", type=int, nargs="+", default=[2, 4, 8, 16, 32])
    p.add_argument("--strategies", nargs="+", default=["regions", "mis"],
                   help="Tessera variants: a strategy, optionally with options after a "
                        "colon (auto:no-adaptive-sampling,light-samples=4)")
    p.add_argument("--no-warm", action="store_true", help="cold renders only")
    p.add_argument("--cycles-adaptive", action="store_true",
                   help="Cycles with its default adaptive sampling (noise threshold 0.01, "
                        "automatic min samples) instead of none")
    p.add_argument("--repeats", type=int, default=1,
                   help="renders per configuration (seeds 1..R); medians are used")
    p.add_argument("--threads", type=int, default=0, help="both renderers; 0 = all cores")
    p.add_argument("--hd-scene", default=None,
                   help="also render this scene at 1920x1080 with few samples")
    p.add_argument("--hd-reference-samples", type=int, default=256)
    p.add_argument("--hd-cycles-samples", type=int, nargs="+", default=[8, 32])
    p.add_argument("--hd-tessera-samples", type=int, nargs="+", default=[1, 4])
    p.add_argument("--crop", default="0.33,0.33,0.34,0.34", metavar="X,Y,W,H",
                   help="the crop of the equal-time strips, as fractions of the image "
                        "(at most 200x150 pixels around its centre are shown, 1:1)")
    p.add_argument("--replot", action="store_true",
                   help="redo table, plots and crops from this tag's results.json and renders")
    p.add_argument("--quick", action="store_true",
                   help="smoke check: 32x24, few samples, one repeat (numbers mean nothing)")
    p.add_argument("--tag", default=None, help="output folder name (default: from the date)")
    p.add_argument("--results", default=None, help="copy table.md and the PNGs here")
    p.add_argument("--no-plots", action="store_true")
    a = p.parse_args(argv)
    if a.quick:
        a.resolution = (32, 24)
        a.reference_samples = min(a.reference_samples, 64)
        a.cycles_samples = [1, 2, 4]
        a.tessera_samples = [1, 2]
        a.repeats = 1
        a.hd_reference_samples, a.hd_cycles_samples, a.hd_tessera_samples = 16, [1, 2], [1]
    return a


# ------------------------------------------------------------------ processes

@dataclasses.dataclass
class Run:
    renderer: str          # "cycles" or "tessera"
    variant: str           # "cycles", "regions cold", "mis warm", ...
    samples: int
    seed: int
    seconds: float         # spawn -> image file written (its mtime)
    exit_seconds: float    # spawn -> process exited
    peak_rss_mib: float
    relmse: float = math.nan
    stats: dict | None = None
    image: str = ""


def timed_process(cmd: list[str], output: str, log: str) -> tuple[float, float, float]:
    """Run cmd; (seconds to `output`'s last write, seconds to exit, peak RSS MiB)."""
    if os.path.exists(output):
        os.remove(output)
    with open(log, "w") as f:
        t0_ns = time.time_ns()
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=ROOT)
        _, status, usage = os.wait4(p.pid, 0)
        exit_s = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode != 0 or not os.path.exists(output):
        with open(log) as f:
            tail = f.read()[-2000:]
        raise RuntimeError(f"{' '.join(cmd)} failed ({p.returncode}):\n{tail}")
    written = (os.stat(output).st_mtime_ns - t0_ns) / 1e9
    return min(written, exit_s), exit_s, usage.ru_maxrss / 1024.0


def blend_hash(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:16]


def reference(blend: str, name: str, res, samples: int, threads: int):
    from tessera.core.image_io import read_image
    folder = os.path.join(OUT, "ref")
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, f"{name}_{blend_hash(blend)}_{res[0]}x{res[1]}_{samples}.exr")
    if not os.path.exists(path):
        print(f"  {name}: Cycles reference, {samples} spp at {res[0]}x{res[1]}...",
              file=sys.stderr, flush=True)
        tmp = path + ".tmp.exr"
        s, _, _ = timed_process([PY, os.path.join(HERE, "cycles_process.py"), blend, tmp,
                                 "--samples", str(samples), "--seed", str(REF_SEED),
                                 "--resolution", f"{res[0]}x{res[1]}",
                                 "--threads", str(threads), "--reference"],
                                tmp, path + ".log")
        os.replace(tmp, path)
        print(f"    {s:.1f} s", file=sys.stderr, flush=True)
    return read_image(path)


def cycles_run(blend, res, samples, seed, threads, work, adaptive=False) -> Run:
    out = os.path.join(work, f"cycles_{samples}_{seed}.exr")
    s, e, rss = timed_process([PY, os.path.join(HERE, "cycles_process.py"), blend, out,
                               "--samples", str(samples), "--seed", str(seed),
                               "--resolution", f"{res[0]}x{res[1]}", "--threads", str(threads)]
                              + (["--adaptive"] if adaptive else []),
                              out, out + ".log")
    return Run("cycles", "cycles", samples, seed, s, e, rss, image=out)


def variant_options(variant: str) -> list[str]:
    """`tessera render` options of a --strategies entry: "auto", or "auto:no-adaptive-
    sampling,light-samples=4" (each option after the colon, without its leading --)."""
    name, _, extra = variant.partition(":")
    options = ["--strategy", name]
    for flag in filter(None, extra.split(",")):
        key, _, value = flag.partition("=")
        options += [f"--{key}"] + ([value] if value else [])
    return options


def tessera_run(blend, res, samples, seed, threads, strategy, cache_dir, temp, work) -> Run:
    tag = strategy.replace(":", "_").replace(",", "_").replace("=", "")
    out = os.path.join(work, f"tessera_{tag}_{temp}_{samples}_{seed}.exr")
    stats = out + ".json"
    s, e, rss = timed_process([TESSERA, "render", blend, "-o", out, "--samples", str(samples),
                               *variant_options(strategy), "--seed", str(seed), "--quiet",
                               "--stats-json", stats, "--resolution", f"{res[0]}x{res[1]}",
                               "--threads", str(threads), "--precompute-cache-dir", cache_dir],
                              out, out + ".log")
    with open(stats) as f:
        st = json.load(f)
    return Run("tessera", f"{strategy} {temp}", samples, seed, s, e, rss, stats=st, image=out)


# ------------------------------------------------------------------ analysis

def curve(runs: list[Run]) -> list[tuple[int, float, float]]:
    """(spp, median seconds, median relMSE) per sample count, by sample count."""
    by = {}
    for r in runs:
        by.setdefault(r.samples, []).append(r)
    pts = [(n, statistics.median(r.seconds for r in rs), statistics.median(r.relmse for r in rs))
           for n, rs in by.items()]
    return sorted(pts)


def at_time(pts, t: float):
    """relMSE at time t on the log-log curve through pts (in sample order; the first
    segment whose times enclose t); ('<'|'>', None) outside the measured times."""
    times = [p[1] for p in pts]
    if not pts or t < min(times):
        return "<", None
    if t > max(times):
        return ">", None
    for (n0, t0, e0), (n1, t1, e1) in zip(pts, pts[1:]):
        if min(t0, t1) <= t <= max(t0, t1):
            if t1 == t0:
                return "", math.sqrt(e0 * e1)
            f = (math.log(t) - math.log(t0)) / (math.log(t1) - math.log(t0))
            return "", math.exp(math.log(e0) + f * (math.log(e1) - math.log(e0)))
    return "", pts[[p[1] for p in pts].index(t)][2]    # t is the only point's time


def slope_rate(runs: list[Run], pixels: int):
    """Camera samples/s from the least-squares slope of whole-process time against spp,
    and the intercept (the fixed start-up); None with fewer than two sample counts."""
    xs = [r.samples for r in runs]
    ys = [r.seconds for r in runs]
    if len(set(xs)) < 2:
        return None, None
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    b = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
    return (pixels / b if b > 0 else math.inf), my - b * mx


def srgb(rgb):
    import numpy as np
    x = np.clip(np.asarray(rgb, np.float64)[..., :3], 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def fmt(x, spec=".3e"):
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


# ------------------------------------------------------------------ one case

def run_case(a, name, blend, res, ref_samples, cyc_samples, tess_samples, work, label):
    from tessera.core.image_io import read_image
    from tessera.core.metrics import relmse
    ref = reference(blend, name, res, ref_samples, a.threads)
    runs: list[Run] = []
    seeds = range(1, a.repeats + 1)
    for n in cyc_samples:
        for seed in seeds:
            r = cycles_run(blend, res, n, seed, a.threads, work, a.cycles_adaptive)
            r.relmse = relmse(read_image(r.image), ref)
            print(f"  {label}: cycles {n} spp seed {seed}: {r.seconds:.2f} s, relMSE {r.relmse:.3e}",
                  file=sys.stderr, flush=True)
            runs.append(r)
    for strategy in a.strategies:
        for n in tess_samples:
            for seed in seeds:
                cache = tempfile.mkdtemp(prefix=f"pc_{name}_", dir=work)
                temps = ["cold"] + ([] if a.no_warm else ["warm"])
                for temp in temps:
                    r = tessera_run(blend, res, n, seed, a.threads, strategy, cache, temp, work)
                    r.relmse = relmse(read_image(r.image), ref)
                    print(f"  {label}: {r.variant} {n} spp seed {seed}: {r.seconds:.2f} s, "
                          f"relMSE {r.relmse:.3e}, {r.stats.get('samples_per_second', 0):.0f} spp/s (stats)",
                          file=sys.stderr, flush=True)
                    runs.append(r)
                shutil.rmtree(cache, ignore_errors=True)
    return ref, runs


def summarize(label, res, runs, ref_samples):
    """Rows of the equal-time table and the per-variant rates for one case."""
    pixels = res[0] * res[1]
    variants = sorted({r.variant for r in runs if r.renderer == "tessera"})
    cyc = [r for r in runs if r.renderer == "cycles"]
    curves = {v: curve([r for r in runs if r.variant == v]) for v in ["cycles"] + variants}
    rows = []
    for n, t, e in curves["cycles"]:
        cells = []
        for v in variants:
            side, ev = at_time(curves[v], t)
            cells.append(f"{ev / e:.2f}" if ev is not None else ("< range" if side == "<" else "> range"))
        rows.append([label, f"{res[0]}x{res[1]}", n, f"{t:.1f}", f"{e:.3e}"] + cells)
    # the other way round: each Tessera render against Cycles at its time
    back = []
    for v in variants:
        for n, t, e in curves[v]:
            side, ec = at_time(curves["cycles"], t)
            back.append([label, v, n, f"{t:.1f}", f"{e:.3e}",
                         f"{e / ec:.2f}" if ec is not None else
                         ("< range" if side == "<" else "> range")])
    rates = []
    c_rate, c_fixed = slope_rate(cyc, pixels)
    rates.append([label, "cycles", fmt(c_rate and c_rate / 1e6, ".3f"), "",
                  fmt(c_fixed, ".1f"), f"{max(r.peak_rss_mib for r in cyc):.0f}",
                  f"{min(r.seconds for r in cyc):.1f}–{max(r.seconds for r in cyc):.1f}", ""])
    for v in variants:
        vr = [r for r in runs if r.variant == v]
        rate, fixed = slope_rate(vr, pixels)
        stats_rate = statistics.median(r.stats.get("samples_per_second", 0.0) for r in vr)
        pre = statistics.median(sum(s for k, s in r.stats.get("time", {}).items()
                                    if k not in ("render", "export")) for r in vr)
        rates.append([label, v, fmt(rate and rate / 1e6, ".3f"), f"{stats_rate / 1e6:.3f}",
                      fmt(fixed, ".1f"), f"{max(r.peak_rss_mib for r in vr):.0f}",
                      f"{min(r.seconds for r in vr):.1f}–{max(r.seconds for r in vr):.1f}",
                      f"{pre:.1f}"])
    return variants, curves, rows, back, rates


def plot(path, label, curves, res):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5.2, 3.6), dpi=90)
    for v, pts in curves.items():
        if not pts:
            continue
        style = dict(color="black", lw=2, marker="s") if v == "cycles" else dict(
            marker="o", ls="--" if v.endswith("cold") else "-")
        ax.plot([p[1] for p in pts], [p[2] for p in pts], label=v, **style)
        for n, t, e in pts:
            ax.annotate(str(n), (t, e), fontsize=6, xytext=(2, 2), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("whole-process wall time (s)")
    ax.set_ylabel("relMSE")
    ax.set_title(f"{label}, {res[0]}x{res[1]} (labels: spp)", fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def crops(path, label, ref, runs, curves, crop, res):
    """One strip: the reference, then Cycles and each Tessera variant at about equal time
    (the Cycles run nearest the middle of the times where all variants were measured),
    the same crop of each, sRGB, clipped."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from tessera.core.image_io import read_image
    cyc = [r for r in runs if r.renderer == "cycles"]
    tvars = [v for v in curves if v != "cycles"]
    lo = max([min(p[1] for p in curves[v]) for v in tvars if curves[v]] + [0.0])
    hi = min([max(p[1] for p in curves[v]) for v in tvars if curves[v]] + [math.inf])
    inside = [r for r in cyc if lo <= r.seconds <= hi] or cyc
    mid = math.sqrt(lo * hi) if hi < math.inf and lo > 0 else statistics.median(r.seconds for r in cyc)
    c = min(inside, key=lambda r: abs(math.log(r.seconds / mid)))
    picks = [("reference", None, ref)] + [(f"cycles {c.samples} spp", c, None)]
    for v in tvars:
        vr = [r for r in runs if r.variant == v]
        r = min(vr, key=lambda r: abs(math.log(r.seconds / c.seconds)))
        picks.append((f"{v} {r.samples} spp", r, None))
    fx, fy, fw, fh = (float(x) for x in crop.split(","))
    w, h = res
    x0, y0 = int(fx * w), int(fy * h)
    x1, y1 = max(x0 + 1, int((fx + fw) * w)), max(y0 + 1, int((fy + fh) * h))
    # shown at one image pixel per screen pixel (noise is what is compared), so at most
    # MAX_CROP pixels around the crop's centre
    cx, cy = (x0 + x1) // 2, (y0 + y1) // 2
    cw, ch = min(x1 - x0, MAX_CROP[0]), min(y1 - y0, MAX_CROP[1])
    x0, y0 = cx - cw // 2, cy - ch // 2
    x1, y1 = x0 + cw, y0 + ch
    dpi = 100
    fig, axes = plt.subplots(1, len(picks), figsize=(len(picks) * (cw + 12) / dpi,
                                                     (ch + 60) / dpi), dpi=dpi)
    for ax, (title, r, img) in zip(axes, picks):
        img = read_image(r.image) if img is None else img
        ax.imshow(srgb(img[y0:y1, x0:x1]), interpolation="nearest")
        sub = "" if r is None else f"\n{r.seconds:.1f} s, relMSE {r.relmse:.2e}"
        ax.set_title(title + sub, fontsize=6)
        ax.axis("off")
    fig.suptitle(f"{label}: equal-time crops (x {x0}-{x1}, y {y0}-{y1}, 1:1)", fontsize=7)
    fig.subplots_adjust(left=0.005, right=0.995, bottom=0.01, top=1 - 45 / (ch + 60), wspace=0.05)
    fig.savefig(path)
    plt.close(fig)


def table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(x) for x in row) + " |" for row in rows]
    return "\n".join(lines)


# ------------------------------------------------------------------ main

def main(argv=None) -> int:
    a = parse_args(argv)
    tag = a.tag or (datetime.date.today().isoformat() + ("-quick" if a.quick else
                                                         f"-{a.resolution[0]}x{a.resolution[1]}"))
    outdir = os.path.join(OUT, tag)
    work = os.path.join(outdir, "renders")
    os.makedirs(work, exist_ok=True)
    cases = []
    for s in a.scenes:
        blend = s if s.endswith(".blend") else os.path.join(BLENDS, s + ".blend")
        name = os.path.splitext(os.path.basename(blend))[0]
        cases.append((name, name, os.path.abspath(blend), a.resolution, a.reference_samples,
                      a.cycles_samples, a.tessera_samples))
    if a.hd_scene:
        hd = (64, 36) if a.quick else (1920, 1080)
        s = a.hd_scene
        blend = s if s.endswith(".blend") else os.path.join(BLENDS, s + ".blend")
        name = os.path.splitext(os.path.basename(blend))[0]
        cases.append((name, name + " HD", os.path.abspath(blend), hd, a.hd_reference_samples,
                      a.hd_cycles_samples, a.hd_tessera_samples))
    all_rows, all_back, all_rates, record = [], [], [], []
    variants = []
    previous = {}
    if a.replot:
        with open(os.path.join(outdir, "results.json")) as f:
            previous = {c["label"]: c for c in json.load(f)["cases"]}
    for name, label, blend, res, ref_samples, cyc_samples, tess_samples in cases:
        if a.replot:
            ref = reference(blend, name, res, ref_samples, a.threads)
            runs = [Run(**(d | {"image": os.path.join(outdir, d["image"])}))
                    for d in previous[label]["runs"]]
        else:
            ref, runs = run_case(a, name, blend, res, ref_samples, cyc_samples, tess_samples,
                                 work, label)
        variants, curves, rows, back, rates = summarize(label, res, runs, ref_samples)
        all_rows += rows
        all_back += back
        all_rates += rates
        slug = label.replace(" ", "_")
        if not a.no_plots:
            plot(os.path.join(outdir, f"plot_{slug}.png"), label, curves, res)
            crops(os.path.join(outdir, f"crops_{slug}.png"), label, ref, runs, curves, a.crop, res)
        record.append(dict(scene=name, label=label, resolution=res, reference_samples=ref_samples,
                           runs=[dataclasses.asdict(r) | {
                               "image": os.path.relpath(r.image, outdir),
                               "stats": None if r.stats is None else {
                                   "samples_per_second": r.stats.get("samples_per_second"),
                                   "time": r.stats.get("time"),
                                   "strategy": r.stats.get("strategy"),
                                   "light_samples": r.stats.get("light_samples"),
                                   "samples_per_pixel": r.stats.get("samples_per_pixel"),
                                   "adaptive": r.stats.get("adaptive"),
                                   "cache_hits": {
                                       b["stage"]: b["cache_hit"] for b in r.stats.get("build", [])
                                       if b.get("cache_hit") is not None}}}
                               for r in runs]))
    head = (f"Equal time, whole process — {datetime.date.today().isoformat()}, {os.cpu_count()} cores, "
            f"reference Cycles {a.reference_samples} spp (HD: {a.hd_reference_samples}), "
            f"{a.repeats} repeat(s), median times and relMSE per sample count, Cycles "
            + ("with its default adaptive sampling" if a.cycles_adaptive
               else "without adaptive sampling"))
    text = [head, "",
            "relMSE of each Tessera variant at Cycles' whole-process time T, ÷ Cycles' relMSE "
            "at T (log-log interpolation between measured renders; no extrapolation):", "",
            table(["scene", "res", "Cycles spp", "T s", "Cycles relMSE"]
                  + [f"{v} ÷ Cycles" for v in variants], all_rows), "",
            "The other way round: each Tessera render's relMSE ÷ Cycles' at the same "
            "whole-process time (the same interpolation, of Cycles' renders):", "",
            table(["scene", "variant", "Tessera spp", "T s", "Tessera relMSE", "÷ Cycles at T"],
                  all_back), "",
            "Camera samples per second (M/s). 'slope': W·H ÷ the least-squares slope of "
            "whole-process seconds against spp (the intercept is the fixed start-up); "
            "'stats': Tessera's samples_per_second (its render stage only). 'pre s': Tessera's "
            "median build time (BVH, tessellation, maps, visibility; export not included).", "",
            table(["scene", "renderer", "M samples/s (slope)", "M samples/s (stats)",
                   "fixed s (intercept)", "peak RSS MiB", "wall s", "pre s"], all_rates)]
    out = "\n".join(text) + "\n"
    print(out)
    with open(os.path.join(outdir, "table.md"), "w") as f:
        f.write(out)
    with open(os.path.join(outdir, "results.json"), "w") as f:
        json.dump(dict(args=vars(a), cases=record), f, indent=1, default=str)
    if a.results:
        os.makedirs(a.results, exist_ok=True)
        for fn in os.listdir(outdir):
            if fn.endswith(".png") or fn == "table.md":
                shutil.copy(os.path.join(outdir, fn), os.path.join(a.results, fn))
    print(f"(written to {os.path.relpath(outdir, ROOT)})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
