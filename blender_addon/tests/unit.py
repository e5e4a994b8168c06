"""Checks of the add-on's parts in real Blender, installed as an extension this time
(`extensions.package_install_files`, the blender_manifest.toml path):

    python unit.py ADDON_ZIP WORK_DIR

Preferences and SPLATBAKE_BIN precedence, the TOML writer (read back with tomllib), and the PLY
reader on big-endian, ASCII and truncated files. Prints `RESULT {json}` last."""

import importlib
import json
import os
import sys
import tomllib

import bpy
import numpy as np

ZIP, WORK = sys.argv[1:3]
os.makedirs(WORK, exist_ok=True)


def check(cond, what):
    if not cond:
        raise AssertionError(what)


r = bpy.ops.extensions.package_install_files(filepath=ZIP, repo="user_default", enable_on_install=True)
check(r == {"FINISHED"}, f"extension install: {r}")
key = "bl_ext.user_default.splatbake"
check(key in bpy.context.preferences.addons, f"extension not enabled: {list(bpy.context.preferences.addons.keys())}")
for op in ("export_scene", "bake", "import_cache", "import_splat"):
    check(hasattr(bpy.ops.splatbake, op), f"operator splatbake.{op} missing")
prefs = importlib.import_module(key + ".prefs")
toml_writer = importlib.import_module(key + ".toml_writer")
ply = importlib.import_module(key + ".ply")

# Binary lookup: SPLATBAKE_BIN, then the preference, then PATH.
os.environ.pop("SPLATBAKE_BIN", None)
p = bpy.context.preferences.addons[key].preferences
p.binary_path = "/opt/splatbake/bin/splatbake"
check(prefs.find_binary(bpy.context) == "/opt/splatbake/bin/splatbake", "preference path ignored")
os.environ["SPLATBAKE_BIN"] = "/from/env/splatbake"
check(prefs.find_binary(bpy.context) == "/from/env/splatbake", "SPLATBAKE_BIN does not override the preference")
del os.environ["SPLATBAKE_BIN"]
p.binary_path = ""
fake_bin = os.path.join(WORK, "bin")
os.makedirs(fake_bin, exist_ok=True)
exe = os.path.join(fake_bin, "splatbake")
with open(exe, "w") as f:
    f.write("#!/bin/sh\n")
os.chmod(exe, 0o755)
os.environ["PATH"] = fake_bin + os.pathsep + os.environ.get("PATH", "")
check(prefs.find_binary(bpy.context) == exe, f"PATH lookup: {prefs.find_binary(bpy.context)}")
p.usd_python = "/usr/bin/python3"
check(prefs.usd_python(bpy.context) == "/usr/bin/python3", "USD python preference")

# TOML writer round trip, with the values a scene can hold.
doc = {
    "ambient": [0.1, 0.2, 0.30000001192092896],
    "simulation": {"fps": 24.0, "frames": 3, "deterministic": False, "dx": 0.019999999552965164},
    "materials": [{"name": 'odd "name"\\ é\n', "k": float("inf"), "E": -0.0}],
    "objects": [{"name": "a b", "shape": {"kind": "box", "size": [1.0, 2.0, 3.0]},
                 "segments": [{"by": "box", "min": [0.0, 0.0, 0.0], "max": [1.0, 1.0, 1.0], "material": "m"}]}],
}
text = toml_writer.dumps(doc)
back = tomllib.loads(text)
check(back["materials"][0]["name"] == 'odd "name"\\ é\n', f"string escapes: {text}")
check(back["materials"][0]["k"] == float("inf") and "-0.0" not in text, f"inf / -0: {text}")
check(back["simulation"]["dx"] == 0.02 and back["ambient"][2] == 0.3, f"float32 rounding: {text}")
check(back["objects"][0]["segments"][0]["max"] == [1.0, 1.0, 1.0], "inline tables")
check(back["simulation"]["frames"] == 3 and back["simulation"]["deterministic"] is False, "ints and bools")

# PLY reader: big-endian binary, ASCII, and a header that claims more rows than the file holds.
props = ["x", "y", "z", "opacity"]
vals = np.arange(12, dtype=np.float32).reshape(3, 4)
hdr = "ply\nformat %s 1.0\ncomment x\nelement vertex 3\n" + "".join(f"property float {n}\n" for n in props)
hdr += "property uchar material_id\nend_header\n"
be = os.path.join(WORK, "be.ply")
with open(be, "wb") as f:
    f.write((hdr % "binary_big_endian").encode())
    rec = np.zeros(3, dtype=[(n, ">f4") for n in props] + [("material_id", "u1")])
    for i, n in enumerate(props):
        rec[n] = vals[:, i]
    rec["material_id"] = [0, 1, 2]
    f.write(rec.tobytes())
d = ply.read_vertices(be)
check(list(d) == props + ["material_id"], f"property order: {list(d)}")
check(np.array_equal(d["opacity"], vals[:, 3]) and list(d["material_id"]) == [0, 1, 2], "big-endian values")
asc = os.path.join(WORK, "ascii.ply")
with open(asc, "w") as f:
    f.write(hdr % "ascii")
    for i in range(3):
        f.write(" ".join(str(v) for v in vals[i]) + f" {i}\n")
d = ply.read_vertices(asc)
check(np.array_equal(d["y"], vals[:, 1]) and list(d["material_id"]) == [0, 1, 2], "ascii values")
trunc = os.path.join(WORK, "truncated.ply")
with open(trunc, "wb") as f:
    f.write((hdr % "binary_little_endian").replace("vertex 3", "vertex 1000000000").encode())
    f.write(b"\0" * 20)
try:
    ply.read_vertices(trunc)
    raise AssertionError("a truncated PLY was read")
except ply.PlyError as e:
    check("claims 1000000000 rows" in str(e) and "truncated.ply" in str(e), f"message: {e}")
    truncated_message = str(e)
notply = os.path.join(WORK, "not.ply")
with open(notply, "wb") as f:
    f.write(b"PK\x03\x04")
try:
    ply.read_vertices(notply)
    raise AssertionError("a non-PLY was read")
except ply.PlyError as e:
    check("not a PLY" in str(e), f"message: {e}")

print("RESULT " + json.dumps({"extension": key, "truncated_message": truncated_message}))
