"""Run as a script inside the bpy module: F12-render a .blend N times with Tessera in one
Blender process (1 sample, 50 %) and print the resident memory after each render:
"RSS <resident MiB> <private MiB>".

    python tests/support/f12_memory_probe.py SCENE.blend N

The private part (RssAnon) is what the process itself holds: the renders' arrays, Python's
and Blender's heaps. The rest is pages of mapped library files, which the kernel maps and
drops as its page cache allows: the same build measured 231 MiB of them in one checkout
and 437 MiB in a fresh clone whose files were just written, so they say nothing about
what a render keeps.

Linux only (it reads /proc/self/status). tests/test_engine.py and benchmarks/memory.py
run it.
"""
import sys

import bpy
import tessera


def status_mib(*keys: str) -> list[float]:
    found = {}
    for line in open("/proc/self/status"):
        key, _, value = line.partition(":")
        if key in keys:
            found[key] = int(value.split()[0]) / 1024
    return [found.get(k, float("nan")) for k in keys]


tessera.register()
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
scene = bpy.context.scene
scene.render.engine = "TESSERA"
scene.tessera.samples = 1
scene.render.resolution_percentage = 50
for _ in range(int(sys.argv[2])):
    bpy.ops.render.render()
    print("RSS", *status_mib("VmRSS", "RssAnon"), flush=True)
