"""Imports SPZ files with Blender 5.3's own `wm.spz_import` and prints, per file, the native point
cloud's point count, attribute names and world-space position bounds as JSON.
Usage: python blender_spz_import.py -- A.spz B.spz"""
import sys, json
import bpy
import numpy as np
counts = []
for path in sys.argv[sys.argv.index("--") + 1:]:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.wm.spz_import(filepath=path) == {"FINISHED"}, path
    clouds = [o for o in bpy.data.objects if o.type == "POINTCLOUD"]
    assert len(clouds) == 1, [(o.name, o.type) for o in bpy.data.objects]
    obj = clouds[0]
    names = sorted(a.name for a in obj.data.attributes)
    co = np.empty(len(obj.data.points) * 3, dtype=np.float32)
    obj.data.attributes["position"].data.foreach_get("vector", co)
    co = co.reshape(-1, 3) @ np.array(obj.matrix_world)[:3, :3].T + np.array(obj.matrix_world)[:3, 3]
    counts.append({"points": len(obj.data.points), "attributes": names,
                   "min": co.min(axis=0).tolist(), "max": co.max(axis=0).tolist()})
print(json.dumps(counts))
