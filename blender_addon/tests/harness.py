"""What the add-on test drivers share, inside real Blender: the check that raises, installing and
enabling the add-on zip, and reading a point cloud's attributes without the add-on."""

import bpy
import numpy as np


def check(cond, what):
    if not cond:
        raise AssertionError(what)


def install_addon(zip_path):
    """Installs and enables the add-on zip, failing the run if Blender refuses either."""
    check(bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True) == {"FINISHED"}, "addon_install failed")
    check(bpy.ops.preferences.addon_enable(module="splatbake") == {"FINISHED"}, "addon_enable failed")


def attributes_of(data, widths):
    """{name: (n, k) float64} of every point attribute whose type is in `widths`
    ({data_type: (foreach key, k)}), read without the add-on."""
    out = {}
    for a in data.attributes:
        if a.domain != "POINT" or a.name.startswith(".") or a.data_type not in widths:
            continue
        key, k = widths[a.data_type]
        v = np.zeros(len(a.data) * k, dtype=np.float64)
        a.data.foreach_get(key, v)
        out[a.name] = v.reshape(-1, k)
    return out
