"""EgoVerse ingest settings: the shipped `settings.toml`, with a user file merged over it."""

from dataclasses import dataclass
from pathlib import Path

from core.settings import Range, check_choice, load_settings
from core.video import CODECS
from ingest.egoverse.errors import EgoverseConfigError


@dataclass(frozen=True)
class EgoverseConfig:
    licence: str
    reference_frame: str
    hand_pose: str  # "wrist" | "palm"
    annotation_end: str  # "exclusive" | "inclusive"
    annotation_end_by_vendor: dict  # embodiment vendor prefix -> "exclusive" | "inclusive"
    sentinel_threshold: float
    codec: str
    source_file: str


SHIPPED_CONFIG = Path(__file__).with_name("settings.toml")
# The range of every numeric key (`core.settings.check_ranges`); settings.toml states the same.
# A threshold near real pose values (metres, quaternion parts) would mask every pose and still call the
# episode ingested.
RANGES = {"sentinel_threshold": Range(100.0, 1e30)}


def default_config_text() -> str:
    return SHIPPED_CONFIG.read_text()


def load_config(path: str | Path | None = None) -> EgoverseConfig:
    """The shipped settings, with the file at `path` (if any) merged over them (`core.settings`)."""
    data, source = load_settings(
        SHIPPED_CONFIG,
        path,
        open_tables=("annotation_end_by_vendor",),
        ranges=RANGES,
        error=EgoverseConfigError,
        what="config file",
    )
    choices = {"hand_pose": ("wrist", "palm"), "annotation_end": ("exclusive", "inclusive"), "codec": tuple(CODECS)}
    for key, allowed in choices.items():
        check_choice(data.get(key), allowed, f"{source}: {key}", EgoverseConfigError)
    by_vendor = data.get("annotation_end_by_vendor", {})
    for vendor, rule in by_vendor.items():
        check_choice(
            rule, choices["annotation_end"], f"{source}: annotation_end_by_vendor.{vendor}", EgoverseConfigError
        )
    try:
        return EgoverseConfig(
            licence=str(data["licence"]),
            reference_frame=str(data["reference_frame"]),
            hand_pose=data["hand_pose"],
            annotation_end=data["annotation_end"],
            annotation_end_by_vendor={str(k).lower(): v for k, v in by_vendor.items()},
            sentinel_threshold=float(data["sentinel_threshold"]),
            codec=data["codec"],
            source_file=source,
        )
    except KeyError as exc:
        raise EgoverseConfigError(f"config {source}: missing key {exc}") from exc
