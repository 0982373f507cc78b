"""One Aria recording (a `.vrs` and its MPS outputs) → workspace: poses → 23-D frame table; the RGB
frames, decoded from the VRS by projectaria_tools, → one mp4, encoded once.

Mapping (ARCHITECTURE.md §2.1), every pose in the closed-loop trajectory's world frame:
- Row k is RGB frame k (its device capture time in `aria.capture_timestamp_ns`); fps is the stream's
  nominal rate.
- Front camera pose (state 14–20, camera pose 9-D): T_world_device, interpolated at the frame's
  device time (positions linear, rotations slerp; masked outside the trajectory's span or across a
  gap longer than `trajectory_max_gap_s`), composed with T_device_camera of the RGB camera (factory
  calibration, or the online calibration nearest in time). The camera frame is the RGB sensor's as
  stored (+z forward, +x along image columns, +y along rows; not rotated upright).
- fov: the Fisheye624 model's focal length at the stored size as a pinhole (or the unprojected
  edges, `fov`); frames are not undistorted. The catalog keeps the model and its parameters.
- Wrists (state 0–6 / 7–13): MPS T_device_wrist moved to the world by the trajectory at the hand
  row's time, then interpolated onto the frame times between two usable rows at most
  `hand_max_gap_s` apart; a row is usable where the hand is tracked with confidence ≥
  `min_hand_confidence`. wrist_and_palm_poses.csv has positions only: the orientation is masked.
- Grippers masked; action = the next frame's poses.
"""

import logging
from functools import partial
from pathlib import Path

import numpy as np
import pyarrow as pa

import schemas
from core.digest import sha256_digest
from core.video import StreamEncoder, codec_by_name, cores_per_task
from core.workspace import Workspace
from ingest.aria import AriaJob, reading
from ingest.aria.errors import (
    AriaTimeRangeError,
    FrameTimestampError,
    MpsFileError,
    MpsMissingError,
    UnsafePathError,
    VrsReadError,
)
from ingest.aria.settings import AriaConfig
from ingest.converter import Outcome
from ingest.writer import CameraFile, EpisodeMeta, human_episode_arrays, write_episode
from transforms import se3
from transforms.intrinsics import fov_yx
from transforms.sync import TimeSyncError, bridged, check_monotonic, count_missing_frames, interpolate_pose_pairs

SOURCE = "aria"
CONVERTER_VERSION = "aria-1"
log = logging.getLogger(__name__)

RAW_COLUMNS = [
    pa.field("aria.capture_timestamp_ns", pa.int64()),  # device time of the RGB frame
    pa.field("aria.left.confidence", pa.float32()),  # MPS tracking confidence at the nearest hand row (NaN: none)
    pa.field("aria.right.confidence", pa.float32()),
    pa.field("aria.left.tracked", pa.bool_()),  # the wrist position is valid at this frame
    pa.field("aria.right.tracked", pa.bool_()),
]
FRAME_SCHEMA = schemas.frame_schema_with(RAW_COLUMNS)
SIDES = {"left": schemas.LEFT_EE_SLICE, "right": schemas.RIGHT_EE_SLICE}


def find_output(folder: Path, name: str, root: Path) -> Path | None:
    """The one file called `name` under `folder` (None: there is none). A link that leads out of ROOT
    is refused; two of them make the recording ambiguous."""
    found = sorted(p for p in folder.rglob(name) if p.is_file())
    for p in found:
        if not p.resolve().is_relative_to(root.resolve()):
            raise UnsafePathError(f"{p} is a link to {p.resolve()}, outside {root.resolve()}: not read")
    if len(found) > 1:
        raise MpsFileError(f"{folder} holds {len(found)} files named {name} ({', '.join(map(str, found))}): which one?")
    return found[0] if found else None


def locate(job: AriaJob) -> dict[str, Path | None]:
    """The recording's MPS outputs and task file (each None where absent)."""
    cfg, folder, root = job.config, Path(job.mps_folder), Path(job.root)
    hands = next((p for name in cfg.hand_tracking_files if (p := find_output(folder, name, root))), None)
    task = Path(job.input_path).parent / cfg.task_file if cfg.task_file else None
    if task is not None and task.exists() and not task.resolve().is_relative_to(root.resolve()):
        raise UnsafePathError(f"{task} is a link to {task.resolve()}, outside {root.resolve()}: not read")
    return {
        "trajectory": find_output(folder, cfg.trajectory_file, root),
        "online_calibration": find_output(folder, cfg.online_calibration_file, root)
        if cfg.camera_calibration == "online"
        else None,
        "hands": hands,
        "task": task if task is not None and task.is_file() else None,
    }


def content_hash(vrs: Path, files: dict[str, Path | None]) -> str:
    parts = [("vrs", vrs), *((role, p) for role, p in sorted(files.items()) if p is not None)]
    return sha256_digest((f"{role}:{p.name}", partial(open, p, "rb")) for role, p in parts)


def poses_at(source_ns: np.ndarray, poses: np.ndarray, grid_ns: np.ndarray, max_gap_ns: int):
    """[N, 7] poses interpolated at `grid_ns` (positions linear, rotations slerp) and where they are
    valid: inside the source's span, between two samples at most `max_gap_ns` apart."""
    out = np.tile([0.0, 0, 0, 0, 0, 0, 1], (len(grid_ns), 1))
    if len(source_ns) == 0:
        return out, np.zeros(len(grid_ns), dtype=bool)
    valid = (grid_ns >= source_ns[0]) & (grid_ns <= source_ns[-1]) & bridged(source_ns, grid_ns, max_gap_ns)
    if len(source_ns) == 1:
        out[valid] = poses[0]
        return out, valid
    hi = np.clip(np.searchsorted(source_ns, grid_ns, side="right"), 1, len(source_ns) - 1)
    lo = hi - 1
    weight = np.clip((grid_ns - source_ns[lo]) / (source_ns[hi] - source_ns[lo]).astype(np.float64), 0.0, 1.0)
    if valid.any():
        out[valid] = interpolate_pose_pairs(poses[lo[valid]], poses[hi[valid]], weight[valid])
    return out, valid


def check_overlap(frames_ns: np.ndarray, stamps_ns: np.ndarray, path: Path, what: str) -> None:
    """AriaTimeRangeError when the frames and an MPS output share no device time."""
    if stamps_ns[-1] < frames_ns[0] or stamps_ns[0] > frames_ns[-1]:
        raise AriaTimeRangeError(
            f"{path}: its {what} covers device time {stamps_ns[0] / 1e9:.3f}–{stamps_ns[-1] / 1e9:.3f} s, the VRS "
            f"RGB frames {frames_ns[0] / 1e9:.3f}–{frames_ns[-1] / 1e9:.3f} s: they do not overlap (the MPS "
            "outputs of another recording?)"
        )


def device_camera(cfg: AriaConfig, rgb: reading.RgbStream, files: dict, frames_ns: np.ndarray) -> np.ndarray:
    """T_device_camera per frame [N, 7]: the factory one, or the online calibration nearest in time."""
    fixed = np.tile(rgb.device_camera, (len(frames_ns), 1))
    if cfg.camera_calibration != "online" or files["online_calibration"] is None:
        return fixed
    stamps, poses = reading.read_online_extrinsics(files["online_calibration"], cfg.rgb_stream)
    check_overlap(frames_ns, stamps, files["online_calibration"], "online calibration")
    nearest = np.clip(np.searchsorted(stamps, frames_ns), 1, len(stamps) - 1) if len(stamps) > 1 else None
    if nearest is None:
        return np.tile(poses[0], (len(frames_ns), 1))
    left = nearest - 1
    pick = np.where(np.abs(frames_ns - stamps[left]) <= np.abs(stamps[nearest] - frames_ns), left, nearest)
    return poses[pick]


def camera_poses(cfg: AriaConfig, rgb, files: dict, frames_ns: np.ndarray, trajectory) -> tuple:
    """(T_world_camera [N, 7], valid [N]) of the front camera; masked everywhere without a trajectory."""
    if trajectory is None:
        return np.tile([0.0, 0, 0, 0, 0, 0, 1], (len(frames_ns), 1)), np.zeros(len(frames_ns), dtype=bool)
    gap = int(cfg.trajectory_max_gap_s * 1e9)
    world_device, valid = poses_at(trajectory.stamps_ns, trajectory.poses, frames_ns, gap)
    return se3.compose_poses(world_device, device_camera(cfg, rgb, files, frames_ns)), valid


def wrists(cfg: AriaConfig, path: Path | None, frames_ns: np.ndarray, trajectory) -> dict[str, tuple]:
    """Per side: (pose [N, 7] in the world, position valid [N], rotation valid [N], confidence [N])."""
    n = len(frames_ns)
    none = (np.tile([0.0, 0, 0, 0, 0, 0, 1], (n, 1)), np.zeros(n, bool), np.zeros(n, bool), np.full(n, np.nan))
    if path is None or trajectory is None:
        return dict.fromkeys(SIDES, none)
    hands = reading.read_hands(path)
    check_overlap(frames_ns, hands.stamps_ns, path, "hand tracking")
    gap = int(cfg.trajectory_max_gap_s * 1e9)
    world_device, device_ok = poses_at(trajectory.stamps_ns, trajectory.poses, hands.stamps_ns, gap)
    out = {}
    for side in SIDES:
        conf, local = hands.confidence[side], hands.poses[side]
        usable = device_ok & (np.nan_to_num(conf, nan=-1.0) >= cfg.min_hand_confidence) & np.isfinite(local).all(1)
        world = se3.compose_poses(world_device[usable], local[usable])
        pose, ok = poses_at(hands.stamps_ns[usable], world, frames_ns, int(cfg.hand_max_gap_s * 1e9))
        near = np.clip(np.searchsorted(hands.stamps_ns, frames_ns), 0, len(hands.stamps_ns) - 1)
        out[side] = (pose, ok, ok & hands.has_rotation, conf[near])
    return out


def fov(cfg: AriaConfig, rgb: reading.RgbStream) -> np.ndarray:
    """(fov_y, fov_x) in radians at the stored size (see `fov` in settings.toml)."""
    if cfg.fov == "pinhole_focal":
        return fov_yx(rgb.height, rgb.width, rgb.focal, rgb.focal)

    def angle(a, b) -> float:
        ra, rb = (np.asarray(rgb.calibration.unproject_no_checks(np.array(p, dtype=np.float64))) for p in (a, b))
        return float(np.arccos(np.clip(ra @ rb / (np.linalg.norm(ra) * np.linalg.norm(rb)), -1.0, 1.0)))

    return np.array(
        [angle((rgb.cx, 0.0), (rgb.cx, rgb.height)), angle((0.0, rgb.cy), (rgb.width, rgb.cy))], dtype=np.float64
    )


def task_text(cfg: AriaConfig, vrs: Path, task_file: Path | None) -> str:
    if task_file is not None:
        try:
            return task_file.read_text(encoding="utf-8", errors="replace").strip()
        except OSError as exc:
            raise VrsReadError(f"{task_file}: cannot read the task file: {exc}") from exc
    if cfg.task_from_folder:
        return vrs.parent.name.replace("_", " ").replace("-", " ").strip()
    return ""


def _encode(rgb: reading.RgbStream, path: Path, codec: str, fps: int, dest: Path) -> None:
    enc = StreamEncoder(dest, rgb.width, rgb.height, fps, codec_by_name(codec), queue_size=8, threads=cores_per_task())
    try:
        for image in reading.frames(rgb, path):
            enc.write(image, "rgb24")
        enc.close()
    except BaseException:
        enc.abort()
        raise


def _frame_times(rgb: reading.RgbStream, path: Path) -> tuple[np.ndarray, int]:
    """The frames' device times (strictly increasing) and the episode fps (the nominal rate)."""
    try:
        stamps = check_monotonic(rgb.stamps_ns, f"{path} RGB frames")
    except TimeSyncError as exc:
        raise FrameTimestampError(str(exc)) from exc
    rate = rgb.nominal_fps if rgb.nominal_fps > 0 else (1e9 / np.median(np.diff(stamps)) if len(stamps) > 1 else 0)
    if not np.isfinite(rate) or round(rate) < 1:
        raise VrsReadError(f"{path}: the RGB stream has no usable frame rate (nominal {rgb.nominal_fps!r} Hz)")
    return stamps, int(round(rate))


def convert(job: AriaJob) -> Outcome:
    """One recording (`ingest.converter.ingest_episode` runs it and locates its errors)."""
    cfg, vrs, ws = job.config, Path(job.input_path), Workspace(job.workspace)
    files = locate(job)
    digest = content_hash(vrs, files)
    if job.unchanged(ws, digest):
        return Outcome("skipped")
    rgb = reading.open_rgb(vrs, cfg.rgb_stream)
    frames_ns, fps = _frame_times(rgb, vrs)
    trajectory = _trajectory(cfg, files["trajectory"], vrs, frames_ns)
    arrays = _arrays(cfg, rgb, files, frames_ns, trajectory)
    if trajectory is not None and not arrays.camera_pose_valid.any():
        log.warning("%s: the camera pose is invalid on every frame (no trajectory pose near the frame times)", vrs)
    camera = CameraFile(
        role="front",
        label=f"{vrs}:{cfg.rgb_stream}",
        produce=partial(_encode, rgb, vrs, cfg.codec, fps),
        fx=rgb.focal,
        fy=rgb.focal,
        cx=rgb.cx,
        cy=rgb.cy,
        distortion_model=rgb.model,
        distortion=rgb.params,
        source_missing_frames=count_missing_frames(frames_ns, fps),
    )
    meta = EpisodeMeta(
        action_next_frame_dims=list(range(schemas.STATE_DIM)),  # humans: action = the next frame's poses
        episode_id=job.episode_id,
        source=SOURCE,
        embodiment="human",
        robot_type="human_bimanual",
        fps=fps,
        task=task_text(cfg, vrs, files["task"]),
        reference_frame=cfg.reference_frame,
        input_path=str(vrs),
        content_hash=digest,
        converter_version=CONVERTER_VERSION,
        licence=cfg.licence,
        start_time_ns=rgb.start_epoch_s * 10**9,
    )
    return Outcome("ingested", write_episode(ws, meta, arrays, [camera], FRAME_SCHEMA))


def _trajectory(cfg: AriaConfig, path: Path | None, vrs: Path, frames_ns: np.ndarray):
    if path is None:
        if cfg.missing_trajectory == "fail":
            raise MpsMissingError(f'no {cfg.trajectory_file} for this recording (missing_trajectory = "fail")')
        log.warning(
            "%s: no %s: ingested with the camera pose and wrists masked on every frame", vrs, cfg.trajectory_file
        )
        return None
    trajectory = reading.read_trajectory(path)
    check_overlap(frames_ns, trajectory.stamps_ns, path, "closed-loop trajectory")
    return trajectory


def _arrays(cfg: AriaConfig, rgb, files: dict, frames_ns: np.ndarray, trajectory):
    n = len(frames_ns)
    state = np.zeros((n, schemas.STATE_DIM))
    mask = np.zeros((n, schemas.STATE_DIM), dtype=bool)
    head, head_ok = camera_poses(cfg, rgb, files, frames_ns, trajectory)
    state[:, schemas.CAMERA_SLICE], mask[:, schemas.CAMERA_SLICE] = head, head_ok[:, None]
    raw: dict[str, pa.Array] = {"aria.capture_timestamp_ns": pa.array(frames_ns)}
    for side, (pose, pos_ok, rot_ok, conf) in wrists(cfg, files["hands"], frames_ns, trajectory).items():
        block = SIDES[side]
        state[:, block] = pose
        mask[:, block.start : block.start + 3] = pos_ok[:, None]
        mask[:, block.start + 3 : block.stop] = rot_ok[:, None]
        raw[f"aria.{side}.confidence"] = pa.array(conf.astype(np.float32))
        raw[f"aria.{side}.tracked"] = pa.array(pos_ok)
    camera_pose = np.zeros((n, schemas.CAMERA_POSE_DIM))
    camera_pose[:, :7], camera_pose[:, 7:] = head, fov(cfg, rgb)
    return human_episode_arrays(state, mask, camera_pose, head_ok, [], raw)
