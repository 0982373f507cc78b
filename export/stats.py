"""The statistics an export writes: per shard (LeRobot's stats.json and meta/episodes' stats/*), and
per source over the training windows (mixture.json's normalization, what the trainer normalizes with).

Shard statistics are streamed episode by episode (exact moments, sketched quantiles: bounded memory);
window statistics are mergeable sketches, a piece's, then a shard's, then a source's.
"""

from collections.abc import Mapping
from typing import Any

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

import export.features as features  # features.WINDOW read at call time: a benchmark may set another
import schemas
from export.features import ACTION, ACTION_VALID, CAMERA_POSE, CAMERA_POSE_VALID, STAT_MASKS, STATE, STATE_VALID
from schemas.manifest import SourceNormalization
from transforms.sketch import StreamingStats, method_note
from transforms.window import chunk_weights, gather_windows

Arrays = dict[str, NDArray[Any]]


def window_arrays(cols: Mapping[str, NDArray[Any]], human: bool) -> Arrays:
    """The values of the episode's training windows (every frame a window start), as rows with
    masks and integer weights, for the per-source normalization statistics.

    Human windows are re-anchored, so every window's values differ: one row per window position.
    Robot windows only repeat frames (fixed robot frames), so each frame is one row weighted by how
    many windows hold it (`chunk_weights`) — the same statistics, exactly, without the K× copy.
    """
    window = features.WINDOW
    state, state_mask = cols[STATE].astype(np.float64), cols[STATE_VALID].astype(bool)
    action, action_mask = cols[ACTION].astype(np.float64), cols[ACTION_VALID].astype(bool)
    n = len(state)
    if not human:
        return {
            "state": state,
            "state_mask": state_mask,
            "state_weight": np.ones(n, np.int64),
            "action": action,
            "action_mask": action_mask,
            "action_weight": chunk_weights(n, window),
        }
    w = gather_windows(
        state, state_mask, action, action_mask, cols[CAMERA_POSE], cols[CAMERA_POSE_VALID], window, reanchor=True
    )
    return {  # no weights: every row counts once (and the quantiles take numpy's O(n) selection path)
        "state": w.state,
        "state_mask": w.state_mask,
        "action": w.action.reshape(-1, schemas.STATE_DIM),
        "action_mask": w.action_mask.reshape(-1, schemas.STATE_DIM),
    }


def add_windows(state: StreamingStats, action: StreamingStats, arrays: Arrays) -> None:
    """Add `window_arrays` output to the accumulators."""
    state.add(arrays["state"], arrays["state_mask"], arrays.get("state_weight"))
    action.add(arrays["action"], arrays["action_mask"], arrays.get("action_weight"))


def stream(accumulators: dict[str, StreamingStats], key: str, values: NDArray[Any], valid: NDArray[Any] | None) -> None:
    """Add one episode's column to the shard's accumulator of it (a row mask masks every dimension)."""
    v = np.asarray(values)
    v = v.reshape(len(v), -1)
    acc = accumulators.setdefault(key, StreamingStats(v.shape[1]))
    if valid is not None:
        valid = np.asarray(valid, dtype=bool).reshape(len(v), -1)
        if valid.shape[1] != v.shape[1]:
            valid = np.repeat(valid[:, :1], v.shape[1], axis=1)
    acc.add(v, valid)


def episodes_schema(row: dict[str, Any], features: dict[str, dict[str, Any]]) -> pa.Schema:
    """meta/episodes' columns with the types LeRobot's own writer gives them (stats as float lists,
    image stats nested (3, 1, 1), counts as int64 lists), whatever Python values a column holds."""
    fields = []
    for name, value in row.items():
        if name.startswith("stats/"):
            _, key, stat = name.split("/")
            if stat == "count":
                kind = pa.list_(pa.int64())
            elif features[key]["dtype"] in ("video", "image"):
                kind = pa.list_(pa.list_(pa.list_(pa.float64())))
            else:
                kind = pa.list_(pa.float64())
        elif name == "tasks":
            kind = pa.list_(pa.string())
        else:
            kind = pa.float64() if isinstance(value, float) else pa.int64()
        fields.append(pa.field(name, kind))
    return pa.schema(fields)


def stats_notes(frames: int, valid_counts: dict[str, list[int]], method: str) -> dict[str, Any]:
    """meta/activescale_stats.json: the per-dimension valid counts LeRobot's (1,)-shaped `count` cannot
    hold, and how the statistics beside it were computed."""
    return {
        "format": "activescale-stats/2",
        "frames": frames,
        "valid_count": valid_counts,
        "masks": {key: STAT_MASKS[key] for key in valid_counts},
        "method": "over the shard, streamed episode by episode: masked values excluded from min, max, mean, std "
        "and the quantiles; count = frames, as LeRobot defines it. Per episode (meta/episodes) exact",
        "quantile_method": method_note(method),
        "episode_stats": "meta/episodes stats/* columns are the same per episode; a dimension with no valid value "
        "in an episode carries the shard's statistics of that dimension there, so LeRobot's "
        "frame-weighted merge is not pulled toward a placeholder",
    }


def normalization(
    window_stats: list[tuple[str, StreamingStats, StreamingStats]],
) -> dict[str, SourceNormalization]:
    """Per-source state and action statistics over training windows (human: re-anchored), masked
    values excluded, exact over every window of every shard of the source (merged, not averaged);
    `window_stats`: (source, state, action) per shard."""
    out: dict[str, SourceNormalization] = {}
    for source in sorted({s for s, _, _ in window_stats}):
        state, action = StreamingStats(schemas.STATE_DIM), StreamingStats(schemas.STATE_DIM)
        for shard_source, shard_state, shard_action in window_stats:
            if shard_source == source:
                state.merge(shard_state)
                action.merge(shard_action)
        out[source] = {
            "state": state.result(),
            "action": action.result(),
            "method": method_note("tdigest" if "tdigest" in (state.method(), action.method()) else "exact"),
        }
    return out
