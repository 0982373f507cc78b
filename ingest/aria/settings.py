"""Aria ingest settings: the shipped `settings.toml`, with a user file merged over it."""

from dataclasses import dataclass
from pathlib import Path

from core.settings import Range, check_choice, load_settings
from core.video import CODECS
from ingest.aria.errors import AriaConfigError


@dataclass(frozen=True)
class AriaConfig:
    licence: str
    reference_frame: str
    codec: str
    rgb_stream: str
    camera_calibration: str  # "factory" | "online"
    fov: str  # "pinhole_focal" | "fisheye_edges"
    missing_trajectory: str  # "mask" | "fail"
    min_hand_confidence: float
    trajectory_max_gap_s: float
    hand_max_gap_s: float
    task_file: str
    task_from_folder: bool
    trajectory_file: str
    online_calibration_file: str
    hand_tracking_files: tuple[str, ...]
    source_file: str


SHIPPED_CONFIG = Path(__file__).with_name("settings.toml")
# The range of every numeric key (`core.settings.check_ranges`); settings.toml states the same.
RANGES = {
    "min_hand_confidence": Range(0.0, 1.0),
    "trajectory_max_gap_s": Range(0.001, 10.0, "s"),
    "hand_max_gap_s": Range(0.001, 10.0, "s"),
}
CHOICES = {
    "codec": tuple(CODECS),
    "camera_calibration": ("factory", "online"),
    "fov": ("pinhole_focal", "fisheye_edges"),
    "missing_trajectory": ("mask", "fail"),
}


def default_config_text() -> str:
    return SHIPPED_CONFIG.read_text()


def _file_name(value: object, key: str, source: str, empty_ok: bool = False) -> str:
    """A plain file name (no folder part): MPS outputs are searched by name under the recording folder."""
    text = str(value)
    if (not text and not empty_ok) or "/" in text or "\\" in text or "\x00" in text or text in (".", ".."):
        raise AriaConfigError(f"{source}: {key} must be a plain file name (no folder, no '..'), got {text!r}")
    return text


def load_config(path: str | Path | None = None) -> AriaConfig:
    """The shipped settings, with the file at `path` (if any) merged over them (`core.settings`)."""
    data, source = load_settings(SHIPPED_CONFIG, path, ranges=RANGES, error=AriaConfigError, what="config file")
    for key, allowed in CHOICES.items():
        check_choice(data.get(key), allowed, f"{source}: {key}", AriaConfigError)
    files = data["files"]
    hands = files["hand_tracking"]
    if not isinstance(hands, list) or not hands:
        raise AriaConfigError(f"{source}: files.hand_tracking must be a list of file names, got {hands!r}")
    return AriaConfig(
        licence=str(data["licence"]),
        reference_frame=str(data["reference_frame"]),
        codec=data["codec"],
        rgb_stream=str(data["rgb_stream"]),
        camera_calibration=data["camera_calibration"],
        fov=data["fov"],
        missing_trajectory=data["missing_trajectory"],
        min_hand_confidence=float(data["min_hand_confidence"]),
        trajectory_max_gap_s=float(data["trajectory_max_gap_s"]),
        hand_max_gap_s=float(data["hand_max_gap_s"]),
        task_file=_file_name(data["task_file"], "task_file", source, empty_ok=True),
        task_from_folder=bool(data["task_from_folder"]),
        trajectory_file=_file_name(files["trajectory"], "files.trajectory", source),
        online_calibration_file=_file_name(files["online_calibration"], "files.online_calibration", source),
        hand_tracking_files=tuple(_file_name(h, "files.hand_tracking", source) for h in hands),
        source_file=source,
    )
