"""Blender 5.3's native Gaussian splats both ways, in real Blender (bpy 5.3.1), driven by
tests/blender_addon.rs:

    python native.py ADDON_ZIP WORK_DIR SPLATBAKE_BIN

- Import: a degree-3 PLY cache whose last frame has fewer splats comes in through
  `splatbake.import_cache` as one native splat object equal, attribute for attribute, to Blender's
  own `wm.ply_import` of the first frame, and after `frame_set` of the last one (and back).
- Export: the real capture imported with `splatbake.import_splat`, duplicated, resized to fewer
  points and transformed, or with points deleted by a Geometry Nodes modifier, plus a degree-3 splat turned and mirrored, go out through
  `splatbake.export_scene` as PLYs beside the scene (world transform applied), which
  `splatbake plan` accepts and Blender's own importer reads back; `splatbake.export_splats`
  writes PLY and SPZ (via `splatbake convert`), read back with Blender's `wm.spz_import`.
- A non-uniform scale re-fits each Gaussian: exported covariance = A Σ Aᵀ (built here with
  mathutils, independently of the add-on's numpy).
- The panel's helpers: splat count and SH degree; the relit image sequence as camera background.
Prints `RESULT {json}` last; Rust re-checks the exported PLYs (SH bands with the crate's own
evaluator)."""

import json
import math
import os
import subprocess
import sys
import tomllib

import bpy
import numpy as np
from mathutils import Euler, Matrix, Quaternion, Vector

ZIP, WORK, BIN = sys.argv[1:4]
os.makedirs(WORK, exist_ok=True)
result = {"blender": list(bpy.app.version)}


def check(cond, what):
    if not cond:
        raise AssertionError(what)


check(bpy.app.version >= (5, 3, 0), f"native splats need Blender 5.3+, this is {bpy.app.version}")
check(bpy.ops.preferences.addon_install(filepath=ZIP, overwrite=True) == {"FINISHED"}, "addon_install failed")
check(bpy.ops.preferences.addon_enable(module="splatbake") == {"FINISHED"}, "addon_enable failed")
from splatbake import cache_import, native, ply  # noqa: E402

os.environ["SPLATBAKE_BIN"] = BIN
for o in list(bpy.data.objects):
    bpy.data.objects.remove(o)
scene = bpy.context.scene
scene.frame_start = 1

PROPS = ["x", "y", "z", "nx", "ny", "nz"] + [f"f_dc_{i}" for i in range(3)] + [f"f_rest_{i}" for i in range(45)]
PROPS += ["opacity"] + [f"scale_{i}" for i in range(3)] + [f"rot_{i}" for i in range(4)]


def write_ply(path, n, seed, extras=()):
    """A degree-3 INRIA PLY with normals, an int material_id and float `extras`, written without
    the add-on."""
    rng = np.random.default_rng(seed)
    props = PROPS + list(extras)
    rec = np.zeros(n, dtype=[(p, "<f4") for p in props] + [("material_id", "<i4")])
    for p in props:
        rec[p] = rng.normal(0.0, 0.3, n)
    rec["opacity"] = rng.normal(1.0, 1.0, n)
    for i in range(3):
        rec[f"scale_{i}"] = rng.uniform(-4.5, -3.0, n)
    rec["material_id"] = np.arange(n) % 3
    header = f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\n"
    header += "".join(f"property float {p}\n" for p in props) + "property int material_id\nend_header\n"
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(rec.tobytes())
    return rec


_WIDTH = {"FLOAT": ("value", 1), "INT": ("value", 1), "FLOAT_VECTOR": ("vector", 3), "FLOAT4": ("vector", 4),
          "QUATERNION": ("value", 4)}


def attributes_of(data):
    out = {}
    for a in data.attributes:
        if a.domain == "POINT" and not a.name.startswith(".") and a.data_type in _WIDTH:
            key, k = _WIDTH[a.data_type]
            v = np.zeros(len(a.data) * k)
            a.data.foreach_get(key, v)
            out[a.name] = (a.data_type, v.reshape(-1, k))
    return out


def blender_import(path, op=bpy.ops.wm.ply_import):
    """Blender's own importer's object for one file (the caller removes it)."""
    before = set(bpy.data.objects)
    check(op(filepath=path) == {"FINISHED"}, f"{op} {path}")
    new = list(set(bpy.data.objects) - before)
    check(len(new) == 1, f"{path}: {len(new)} objects")
    return new[0]


def same_as_blender(obj, path, what):
    ref = blender_import(path)
    check(native.is_native_splat(ref), f"{path}: Blender did not read a splat")
    mine, theirs = attributes_of(obj.data), attributes_of(ref.data)
    check(sorted(mine) == sorted(theirs), f"{what}: attributes {sorted(mine)} vs Blender's {sorted(theirs)}")
    worst = 0.0
    for name, (kind, v) in theirs.items():
        check(mine[name][0] == kind, f"{what}: {name} is {mine[name][0]}, Blender's is {kind}")
        check(mine[name][1].shape == v.shape, f"{what}: {name} shape {mine[name][1].shape} vs {v.shape}")
        err = float(np.abs(mine[name][1] - v).max()) if len(v) else 0.0
        check(np.allclose(mine[name][1], v, rtol=1e-6, atol=1e-6), f"{what}: {name} off by {err}")
        worst = max(worst, err)
    bpy.data.objects.remove(ref)
    return {"points": len(obj.data.points), "attributes": len(theirs), "max_abs_diff": worst}


# --- import: a cache of three frames, the last with fewer splats ------------------------------------
cache = os.path.join(WORK, "cache")
counts = [300, 300, 200]
for k, n in enumerate(counts):
    # Names Blender's importer drops (colour, UV s/t) or keeps (u, texture_u, vel_x) on a splat.
    write_ply(os.path.join(cache, "ply", f"frame_{k:04d}.ply"), n, k, ["red", "alpha", "s", "u", "texture_u", "vel_x"])
os.makedirs(os.path.join(cache, "images"), exist_ok=True)
for k in range(3):
    im = bpy.data.images.new(f"relit{k}", 8, 6)
    im.pixels[:] = [k / 3.0, 0.5, 0.2, 1.0] * 48
    im.filepath_raw = os.path.join(cache, "images", f"frame_{k:04d}.png")
    im.file_format = "PNG"
    im.save()
    bpy.data.images.remove(im)
check(bpy.ops.splatbake.import_cache(directory=cache) == {"FINISHED"}, "import_cache failed")
obj = next(o for o in scene.objects if o.get("splatbake_cache_dir"))
check(native.is_native_splat(obj), f"cache imported as {obj.type}, not a native splat")
check(not obj.modifiers, "a native splat needs no Geometry Nodes display")
frames = cache_import.ply_frames(cache)
compared = [same_as_blender(obj, frames[0][1], "first frame")]
scene.frame_set(3)
compared.append(same_as_blender(obj, frames[-1][1], "last frame"))
scene.frame_set(1)
compared.append(same_as_blender(obj, frames[0][1], "first frame again"))
check([c["points"] for c in compared] == [300, 200, 300], f"frame swap counts {compared}")
check(native.summary(obj) == (300, 3), f"panel summary {native.summary(obj)}")
# No camera yet: the relit sequence went to the sequencer, all three images.
strips = list(scene.sequence_editor.strips)
check(len(strips) == 1 and len(strips[0].elements) == 3, f"sequencer strips {[(s.name, len(s.elements)) for s in strips]}")
result["import"] = compared

# Bad input: a frame that is no splat to Blender is refused with its file and field named, and
# nothing is left behind.
bad = os.path.join(WORK, "bad")
os.makedirs(bad, exist_ok=True)
with open(os.path.join(bad, "frame_0000.ply"), "wb") as f:
    f.write(b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
            b"property float z\nproperty float f_dc_0\nend_header\n" + np.zeros(4, "<f4").tobytes())
objects_before = (len(bpy.data.objects), len(bpy.data.collections))
try:
    bpy.ops.splatbake.import_cache(directory=bad)
    raise AssertionError("a PLY without splat properties was imported")
except RuntimeError as e:
    check("frame_0000.ply" in str(e) and "lacks" in str(e) and "opacity" in str(e), f"message: {e}")
check((len(bpy.data.objects), len(bpy.data.collections)) == objects_before, "a refused import left something")
try:
    native.attributes_from_ply({p: np.zeros(1, np.float32) for p in native.SPLAT_PROPS + ("s", "t")}, "uv.ply")
    raise AssertionError("s/t accepted")
except native.SplatError as e:
    check("uv.ply" in str(e) and "s and t" in str(e), f"message: {e}")

# The relit sequence behind a camera (the panel's button).
cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
scene.collection.objects.link(cam)
scene.camera = cam
check(bpy.ops.splatbake.relit_background(directory=cache) == {"FINISHED"}, "relit_background failed")
check(bpy.ops.splatbake.relit_background(directory=cache) == {"FINISHED"}, "relit_background (again) failed")
bgs = list(cam.data.background_images)
check(len(bgs) == 1 and bgs[0].image.source == "SEQUENCE" and bgs[0].image_user.frame_duration == 3,
      f"camera background {[(b.image and b.image.filepath) for b in bgs]}")
check(cam.data.show_background_images, "background not shown")
obj.splatbake.role = "NONE"
obj.hide_render = True

# --- export: the real capture, duplicated, resized and moved ---------------------------------------
donut_path = os.environ["SPLATBAKE_REAL_SPLAT"]
check(bpy.ops.splatbake.import_splat(filepath=donut_path) == {"FINISHED"}, "import_splat failed")
donut = next(o for o in scene.objects if o.splatbake.role == "SOURCE")
check(native.is_native_splat(donut), "import_splat did not give a native splat")
donut.splatbake.role = "NONE"
dup = donut.copy()
dup.data = donut.data.copy()
dup.name = "edited"
scene.collection.objects.link(dup)
before = attributes_of(dup.data)
KEEP = 1000
dup.data.resize(KEEP)
after = attributes_of(dup.data)
for name in ("position", "radiance:base", "scale", "rotation"):
    check(np.array_equal(after[name][1], before[name][1][:KEEP]), f"resize did not keep the first points' {name}")
dup.location = (0.1, -0.2, 0.3)
dup.rotation_euler = Euler((0.3, -0.5, 1.1))
dup.scale = (0.5, 0.5, 0.5)
dup.splatbake.role = "SOURCE"

# A degree-3 splat turned and mirrored (a negative scale), to check every SH band.
sh_src = os.path.join(WORK, "sh3.ply")
write_ply(sh_src, 64, 7)
check(bpy.ops.splatbake.import_splat(filepath=sh_src) == {"FINISHED"}, "import_splat (degree 3) failed")
turned = next(o for o in scene.objects if o.splatbake.role == "SOURCE" and o is not dup)
turned.name = "turned"
turned.rotation_euler = Euler((-0.7, 0.4, 2.0))
turned.scale = (-1.0, -1.0, -1.0)
turned.location = (0.0, 0.0, 0.5)
bpy.context.view_layer.update()

scene.frame_start, scene.frame_end = 1, 3
scene_dir = os.path.join(WORK, "scene")
scene_toml = os.path.join(scene_dir, "scene.toml")
check(bpy.ops.splatbake.export_scene(filepath=scene_toml) == {"FINISHED"}, "export_scene failed")
with open(scene_toml, "rb") as f:
    doc = tomllib.load(f)
entries = {o["name"]: o for o in doc["objects"]}
check(sorted(entries) == ["edited", "turned"], f"objects {sorted(entries)}")
for name, e in entries.items():
    check(e["source"] == f"splats/{name}.ply" and "transform" not in e, f"{name}: entry {e}")
plan = subprocess.run([BIN, "plan", scene_toml], capture_output=True, text=True)
check(plan.returncode == 0, f"splatbake plan refused the exported scene:\n{plan.stderr}")

edited_ply = os.path.join(scene_dir, "splats", "edited.ply")
out = ply.read_vertices(edited_ply)
check(len(out["x"]) == KEEP, f"exported {len(out['x'])} splats, the edited object has {KEEP}")
mw = np.array(dup.matrix_world)
want = before["position"][1][:KEEP] @ mw[:3, :3].T + mw[:3, 3]
got = np.stack([out["x"], out["y"], out["z"]], 1)
check(np.allclose(got, want, atol=1e-6), f"positions off by {np.abs(got - want).max()}")
# Rotations: the object's rotation times each splat's, compared with mathutils.
rq = dup.matrix_world.to_quaternion()
for i in (0, 17, KEEP - 1):
    q0 = Quaternion(after["rotation"][1][i])
    w = rq @ q0
    e = Quaternion([out[f"rot_{j}"][i] for j in range(4)])
    check(abs(abs(w.dot(e)) - 1.0) < 1e-5, f"rotation of splat {i}: {e} vs {w}")
check(np.allclose(np.exp(out["scale_0"]), after["scale"][1][:, 0] * 0.5, rtol=1e-5), "scales not halved")
# Blender's own importer reads the export back as the same splats.
back = blender_import(edited_ply)
check(native.is_native_splat(back) and len(back.data.points) == KEEP, "Blender does not read the exported PLY")
bb = attributes_of(back.data)
check(np.allclose(bb["radiance:base"][1], after["radiance:base"][1], atol=1e-5), "colour/opacity changed on export")
bpy.data.objects.remove(back)
result["edited"] = {"points": KEEP, "ply": edited_ply, "matrix": [list(r) for r in dup.matrix_world]}
result["turned"] = {
    "ply": os.path.join(scene_dir, "splats", "turned.ply"),
    "source": sh_src,
    "matrix": [list(r) for r in turned.matrix_world],
}

# --- non-uniform scale: each covariance is A Σ Aᵀ ------------------------------------------------------
squash = donut.copy()
squash.data = donut.data.copy()
squash.name = "squashed"
scene.collection.objects.link(squash)
squash.data.resize(50)
squash.scale = (2.0, 0.5, 1.0)
squash.rotation_euler = Euler((0.2, 0.1, -0.4))
bpy.context.view_layer.update()
from splatbake import export as sb_export  # noqa: E402

squash_ply = os.path.join(WORK, "squashed.ply")
n, warnings = sb_export.export_splats(bpy.context, [squash], squash_ply)
check(n == 50 and any("non-uniform" in w for w in warnings), f"non-uniform export: {n} {warnings}")
sq = ply.read_vertices(squash_ply)
src = attributes_of(squash.data)
A = squash.matrix_world.to_3x3()
for i in range(0, 50, 7):
    r = Quaternion(src["rotation"][1][i]).to_matrix()
    s = Matrix.Diagonal(Vector(src["scale"][1][i]))
    m = A @ r @ s
    want = m @ m.transposed()
    r2 = Quaternion([sq[f"rot_{j}"][i] for j in range(4)]).normalized().to_matrix()
    s2 = Matrix.Diagonal(Vector([math.exp(sq[f"scale_{j}"][i]) for j in range(3)]))
    m2 = r2 @ s2
    got = m2 @ m2.transposed()
    err = max(abs(want[a][b] - got[a][b]) for a in range(3) for b in range(3))
    check(err < 1e-5 * max(abs(want[a][a]) for a in range(3)), f"covariance of splat {i} off by {err}")
result["squashed_warning"] = warnings[0]

# --- points deleted by a Geometry Nodes modifier: the export is the evaluated object --------------
cut = donut.copy()
cut.data = donut.data.copy()
cut.name = "cut"
scene.collection.objects.link(cut)
ng = bpy.data.node_groups.new("splatbake test cut", "GeometryNodeTree")
ng.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
ng.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
gi, go = ng.nodes.new("NodeGroupInput"), ng.nodes.new("NodeGroupOutput")
delete = ng.nodes.new("GeometryNodeDeleteGeometry")
delete.domain = "POINT"
sep = ng.nodes.new("ShaderNodeSeparateXYZ")
above = ng.nodes.new("FunctionNodeCompare")
above.data_type, above.operation = "FLOAT", "GREATER_THAN"
above.inputs[1].default_value = 0.03
ng.links.new(gi.outputs[0], delete.inputs["Geometry"])
ng.links.new(ng.nodes.new("GeometryNodeInputPosition").outputs[0], sep.inputs[0])
ng.links.new(sep.outputs[2], above.inputs[0])
ng.links.new(above.outputs[0], delete.inputs["Selection"])
ng.links.new(delete.outputs[0], go.inputs[0])
cut.modifiers.new("cut", "NODES").node_group = ng
bpy.context.view_layer.update()
cut_ply = os.path.join(WORK, "cut.ply")
n, _ = sb_export.export_splats(bpy.context, [cut], cut_ply)
z = attributes_of(donut.data)["position"][1][:, 2]
kept = int((z <= np.float32(0.03)).sum())
cp = ply.read_vertices(cut_ply)
check(n == kept == len(cp["x"]) and 0 < kept < len(z), f"cut: exported {n}, kept {kept} of {len(z)}")
check(float(cp["z"].max()) <= 0.03 + 1e-6, "cut: a deleted point was exported")
result["cut"] = {"kept": kept, "of": len(z)}

# --- export_splats: the selection to PLY and (through `splatbake convert`) SPZ --------------------------
for o in scene.objects:
    o.select_set(o in (dup, turned))
merged = os.path.join(WORK, "out", "selection.ply")
check(bpy.ops.splatbake.export_splats(filepath=merged) == {"FINISHED"}, "export_splats PLY failed")
m = ply.read_vertices(merged)
check(len(m["x"]) == KEEP + 64, f"merged export has {len(m['x'])} splats")
check(sum(1 for k in m if k.startswith("f_rest_")) == 45, "merged export: SH not padded to degree 3")
spz = os.path.join(WORK, "out", "selection.spz")
check(bpy.ops.splatbake.export_splats(filepath=spz) == {"FINISHED"}, "export_splats SPZ failed")
back = blender_import(spz, bpy.ops.wm.spz_import)
check(native.is_native_splat(back) and len(back.data.points) == KEEP + 64, f"Blender's SPZ import: {back.type}")
pos = attributes_of(back.data)["position"][1]
mpos = np.stack([m["x"], m["y"], m["z"]], 1)
check(np.abs(pos - mpos).max() < 2e-3, f"SPZ positions off by {np.abs(pos - mpos).max()}")
# Blender's SPZ importer turns SPZ's Y-up into Z-up, which the export undid: the same ellipsoids
# (covariances within SPZ's 8-bit log-scale steps; a quaternion may differ by axis signs, which no
# Gaussian shows).
spz_attrs = attributes_of(back.data)


def covariance(q, s):
    r = Quaternion(q).normalized().to_matrix()
    m = r @ Matrix.Diagonal(Vector(s))
    return np.array(m @ m.transposed())


worst = 0.0
for i in range(0, KEEP + 64, 37):
    want = covariance([m[f"rot_{j}"][i] for j in range(4)], [math.exp(m[f"scale_{j}"][i]) for j in range(3)])
    got = covariance(spz_attrs["rotation"][1][i], spz_attrs["scale"][1][i])
    worst = max(worst, float(np.abs(got - want).max() / np.abs(want).max()))
check(worst < 0.15, f"SPZ covariances do not re-import where they were (relative error {worst})")
bpy.data.objects.remove(back)
for o in scene.objects:
    o.select_set(o in (dup, turned))
try:
    bpy.ops.splatbake.export_splats(filepath=os.path.join(WORK, "out", "selection.xyz"))
    raise AssertionError("an unknown extension was written")
except RuntimeError as e:
    check("unknown splat format" in str(e) and "selection.xyz" in str(e), f"message: {e}")
check(not os.path.exists(os.path.join(WORK, "out", "selection.xyz")), "partial output left")
result["spz"] = spz
print("RESULT " + json.dumps(result))
