"""Issue 28 in real Blender (5.0.1 and 5.3.1), driven by tests/blender_addon.rs:

    python production.py ADDON_ZIP WORK_DIR SPLATBAKE_BIN MODE

MODE `export`: what the artist made reaches the scene file, checked against Blender itself:
a rotated, keyframed Suzanne (with a Subdivision modifier) marked as a Mesh collider goes out as
`kind = "mesh"` with the evaluated mesh's triangle count (re-read by Blender's OBJ importer) and a
path whose last row turns it 90°; a mesh deformed by a shape key goes out frame by frame; a thin
wall turned 45° keeps its rotation; eased keys give the F-curve's own derivative as the start
velocity (3.6 m/s at the middle of a 2.4 m/s-mean ease, 0 at its first key) and a linear turn its
angular velocity; a painted vertex group reaches the GLB as a weight attribute and a `by =
"weight"` segment; a pinned group gets the object's path; a plane source and a slumping custom
material are warned about by name; presets scale with the object's size. `splatbake plan`
validates the exported scene.

MODE `bake`: a 0.5 m Suzanne with the Jelly preset resting on a ground plane, 24 frames at dx
0.03, baked through the operator's scripted path: progress lines printed, cancelled by Ctrl-C
(SIGINT to this process, as a terminal sends it) with frames kept, resumed, imported; the splats'
height at the last frame against the first and their lowest point against the ground; the source
hidden from render; a rebake from frame 21 replaces the imported object.
MODE `sweep`: real bakes of what the artist set up, read back from the cache's PLY frames: a
Suzanne marked as a Mesh collider turns 90° about z in 0.5 s and sweeps a jelly cube along the
ground (pushed >= 5 cm, no splat inside the Suzanne's core, the evaluated mesh shrunk by one cell,
in any frame, tested against Blender's own BVH of the evaluated Suzanne at that frame); a bar
painted with two materials by a vertex group keeps them apart (the painted share of the splats is
the share above the bar's middle); and its pinned handle group follows the bar's keyframed lift
rigidly while the free end sags.
Prints `RESULT {json}` last; any failed check raises.
"""

import json
import math
import os
import signal
import struct
import subprocess
import sys
import threading
import time
import tomllib

import bpy
import numpy as np
from mathutils import Quaternion, Vector

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from harness import check, install_addon  # noqa: E402

ZIP, WORK, BIN, MODE = sys.argv[1:5]
os.makedirs(WORK, exist_ok=True)
install_addon(ZIP)
os.environ["SPLATBAKE_BIN"] = BIN
from splatbake import bake as sb_bake, export, native  # noqa: E402

NATIVE = bpy.app.version >= (5, 3, 0)
result = {"mode": MODE, "blender": list(bpy.app.version)}
for o in list(bpy.data.objects):
    bpy.data.objects.remove(o)
scene = bpy.context.scene
scene.frame_start, scene.frame_end = 1, 25
scene.render.fps = 24
st = scene.splatbake
st.output_dir = os.path.join(WORK, "bake")
st.dx = 0.03


def add(op, name, **kw):
    op(**kw)
    obj = bpy.context.object
    obj.name = name
    return obj


def ground():
    g = add(bpy.ops.mesh.primitive_plane_add, "ground", size=3.0)
    g.splatbake.role = "COLLIDER"
    g.splatbake.collider_kind = "GROUND"
    return g


def load(path):
    with open(path, "rb") as f:
        return tomllib.load(f)


def glb_attributes(path):
    """The attribute names of every primitive in a GLB, read from its JSON chunk."""
    with open(path, "rb") as f:
        data = f.read()
    n = struct.unpack("<I", data[12:16])[0]
    doc = json.loads(data[20 : 20 + n])
    return sorted({k for m in doc["meshes"] for p in m["primitives"] for k in p["attributes"]})


def evaluated_triangles(obj):
    """Triangle count of the evaluated mesh, counted here without the add-on."""
    dg = bpy.context.evaluated_depsgraph_get()
    ob = obj.evaluated_get(dg)
    mesh = ob.to_mesh()
    mesh.calc_loop_triangles()
    n, v = len(mesh.loop_triangles), np.array([tuple(x.co) for x in mesh.vertices])
    ob.to_mesh_clear()
    return n, v


def export_checks():
    jelly = add(bpy.ops.mesh.primitive_cube_add, "jelly", size=0.3, location=(0.0, 0.0, 0.16))
    jelly.splatbake.role = "SOURCE"
    jelly.splatbake.source_kind = "BOX"
    ground()

    # A rotated, keyframed Suzanne with a modifier, marked as a Mesh collider: 30° -> 120° about z.
    paddle = add(bpy.ops.mesh.primitive_monkey_add, "paddle", size=0.3, location=(0.6, 0.0, 0.3))
    paddle.modifiers.new("subdivide", "SUBSURF").levels = 1
    paddle.rotation_euler = (0.0, 0.0, math.radians(30.0))
    paddle.keyframe_insert("rotation_euler", frame=1)
    paddle.keyframe_insert("location", frame=1)
    paddle.rotation_euler = (0.0, 0.0, math.radians(120.0))
    paddle.location.x = 0.4
    paddle.keyframe_insert("rotation_euler", frame=25)
    paddle.keyframe_insert("location", frame=25)
    paddle.splatbake.role = "COLLIDER"
    paddle.splatbake.collider_kind = "MESH"
    paddle.splatbake.mode = "slip"
    paddle.splatbake.friction = 0.3

    # A cube deformed by an animated shape key: a per-frame sequence.
    squash = add(bpy.ops.mesh.primitive_cube_add, "squash", size=0.2, location=(-0.6, 0.0, 0.1))
    squash.shape_key_add(name="Basis")
    key = squash.shape_key_add(name="flat")
    for v in key.data:
        v.co.z *= 0.3
    key.value = 0.0
    key.keyframe_insert("value", frame=1)
    key.value = 1.0
    key.keyframe_insert("value", frame=25)
    squash.splatbake.role = "COLLIDER"
    squash.splatbake.collider_kind = "MESH"

    # A thin wall turned 45°: an oriented box, not its 0.78 m world bounding box.
    wall = add(bpy.ops.mesh.primitive_cube_add, "wall", size=1.0, location=(0.0, 0.8, 0.3))
    wall.scale = (0.02, 1.0, 0.6)
    wall.rotation_euler = (0.0, 0.0, math.radians(45.0))
    wall.splatbake.role = "COLLIDER"
    wall.splatbake.collider_kind = "BOX"

    scene_toml, warnings = export.write_scene(bpy.context)
    doc = load(scene_toml)
    base = os.path.dirname(scene_toml)
    by_source = {c.get("source", c["kind"]): c for c in doc["colliders"]}

    # --- the Mesh collider -------------------------------------------------------------------
    mesh = by_source["colliders/paddle.obj"]
    check(mesh["kind"] == "mesh" and mesh["mode"] == "slip" and abs(mesh["friction"] - 0.3) < 1e-6, f"{mesh}")
    scene.frame_set(1)
    tris, local = evaluated_triangles(paddle)
    obj_path = os.path.join(base, mesh["source"])
    with open(obj_path) as f:
        faces = sum(1 for line in f if line.startswith("f "))
    check(faces == tris and export.LAST_EXPORT["collider_triangles"]["paddle"] == tris, f"{faces} faces, {tris} evaluated")
    # Blender's own OBJ importer reads it back: same triangles, the rest pose in object axes.
    before = set(bpy.data.objects)
    check(bpy.ops.wm.obj_import(filepath=obj_path) == {"FINISHED"}, "Blender's OBJ importer refused the collider")
    (back,) = set(bpy.data.objects) - before
    check(len(back.data.polygons) == tris and all(len(p.vertices) == 3 for p in back.data.polygons), "OBJ triangles")
    got = np.array([tuple(back.matrix_world @ v.co) for v in back.data.vertices])
    check(np.allclose(got.min(0), local.min(0), atol=1e-5) and np.allclose(got.max(0), local.max(0), atol=1e-5),
          f"OBJ bounds {got.min(0)}..{got.max(0)} vs the evaluated mesh {local.min(0)}..{local.max(0)}")
    bpy.data.objects.remove(back)
    t = mesh["transform"]
    check(np.allclose(t["translate"], [0.6, 0.0, 0.3], atol=1e-6) and abs(t["rotate_deg"][2] - 30.0) < 1e-4, f"{t}")
    rows = mesh["path"]["keyframes"]
    check(len(rows) == 25 and all(len(r) == 8 for r in rows), f"path rows {len(rows)}")
    check(abs(rows[-1][0] - 1.0) < 1e-6 and abs(rows[-1][1] - 0.4) < 1e-6, f"last row {rows[-1]}")
    q0, q1 = Quaternion(rows[0][4:]), Quaternion(rows[-1][4:])
    turn = q1 @ q0.conjugated()
    axis, angle = turn.to_axis_angle()
    check(abs(math.degrees(angle) - 90.0) < 1e-3 and abs(axis.z - 1.0) < 1e-6, f"turn {math.degrees(angle)}° about {axis}")
    check(abs(math.degrees(q0.to_euler().z) - 30.0) < 1e-3, f"first row {rows[0]}")
    result["mesh_collider"] = {"triangles": tris, "turn_deg": math.degrees(angle), "rows": len(rows)}

    # --- the deforming one: every frame, world space ----------------------------------------------
    seq = by_source["colliders/squash_####.obj"]
    check("path" not in seq and "transform" not in seq, f"{seq}")
    files = sorted(f for f in os.listdir(os.path.join(base, "colliders")) if f.startswith("squash_"))
    check(files == [f"squash_{k:04d}.obj" for k in range(25)], f"sequence files {files}")

    def z_extent(name):
        with open(os.path.join(base, "colliders", name)) as f:
            ys = [float(line.split()[2]) for line in f if line.startswith("v ")]  # OBJ's Y is Blender's Z
        return max(ys) - min(ys)

    check(abs(z_extent(files[0]) - 0.2) < 1e-5 and abs(z_extent(files[-1]) - 0.06) < 1e-5,
          f"squash heights {z_extent(files[0])} -> {z_extent(files[-1])}")
    result["deforming_frames"] = len(files)

    # --- the oriented wall ------------------------------------------------------------------------
    box = next(c for c in doc["colliders"] if c["kind"] == "box")
    check(np.allclose(box["half_size"], [0.01, 0.5, 0.3], atol=1e-6), f"wall half sizes {box['half_size']}")
    angle = math.degrees(Quaternion(box["rotation"]).angle)
    check(abs(angle - 45.0) < 1e-3 and "path" not in box, f"wall {box}")
    result["wall"] = {"half_size": box["half_size"], "rotation_deg": angle}

    # --- presets at the object's size, and the slump warning --------------------------------------
    mats = {m["name"]: m for m in doc["materials"]}
    jm = mats[doc["objects"][0]["material"]]
    check(abs(jm["E"] - 3.0e4 * 0.3 / 0.5) < 1.0, f"jelly at 0.3 m: {jm}")
    check(not any("slump" in w for w in warnings), f"a preset at its size warned: {warnings}")
    big = add(bpy.ops.mesh.primitive_cube_add, "big jelly", size=2.0, location=(0.0, -3.0, 1.0))
    big.splatbake.role = "SOURCE"
    big.splatbake.source_kind = "BOX"
    st.presets_follow_size = False
    _, fixed_warnings = export.write_scene(bpy.context)
    check(any(w.startswith("big jelly (2.00 m tall) would slump") for w in fixed_warnings), f"{fixed_warnings}")
    st.presets_follow_size = True
    _, scaled_warnings = export.write_scene(bpy.context)
    check(not any("slump" in w for w in scaled_warnings), f"a preset at its size warned: {scaled_warnings}")
    big.splatbake.preset = "custom"
    big.splatbake.youngs_modulus = 2000.0
    _, custom_warnings = export.write_scene(bpy.context)
    check(any("big jelly" in w and "slump" in w for w in custom_warnings), f"{custom_warnings}")
    result["slump_warning"] = next(w for w in custom_warnings if "slump" in w)
    bpy.data.objects.remove(big)

    # --- a plane marked as a mesh source: warned about by name ---------------------------------------
    sheet = add(bpy.ops.mesh.primitive_plane_add, "sheet", size=0.4, location=(0.0, -1.5, 0.5))
    sheet.splatbake.role = "SOURCE"
    sheet.splatbake.source_kind = "MESH"
    _, sheet_warnings = export.write_scene(bpy.context)
    check(any(w.startswith("sheet is flat") for w in sheet_warnings), f"{sheet_warnings}")
    result["flat_warning"] = next(w for w in sheet_warnings if w.startswith("sheet"))
    bpy.data.objects.remove(sheet)
    return scene_toml


def paint_and_pin(bar, handle_below, lift_to, last_frame):
    """Marks `bar` a jelly mesh source whose vertex group "Seeds top" (local z > 0) is painted the
    seed preset and whose group "handle" (local x < `handle_below`) is pinned to the bar's keyed
    lift from its height at frame 1 to `lift_to` at `last_frame`."""
    top = bar.vertex_groups.new(name="Seeds top")
    top.add([v.index for v in bar.data.vertices if v.co.z > 0.0], 1.0, "REPLACE")
    handle = bar.vertex_groups.new(name="handle")
    handle.add([v.index for v in bar.data.vertices if v.co.x < handle_below], 1.0, "REPLACE")
    bar.splatbake.role = "SOURCE"
    bar.splatbake.source_kind = "MESH"
    bar.splatbake.preset = "jelly"
    part = bar.splatbake.parts.add()
    part.kind = "VERTEX_GROUP"
    part.vertex_group = "Seeds top"
    part.threshold = 0.5
    part.preset = "watermelon_seed"
    pin = bar.splatbake.pins.add()
    pin.vertex_group = "handle"
    bar.keyframe_insert("location", frame=1)
    bar.location.z = lift_to
    bar.keyframe_insert("location", frame=last_frame)
    scene.frame_set(1)


def painting_and_pins():
    """A two-material cube painted by a vertex group, and a pinned group following the animation."""
    bar = add(bpy.ops.mesh.primitive_cube_add, "bar", size=0.3, location=(0.0, -0.8, 0.3))
    bar.modifiers.new("subdivide", "SUBSURF").levels = 1
    paint_and_pin(bar, 0.0, 0.5, 25)
    scene_toml, _ = export.write_scene(bpy.context)
    doc = load(scene_toml)
    entry = next(o for o in doc["objects"] if o["name"] == "bar")
    seg = entry["segments"][-1]
    check(seg == {"by": "weight", "material": seg["material"], "attribute": "_SPLATBAKE_SEEDS_TOP", "threshold": 0.5},
          f"segment {seg}")
    check(seg["material"].startswith("watermelon_seed"), f"segment material {seg}")
    attrs = glb_attributes(os.path.join(os.path.dirname(scene_toml), entry["source"]))
    check("_SPLATBAKE_SEEDS_TOP" in attrs and "_SPLATBAKE_HANDLE" in attrs, f"GLB attributes {attrs}")
    check(not any(a.name.startswith("_SPLATBAKE") for a in bar.data.attributes), "export left attributes on the mesh")
    (pin_entry,) = entry["pins"]
    check(pin_entry["select"] == {"by": "weight", "attribute": "_SPLATBAKE_HANDLE", "threshold": 0.5}, f"{pin_entry}")
    rows = pin_entry["path"]["keyframes"]
    check(len(rows) == 25 and abs(rows[0][3] - 0.3) < 1e-6 and abs(rows[-1][3] - 0.5) < 1e-6, f"pin path {rows[::12]}")
    result["painted"] = {"attributes": attrs, "segment": seg, "pin_rows": len(rows)}
    return scene_toml


def velocity_checks():
    """Eased keys: x 0 -> 2.4 m over frames 1..25 (1 s, mean 2.4 m/s), Blender's default Bezier
    with auto-clamped handles, so x(s) = 2.4 (3 s² − 2 s³): the speed is 0 at the first key and
    1.5 × 2.4 = 3.6 m/s halfway. A linear turn of 90° in 1 s gives ω = π/2 about z."""
    thrown = add(bpy.ops.mesh.primitive_cube_add, "thrown", size=0.1, location=(0.0, 2.0, 0.5))
    thrown.splatbake.role = "SOURCE"
    thrown.splatbake.source_kind = "BOX"
    thrown.keyframe_insert("location", frame=1)
    thrown.keyframe_insert("rotation_euler", frame=1)
    thrown.location.x = 2.4
    thrown.rotation_euler.z = math.radians(90.0)
    thrown.keyframe_insert("location", frame=25)
    thrown.keyframe_insert("rotation_euler", frame=25)
    action = thrown.animation_data.action
    fcurves = action.fcurves if hasattr(action, "fcurves") else [c for layer in action.layers for s in layer.strips
                                                                  for b in s.channelbags for c in b.fcurves]
    for fc in fcurves:
        if fc.data_path == "rotation_euler":
            for k in fc.keyframe_points:
                k.interpolation = "LINEAR"
    measured = {}
    for start in (13, 1):
        scene.frame_start = start
        scene_toml, _ = export.write_scene(bpy.context)
        entry = next(o for o in load(scene_toml)["objects"] if o["name"] == "thrown")
        measured[start] = (entry.get("velocity", [0.0, 0.0, 0.0]), entry.get("angular_velocity", [0.0, 0.0, 0.0]))
    scene.frame_start = 1
    v_mid, w_mid = measured[13]
    check(abs(v_mid[0] - 3.6) < 0.01 and abs(v_mid[1]) < 1e-4 and abs(v_mid[2]) < 1e-4, f"mid-ease velocity {v_mid}")
    check(abs(w_mid[2] - math.pi / 2) < 1e-3 and abs(w_mid[0]) < 1e-4, f"angular velocity {w_mid}")
    v0, _ = measured[1]
    check(abs(v0[0]) < 0.01, f"velocity at the eased first key {v0} (a one-frame difference gives ~0.3 m/s)")
    result["velocity"] = {"mid_ease": v_mid, "angular": w_mid, "first_key": v0}
    bpy.data.objects.remove(thrown)


def heights(obj, frame):
    """(height, lowest z) of the imported splats at a scene frame, read from the object's data."""
    scene.frame_set(frame)
    if NATIVE:
        dg = bpy.context.evaluated_depsgraph_get()
        p = native.read_attribute(obj.evaluated_get(dg).data, "position")
    else:
        p = np.array([tuple(v.co) for v in obj.data.vertices])
    z = p[:, 2]
    return float(z.max() - z.min()), float(z.min()), len(p)


def bake_checks():
    ground()
    suzanne = add(bpy.ops.mesh.primitive_monkey_add, "suzanne", size=0.5, location=(0.0, 0.0, 0.5))
    dg = bpy.context.evaluated_depsgraph_get()
    lowest = min((suzanne.matrix_world @ v.co).z for v in suzanne.data.vertices)
    suzanne.location.z -= lowest - 0.005  # resting on the ground, 5 mm above it
    suzanne.splatbake.role = "SOURCE"
    suzanne.splatbake.source_kind = "MESH"
    suzanne.splatbake.preset = "jelly"
    st.particles_per_cell = 4
    st.keep_states = True
    dx = st.dx

    # Ctrl-C as a terminal sends it, once two frames are done: to this process (the baker in the
    # same process group gets it from the terminal; here the operator passes it on).
    # Ctrl-C reaches Python as KeyboardInterrupt only where SIGINT has Python's handler, as under a
    # terminal; a process a non-interactive shell starts in the background inherits SIGINT
    # ignored (Python then installs no handler), and two runs of this suite launched that way
    # finished this bake uncancelled. So the test sets it as a terminal has it.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    # What the interrupter saw when it sent the signal, for the failure message.
    sent = {}

    def interrupt_after_two_frames():
        while True:
            time.sleep(0.05)
            last = sb_bake.LAST_SEEN.get("done", 0)
            if last >= 2:
                sent.update(done=last, at=time.monotonic())
                os.kill(os.getpid(), signal.SIGINT)
                return

    sb_bake.LAST_SEEN.clear()
    threading.Thread(target=interrupt_after_two_frames, daemon=True).start()
    r = bpy.ops.splatbake.bake(import_after=True)
    res = dict(sb_bake.LAST_RESULT)
    check(r == {"CANCELLED"} and res["cancelled"], f"Ctrl-C: {r} {res}; SIGINT sent: {sent or 'never'}")
    check(st.status.startswith("Cancelled: ") and "of 24 frames kept" in st.status and "Resume" in st.status, st.status)
    check(0.0 < st.progress < 1.0, f"progress after a cancel: {st.progress}")
    kept = res["frames_done"]
    frames = sorted(f for f in os.listdir(os.path.join(st.output_dir, "ply")) if f.endswith(".ply"))
    check(len(frames) >= kept + 1 and kept >= 2, f"{kept} frames done, files {frames}")
    result["cancel"] = {"status": st.status, "returncode": res["returncode"], "frames_kept": kept}
    check(not any(o.get("splatbake_cache_dir") for o in scene.objects), "a cancelled bake imported")

    r = bpy.ops.splatbake.bake(resume=True, import_after=True)
    res = dict(sb_bake.LAST_RESULT)
    check(r == {"FINISHED"} and res["returncode"] == 0, f"resume: {r} {res}")
    check(sb_bake.LAST_RESULT_PRINTED["lines"] >= 3, f"{sb_bake.LAST_RESULT_PRINTED} progress lines")
    check(not any(line.lstrip().startswith("{") for line in res["stderr"].splitlines()), "raw JSON in the baker's words")
    result["progress_lines"] = sb_bake.LAST_RESULT_PRINTED["lines"]
    check(suzanne.hide_render, "the source still renders")
    splats = [o for o in scene.objects if o.get("splatbake_cache_dir")]
    check(len(splats) == 1, f"imported {[o.name for o in splats]}")
    obj = splats[0]
    h0, low0, n = heights(obj, 1)
    h1, low1, _ = heights(obj, 25)
    lowest = min(heights(obj, f)[1] for f in range(1, 26, 4))
    check(h1 >= 0.6 * h0, f"the jelly slumped: height {h1:.3f} m at the last frame, {h0:.3f} m at rest")
    check(min(lowest, low1) >= -0.5 * dx, f"splats {-min(lowest, low1):.4f} m inside the ground (half a cell {dx / 2})")
    result["jelly"] = {"splats": n, "height_rest": h0, "height_last": h1, "ratio": h1 / h0, "lowest": min(lowest, low1)}

    # Rebake from frame 21 (its kept state): the same object takes the new frames.
    name = obj.name
    st.from_frame = 21
    r = bpy.ops.splatbake.bake(rebake_from=True, import_after=True)
    res = dict(sb_bake.LAST_RESULT)
    check(r == {"FINISHED"}, f"rebake from frame 21: {res}")
    check("--from-frame" in res["args"] and res["args"][res["args"].index("--from-frame") + 1] == "20", f"{res['args']}")
    splats = [o for o in scene.objects if o.get("splatbake_cache_dir")]
    check(len(splats) == 1 and splats[0].name == name, f"the rebake piled up objects: {[o.name for o in splats]}")
    check(not any(o.name.startswith(name + ".") for o in scene.objects), f"{[o.name for o in scene.objects]}")
    h2, _, _ = heights(splats[0], 25)
    check(abs(h2 - h1) < 1e-6, f"the rebake from frame 21 changed the last frame: {h1} -> {h2}")
    result["rebake"] = {"object": name, "args": res["args"][-2:]}


def cache_frames():
    """The baked PLY frames, in order, as {property: array} (the add-on's own reader)."""
    from splatbake import ply

    folder = os.path.join(st.output_dir, "ply")
    names = sorted(f for f in os.listdir(folder) if f.startswith("frame_") and f.endswith(".ply"))
    return [ply.read_vertices(os.path.join(folder, n)) for n in names]


def positions(frame):
    return np.stack([frame["x"], frame["y"], frame["z"]], axis=1).astype(np.float64)


def world_box(obj, margin):
    """The object's world bounding box at the current frame, grown by `margin`."""
    corners = np.array([tuple(obj.matrix_world @ Vector(c)) for c in obj.bound_box])
    return corners.min(axis=0) - margin, corners.max(axis=0) + margin


RAY_DIRECTIONS = [Vector(d).normalized() for d in
                  [(1, 0.1, 0.2), (-0.2, 1, 0.1), (0.1, -0.3, 1), (-1, -0.2, 0.3), (0.3, -1, -0.2), (-0.1, 0.2, -1), (0.6, 0.6, 0.5)]]


def crossings(tree, origin, direction):
    """How many faces a ray from `origin` along `direction` passes through."""
    n, o = 0, origin
    while n < 256:
        hit, _, _, dist = tree.ray_cast(o, direction)
        if hit is None:
            return n
        n += 1
        o = hit + direction * 1e-5
    return n


def core_violations(paddle, points, depth):
    """Points deeper than `depth` inside the evaluated `paddle`: farther than `depth` from its
    surface (Blender's BVH of the evaluated mesh, in the object's frame) and inside by the
    crossing parity of most of seven rays (robust to a ray through a seam of an open mesh)."""
    from mathutils.bvhtree import BVHTree

    dg = bpy.context.evaluated_depsgraph_get()
    tree = BVHTree.FromObject(paddle.evaluated_get(dg), dg)
    to_local = paddle.matrix_world.inverted()
    deepest, inside = 0.0, 0
    for p in points:
        q = to_local @ Vector(p)
        _, _, _, dist = tree.find_nearest(q)
        if dist is None or dist <= depth:
            continue
        odd = sum(crossings(tree, q, d) % 2 for d in RAY_DIRECTIONS)
        if odd * 2 > len(RAY_DIRECTIONS):
            deepest = max(deepest, dist)
            inside += 1
    return inside, deepest


def sweep_checks():
    ground()
    scene.frame_end = 13  # 12 frames: 0.5 s at 24 fps
    st.particles_per_cell = 4
    dx = st.dx
    paddle = add(bpy.ops.mesh.primitive_monkey_add, "paddle", size=0.3, location=(0.0, 0.0, 0.0))
    ear = max((paddle.matrix_world @ v.co for v in paddle.data.vertices), key=lambda c: c.x)
    paddle.location.z = 0.06 - ear.z  # the ears at the cube's mid height
    paddle.rotation_euler = (0.0, 0.0, 0.0)
    paddle.keyframe_insert("rotation_euler", frame=1)
    paddle.rotation_euler = (0.0, 0.0, math.radians(90.0))
    paddle.keyframe_insert("rotation_euler", frame=13)
    paddle.splatbake.role = "COLLIDER"
    paddle.splatbake.collider_kind = "MESH"
    paddle.splatbake.mode = "slip"
    reach = math.hypot(ear.x, ear.y)
    angle = math.radians(60.0)
    jelly = add(bpy.ops.mesh.primitive_cube_add, "jelly", size=0.1,
                location=((reach - 0.05) * math.cos(angle), (reach - 0.05) * math.sin(angle), 0.0505))
    jelly.splatbake.role = "SOURCE"
    jelly.splatbake.source_kind = "BOX"
    jelly.splatbake.preset = "jelly"

    bar = add(bpy.ops.mesh.primitive_cube_add, "bar", size=0.3, location=(0.0, -0.6, 0.25))
    bar.scale = (1.0, 0.4, 0.4)
    # Six cuts: vertices at ±0.021 m about the middle and at x = -0.107 m, so the weights'
    # 0.5 crossings sit at z = 0 (the paint) and x = -0.086 m (the pin), local.
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.mesh.subdivide(number_cuts=6)
    bpy.ops.object.mode_set(mode="OBJECT")
    paint_and_pin(bar, -0.08, 0.35, 13)

    r = bpy.ops.splatbake.bake(import_after=False)
    check(r == {"FINISHED"}, f"the sweep bake: {r} {st.status}")
    frames = cache_frames()
    check(len(frames) == 13, f"{len(frames)} frames")
    rest = positions(frames[0])
    scene.frame_set(1)
    jlo, jhi = world_box(jelly, dx)
    in_jelly = np.all((rest >= jlo) & (rest <= jhi), axis=1)
    blo, bhi = world_box(bar, dx)
    bar_rest = bar.location.copy()
    # The inside test can fire: the Suzanne's own centre is deep inside it.
    check(core_violations(paddle, [tuple(paddle.matrix_world.translation)], dx)[0] == 1, "the head's centre is not inside")
    in_bar = np.all((rest >= blo) & (rest <= bhi), axis=1)
    check(in_jelly.sum() > 50 and in_bar.sum() > 1000 and not np.any(in_jelly & in_bar), f"{in_jelly.sum()} {in_bar.sum()}")

    # The sweep: the paddle's core (one cell in) stays empty of jelly in every frame.
    worst, deepest = 0, 0.0
    for k, frame in enumerate(frames):
        scene.frame_set(1 + k)
        n, d = core_violations(paddle, positions(frame)[in_jelly], dx)
        if os.environ.get("SWEEP_DEBUG"):
            print(f"SWEEP frame {k}: {n} inside, deepest {d:.4f}")
        worst, deepest = max(worst, n), max(deepest, d)
    check(worst == 0, f"{worst} jelly splats deeper than one cell ({dx} m) inside the paddle (deepest {deepest:.4f} m)")
    moved = float(np.linalg.norm(positions(frames[-1])[in_jelly].mean(axis=0) - rest[in_jelly].mean(axis=0)))
    check(moved >= 0.05, f"the paddle pushed the jelly {moved:.3f} m")

    # Painting: the seeds' material on the splats above the bar's middle, the jelly's below.
    mats = frames[0]["material_id"][in_bar]
    ids = sorted(set(int(m) for m in mats))
    check(len(ids) == 2, f"the painted bar has materials {ids}")
    upper = rest[in_bar][:, 2] > bar_rest.z
    share = {i: float(np.mean(mats == i)) for i in ids}
    seeds = max(ids, key=lambda i: np.mean(upper[mats == i]))
    check(abs(share[seeds] - upper.mean()) < 0.1, f"painted share {share} against {upper.mean():.3f} above the middle")
    check(np.mean(upper[mats == seeds]) > 0.9, "the painted material is not the top half")

    # Pins: the handle (well inside the pinned group) follows the lift of 0.1 m rigidly.
    handle_pts = in_bar & (rest[:, 0] < bar_rest.x - 0.11)
    lift = positions(frames[-1])[handle_pts] - rest[handle_pts]
    check(handle_pts.sum() > 100, f"{handle_pts.sum()} handle splats")
    err = float(np.abs(lift - np.array([0.0, 0.0, 0.1])).max())
    check(err < 0.25 * dx, f"the pinned handle strays {err:.4f} m from the bar's lift")
    free = in_bar & (rest[:, 0] > bar_rest.x + 0.11)
    sag = float((positions(frames[-1])[free] - rest[free])[:, 2].mean())
    check(sag < 0.1 - 0.005, f"the free end rose {sag:.3f} m, as much as the pinned handle")
    result["sweep"] = {"pushed_m": moved, "core_violations": worst, "deepest_inside_m": deepest,
                       "painted_share": share[seeds], "upper_share": float(upper.mean()),
                       "pin_error_m": err, "free_end_dz": sag, "splats": int(len(rest))}


if MODE == "export":
    velocity_checks()
    scene_toml = export_checks()
    painting_and_pins()
    scene_toml = export.write_scene(bpy.context)[0]
    plan = subprocess.run([BIN, "plan", scene_toml], capture_output=True, text=True)
    check(plan.returncode == 0, f"splatbake plan refused the exported scene:\n{plan.stderr}")
    result["plan_ok"] = True
    # Check scene: the baker's own slump warning, in words (a 0.3 m jelly at E 500 Pa).
    jelly = bpy.data.objects["jelly"]
    jelly.splatbake.preset = "custom"
    jelly.splatbake.youngs_modulus = 500.0
    check(bpy.ops.splatbake.check_scene() == {"FINISHED"}, f"check_scene: {st.status}")
    said = sb_bake.LAST_RESULT["check_warnings"]
    from_plan = [w for w in said if w.startswith("jelly (") and w.endswith("holds it")]
    check(from_plan and not any("{" in w for w in said), f"check_scene said {said}")
    check(st.status.startswith("Checked: "), st.status)
    result["plan_slump_warning"] = from_plan[0]
elif MODE == "sweep":
    sweep_checks()
else:
    bake_checks()
print("RESULT " + json.dumps(result))
