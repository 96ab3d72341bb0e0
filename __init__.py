"""Tessera: HDRI direct lighting by product importance sampling, as a Blender render engine.

The repository root is both the Blender extension and the Python package `tessera`.
Importing it must not require bpy (core/ is used without Blender); register() does.
"""


def register():
    from .addon import registration
    registration.register()


def unregister():
    from .addon import registration
    registration.unregister()
