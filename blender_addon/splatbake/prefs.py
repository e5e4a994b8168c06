"""Add-on preferences: where the splatbake binary is and which Python writes USD."""

import os
import shutil

import bpy


def addon_key():
    """The add-on's module name: `splatbake` installed as a legacy add-on, `bl_ext.<repo>.splatbake`
    installed as an extension."""
    return __package__


class SPLATBAKE_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    binary_path: bpy.props.StringProperty(
        name="splatbake binary",
        description="Path to the splatbake executable; empty: $SPLATBAKE_BIN, then PATH",
        subtype="FILE_PATH",
        default="",
    )
    usd_python: bpy.props.StringProperty(
        name="Python for USD export",
        description="A Python with usd-core (pip install usd-core==26.11); empty: the baker's default (python3)",
        subtype="FILE_PATH",
        default="",
    )

    def draw(self, context):
        col = self.layout.column()
        col.prop(self, "binary_path")
        col.prop(self, "usd_python")
        found = find_binary(context)
        col.label(text=f"Using: {found}" if found else "splatbake not found: set the path or SPLATBAKE_BIN")


def _prefs(context):
    addon = context.preferences.addons.get(addon_key())
    return addon.preferences if addon else None


def find_binary(context):
    """The binary to run: $SPLATBAKE_BIN overrides the preference, which overrides PATH."""
    return binary_and_source(context)[0]


WHERE_PREFS = "Preferences > Add-ons > splatbake"


def binary_and_source(context):
    """The binary to run and where its path came from, in words a person can act on."""
    env = os.environ.get("SPLATBAKE_BIN")
    if env:
        return env, "the SPLATBAKE_BIN environment variable"
    prefs = _prefs(context)
    if prefs and prefs.binary_path:
        return bpy.path.abspath(prefs.binary_path), f"'splatbake binary' in {WHERE_PREFS}"
    return shutil.which("splatbake"), "PATH"


def check_binary(context):
    """The binary to run, or a RuntimeError that names the setting to fix (never a bare errno)."""
    binary, source = binary_and_source(context)
    fix = f"set it in {WHERE_PREFS}"
    if source.startswith("the SPLATBAKE_BIN"):
        fix = f"fix or unset SPLATBAKE_BIN (then the binary set in {WHERE_PREFS} is used)"
    if not binary:
        raise RuntimeError(f"no splatbake binary: none is set and none is on PATH: {fix}")
    if not os.path.exists(binary):
        raise RuntimeError(f"the splatbake binary at {binary} (from {source}) does not exist: {fix}")
    if os.path.isdir(binary) or not os.access(binary, os.X_OK):
        raise RuntimeError(f"the splatbake binary at {binary} (from {source}) is not an executable file: {fix}")
    return binary


def check_usd_python(context):
    """The Python for USD export, if one is set, or a RuntimeError naming the setting."""
    python = usd_python(context)
    if python and not os.path.isfile(python):
        raise RuntimeError(
            f"the Python for USD export at {python} does not exist: set 'Python for USD export' in "
            f"{WHERE_PREFS}, or clear it to use the baker's default"
        )
    return python


def usd_python(context):
    prefs = _prefs(context)
    if prefs and prefs.usd_python:
        return bpy.path.abspath(prefs.usd_python)
    return None


classes = (SPLATBAKE_AddonPreferences,)
