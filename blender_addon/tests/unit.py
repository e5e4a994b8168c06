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
for op in ("export_scene", "export_splats", "bake", "import_cache", "import_splat", "relit_background"):
    check(hasattr(bpy.ops.splatbake, op), f"operator splatbake.{op} missing")
prefs = importlib.import_module(key + ".prefs")
toml_writer = importlib.import_module(key + ".toml_writer")
ply = importlib.import_module(key + ".ply")
native = importlib.import_module(key + ".native")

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

# SH band rotation (the export's): degree 1 against its closed form, the 3DGS basis (-y, z, -x)·C1
# makes (c0, c1, c2) the vector v = (-c2, -c0, c1) and a turn R maps v to R v; all bands by the
# field property f'(R d) = f(d), written here with its own basis (sign conventions of sh_utils).
rng = np.random.default_rng(5)
q = rng.normal(size=4)
q /= np.linalg.norm(q)
R = native.quat_to_matrix(q[None])[0]
check(np.allclose(R @ R.T, np.eye(3), atol=1e-12) and abs(np.linalg.det(R) - 1) < 1e-12, "quat_to_matrix")
check(np.allclose(np.abs(native.matrix_to_quat(R[None])[0] @ q), 1.0), "matrix_to_quat round trip")
c = rng.normal(size=3)
v = np.array([-c[2], -c[0], c[1]])
w = R @ v
c1 = c @ native.sh_rotation(R, 3)
check(np.allclose(c1, [-w[1], w[2], -w[0]], atol=1e-12), f"degree-1 rotation {c1} vs closed form")


def field(coef, d):
    x, y, z = d
    C1, C2, C3 = 0.4886025119029199, [1.0925484305920792, -1.0925484305920792, 0.31539156525252005,
                                       -1.0925484305920792, 0.5462742152960396], [
        -0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154, -0.4570457994644658,
        1.445305721320277, -0.5900435899266435]
    basis = [-C1 * y, C1 * z, -C1 * x, C2[0] * x * y, C2[1] * y * z, C2[2] * (2 * z * z - x * x - y * y),
             C2[3] * x * z, C2[4] * (x * x - y * y), C3[0] * y * (3 * x * x - y * y), C3[1] * x * y * z,
             C3[2] * y * (4 * z * z - x * x - y * y), C3[3] * z * (2 * z * z - 3 * x * x - 3 * y * y),
             C3[4] * x * (4 * z * z - x * x - y * y), C3[5] * z * (x * x - y * y), C3[6] * x * (x * x - 3 * y * y)]
    return float(np.dot(coef, basis))


coef = rng.normal(size=15)
for Q in (R, -R):  # a turn, and a turn with a point reflection (a mirrored object)
    turned = coef @ native.sh_rotation(Q, 15)
    for _ in range(5):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        check(abs(field(turned, Q @ d) - field(coef, d)) < 1e-9, "degree-3 SH rotation breaks f'(Q d) = f(d)")
check(native.coefficients_for(2) == 0 and native.coefficients_for(8) == 8 and native.coefficients_for(15) == 15,
      "complete SH bands")

# Issue 28: relit caches are off unless asked for, the panel shows the switch and the cache size.
panel = importlib.import_module(key + ".panel")
st = bpy.context.scene.splatbake
check(st.use_lights is False, "'Relight with scene lights' is on by default")


class Recorder:
    """A stand-in for a panel's layout: records the properties and labels drawn."""

    def __init__(self, log):
        self.log = log

    def prop(self, data, name, **kw):
        self.log.append(("prop", name))

    def label(self, text="", **kw):
        self.log.append(("label", text))

    def operator(self, idname, **kw):
        self.log.append(("operator", idname))
        return type("Op", (), {})()

    def __getattr__(self, name):  # column, row, box, ...
        return lambda *a, **kw: self


def draw_bake_panel():
    log = []
    fake = type("P", (), {"layout": Recorder(log)})()
    panel.SPLATBAKE_PT_bake.draw(fake, bpy.context)
    return log


cache = os.path.join(WORK, "sized_bake")
os.makedirs(os.path.join(cache, "ply"), exist_ok=True)
os.makedirs(os.path.join(cache, "relit"), exist_ok=True)
with open(os.path.join(cache, "ply", "frame_0000.ply"), "wb") as f:
    f.write(b"\0" * 1_500_000)
with open(os.path.join(cache, "relit", "frame_0000.ply"), "wb") as f:
    f.write(b"\0" * 1_100_000)
check(panel.cache_size(cache) == (2_600_000, 1_100_000), f"cache size {panel.cache_size(cache)}")
check(panel.human_size(512) == "512 B" and panel.human_size(219_000_000) == "219 MB"
      and panel.human_size(2_140_000_000) == "2.1 GB", "human sizes")
st.output_dir = cache + os.sep
log = draw_bake_panel()
check(("prop", "use_lights") in log, f"the panel does not show use_lights: {log}")
size_label = "Cache on disk: 2.6 MB (relit/ 1.1 MB)"
check(("label", size_label) in log, f"no size label in the panel: {log}")
check(panel.size_label(os.path.join(WORK, "no_such_bake")) == "No cache yet", "size of a missing folder")
st.output_dir = "//splatbake/"
log = draw_bake_panel()
check(("label", "Save the .blend file or set an absolute 'Bake folder'") in log, f"unsaved file: {log}")

# Issue 28: a bake that talks. The baker's JSON log records become sentences; progress lines say
# frame, percentage and ETA; a long status is wrapped in the panel, not cut at 60 characters.
bake = importlib.import_module(key + ".bake")
text, warning = bake.in_words('{"stage":"warning","message":"object `a` would slump"}')
check(text == "warning: object `a` would slump" and warning == "object `a` would slump", f"{text!r} {warning!r}")
check(bake.in_words('{"stage":"info","message":"memory: about 86 MiB"}') == ("memory: about 86 MiB", None), "info")
check(bake.in_words("error: scene.toml: objects[0]: no such file") == ("error: scene.toml: objects[0]: no such file", None),
      "plain lines pass as they are")
line = bake.progress_line({"stage": "simulate", "done": 3, "total": 24, "progress": 3.5, "eta_s": 41.2})
check(line == "splatbake: frame 4/24 (15%), ETA 41 s", line)
check(bake.progress_line({"stage": "simulate", "done": 24, "total": 24, "eta_s": 0.0}) == "splatbake: frame 24/24 (100%), done",
      "last line")
check(bake.progress_line({"stage": "write", "done": 1, "total": 2}) is None, "only the simulate stage prints")
check(bake.describe({"stage": "simulate", "done": 3, "total": 24, "eta_s": 41.2}) == "frame 4/24 (12%), ETA 41 s",
      bake.describe({"stage": "simulate", "done": 3, "total": 24, "eta_s": 41.2}))
printed = []
printer = bake.ProgressPrinter(every_s=3600.0, out=type("W", (), {"write": lambda self, t: printed.append(t),
                                                                   "flush": lambda self: None})())
for e in [{"stage": "simulate", "done": d, "total": 3, "progress": d + f, "eta_s": 1.0} for d in range(3) for f in (0, .5)]:
    printer(e)
check(printer.lines == 3, f"one line per frame within the interval, got {printer.lines}: {printed}")
st.output_dir = cache + os.sep
long_status = "error: " + "the bake folder cannot be written because " * 4 + "END"
st.status = long_status
log = draw_bake_panel()
shown = " ".join(t for kind, t in log if kind == "label")
check("END" in shown and shown.count("label") == 0, f"the status was cut: {log}")
# Presets at the object's size: E scales with the height, ρ g h / E stays the preset's.
presets = importlib.import_module(key + ".presets")
for name in ("jelly", "watermelon_flesh", "sand", "milk"):
    at_05, at_2 = presets.at_size(name, 0.5), presets.at_size(name, 2.0)
    check(abs(presets.sag(at_05, 0.5) - presets.sag(at_2, 2.0)) < 1e-3 * presets.sag(at_05, 0.5), f"{name} sag")
check(presets.sag(presets.PRESETS["jelly"], 0.5) < 0.25 and presets.slump_warning("s", "jelly", presets.PRESETS["jelly"], 0.5) is None,
      "the jelly preset holds at its reference size")
check(presets.slump_warning("s", "jelly", presets.PRESETS["jelly"], 2.0).startswith("s (2.00 m tall) would slump"),
      "a 2 m jelly at the 0.5 m stiffness slumps")
check(presets.slump_warning("s", "sand", presets.at_size("sand", 5.0), 5.0) is None, "sand at its size: no warning")

print("RESULT " + json.dumps({"extension": key, "truncated_message": truncated_message, "size_label": size_label}))
