"""Quality figures and clips of an episode, vectorised over its frame arrays.

The same function serves every converter at ingest (from the arrays it already holds) and `curate`
on an existing workspace (`curation.quality` reads the frame tables), so the catalog figures never
depend on which path made them.

- A **clip** is a stretch a trainer can use. Human: a run of consecutive frames with a valid camera
  pose, at least one training window long (history + action chunk, from `WindowSpec`: 98 frames by
  default), so a lost track in the middle of an episode makes two clips instead of losing the episode
  and no window is anchored on a pose that does not exist. Robot: the whole episode when it has any
  supervised action (robot camera poses come from kinematics or are absent, and a short robot episode
  still trains with padding).
- Camera jumps are the largest frame-to-frame translation (m) and rotation (rad) between consecutive
  frames that both have a valid camera pose: SLAM relocalisations show up here.
- Wrist coverage: the fraction of frames where the left or the right wrist (robot: end-effector) pose
  is supervised in the state. Action coverage: frames with any supervised action dimension.
"""

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pyarrow as pa
from numpy.typing import ArrayLike, NDArray

import schemas
from transforms import se3
from transforms.window import WindowSpec

QUALITY_COLUMNS = (
    "camera_pose_valid_fraction",
    "max_camera_position_jump_m",
    "max_camera_rotation_jump_rad",
    "longest_valid_run",
    "wrist_coverage",
    "has_task_text",
    "has_subtask_text",
    "has_action",
    "clip_min_frames",
    "clips",
)


def window_frames(spec: WindowSpec = WindowSpec()) -> int:
    """Frames one training window spans: from its earliest history frame to the chunk's last action
    (offsets −48..0 and a 50-step chunk: 48 + 50 = 98)."""
    earliest = min(0, *spec.history_offsets)
    latest = max(spec.chunk_length - 1, *spec.history_offsets)
    return latest - earliest + 1


def valid_runs(valid: ArrayLike) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Start and exclusive end of every run of True."""
    padded = np.concatenate([[False], np.asarray(valid, dtype=bool), [False]])
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return edges[0::2], edges[1::2]


def _segment_max(values: NDArray[np.float64], starts: NDArray[np.intp], ends: NDArray[np.intp]) -> NDArray[np.float64]:
    """max(values[s:e]) per segment, 0 for an empty one."""
    out = np.zeros(len(starts))
    nonempty = ends > starts
    if nonempty.any():
        padded = np.append(np.asarray(values, dtype=np.float64), 0.0)  # so an end may equal len(values)
        bounds = np.stack([starts[nonempty], ends[nonempty]], axis=1).ravel()
        out[nonempty] = np.maximum.reduceat(padded, bounds)[::2]
    return out


def _segment_mean(flags: NDArray[np.bool_], starts: NDArray[np.intp], ends: NDArray[np.intp]) -> NDArray[np.float64]:
    total = np.concatenate([[0], np.cumsum(np.asarray(flags, dtype=np.int64))])
    length = np.maximum(ends - starts, 1)
    mean: NDArray[np.float64] = (total[ends] - total[starts]) / length
    return mean


def camera_steps(
    camera_pose: NDArray[np.float64], camera_valid: NDArray[np.bool_]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Translation (m) and rotation (rad) from frame i to i+1, 0 where either pose is invalid."""
    n = len(camera_valid)
    position, rotation = np.zeros(max(n - 1, 0)), np.zeros(max(n - 1, 0))
    both = camera_valid[1:] & camera_valid[:-1]
    if both.any():
        pose = np.asarray(camera_pose, dtype=np.float64)
        position[both] = np.linalg.norm(pose[1:, :3][both] - pose[:-1, :3][both], axis=1)
        rotation[both] = se3.rotation_angle_between(pose[1:, 3:7][both], pose[:-1, 3:7][both])
    return position, rotation


def _clip_spans(
    embodiment: str,
    run_starts: NDArray[np.intp],
    run_ends: NDArray[np.intp],
    action: NDArray[np.bool_],
    frames: int,
    min_frames: int,
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """[start, end) of an episode's clips: for humans its valid camera runs of at least one window,
    for robots the whole episode when it has actions."""
    if embodiment == "human":
        long_enough = run_ends - run_starts >= min_frames
        return run_starts[long_enough], run_ends[long_enough]
    if action.any() and frames:
        return np.array([0]), np.array([frames])
    return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)


def episode_quality(
    *,
    embodiment: str,
    state_mask: ArrayLike,
    action_mask: ArrayLike,
    camera_pose: ArrayLike | None,
    camera_pose_valid: ArrayLike | None,
    task: str | None,
    subtasks: Sequence[Mapping[str, Any]] | None,
    spec: WindowSpec = WindowSpec(),
) -> dict[str, Any]:
    """The catalog's quality columns (`QUALITY_COLUMNS`) of one episode."""
    state = np.asarray(state_mask, dtype=bool)
    n = len(state)
    camera_valid: NDArray[np.bool_]
    pose: NDArray[np.float64]
    if camera_pose is None or camera_pose_valid is None:
        camera_valid, pose = np.zeros(n, dtype=bool), np.zeros((n, schemas.CAMERA_POSE_DIM))
    else:
        camera_valid, pose = np.asarray(camera_pose_valid, dtype=bool), np.asarray(camera_pose, dtype=np.float64)
    wrist = np.all(state[:, schemas.LEFT_EE_SLICE], axis=1) | np.all(state[:, schemas.RIGHT_EE_SLICE], axis=1)
    action = np.any(np.asarray(action_mask, dtype=bool), axis=1)
    min_frames = window_frames(spec)

    run_starts, run_ends = valid_runs(camera_valid)
    starts, ends = _clip_spans(embodiment, run_starts, run_ends, action, n, min_frames)
    step_position, step_rotation = camera_steps(pose, camera_valid)
    step_ends = np.maximum(ends - 1, starts)  # a clip [s, e) holds the steps s .. e-2
    spans = [s for s in (subtasks or []) if (s.get("text") or "").strip()]
    span_start = np.array([s["start"] for s in spans], dtype=np.int64)
    span_end = np.array([s["end"] for s in spans], dtype=np.int64)
    overlaps = (span_start[None, :] < ends[:, None]) & (span_end[None, :] > starts[:, None])
    clips = {
        "start": starts.astype(np.int32),
        "end": ends.astype(np.int32),
        "camera_valid_fraction": _segment_mean(camera_valid, starts, ends),
        "max_camera_position_jump_m": _segment_max(step_position, starts, step_ends),
        "max_camera_rotation_jump_rad": _segment_max(step_rotation, starts, step_ends),
        "wrist_coverage": _segment_mean(wrist, starts, ends),
        "action_coverage": _segment_mean(action, starts, ends),
        "has_subtask_text": overlaps.any(axis=1),
    }
    return {
        "camera_pose_valid_fraction": float(camera_valid.mean()) if n else 0.0,
        "max_camera_position_jump_m": float(step_position.max(initial=0.0)),
        "max_camera_rotation_jump_rad": float(step_rotation.max(initial=0.0)),
        "longest_valid_run": int((run_ends - run_starts).max(initial=0)),
        "wrist_coverage": float(wrist.mean()) if n else 0.0,
        "has_task_text": bool((task or "").strip()),
        "has_subtask_text": bool(spans),
        "has_action": bool(action.any()),
        "clip_min_frames": min_frames,
        "clips": pa.Table.from_pydict(clips, schema=pa.schema(list(schemas.CLIP))).to_pylist(),
    }
