"""Settings stored in the .blend (``scene.expressive``)."""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty


def _refresh_descriptor_update(self, context):
    from ..blender import frame_refresh
    frame_refresh.on_toggle(self, context)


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
    # -- descriptor (thesis 4.3) ------------------------------------------
    foreshortening: FloatProperty(
        name="Foreshortening",
        description="How much curvature grows toward silhouettes: 1 is the exact height-field "
                    "curvature (unbounded at silhouettes), 0 ignores foreshortening. "
                    "The authors' own shader uses 0.4",
        default=0.4, min=0.0, soft_max=1.0,
    )
    iterations: IntProperty(
        name="Scale (Iterations)",
        description="Anisotropic diffusion steps: more steps show coarser shape features, "
                    "fewer show fine detail. Detail follows the on-screen size of objects",
        default=10, min=0, soft_max=60,
    )
    descriptor_type: EnumProperty(
        name="Descriptor",
        description="Which curvature descriptor Compute Descriptor makes",
        items=[('VIEW', "View-Dependent", "Screen-space curvature from the normal and depth of "
                "the frame, with automatic level of detail (thesis 4.3)"),
               ('HYBRID', "Apparent Relief", "Object-space principal directions (run Compute "
                "Object Curvature first) with a view-dependent strength (thesis 4.2)")],
        default='VIEW',
    )
    relief_sigma: FloatProperty(
        name="Relief Scale",
        description="Apparent relief: scale in pixels of the Gaussian derivatives of the normals",
        default=1.0, min=0.1, soft_max=10.0,
    )
    relief_gain: FloatProperty(
        name="Relief Gain",
        description="Apparent relief: gain before the tanh that maps the normal variation to a "
                    "strength in [0, 1]",
        default=10.0, min=0.0, soft_max=100.0,
    )
    backend: EnumProperty(
        name="Backend",
        description="Where the descriptor is computed",
        items=[('AUTO', "Automatic", "The GPU module on a hardware GPU, NumPy otherwise "
                "(a software OpenGL rasteriser is slower than NumPy)"),
               ('NUMPY', "CPU (NumPy)", "The NumPy reference implementation"),
               ('GPU', "GPU", "Blender's gpu module (OpenGL/Vulkan/Metal shaders); falls back to "
                "NumPy with a warning when no GPU context is available")],
        default='AUTO',
    )
    units: EnumProperty(
        name="Units",
        description="Units of the curvature images",
        items=[('PIXEL', "Per Pixel", "Curvature in 1/pixel: the view-dependent measure that "
                "drives the automatic level of detail"),
               ('WORLD', "World", "Curvature in 1/(world unit), from the camera's pixel size")],
        default='PIXEL',
    )
    importance_mode: EnumProperty(
        name="Importance",
        description="Where to keep fine detail (the diffusion scale varies per pixel)",
        items=[('NONE', "Uniform", "The same scale everywhere"),
               ('DEPTH', "Focus Distance", "Fine detail at the focus distance, coarser away from it"),
               ('IMAGE', "Image", "A painted greyscale mask: black keeps detail, white gives the "
                "full scale")],
        default='NONE',
    )
    importance_image: PointerProperty(
        name="Importance Image", type=bpy.types.Image,
        description="Greyscale mask (red channel) of the per-pixel scale, stretched to the frame",
    )
    focus_distance: FloatProperty(
        name="Focus Distance", description="Depth (along the view axis) that keeps full detail",
        default=5.0, min=0.0, subtype='DISTANCE', unit='LENGTH',
    )
    focus_falloff: FloatProperty(
        name="Falloff", description="Depth range over which detail fades to the full scale",
        default=2.0, min=0.001, subtype='DISTANCE', unit='LENGTH',
    )
    descriptor_on_render: BoolProperty(
        name="Descriptor on Render",
        description="While rendering (F12, animation, or blender -b -a), write each frame's "
                    "descriptor as descriptor.<frame>.exr into the output folder. Needs the "
                    "Normal and Z passes and OpenEXR MultiLayer output",
        default=False,
    )
    refresh_descriptor: BoolProperty(
        name="Refresh Descriptor Each Frame",
        description="Recompute the descriptor images from a fast GPU raster before every frame, "
                    "for animation renders (blender -b file.blend -a): each frame's shading then "
                    "reads its own descriptor. Renders started from the interface cannot refresh "
                    "it (their frames run off the main thread)",
        default=False,
        update=_refresh_descriptor_update,
    )
    export_descriptor: BoolProperty(
        name="Descriptor AOVs",
        description="Also write the descriptor (k1, k2, directions, mean, Gaussian, tensor, "
                    "singularities) as named EXR layers beside the passes",
        default=True,
    )


CLASSES = (ExpressiveSettings,)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.expressive = PointerProperty(type=ExpressiveSettings)
    bpy.types.Object.expressive_follow = BoolProperty(
        name="Follow Deformation",
        description="Recompute this mesh's object curvature attributes (expressive_k1, ...) "
                    "on every frame change, animation renders included, so they follow shape "
                    "keys, armatures and other deformation. Costs one curvature estimate per "
                    "frame; for renders from the interface enable Render > Lock Interface",
        default=False,
    )
    from ..blender import object_curvature
    object_curvature.add_handler()


def unregister():
    from ..blender import object_curvature
    object_curvature.remove_handler()
    del bpy.types.Object.expressive_follow
    del bpy.types.Scene.expressive
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
