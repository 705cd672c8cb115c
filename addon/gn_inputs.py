"""Geometry-nodes modifier inputs across Blender versions.

Up to 5.1 a Nodes modifier keeps its inputs as ID properties (``mod["Socket_2"]``);
from 5.2 they are RNA properties (``mod.properties.inputs.Socket_2.value``), which do
not tag the object for an update when written.
"""

from __future__ import annotations

from typing import Any

import bpy

__all__ = ["drive", "drive_orthographic", "driver_path", "get_input", "set_input"]


def _inputs(mod: bpy.types.Modifier) -> Any:
    props = getattr(mod, "properties", None)
    return getattr(props, "inputs", None) if props is not None else None


def set_input(mod: bpy.types.Modifier, identifier: str, value: Any) -> None:
    inputs = _inputs(mod)
    if inputs is not None:
        getattr(inputs, identifier).value = value
    else:
        mod[identifier] = value


def get_input(mod: bpy.types.Modifier, identifier: str) -> Any:
    inputs = _inputs(mod)
    return getattr(inputs, identifier).value if inputs is not None else mod[identifier]


def driver_path(mod: bpy.types.Modifier, identifier: str) -> str:
    """The data path (from the object) a driver of that input uses."""
    if _inputs(mod) is not None:
        return f'modifiers["{mod.name}"].properties.inputs.{identifier}.value'
    return f'modifiers["{mod.name}"]["{identifier}"]'


def drive(owner: bpy.types.ID, path: str, id_type: str, target: bpy.types.ID, prop: str) -> None:
    """``owner.path`` := ``target.prop``: a driver that reads one property, no expression."""
    owner.driver_remove(path)
    fcurve = owner.driver_add(path)
    driver = fcurve.driver
    driver.type = "AVERAGE"
    var = driver.variables.new()
    var.name = "value"
    var.type = "SINGLE_PROP"
    var.targets[0].id_type = id_type
    var.targets[0].id = target
    var.targets[0].data_path = prop


def drive_orthographic(owner: bpy.types.ID, path: str, scene: bpy.types.Scene) -> None:
    """``owner.path`` := whether ``scene``'s camera is orthographic: a driver on that
    camera object's ``data.type`` (PERSP 0, ORTHO 1). Not on the scene: a driver reading
    the scene would re-evaluate its owner at every change of any scene setting (a bake
    switching the render engine included). Another camera made active later keeps the
    first one's type until the rig is rebuilt."""
    cam = scene.camera
    owner.driver_remove(path)
    if cam is not None and cam.type == "CAMERA":
        drive(owner, path, "OBJECT", cam, "data.type")
