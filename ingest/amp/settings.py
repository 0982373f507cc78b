"""The AMP rig file: what the bags cannot say (topics per role, kinematics, mounting poses, units).

A TOML file; the shipped `settings.toml` documents every key. A user rig is merged over the
default, so it only needs the keys it changes.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.settings import Range, load_settings, unit_quaternion_pose
from ingest.amp.errors import RigError
from schemas import CAMERA_ROLES

KINEMATIC_VARIANTS = ("piper-2026", "piper-2025")
ARMS = ("left", "right", "camera")
REQUIRED_ROLES = (
    *CAMERA_ROLES,
    *(f"{r}_info" for r in CAMERA_ROLES),
    "left_arm",
    "right_arm",
    "camera_arm",
)
OPTIONAL_ROLES = ("left_arm_command", "right_arm_command", "camera_arm_command", "base")
IDENTITY_POSE = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
# The range of every numeric key (`core.settings.check_ranges`); settings.toml states the same.
RANGES = {
    "arms.*_pose": Range(-10.0, 10.0, "m"),  # each number of a pose (quaternion parts are within ±1 anyway)
    "arms.*.gripper_full_opening": Range(0.001, 1.0, "m"),
    "frame_u.below_camera_arm_base": Range(-10.0, 10.0, "m"),
    "joints.position_scale": Range(0.001, 1000.0),
    "joints.limit_tolerance": Range(0.0, 0.5, "rad"),
    "sync.fps": Range(1, 1000, "Hz"),
    "sync.image_tolerance_ms": Range(0.1, 1000.0, "ms"),
    "sync.min_duration_s": Range(0.0, 86400.0, "s"),
    "sync.max_gap_s": Range(0.01, 3600.0, "s"),
}


@dataclass(frozen=True)
class ArmRig:
    name: str
    kinematics: str
    base_pose: tuple[float, ...]  # arm base in the camera-arm base frame
    tool_pose: tuple[float, ...]  # end-effector point in the flange frame
    gripper_full_opening: float  # metres
    camera_pose: tuple[float, ...] | None  # camera optical frame in the flange frame (camera arm only)


@dataclass(frozen=True)
class Rig:
    robot_type: str
    topics: dict[str, str]
    arms: dict[str, ArmRig]
    frame_u_below: float
    joint_position_scale: float
    joint_limit_tolerance: float
    fps: int
    time_source: str
    image_tolerance_ns: int
    min_duration_s: float
    max_gap_ns: int  # a stream silent for longer is masked over the gap, not interpolated across it
    task: str
    licence: str
    source_file: str

    def topic(self, role: str) -> str | None:
        return self.topics.get(role) or None


SHIPPED_RIG = Path(__file__).with_name("settings.toml")


def _pose(value: Any, where: str) -> tuple[float, ...]:
    return unit_quaternion_pose(value, where, RigError)


def default_rig_text() -> str:
    return SHIPPED_RIG.read_text()


def load_rig(path: str | Path | None = None) -> Rig:
    """The default rig, with the file at `path` (if any) merged over it (`core.settings`)."""
    data, source = load_settings(SHIPPED_RIG, path, ranges=RANGES, error=RigError, what="rig file")
    try:
        return _parse(data, source)
    except KeyError as exc:
        raise RigError(f"rig {source}: missing key {exc}") from exc


def _parse(data: dict, source: str) -> Rig:
    topics = {str(k): str(v) for k, v in data["topics"].items()}
    missing = [r for r in REQUIRED_ROLES if not topics.get(r)]
    if missing:
        raise RigError(f"rig {source}: [topics] needs a topic for {', '.join(missing)}")
    unknown = sorted(set(topics) - set(REQUIRED_ROLES) - set(OPTIONAL_ROLES))
    if unknown:
        raise RigError(f"rig {source}: unknown topic roles {unknown}")
    arms = {}
    for name in ARMS:
        arm = data["arms"][name]
        kin = arm["kinematics"]
        if kin not in KINEMATIC_VARIANTS:
            raise RigError(f"rig {source}: arms.{name}.kinematics = {kin!r}; choose one of {KINEMATIC_VARIANTS}")
        opening = float(arm.get("gripper_full_opening", 0.07))
        arms[name] = ArmRig(
            name=name,
            kinematics=kin,
            base_pose=_pose(arm.get("base_pose", IDENTITY_POSE), f"rig {source}: arms.{name}.base_pose"),
            tool_pose=_pose(arm.get("tool_pose", IDENTITY_POSE), f"rig {source}: arms.{name}.tool_pose"),
            gripper_full_opening=opening,
            camera_pose=_pose(arm["camera_pose"], f"rig {source}: arms.{name}.camera_pose")
            if "camera_pose" in arm
            else None,
        )
    if arms["camera"].camera_pose is None:
        raise RigError(f"rig {source}: arms.camera.camera_pose is required")
    sync = data["sync"]
    if sync["time_source"] not in ("header", "log"):
        raise RigError(f"rig {source}: sync.time_source must be 'header' or 'log'")
    fps = int(sync["fps"])
    return Rig(
        robot_type=str(data.get("robot_type", "amp")),
        topics=topics,
        arms=arms,
        frame_u_below=float(data["frame_u"]["below_camera_arm_base"]),
        joint_position_scale=float(data["joints"]["position_scale"]),
        joint_limit_tolerance=float(data["joints"]["limit_tolerance"]),
        fps=fps,
        time_source=sync["time_source"],
        image_tolerance_ns=int(float(sync["image_tolerance_ms"]) * 1e6),
        min_duration_s=float(sync["min_duration_s"]),
        max_gap_ns=int(float(sync["max_gap_s"]) * 1e9),
        task=str(data.get("episode", {}).get("task", "")),
        licence=str(data.get("episode", {}).get("licence", "")),
        source_file=source,
    )
