"""AgiBot ingest settings: the shipped `settings.toml`, with a user file merged over it."""

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import schemas
from core.settings import Range, check_choice, load_settings, unit_quaternion_pose
from ingest.agibot.errors import AgibotConfigError


@dataclass(frozen=True)
class AgibotConfig:
    robot_type: str
    fps: int
    licence: str
    reference_frame: str
    cameras: dict[str, str]  # role -> videos/<stem>.mp4
    intrinsics: dict[str, str]  # role -> <prefix>_intrinsic_params.json
    gripper_full_opening_mm: float
    left_tool_pose: tuple[float, ...]
    right_tool_pose: tuple[float, ...]
    head_camera_pose: tuple[float, ...]
    source_file: str
    a2d_state_open_at: str = "zero"  # A2D layout: which end of state/<side>_effector/position is open


SHIPPED_CONFIG = Path(__file__).with_name("settings.toml")
# gripper.a2d_state_open_at: "zero" = a reading of 0 mm is open, full_opening_mm closed; "full" = the reverse
A2D_OPEN_AT = ("zero", "full")
# The range of every numeric key (`core.settings.check_ranges`); settings.toml states the same.
RANGES = {
    "fps": Range(1, 1000, "Hz"),
    "gripper.full_opening_mm": Range(1.0, 1000.0, "mm"),  # inf would make every gripper 0.0, "valid"
    "tool.*_pose": Range(-10.0, 10.0, "m"),
    "head_camera.camera_pose": Range(-10.0, 10.0, "m"),
}


def default_config_text() -> str:
    return SHIPPED_CONFIG.read_text()


def _pose(value: Any, where: str) -> tuple[float, ...]:
    return unit_quaternion_pose(value, where, AgibotConfigError)


def load_config(path: str | Path | None = None) -> AgibotConfig:
    """The shipped settings, with the file at `path` (if any) merged over them (`core.settings`)."""
    data, source = load_settings(SHIPPED_CONFIG, path, ranges=RANGES, error=AgibotConfigError, what="config file")
    try:
        cameras = {str(k): str(v) for k, v in data["cameras"].items()}
        unknown = set(cameras) - set(schemas.CAMERA_ROLES)
        if unknown or "front" not in cameras:
            raise AgibotConfigError(
                f"{source}: [cameras] needs 'front' and only roles {schemas.CAMERA_ROLES}, got {sorted(cameras)}"
            )
        full = float(data["gripper"]["full_opening_mm"])
        open_at = data["gripper"]["a2d_state_open_at"]
        check_choice(open_at, A2D_OPEN_AT, f"{source}: gripper.a2d_state_open_at", AgibotConfigError)
        return AgibotConfig(
            robot_type=str(data["robot_type"]),
            fps=int(data["fps"]),
            licence=str(data["licence"]),
            reference_frame=str(data["reference_frame"]),
            cameras=cameras,
            intrinsics={str(k): str(v) for k, v in data.get("intrinsics", {}).items()},
            gripper_full_opening_mm=full,
            left_tool_pose=_pose(data["tool"]["left_pose"], f"{source}: tool.left_pose"),
            right_tool_pose=_pose(data["tool"]["right_pose"], f"{source}: tool.right_pose"),
            head_camera_pose=_pose(data["head_camera"]["camera_pose"], f"{source}: head_camera.camera_pose"),
            source_file=source,
            a2d_state_open_at=open_at,
        )
    except KeyError as exc:
        raise AgibotConfigError(f"config {source}: missing key {exc}") from exc
