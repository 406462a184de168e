"""Settings stored in the .blend (``scene.expressive``)."""

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       FloatVectorProperty, IntProperty, PointerProperty, StringProperty)


def _refresh_descriptor_update(self, context):
    from ..blender.pipeline import frame_refresh
    frame_refresh.on_toggle(self, context)


def _viewport_descriptor_update(self, context):
    from ..blender.pipeline import viewport
    viewport.on_toggle(self, context)


def _enabled_update(self, context):
    """The master toggle turns on the per-frame stages the scene uses, or all of them off."""
    from ..blender.shading import materials
    if self.enabled:
        styled = any(m.get(materials.STYLE_KEY) for m in bpy.data.materials)
        self.refresh_descriptor = styled
        self.lines_on_render = any(l.enabled for l in self.line_layers)
    else:
        self.refresh_descriptor = False
        self.lines_on_render = False


LINE_KINDS = [
    ('contour', "Occluding Contours", "Depth discontinuities: silhouettes and occlusions "
     "(maxima of the depth gradient, thesis table 7.1)"),
    ('surface_edge', "Surface Edges", "Creases where the normal turns quickly (maxima of the "
     "normal gradient)"),
    ('luminance_edge', "Luminance Edges", "Edges of the rendered image: shadows, textures "
     "(maxima of the luminance gradient)"),
    ('ridge', "Ridges", "Apparent ridges: maxima of the largest curvature along its direction "
     "(uses the descriptor)"),
    ('valley', "Valleys", "Apparent valleys: minima of the smallest curvature (uses the "
     "descriptor)"),
    ('inflection', "Inflections", "Where the mean curvature changes fastest, between convex "
     "and concave (uses the descriptor)"),
]


def _line_layer_kind_update(self, context):
    # A new line type starts from its own default strength.
    self.height_scale = 0.0


class ExpressiveLineLayer(bpy.types.PropertyGroup):
    """One line layer: one line definition, one brush style (thesis ch. 7-8)."""
    name: StringProperty(name="Name", description="Layer name; also names its image file",
                         default="Lines")
    enabled: BoolProperty(name="Enabled", description="Draw this layer", default=True)
    kind: EnumProperty(name="Type", description="Which lines this layer draws", items=LINE_KINDS,
                       default='contour', update=_line_layer_kind_update)
    iterations: IntProperty(
        name="Scale", description="Diffusion steps on the feature before lines are found: more "
        "steps keep only larger features (ridges and valleys use the descriptor's scale)",
        default=0, min=0, max=500, soft_max=60)
    relative_scale: FloatProperty(
        name="Relative Scale", description="Scale as a fraction of the frame height (the reach "
        "of the diffusion): the same lines at any resolution. 0: Scale (steps) when it is above "
        "0, else the type's default (luminance edges 0.006, the others none)",
        default=0.0, min=0.0, max=0.1, soft_max=0.02, precision=4, step=0.01)
    samples: IntProperty(
        name="Profile Samples", description="k: each pixel fits a cubic to 2k+1 samples across "
        "the line; larger values find wider lines", default=4, min=2, max=16)
    mode: EnumProperty(
        name="Weight", description="How the brush weight falls off away from the line's skeleton",
        items=[('ink', "Ink", "Binary, thin lines of constant width"),
               ('pencil', "Pencil", "Lines fade with the strength (profile height) of the feature"),
               ('airbrush', "Airbrush", "Lines spread around smooth features (from the profile "
                "curvature)")],
        default='ink')
    footprint: EnumProperty(
        name="Footprint", description="Shape of the brush stamped on every line pixel",
        items=[('disk', "Disk", "A round brush"),
               ('square', "Square", "A square brush oriented along the line"),
               ('soft', "Soft", "A round brush with a soft edge"),
               ('rough', "Rough", "A round brush with a ragged, noisy edge, like dry media"),
               ('IMAGE', "Image", "A greyscale image (its alpha, else its luminance), oriented "
                "along the line")],
        default='disk')
    footprint_image: PointerProperty(
        name="Footprint Image", type=bpy.types.Image,
        description="Brush image (saved on disk); its up direction points across the line")
    size: FloatProperty(name="Size", description="Brush size in pixels", default=3.0, min=0.1,
                        max=512.0, soft_max=30.0)
    ink_width: FloatProperty(
        name="Ink Width", description="Ink: pixels closer than half this width to the skeleton "
        "stamp the brush (1.5: unbroken lines also where the skeleton falls between two pixels)",
        default=1.5, min=0.01, max=64.0, soft_max=4.0)
    pencil_sigma: FloatProperty(
        name="Softness", description="Pencil: width (pixels) of the Gaussian fall-off around "
        "the skeleton", default=1.0, min=0.01, max=64.0, soft_max=5.0)
    height_scale: FloatProperty(
        name="Strength Scale", description="Feature strength at which a line is fully drawn "
        "(0: the line type's default). Units depend on the type: relative depth step for "
        "contours, curvature for ridges and valleys", default=0.0, min=0.0, soft_max=1.0,
        precision=4)
    threshold: FloatProperty(
        name="Threshold", description="Features weaker than this fraction of the strength "
        "scale get no line", default=0.2, min=0.0, max=1.0, subtype='FACTOR')
    strong: FloatProperty(
        name="Strong", description="Hysteresis: a line is drawn only if it reaches this fraction "
        "of the strength scale somewhere; it is then followed while it stays above Threshold. "
        "Drops weak specks, keeps long lines whole", default=0.5, min=0.0, max=1.0,
        subtype='FACTOR')
    min_length: FloatProperty(
        name="Minimum Length", description="Lines shorter than this (pixels along the line) "
        "are specks and are not drawn", default=8.0, min=0.0, max=10000.0, soft_max=50.0)
    scale_with_height: BoolProperty(
        name="Size Follows Strength", description="Thinner brush on weaker features",
        default=False)
    color_source: EnumProperty(
        name="Colour", description="Where the brush colour comes from",
        items=[('FIXED', "Fixed", "One colour"),
               ('RENDER', "From Render", "The render's colour at the line's skeleton"),
               ('RAMP', "Ramp", "From Low to High colour with the feature strength")],
        default='FIXED')
    color: FloatVectorProperty(name="Colour", description="Line colour (as displayed)",
                               subtype='COLOR_GAMMA', size=3, min=0.0, max=1.0,
                               default=(0.0, 0.0, 0.0))
    ramp_low: FloatVectorProperty(name="Low", description="Colour of weak lines",
                                  subtype='COLOR_GAMMA', size=3, min=0.0, max=1.0,
                                  default=(0.6, 0.6, 0.6))
    ramp_high: FloatVectorProperty(name="High", description="Colour of strong lines",
                                   subtype='COLOR_GAMMA', size=3, min=0.0, max=1.0,
                                   default=(0.0, 0.0, 0.0))
    opacity: FloatProperty(name="Opacity", description="Opacity of the whole layer",
                           default=1.0, min=0.0, max=1.0, subtype='FACTOR')
    paper: FloatProperty(
        name="Paper", description="Paper grain: coherent noise multiplying the lines, fixed "
        "to the surface (not the screen)", default=0.0, min=0.0, max=1.0, subtype='FACTOR')
    interruptions: FloatProperty(
        name="Interruptions", description="Broken lines: coherent noise on the brush weight at "
        "the line's skeleton, fixed to the surface", default=0.0, min=0.0, max=1.0,
        subtype='FACTOR')
    color_jitter: FloatProperty(
        name="Colour Jitter", description="Coherent noise on the brush colour (hue and value), "
        "fixed to the surface", default=0.0, min=0.0, max=1.0, subtype='FACTOR')
    wobble: FloatProperty(
        name="Wobble", description="Coherent noise moving the brush across the line, in pixels",
        default=0.0, min=0.0, max=64.0, soft_max=5.0)
    wobble_rotation: FloatProperty(
        name="Wobble Rotation", description="Coherent noise turning the brush footprint",
        default=0.0, min=0.0, max=3.2, subtype='ANGLE')
    noise_scale: FloatProperty(
        name="Noise Scale", description="Size of the noise features in world units (pixels "
        "without depth)", default=0.5, min=1e-4, soft_max=10.0)
    seed: IntProperty(name="Seed", description="Noise seed (same seed, same noise on every "
                      "machine)", default=0, min=0)

    def to_spec(self):
        from ..core.line_layers import LayerSpec
        return LayerSpec(
            name=self.name, kind=self.kind, enabled=bool(self.enabled),
            iterations=int(self.iterations), samples=int(self.samples), mode=self.mode,
            footprint=self.footprint, size=float(self.size), ink_width=float(self.ink_width),
            pencil_sigma=float(self.pencil_sigma), height_scale=float(self.height_scale),
            scale=float(self.relative_scale) if self.relative_scale > 0 else None,
            strong=float(self.strong), min_length=float(self.min_length),
            threshold=float(self.threshold), scale_with_height=bool(self.scale_with_height),
            color_source=self.color_source, color=tuple(self.color),
            ramp_low=tuple(self.ramp_low), ramp_high=tuple(self.ramp_high),
            opacity=float(self.opacity), paper=float(self.paper),
            interruptions=float(self.interruptions), color_jitter=float(self.color_jitter),
            wobble=float(self.wobble), wobble_rotation=float(self.wobble_rotation),
            noise_scale=float(self.noise_scale),
            seed=int(self.seed))

    def from_spec(self, spec):
        for key in ("name", "kind", "enabled", "iterations", "samples", "mode", "size",
                    "ink_width", "pencil_sigma", "threshold", "strong", "min_length",
                    "scale_with_height",
                    "color_source", "color", "ramp_low", "ramp_high", "opacity", "paper",
                    "interruptions", "color_jitter", "wobble", "wobble_rotation",
                    "noise_scale", "seed"):
            setattr(self, key, getattr(spec, key))
        self.height_scale = spec.height_scale      # after kind, whose update resets it
        self.relative_scale = spec.scale or 0.0
        if spec.footprint in ("disk", "square", "soft", "rough", "IMAGE"):
            self.footprint = spec.footprint


class ExpressiveSettings(bpy.types.PropertyGroup):
    output_dir: StringProperty(
        name="Output Folder",
        description="Folder for exported passes and descriptors; '//' is the folder of the .blend file",
        default="//expressive/",
        subtype='DIR_PATH',
        options={'PATH_SUPPORTS_BLEND_RELATIVE'},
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
        default=0.4, min=0.0, max=4.0, soft_max=1.0,
    )
    iterations: IntProperty(
        name="Scale (Iterations)",
        description="Anisotropic diffusion steps: more steps show coarser shape features, "
                    "fewer show fine detail. Detail follows the on-screen size of objects. "
                    "Used when Relative Scale is 0",
        default=10, min=0, soft_max=60,
    )
    descriptor_scale: FloatProperty(
        name="Relative Scale",
        description="Descriptor scale as a fraction of the frame height (the reach of the "
                    "diffusion, sigma = scale x height): the same features at any resolution "
                    "or resolution percentage. 0 uses Scale (Iterations) as it is",
        default=0.0, min=0.0, max=0.1, soft_max=0.02, precision=4, step=0.01,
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
    deferred_style: EnumProperty(
        name="Deferred Style",
        description="A shading style applied in the compositor to the render's own light passes "
                    "(Set Up Expressive Compositing puts it before the lines): exact to the "
                    "scene's lights, in Cycles and EEVEE, live in the EEVEE viewport",
        items=[('NONE', "None", "No deferred style: materials as they are"),
               ('RADIANCE_SCALING', "Radiance Scaling",
                "Each lobe's light (diffuse, glossy) scaled by curvature (thesis eq. 5.6)"),
               ('XTOON', "X-Toon", "Toon tones from the scene's diffuse lighting and the relief map "
                "(thesis fig. 5.5; Blender 5.x)"),
               ('MEAN_CURVATURE_CARTOON', "Mean Curvature Cartoon",
                "The rendered colour brightened or darkened by mean curvature, in colour bands "
                "(thesis eq. 5.1, fig. 5.7)"),
               ('MINIMAL', "Minimal", "Two tones from the scene's diffuse lighting, inverted on the "
                "shapes the relief map selects (thesis fig. 5.6; Blender 5.x)"),
               ('RELIEF_MAP', "Relief Map", "Each pixel's relief value from the relief map, as two "
                "colours: the relief map itself, or Pencil (thesis figs. 5.3, 5.4; Blender 5.x)")],
        default='NONE')
    deferred_curvature_scale: FloatProperty(
        name="Curvature Scale", description="kappa = tanh(scale x curvature): pixels per "
        "curvature unit (the compositor descriptor is in 1/pixel)", default=20.0, min=0.0,
        soft_max=200.0)
    deferred_contrast: FloatProperty(
        name="Contrast", description="Mean Curvature Cartoon: thesis lambda, > 0 brightens "
        "convexities and darkens concavities, < 0 the reverse", default=0.5, min=-1.0, max=1.0)
    deferred_levels: IntProperty(
        name="Levels", description="Mean Curvature Cartoon: colour bands per channel",
        default=4, min=1, max=64)
    deferred_sharpness: FloatProperty(
        name="Sharpness", description="Mean Curvature Cartoon: how hard the steps between bands "
        "are (Winnemoeller phi)", default=20.0, min=0.0, max=1000.0)
    deferred_reflections: FloatProperty(
        name="Reflections", description="X-Toon: how much of the render's other light stays over "
        "the tones (glossy reflections, mirrors, glass, emission): 1 as rendered, 0 the tones alone",
        default=1.0, min=0.0, max=1.0, subtype='FACTOR')
    deferred_threshold: FloatProperty(
        name="Threshold", description="Minimal: light where (1 - r) l + r (1 - l) reaches this "
        "(l: the scene's diffuse light, r: the relief value; 0.5 in the thesis)",
        default=0.5, min=0.0, max=1.0, subtype='FACTOR')
    deferred_light_colour: FloatVectorProperty(
        name="Light Colour", description="Minimal: the colour of the lit tone",
        subtype='COLOR', size=3, min=0.0, max=1.0, default=(1.0, 1.0, 1.0))
    deferred_dark_colour: FloatVectorProperty(
        name="Dark Colour", description="Minimal: the colour of the dark tone",
        subtype='COLOR', size=3, min=0.0, max=1.0, default=(0.0, 0.0, 0.0))
    deferred_base_colour: FloatVectorProperty(
        name="Base Colour", description="Relief Map: the colour where the relief value is 0 "
        "(black shows the relief map itself; white gives Pencil)",
        subtype='COLOR', size=3, min=0.0, max=1.0, default=(0.0, 0.0, 0.0))
    deferred_detail_colour: FloatVectorProperty(
        name="Detail Colour", description="Relief Map: the colour where the relief value is 1, "
        "on the shapes the relief map selects",
        subtype='COLOR', size=3, min=0.0, max=1.0, default=(1.0, 1.0, 1.0))
    deferred_anisotropy: FloatProperty(
        name="Anisotropy", description="Thesis lambda: 0 isotropic, 1 follows k1 along the "
        "light, -1 k2 (the light direction is the camera's view axis unless set on the node)",
        default=0.0, min=-1.0, max=1.0)
    deferred_diffuse_strength: FloatProperty(
        name="Diffuse Strength", description="Gamma of the diffuse lobe (0: as rendered)",
        default=1.0, min=0.0, soft_max=20.0)
    deferred_diffuse_invariance: FloatProperty(
        name="Diffuse Invariance", description="Alpha of the diffuse lobe: the reflectance left "
        "unchanged", default=0.5, min=0.001, max=0.999, subtype='FACTOR')
    deferred_specular_strength: FloatProperty(
        name="Specular Strength", description="Gamma of the glossy lobe (0: as rendered)",
        default=1.0, min=0.0, soft_max=20.0)
    deferred_specular_invariance: FloatProperty(
        name="Specular Invariance", description="Alpha of the glossy lobe: the reflectance left "
        "unchanged", default=0.5, min=0.001, max=0.999, subtype='FACTOR')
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
    viewport_descriptor: BoolProperty(
        name="Live Viewport Descriptor",
        description="In a 3D view with Material Preview or Rendered shading, compute the "
                    "descriptor of that view (its matrices, its size) so the screen-space "
                    "styles line up with what it shows; refreshed when the view, the scene or "
                    "the frame changes, throttled. Renders get the camera descriptor back. "
                    "Off: the viewport shows the camera descriptor, aligned only in camera view "
                    "at render size",
        default=True,
        update=_viewport_descriptor_update,
    )
    viewport_triangle_budget: IntProperty(
        name="Viewport Triangle Budget",
        description="Live viewport descriptor: above this many triangles in view the refresh "
                    "is paused (the panel says so) so the interface never freezes; 0 means no "
                    "limit",
        default=500_000, min=0, soft_max=5_000_000,
    )
    export_descriptor: BoolProperty(
        name="Descriptor AOVs",
        description="Also write the descriptor (k1, k2, directions, mean, Gaussian, tensor, "
                    "singularities) as named EXR layers beside the passes",
        default=True,
    )
    enabled: BoolProperty(
        name="Expressive",
        description="Run the expressive pipeline on every frame Blender renders (Ctrl+F12, "
                    "blender -b file.blend -a, render farms): the descriptor is refreshed before "
                    "each frame for the styled materials, and the line layers are drawn after "
                    "it is written. Saved in the .blend, so farms need no extra arguments",
        default=False,
        update=_enabled_update,
    )
    # -- lines (thesis ch. 7-8) ---------------------------------------------
    line_layers: CollectionProperty(type=ExpressiveLineLayer, name="Line Layers",
                                    description="Line layers, drawn in order (first at the bottom)")
    line_layer_index: IntProperty(name="Active Line Layer", default=0, min=0,
                                  description="The line layer shown below the list")
    lines_on_render: BoolProperty(
        name="Lines on Render",
        description="While rendering an animation (Ctrl+F12, or blender -b -a), draw the line "
                    "layers on every frame Blender writes and save lines.<frame>.png (and one "
                    "image per layer) into the output folder. Needs the Normal and Z passes "
                    "and OpenEXR MultiLayer output",
        default=False,
    )
    lines_background: EnumProperty(
        name="Background", description="What the line layers are drawn over",
        items=[('RENDER', "Render", "The rendered frame, as displayed (scene colour management)"),
               ('PAPER', "Paper", "A plain paper colour: lines only"),
               ('TRANSPARENT', "Transparent", "Nothing: lines with alpha, for compositing")],
        default='RENDER',
    )
    paper_color: FloatVectorProperty(name="Paper Colour", description="Background colour for Paper",
                                     subtype='COLOR_GAMMA', size=3, min=0.0, max=1.0,
                                     default=(1.0, 1.0, 1.0))
    lines_naming: EnumProperty(
        name="Lines Output", description="Where the composited frames with lines are written",
        items=[('FOLDER', "Expressive Folder", "lines.<frame>.png in the Output Folder above; "
                "the Overwrite option above decides about existing frames"),
               ('SCENE', "Scene Output Path", "The scene's output path (Output properties), as "
                "Blender names its frames, as PNG; Blender's Overwrite and Placeholders "
                "settings are honoured, so several machines can share a range")],
        default='FOLDER',
    )
    keep_passes: BoolProperty(
        name="Keep Passes",
        description="Render Image / Render Animation also keep each frame's float passes "
                    "(normal, depth, beauty, object index; the descriptor too with Descriptor "
                    "AOVs) as passes.<frame>.exr in the Output Folder, for compositing",
        default=False,
    )
    lines_write_layers: BoolProperty(
        name="Layer Images",
        description="Also write each line layer alone (lines_<layer>.<frame>.png, transparent), "
                    "for the compositor",
        default=True,
    )
    lines_write_svg: BoolProperty(
        name="SVG",
        description="Also write the lines as vectors: each layer traced into strokes "
                    "(lines_<layer>.<frame>.svg) and all layers as groups in one file "
                    "(lines.<frame>.svg), beside the PNGs. Render Lines and the render command "
                    "write them; the compositor and F12 with Expressive on cannot",
        default=False,
    )
    lines_svg_style: EnumProperty(
        name="SVG Width",
        description="How the SVG draws the lines' varying width",
        items=[('STROKE', "Stroke Paths", "Centre-line paths with a stroke width, cut where the "
                "width changes by 10 %: editable as strokes"),
               ('OUTLINE', "Outlines", "One filled outline per stroke: the width varies "
                "continuously")],
        default='STROKE',
    )


CLASSES = (ExpressiveLineLayer, ExpressiveSettings)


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
    from ..blender.descriptor import object_curvature
    object_curvature.add_handler()


def unregister():
    from ..blender.descriptor import object_curvature
    object_curvature.remove_handler()
    del bpy.types.Object.expressive_follow
    del bpy.types.Scene.expressive
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
