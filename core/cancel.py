"""Stopping a scene's build on request: what the build stages raise when their caller's
`should_stop` says yes (Esc in Blender while the maps are being computed)."""
from __future__ import annotations

from typing import Callable, Optional


class RenderCancelled(Exception):
    """The caller's stop request came while the scene's precomputation was being built."""


def check(should_stop: Optional[Callable[[], bool]]) -> None:
    if should_stop is not None and should_stop():
        raise RenderCancelled("render cancelled while preparing the scene")
