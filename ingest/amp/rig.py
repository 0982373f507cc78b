"""The AMP rig file: what the bags cannot say (topics per role, kinematics, mounting poses, units).

A TOML file; the shipped `default_rig.toml` documents every key. A user rig is merged over the
default, so it only needs the keys it changes.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.settings import load_settings, unit_quaternion_pose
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
    task: str
    licence: str
    source_file: str

    def topic(self, role: str) -> str | None:
        return self.topics.get(role) or None


SHIPPED_RIG = Path(__file__).with_name("default_rig.toml")


def _pose(value: Any, where: str) -> tuple[float, ...]:
    return unit_quaternion_pose(value, where, RigError)


def default_rig_text() -> str:
    return SHIPPED_RIG.read_text()


def load_rig(path: str | Path | None = None) -> Rig:
    """The default rig, with the file at `path` (if any) merged over it (`core.settings`)."""
    data, source = load_settings(SHIPPED_RIG, path, error=RigError, what="rig file")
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
        if not opening > 0:
            raise RigError(f"rig {source}: arms.{name}.gripper_full_opening must be > 0")
        arms[name] = ArmRig(
            name=name,
            kinematics=kin,
            base_pose=_pose(arm.get("base_pose", IDENTITY_POSE), f"arms.{name}.base_pose"),
            tool_pose=_pose(arm.get("tool_pose", IDENTITY_POSE), f"arms.{name}.tool_pose"),
            gripper_full_opening=opening,
            camera_pose=_pose(arm["camera_pose"], f"arms.{name}.camera_pose") if "camera_pose" in arm else None,
        )
    if arms["camera"].camera_pose is None:
        raise RigError(f"rig {source}: arms.camera.camera_pose is required")
    sync = data["sync"]
    if sync["time_source"] not in ("header", "log"):
        raise RigError(f"rig {source}: sync.time_source must be 'header' or 'log'")
    fps = int(sync["fps"])
    if fps <= 0:
        raise RigError(f"rig {source}: sync.fps must be a positive integer")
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
        task=str(data.get("episode", {}).get("task", "")),
        licence=str(data.get("episode", {}).get("licence", "")),
        source_file=source,
    )
