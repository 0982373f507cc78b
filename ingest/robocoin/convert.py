"""`ingest robocoin`: one episode of a LeRobot v2.1 RoboCOIN release → one workspace episode.

RoboCOIN is already synchronized (parquet row k = video frame k), so nothing is resampled and the
mp4s are placed as they are (`ingest.common.write_episode`). How each contract dimension is filled
(ARCHITECTURE.md §2.1), with the platform entry naming the columns:

- state 0–6 / 7–13: `pose_state` (default `eef_sim_pose_state`), per arm `[x, y, z, ex, ey, ez]`: the
  end-effector site of RoboCOIN's MuJoCo replay in its unified frame (x forward, y left, z up, origin
  at the robot base or between the feet), metres; the Euler angles are SciPy `as_euler("xyz")`, i.e.
  extrinsic x-y-z in radians, turned back into a quaternion (xyzw) with `Rotation.from_euler("xyz")`.
- state 14–20 (camera): masked, and `camera_pose` is absent: RoboCOIN records no camera pose.
- state 21 / 22: `gripper_state` (default `gripper_open_scale_state`): RoboCOIN's open scale is
  already 0 = closed, 1 = fully open, our convention; clipped to [0, 1] because the scale comes from
  a simulated replay and can overshoot slightly.
- action: the same from `pose_action` / `gripper_action` (RoboCOIN's commanded poses, or ones it
  derived from the next states where the robot logged no action). A column that is absent masks its
  dimensions; nothing is made up.
- an arm the platform does not list is masked; there is no base velocity (masked).
- subtasks: each non-"null" index of the per-frame `subtask_annotation` [5] becomes one span per
  contiguous run of frames carrying it (start inclusive, end exclusive, text from
  `annotations/subtask_annotations.jsonl`); concurrent subtasks give overlapping spans and a frame's
  `subtask_index` is the first span (by start) that covers it. The scene text is the most frequent
  scene of `scene_annotation`.
- raw columns worth keeping (joint-level `observation.state` / `action`, source timestamps, the
  per-frame subtask and scene texts, motion labels as text) are kept as `robocoin.*` frame columns.
"""

import io
import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import schemas
from core import __version__
from core.digest import sha256_digest
from core.video import CODECS, VideoDecodeError, VideoError, failure_reason, probe, transcode
from core.workspace import Workspace
from ingest.converter import Outcome
from ingest.errors import git_lfs_pointer
from ingest.lerobot.dataset import read_jsonl, read_vocabulary, subtask_spans
from ingest.lerobot.poses import end_effector_vector, matrix
from ingest.robocoin import RobocoinJob
from ingest.robocoin.dataset import DatasetInfo, read_info
from ingest.robocoin.errors import AnnotationError, DatasetLayoutError
from ingest.robocoin.settings import Platform, camera_keys
from ingest.writer import (
    COPYABLE_CODECS,
    CameraFile,
    EpisodeArrays,
    EpisodeMeta,
    VideoFileError,
    spans_to_subtask_index,
    write_episode,
)
from schemas.names import IMAGE_PREFIX

SOURCE = "robocoin"
CONVERTER_VERSION = f"activescale-robocoin/{__version__}"
REFERENCE_FRAME = "robocoin_unified (x forward, y left, z up; origin at the robot base or between the feet)"
REENCODE_CODEC = CODECS["av1"]  # for streams LeRobot cannot decode (rare: RoboCOIN ships AV1, early sets h264)
SUBTASK_COLUMN = "subtask_annotation"
SCENE_COLUMN = "scene_annotation"
SUBTASK_VOCAB = ("subtask_annotations.jsonl", "subtask")
SCENE_VOCAB = ("scene_annotations.jsonl", "scene")
# Frame-level motion descriptions (robot_formats.md §2.4): column stem = vocabulary name.
MOTION_LABELS = ("eef_direction", "eef_velocity", "eef_acc_mag", "gripper_mode", "gripper_activity")
PADDING_TEXTS = ("", "null")  # RoboCOIN pads the 5 subtask slots with "null"


def _is_padding(text: str | None) -> bool:
    return text is None or text.strip().lower() in PADDING_TEXTS


RAW_COLUMNS = [
    pa.field("robocoin.timestamp", pa.float32()),  # s, as recorded
    pa.field("robocoin.frame_index", pa.int64()),
    pa.field("robocoin.index", pa.int64()),  # the frame's index in the whole source dataset
    pa.field("robocoin.task_index", pa.int64()),
    pa.field("robocoin.observation.state", pa.list_(pa.float32())),  # joint-level SDK state; width per robot
    pa.field("robocoin.action", pa.list_(pa.float32())),
    pa.field("robocoin.subtasks", pa.list_(pa.string())),  # every subtask active at the frame
    pa.field("robocoin.scene", pa.string()),
    *(
        pa.field(f"robocoin.{label}_{kind}", pa.list_(pa.string()))
        for label in MOTION_LABELS
        for kind in ("state", "action")
    ),
]
# The same for every RoboCOIN episode: absent source columns are stored as nulls.
FRAME_SCHEMA = schemas.frame_schema_with(RAW_COLUMNS)


def convert(job: RobocoinJob) -> Outcome:
    """One episode of a dataset (`ingest.converter.ingest_episode` runs it and locates its errors)."""
    root = Path(job.dataset_root)
    info = read_info(root)
    platform = job.platforms.resolve(info.robot_type, root, info.video_keys())
    parquet = Path(job.input_path)
    if not parquet.is_file():
        raise DatasetLayoutError(f"missing episode parquet (listed in {root / 'meta' / 'episodes.jsonl'})")
    videos = _camera_videos(info, platform, job.episode_index)
    ws = Workspace(job.workspace)
    content_hash = _content_hash(root, parquet, videos, job.episode_json, platform)
    if job.unchanged(ws, content_hash):
        return Outcome("skipped")

    for path in (parquet, *(video for _, video in videos.values())):
        if problem := git_lfs_pointer(path):
            raise DatasetLayoutError(problem, path=str(path))
    try:
        table = pq.read_table(parquet)
    except (pa.ArrowException, OSError) as exc:
        raise DatasetLayoutError(f"not a readable parquet file: {exc}") from exc
    entry = json.loads(job.episode_json)
    n = _check_rows(table, entry, job.episode_index)
    state, state_mask = _contract_vector(table, info, platform, "state")
    action, action_mask = _contract_vector(table, info, platform, "action")
    annotations = _annotations(table, root)
    spans = annotations["spans"]
    arrays = EpisodeArrays(
        state=state,
        state_mask=state_mask,
        action=action,
        action_mask=action_mask,
        subtask_index=spans_to_subtask_index(spans, n),
        extra=_raw_columns(table, annotations),
    )
    meta = EpisodeMeta(
        episode_id=job.episode_id,
        source=SOURCE,
        robot_type=str(info.robot_type) if job.platforms.by_robot_type(info.robot_type) else platform.name,
        fps=info.fps,
        task=_task(table, root, entry),
        reference_frame=REFERENCE_FRAME,
        input_path=str(parquet),
        content_hash=content_hash,
        converter_version=CONVERTER_VERSION,
        licence=platform.licence,
        subtasks=spans,
        scene_text=annotations["scene_text"],
    )
    with ws.scratch("robocoin-reencode") as scratch:  # in the workspace: placing is a rename, not a copy
        cameras = [_playable_camera(role, path, scratch, info.fps) for role, (_, path) in videos.items()]
        row = write_episode(
            ws, meta, arrays, cameras, FRAME_SCHEMA, _catalogued_cameras(info, videos, job.episode_index)
        )
    return Outcome("ingested", row)


# -- files ----------------------------------------------------------------------------------------


def _camera_videos(info: DatasetInfo, platform: Platform, episode_index: int) -> dict[str, tuple[str, Path]]:
    """role → (video key, mp4 path) for the roles the platform maps and the dataset has."""
    out = {}
    for role, key in camera_keys(platform, info.video_keys(), info.root / "meta" / "info.json").items():
        path = info.video_file(key, episode_index)
        if not path.is_file():
            raise DatasetLayoutError(f"missing video file {path} ({key})")
        out[role] = (key, path)
    return out


def _content_hash(root: Path, parquet: Path, videos: dict, episode_json: str, platform: Platform) -> str:
    """Over every input that shapes the episode: its parquet and mp4s, the small meta and annotation
    files it reads, its episodes.jsonl line and the platform entry (a fixed mapping re-ingests)."""
    parts: list[tuple[str, object]] = []

    def add(path: Path) -> None:
        parts.append((os.path.relpath(path, root), lambda p=path: open(p, "rb")))

    add(parquet)
    for _, path in videos.values():
        add(path)
    for meta_file in (root / "meta" / "info.json", root / "meta" / "tasks.jsonl"):
        if meta_file.is_file():
            add(meta_file)
    annotations = root / "annotations"
    if annotations.is_dir():
        for path in sorted(annotations.glob("*.jsonl")):
            add(path)
    described = json.dumps({"episode": json.loads(episode_json), "platform": repr(platform)}, sort_keys=True)
    parts.append(("episode+platform", lambda: io.BytesIO(described.encode())))
    return sha256_digest(parts)


def _playable_camera(role: str, path: Path, scratch: Path, fps: int) -> CameraFile:
    """The source mp4 if LeRobot decodes its codec; otherwise the stream re-encoded once to AV1."""
    try:
        codec = probe(path).codec
    except VideoError as exc:
        raise VideoFileError(f"{path}: unreadable or truncated video ({failure_reason(exc)})") from exc
    if codec in COPYABLE_CODECS:
        return CameraFile(role=role, label=str(path), path=path)
    out = scratch / f"{role}.mp4"
    try:
        written = transcode(path, out, fps, REENCODE_CODEC, queue_size=16)
    except VideoDecodeError as exc:
        raise VideoFileError(f"{path}: cannot decode {codec} to re-encode it: {exc}") from exc
    if not written:
        raise VideoFileError(f"{path}: no video frames")
    return CameraFile(
        role=role, label=f"{path} (re-encoded from {codec} to {REENCODE_CODEC.name})", path=out, ours=True
    )


def _catalogued_cameras(info: DatasetInfo, placed: dict, episode_index: int) -> list[dict]:
    """The dataset's other video streams (fisheyes, depth, chest cameras): listed, not placed."""
    used = {key for key, _ in placed.values()}
    rows = []
    for key in info.video_keys():
        if key in used:
            continue
        feature = info.features[key]
        video = feature.get("info") or {}
        shape = feature.get("shape") or [None, None]
        rows.append(
            {
                "role": key.removeprefix(IMAGE_PREFIX),
                "topic": str(info.video_file(key, episode_index)),
                "media_path": None,  # not in the workspace
                "codec": video.get("video.codec"),
                "width": video.get("video.width", shape[1] if len(shape) > 1 else None),
                "height": video.get("video.height", shape[0]),
            }
        )
    return rows


# -- columns --------------------------------------------------------------------------------------


def _contract_vector(
    table: pa.Table, info: DatasetInfo, platform: Platform, kind: str
) -> tuple[np.ndarray, np.ndarray]:
    """The 23-D state (kind "state") or action and its mask, from the platform's columns (ingest.lerobot.poses)."""
    return end_effector_vector(table, info.names_of, platform.pose_columns(), f"[robot.{platform.name}]", kind)


def _check_rows(table: pa.Table, entry: dict, episode_index: int) -> int:
    """Row k must be frame k of this episode: the camera frame of row k is mp4 frame k."""
    n = table.num_rows
    if n == 0:
        raise DatasetLayoutError("the episode parquet has no rows")
    if "length" in entry and int(entry["length"]) != n:
        raise DatasetLayoutError(f"{n} parquet rows, but meta/episodes.jsonl gives length {entry['length']}")
    if "frame_index" in table.column_names:
        frame_index = matrix(table, "frame_index", np.int64)[:, 0]
        wrong = frame_index != np.arange(n)
        if wrong.any():
            row = int(np.argmax(wrong))
            raise DatasetLayoutError(
                f"frame_index is not 0..{n - 1} in row order: row {row} holds frame {frame_index[row]}"
            )
    if "episode_index" in table.column_names:
        found = np.unique(matrix(table, "episode_index", np.int64))
        if found.tolist() != [episode_index]:
            raise DatasetLayoutError(f"episode_index column holds {found.tolist()[:5]}, expected {episode_index}")
    return n


# -- annotations ----------------------------------------------------------------------------------


def _lookup_table(
    vocab: dict[int, str | None], values: np.ndarray, column: str, vocab_path: Path
) -> tuple[np.ndarray, np.ndarray]:
    """Texts of `values` (object array, same shape) and where they are real labels.

    Negative indices and the vocabulary's "null" padding are not labels (text None, flag false).
    """
    size = max([*vocab, int(values.max(initial=-1))]) + 1
    texts = np.full(max(size, 1), None, dtype=object)
    known = np.zeros(max(size, 1), dtype=bool)
    for index, text in vocab.items():  # per vocabulary entry, not per frame
        if index >= 0:
            texts[index], known[index] = (None if _is_padding(text) else text), True
    unknown = (values >= 0) & ~known[np.clip(values, 0, None)]
    if unknown.any():
        row = int(np.argwhere(unknown)[0][0])
        raise AnnotationError(
            f"column {column}: index {int(values[unknown][0])} at frame {row} is not in {vocab_path} "
            f"({len(vocab)} entries)"
        )
    label_lut = np.array([t is not None for t in texts], dtype=bool)
    clipped = np.clip(values, 0, None)
    labelled = (values >= 0) & label_lut[clipped]
    return np.where(labelled, texts[clipped], None), labelled


def _vocab_for(root: Path, table: pa.Table, column: str, file_and_name: tuple[str, str]) -> tuple[dict, Path] | None:
    if column not in table.column_names:
        return None
    path = root / "annotations" / file_and_name[0]
    if not path.is_file():
        raise AnnotationError(f"the parquet has {column} but its vocabulary {path} is missing")
    return read_vocabulary(path, file_and_name[1]), path


def _list_of_strings(texts: np.ndarray | None, n: int, keep: np.ndarray | None = None) -> pa.Array:
    """[N, K] texts → list<string> per frame (entries where `keep` is false left out)."""
    if texts is None:
        return pa.nulls(n, pa.list_(pa.string()))
    keep = np.ones(texts.shape, dtype=bool) if keep is None else keep
    offsets = np.concatenate([[0], np.cumsum(keep.sum(axis=1))]).astype(np.int32)
    return pa.ListArray.from_arrays(pa.array(offsets), pa.array(texts[keep].tolist(), pa.string()))


def most_frequent_text(texts: np.ndarray, labelled: np.ndarray) -> str:
    """The label carried by most frames (ties: the one seen first); "" when none is labelled."""
    if not labelled.any():
        return ""
    values, first, counts = np.unique(texts[labelled].astype(str), return_index=True, return_counts=True)
    best = np.lexsort((first, -counts))[0]
    return str(values[best])


def _annotations(table: pa.Table, root: Path) -> dict:
    n = table.num_rows
    out: dict = {"spans": [], "scene_text": "", "subtasks": None, "scene": None, "motion": {}}
    found = _vocab_for(root, table, SUBTASK_COLUMN, SUBTASK_VOCAB)
    if found is not None:
        indices = matrix(table, SUBTASK_COLUMN, np.int64)
        texts, labelled = _lookup_table(found[0], indices, SUBTASK_COLUMN, found[1])
        out["spans"] = subtask_spans(indices, texts, labelled)
        out["subtasks"] = _list_of_strings(texts, n, labelled)
    found = _vocab_for(root, table, SCENE_COLUMN, SCENE_VOCAB)
    if found is not None:
        indices = matrix(table, SCENE_COLUMN, np.int64)[:, :1]
        texts, labelled = _lookup_table(found[0], indices, SCENE_COLUMN, found[1])
        out["scene"] = pa.array(texts[:, 0].tolist(), pa.string())
        out["scene_text"] = most_frequent_text(texts[:, 0], labelled[:, 0])
    for label in MOTION_LABELS:
        for kind in ("state", "action"):
            column = f"{label}_{kind}"
            found = _vocab_for(root, table, column, (f"{label}_annotation.jsonl", label))
            if found is not None:
                texts, _ = _lookup_table(found[0], matrix(table, column, np.int64), column, found[1])
                out["motion"][column] = texts
    return out


def _task(table: pa.Table, root: Path, entry: dict) -> str:
    """The frames' tasks (task_index → meta/tasks.jsonl) in order of appearance, else episodes.jsonl's."""
    tasks_file = root / "meta" / "tasks.jsonl"
    if "task_index" in table.column_names and tasks_file.is_file():
        by_index = {}
        for row in read_jsonl(tasks_file):
            if "task_index" in row and "task" in row:
                by_index[int(row["task_index"])] = str(row["task"])
        indices = matrix(table, "task_index", np.int64)[:, 0]
        _, first = np.unique(indices, return_index=True)
        ordered = [int(indices[i]) for i in sorted(first)]
        missing = [i for i in ordered if i not in by_index]
        if missing:
            raise AnnotationError(f"task_index {missing[0]} is not in {tasks_file}")
        return "; ".join(dict.fromkeys(by_index[i] for i in ordered))
    tasks = entry.get("tasks") or []
    return "; ".join(str(t) for t in tasks) if isinstance(tasks, list) else str(tasks)


def _raw_columns(table: pa.Table, annotations: dict) -> dict[str, pa.Array]:
    n = table.num_rows
    out: dict[str, pa.Array] = {}
    sources = {
        "robocoin.timestamp": "timestamp",
        "robocoin.frame_index": "frame_index",
        "robocoin.index": "index",
        "robocoin.task_index": "task_index",
        "robocoin.observation.state": "observation.state",
        "robocoin.action": "action",
    }
    fields = {f.name: f for f in RAW_COLUMNS}
    for name, source in sources.items():
        kind = fields[name].type
        if source not in table.column_names:
            out[name] = pa.nulls(n, kind)
            continue
        col = table.column(source).combine_chunks()
        if pa.types.is_list(kind) and pa.types.is_fixed_size_list(col.type):
            # Cast values, then re-wrap: fixed→variable list casts are not in every pyarrow.
            offsets = pa.array(np.arange(n + 1, dtype=np.int32) * col.type.list_size)
            col = pa.ListArray.from_arrays(offsets, col.flatten().cast(kind.value_type), mask=col.is_null())
        out[name] = col.cast(kind)
    out["robocoin.subtasks"] = (
        annotations["subtasks"] if annotations["subtasks"] is not None else pa.nulls(n, pa.list_(pa.string()))
    )
    out["robocoin.scene"] = annotations["scene"] if annotations["scene"] is not None else pa.nulls(n, pa.string())
    for label in MOTION_LABELS:
        for kind in ("state", "action"):
            column = f"{label}_{kind}"
            out[f"robocoin.{column}"] = _list_of_strings(annotations["motion"].get(column), n)
    return out
