"""End-effector pose columns → the 23-D state/action, as RoboCOIN's releases store them (and any LeRobot
dataset whose robot entry names pose columns instead of URDF joints).

Per arm a pose column holds `[x, y, z, ex, ey, ez]` (rotation "euler_xyz": SciPy's `as_euler("xyz")`,
extrinsic x-y-z in radians, RoboCOIN's convention) or `[x, y, z, qx, qy, qz, qw]` (rotation
"quat_xyzw"); a column of two arms' width is left then right, one of one arm's width is that arm (an
entry with one arm). The gripper column holds the opening, 0 = closed, 1 = fully open, clipped to
[0, 1] (a simulated replay overshoots slightly). NaN/inf, a quaternion whose norm is not 1 and a
column of another width are `PoseValueError`s naming the column, element and frame; a missing pose
state column is a `MissingColumnError`; a missing action or gripper column masks its dimensions.
"""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from scipy.spatial.transform import Rotation

import schemas
from core.settings import QUATERNION_TOLERANCE
from ingest.lerobot.errors import AnnotationError, MissingColumnError, PoseValueError

ROTATIONS = {"euler_xyz": 6, "quat_xyzw": 7}  # per-arm width of a pose column
ARM_BLOCKS = {"left": schemas.LEFT_EE_SLICE, "right": schemas.RIGHT_EE_SLICE}
GRIPPER_INDEX = {"left": schemas.LEFT_GRIPPER, "right": schemas.RIGHT_GRIPPER}


@dataclass(frozen=True)
class PoseColumns:
    """What an end-effector entry says: the arms that exist and the parquet columns holding their poses."""

    arms: tuple[str, ...]  # ("left", "right") or one of them, in that order
    pose_state: str
    pose_action: str
    gripper_state: str
    gripper_action: str
    rotation: str  # a key of ROTATIONS
    reference_frame: str


def matrix(table: pa.Table, column: str, dtype=np.float64) -> np.ndarray:
    """A list (or scalar) column as an [N, W] array; every row must hold the same number of values."""
    col = table.column(column).combine_chunks()
    n = len(col)
    if col.null_count:
        row = int(np.argmax(col.is_null().to_numpy(zero_copy_only=False)))
        raise PoseValueError(f"column {column}: frame {row} has no value ({col.null_count} of {n} frames)")
    if pa.types.is_fixed_size_list(col.type):
        width, flat = col.type.list_size, col.flatten()
    elif pa.types.is_list(col.type) or pa.types.is_large_list(col.type):
        lengths = pc.list_value_length(col).to_numpy(zero_copy_only=False)
        if n and (lengths != lengths[0]).any():
            row = int(np.argmax(lengths != lengths[0]))
            raise PoseValueError(f"column {column}: frame {row} has {lengths[row]} values, frame 0 has {lengths[0]}")
        width, flat = (int(lengths[0]) if n else 0), col.flatten()
    else:
        width, flat = 1, col
    if flat.null_count and np.dtype(dtype).kind != "f":
        raise AnnotationError(f"column {column}: {flat.null_count} null entries")
    values = flat.to_numpy(zero_copy_only=False)
    return np.asarray(values, dtype=dtype).reshape(n, width)


def check_finite(values: np.ndarray, column: str, names: list[str] | None) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        row, col = (int(i) for i in np.argwhere(bad)[0])
        label = names[col] if names and col < len(names) else f"element {col}"
        value = "NaN" if np.isnan(values[row, col]) else str(values[row, col])
        frames = int(bad.any(axis=1).sum())
        raise PoseValueError(
            f"column {column}: {value} in {label} at frame {row} (non-finite values in {frames} frame(s))"
        )


def per_arm(values: np.ndarray, width: int, arms: tuple[str, ...], column: str) -> dict[str, np.ndarray]:
    if values.shape[1] == 2 * width:
        return {"left": values[:, :width], "right": values[:, width:]}
    if values.shape[1] == width and len(arms) == 1:
        return {arms[0]: values}
    raise PoseValueError(
        f"column {column} has {values.shape[1]} values per frame; expected {2 * width} (left then right)"
        + (f" or {width} for a single-arm platform" if len(arms) == 1 else "")
    )


def _rotation(values: np.ndarray, rotation: str, column: str, arm: str) -> np.ndarray:
    """The arm's rotation part → xyzw quaternions; a quaternion must have norm 1 (within tolerance)."""
    if rotation == "euler_xyz":
        return Rotation.from_euler("xyz", values).as_quat()
    norms = np.linalg.norm(values, axis=1)
    bad = np.abs(norms - 1.0) > QUATERNION_TOLERANCE
    if bad.any():
        row = int(np.argmax(bad))
        raise PoseValueError(
            f"column {column}: {arm} arm quaternion (xyzw) at frame {row} has norm {norms[row]:.4f}, expected 1 "
            f"(within {QUATERNION_TOLERANCE}; non-unit in {int(bad.sum())} frame(s))"
        )
    return values / norms[:, None]


def end_effector_vector(
    table: pa.Table, names_of: Callable[[str], list[str] | None], poses: PoseColumns, entry: str, kind: str
) -> tuple[np.ndarray, np.ndarray]:
    """The 23-D state (kind "state") or action and its mask from an entry's columns. `entry` names the
    settings table to change in the missing-column message ("[robot.X]")."""
    n = table.num_rows
    values, mask = np.zeros((n, schemas.STATE_DIM)), np.zeros((n, schemas.STATE_DIM), dtype=bool)
    pose_column = poses.pose_state if kind == "state" else poses.pose_action
    gripper_column = poses.gripper_state if kind == "state" else poses.gripper_action
    if pose_column in table.column_names:
        raw = matrix(table, pose_column)
        check_finite(raw, pose_column, names_of(pose_column))
        split = per_arm(raw, ROTATIONS[poses.rotation], poses.arms, pose_column)
        for arm in poses.arms:
            block = ARM_BLOCKS[arm]
            values[:, block.start : block.start + 3] = split[arm][:, :3]
            values[:, block.start + 3 : block.stop] = _rotation(split[arm][:, 3:], poses.rotation, pose_column, arm)
            mask[:, block] = True
    elif kind == "state":
        raise MissingColumnError(
            f"no column {pose_column!r} (end-effector poses, required); the parquet has "
            f"{', '.join(table.column_names)}. If this robot stores them under another name, set pose_state in "
            f"{entry} of a file passed with --settings FILE"
        )
    if gripper_column in table.column_names:
        raw = matrix(table, gripper_column)
        check_finite(raw, gripper_column, names_of(gripper_column))
        split = per_arm(raw, 1, poses.arms, gripper_column)
        for arm in poses.arms:
            values[:, GRIPPER_INDEX[arm]] = np.clip(split[arm][:, 0], 0.0, 1.0)
            mask[:, GRIPPER_INDEX[arm]] = True
    return values, mask
