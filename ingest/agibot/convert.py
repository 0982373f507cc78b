"""One AgiBot World episode → workspace: proprio_stats.h5 + camera JSONs → 23-D frame table; mp4s copied.

Mapping (robot_formats.md §1.5–1.8, ARCHITECTURE.md §2.1), frame = the robot frame shared by the flange
poses and the head-camera extrinsics:
- state 0–13: `state/end/position`, `state/end/orientation` (xyzw, kept in that order) per arm, times the
  configured tool pose (identity = the flange).
- state 14–20: head camera pose from the per-frame aligned extrinsics (camera→base); masked when the
  episode has none.
- state 21/22: `state/effector/position` (mm, larger = more open) / full opening → [0, 1], 1 = open.
  Dexterous-hand episodes (12 hand joints) have no gripper: masked.
- action 0–13: `action/end/*`, 21/22: 1 − `action/effector/position` (AgiBot: 0 = open, 1 = closed),
  each placed on its frames by `action/<part>/index`; frames never commanded are masked, not filled.
  Action 14–20 is the realized head-camera pose at t+1 (the camera is commanded in head joint space).
- base (v, ω): `action/robot/velocity` on its `action/robot/index` frames.
- A2D layout (chosen where the file has `state/left_effector/position` / `state/right_effector/position`,
  [N, 1] each, and no `state/effector/position`): the same mapping with one key per gripper; its state
  reading is 0 mm open (`gripper.a2d_state_open_at`), so state 21/22 = 1 − mm / full opening. Empty `(0,)`
  datasets, which A2D files hold for every sensor the robot lacks, are absent.
Frames are the source's own 30 Hz frames: camera frame k is row k, and each mp4 must hold exactly N frames.
"""

import io
import json
import logging
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa

import schemas
from core.digest import sha256_digest
from core.video import VideoError, probe
from core.workspace import Workspace
from ingest.agibot import AgibotJob
from ingest.agibot.errors import (
    ActionLongerThanStateError,
    CameraParameterError,
    H5LayoutError,
    MissingFileError,
    SimulatedDataError,
    TarMemberError,
)
from ingest.agibot.layout import LABEL_KEYS, TASK_INFO_FILE, EpisodeFiles, FileRef
from ingest.agibot.settings import AgibotConfig
from ingest.converter import Outcome
from ingest.writer import (
    CameraFile,
    EpisodeArrays,
    EpisodeDataError,
    EpisodeMeta,
    VideoFileError,
    spans_to_subtask_index,
    write_episode,
)
from schemas.arrow import fixed_list
from transforms import se3
from transforms.intrinsics import fov_yx, intrinsics_problem

SOURCE = "agibot"
CONVERTER_VERSION = "agibot-1"
log = logging.getLogger(__name__)

RAW_COLUMNS = [
    pa.field("agibot.timestamp_ns", pa.int64()),  # the source's /timestamp
    pa.field("agibot.state.joint.position", pa.list_(pa.float32(), 14)),  # rad, left 7 then right 7
    pa.field("agibot.state.effector.position", pa.list_(pa.float32())),  # 2 grippers (mm) or 12 hand joints
    pa.field("agibot.state.head.position", pa.list_(pa.float32(), 2)),  # yaw, pitch (rad)
    pa.field("agibot.state.waist.position", pa.list_(pa.float32(), 2)),  # pitch (rad), lift (m)
    pa.field("agibot.state.robot.position", pa.list_(pa.float32(), 3)),  # base in odometry frame (m)
    pa.field("agibot.state.robot.orientation", pa.list_(pa.float32(), 4)),  # xyzw
    pa.field("agibot.action.joint.position", pa.list_(pa.float32(), 14)),
    pa.field("agibot.action.joint.valid", pa.bool_()),
    pa.field("agibot.action.head.position", pa.list_(pa.float32(), 2)),
    pa.field("agibot.action.head.valid", pa.bool_()),
]
FRAME_SCHEMA = schemas.frame_schema_with(RAW_COLUMNS)


def _inputs(job: AgibotJob) -> list[FileRef]:
    files = job.files
    refs = [files.proprio, *files.camera_params.values()]
    refs += [files.videos[stem] for stem in job.config.cameras.values() if stem in files.videos]
    return [r for r in refs if r is not None]


def convert(job: AgibotJob) -> Outcome:
    """One episode of the release (`ingest.converter.ingest_episode` runs it and locates its errors)."""
    files, cfg = job.files, job.config
    if files.unsafe_members:
        tail = (
            " — nothing of this episode was ingested"
            if files.episode_id >= 0
            else " — these name no episode and were skipped"
        )
        raise TarMemberError("; ".join(files.unsafe_members) + tail)
    if files.proprio is None:
        raise MissingFileError("no proprio_stats.h5 for this episode in the release")
    ws = Workspace(job.workspace)
    # Parts named by file name, not by the path as typed, so the same release named another way
    # (absolute, from another folder) is skipped; the task_info entry too: fixed subtask labels re-ingest.
    entry = json.dumps({k: v for k, v in (job.task or {}).items() if k != TASK_INFO_FILE}, sort_keys=True)
    parts = [(r.name, r.open) for r in _inputs(job)] + [("task_info entry", lambda: io.BytesIO(entry.encode()))]
    content_hash = sha256_digest(parts)
    if job.unchanged(ws, content_hash):
        return Outcome("skipped")

    cameras = _camera_files(files, cfg)
    front = next(c for c in cameras if c.role == "front")
    front_size = _front_size(files.videos[cfg.cameras["front"]], front)
    front = _checked_intrinsics(front, front_size)
    cameras = [front if c.role == "front" else c for c in cameras]
    try:
        with files.proprio.open() as raw, h5py.File(raw, "r") as h5:
            arrays = _episode_arrays(h5, files, cfg, front, front_size)
    except OSError as exc:
        raise H5LayoutError(f"{files.proprio.label}: not a readable HDF5 file ({exc})") from exc

    task = job.task or {}
    n = arrays.frames
    spans = subtask_spans(task, n, job.episode_id)
    arrays.subtask_index = spans_to_subtask_index(spans, n)
    extra_cameras = [
        {"role": stem, "topic": ref.label, "media_path": None}
        for stem, ref in sorted(files.videos.items())
        if stem not in cfg.cameras.values()
    ]
    meta = EpisodeMeta(
        action_next_frame_dims=list(range(14, 21)),  # the head camera's realized pose at t+1
        episode_id=job.episode_id,
        source=SOURCE,
        robot_type=cfg.robot_type,
        fps=cfg.fps,
        task=str(task.get("task_name", "")),
        reference_frame=cfg.reference_frame,
        input_path=job.input_path,
        content_hash=content_hash,
        converter_version=CONVERTER_VERSION,
        licence=cfg.licence,
        subtasks=spans,
        scene_text=str(task.get("init_scene_text", "")),
        start_time_ns=int(arrays.extra["agibot.timestamp_ns"][0].as_py()),
    )
    return Outcome("ingested", write_episode(ws, meta, arrays, cameras, FRAME_SCHEMA, extra_cameras))


def _camera_files(files: EpisodeFiles, cfg: AgibotConfig) -> list[CameraFile]:
    """The mapped streams of `[cameras]`, each with its intrinsics from the release's parameters."""
    cameras = []
    for role, stem in cfg.cameras.items():
        ref = files.videos.get(stem)
        if ref is None:
            raise MissingFileError(
                f"no videos/{stem}.mp4 for camera role {role!r} (have {sorted(files.videos)}); "
                f"map another stream in [cameras] of --settings FILE (dexterous-hand tasks record hand_*_fisheye_color)"
            )
        intr = _intrinsics(files, cfg.intrinsics.get(role))
        cameras.append(
            CameraFile(
                role=role,
                label=ref.label,
                path=Path(ref.path) if ref.member is None else None,
                open=ref.open if ref.member is not None else None,
                fx=intr.get("fx"),
                fy=intr.get("fy"),
                cx=intr.get("ppx"),
                cy=intr.get("ppy"),
                distortion_model="plumb_bob" if intr else "",
                distortion=tuple(float(intr[k]) for k in ("k1", "k2", "p1", "p2", "k3") if k in intr),
            )
        )
    return cameras


def _front_size(ref: FileRef, front: CameraFile) -> tuple[int, int]:
    """(width, height) of the front video, for its field of view; an empty or unreadable file fails here."""
    if ref.nbytes == 0:
        raise VideoFileError(f"{front.label}: the video file is empty (0 bytes)")
    try:
        with ref.open() as f:
            info = probe(f)
    except VideoError as exc:
        raise VideoFileError(f"{front.label}: unreadable or truncated video ({exc})") from exc
    return info.width, info.height


def subtask_spans(task: dict, n: int, episode_id: str) -> list[dict]:
    """`label_info.action_config` segments [start_frame, end_frame) → subtask spans (either spelling of
    label_info). Where an episode's entry has no segments, or a segment cannot be placed, a warning
    names the task_info file and the episode: subtasks are never lost without a word."""
    where = f"{task.get(TASK_INFO_FILE, 'task_info')}: episode {episode_id}"
    if not task:
        log.warning("%s: no task_info entry lists this episode; it has no task text or subtasks", where)
        return []
    key = next((k for k in LABEL_KEYS if k in task), None)
    if key is None:
        log.warning("%s: the entry has no label_info (nor lable_info); the episode has no subtasks", where)
        return []
    segments = (task[key] or {}).get("action_config") if isinstance(task[key], dict) else None
    if segments is None:
        log.warning("%s: %s has no action_config; the episode has no subtasks", where, key)
        return []
    spans = []
    for i, seg in enumerate(segments):
        try:
            start, end = int(max(0, seg["start_frame"])), int(min(n, seg["end_frame"]))
        except (KeyError, TypeError, ValueError) as exc:
            log.warning("%s: %s.action_config[%d] dropped: no start_frame/end_frame (%s)", where, key, i, exc)
            continue
        if start >= end:
            log.warning(
                "%s: %s.action_config[%d] dropped: frames [%s, %s) hold nothing of the episode's %d frames",
                where, key, i, seg["start_frame"], seg["end_frame"], n,
            )  # fmt: skip
            continue
        text, skill = str(seg.get("action_text", "")), str(seg.get("skill", "")) or None
        spans.append({"start": start, "end": end, "text": text, "skill": skill})
    return spans


# -- proprio_stats.h5 ------------------------------------------------------------------------------


def _dataset(h5: h5py.File, key: str, label: str, required: bool = True) -> np.ndarray | None:
    node = h5.get(key)
    if node is None or not isinstance(node, h5py.Dataset):
        if required:
            raise H5LayoutError(f"{label}: missing key /{key}")
        return None
    return node[()]


def _shaped(values: np.ndarray, shape: tuple, key: str, label: str) -> np.ndarray:
    """Check `values` against `shape` (None = any length along that axis)."""
    ok = values.ndim == len(shape) and all(s is None or s == v for s, v in zip(shape, values.shape))
    if not ok:
        want = "[" + ", ".join("N" if s is None else str(s) for s in shape) + "]"
        raise H5LayoutError(f"{label}: /{key} has shape {list(values.shape)}, expected {want}")
    return values


def _reject_simulated(h5: h5py.File, ref: FileRef) -> None:
    signs = []
    if ref.name == "proprio_states.h5":
        signs.append("file is named proprio_states.h5")
    ts = h5.get("timestamp")
    if isinstance(ts, h5py.Dataset) and ts.dtype.kind == "f":
        signs.append("float-second timestamps")
    joints = h5.get("state/joint/position")
    if isinstance(joints, h5py.Dataset):
        if joints.ndim == 2 and joints.shape[1] == 34:
            signs.append("34 joints")
        if "name" in joints.attrs:
            signs.append("joint names in attrs")
    if signs:
        raise SimulatedDataError(
            f"{ref.label}: AgiBot DigitalWorld simulation data ({', '.join(signs)}), whose quaternions are wxyz — "
            "not real AgiBot World data; refused rather than misread"
        )


def _placed(h5, key: str, index_keys: list[str], n: int, label: str) -> tuple[np.ndarray | None, np.ndarray]:
    """An action array on the state's N frames, and which frames were actually commanded.

    AgiBot stores M ≤ N rows with `action/<part>/index` naming their frames (or N rows with the index
    naming the commanded ones); frames outside the index were never commanded.
    """
    values = _dataset(h5, key, label, required=False)
    if values is None or values.size == 0:
        return None, np.zeros(n, dtype=bool)
    m = len(values)
    if m > n:
        raise ActionLongerThanStateError(
            f"{label}: /{key} has {m} rows but the state has {n} (a known dirty AgiBot episode)"
        )
    index = None
    for index_key in index_keys:
        idx = _dataset(h5, index_key, label, required=False)
        if idx is not None and idx.size:
            index = np.asarray(idx, dtype=np.int64).reshape(-1)
            used = index_key
            break
    valid = np.zeros(n, dtype=bool)
    if index is None:
        if m != n:
            raise H5LayoutError(f"{label}: /{key} has {m} rows for {n} frames and no {index_keys[0]} to place them")
        return values, np.ones(n, dtype=bool)
    if index.min() < 0 or index.max() >= n:
        raise H5LayoutError(f"{label}: /{used} holds frame {index.max()} outside 0..{n - 1}")
    if m == n:
        valid[index] = True
        return values, valid
    if m != len(index):
        raise H5LayoutError(f"{label}: /{key} has {m} rows but /{used} has {len(index)} entries (state has {n})")
    out = np.zeros((n, *values.shape[1:]), dtype=np.float64)
    out[index] = values
    valid[index] = True
    return out, valid


def _unit_quaternions(quat: np.ndarray, valid: np.ndarray, key: str, label: str) -> None:
    bad = valid[:, None] & ~se3.check_unit_quaternions(quat)
    if bad.any():
        row, arm = np.argwhere(bad)[0]
        raise EpisodeDataError(
            f"{label}: /{key}[{row}, {arm}] = {np.round(quat[row, arm], 4).tolist()} has norm "
            f"{np.linalg.norm(quat[row, arm]):.4f}, expected a unit xyzw quaternion"
        )


def _finite(values: np.ndarray, valid: np.ndarray, key: str, label: str) -> None:
    """No NaN/inf in the rows of `values` that `valid` marks; the error names the key, row and element."""
    bad = ~np.isfinite(values) & valid.reshape(-1, *([1] * (values.ndim - 1)))
    if bad.any():
        at = tuple(int(i) for i in np.argwhere(bad)[0])
        raise EpisodeDataError(f"{label}: /{key}{list(at)} is {values[at]}, expected a finite number (frame {at[0]})")


def _arm_poses(pos: np.ndarray, quat: np.ndarray, tools: list[tuple[float, ...]]) -> list[np.ndarray]:
    """Per arm [N, 7] poses (flange pose times tool pose); rows with zero quaternions come out as zeros."""
    out = []
    for arm in (0, 1):
        pose = np.concatenate([pos[:, arm], quat[:, arm]], axis=1)
        ok = np.linalg.norm(pose[:, 3:], axis=1) > 1e-9
        result = np.zeros((len(pose), 7))
        if ok.any():
            result[ok] = se3.matrix_to_pose(se3.compose(se3.pose_to_matrix(pose[ok]), se3.pose_to_matrix(tools[arm])))
        out.append(result)
    return out


def _timestamps(h5, label: str) -> np.ndarray:
    """The source's /timestamp (ns), at least two frames, strictly increasing."""
    ts = np.asarray(_dataset(h5, "timestamp", label), dtype=np.int64).reshape(-1)
    n = len(ts)
    if n < 2:
        raise H5LayoutError(f"{label}: /timestamp has {n} frames")
    if np.any(np.diff(ts) <= 0):
        row = int(np.argmax(np.diff(ts) <= 0))
        raise H5LayoutError(f"{label}: /timestamp does not increase at frame {row + 1}")
    return ts


A2D_SIDES = ("left", "right")


def _nonempty(h5: h5py.File, key: str) -> bool:
    """A dataset at `key` holding something: A2D files keep an empty `(0,)` one for every absent sensor."""
    node = h5.get(key)
    return isinstance(node, h5py.Dataset) and node.size > 0


def _is_a2d(h5: h5py.File, label: str) -> bool:
    """The A2D layout: per-gripper `state/<side>_effector/position` and no `state/effector/position`."""
    if _nonempty(h5, "state/effector/position"):
        return False
    if any(_nonempty(h5, f"state/{side}_effector/position") for side in A2D_SIDES):
        return True
    raise H5LayoutError(
        f"{label}: missing key /state/effector/position (Alpha/Beta layout), nor /state/left_effector/position "
        "and /state/right_effector/position (A2D layout): no gripper or hand state"
    )


def _beta_effector(h5: h5py.File, label: str) -> np.ndarray:
    return np.asarray(_dataset(h5, "state/effector/position", label), np.float64)


def _a2d_gripper(values: np.ndarray, key: str, label: str, n: int) -> np.ndarray:
    """One A2D gripper's [N, 1] (or [N]) values as [N, 1]; any other shape is an H5LayoutError."""
    values = np.asarray(values, np.float64)
    if values.shape not in ((n,), (n, 1)):
        raise H5LayoutError(
            f"{label}: /{key} has shape {list(values.shape)}, expected [{n}, 1] (one gripper reading per frame)"
        )
    return values.reshape(n, 1)


def _a2d_state_grippers(h5: h5py.File, label: str, n: int) -> np.ndarray:
    """[N, 2] readings (mm) of `state/left_effector/position` and `state/right_effector/position`; both
    must be there (a missing or empty one is an H5LayoutError) and finite."""
    columns = []
    for side, other in zip(A2D_SIDES, reversed(A2D_SIDES)):
        key = f"state/{side}_effector/position"
        if not _nonempty(h5, key):
            raise H5LayoutError(
                f"{label}: /{key} is missing or empty, but /state/{other}_effector/position is there "
                "(an A2D file needs both grippers' readings)"
            )
        column = _a2d_gripper(h5[key][()], key, label, n)
        _finite(column, np.ones(n, dtype=bool), key, label)
        columns.append(column)
    return np.concatenate(columns, axis=1)


def _a2d_action_grippers(h5: h5py.File, label: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """[N, 2] commands (0 = open, 1 = closed) and [N, 2] validity from `action/<side>_effector/position`,
    each placed by its `index`; a gripper whose command is absent (or empty) is masked."""
    grip, valid = np.zeros((n, 2)), np.zeros((n, 2), dtype=bool)
    for i, side in enumerate(A2D_SIDES):
        key = f"action/{side}_effector/position"
        values, placed = _placed(h5, key, [f"action/{side}_effector/index"], n, label)
        if values is None:
            continue
        column = _a2d_gripper(values, key, label, n)
        _finite(column, placed, key, label)
        grip[:, i], valid[:, i] = np.where(placed, column[:, 0], 0.0), placed
    return grip, valid


def _state(h5, label: str, n: int, cfg: AgibotConfig, a2d: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State, its mask (arm poses and grippers; the head camera is filled in by the caller) and the
    raw effector positions (for A2D files, the two grippers' readings side by side)."""
    pos = _shaped(
        np.asarray(_dataset(h5, "state/end/position", label), np.float64), (n, 2, 3), "state/end/position", label
    )
    quat = _shaped(
        np.asarray(_dataset(h5, "state/end/orientation", label), np.float64), (n, 2, 4), "state/end/orientation", label
    )
    _finite(pos, np.ones(n, dtype=bool), "state/end/position", label)
    _unit_quaternions(quat, np.ones(n, dtype=bool), "state/end/orientation", label)
    effector = _a2d_state_grippers(h5, label, n) if a2d else _beta_effector(h5, label)
    if effector.ndim != 2 or len(effector) != n or effector.shape[1] not in (2, 12):
        raise H5LayoutError(
            f"{label}: /state/effector/position has shape {list(effector.shape)}, "
            "expected [N, 2] (grippers) or [N, 12] (hands)"
        )
    has_gripper = effector.shape[1] == 2

    tools = [cfg.left_tool_pose, cfg.right_tool_pose]
    state = np.zeros((n, schemas.STATE_DIM))
    state_mask = np.zeros((n, schemas.STATE_DIM), dtype=bool)
    left, right = _arm_poses(pos, quat, tools)
    state[:, schemas.LEFT_EE_SLICE], state[:, schemas.RIGHT_EE_SLICE] = left, right
    state_mask[:, :14] = True
    if has_gripper:
        opening = np.clip(effector / cfg.gripper_full_opening_mm, 0, 1)
        if a2d and cfg.a2d_state_open_at == "zero":
            opening = 1.0 - opening
        state[:, [schemas.LEFT_GRIPPER, schemas.RIGHT_GRIPPER]] = opening
        state_mask[:, [schemas.LEFT_GRIPPER, schemas.RIGHT_GRIPPER]] = True
    return state, state_mask, effector


def _action(
    h5,
    label: str,
    n: int,
    cfg: AgibotConfig,
    has_gripper: bool,
    head: np.ndarray,
    head_valid: np.ndarray,
    a2d: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Action and its mask: the commands on the frames their index names (grippers only where the
    episode has grippers, not hands), the head camera's realized pose at t+1."""
    tools = [cfg.left_tool_pose, cfg.right_tool_pose]
    action = np.zeros((n, schemas.STATE_DIM))
    action_mask = np.zeros((n, schemas.STATE_DIM), dtype=bool)
    end_index = ["action/end/index", "action/joint/index"]  # joint index when end's is empty (any4lerobot)
    apos, pos_valid = _placed(h5, "action/end/position", end_index, n, label)
    aquat, quat_valid = _placed(h5, "action/end/orientation", end_index, n, label)
    if apos is not None and aquat is not None:
        _shaped(apos, (n, 2, 3), "action/end/position", label)
        _shaped(aquat, (n, 2, 4), "action/end/orientation", label)
        valid = pos_valid & quat_valid
        _finite(apos, valid, "action/end/position", label)
        _unit_quaternions(aquat, valid, "action/end/orientation", label)
        aleft, aright = _arm_poses(apos, np.where(valid[:, None, None], aquat, 0.0), tools)
        action[:, schemas.LEFT_EE_SLICE], action[:, schemas.RIGHT_EE_SLICE] = aleft, aright
        action_mask[:, :14] = valid[:, None]
    if a2d:
        grip, grip_valid = _a2d_action_grippers(h5, label, n)
        action[:, [schemas.LEFT_GRIPPER, schemas.RIGHT_GRIPPER]] = np.clip(1.0 - grip, 0, 1)  # 0=open → 1=open
        action_mask[:, [schemas.LEFT_GRIPPER, schemas.RIGHT_GRIPPER]] = grip_valid
        grip = None
    else:
        grip, grip_valid = _placed(h5, "action/effector/position", ["action/effector/index"], n, label)
    if grip is not None and has_gripper:
        _shaped(grip, (n, 2), "action/effector/position", label)
        action[:, [schemas.LEFT_GRIPPER, schemas.RIGHT_GRIPPER]] = np.clip(1.0 - grip, 0, 1)  # 0=open → 1=open
        action_mask[:, [schemas.LEFT_GRIPPER, schemas.RIGHT_GRIPPER]] = grip_valid[:, None]
    next_head = np.concatenate([head[1:], head[-1:]])
    next_valid = np.concatenate([head_valid[1:], head_valid[-1:]])
    action[:, schemas.CAMERA_SLICE] = next_head
    action_mask[:, schemas.CAMERA_SLICE] = next_valid[:, None]
    return action, action_mask


def _episode_arrays(h5, files: EpisodeFiles, cfg: AgibotConfig, front: CameraFile, front_size) -> EpisodeArrays:
    label = files.proprio.label
    _reject_simulated(h5, files.proprio)
    ts = _timestamps(h5, label)
    n = len(ts)
    a2d = _is_a2d(h5, label)
    state, state_mask, effector = _state(h5, label, n, cfg, a2d)
    head, head_valid = _head_camera(files, cfg, n)
    state[:, schemas.CAMERA_SLICE] = head
    state_mask[:, schemas.CAMERA_SLICE] = head_valid[:, None]

    action, action_mask = _action(h5, label, n, cfg, effector.shape[1] == 2, head, head_valid, a2d)
    velocity, velocity_valid = _placed(h5, "action/robot/velocity", ["action/robot/index"], n, label)
    if velocity is not None:
        _shaped(velocity, (n, 2), "action/robot/velocity", label)

    fov = _fov(front, front_size)
    camera_pose = np.zeros((n, schemas.CAMERA_POSE_DIM))
    camera_pose[:, :7] = head
    camera_valid = head_valid.copy()
    if fov is None:
        camera_valid[:] = False
    else:
        camera_pose[:, 7:] = fov

    extra = _raw_columns(h5, label, n, ts, effector)
    return EpisodeArrays(
        state=state,
        state_mask=state_mask,
        action=action,
        action_mask=action_mask,
        camera_pose=camera_pose,
        camera_pose_valid=camera_valid,
        base_velocity=velocity,
        base_velocity_valid=velocity_valid if velocity is not None else None,
        extra=extra,
    )


def _raw(h5, key: str, label: str, n: int, width: int) -> np.ndarray:
    values = _dataset(h5, key, label, required=False)
    if values is None or values.size == 0:
        return np.full((n, width), np.nan)
    values = np.asarray(values, dtype=np.float64).reshape(len(values), -1)
    if values.shape != (n, width):
        raise H5LayoutError(f"{label}: /{key} has shape {list(values.shape)}, expected [{n}, {width}]")
    return values


def _raw_columns(h5, label: str, n: int, ts: np.ndarray, effector: np.ndarray) -> dict[str, pa.Array]:
    joint_cmd, joint_valid = _placed(h5, "action/joint/position", ["action/joint/index"], n, label)
    head_cmd, head_valid = _placed(h5, "action/head/position", ["action/head/index"], n, label)
    effector32 = np.ascontiguousarray(effector, dtype=np.float32)
    return {
        "agibot.timestamp_ns": pa.array(ts),
        "agibot.state.joint.position": fixed_list(_raw(h5, "state/joint/position", label, n, 14)),
        "agibot.state.effector.position": pa.ListArray.from_arrays(
            pa.array(np.arange(0, effector32.size + 1, effector32.shape[1], dtype=np.int32)),
            pa.array(effector32.reshape(-1)),
        ),
        "agibot.state.head.position": fixed_list(_raw(h5, "state/head/position", label, n, 2)),
        "agibot.state.waist.position": fixed_list(_raw(h5, "state/waist/position", label, n, 2)),
        "agibot.state.robot.position": fixed_list(_raw(h5, "state/robot/position", label, n, 3)),
        "agibot.state.robot.orientation": fixed_list(_raw(h5, "state/robot/orientation", label, n, 4)),
        "agibot.action.joint.position": fixed_list(
            joint_cmd.reshape(n, -1) if joint_cmd is not None else np.zeros((n, 14))
        ),
        "agibot.action.joint.valid": pa.array(joint_valid),
        "agibot.action.head.position": fixed_list(
            head_cmd.reshape(n, -1) if head_cmd is not None else np.zeros((n, 2))
        ),
        "agibot.action.head.valid": pa.array(head_valid),
    }


# -- camera parameters -----------------------------------------------------------------------------


def _json(ref: FileRef):
    try:
        return json.loads(ref.read_bytes())
    except (ValueError, UnicodeDecodeError) as exc:
        raise CameraParameterError(f"{ref.label}: not valid JSON ({exc})") from exc


def _intrinsics(files: EpisodeFiles, prefix: str | None) -> dict:
    ref = files.camera_params.get(f"{prefix}_intrinsic_params.json") if prefix else None
    if ref is None:
        return {}
    data = _json(ref)
    intr = data.get("intrinsic") if isinstance(data, dict) else None
    if not isinstance(intr, dict) or not all(k in intr for k in ("fx", "fy", "ppx", "ppy")):
        raise CameraParameterError(f"{ref.label}: expected {{'intrinsic': {{fx, fy, ppx, ppy, ...}}}}")
    return {k: float(v) for k, v in intr.items() if isinstance(v, (int, float))}


def _checked_intrinsics(camera: CameraFile, size: tuple[int, int]) -> CameraFile:
    """`camera` with intrinsics that cannot be its video's (`intrinsics_problem`) dropped, with a
    warning: its camera token is then invalid, as without intrinsics, instead of a wrong fov."""
    problem = intrinsics_problem(camera.fx, camera.fy, camera.cx, camera.cy, *size)
    if problem is None:
        return camera
    log.warning("%s: %s; its intrinsics are left out and its camera token marked invalid", camera.label, problem)
    return replace(camera, fx=None, fy=None, cx=None, cy=None, distortion_model="", distortion=())


def _fov(front: CameraFile, size: tuple[int, int]) -> np.ndarray | None:
    if not front.fx or not front.fy:
        return None
    width, height = size
    return fov_yx(height, width, front.fy, front.fx)


def _head_camera(files: EpisodeFiles, cfg: AgibotConfig, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Head camera poses [N, 7] in the robot frame from the aligned (per-frame) extrinsics, and validity."""
    prefix = cfg.intrinsics.get("front", "head")
    ref = files.camera_params.get(f"{prefix}_extrinsic_params_aligned.json")
    if ref is None:
        return np.zeros((n, 7)), np.zeros(n, dtype=bool)
    entries = _json(ref)
    if not isinstance(entries, list) or len(entries) != n:
        count = len(entries) if isinstance(entries, list) else "no list of"
        raise CameraParameterError(f"{ref.label}: {count} per-frame extrinsics for {n} frames")
    try:
        rot = np.array([e["extrinsic"]["rotation_matrix"] for e in entries], dtype=np.float64)
        trans = np.array([e["extrinsic"]["translation_vector"] for e in entries], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as exc:
        raise CameraParameterError(
            f"{ref.label}: expected extrinsic.rotation_matrix (3x3) and translation_vector (3) per frame ({exc})"
        ) from exc
    if rot.shape != (n, 3, 3) or trans.reshape(n, -1).shape != (n, 3):
        raise CameraParameterError(
            f"{ref.label}: rotation {list(rot.shape)}, translation {list(trans.shape)}; expected [N,3,3], [N,3]"
        )
    orthonormal = np.abs(np.einsum("nji,njk->nik", rot, rot) - np.eye(3)).max(axis=(1, 2)) < 1e-3
    proper = np.abs(np.linalg.det(rot) - 1.0) < 1e-3
    if not np.all(orthonormal & proper):
        row = int(np.argmin(orthonormal & proper))
        raise CameraParameterError(f"{ref.label}: rotation_matrix of frame {row} is not a rotation")
    mats = np.tile(np.eye(4), (n, 1, 1))
    mats[:, :3, :3], mats[:, :3, 3] = rot, trans.reshape(n, 3)
    poses = se3.matrix_to_pose(se3.compose(mats, se3.pose_to_matrix(cfg.head_camera_pose)))
    return poses, np.ones(n, dtype=bool)
