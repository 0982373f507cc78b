"""Pinhole field of view ↔ focal length, the one formula every source and the viewer use.

fov = 2·atan(size / (2·f)) per axis, in radians; size and f in pixels (ARCHITECTURE.md §2: the 9-D
camera target ends with fov_y, fov_x).
"""

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray


def fov_from_focal(size_px: Any, focal_px: Any) -> Any:
    """Field of view (radians) of an axis `size_px` pixels long with focal length `focal_px` pixels;
    scalars give a numpy float, arrays an array."""
    return 2 * np.arctan(size_px / (2 * focal_px))


def fov_yx(height: float, width: float, fy: float, fx: float) -> NDArray[np.float64]:
    """(fov_y, fov_x) in radians, the order of the camera target's last two values."""
    return np.array([fov_from_focal(height, fy), fov_from_focal(width, fx)])


def focal_from_fov(size_px: float, fov: float) -> float:
    """Focal length in pixels of an axis `size_px` long seen under `fov` radians (the viewer's pinhole)."""
    return size_px / (2 * math.tan(fov / 2))
