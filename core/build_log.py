"""What a render built before its first sample, and why it skipped the rest.

One `BuildStage` per stage of the plan (BVH, environment tables, tessellation,
convolution maps, visibility cache, strategy): its time, what it built or why it was
skipped, and whether the precompute cache had it. The Render Properties, the command
line and --stats-json all show this one log.
"""
from __future__ import annotations

import contextlib
import dataclasses
import time
from typing import Optional


@dataclasses.dataclass
class BuildStage:
    name: str                        # "bvh", "environment", "tessellation", ...
    seconds: float = 0.0
    built: Optional[str] = None      # what was built, for a person to read
    skipped: Optional[str] = None    # why it was not
    # precompute-cache reads of this stage: None when it has no disk entry, else
    # {"kind", "hit", "seconds", "bytes", "rebuilt"} per entry
    cache: Optional[list] = None
    details: dict = dataclasses.field(default_factory=dict)   # numbers of the stage

    @property
    def cache_hit(self) -> Optional[bool]:
        """True when every disk entry of the stage was read back; None without entries."""
        if not self.cache:
            return None
        return all(c["hit"] for c in self.cache)

    def to_json(self) -> dict:
        return {"stage": self.name, "seconds": self.seconds, "built": self.built,
                "skipped": self.skipped, "cache_hit": self.cache_hit,
                "cache": self.cache, **({"details": self.details} if self.details else {})}


class BuildLog:
    def __init__(self):
        self.stages: list[BuildStage] = []

    @contextlib.contextmanager
    def stage(self, name: str, cache=None):
        """Time the block as stage `name`; the block fills in the yielded BuildStage.
        With `cache` (a PrecomputeCache), its reads and writes in the block are recorded."""
        entry = BuildStage(name)
        first_call = len(cache.calls) if cache is not None else 0
        t0 = time.perf_counter()
        try:
            yield entry
        finally:
            entry.seconds = time.perf_counter() - t0
            if cache is not None:
                calls = cache.calls[first_call:]
                if calls:
                    entry.cache = [{k: c[k] for k in ("kind", "hit", "seconds", "bytes",
                                                      "rebuilt")} for c in calls]
            self.stages.append(entry)

    def find(self, name: str) -> Optional[BuildStage]:
        return next((s for s in self.stages if s.name == name), None)

    @property
    def timings(self) -> dict[str, float]:
        return {s.name: s.seconds for s in self.stages}

    @property
    def built(self) -> list[str]:
        return [s.built for s in self.stages if s.built]

    @property
    def skipped(self) -> list[str]:
        return [s.skipped for s in self.stages if s.skipped]

    @property
    def seconds(self) -> float:
        return sum(s.seconds for s in self.stages)

    def to_json(self) -> list[dict]:
        return [s.to_json() for s in self.stages]

    def lines(self) -> list[str]:
        """One line per stage, for a console or the Info editor."""
        out = []
        for s in self.stages:
            what = s.built or (f"skipped: {s.skipped}" if s.skipped else "")
            hit = {True: ", from the cache", False: ", built"}.get(s.cache_hit, "")
            out.append(f"{s.name}: {s.seconds:.2f} s{hit}" + (f" - {what}" if what else ""))
        return out
