"""What a shard holds, as LeRobot v3.0 names it: the feature table, its sizes and file names.

Every module of the export package reads these; none of them is computed (ARCHITECTURE.md §5).
"""

from typing import Any, Final

import schemas
from transforms.window import WindowSpec

CODEBASE_VERSION: Final = "v3.0"
CHUNKS_SIZE: Final = 1000  # files per chunk folder
DATA_FILE_SIZE_MB: Final = 100
VIDEO_FILE_SIZE_MB: Final = 200  # --concat-videos: a camera's file rolls over past this size
DATA_PATH: Final = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH: Final = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
# `--format v2.1` (export/legacy.py): LeRobot v2.1's per-episode files, what openpi and GR00T read
V21: Final = "v2.1"
FORMATS: Final = (CODEBASE_VERSION, V21)
V21_DATA_PATH: Final = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
V21_VIDEO_PATH: Final = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
WINDOW = WindowSpec()  # history −48, −32, −16, 0 and a 50-step action chunk (ARCHITECTURE.md §4)
ACTIVESCALE_STATS: Final = "activescale_stats.json"  # under meta/: what LeRobot's stats.json has no place for
WINDOW_STATS_FILE: Final = "activescale_window_stats.parquet"  # a piece's, and under a shard's meta/, its own


def feature(dtype: str, shape: tuple[int, ...], names: list[str] | None) -> dict[str, Any]:
    """One entry of info.json's `features`."""
    return {"dtype": dtype, "shape": list(shape), "names": names}


_EXPORTED = schemas.EXPORT_FEATURES
STATE, STATE_VALID = _EXPORTED["state"], _EXPORTED["state_mask"]
ACTION, ACTION_VALID = _EXPORTED["action"], _EXPORTED["action_mask"]
CAMERA_POSE, CAMERA_POSE_VALID = _EXPORTED["camera_pose"], _EXPORTED["camera_pose_valid"]
_POSE23, _POSE9 = list(schemas.STATE_NAMES), list(schemas.CAMERA_POSE_NAMES)
# exported feature -> (frame-table column, LeRobot feature entry); masks are bool under `valid.` (schemas)
VECTOR_FEATURES: Final = {
    _EXPORTED[column]: (column, feature(dtype, shape, names))
    for column, dtype, shape, names in (
        ("state", "float32", (schemas.STATE_DIM,), _POSE23),
        ("state_mask", "bool", (schemas.STATE_DIM,), _POSE23),
        ("action", "float32", (schemas.STATE_DIM,), _POSE23),
        ("action_mask", "bool", (schemas.STATE_DIM,), _POSE23),
        ("camera_pose", "float32", (schemas.CAMERA_POSE_DIM,), _POSE9),
        ("camera_pose_valid", "bool", (1,), None),
        ("base_velocity", "float32", (2,), list(schemas.BASE_VELOCITY_NAMES)),
        ("base_velocity_valid", "bool", (1,), None),
        ("subtask_index", "int64", (1,), None),
    )
}
STAT_MASKS: Final = dict(schemas.EXPORT_VALIDITY)  # what masks which feature in the statistics
DICTIONARY_COLUMNS: Final = ["episode_index", "task_index", "subtask_index", *STAT_MASKS.values()]
DEFAULT_FEATURES: Final = {
    "timestamp": feature("float32", (1,), None),
    "frame_index": feature("int64", (1,), None),
    "episode_index": feature("int64", (1,), None),
    "index": feature("int64", (1,), None),
    "task_index": feature("int64", (1,), None),
}


def vector_width(entry: dict[str, Any]) -> int | None:
    """The width of a vector feature's [N, D] values, None for a scalar one (shape [1])."""
    return None if entry["shape"] == [1] else int(entry["shape"][0])
