"""Pure, Blender-free core of Stencil Passes (numpy only).

Conventions used throughout:
- Matrices are float64 and act on column vectors (``M @ v``), like Blender's.
- Clip space is Direct3D's: a vertex is visible when -w <= x, y <= w and 0 <= z <= w.
- Images are indexed ``[row, column]`` with row 0 at the top.
"""

# The pass model first: ``passes`` and ``execution`` import each other (see passes.py).
from . import passes as passes
