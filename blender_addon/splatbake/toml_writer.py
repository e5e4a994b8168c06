"""A small TOML writer for the scene file (Blender's Python can read TOML but not write it).

Top-level scalars, then tables, then arrays of tables; anything deeper is written inline, which
TOML allows, so nested shapes, transforms, paths and segment lists need no special cases."""

import json
import math


def _key(k):
    if k and all(c.isalnum() or c in "_-" for c in k):
        return k
    return json.dumps(k)


def _value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        # Values come from float32 properties: 7 significant digits say all they hold.
        v = float(f"{v:.7g}")
        return repr(v if v != 0.0 else 0.0)  # no "-0.0"
    if isinstance(v, str):
        # JSON string escapes (\", \\, \n, \uXXXX) are valid TOML basic-string escapes.
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _is_table_array(v):
    return isinstance(v, list) and v and all(isinstance(x, dict) for x in v)


def dumps(doc):
    """Serialises a dict of scalars, dicts (tables) and lists of dicts (arrays of tables)."""
    lines = []
    for k, v in doc.items():
        if not isinstance(v, dict) and not _is_table_array(v):
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append("")
            lines.append(f"[{_key(k)}]")
            lines.extend(f"{_key(kk)} = {_value(vv)}" for kk, vv in v.items())
    for k, v in doc.items():
        if _is_table_array(v):
            for item in v:
                lines.append("")
                lines.append(f"[[{_key(k)}]]")
                lines.extend(f"{_key(kk)} = {_value(vv)}" for kk, vv in item.items())
    return "\n".join(lines).lstrip("\n") + "\n"
