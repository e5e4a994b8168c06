"""Per-object and per-scene settings the panel edits and the exporter reads."""

import bpy

from .presets import MODEL_ITEMS, PRESET_ITEMS

ROLE_ITEMS = [
    ("NONE", "None", "Not part of the simulation"),
    ("SOURCE", "Source", "Simulated: a mesh, a built-in shape or an imported splat PLY"),
    ("COLLIDER", "Collider", "A kinematic collider; animated objects move along their sampled path"),
]

SOURCE_ITEMS = [
    ("MESH", "Mesh (GLB)", "Exported with Blender's glTF exporter beside the scene file and filled"),
    ("SPLAT", "Splat PLY", "The Gaussian-splat PLY this object was imported from"),
    ("BOX", "Box shape", "The baker's built-in box, sized from the object's dimensions"),
    ("SPHERE", "Sphere shape", "The baker's built-in sphere, radius from the object's largest dimension"),
    ("CYLINDER", "Cylinder shape", "The baker's built-in cylinder (Z axis), sized from the object's dimensions"),
]

COLLIDER_ITEMS = [
    ("GROUND", "Ground", "The plane z = the object's height"),
    ("MESH", "Mesh", "The evaluated mesh (modifiers applied): rigidly moving, turning, or deforming with the animation"),
    ("BOX", "Box", "The object's own bounding box, turned with the object"),
    ("SPHERE", "Sphere", "A sphere around the object's origin, radius from its largest dimension"),
    ("BLADE", "Blade", "A thin box from the object's own bounds, turned with it, for slicing"),
    ("WALLS", "Domain walls", "The six walls of the simulation domain"),
]

MODE_ITEMS = [
    ("sticky", "Sticky", "Velocity set to the collider's"),
    ("slip", "Slip", "Normal component removed"),
    ("separate", "Separate", "Only the inward normal component removed, with friction"),
]

PART_ITEMS = [
    ("MATERIAL_SLOT", "Material slot", "Everything with this Blender material (glTF material name)"),
    ("INSIDE_OBJECT", "Inside object", "Everything inside another object's bounds (box) or radius (sphere empty)"),
    ("DEPTH", "Surface layer", "Everything within a depth of the surface (a rind)"),
    ("VERTEX_GROUP", "Vertex group", "Painted: where the vertex group's weight is at least the threshold"),
    ("ATTRIBUTE", "Point attribute", "Painted: where a float point attribute is at least the threshold"),
]


def _material_props(cls_annotations):
    """The material fields shared by an object's default material and its parts."""
    cls_annotations.update(
        preset=bpy.props.EnumProperty(name="Material", items=PRESET_ITEMS, default="jelly"),
        model=bpy.props.EnumProperty(name="Model", items=MODEL_ITEMS, default="nacc"),
        youngs_modulus=bpy.props.FloatProperty(name="E (Pa)", default=2000.0, min=1e-6),
        poisson=bpy.props.FloatProperty(name="nu", default=0.45, min=-0.99, max=0.499),
        density=bpy.props.FloatProperty(name="rho (kg/m³)", default=1000.0, min=1e-6),
        alpha0=bpy.props.FloatProperty(name="alpha0", default=-0.5),
        beta=bpy.props.FloatProperty(name="beta", default=1.0, min=0.0),
        xi=bpy.props.FloatProperty(name="xi", default=2.0),
        critical_slope=bpy.props.FloatProperty(name="M", default=2.36, min=1e-6),
    )


class SPLATBAKE_PartSettings(bpy.types.PropertyGroup):
    __annotations__ = {}
    _material_props(__annotations__)
    __annotations__.update(
        kind=bpy.props.EnumProperty(name="Selects", items=PART_ITEMS, default="MATERIAL_SLOT"),
        slot_material=bpy.props.StringProperty(name="Blender material"),
        region=bpy.props.PointerProperty(name="Region object", type=bpy.types.Object),
        depth=bpy.props.FloatProperty(name="Depth (m)", default=0.01, min=0.0, subtype="DISTANCE"),
        vertex_group=bpy.props.StringProperty(name="Vertex group"),
        attribute=bpy.props.StringProperty(name="Point attribute"),
        threshold=bpy.props.FloatProperty(name="Weight at least", default=0.5, min=0.0, max=1.0),
    )


class SPLATBAKE_PinSettings(bpy.types.PropertyGroup):
    """A pinned part: the vertices of a group (weight at least `threshold`) follow the object's
    animation kinematically."""

    vertex_group: bpy.props.StringProperty(name="Vertex group")
    threshold: bpy.props.FloatProperty(name="Weight at least", default=0.5, min=0.0, max=1.0)


class SPLATBAKE_ObjectSettings(bpy.types.PropertyGroup):
    __annotations__ = {}
    _material_props(__annotations__)
    __annotations__.update(
        role=bpy.props.EnumProperty(name="Role", items=ROLE_ITEMS, default="NONE"),
        source_kind=bpy.props.EnumProperty(name="Source", items=SOURCE_ITEMS, default="MESH"),
        splat_path=bpy.props.StringProperty(name="Splat file", subtype="FILE_PATH"),
        fill=bpy.props.BoolProperty(name="Fill interior", default=True),
        velocity=bpy.props.FloatVectorProperty(name="Initial velocity", subtype="VELOCITY", size=3),
        angular_velocity=bpy.props.FloatVectorProperty(name="Angular velocity (rad/s)", size=3),
        parts=bpy.props.CollectionProperty(type=SPLATBAKE_PartSettings),
        pins=bpy.props.CollectionProperty(type=SPLATBAKE_PinSettings),
        active_part=bpy.props.IntProperty(default=0),
        collider_kind=bpy.props.EnumProperty(name="Collider", items=COLLIDER_ITEMS, default="GROUND"),
        mode=bpy.props.EnumProperty(name="Boundary", items=MODE_ITEMS, default="sticky"),
        friction=bpy.props.FloatProperty(name="Friction", default=0.5, min=0.0),
    )


class SPLATBAKE_SceneSettings(bpy.types.PropertyGroup):
    output_dir: bpy.props.StringProperty(
        name="Bake folder", subtype="DIR_PATH", default="//splatbake/", description="Scene file and caches go here"
    )
    scene_name: bpy.props.StringProperty(name="Scene file", default="scene.toml")
    backend: bpy.props.EnumProperty(name="Backend", items=[("cpu", "CPU", ""), ("gpu", "GPU", "")], default="cpu")
    dx: bpy.props.FloatProperty(name="Grid dx (m)", default=0.02, min=1e-5, subtype="DISTANCE", precision=4)
    auto_dx: bpy.props.BoolProperty(name="Automatic dx", default=False)
    particles_per_cell: bpy.props.IntProperty(name="Particles per cell", default=8, min=1, max=64)
    cfl: bpy.props.FloatProperty(name="CFL", default=0.4, min=0.01, max=1.0)
    use_scene_gravity: bpy.props.BoolProperty(name="Scene gravity", default=True)
    presets_follow_size: bpy.props.BoolProperty(
        name="Stiffness follows size",
        default=True,
        description=(
            "Scale each preset's E with the object's height (E x h / 0.5 m), so a preset behaves alike at any "
            "size: a 5 cm jelly and a 5 m jelly both wobble and hold. Off: the values tuned at 0.5 m"
        ),
    )
    use_lights: bpy.props.BoolProperty(
        name="Relight with scene lights",
        default=False,
        description="Also bake relit frames (relit/) lit by the scene's lights: about doubles the cache on disk",
    )
    use_camera: bpy.props.BoolProperty(name="Use active camera", default=True)
    out_ply: bpy.props.BoolProperty(name="PLY", default=True)
    out_spz: bpy.props.BoolProperty(name="SPZ", default=False, description="Compact SPZ frames (Blender 5.3 reads them)")
    out_sog: bpy.props.BoolProperty(name="SOG", default=False, description="PlayCanvas SOG frames (SuperSplat)")
    out_vdb: bpy.props.BoolProperty(name="VDB", default=False)
    out_usd: bpy.props.BoolProperty(name="USD", default=False)
    out_mcap: bpy.props.BoolProperty(name="MCAP", default=False)
    out_png: bpy.props.BoolProperty(name="Images", default=False)
    resume: bpy.props.BoolProperty(name="Resume", default=False, description="Continue an interrupted bake")
    keep_states: bpy.props.BoolProperty(
        name="Keep frame states",
        default=False,
        description=(
            "Keep every frame's solver state in the bake folder (.splatbake/, about 124 B per particle per frame, "
            "compressed) so 'Rebake from frame' can start from any frame"
        ),
    )
    from_frame: bpy.props.IntProperty(
        name="Rebake from frame",
        default=1,
        description="Scene frame to re-simulate from (its checkpoint); the frames before it are kept",
    )
    # Written by the bake operator for the panel (not saved settings).
    status: bpy.props.StringProperty(name="Status", default="")
    progress: bpy.props.FloatProperty(name="Progress", default=0.0, min=0.0, max=1.0, subtype="FACTOR")


classes = (SPLATBAKE_PartSettings, SPLATBAKE_PinSettings, SPLATBAKE_ObjectSettings, SPLATBAKE_SceneSettings)


def register_properties():
    bpy.types.Object.splatbake = bpy.props.PointerProperty(type=SPLATBAKE_ObjectSettings)
    bpy.types.Scene.splatbake = bpy.props.PointerProperty(type=SPLATBAKE_SceneSettings)


def unregister_properties():
    del bpy.types.Object.splatbake
    del bpy.types.Scene.splatbake
