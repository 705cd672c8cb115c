"""Process-wide caches: GPU devices by (size, format), freed on unload and file load."""

from __future__ import annotations

from typing import Any

_DEVICES: dict[tuple[int, int, str], Any] = {}


def gpu_device(width: int, height: int, depth_format: str) -> Any:
    """A cleared ``GPUDevice`` of that size (reused between renders of one size)."""
    from .gpu.executor import GPUDevice

    key = (width, height, depth_format)
    device = _DEVICES.get(key)
    if device is None:
        device = GPUDevice(width, height, depth_format)
        _DEVICES[key] = device
    else:
        device.reset()
    return device


def free_devices() -> None:
    for device in _DEVICES.values():
        device.free()
    _DEVICES.clear()
    try:
        from .gpu import shaders
    except ImportError:  # pragma: no cover
        return
    shaders.free_shaders()
