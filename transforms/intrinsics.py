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


def intrinsics_problem(
    fx: float | None, fy: float | None, cx: float | None, cy: float | None, width: int, height: int
) -> str | None:
    """Why pinhole intrinsics cannot be those of a `width`×`height` image, or None: focal lengths that
    are not finite and positive, or a principal point outside the image (the intrinsics of another
    image size, e.g. a video stored scaled down, whose field of view they would get wrong)."""
    if fx is None or fy is None:
        return None  # none given: nothing to judge
    if not (math.isfinite(fx) and math.isfinite(fy) and fx > 0 and fy > 0):
        return f"focal lengths fx={fx}, fy={fy} are not finite positive numbers"
    if cx is not None and cy is not None and not (0 <= cx <= width and 0 <= cy <= height):
        return (
            f"principal point ({cx:g}, {cy:g}) lies outside the {width}x{height} image: the intrinsics are "
            "another image size's"
        )
    return None
