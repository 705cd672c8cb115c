"""Everything the extension hooks into Blender at run time, in one place, so that
unregister can remove all of it and the tests can check that it did.

App handlers: free the GPU devices and the mesh cache before a file loads, and track
changes (depsgraph updates, frame changes) so cached meshes are re-read when they may
have changed. Draw handlers and msgbus subscriptions go through ``add_draw_handler``
and ``subscribe`` so that ``registered()`` lists them and ``unregister()`` removes them.
"""

from __future__ import annotations

from typing import Any

import bpy

from . import runtime

# (space type, handle, region type) of every draw handler added through add_draw_handler.
_DRAW_HANDLERS: list[tuple[Any, Any, str]] = []
# The owner object of every msgbus subscription made through subscribe.
_MSGBUS_OWNER = object()
_MSGBUS_KEYS: list[Any] = []


@bpy.app.handlers.persistent
def _free_gpu_on_load(*_args: object) -> None:
    from . import viewport

    viewport.free()  # cached composites and their textures belong to the old file
    runtime.free_devices()
    runtime.free_meshes()


def rigid_rig_updates(changes: list[tuple[str, bool]]) -> list[tuple[str, bool]]:
    """``changes`` (object name, geometry changed) with a rig reflection's geometry
    change turned into a move when its source only moved and its mirror kept its shape:
    the reflection is then R · (the moved source), a rigid motion of what was read
    (``blender_scene`` moves the cached mesh by it instead of reading it again)."""
    geometry = dict(changes)
    out = []
    for name, changed_geometry in changes:
        obj = bpy.data.objects.get(name) if changed_geometry else None
        settings = getattr(obj, "stencil_passes", None)
        if settings is not None and settings.rig_kind == "REFLECTION":
            source, mirror = settings.rig_source, settings.rig_plane
            if source is not None and mirror is not None:
                moved = [geometry.get(o.name) for o in (source, mirror)]
                # Only moves among them, and at least one (else something else changed it).
                if False in moved and True not in moved:
                    changed_geometry = False
        out.append((name, changed_geometry))
    return out


@bpy.app.handlers.persistent
def _track_updates(_scene: object, depsgraph: bpy.types.Depsgraph) -> None:
    if depsgraph.mode == "RENDER":
        return  # a render's own depsgraph reports everything as new; its readings are keyed by content
    runtime.note_any_change()  # a setting, a material, a selection: redraw the composite
    changes = [(update.id.original.name, update.is_updated_geometry) for update in depsgraph.updates
               if isinstance(update.id, bpy.types.Object) and (update.is_updated_geometry or update.is_updated_transform)]
    for name, geometry in rigid_rig_updates(changes):
        runtime.note_object_changed(name, geometry)
    for update in depsgraph.updates:
        changed = update.id
        if isinstance(changed, bpy.types.Object):
            continue
        elif isinstance(changed, (bpy.types.Collection, bpy.types.Scene)):
            # Membership changes: every object whose evaluated mesh changes with them
            # reports its own update.
            continue
        elif not update.is_updated_geometry:
            continue
        elif isinstance(changed, (bpy.types.Mesh, bpy.types.Curve, bpy.types.MetaBall)):
            data = changed.original
            for obj in bpy.data.objects:  # its users report themselves too; to be sure
                if obj.data == data:
                    runtime.note_object_changed(obj.name)
        else:
            runtime.note_everything_changed()  # a node group, a texture...: be safe


@bpy.app.handlers.persistent
def _track_frame(scene: bpy.types.Scene, depsgraph: bpy.types.Depsgraph | None = None, *_args: object) -> None:
    # The frame change's depsgraph lists exactly what the new frame re-evaluated
    # (animated objects, their dependents such as a rig's reflections, time-dependent
    # modifiers): only those are re-read; a static scene keeps every cached mesh.
    changed: list[tuple[str, bool]] | None = None
    # A render's own depsgraph reports every object as updated (it is new): only the
    # viewport depsgraph's list says what the frame change changed.
    if depsgraph is not None and depsgraph.mode == "VIEWPORT":
        changed = []
        for update in depsgraph.updates:
            changed_id = update.id
            if isinstance(changed_id, bpy.types.Object):
                if update.is_updated_transform or update.is_updated_geometry:
                    changed.append((changed_id.original.name, update.is_updated_geometry))
            elif isinstance(changed_id, (bpy.types.Scene, bpy.types.Collection, bpy.types.Action,
                                         bpy.types.Mesh, bpy.types.Curve, bpy.types.MetaBall)):
                continue  # membership, keys; a changed mesh's objects report themselves
            elif update.is_updated_geometry:
                changed = None  # a node group, a texture...: be safe
                break
    runtime.note_frame(scene.name, (scene.frame_current, scene.frame_subframe),
                       rigid_rig_updates(changed) if changed is not None else None)


_APP_HANDLERS = (
    ("load_pre", _free_gpu_on_load),
    ("depsgraph_update_post", _track_updates),
    ("frame_change_post", _track_frame),
)


def add_draw_handler(space: Any, callback: Any, args: tuple[Any, ...], region: str, event: str) -> Any:
    handle = space.draw_handler_add(callback, args, region, event)
    _DRAW_HANDLERS.append((space, handle, region))
    return handle


def subscribe(key: Any, notify: Any, args: tuple[Any, ...] = ()) -> None:
    bpy.msgbus.subscribe_rna(key=key, owner=_MSGBUS_OWNER, args=args, notify=notify)
    _MSGBUS_KEYS.append(key)


def registered() -> dict[str, list[str]]:
    """What is hooked in now: app handlers, draw handlers, msgbus subscriptions."""
    apps = [f"{name}:{fn.__name__}" for name, fn in _APP_HANDLERS if fn in getattr(bpy.app.handlers, name)]
    return {
        "app_handlers": apps,
        "draw_handlers": [f"{space.__name__}:{region}" for space, _handle, region in _DRAW_HANDLERS],
        "msgbus": [repr(key) for key in _MSGBUS_KEYS],
    }


def register() -> None:
    for name, fn in _APP_HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if fn not in handlers:
            handlers.append(fn)
    runtime.free_meshes()
    runtime.tracking = True
    if not _DRAW_HANDLERS:  # once; drawing itself waits for the composite toggle
        from . import viewport

        add_draw_handler(bpy.types.SpaceView3D, viewport.draw_callback, (), "WINDOW", "POST_VIEW")


def unregister() -> None:
    for name, fn in _APP_HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        while fn in handlers:
            handlers.remove(fn)
    for space, handle, region in reversed(_DRAW_HANDLERS):
        space.draw_handler_remove(handle, region)
    _DRAW_HANDLERS.clear()
    from . import viewport

    viewport.free()
    bpy.msgbus.clear_by_owner(_MSGBUS_OWNER)
    _MSGBUS_KEYS.clear()
    runtime.tracking = False
    runtime.free_meshes()
    runtime.free_devices()
