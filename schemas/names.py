"""Names other tools read: LeRobot feature keys and the file names of a workspace and an export.

Spelled once here so that a stage never writes "observation.images." or "selections/…" itself.
"""

from typing import Final

from schemas.layout import EXPORT_FEATURES

IMAGE_PREFIX: Final = "observation.images."  # LeRobot's prefix of a camera feature
STATE_KEY: Final = EXPORT_FEATURES["state"]
ACTION_KEY: Final = EXPORT_FEATURES["action"]


def image_key(role: str) -> str:
    """The LeRobot feature of a camera role: `front` -> `observation.images.front`."""
    return f"{IMAGE_PREFIX}{role}"


def image_role(key: str) -> str | None:
    """The camera role of a LeRobot image feature, or None for any other key (and `…_is_pad`)."""
    if not key.startswith(IMAGE_PREFIX) or key.endswith("_is_pad"):
        return None
    return key.removeprefix(IMAGE_PREFIX)


# -- workspace files (ARCHITECTURE.md §3) -----------------------------------------------------------
SELECTIONS_DIR: Final = "selections"


def selection_file(name: str) -> str:
    """Workspace-relative path of a curated selection: `selections/<name>.parquet` (schemas.SELECTION)."""
    return f"{SELECTIONS_DIR}/{name}.parquet"


# -- export files (ARCHITECTURE.md §5) --------------------------------------------------------------
MIXTURE_FILE: Final = "mixture.json"  # an export's manifest, beside its shards
SHARD_RECORD: Final = "meta/activescale_shard.json"  # in a shard, beside LeRobot's meta: the shard is ours
