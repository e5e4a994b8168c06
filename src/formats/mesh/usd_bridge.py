"""USD/USDA/USDC/USDZ meshes to a GLB, for splatbake's mesh importer (usd-core's `pxr`).

usage: python usd_bridge.py INPUT OUTPUT.glb [SPLATS_DIR]

With SPLATS_DIR, a stage holding UsdVol.ParticleField3DGaussianSplat prims (as Omniverse, Houdini
and splatbake's own bake write them) is written there instead, as one little-endian 3DGS PLY per
prim in the prim's own frame (positions, linear scales, orientations w,x,y,z, linear opacities,
SH coefficients as stored) plus `splats.json` with each prim's 4x4 local-to-world matrix turned
into glTF's Y-up metres (row-vector convention); splatbake applies those and the axis change.

Every renderable UsdGeom.Mesh under the default prim (or the pseudo-root) is written in world
space, converted to glTF's Y-up metres from the stage's upAxis and metersPerUnit, triangulated
(fans), with its `st` primvar and the UsdPreviewSurface diffuseColor of its bound material
(a constant, or a UsdUVTexture whose image, inside a .usdz too, is embedded). displayColor
becomes COLOR_0. Exit code 2 with a message on stderr for a stage that does not open or holds no
mesh.
"""

import json
import struct
import sys

from pxr import Ar, Gf, Usd, UsdGeom, UsdShade, UsdVol


def fail(message):
    sys.stderr.write(message + "\n")
    sys.exit(2)


def to_y_up_metres(stage):
    scale = UsdGeom.GetStageMetersPerUnit(stage) or 1.0
    m = Gf.Matrix4d().SetScale(Gf.Vec3d(scale, scale, scale))
    if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z:
        # (x, y, z) -> (x, z, -y); Gf matrices are row-vector (v * M).
        rot = Gf.Matrix4d(1, 0, 0, 0, 0, 0, -1, 0, 0, 1, 0, 0, 0, 0, 0, 1)
        m = m * rot
    return m


def read_image(path):
    """Bytes of an asset path (a file, or an entry of a .usdz package)."""
    resolved = Ar.GetResolver().Resolve(path)
    asset = Ar.GetResolver().OpenAsset(resolved) if resolved else None
    if asset is None:
        return None
    return bytes(asset.GetBuffer())


def shader_input(shader, name):
    inp = shader.GetInput(name)
    if not inp:
        return None, None
    if inp.HasConnectedSource():
        source = inp.GetConnectedSource()
        return None, UsdShade.Shader(source[0].GetPrim())
    return inp.Get(), None


def material_of(prim):
    """(base colour RGBA linear, image bytes or None, primvar name for UVs)."""
    mat, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()
    if not mat:
        return [1.0, 1.0, 1.0, 1.0], None, "st"
    surface = mat.ComputeSurfaceSource()[0]
    if not surface:
        return [1.0, 1.0, 1.0, 1.0], None, "st"
    value, texture = shader_input(surface, "diffuseColor")
    opacity, _ = shader_input(surface, "opacity")
    alpha = float(opacity) if opacity is not None else 1.0
    if texture is None:
        c = value if value is not None else Gf.Vec3f(0.18, 0.18, 0.18)
        return [float(c[0]), float(c[1]), float(c[2]), alpha], None, "st"
    file_value, _ = shader_input(texture, "file")
    image = None
    if file_value is not None:
        image = read_image(file_value.resolvedPath or file_value.path)
    scale, _ = shader_input(texture, "scale")
    factor = [1.0, 1.0, 1.0, alpha]
    if scale is not None:
        factor = [float(scale[0]), float(scale[1]), float(scale[2]), alpha]
    uv_name = "st"
    _, reader = shader_input(texture, "st")
    if reader is not None:
        name, _ = shader_input(reader, "varname")
        if name:
            uv_name = str(name)
    return factor, image, uv_name


def mesh_arrays(mesh, world, uv_name):
    points = mesh.GetPointsAttr().Get(Usd.TimeCode.Default()) or []
    counts = mesh.GetFaceVertexCountsAttr().Get() or []
    indices = mesh.GetFaceVertexIndicesAttr().Get() or []
    if sum(counts) != len(indices):
        fail(f"{mesh.GetPath()}: faceVertexCounts sum {sum(counts)} != {len(indices)} indices")
    api = UsdGeom.PrimvarsAPI(mesh)
    st = api.GetPrimvar(uv_name) if api.HasPrimvar(uv_name) else None
    st_values = st.ComputeFlattened() if st else None
    st_interp = st.GetInterpolation() if st else None
    colour = api.GetPrimvar("displayColor") if api.HasPrimvar("displayColor") else None
    colour_values = colour.ComputeFlattened() if colour else None
    colour_interp = colour.GetInterpolation() if colour else None
    left_handed = mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded
    pos, uv, col = [], [], []

    def corner(face, k, c):
        v = indices[c]
        if v >= len(points):
            fail(f"{mesh.GetPath()}: face vertex index {v} >= {len(points)} points")
        p = world.Transform(Gf.Vec3d(*points[v]))
        pos.append((p[0], p[1], p[2]))
        if st_values is not None:
            i = {"faceVarying": c, "vertex": v, "varying": v, "uniform": face}.get(st_interp, 0)
            t = st_values[i] if i < len(st_values) else (0.0, 0.0)
            uv.append((float(t[0]), 1.0 - float(t[1])))
        else:
            uv.append((0.0, 0.0))
        if colour_values is not None and len(colour_values) > 0:
            i = {"faceVarying": c, "vertex": v, "varying": v, "uniform": face}.get(colour_interp, 0)
            t = colour_values[min(i, len(colour_values) - 1)]
            col.append((float(t[0]), float(t[1]), float(t[2]), 1.0))
        else:
            col.append((1.0, 1.0, 1.0, 1.0))

    start = 0
    for face, n in enumerate(counts):
        for k in range(2, n):
            tri = (start, start + k - 1, start + k)
            if left_handed:
                tri = (tri[0], tri[2], tri[1])
            for c in tri:
                corner(face, k, c)
        start += n
    return pos, uv, col


def pad4(b, fill=b"\0"):
    return b + fill * ((4 - len(b) % 4) % 4)


def write_splats(stage, axis, out_dir):
    """ParticleField3DGaussianSplat prims at their first time sample; False when there are none."""
    import os

    fields = [p for p in stage.Traverse() if p.IsA(UsdVol.ParticleField3DGaussianSplat)]
    if not fields:
        return False
    manifest = []
    for k, prim in enumerate(fields):
        f = UsdVol.ParticleField3DGaussianSplat(prim)
        times = f.GetPositionsAttr().GetTimeSamples()
        t = Usd.TimeCode(times[0]) if times else Usd.TimeCode.Default()
        pos = f.GetPositionsAttr().Get(t) or []
        n = len(pos)
        rot = f.GetOrientationsAttr().Get(t) or []
        scl = f.GetScalesAttr().Get(t) or []
        opa = f.GetOpacitiesAttr().Get(t) or []
        degree = f.GetRadianceSphericalHarmonicsDegreeAttr().Get(t) or 0
        coeffs = f.GetRadianceSphericalHarmonicsCoefficientsAttr().Get(t) or []
        per = (degree + 1) ** 2
        for name, arr, want in (("orientations", rot, n), ("scales", scl, n), ("opacities", opa, n),
                                ("radiance:sphericalHarmonicsCoefficients", coeffs, n * per)):
            if len(arr) != want:
                fail("%s: `%s` has %d entries, expected %d" % (prim.GetPath(), name, len(arr), want))
        rest = per - 1
        props = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2"] + ["f_rest_%d" % i for i in range(3 * rest)]
        props += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
        header = "ply\nformat binary_little_endian 1.0\nelement vertex %d\n" % n
        header += "".join("property float %s\n" % p for p in props) + "end_header\n"
        import math

        rows = bytearray()
        for i in range(n):
            c = coeffs[i * per:(i + 1) * per]
            dc = [c[0][ch] for ch in range(3)]
            restv = [c[1 + j][ch] for ch in range(3) for j in range(rest)]
            o = min(max(float(opa[i]), 1e-6), 1.0 - 1e-6)
            q = rot[i]
            vals = [pos[i][0], pos[i][1], pos[i][2]] + dc + restv + [math.log(o / (1.0 - o))]
            vals += [math.log(max(float(v), 1e-30)) for v in scl[i]]
            vals += [q.GetReal()] + list(q.GetImaginary())
            rows += struct.pack("<%df" % len(vals), *vals)
        name = "field_%04d.ply" % k
        with open(os.path.join(out_dir, name), "wb") as fh:
            fh.write(header.encode() + bytes(rows))
        world = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(t) * axis
        manifest.append({"ply": name, "prim": str(prim.GetPath()), "matrix": [list(world[r]) for r in range(4)]})
    with open(os.path.join(out_dir, "splats.json"), "w") as fh:
        json.dump(manifest, fh)
    return True


def main():
    if len(sys.argv) not in (3, 4):
        fail("usage: usd_bridge.py INPUT OUTPUT.glb [SPLATS_DIR]")
    stage = Usd.Stage.Open(sys.argv[1])
    if stage is None:
        fail("the stage does not open")
    axis = to_y_up_metres(stage)
    if len(sys.argv) == 4 and write_splats(stage, axis, sys.argv[3]):
        return
    cache = UsdGeom.XformCache(Usd.TimeCode.Default())
    root = stage.GetDefaultPrim() or stage.GetPseudoRoot()
    gltf = {"asset": {"version": "2.0", "generator": "splatbake usd_bridge"}, "buffers": [], "bufferViews": [],
            "accessors": [], "meshes": [], "nodes": [], "materials": [], "textures": [], "images": [],
            "scenes": [{"nodes": []}], "scene": 0}
    blob = bytearray()

    def view(data):
        nonlocal blob
        blob = bytearray(pad4(bytes(blob)))
        gltf["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)})
        blob += data
        return len(gltf["bufferViews"]) - 1

    def accessor(values, kind, width):
        flat = [x for v in values for x in v]
        idx = view(struct.pack(f"<{len(flat)}f", *flat))
        acc = {"bufferView": idx, "componentType": 5126, "count": len(values), "type": kind}
        if kind == "VEC3":
            acc["min"] = [min(v[k] for v in values) for k in range(3)]
            acc["max"] = [max(v[k] for v in values) for k in range(3)]
        gltf["accessors"].append(acc)
        return len(gltf["accessors"]) - 1

    for prim in Usd.PrimRange(root):
        if not prim.IsA(UsdGeom.Mesh):
            continue
        imageable = UsdGeom.Imageable(prim)
        if imageable.ComputeVisibility() == UsdGeom.Tokens.invisible:
            continue
        if imageable.ComputePurpose() in (UsdGeom.Tokens.guide, UsdGeom.Tokens.proxy):
            continue
        factor, image, uv_name = material_of(prim)
        world = cache.GetLocalToWorldTransform(prim) * axis
        pos, uv, col = mesh_arrays(UsdGeom.Mesh(prim), world, uv_name)
        if not pos:
            continue
        material = {"name": prim.GetName(), "pbrMetallicRoughness": {"baseColorFactor": factor}}
        if image is not None:
            gltf["images"].append({"bufferView": view(image), "mimeType": "image/png" if image[:4] == b"\x89PNG" else "image/jpeg"})
            gltf["textures"].append({"source": len(gltf["images"]) - 1})
            material["pbrMetallicRoughness"]["baseColorTexture"] = {"index": len(gltf["textures"]) - 1}
        gltf["materials"].append(material)
        attributes = {"POSITION": accessor(pos, "VEC3", 3), "TEXCOORD_0": accessor(uv, "VEC2", 2),
                      "COLOR_0": accessor(col, "VEC4", 4)}
        gltf["meshes"].append({"name": prim.GetName(), "primitives": [
            {"attributes": attributes, "material": len(gltf["materials"]) - 1}]})
        gltf["nodes"].append({"name": str(prim.GetPath()), "mesh": len(gltf["meshes"]) - 1})
        gltf["scenes"][0]["nodes"].append(len(gltf["nodes"]) - 1)
    if not gltf["meshes"]:
        fail("the stage has no renderable UsdGeom.Mesh")
    gltf["buffers"].append({"byteLength": len(blob)})
    for key in ["materials", "textures", "images"]:
        if not gltf[key]:
            del gltf[key]
    text = pad4(json.dumps(gltf).encode(), b" ")
    body = pad4(bytes(blob))
    total = 12 + 8 + len(text) + 8 + len(body)
    with open(sys.argv[2], "wb") as f:
        f.write(struct.pack("<4sII", b"glTF", 2, total))
        f.write(struct.pack("<I4s", len(text), b"JSON") + text)
        f.write(struct.pack("<I4s", len(body), b"BIN\0") + body)


if __name__ == "__main__":
    main()
