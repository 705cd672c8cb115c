"""#19 point 1 and 2: material node graphs evaluated per pixel on both devices, each
against a Cycles render of the same scene (1 sample at pixel centres, Standard view,
scene-linear EXR).

Each graph feeds an Emission shader (strength 1), so a pixel's colour is the graph's
value at that pixel with no light model in between: the comparison is of the node
definitions themselves. A plane of 2 m seen from straight above by an orthographic
camera fills the 64 x 64 frame; its UV map is 0..1, a second one 0..2. Where a pattern
has an edge, a pixel may fall on either side of it: a pixel that differs from Cycles
must have a Cycles neighbour of another colour (boundaries within 1 px)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ext, node_material
from test_materials import both, lit_as_cycles, rgb_of

SIZE = 64


def _plane(bpy, material):
    scene = bpy.context.scene
    scene.world = None
    mesh = bpy.data.meshes.new("Plane")
    mesh.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
    for name, k in (("UVMap", 1.0), ("Twice", 2.0)):
        uv = mesh.uv_layers.new(name=name)
        for loop, (u, v) in zip(uv.data, ((0, 0), (1, 0), (1, 1), (0, 1)), strict=True):
            loop.uv = (u * k, v * k)
    colours = mesh.color_attributes.new("Paint", "BYTE_COLOR", "CORNER")
    for loop, rgba in zip(colours.data, ((1, 0, 0, 1), (0, 1, 0, 1), (0, 0, 1, 1), (1, 1, 1, 1)), strict=True):
        loop.color = rgba
    height = mesh.attributes.new("height", "FLOAT", "POINT")
    height.data.foreach_set("value", [0.0, 0.25, 1.0, 0.5])
    mesh.materials.append(material)
    obj = bpy.data.objects.new("Plane", mesh)
    obj.location = (0.3, -0.2, 0.0)  # object and world coordinates differ
    obj.rotation_euler = (0.0, 0.0, 0.4)
    scene.collection.objects.link(obj)
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 2.4
    cam.location = (0.3, -0.2, 5.0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    scene.render.resolution_x = scene.render.resolution_y = SIZE
    scene.render.resolution_percentage = 100
    bpy.context.view_layer.update()
    return obj


def _glow(tree, colour_socket):
    node = tree.nodes.new("ShaderNodeEmission")
    node.inputs["Strength"].default_value = 1.0
    tree.links.new(colour_socket, node.inputs["Color"])
    return node.outputs[0]


def _tex(tree, kind, vector=None, **inputs):
    node = tree.nodes.new(kind)
    for name, value in inputs.items():
        node.inputs[name.replace("_", " ")].default_value = value
    if vector is not None:
        tree.links.new(vector, node.inputs["Vector"])
    return node


def _coord(tree, name):
    return tree.nodes.new("ShaderNodeTexCoord").outputs[name]


def checker_uv(tree):
    return _tex(tree, "ShaderNodeTexChecker", _coord(tree, "UV"), Scale=5.0,
                Color1=(0.9, 0.2, 0.1, 1), Color2=(0.1, 0.3, 0.8, 1)).outputs["Color"]


def checker_generated(tree):  # the implicit vector: Generated
    return _tex(tree, "ShaderNodeTexChecker", Scale=3.0).outputs["Color"]


def brick_uv(tree):
    return _tex(tree, "ShaderNodeTexBrick", _coord(tree, "UV"), Scale=3.0, Bias=0.2).outputs["Color"]


def brick_squashed_object(tree):
    node = _tex(tree, "ShaderNodeTexBrick", _coord(tree, "Object"), Scale=2.0, Mortar_Smooth=0.0)
    node.offset, node.squash, node.squash_frequency = 0.3, 0.6, 3
    return node.outputs["Color"]


def gradient_mapped(tree):
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.inputs["Location"].default_value = (0.2, 0.1, 0.0)
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, 0.5)
    mapping.inputs["Scale"].default_value = (0.7, 1.3, 1.0)
    tree.links.new(_coord(tree, "Object"), mapping.inputs["Vector"])
    ramp = tree.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].color = (0.0, 0.2, 0.9, 1.0)
    ramp.color_ramp.elements.new(0.5).color = (1.0, 0.8, 0.0, 1.0)
    ramp.color_ramp.elements[-1].color = (0.9, 0.1, 0.1, 1.0)
    tree.links.new(_tex(tree, "ShaderNodeTexGradient", mapping.outputs[0]).outputs["Fac"], ramp.inputs["Fac"])
    return ramp.outputs["Color"]


def gradient_radial_constant_ramp(tree):
    node = _tex(tree, "ShaderNodeTexGradient", _coord(tree, "Object"))
    node.gradient_type = "RADIAL"
    ramp = tree.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.interpolation = "CONSTANT"
    ramp.color_ramp.elements.new(0.4).color = (0.2, 0.9, 0.3, 1.0)
    tree.links.new(node.outputs["Fac"], ramp.inputs["Fac"])
    return ramp.outputs["Color"]


def wave_rings(tree):
    node = _tex(tree, "ShaderNodeTexWave", _coord(tree, "Generated"), Scale=1.5, Distortion=0.0)
    node.wave_type, node.wave_profile = "RINGS", "TRI"
    return node.outputs["Color"]


def wave_bands(tree):
    return _tex(tree, "ShaderNodeTexWave", _coord(tree, "UV"), Scale=2.0, Distortion=0.0,
                Phase_Offset=0.7).outputs["Fac"]


def wave_distorted(tree):
    node = _tex(tree, "ShaderNodeTexWave", _coord(tree, "Object"), Scale=1.2, Distortion=3.0, Detail=2.5,
                Detail_Scale=1.5, Detail_Roughness=0.6)
    node.wave_profile = "SAW"
    return node.outputs["Fac"]


def colour_chain(tree):
    hsv = tree.nodes.new("ShaderNodeHueSaturation")
    hsv.inputs["Hue"].default_value = 0.3
    hsv.inputs["Saturation"].default_value = 1.4
    tree.links.new(checker_uv(tree), hsv.inputs["Color"])
    inv = tree.nodes.new("ShaderNodeInvert")
    inv.inputs["Fac"].default_value = 0.35
    tree.links.new(hsv.outputs[0], inv.inputs["Color"])
    bc = tree.nodes.new("ShaderNodeBrightContrast")
    bc.inputs["Bright"].default_value = 0.05
    bc.inputs["Contrast"].default_value = 0.3
    tree.links.new(inv.outputs[0], bc.inputs["Color"])
    return bc.outputs[0]


def hsl_round_trip(tree):
    """A UV gradient colour split into HSL, its hue shifted and lightness raised, and
    combined back from HSL (both directions of Cycles' HSL)."""
    colour = tree.nodes.new("ShaderNodeCombineXYZ")
    uv = tree.nodes.new("ShaderNodeSeparateXYZ")
    tree.links.new(_coord(tree, "UV"), uv.inputs[0])
    tree.links.new(uv.outputs["X"], colour.inputs["X"])
    tree.links.new(uv.outputs["Y"], colour.inputs["Y"])
    colour.inputs["Z"].default_value = 0.35
    split = tree.nodes.new("ShaderNodeSeparateColor")
    split.mode = "HSL"
    tree.links.new(colour.outputs[0], split.inputs[0])
    join = tree.nodes.new("ShaderNodeCombineColor")
    join.mode = "HSL"
    tree.links.new(_math(tree, "FRACT", _math(tree, "ADD", split.outputs[0], 0.25)), join.inputs[0])
    tree.links.new(split.outputs[1], join.inputs[1])
    tree.links.new(_math(tree, "MULTIPLY_ADD", split.outputs[2], 0.8, 0.15), join.inputs[2])
    return join.outputs[0]


def curves(tree):
    node = tree.nodes.new("ShaderNodeRGBCurve")
    points = node.mapping.curves[3].points
    points[0].location = (0.0, 0.1)
    points.new(0.4, 0.7)
    node.mapping.curves[0].points[1].location = (1.0, 0.6)
    node.mapping.update()
    tree.links.new(_tex(tree, "ShaderNodeTexGradient", _coord(tree, "UV")).outputs["Color"], node.inputs["Color"])
    return node.outputs[0]


def vector_curves(tree):
    """Each axis of the Generated vector through its own curve (inside the curves' clip
    range, -1 to 1: a point added, an end lowered, an end moved in), Factor 0.8."""
    node = tree.nodes.new("ShaderNodeVectorCurve")
    x, y, z = node.mapping.curves
    x.points.new(0.3, 0.8)
    y.points[1].location = (1.0, 0.5)
    z.points[0].location = (-0.2, 0.3)
    node.mapping.update()
    node.inputs[0].default_value = 0.8
    tree.links.new(_coord(tree, "Generated"), node.inputs["Vector"])
    return node.outputs[0]


def float_curve(tree):
    """The UV's u through a Float Curve with a bump (clipped extension), Factor 1."""
    node = tree.nodes.new("ShaderNodeFloatCurve")
    node.mapping.curves[0].points.new(0.5, 0.9)
    node.mapping.extend = "HORIZONTAL"
    node.mapping.update()
    split = tree.nodes.new("ShaderNodeSeparateXYZ")
    tree.links.new(_coord(tree, "UV"), split.inputs[0])
    tree.links.new(_math(tree, "MULTIPLY_ADD", split.outputs["X"], 1.4, -0.2), node.inputs["Value"])
    combine = tree.nodes.new("ShaderNodeCombineXYZ")
    tree.links.new(node.outputs[0], combine.inputs[0])
    tree.links.new(split.outputs["Y"], combine.inputs[1])
    return combine.outputs[0]


def maths(tree):
    sep = tree.nodes.new("ShaderNodeSeparateXYZ")
    tree.links.new(_coord(tree, "Object"), sep.inputs[0])
    sine = tree.nodes.new("ShaderNodeMath")
    sine.operation = "SINE"
    scaled = tree.nodes.new("ShaderNodeMath")
    scaled.operation = "MULTIPLY"
    scaled.inputs[1].default_value = 6.0
    tree.links.new(sep.outputs["X"], scaled.inputs[0])
    tree.links.new(scaled.outputs[0], sine.inputs[0])
    wrap = tree.nodes.new("ShaderNodeMath")
    wrap.operation = "PINGPONG"
    wrap.inputs[1].default_value = 0.3
    tree.links.new(sep.outputs["Y"], wrap.inputs[0])
    comb = tree.nodes.new("ShaderNodeCombineXYZ")
    tree.links.new(sine.outputs[0], comb.inputs["X"])
    tree.links.new(wrap.outputs[0], comb.inputs["Y"])
    vmath = tree.nodes.new("ShaderNodeVectorMath")
    vmath.operation = "ABSOLUTE"
    tree.links.new(comb.outputs[0], vmath.inputs[0])
    frac = tree.nodes.new("ShaderNodeVectorMath")
    frac.operation = "FRACTION"
    tree.links.new(_coord(tree, "Generated"), frac.inputs[0])
    add = tree.nodes.new("ShaderNodeVectorMath")
    add.operation = "SCALE"
    add.inputs["Scale"].default_value = 0.5
    tree.links.new(frac.outputs[0], add.inputs[0])
    mix = tree.nodes.new("ShaderNodeMix")
    mix.data_type = "VECTOR"
    mix.inputs["Factor"].default_value = 0.5
    tree.links.new(vmath.outputs[0], mix.inputs[4])
    tree.links.new(add.outputs[0], mix.inputs[5])
    return mix.outputs[1]


def more_maths(tree):
    """Smooth Minimum and Maximum of the object coordinates' x and y, and the Vector Math
    Refract, Faceforward, Power and Sign of the Generated vector, summed (each shows)."""
    sep = tree.nodes.new("ShaderNodeSeparateXYZ")
    tree.links.new(_coord(tree, "Object"), sep.inputs[0])
    smooth = tree.nodes.new("ShaderNodeCombineXYZ")
    tree.links.new(_math(tree, "SMOOTH_MIN", sep.outputs["X"], sep.outputs["Y"], 0.6), smooth.inputs["X"])
    tree.links.new(_math(tree, "SMOOTH_MAX", sep.outputs["X"], sep.outputs["Y"], 0.4), smooth.inputs["Y"])
    centred = tree.nodes.new("ShaderNodeVectorMath")
    centred.operation = "SUBTRACT"
    tree.links.new(_coord(tree, "Generated"), centred.inputs[0])
    centred.inputs[1].default_value = (0.5, 0.45, 0.6)
    total = smooth.outputs[0]
    for operation, b, c, scale in (("REFRACT", (0.2, 0.1, 1.0), None, 0.7),
                                   ("FACEFORWARD", (0.3, -0.2, 0.5), "centred", 1.0),
                                   ("POWER", (2.0, 0.5, 3.0), None, 1.0), ("SIGN", None, None, 1.0)):
        node = tree.nodes.new("ShaderNodeVectorMath")
        if operation not in {item.identifier for item in node.bl_rna.properties["operation"].enum_items}:
            tree.nodes.remove(node)
            continue  # (Power and Sign came after Blender 4.2)
        node.operation = operation
        tree.links.new(centred.outputs[0], node.inputs[0])
        if b is not None:
            node.inputs[1].default_value = b
        if c == "centred":
            tree.links.new(_coord(tree, "Generated"), node.inputs[2])
        if operation == "REFRACT":
            node.inputs["Scale"].default_value = scale  # (its IOR; hidden for the others)
        add = tree.nodes.new("ShaderNodeVectorMath")
        add.operation = "MULTIPLY_ADD"
        tree.links.new(node.outputs[0], add.inputs[0])
        add.inputs[1].default_value = (0.2, 0.2, 0.2)
        tree.links.new(total, add.inputs[2])
        total = add.outputs[0]
    return total


def attributes(tree):
    paint = tree.nodes.new("ShaderNodeVertexColor")
    paint.layer_name = "Paint"
    attr = tree.nodes.new("ShaderNodeAttribute")
    attr.attribute_name = "height"
    mix = tree.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.blend_type = "MULTIPLY"
    mix.inputs["Factor"].default_value = 1.0
    tree.links.new(paint.outputs["Color"], mix.inputs[6])
    tree.links.new(attr.outputs["Color"], mix.inputs[7])
    return mix.outputs[2]


def blends_and_uv_map(tree):
    uv = tree.nodes.new("ShaderNodeUVMap")
    uv.uv_map = "Twice"
    tex = _tex(tree, "ShaderNodeTexChecker", uv.outputs[0], Scale=2.0)
    out = tex.outputs["Color"]
    for blend, fac in (("SCREEN", 0.6), ("OVERLAY", 0.8), ("LINEAR_LIGHT", 0.3)):
        mix = tree.nodes.new("ShaderNodeMix")
        mix.data_type, mix.blend_type = "RGBA", blend
        mix.inputs["Factor"].default_value = fac
        mix.inputs[7].default_value = (0.2, 0.6, 0.4, 1.0)
        tree.links.new(out, mix.inputs[6])
        out = mix.outputs[2]
    return out


def image_closest_clip(tree):
    return _image(tree, "Closest", "CLIP")


def image_linear_mirror(tree):
    return _image(tree, "Linear", "MIRROR")


def image_cubic_repeat(tree):
    return _image(tree, "Cubic", "REPEAT")


def image_smart_extend(tree):
    return _image(tree, "Smart", "EXTEND")


def _image(tree, interpolation, extension):
    import bpy

    image = bpy.data.images.get("Tiles") or bpy.data.images.new("Tiles", 5, 3, float_buffer=True)
    texels = np.random.default_rng(7).random((3, 5, 4)).astype(np.float32)
    texels[..., 3] = 1.0
    image.pixels.foreach_set(texels.ravel())
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.inputs["Scale"].default_value = (1.6, 1.3, 1.0)
    mapping.inputs["Location"].default_value = (-0.3, -0.15, 0.0)
    tree.links.new(_coord(tree, "UV"), mapping.inputs["Vector"])
    node = _tex(tree, "ShaderNodeTexImage", mapping.outputs[0])
    node.image, node.interpolation, node.extension = image, interpolation, extension
    return node.outputs["Color"]


def group(tree):
    import bpy

    inner = bpy.data.node_groups.new("Pattern", "ShaderNodeTree")
    if hasattr(inner, "interface"):
        inner.interface.new_socket("Vector", in_out="INPUT", socket_type="NodeSocketVector")
        inner.interface.new_socket("Color", in_out="OUTPUT", socket_type="NodeSocketColor")
    else:  # Blender < 4.0
        inner.inputs.new("NodeSocketVector", "Vector")
        inner.outputs.new("NodeSocketColor", "Color")
    gin, gout = inner.nodes.new("NodeGroupInput"), inner.nodes.new("NodeGroupOutput")
    tex = _tex(inner, "ShaderNodeTexChecker", gin.outputs[0], Scale=4.0)
    inner.links.new(tex.outputs["Color"], gout.inputs[0])
    node = tree.nodes.new("ShaderNodeGroup")
    node.node_tree = inner
    tree.links.new(_coord(tree, "UV"), node.inputs[0])
    return node.outputs[0]


def voronoi_cells(tree):
    node = _tex(tree, "ShaderNodeTexVoronoi", _coord(tree, "Object"), Scale=3.0, Randomness=0.8)
    return node.outputs["Color"]


def voronoi_distance_manhattan(tree):
    node = _tex(tree, "ShaderNodeTexVoronoi", Scale=4.0)
    node.distance = "MANHATTAN"
    return node.outputs["Distance"]


def noise_colour(tree):
    return _tex(tree, "ShaderNodeTexNoise", _coord(tree, "Object"), Scale=3.0, Detail=2.5,
                Roughness=0.6).outputs["Color"]


def noise_fac_ramp(tree):
    ramp = tree.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].position, ramp.color_ramp.elements[1].position = 0.35, 0.65
    tree.links.new(_tex(tree, "ShaderNodeTexNoise", Scale=6.0).outputs["Fac"], ramp.inputs["Fac"])
    return ramp.outputs["Color"]


def _noise_typed(tree, kind, **inputs):
    node = _tex(tree, "ShaderNodeTexNoise", _coord(tree, "Object"))
    node.noise_type = kind  # (its inputs depend on the type)
    for name, value in inputs.items():
        node.inputs[name].default_value = value
    return node


def noise_multifractal(tree):
    return _noise_typed(tree, "MULTIFRACTAL", Scale=2.5, Detail=3.5, Roughness=0.45).outputs["Color"]


def noise_hetero_terrain(tree):
    return _noise_typed(tree, "HETERO_TERRAIN", Scale=2.0, Detail=2.5, Roughness=0.4, Offset=0.3).outputs["Fac"]


def noise_hybrid_multifractal(tree):
    return _noise_typed(tree, "HYBRID_MULTIFRACTAL", Scale=3.0, Detail=4.3, Roughness=0.5, Offset=0.4,
                        Gain=1.5).outputs["Color"]


def noise_ridged_multifractal(tree):
    return _noise_typed(tree, "RIDGED_MULTIFRACTAL", Scale=2.0, Detail=3.0, Roughness=0.5, Offset=0.9,
                        Gain=2.0).outputs["Fac"]


def noise_distorted(tree):
    return _tex(tree, "ShaderNodeTexNoise", _coord(tree, "Object"), Scale=3.0, Detail=1.5,
                Distortion=0.8).outputs["Color"]


def _voronoi_of(tree, feature, distance="EUCLIDEAN", normalize=False, **inputs):
    node = _tex(tree, "ShaderNodeTexVoronoi", _coord(tree, "Object"))
    node.feature, node.distance = feature, distance  # (first: its inputs depend on them)
    if hasattr(node, "normalize"):
        node.normalize = normalize
    for name, value in inputs.items():
        node.inputs[name].default_value = value
    return node


def voronoi_f2_colour(tree):
    return _voronoi_of(tree, "F2", Scale=3.0, Randomness=0.8).outputs["Color"]


def voronoi_f2_distance_normalized(tree):
    return _voronoi_of(tree, "F2", "MANHATTAN", True, Scale=2.5).outputs["Distance"]


def voronoi_distance_to_edge(tree):
    return _voronoi_of(tree, "DISTANCE_TO_EDGE", normalize=True, Scale=3.5, Randomness=0.9).outputs["Distance"]


def voronoi_smooth_f1(tree):
    node = _voronoi_of(tree, "SMOOTH_F1", Scale=2.5, Randomness=0.9, Smoothness=0.6)
    mix = tree.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    tree.links.new(node.outputs["Distance"], mix.inputs["Factor"])
    tree.links.new(node.outputs["Color"], mix.inputs[6])
    return mix.outputs[2]


def voronoi_smooth_f1_of_no_smoothness(tree):  # F1, as Cycles draws it
    return _voronoi_of(tree, "SMOOTH_F1", Scale=2.5, Smoothness=0.0).outputs["Color"]


def voronoi_fractal_f1(tree):
    return _voronoi_of(tree, "F1", normalize=True, Scale=2.0, Detail=2.5, Roughness=0.6,
                       Lacunarity=2.2).outputs["Color"]


def voronoi_fractal_distance(tree):
    return _voronoi_of(tree, "F2", Scale=2.0, Detail=1.5, Roughness=0.5).outputs["Distance"]


def voronoi_fractal_edge(tree):
    return _voronoi_of(tree, "DISTANCE_TO_EDGE", normalize=True, Scale=2.0, Detail=2.0, Roughness=0.7,
                       Lacunarity=2.5).outputs["Distance"]


def voronoi_fractal_position(tree):
    return _voronoi_of(tree, "F1", Scale=1.5, Detail=1.3, Roughness=0.8).outputs["Position"]


def voronoi_minkowski(tree):
    return _voronoi_of(tree, "F1", "MINKOWSKI", Scale=3.0, Exponent=1.5).outputs["Distance"]


def voronoi_n_sphere_radius(tree):
    return _voronoi_of(tree, "N_SPHERE_RADIUS", Scale=3.0, Randomness=0.85).outputs["Radius"]


def voronoi_f1_normalized_position(tree):
    node = _voronoi_of(tree, "F1", "CHEBYCHEV", True, Scale=2.0, Randomness=0.6)
    mix = tree.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    tree.links.new(node.outputs["Distance"], mix.inputs["Factor"])
    tree.links.new(node.outputs["Position"], mix.inputs[6])
    return mix.outputs[2]


def _noise_of(tree, dims, kind, **inputs):
    node = _tex(tree, "ShaderNodeTexNoise", _coord(tree, "Object"))
    node.noise_type, node.noise_dimensions = kind, dims  # (its inputs depend on both)
    for name, value in inputs.items():
        node.inputs[name].default_value = value
    return node


def noise_1d_of_w(tree):
    """1D: a noise of W alone, W the object's x (the vector is not read)."""
    node = _noise_of(tree, "1D", "FBM", Scale=2.0, Detail=2.5, Roughness=0.6, Distortion=0.6)
    split = tree.nodes.new("ShaderNodeSeparateXYZ")
    tree.links.new(_coord(tree, "Object"), split.inputs[0])
    tree.links.new(split.outputs["X"], node.inputs["W"])
    return node.outputs["Color"]


def noise_2d_distorted(tree):
    return _noise_of(tree, "2D", "FBM", Scale=3.0, Detail=2.3, Roughness=0.6, Distortion=0.5).outputs["Color"]


def noise_2d_hetero_terrain(tree):
    return _noise_of(tree, "2D", "HETERO_TERRAIN", Scale=2.5, Detail=3.0, Roughness=0.45,
                     Offset=0.2).outputs["Fac"]


def noise_4d_ridged(tree):
    return _noise_of(tree, "4D", "RIDGED_MULTIFRACTAL", Scale=2.0, Detail=2.0, Offset=0.9, Gain=2.0, W=1.7,
                     Distortion=0.3).outputs["Color"]


def noise_4d_fbm_of_w(tree):
    """4D with W the object's z: the W axis is read per pixel."""
    node = _noise_of(tree, "4D", "FBM", Scale=2.5, Detail=1.5, Roughness=0.55)
    split = tree.nodes.new("ShaderNodeSeparateXYZ")
    tree.links.new(_coord(tree, "Object"), split.inputs[0])
    tree.links.new(_coord(tree, "Object"), node.inputs["Vector"])
    tree.links.new(split.outputs["Y"], node.inputs["W"])
    return node.outputs["Color"]


def _object_x(tree):
    split = tree.nodes.new("ShaderNodeSeparateXYZ")
    tree.links.new(_coord(tree, "Object"), split.inputs[0])
    return split.outputs["X"]


def _map_range(tree, data_type, kind, clamp, value, **inputs):
    node = tree.nodes.new("ShaderNodeMapRange")
    node.data_type, node.interpolation_type, node.clamp = data_type, kind, clamp
    for identifier, v in inputs.items():
        next(s for s in node.inputs if s.identifier == identifier).default_value = v
    tree.links.new(value, next(s for s in node.inputs if s.identifier == ("Value" if data_type == "FLOAT" else "Vector")))
    return node.outputs["Result" if data_type == "FLOAT" else "Vector"]


def map_range_stepped(tree):
    return _map_range(tree, "FLOAT", "STEPPED", True, _object_x(tree), **{
        "From Min": -0.9, "From Max": 0.9, "To Min": 0.1, "To Max": 0.95, "Steps": 4.0})


def map_range_smootherstep_reversed(tree):
    return _map_range(tree, "FLOAT", "SMOOTHERSTEP", True, _object_x(tree), **{
        "From Min": 0.8, "From Max": -0.6, "To Min": 0.9, "To Max": 0.1})


def map_range_vector_smoothstep(tree):
    return _map_range(tree, "FLOAT_VECTOR", "SMOOTHSTEP", False, _coord(tree, "Object"), From_Min_FLOAT3=(-1, -1, -1),
                      From_Max_FLOAT3=(1, 0.5, 1), To_Min_FLOAT3=(0.1, 0.2, 0.3), To_Max_FLOAT3=(0.9, 0.7, 0.5))


def map_range_vector_linear_clamped(tree):
    return _map_range(tree, "FLOAT_VECTOR", "LINEAR", True, _coord(tree, "Object"), From_Min_FLOAT3=(-0.5, -0.5, 0),
                      From_Max_FLOAT3=(0.5, 0.5, 1), To_Min_FLOAT3=(1, 0, 0.2), To_Max_FLOAT3=(0, 1, 0.3))


def clamp_range_reversed(tree):
    node = tree.nodes.new("ShaderNodeClamp")
    node.clamp_type = "RANGE"
    node.inputs["Min"].default_value, node.inputs["Max"].default_value = 0.7, 0.2
    double = tree.nodes.new("ShaderNodeMath")
    double.operation = "MULTIPLY_ADD"
    double.inputs[1].default_value, double.inputs[2].default_value = 0.8, 0.45
    tree.links.new(_object_x(tree), double.inputs[0])
    tree.links.new(double.outputs[0], node.inputs["Value"])
    return node.outputs[0]


def gamma_and_bw(tree):
    checker = _tex(tree, "ShaderNodeTexChecker", _coord(tree, "UV"), Scale=3.0,
                   Color1=(0.9, 0.3, 0.05, 1), Color2=(0.2, 0.5, 0.7, 1))
    gamma = tree.nodes.new("ShaderNodeGamma")
    gamma.inputs["Gamma"].default_value = 2.2
    tree.links.new(checker.outputs["Color"], gamma.inputs["Color"])
    bw = tree.nodes.new("ShaderNodeRGBToBW")
    tree.links.new(_tex(tree, "ShaderNodeTexGradient", _coord(tree, "Object")).outputs["Color"], bw.inputs["Color"])
    mix = tree.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    tree.links.new(bw.outputs[0], mix.inputs["Factor"])
    tree.links.new(gamma.outputs[0], mix.inputs[6])
    return mix.outputs[2]


def _tilted_normal(tree):
    """A normal that varies over the flat plane: normalize(object coords + (0, 0, 0.7))."""
    add = tree.nodes.new("ShaderNodeVectorMath")
    add.operation = "ADD"
    add.inputs[1].default_value = (0.0, 0.0, 0.7)
    tree.links.new(_coord(tree, "Object"), add.inputs[0])
    unit = tree.nodes.new("ShaderNodeVectorMath")
    unit.operation = "NORMALIZE"
    tree.links.new(add.outputs[0], unit.inputs[0])
    return unit.outputs[0]


def fresnel_of_a_normal(tree):
    node = tree.nodes.new("ShaderNodeFresnel")
    node.inputs["IOR"].default_value = 1.6
    tree.links.new(_tilted_normal(tree), node.inputs["Normal"])
    return node.outputs[0]


def layer_weight_fresnel_and_facing(tree):
    node = tree.nodes.new("ShaderNodeLayerWeight")
    node.inputs["Blend"].default_value = 0.3
    tree.links.new(_tilted_normal(tree), node.inputs["Normal"])
    other = tree.nodes.new("ShaderNodeLayerWeight")
    other.inputs["Blend"].default_value = 0.8
    tree.links.new(_tilted_normal(tree), other.inputs["Normal"])
    combine = tree.nodes.new("ShaderNodeCombineXYZ")
    tree.links.new(node.outputs["Fresnel"], combine.inputs[0])
    tree.links.new(node.outputs["Facing"], combine.inputs[1])
    tree.links.new(other.outputs["Facing"], combine.inputs[2])
    return combine.outputs[0]


def geometry_position_and_normal(tree):
    geometry = tree.nodes.new("ShaderNodeNewGeometry")
    mapped = _map_range(tree, "FLOAT_VECTOR", "LINEAR", False, geometry.outputs["Position"],
                        From_Min_FLOAT3=(-1, -1, -1), From_Max_FLOAT3=(1.5, 1.5, 1), To_Min_FLOAT3=(0, 0, 0),
                        To_Max_FLOAT3=(1, 1, 1))
    add = tree.nodes.new("ShaderNodeVectorMath")
    add.operation = "MULTIPLY_ADD"
    add.inputs[1].default_value = (0.25, 0.25, 0.25)
    tree.links.new(geometry.outputs["Normal"], add.inputs[0])
    tree.links.new(mapped, add.inputs[2])
    backfacing = tree.nodes.new("ShaderNodeMath")  # 0 on this front face: adds nothing
    backfacing.operation = "MULTIPLY"
    tree.links.new(geometry.outputs["Backfacing"], backfacing.inputs[0])
    final = tree.nodes.new("ShaderNodeVectorMath")
    final.operation = "ADD"
    tree.links.new(add.outputs[0], final.inputs[0])
    tree.links.new(backfacing.outputs[0], final.inputs[1])
    return final.outputs[0]


def _white(tree, dims, vector=None, w=None):
    node = tree.nodes.new("ShaderNodeTexWhiteNoise")
    node.noise_dimensions = dims
    if vector is not None:
        tree.links.new(vector, node.inputs["Vector"])
    if isinstance(w, float):
        node.inputs["W"].default_value = w
    elif w is not None:
        tree.links.new(w, node.inputs["W"])
    return node


def _snapped(tree, socket, step):
    snap = tree.nodes.new("ShaderNodeVectorMath")
    snap.operation = "SNAP"
    snap.inputs[1].default_value = (step, step, step)
    tree.links.new(socket, snap.inputs[0])
    return snap.outputs[0]


def white_noise_cells_3d(tree):
    """White noise of snapped coordinates: one hash per cell, as Cycles (bit for bit)."""
    return _white(tree, "3D", _snapped(tree, _coord(tree, "Object"), 0.25)).outputs["Color"]


def white_noise_cells_2d_and_4d(tree):
    cells = _snapped(tree, _coord(tree, "Object"), 0.3)
    mix = tree.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    tree.links.new(_white(tree, "2D", cells).outputs["Value"], mix.inputs["Factor"])
    tree.links.new(_white(tree, "4D", cells, 0.37).outputs["Color"], mix.inputs[6])
    return mix.outputs[2]


def white_noise_1d_of_cells(tree):
    split = tree.nodes.new("ShaderNodeSeparateXYZ")
    tree.links.new(_snapped(tree, _coord(tree, "Object"), 0.2), split.inputs[0])
    return _white(tree, "1D", w=split.outputs["Y"]).outputs["Color"]


def _rotated_checker(tree, kind, invert, **inputs):
    node = tree.nodes.new("ShaderNodeVectorRotate")
    node.rotation_type, node.invert = kind, invert
    for name, value in inputs.items():
        node.inputs[name].default_value = value
    tree.links.new(_coord(tree, "Object"), node.inputs["Vector"])
    return _tex(tree, "ShaderNodeTexChecker", node.outputs[0], Scale=2.5,
                Color1=(0.9, 0.4, 0.1, 1), Color2=(0.1, 0.3, 0.8, 1)).outputs["Color"]


def vector_rotate_axis_angle(tree):
    return _rotated_checker(tree, "AXIS_ANGLE", False, Center=(0.2, -0.1, 0.0), Axis=(0.3, 0.5, 2.0), Angle=0.7)


def vector_rotate_z_inverted(tree):
    return _rotated_checker(tree, "Z_AXIS", True, Center=(-0.3, 0.2, 0.0), Angle=0.5)


def vector_rotate_euler_inverted(tree):
    return _rotated_checker(tree, "EULER_XYZ", True, Center=(0.1, 0.1, 0.0), Rotation=(0.4, -0.3, 0.9))


def _blackbody_cells(tree, low, high):
    """Blackbody of a temperature constant over each of 9 bands of the plane (object x
    snapped to 0.25), from ``low`` to ``high`` K."""
    node = tree.nodes.new("ShaderNodeBlackbody")
    split = tree.nodes.new("ShaderNodeSeparateXYZ")
    tree.links.new(_snapped(tree, _coord(tree, "Object"), 0.25), split.inputs[0])
    tree.links.new(_map_range(tree, "FLOAT", "LINEAR", False, split.outputs["X"], **{
        "From Min": -1.0, "From Max": 1.0, "To Min": low, "To Max": high}), node.inputs["Temperature"])
    return node.outputs[0]


def blackbody_cool(tree):  # below 800 K (the clamp at 0) and each range of the fit up to 3500 K
    return _blackbody_cells(tree, 700.0, 3500.0)


def blackbody_hot(tree):  # the upper ranges, and the constant from 12000 K
    return _blackbody_cells(tree, 3000.0, 13000.0)


def magic(tree):
    node = _tex(tree, "ShaderNodeTexMagic", _coord(tree, "Object"), Scale=1.5, Distortion=1.3)
    node.turbulence_depth = 4
    return node.outputs["Color"]


def light_path_orthographic(tree):
    """An orthographic camera's rays start on its near clip plane (Ray Length = depth −
    clip start, as Cycles); a camera ray, at depth 0."""
    path = tree.nodes.new("ShaderNodeLightPath")
    combine = tree.nodes.new("ShaderNodeCombineXYZ")
    tree.links.new(_math(tree, "SUBTRACT", path.outputs["Ray Length"], 4.0), combine.inputs[0])
    tree.links.new(_math(tree, "MULTIPLY_ADD", path.outputs["Is Camera Ray"], 0.5, path.outputs["Ray Depth"]),
                   combine.inputs[1])
    split = tree.nodes.new("ShaderNodeSeparateXYZ")
    tree.links.new(_coord(tree, "Generated"), split.inputs[0])
    tree.links.new(split.outputs["X"], combine.inputs[2])
    return combine.outputs[0]


GRAPHS = [checker_uv, checker_generated, brick_uv, brick_squashed_object, gradient_mapped,
          gradient_radial_constant_ramp, wave_rings, wave_bands, wave_distorted,
          colour_chain, hsl_round_trip, curves, vector_curves, float_curve, maths, more_maths, attributes,
          blends_and_uv_map, image_closest_clip, image_linear_mirror, image_cubic_repeat,
          image_smart_extend, group, voronoi_cells,
          voronoi_distance_manhattan, noise_colour, noise_fac_ramp, noise_multifractal, noise_hetero_terrain,
          noise_hybrid_multifractal, noise_ridged_multifractal, noise_distorted, noise_1d_of_w,
          noise_2d_distorted, noise_2d_hetero_terrain, noise_4d_ridged, noise_4d_fbm_of_w, magic,
          map_range_stepped, map_range_smootherstep_reversed, map_range_vector_smoothstep,
          map_range_vector_linear_clamped, clamp_range_reversed, gamma_and_bw, fresnel_of_a_normal,
          layer_weight_fresnel_and_facing, geometry_position_and_normal, white_noise_cells_3d,
          white_noise_cells_2d_and_4d, white_noise_1d_of_cells, vector_rotate_axis_angle,
          vector_rotate_z_inverted, vector_rotate_euler_inverted, blackbody_cool,
          blackbody_hot, voronoi_f2_colour, voronoi_f2_distance_normalized, voronoi_distance_to_edge,
          voronoi_f1_normalized_position, voronoi_smooth_f1,
          voronoi_smooth_f1_of_no_smoothness, voronoi_minkowski, voronoi_n_sphere_radius, voronoi_fractal_f1,
          voronoi_fractal_distance, voronoi_fractal_edge, voronoi_fractal_position, light_path_orthographic]


def _compare(cycles, ours, what):
    differ = np.abs(ours - cycles).max(axis=2) > 0.01
    edge = np.zeros_like(differ)
    for axis in (0, 1):
        for shift in (-1, 1):
            edge |= np.abs(np.roll(cycles, shift, axis) - cycles).max(axis=2) > 0.01
    stray = differ & ~edge
    assert not stray.any(), f"{what}: {stray.sum()} pixels off Cycles away from any edge, e.g. " \
                            f"{np.argwhere(stray)[:3].tolist()}: ours {ours[stray][:2]}, Cycles {cycles[stray][:2]}"
    assert differ.mean() < 0.08, f"{what}: {differ.sum()} pixels off Cycles"


def _cycles(bpy, scene, tmp_path):
    """Cycles' render of the scene (``test_materials.both``'s settings), then the engine
    set back to Stencil Passes."""
    cycles, _ = both(bpy, tmp_path)
    return cycles


@pytest.mark.parametrize("build", GRAPHS, ids=[g.__name__ for g in GRAPHS])
def test_a_node_graph_as_cycles_on_both_devices(fresh, gpu_ready, tmp_path, build):
    bpy = fresh
    mat = node_material(bpy, build.__name__, lambda tree: _glow(tree, build(tree)))
    _plane(bpy, mat)
    scene = bpy.context.scene
    cycles = _cycles(bpy, scene, tmp_path)
    assert np.ptp(cycles.reshape(-1, 3), axis=0).max() > 0.1  # the pattern shows (a test that can fail)
    scene.render.engine = "STENCIL_PASSES"
    for executor in ("REFERENCE", "GPU"):
        scene.stencil_passes.executor = executor
        ours = rgb_of(bpy, scene, tmp_path / f"{executor}.exr")
        _compare(cycles, ours, f"{build.__name__} on {executor}")
    warnings: list[str] = []
    material = ext("addon.blender_scene")._material(mat, None, warnings)
    assert material.graph is not None and not warnings, warnings  # read per pixel, and no warning


def _math(tree, operation, *inputs):
    """A Math node of ``operation`` on ``inputs`` (sockets or numbers); its output."""
    node = tree.nodes.new("ShaderNodeMath")
    node.operation = operation
    for i, value in enumerate(inputs):
        if isinstance(value, float):
            node.inputs[i].default_value = value
        else:
            tree.links.new(value, node.inputs[i])
    return node.outputs[0]


def _tiles_as_cycles(bpy, scene, tmp_path, cycles, what):
    """On both devices: ``_compare``'s measure, and 95 % of the pixels within 1e-3 of Cycles."""
    scene.render.engine = "STENCIL_PASSES"
    for executor in ("REFERENCE", "GPU"):
        scene.stencil_passes.executor = executor
        ours = rgb_of(bpy, scene, tmp_path / f"{executor}.exr")
        _compare(cycles, ours, f"{what} on {executor}")
        assert np.mean(np.abs(ours - cycles).max(axis=2) < 1e-3) > 0.95, executor


def test_object_info_as_cycles_on_both_devices(fresh, gpu_ready, tmp_path):
    """Object Info in one material on three objects (different names, colours, alphas,
    pass indices and places) and on an instance of a collection (its random from the
    depsgraph): Random, Color × Alpha, Location, Object Index and Material Index glow
    as Cycles shows them, on both devices."""
    bpy = fresh

    def build(tree):
        info = tree.nodes.new("ShaderNodeObjectInfo")
        split = tree.nodes.new("ShaderNodeSeparateColor")
        tree.links.new(info.outputs["Color"], split.inputs[0])
        where = tree.nodes.new("ShaderNodeSeparateXYZ")
        tree.links.new(info.outputs["Location"], where.inputs[0])
        indices = _math(tree, "MULTIPLY_ADD", info.outputs["Object Index"], 0.1,
                        _math(tree, "MULTIPLY", info.outputs["Material Index"], 0.01))
        combine = tree.nodes.new("ShaderNodeCombineXYZ")
        for i, socket in enumerate((info.outputs["Random"], _math(tree, "MULTIPLY", split.outputs[1], info.outputs["Alpha"]),
                                    _math(tree, "MULTIPLY_ADD", where.outputs["X"], 0.1, indices))):
            tree.links.new(socket, combine.inputs[i])
        return _glow(tree, combine.outputs[0])

    mat = node_material(bpy, "Info", build)
    mat.pass_index = 4
    plane = _plane(bpy, mat)
    plane.scale = (0.45, 0.45, 0.45)
    plane.color, plane.pass_index = (0.2, 0.9, 0.4, 0.5), 3
    scene = bpy.context.scene
    scene.camera.data.ortho_scale = 4.0
    for name, x, colour, index in (("Tile B", 1.1, (0.7, 0.3, 0.2, 1.0), 5), ("Tuile é", -1.0, (0.1, 0.6, 0.9, 0.8), 1)):
        other = bpy.data.objects.new(name, plane.data)
        other.location, other.scale, other.color, other.pass_index = (x, 0.9, 0.0), plane.scale, colour, index
        scene.collection.objects.link(other)
    # An instance of a collection holding a fourth tile.
    group = bpy.data.collections.new("Tiles")
    inner = bpy.data.objects.new("Inner", plane.data)
    inner.scale, inner.color, inner.pass_index = plane.scale, (0.5, 0.5, 0.1, 1.0), 2
    group.objects.link(inner)
    holder = bpy.data.objects.new("Holder", None)
    holder.instance_type, holder.instance_collection = "COLLECTION", group
    holder.location = (0.5, -1.2, 0.0)
    scene.collection.objects.link(holder)
    bpy.context.view_layer.update()
    cycles = _cycles(bpy, scene, tmp_path)
    randoms = {round(float(v), 3) for v in cycles[..., 0].reshape(-1) if v > 0.0}
    assert len(randoms) >= 4  # each tile its own random (a test that can fail)
    _tiles_as_cycles(bpy, scene, tmp_path, cycles, "object info")


def test_object_and_instancer_attributes_as_cycles_on_both_devices(fresh, gpu_ready, tmp_path):
    """Attribute nodes of type Object and Instancer in one material on four tiles: a
    custom colour property of the object, one of its mesh (the fallback), an RNA path
    (``location``), a float property, and on a collection instance the instancer's
    property first; one with none of them reads zeros, as Cycles."""
    bpy = fresh

    def attribute(tree, kind, name, out="Color"):
        node = tree.nodes.new("ShaderNodeAttribute")
        node.attribute_type, node.attribute_name = kind, name
        return node.outputs[out]

    def build(tree):
        mix = tree.nodes.new("ShaderNodeMix")
        mix.data_type, mix.blend_type = "RGBA", "ADD"
        tree.links.new(attribute(tree, "OBJECT", "amount", "Fac"), mix.inputs["Factor"])
        tree.links.new(attribute(tree, "INSTANCER", "tint"), mix.inputs[6])
        scaled = tree.nodes.new("ShaderNodeVectorMath")
        scaled.operation = "SCALE"
        scaled.inputs["Scale"].default_value = 0.1
        tree.links.new(attribute(tree, "OBJECT", "location", "Vector"), scaled.inputs[0])
        tree.links.new(scaled.outputs[0], mix.inputs[7])
        return _glow(tree, mix.outputs[2])

    mat = node_material(bpy, "Attributes", build)
    plane = _plane(bpy, mat)
    plane.scale = (0.45, 0.45, 0.45)
    plane["tint"], plane["amount"] = (0.8, 0.2, 0.1), 0.5
    scene = bpy.context.scene
    scene.camera.data.ortho_scale = 4.0
    shared = bpy.data.meshes.new("Shared")
    shared.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
    shared.materials.append(mat)
    shared["tint"] = (0.1, 0.7, 0.3)  # read where the object has none
    second = bpy.data.objects.new("Second", shared)
    second.location, second.scale = (1.1, 0.9, 0.0), plane.scale
    second["amount"] = 0.25
    scene.collection.objects.link(second)
    bare = bpy.data.objects.new("Bare", plane.data)  # no property: zeros (its location still)
    bare.location, bare.scale = (-1.0, 0.9, 0.0), plane.scale
    scene.collection.objects.link(bare)
    group = bpy.data.collections.new("Tiles")
    inner = bpy.data.objects.new("Inner", plane.data)
    inner.scale = plane.scale
    inner["tint"], inner["amount"] = (0.3, 0.3, 0.9), 0.75
    group.objects.link(inner)
    holder = bpy.data.objects.new("Holder", None)
    holder.instance_type, holder.instance_collection = "COLLECTION", group
    holder.location = (0.5, -1.2, 0.0)
    holder["tint"] = (0.9, 0.9, 0.2)  # the instancer's comes first for an Instancer attribute
    scene.collection.objects.link(holder)
    bpy.context.view_layer.update()
    cycles = _cycles(bpy, scene, tmp_path)
    colours = {tuple(np.round(c, 2)) for c in cycles.reshape(-1, 3) if c.max() > 0.0}
    assert len(colours) == 3, colours  # the lit tiles each their own (a test that can fail), the bare one black
    _tiles_as_cycles(bpy, scene, tmp_path, cycles, "object attributes")


def test_a_rig_reflection_shows_its_sources_object_info(fresh, gpu_ready):
    """A mirror rig's reflection of a cube whose material reads Object Info carries the
    cube's own (colour, random, pass index, location), as a real mirror shows the cube;
    a change of the cube's colour reaches the next frame."""
    from test_bake import add_mirror, build_wall_room

    bpy = build_wall_room(fresh)
    cube = bpy.data.objects["Cube"]
    mat = node_material(bpy, "Info", lambda tree: _glow(tree, tree.nodes.new("ShaderNodeObjectInfo").outputs["Color"]))
    cube.data.materials.clear()
    cube.data.materials.append(mat)
    cube.color, cube.pass_index = (0.3, 0.6, 0.9, 0.7), 7
    add_mirror(bpy, "Mirror", "Cube")
    glue = ext("addon.blender_scene")
    scene = bpy.context.scene

    def infos():
        extracted = glue.extract_scene(scene, bpy.context.view_layer, bpy.context.evaluated_depsgraph_get(), 64, 48)
        return {name: mesh.object_info for name, mesh in extracted.scene.meshes.items()
                if mesh.object_info is not None}

    found = infos()
    assert len(found) == 2, list(found)  # the cube and its reflection
    own, reflected = (found[n] for n in sorted(found, key=lambda n: n != "Cube"))
    assert np.array_equal(own, reflected)
    expected_random = float(np.float32(glue.cycles_random_id("Cube")) * (np.float32(1.0) / np.float32(0xFFFFFFFF)))
    assert own[:4].tolist() == pytest.approx([0.3, 0.6, 0.9, 0.7]) and own[7] == expected_random and own[8] == 7
    assert own[4:7].tolist() == pytest.approx(list(cube.matrix_world.translation))
    cube.color = (1.0, 0.0, 0.0, 1.0)
    bpy.context.view_layer.update()
    assert all(info[:4].tolist() == [1.0, 0.0, 0.0, 1.0] for info in infos().values())


def test_a_textured_mix_factor_and_lit_diffuse_as_cycles(fresh, gpu_ready, tmp_path):
    """A Mix Shader whose factor is a checker (emission red / a diffuse lit by a sun)."""
    bpy = fresh

    def build(tree):
        mix = tree.nodes.new("ShaderNodeMixShader")
        tree.links.new(_tex(tree, "ShaderNodeTexChecker", _coord(tree, "UV"), Scale=4.0).outputs["Fac"],
                       mix.inputs[0])
        red = tree.nodes.new("ShaderNodeEmission")
        red.inputs["Color"].default_value = (1.0, 0.1, 0.1, 1.0)
        grey = tree.nodes.new("ShaderNodeBsdfDiffuse")
        tree.links.new(_tex(tree, "ShaderNodeTexBrick", _coord(tree, "UV"), Scale=5.0).outputs["Color"],
                       grey.inputs["Color"])
        tree.links.new(red.outputs[0], mix.inputs[1])
        tree.links.new(grey.outputs[0], mix.inputs[2])
        return mix.outputs[0]

    _plane(bpy, node_material(bpy, "Half lit", build))
    scene = bpy.context.scene
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 3.0
    scene.collection.objects.link(sun)
    cycles, ours = both(bpy, tmp_path)
    red = (cycles[..., 0] > 0.9) & (cycles[..., 1] < 0.2)
    assert 0.3 < red.mean() < 0.7
    _compare(cycles, ours, "textured mix factor")


def test_a_redraw_with_no_change_compiles_nothing(fresh, gpu_ready):
    bpy = fresh
    _plane(bpy, node_material(bpy, "Bricks", lambda tree: _glow(tree, brick_uv(tree))))
    scene = bpy.context.scene
    render = ext("addon.render")
    render.render_frame(scene, executor="GPU")
    shaders = ext("addon.gpu.shaders")
    before = shaders.compiled_count()
    again = render.render_frame(scene, executor="GPU")
    assert shaders.compiled_count() == before
    assert np.ptp(again.color[..., 0]) > 0.1
    # A new revision of the material (a colour changed) compiles its shader once.
    mat = bpy.data.materials["Bricks"]
    mat.node_tree.nodes["Brick Texture"].inputs["Color1"].default_value = (0.1, 0.9, 0.1, 1.0)
    render.render_frame(scene, executor="GPU")
    after = shaders.compiled_count()
    assert after > before
    render.render_frame(scene, executor="GPU")
    assert shaders.compiled_count() == after


def test_a_roughness_map_as_cycles(fresh, gpu_ready, tmp_path):
    """A Principled BSDF whose Roughness is a checker (0.25 / 0.7) and whose base colour
    a brick texture, lit by a sun beside the camera: per pixel on both devices, the
    median ratio to Cycles within 3 % and 95 % of the lit pixels within 5 %."""
    bpy = fresh

    def build(tree):
        bsdf = tree.nodes.new("ShaderNodeBsdfPrincipled")
        checker = _tex(tree, "ShaderNodeTexChecker", _coord(tree, "UV"), Scale=3.0,
                       Color1=(0.25, 0.25, 0.25, 1.0), Color2=(0.7, 0.7, 0.7, 1.0))
        tree.links.new(checker.outputs["Color"], bsdf.inputs["Roughness"])
        tree.links.new(_tex(tree, "ShaderNodeTexBrick", _coord(tree, "UV"), Scale=4.0).outputs["Color"],
                       bsdf.inputs["Base Color"])
        return bsdf.outputs[0]

    scene, material, cycles, lit = _sunlit(bpy, tmp_path, node_material(bpy, "Rough map", build), (0.25, 0.1, 0.0))
    assert material.graph is not None and material.graph.roughness >= 0
    assert lit.mean() > 0.5
    lit_as_cycles(bpy, scene, tmp_path, cycles, lit)


@pytest.mark.parametrize("space", ["TANGENT", "WORLD"])
def test_a_normal_map_as_cycles(fresh, gpu_ready, tmp_path, space):
    """A Normal Map node (an image of tilted normals, Non-Color, strength 0.8) on a
    diffuse Principled BSDF lit by a tilted sun: the light follows the mapped normals as
    in Cycles (median ratio within 3 %, 95 % of the lit pixels within 5 %)."""
    bpy = fresh
    image = bpy.data.images.new("Bumps", 8, 8, float_buffer=True)
    image.colorspace_settings.name = "Non-Color"
    u = (np.arange(8) + 0.5) / 8
    tilt = 0.45 * np.sin(2 * np.pi * u)[None, :] * np.ones((8, 1))
    normals = np.stack([tilt, 0.25 * np.cos(2 * np.pi * u)[:, None] * np.ones((1, 8)),
                        np.ones((8, 8))], axis=-1)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    texels = np.concatenate([0.5 + 0.5 * normals, np.ones((8, 8, 1))], axis=-1).astype(np.float32)
    image.pixels.foreach_set(texels.ravel())

    def build(tree):
        bsdf = _matte(tree)
        tex = _tex(tree, "ShaderNodeTexImage", _coord(tree, "UV"))
        tex.image = image
        nmap = tree.nodes.new("ShaderNodeNormalMap")
        nmap.space = space
        nmap.inputs["Strength"].default_value = 0.8
        tree.links.new(tex.outputs["Color"], nmap.inputs["Color"])
        tree.links.new(nmap.outputs[0], bsdf.inputs["Normal"])
        return bsdf.outputs[0]

    _plane(bpy, node_material(bpy, "Bumpy", build))
    scene = bpy.context.scene
    _sun(bpy, scene, (0.5, 0.3, 0.0))
    cycles = _cycles(bpy, scene, tmp_path)
    lit = cycles.max(axis=2) > 0.02
    assert lit.mean() > 0.5
    assert np.ptp(cycles[lit].sum(axis=1)) > 0.2  # the map shows: a test that can fail
    lit_as_cycles(bpy, scene, tmp_path, cycles, lit)


def test_a_ramp_or_curve_edited_between_frames_shows_its_edit(fresh, gpu_ready):
    """Ramp and curve tables are kept across frames by their stops and points: an edit
    makes a new table (the next frame shows it), an unchanged ramp does not."""
    bpy = fresh
    mat = node_material(bpy, "Ramped", lambda tree: _glow(tree, gradient_mapped(tree)))
    _plane(bpy, mat)
    scene = bpy.context.scene
    render = ext("addon.render")
    before = render.render_frame(scene, executor="GPU").color
    again = render.render_frame(scene, executor="GPU").color
    assert np.array_equal(before, again)
    ramp = next(n for n in mat.node_tree.nodes if n.type == "VALTORGB").color_ramp
    ramp.elements[0].color = (0.9, 0.9, 0.0, 1.0)
    after = render.render_frame(scene, executor="GPU").color
    assert np.abs(after - before).max() > 0.3


def _sun(bpy, scene, rotation):
    """A sun of strength 3 (a point light: angle 0) turned by ``rotation``."""
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy, sun.data.angle = 3.0, 0.0
    sun.rotation_euler = rotation
    scene.collection.objects.link(sun)
    return sun


def _bumps_as_cycles(bpy):
    """``bpy``, or a skip where Cycles bumps in a way the stencil render does not match."""
    if bpy.app.version < (4, 5, 0):
        pytest.skip("Cycles before 4.5 shades bumps in a way the stencil render does not match")
    return bpy


def _matte(tree):
    """A Principled BSDF without highlight (Roughness 1, Specular IOR Level 0)."""
    bsdf = tree.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Roughness"].default_value = 1.0
    bsdf.inputs["Specular IOR Level"].default_value = 0.0
    return bsdf


def _sunlit(bpy, tmp_path, mat, rotation, perspective=False, scale=1.0):
    """``_plane`` in ``mat`` (its object scaled by ``scale``) lit by ``_sun``, seen from
    above (or at a slant through a perspective camera): the scene, what the reader made
    of ``mat`` (no warning), Cycles' render and its lit pixels."""
    plane = _plane(bpy, mat)
    plane.scale = (scale, scale, scale)
    scene = bpy.context.scene
    scene.camera.data.ortho_scale *= scale
    if perspective:  # (a footprint that grows with the distance)
        cam = scene.camera
        cam.data.type, cam.data.lens = "PERSP", 40.0
        cam.location, cam.rotation_euler = (0.3, -2.2, 2.6), (0.7, 0.0, 0.0)
    _sun(bpy, scene, rotation)
    warnings: list[str] = []
    material = ext("addon.blender_scene")._material(mat, None, warnings)
    assert not warnings, warnings
    cycles = _cycles(bpy, scene, tmp_path)
    return scene, material, cycles, cycles.max(axis=2) > 0.02


def _close_to_cycles(bpy, scene, tmp_path, cycles, lit, within, share):
    """On both devices, more than ``share`` of the ``lit`` pixels within ``within`` of Cycles."""
    for executor in ("REFERENCE", "GPU"):
        scene.stencil_passes.executor = executor
        ours = rgb_of(bpy, scene, tmp_path / f"{executor}.exr")
        ratio = ours[lit].sum(axis=1) / cycles[lit].sum(axis=1)
        assert np.mean(np.abs(ratio - 1.0) <= within) > share, (executor, np.quantile(np.abs(ratio - 1.0), share))


def _bump_height(tree, kind):
    """A height for a Bump node: a smooth wave of object coordinates, a linear image on
    the UVs, or a noise of generated coordinates."""
    if kind == "wave":
        return _tex(tree, "ShaderNodeTexWave", _coord(tree, "Object"), Scale=0.6).outputs["Fac"]
    if kind == "noise":
        return _tex(tree, "ShaderNodeTexNoise", _coord(tree, "Generated"), Scale=2.5, Detail=1.0).outputs["Fac"]
    import bpy

    image = bpy.data.images.new("Heights", 6, 6, float_buffer=True)
    image.colorspace_settings.name = "Non-Color"
    u = (np.arange(6) + 0.5) / 6
    heights = 0.5 + 0.5 * np.sin(2 * np.pi * u)[None, :] * np.cos(np.pi * u)[:, None]
    image.pixels.foreach_set(np.repeat(heights[..., None], 4, axis=2).astype(np.float32).ravel())
    tex = _tex(tree, "ShaderNodeTexImage", _coord(tree, "UV"))
    tex.image, tex.interpolation = image, "Cubic"
    return tex.outputs["Color"]


@pytest.mark.parametrize("kind, distance, strength, invert, correction, camera", [
    ("wave", 0.6, 1.0, False, True, "ORTHO"), ("image", 0.6, 0.7, True, True, "ORTHO"),
    ("noise", 1.0, 1.0, False, True, "ORTHO"), ("wave", 0.3, 1.0, True, False, "ORTHO"),
    ("noise", 1.0, 1.0, False, True, "PERSP")])
def test_a_bump_node_as_cycles(fresh, gpu_ready, tmp_path, kind, distance, strength, invert, correction, camera):
    """A Bump node (its height a wave, an image or a noise; Distance, Strength and Invert
    varied; the material's Bump Map Correction on or off) on a diffuse Principled BSDF
    lit by a tilted sun: the light follows the bumped normals, softened near the
    terminator, as in Cycles on both devices: #19's measure (median ratio within 3 %,
    95 % of the lit pixels within 5 %) and 99 % of the lit pixels within 1 %. (Blender
    4.2's Cycles bumps otherwise, up to 12 % apart on the steepest wave: measured from 4.5.)"""
    bpy = _bumps_as_cycles(fresh)

    def build(tree):
        bsdf = _matte(tree)
        bump = tree.nodes.new("ShaderNodeBump")
        bump.inputs["Distance"].default_value = distance
        bump.inputs["Strength"].default_value = strength
        bump.invert = invert
        tree.links.new(_bump_height(tree, kind), bump.inputs["Height"])
        tree.links.new(bump.outputs[0], bsdf.inputs["Normal"])
        return bsdf.outputs[0]

    mat = node_material(bpy, "Bumped", build)
    mat.cycles.use_bump_map_correction = correction
    scene, material, cycles, lit = _sunlit(bpy, tmp_path, mat, (0.6, 0.35, 0.0), camera == "PERSP")
    assert material.graph is not None and material.graph.derivatives
    assert lit.mean() > (0.5 if camera == "ORTHO" else 0.3)
    flat = np.median(cycles[lit].sum(axis=1))
    assert np.mean(np.abs(cycles[lit].sum(axis=1) / flat - 1.0) > 0.1) > 0.2  # the bumps show: a test that can fail
    lit_as_cycles(bpy, scene, tmp_path, cycles, lit)
    _close_to_cycles(bpy, scene, tmp_path, cycles, lit, 0.01, 0.99)


def _displaced(bpy, kind, space, midlevel, scale, source):
    """A matte material whose Material Output's Displacement is a ``kind`` node in
    ``space`` with Midlevel and Scale, fed by ``source(tree)`` = (socket, input name)."""
    def build(tree):
        bsdf = _matte(tree)
        node = tree.nodes.new(kind)
        node.space = space
        node.inputs["Midlevel"].default_value, node.inputs["Scale"].default_value = midlevel, scale
        socket, name = source(tree)
        tree.links.new(socket, node.inputs[name])
        output = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")  # (node_material's)
        tree.links.new(node.outputs[0], output.inputs["Displacement"])
        return bsdf.outputs[0]

    return node_material(bpy, f"{kind} {space}", build)


def _displaced_as_cycles(bpy, tmp_path, mat, scale):
    """``mat`` (its Material Output's Displacement drawn as a bump) on the sunlit plane
    scaled by ``scale``: its bumps show in Cycles, and both devices are within #19's
    measure of it and 95 % of the lit pixels within 2 % (Cycles' taps follow the
    screen differentials)."""
    scene, material, cycles, lit = _sunlit(bpy, tmp_path, mat, (0.6, 0.35, 0.0), scale=scale)
    assert material.graph is not None and material.graph.normal >= 0
    flat = np.median(cycles[lit].sum(axis=1))
    assert np.mean(np.abs(cycles[lit].sum(axis=1) / flat - 1.0) > 0.1) > 0.2  # the bumps show
    lit_as_cycles(bpy, scene, tmp_path, cycles, lit)
    _close_to_cycles(bpy, scene, tmp_path, cycles, lit, 0.02, 0.95)


@pytest.mark.parametrize("space, scale", [("OBJECT", 1.0), ("WORLD", 1.0), ("OBJECT", 2.0), ("WORLD", 2.0)])
def test_a_displacement_drawn_as_its_bump_as_cycles(fresh, gpu_ready, tmp_path, space, scale):
    """The Material Output's Displacement (a Displacement node: a noise height, Midlevel,
    Scale; on an object scaled 1× or 2×: Object space scales with it, World space does
    not) under Cycles' default Bump Only: the surface is shaded with the bump it makes,
    as Cycles, on both devices (#19's measure, and 95 % of the lit pixels within 2 %:
    Cycles' taps follow the screen differentials); Displacement Only warns that the
    geometry is not displaced."""
    bpy = _bumps_as_cycles(fresh)
    mat = _displaced(bpy, "ShaderNodeDisplacement", space, 0.3, 0.8,
                     lambda tree: (_bump_height(tree, "noise"), "Height"))
    _displaced_as_cycles(bpy, tmp_path, mat, scale)
    mat.displacement_method = "DISPLACEMENT"
    warnings: list[str] = []
    material = ext("addon.blender_scene")._material(mat, None, warnings)
    assert len(warnings) == 1 and "Displacement Only" in warnings[0], warnings
    assert material.graph is None or material.graph.normal < 0


@pytest.mark.parametrize("space, scale", [("OBJECT", 2.0), ("WORLD", 2.0), ("OBJECT", 1.0), ("TANGENT", 1.0),
                                          ("TANGENT", 2.0)])
def test_a_vector_displacement_drawn_as_its_bump_as_cycles(fresh, gpu_ready, tmp_path, space, scale):
    """The Material Output's Displacement from a Vector Displacement node (a noise colour
    as the vector, Midlevel, Scale; Object and Tangent space scale with the object scaled
    2×, World space does not; Tangent space along the UV map's tangents) as the bump
    Cycles' Bump Only makes of it, on both devices (as the Displacement node's test)."""
    bpy = _bumps_as_cycles(fresh)
    mat = _displaced(bpy, "ShaderNodeVectorDisplacement", space, 0.45, 0.7, lambda tree: (
        _tex(tree, "ShaderNodeTexNoise", _coord(tree, "Generated"), Scale=2.5, Detail=1.0).outputs["Color"], "Vector"))
    _displaced_as_cycles(bpy, tmp_path, mat, scale)


def test_a_bumped_surface_seen_in_a_mirror_on_both_devices(fresh, gpu_ready):
    """A bumped floor seen in a mirror rig: the reflection's bump (its attributes'
    gradients in the mirror's world, its footprint along the reflected ray) is the same on
    both devices, and differs from the unbumped floor's reflection."""
    from test_bake import add_mirror, add_sun, build_wall_room

    bpy = build_wall_room(fresh)

    def build(tree):
        bsdf = _matte(tree)
        bump = tree.nodes.new("ShaderNodeBump")
        bump.inputs["Distance"].default_value = 0.6
        tree.links.new(_bump_height(tree, "wave"), bump.inputs["Height"])
        tree.links.new(bump.outputs[0], bsdf.inputs["Normal"])
        return bsdf.outputs[0]

    floor = bpy.data.objects["Floor"]
    floor.data.materials.clear()
    floor.data.materials.append(node_material(bpy, "Bumped", build))
    add_sun(bpy, 3.0)
    add_mirror(bpy, "Mirror", "Suzanne", "Cube", "Floor")
    scene = bpy.context.scene
    bake = ext("addon.bake")
    frames = {}
    for executor in ("REFERENCE", "GPU"):
        scene.stencil_passes.executor = executor
        frames[executor] = bake.bake_frame(scene)
    inside = frames["GPU"].mirror_mask == 1
    a, b = (frames[e].color[..., :3][inside].sum(axis=1) for e in ("REFERENCE", "GPU"))
    assert inside.sum() > 500
    assert np.mean(np.abs(a / b - 1.0) <= 0.01) > 0.98, np.quantile(np.abs(a / b - 1.0), 0.98)
    floor.data.materials[0] = node_material(bpy, "Flat", lambda tree: _matte(tree).outputs[0])
    bpy.context.view_layer.update()
    plain = bake.bake_frame(scene).color[..., :3][inside].sum(axis=1)
    assert np.mean(np.abs(plain / b - 1.0) > 0.05) > 0.2  # the bump shows in the mirror: a test that can fail


def test_view_layer_attributes_as_cycles_on_both_devices(fresh, gpu_ready, tmp_path):
    """Attribute nodes of type View Layer, as Cycles looks them up: a colour of the view
    layer (over the scene's of the same name), a float of the scene, a value of the world,
    an RNA path of the scene (``frame_current``) and a name no one has (0); a changed
    value shows in the next frame."""
    bpy = fresh

    def attribute(tree, name, out="Color"):
        node = tree.nodes.new("ShaderNodeAttribute")
        node.attribute_type, node.attribute_name = "VIEW_LAYER", name
        return node.outputs[out]

    def build(tree):
        add = tree.nodes.new("ShaderNodeMix")
        add.data_type, add.blend_type = "RGBA", "ADD"
        add.inputs["Factor"].default_value = 1.0
        tree.links.new(attribute(tree, "tint"), add.inputs[6])
        combine = tree.nodes.new("ShaderNodeCombineXYZ")
        tree.links.new(attribute(tree, "gain", "Fac"), combine.inputs[0])
        tree.links.new(_math(tree, "MULTIPLY", attribute(tree, "frame_current", "Fac"), 0.01), combine.inputs[1])
        tree.links.new(_math(tree, "ADD", attribute(tree, "haze", "Fac"), attribute(tree, "nobody", "Fac")),
                       combine.inputs[2])
        tree.links.new(combine.outputs[0], add.inputs[7])
        return _glow(tree, add.outputs[2])

    mat = node_material(bpy, "Layer attributes", build)
    _plane(bpy, mat)
    scene = bpy.context.scene
    scene.world = bpy.data.worlds.new("Hazy")
    if bpy.app.version < (5, 0, 0):
        scene.world.use_nodes = True
    scene.world.node_tree.nodes["Background"].inputs["Color"].default_value = (0, 0, 0, 1)
    scene.world["haze"] = 0.3
    scene["tint"] = (0.9, 0.9, 0.9)  # hidden by the view layer's
    scene["gain"] = 0.25
    scene.frame_current = 12
    layer = scene.view_layers[0]
    layer["tint"] = (0.1, 0.4, 0.2)
    cycles = _cycles(bpy, scene, tmp_path)
    lit = cycles.max(axis=2) > 0.05
    assert lit.sum() > 1000
    assert np.allclose(np.median(cycles[lit], axis=0), (0.35, 0.52, 0.5), atol=1e-3)  # the lookup as modelled
    _tiles_as_cycles(bpy, scene, tmp_path, cycles, "view layer attributes")
    layer["tint"] = (0.6, 0.1, 0.1)  # the next frame reads the new value
    scene.render.engine = "STENCIL_PASSES"
    ours = rgb_of(bpy, scene, tmp_path / "again.exr")
    assert np.allclose(np.median(ours[lit], axis=0), (0.85, 0.22, 0.4), atol=1e-3)


def test_the_normal_node_as_cycles_on_both_devices(fresh, gpu_ready, tmp_path):
    """The Normal node: its direction (normalised) and its Dot with the Geometry normal of
    a tilted, bumped-by-rotation set of tiles, glowing as Cycles shows them."""
    bpy = fresh

    def build(tree):
        node = tree.nodes.new("ShaderNodeNormal")
        node.outputs["Normal"].default_value = (0.3, -0.5, 0.8)
        tree.links.new(tree.nodes.new("ShaderNodeNewGeometry").outputs["Normal"], node.inputs["Normal"])
        mix = tree.nodes.new("ShaderNodeMix")
        mix.data_type = "VECTOR"
        mix.inputs["Factor"].default_value = 0.5
        tree.links.new(node.outputs["Normal"], mix.inputs[4])
        combine = tree.nodes.new("ShaderNodeCombineXYZ")
        tree.links.new(node.outputs["Dot"], combine.inputs[0])
        tree.links.new(combine.outputs[0], mix.inputs[5])
        return _glow(tree, mix.outputs[1])

    mat = node_material(bpy, "Normal node", build)
    plane = _plane(bpy, mat)
    plane.scale = (0.45, 0.45, 0.45)
    scene = bpy.context.scene
    scene.camera.data.ortho_scale = 4.0
    for name, x, tilt in (("Tile B", 1.1, 0.5), ("Tile C", -1.0, -0.7)):
        other = bpy.data.objects.new(name, plane.data)
        other.location, other.scale, other.rotation_euler = (x, 0.9, 0.0), plane.scale, (tilt, 0.3, 0.0)
        scene.collection.objects.link(other)
    bpy.context.view_layer.update()
    cycles = _cycles(bpy, scene, tmp_path)
    dots = {round(float(v), 3) for v in cycles[..., 0].reshape(-1) if v > 0.0}
    assert len(dots) >= 3  # each tile its own Dot (a test that can fail)
    _tiles_as_cycles(bpy, scene, tmp_path, cycles, "normal node")
