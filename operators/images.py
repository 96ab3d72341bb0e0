"""Float images in bpy.data.images that the operators write their pictures into."""
from __future__ import annotations

import bpy
import numpy as np

# Tessera's values are scene linear (Blender hands over HDRIs in scene linear); the role
# follows a custom OCIO config, the named space is the default config's name for it
LINEAR_SPACES = ("scene_linear", "Linear Rec.709")
# images Blender fills itself: their pixels cannot be written
_READ_ONLY_TYPES = {"RENDER_RESULT", "COMPOSITING"}


def write_float_image(name: str, rgba: np.ndarray) -> bpy.types.Image:
    """Put rgba ((H, W, 4) float, linear, row 0 at the top) into the image `name`,
    creating it, or reusing and resizing the one of that name. Raises ValueError when
    that image cannot hold it."""
    if not name.strip():
        raise ValueError("give the image a name")
    rgba = np.asarray(rgba, np.float32)
    h, w = rgba.shape[:2]
    image = _float_image(name, w, h)
    channels = image.channels
    if channels not in (3, 4) or len(image.pixels) != w * h * channels:
        raise ValueError(f"image {name!r} cannot be resized to {w}x{h}; choose another name")
    # Blender stores rows bottom first
    image.pixels.foreach_set(np.ascontiguousarray(rgba[::-1, :, :channels]).reshape(-1))
    image.update()
    return image


def _float_image(name: str, w: int, h: int) -> bpy.types.Image:
    image = bpy.data.images.get(name)
    if image is None:
        image = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True)
    elif image.type in _READ_ONLY_TYPES or image.library is not None:
        raise ValueError(f"image {name!r} is Blender's own or linked; choose another name")
    elif image.source == "GENERATED":
        if not image.use_generated_float:
            image.use_generated_float = True
        if (image.generated_width, image.generated_height) != (w, h):
            # the generated size, not scale(): a regenerated buffer must keep it
            image.generated_width, image.generated_height = w, h
        elif tuple(image.size) != (w, h):
            image.scale(w, h)
    elif not image.is_float:
        raise ValueError(f"image {name!r} is an 8-bit image file: it would clip the "
                         "render; choose another name")
    elif tuple(image.size) != (w, h):
        image.scale(w, h)
    _make_linear(image)
    return image


def _make_linear(image) -> None:
    settings = image.colorspace_settings
    if settings.name in LINEAR_SPACES:
        return
    names = {item.identifier for item in settings.bl_rna.properties["name"].enum_items}
    for space in LINEAR_SPACES:
        if space in names:
            # assigning a colour space reloads or regenerates the buffer: before the pixels
            settings.name = space
            return


def show_image(context, image) -> None:
    """Show the image in an Image Editor that shows nothing, a render result or this
    image already; other editors (and pinned ones) keep what the user put there."""
    screen = getattr(context, "screen", None)
    if screen is None:
        return
    for area in screen.areas:
        if area.type != "IMAGE_EDITOR":
            continue
        space = area.spaces.active
        shown = space.image
        if getattr(space, "use_image_pin", False):
            continue
        if shown is None or shown == image or shown.type == "RENDER_RESULT":
            space.image = image
            area.tag_redraw()
            return
