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

# LeRobot feature names of an exported shard (ARCHITECTURE.md §5), by workspace frame-table column.
# Validity masks carry the `valid.` prefix: LeRobot gives every key starting with `observation.` the
# STATE type and every key starting with `action` the ACTION type, so a mask named like
# `observation.state_mask` would be normalized as a policy input (a bool subtraction error in
# lerobot-train) and `action_mask` would become a second action output. Keys with another prefix are
# loaded and batched by LeRobot but never fed to or predicted by its policies.
EXPORT_FEATURES: Final[dict[str, str]] = {
    "state": "observation.state",
    "state_mask": "valid.observation.state",
    "action": "action",
    "action_mask": "valid.action",
    "camera_pose": "observation.camera_pose",
    "camera_pose_valid": "valid.observation.camera_pose",
    "base_velocity": "observation.base_velocity",
    "base_velocity_valid": "valid.observation.base_velocity",
    "subtask_index": "subtask_index",
}
# exported value feature -> the exported feature that says where it is valid
EXPORT_VALIDITY: Final[dict[str, str]] = {
    EXPORT_FEATURES["state"]: EXPORT_FEATURES["state_mask"],
    EXPORT_FEATURES["action"]: EXPORT_FEATURES["action_mask"],
    EXPORT_FEATURES["camera_pose"]: EXPORT_FEATURES["camera_pose_valid"],
    EXPORT_FEATURES["base_velocity"]: EXPORT_FEATURES["base_velocity_valid"],
}
