"""Blender glue of Stencil Passes. ``addon.core`` is the pure part (numpy only)."""
