"""The 3D view sidebar's "splatbake" tab."""

import os
import textwrap
import time

import bpy
from mathutils import Vector

from . import export, native, presets

# {folder: (time measured, label)}: the panel redraws often, the folder is walked at most every 2 s.
_SIZES = {}


def human_size(n):
    """Bytes in words: 512 B, 1.5 kB, 219 MB, 2.1 GB (powers of 1000, as file managers show)."""
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            break
        n /= 1000.0
    if unit == "B":
        return f"{int(n)} B"
    return f"{n:.1f} {unit}" if n < 10 else f"{n:.0f} {unit}"


def cache_size(directory):
    """(bytes under `directory`, bytes under its relit/), 0 for a missing folder; links not followed."""
    total = relit = 0
    relit_dir = os.path.join(directory, "relit")
    for root, _dirs, files in os.walk(directory):
        for name in files:
            try:
                n = os.lstat(os.path.join(root, name)).st_size
            except OSError:
                continue
            total += n
            if root == relit_dir or root.startswith(relit_dir + os.sep):
                relit += n
    return total, relit


def size_label(directory, max_age_s=2.0):
    """"Cache on disk: 219 MB (relit/ 110 MB)", or "No cache yet" for an empty or missing folder."""
    now = time.monotonic()
    hit = _SIZES.get(directory)
    if hit and now - hit[0] < max_age_s:
        return hit[1]
    total, relit = cache_size(directory) if os.path.isdir(directory) else (0, 0)
    if total == 0:
        label = "No cache yet"
    else:
        label = f"Cache on disk: {human_size(total)}"
        if relit:
            label += f" (relit/ {human_size(relit)})"
    _SIZES[directory] = (now, label)
    return label


def wrapped(layout, text, width=48, icon="NONE"):
    """A long message as several labels (a panel label cuts its text at the panel's edge)."""
    lines = textwrap.wrap(text, width) or [""]
    for i, line in enumerate(lines):
        layout.label(text=line, icon=icon if i == 0 else "BLANK1")


# {object name: (time measured, vertex count, warning)}: the mesh is walked at most every 2 s.
_SHAPES = {}


def _shape_warning(obj, max_age_s=2.0):
    now = time.monotonic()
    hit = _SHAPES.get(obj.name)
    count = len(obj.data.vertices)
    if hit and now - hit[0] < max_age_s and hit[1] == count:
        return hit[2]
    warning = export.mesh_shape_warning(obj)
    _SHAPES[obj.name] = (now, count, warning)
    return warning


def material_warnings(context, obj):
    """The slump warning for each of the object's materials, as the export would write them
    (presets at the object's size), in words."""
    scene = context.scene
    st = obj.splatbake
    if scene.splatbake.use_scene_gravity:
        gravity = Vector(scene.gravity) if scene.use_gravity else Vector((0.0, 0.0, 0.0))
    else:
        gravity = Vector((0.0, 0.0, -9.81))
    height = export.height_along_gravity(obj, gravity)
    follow = scene.splatbake.presets_follow_size
    out = []
    for i, settings in enumerate([st] + list(st.parts)):
        name, entry = export.material_entry(settings, f"{obj.name}_part{i}" if i else f"{obj.name}_material", height, follow)
        w = presets.slump_warning(obj.name, name, entry, height, Vector(gravity).length)
        if w:
            out.append(w)
    return out


def _material_fields(layout, settings):
    layout.prop(settings, "preset")
    if settings.preset == "custom":
        col = layout.column(align=True)
        col.prop(settings, "model")
        col.prop(settings, "youngs_modulus")
        col.prop(settings, "poisson")
        col.prop(settings, "density")
        if settings.model == "nacc":
            col.prop(settings, "alpha0")
            col.prop(settings, "beta")
            col.prop(settings, "xi")
            col.prop(settings, "critical_slope")


class SPLATBAKE_UL_parts(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        what = {
            "MATERIAL_SLOT": item.slot_material,
            "INSIDE_OBJECT": item.region.name if item.region else "?",
            "VERTEX_GROUP": f"group {item.vertex_group}",
            "ATTRIBUTE": f"attribute {item.attribute}",
        }.get(item.kind, f"{item.depth:g} m")
        layout.label(text=f"{item.preset}: {what}")


class SPLATBAKE_OT_part_add(bpy.types.Operator):
    """Add a per-part material to the active source"""

    bl_idname = "splatbake.part_add"
    bl_label = "Add part"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        st = context.object.splatbake
        part = st.parts.add()
        part.preset = "watermelon_flesh"
        st.active_part = len(st.parts) - 1
        return {"FINISHED"}


class SPLATBAKE_OT_part_remove(bpy.types.Operator):
    """Remove the selected part"""

    bl_idname = "splatbake.part_remove"
    bl_label = "Remove part"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        st = context.object.splatbake
        if 0 <= st.active_part < len(st.parts):
            st.parts.remove(st.active_part)
            st.active_part = max(0, st.active_part - 1)
        return {"FINISHED"}


class SPLATBAKE_OT_pin_add(bpy.types.Operator):
    """Pin a vertex group of the active source to its animation"""

    bl_idname = "splatbake.pin_add"
    bl_label = "Add pin"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        obj = context.object
        pin = obj.splatbake.pins.add()
        if obj.vertex_groups.active:
            pin.vertex_group = obj.vertex_groups.active.name
        return {"FINISHED"}


class SPLATBAKE_OT_pin_remove(bpy.types.Operator):
    """Remove this pin"""

    bl_idname = "splatbake.pin_remove"
    bl_label = "Remove pin"
    bl_options = {"REGISTER", "UNDO"}

    index: bpy.props.IntProperty()

    def execute(self, context):
        pins = context.object.splatbake.pins
        if 0 <= self.index < len(pins):
            pins.remove(self.index)
        return {"FINISHED"}


class _Panel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "splatbake"


class SPLATBAKE_PT_object(_Panel, bpy.types.Panel):
    bl_label = "Object"

    def draw(self, context):
        layout = self.layout
        obj = context.object
        layout.operator("splatbake.import_splat", icon="IMPORT")
        if obj is None:
            layout.label(text="Select an object")
            return
        st = obj.splatbake
        layout.label(text=obj.name, icon="OBJECT_DATA")
        is_native = native.is_native_splat(obj)
        if is_native:
            count, degree = native.summary(obj)
            box = layout.box()
            box.label(text=f"Gaussian splats (Blender): {count:,}", icon="POINTCLOUD_DATA")
            box.label(text=f"SH degree {degree}")
            box.operator("splatbake.export_splats", icon="EXPORT")
        layout.prop(st, "role", expand=True)
        if st.role == "SOURCE":
            if is_native:
                layout.label(text="Exported from its current attributes (world transform applied)")
            else:
                layout.prop(st, "source_kind")
            if st.source_kind == "SPLAT" and not is_native:
                layout.prop(st, "splat_path")
            if st.source_kind in ("MESH", "SPLAT") or is_native:
                layout.prop(st, "fill")
            _material_fields(layout, st)
            for w in material_warnings(context, obj):
                wrapped(layout.box(), w, icon="ERROR")
            if st.source_kind == "MESH" and obj.type == "MESH" and st.fill and not is_native:
                shape = _shape_warning(obj)
                if shape:
                    wrapped(layout.box(), shape, icon="ERROR")
            layout.prop(st, "velocity")
            layout.prop(st, "angular_velocity")
            box = layout.box()
            box.label(text="Per-part materials (later parts win)")
            row = box.row()
            row.template_list("SPLATBAKE_UL_parts", "", st, "parts", st, "active_part", rows=2)
            col = row.column(align=True)
            col.operator("splatbake.part_add", icon="ADD", text="")
            col.operator("splatbake.part_remove", icon="REMOVE", text="")
            if 0 <= st.active_part < len(st.parts):
                part = st.parts[st.active_part]
                box.prop(part, "kind")
                if part.kind == "MATERIAL_SLOT":
                    box.prop_search(part, "slot_material", bpy.data, "materials")
                elif part.kind == "INSIDE_OBJECT":
                    box.prop(part, "region")
                elif part.kind == "VERTEX_GROUP":
                    box.prop_search(part, "vertex_group", obj, "vertex_groups")
                    box.prop(part, "threshold")
                elif part.kind == "ATTRIBUTE":
                    if obj.type == "MESH":
                        box.prop_search(part, "attribute", obj.data, "attributes")
                    box.prop(part, "threshold")
                else:
                    box.prop(part, "depth")
                _material_fields(box, part)
            box = layout.box()
            row = box.row()
            row.label(text="Pinned parts (follow the animation)")
            row.operator("splatbake.pin_add", icon="ADD", text="")
            for i, pin in enumerate(st.pins):
                row = box.row(align=True)
                row.prop_search(pin, "vertex_group", obj, "vertex_groups", text="")
                row.prop(pin, "threshold", text="")
                row.operator("splatbake.pin_remove", icon="REMOVE", text="").index = i
        elif st.role == "COLLIDER":
            layout.prop(st, "collider_kind")
            if st.collider_kind != "BLADE":
                layout.prop(st, "mode")
                layout.prop(st, "friction")
            if st.collider_kind == "MESH":
                layout.label(text="Deforming meshes go out frame by frame", icon="MOD_ARMATURE")
            if obj.animation_data and obj.animation_data.action:
                layout.label(text="Animated: moves and turns along its sampled path", icon="ANIM")


class SPLATBAKE_PT_bake(_Panel, bpy.types.Panel):
    bl_label = "Bake"

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        st = scene.splatbake
        layout.prop(st, "output_dir")
        layout.prop(st, "scene_name")
        col = layout.column(align=True)
        col.prop(st, "backend")
        col.prop(st, "auto_dx")
        if not st.auto_dx:
            col.prop(st, "dx")
        col.prop(st, "particles_per_cell")
        col.prop(st, "cfl")
        col.prop(st, "use_scene_gravity")
        col.prop(st, "presets_follow_size")
        col.prop(st, "use_lights")  # off by default: relit/ about doubles the cache
        col.prop(st, "use_camera")
        fps = scene.render.fps / scene.render.fps_base
        layout.label(text=f"Frames {scene.frame_start}-{scene.frame_end} at {fps:g} fps (from the scene)")
        row = layout.row(align=True)
        for key in ("out_ply", "out_spz", "out_sog", "out_vdb", "out_usd", "out_mcap", "out_png"):
            row.prop(st, key, toggle=True)
        row = layout.row(align=True)
        row.operator("splatbake.export_scene", icon="EXPORT")
        row.operator("splatbake.check_scene", icon="CHECKMARK")
        row = layout.row(align=True)
        op = row.operator("splatbake.bake", text="Bake", icon="PHYSICS")
        op.resume = False
        op.import_after = True
        op = row.operator("splatbake.bake", text="Resume", icon="PLAY")
        op.resume = True
        op.import_after = True
        layout.prop(st, "keep_states")
        row = layout.row(align=True)
        row.enabled = st.keep_states
        row.prop(st, "from_frame")
        op = row.operator("splatbake.bake", text="Rebake from here", icon="FILE_REFRESH")
        op.rebake_from = True
        op.import_after = True
        if st.status:
            layout.prop(st, "progress", text="", slider=True)
            wrapped(layout, st.status)
        if st.output_dir.startswith("//") and not bpy.data.filepath:
            layout.label(text="Save the .blend file or set an absolute 'Bake folder'", icon="ERROR")
        else:
            layout.label(text=size_label(bpy.path.abspath(st.output_dir)), icon="DISK_DRIVE")
        op = layout.operator("splatbake.import_cache", icon="IMPORT")
        op.directory = bpy.path.abspath(st.output_dir)
        op = layout.operator("splatbake.relit_background", icon="IMAGE_BACKGROUND")
        op.directory = bpy.path.abspath(st.output_dir)
        splats = [o for o in scene.objects if native.is_native_splat(o)]
        if splats:
            total = sum(len(o.data.points) for o in splats)
            layout.label(text=f"{len(splats)} native splat object(s), {total:,} splats", icon="POINTCLOUD_DATA")


classes = (
    SPLATBAKE_UL_parts,
    SPLATBAKE_OT_part_add,
    SPLATBAKE_OT_part_remove,
    SPLATBAKE_OT_pin_add,
    SPLATBAKE_OT_pin_remove,
    SPLATBAKE_PT_object,
    SPLATBAKE_PT_bake,
)
