"""A bake's SPZ frame sequence through the add-on, in real Blender, driven by
tests/blender_addon.rs:

    python spz_sequence.py ADDON_ZIP BAKE_DIR SPZ_ONLY_DIR SH3_SPZ

BAKE_DIR holds `ply/` and `spz/` frames of one bake; SPZ_ONLY_DIR the same `spz/` frames alone;
SH3_SPZ a degree-3 SPZ file. Checks:
- `import_cache(sequence="SPZ")` makes one object; stepping the scene frames swaps in each SPZ
  frame, which lands where the bake's PLY frame of that number is (positions within SPZ's
  fixed point, scales within its 8-bit log steps, colour within its 8-bit steps);
- a folder with SPZ frames only imports them with the default `AUTO`;
- Blender 5.3: every frame the add-on shows equals what Blender's own `wm.spz_import` makes of the
  file, attribute for attribute (the degree-3 file too, so the SH turn is Blender's);
- Blender 5.0: the frames arrive as the same PLY columns on the splat mesh.
Prints `RESULT {json}` last; any failed check raises.
"""

import json
import os
import sys

import bpy
import numpy as np

import harness  # beside this script: sys.path[0] is its folder
from harness import check, install_addon

ZIP, BAKE, SPZ_ONLY, SH3 = sys.argv[1:5]
result = {}

install_addon(ZIP)
from splatbake import cache_import, native, ply, spz  # noqa: E402

NATIVE = native.available()
result["native"] = NATIVE
result["blender"] = list(bpy.app.version)
_WIDTH = {"FLOAT": ("value", 1), "INT": ("value", 1), "FLOAT_VECTOR": ("vector", 3), "FLOAT4": ("vector", 4),
          "QUATERNION": ("value", 4)}


def attributes_of(data):
    """{name: (n, k) float64} of every point attribute, read without the add-on."""
    return harness.attributes_of(data, _WIDTH)


def blender_spz(path):
    """What Blender's own SPZ importer makes of `path` (world transform applied to positions)."""
    before = set(bpy.data.objects)
    check(bpy.ops.wm.spz_import(filepath=path) == {"FINISHED"}, f"wm.spz_import {path}")
    obj = next(o for o in bpy.data.objects if o not in before)
    attrs = attributes_of(obj.data)
    m = np.array(obj.matrix_world)
    check(np.allclose(m, np.eye(4)), f"Blender's SPZ object has a transform {m}")
    bpy.data.objects.remove(obj)
    return attrs


def same_as_blender(ours, theirs, what):
    """Attribute for attribute: every one Blender makes, within float32 rounding; quaternions up
    to sign."""
    for name, want in theirs.items():
        check(name in ours, f"{what}: Blender has `{name}`, the add-on does not ({sorted(ours)})")
        got = ours[name]
        if name == "rotation":
            sign = np.where((got * want).sum(axis=1, keepdims=True) < 0, -1.0, 1.0)
            got = got * sign
        err = float(np.abs(got - want).max()) if len(got) else 0.0
        check(err < 2e-4, f"{what}: `{name}` differs from Blender's by {err}")
    return len(theirs)


def clear():
    """An empty scene, keeping the add-on enabled (a factory reset would unload it)."""
    for o in list(bpy.data.objects):
        bpy.data.objects.remove(o)
    for c in list(bpy.data.collections):
        bpy.data.collections.remove(c)


clear()
scene = bpy.context.scene
scene.frame_start = 1
check(bpy.ops.splatbake.import_cache(directory=BAKE, sequence="SPZ") == {"FINISHED"}, "import_cache SPZ failed")
obj = next(o for o in scene.objects if o.get("splatbake_cache_dir"))
check(obj.get("splatbake_cache_kind") == "SPZ", "the imported sequence is not the SPZ one")
check(native.is_native_splat(obj) == NATIVE, f"object type {obj.type}")
spz_files = cache_import.splat_frames(BAKE, "SPZ")[1]
ply_files = cache_import.ply_frames(BAKE)
check(len(spz_files) == len(ply_files) >= 3, f"{len(spz_files)} SPZ vs {len(ply_files)} PLY frames")
check(scene.frame_end == scene.frame_start + len(spz_files) - 1, f"frame range {scene.frame_start}..{scene.frame_end}")
frames = []
for index in (1, 0, len(spz_files) - 1):
    scene.frame_set(scene.frame_start + index)
    check(obj.get("splatbake_cache_frame") == index, f"frame {index} not loaded")
    shown = attributes_of(obj.data)
    raw = ply.read_vertices(ply_files[index][1])
    want_pos = np.stack([raw["x"], raw["y"], raw["z"]], 1).astype(np.float64)
    if NATIVE:
        pos, scale, dc = shown["position"], shown["scale"], shown["radiance:base"][:, :3]
        compared = same_as_blender(shown, blender_spz(spz_files[index][1]), f"frame {index}")
    else:
        pos = np.stack([shown["position"][:, i] for i in range(3)], 1)
        scale = np.exp(np.stack([shown[f"scale_{i}"][:, 0] for i in range(3)], 1))
        dc = np.stack([shown[f"f_dc_{i}"][:, 0] for i in range(3)], 1)
        compared = len(shown)
    check(len(pos) == len(want_pos), f"frame {index}: {len(pos)} splats vs {len(want_pos)} in the PLY frame")
    pos_err = float(np.abs(pos - want_pos).max())
    check(pos_err <= 1.5 / 4096, f"frame {index}: SPZ positions {pos_err} m from the PLY frame's")
    want_scale = np.exp(np.stack([raw[f"scale_{i}"] for i in range(3)], 1).astype(np.float64))
    ratio = float(np.abs(np.log(scale / want_scale)).max())
    check(ratio <= 1.0 / 32 + 1e-3, f"frame {index}: scales off by a factor e^{ratio}")
    want_dc = np.stack([raw[f"f_dc_{i}"] for i in range(3)], 1).astype(np.float64)
    inside = np.all(np.abs(want_dc) < 0.5 / 0.15, axis=1)  # SPZ's colour range
    dc_err = float(np.abs(dc - want_dc)[inside].max())
    check(dc_err <= 0.5 / 255 / 0.15 + 1e-4, f"frame {index}: colour off by {dc_err}")
    frames.append({"frame": index, "position_error": pos_err, "scale_log_error": ratio, "dc_error": dc_err,
                   "attributes_compared": compared})
result["frames"] = frames

# A folder with SPZ frames only: AUTO picks them.
clear()
check(bpy.ops.splatbake.import_cache(directory=SPZ_ONLY) == {"FINISHED"}, "import_cache of an SPZ-only bake failed")
only = next(o for o in bpy.context.scene.objects if o.get("splatbake_cache_dir"))
check(only.get("splatbake_cache_kind") == "SPZ", "AUTO did not pick the SPZ frames")
result["spz_only_points"] = len(only.data.points) if NATIVE else len(only.data.vertices)

# Degree-3 SH: the add-on's reader turns the bands as Blender's importer does.
cols = spz.read_columns(SH3)
check(sum(1 for k in cols if k.startswith("f_rest_")) == 45, "degree-3 SPZ lost bands")
if NATIVE:
    pc = bpy.data.pointclouds.new("sh3")
    native.set_attributes(pc, native.attributes_from_ply(cols, SH3))
    theirs = blender_spz(SH3)
    check(any(k.startswith("radiance:sh_") for k in theirs), f"Blender kept no SH bands: {sorted(theirs)}")
    result["sh3_attributes_compared"] = same_as_blender(attributes_of(pc), theirs, "degree-3 SPZ")

# A damaged frame is an error naming the file, never a crash.
bad = os.path.join(os.path.dirname(os.path.abspath(SH3)), "damaged.spz")
with open(SH3, "rb") as f:
    data = f.read()
with open(bad, "wb") as f:
    f.write(data[: len(data) // 2])
try:
    spz.read_columns(bad)
    check(False, "a truncated SPZ was read")
except spz.SpzError as e:
    check("damaged.spz" in str(e), f"error does not name the file: {e}")
    result["damaged_error"] = str(e)
print("RESULT " + json.dumps(result))
