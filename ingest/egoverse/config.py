"""EgoVerse ingest settings: the shipped `default_egoverse.toml`, with a user file merged over it."""

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from core.video import CODECS
from ingest.egoverse.errors import EgoverseConfigError


@dataclass(frozen=True)
class EgoverseConfig:
    licence: str
    reference_frame: str
    hand_pose: str  # "wrist" | "palm"
    annotation_end: str  # "exclusive" | "inclusive"
    sentinel_threshold: float
    codec: str
    source_file: str


def default_config_text() -> str:
    return resources.files("ingest.egoverse").joinpath("default_egoverse.toml").read_text()


def load_config(path: str | Path | None = None) -> EgoverseConfig:
    data = tomllib.loads(default_config_text())
    source = "default"
    if path is not None:
        try:
            data.update(tomllib.loads(Path(path).read_text()))
        except FileNotFoundError as exc:
            raise EgoverseConfigError(f"config file not found: {path}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise EgoverseConfigError(f"config file {path} is not valid TOML: {exc}") from exc
        source = str(path)
    choices = {"hand_pose": ("wrist", "palm"), "annotation_end": ("exclusive", "inclusive"), "codec": tuple(CODECS)}
    for key, allowed in choices.items():
        if data.get(key) not in allowed:
            raise EgoverseConfigError(f"{source}: {key} must be one of {allowed}, got {data.get(key)!r}")
    try:
        return EgoverseConfig(
            licence=str(data["licence"]),
            reference_frame=str(data["reference_frame"]),
            hand_pose=data["hand_pose"],
            annotation_end=data["annotation_end"],
            sentinel_threshold=float(data["sentinel_threshold"]),
            codec=data["codec"],
            source_file=source,
        )
    except KeyError as exc:
        raise EgoverseConfigError(f"config {source}: missing key {exc}") from exc
