"""Imports a bake folder with the add-on (from this checkout, no install) and renders one frame
headless with Cycles on the CPU, the camera framing the splats:

    python render_frame.py BAKE_DIR OUT.png [FRAME_INDEX] [WIDTH HEIGHT]

Used for the user guide's picture (scripts/render_blender_demo.sh)."""

import math
import os
import sys

import bpy
import numpy as np
from mathutils import Vector

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import splatbake  # noqa: E402

bake_dir, out = sys.argv[1], os.path.abspath(sys.argv[2])
index = int(sys.argv[3]) if len(sys.argv) > 3 else -1
width, height = (int(sys.argv[4]), int(sys.argv[5])) if len(sys.argv) > 5 else (640, 400)

splatbake.register()
for o in list(bpy.data.objects):
    bpy.data.objects.remove(o)
scene = bpy.context.scene
scene.frame_start = 1
r = splatbake.cache_import.import_cache(bpy.context, bake_dir)
obj = r["splats"]
frames = r["frames"]
frame = scene.frame_start + (frames - 1 if index < 0 else min(index, frames - 1))
scene.frame_set(frame)
for v in r["volumes"]:
    v.hide_render = True  # the splats are the picture; volumes would hide them

co = np.zeros(len(obj.data.attributes["position"].data) * 3)  # a mesh (5.0) or native splats (5.3)
obj.data.attributes["position"].data.foreach_get("vector", co)
co = co.reshape(-1, 3)
lo, hi = np.percentile(co, 1, axis=0), np.percentile(co, 99, axis=0)
center = Vector(((lo + hi) / 2).tolist())
extent = float(np.max(hi - lo))
cam_data = bpy.data.cameras.new("camera")
cam_data.lens = 40
cam = bpy.data.objects.new("camera", cam_data)
scene.collection.objects.link(cam)
cam.location = center + Vector((0.45, -2.2, 0.9)) * extent
cam.rotation_euler = (center - cam.location).to_track_quat("-Z", "Y").to_euler()
scene.camera = cam
sun_data = bpy.data.lights.new("sun", "SUN")
sun_data.energy = 3.0
sun = bpy.data.objects.new("sun", sun_data)
sun.rotation_euler = (math.radians(40), math.radians(20), math.radians(30))
scene.collection.objects.link(sun)
ground_mesh = bpy.data.meshes.new("ground")
s = 3.0 * extent
ground_mesh.from_pydata([(-s, -s, 0), (s, -s, 0), (s, s, 0), (-s, s, 0)], [], [(0, 1, 2, 3)])
ground = bpy.data.objects.new("ground", ground_mesh)
ground.location.z = float(co[:, 2].min())
scene.collection.objects.link(ground)
world = scene.world or bpy.data.worlds.new("World")
scene.world = world
world.color = (0.05, 0.05, 0.06)
scene.render.engine = "CYCLES"
scene.cycles.device = "CPU"
scene.cycles.samples = 24
scene.cycles.use_denoising = False
scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = width, height, 100
scene.render.image_settings.file_format = "PNG"
scene.render.image_settings.color_mode = "RGB"
scene.render.filepath = out
bpy.ops.render.render(write_still=True)
print(f"rendered frame {frame} of {frames} ({len(co)} splats) to {out}")
