"""What export records so that `--check` can tell an export is still what it wrote, and the rules on what
it reads: finite valid values, media inside the workspace.

- `episode_digest`: sha256 over one episode's exported rows (every column, its dtype and shape) and
  its task text. Two rows' payloads swapped, a value edited, or the task text edited in
  `meta/tasks.parquet` all change it.
- `file_digests`: size and sha256 of every file of a shard. A video placed whole (linked or copied)
  takes the digest measured when it entered the workspace or its piece, so no video byte is read
  again: an edit of the workspace's media since ingest, or of either file since export, then differs
  from the record (linked videos share their inode with the workspace's media).
- `check_finite_columns`: ingest's finite-value rule (transforms.finite) on what export is about to
  write: a frame table edited after ingest with a NaN marked valid fails its episode alone.
- `workspace_media`: a workspace media file, links resolved, refused when it lies outside the workspace.
"""

import hashlib
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa

from core.digest import file_sha256
from core.paths import PathEscapeError, resolved_inside
from export.errors import ExportError
from schemas.arrow import list_rows
from schemas.manifest import SHARD_RECORD_FORMAT, FileDigest, ShardEntry, ShardRecord
from schemas.names import SHARD_RECORD
from transforms.finite import first_nonfinite


def episode_digest(columns: dict[str, np.ndarray], task: str) -> str:
    """sha256 of an episode's rows as exported (`columns`: name -> [N] or [N, D] values) and its task."""
    digest = hashlib.sha256()
    for name in sorted(columns):
        values = np.ascontiguousarray(columns[name])
        values = values.reshape(len(values), -1)
        digest.update(f"{name}\0{values.dtype.str}\0{values.shape[1]}\0".encode())
        digest.update(values.tobytes())
    digest.update(b"task\0" + task.encode())
    return digest.hexdigest()


def table_columns(table: pa.Table) -> dict[str, np.ndarray]:
    """A data table's columns as numpy, fixed-size lists as [N, D]: what `episode_digest` takes."""
    out = {}
    for name in table.column_names:
        column = table.column(name).combine_chunks()
        fixed = pa.types.is_fixed_size_list(column.type)  # another list type stays one object per row
        out[name] = list_rows(column) if fixed else column.to_numpy(zero_copy_only=False)
    return out


def file_digests(
    folder: Path, skip: tuple[str, ...] = (), known: dict[str, FileDigest] | None = None
) -> dict[str, FileDigest]:
    """Relative path -> {"bytes", "sha256"} of every file under `folder` but `skip`; a file in `known`
    takes that digest while its size is the known one (it is hashed where the size says it changed)."""
    out: dict[str, FileDigest] = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        rel = path.relative_to(folder).as_posix()
        if rel in skip:
            continue
        size, digest = path.stat().st_size, (known or {}).get(rel)
        if digest is None or digest["bytes"] != size:
            digest = {"bytes": size, "sha256": file_sha256(path)}
        out[rel] = digest
    return out


def check_finite_columns(
    columns: dict[str, np.ndarray], masks: dict[str, str], episode: str, where: str, frame_of: Callable[[int], int]
) -> None:
    """Raise ExportError when a value `masks` marks valid (feature -> its mask feature) is NaN or
    infinite; `frame_of(row)`: the frame-table row an exported row came from."""
    for key, mask in masks.items():
        found = first_nonfinite(columns[key], columns[mask])
        if found is not None:
            row, dim = found
            value = np.asarray(columns[key]).reshape(len(columns[key]), -1)[row, dim]
            raise ExportError(
                f"{episode}: {where}: frame {frame_of(row)}: {key}[{dim}] is {value} but {mask} marks it valid; "
                "a value that is not finite is never exported as valid"
            )


def workspace_media(root: Path, path: Path, episode: str) -> Path:
    """`path` (a workspace media file) resolved, refused (ExportError) where a link takes it outside
    the workspace `root`: an export holds only what the workspace holds, never a link to elsewhere."""
    try:
        resolved_inside(root, path, f"{episode}: media file")
    except PathEscapeError as exc:
        raise ExportError(str(exc)) from exc
    return Path(os.path.realpath(path))


def shard_record(
    signature: str,
    shard: ShardEntry,
    episode_digests: list[str],
    folder: Path,
    video_digests: dict[str, FileDigest] | None = None,
) -> ShardRecord:
    """The shard's record (schemas.names.SHARD_RECORD): what it was made from (`signature`), its manifest
    entry, and the digests `--check` compares: each episode's rows and task, and every file's bytes
    (`video_digests`: those of the videos placed whole, measured before, see `file_digests`)."""
    return {
        "format": SHARD_RECORD_FORMAT,
        "signature": signature,
        "shard": shard,
        "episode_sha256": episode_digests,
        "files": file_digests(folder, skip=(SHARD_RECORD,), known=video_digests),
    }
