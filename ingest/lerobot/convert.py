"""`ingest lerobot`: one episode of a LeRobot dataset → one workspace episode.

LeRobot is already synchronized (row k = video frame k of every camera), so nothing is resampled.
How each contract dimension is filled, from the robot_type's entry (settings.toml). An end-effector
entry (one naming pose columns, as RoboCOIN's platforms do) maps them as `ingest.lerobot.poses` says
(xyz + Euler or quaternion per arm, the gripper opening as stored, clipped); a joint-space entry:

- state/action 0–6 or 7–13 (per arm, right or left): the pose of the arm's `tool_frame` in its URDF's
  root frame, Pinocchio FK of the joints named for the state (action) indices, converted to radians
  from `units`: xyz (m) + quaternion (xyzw). The action pose is FK of the action joints (commanded).
- state/action 21 / 22: the gripper opening (value − closed) / (open − closed), clipped to [0, 1],
  1 = open; values are in the dataset's own units (LeRobot's `gripper.pos` is 0..100).
- camera 14–20, base velocity, an arm the entry does not name, an absent action column: masked.
- cameras: the roles of the entry's `cameras` table. A v2.x episode mp4 is copied whole; a v3.0 span
  of a concatenated mp4 is stream-copied when it starts on a keyframe, else re-encoded once (AV1); the
  catalog's camera `topic` says which. A codec LeRobot cannot decode is re-encoded too.
- task: the frames' task_index through tasks.jsonl / tasks.parquet; subtasks from RoboCOIN-style
  `subtask_annotation` + annotations/subtask_annotations.jsonl where the dataset has them.
- raw columns kept as `lerobot.*` frame columns (the joint vectors as recorded, timestamps, indices).
"""

import io
import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from scipy.spatial.transform import Rotation

import schemas
from core import __version__
from core.digest import sha256_digest
from core.video import CODECS, NotOnKeyframeError, StreamCopyWriter, VideoError, probe, reencode
from core.workspace import Workspace
from ingest.converter import Outcome
from ingest.lerobot import SOURCE, LerobotJob
from ingest.lerobot.dataset import (
    Episode,
    Info,
    VideoSpan,
    read_info,
    read_rows,
    read_tasks,
    read_vocabulary,
    subtask_spans,
)
from ingest.lerobot.errors import DatasetLayoutError, JointNamesError, JointValueError
from ingest.lerobot.kinematics import arm_kinematics
from ingest.lerobot.poses import end_effector_vector
from ingest.lerobot.settings import Arm, Robot
from ingest.writer import (
    COPYABLE_CODECS,
    CameraFile,
    EpisodeArrays,
    EpisodeMeta,
    VideoFileError,
    spans_to_subtask_index,
    write_episode,
)

CONVERTER_VERSION = f"activescale-lerobot/{__version__}"
REENCODE = CODECS["av1"]
ARM_BLOCKS = {"left": schemas.LEFT_EE_SLICE, "right": schemas.RIGHT_EE_SLICE}
GRIPPER_INDEX = {"left": schemas.LEFT_GRIPPER, "right": schemas.RIGHT_GRIPPER}
RAW = {
    "lerobot.observation.state": ("state", pa.list_(pa.float32())),
    "lerobot.action": ("action", pa.list_(pa.float32())),
    "lerobot.timestamp": ("timestamp", pa.float32()),
    "lerobot.frame_index": ("frame_index", pa.int64()),
    "lerobot.index": ("index", pa.int64()),
    "lerobot.task_index": ("task_index", pa.int64()),
}
FRAME_SCHEMA = schemas.frame_schema_with([pa.field(name, kind) for name, (_, kind) in RAW.items()])


def convert(job: LerobotJob) -> Outcome:
    root = Path(job.dataset_root)
    info = read_info(root)
    episode = Episode(**{**json.loads(job.episode_json), "videos": ()})
    videos = tuple(VideoSpan(**v) for v in json.loads(job.episode_json)["videos"])
    robot = job.robots.resolve(
        info.robot_type, root / "meta" / "info.json", info.names_of("observation.state"), info.video_keys()
    )
    placed = _camera_spans(robot, videos)
    table = read_rows(info, episode)
    n = _check_rows(table, episode)
    ws = Workspace(job.workspace)
    content_hash = _content_hash(root, info, episode, table, placed, robot)
    if job.unchanged(ws, content_hash):
        return Outcome("skipped")
    state, state_mask = _vector(table, info, robot, "state")
    action, action_mask = _vector(table, info, robot, "action")
    spans = _subtasks(table, root)
    arrays = EpisodeArrays(
        state, state_mask, action, action_mask, subtask_index=spans_to_subtask_index(spans, n), extra=_raw(table, robot)
    )
    meta = EpisodeMeta(
        episode_id=job.episode_id,
        source=SOURCE,
        robot_type=info.robot_type or robot.name,
        fps=info.fps,
        task=_task(table, info, episode),
        reference_frame=_reference_frame(robot),
        input_path=job.input_path,
        content_hash=content_hash,
        converter_version=CONVERTER_VERSION,
        licence=robot.licence,
        subtasks=spans,
    )
    with ws.scratch("lerobot-cut") as scratch:
        cameras = [_camera(role, span, scratch, info.fps, n) for role, span in placed.items()]
        row = write_episode(ws, meta, arrays, cameras, FRAME_SCHEMA, _other_cameras(info, videos, placed))
    return Outcome("ingested", row)


def _camera_spans(robot: Robot, videos: tuple[VideoSpan, ...]) -> dict[str, VideoSpan]:
    by_key = {v.key: v for v in videos}
    out = {}
    for role, candidates in robot.cameras:
        key = next((k for k in candidates if k in by_key), None)
        if key is not None:
            if not Path(by_key[key].path).is_file():
                raise DatasetLayoutError(f"missing video file {by_key[key].path} ({key})")
            out[role] = by_key[key]
    return out


def _other_cameras(info: Info, videos: tuple[VideoSpan, ...], placed: dict[str, VideoSpan]) -> list[dict]:
    used = {v.key for v in placed.values()}
    rows = []
    for v in videos:
        if v.key not in used:
            shape = (info.features[v.key].get("shape") or [None, None]) + [None]
            rows.append({"role": v.key, "topic": v.path, "media_path": None, "height": shape[0], "width": shape[1]})
    return rows


def _camera(role: str, span: VideoSpan, scratch: Path, fps: int, frames: int) -> CameraFile:
    """The episode's frames of one camera: the v2.x file as it is, a v3.0 span stream-copied, else re-encoded."""
    source = Path(span.path)
    try:
        codec = probe(source).codec
    except VideoError as exc:
        raise VideoFileError(f"{source}: unreadable or truncated video ({exc})") from exc
    if span.start_s is None and codec in COPYABLE_CODECS:
        return CameraFile(role=role, label=f"{source} (copied whole)", path=source)
    out = scratch / f"{role}.mp4"
    where = f"{source} [{span.start_s or 0:.4f}, {span.end_s or 0:.4f}) s" if span.start_s is not None else str(source)
    if codec in COPYABLE_CODECS:
        writer = StreamCopyWriter(out, fps)
        try:
            writer.append(source, span=(span.start_s, span.end_s))
            writer.close()
            return CameraFile(role=role, label=f"{where} (stream copy)", path=out, ours=True)
        except NotOnKeyframeError:
            writer.close()
    first = round((span.start_s or 0.0) * fps)
    try:
        written = reencode(source, out, fps, REENCODE, start=first, end=first + frames)
    except Exception as exc:  # noqa: BLE001 -- FFmpeg's decoding errors: the file is the dataset's
        raise VideoFileError(f"{where}: cannot decode {codec} to re-encode it: {exc}") from exc
    if not written:
        raise VideoFileError(f"{where}: no video frames")
    reason = "span does not start on a keyframe" if codec in COPYABLE_CODECS else f"{codec} is not one LeRobot decodes"
    return CameraFile(role=role, label=f"{where} (re-encoded to {REENCODE.name}: {reason})", path=out, ours=True)


def _check_rows(table: pa.Table, episode: Episode) -> int:
    n = table.num_rows
    if n == 0:
        raise DatasetLayoutError(f"episode {episode.index} has no rows in {episode.data_file}")
    if episode.length is not None and episode.length != n:
        raise DatasetLayoutError(f"{n} rows in {episode.data_file}, but the episode's length is {episode.length}")
    if "frame_index" in table.column_names:
        frame_index = np.asarray(table.column("frame_index").to_numpy(zero_copy_only=False)).reshape(n, -1)[:, 0]
        if (frame_index != np.arange(n)).any():
            row = int(np.argmax(frame_index != np.arange(n)))
            raise DatasetLayoutError(f"frame_index is not 0..{n - 1} in row order: row {row} holds {frame_index[row]}")
    return n


def _matrix(table: pa.Table, column: str) -> np.ndarray:
    col = table.column(column).combine_chunks()
    if col.null_count:
        raise JointValueError(f"column {column}: {col.null_count} frames have no value")
    if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type) or pa.types.is_large_list(col.type):
        lengths = pc.list_value_length(col).to_numpy(zero_copy_only=False)
        if (lengths != lengths[0]).any():
            raise JointValueError(f"column {column}: frames hold {sorted(set(lengths.tolist()))[:3]} values")
        return np.asarray(col.flatten().to_numpy(zero_copy_only=False), dtype=np.float64).reshape(len(col), -1)
    return np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64).reshape(len(col), 1)


def _used(values: np.ndarray, arm: Arm, column: str, names: list[str] | None, robot: str) -> None:
    """Every index the arm reads exists in `column`, is named as the joint it is read as (where the
    dataset names its values), and is finite."""
    needed = [*arm.indices, *([arm.gripper.index] if arm.gripper else [])]
    if max(needed) >= values.shape[1]:
        raise JointValueError(
            f"column {column} has {values.shape[1]} values per frame; arm.{arm.name} reads index {max(needed)}"
        )
    _check_names(arm, column, names, robot)
    bad = ~np.isfinite(values[:, needed])
    if bad.any():
        row, k = (int(i) for i in np.argwhere(bad)[0])
        label = names[needed[k]] if names and needed[k] < len(names) else f"index {needed[k]}"
        raise JointValueError(f"column {column}: {values[row, needed[k]]} in {label} at frame {row}")


def _check_names(arm: Arm, column: str, names: list[str] | None, robot: str) -> None:
    """Joint angles read from values the dataset names otherwise (`j0` for shoulder_pan, `left_ee.x`)
    would give poses of the wrong joints or units, silently: refused, saying what to set."""
    if not names or len(names) <= max(arm.indices):
        return  # the dataset does not name its values: nothing to check against
    expected = arm.names or arm.joints
    found = [names[i] for i in arm.indices]
    if all(want.lower() in got.lower() for want, got in zip(expected, found)):
        return
    raise JointNamesError(
        f"column {column} names indices {list(arm.indices)} {found}, but [robot.{robot}] arm.{arm.name} reads "
        f"them as the joints {list(expected)}: another robot or layout. If the mapping is right, say so with "
        f"names = {found} in [robot.{robot}.arm.{arm.name}] of a settings file (--settings), with the units "
        "and joints of this dataset"
    )


def _contract(table: pa.Table, info: Info, robot: Robot, column: str) -> tuple[np.ndarray, np.ndarray]:
    """The 23-D vector and mask from a joint column (the state's or the action's); absent: all masked."""
    n = table.num_rows
    values, mask = np.zeros((n, schemas.STATE_DIM)), np.zeros((n, schemas.STATE_DIM), dtype=bool)
    if column not in table.column_names:
        if column == robot.state:
            raise DatasetLayoutError(
                f"no column {column!r} (the joint state); the parquet has {', '.join(table.column_names)}"
            )
        return values, mask
    raw = _matrix(table, column)
    for arm in robot.arms:
        _used(raw, arm, column, info.names_of(column), robot.name)
        poses = arm_kinematics(arm.urdf or "", arm.tool_frame, arm.joints).tool_poses(
            raw[:, list(arm.indices)] * robot.to_radians
        )
        block = ARM_BLOCKS[arm.name]
        values[:, block.start : block.start + 3] = poses[:, :3, 3]
        values[:, block.start + 3 : block.stop] = Rotation.from_matrix(poses[:, :3, :3]).as_quat()  # xyzw
        mask[:, block] = True
        if arm.gripper is not None:
            values[:, GRIPPER_INDEX[arm.name]] = arm.gripper.opening(raw[:, arm.gripper.index])
            mask[:, GRIPPER_INDEX[arm.name]] = True
    return values, mask


def _vector(table: pa.Table, info: Info, robot: Robot, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """The 23-D state (kind "state") or action and its mask: from the entry's pose columns (end effector,
    as RoboCOIN's: ingest.lerobot.poses), else by FK of its joint column."""
    if robot.poses is not None:
        return end_effector_vector(table, info.names_of, robot.poses, f"[robot.{robot.name}]", kind)
    return _contract(table, info, robot, robot.state if kind == "state" else robot.action)


def _reference_frame(robot: Robot) -> str:
    if robot.poses is not None:
        return robot.poses.reference_frame
    return "; ".join(f"arm.{a.name}: root frame of {Path(a.urdf or '').name}" for a in robot.arms)


def _task(table: pa.Table, info: Info, episode: Episode) -> str:
    """The frames' tasks (task_index → the tasks file) in order of appearance, else the episode's list."""
    by_index = read_tasks(info)
    if "task_index" in table.column_names and by_index:
        indices = np.asarray(table.column("task_index").to_numpy(zero_copy_only=False), dtype=np.int64)
        _, first = np.unique(indices, return_index=True)
        ordered = [int(indices[i]) for i in sorted(first)]
        if missing := [i for i in ordered if i not in by_index]:
            raise DatasetLayoutError(f"task_index {missing[0]} is not in the dataset's tasks file")
        return "; ".join(dict.fromkeys(by_index[i] for i in ordered))
    return "; ".join(episode.tasks)


def _subtasks(table: pa.Table, root: Path) -> list[dict]:
    """RoboCOIN-style per-frame `subtask_annotation` indices → spans, where the dataset has them."""
    path = root / "annotations" / "subtask_annotations.jsonl"
    if "subtask_annotation" not in table.column_names or not path.is_file():
        return []
    vocab = read_vocabulary(path, "subtask")
    indices = _matrix(table, "subtask_annotation").astype(np.int64)
    texts = np.vectorize(lambda i: vocab.get(int(i)), otypes=[object])(indices)
    labelled = np.vectorize(lambda t: t is not None and t.strip().lower() not in ("", "null"), otypes=[bool])(texts)
    return subtask_spans(indices, texts, labelled)


def _raw(table: pa.Table, robot: Robot) -> dict[str, pa.Array]:
    n, out = table.num_rows, {}
    for name, (source, kind) in RAW.items():
        column = {"state": robot.state, "action": robot.action}.get(source, source)
        if column not in table.column_names:
            out[name] = pa.nulls(n, kind)
        elif pa.types.is_list(kind):
            out[name] = pa.array(list(_matrix(table, column).astype(np.float32)), kind)
        else:
            out[name] = pa.array(
                np.asarray(table.column(column).to_numpy(zero_copy_only=False)).reshape(n, -1)[:, 0]
            ).cast(kind)
    return out


def _content_hash(root: Path, info: Info, episode: Episode, table: pa.Table, placed: dict, robot: Robot) -> str:
    """Over what shapes the episode: its rows, its mp4s (v2.x: the bytes; v3.0: the shared file's size and
    mtime with the span), the meta files it reads, its entry and the robot entry."""
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, table.schema) as writer:
        writer.write_table(table)
    parts: list[tuple[str, object]] = [("rows", lambda: io.BytesIO(sink.getvalue().to_pybytes()))]
    spans = {role: _span_described(span, root) for role, span in placed.items()}
    for span in placed.values():
        if span.start_s is None:
            parts.append((os.path.relpath(span.path, root), lambda p=span.path: open(p, "rb")))
        else:
            stat = os.stat(span.path)
            described = f"{_span_described(span, root)} {stat.st_size} {stat.st_mtime_ns}".encode()
            parts.append((os.path.relpath(span.path, root), lambda d=described: io.BytesIO(d)))
    for name in ("info.json", "tasks.jsonl", "tasks.parquet"):
        if (root / "meta" / name).is_file():
            parts.append((f"meta/{name}", lambda p=root / "meta" / name: open(p, "rb")))
    described = json.dumps(
        {"episode": _episode_described(episode, root), "robot": repr(robot), "placed": spans}, sort_keys=True
    )
    parts.append(("episode+robot", lambda: io.BytesIO(described.encode())))
    return sha256_digest(parts)


def _episode_described(episode: Episode, root: Path) -> dict:
    """The episode's entry with its file paths relative to the dataset (as `_span_described`)."""
    described = episode.described()
    described["data_file"] = os.path.relpath(episode.data_file, root)
    described["videos"] = [_span_described(v, root) for v in episode.videos]
    return described


def _span_described(span: VideoSpan, root: Path) -> str:
    """A video span as the content hash sees it: its path relative to the dataset, so the same dataset
    named another way (absolute, `./x/../x`, from another folder) hashes the same and is skipped."""
    return f"{span.key} {os.path.relpath(span.path, root)} {span.start_s!r} {span.end_s!r}"
