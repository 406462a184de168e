"""Settings stored in the .blend (``scene.expressive``)."""

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, PointerProperty, StringProperty


class ExpressiveSettings(bpy.types.PropertyGroup):
    output_dir: StringProperty(
        name="Output Folder",
        description="Folder for exported passes and descriptors; '//' is the folder of the .blend file",
        default="//expressive/",
        subtype='DIR_PATH',
    )
    frames: EnumProperty(
        name="Frames",
        description="Which frames to export",
        items=[('CURRENT', "Current Frame", "Export the current frame only"),
               ('RANGE', "Frame Range", "Export the scene's frame range (start, end, step)")],
        default='CURRENT',
    )
    engine: EnumProperty(
        name="Engine",
        description="Render engine used for the passes",
        items=[('SCENE', "Scene Engine", "Use the scene's render engine (EEVEE or Cycles)"),
               ('EEVEE', "EEVEE", "Render the passes with EEVEE"),
               ('CYCLES', "Cycles", "Render the passes with Cycles")],
        default='SCENE',
    )
    samples: IntProperty(
        name="Samples",
        description="Render samples for the passes (0 keeps the scene's setting). "
                    "Normal and depth need few samples",
        default=0, min=0, soft_max=64,
    )
    overwrite: BoolProperty(
        name="Overwrite",
        description="Replace pass files that already exist in the output folder "
                    "(off: existing frames are skipped and kept)",
        default=False,
    )


CLASSES = (ExpressiveSettings,)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.expressive = PointerProperty(type=ExpressiveSettings)


def unregister():
    del bpy.types.Scene.expressive
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
