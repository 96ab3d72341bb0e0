"""Run as a script inside the bpy module: F12-render a .blend N times with Tessera in one
Blender process (1 sample, 50 %) and print the resident memory after each render.

    python tests/support/f12_memory_probe.py SCENE.blend N

Linux only (it reads /proc/self/status). tests/test_engine.py and benchmarks/memory.py
run it.
"""
import sys

import bpy
import tessera


def rss_mib() -> float:
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS"):
            return int(line.split()[1]) / 1024
    return float("nan")


tessera.register()
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
scene = bpy.context.scene
scene.render.engine = "TESSERA"
scene.tessera.samples = 1
scene.render.resolution_percentage = 50
for _ in range(int(sys.argv[2])):
    bpy.ops.render.render()
    print("RSS", rss_mib(), flush=True)
