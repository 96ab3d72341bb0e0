"""Tessera: HDRI direct lighting by product importance sampling, as a Blender render engine.

The repository root is both the Blender extension and the Python package `tessera`.
Importing it must not require bpy (core/ is used without Blender).

The render engine, its settings and panels are not registered yet (the extension issue
brings them); until then enabling the extension adds nothing, and the `tessera` command
is the way to render.
"""


def register():
    pass


def unregister():
    pass
