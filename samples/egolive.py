"""EgoLive-like sample releases in the layout of `ingest/egolive/settings.toml`, written with real writers.

That layout is THE PROJECT'S ASSUMPTION, not EgoLive's published format (which is not public); these
samples exercise the converter against it. Per episode folder `<root>/<name>/`: left.mp4 / right.mp4
(AV1, 60 fps, via PyAV), calib.json (equidistant fisheye intrinsics at the native 2160×2160),
camera_pose.csv (60 Hz, on its own jittered clock, rows missing while "tracking is lost"), hands.h5
(h5py; one row per frame on the hands' own stamps, with dropout stretches whose rows are zeros and
valid=False), frame_timestamps.csv, subtasks.json, meta.json.

Poses follow analytic functions of time (`camera_pose`, `wrist_pose`, `hand_keypoints`, t in seconds
since `T0_NS`) and video frame k is `frame_image(k)`, so tests can compute expected values on their
own. `EpisodeSpec.faults` injects bad inputs: `non_unit_quaternion`, `missing_file:<name>`,
`truncated_video`, `non_monotonic`, `span_outside`, `frame_count_mismatch`, `camera_jump`.
"""

import json
import zlib
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from scipy.spatial.transform import Rotation

from core.video import CODECS, StreamEncoder

SOURCE_FPS = 60
T0_NS = 1_745_000_000 * 10**9  # capture clock of the sample recordings
CALIB_SIZE = 2160  # the intrinsics are for the native image; the sample videos are smaller
FOV_RAD = np.deg2rad(130.0)  # JoyEgoCam: 130° across the image (equidistant: r = f·θ)
FRAME_JITTER_NS = 800_000  # capture times wobble around the nominal 1/60 s grid
CAMERA_CLOCK_OFFSET_NS = 5_000_000  # SLAM rows are stamped on another (IMU) clock phase
CAMERA_JITTER_NS = 1_500_000
HAND_CLOCK_OFFSET_NS = -4_000_000  # hand rows are stamped a little before their frames
FAULTS = (
    "non_unit_quaternion",
    "missing_file:<name>",
    "truncated_video",
    "non_monotonic",
    "span_outside",
    "frame_count_mismatch",
    "camera_jump",
)
CAMERA_JUMP_M = (0.6, 0.0, 0.0)  # "camera_jump": SLAM relocalises halfway through and the trajectory jumps this far
NON_UNIT_ROW = 10  # the left-hand row made non-unit by the fault (outside the default dropouts)


@dataclass(frozen=True)
class EpisodeSpec:
    name: str  # folder name, e.g. "episode_0001"
    frames: int = 150  # source frames at 60 fps
    start_s: float = 0.0  # first frame's time after T0
    faults: tuple[str, ...] = ()
    task: str = "Put the cup in the sink"
    domain: str = "home_service"
    scene: str = "kitchen"
    left_dropout: tuple[int, int] | None = (40, 58)  # source frames [a, b) with valid=False, rows zeroed
    right_dropout: tuple[int, int] | None = (95, 104)
    camera_dropout_s: tuple[float, float] | None = (1.2, 1.35)  # trajectory rows removed in [a, b) s after start


def subtask_spans(frames: int) -> list[dict]:
    """Spans at source frames (exclusive end) over thirds of the episode, with odd boundaries and a
    short unannotated gap so the 60→30 rounding and the -1 index matter."""
    first, second = frames // 3 | 1, 2 * frames // 3 | 1
    return [
        {"start_frame": 0, "end_frame": first, "text": "reach for the cup"},
        {"start_frame": first, "end_frame": second, "text": "grasp and lift the cup"},
        {"start_frame": second + 5, "end_frame": frames - 1, "text": "place the cup in the sink"},
    ]


# -- analytic trajectories (t: seconds since T0_NS) ------------------------------------------------


def camera_pose(t: np.ndarray) -> np.ndarray:
    """T_world_leftcam [N, 7] (xyz + xyzw) of a head looking around a kitchen."""
    t = np.asarray(t, dtype=np.float64)
    pos = np.stack([0.15 * np.sin(2.0 * t), 0.1 * np.cos(1.7 * t) - 0.2, 1.55 + 0.04 * np.sin(2.3 * t)], axis=1)
    look = Rotation.from_euler("xyz", [-np.pi / 2 - 0.4, 0.0, 0.0])  # optical z forward and down, y down
    wobble = Rotation.from_rotvec(
        np.stack([0.25 * np.sin(1.5 * t), 0.1 * np.cos(1.3 * t), 0.3 * np.sin(0.9 * t + 0.5)], axis=1)
    )
    return np.concatenate([pos, (wobble * look).as_quat()], axis=1)


def wrist_pose(side: str, t: np.ndarray) -> np.ndarray:
    """T_world_wrist [N, 7] of the left/right hand."""
    t = np.asarray(t, dtype=np.float64)
    s = 1.0 if side == "left" else -1.0
    phase = 0.0 if side == "left" else 1.3
    pos = np.stack(
        [
            s * 0.22 + 0.12 * np.sin(2.1 * t + phase),
            0.35 + 0.1 * np.cos(1.8 * t + phase),
            1.05 + 0.08 * np.sin(2.5 * t),
        ],
        axis=1,
    )
    rotvec = np.stack(
        [0.4 * np.sin(1.9 * t + phase), s * (1.0 + 0.3 * np.cos(1.4 * t)), 0.5 * np.sin(1.1 * t + phase)], axis=1
    )
    return np.concatenate([pos, Rotation.from_rotvec(rotvec).as_quat()], axis=1)


def hand_keypoints(side: str, t: np.ndarray) -> np.ndarray:
    """[N, 21, 3] world-frame keypoints: fixed offsets in the wrist frame, fingers curling with time."""
    pose = wrist_pose(side, t)
    finger = np.arange(21) // 4  # wrist, then 5 fingers of 4 joints
    joint = np.arange(21) % 4
    curl = 0.5 + 0.3 * np.sin(1.6 * np.asarray(t, dtype=np.float64))[:, None]  # [N, 1]
    local = np.stack(
        [
            np.broadcast_to((finger - 2) * 0.02, curl.shape[:1] + (21,)),
            0.03 * joint * np.cos(curl * joint * 0.4),
            0.03 * joint * np.sin(curl * joint * 0.4),
        ],
        axis=-1,
    )
    rot = Rotation.from_quat(pose[:, 3:]).as_matrix()
    return np.einsum("nij,nkj->nki", rot, local) + pose[:, None, :3]


def frame_image(k: int, size: int) -> np.ndarray:
    """Source frame k: its background colour and a bright square's position change a lot per frame,
    so a decoded frame can be told from its neighbours."""
    y, x = np.mgrid[0:size, 0:size]
    img = np.empty((size, size, 3), dtype=np.uint8)
    img[..., 0] = 30 + (k * 67) % 190
    img[..., 1] = (y * 200 // size + k * 11) % 256
    img[..., 2] = (x * 200 // size) % 256
    side = size // 4
    x0 = (k * 7) % (size - side)
    img[size // 3 : size // 3 + side, x0 : x0 + side] = 255
    return img


# -- writers ---------------------------------------------------------------------------------------


def frame_times_ns(spec: EpisodeSpec) -> np.ndarray:
    k = np.arange(spec.frames, dtype=np.int64)
    rng = np.random.default_rng(zlib.crc32(spec.name.encode()))
    jitter = rng.integers(-FRAME_JITTER_NS, FRAME_JITTER_NS + 1, spec.frames)
    return T0_NS + int(round(spec.start_s * 1e9)) + (k * 10**9 * 2 + SOURCE_FPS) // (2 * SOURCE_FPS) + jitter


def seconds(stamps_ns: np.ndarray) -> np.ndarray:
    return (np.asarray(stamps_ns, dtype=np.int64) - T0_NS) / 1e9


def _write_video(path: Path, frames: int, size: int, shift: int) -> None:
    enc = StreamEncoder(path, size, size, SOURCE_FPS, CODECS["av1"])
    try:
        for k in range(frames):
            enc.write(np.roll(frame_image(k, size), shift, axis=1))
        enc.close()
    except BaseException:
        enc.abort()
        raise


def _calib(which: str) -> dict:
    f = (CALIB_SIZE / 2) / (FOV_RAD / 2)  # equidistant: the image edge is at θ = 65°
    skew = 1.0 if which == "left" else 1.003
    return {
        "model": "kannala_brandt4",
        "width": CALIB_SIZE,
        "height": CALIB_SIZE,
        "fx": f * skew,
        "fy": f * 1.02 * skew,
        "cx": CALIB_SIZE / 2 - 3.5,
        "cy": CALIB_SIZE / 2 + 4.25,
        "k1": 0.012,
        "k2": -0.004,
        "k3": 0.0007,
        "k4": -0.0001,
    }


def _camera_rows(spec: EpisodeSpec, frame_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    period = 10**9 / SOURCE_FPS
    count = spec.frames + 3
    rng = np.random.default_rng(zlib.crc32(spec.name.encode()) + 1)
    stamps = (frame_ns[0] - 20_000_000 + CAMERA_CLOCK_OFFSET_NS + np.rint(np.arange(count) * period)).astype(np.int64)
    stamps += rng.integers(-CAMERA_JITTER_NS, CAMERA_JITTER_NS + 1, count)
    if spec.camera_dropout_s is not None:
        rel = (stamps - frame_ns[0]) / 1e9
        lost = (rel >= spec.camera_dropout_s[0]) & (rel < spec.camera_dropout_s[1])
        stamps = stamps[~lost]  # ORB-SLAM3 writes no row while tracking is lost
    poses = camera_pose(seconds(stamps))
    if "camera_jump" in spec.faults:
        poses[(stamps - frame_ns[0]) / 1e9 >= spec.frames / SOURCE_FPS / 2, :3] += CAMERA_JUMP_M
    return stamps, poses


def _write_camera_csv(path: Path, spec: EpisodeSpec, frame_ns: np.ndarray) -> None:
    stamps, poses = _camera_rows(spec, frame_ns)
    if "non_monotonic" in spec.faults:
        stamps[[10, 11]] = stamps[[11, 10]]
    lines = ["timestamp_ns,tx,ty,tz,qx,qy,qz,qw"]
    lines += [f"{s}," + ",".join(f"{v:.10f}" for v in p) for s, p in zip(stamps, poses)]
    path.write_text("\n".join(lines) + "\n")


def _write_hands(path: Path, spec: EpisodeSpec, frame_ns: np.ndarray) -> None:
    stamps = frame_ns + HAND_CLOCK_OFFSET_NS
    t = seconds(stamps)
    n = spec.frames
    with h5py.File(path, "w") as f:
        f["timestamp_ns"] = stamps.astype(np.int64)
        for side, dropout in (("left", spec.left_dropout), ("right", spec.right_dropout)):
            valid = np.ones(n, dtype=bool)
            if dropout is not None:
                valid[dropout[0] : dropout[1]] = False
            pose, keypoints = wrist_pose(side, t), hand_keypoints(side, t)
            rot = Rotation.from_quat(pose[:, 3:]).as_matrix()
            # Garbage where tracking dropped out: zeros (a zero quaternion), which must never be read.
            pose[~valid] = 0.0
            keypoints[~valid] = 0.0
            rot[~valid] = 0.0
            if side == "left" and "non_unit_quaternion" in spec.faults:
                pose[NON_UNIT_ROW, 3:] *= 1.5
            f[f"{side}/wrist_pose"] = pose
            f[f"{side}/valid"] = valid
            f[f"{side}/keypoints_3d"] = keypoints.astype(np.float32)
            f[f"{side}/mano/global_orient"] = rot.astype(np.float32)
            f[f"{side}/mano/hand_pose"] = np.tile(np.eye(3, dtype=np.float32), (n, 15, 1, 1))
            f[f"{side}/mano/betas"] = np.tile(np.linspace(-0.5, 0.5, 10, dtype=np.float32), (n, 1))


def write_episode(root: Path, spec: EpisodeSpec, size: int = 64) -> Path:
    folder = Path(root) / spec.name
    folder.mkdir(parents=True, exist_ok=True)
    skip = {f.split(":", 1)[1] for f in spec.faults if f.startswith("missing_file:")}
    frame_ns = frame_times_ns(spec)

    def wanted(name: str) -> Path | None:
        return None if name in skip else folder / name

    if p := wanted("left.mp4"):
        _write_video(p, spec.frames, size, 0)
        if "truncated_video" in spec.faults:
            data = p.read_bytes()
            p.write_bytes(data[: len(data) // 2])
    if p := wanted("right.mp4"):
        _write_video(p, spec.frames, size, size // 8)
    if p := wanted("calib.json"):
        p.write_text(json.dumps({"left": _calib("left"), "right": _calib("right")}, indent=1))
    if p := wanted("frame_timestamps.csv"):
        stamps = frame_ns[:-1] if "frame_count_mismatch" in spec.faults else frame_ns
        p.write_text("timestamp_ns\n" + "\n".join(str(s) for s in stamps) + "\n")
    if p := wanted("camera_pose.csv"):
        _write_camera_csv(p, spec, frame_ns)
    if p := wanted("hands.h5"):
        _write_hands(p, spec, frame_ns)
    if p := wanted("subtasks.json"):
        spans = subtask_spans(spec.frames)
        if "span_outside" in spec.faults:
            spans.append({"start_frame": spec.frames - 20, "end_frame": spec.frames + 30, "text": "wipe the counter"})
        p.write_text(json.dumps(spans, indent=1))
    if p := wanted("meta.json"):
        meta = {
            "task": spec.task,
            "domain": spec.domain,
            "scene": spec.scene,
            "fps": SOURCE_FPS,
            "license": "CC-BY-4.0",
        }
        p.write_text(json.dumps(meta, indent=1))
    return folder


def write_sample_release(root: str | Path, episodes: list[EpisodeSpec], size: int = 64) -> Path:
    """Write every episode folder under `root`; returns `root`."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    for spec in episodes:
        write_episode(root, spec, size)
    return root


def write_demo(out: Path) -> tuple[Path, list[str], str]:
    """The demo's EgoLive episodes (the project's assumed layout: stereo 60 fps) under `out/egolive`."""
    specs = [
        EpisodeSpec("episode_0001"),
        EpisodeSpec("episode_0002", domain="retail", scene="supermarket shelf", task="Restock the shelf"),
    ]
    root = write_sample_release(out / "egolive", specs, size=128)
    return root, [], f"sample EgoLive episodes (the project's assumed layout: stereo 60 fps) in {root}"
