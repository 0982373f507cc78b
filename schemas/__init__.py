"""The data contract as code: vector layouts, Arrow schemas and conventions every stage imports.

See ARCHITECTURE.md §2–§3. Nothing here depends on any other activescale package.
"""

from schemas.layout import (
    BASE_VELOCITY_NAMES,
    CAMERA_POSE_DIM,
    CAMERA_POSE_NAMES,
    CAMERA_ROLES,
    CAMERA_SLICE,
    EXPORT_FEATURES,
    EXPORT_VALIDITY,
    LEFT_EE_SLICE,
    LEFT_GRIPPER,
    RIGHT_EE_SLICE,
    RIGHT_GRIPPER,
    STATE_DIM,
    STATE_NAMES,
)
from schemas.tables import (
    CAMERA,
    CLIP,
    EPISODE,
    FAILURE,
    FRAME,
    SELECTION,
    SUBTASK,
    TAG_REASON,
    camera_frame_columns,
    frame_schema_with,
)

__all__ = [
    "BASE_VELOCITY_NAMES",
    "CAMERA",
    "CAMERA_POSE_DIM",
    "CAMERA_POSE_NAMES",
    "CAMERA_ROLES",
    "CAMERA_SLICE",
    "CLIP",
    "EPISODE",
    "EXPORT_FEATURES",
    "EXPORT_VALIDITY",
    "FAILURE",
    "FRAME",
    "LEFT_EE_SLICE",
    "LEFT_GRIPPER",
    "RIGHT_EE_SLICE",
    "RIGHT_GRIPPER",
    "STATE_DIM",
    "STATE_NAMES",
    "SELECTION",
    "SUBTASK",
    "TAG_REASON",
    "camera_frame_columns",
    "frame_schema_with",
]
