# SPDX-License-Identifier: GPL-3.0-or-later
"""Stencil Passes: stencil mirrors and planar shadows on an exact D3D12 depth/stencil model.

Only register() and unregister() live here; the code is in addon/ and operators/.
Nothing here touches the GPU: it is initialised lazily on first use.
"""

from __future__ import annotations


def register() -> None:
    from . import operators
    from .addon import engine, handlers, properties, ui

    properties.register()
    engine.register()
    operators.register()
    ui.register()
    handlers.register()


def unregister() -> None:
    from . import operators
    from .addon import engine, handlers, properties, ui

    handlers.unregister()
    ui.unregister()
    operators.unregister()
    engine.unregister()
    properties.unregister()
