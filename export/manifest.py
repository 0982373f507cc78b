"""`mixture.json`: the export's manifest (schemas.manifest.Manifest), built from its shards and written
once every shard is whole, with its digest in the folder's marker (what `--check` compares it to)."""

import hashlib

import export.features as features  # features.WINDOW read at call time: a benchmark may set another
import schemas
from core import __version__
from core.storage import Storage
from export.ownership import write_marker
from export.stats import normalization
from schemas.manifest import MIXTURE_FORMAT, Manifest, ShardEntry, WindowRecord, manifest_text
from schemas.names import MIXTURE_FILE, image_key
from transforms.balance import mixture_weights
from transforms.sketch import StreamingStats


def window_record() -> WindowRecord:
    window = features.WINDOW
    return {
        "history_offsets": list(window.history_offsets),
        "history_camera": image_key("front"),
        "chunk_length": window.chunk_length,
        "reanchor_groups": ["human"],  # poses re-expressed in the anchor camera frame per window
        "anchor": "earliest history frame inside the episode with a valid camera pose",
    }


def build_manifest(
    shards: list[ShardEntry],
    window_stats: list[tuple[str, StreamingStats, StreamingStats]],
    catalog_version: int | None = None,
) -> Manifest:
    """The manifest of `shards` (in plan order; each gets its `weight` here), with the per-source
    normalization merged from `window_stats` ((source, state, action) per shard) and the version of
    the workspace catalog the export read."""
    for shard, weight in zip(shards, mixture_weights(shards)):
        shard["weight"] = float(weight)
    groups = sorted({s["group"] for s in shards})
    return {
        "format": MIXTURE_FORMAT,
        "exporter": f"activescale {__version__}",
        "window": window_record(),
        "vector_layout": {
            "state_names": list(schemas.STATE_NAMES),
            "camera_pose_names": list(schemas.CAMERA_POSE_NAMES),
            "base_velocity_names": list(schemas.BASE_VELOCITY_NAMES),
        },
        "group_weights": {g: 1.0 / len(groups) for g in groups},
        "normalization": normalization(window_stats),
        "shards": shards,
        "catalog_version": catalog_version,
    }


def write_manifest(store: Storage, manifest: Manifest) -> None:
    """`mixture.json`, then the marker holding its digest."""
    text = manifest_text(manifest)
    store.write_text(text, MIXTURE_FILE)
    write_marker(store, hashlib.sha256(text.encode()).hexdigest())
