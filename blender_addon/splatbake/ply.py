"""A small PLY reader for per-frame splat caches (numpy, no Blender import operator per frame,
which would create a new object each time). Reads the `vertex` element of binary (either byte
order) and ASCII PLY files; every property becomes one array."""

import os

import numpy as np

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


class PlyError(Exception):
    pass


def _header(f, path):
    if f.readline().strip() != b"ply":
        raise PlyError(f"{path}: not a PLY file (no 'ply' magic)")
    fmt = None
    elements = []  # (name, count, [(prop, dtype)])
    while True:
        line = f.readline()
        if not line:
            raise PlyError(f"{path}: header has no end_header")
        words = line.decode("ascii", "replace").split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "end_header":
            break
        if words[0] == "format":
            fmt = words[1] if len(words) > 1 else None
        elif words[0] == "element" and len(words) == 3:
            try:
                count = int(words[2])
            except ValueError:
                raise PlyError(f"{path}: element {words[1]} has a bad count {words[2]!r}") from None
            elements.append((words[1], count, []))
        elif words[0] == "property" and elements:
            if words[1] == "list":
                elements[-1][2].append((words[-1], None))
            elif len(words) == 3 and words[1] in _TYPES:
                elements[-1][2].append((words[2], _TYPES[words[1]]))
            else:
                raise PlyError(f"{path}: unsupported property line {' '.join(words)!r}")
    if fmt not in ("binary_little_endian", "binary_big_endian", "ascii"):
        raise PlyError(f"{path}: unsupported format {fmt!r}")
    return fmt, elements


def read_vertices(path):
    """{property name: array} of the `vertex` element, in file order (a dict keeps it)."""
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        fmt, elements = _header(f, path)
        start = f.tell()
        for name, count, props in elements:
            if any(t is None for _, t in props):
                if name == "vertex":
                    raise PlyError(f"{path}: vertex list properties are not supported")
                raise PlyError(f"{path}: element {name} with list properties before 'vertex' is not supported")
            if fmt == "ascii":
                if name != "vertex":
                    for _ in range(count):
                        f.readline()
                    continue
                rows = np.loadtxt(f, max_rows=count, ndmin=2, dtype=np.float64)
                if rows.shape != (count, len(props)):
                    raise PlyError(f"{path}: expected {count} vertex rows of {len(props)} values, got {rows.shape}")
                return {p: rows[:, i].astype(t) for i, (p, t) in enumerate(props)}
            order = "<" if fmt == "binary_little_endian" else ">"
            dtype = np.dtype([(p, order + t) for p, t in props])
            nbytes = count * dtype.itemsize
            # Check the claimed size against the file before allocating anything from it.
            if count < 0 or start + nbytes > size:
                raise PlyError(
                    f"{path}: element {name} claims {count} rows ({nbytes} bytes) but the file has {size - start} bytes left"
                )
            if name != "vertex":
                f.seek(nbytes, os.SEEK_CUR)
                start += nbytes
                continue
            data = np.fromfile(f, dtype=dtype, count=count)
            return {p: np.ascontiguousarray(data[p]).astype(data[p].dtype.newbyteorder("=")) for p, _ in props}
    raise PlyError(f"{path}: no vertex element")
