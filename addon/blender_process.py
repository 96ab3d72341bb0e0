"""A short bpy script run by a separate Blender: for what must not happen inside the
user's own (a render started inside a render, data made in the user's file).

The separate process is the Blender binary in background mode, or, under the bpy
module, the same Python (which imports bpy)."""
from __future__ import annotations

import os
import subprocess
import sys


def run_script(script: str, args: list, output: str, failure: str,
               timeout: float = 1800) -> None:
    """Run `script` with `args` after "--" in a separate Blender; it must write `output`.
    Raises SceneError("{failure} (the process's last line)") when it does not."""
    import bpy
    from ..core.scene import SceneError
    args = [str(a) for a in args]
    binary = bpy.app.binary_path
    if binary and os.path.basename(binary).lower().startswith("blender"):
        cmd = [binary, "-b", "--factory-startup", "--python-expr", script, "--", *args]
    else:
        cmd = [sys.executable, "-c", script, "--", *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if done.returncode != 0 or not os.path.isfile(output):
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
        raise SceneError(f"{failure} ({tail[0]})")
