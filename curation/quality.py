"""Quality figures of a catalog episode read back from its frame table (`transforms.quality` computes them)."""

from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from core.errors import ActivescaleError
from schemas.arrow import list_rows
from transforms.quality import episode_quality, window_frames  # noqa: F401 (window_frames re-exported for curation)
from transforms.window import WindowSpec


class CurationInputError(ActivescaleError, FileNotFoundError):
    """A frame table the catalog names that cannot be read."""


FRAME_COLUMNS = ("state_mask", "action_mask", "camera_pose", "camera_pose_valid")


def quality_from_frames(
    frames_path: str | Path, episode: dict[str, Any], spec: WindowSpec = WindowSpec()
) -> dict[str, Any]:
    """`episode_quality` of a catalog row, read back from its frame table (vectors only)."""
    try:
        table = pq.read_table(frames_path, columns=list(FRAME_COLUMNS))
    except (OSError, pa.ArrowException) as exc:
        raise CurationInputError(
            f"{frames_path}: cannot read the frame table of {episode['episode_id']}: {exc}"
        ) from exc
    return episode_quality(
        embodiment=episode["embodiment"],
        state_mask=list_rows(table.column("state_mask")),
        action_mask=list_rows(table.column("action_mask")),
        camera_pose=list_rows(table.column("camera_pose")),
        camera_pose_valid=table.column("camera_pose_valid").to_numpy(zero_copy_only=False),
        task=episode.get("task"),
        subtasks=episode.get("subtasks"),
        spec=spec,
    )
