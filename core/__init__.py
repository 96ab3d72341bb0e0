# Tessera's version: blender_manifest.toml and pyproject.toml say the same (tested)
__version__ = "0.1.0"
