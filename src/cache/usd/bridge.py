"""splatbake's USD bridge (shipped inside the splatbake binary, run with usd-core's Python).

Reads a staging folder written by splatbake (manifest.json + raw little-endian arrays) and writes
one USD layer: per object a UsdVol.ParticleField3DGaussianSplat (positions, orientations, linear
scales, linear opacities, radiance SH) and, beside it, a UsdGeomPoints (points, widths,
displayColor, displayOpacity, velocities, material_id) for tools without ParticleField, with one
time sample per frame. Written to a temporary next to the target and renamed into place.

usage: bridge.py STAGING_DIR
"""
import json
import os
import sys

from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdVol, Vt

try:
    import numpy as np
except ImportError:  # usd-core does not depend on numpy
    np = None


def read(path, count, width):
    with open(path, "rb") as f:
        data = f.read()
    if np is not None:
        arr = np.frombuffer(data, dtype="<f4")
        return arr.reshape(count, width) if width > 1 else arr
    import array

    arr = array.array("f")
    arr.frombytes(data)
    if width == 1:
        return list(arr)
    return [tuple(arr[i * width:(i + 1) * width]) for i in range(count)]


def read_u32(path):
    with open(path, "rb") as f:
        data = f.read()
    if np is not None:
        return np.frombuffer(data, dtype="<u4").astype(np.int32)
    import array

    arr = array.array("I")
    arr.frombytes(data)
    return list(arr)


def vec3f(a):
    return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(a, dtype=np.float32)) if np is not None else Vt.Vec3fArray([Gf.Vec3f(*v) for v in a])


def floats(a):
    return Vt.FloatArray.FromNumpy(np.ascontiguousarray(a, dtype=np.float32)) if np is not None else Vt.FloatArray(list(a))


def quats(a):
    # splatbake stores [w, x, y, z]; Gf.Quatf takes (real, i, j, k).
    if np is not None:
        return Vt.QuatfArray([Gf.Quatf(float(q[0]), float(q[1]), float(q[2]), float(q[3])) for q in a])
    return Vt.QuatfArray([Gf.Quatf(*q) for q in a])


def extent(positions, scales):
    if np is not None:
        pad = 3.0 * scales.max(axis=1, keepdims=True)
        lo = (positions - pad).min(axis=0)
        hi = (positions + pad).max(axis=0)
    else:
        pads = [3.0 * max(s) for s in scales]
        lo = [min(p[a] - d for p, d in zip(positions, pads)) for a in range(3)]
        hi = [max(p[a] + d for p, d in zip(positions, pads)) for a in range(3)]
    return Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))])


def write_camera(stage, cameras):
    """/World/Camera: a UsdGeomCamera with a time-sampled transform and focal length from
    splatbake's per-frame camera records (OpenCV axes; USD cameras look down -Z with +Y up)."""
    if not cameras:
        return
    # An object may already be called "Camera"; never retype its prim.
    path = "/World/Camera" if not stage.GetPrimAtPath("/World/Camera") else "/World/Camera_splatbake"
    cam = UsdGeom.Camera.Define(stage, path)
    op = cam.AddTransformOp()
    # Apertures in tenths of a scene unit as USD expects (mm by convention); 24 mm tall.
    vertical = 24.0
    for c in cameras:
        t = Usd.TimeCode(c["frame"])
        m = c["camera_to_world"]
        # USD matrices are row-vector (translation in the last row); flip y and z of the
        # OpenCV camera axes to USD's (x right, y up, z backwards).
        flip = [1.0, -1.0, -1.0]
        rows = [[m[r][k] * flip[k] for r in range(3)] + [0.0] for k in range(3)]
        rows.append([m[0][3], m[1][3], m[2][3], 1.0])
        op.Set(Gf.Matrix4d(rows), t)
        intr = c["intrinsics"]
        w, h = c["width"], c["height"]
        if intr["projection"] == "perspective":
            cam.CreateProjectionAttr().Set(UsdGeom.Tokens.perspective)
            cam.CreateFocalLengthAttr().Set(float(intr["fy"]) * vertical / h, t)
            cam.CreateHorizontalApertureAttr().Set(vertical * w / h * float(intr["fy"]) / float(intr["fx"]))
        else:
            cam.CreateProjectionAttr().Set(UsdGeom.Tokens.orthographic)
            # Orthographic apertures are the view size in tenths of a scene unit.
            cam.CreateHorizontalApertureAttr().Set(10.0 * w / float(intr["pixels_per_metre"]), t)
            vertical_o = 10.0 * h / float(intr["pixels_per_metre"])
            cam.CreateVerticalApertureAttr().Set(vertical_o, t)
        if intr["projection"] == "perspective":
            cam.CreateVerticalApertureAttr().Set(vertical)
        near = c.get("near") or 0.01
        cam.CreateClippingRangeAttr().Set(Gf.Vec2f(max(near, 1e-4), 1.0e6))
    cam.GetPrim().SetCustomDataByKey("splatbake:axes", "usd camera: -Z forward, +Y up")


# The temporary being written, removed if writing fails (a full disk leaves it half-written).
_TMP = []


def short_reason(e):
    """The first message of a USD error (`... : 'No space left on device'`), else the error."""
    for line in str(e).splitlines():
        line = line.strip()
        if line.endswith("'") and " : '" in line:
            return line.rsplit(" : '", 1)[1][:-1]
    return str(e).strip() or type(e).__name__


def main():
    try:
        write()
    except BaseException as e:  # also KeyboardInterrupt: never leave the temporary behind
        for tmp in _TMP:
            try:
                os.remove(tmp)
            except OSError:
                pass
        if isinstance(e, SystemExit) and not e.code:
            raise
        sys.stderr.write("%s\n" % short_reason(e))
        sys.exit(1)


def write():
    staging = sys.argv[1]
    with open(os.path.join(staging, "manifest.json")) as f:
        m = json.load(f)
    n = m["count"]
    degree = m["sh_degree"]
    n_coeffs = (degree + 1) ** 2
    target = m["output"]
    tmp = os.path.join(os.path.dirname(target) or ".", ".%s.%d.tmp.usdc" % (os.path.basename(target), os.getpid()))
    _TMP.append(tmp)
    stage = Usd.Stage.CreateNew(tmp)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(m["fps"])
    stage.SetFramesPerSecond(m["fps"])
    frames = m["frames"]
    stage.SetStartTimeCode(frames[0]["frame"])
    stage.SetEndTimeCode(frames[-1]["frame"])
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    stage.GetRootLayer().customLayerData = {"creator": "splatbake %s" % m["version"]}

    opac = read(os.path.join(staging, "opacities.f32"), n, 1)
    dc = read(os.path.join(staging, "sh_dc.f32"), n, 3)
    mats = read_u32(os.path.join(staging, "material_ids.u32"))
    c0 = 0.28209479177387814
    prims = []
    for obj in m["objects"]:
        a, b = obj["start"], obj["end"]
        name = Tf.MakeValidIdentifier(obj["name"])
        xf = UsdGeom.Xform.Define(stage, "/World/%s" % name)
        xf.GetPrim().SetCustomDataByKey("splatbake:object", obj["name"])
        field = UsdVol.ParticleField3DGaussianSplat.Define(stage, "/World/%s/Splats" % name)
        field.CreateOpacitiesAttr().Set(floats(opac[a:b]))
        field.CreateRadianceSphericalHarmonicsDegreeAttr().Set(degree)
        # OpenUSD 26.03's renderer hints, authored (not left to the fallback) so readers see a
        # choice: perspective projection and view-space z sorting, what splatbake's rasteriser
        # and the 3DGS rasteriser the captures are trained with do.
        field.CreateProjectionModeHintAttr().Set(UsdVol.Tokens.perspective)
        field.CreateSortingModeHintAttr().Set(UsdVol.Tokens.zDepth)
        points = UsdGeom.Points.Define(stage, "/World/%s/Points" % name)
        pv = UsdGeom.PrimvarsAPI(points)
        if np is not None:
            colour = np.clip(0.5 + c0 * dc[a:b], 0.0, 1.0)
        else:
            colour = [tuple(min(1.0, max(0.0, 0.5 + c0 * c)) for c in v) for v in dc[a:b]]
        pv.CreatePrimvar("displayColor", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.vertex).Set(vec3f(colour))
        pv.CreatePrimvar("displayOpacity", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex).Set(floats(opac[a:b]))
        mat = Vt.IntArray([int(x) for x in mats[a:b]])
        pv.CreatePrimvar("material_id", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex).Set(mat)
        prims.append((a, b, field, points))

    for fr in frames:
        t = Usd.TimeCode(fr["frame"])
        base = os.path.join(staging, "frame_%06d" % fr["frame"])
        pos = read(base + ".pos.f32", n, 3)
        rot = read(base + ".rot.f32", n, 4)
        scl = read(base + ".scale.f32", n, 3)
        vel = read(base + ".vel.f32", n, 3)
        rest = read(base + ".sh_rest.f32", n, 3 * (n_coeffs - 1)) if degree > 0 else None
        for a, b, field, points in prims:
            p, s = pos[a:b], scl[a:b]
            field.CreatePositionsAttr().Set(vec3f(p), t)
            field.CreateOrientationsAttr().Set(quats(rot[a:b]), t)
            field.CreateScalesAttr().Set(vec3f(s), t)
            field.CreateExtentAttr().Set(extent(p, s), t)
            if np is not None:
                coeffs = dc[a:b].reshape(-1, 1, 3)
                if rest is not None:
                    coeffs = np.concatenate([coeffs, rest[a:b].reshape(-1, n_coeffs - 1, 3)], axis=1)
                coeffs = coeffs.reshape(-1, 3)
            else:
                coeffs = []
                for i in range(a, b):
                    coeffs.append(dc[i])
                    if rest is not None:
                        r = rest[i]
                        coeffs.extend(tuple(r[k * 3:(k + 1) * 3]) for k in range(n_coeffs - 1))
            if rest is not None or fr is frames[0]:
                attr = field.CreateRadianceSphericalHarmonicsCoefficientsAttr()
                if rest is not None:
                    attr.Set(vec3f(coeffs), t)
                else:
                    attr.Set(vec3f(coeffs))
            points.CreatePointsAttr().Set(vec3f(p), t)
            if np is not None:
                widths = 2.0 * s.max(axis=1)
            else:
                widths = [2.0 * max(v) for v in s]
            points.CreateWidthsAttr().Set(floats(widths), t)
            points.CreateVelocitiesAttr().Set(vec3f(vel[a:b]), t)
            points.CreateExtentAttr().Set(extent(p, s), t)
    write_camera(stage, m.get("cameras") or [])
    stage.GetRootLayer().Save()
    del stage
    os.replace(tmp, target)
    print(json.dumps({"usd": target, "objects": len(prims), "frames": len(frames)}))


if __name__ == "__main__":
    main()
