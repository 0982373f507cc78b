"""The episode writer every converter ends in: frame table, media and catalog row of one episode.

A converter turns its native arrays into an `EpisodeArrays` (the 23-D contract, per ARCHITECTURE.md
§2.1; a source it had to resample adds its grid times and per-camera sync figures), describes it in
an `EpisodeMeta` and hands both with its `CameraFile`s to `write_episode`, which checks the values,
writes the frame table atomically and places the mp4s in the workspace: copied *without re-encoding*
(never a hard link to the input: a reflink where the filesystem has them, else a byte copy; on a
remote workspace an upload of the checked local copy), or encoded by the converter into the staged
folder. Every mp4 is checked there, so an episode is either fully in the workspace or not at all,
and every source's catalog row is built by the same code.
"""

import logging
import os
import shutil
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import pyarrow as pa

import schemas
from core.clone import copy_file
from core.video import VideoError, VideoInfo, media_facts, probe
from core.workspace import Workspace
from ingest.errors import IngestError, VideoFileError
from schemas.arrow import fixed_list
from tagging import tag_episode
from transforms import se3
from transforms.finite import first_nonfinite_valid
from transforms.quality import episode_quality

log = logging.getLogger(__name__)

# Codecs LeRobot (PyAV / torchcodec on FFmpeg) decodes: these are copied as they are.
COPYABLE_CODECS = ("av1", "h264", "hevc", "vp9")


class EpisodeDataError(IngestError):
    """Arrays that break the contract: wrong shapes, NaN, non-unit quaternions."""


@dataclass(frozen=True)
class CameraSync:
    """How one camera's frames met the episode's grid (a source resampled onto the fps grid: AMP)."""

    error_ns: np.ndarray  # [N] int64: |image stamp − tick| of the image used at each tick
    dropped: np.ndarray  # [N] bool: no image near enough to the tick; the previous one repeats


@dataclass
class EpisodeArrays:
    """One episode on its frame grid, in the contract's units and frames.

    Masked entries may hold anything finite; they are zeroed before writing. A source already on its
    own fixed-rate frames leaves `timestamp_ns` and `camera_sync` out: frame k is at round(k / fps)
    and is camera frame k exactly.
    """

    state: np.ndarray  # [N, 23]
    state_mask: np.ndarray  # [N, 23] bool
    action: np.ndarray  # [N, 23]
    action_mask: np.ndarray  # [N, 23] bool
    camera_pose: np.ndarray | None = None  # [N, 9] or None (no camera pose at all)
    camera_pose_valid: np.ndarray | None = None  # [N] bool
    base_velocity: np.ndarray | None = None  # [N, 2]
    base_velocity_valid: np.ndarray | None = None  # [N] bool
    subtask_index: np.ndarray | None = None  # [N] int, -1 outside any span
    extra: dict[str, pa.Array] = field(default_factory=dict)  # source-specific columns, prefixed
    timestamp_ns: np.ndarray | None = None  # [N] int64 ns from the first frame (a resampled grid)
    camera_sync: Mapping[str, CameraSync] | None = None  # per camera role, in schemas.CAMERA_ROLES order

    @property
    def frames(self) -> int:
        return len(self.state)


def check_arrays(ep: EpisodeArrays) -> None:
    """Shapes, finiteness of supervised values and unit quaternions; raises `EpisodeDataError`."""
    n = ep.frames
    for name in ("state", "action"):
        values, mask = getattr(ep, name), getattr(ep, f"{name}_mask")
        if values.shape != (n, schemas.STATE_DIM) or mask.shape != (n, schemas.STATE_DIM):
            raise EpisodeDataError(f"{name} is {values.shape} with mask {mask.shape}, expected ({n}, 23)")
        bad = mask & ~np.isfinite(values)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise EpisodeDataError(f"{name}[{row}, {col}] ({schemas.STATE_NAMES[col]}) is not finite")
        for block in (schemas.LEFT_EE_SLICE, schemas.RIGHT_EE_SLICE, schemas.CAMERA_SLICE):
            quat = values[:, block][:, 3:]
            valid = mask[:, block].all(axis=1)
            unit = se3.check_unit_quaternions(quat)
            wrong = valid & ~unit
            if wrong.any():
                row = int(np.argmax(wrong))
                label = schemas.STATE_NAMES[block.start].rsplit(".", 1)[0]
                raise EpisodeDataError(
                    f"{name} {label} quaternion at frame {row} has norm {np.linalg.norm(quat[row]):.4f}, expected 1"
                )
    if ep.camera_pose is not None:
        valid = ep.camera_pose_valid
        if ep.camera_pose.shape != (n, schemas.CAMERA_POSE_DIM) or valid is None or valid.shape != (n,):
            raise EpisodeDataError(f"camera_pose is {ep.camera_pose.shape}, expected ({n}, 9) with a validity flag")
        unit = se3.check_unit_quaternions(ep.camera_pose[:, 3:7])
        if (valid & ~unit).any():
            row = int(np.argmax(valid & ~unit))
            raise EpisodeDataError(f"camera pose quaternion at frame {row} is not unit norm")


def check_finite(table: pa.Table) -> None:
    """No NaN or infinity where a frame table marks a value valid: the rule every converter's frame
    table passes before anything of its episode is written (transforms.finite, which export applies
    too). Raises `EpisodeDataError` naming the column, the frame and the dimension."""
    found = first_nonfinite_valid(table)
    if found is not None:
        raise EpisodeDataError(found.describe())


def _continuous(values: np.ndarray, mask: np.ndarray, like: np.ndarray | None = None, like_mask=None) -> np.ndarray:
    """Each pose block's quaternions sign-continuous along the episode (over its valid rows). With
    `like` (the state), the action's blocks then take the state's hemisphere: action_t is the pose
    after state_t, so a window's chunk continues from its state instead of starting at −q."""
    out = np.array(values, dtype=np.float64, copy=True)
    for block in (schemas.LEFT_EE_SLICE, schemas.RIGHT_EE_SLICE, schemas.CAMERA_SLICE):
        q = slice(block.start + 3, block.stop)
        quat = out[:, q]
        valid = mask[:, block].all(axis=1)
        if valid.any():
            quat[valid] = se3.continuous_quaternions(quat[valid])
            if like is not None:
                both = valid & like_mask[:, block].all(axis=1)
                dots = np.einsum("ij,ij->i", quat[both], like[both, q])
                if both.any() and np.count_nonzero(dots < 0) > both.sum() / 2:
                    quat[valid] *= -1.0
            out[:, q] = quat
    return out


def pose_jumps(ep: EpisodeArrays) -> tuple[float, float]:
    """Largest frame-to-frame position (m) and rotation (rad) step over the valid state poses."""
    pos_jump, rot_jump = 0.0, 0.0
    for block in (schemas.LEFT_EE_SLICE, schemas.RIGHT_EE_SLICE, schemas.CAMERA_SLICE):
        p = ep.state[:, block]
        both = ep.state_mask[1:, block].all(axis=1) & ep.state_mask[:-1, block].all(axis=1)
        if both.any():
            d = np.linalg.norm(np.diff(p[:, :3], axis=0), axis=1)[both]
            r = se3.rotation_angle_between(p[1:, 3:][both], p[:-1, 3:][both])
            pos_jump, rot_jump = max(pos_jump, float(d.max())), max(rot_jump, float(r.max()))
    return pos_jump, rot_jump


def _contract_columns(ep: EpisodeArrays) -> dict[str, np.ndarray]:
    """State, action, camera pose and base velocity as written: quaternions sign-continuous over the
    valid rows, masked values zeroed."""
    n = ep.frames
    state_mask = ep.state_mask.astype(bool)
    action_mask = ep.action_mask.astype(bool)
    state = np.where(state_mask, _continuous(ep.state, state_mask), 0.0)
    action = np.where(action_mask, _continuous(ep.action, action_mask, state, state_mask), 0.0)
    if ep.camera_pose is None or ep.camera_pose_valid is None:
        camera_pose, camera_valid = np.zeros((n, schemas.CAMERA_POSE_DIM)), np.zeros(n, dtype=bool)
    else:
        camera_valid = ep.camera_pose_valid.astype(bool)
        camera_pose = np.array(ep.camera_pose, dtype=np.float64, copy=True)
        if camera_valid.any():
            camera_pose[camera_valid, 3:7] = se3.continuous_quaternions(camera_pose[camera_valid, 3:7])
        camera_pose[~camera_valid] = 0.0
    if ep.base_velocity is None or ep.base_velocity_valid is None:
        base, base_valid = np.zeros((n, 2)), np.zeros(n, dtype=bool)
    else:
        base_valid = ep.base_velocity_valid.astype(bool)
        base = np.where(base_valid[:, None], ep.base_velocity, 0.0)  # a NaN marked valid stays, for check_finite
    return {
        "state": state,
        "state_mask": state_mask,
        "action": action,
        "action_mask": action_mask,
        "camera_pose": camera_pose,
        "camera_pose_valid": camera_valid,
        "base_velocity": base,
        "base_velocity_valid": base_valid,
    }


def _camera_sync(ep: EpisodeArrays, role: str) -> CameraSync:
    """The role's sync figures; none given: every row is its camera frame, exactly on time."""
    if ep.camera_sync is not None:
        return ep.camera_sync[role]
    return CameraSync(error_ns=np.zeros(ep.frames, dtype=np.int64), dropped=np.zeros(ep.frames, dtype=bool))


def frame_table(episode_id: str, ep: EpisodeArrays, schema: pa.Schema, fps: int) -> pa.Table:
    """The frame table of one episode: row k is camera frame k of every camera."""
    n = ep.frames
    if ep.timestamp_ns is None:
        timestamp = (np.arange(n, dtype=np.int64) * 2 * 10**9 + fps) // (2 * fps)  # round(k/fps) ns
    else:
        timestamp = np.asarray(ep.timestamp_ns).astype(np.int64)
    values = _contract_columns(ep)
    data: dict[str, pa.Array] = {
        "episode_id": pa.array([episode_id] * n, pa.string()),
        "frame_index": pa.array(np.arange(n, dtype=np.int32)),
        "timestamp": pa.array(timestamp),
    }
    for name in ("state", "state_mask", "action", "action_mask", "camera_pose"):
        data[name] = fixed_list(values[name], np.bool_ if name.endswith("_mask") else np.float32)
    data["camera_pose_valid"] = pa.array(values["camera_pose_valid"])
    data["base_velocity"] = fixed_list(values["base_velocity"])
    data["base_velocity_valid"] = pa.array(values["base_velocity_valid"])
    subtask = ep.subtask_index if ep.subtask_index is not None else np.full(n, -1)
    data["subtask_index"] = pa.array(np.asarray(subtask, dtype=np.int32))
    for role in schemas.CAMERA_ROLES:
        sync = _camera_sync(ep, role)
        data[f"{role}.video_frame"] = pa.array(np.arange(n, dtype=np.int32))  # one mp4 frame per row
        data[f"{role}.sync_error_ns"] = pa.array(np.asarray(sync.error_ns, dtype=np.int64))
        data[f"{role}.dropped"] = pa.array(np.asarray(sync.dropped, dtype=bool))
    data.update(ep.extra)
    return pa.table(data, schema=schema)


# -- media ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CameraFile:
    """A camera stream of the episode and what the catalog says of it.

    Where its mp4 comes from: `path`, a file on disk (`ours`: one this converter wrote for the
    episode, moved in rather than copied); `open`, a readable binary stream (a tar member);
    `produce`, a function that writes the mp4 itself at the path it is handed (a source whose frames
    must be encoded once, e.g. JPEG blobs), streaming, so no episode's frames are held in memory.
    With none of the three, `write_episode`'s `write_media` encodes it (several cameras in one pass).
    """

    role: str
    label: str  # where it came from, for errors and the catalog (a path, a topic, or "shard.tar:member")
    path: Path | None = None
    open: Callable[[], BinaryIO] | None = None
    produce: Callable[[Path], None] | None = None
    ours: bool = False
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    distortion_model: str = ""
    distortion: tuple[float, ...] = ()
    source_frame_count: int | None = None  # source images the mp4 holds (None: the mp4's own frame count)
    source_missing_frames: int = 0  # frames the source's own stamps show were never recorded


def place_file(camera: CameraFile, dest: Path) -> None:
    """The source bytes at `dest`, unchanged (never decoded), or the camera's `produce` encoding it there.

    A copy, never a hard link: a link would make the workspace's media the user's input file itself
    (an extracted release's mp4), so an edit of the export or the workspace would change the raw
    download. A reflink where the filesystem has them costs no more than a link (core.clone)."""
    if camera.produce is not None:
        camera.produce(dest)
        return
    if camera.open is not None:
        with camera.open() as src, open(dest, "wb") as out:
            shutil.copyfileobj(src, out, 8 << 20)
        return
    if camera.path is None:
        return  # encoded into the staged folder by the episode's `write_media`
    if camera.ours:
        try:
            os.replace(camera.path, dest)  # our own temporary, on the same filesystem
            return
        except OSError:
            pass
    copy_file(camera.path, dest)


LENS_FIELDS = ("fx", "fy", "cx", "cy", "distortion_model")


def lens_fields(intrinsics: object) -> dict[str, Any]:
    """`CameraFile`'s lens keywords from a record that has them as attributes (fx, fy, cx, cy,
    distortion_model, distortion): one spelling for every converter that parses its own intrinsics."""
    fields = {name: getattr(intrinsics, name) for name in LENS_FIELDS}
    return {**fields, "distortion": tuple(intrinsics.distortion)}


def _camera_row(camera: CameraFile, media_rel: str, info: VideoInfo, sync: CameraSync, facts: dict) -> dict:
    frames = len(sync.dropped)
    return {
        "role": camera.role,
        "topic": camera.label,
        "media_path": f"{media_rel}/{camera.role}.mp4",
        "codec": info.codec,
        "width": info.width,
        "height": info.height,
        **{name: getattr(camera, name) for name in LENS_FIELDS},
        "distortion": list(camera.distortion),
        "frame_count": frames,
        "source_frame_count": facts["frame_count"] if camera.source_frame_count is None else camera.source_frame_count,
        "dropped_frames": int(sync.dropped.sum()),
        "source_missing_frames": camera.source_missing_frames,
        **{k: v for k, v in facts.items() if k != "frame_count"},  # media_bytes, timestamps_on_grid, image_histogram…
    }


def _checked_video(camera: CameraFile, dest: Path, frames: int, fps: int) -> tuple[VideoInfo, dict]:
    """The placed mp4's stream facts; raises `VideoFileError` unless it holds `frames` frames in a
    codec LeRobot decodes. Demuxes every packet (no decode), so a truncated file is caught."""
    try:
        info = probe(dest)
        facts = media_facts(dest, frames, fps)
    except VideoError as exc:
        raise VideoFileError(f"{camera.label}: unreadable or truncated video ({exc})") from exc
    if info.codec not in COPYABLE_CODECS:
        raise VideoFileError(f"{camera.label}: codec {info.codec} is not one LeRobot decodes {COPYABLE_CODECS}")
    if facts["frame_count"] != frames:
        raise VideoFileError(f"{camera.label}: {facts['frame_count']} video frames but {frames} state frames")
    return info, facts


def place_media(
    media_tmp: Path,
    media_rel: str,
    ep: EpisodeArrays,
    fps: int,
    cameras: list[CameraFile],
    write_media: Callable[[Path], None] | None = None,
) -> list[dict]:
    """Every camera's mp4 in the staged media folder, checked; returns their catalog rows.

    `write_media` (if given) first writes the mp4s of the cameras that name no file of their own."""
    if write_media is not None:
        write_media(media_tmp)
    for camera in cameras:
        try:
            place_file(camera, media_tmp / f"{camera.role}.mp4")
        except OSError as exc:
            raise VideoFileError(f"{camera.label}: cannot copy: {exc}") from exc
        except VideoError as exc:
            raise VideoFileError(f"{camera.label}: cannot encode: {exc}") from exc

    def check(camera: CameraFile) -> tuple[VideoInfo, dict]:
        return _checked_video(camera, media_tmp / f"{camera.role}.mp4", ep.frames, fps)

    # The cameras are checked side by side (PyAV releases the GIL); the first camera's error wins.
    with ThreadPoolExecutor(max(1, len(cameras))) as pool:
        checked = list(pool.map(check, cameras))
    return [
        _camera_row(camera, media_rel, info, _camera_sync(ep, camera.role), facts)
        for camera, (info, facts) in zip(cameras, checked, strict=True)
    ]


@dataclass
class EpisodeMeta:
    """Catalog fields a converter knows about its episode (the rest is computed here)."""

    episode_id: str
    source: str
    robot_type: str
    fps: int
    task: str
    reference_frame: str
    input_path: str
    content_hash: str
    converter_version: str
    licence: str
    embodiment: str = "robot"
    subtasks: list[dict] = field(default_factory=list)
    scene_text: str = ""
    action_next_frame_dims: list[int] = field(default_factory=list)  # see schemas.EPISODE
    start_time_ns: int = 0

    def __post_init__(self) -> None:
        """Text from the dataset is kept up to `TEXT_MAX_CHARS` (a warning says when it is cut)."""
        self.task = _bounded(self.task, "task text", self.episode_id)
        self.scene_text = _bounded(self.scene_text, "scene text", self.episode_id)
        self.subtasks = [
            {**s, "text": _bounded(s["text"], "subtask text", self.episode_id)}
            if isinstance(s, dict) and isinstance(s.get("text"), str)
            else s
            for s in self.subtasks
        ]


# The longest task, scene or subtask text the catalog keeps (an instruction is a sentence or a
# paragraph; RoboCOIN's longest are a few hundred characters). A longer one (a log pasted by
# mistake, hostile metadata) is cut here, with a warning, so the catalog and exports stay small.
TEXT_MAX_CHARS = 8192


def _bounded(text: str, what: str, episode_id: str) -> str:
    if not isinstance(text, str) or len(text) <= TEXT_MAX_CHARS:
        return text
    log.warning(
        "episode %s: its %s of %d characters is cut to the first %d", episode_id, what, len(text), TEXT_MAX_CHARS
    )
    return text[:TEXT_MAX_CHARS]


def _sync_figures(ep: EpisodeArrays) -> dict[str, Any]:
    """The catalog's sync error (ms) over every camera's ticks, and the frames no image was near."""
    if ep.camera_sync is None:
        return {"sync_error_max_ms": 0.0, "sync_error_mean_ms": 0.0, "dropped_frames": 0}
    errors = np.concatenate([s.error_ns for s in ep.camera_sync.values()]) / 1e6
    return {
        "sync_error_max_ms": float(errors.max()),
        "sync_error_mean_ms": float(errors.mean()),
        "dropped_frames": int(sum(int(s.dropped.sum()) for s in ep.camera_sync.values())),
    }


def catalog_row(meta: EpisodeMeta, ep: EpisodeArrays, cameras: list[dict], frames_rel: str) -> dict:
    """The episode's catalog row (schemas.EPISODE): what the converter said, and what is measured."""
    pos_jump, rot_jump = pose_jumps(ep)
    masks = {"state_mask": ep.state_mask, "action_mask": ep.action_mask}
    camera = {"camera_pose": ep.camera_pose, "camera_pose_valid": ep.camera_pose_valid}
    text = {"task": meta.task, "subtasks": meta.subtasks}
    quality = episode_quality(embodiment=meta.embodiment, **masks, **camera, **text)
    return {
        "episode_id": meta.episode_id,
        "source": meta.source,
        "embodiment": meta.embodiment,
        "robot_type": meta.robot_type,
        "fps": meta.fps,
        "frame_count": ep.frames,
        "duration_s": ep.frames / meta.fps,
        "start_time_ns": int(meta.start_time_ns),
        "task": meta.task,
        "subtasks": meta.subtasks,
        "scene_text": meta.scene_text,
        **tag_episode(meta.scene_text, meta.task, meta.subtasks),  # scene/activity tags + reasons
        "reference_frame": meta.reference_frame,
        "action_next_frame_dims": list(meta.action_next_frame_dims),
        "cameras": cameras,
        **_sync_figures(ep),
        "max_position_jump_m": pos_jump,
        "max_rotation_jump_rad": rot_jump,
        **quality,  # camera validity, camera jumps, wrist coverage, text/action presence, clips
        "frames_path": frames_rel,
        "input_path": meta.input_path,
        "content_hash": meta.content_hash,
        "converter_version": meta.converter_version,
        "licence": meta.licence,
        "ingested_at": datetime.now(UTC).replace(microsecond=0),
    }


def write_episode(
    ws: Workspace,
    meta: EpisodeMeta,
    ep: EpisodeArrays,
    cameras: list[CameraFile],
    schema: pa.Schema,
    extra_cameras: list[dict] | None = None,
    *,
    write_media: Callable[[Path], None] | None = None,
) -> dict:
    """Check, write the frame table and place the camera files; returns the catalog row.

    Every camera must hold exactly one frame per state row, in a codec LeRobot reads; the check runs
    on the placed copy (a demux, no decode), so a truncated file is caught here.
    `extra_cameras` are catalog-only rows (streams kept for reference, not placed or exported).
    `write_media(folder)` encodes the cameras that name no file of their own into the staged folder.
    """
    check_arrays(ep)
    frames_rel = ws.frames_relpath(meta.episode_id)
    media_rel = ws.media_relpath(meta.episode_id)
    table = frame_table(meta.episode_id, ep, schema, meta.fps)
    check_finite(table)  # before any file of the episode is written
    # The media folder is staged locally (a sibling in a local workspace) and checked there, then
    # replaces the old one whole; the frame table follows. The catalog row (written by the runner
    # after this returns) is the last thing to appear, so it never points at incomplete files.
    with ws.staged_dir(media_rel) as media_tmp:
        rows = place_media(media_tmp, media_rel, ep, meta.fps, cameras, write_media)
    ws.write_table(table, frames_rel)
    return catalog_row(meta, ep, rows + list(extra_cameras or []), frames_rel)


def next_frame_action(state: np.ndarray, state_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Action_t = state_{t+1} (the last frame repeats) with its mask: for sources whose only notion
    of a command is where the tracked body went next (human hands and heads)."""
    action = np.concatenate([state[1:], state[-1:]], axis=0)
    mask = np.concatenate([state_mask[1:], state_mask[-1:]], axis=0)
    return action, mask


def human_episode_arrays(
    state: np.ndarray,
    state_mask: np.ndarray,
    camera_pose: np.ndarray,
    camera_pose_valid: np.ndarray,
    spans: list[dict],
    extra: dict[str, pa.Array],
) -> EpisodeArrays:
    """A human episode's arrays: the action is the next frame's state (`next_frame_action`: a human
    source's only notion of a command), the subtask index comes from the spans."""
    action, action_mask = next_frame_action(state, state_mask)
    subtask_index = spans_to_subtask_index(spans, len(state))
    return EpisodeArrays(
        state, state_mask, action, action_mask, camera_pose, camera_pose_valid, subtask_index=subtask_index, extra=extra
    )  # no base motion


def spans_to_subtask_index(spans: list[dict], n: int) -> np.ndarray:
    """Per frame, the index of the first span [start, end) covering it, else -1."""
    index = np.full(n, -1, dtype=np.int32)
    for i in range(len(spans) - 1, -1, -1):  # reversed so the first span wins where they overlap
        s = spans[i]
        index[max(0, s["start"]) : min(n, s["end"])] = i
    return index
