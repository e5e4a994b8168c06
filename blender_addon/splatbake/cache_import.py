"""`splatbake.import_cache(directory=...)`: a bake's output folder back into Blender.

- PLY sequence (`ply/frame_NNNN.ply`), or the SPZ sequence (`spz/frame_NNNN.spz`) when the
  bake wrote no PLY frames or `sequence="SPZ"` asks for it, or the frames of `bake.splat4d`
  (`splat4d.py`) when it wrote neither or `sequence="SPLAT4D"` asks, reloaded on frame change
  by a handler:
  - Blender 5.3+: one native Gaussian-splat `POINTCLOUD` holding what Blender's own
    `wm.ply_import` (or `wm.spz_import`) makes of each frame (`native.py`, `spz.py`), swapped
    with `foreach_set`.
  - Blender 5.0-5.2: one mesh object of points carrying every PLY property as a point attribute
    (`opacity`, `scale_*`, `rot_*`, `f_dc_*`, `f_rest_*`, normals, `material_id` as an integer),
    shown by the splat Geometry Nodes setup. SPZ frames arrive as the same columns.
- VDB sequence: a volume object per grid-file series, as a Blender volume sequence.
- USD: imported with Blender's USD importer, into its own collection. Blender 5.3 reads the
  ParticleField3DGaussianSplat as a native splat object (its UsdGeomPoints twin is hidden);
  5.0-5.2 read only the UsdGeomPoints the baker writes beside it.
- Relit image sequence: the active camera's background (or a sequencer strip without a camera).
- The scene's frame range becomes the bake's (fps too, when the bake's scene file says).
"""

import json
import os
import re
import tomllib

import bpy
import numpy as np
from bpy.app.handlers import persistent

from . import display, native, ply, splat4d, spz

DIR_KEY = "splatbake_cache_dir"
START_KEY = "splatbake_cache_start"
PREFIX_KEY = "splatbake_cache_prefix"
LOADED_KEY = "splatbake_cache_frame"
KIND_KEY = "splatbake_cache_kind"
VDB_KEY = "splatbake_vdb_series"
USD_KEY = "splatbake_usd_file"

_NUMBERED = re.compile(r"^(.*?)(\d+)$")
# Frame lists per (bake folder, "PLY" | "SPZ"); refreshed on import.
_SEQUENCES = {}


def _sequences(directory, ext):
    """{(folder, prefix): [(number, path), ...]} of numbered files with `ext` in the folder and
    its direct subfolders, each list sorted by number."""
    groups = {}
    folders = [directory] + sorted(
        os.path.join(directory, d) for d in os.listdir(directory) if os.path.isdir(os.path.join(directory, d))
    )
    for folder in folders:
        for name in os.listdir(folder):
            stem, e = os.path.splitext(name)
            if e.lower() != ext:
                continue
            m = _NUMBERED.match(stem)
            if not m:
                continue
            groups.setdefault((folder, m.group(1)), []).append((int(m.group(2)), os.path.join(folder, name)))
    return {k: sorted(v) for k, v in groups.items()}


def _pick(groups, preferred):
    """The group whose prefix is `preferred`, else the longest one."""
    if not groups:
        return None
    for key in sorted(groups):
        if key[1] == preferred:
            return key, groups[key]
    key = max(sorted(groups), key=lambda k: len(groups[k]))
    return key, groups[key]


def _frames(directory, ext, folder):
    groups = _sequences(directory, ext)
    for key in sorted(groups):
        if os.path.basename(key[0]) == folder:
            return groups[key]
    picked = _pick(groups, "frame_")
    return picked[1] if picked else []


def ply_frames(directory):
    """The bake's splat frames: `ply/` (the simulated splats) before `relit/` (colours baked in)."""
    return _frames(directory, ".ply", "ply")


def splat4d_frames(directory):
    """[(bake frame number, path)] of the bake's `bake.splat4d`, one entry per frame it holds."""
    path = os.path.join(directory, "bake.splat4d")
    if not os.path.isfile(path):
        return []
    r = splat4d.open_cached(path)
    return [(r.first_frame + k, path) for k in range(r.frames)]


def splat_frames(directory, kind="AUTO"):
    """(kind, frames) of the splat sequence to show: PLY (full precision) unless the bake wrote
    only SPZ frames (or only `bake.splat4d`) or `kind` asks for "SPZ" / "SPLAT4D"."""
    if kind in ("AUTO", "PLY"):
        frames = ply_frames(directory)
        if frames or kind == "PLY":
            return "PLY", frames
    if kind in ("AUTO", "SPZ"):
        frames = _frames(directory, ".spz", "spz")
        if frames or kind == "SPZ":
            return "SPZ", frames
    return "SPLAT4D", splat4d_frames(directory)


def read_frame_columns(kind, path, index=0):
    """One frame's 3DGS PLY columns, whichever the sequence's format (`index`: the frame within
    a `.splat4d`)."""
    if kind == "SPLAT4D":
        return splat4d.open_cached(path).frame_columns(index)
    return spz.read_columns(path) if kind == "SPZ" else ply.read_vertices(path)


def _set_points(mesh, data):
    """Replaces the mesh's points and their attributes with one frame's arrays."""
    n = len(data["x"])
    if len(mesh.vertices) != n:
        mesh.clear_geometry()
        mesh.vertices.add(n)
    co = np.empty((n, 3), dtype=np.float32)
    co[:, 0], co[:, 1], co[:, 2] = data["x"], data["y"], data["z"]
    mesh.attributes["position"].data.foreach_set("vector", co.ravel())
    for name, values in data.items():
        if name in ("x", "y", "z"):
            continue
        integer = name == "material_id" or values.dtype.kind in "iu"
        kind = "INT" if integer else "FLOAT"
        attr = mesh.attributes.get(name)
        if attr is not None and (attr.data_type != kind or attr.domain != "POINT"):
            mesh.attributes.remove(attr)
            attr = None
        if attr is None:
            attr = mesh.attributes.new(name, kind, "POINT")
        attr.data.foreach_set("value", values.astype(np.int32 if integer else np.float32))
    mesh.update()


def load_frame(obj, scene_frame):
    """Shows the cache frame for `scene_frame` (clamped to the cache) on `obj`; returns its index."""
    directory = obj.get(DIR_KEY)
    kind = obj.get(KIND_KEY, "PLY")
    frames = _SEQUENCES.get((directory, kind))
    if frames is None:
        frames = splat_frames(directory, kind)[1] if os.path.isdir(directory) else []
        _SEQUENCES[(directory, kind)] = frames
    if not frames:
        return None
    index = min(max(scene_frame - int(obj.get(START_KEY, 1)), 0), len(frames) - 1)
    if obj.get(LOADED_KEY) == index:
        return index
    path = frames[index][1]
    columns = read_frame_columns(kind, path, index)
    if obj.type == "POINTCLOUD":
        native.set_attributes(obj.data, native.attributes_from_ply(columns, path))
    else:
        _set_points(obj.data, columns)
    obj[LOADED_KEY] = index
    return index


@persistent
def on_frame_change(scene, depsgraph=None):
    for obj in scene.objects:
        if obj.get(DIR_KEY) and obj.type in ("MESH", "POINTCLOUD"):
            try:
                load_frame(obj, scene.frame_current)
            except (ply.PlyError, spz.SpzError, splat4d.Splat4dError, native.SplatError, OSError) as e:
                print(f"splatbake: {obj.name}: {e}")


def _bake_fps(directory):
    """fps from the bake's report or its scene file, when either says."""
    report = os.path.join(directory, "report.json")
    if os.path.isfile(report):
        try:
            with open(report, encoding="utf-8") as f:
                r = json.load(f)
            for fps in (r.get("fps"), (r.get("simulation") or {}).get("fps"), (r.get("scene") or {}).get("fps")):
                if isinstance(fps, (int, float)) and fps > 0:
                    return float(fps)
        except (OSError, ValueError, AttributeError):
            pass
    for name in sorted(os.listdir(directory)):
        if name.endswith(".toml"):
            try:
                with open(os.path.join(directory, name), "rb") as f:
                    fps = tomllib.load(f).get("simulation", {}).get("fps")
                if isinstance(fps, (int, float)) and fps > 0:
                    return float(fps)
            except (OSError, tomllib.TOMLDecodeError):
                continue
    return None


def _collection(scene, name):
    coll = bpy.data.collections.get(name)
    if coll is None:
        coll = bpy.data.collections.new(name)
    if coll.name not in scene.collection.children:
        scene.collection.children.link(coll)
    return coll


def previous_import(scene, directory, obj_type):
    """The splat object an earlier import of `directory` made in this scene, if it is still there."""
    for obj in scene.objects:
        if obj.type == obj_type and obj.get(DIR_KEY) == directory:
            return obj
    return None


def import_splat_sequence(context, directory, coll, sequence="AUTO"):
    """The bake's splat frames as one object; returns (object, frame count, "PLY" | "SPZ")."""
    kind, frames = splat_frames(directory, sequence)
    if not frames:
        return None, 0, kind
    _SEQUENCES[(directory, kind)] = frames
    name = os.path.basename(os.path.normpath(directory)) or "splatbake"
    first = frames[0][1]
    columns = read_frame_columns(kind, first, 0)
    obj = previous_import(context.scene, directory, "POINTCLOUD" if native.available() else "MESH")
    if obj is not None:
        # A rebake: the same object and data take the new frames in place, so its name,
        # materials, modifiers and transform stay as the user left them.
        data = obj.data
    elif native.available():
        data = bpy.data.pointclouds.new(f"{name} splats")
    else:
        data = bpy.data.meshes.new(f"{name} splats")
    if native.available():
        native.set_attributes(data, native.attributes_from_ply(columns, first))
    else:
        _set_points(data, columns)
    if obj is None:
        obj = bpy.data.objects.new(f"{name} splats", data)
        coll.objects.link(obj)
    obj[DIR_KEY] = directory
    obj[KIND_KEY] = kind
    obj[START_KEY] = context.scene.frame_start
    obj[LOADED_KEY] = 0
    if not native.available():
        display.add_splat_display(obj)
    return obj, len(frames), kind


def import_vdb_sequences(context, directory, coll):
    objs = []
    start = context.scene.frame_start
    for (folder, prefix), files in sorted(_sequences(directory, ".vdb").items()):
        if os.path.basename(folder) == "vdb_points":
            # PointDataGrids (written with --features openvdb) are for Houdini: Blender's volume
            # object renders only the density/velocity grids in vdb/.
            continue
        series = os.path.join(folder, prefix)
        obj = next((o for o in context.scene.objects if o.type == "VOLUME" and o.get(VDB_KEY) == series), None)
        vol = obj.data if obj is not None else bpy.data.volumes.new(f"{prefix.rstrip('_') or 'volume'}")
        vol.filepath = files[0][1]
        if len(files) > 1:
            vol.is_sequence = True
            vol.frame_duration = len(files)
            vol.frame_start = start
            # Blender maps scene frame `start` to file number 1 + offset.
            vol.frame_offset = files[0][0] - 1
            vol.sequence_mode = "CLIP"
        if obj is None:  # a rebake reuses the series' volume object (its material too)
            obj = bpy.data.objects.new(vol.name, vol)
            coll.objects.link(obj)
            obj[VDB_KEY] = series
        objs.append(obj)
    return objs


def import_usd(context, directory, coll):
    objs = []
    for name in sorted(os.listdir(directory)):
        if os.path.splitext(name)[1].lower() not in (".usd", ".usda", ".usdc", ".usdz"):
            continue
        path = os.path.join(directory, name)
        # A rebake: what the last import of this file made is replaced (USD brings its own).
        for old in [o for o in context.scene.objects if o.get(USD_KEY) == path]:
            bpy.data.objects.remove(old)
        before = set(bpy.data.objects)
        bpy.ops.wm.usd_import(filepath=path, set_frame_range=False)
        new = set(bpy.data.objects) - before
        for obj in new:
            obj[USD_KEY] = path
            for c in list(obj.users_collection):
                c.objects.unlink(obj)
            coll.objects.link(obj)
            objs.append(obj)
        # Blender 5.3 reads the ParticleField as a native splat object (time samples through a
        # Mesh Sequence Cache modifier); its UsdGeomPoints twin (for 5.0) would draw the same
        # particles again as plain points, so it is kept (velocities, material_id) but hidden.
        for obj in new:
            if obj.type == "POINTCLOUD" and not native.is_native_splat(obj) and obj.parent is not None:
                if any(native.is_native_splat(c) for c in obj.parent.children):
                    obj.hide_viewport = obj.hide_render = True
    return objs


def import_images(context, directory):
    groups = {}
    for ext in (".png", ".exr"):
        groups.update(_sequences(directory, ext))
    groups = {k: v for k, v in groups.items() if len(v) > 1}
    picked = _pick(groups, "frame_")
    if not picked:
        return None
    files = picked[1]
    image = bpy.data.images.load(files[0][1], check_existing=True)
    image.source = "SEQUENCE"
    scene = context.scene
    cam = scene.camera
    if cam is not None and cam.type == "CAMERA":
        cam.data.show_background_images = True
        bg = next((b for b in cam.data.background_images if b.image == image), None) or cam.data.background_images.new()
        bg.image = image
        bg.image_user.frame_duration = len(files)
        bg.image_user.frame_start = scene.frame_start
        bg.image_user.frame_offset = files[0][0] - 1
        bg.image_user.use_auto_refresh = True
        return image
    editor = scene.sequence_editor or scene.sequence_editor_create()
    # `strips` since 4.4 (an empty collection is falsy, so no `or`); `sequences` is gone in 5.3.
    strips = editor.strips if hasattr(editor, "strips") else editor.sequences
    strip = strips.new_image(name=image.name, filepath=files[0][1], channel=1, frame_start=scene.frame_start)
    for _, path in files[1:]:
        strip.elements.append(os.path.basename(path))
    return image


def import_cache(context, directory, sequence="AUTO"):
    """Imports everything the bake folder holds (`sequence`: which splat frames, "AUTO" | "PLY" |
    "SPZ" | "SPLAT4D"). Returns a summary dict."""
    directory = os.path.abspath(bpy.path.abspath(directory))
    if not os.path.isdir(directory):
        raise FileNotFoundError(f"{directory}: no such bake folder")
    scene = context.scene
    coll = _collection(scene, f"splatbake {os.path.basename(os.path.normpath(directory))}")
    try:
        splats, n, kind = import_splat_sequence(context, directory, coll, sequence)
        volumes = import_vdb_sequences(context, directory, coll)
        usd = import_usd(context, directory, coll)
        image = import_images(context, directory)
    except Exception:
        if not coll.objects and not coll.children:  # a refused import leaves nothing behind
            bpy.data.collections.remove(coll)
        raise
    if not (splats or volumes or usd or image):
        raise FileNotFoundError(f"{directory}: no PLY, SPZ, splat4d, VDB, USD or image sequence found")
    frames = n or max((v.data.frame_duration for v in volumes), default=0)
    fps = _bake_fps(directory)
    if fps:
        scene.render.fps = max(1, round(fps))
        scene.render.fps_base = scene.render.fps / fps
    if frames:
        scene.frame_end = scene.frame_start + frames - 1
    # Handlers change mesh data; locking the interface keeps renders from racing them.
    scene.render.use_lock_interface = True
    return {"splats": splats, "frames": frames, "sequence": kind, "volumes": volumes, "usd": usd, "image": image}


class SPLATBAKE_OT_import_cache(bpy.types.Operator):
    """Import a splatbake bake folder: PLY or SPZ sequence, VDB volumes, USD points, relit images"""

    bl_idname = "splatbake.import_cache"
    bl_label = "Import splatbake cache"
    bl_options = {"REGISTER", "UNDO"}

    directory: bpy.props.StringProperty(name="Bake folder", subtype="DIR_PATH")
    sequence: bpy.props.EnumProperty(
        name="Splat frames",
        items=[
            ("AUTO", "Automatic", "PLY frames when the bake wrote them, else SPZ frames"),
            ("PLY", "PLY", "The full-precision PLY frames (ply/)"),
            ("SPZ", "SPZ", "The compact SPZ frames (spz/)"),
            ("SPLAT4D", "splat4d", "The whole-bake 4D cache (bake.splat4d)"),
        ],
        default="AUTO",
    )

    def invoke(self, context, event):
        if not self.directory:
            context.window_manager.fileselect_add(self)
            return {"RUNNING_MODAL"}
        return self.execute(context)

    def execute(self, context):
        try:
            r = import_cache(context, self.directory, self.sequence)
        except (FileNotFoundError, ply.PlyError, spz.SpzError, splat4d.Splat4dError, native.SplatError, OSError, RuntimeError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        parts = []
        if r["splats"]:
            parts.append(f"{r['frames']} {r['sequence']} frames")
        if r["volumes"]:
            parts.append(f"{len(r['volumes'])} volume sequence(s)")
        if r["usd"]:
            parts.append(f"{len(r['usd'])} USD object(s)")
        if r["image"]:
            parts.append("relit images")
        self.report({"INFO"}, "Imported " + ", ".join(parts))
        return {"FINISHED"}


class SPLATBAKE_OT_import_splat(bpy.types.Operator):
    """Import a Gaussian-splat PLY with Blender's PLY importer (5.3+: a native splat object; 5.0-5.2:
    a mesh keeping every property as an attribute, shown as splats) and mark it as a source"""

    bl_idname = "splatbake.import_splat"
    bl_label = "Import splat PLY"
    bl_options = {"REGISTER", "UNDO"}

    filepath: bpy.props.StringProperty(name="Splat PLY", subtype="FILE_PATH")
    filter_glob: bpy.props.StringProperty(default="*.ply", options={"HIDDEN"})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        path = bpy.path.abspath(self.filepath)
        if not os.path.isfile(path):
            self.report({"ERROR"}, f"{path}: no such file")
            return {"CANCELLED"}
        before = set(bpy.data.objects)
        result = bpy.ops.wm.ply_import(filepath=path)
        new = [o for o in set(bpy.data.objects) - before if o.type in ("MESH", "POINTCLOUD")]
        if result != {"FINISHED"} or not new:
            self.report({"ERROR"}, f"{path}: Blender's PLY importer read nothing")
            return {"CANCELLED"}
        obj = new[0]
        if native.available() and not native.is_native_splat(obj):
            self.report({"ERROR"}, f"{path}: not a Gaussian-splat PLY (Blender imported it as {obj.type.lower()})")
            return {"CANCELLED"}
        st = obj.splatbake
        st.role = "SOURCE"
        st.source_kind = "SPLAT"
        st.splat_path = path
        if obj.type == "MESH":
            display.add_splat_display(obj)
        count = len(obj.data.points) if obj.type == "POINTCLOUD" else len(obj.data.vertices)
        self.report({"INFO"}, f"Imported {count} splats from {path}")
        return {"FINISHED"}


class SPLATBAKE_OT_relit_background(bpy.types.Operator):
    """Show the bake's relit image sequence behind the active camera (a sequencer strip without one)"""

    bl_idname = "splatbake.relit_background"
    bl_label = "Relit images as camera background"
    bl_options = {"REGISTER", "UNDO"}

    directory: bpy.props.StringProperty(name="Bake folder", subtype="DIR_PATH")

    def execute(self, context):
        directory = os.path.abspath(bpy.path.abspath(self.directory))
        if not os.path.isdir(directory):
            self.report({"ERROR"}, f"{directory}: no such bake folder")
            return {"CANCELLED"}
        image = import_images(context, directory)
        if image is None:
            self.report({"ERROR"}, f"{directory}: no relit image sequence (bake with Images on)")
            return {"CANCELLED"}
        self.report({"INFO"}, f"Background: {image.filepath}")
        return {"FINISHED"}


classes = (SPLATBAKE_OT_import_cache, SPLATBAKE_OT_import_splat, SPLATBAKE_OT_relit_background)


def register_handlers():
    if on_frame_change not in bpy.app.handlers.frame_change_pre:
        bpy.app.handlers.frame_change_pre.append(on_frame_change)


def unregister_handlers():
    if on_frame_change in bpy.app.handlers.frame_change_pre:
        bpy.app.handlers.frame_change_pre.remove(on_frame_change)
