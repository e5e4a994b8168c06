"""The add-on's errors in words, in real Blender (installed as an extension):

    python errors.py ADDON_ZIP WORK_DIR SPLATBAKE_BIN

A missing or non-executable baker binary (from the preference or SPLATBAKE_BIN), a missing USD
Python and an unwritable bake folder each give a message that names the setting to change and the
path, never a bare errno. Prints `RESULT {json}` last."""

import importlib
import json
import os
import sys

import bpy

ZIP, WORK, REAL_BIN = sys.argv[1:4]
os.makedirs(WORK, exist_ok=True)


def check(cond, what):
    if not cond:
        raise AssertionError(what)


r = bpy.ops.extensions.package_install_files(filepath=ZIP, repo="user_default", enable_on_install=True)
check(r == {"FINISHED"}, f"extension install: {r}")
key = "bl_ext.user_default.splatbake"
importlib.import_module(key + ".bake")
p = bpy.context.preferences.addons[key].preferences
st = bpy.context.scene.splatbake
st.output_dir = os.path.join(WORK, "bake") + os.sep
os.environ.pop("SPLATBAKE_BIN", None)


def bake_message():
    """What the user sees when the bake cannot start: the operator's error and the panel status."""
    st.status = ""
    try:
        bpy.ops.splatbake.bake()
        raise AssertionError("the bake started")
    except RuntimeError as e:  # bpy.ops raises an operator's ERROR report as RuntimeError
        shown = str(e)
    check(st.status and st.status in shown, f"panel status {st.status!r} vs report {shown!r}")
    check("Errno" not in shown and "Traceback" not in shown, f"a bare OS error: {shown}")
    return st.status


messages = {}
p.binary_path = "/nonexistent/splatbake"
m = messages["missing_binary"] = bake_message()
check("the splatbake binary at /nonexistent/splatbake" in m and "does not exist" in m, m)
check("set it in Preferences > Add-ons > splatbake" in m, m)

os.environ["SPLATBAKE_BIN"] = "/nonexistent/env/splatbake"
m = messages["missing_env_binary"] = bake_message()
check("/nonexistent/env/splatbake" in m and "SPLATBAKE_BIN" in m and "does not exist" in m, m)
del os.environ["SPLATBAKE_BIN"]

not_exe = os.path.join(WORK, "splatbake-not-executable")
with open(not_exe, "w") as f:
    f.write("not a program\n")
os.chmod(not_exe, 0o644)
p.binary_path = not_exe
m = messages["not_executable"] = bake_message()
check(not_exe in m and "is not an executable file" in m and "Preferences > Add-ons > splatbake" in m, m)

p.binary_path = REAL_BIN
p.usd_python = "/nonexistent/python3"
m = messages["missing_usd_python"] = bake_message()
check("the Python for USD export at /nonexistent/python3 does not exist" in m, m)
check("'Python for USD export' in Preferences > Add-ons > splatbake" in m, m)
p.usd_python = ""

blocker = os.path.join(WORK, "a_file")
with open(blocker, "w") as f:
    f.write("a file where the bake folder's parent should be\n")
bad_dir = os.path.join(blocker, "bake")
st.output_dir = bad_dir + os.sep
m = messages["unwritable_bake_folder"] = bake_message()
check(f"cannot write the bake folder {bad_dir}" in m and "not a directory" in m and "'Bake folder'" in m, m)

# An unsaved file with a folder relative to it (`//splatbake/`) would bake into the working
# directory: refused, the panel status saying what to do, the progress bar reset.
check(not bpy.data.filepath, "this check needs an unsaved file")
st.output_dir = "//splatbake/"
st.progress = 0.5
cwd = os.getcwd()
made = os.path.exists(os.path.join(cwd, "splatbake"))
m = messages["unsaved_file"] = bake_message()
check("save the .blend file or set an absolute 'Bake folder'" in m, m)
check(st.progress == 0.0, f"progress not reset: {st.progress}")
check(os.path.exists(os.path.join(cwd, "splatbake")) == made, "the refused bake wrote into the working directory")
try:
    bpy.ops.splatbake.export_scene()
    raise AssertionError("export_scene wrote into the working directory of an unsaved file")
except RuntimeError as e:
    check("save the .blend file" in str(e), str(e))

print("RESULT " + json.dumps(messages))
