"""AgiBot World (Alpha/Beta) sample releases in the real on-disk layout, written with h5py and PyAV.

Layout (robot_formats.md §1.2): `task_info/task_<id>.json`, `observations/<t>/<e>/videos/*.mp4` (AV1),
`proprio_stats/<t>/<e>/proprio_stats.h5`, `parameters/<t>/<e>/camera/*.json` (or the
`parameters/<t>/<e>/parameters/camera/` nesting), optionally packed into `.tar` shards as on the Hub.
Poses and grippers follow known functions of the frame index (`flange_pose`, `gripper_mm`,
`head_camera_pose`) so tests can check the converter against an independent computation. `faults`
injects the bad inputs the converter must reject. `EpisodeSpec(layout="a2d")` writes AgiBot A2D's
proprio layout instead (per-gripper `<side>_effector` keys, empty `(0,)` datasets); `write_release_around`
puts a release (task JSON, videos) around a given proprio_stats.h5, such as a real A2D one.
"""

import io
import json
import tarfile
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
from scipy.spatial.transform import Rotation

from core.video import CODECS, StreamEncoder
from samples.amp import SceneRenderer

FPS = 30
VIDEOS = ("head_color", "hand_left_color", "hand_right_color", "head_center_fisheye_color")
INTRINSIC_CAMERAS = ("head", "hand_left", "hand_right")
FAULTS = (
    "action_longer_than_state",
    "truncated_mp4",
    "frame_count_mismatch",
    "non_unit_quaternion",
    "missing_key",  # no state/end/orientation
    "shape_mismatch",  # state/end/position is [N, 3]
    "simulated",  # DigitalWorld-style: 34 joints, wxyz, float seconds
    "no_extrinsics",  # no aligned head extrinsics: camera pose masked
    "dexhand",  # effector position is 12 hand joints: grippers masked
)
# Bad inputs of the A2D layout (EpisodeSpec(layout="a2d")): each fails alone (H5LayoutError, EpisodeDataError)
A2D_FAULTS = (
    "a2d_missing_right",  # state/right_effector/position is an empty (0,) dataset: one gripper missing
    "a2d_wide_effector",  # state/left_effector/position is [N, 2]
    "a2d_nan_effector",  # NaN in state/right_effector/position
    "a2d_nan_command",  # NaN in action/left_effector/position on a commanded frame
)
HEAD_INTRINSICS = {
    "fx": 606.5,
    "fy": 605.8,
    "ppx": 322.1,
    "ppy": 241.7,
    "k1": 0.01,
    "k2": -0.02,
    "p1": 0.0,
    "p2": 0.0,
    "k3": 0.0,
}
GRIPPER_FULL_MM = 120.0


def flange_pose(arm: int, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flange position [N, 3] (m) and xyzw quaternion [N, 4] of arm 0 (left) / 1 (right) at frames k."""
    t = np.asarray(k, dtype=np.float64) / FPS
    side = 1.0 if arm == 0 else -1.0
    pos = np.stack(
        [0.45 + 0.1 * np.sin(0.7 * t), side * (0.25 + 0.05 * np.cos(0.5 * t)), 0.9 + 0.08 * np.sin(0.3 * t + arm)],
        axis=1,
    )
    rotvec = np.stack([0.3 * np.sin(0.4 * t), 1.2 + 0.2 * np.cos(0.6 * t), side * 0.5 * np.sin(0.2 * t)], axis=1)
    return pos, Rotation.from_rotvec(rotvec).as_quat()


def commanded_flange_pose(arm: int, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What the teleop asked for: the pose two frames ahead."""
    return flange_pose(arm, np.asarray(k) + 2)


def gripper_mm(arm: int, k: np.ndarray) -> np.ndarray:
    t = np.asarray(k, dtype=np.float64) / FPS
    return GRIPPER_FULL_MM * (0.5 + 0.45 * np.sin(0.9 * t + arm))


def gripper_command(arm: int, k: np.ndarray) -> np.ndarray:
    """AgiBot gripper action: 0 = fully open, 1 = fully closed."""
    t = np.asarray(k, dtype=np.float64) / FPS
    return 0.5 - 0.45 * np.cos(0.9 * t + arm)


def head_camera_pose(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Head camera → base: rotation matrices [N, 3, 3] and translations [N, 3]."""
    t = np.asarray(k, dtype=np.float64) / FPS
    # Optical frame looking forward (+x of the base) and down, panning slowly.
    base = Rotation.from_euler("xyz", [-np.pi / 2 - 0.5, 0.0, -np.pi / 2])
    pan = Rotation.from_euler("z", 0.2 * np.sin(0.3 * t)[:, None])
    rot = (pan * base).as_matrix()
    trans = np.stack([0.1 + 0.01 * np.sin(t), np.zeros_like(t), 1.35 + 0.02 * np.cos(t)], axis=1)
    return rot, trans


def base_velocity(k: np.ndarray) -> np.ndarray:
    t = np.asarray(k, dtype=np.float64) / FPS
    return np.stack([0.2 * np.sin(0.5 * t), 0.1 * np.cos(0.4 * t)], axis=1)


@dataclass(frozen=True)
class EpisodeSpec:
    task_id: int
    episode_id: int
    frames: int = 60
    faults: tuple[str, ...] = ()
    # frames on which each control source was sending (None = every frame); the rest is not commanded
    commanded: tuple[int, int] | None = None
    # "beta": Alpha/Beta's state|action/effector/position [N, 2]; "a2d": AgiBot A2D's per-gripper
    # state|action/<side>_effector/position [N, 1] (state 0 mm = open), with empty (0,) float32 datasets
    layout: str = "beta"


@dataclass
class SampleRelease:
    root: Path
    episodes: list[EpisodeSpec] = field(default_factory=list)
    width: int = 640
    height: int = 480


def _write_video(path: Path, frames: int, width: int, height: int, seed: int) -> None:
    renderer = SceneRenderer(seed, width, height)
    enc = StreamEncoder(path, width, height, FPS, CODECS["av1"])
    try:
        for k in range(frames):
            enc.write(renderer.frame(k / FPS, k))
        enc.close()
    except BaseException:
        enc.abort()
        raise


def _write_proprio(path: Path, spec: EpisodeSpec) -> None:
    n = spec.frames
    k = np.arange(n)
    faults = set(spec.faults)
    with h5py.File(path, "w") as f:
        if "simulated" in faults:
            f["timestamp"] = k / FPS  # float seconds
            joints = f.create_dataset("state/joint/position", data=np.zeros((n, 34)))
            joints.attrs["name"] = [f"joint{i}" for i in range(34)]
        else:
            f["timestamp"] = (1_740_000_000 * 10**9 + k * (10**9 // FPS)).astype(np.int64)
            f["state/joint/position"] = np.sin(k[:, None] / 50 + np.arange(14)) * 0.5
        pos = np.stack([flange_pose(a, k)[0] for a in (0, 1)], axis=1)
        quat = np.stack([flange_pose(a, k)[1] for a in (0, 1)], axis=1)
        if "simulated" in faults:
            quat = quat[..., [3, 0, 1, 2]]  # wxyz
        if "non_unit_quaternion" in faults:
            quat[n // 2, 0] *= 1.5
        if "nan_position" in faults:
            pos = pos.copy()
            pos[5, 1, 2] = np.nan
        f["state/end/position"] = pos[:, :, :] if "shape_mismatch" not in faults else pos[:, 0, :]
        if "missing_key" not in faults:
            f["state/end/orientation"] = quat
        if spec.layout == "a2d":
            _write_a2d_state(f, spec)
        elif "dexhand" in faults:
            f["state/effector/position"] = np.sin(k[:, None] / 30 + np.arange(12))
        else:
            f["state/effector/position"] = np.stack([gripper_mm(a, k) for a in (0, 1)], axis=1)
        f["state/head/position"] = np.stack([0.1 * np.sin(k / 40), 0.3 + 0.0 * k], axis=1)
        f["state/waist/position"] = np.stack([0.2 + 0.0 * k, 0.35 + 0.0 * k], axis=1)
        f["state/robot/position"] = np.stack([0.01 * k, 0.0 * k, 0.0 * k], axis=1)
        f["state/robot/orientation"] = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
        for empty in ("state/end/velocity", "state/joint/effort", "action/robot/position"):
            f.create_dataset(empty, shape=(0,), dtype=np.float64)

        # Actions: each source sends on `commanded` frames; AgiBot stores those rows only, with an index.
        lo, hi = spec.commanded or (0, n)
        idx = np.arange(lo, hi)
        extra = 5 if "action_longer_than_state" in faults else 0
        idx_long = np.arange(lo, hi + extra)
        cpos = np.stack([commanded_flange_pose(a, idx_long)[0] for a in (0, 1)], axis=1)
        cquat = np.stack([commanded_flange_pose(a, idx_long)[1] for a in (0, 1)], axis=1)
        f["action/end/position"] = cpos
        f["action/end/orientation"] = cquat
        f["action/end/index"] = idx_long
        _write_gripper_commands(f, spec, idx)
        f["action/joint/position"] = np.sin(idx[:, None] / 50 + np.arange(14)) * 0.5
        f["action/joint/index"] = idx
        velocity = base_velocity(idx)
        if "nan_velocity" in faults:
            velocity[len(idx) // 2, 0] = np.nan
        f["action/robot/velocity"] = velocity
        f["action/robot/index"] = idx
        f["action/head/position"] = np.zeros((len(idx), 2))
        f["action/head/index"] = idx


def a2d_reading_mm(arm: int, k: np.ndarray) -> np.ndarray:
    """What an A2D file stores for gripper `arm` at frames k: 0 mm when open, the full stroke when closed
    (the real A2D file reads so); the opening is `gripper_mm`, as for Alpha/Beta."""
    return GRIPPER_FULL_MM - gripper_mm(arm, k)


def _write_a2d_state(f: h5py.File, spec: EpisodeSpec) -> None:
    """The A2D state's grippers, [N, 1] each, and the empty (0,) float32 datasets A2D files hold."""
    n, faults = spec.frames, set(spec.faults)
    k = np.arange(n)
    for arm, side in enumerate(("left", "right")):
        reading = a2d_reading_mm(arm, k)[:, None]
        if "a2d_wide_effector" in faults and side == "left":
            reading = np.concatenate([reading, reading], axis=1)
        if "a2d_nan_effector" in faults and side == "right":
            reading[n // 3, 0] = np.nan
        if "a2d_missing_right" in faults and side == "right":
            reading = np.zeros((0,), dtype=np.float32)
        f[f"state/{side}_effector/position"] = reading
        f.create_dataset(f"state/{side}_effector/force", shape=(0,), dtype=np.float32)
    f["state/end/wrench"] = np.sin(k[:, None] / 20 + np.arange(12))
    for empty in (
        "state/end/angular",
        "state/robot/orientation_drift",
        "action/joint/effort",
        "action/robot/orientation",
    ):
        f.create_dataset(empty, shape=(0,), dtype=np.float32)


def _write_gripper_commands(f: h5py.File, spec: EpisodeSpec, idx: np.ndarray) -> None:
    """Gripper commands on frames `idx` (0 = open, 1 = closed): [M, 2] for Alpha/Beta, [M, 1] per
    gripper for A2D, each with its index."""
    if spec.layout != "a2d":
        f["action/effector/position"] = np.stack([gripper_command(a, idx) for a in (0, 1)], axis=1)
        f["action/effector/index"] = idx
        return
    for arm, side in enumerate(("left", "right")):
        command = gripper_command(arm, idx)[:, None]
        if "a2d_nan_command" in spec.faults and side == "left":
            command[len(idx) // 2, 0] = np.nan
        f[f"action/{side}_effector/position"] = command
        f[f"action/{side}_effector/index"] = idx
        f.create_dataset(f"action/{side}_effector/force", shape=(0,), dtype=np.float32)


def head_intrinsics(width: int, height: int) -> dict[str, float]:
    """`HEAD_INTRINSICS` (a 640x480 camera's) for the size the sample's videos have."""
    sx, sy = width / 640, height / 480
    intr = dict(HEAD_INTRINSICS)
    intr.update(fx=intr["fx"] * sx, fy=intr["fy"] * sy, ppx=intr["ppx"] * sx, ppy=intr["ppy"] * sy)
    return intr


def _write_params(folder: Path, spec: EpisodeSpec, width: int, height: int) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for cam in INTRINSIC_CAMERAS:
        intr = head_intrinsics(width, height)
        if cam != "head":
            intr.update(fx=380.0, fy=380.0, ppx=width / 2, ppy=height / 2)
        (folder / f"{cam}_intrinsic_params.json").write_text(json.dumps({"intrinsic": intr}))
    hand = {"extrinsic": {"rotation_matrix": np.eye(3).tolist(), "translation_vector": [-0.0075, -0.064, 0.049]}}
    for cam in ("hand_left", "hand_right"):
        (folder / f"{cam}_extrinsic_params.json").write_text(json.dumps(hand))
    rot, trans = head_camera_pose(np.arange(spec.frames))
    (folder / "head_extrinsic_params.json").write_text(
        json.dumps({"extrinsic": {"rotation_matrix": rot[0].tolist(), "translation_vector": trans[0].tolist()}})
    )
    if "no_extrinsics" not in spec.faults:
        aligned = [
            {"extrinsic": {"rotation_matrix": r.tolist(), "translation_vector": t.tolist()}} for r, t in zip(rot, trans)
        ]
        (folder / "head_extrinsic_params_aligned.json").write_text(json.dumps(aligned))


def task_info(task_id: int, specs: list[EpisodeSpec]) -> list[dict]:
    """The task JSON: one dict per episode, with the language AgiBot ships."""
    out = []
    for s in specs:
        third = s.frames // 3
        out.append(
            {
                "episode_id": s.episode_id,
                "task_name": f"Sample task {task_id}",
                "init_scene_text": "A robot stands in front of a kitchen counter with a cup and a plate.",
                "label_info": {
                    "action_config": []
                    if s.episode_id % 2
                    else [
                        {"start_frame": 0, "end_frame": third, "action_text": "Pick up the cup.", "skill": "Pick"},
                        {
                            "start_frame": third,
                            "end_frame": 2 * third,
                            "action_text": "Place the cup on the plate.",
                            "skill": "Place",
                        },
                    ]
                },
            }
        )
    return out


def write_sample_release(
    root: str | Path,
    episodes: list[EpisodeSpec],
    *,
    width: int = 640,
    height: int = 480,
    nested_parameters: bool = False,
    packed: bool = False,
) -> Path:
    """Write an AgiBot World release under `root`; `packed` puts each kind into `.tar` shards like the Hub."""
    root = Path(root)
    by_task: dict[int, list[EpisodeSpec]] = {}
    for s in episodes:
        by_task.setdefault(s.task_id, []).append(s)
    (root / "task_info").mkdir(parents=True, exist_ok=True)
    for task_id, specs in by_task.items():
        (root / "task_info" / f"task_{task_id}.json").write_text(json.dumps(task_info(task_id, specs), indent=1))
    for s in episodes:
        t, e = s.task_id, s.episode_id
        videos = root / "observations" / str(t) / str(e) / "videos"
        videos.mkdir(parents=True, exist_ok=True)
        for i, name in enumerate(VIDEOS):
            n = s.frames - 1 if ("frame_count_mismatch" in s.faults and name == "head_color") else s.frames
            _write_video(videos / f"{name}.mp4", n, width, height, seed=e * 10 + i)
        if "empty_mp4" in s.faults:
            (videos / "head_color.mp4").write_bytes(b"")
        if "truncated_mp4" in s.faults:
            head = videos / "head_color.mp4"
            data = head.read_bytes()
            head.write_bytes(data[: len(data) // 3])
        proprio = root / "proprio_stats" / str(t) / str(e)
        proprio.mkdir(parents=True, exist_ok=True)
        _write_proprio(proprio / ("proprio_states.h5" if "simulated" in s.faults else "proprio_stats.h5"), s)
        params = root / "parameters" / str(t) / str(e) / ("parameters/camera" if nested_parameters else "camera")
        _write_params(params, s, width, height)
    if packed:
        for kind in ("observations", "proprio_stats", "parameters"):
            pack_folder(
                root / kind,
                root / kind / f"{min(s.episode_id for s in episodes)}-{max(s.episode_id for s in episodes)}.tar",
            )
    return root


def write_release_around(
    root: str | Path,
    proprio: str | Path,
    *,
    task_id: int,
    episode_id: int,
    width: int = 64,
    height: int = 48,
    videos: tuple[str, ...] = VIDEOS[:3],
) -> Path:
    """A release under `root` around a given proprio_stats.h5 (a real one, copied in): the task JSON
    and one video per stream in `videos`, as many frames as the h5's /timestamp, written here. No
    camera parameters: the head camera's pose is masked."""
    import shutil

    root = Path(root)
    with h5py.File(proprio, "r") as f:
        frames = len(f["timestamp"])
    spec = EpisodeSpec(task_id, episode_id, frames)
    (root / "task_info").mkdir(parents=True, exist_ok=True)
    (root / "task_info" / f"task_{task_id}.json").write_text(json.dumps(task_info(task_id, [spec]), indent=1))
    folder = root / "observations" / str(task_id) / str(episode_id) / "videos"
    folder.mkdir(parents=True, exist_ok=True)
    for i, name in enumerate(videos):
        _write_video(folder / f"{name}.mp4", frames, width, height, seed=episode_id * 10 + i)
    target = root / "proprio_stats" / str(task_id) / str(episode_id) / "proprio_stats.h5"
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(proprio, target)
    return root


def pack_folder(folder: Path, tar_path: Path) -> Path:
    """Move everything under `folder` into one uncompressed tar (members relative to `folder`)."""
    import shutil

    members = sorted(p for p in folder.rglob("*") if p.is_file() and p != tar_path)
    with tarfile.open(tar_path, "w") as tar:
        for p in members:
            tar.add(p, arcname=str(p.relative_to(folder)))
    for child in folder.iterdir():
        if child != tar_path:
            shutil.rmtree(child) if child.is_dir() else child.unlink()
    return tar_path


def add_tar_member(tar_path: Path, name: str, data: bytes) -> None:
    """Append a member with an arbitrary (possibly hostile) name, as a crafted shard would have."""
    with tarfile.open(tar_path, "a") as tar:
        info = tarfile.TarInfo(name)
        info.size = len(data)
        tar.addfile(info, io.BytesIO(data))


def write_demo(out: Path) -> tuple[Path, list[str], str]:
    """The demo's AgiBot World release (packed into .tar shards like the Hub's) under `out/agibot`."""
    specs = [EpisodeSpec(390, 648640, 90), EpisodeSpec(390, 648641, 90, commanded=(10, 80))]
    root = write_sample_release(out / "agibot", specs, width=320, height=240, packed=True)
    return root, [], f"a sample AgiBot World release (tar shards) in {root}"
