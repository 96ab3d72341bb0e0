"""Tessera: HDRI direct lighting by product importance sampling, as a Blender render engine.

The repository root is both the Blender extension and the Python package `tessera`.
Importing it must not require bpy (core/ is used without Blender): the Blender parts are
imported by register().
"""
import importlib

# registered in this order, unregistered in reverse: settings first, as the engine,
# panels and operators read them
_BLENDER_MODULES = ("addon.properties", "addon.engine", "addon.ui", "operators")


def _modules():
    return [importlib.import_module(f"{__name__}.{m}") for m in _BLENDER_MODULES]


def register():
    done = []
    try:
        for module in _modules():
            module.register()
            done.append(module)
    except Exception:
        for module in reversed(done):   # a half-registered extension would leave debris
            module.unregister()
        raise


def unregister():
    failure = None
    for module in reversed(_modules()):
        try:
            module.unregister()
        except Exception as e:  # the other modules still let go of what they hold
            failure = failure or e
    if failure is not None:
        raise failure
