"""`splatbake.export_scene`: the Blender scene as a splatbake scene TOML (schema:
`src/scene/schema.rs`, docs/scene.md).

Choices, so the artist is asked nothing:
- Mesh sources go to `meshes/<object>.glb` beside the scene file through Blender's glTF exporter
  (world transform baked into the glTF node, Y-up as glTF requires, modifiers applied, materials
  kept so per-part materials can select by glTF material name); their scene transform is identity.
- Built-in shapes (box, sphere, cylinder) are sized from the object's dimensions; splat PLYs keep
  their file and get the object's transform.
- Native splat objects (Blender 5.3+: imported, edited, duplicated) are written from their current
  attributes to `splats/<object>.ply` beside the scene file with the world transform applied
  (positions, covariances, every SH band rotated; `native.py`); their scene transform is identity.
- Colliders are what the artist made (colliders.py): mesh colliders as OBJ (a rigid path with
  rotation, or a per-frame sequence when the mesh deforms), oriented boxes and blades; moving
  ones get a `path` sampled at every frame of the scene's range.
- Presets are scaled to each object's height (presets.py), painted parts and pins go out as
  glTF weight attributes, and an animated source's velocity and spin are its animation's
  derivative at the first frame (motion.py).
- Frames and fps come from the scene's frame range and render fps (the first frame is the initial
  state, cache frame 0; `frames` = last - first), gravity from the scene.
"""

import math
import os
import subprocess
import tempfile

import bpy
from mathutils import Matrix, Vector

from . import colliders, motion, native, prefs, presets, toml_writer


class ExportError(Exception):
    """A scene the baker cannot take; the message names the object and the setting."""


def scene_fps(scene):
    return scene.render.fps / scene.render.fps_base


def _vec(v):
    return [round(float(x), 7) for x in v]


def material_entry(settings, custom_name, height=0.0, follow_size=False):
    """(name, [[materials]] entry) for a preset at the object's height (its E scaled with the
    height when `follow_size`, presets.py), or the hand-set parameters."""
    if settings.preset != "custom":
        entry = presets.at_size(settings.preset, height, follow_size)
        name = settings.preset
        if follow_size and height > 0.0:
            name = f"{settings.preset}_{height:.3g}m"
        return name, dict({"name": name}, **entry)
    entry = {
        "name": custom_name,
        "model": settings.model,
        "E": float(settings.youngs_modulus),
        "nu": float(settings.poisson),
        "rho": float(settings.density),
    }
    if settings.model == "nacc":
        entry.update(
            alpha0=float(settings.alpha0),
            beta=float(settings.beta),
            xi=float(settings.xi),
            M=float(settings.critical_slope),
        )
    return custom_name, entry


def world_bounds(obj, depsgraph=None):
    """Axis-aligned world bounds (min, max) of the evaluated object."""
    ob = obj.evaluated_get(depsgraph) if depsgraph else obj
    corners = [ob.matrix_world @ Vector(c) for c in ob.bound_box]
    lo = Vector((min(c[i] for c in corners) for i in range(3)))
    hi = Vector((max(c[i] for c in corners) for i in range(3)))
    return lo, hi


def _local_center(obj):
    corners = [Vector(c) for c in obj.bound_box]
    return sum(corners, Vector()) / 8.0


def _transform(obj, scale=None):
    loc, rot, sca = obj.matrix_world.decompose()
    euler = rot.to_euler("XYZ")
    if scale is None:
        scale = (sca.x * sca.y * sca.z) ** (1.0 / 3.0) if min(sca) > 0 else 1.0
    t = {"translate": _vec(loc), "rotate_deg": _vec(math.degrees(a) for a in euler), "scale": float(scale)}
    return t


def _is_uniform(obj):
    s = obj.matrix_world.to_scale()
    return max(s) - min(s) <= 1e-4 * max(abs(max(s)), 1e-12)


def _object_color(obj):
    for slot in obj.material_slots:
        if slot.material:
            return _vec(slot.material.diffuse_color[:3])
    return _vec(obj.color[:3])


def _rel(path, base_dir):
    """Relative to the scene file when the file is beside or below it (the folder moves as one),
    absolute otherwise."""
    path = os.path.abspath(bpy.path.abspath(path))
    try:
        rel = os.path.relpath(path, base_dir)
    except ValueError:  # another drive on Windows
        rel = path
    if rel.startswith(".."):
        rel = path
    return rel.replace(os.sep, "/")


def _safe_name(name):
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def weight_attribute_name(name):
    """The glTF custom vertex attribute a painted vertex group or point attribute goes out as
    (`_SPLATBAKE_<NAME>`; the exporter writes `_`-prefixed point attributes, docs/scene.md)."""
    return "_SPLATBAKE_" + "".join(c if c.isalnum() else "_" for c in name).upper()


def _weights(obj, kind, name):
    """Per-vertex weights (0 where a vertex is not in the group) of a vertex group or a float
    point attribute of the object's mesh; an ExportError naming both when there is none."""
    mesh = obj.data
    if kind == "VERTEX_GROUP":
        group = obj.vertex_groups.get(name)
        if group is None:
            have = ", ".join(g.name for g in obj.vertex_groups) or "none"
            raise ExportError(f"{obj.name}: no vertex group {name!r} to paint or pin with (it has: {have})")
        out = [0.0] * len(mesh.vertices)
        for v in mesh.vertices:
            for g in v.groups:
                if g.group == group.index:
                    out[v.index] = g.weight
        return out
    attr = mesh.attributes.get(name)
    if attr is None or attr.domain != "POINT" or attr.data_type not in ("FLOAT", "INT", "BOOLEAN", "INT8"):
        have = ", ".join(a.name for a in mesh.attributes if a.domain == "POINT" and not a.name.startswith(".")) or "none"
        raise ExportError(f"{obj.name}: no numeric point attribute {name!r} to paint with (point attributes: {have})")
    return [float(d.value) for d in attr.data]


def export_glb(context, obj, path, weights=None):
    """Writes one object to a GLB with Blender's glTF exporter (selection-only). `weights`
    ({attribute: per-vertex values}) are added to the mesh as float point attributes for the
    export (the exporter carries them through modifiers) and removed afterwards."""
    view_layer = context.view_layer
    previous = [o for o in view_layer.objects if o.select_get()]
    previous_active = view_layer.objects.active
    added = []
    try:
        for name, values in (weights or {}).items():
            if obj.data.attributes.get(name) is not None:
                continue  # the artist's own attribute of that name already goes out
            attr = obj.data.attributes.new(name, "FLOAT", "POINT")
            added.append(name)
            attr.data.foreach_set("value", values)
        for o in previous:
            o.select_set(False)
        obj.select_set(True)
        view_layer.objects.active = obj
        bpy.ops.export_scene.gltf(
            filepath=path,
            export_format="GLB",
            use_selection=True,
            export_apply=True,
            export_attributes=bool(weights),
            export_yup=True,
            export_animations=False,
            export_cameras=False,
            export_lights=False,
        )
    finally:
        for name in added:
            attr = obj.data.attributes.get(name)
            if attr is not None:
                obj.data.attributes.remove(attr)
        obj.select_set(False)
        for o in previous:
            o.select_set(True)
        view_layer.objects.active = previous_active


# Blender's Z-up world into the PLY frame that `splatbake convert` turns into the Y-up (RUB) of SPZ
# and glTF: R_x(+90°), (x, y, z) -> (x, -z, y). Blender 5.3's SPZ and glTF importers undo exactly
# this (Y-up -> Z-up) while its PLY importer takes PLY axes as they are, so every format
# re-imports in Blender where it was (checked for PLY and SPZ by the tests).
Y_UP = Matrix(((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, -1.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)))


def write_native_ply(context, objects, path, warnings, axes=None):
    """Native splat objects, world transforms (then `axes`) applied, as one 3DGS PLY; returns the
    splat count."""
    parts = []
    for obj in objects:
        matrix = obj.matrix_world if axes is None else axes @ obj.matrix_world
        try:
            parts.append(native.transformed_columns(native.evaluated_data(context, obj), matrix, warnings, obj.name))
        except native.SplatError as e:
            raise ExportError(str(e)) from None
    return native.write_ply(path, native.merge_columns(parts))


def export_splats(context, objects, path):
    """Writes native splat objects to `path`: PLY directly; SPZ and KHR_gaussian_splatting glTF
    through the splatbake binary's `convert` from a temporary PLY. Returns (count, warnings)."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".ply", ".spz", ".glb", ".gltf"):
        raise ExportError(f"{path}: unknown splat format {ext or '(none)'!r}; use .ply, .spz, .glb or .gltf")
    if not objects:
        raise ExportError("no native Gaussian-splat object is selected")
    warnings = []
    if ext == ".ply":
        return write_native_ply(context, objects, path, warnings), warnings
    try:
        binary = prefs.check_binary(context)
    except RuntimeError as e:
        raise ExportError(f"{path}: writing {ext} needs the splatbake binary, but {e}") from None
    with tempfile.TemporaryDirectory(prefix="splatbake-export-") as tmp:
        ply_path = os.path.join(tmp, "splats.ply")
        count = write_native_ply(context, objects, ply_path, warnings, axes=Y_UP)
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        run = subprocess.run([binary, "convert", ply_path, "-o", path], capture_output=True, text=True)
    if run.returncode != 0:
        raise ExportError(f"{path}: splatbake convert failed: {run.stderr.strip() or run.stdout.strip()}")
    warnings += [line.strip() for line in run.stderr.splitlines() if "warning" in line.lower()]
    return count, warnings


def height_along_gravity(obj, gravity, depsgraph=None):
    """The object's world extent along gravity (m): the h of ρ g h / E. Along -Z without gravity."""
    g = Vector(gravity)
    down = g.normalized() if g.length > 0 else Vector((0.0, 0.0, -1.0))
    ob = obj.evaluated_get(depsgraph) if depsgraph else obj
    heights = [(ob.matrix_world @ Vector(c)).dot(down) for c in ob.bound_box]
    return float(max(heights) - min(heights))


def mesh_shape_warning(obj, depsgraph=None):
    """A sentence when a mesh source cannot be filled: flat (a plane) or open (boundary edges);
    None for a closed mesh. It would bake as a sheet of surface splats."""
    ob = obj.evaluated_get(depsgraph) if depsgraph else obj
    mesh = ob.to_mesh()
    try:
        if len(mesh.polygons) == 0:
            return f"{obj.name}: a mesh source with no faces cannot be filled; it would bake as loose points"
        dims = sorted(ob.dimensions)
        if dims[0] <= 1e-4 * max(dims[2], 1e-12):
            return (
                f"{obj.name} is flat ({dims[0]:.3g} m thick): a flat mesh encloses no volume, so it cannot be "
                "filled and would bake as a zero-thickness sheet; give it thickness (Solidify) or use a shape"
            )
        uses = {}
        for poly in mesh.polygons:
            for key in poly.edge_keys:
                uses[key] = uses.get(key, 0) + 1
        open_edges = sum(1 for n in uses.values() if n == 1)
        # Signed volume by the divergence theorem: about zero for a sheet, however crumpled.
        mesh.calc_loop_triangles()
        volume = 0.0
        for tri in mesh.loop_triangles:
            a, b, c = (mesh.vertices[i].co for i in tri.vertices)
            volume += a.dot(b.cross(c)) / 6.0
        box = dims[0] * dims[1] * dims[2]
        # A few holes (Suzanne's eyes) still fill; a mostly open sheet or a shell with no inside does not.
        if open_edges and (open_edges > 0.05 * len(uses) or abs(volume) < 1e-3 * box):
            return (
                f"{obj.name} is an open mesh ({open_edges} of {len(uses)} edges on a boundary): it encloses "
                "no clear inside, so it cannot be filled and would bake as a thin sheet; close it or Solidify it"
            )
    finally:
        ob.to_mesh_clear()
    return None


def _warn_slump(obj, name, mat, height, gravity, warnings):
    g = Vector(gravity).length
    w = presets.slump_warning(obj.name, name, mat, height, g)
    if w and w not in warnings:
        warnings.append(w)


def _motion_fields(scene, obj, entry):
    """`velocity` and `angular_velocity`: the animation's derivative at the first frame when the
    object is animated (motion.py), else the values set in the panel."""
    st = obj.splatbake
    measured = motion.start_velocity(scene, obj, _local_center(obj), scene_fps(scene))
    if measured is not None:
        velocity, omega = measured
        if velocity.length > 1e-7:
            entry["velocity"] = _vec(velocity)
        if omega.length > 1e-7:
            entry["angular_velocity"] = _vec(omega)
        return
    if any(st.velocity):
        entry["velocity"] = _vec(st.velocity)
    if any(st.angular_velocity):
        entry["angular_velocity"] = _vec(st.angular_velocity)


def _source_entry(context, obj, scene_dir, materials, warnings, gravity):
    st = obj.splatbake
    follow = context.scene.splatbake.presets_follow_size
    height = height_along_gravity(obj, gravity, context.evaluated_depsgraph_get())
    mat_name, mat = material_entry(st, f"{obj.name}_material", height, follow)
    materials.setdefault(mat_name, mat)
    _warn_slump(obj, mat_name, mat, height, gravity, warnings)
    entry = {"name": obj.name}
    kind = st.source_kind
    if native.is_native_splat(obj):
        rel = f"splats/{_safe_name(obj.name)}.ply"
        write_native_ply(context, [obj], os.path.join(scene_dir, rel), warnings)
        entry["source"] = rel
        kind = "SPLAT"
    elif kind == "MESH":
        if obj.type != "MESH":
            raise ExportError(f"{obj.name}: source 'Mesh (GLB)' needs a mesh object, not {obj.type.lower()}")
        shape = mesh_shape_warning(obj, context.evaluated_depsgraph_get()) if st.fill else None
        if shape:
            warnings.append(shape)
        rel = f"meshes/{_safe_name(obj.name)}.glb"
        os.makedirs(os.path.join(scene_dir, "meshes"), exist_ok=True)
        export_glb(context, obj, os.path.join(scene_dir, rel), _painted_weights(obj))
        entry["source"] = rel
    elif kind == "SPLAT":
        if not st.splat_path:
            raise ExportError(f"{obj.name}: source 'Splat PLY' has no splat file (import it with splatbake > Import splat)")
        entry["source"] = _rel(st.splat_path, scene_dir)
        if not _is_uniform(obj):
            warnings.append(f"{obj.name}: non-uniform scale written as its geometric mean (the scene scale is uniform)")
        entry["transform"] = _transform(obj)
    else:
        dims = obj.dimensions
        if min(dims) <= 0.0:
            raise ExportError(f"{obj.name}: a {kind.lower()} shape needs non-zero dimensions, got {tuple(dims)}")
        if kind == "BOX":
            entry["shape"] = {"kind": "box", "size": _vec(dims)}
        elif kind == "SPHERE":
            entry["shape"] = {"kind": "sphere", "radius": float(max(dims)) / 2.0}
        else:
            entry["shape"] = {"kind": "cylinder", "radius": float(max(dims[0], dims[1])) / 2.0, "height": float(dims[2])}
        entry["color"] = _object_color(obj)
        t = _transform(obj, scale=1.0)
        t["translate"] = _vec(obj.matrix_world @ _local_center(obj))
        entry["transform"] = t
    entry["material"] = mat_name
    _motion_fields(context.scene, obj, entry)
    if kind in ("MESH", "SPLAT") and st.fill:
        entry["fill"] = True
    segments = []
    for i, part in enumerate(st.parts):
        pname, pmat = material_entry(part, f"{obj.name}_part{i}", height, follow)
        materials.setdefault(pname, pmat)
        _warn_slump(obj, pname, pmat, height, gravity, warnings)
        if part.kind == "MATERIAL_SLOT":
            if kind != "MESH":
                raise ExportError(f"{obj.name}: part {i} selects a material slot, which only mesh sources have")
            if not part.slot_material:
                raise ExportError(f"{obj.name}: part {i} names no Blender material")
            segments.append({"by": "gltf_material", "material": pname, "name": part.slot_material})
        elif part.kind == "DEPTH":
            segments.append({"by": "depth", "material": pname, "max_depth": float(part.depth)})
        elif part.kind in ("VERTEX_GROUP", "ATTRIBUTE"):
            if kind != "MESH":
                raise ExportError(f"{obj.name}: part {i} is painted, which only mesh sources (Mesh (GLB)) carry")
            segments.append(
                {
                    "by": "weight",
                    "material": pname,
                    "attribute": weight_attribute_name(_painted_source(obj, i, part)),
                    "threshold": float(part.threshold),
                }
            )
        else:
            region = part.region
            if region is None:
                raise ExportError(f"{obj.name}: part {i} ('inside object') has no region object")
            lo, hi = world_bounds(region)
            if region.type == "EMPTY" and region.empty_display_type == "SPHERE":
                radius = region.empty_display_size * max(region.matrix_world.to_scale())
                segments.append(
                    {"by": "sphere", "material": pname, "center": _vec(region.matrix_world.translation), "radius": radius}
                )
            else:
                segments.append({"by": "box", "material": pname, "min": _vec(lo), "max": _vec(hi)})
    if segments:
        entry["segments"] = segments
    pins = _pin_entries(context.scene, obj, kind)
    if pins:
        entry["pins"] = pins
    return entry


def _painted_source(obj, i, part):
    name = part.vertex_group if part.kind == "VERTEX_GROUP" else part.attribute
    if not name:
        what = "vertex group" if part.kind == "VERTEX_GROUP" else "point attribute"
        raise ExportError(f"{obj.name}: part {i} is painted but names no {what}")
    return name


def _painted_weights(obj):
    """{glTF attribute: per-vertex weights} for every painted part and pin of a mesh source."""
    out = {}
    st = obj.splatbake
    for i, part in enumerate(st.parts):
        if part.kind in ("VERTEX_GROUP", "ATTRIBUTE"):
            name = _painted_source(obj, i, part)
            out[weight_attribute_name(name)] = _weights(obj, part.kind, name)
    for i, pin in enumerate(st.pins):
        if not pin.vertex_group:
            raise ExportError(f"{obj.name}: pin {i} names no vertex group")
        out[weight_attribute_name(pin.vertex_group)] = _weights(obj, "VERTEX_GROUP", pin.vertex_group)
    return out


def _pin_entries(scene, obj, kind):
    """[[objects.pins]]: each pinned vertex group follows the object's origin pose, sampled at every
    frame (rows [t, x, y, z, qw, qx, qy, qz]; none when the object does not move: held still)."""
    st = obj.splatbake
    if not len(st.pins):
        return []
    if kind != "MESH":
        raise ExportError(f"{obj.name}: pinned vertex groups need a mesh source (Mesh (GLB))")
    rows = motion.origin_rows(scene, obj, scene_fps(scene))
    pins = []
    for pin in st.pins:
        entry = {"select": {"by": "weight", "attribute": weight_attribute_name(pin.vertex_group), "threshold": float(pin.threshold)}}
        if rows:
            entry["path"] = {"keyframes": rows}
        pins.append(entry)
    return pins


def _lights(scene):
    lights = []
    for obj in sorted(scene.objects, key=lambda o: o.name):
        if obj.type != "LIGHT" or obj.hide_render:
            continue
        light = obj.data
        mw = obj.matrix_world
        forward = (mw.to_3x3() @ Vector((0.0, 0.0, -1.0))).normalized()
        common = {"color": _vec(light.color), "shadows": bool(getattr(light, "use_shadow", True))}
        if light.type == "SUN":
            lights.append(dict({"kind": "directional", "direction": _vec(forward), "intensity": float(light.energy)}, **common))
            continue
        # Radiant intensity (W/sr) of a point source of this power: eq. 12 divides by r² itself.
        intensity = float(light.energy) / (4.0 * math.pi)
        if light.type == "SPOT":
            lights.append(
                dict(
                    {
                        "kind": "spot",
                        "position": _vec(mw.translation),
                        "direction": _vec(forward),
                        "cone_deg": math.degrees(light.spot_size),
                        "intensity": intensity,
                    },
                    **common,
                )
            )
        else:  # point, and area lights approximated as points
            lights.append(dict({"kind": "point", "position": _vec(mw.translation), "intensity": intensity}, **common))
    return lights


def _ambient(scene):
    world = scene.world
    if world is None:
        return None
    # 5.0 worlds always use nodes (use_nodes is deprecated there).
    if world.node_tree and (bpy.app.version >= (5, 0, 0) or world.use_nodes):
        for node in world.node_tree.nodes:
            if node.type == "BACKGROUND":
                c = node.inputs["Color"].default_value
                s = node.inputs["Strength"].default_value
                return _vec([c[0] * s, c[1] * s, c[2] * s])
    return _vec(world.color)


def _camera(scene):
    cam_obj = scene.camera
    if cam_obj is None:
        return None
    cam = cam_obj.data
    r = scene.render
    width = max(1, int(r.resolution_x * r.resolution_percentage / 100))
    height = max(1, int(r.resolution_y * r.resolution_percentage / 100))
    mw = cam_obj.matrix_world
    pos = mw.translation
    rot = mw.to_3x3().normalized()
    forward = rot @ Vector((0.0, 0.0, -1.0))
    up = rot @ Vector((0.0, 1.0, 0.0))
    entry = {
        "position": _vec(pos),
        "look_at": _vec(pos + forward),
        "up": _vec(up),
        "width": width,
        "height": height,
    }
    aspect = (width * r.pixel_aspect_x) / (height * r.pixel_aspect_y)
    horizontal_fit = cam.sensor_fit == "HORIZONTAL" or (cam.sensor_fit == "AUTO" and aspect >= 1.0)
    if cam.type == "ORTHO":
        entry["projection"] = "orthographic"
        entry["ortho_height"] = float(cam.ortho_scale / aspect if horizontal_fit else cam.ortho_scale)
    else:
        sensor = cam.sensor_width if cam.sensor_fit != "VERTICAL" else cam.sensor_height
        half = math.atan(sensor / (2.0 * cam.lens))
        vertical_half = math.atan(math.tan(half) / aspect) if horizontal_fit else half
        entry["fov_deg"] = math.degrees(2.0 * vertical_half)
    return entry


# What the last export measured, for scripts and tests: {"collider_triangles": {name: count}}.
LAST_EXPORT = {}


def build_scene(context, scene_dir):
    """The scene as a dict ready for TOML, plus warnings. Writes mesh GLBs and collider OBJs into
    `scene_dir`. Everything is taken at the scene's first frame (the bake's initial state); the
    current frame is restored afterwards."""
    scene = context.scene
    current = scene.frame_current, scene.frame_subframe
    try:
        scene.frame_set(scene.frame_start)
        return _build_scene_at_start(context, scene_dir)
    finally:
        scene.frame_set(current[0], subframe=current[1])


def _build_scene_at_start(context, scene_dir):
    scene = context.scene
    st = scene.splatbake
    warnings = []
    # The baker writes the initial state as cache frame 0 and then `frames` simulated frames, so
    # the scene's first frame shows the initial state and its last frame the last simulated one.
    frames = scene.frame_end - scene.frame_start
    if frames < 1:
        raise ExportError(f"frame range {scene.frame_start}..{scene.frame_end} needs at least two frames")
    if st.use_scene_gravity:
        gravity = _vec(scene.gravity) if scene.use_gravity else [0.0, 0.0, 0.0]
    else:
        gravity = [0.0, 0.0, -9.81]
    simulation = {"backend": st.backend}
    if not st.auto_dx:
        simulation["dx"] = float(st.dx)
    simulation.update(
        gravity=gravity,
        fps=float(scene_fps(scene)),
        frames=int(frames),
        cfl=float(st.cfl),
        particles_per_cell=int(st.particles_per_cell),
    )
    objects = sorted(scene.objects, key=lambda o: o.name)
    sources = [o for o in objects if o.splatbake.role == "SOURCE"]
    collider_objects = [o for o in objects if o.splatbake.role == "COLLIDER"]
    if not sources:
        raise ExportError("no object is marked as a source (splatbake panel > Role: Source)")
    materials = {}
    object_entries = [_source_entry(context, o, scene_dir, materials, warnings, gravity) for o in sources]
    doc = {}
    doc["simulation"] = simulation
    lights = _lights(scene) if st.use_lights else []
    if lights:
        ambient = _ambient(scene)
        if ambient is not None:
            doc["ambient"] = ambient
    camera = _camera(scene) if st.use_camera else None
    if camera:
        doc["camera"] = camera
    doc["materials"] = list(materials.values())
    doc["objects"] = object_entries
    try:
        collider_entries, triangles = colliders.collider_entries(scene, collider_objects, scene_dir, scene_fps(scene))
    except colliders.ColliderError as e:
        raise ExportError(str(e)) from None
    LAST_EXPORT.clear()
    LAST_EXPORT["collider_triangles"] = triangles
    if collider_entries:
        doc["colliders"] = collider_entries
    if lights:
        doc["lights"] = lights
    formats = [
        name
        for name, on in (
            ("ply", st.out_ply),
            ("spz", st.out_spz),
            ("sog", st.out_sog),
            ("mcap", st.out_mcap),
            ("vdb", st.out_vdb),
            ("usd", st.out_usd),
            ("png", st.out_png),
        )
        if on
    ]
    doc["output"] = {"formats": formats or ["ply"]}
    return doc, warnings


UNSAVED_MESSAGE = (
    "save the .blend file or set an absolute 'Bake folder' (3D view sidebar > splatbake > Bake): "
    "the bake folder {folder!r} is relative to the .blend file, and this one is unsaved"
)


def bake_dir(context):
    return bpy.path.abspath(context.scene.splatbake.output_dir)


def check_bake_dir(context):
    """The bake folder as an absolute path; a RuntimeError when it is relative to the .blend file
    (`//...`) and the file is unsaved (it would resolve to whatever the working directory is)."""
    folder = context.scene.splatbake.output_dir
    if folder.startswith("//") and not bpy.data.filepath:
        raise RuntimeError(UNSAVED_MESSAGE.format(folder=folder))
    return bake_dir(context)


def scene_path(context):
    return os.path.join(bake_dir(context), context.scene.splatbake.scene_name)


def write_scene(context, path=None):
    """Writes the scene TOML atomically (temp file, then rename). Returns (path, warnings)."""
    path = path or scene_path(context)
    scene_dir = os.path.dirname(os.path.abspath(path))
    os.makedirs(scene_dir, exist_ok=True)
    doc, warnings = build_scene(context, scene_dir)
    text = "# Written by the splatbake Blender add-on from '%s'.\n" % (bpy.data.filepath or "an unsaved file")
    text += toml_writer.dumps(doc)
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)
    return path, warnings


class SPLATBAKE_OT_export_scene(bpy.types.Operator):
    """Write the splatbake scene file (and mesh GLBs) into the bake folder"""

    bl_idname = "splatbake.export_scene"
    bl_label = "Export splatbake scene"
    bl_options = {"REGISTER"}

    filepath: bpy.props.StringProperty(name="Scene file", subtype="FILE_PATH", default="")

    def execute(self, context):
        try:
            if not self.filepath:
                check_bake_dir(context)
            path, warnings = write_scene(context, bpy.path.abspath(self.filepath) if self.filepath else None)
        except (ExportError, OSError, RuntimeError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        for w in warnings:
            self.report({"WARNING"}, w)
        self.report({"INFO"}, f"Wrote {path}")
        return {"FINISHED"}


class SPLATBAKE_OT_export_splats(bpy.types.Operator):
    """Write the selected native Gaussian-splat objects (world transforms applied) to a PLY, SPZ or
    KHR_gaussian_splatting glTF file"""

    bl_idname = "splatbake.export_splats"
    bl_label = "Export Gaussian splats"
    bl_options = {"REGISTER"}

    filepath: bpy.props.StringProperty(name="File", subtype="FILE_PATH", default="")
    filter_glob: bpy.props.StringProperty(default="*.ply;*.spz;*.glb;*.gltf", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return any(native.is_native_splat(o) for o in context.selected_objects)

    def invoke(self, context, event):
        if not self.filepath:
            self.filepath = "splats.ply"
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        objects = sorted((o for o in context.selected_objects if native.is_native_splat(o)), key=lambda o: o.name)
        path = bpy.path.abspath(self.filepath)
        try:
            count, warnings = export_splats(context, objects, path)
        except (ExportError, OSError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        for w in warnings:
            self.report({"WARNING"}, w)
        self.report({"INFO"}, f"Wrote {count} splats from {len(objects)} object(s) to {path}")
        return {"FINISHED"}


classes = (SPLATBAKE_OT_export_scene, SPLATBAKE_OT_export_splats)
