"""Passes over tiles: when a render adds samples, where, and when it stops.

Each pass adds a few samples to every pixel of the window; inside a pass, tiles are
shaded in parallel threads (NumPy and Embree release the GIL in their heavy calls). Short
first passes give a quick full-frame preview; later ones amortise the per-call overhead.
A render ends at its sample count, its time limit (never before the first pass is
complete, so a time limit never yields a black frame), the caller's stop request, or when
the caller's pass_done says every pixel is done (adaptive sampling).
Callbacks run on the calling thread: Blender allows its render-result calls only there.
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import threading
import time
from typing import Callable, Optional

# how often a render checks its caller's stop request (a cancel is seen this fast)
POLL_SECONDS = 0.05

Tile = tuple[int, int, int, int]          # x0, y0, x1, y1; row 0 at the top


def window_tiles(window: Tile, tile_size: int) -> list[Tile]:
    x0, y0, x1, y1 = window
    return [(x, y, min(x + tile_size, x1), min(y + tile_size, y1))
            for y in range(y0, y1, tile_size) for x in range(x0, x1, tile_size)]


def pass_samples(passes: int, remaining: int, max_pass_samples: int) -> int:
    """Samples per pixel of the pass after `passes` passes: 1, 1, 2, 4, ... up to
    max_pass_samples, never more than `remaining`."""
    return int(min(remaining, max_pass_samples, max(1, 2 ** max(passes - 1, 0))))


@dataclasses.dataclass
class PassOutcome:
    samples: int          # per pixel, in completed passes
    passes: int           # passes in which at least one tile finished
    seconds: float
    cancelled: bool       # the caller's stop request
    time_up: bool
    converged: bool = False   # pass_done said no pixel needs more samples


def run_passes(tiles: list[Tile], shade_tile: Callable[[Tile, int, int], None], *,
               samples: int, time_limit: float, max_pass_samples: int, threads: int,
               should_stop: Optional[Callable[[], bool]] = None,
               tile_done: Optional[Callable[[int, int, int, int], None]] = None,
               pass_done: Optional[Callable[[int, int, float], bool]] = None) -> PassOutcome:
    """Shade `tiles` pass after pass: shade_tile(tile, first_sample, count) adds `count`
    samples from index `first_sample` to each of its pixels (those still sampling).
    samples 0: until the time limit. pass_done(samples, passes, elapsed) follows each
    complete pass; a true return ends the render there (every pixel converged)."""
    t_start = time.perf_counter()
    deadline = t_start + time_limit if time_limit > 0 else None
    target = samples if samples > 0 else None
    stop = threading.Event()          # no more tiles: cancelled, time up or an error
    cancelled = threading.Event()     # the caller's should_stop said so

    def asked_to_stop() -> bool:
        if should_stop is not None and should_stop():
            cancelled.set()
        return cancelled.is_set()
    done_samples = 0
    passes = 0
    converged = False

    def run_tile(tile, s0: int, count: int) -> bool:
        # the first pass always completes; a user's cancel (`stop`, set by the calling
        # thread) stops at once
        late = deadline is not None and s0 > 0 and time.perf_counter() >= deadline
        if stop.is_set() or late:
            stop.set()
            return False
        shade_tile(tile, s0, count)
        return True

    pool = concurrent.futures.ThreadPoolExecutor(max_workers=threads) if threads > 1 else None
    try:
        while not stop.is_set():
            remaining = (target - done_samples) if target is not None else max_pass_samples
            if remaining <= 0:
                break
            count = pass_samples(passes, remaining, max_pass_samples)
            finished = _run_pass(pool, tiles, lambda t: run_tile(t, done_samples, count),
                                 tile_done, asked_to_stop, stop)
            if any(finished):
                passes += 1
            if not all(finished):
                break
            done_samples += count
            if pass_done is not None and pass_done(done_samples, passes,
                                                   time.perf_counter() - t_start):
                converged = True
                break
    except BaseException:
        stop.set()          # queued tiles return at once (Ctrl-C, an error in a tile)
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    return PassOutcome(done_samples, passes, time.perf_counter() - t_start, cancelled.is_set(),
                       time_up=stop.is_set() and not cancelled.is_set(), converged=converged)


def _run_pass(pool, tiles, run_tile, tile_done, should_stop, stop) -> list[bool]:
    """Shade every tile once; True for each tile that finished.

    `tile_done` runs as each tile finishes, `should_stop` at least every POLL_SECONDS,
    which then stops the tiles not yet started."""
    def cancelled() -> bool:
        if should_stop is not None and not stop.is_set() and should_stop():
            stop.set()
        return stop.is_set()

    if pool is None:
        finished = []
        for tile in tiles:
            ok = not cancelled() and run_tile(tile)
            finished.append(ok)
            if ok and tile_done is not None:
                tile_done(*tile)
        return finished
    futures = {pool.submit(run_tile, tile): i for i, tile in enumerate(tiles)}
    finished = [False] * len(tiles)
    pending = set(futures)
    while pending:
        done, pending = concurrent.futures.wait(pending, timeout=POLL_SECONDS,
                                                return_when=concurrent.futures.FIRST_COMPLETED)
        for f in done:
            i = futures[f]
            finished[i] = f.result()       # re-raises a tile's error here
            if finished[i] and tile_done is not None:
                tile_done(*tiles[i])
        cancelled()
    return finished
