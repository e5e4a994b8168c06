"""Imports a glTF with Blender's own glTF importer and dumps the native splat point cloud it
makes (every point attribute) to an .npz. Usage: python blender_splat_dump.py IN.glb OUT.npz"""
import sys

import bpy
import numpy as np

src, dst = sys.argv[-2], sys.argv[-1]
bpy.ops.wm.read_factory_settings(use_empty=True)
assert bpy.ops.import_scene.gltf(filepath=src) == {"FINISHED"}
clouds = [o for o in bpy.data.objects if o.type == "POINTCLOUD"]
assert len(clouds) == 1, [(o.name, o.type) for o in bpy.data.objects]
ob = clouds[0]
out = {"matrix_world": np.array(ob.matrix_world, dtype=np.float64)}
WIDTH = {"FLOAT": 1, "FLOAT_VECTOR": 3, "QUATERNION": 4, "FLOAT4": 4, "FLOAT_COLOR": 4, "BYTE_COLOR": 4}
PROP = {"FLOAT": "value", "FLOAT_VECTOR": "vector", "QUATERNION": "value", "FLOAT4": "vector",
        "FLOAT_COLOR": "color", "BYTE_COLOR": "color"}
n = len(ob.data.points)
for a in ob.data.attributes:
    if a.domain != "POINT" or a.data_type not in WIDTH:
        continue
    arr = np.zeros(n * WIDTH[a.data_type], dtype=np.float32)
    a.data.foreach_get(PROP[a.data_type], arr)
    out[a.name] = arr.reshape(n, -1)
np.savez(dst, **out)
print("attributes:", sorted(k for k in out))
