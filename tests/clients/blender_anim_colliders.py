"""Makes three animated glTF colliders in Blender and records Blender's own evaluated vertices.

usage: python blender_anim_colliders.py OUT_DIR

For each case (`rigid`: a cube moved, turned about Z and stretched with LINEAR keys; `cubic`: a
cube moved through three Bezier location keys, which Blender writes as CUBICSPLINE; `morph`:
a sheet's shape-key value keyed LINEAR; `skin`: a column bent by a two-bone armature, whose
constant channels Blender writes as STEP when it samples the armature every frame, its default) it writes OUT_DIR/CASE.glb with bpy.ops.export_scene.gltf and OUT_DIR/CASE.json:
{"fps", "frame_start", "frames": [{"frame", "verts": [[x, y, z], ...]}]}, the evaluated mesh
vertices in Blender's world frame (Z up) at whole and fractional frames.
"""
import json
import math
import os
import sys

import bpy

OUT = sys.argv[-1]
FRAMES = [1.0, 3.5, 7.0, 9.25, 13.0, 16.0]


def reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    s = bpy.context.scene
    s.render.fps = 24
    s.frame_start = 1
    s.frame_end = 13
    return s


def box(name, size, at):
    bpy.ops.mesh.primitive_cube_add(size=size, location=at)
    o = bpy.context.active_object
    o.name = name
    return o


def interpolation(obj, kind):
    ad = obj.animation_data
    if ad is None or ad.action is None:
        return
    for fc in fcurves(ad):
        for k in fc.keyframe_points:
            k.interpolation = kind


def fcurves(ad):
    """F-curves of an animation's action (Blender 5's layered actions keep them in channel bags)."""
    act = ad.action
    if hasattr(act, "fcurves") and len(act.fcurves):
        return list(act.fcurves)
    out = []
    for layer in act.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                out.extend(bag.fcurves)
    return out


def rigid():
    s = reset()
    a = box("Turner", 0.4, (0.0, 0.0, 0.3))
    a.rotation_mode = "XYZ"
    s.frame_set(1)
    a.keyframe_insert("location")
    a.keyframe_insert("rotation_euler")
    a.keyframe_insert("scale")
    s.frame_set(13)
    a.location = (0.5, 0.1, 0.4)
    a.rotation_euler = (0.0, 0.0, math.radians(90.0))
    a.scale = (1.0, 1.0, 1.5)
    a.keyframe_insert("location")
    a.keyframe_insert("rotation_euler")
    a.keyframe_insert("scale")
    interpolation(a, "LINEAR")
    return s, [a]


def cubic():
    s = reset()
    o = box("Glider", 0.4, (0.0, 0.0, 0.0))
    for f, at in [(1, (0.0, 0.0, 0.0)), (7, (0.3, 0.0, 0.2)), (13, (0.5, 0.2, 0.0))]:
        s.frame_set(f)
        o.location = at
        o.keyframe_insert("location")
    return s, [o]


def morph():
    s = reset()
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=1.0)
    o = bpy.context.active_object
    o.name = "Sheet"
    o.shape_key_add(name="Basis")
    k = o.shape_key_add(name="Bulge")
    for i, v in enumerate(o.data.vertices):
        x, y, _ = v.co
        k.data[i].co.z = 0.3 * math.cos(math.pi * x) * math.cos(math.pi * y)
    s.frame_set(1)
    k.value = 0.0
    k.keyframe_insert("value")
    s.frame_set(13)
    k.value = 1.0
    k.keyframe_insert("value")
    interpolation(o.data.shape_keys, "LINEAR")
    return s, [o]


def skin():
    s = reset()
    rings, side, height = 9, 0.2, 1.0
    verts, faces = [], []
    corners = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    for r in range(rings):
        z = height * r / (rings - 1)
        verts.extend((0.5 * side * cx, 0.5 * side * cy, z) for cx, cy in corners)
    for r in range(rings - 1):
        for c in range(4):
            a, b = 4 * r + c, 4 * r + (c + 1) % 4
            faces.append((a, b, b + 4, a + 4))
    faces.append((3, 2, 1, 0))
    top = 4 * (rings - 1)
    faces.append((top, top + 1, top + 2, top + 3))
    me = bpy.data.meshes.new("Column")
    me.from_pydata(verts, [], faces)
    me.update()
    col = bpy.data.objects.new("Column", me)
    s.collection.objects.link(col)
    arm_data = bpy.data.armatures.new("Rig")
    arm = bpy.data.objects.new("Rig", arm_data)
    s.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    lower = arm_data.edit_bones.new("Lower")
    lower.head, lower.tail = (0, 0, 0), (0, 0, 0.5)
    upper = arm_data.edit_bones.new("Upper")
    upper.head, upper.tail = (0, 0, 0.5), (0, 0, 1.0)
    upper.parent = lower
    upper.use_connect = True
    bpy.ops.object.mode_set(mode="OBJECT")
    g_low, g_up = col.vertex_groups.new(name="Lower"), col.vertex_groups.new(name="Upper")
    for i, v in enumerate(me.vertices):
        w = min(max((v.co.z - 0.3) / 0.4, 0.0), 1.0)
        g_low.add([i], 1.0 - w, "REPLACE")
        g_up.add([i], w, "REPLACE")
    col.parent = arm
    mod = col.modifiers.new("Armature", "ARMATURE")
    mod.object = arm
    pb = arm.pose.bones["Upper"]
    pb.rotation_mode = "QUATERNION"
    s.frame_set(1)
    pb.keyframe_insert("rotation_quaternion")
    s.frame_set(13)
    pb.rotation_quaternion = (math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0, 0.0)
    pb.keyframe_insert("rotation_quaternion")
    interpolation(arm, "LINEAR")
    return s, [col]


def record(s, objs):
    frames = []
    for f in FRAMES:
        s.frame_set(int(math.floor(f)), subframe=f - math.floor(f))
        dg = bpy.context.evaluated_depsgraph_get()
        verts = []
        for o in objs:
            ev = o.evaluated_get(dg)
            me = ev.to_mesh()
            verts.extend(list(ev.matrix_world @ v.co) for v in me.vertices)
            ev.to_mesh_clear()
        frames.append({"frame": f, "verts": [[float(c) for c in v] for v in verts]})
    return frames


# The armature is exported as Blender does by default (sampled every frame: its constant
# channels become STEP); the others keep their keys (LINEAR, CUBICSPLINE for Bezier keys).
CASES = [("rigid", rigid, False), ("cubic", cubic, False), ("morph", morph, False), ("skin", skin, True)]
for name, build, sampled in CASES:
    scene, objs = build()
    path = os.path.join(OUT, name + ".glb")
    bpy.ops.export_scene.gltf(
        filepath=path,
        export_format="GLB",
        export_animations=True,
        export_force_sampling=sampled,
        export_apply=False,
    )
    frames = record(scene, objs)
    with open(os.path.join(OUT, name + ".json"), "w") as f:
        json.dump({"fps": scene.render.fps, "frame_start": scene.frame_start, "frames": frames}, f)
    print(name, path, len(frames[0]["verts"]))
