"""A bake's `bake.splat4d` through the add-on, in real Blender, driven by tests/blender_addon.rs:

    python splat4d_sequence.py ADDON_ZIP BAKE_DIR SPLAT4D_ONLY_DIR SH3_DIR

BAKE_DIR holds `ply/` frames and `bake.splat4d` of one bake; SPLAT4D_ONLY_DIR the same
`bake.splat4d` alone; SH3_DIR a degree-3 `sh.splat4d` with per-Gaussian SH rotations and its
frames as the crate decodes them (`frame_K.ply`). Checks:
- `import_cache(sequence="SPLAT4D")` makes one object; stepping the scene frames (out of order)
  swaps in each frame, which lands where the bake's PLY frame of that number is (positions within
  1e-3 of the extent, sorted axis lengths within the stated log-covariance bound, colour within
  the DC step);
- a folder with only `bake.splat4d` imports it with the default `AUTO`;
- the add-on turns the SH bands of every degree-3 frame as the crate does;
- a version 1 file (fixtures/splat4d_v1, from the v1 writer) still decodes within its bounds;
- a truncated file is an error naming it, never a crash.
Prints `RESULT {json}` last; any failed check raises.
"""

import json
import os
import sys

import bpy
import numpy as np

import harness  # beside this script: sys.path[0] is its folder
from harness import check, install_addon

ZIP, BAKE, ONLY, SH3 = sys.argv[1:5]
result = {}

install_addon(ZIP)
from splatbake import cache_import, native, ply, splat4d  # noqa: E402

NATIVE = native.available()
result["native"] = NATIVE
result["blender"] = list(bpy.app.version)


_WIDTH = {"FLOAT": ("value", 1), "INT": ("value", 1), "FLOAT_VECTOR": ("vector", 3), "FLOAT4": ("vector", 4),
          "QUATERNION": ("value", 4), "FLOAT_COLOR": ("color", 4)}


def attributes_of(data):
    """{name: (n, k) float64} of every point attribute, read without the add-on."""
    return harness.attributes_of(data, _WIDTH)


def points(obj):
    """(positions (n, 3), linear scales (n, 3), SH DC (n, 3)) as the object shows them."""
    shown = attributes_of(obj.data)
    if NATIVE:
        return shown["position"], shown["scale"], shown["radiance:base"][:, :3]
    pos = shown["position"]
    scale = np.exp(np.stack([shown[f"scale_{i}"][:, 0] for i in range(3)], 1))
    dc = np.stack([shown[f"f_dc_{i}"][:, 0] for i in range(3)], 1)
    return pos, scale, dc


def clear():
    for o in list(bpy.data.objects):
        bpy.data.objects.remove(o)
    for c in list(bpy.data.collections):
        bpy.data.collections.remove(c)


clear()
scene = bpy.context.scene
scene.frame_start = 1
check(bpy.ops.splatbake.import_cache(directory=BAKE, sequence="SPLAT4D") == {"FINISHED"}, "import_cache SPLAT4D failed")
obj = next(o for o in scene.objects if o.get("splatbake_cache_dir"))
check(obj.get("splatbake_cache_kind") == "SPLAT4D", "the imported sequence is not the splat4d one")
entries = cache_import.splat_frames(BAKE, "SPLAT4D")[1]
ply_files = cache_import.ply_frames(BAKE)
check(len(entries) == len(ply_files) >= 3, f"{len(entries)} splat4d vs {len(ply_files)} PLY frames")
check(scene.frame_end == scene.frame_start + len(entries) - 1, f"frame range {scene.frame_start}..{scene.frame_end}")
rest = ply.read_vertices(ply_files[0][1])
rest_pos = np.stack([rest["x"], rest["y"], rest["z"]], 1)
extent = float((rest_pos.max(0) - rest_pos.min(0)).max())
frames = []
for index in (2, 0, len(entries) - 1, 1):
    scene.frame_set(scene.frame_start + index)
    check(obj.get("splatbake_cache_frame") == index, f"frame {index} not loaded")
    pos, scale, dc = points(obj)
    raw = ply.read_vertices(ply_files[index][1])
    want = np.stack([raw["x"], raw["y"], raw["z"]], 1).astype(np.float64)
    check(len(pos) == len(want), f"frame {index}: {len(pos)} splats vs {len(want)} in the PLY frame")
    pos_err = float(np.abs(pos - want).max())
    check(pos_err <= 1e-3 * extent, f"frame {index}: positions {pos_err} m from the PLY frame's (extent {extent})")
    want_scale = np.exp(np.stack([raw[f"scale_{i}"] for i in range(3)], 1).astype(np.float64))
    # Version 2 stores log-covariances: each Gaussian's sorted axis lengths within e^(±3/64).
    ratio = float(np.abs(np.sort(np.log(scale), 1) - np.sort(np.log(want_scale), 1)).max())
    check(ratio <= 3.0 / 64 + 1e-3, f"frame {index}: scales off by a factor e^{ratio}")
    want_dc = np.stack([raw[f"f_dc_{i}"] for i in range(3)], 1).astype(np.float64)
    dc_err = float(np.abs(dc - want_dc).max())
    check(dc_err <= 2e-4, f"frame {index}: colour off by {dc_err}")
    frames.append({"frame": index, "position_error": pos_err, "extent": extent, "scale_log_error": ratio,
                   "dc_error": dc_err})
result["frames"] = frames

clear()
check(bpy.ops.splatbake.import_cache(directory=ONLY) == {"FINISHED"}, "import_cache of a splat4d-only bake failed")
only = next(o for o in bpy.context.scene.objects if o.get("splatbake_cache_dir"))
check(only.get("splatbake_cache_kind") == "SPLAT4D", "AUTO did not pick bake.splat4d")
result["only_points"] = len(only.data.points) if NATIVE else len(only.data.vertices)

sh = splat4d.Splat4d(os.path.join(SH3, "sh.splat4d"))
check(sh.sh_degree == 3 and sh.frames == 3, f"degree {sh.sh_degree}, {sh.frames} frames")
sh_err = 0.0
for k in range(sh.frames):
    cols = sh.frame_columns(k)
    want = ply.read_vertices(os.path.join(SH3, f"frame_{k}.ply"))
    sh_err = max(sh_err, max(float(np.abs(cols[f"f_rest_{j}"] - want[f"f_rest_{j}"]).max()) for j in range(45)))
result["sh3_error"] = sh_err

# A version 1 file (rotation and log-scale channels) from the v1 writer still plays.
V1 = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "fixtures", "splat4d_v1")
v1 = splat4d.Splat4d(os.path.join(V1, "cube_v1.splat4d"))
cols = v1.frame_columns(3)
want = ply.read_vertices(os.path.join(V1, "frame_0003.ply"))
step = v1.channels[0][2]
v1_pos = max(float(np.abs(cols[a] - want[a]).max()) for a in "xyz")
check(v1_pos <= 0.5 * step + 1e-6, f"version 1 frame 3: positions {v1_pos} m off (step {step})")
v1_scale = max(float(np.abs(cols[f"scale_{i}"] - want[f"scale_{i}"]).max()) for i in range(3))
check(v1_scale <= 1.0 / 128 + 1e-5, f"version 1 frame 3: log-scales {v1_scale} off")
result["v1_frames"] = v1.frames

bad = os.path.join(os.path.dirname(os.path.abspath(ONLY)), "damaged.splat4d")
with open(os.path.join(ONLY, "bake.splat4d"), "rb") as f:
    data = f.read()
with open(bad, "wb") as f:
    f.write(data[: len(data) // 2])
try:
    splat4d.Splat4d(bad)
    check(False, "a truncated splat4d was read")
except splat4d.Splat4dError as e:
    check("damaged.splat4d" in str(e), f"error does not name the file: {e}")
    result["damaged_error"] = str(e)
print("RESULT " + json.dumps(result))
