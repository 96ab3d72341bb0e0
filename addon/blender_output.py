"""Blender writes its own log lines straight to file descriptors 1 and 2 ('Read blend:
...', a partial write's internals); a headless render's output should carry only what
Tessera says. Errors still reach Python as exceptions."""
from __future__ import annotations

import contextlib
import os
import sys


@contextlib.contextmanager
def blender_stdout_silenced(fds=(1,)):
    """File descriptors `fds` (default: stdout) go to the null device inside the block."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(fd) for fd in fds]
    try:
        with open(os.devnull, "w") as null:
            for fd in fds:
                os.dup2(null.fileno(), fd)
            yield
    finally:
        for fd, copy in zip(fds, saved):
            os.dup2(copy, fd)
            os.close(copy)


def blender_output_silenced():
    """Both of Blender's log streams (1 and 2) silenced."""
    return blender_stdout_silenced((1, 2))
