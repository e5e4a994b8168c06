"""End-to-end check of the splatbake add-on in real Blender (the bpy wheel), driven by
tests/blender_addon.rs:

    python e2e.py ADDON_ZIP WORK_DIR SPLATBAKE_BIN MODE

MODE `handmade`: the cache is a PLY sequence this script writes itself (INRIA layout +
material_id), so import is checked independently of the baker. MODE `bake`: the scene is baked
by the real binary through `bpy.ops.splatbake.bake()` (its synchronous execute path: background
mode has no event loop for the modal one), then cancelled mid-bake through the same `BakeJob` the
modal operator uses and resumed. Both modes install the zip with `preferences.addon_install`,
export a scene and validate it with `splatbake plan`, import the cache, compare every attribute
with Blender's own PLY importer, step frames, and render one frame with Cycles on the CPU.
Runs in Blender 5.0.1 (the mesh + Geometry Nodes path) and 5.3.1 (native splats: the cache must
equal `wm.ply_import` attribute for attribute, and the USD ParticleField is read by Blender).
Prints `RESULT {json}` last; any failed check raises.
"""

import json
import math
import os
import subprocess
import sys
import time
import tomllib

import bpy
import numpy as np

ZIP, WORK, BIN, MODE = sys.argv[1:5]
os.makedirs(WORK, exist_ok=True)
result = {"mode": MODE}


def check(cond, what):
    if not cond:
        raise AssertionError(what)


# --- install and enable the zipped add-on ---------------------------------------------------
check(bpy.ops.preferences.addon_install(filepath=ZIP, overwrite=True) == {"FINISHED"}, "addon_install failed")
check(bpy.ops.preferences.addon_enable(module="splatbake") == {"FINISHED"}, "addon_enable failed")
check("splatbake" in bpy.context.preferences.addons, "add-on not enabled")
import splatbake  # noqa: E402  (the installed copy, from BLENDER_USER_RESOURCES)
from splatbake import bake as sb_bake, cache_import, native, ply, prefs  # noqa: E402

check(os.path.realpath(splatbake.__file__).startswith(os.path.realpath(os.environ["BLENDER_USER_RESOURCES"])),
      f"imported the add-on from {splatbake.__file__}, not the installed copy")
os.environ["SPLATBAKE_BIN"] = BIN
check(prefs.find_binary(bpy.context) == BIN, "SPLATBAKE_BIN not honoured")
result["bl_info_version"] = list(splatbake.bl_info["version"])
# Blender 5.3+ imports splats natively (POINTCLOUD of type GAUSSIAN_SPLAT); 5.0-5.2 as a mesh + GN.
NATIVE = bpy.app.version >= (5, 3, 0)
check(native.available() == NATIVE, f"native path chosen wrongly for {bpy.app.version}")
result["native"] = NATIVE
result["blender"] = list(bpy.app.version)

# --- a small scene: a jelly cube and a two-material sphere above the ground, a moving bullet -----
for o in list(bpy.data.objects):
    bpy.data.objects.remove(o)
scene = bpy.context.scene
scene.frame_start, scene.frame_end = 1, 4
scene.render.fps = 24
bpy.ops.mesh.primitive_cube_add(size=0.2, location=(0.0, 0.0, 0.25))
cube = bpy.context.object
cube.name = "jelly"
cube.splatbake.role = "SOURCE"
cube.splatbake.source_kind = "BOX"
cube.splatbake.preset = "jelly"
bpy.ops.mesh.primitive_uv_sphere_add(radius=0.1, location=(0.4, 0.0, 0.25))
melon = bpy.context.object
melon.name = "melon"
melon.splatbake.role = "SOURCE"
melon.splatbake.source_kind = "SPHERE"
melon.splatbake.preset = "watermelon_flesh"
bpy.ops.object.empty_add(type="SPHERE", radius=0.05, location=(0.4, 0.0, 0.25))
core = bpy.context.object
core.name = "melon core"
part = melon.splatbake.parts.add()
part.kind = "INSIDE_OBJECT"
part.region = core
# The rind, not the seed: at the melon's 0.2 m the size-scaled seed (E 100 kPa) would set a 3x
# shorter time step for this whole test than the jelly does.
part.preset = "watermelon_rind"
bpy.ops.mesh.primitive_plane_add(size=2.0)
ground = bpy.context.object
ground.name = "ground"
ground.splatbake.role = "COLLIDER"
ground.splatbake.collider_kind = "GROUND"
bpy.ops.mesh.primitive_uv_sphere_add(radius=0.03, location=(-0.4, 0.0, 0.25))
bullet = bpy.context.object
bullet.name = "bullet"
bullet.splatbake.role = "COLLIDER"
bullet.splatbake.collider_kind = "SPHERE"
bullet.keyframe_insert("location", frame=1)
bullet.location.x = 0.2
bullet.keyframe_insert("location", frame=4)
bpy.ops.object.light_add(type="SUN", location=(0.0, 0.0, 3.0))
bpy.context.object.data.energy = 3.0
bpy.ops.object.camera_add(location=(0.2, -1.6, 0.6), rotation=(math.radians(80), 0.0, 0.0))
scene.camera = bpy.context.object
scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 160, 120, 100
st = scene.splatbake
st.output_dir = os.path.join(WORK, "bake")
st.dx = 0.05
st.particles_per_cell = 1
st.out_ply = True

# --- a real capture through the add-on's splat import ---------------------------------------------
DONUT = os.environ.get("SPLATBAKE_REAL_SPLAT")
if DONUT:
    check(bpy.ops.splatbake.import_splat(filepath=DONUT) == {"FINISHED"}, "import_splat failed")
    donut = next(o for o in scene.objects if o.splatbake.role == "SOURCE" and o.splatbake.source_kind == "SPLAT")
    check(donut.splatbake.splat_path == DONUT, "splat path not kept")
    from splatbake import ply as sb_ply  # noqa: E402

    raw = sb_ply.read_vertices(DONUT)
    if NATIVE:
        check(native.is_native_splat(donut) and not donut.modifiers, "5.3: the splat is not Blender's native splat")
        check(len(donut.data.points) == len(raw["x"]), "splat count")
        base = native.read_attribute(donut.data, "radiance:base")
        check(np.allclose(base[:, 3], 1 / (1 + np.exp(-raw["opacity"].astype(np.float64))), atol=1e-6), "opacity")
        check(np.allclose(base[:, 2], raw["f_dc_2"], atol=1e-6), "f_dc_2")
    else:
        check(any(m.type == "NODES" for m in donut.modifiers), "imported splat has no splat display")
        check(len(donut.data.vertices) == len(raw["x"]), "splat count")
        for name in ("opacity", "scale_0", "rot_0", "f_dc_2"):
            a = donut.data.attributes.get(name)
            check(a is not None, f"imported splat lacks {name}")
            v = np.zeros(len(a.data))
            a.data.foreach_get("value", v)
            check(np.allclose(v, raw[name], atol=1e-6), f"{name} differs from the file")
    donut.location = (0.0, 0.5, 0.2)
    donut.scale = (0.5, 0.5, 0.5)
    splat_scene = os.path.join(WORK, "splat_scene", "scene.toml")
    check(bpy.ops.splatbake.export_scene(filepath=splat_scene) == {"FINISHED"}, "export with a splat source failed")
    with open(splat_scene, "rb") as f:
        sdoc = tomllib.load(f)
    entry = next(o for o in sdoc["objects"] if o.get("source", "").endswith(".ply"))
    source = os.path.normpath(os.path.join(os.path.dirname(splat_scene), entry["source"]))
    if NATIVE:
        # The object's current attributes, world transform applied, beside the scene file.
        check(entry["source"] == f"splats/{donut.name}.ply" and "transform" not in entry, f"native splat entry {entry}")
        out = sb_ply.read_vertices(source)
        check(len(out["x"]) == len(raw["x"]), "native export count")
        check(np.allclose(out["y"], raw["y"] * 0.5 + 0.5, atol=1e-6), "native export: world transform not applied")
        check(np.allclose(out["scale_0"], raw["scale_0"] + np.log(0.5), atol=1e-5), "native export: scales")
    else:
        check(source == os.path.normpath(DONUT), f"splat source path {entry['source']}")
        check(entry["transform"]["translate"] == [0.0, 0.5, 0.2] and abs(entry["transform"]["scale"] - 0.5) < 1e-6,
              f"splat transform {entry['transform']}")
    result["splat_import"] = {"splats": len(raw["x"]), "source": entry["source"]}
    donut.splatbake.role = "NONE"
    donut.hide_render = True

# --- export and validate with the real binary -------------------------------------------------
check(bpy.ops.splatbake.export_scene() == {"FINISHED"}, "export_scene failed")
scene_toml = os.path.join(st.output_dir, "scene.toml")
check(os.path.isfile(scene_toml), "no scene.toml")
with open(scene_toml, "rb") as f:
    doc = tomllib.load(f)
check(doc["simulation"]["frames"] == 3 and doc["simulation"]["fps"] == 24.0, f"frames/fps: {doc['simulation']}")
check([o["name"] for o in doc["objects"]] == ["jelly", "melon"], f"objects: {doc['objects']}")
check(doc["objects"][0]["shape"] == {"kind": "box", "size": [0.2, 0.2, 0.2]}, f"box: {doc['objects'][0]}")
check(doc["objects"][1]["segments"][0]["by"] == "sphere", f"segments: {doc['objects'][1]}")
kinds = sorted(c["kind"] for c in doc["colliders"])
check(kinds == ["ground", "sphere"], f"colliders: {kinds}")
path = next(c for c in doc["colliders"] if c["kind"] == "sphere")["path"]["keyframes"]
check(len(path) == 4 and abs(path[0][1] + 0.4) < 1e-6 and abs(path[-1][1] - 0.2) < 1e-6, f"bullet path: {path}")
check(abs(path[-1][0] - 3 / 24) < 1e-6, f"bullet path times: {path}")
# Relighting is off unless asked for (issue 28): no lights in the scene file, so no relit/ cache.
check(not st.use_lights and not doc.get("lights") and "camera" in doc, f"lights exported by default: {doc.get('lights')}")
st.use_lights = True
check(bpy.ops.splatbake.export_scene() == {"FINISHED"}, "export_scene (with lights) failed")
with open(scene_toml, "rb") as f:
    lit_doc = tomllib.load(f)
check(lit_doc["lights"][0]["kind"] == "directional", "lights missing")
st.use_lights = False
check(bpy.ops.splatbake.export_scene() == {"FINISHED"}, "export_scene failed")
plan = subprocess.run([BIN, "plan", scene_toml], capture_output=True, text=True)
check(plan.returncode == 0, f"splatbake plan refused the exported scene:\n{plan.stderr}")
result["plan_ok"] = True

# --- the cache --------------------------------------------------------------------------------
bake_dir = st.output_dir


def write_inria_ply(path, xyz, frame):
    """An INRIA 3DGS PLY (degree-1 SH) with an int material_id, written independently of the add-on."""
    n = len(xyz)
    props = ["x", "y", "z", "nx", "ny", "nz"] + [f"f_dc_{i}" for i in range(3)] + [f"f_rest_{i}" for i in range(9)]
    props += ["opacity"] + [f"scale_{i}" for i in range(3)] + [f"rot_{i}" for i in range(4)]
    dtype = [(p, "<f4") for p in props] + [("material_id", "<i4")]
    rec = np.zeros(n, dtype=dtype)
    rec["x"], rec["y"], rec["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2] - 0.02 * frame
    rng = np.random.default_rng(frame)
    for i in range(3):
        rec[f"f_dc_{i}"] = rng.uniform(-1.5, 1.5, n)
        rec[f"scale_{i}"] = np.log(0.02)
    for i in range(9):
        rec[f"f_rest_{i}"] = rng.normal(0.0, 0.1, n)
    rec["opacity"] = 3.0
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for i in range(4):
        rec[f"rot_{i}"] = q[:, i] * 2.0  # unnormalised, as captures store them
    rec["material_id"] = (np.arange(n) % 3).astype(np.int32)
    header = "ply\nformat binary_little_endian 1.0\nelement vertex %d\n" % n
    header += "".join(f"property float {p}\n" for p in props) + "property int material_id\nend_header\n"
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(rec.tobytes())


if MODE == "handmade":
    g = np.linspace(-0.1, 0.1, 6)
    xyz = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) + [0.0, 0.0, 0.25]
    for k in range(4):
        write_inria_ply(os.path.join(bake_dir, f"frame_{k:04d}.ply"), xyz.astype(np.float32), k)
    # A relit image sequence, as the baker's png output would leave it.
    os.makedirs(os.path.join(bake_dir, "images"), exist_ok=True)
    for k in range(4):
        im = bpy.data.images.new(f"relit{k}", 8, 6)
        im.pixels[:] = [k / 4.0, 0.5, 0.2, 1.0] * 48
        im.filepath_raw = os.path.join(bake_dir, "images", f"frame_{k:04d}.png")
        im.file_format = "PNG"
        im.save()
        bpy.data.images.remove(im)
else:
    # Bake through the operator (synchronous execute path), with every cache Blender reads.
    st.out_vdb = True
    st.out_usd = True
    usd_python = os.environ.get("SPLATBAKE_USD_PYTHON") or sys.executable
    bpy.context.preferences.addons["splatbake"].preferences.usd_python = usd_python
    check(bpy.ops.splatbake.bake() == {"FINISHED"}, f"bake failed: {sb_bake.LAST_RESULT}")
    r = sb_bake.LAST_RESULT
    check(r["returncode"] == 0 and r["events"] > 0, f"bake result: {r}")
    check("--progress" in r["args"] and r["args"][0] == BIN, f"args: {r['args']}")
    result["progress_events"] = r["events"]
    result["last_progress"] = r["last"]
    # Issue 28: the bake was lit by nothing (no relit/ unless asked for), and the sources stop
    # rendering once their splats are baked.
    check(not st.use_lights and not os.path.isdir(os.path.join(bake_dir, "relit")), "relit/ written by default")
    sources = [o for o in scene.objects if o.splatbake.role == "SOURCE"]
    check(sources and all(o.hide_render for o in sources), f"sources still render: {[(o.name, o.hide_render) for o in sources]}")
    result["sources_hidden"] = [o.name for o in sources]

frames = cache_import.ply_frames(bake_dir)
check(len(frames) == 4, f"expected 4 PLY frames, found {[p for _, p in frames]}")
scene.frame_set(1)
check(bpy.ops.splatbake.import_cache(directory=bake_dir) == {"FINISHED"}, "import_cache failed")
obj = next(o for o in scene.objects if o.get("splatbake_cache_dir"))
if MODE == "handmade":
    bgs = list(scene.camera.data.background_images)
    check(len(bgs) == 1 and bgs[0].image.source == "SEQUENCE", "relit images not set as the camera background")
    check(bgs[0].image_user.frame_duration == 4 and scene.camera.data.show_background_images, "background sequence length")
    result["camera_background"] = bgs[0].image.filepath
if MODE == "bake":
    vols = [o for o in scene.objects if o.type == "VOLUME"]
    check(len(vols) == 1, f"expected one VDB volume sequence, got {[o.name for o in vols]}")
    vol = vols[0].data
    check(vol.is_sequence and vol.frame_duration == 4, f"volume sequence: {vol.is_sequence} {vol.frame_duration}")
    scene.frame_set(3)
    vol.grids.load()
    check(vol.grids.frame_filepath.endswith("frame_0002.vdb"), f"scene frame 3 shows {vol.grids.frame_filepath}")
    grids = sorted(g.name for g in vol.grids)
    check("density" in grids, f"VDB grids {grids}")
    result["vdb_grids"] = grids
    usd = [o for o in scene.objects
           if o.type == "POINTCLOUD" and not o.get("splatbake_cache_dir") and not o.splatbake.splat_path]
    if NATIVE:
        # 5.3 reads the ParticleField as native splats; the UsdGeomPoints twins are hidden.
        twins = [o for o in usd if not native.is_native_splat(o)]
        check(all(o.hide_render and o.hide_viewport for o in twins), "the USD points twins are not hidden")
        usd = [o for o in usd if native.is_native_splat(o)]
        check(all(any(m.type == "MESH_SEQUENCE_CACHE" for m in o.modifiers) for o in usd),
              f"USD splats not animated: {[(o.name, [m.type for m in o.modifiers], o.parent and o.parent.name) for o in usd]}")
    check(usd, f"no USD points imported: {[(o.name, o.type) for o in scene.objects]}")
    if NATIVE:
        # The ParticleField's last time sample is the last PLY frame, splat for splat.
        scene.frame_set(4)
        dg = bpy.context.evaluated_depsgraph_get()
        got = np.concatenate([native.read_attribute(o.evaluated_get(dg).data, "position") for o in usd])
        raw = ply.read_vertices(cache_import.ply_frames(bake_dir)[-1][1])
        want = np.stack([raw["x"], raw["y"], raw["z"]], 1)
        got, want = got[np.lexsort(got.T)], want[np.lexsort(want.T)]
        check(got.shape == want.shape and np.allclose(got, want, atol=1e-5), "USD splats at the last frame != last PLY")
        result["usd_native_last_frame"] = True
    result["usd_points"] = [len(o.data.points) for o in usd]
    scene.frame_set(1)

    # A rebake into the same folder, imported by the operator: the same splat object takes the new
    # frames (its name, a material the user gave it and its modifiers kept), no `bake splats.001`;
    # the volume sequence and the USD objects are replaced, not piled up.
    look = bpy.data.materials.new("my splat look")
    obj.data.materials.append(look)
    before = (obj.name, [m.name for m in obj.data.materials if m], [m.name for m in obj.modifiers])
    n_objects = len(scene.objects)
    check(bpy.ops.splatbake.bake(import_after=True) == {"FINISHED"}, f"rebake failed: {sb_bake.LAST_RESULT}")
    splat_objs = [o for o in scene.objects if o.get("splatbake_cache_dir") == obj.get("splatbake_cache_dir")]
    check(len(splat_objs) == 1 and splat_objs[0] == obj, f"a rebake piled up objects: {[o.name for o in splat_objs]}")
    after = (obj.name, [m.name for m in obj.data.materials if m], [m.name for m in obj.modifiers])
    check(after == before and "my splat look" in after[1], f"the rebake changed the object: {before} -> {after}")
    check(len(scene.objects) == n_objects, f"{n_objects} objects before the rebake, {len(scene.objects)} after")
    check(len([o for o in scene.objects if o.type == "VOLUME"]) == 1, "the rebake added a second volume")
    check(not any(o.name.startswith("bake splats.") for o in scene.objects), f"{[o.name for o in scene.objects]}")
    result["rebake_object"] = after[0]
    scene.frame_set(1)
check(scene.frame_start == 1 and scene.frame_end == 4, f"frame range {scene.frame_start}..{scene.frame_end}")
if NATIVE:
    check(native.is_native_splat(obj) and not obj.modifiers, f"5.3: the cache is not a native splat ({obj.type})")
else:
    check(any(m.type == "NODES" and m.node_group and m.node_group.name == "splatbake splats" for m in obj.modifiers),
          "no splat Geometry Nodes modifier")

_WIDTH = {"FLOAT": ("value", 1), "INT": ("value", 1), "FLOAT_VECTOR": ("vector", 3), "FLOAT4": ("vector", 4),
          "QUATERNION": ("value", 4)}


def attributes_of(data):
    """{name: (type, (n, k) array)} of every point attribute, read here without the add-on."""
    out = {}
    for a in data.attributes:
        if a.domain != "POINT" or a.name.startswith(".") or a.data_type not in _WIDTH:
            continue
        key, k = _WIDTH[a.data_type]
        v = np.zeros(len(a.data) * k, dtype=np.int64 if a.data_type == "INT" else np.float64)
        a.data.foreach_get(key, v)
        out[a.name] = (a.data_type, v.reshape(-1, k))
    return out


def reference(path):
    """Blender's own PLY importer's reading of one frame: {attribute: values} and positions."""
    before = set(bpy.data.objects)
    check(bpy.ops.wm.ply_import(filepath=path) == {"FINISHED"}, f"wm.ply_import {path}")
    ref = next(iter(set(bpy.data.objects) - before))
    out = attributes_of(ref.data)
    out["position"] = out["position"][1]
    data = ref.data
    bpy.data.objects.remove(ref)
    (bpy.data.pointclouds if ref_type_is_pc(data) else bpy.data.meshes).remove(data)
    return out


def ref_type_is_pc(data):
    return isinstance(data, bpy.types.PointCloud)


def ours(o):
    out = attributes_of(o.data)
    co = out.pop("position")[1]
    return out, co


def header_props(path):
    names = []
    with open(path, "rb") as f:
        for line in f:
            w = line.decode("ascii", "replace").split()
            if w and w[0] == "end_header":
                break
            if len(w) == 3 and w[0] == "property":
                names.append(w[2])
    return names


compared = []
for k in (0, 3, 1):
    scene.frame_set(1 + k)
    check(obj.get("splatbake_cache_frame") == k, f"frame {1 + k} shows cache frame {obj.get('splatbake_cache_frame')}")
    path = frames[k][1]
    attrs, co = ours(obj)
    props = header_props(path)
    if NATIVE:
        for needed in ("radiance:base", "scale", "rotation", "material_id"):
            check(needed in attrs, f"{needed} missing: {sorted(attrs)}")
    else:
        missing = [p for p in props if p not in ("x", "y", "z") and p not in attrs]
        check(not missing, f"attributes missing for {missing}")
        check("material_id" in attrs and attrs["material_id"][0] == "INT", "material_id is not an integer attribute")
        for needed in ("opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3", "f_dc_0",
                       "f_dc_1", "f_dc_2"):
            check(needed in attrs, f"{needed} missing")
    ref = reference(path)
    check(len(ref["position"]) == len(co), f"point count {len(co)} vs Blender's importer {len(ref['position'])}")
    check(np.allclose(ref["position"], co, atol=1e-6), f"positions of frame {k} differ from Blender's importer")
    if NATIVE:
        # Attribute for attribute: the same names, types and values as Blender's own import.
        check(sorted(ref) == sorted(list(attrs) + ["position"]), f"attributes {sorted(attrs)} vs Blender's {sorted(ref)}")
    n_cmp = 0
    for name, (kind, v) in attrs.items():
        if name in ref:
            if NATIVE:
                check(ref[name][0] == kind, f"{name}: {kind} vs Blender's {ref[name][0]}")
            r = ref[name][1]
            check(r.shape == v.shape and np.allclose(r, v, rtol=1e-6, atol=1e-6),
                  f"{name} of frame {k} differs from Blender's importer (max {np.abs(r - v).max()})")
            n_cmp += 1
    check(n_cmp >= (4 if NATIVE else 10), f"only {n_cmp} attributes shared with Blender's importer: {sorted(ref)}")
    compared.append({"frame": k, "points": len(co), "attributes_compared": n_cmp})
result["compared"] = compared
result["attributes"] = sorted(ours(obj)[0])
result["points"] = len(obj.data.points if NATIVE else obj.data.vertices)

# --- cancel and resume (bake mode) --------------------------------------------------------------
if MODE == "bake":
    # A longer bake of the same small scene, cancelled once frame 1 (and so a checkpoint) exists;
    # the same job the modal operator runs and stops on Esc.
    cancel_dir = os.path.join(WORK, "cancel")
    st.output_dir = cancel_dir
    st.out_vdb = st.out_usd = False
    scene.frame_end = 25
    path, _ = splatbake.export.write_scene(bpy.context)
    job = sb_bake.BakeJob(BIN, path, cancel_dir)
    deadline = time.time() + 120
    while time.time() < deadline and job.proc.poll() is None:
        job.poll()
        if len(cache_import.ply_frames(cancel_dir)) >= 2:
            break
        time.sleep(0.01)
    check(job.proc.poll() is None, f"baker ended before it could be cancelled: {job.stderr}")
    job.cancel()
    check(job.proc.poll() is not None, "baker still running after cancel")
    kept = len(cache_import.ply_frames(cancel_dir))
    check(2 <= kept < 25, f"{kept} frames kept after cancel")
    result["kept_after_cancel"] = kept
    result["cancel_exit"] = job.proc.returncode
    check(bpy.ops.splatbake.bake(resume=True) == {"FINISHED"}, f"resume failed: {sb_bake.LAST_RESULT}")
    check("--resume" in sb_bake.LAST_RESULT["args"], "resume did not pass --resume")
    check(len(cache_import.ply_frames(cancel_dir)) == 25, "resumed bake did not finish all frames")
    with open(os.path.join(cancel_dir, "report.json")) as f:
        resumed_from = json.load(f).get("resumed_from_frame")
    check(isinstance(resumed_from, int) and resumed_from >= 1, f"the bake restarted instead of resuming: {resumed_from}")
    result["resumed_from_frame"] = resumed_from
    scene.frame_end = 4
    st.output_dir = bake_dir

# --- a baker error is reported verbatim ---------------------------------------------------------
bad_dir = os.path.join(WORK, "bad")
melon.splatbake.source_kind = "SPLAT"
melon.splatbake.splat_path = os.path.join(WORK, "does-not-exist.ply")
st.output_dir = bad_dir
try:
    bpy.ops.splatbake.bake()
    raise AssertionError("a failing bake did not report an error")
except RuntimeError as e:  # bpy.ops raises an operator's ERROR report as RuntimeError
    shown = str(e)
r = dict(sb_bake.LAST_RESULT)
direct = subprocess.run(r["args"], capture_output=True, text=True)
check(r["returncode"] != 0 and r["returncode"] == direct.returncode, f"exit codes {r['returncode']} vs {direct.returncode}")
# The baker's own error line reaches the user as it printed it; its JSON log records (under
# --progress json) come as sentences, never as JSON.
errors = [line for line in direct.stderr.strip().splitlines() if line.startswith("error")]
check(errors and all(line in shown for line in errors), f"the user saw {shown!r}, the baker said {direct.stderr!r}")
check(r["stderr"] and not any(line.lstrip().startswith("{") for line in r["stderr"].splitlines()), r["stderr"])
check(not any(line.lstrip().startswith("{") for line in shown.splitlines()), f"raw JSON shown: {shown!r}")
result["error_verbatim"] = r["stderr"]
melon.splatbake.source_kind = "SPHERE"
st.output_dir = bake_dir

# --- render one frame headless ------------------------------------------------------------------
scene.frame_set(2)
scene.render.engine = "CYCLES"
scene.cycles.device = "CPU"
scene.cycles.samples = 8
scene.cycles.use_denoising = False
scene.render.image_settings.file_format = "PNG"
render_path = os.path.join(WORK, "render.png")
scene.render.filepath = render_path
world = scene.world or bpy.data.worlds.new("World")
scene.world = world
world.color = (0.0, 0.0, 0.0)
if world.node_tree:
    bg = next((n for n in world.node_tree.nodes if n.type == "BACKGROUND"), None)
    if bg:
        bg.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
ground.hide_render = True
bullet.hide_render = True
cube.hide_render = True
melon.hide_render = True
bpy.ops.render.render(write_still=True)
check(os.path.isfile(render_path), "no render written")
img = bpy.data.images.load(render_path)
px = np.array(img.pixels[:]).reshape(-1, 4)
lit = int((px[:, :3].max(axis=1) > 0.05).sum())
check(lit > 0.01 * len(px), f"render is blank: {lit} of {len(px)} pixels lit")
if MODE == "handmade":
    # The frames' random SH DC colours must reach the pixels (Instancer attributes in the material).
    chroma = px[:, :3].max(axis=1) - px[:, :3].min(axis=1)
    lit_mask = px[:, :3].max(axis=1) > 0.05
    check(float(chroma[lit_mask].mean()) > 0.05, f"splats render grey (mean chroma {chroma[lit_mask].mean():.3f})")
    result["mean_chroma"] = float(chroma[lit_mask].mean())
result["render"] = render_path
result["lit_pixels"] = lit
result["pixels"] = len(px)
print("RESULT " + json.dumps(result))
