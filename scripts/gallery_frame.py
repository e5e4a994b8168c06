"""One gallery row from a bake: the frame as a JPEG, and the deepest any particle sits inside a
ground, box, blade or sphere collider over every PLY frame, measured here from the scene file
(independent of the report's own `penetration_dx`, printed beside it when present).

Usage: gallery_frame.py BAKE_DIR SCENE.toml FRAME OUT.jpg NAME WALL_S
"""
import glob
import json
import sys
import tomllib

import cv2
import numpy as np

TYPES = {"float": "<f4", "uchar": "u1", "int": "<i4", "uint": "<u4", "double": "<f8", "short": "<i2", "ushort": "<u2"}


def read_positions(path):
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    n, props = 0, []
    for line in data[:end].decode().splitlines():
        s = line.split()
        if s[:2] == ["element", "vertex"]:
            n = int(s[2])
        elif s and s[0] == "property":
            props.append((s[2], TYPES[s[1]]))
    v = np.frombuffer(data, dtype=np.dtype(props), count=n, offset=end)
    return np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64)


def offset(c, t):
    if "velocity" in c:
        return np.array(c["velocity"], float) * t
    keys = c.get("path", {}).get("keyframes")
    if not keys:
        return np.zeros(3)
    k = np.array(keys, float)
    pos = np.array([np.interp(t, k[:, 0], k[:, a]) for a in (1, 2, 3)])
    return pos - k[0, 1:4]


def depth(c, p, t):
    """Depth inside collider c (m, > 0 inside) of each point."""
    o = offset(c, t)
    kind = c["kind"]
    if kind == "ground":
        return c.get("height", 0.0) + o[2] - p[:, 2]
    if kind == "sphere":
        return c["radius"] - np.linalg.norm(p - (np.array(c["center"]) + o), axis=1)
    if kind in ("box", "blade"):
        q = np.abs(p - (np.array(c["center"]) + o)) - np.array(c["half_size"])
        return -q.max(axis=1)
    return np.full(len(p), -np.inf)


def main():
    bake, scene_path, frame, out, name, wall = sys.argv[1:7]
    scene = tomllib.load(open(scene_path, "rb"))
    report = json.load(open(f"{bake}/report.json"))
    dx, fps = report["dx"], report["fps"]
    sim = scene["simulation"]
    lo = np.array(sim.get("domain_min", [-1e9] * 3)) + dx
    hi = np.array(sim.get("domain_max", [1e9] * 3)) - dx
    worst = 0.0
    for f, path in enumerate(sorted(glob.glob(f"{bake}/ply/frame_*.ply"))):
        p = read_positions(path)
        p = p[np.all((p >= lo) & (p <= hi), axis=1)]  # frozen particles left the domain
        for c in scene.get("colliders", []):
            if c["kind"] != "walls" and len(p):
                worst = max(worst, float(depth(c, p, f / fps).max()) / dx)
    img = cv2.imread(f"{bake}/images/frame_{int(frame):04d}.png", cv2.IMREAD_COLOR)
    assert img is not None, f"{bake}: no frame {frame}"
    assert cv2.imwrite(out, img, [cv2.IMWRITE_JPEG_QUALITY, 88, cv2.IMWRITE_JPEG_OPTIMIZE, 1])
    own = report.get("penetration_dx")
    own = f" (report {max(own):.3f})" if own else ""
    frames = len(report["diagnostics"]) - 1
    print(f"| {name} | {report['particles']} | {dx:.4g} | {frames} | {float(wall):.0f} | {worst:.3f}{own} | {frame} |")


main()
