"""Geometry-nodes modifier inputs across Blender versions.

Up to 5.1 a Nodes modifier keeps its inputs as ID properties (``mod["Socket_2"]``);
from 5.2 they are RNA properties (``mod.properties.inputs.Socket_2.value``), which do
not tag the object for an update when written.
"""

from __future__ import annotations

from typing import Any

import bpy

__all__ = ["driver_path", "get_input", "set_input"]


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
