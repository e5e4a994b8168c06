"""Imports SPZ files with Blender 5.3's own `wm.spz_import` and prints, per file, the native point
cloud's point count and attribute names as JSON. Usage: python blender_spz_import.py -- A.spz B.spz"""
import sys, json
import bpy
counts = []
for path in sys.argv[sys.argv.index("--") + 1:]:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.wm.spz_import(filepath=path) == {"FINISHED"}, path
    clouds = [o for o in bpy.data.objects if o.type == "POINTCLOUD"]
    assert len(clouds) == 1, [(o.name, o.type) for o in bpy.data.objects]
    names = sorted(a.name for a in clouds[0].data.attributes)
    counts.append({"points": len(clouds[0].data.points), "attributes": names})
print(json.dumps(counts))
