"""An independent check of a .glb/.gltf against KHR_gaussian_splatting as ratified (and the
KHR_gaussian_splatting_compression_spz_2 draft), written from the texts, not from splatbake.

The extension's JSON schema (mesh.primitive.KHR_gaussian_splatting.schema.json) is restated
below in our own words as a jsonschema (draft 2020-12) document, narrowed to the values the
base extension defines (its schema allows any string so that later extensions can add some; a
file that uses no such extension must use the defined ones). Then what a schema cannot say,
from the text: attribute accessor types and component types (the kernel's attribute table),
equal counts, complete SH degrees, unit quaternions, non-negative scales, opacities in [0, 1],
COLOR_0 as the fallback diffuse colour, and, for the SPZ draft, a bufferView holding a gzip SPZ
v2/v3 stream whose point count equals the accessors' count.

usage: khr_gaussian_splatting_check.py FILE  -> prints JSON {"errors": [...], "primitives": N}
"""
import base64
import gzip
import json
import struct
import sys

import jsonschema
import numpy as np

EXT = "KHR_gaussian_splatting"
SPZ2 = "KHR_gaussian_splatting_compression_spz_2"
P = EXT + ":"
FLOAT, BYTE, UBYTE, SHORT, USHORT = 5126, 5120, 5121, 5122, 5123

EXTENSION_SCHEMA = {
    "type": "object",
    "required": ["kernel", "colorSpace"],
    "properties": {
        "kernel": {"const": "ellipse"},
        "colorSpace": {"enum": ["srgb_rec709_display", "lin_rec709_display"]},
        "projection": {"const": "perspective"},
        "sortingMethod": {"const": "cameraDistance"},
        "extensions": {"type": "object"},
        "extras": {},
    },
}
SPZ_SCHEMA = {
    "type": "object",
    "required": ["bufferView"],
    "properties": {"bufferView": {"type": "integer", "minimum": 0}, "extensions": {}, "extras": {}},
}
ROOT_SCHEMA = {
    "type": "object",
    "required": ["asset", "extensionsUsed"],
    "properties": {
        "asset": {
            "type": "object",
            "required": ["version"],
            "properties": {"version": {"type": "string", "pattern": r"^(0|[1-9][0-9]{0,8})\.(0|[1-9][0-9]{0,8})$"}},
        },
        "extensionsUsed": {"type": "array", "contains": {"const": EXT}, "uniqueItems": True},
    },
}
# Accessor type and allowed (componentType, normalized) pairs per attribute (the kernel's table).
LAYOUT = {
    P + "ROTATION": ("VEC4", {(FLOAT, False), (BYTE, True), (SHORT, True)}),
    P + "SCALE": ("VEC3", {(FLOAT, False), (UBYTE, False), (UBYTE, True), (USHORT, False), (USHORT, True)}),
    P + "OPACITY": ("SCALAR", {(FLOAT, False), (UBYTE, True), (USHORT, True)}),
}
COMPONENTS = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}
DTYPE = {FLOAT: "<f4", BYTE: "i1", UBYTE: "u1", SHORT: "<i2", USHORT: "<u2"}


def load(path):
    data = open(path, "rb").read()
    if data[:4] == b"glTF":
        (jlen,) = struct.unpack_from("<I", data, 12)
        doc = json.loads(data[20 : 20 + jlen])
        at = 20 + jlen
        (blen,) = struct.unpack_from("<I", data, at)
        bins = [data[at + 8 : at + 8 + blen]]
    else:
        doc = json.loads(data)
        bins = [base64.b64decode(b["uri"].split(",", 1)[1]) for b in doc["buffers"]]
    return doc, bins


def view_bytes(doc, bins, index):
    v = doc["bufferViews"][index]
    start = v.get("byteOffset", 0)
    return bins[v["buffer"]][start : start + v["byteLength"]]


def accessor_values(doc, bins, index):
    a = doc["accessors"][index]
    raw = view_bytes(doc, bins, a["bufferView"])
    n = COMPONENTS[a["type"]]
    values = np.frombuffer(raw, dtype=DTYPE[a["componentType"]], count=a["count"] * n, offset=a.get("byteOffset", 0))
    values = values.reshape(a["count"], n).astype(np.float64)
    if a.get("normalized"):
        values = np.maximum(values / float(np.iinfo(DTYPE[a["componentType"]]).max), -1.0)
    return values


def check_spz(doc, bins, prim, where, errors):
    spz = prim["extensions"][EXT]["extensions"][SPZ2]
    for e in jsonschema.Draft202012Validator(SPZ_SCHEMA).iter_errors(spz):
        errors.append("%s.%s: %s" % (where, SPZ2, e.message))
    for key in ("extensionsUsed", "extensionsRequired"):
        if SPZ2 not in doc.get(key, []):
            errors.append("%s: %s not in %s (its placeholders hold no data)" % (where, SPZ2, key))
    blob = gzip.decompress(view_bytes(doc, bins, spz["bufferView"]))
    magic, version, count = struct.unpack_from("<III", blob, 0)
    if magic != 0x5053474E or version not in (2, 3):
        errors.append("%s: SPZ blob magic %x version %d (spz 2.x writes v2/v3)" % (where, magic, version))
    for name, acc in prim["attributes"].items():
        a = doc["accessors"][acc]
        if "bufferView" in a:
            errors.append("%s: placeholder %s has a bufferView" % (where, name))
        if a["count"] != count:
            errors.append("%s: %s count %d, SPZ holds %d" % (where, name, a["count"], count))
    degree = blob[12]
    for l in range(1, degree + 1):
        for m in range(2 * l + 1):
            if "%sSH_DEGREE_%d_COEF_%d" % (P, l, m) not in prim["attributes"]:
                errors.append("%s: SPZ degree %d but SH_DEGREE_%d_COEF_%d missing" % (where, degree, l, m))


def check_data(doc, bins, prim, where, errors):
    attrs = prim["attributes"]
    counts = {doc["accessors"][i]["count"] for i in attrs.values()}
    if len(counts) != 1:
        errors.append("%s: attribute counts differ: %s" % (where, sorted(counts)))
    for name, (kind, allowed) in LAYOUT.items():
        a = doc["accessors"][attrs[name]]
        if a["type"] != kind or (a["componentType"], bool(a.get("normalized"))) not in allowed:
            errors.append("%s: %s is %s/%s" % (where, name, a["type"], a["componentType"]))
    for name, a in ((n, doc["accessors"][i]) for n, i in attrs.items() if n.startswith(P + "SH_")):
        if a["type"] != "VEC3" or a["componentType"] != FLOAT:
            errors.append("%s: %s must be float VEC3" % (where, name))
    pos = doc["accessors"][attrs["POSITION"]]
    if "min" not in pos or "max" not in pos:
        errors.append("%s: POSITION needs min and max (glTF 2.0)" % where)
    if EXT in prim["extensions"] and SPZ2 in prim["extensions"][EXT].get("extensions", {}):
        check_spz(doc, bins, prim, where, errors)
        return
    q = accessor_values(doc, bins, attrs[P + "ROTATION"])
    if np.max(np.abs(np.linalg.norm(q, axis=1) - 1.0)) > 1e-5:
        errors.append("%s: rotations are not unit quaternions" % where)
    if np.min(accessor_values(doc, bins, attrs[P + "SCALE"])) < 0:
        errors.append("%s: negative scales" % where)
    o = accessor_values(doc, bins, attrs[P + "OPACITY"])
    if np.min(o) < 0 or np.max(o) > 1:
        errors.append("%s: opacities outside [0, 1]" % where)
    p = accessor_values(doc, bins, attrs["POSITION"])
    if np.any(np.abs(p.min(axis=0) - pos["min"]) > 0) or np.any(np.abs(p.max(axis=0) - pos["max"]) > 0):
        errors.append("%s: POSITION min/max are not the data's bounds" % where)
    if "COLOR_0" in attrs:
        # The fallback: 0.5 + C0 * SH DC, clamped, sRGB-decoded for srgb_rec709_display; alpha = opacity.
        dc = accessor_values(doc, bins, attrs[P + "SH_DEGREE_0_COEF_0"])
        c = np.clip(0.5 + 0.28209479177387814 * dc, 0, 1)
        if prim["extensions"][EXT]["colorSpace"] == "srgb_rec709_display":
            c = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
        got = accessor_values(doc, bins, attrs["COLOR_0"])
        if np.max(np.abs(got[:, :3] - c)) > 0.5 / 255 + 1e-6 or np.max(np.abs(got[:, 3] - o[:, 0])) > 0.5 / 255 + 1e-6:
            errors.append("%s: COLOR_0 is not the fallback diffuse colour and opacity" % where)


def main(path):
    doc, bins = load(path)
    errors = ["root: %s" % e.message for e in jsonschema.Draft202012Validator(ROOT_SCHEMA).iter_errors(doc)]
    primitives = 0
    for mi, mesh in enumerate(doc.get("meshes", [])):
        for pi, prim in enumerate(mesh["primitives"]):
            if EXT not in prim.get("extensions", {}):
                continue
            primitives += 1
            where = "meshes[%d].primitives[%d]" % (mi, pi)
            if prim.get("mode") != 0:
                errors.append("%s: mode must be POINTS (0)" % where)
            for e in jsonschema.Draft202012Validator(EXTENSION_SCHEMA).iter_errors(prim["extensions"][EXT]):
                errors.append("%s.extensions.%s: %s" % (where, EXT, e.message))
            for name in prim["extensions"][EXT].get("extensions", {}):
                if name not in doc.get("extensionsUsed", []):
                    errors.append("%s: nested %s not in extensionsUsed" % (where, name))
            required = ["POSITION", P + "ROTATION", P + "SCALE", P + "OPACITY", P + "SH_DEGREE_0_COEF_0"]
            missing = [r for r in required if r not in prim["attributes"]]
            if missing:
                errors.append("%s: required attributes missing: %s" % (where, missing))
                continue
            degrees = [l for l in (1, 2, 3) if any("%sSH_DEGREE_%d_" % (P, l) in k for k in prim["attributes"])]
            top = max(degrees, default=0)
            for l in range(1, top + 1):
                for m in range(2 * l + 1):
                    if "%sSH_DEGREE_%d_COEF_%d" % (P, l, m) not in prim["attributes"]:
                        errors.append("%s: degree %d partially defined (COEF_%d of degree %d)" % (where, top, m, l))
            check_data(doc, bins, prim, where, errors)
    print(json.dumps({"errors": errors, "primitives": primitives}))


if __name__ == "__main__":
    main(sys.argv[1])
