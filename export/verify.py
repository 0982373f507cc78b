"""`--check`'s comparisons with what export recorded, and its checks of the manifest's own fields.

- Per shard, against its record (schemas.names.SHARD_RECORD, export/integrity.py): every file's size and
  sha256 (a linked video shares its inode with the workspace's media, so an in-place edit of either is
  caught), each episode's rows and task text (two rows' payloads swapped, a task text edited in
  meta/tasks.parquet), and the manifest entry (episode_ids, clips, frames, …).
- Recomputed from the data: no NaN or infinity marked valid (transforms.finite), and
  meta/activescale_stats.json's valid counts.
- The manifest: every shard path confined to the export folder (core.paths.confined), group and shard
  weights recomputed, and the whole file against the digest export recorded in the folder's marker
  (fields that cannot be recomputed, such as clip_priority).
"""

import hashlib
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import schemas
from core.paths import PathEscapeError, confined
from export.integrity import episode_digest, file_sha256, table_columns
from export.legacy import is_v21, v21_tasks
from export.ownership import MANIFEST, read_marker
from schemas.manifest import Manifest, ManifestError, ShardEntry, ShardRecord, read_shard_record
from schemas.names import SHARD_RECORD
from transforms.balance import mixture_weights
from transforms.finite import first_nonfinite

ENTRY_KEYS = (
    "name",
    "source",
    "group",
    "robot_type",
    "embodiment_tag",
    "episodes",
    "frames",
    "fps",
    "cameras",
    "episode_ids",
    "clips",
    "clip_frames",
)


def read_record(shard: Path) -> ShardRecord | None:
    """The shard's record, or None where it has none or it is not one (then checked by recomputation)."""
    try:
        return read_shard_record(shard / SHARD_RECORD)
    except ManifestError:
        return None


def shard_data(shard: Path) -> pa.Table:
    return pa.concat_tables([pq.read_table(p) for p in sorted((shard / "data").rglob("*.parquet"))])


def check_against_record(shard: Path, data: pa.Table, problems: list[str]) -> None:
    """The shard's files and episodes against its record; shards of an older export (no digests) are
    checked by recomputation alone."""
    record = read_record(shard) or {}
    name = shard.name
    for rel, want in sorted((record.get("files") or {}).items()):
        path = shard / rel
        if not path.is_file():
            problems.append(f"{name}: {rel} is missing (export wrote it)")
        elif path.stat().st_size != want.get("bytes") or file_sha256(path) != want.get("sha256"):
            problems.append(
                f"{name}: {rel} differs from what export wrote (size or sha256"
                + (
                    "; a video placed whole is recorded with the digest of the workspace's media at ingest, "
                    "and a linked one shares its bytes: was either edited in place?)"
                    if rel.endswith(".mp4")
                    else ")"
                )
            )
    wanted = record.get("episode_sha256")
    if wanted is None:
        return
    tasks = _tasks(shard)
    episode = data.column("episode_index").to_numpy()
    for index, digest in enumerate(wanted):
        rows = data.filter(pa.array(episode == index))
        columns = table_columns(rows)
        task_index = int(columns["task_index"][0]) if rows.num_rows else -1
        if episode_digest(columns, tasks.get(task_index, "")) != digest:
            problems.append(
                f"{name}: episode {index}: its rows or its task text differ from what export wrote "
                f"(their digest in {SHARD_RECORD})"
            )


def _tasks(shard: Path) -> dict[int, str]:
    if is_v21(shard):
        return v21_tasks(shard)
    try:
        table = pq.read_table(shard / "meta" / "tasks.parquet")
        return dict(zip(table.column("task_index").to_pylist(), table.column("task").to_pylist()))
    except (OSError, KeyError, pa.ArrowException):
        return {}


def check_values(shard: Path, data: pa.Table, problems: list[str]) -> None:
    """No value marked valid is NaN or infinite; activescale_stats.json's valid counts are the data's."""
    name = shard.name
    columns = table_columns(data)
    counts = {}
    for key, mask in schemas.EXPORT_VALIDITY.items():
        if key not in columns or mask not in columns:
            continue
        values = columns[key].reshape(len(columns[key]), -1)
        valid = np.asarray(columns[mask], dtype=bool).reshape(len(values), -1)
        valid = np.repeat(valid[:, :1], values.shape[1], axis=1) if valid.shape[1] != values.shape[1] else valid
        found = first_nonfinite(values, valid)
        if found is not None:
            row, dim = found
            problems.append(
                f"{name}: row {row}: {key}[{dim}] is {values[row, dim]} but {mask} marks it valid "
                "(a value that is not finite is never valid)"
            )
        counts[key] = valid.sum(axis=0).astype(int).tolist()
    try:
        notes = json.loads((shard / "meta" / "activescale_stats.json").read_text())
    except (OSError, ValueError):
        return
    for key, stored in sorted((notes.get("valid_count") or {}).items()):
        if key in counts and list(stored) != counts[key]:
            problems.append(f"{name}: meta/activescale_stats.json valid_count[{key}] differs from the data's masks")


def manifest_shards(root: Path, manifest: Manifest, problems: list[str]) -> list[tuple[ShardEntry, Path]]:
    """The manifest's shard entries with their folders, each path confined to the export folder (an
    entry whose path leaves it is a problem, and is not opened)."""
    out = []
    for entry in manifest.get("shards", []):
        try:
            out.append((entry, confined(root, str(entry.get("path", "")), f"{MANIFEST}: shard {entry.get('name')!r}")))
        except PathEscapeError as exc:
            problems.append(str(exc))
    return out


def check_manifest(root: Path, shards: list[tuple[ShardEntry, Path]], manifest: Manifest, problems: list[str]) -> None:
    """Each entry against its shard's record, the weights recomputed, the file against its digest."""
    for entry, folder in shards:
        stored = (read_record(folder) or {}).get("shard") or {}
        for key in ENTRY_KEYS:
            if key in stored and entry.get(key) != stored[key]:
                problems.append(f"{MANIFEST}: shard {entry.get('name')!r}: {key} differs from the shard's record")
    entries = [e for e in manifest.get("shards", []) if isinstance(e, dict)]
    groups = sorted({e.get("group") for e in entries})
    want_groups = {g: 1.0 / len(groups) for g in groups} if groups else {}
    got_groups = manifest.get("group_weights") or {}
    if set(got_groups) != set(want_groups) or any(abs(got_groups[g] - w) > 1e-9 for g, w in want_groups.items()):
        problems.append(f"{MANIFEST}: group_weights {got_groups} differ from 1:1 over the groups present {groups}")
    if entries and all(isinstance(e.get("frames"), int) and "group" in e for e in entries):
        for entry, weight in zip(entries, mixture_weights(entries)):
            if abs(float(entry.get("weight", -1.0)) - weight) > 1e-9:
                problems.append(f"{MANIFEST}: shard {entry.get('name')!r}: weight differs from its frames' share")
    marker = read_marker(root) or {}
    digest = marker.get("manifest_sha256")
    if digest and hashlib.sha256((root / MANIFEST).read_bytes()).hexdigest() != digest:
        problems.append(f"{MANIFEST}: differs from what export wrote (its digest in the folder's export marker)")
