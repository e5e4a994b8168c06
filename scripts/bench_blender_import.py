#!/usr/bin/env python3
"""Benchmark: how fast the add-on swaps a PLY cache frame in Blender (the frame-change handler's
work: read the PLY with numpy, write every attribute with foreach_set), against Blender's own
`wm.ply_import` of the same file.

    .venv313/bin/python scripts/bench_blender_import.py [N_SPLATS]   # Blender 5.3: native splats
    .venv/bin/python scripts/bench_blender_import.py [N_SPLATS]      # Blender 5.0: mesh + GN path
    SPLATBAKE_BIN=target/release/splatbake .venv313/bin/python scripts/bench_blender_import.py N --spz

With `--spz` the two frames are converted to SPZ (`splatbake convert`, v3) and the SPZ sequence is
timed instead (the add-on's numpy SPZ reader), against Blender 5.3's `wm.spz_import`.

Writes two N-splat INRIA PLY frames (degree-3 SH, 62 properties + material_id) to a temp folder,
imports them with `splatbake.import_cache`, times frame changes (best of 4, A-B-A-B), then times
`wm.ply_import` of frame 0 (best of 2; on 5.3 it makes the same native object)."""

import os
import shutil
import subprocess
import sys
import tempfile
import time

import bpy
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "blender_addon"))
import splatbake  # noqa: E402

args = [a for a in sys.argv[1:] if a != "--spz"]
use_spz = "--spz" in sys.argv[1:]
n = int(args[0]) if args else 1_000_000
props = ["x", "y", "z", "nx", "ny", "nz"] + [f"f_dc_{i}" for i in range(3)] + [f"f_rest_{i}" for i in range(45)]
props += ["opacity"] + [f"scale_{i}" for i in range(3)] + [f"rot_{i}" for i in range(4)]
tmp = tempfile.mkdtemp()
rng = np.random.default_rng(0)
for k in range(2):
    rec = np.zeros(n, dtype=[(p, "<f4") for p in props] + [("material_id", "<i4")])
    for p in ("x", "y", "z", "f_dc_0", "opacity", "scale_0", "rot_0", "f_rest_7"):
        rec[p] = rng.normal(size=n)
    header = f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\n"
    header += "".join(f"property float {p}\n" for p in props) + "property int material_id\nend_header\n"
    with open(os.path.join(tmp, f"frame_{k:04d}.ply"), "wb") as f:
        f.write(header.encode())
        f.write(rec.tobytes())
    del rec
ext = "ply"
if use_spz:
    ext = "spz"
    os.makedirs(os.path.join(tmp, "spz"))
    for k in range(2):
        ply_path = os.path.join(tmp, f"frame_{k:04d}.ply")
        out = os.path.join(tmp, "spz", f"frame_{k:04d}.spz")
        subprocess.run([os.environ["SPLATBAKE_BIN"], "--progress", "none", "convert", ply_path, "-o", out], check=True)
        os.remove(ply_path)
frame0 = os.path.join(tmp, "spz" if use_spz else "", f"frame_0000.{ext}")
splatbake.register()
scene = bpy.context.scene
scene.frame_start = 1
t = time.perf_counter()
r = splatbake.cache_import.import_cache(bpy.context, tmp, "SPZ" if use_spz else "AUTO")
t_import = time.perf_counter() - t
swaps = []
for f in (2, 1, 2, 1):
    t = time.perf_counter()
    scene.frame_set(f)
    swaps.append(time.perf_counter() - t)
t = time.perf_counter()
splatbake.cache_import.read_frame_columns(ext.upper(), frame0)
t_read = time.perf_counter() - t
blender = []
importer = bpy.ops.wm.spz_import if use_spz else bpy.ops.wm.ply_import
for _ in range(2 if (not use_spz or splatbake.native.available()) else 0):
    before = set(bpy.data.objects)
    t = time.perf_counter()
    importer(filepath=frame0)
    blender.append(time.perf_counter() - t)
    for o in set(bpy.data.objects) - before:
        bpy.data.objects.remove(o)
mb = os.path.getsize(frame0) / 1e6
kind = "native splats" if splatbake.native.available() else "mesh + Geometry Nodes"
print(
    f"Blender {bpy.app.version_string} ({kind}): {n} splats, {ext.upper()} {mb:.0f} MB per frame: import {t_import:.2f} s, "
    f"{ext.upper()} read {t_read:.2f} s, frame change {min(swaps):.2f} s (best of {len(swaps)}: "
    f"{', '.join(f'{s:.2f}' for s in swaps)}), {n / min(swaps) / 1e6:.2f} M splats/s; "
    + (f"Blender's wm.{ext}_import of the same file {min(blender):.2f} s (best of {len(blender)})" if blender else "")
)
shutil.rmtree(tmp)
