"""LeRobot datasets of an SO-101 follower, in the layouts LeRobot writes, for the demo and the tests.

- `write_v30`: codebase v3.0, written by LeRobot's own writer (`LeRobotDataset.create`, `add_frame`,
  `save_episode`, `finalize`): robot_type `so101_follower`, LeRobot's motor names
  (`shoulder_pan.pos` … `gripper.pos`), joints in degrees, the gripper in 0..100 (0 closed, 100 open),
  one camera `observation.images.front` per episode concatenated into one mp4 (AV1, g = 2).
- `write_v21`: codebase v2.1 as LeRobot 0.3 wrote it (LeRobot 0.6 writes only v3.0 and converts only
  v2.1 → v3.0): meta/info.json, episodes.jsonl, tasks.jsonl, episodes_stats.jsonl, one parquet per
  episode (fixed-size float32 lists) and one AV1 mp4 per camera and episode, written with pyarrow and
  core.video's encoder.

Values are known functions of the frame so tests can check the conversion independently:
`joint_degrees(episode, frames)` gives the state (the action is the state one frame ahead) and
`frame_image(episode, k)` the camera image.
"""

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from core.video import CODECS, StreamEncoder

ROBOT_TYPE = "so101_follower"
MOTORS = ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper"]
NAMES = [f"{m}.pos" for m in MOTORS]
CAMERA = "observation.images.front"
TASKS = ["pick up the cube", "put the cube in the bowl"]
WIDTH, HEIGHT = 64, 48


def joint_degrees(episode: int, frames: int) -> np.ndarray:
    """[frames + 1, 6]: 5 joints in degrees inside the SO-101's limits, the gripper in 0..100."""
    t = np.arange(frames + 1)[:, None] / 30.0
    amplitude = np.array([60.0, 50.0, 45.0, 55.0, 80.0])
    phase = np.arange(5) * 0.9 + episode * 0.4
    joints = amplitude * np.sin(1.3 * t + phase)
    gripper = 50.0 + 50.0 * np.sin(2.1 * t[:, 0] + episode)
    return np.column_stack([joints, gripper]).astype(np.float32)


def frame_image(episode: int, k: int) -> np.ndarray:
    """A smooth image with a square that moves by frame (HxWx3 uint8)."""
    y, x = np.mgrid[0:HEIGHT, 0:WIDTH]
    image = np.stack([(x * 4 + k * 3) % 256, (y * 5 + episode * 40) % 256, ((x + y) * 2) % 256], axis=-1)
    top, left = (k * 2) % (HEIGHT - 12), (k * 3) % (WIDTH - 12)
    image[top : top + 12, left : left + 12] = (250, 250, 30)
    return image.astype(np.uint8)


def _features(fps: int) -> dict:
    vector = {"dtype": "float32", "shape": (6,), "names": NAMES}
    camera = {"dtype": "video", "shape": (HEIGHT, WIDTH, 3), "names": ["height", "width", "channels"]}
    return {"observation.state": vector, "action": dict(vector), CAMERA: camera}


def write_v30(root: Path, episodes: int = 2, frames: int = 30, fps: int = 30) -> Path:
    """A v3.0 dataset at `root` (which must not exist), by LeRobot's own writer."""
    from lerobot.datasets import LeRobotDataset

    dataset = LeRobotDataset.create(
        repo_id=f"activescale/{Path(root).name}",
        fps=fps,
        features=_features(fps),
        root=root,
        robot_type=ROBOT_TYPE,
        video_backend="pyav",  # no system FFmpeg for torchcodec: LeRobot would warn at length, then use PyAV
    )
    for episode in range(episodes):
        joints = joint_degrees(episode, frames + episode)
        for k in range(frames + episode):
            frame = {"observation.state": joints[k], "action": joints[k + 1], CAMERA: frame_image(episode, k)}
            dataset.add_frame({**frame, "task": TASKS[episode % len(TASKS)]})
        dataset.save_episode()
    dataset.finalize()
    return Path(root)


def _fixed(values: np.ndarray) -> pa.FixedSizeListArray:
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1), pa.float32()), values.shape[1])


def write_v21(root: Path, episodes: int = 2, frames: int = 30, fps: int = 30) -> Path:
    """A v2.1 dataset at `root`: LeRobot 0.3's layout, per-episode parquet and mp4."""
    root = Path(root)
    (root / "meta").mkdir(parents=True)
    rows, stats, first = [], [], 0
    for episode in range(episodes):
        n = frames + episode
        joints = joint_degrees(episode, n)
        table = {
            "observation.state": _fixed(joints[:n]),
            "action": _fixed(joints[1 : n + 1]),
            "timestamp": pa.array(np.arange(n, dtype=np.float32) / fps),
            "frame_index": pa.array(np.arange(n, dtype=np.int64)),
            "episode_index": pa.array(np.full(n, episode, dtype=np.int64)),
            "index": pa.array(np.arange(first, first + n, dtype=np.int64)),
            "task_index": pa.array(np.full(n, episode % len(TASKS), dtype=np.int64)),
        }
        parquet = root / f"data/chunk-000/episode_{episode:06d}.parquet"
        parquet.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.table(table), parquet)
        mp4 = root / f"videos/chunk-000/{CAMERA}/episode_{episode:06d}.mp4"
        mp4.parent.mkdir(parents=True, exist_ok=True)
        encoder = StreamEncoder(mp4, WIDTH, HEIGHT, fps, CODECS["av1"])
        for k in range(n):
            encoder.write(frame_image(episode, k))
        encoder.close()
        rows.append({"episode_index": episode, "tasks": [TASKS[episode % len(TASKS)]], "length": n})
        stats.append({"episode_index": episode, "stats": {}})
        first += n
    features = {
        **_features(fps),
        **{
            k: {"dtype": "int64", "shape": [1], "names": None}
            for k in ("frame_index", "episode_index", "index", "task_index")
        },
    }
    features["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
    features[CAMERA]["info"] = {"video.height": HEIGHT, "video.width": WIDTH, "video.codec": "av1", "video.fps": fps}
    info = {
        "codebase_version": "v2.1",
        "robot_type": ROBOT_TYPE,
        "total_episodes": episodes,
        "total_frames": first,
        "total_tasks": len(TASKS),
        "total_videos": episodes,
        "total_chunks": 1,
        "chunks_size": 1000,
        "fps": fps,
        "splits": {"train": f"0:{episodes}"},
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
        "features": {k: {**v, "shape": list(v["shape"])} for k, v in features.items()},
    }
    (root / "meta/info.json").write_text(json.dumps(info, indent=4))
    _jsonl(root / "meta/episodes.jsonl", rows)
    _jsonl(root / "meta/episodes_stats.jsonl", stats)
    _jsonl(root / "meta/tasks.jsonl", [{"task_index": i, "task": t} for i, t in enumerate(TASKS)])
    return root


def _jsonl(path: Path, rows: list[dict]) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def write_demo(out: Path) -> tuple[Path, list[str], str]:
    """The demo's LeRobot v3.0 SO-101 dataset under `out/lerobot`, written by LeRobot itself."""
    root = write_v30(out / "lerobot" / "so101_pick_cube", episodes=2, frames=60)
    return root, [], f"a LeRobot v3.0 SO-101 dataset written by LeRobot's own writer in {root}"


EE_ROBOT_TYPE = "ee_arm_sim"
EE_CAMERA = "observation.images.wrist"


def ee_pose(episode: int, frames: int) -> np.ndarray:
    """[frames + 1, 8]: one arm's tool pose xyz (m) + unit quaternion xyzw, then the gripper opening
    (0 = closed, 1 = open, overshooting to -0.05..1.05 as a replay can)."""
    t = np.arange(frames + 1) / 30.0
    xyz = np.column_stack([0.3 + 0.05 * np.sin(t + episode), 0.1 * np.cos(0.7 * t), 0.2 + 0.03 * np.sin(2 * t)])
    axis = np.column_stack([np.sin(0.5 * t), np.cos(0.5 * t), np.full_like(t, 0.5)])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = 0.8 * np.sin(0.9 * t + episode)
    quat = np.column_stack([axis * np.sin(angle / 2)[:, None], np.cos(angle / 2)])
    gripper = 0.5 + 0.55 * np.sin(12.0 * t + episode)
    return np.column_stack([xyz, quat, gripper]).astype(np.float32)


def write_v30_ee(root: Path, episodes: int = 2, frames: int = 20, fps: int = 30, bad_quaternion: int = -1) -> Path:
    """A v3.0 end-effector dataset by LeRobot's own writer: `observation.ee_pose` / `action.ee_pose`
    [7] (xyz + xyzw) and `observation.gripper` / `action.gripper` [1] (`ee_pose`'s columns; the action
    one frame ahead), joint columns, one wrist camera. Episode `bad_quaternion` has a quaternion of
    norm 2 at frame 3."""
    from lerobot.datasets import LeRobotDataset

    pose = {"dtype": "float32", "shape": (7,), "names": ["x", "y", "z", "qx", "qy", "qz", "qw"]}
    gripper = {"dtype": "float32", "shape": (1,), "names": ["gripper"]}
    camera = {"dtype": "video", "shape": (HEIGHT, WIDTH, 3), "names": ["height", "width", "channels"]}
    joints = {"dtype": "float32", "shape": (6,), "names": NAMES}
    features = {"observation.ee_pose": pose, "action.ee_pose": dict(pose), "observation.state": joints}
    features |= {"observation.gripper": gripper, "action.gripper": dict(gripper)}
    features |= {"action": dict(joints), EE_CAMERA: camera}
    dataset = LeRobotDataset.create(
        repo_id=f"activescale/{Path(root).name}",
        fps=fps,
        features=features,
        root=root,
        robot_type=EE_ROBOT_TYPE,
        video_backend="pyav",
    )
    for episode in range(episodes):
        poses, degrees = ee_pose(episode, frames), joint_degrees(episode, frames)
        if episode == bad_quaternion:
            poses[3, 3:7] *= 2.0
        for k in range(frames):
            frame = {"observation.ee_pose": poses[k, :7], "action.ee_pose": poses[k + 1, :7]}
            frame |= {"observation.gripper": poses[k, 7:], "action.gripper": poses[k + 1, 7:]}
            frame |= {"observation.state": degrees[k]}
            frame |= {"action": degrees[k + 1], EE_CAMERA: frame_image(episode, k), "task": TASKS[0]}
            dataset.add_frame(frame)
        dataset.save_episode()
    dataset.finalize()
    return Path(root)
