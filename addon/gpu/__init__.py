"""The pass sequences executed with Blender's ``gpu`` module (no stencil in ``gpu``:
it is emulated with integer images). Import this package only where ``gpu`` exists."""
