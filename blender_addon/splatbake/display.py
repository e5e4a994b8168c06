"""The Geometry Nodes setup that shows splats as ellipsoids: an icosphere instanced on every
point, rotated by the normalised quaternion `rot_0..3` (w, x, y, z), scaled by `exp(scale_i)`
times a size factor (in standard deviations), coloured by the SH DC term (0.5 + C0 * f_dc) and
made transparent by sigmoid(opacity). Colour and alpha are stored on the points as `splat_color`
and `splat_alpha`; instancing carries them to the instances, where the material's Attribute
nodes (Instancer type) read them."""

import bpy

GROUP_NAME = "splatbake splats"
MATERIAL_NAME = "splatbake splat"
SH_C0 = 0.28209479177387814


def _named(nodes, name, x, y, dtype="FLOAT"):
    n = nodes.new("GeometryNodeInputNamedAttribute")
    n.data_type = dtype
    n.inputs["Name"].default_value = name
    n.location = (x, y)
    return n.outputs["Attribute"]


def _math(nodes, links, op, a, b=None, x=0, y=0):
    n = nodes.new("ShaderNodeMath")
    n.operation = op
    n.location = (x, y)
    for i, v in enumerate((a, b)):
        if v is None:
            continue
        if isinstance(v, (int, float)):
            n.inputs[i].default_value = v
        else:
            links.new(v, n.inputs[i])
    return n.outputs[0]


def splat_material():
    mat = bpy.data.materials.get(MATERIAL_NAME)
    if mat is not None:
        return mat
    mat = bpy.data.materials.new(MATERIAL_NAME)
    if bpy.app.version < (5, 0, 0):  # 5.0 materials always use nodes (use_nodes is deprecated)
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    color = nodes.new("ShaderNodeAttribute")
    color.attribute_type = "INSTANCER"
    color.attribute_name = "splat_color"
    color.location = (-500, 200)
    alpha = nodes.new("ShaderNodeAttribute")
    alpha.attribute_type = "INSTANCER"
    alpha.attribute_name = "splat_alpha"
    alpha.location = (-500, -100)
    links.new(color.outputs["Color"], bsdf.inputs["Base Color"])
    links.new(alpha.outputs["Fac"], bsdf.inputs["Alpha"])
    # A little emission keeps splats readable without scene lights, as a capture looks.
    emission = bsdf.inputs.get("Emission Color")
    if emission is not None:
        links.new(color.outputs["Color"], emission)
        bsdf.inputs["Emission Strength"].default_value = 0.5
    bsdf.inputs["Roughness"].default_value = 0.8
    if hasattr(mat, "surface_render_method"):
        mat.surface_render_method = "BLENDED"
    return mat


def splat_node_group():
    group = bpy.data.node_groups.get(GROUP_NAME)
    if group is not None:
        return group
    group = bpy.data.node_groups.new(GROUP_NAME, "GeometryNodeTree")
    iface = group.interface
    iface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    size = iface.new_socket("Size (sigma)", in_out="INPUT", socket_type="NodeSocketFloat")
    size.default_value = 1.5
    size.min_value = 0.0
    detail = iface.new_socket("Detail", in_out="INPUT", socket_type="NodeSocketInt")
    detail.default_value = 1
    detail.min_value = 1
    detail.max_value = 4
    iface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    nodes, links = group.nodes, group.links
    gin = nodes.new("NodeGroupInput")
    gin.location = (-1400, 0)
    gout = nodes.new("NodeGroupOutput")
    gout.location = (900, 0)

    # Colour: 0.5 + C0 * f_dc.
    dc = nodes.new("ShaderNodeCombineXYZ")
    dc.location = (-1000, 500)
    for i in range(3):
        links.new(_named(nodes, f"f_dc_{i}", -1200, 600 - 120 * i), dc.inputs[i])
    rgb = nodes.new("ShaderNodeVectorMath")
    rgb.operation = "MULTIPLY_ADD"
    rgb.location = (-800, 500)
    links.new(dc.outputs[0], rgb.inputs[0])
    rgb.inputs[1].default_value = (SH_C0, SH_C0, SH_C0)
    rgb.inputs[2].default_value = (0.5, 0.5, 0.5)
    store_color = nodes.new("GeometryNodeStoreNamedAttribute")
    store_color.data_type = "FLOAT_COLOR"
    store_color.domain = "POINT"
    store_color.inputs["Name"].default_value = "splat_color"
    store_color.location = (-600, 100)
    links.new(gin.outputs["Geometry"], store_color.inputs["Geometry"])
    links.new(rgb.outputs[0], store_color.inputs["Value"])

    # Alpha: sigmoid(opacity) = 1 / (1 + exp(-opacity)).
    neg = _math(nodes, links, "MULTIPLY", _named(nodes, "opacity", -1200, 200), -1.0, -1000, 200)
    e = _math(nodes, links, "EXPONENT", neg, None, -850, 200)
    alpha = _math(nodes, links, "DIVIDE", 1.0, _math(nodes, links, "ADD", e, 1.0, -700, 200), -550, 250)
    store_alpha = nodes.new("GeometryNodeStoreNamedAttribute")
    store_alpha.data_type = "FLOAT"
    store_alpha.domain = "POINT"
    store_alpha.inputs["Name"].default_value = "splat_alpha"
    store_alpha.location = (-400, 100)
    links.new(store_color.outputs["Geometry"], store_alpha.inputs["Geometry"])
    links.new(alpha, store_alpha.inputs["Value"])

    # Rotation: normalise (w, x, y, z); captures store unnormalised quaternions.
    q = [_named(nodes, f"rot_{i}", -1200, -200 - 120 * i) for i in range(4)]
    sq = [_math(nodes, links, "MULTIPLY", c, c, -1000, -200 - 120 * i) for i, c in enumerate(q)]
    total = _math(nodes, links, "ADD", _math(nodes, links, "ADD", sq[0], sq[1], -850, -250), _math(nodes, links, "ADD", sq[2], sq[3], -850, -450), -700, -300)
    norm = _math(nodes, links, "MAXIMUM", _math(nodes, links, "SQRT", total, None, -600, -300), 1e-12, -500, -300)
    to_rot = nodes.new("FunctionNodeQuaternionToRotation")
    to_rot.location = (-250, -300)
    for i, c in enumerate(q):
        links.new(_math(nodes, links, "DIVIDE", c, norm, -400, -200 - 120 * i), to_rot.inputs[i])

    # Scale: exp(log sigma) * size.
    scale = nodes.new("ShaderNodeCombineXYZ")
    scale.location = (-250, -700)
    for i in range(3):
        s = _math(nodes, links, "EXPONENT", _named(nodes, f"scale_{i}", -1200, -700 - 120 * i), None, -1000, -700 - 120 * i)
        links.new(_math(nodes, links, "MULTIPLY", s, gin.outputs["Size (sigma)"], -800, -700 - 120 * i), scale.inputs[i])

    ico = nodes.new("GeometryNodeMeshIcoSphere")
    ico.location = (-250, -100)
    ico.inputs["Radius"].default_value = 1.0
    links.new(gin.outputs["Detail"], ico.inputs["Subdivisions"])
    smooth = nodes.new("GeometryNodeSetShadeSmooth")
    smooth.location = (-50, -100)
    links.new(ico.outputs["Mesh"], smooth.inputs["Geometry"])

    inst = nodes.new("GeometryNodeInstanceOnPoints")
    inst.location = (200, 0)
    links.new(store_alpha.outputs["Geometry"], inst.inputs["Points"])
    links.new(smooth.outputs["Geometry"], inst.inputs["Instance"])
    links.new(to_rot.outputs["Rotation"], inst.inputs["Rotation"])
    links.new(scale.outputs["Vector"], inst.inputs["Scale"])

    set_mat = nodes.new("GeometryNodeSetMaterial")
    set_mat.location = (500, 0)
    set_mat.inputs["Material"].default_value = splat_material()
    links.new(inst.outputs["Instances"], set_mat.inputs["Geometry"])
    links.new(set_mat.outputs["Geometry"], gout.inputs["Geometry"])
    return group


def add_splat_display(obj):
    """Adds (once) the splat display modifier to an object whose points carry splat attributes."""
    mod = obj.modifiers.get("splatbake splats")
    if mod is None:
        mod = obj.modifiers.new("splatbake splats", "NODES")
    mod.node_group = splat_node_group()
    if not obj.data.materials:
        obj.data.materials.append(splat_material())
    return mod
