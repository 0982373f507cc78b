"""Vector layouts (ARCHITECTURE.md §2.1): the 23-D state/action and the 9-D camera-pose target."""

from typing import Final

POSE_FIELDS: Final = ("x", "y", "z", "qx", "qy", "qz", "qw")  # quaternion xyzw (scipy order)

STATE_DIM: Final = 23
LEFT_EE_SLICE: Final = slice(0, 7)
RIGHT_EE_SLICE: Final = slice(7, 14)
CAMERA_SLICE: Final = slice(14, 21)
LEFT_GRIPPER: Final = 21
RIGHT_GRIPPER: Final = 22

STATE_NAMES: Final[tuple[str, ...]] = (
    *(f"left_ee.{f}" for f in POSE_FIELDS),
    *(f"right_ee.{f}" for f in POSE_FIELDS),
    *(f"camera.{f}" for f in POSE_FIELDS),
    "left_gripper.opening",
    "right_gripper.opening",
)

CAMERA_POSE_DIM: Final = 9
CAMERA_POSE_NAMES: Final[tuple[str, ...]] = (*POSE_FIELDS, "fov_y", "fov_x")

BASE_VELOCITY_NAMES: Final = ("v", "omega")

# Camera roles every source maps its streams onto; "front" is the active/head camera.
CAMERA_ROLES: Final = ("front", "left_wrist", "right_wrist")

assert len(STATE_NAMES) == STATE_DIM
assert len(CAMERA_POSE_NAMES) == CAMERA_POSE_DIM
