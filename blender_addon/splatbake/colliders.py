"""`[[colliders]]` from the objects marked as colliders: what the artist made, not its world
bounding box.

- Ground and domain walls as before (a plane at the object's top; the domain box).
- Spheres from the object's origin and largest dimension.
- Boxes and blades are oriented: centre and half sizes in the object's own axes, the object's
  rotation kept (a thin wall turned 45° stays a thin wall, not a 0.78 m cube around it).
- Mesh colliders are the evaluated mesh (modifiers applied) written as OBJ beside the scene file.
  When only the object's transform animates the mesh is written once, in its rest pose (object
  axes, scale applied), and the motion goes into the path; when the mesh itself deforms
  (armature, shape keys, modifiers that change its vertices) every frame is written in world
  space as a sequence `colliders/<name>_####.obj` (#### = the cache frame, 0 at the first frame).
- Anything that moves gets a path sampled at every frame of the range, rows
  `[t, x, y, z, qw, qx, qy, qz]` (seconds from the first frame; world position of the box's centre
  or the mesh's origin, orientation as a unit quaternion, sign-continuous so slerp takes the short
  way); the baker moves the collider relative to the first row, which is its rest placement
  (`center` + `rotation`, or the mesh's `transform`). A sphere's rows are `[t, x, y, z]`.
Schema: docs/scene.md, `[[colliders]]`.
"""

import math
import os

import bpy
import numpy as np
from mathutils import Vector

from . import motion


class ColliderError(Exception):
    """A collider the baker cannot take; the message names the object."""


def _vec(v):
    return [round(float(x), 7) for x in v]


def _local_box(obj):
    """(centre, half sizes) of the object's local bounding box, evaluated (modifiers applied)."""
    corners = [Vector(c) for c in obj.bound_box]
    lo = Vector((min(c[i] for c in corners) for i in range(3)))
    hi = Vector((max(c[i] for c in corners) for i in range(3)))
    return (lo + hi) / 2.0, (hi - lo) / 2.0


def _world_top(obj):
    return max((obj.matrix_world @ Vector(c)).z for c in obj.bound_box)


def _safe_name(name):
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def _anchor(obj, kind):
    """The point of the object (object coordinates) that the collider's position follows."""
    if kind in ("BOX", "BLADE"):
        return _local_box(obj)[0]
    return Vector((0.0, 0.0, 0.0))  # sphere centre, mesh origin


def _sample_pose(obj, kind):
    loc, rot, _ = motion.world_pose(obj)
    return obj.matrix_world @ _anchor(obj, kind), rot


def _evaluated_triangles(obj, depsgraph):
    """(vertices (n, 3) in object coordinates, triangles (m, 3)) of the evaluated mesh."""
    ob = obj.evaluated_get(depsgraph)
    mesh = ob.to_mesh()
    try:
        mesh.calc_loop_triangles()
        verts = np.empty(len(mesh.vertices) * 3, dtype=np.float64)
        mesh.vertices.foreach_get("co", verts)
        tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
        mesh.loop_triangles.foreach_get("vertices", tris)
    finally:
        ob.to_mesh_clear()
    return verts.reshape(-1, 3), tris.reshape(-1, 3)


def write_obj(path, verts, tris, name):
    """A triangle OBJ in its Y-up convention (Blender's OBJ exporter default and glTF's frame:
    Blender (x, y, z) is written (x, z, −y)); `splatbake` and Blender's importer both read it
    back into Blender's Z-up. Written to a temp file, then renamed."""
    yup = np.stack([verts[:, 0], verts[:, 2], -verts[:, 1]], axis=1)
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(f"# splatbake collider '{name}': {len(tris)} triangles\no {_safe_name(name)}\n")
        f.write("".join(f"v {x:.7g} {y:.7g} {z:.7g}\n" for x, y, z in yup))
        f.write("".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in tris))
    os.replace(tmp, path)


def _mesh_frames(scene, obj, frames):
    """Evaluated mesh at every frame, in object coordinates; and whether it deforms (vertex count
    or any vertex moving in object space by more than 1e-6 of the mesh's size)."""
    shapes = []
    for f in frames:
        scene.frame_set(f)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        verts, tris = _evaluated_triangles(obj, depsgraph)
        shapes.append((verts, tris, obj.matrix_world.copy()))
    v0, t0, _ = shapes[0]
    if len(t0) == 0:
        raise ColliderError(f"{obj.name}: a Mesh collider needs faces; its evaluated mesh has none")
    size = float(np.ptp(v0, axis=0).max()) if len(v0) else 0.0
    deforms = False
    for verts, tris, _ in shapes[1:]:
        if verts.shape != v0.shape or tris.shape != t0.shape or np.abs(verts - v0).max() > 1e-6 * max(size, 1e-9):
            deforms = True
            break
    return shapes, deforms


def _path_rows(frames, fps, poses):
    """Path keyframes from (position, quaternion) poses; None when nothing moves or turns."""
    quats = motion.continuous_quats([q for _, q in poses])
    p0, q0 = poses[0][0], quats[0]
    moves = any((p - p0).length > 1e-6 or motion.rotation_degrees(q0, q) > 1e-4 for (p, _), q in zip(poses, quats))
    if not moves:
        return None
    rows = []
    for f, (p, _), q in zip(frames, poses, quats):
        rows.append([round((f - frames[0]) / fps, 7)] + _vec(p) + [round(float(c), 7) for c in (q.w, q.x, q.y, q.z)])
    return rows


def _orientation_fields(entry, rows, q0):
    """A turned box or blade keeps its rotation (`rotation`, its orientation at the first frame);
    the path, when it moves, carries position and orientation from there (docs/scene.md: a path
    moves the collider relative to its first row)."""
    if motion.rotation_degrees((1.0, 0.0, 0.0, 0.0), q0) > 1e-4 or rows:
        entry["rotation"] = _vec(motion.quat_row(q0))
    if rows:
        entry["path"] = {"keyframes": rows}


def _mesh_entry(scene, obj, scene_dir, frames, fps):
    shapes, deforms = _mesh_frames(scene, obj, frames)
    name = _safe_name(obj.name)
    os.makedirs(os.path.join(scene_dir, "colliders"), exist_ok=True)
    entry = {"kind": "mesh"}
    if deforms:
        for k, (verts, tris, mw) in enumerate(shapes):
            world = np.asarray([mw @ Vector(v) for v in verts]) if len(verts) else verts
            write_obj(os.path.join(scene_dir, "colliders", f"{name}_{k:04d}.obj"), world, tris, obj.name)
        entry["source"] = f"colliders/{name}_####.obj"
        return entry, None, shapes[0][1]
    verts, tris, mw = shapes[0]
    loc, rot, sca = mw.decompose()
    # Rest pose in the object's axes with its (possibly non-uniform) scale applied: the transform
    # and the path then carry only a rigid motion.
    write_obj(os.path.join(scene_dir, "colliders", f"{name}.obj"), verts * np.asarray(sca), tris, obj.name)
    entry["source"] = f"colliders/{name}.obj"
    euler = rot.to_euler("XYZ")
    entry["transform"] = {"translate": _vec(loc), "rotate_deg": _vec(math.degrees(a) for a in euler), "scale": 1.0}
    poses = [(m.decompose()[0], m.decompose()[1]) for _, _, m in shapes]
    return entry, _path_rows(frames, fps, poses), tris


def collider_entries(scene, objects, scene_dir, fps):
    """[[colliders]] for the objects marked as colliders, and the triangle counts of mesh ones
    ({name: count}, for the add-on's report and tests)."""
    entries, triangles = [], {}
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    current = scene.frame_current
    try:
        for obj in objects:
            st = obj.splatbake
            kind = st.collider_kind
            common = {"mode": st.mode, "friction": float(st.friction)}
            if kind == "GROUND":
                scene.frame_set(frames[0])
                entries.append(dict({"kind": "ground", "height": float(_world_top(obj))}, **common))
            elif kind == "WALLS":
                entries.append(dict({"kind": "walls"}, **common))
            elif kind == "MESH":
                if obj.type != "MESH":
                    raise ColliderError(f"{obj.name}: a Mesh collider needs a mesh object, not {obj.type.lower()}")
                entry, rows, tris = _mesh_entry(scene, obj, scene_dir, frames, fps)
                triangles[obj.name] = len(tris)
                if rows:
                    entry["path"] = {"keyframes": rows}
                entries.append(dict(entry, **common))
            else:
                entries.append(_primitive_entry(scene, obj, kind, frames, fps, common))
    finally:
        scene.frame_set(current)
    return entries, triangles


def _primitive_entry(scene, obj, kind, frames, fps, common):
    """A sphere, or an oriented box or blade, with its sampled path."""
    poses = []
    for f in frames:
        scene.frame_set(f)
        poses.append(_sample_pose(obj, kind))
    scene.frame_set(frames[0])
    entry = {"kind": kind.lower(), "center": _vec(poses[0][0])}
    sca = obj.matrix_world.to_scale()
    if kind == "SPHERE":
        entry["radius"] = float(max(obj.dimensions)) / 2.0
        rows = _path_rows(frames, fps, [(p, poses[0][1]) for p, _ in poses])  # a sphere's turn is invisible
        if rows:
            entry["path"] = {"keyframes": [r[:4] for r in rows]}
    else:
        _, half = _local_box(obj)
        entry["half_size"] = _vec(abs(h * s) for h, s in zip(half, sca))
        rows = _path_rows(frames, fps, poses)
        _orientation_fields(entry, rows, poses[0][1])
    if kind != "BLADE":
        entry.update(common)
    return entry
