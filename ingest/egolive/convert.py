"""One EgoLive episode folder → one workspace episode `egolive/<folder name>`.

The files are read through `ingest.egolive.layout` (THE PROJECT'S ASSUMED LAYOUT, not EgoLive's
published format; see settings.toml); this module only resamples and maps onto the contract
(ARCHITECTURE.md §2.1), in the recording's world (SLAM) frame:

- Frames by selection: output frame j is left-video frame j·step, step = source fps / target fps
  (60 / 30 = 2 by default; the source fps comes from meta.json, else the layout), so an episode of F
  source frames has N = ceil(F / step) frames. Frame j's time is the capture time the frame
  timestamps give for frame j·step (kept as `egolive.timestamp_ns`).
- Poses are interpolated at those times between the two bracketing samples of each stream
  (positions linearly, rotations by slerp). A sample is valid only where both bracketing samples are
  valid (camera: the trajectory row is present and, if the layout names one, flagged tracked; hand:
  its `valid` flag) and at most `max_gap_source_frames` source periods apart, inside the stream's
  time range; anything else is masked and its source rows are never read as values.
- state 0–6 / 7–13: left / right wrist pose; 14–20: the left camera's pose (T_world_leftcam, OpenCV
  optical); 21/22 (grippers) always masked: humans have none. action = the next frame's state
  (`next_frame_action`, last frame repeated), with its mask. camera_pose = camera pose + (fov_y,
  fov_x) from the left camera's pinhole fx/fy, valid where the camera pose is. No base velocity.
- Video: left.mp4 is decoded frame by frame with PyAV, every step-th frame is encoded once to AV1
  as `front` (streaming, inside `write_episode`); the right camera is listed in the catalog only.
- Subtask spans (source frames, exclusive end) become [ceil(start/step), ceil(end/step)); a span not
  inside the episode (or covering no selected frame) is dropped with a warning, the episode kept.
- Raw columns `egolive.*`: source frame index and capture time; per hand the 21 3-D keypoints
  (interpolated like the positions, world frame) with their validity, and the MANO parameters the
  file has (taken from the nearest hand row, not interpolated; null where the hand is invalid).
"""

import io
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

import schemas
from core import __version__
from core.digest import sha256_digest
from core.video import CODECS, VideoDecodeError, VideoError, VideoInfo, failure_reason, probe, transcode
from core.workspace import Workspace
from ingest.converter import Outcome
from ingest.egolive import EgoliveJob
from ingest.egolive.errors import CorruptVideoError, FrameCountMismatchError, FrameRateError, TrajectoryCoverageError
from ingest.egolive.layout import EpisodeFolder, HandTrack, Intrinsics, PoseTrack, Span
from ingest.egolive.settings import HAND_SIDES, KEYPOINTS, MANO_PARTS
from ingest.writer import (
    CameraFile,
    EpisodeMeta,
    human_episode_arrays,
    write_episode,
)
from schemas.arrow import fixed_list
from transforms import se3
from transforms.sync import interpolate_pose_pairs

SOURCE = "egolive"
CONVERTER_VERSION = f"activescale-egolive/{__version__}"
VIDEO_CODEC = CODECS["av1"]
RIGHT_CAMERA_ROLE = "stereo_right"  # catalog-only; deliberately not one of schemas.CAMERA_ROLES
HAND_BLOCKS = {"left": schemas.LEFT_EE_SLICE, "right": schemas.RIGHT_EE_SLICE}

log = logging.getLogger(__name__)

RAW_COLUMNS = [
    pa.field("egolive.source_frame", pa.int32()),  # left-video frame index at the source fps
    pa.field("egolive.timestamp_ns", pa.int64()),  # capture time of that frame, source clock (ns)
    *(
        field
        for side in HAND_SIDES
        for field in (
            pa.field(f"egolive.{side}_hand.keypoints_3d", pa.list_(pa.float32(), KEYPOINTS * 3)),  # world, MANO order
            pa.field(f"egolive.{side}_hand.keypoints_valid", pa.bool_()),
            *(pa.field(f"egolive.{side}_hand.{part}", pa.list_(pa.float32())) for part in MANO_PARTS),  # flattened
        )
    ),
]
FRAME_SCHEMA = schemas.frame_schema_with(RAW_COLUMNS)


def content_hash(folder: EpisodeFolder) -> str:
    """Bytes of every input read, plus the layout they were read with (a changed layout re-ingests)."""
    parts = [(f"{folder.folder.name}/{p.name}", lambda p=p: open(p, "rb")) for p in folder.hashed_inputs()]
    parts.append(("layout+converter", lambda: io.BytesIO(f"{folder.layout.canonical}\n{CONVERTER_VERSION}".encode())))
    return sha256_digest(parts)


def convert(job: EgoliveJob) -> Outcome:
    """One episode folder (`ingest.converter.ingest_episode` runs it and locates its errors)."""
    layout = job.layout
    folder = EpisodeFolder(job.input_path, layout)
    ws = Workspace(job.workspace)
    digest = content_hash(folder)  # also fails early, naming the file, when a required one is missing
    if job.unchanged(ws, digest):
        return Outcome("skipped")

    info = folder.meta()
    source_fps = info.fps or layout.source_fps
    step = _frame_step(folder, source_fps)
    left_video, video, frame_ns = _left_video(folder)
    source_index = np.arange(0, len(frame_ns), step)
    query_ns = frame_ns[source_index]
    max_gap_ns = int(round(layout.max_gap_source_frames * 1e9 / source_fps))
    cam_pose, cam_ok = _camera_poses(folder, frame_ns, query_ns, max_gap_ns)
    intrinsics = folder.intrinsics("left", (video.width, video.height))

    n = len(source_index)
    state = np.zeros((n, schemas.STATE_DIM))
    state_mask = np.zeros((n, schemas.STATE_DIM), dtype=bool)
    state[:, schemas.CAMERA_SLICE], state_mask[:, schemas.CAMERA_SLICE] = cam_pose, cam_ok[:, None]
    extra = {
        "egolive.source_frame": pa.array(source_index.astype(np.int32)),
        "egolive.timestamp_ns": pa.array(query_ns),
    }
    for side in HAND_SIDES:
        hand = folder.hand(side, frame_ns)
        wrist, ok, hand_columns = _hand_columns(hand, side, query_ns, max_gap_ns, cam_pose, cam_ok)
        state[:, HAND_BLOCKS[side]], state_mask[:, HAND_BLOCKS[side]] = wrist, ok[:, None]
        extra |= hand_columns
    # Humans have no grippers: 21/22 stay masked.

    fov_y, fov_x = intrinsics.fov
    camera_pose = np.concatenate([cam_pose, np.tile([fov_y, fov_x], (n, 1))], axis=1)
    spans = convert_spans(
        folder.subtasks(), len(frame_ns), step, label=str(folder.file("subtasks")), episode=job.episode_id
    )
    arrays = human_episode_arrays(state, state_mask, camera_pose, cam_ok, spans, extra)
    front = _front_camera(left_video, intrinsics, _front_producer(left_video, step, n, layout.target_fps))
    meta = EpisodeMeta(
        action_next_frame_dims=list(range(schemas.STATE_DIM)),  # humans: action = the next frame's poses
        episode_id=job.episode_id,
        source=SOURCE,
        robot_type=layout.robot_type,
        fps=layout.target_fps,
        task=info.task,
        reference_frame=layout.reference_frame,
        input_path=job.input_path,
        content_hash=digest,
        converter_version=CONVERTER_VERSION,
        licence=info.licence or layout.licence,
        embodiment="human",
        subtasks=spans,
        scene_text=": ".join(t for t in (info.domain, info.scene) if t),
        start_time_ns=int(query_ns[0]),
    )
    return Outcome("ingested", write_episode(ws, meta, arrays, [front], FRAME_SCHEMA, _right_camera(folder)))


def _frame_step(folder: EpisodeFolder, source_fps: int) -> int:
    """Source frames per output frame: frames are taken by selection, so the rates must divide."""
    target_fps = folder.layout.target_fps
    if source_fps % target_fps:
        raise FrameRateError(
            f"{folder.file('meta')}: source fps {source_fps} is not a whole multiple of the target fps "
            f"{target_fps} "
            "(frames are taken by selection; set [timing].target_fps in the layout)"
        )
    return source_fps // target_fps


def _left_video(folder: EpisodeFolder) -> tuple[Path, VideoInfo, np.ndarray]:
    """The left video, its probed facts, and the capture time (ns) of each of its frames."""
    left_video = folder.file("left_video")
    try:
        video = probe(left_video, count_frames=True)
    except VideoError as exc:
        raise CorruptVideoError(f"{left_video}: unreadable or truncated video ({failure_reason(exc)})") from exc
    frame_ns = folder.frame_timestamps()
    if video.frame_count != len(frame_ns):
        raise FrameCountMismatchError(
            f"{left_video}: {video.frame_count} video frames but {folder.file('frame_timestamps')} "
            f"has {len(frame_ns)} timestamps"
        )
    return left_video, video, frame_ns


def _camera_poses(
    folder: EpisodeFolder, frame_ns: np.ndarray, query_ns: np.ndarray, max_gap_ns: int
) -> tuple[np.ndarray, np.ndarray]:
    """T_world_leftcam at the query times and where it is valid; a trajectory on another clock fails."""
    camera = folder.camera_trajectory()
    if not len(camera.stamps_ns) or camera.stamps_ns[-1] < frame_ns[0] or camera.stamps_ns[0] > frame_ns[-1]:
        span = f"{camera.stamps_ns[0]}..{camera.stamps_ns[-1]} ns" if len(camera.stamps_ns) else "no rows"
        raise TrajectoryCoverageError(
            f"{camera.label}: trajectory ({span}) does not overlap the video's frames "
            f"({frame_ns[0]}..{frame_ns[-1]} ns): another clock or another recording"
        )
    return interpolate_poses(camera, brackets(camera.stamps_ns, camera.valid, query_ns, max_gap_ns))


def _hand_columns(
    hand: HandTrack, side: str, query_ns: np.ndarray, max_gap_ns: int, cam_pose: np.ndarray, cam_ok: np.ndarray
) -> tuple[np.ndarray, np.ndarray, dict[str, pa.Array]]:
    """One hand at the query times: wrist poses, where valid, and its `egolive.<side>_hand.*` columns."""
    n = len(query_ns)
    wrist, ok, keypoints, mano = _resample_hand(hand, query_ns, max_gap_ns, cam_pose, cam_ok)
    kp_ok = ok & (keypoints is not None)
    kp = (
        np.where(kp_ok[:, None], keypoints.reshape(n, -1), 0.0)
        if keypoints is not None
        else np.zeros((n, KEYPOINTS * 3))
    )
    columns = {
        f"egolive.{side}_hand.keypoints_3d": fixed_list(kp),
        f"egolive.{side}_hand.keypoints_valid": pa.array(kp_ok),
    }
    for part in MANO_PARTS:
        columns[f"egolive.{side}_hand.{part}"] = _optional_lists(mano.get(part), ok)
    return wrist, ok, columns


def _front_camera(left_video: Path, intrinsics: Intrinsics, produce: Callable[[Path], None]) -> CameraFile:
    """The front camera: the left video's kept frames (encoded by `produce`) and its intrinsics."""
    return CameraFile(
        role="front",
        label=str(left_video),
        produce=produce,
        fx=intrinsics.fx,
        fy=intrinsics.fy,
        cx=intrinsics.cx,
        cy=intrinsics.cy,
        distortion_model=intrinsics.model,
        distortion=intrinsics.distortion,
    )


# -- resampling ------------------------------------------------------------------------------------


@dataclass
class Brackets:
    """For each query time: the source samples just before/after it, the weight of `hi`, and whether
    the interpolated value is real (both samples valid, close enough, query inside the stream)."""

    lo: np.ndarray
    hi: np.ndarray
    weight: np.ndarray
    ok: np.ndarray

    @property
    def nearest(self) -> np.ndarray:
        return np.where(self.weight <= 0.5, self.lo, self.hi)


def brackets(stamps_ns: np.ndarray, valid: np.ndarray, query_ns: np.ndarray, max_gap_ns: int) -> Brackets:
    count = len(stamps_ns)
    if count == 0:
        zeros = np.zeros(len(query_ns), dtype=np.int64)
        return Brackets(zeros, zeros, np.zeros(len(query_ns)), np.zeros(len(query_ns), dtype=bool))
    first_at_or_after = np.searchsorted(stamps_ns, query_ns, side="left")
    hi = np.clip(first_at_or_after, 0, count - 1)
    exact = stamps_ns[hi] == query_ns  # a sample at the query time brackets it alone
    lo = np.where(exact, hi, np.clip(first_at_or_after - 1, 0, count - 1))
    inside = (query_ns >= stamps_ns[0]) & (query_ns <= stamps_ns[-1])
    gap = stamps_ns[hi] - stamps_ns[lo]
    ok = inside & valid[lo] & valid[hi] & (gap <= max_gap_ns)
    weight = np.where(gap > 0, (query_ns - stamps_ns[lo]) / np.maximum(gap, 1), 0.0)
    return Brackets(lo, hi, np.clip(weight, 0.0, 1.0), ok)


def interpolate_poses(track: PoseTrack, br: Brackets) -> tuple[np.ndarray, np.ndarray]:
    """[N, 7] poses at the query times (zeros where not ok): positions linear, rotations slerp."""
    out = np.zeros((len(br.ok), 7))
    if br.ok.any():
        out[br.ok] = interpolate_pose_pairs(track.poses[br.lo[br.ok]], track.poses[br.hi[br.ok]], br.weight[br.ok])
    return out, br.ok.copy()


def interpolate_linear(values: np.ndarray, br: Brackets) -> np.ndarray:
    """[N, ...] values at the query times (zeros where not ok)."""
    out = np.zeros((len(br.ok), *values.shape[1:]))
    if br.ok.any():
        w = br.weight[br.ok].reshape(-1, *([1] * (values.ndim - 1)))
        a, b = values[br.lo[br.ok]], values[br.hi[br.ok]]
        out[br.ok] = a + (b - a) * w
    return out


def _resample_hand(hand: HandTrack, query_ns, max_gap_ns, cam_pose, cam_ok):
    """Wrist poses, validity, keypoints [N, 21, 3] (or None) in the world frame, and MANO rows."""
    br = brackets(hand.stamps_ns, hand.valid, query_ns, max_gap_ns)
    wrist, ok = interpolate_poses(hand, br)
    keypoints = interpolate_linear(hand.keypoints, br) if hand.keypoints is not None else None
    if hand.frame == "left_camera":  # HaMeR-style camera-frame output: T_world_wrist = T_world_cam · T_cam_wrist
        ok &= cam_ok
        wrist = np.where(ok[:, None], wrist, 0.0)
        if ok.any():
            t_world_cam = se3.pose_to_matrix(cam_pose[ok])
            wrist[ok] = se3.matrix_to_pose(se3.compose(t_world_cam, se3.pose_to_matrix(wrist[ok])))
            if keypoints is not None:
                keypoints[ok] = (
                    np.einsum("nij,nkj->nki", t_world_cam[:, :3, :3], keypoints[ok]) + t_world_cam[:, None, :3, 3]
                )
    mano = {part: values[br.nearest] for part, values in (hand.mano or {}).items()}
    return wrist, ok, keypoints, mano


def _optional_lists(values: np.ndarray | None, valid: np.ndarray) -> pa.Array:
    """[N, D] rows as a list<float32> column, null where not valid (or all null when absent)."""
    n = len(valid)
    if values is None:
        return pa.nulls(n, pa.list_(pa.float32()))
    width = values.shape[1]
    flat = np.where(valid[:, None], values, 0.0).astype(np.float32).reshape(-1)
    offsets = pa.array(np.arange(n + 1, dtype=np.int32) * width)
    return pa.ListArray.from_arrays(offsets, pa.array(flat), mask=pa.array(~valid))


def convert_spans(spans: list[Span], source_frames: int, step: int, *, label: str, episode: str) -> list[dict]:
    """Source-fps spans → target-fps spans [ceil(start/step), ceil(end/step)), i.e. exactly the selected
    frames j·step the span covers. Spans not inside the episode are dropped with a warning."""
    out = []
    for i, span in enumerate(spans):
        if not (0 <= span.start < span.end <= source_frames):
            log.warning(
                "%s: episode %s: subtask span %d [%d, %d) %r is not inside the episode's %d source frames; dropped",
                label, episode, i, span.start, span.end, span.text, source_frames,
            )  # fmt: skip
            continue
        start, end = -(-span.start // step), -(-span.end // step)
        if start >= end:
            log.warning(
                "%s: episode %s: subtask span %d %r covers no kept frame; dropped", label, episode, i, span.text
            )
            continue
        out.append({"start": start, "end": end, "text": span.text, "skill": None})
    return out


# -- video -----------------------------------------------------------------------------------------


def _front_producer(path: Path, step: int, expected: int, fps: int):
    """`produce` for the front camera: decode the left video, keep every step-th frame, encode once."""

    def produce(dest: Path) -> None:
        try:  # FFmpeg's frame threads: decoding 4K is most of the cost
            kept = transcode(path, dest, fps, VIDEO_CODEC, step=step, threads=True)
        except VideoDecodeError as exc:
            raise CorruptVideoError(f"{path}: fails to decode ({exc})") from exc
        if kept != expected:
            dest.unlink(missing_ok=True)
            raise CorruptVideoError(
                f"{path}: decoded {kept} of the {expected} frames to keep (truncated or corrupt video)"
            )

    return produce


def _right_camera(folder: EpisodeFolder) -> list[dict]:
    path = folder.file("right_video")
    if path is None:
        return []
    row = {"role": RIGHT_CAMERA_ROLE, "topic": str(path), "media_path": None}
    try:  # reference only: a bad right video is noted in the catalog, never fails the episode
        info = probe(path)
        size = (info.width, info.height)
        row |= {"codec": info.codec, "width": info.width, "height": info.height, "source_frame_count": info.frame_count}
    except VideoError:
        size = None
        row["codec"] = "unreadable"
    intr = folder.intrinsics("right", size)
    if intr is not None:
        row |= {
            "width": intr.width,  # the probed size, or the calibrated one the values then refer to
            "height": intr.height,
            "fx": intr.fx,
            "fy": intr.fy,
            "cx": intr.cx,
            "cy": intr.cy,
            "distortion_model": intr.model,
            "distortion": list(intr.distortion),
        }
    return [row]
