#!/usr/bin/env python3
"""Zips blender_addon/splatbake/ into one installable package: target/blender_addon/splatbake-blender-<version>.zip
(or the path given). The zip holds the `splatbake/` folder, which both Blender's legacy add-on
installer (bl_info) and the extension installer (blender_manifest.toml) accept."""

import os
import sys
import tomllib
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = os.path.join(ROOT, "blender_addon", "splatbake")


def build(out=None):
    with open(os.path.join(PACKAGE, "blender_manifest.toml"), "rb") as f:
        version = tomllib.load(f)["version"]
    out = out or os.path.join(ROOT, "target", "blender_addon", f"splatbake-blender-{version}.zip")
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    tmp = out + ".tmp"
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for dirpath, dirnames, filenames in os.walk(PACKAGE):
            dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
            for name in sorted(filenames):
                if name.endswith((".pyc", ".pyo")):
                    continue
                full = os.path.join(dirpath, name)
                z.write(full, os.path.join("splatbake", os.path.relpath(full, PACKAGE)))
    os.replace(tmp, out)
    return out


if __name__ == "__main__":
    print(build(sys.argv[1] if len(sys.argv) > 1 else None))
