"""The one exception type for what a user can fix.

Every error whose message tells the user what to change (an object, a setting, a
path, a size) is a ``StencilPassesError``; operators catch exactly this type and report
it. Anything else is a programming error and surfaces as a traceback.
"""

from __future__ import annotations

__all__ = ["StencilPassesError", "TargetSizeError"]

# D3D12's largest 2D render target (D3D12_REQ_TEXTURE2D_U_OR_V_DIMENSION).
D3D12_MAX_TEXTURE_DIMENSION = 16384


class StencilPassesError(Exception):
    """Bad input the user can fix; the message names the object or setting and the fix."""


class TargetSizeError(StencilPassesError, ValueError):
    """A render-target size a device cannot hold."""
