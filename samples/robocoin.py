"""Realistic RoboCOIN sample datasets in the LeRobot v2.1 release layout, written with pyarrow and PyAV.

Used by the tests. Everything is the real on-disk format: `meta/info.json` (features, fps, path
templates), `meta/episodes.jsonl`, `meta/tasks.jsonl`, `meta/episodes_stats.jsonl`,
`annotations/*.jsonl`, one parquet per episode and one AV1 mp4 per camera and episode.

Values are known functions of time so tests can check the conversion independently:
`eef_pose(arm, t, episode)` gives `eef_sim_pose_state` (xyz + extrinsic xyz Euler), the action is
the pose one frame ahead, `gripper_open_scale(arm, t, episode)` is 0 = closed, 1 = open and
overshoots [0, 1] a little, as a simulated replay can. Subtasks follow `subtask_schedule`.

`faults` injects bad inputs. Each is "name" (hits the last episode) or "name:<episode index>":
`frame_count_mismatch` (front mp4 one frame short), `truncated_mp4` (left-wrist mp4 cut to 60 %),
`nan_pose` (a NaN in eef_sim_pose_state), `missing_column` (no eef_sim_pose_state), `no_action`
(no action columns: valid input whose action is masked). `unknown_platform` gives the whole
dataset a robot_type no platform entry names.
"""

import json
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from core.video import CODECS, StreamEncoder, VideoCodec
from ingest.robocoin.settings import load_platforms, normalized

FAULTS = ("unknown_platform", "frame_count_mismatch", "truncated_mp4", "nan_pose", "missing_column", "no_action")
UNKNOWN_ROBOT_TYPE = "mystery_bot_9"
WIDTH, HEIGHT = 64, 48
STATE_WIDTH = 28  # alpha_bot_2's observation.state: per arm 7 joints, eef xyz, eef Euler, gripper

SUBTASKS = [
    "null",
    "End",
    "Grasp the cup with the left gripper",
    "Place the cup on the plate with the left gripper",
    "Press the button with the right gripper",
]
SCENES = ["null", "a kitchen counter with a white plate and a red cup", "an office desk with a button box"]
TASKS = ["put the cup on the plate and press the button", "press the button, then place the cup"]
GRIPPER_MODES = ["open", "closed", "unknown"]
DIRECTIONS = ["forward", "backward", "left", "right", "up", "down", "still"]
POSE_NAMES = [f"{arm}_eef_{q}_{a}" for arm in ("left", "right") for q in ("pos", "ori") for a in "xyz"]
VIDEO_CODECS = {
    "av1": CODECS["av1"],
    "h264": CODECS["h264"],
    # Not one LeRobot decodes: the converter must re-encode it.
    "mpeg4": VideoCodec(name="mpeg4", encoder="mpeg4", g=2, crf=30, preset=None, extra={"qscale": "3"}),
}

_video_cache: dict[tuple, bytes] = {}  # identical streams across sample datasets are encoded once


def _phase(arm: str, episode: int) -> float:
    return 0.7 * episode + (0.0 if arm == "left" else 1.9)


def eef_pose(arm: str, t_s: np.ndarray, episode: int) -> np.ndarray:
    """[N, 6]: xyz (m, unified frame: x forward, y left, z up) + extrinsic xyz Euler (rad)."""
    t = np.asarray(t_s, dtype=np.float64)
    side = 1.0 if arm == "left" else -1.0
    p = _phase(arm, episode)
    w = 2 * np.pi * t
    return np.stack(
        [
            0.45 + 0.08 * np.sin(0.5 * w + p),
            side * 0.25 + 0.05 * np.sin(0.3 * w + p),
            0.20 + 0.06 * np.sin(0.4 * w + p),
            0.6 * np.sin(0.35 * w + p),
            0.5 * np.sin(0.25 * w + p + 0.4),  # |pitch| < π/2: no gimbal lock
            side * 0.8 + 1.5 * np.sin(0.2 * w + p),
        ],
        axis=1,
    )


def gripper_open_scale(arm: str, t_s: np.ndarray, episode: int) -> np.ndarray:
    """0 = closed, 1 = open; reaches −0.05 and 1.05 at its extremes."""
    return 0.5 + 0.55 * np.sin(2 * np.pi * 0.45 * np.asarray(t_s, dtype=np.float64) + _phase(arm, episode))


def subtask_schedule(frames: int) -> list[tuple[int, int, int, int]]:
    """(slot, start, end, subtask index): the left arm in slot 0, the right arm in slot 1; the
    right-arm subtask runs twice, and between 60 % and 70 % the two slots are swapped."""
    f = lambda x: int(round(x * frames))  # noqa: E731
    return [
        (0, 0, f(0.4), 2),
        (0, f(0.4), f(0.8), 3),
        (0, f(0.8), frames, 1),
        (1, f(0.1), f(0.3), 4),
        (1, f(0.55), f(0.7), 4),
    ]


def _subtask_matrix(frames: int) -> np.ndarray:
    sub = np.zeros((frames, 5), dtype=np.int32)  # 0 = "null"
    for slot, start, end, index in subtask_schedule(frames):
        sub[start:end, slot] = index
    swap = slice(int(round(0.6 * frames)), int(round(0.7 * frames)))
    sub[swap, :2] = sub[swap, 1::-1].copy()
    return sub


def main_scene(episode: int) -> int:
    return 1 + episode % 2


def _scene_column(frames: int, episode: int) -> np.ndarray:
    scene = np.full((frames, 1), main_scene(episode), dtype=np.int32)
    scene[:3] = 0  # "null" while the scene annotator warms up
    scene[-5:] = 3 - main_scene(episode)  # a few frames of the other scene
    return scene


def _directions(pose: np.ndarray) -> np.ndarray:
    velocity = np.diff(pose[:, :3], axis=0, prepend=pose[:1, :3])
    axis = np.argmax(np.abs(velocity), axis=1)
    sign = np.take_along_axis(velocity, axis[:, None], axis=1)[:, 0] < 0
    index = 2 * axis + sign  # forward/backward, left/right, up/down
    index[np.linalg.norm(velocity, axis=1) < 1e-4] = 6  # still
    return index.astype(np.int32)


def _camera_keys(robot_type: str) -> dict[str, str]:
    """role → video key the shipped platform entry expects (alpha_bot_2's for an unknown robot)."""
    platforms = load_platforms()
    wanted = normalized(robot_type)
    for p in platforms.entries:
        if wanted in {normalized(n) for n in (p.name, *p.aliases)}:
            return {role: keys[0] for role, keys in p.cameras}
    return _camera_keys("alpha_bot_2")


def _frames(role_seed: int, episode: int, frames: int) -> np.ndarray:
    """[frames, H, W, 3] textured images with a pan and a moving block; vectorised."""
    rng = np.random.default_rng(1000 * role_seed + episode)
    noise = rng.integers(0, 256, (2 * HEIGHT, 2 * WIDTH, 3)).astype(np.float32)
    texture = (noise + np.roll(noise, 1, 0) + np.roll(noise, 1, 1) + np.roll(noise, (1, 1), (0, 1))) / 4
    k = np.arange(frames)
    rows = (np.arange(HEIGHT)[None, :] + (k[:, None] // 2)) % (2 * HEIGHT)
    cols = (np.arange(WIDTH)[None, :] + k[:, None]) % (2 * WIDTH)
    video = texture[rows[:, :, None], cols[:, None, :]]  # [frames, H, W, 3]
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH]
    cx = (8 + 2 * k) % WIDTH
    block = (np.abs(xx[None] - cx[:, None, None]) < 6) & (np.abs(yy[None] - HEIGHT // 2) < 6)
    video[block] = (240.0, 40.0, 40.0)
    return video.astype(np.uint8)


def _encoded(role_seed: int, episode: int, frames: int, fps: int, codec: str, scratch: Path) -> bytes:
    key = (role_seed, episode, frames, fps, codec, WIDTH, HEIGHT)
    if key not in _video_cache:
        path = scratch / f".encode-{role_seed}-{episode}-{frames}.mp4"
        encoder = StreamEncoder(path, WIDTH, HEIGHT, fps, VIDEO_CODECS[codec])
        try:
            for image in _frames(role_seed, episode, frames):
                encoder.write(image)
            encoder.close()
        except BaseException:
            encoder.abort()
            raise
        _video_cache[key] = path.read_bytes()
        path.unlink()
    return _video_cache[key]


def _parse_faults(faults, episodes: int) -> dict[str, set[int]]:
    out: dict[str, set[int]] = {}
    for fault in faults:
        name, _, where = fault.partition(":")
        if name not in FAULTS:
            raise ValueError(f"unknown fault {fault!r}; choose from {FAULTS} (optionally ':<episode>')")
        out.setdefault(name, set()).add(int(where) if where else episodes - 1)
    return out


def _list_column(values: np.ndarray, kind: pa.DataType) -> pa.ListArray:
    n, width = values.shape
    offsets = pa.array(np.arange(n + 1, dtype=np.int32) * width)
    return pa.ListArray.from_arrays(offsets, pa.array(values.reshape(-1), kind))


def _vector_feature(dtype: str, width: int, names) -> dict:
    return {"dtype": dtype, "shape": [width], "names": names}


def _stats(values: np.ndarray) -> dict:
    v = values.astype(np.float64)
    return {
        "min": v.min(axis=0).tolist(),
        "max": v.max(axis=0).tolist(),
        "mean": v.mean(axis=0).tolist(),
        "std": v.std(axis=0).tolist(),
        "count": [len(v)],
    }


def _jsonl(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


DATA_TEMPLATE = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
VIDEO_TEMPLATE = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
STATE_NAMES = [
    f"{arm}_{part}"
    for arm in ("left", "right")
    for part in (
        *(f"arm_joint_{j}_rad" for j in range(1, 8)),
        *(f"eef_pos_{a}_m" for a in "xyz"),
        *(f"eef_rot_euler_{a}_rad" for a in "xyz"),
        "gripper_open",
    )
]


@dataclass(frozen=True)
class _Signals:
    """One sample episode's values, known functions of time (see the module docstring)."""

    pose_state: np.ndarray  # [n, 12] eef xyz + extrinsic xyz Euler per arm
    pose_action: np.ndarray  # the same one frame ahead
    grip_state: np.ndarray  # [n, 2] open scale
    grip_action: np.ndarray
    observation_state: np.ndarray  # [n, 28] joint-level SDK state
    action_raw: np.ndarray


def _signals(episode: int, n: int, fps: int, seed: int) -> _Signals:
    t = np.arange(n) / fps
    t_next = (np.arange(n) + 1) / fps
    pose_state = np.concatenate([eef_pose(arm, t, episode + seed) for arm in ("left", "right")], axis=1)
    pose_action = np.concatenate([eef_pose(arm, t_next, episode + seed) for arm in ("left", "right")], axis=1)
    grip_state = np.stack([gripper_open_scale(arm, t, episode + seed) for arm in ("left", "right")], axis=1)
    grip_action = np.stack([gripper_open_scale(arm, t_next, episode + seed) for arm in ("left", "right")], axis=1)
    joints = np.sin(np.arange(1, 8)[None, :] * 0.3 * t[:, None] + episode)
    state_parts = []
    for i, _arm in enumerate(("left", "right")):
        sdk_pose = pose_state[:, 6 * i : 6 * i + 6] + np.array([0.1, 0.0, -0.3, 0.0, 0.0, 0.0])  # SDK frame differs
        state_parts += [joints + i, sdk_pose, np.clip(grip_state[:, i : i + 1], 0, 1)]
    observation_state = np.concatenate(state_parts, axis=1)
    action_raw = np.concatenate([observation_state[1:], observation_state[-1:]], axis=0)
    return _Signals(pose_state, pose_action, grip_state, grip_action, observation_state, action_raw)


def _episode_columns(s: _Signals, episode: int, fps: int, first_index: int, task_index: int) -> dict[str, pa.Array]:
    """The episode parquet's columns, as a RoboCOIN release names them."""
    n = len(s.pose_state)
    t = np.arange(n) / fps
    return {
        "observation.state": _list_column(s.observation_state, pa.float32()),
        "action": _list_column(s.action_raw, pa.float32()),
        "eef_sim_pose_state": _list_column(s.pose_state, pa.float32()),
        "eef_sim_pose_action": _list_column(s.pose_action, pa.float32()),
        "gripper_open_scale_state": _list_column(s.grip_state, pa.float32()),
        "gripper_open_scale_action": _list_column(s.grip_action, pa.float32()),
        "subtask_annotation": _list_column(_subtask_matrix(n), pa.int32()),
        "scene_annotation": _list_column(_scene_column(n, episode), pa.int32()),
        "gripper_mode_state": _list_column(np.where(s.grip_state >= 0.5, 0, 1).astype(np.int32), pa.int32()),
        "gripper_mode_action": _list_column(np.where(s.grip_action >= 0.5, 0, 1).astype(np.int32), pa.int32()),
        "eef_direction_state": _list_column(
            np.stack([_directions(s.pose_state[:, :6]), _directions(s.pose_state[:, 6:])], axis=1), pa.int32()
        ),
        "timestamp": pa.array(t.astype(np.float32)),
        "frame_index": pa.array(np.arange(n, dtype=np.int64)),
        "episode_index": pa.array(np.full(n, episode, dtype=np.int64)),
        "index": pa.array(np.arange(first_index, first_index + n, dtype=np.int64)),
        "task_index": pa.array(np.full(n, task_index, dtype=np.int64)),
    }


def _stats_row(episode: int, s: _Signals) -> dict:
    """The episode's line of meta/episodes_stats.jsonl."""
    columns = (
        ("observation.state", s.observation_state),
        ("action", s.action_raw),
        ("eef_sim_pose_state", s.pose_state),
        ("gripper_open_scale_state", s.grip_state),
    )
    return {"episode_index": episode, "stats": {name: _stats(values) for name, values in columns}}


def write_sample_dataset(
    root: str | Path,
    *,
    robot_type: str = "alpha_bot_2",
    episodes: int = 2,
    frames: int = 60,
    fps: int = 30,
    seed: int = 0,
    faults: tuple[str, ...] | list[str] = (),
    codec: str = "av1",
    extra_cameras: tuple[str, ...] = (),
    chunks_size: int = 1000,
) -> Path:
    """Write a RoboCOIN dataset folder at `root` (replaced if it exists); returns it.

    Episode e has `frames + 2 * e` frames. `extra_cameras` are additional video keys (e.g.
    "observation.images.cam_chest_rgb") written like the mapped ones.
    """
    root = Path(root)
    if root.exists():
        shutil.rmtree(root)
    (root / "meta").mkdir(parents=True)
    fault_at = _parse_faults(faults, episodes)
    cameras = {**_camera_keys(robot_type), **{key: key for key in extra_cameras}}
    video_keys = list(dict.fromkeys(cameras.values()))
    episode_rows, stats_rows = [], []
    global_index = 0
    for episode in range(episodes):
        n = frames + 2 * episode
        signals = _signals(episode, n, fps, seed)
        task_index = episode % len(TASKS)
        if episode in fault_at.get("nan_pose", ()):
            signals.pose_state[7, 4] = np.nan
        columns = _episode_columns(signals, episode, fps, global_index, task_index)
        if episode in fault_at.get("missing_column", ()):
            del columns["eef_sim_pose_state"]
        if episode in fault_at.get("no_action", ()):
            del columns["eef_sim_pose_action"], columns["gripper_open_scale_action"]
        chunk = episode // chunks_size
        _write_parquet(root / DATA_TEMPLATE.format(episode_chunk=chunk, episode_index=episode), columns)
        _write_episode_videos(root, cameras, video_keys, episode, n, fps, seed, codec, chunk, fault_at)
        episode_rows.append({"episode_index": episode, "tasks": [TASKS[task_index]], "length": n})
        stats_rows.append(_stats_row(episode, signals))
        global_index += n

    info = {
        "codebase_version": "v2.1",
        "robot_type": UNKNOWN_ROBOT_TYPE if "unknown_platform" in fault_at else robot_type,
        "total_episodes": episodes,
        "total_frames": global_index,
        "total_tasks": len(TASKS),
        "total_videos": episodes * len(video_keys),
        "total_chunks": (episodes - 1) // chunks_size + 1,
        "chunks_size": chunks_size,
        "fps": fps,
        "splits": {"train": f"0:{episodes}"},
        "data_path": DATA_TEMPLATE,
        "video_path": VIDEO_TEMPLATE,
        "features": _features(video_keys, fps, codec),
    }
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    _jsonl(root / "meta" / "episodes.jsonl", episode_rows)
    _jsonl(root / "meta" / "episodes_stats.jsonl", stats_rows)
    _write_vocabularies(root)
    return root


def _write_parquet(path: Path, columns: dict[str, pa.Array]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(columns), path)


def _write_episode_videos(
    root: Path,
    cameras: dict[str, str],
    video_keys: list[str],
    episode: int,
    n: int,
    fps: int,
    seed: int,
    codec: str,
    chunk: int,
    fault_at: dict[str, set[int]],
) -> None:
    """One mp4 per video key (the front one a frame short, the left wrist one truncated, where asked)."""
    for role_seed, key in enumerate(video_keys):
        role = next((r for r, k in cameras.items() if k == key), key)
        short = role == "front" and episode in fault_at.get("frame_count_mismatch", ())
        data = _encoded(role_seed, episode + seed, n - 1 if short else n, fps, codec, root)
        if role == "left_wrist" and episode in fault_at.get("truncated_mp4", ()):
            data = data[: len(data) * 3 // 5]
        mp4 = root / VIDEO_TEMPLATE.format(episode_chunk=chunk, video_key=key, episode_index=episode)
        mp4.parent.mkdir(parents=True, exist_ok=True)
        mp4.write_bytes(data)


def _features(video_keys: list[str], fps: int, codec: str) -> dict:
    """meta/info.json's features: the videos, then the vector columns."""
    video_info = {
        "video.fps": float(fps),
        "video.height": HEIGHT,
        "video.width": WIDTH,
        "video.channels": 3,
        "video.codec": VIDEO_CODECS[codec].name,
        "video.pix_fmt": "yuv420p",
        "video.is_depth_map": False,
        "has_audio": False,
    }
    grippers = ["left_gripper_open_scale", "right_gripper_open_scale"]
    return {
        **{
            key: {
                "dtype": "video",
                "shape": [HEIGHT, WIDTH, 3],
                "names": ["height", "width", "channels"],
                "info": video_info,
            }
            for key in video_keys
        },
        "observation.state": _vector_feature("float32", STATE_WIDTH, STATE_NAMES),
        "action": _vector_feature("float32", STATE_WIDTH, STATE_NAMES),
        "eef_sim_pose_state": _vector_feature("float32", 12, POSE_NAMES),
        "eef_sim_pose_action": _vector_feature("float32", 12, POSE_NAMES),
        "gripper_open_scale_state": _vector_feature("float32", 2, grippers),
        "gripper_open_scale_action": _vector_feature("float32", 2, grippers),
        "subtask_annotation": _vector_feature("int32", 5, None),
        "scene_annotation": _vector_feature("int32", 1, None),
        "gripper_mode_state": _vector_feature("int32", 2, ["left_gripper_mode", "right_gripper_mode"]),
        "gripper_mode_action": _vector_feature("int32", 2, ["left_gripper_mode", "right_gripper_mode"]),
        "eef_direction_state": _vector_feature("int32", 2, ["left_eef_direction", "right_eef_direction"]),
        **{
            name: _vector_feature("float32" if name == "timestamp" else "int64", 1, None)
            for name in ("timestamp", "frame_index", "episode_index", "index", "task_index")
        },
    }


def _write_vocabularies(root: Path) -> None:
    """meta/tasks.jsonl and the annotation vocabularies of annotations/."""
    _jsonl(root / "meta" / "tasks.jsonl", [{"task_index": i, "task": task} for i, task in enumerate(TASKS)])
    annotations = root / "annotations"
    _jsonl(
        annotations / "subtask_annotations.jsonl", [{"subtask_index": i, "subtask": s} for i, s in enumerate(SUBTASKS)]
    )
    _jsonl(annotations / "scene_annotations.jsonl", [{"scene_index": i, "scene": s} for i, s in enumerate(SCENES)])
    _jsonl(
        annotations / "gripper_mode_annotation.jsonl",
        [{"gripper_mode_index": i, "gripper_mode": s} for i, s in enumerate(GRIPPER_MODES)],
    )
    _jsonl(
        annotations / "eef_direction_annotation.jsonl",
        [{"eef_direction_index": i, "eef_direction": s} for i, s in enumerate(DIRECTIONS)],
    )


def write_demo(out: Path) -> tuple[Path, list[str], str]:
    """The demo's RoboCOIN (LeRobot v2.1) dataset under `out/robocoin`."""
    root = write_sample_dataset(
        out / "robocoin" / "alpha_bot_2_press_the_button", robot_type="alpha_bot_2", episodes=2, frames=90
    )
    return root, [], f"a sample RoboCOIN (LeRobot v2.1) dataset in {root}"


# -- datasets around a real info.json ---------------------------------------------------------------

STANDARD_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


def info_from_spec(spec: dict) -> dict:
    """A meta/info.json from a transcription of one (robocoin_specs.json in ../shared/real-data:
    robot_type, fps, video keys with [h, w], vector columns with [dtype, width])."""
    features = {
        key: {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"]}
        for key, (h, w) in spec["videos"].items()
    }
    features |= {name: _vector_feature(dtype, width, None) for name, (dtype, width) in spec["vectors"].items()}
    features |= {
        name: _vector_feature("float32" if name == "timestamp" else "int64", 1, None) for name in STANDARD_COLUMNS
    }
    return {
        "codebase_version": spec.get("codebase_version", "v2.1"),
        "robot_type": spec["robot_type"],
        "fps": spec["fps"],
        "chunks_size": spec.get("chunks_size", 1000),
        "features": features,
    }


def write_dataset_from_info(
    root: str | Path,
    info: dict,
    *,
    episodes: int = 1,
    frames: int = 24,
    task: str = TASKS[0],
    subtasks: Sequence[str] = SUBTASKS,
) -> Path:
    """A dataset at `root` whose meta/info.json is `info` as published (robot_type, fps, features,
    video sizes kept), with rows and videos written for it: every feature in the parquet with its
    dtype and width, one AV1 mp4 per video feature at its declared size. Values: `eef_pose` for
    eef_sim_pose_*, `gripper_open_scale` for gripper_open_scale_*, the `_subtask_matrix` /
    `_scene_column` annotations, smooth ramps elsewhere. Episode e has `frames + 2 * e` frames."""
    root = Path(root)
    if root.exists():
        shutil.rmtree(root)
    (root / "meta").mkdir(parents=True)
    fps = int(info["fps"])
    info = {**info}
    info.setdefault("data_path", "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet")
    info.setdefault("video_path", "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4")
    chunks_size = int(info.get("chunks_size") or 1000)
    features = info["features"]
    videos = {k: f["shape"][:2] for k, f in features.items() if f["dtype"] == "video"}
    rows, total = [], 0
    for episode in range(episodes):
        n = frames + 2 * episode
        columns = _columns_for_features(features, episode, n, fps, total)
        chunk = episode // chunks_size
        _write_parquet(root / info["data_path"].format(episode_chunk=chunk, episode_index=episode), columns)
        for seed, (key, (h, w)) in enumerate(videos.items()):
            mp4 = root / info["video_path"].format(episode_chunk=chunk, video_key=key, episode_index=episode)
            mp4.parent.mkdir(parents=True, exist_ok=True)
            _write_moving_video(mp4, n, h, w, fps, seed * 100 + episode)
        rows.append({"episode_index": episode, "tasks": [task], "length": n})
        total += n
    info |= {"total_episodes": episodes, "total_frames": total, "total_tasks": 1, "splits": {"train": f"0:{episodes}"}}
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    _jsonl(root / "meta" / "episodes.jsonl", rows)
    _jsonl(root / "meta" / "tasks.jsonl", [{"task_index": 0, "task": task}])
    _write_info_vocabularies(root, features, subtasks)
    return root


def _columns_for_features(features: dict, episode: int, n: int, fps: int, first_index: int) -> dict[str, pa.Array]:
    """Every non-video feature as a parquet column of its dtype and width (see write_dataset_from_info)."""
    t, t_next = np.arange(n) / fps, (np.arange(n) + 1) / fps
    generated = {
        "eef_sim_pose_state": np.concatenate([eef_pose(a, t, episode) for a in ("left", "right")], axis=1),
        "eef_sim_pose_action": np.concatenate([eef_pose(a, t_next, episode) for a in ("left", "right")], axis=1),
        "gripper_open_scale_state": np.stack([gripper_open_scale(a, t, episode) for a in ("left", "right")], 1),
        "gripper_open_scale_action": np.stack([gripper_open_scale(a, t_next, episode) for a in ("left", "right")], 1),
        "subtask_annotation": _subtask_matrix(n),
        "scene_annotation": _scene_column(n, episode),
    }
    columns = {
        "timestamp": pa.array(t.astype(np.float32)),
        "frame_index": pa.array(np.arange(n, dtype=np.int64)),
        "episode_index": pa.array(np.full(n, episode, dtype=np.int64)),
        "index": pa.array(np.arange(first_index, first_index + n, dtype=np.int64)),
        "task_index": pa.array(np.zeros(n, dtype=np.int64)),
    }
    for name, feat in features.items():
        if feat["dtype"] == "video" or name in columns:
            continue
        width = int(feat["shape"][0])
        kind = pa.from_numpy_dtype(np.dtype(feat["dtype"]))
        values = generated.get(name)
        if values is None or values.shape[1] != width:
            values = np.sin(np.arange(1, width + 1)[None, :] * 0.3 * t[:, None] + episode)
            if np.dtype(feat["dtype"]).kind in "iub":
                values = np.zeros((n, width))
        columns[name] = _list_column(values.astype(np.dtype(feat["dtype"])), kind)
    return columns


def _write_info_vocabularies(root: Path, features: dict, subtasks: Sequence[str]) -> None:
    """The annotation vocabularies of a dataset around a real info.json: subtasks, scenes, motion labels."""
    names = list(subtasks) + [f"subtask {i}" for i in range(len(subtasks), len(SUBTASKS))]
    _jsonl(
        root / "annotations" / "subtask_annotations.jsonl",
        [{"subtask_index": i, "subtask": s} for i, s in enumerate(names)],
    )
    _jsonl(
        root / "annotations" / "scene_annotations.jsonl", [{"scene_index": i, "scene": s} for i, s in enumerate(SCENES)]
    )
    vocabularies = {"eef_direction": DIRECTIONS, "gripper_mode": GRIPPER_MODES}
    for label in ("eef_direction", "eef_velocity", "eef_acc_mag", "gripper_mode", "gripper_activity"):
        if f"{label}_state" in features:  # RoboCOIN ships a vocabulary beside every label column
            words = vocabularies.get(label, ["null", "low", "high"])
            _jsonl(
                root / "annotations" / f"{label}_annotation.jsonl",
                [{f"{label}_index": i, label: w} for i, w in enumerate(words)],
            )


def _write_moving_video(path: Path, frames: int, height: int, width: int, fps: int, seed: int) -> None:
    """A textured image panning one pixel a frame, written frame by frame (never all in memory)."""
    base = np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)
    encoder = StreamEncoder(path, width, height, fps, VIDEO_CODECS["av1"])
    try:
        for k in range(frames):
            encoder.write(np.roll(base, k, axis=1))
        encoder.close()
    except BaseException:
        encoder.abort()
        raise
