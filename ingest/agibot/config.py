"""AgiBot ingest settings: the shipped `default_agibot.toml`, with a user file merged over it."""

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

import schemas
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


def default_config_text() -> str:
    return resources.files("ingest.agibot").joinpath("default_agibot.toml").read_text()


def _merge(base: dict, override: dict) -> dict:
    out = dict(base)
    for key, value in override.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _pose(value: Any, where: str) -> tuple[float, ...]:
    pose = np.asarray(value, dtype=np.float64)
    if pose.shape != (7,) or not np.all(np.isfinite(pose)) or abs(np.linalg.norm(pose[3:]) - 1) > 1e-3:
        raise AgibotConfigError(f"{where} must be [x, y, z, qx, qy, qz, qw] with a unit quaternion, got {value!r}")
    return tuple(float(v) for v in pose)


def load_config(path: str | Path | None = None) -> AgibotConfig:
    data = tomllib.loads(default_config_text())
    source = "default"
    if path is not None:
        try:
            data = _merge(data, tomllib.loads(Path(path).read_text()))
        except FileNotFoundError as exc:
            raise AgibotConfigError(f"config file not found: {path}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise AgibotConfigError(f"config file {path} is not valid TOML: {exc}") from exc
        source = str(path)
    try:
        cameras = {str(k): str(v) for k, v in data["cameras"].items()}
        unknown = set(cameras) - set(schemas.CAMERA_ROLES)
        if unknown or "front" not in cameras:
            raise AgibotConfigError(f"{source}: [cameras] needs 'front' and only roles {schemas.CAMERA_ROLES}, got {sorted(cameras)}")
        full = float(data["gripper"]["full_opening_mm"])
        if not full > 0:
            raise AgibotConfigError(f"{source}: gripper.full_opening_mm must be > 0")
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
        )
    except KeyError as exc:
        raise AgibotConfigError(f"config {source}: missing key {exc}") from exc
