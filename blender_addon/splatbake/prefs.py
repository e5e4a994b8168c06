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
    env = os.environ.get("SPLATBAKE_BIN")
    if env:
        return env
    prefs = _prefs(context)
    if prefs and prefs.binary_path:
        return bpy.path.abspath(prefs.binary_path)
    return shutil.which("splatbake")


def usd_python(context):
    prefs = _prefs(context)
    if prefs and prefs.usd_python:
        return bpy.path.abspath(prefs.usd_python)
    return None


classes = (SPLATBAKE_AddonPreferences,)
