"""The mixture manifest (`mixture.json`) and the shard record (`meta/activescale_shard.json`) as types.

Export writes both (ARCHITECTURE.md §5); the trainer, the viewer and `export --check` read them. Each
has one reader here, raising `ManifestError` with a message that names the file and the problem, and
the manifest one writer (`manifest_text`), so what is written and what is read are the same keys.

TypedDicts, not dataclasses: the files are JSON objects, and a reader that passes one on as it is
(a trainer checkpoint keeps the window spec) needs no conversion; key order is that of the classes.
"""

import json
from pathlib import Path
from typing import Any, Final, NotRequired, TypedDict, cast

import numpy as np

MIXTURE_FORMAT: Final = "activescale-mixture/1"
SHARD_RECORD_FORMAT: Final = "activescale-shard/2"


class ManifestError(ValueError):
    """A manifest or shard record that cannot be read; the message names the file and the problem."""


class WindowRecord(TypedDict):
    """The training window the export's statistics were computed over (transforms.window.WindowSpec)."""

    history_offsets: list[int]  # frames before t of the history camera's frames, 0 = t
    history_camera: NotRequired[str]  # the LeRobot feature the history is taken from
    chunk_length: int  # action steps from t
    reanchor_groups: NotRequired[list[str]]  # groups whose poses are re-expressed in the anchor camera
    anchor: NotRequired[str]  # which history frame is the anchor, in words


class VectorLayout(TypedDict):
    """The names of the dimensions of the exported vectors (schemas.layout)."""

    state_names: list[str]
    camera_pose_names: list[str]
    base_velocity_names: list[str]


class SourceNormalization(TypedDict):
    """One source's state and action statistics over its training windows (transforms.sketch results)."""

    state: dict[str, Any]  # min, max, mean, std, count, q01 … per dimension
    action: dict[str, Any]
    method: dict[str, Any]  # transforms.sketch.method_note: how the quantiles were computed


class ShardEntry(TypedDict):
    """One shard of the mixture: a LeRobot v3.0 dataset folder beside the manifest."""

    name: str
    path: str  # relative to the manifest's folder
    source: str
    group: str  # human | robot
    robot_type: str | None
    embodiment_tag: NotRequired[str]  # Isaac GR00T's (export/groot.py), "new_embodiment" unless known
    episodes: int
    frames: int
    fps: int
    cameras: list[str]  # LeRobot image features (schemas.names.image_key)
    episode_ids: list[str]  # the workspace episode of each episode_index
    clips: list[list[int]]  # [start, end) source frames of each episode
    clip_frames: NotRequired[list[int]]  # rows of each episode in the shard (its clip at the shard's fps)
    clip_priority: NotRequired[list[float | None]]  # curate's priority per clip (exports of a selection)
    weight: NotRequired[float]  # the shard's share of its group (transforms.balance.mixture_weights)


class Manifest(TypedDict):
    format: str  # MIXTURE_FORMAT
    exporter: str  # "activescale <version>"
    window: WindowRecord
    vector_layout: VectorLayout
    group_weights: dict[str, float]  # human : robot
    normalization: dict[str, SourceNormalization]  # per source
    shards: list[ShardEntry]
    catalog_version: NotRequired[int | None]  # the workspace catalog's version read (`--catalog-version`)


class FileDigest(TypedDict):
    bytes: int
    sha256: str


class ShardRecord(TypedDict):
    """What export records in each shard: what it was made from, its manifest entry, and digests."""

    format: str  # SHARD_RECORD_FORMAT
    signature: str  # sha256 of the shard's inputs and options (a rerun keeps a shard with the same)
    shard: ShardEntry  # its manifest entry, weight and priorities aside
    episode_sha256: list[str]  # per episode: its rows and task text as written
    files: dict[str, FileDigest]  # every file of the shard but the record


def manifest_text(manifest: Manifest) -> str:
    """The one way `mixture.json` is written (its digest is recorded, so the bytes matter)."""
    return json.dumps(manifest, indent=2)


def read_manifest(path: Path) -> Manifest:
    """`mixture.json` at `path`, checked (`manifest_problem`); ManifestError otherwise."""
    try:
        text = Path(path).read_text()
    except FileNotFoundError as exc:
        raise ManifestError(f"{path}: no mixture manifest (write one with `activescale export lerobot`)") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ManifestError(f"{path}: not readable ({exc})") from exc
    return parse_manifest(text, str(path))


def parse_manifest(text: str, where: str) -> Manifest:
    """A manifest from its text; `where` names it in the errors."""
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise ManifestError(f"{where}: not valid JSON ({exc})") from exc
    if not isinstance(data, dict) or data.get("format") != MIXTURE_FORMAT:
        found = data.get("format") if isinstance(data, dict) else None
        raise ManifestError(f"{where}: format {found!r}, expected {MIXTURE_FORMAT!r}")
    problem = manifest_problem(data)
    if problem:
        raise ManifestError(f"{where}: {problem}")
    return cast(Manifest, data)


_SHARD_FIELDS: dict[str, type | tuple[type, ...]] = {
    "name": str,
    "path": str,
    "source": str,
    "group": str,
    "frames": int,
    "fps": (int, float),
}


def _number(value: Any, kind: type | tuple[type, ...] = (int, float)) -> bool:
    return isinstance(value, kind) and not isinstance(value, bool) and bool(np.isfinite(cast(float, value)))


def manifest_problem(manifest: dict[str, Any]) -> str | None:
    """What keeps a manifest from being read (the first problem), or None: the window spec, and each
    shard's fields the readers use, with their types."""
    window = manifest.get("window")
    if not isinstance(window, dict):
        return "has no window spec"
    offsets = window.get("history_offsets")
    if not isinstance(offsets, list) or not offsets or not all(_number(k, int) for k in offsets):
        return "window.history_offsets is not a list of frame offsets"
    if not _number(window.get("chunk_length"), int) or window["chunk_length"] < 1:
        return "window.chunk_length is not a positive frame count"
    shards = manifest.get("shards")
    if not isinstance(shards, list) or not all(isinstance(s, dict) for s in shards):
        return "shards is not a list of shard entries"
    for k, shard in enumerate(shards):
        problem = _shard_problem(k, shard)
        if problem:
            return problem
    return None


def _shard_problem(k: int, shard: dict[str, Any]) -> str | None:
    for key, kind in _SHARD_FIELDS.items():
        value: Any = shard.get(key)
        if kind is str:
            ok = isinstance(value, str) and bool(value)
        else:
            ok = _number(value, kind) and value >= (1e-9 if key == "fps" else 0)
        if not ok:
            return f"shards[{k}].{key} is missing or not a {'name' if kind is str else 'number'}"
    for key in ("cameras", "episode_ids"):
        if not isinstance(shard.get(key, []), list) or not all(isinstance(v, str) for v in shard.get(key, [])):
            return f"shard {shard['name']!r}: {key} is not a list of names"
    if "weight" in shard and not (_number(shard["weight"]) and shard["weight"] >= 0):
        return f"shard {shard['name']!r}: weight {shard['weight']!r} is not a non-negative number"
    return None


def read_shard_record(path: Path) -> ShardRecord | None:
    """A shard's record, or None where the shard has none; ManifestError where it is not a JSON object."""
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise ManifestError(f"{path}: not valid JSON: {exc}") from exc
    return parse_shard_record(text, str(path))


def parse_shard_record(text: str, where: str) -> ShardRecord:
    """A shard record from its text. Its fields are the writer's to vouch for: readers take them with
    `.get` (a record can be edited), and compare them with what they recompute."""
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise ManifestError(f"{where}: not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise ManifestError(f"{where}: not a shard record (a JSON object)")
    return cast(ShardRecord, data)
