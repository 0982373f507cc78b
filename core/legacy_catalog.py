"""The parquet catalog of activescale before Delta Lake, read once to migrate it (core.catalog).

Its layout: `catalog/episodes.parquet`, `catalog/failures.parquet`, and a journal of one-row files
`catalog/pending/<run>-<seq>.episode.parquet` / `.failure.parquet` not yet compacted (their input path
in the schema metadata). Applied in name order: an episode replaces the row of its id and forgets the
failures of its input; a failure replaces its input's failures.
"""

from typing import Any

import pyarrow as pa

import schemas
from core.errors import ActivescaleError
from core.storage import Storage

EPISODES_FILE = "catalog/episodes.parquet"
FAILURES_FILE = "catalog/failures.parquet"
PENDING = "catalog/pending"
_INPUT_KEY = b"activescale.input_path"


class LegacyCatalogError(ActivescaleError, RuntimeError):
    """An old catalog file that cannot be read: it is left as it is, and named."""


def _read(storage: Storage, rel: str, schema: pa.Schema) -> pa.Table:
    """The file's rows in `schema` (columns it lacks are null), its schema metadata kept."""
    try:
        table = storage.read_table(rel)
        rows = pa.Table.from_pylist(table.to_pylist(), schema=schema)
        return rows.replace_schema_metadata(table.schema.metadata)
    except (pa.ArrowException, OSError, KeyError, TypeError, ValueError) as exc:
        where = storage.join(rel)
        raise LegacyCatalogError(f"{where}: unreadable catalog file of an older activescale: {exc}") from exc


def _journal(storage: Storage) -> list[tuple[str, str, dict[str, Any], str]]:
    entries = []
    for rel in sorted(storage.glob(f"{PENDING}/*.parquet")):
        kind = rel.rsplit(".", 2)[-2]
        if kind not in ("episode", "failure"):
            continue
        table = _read(storage, rel, schemas.EPISODE if kind == "episode" else schemas.FAILURE)
        input_path = ((table.schema.metadata or {}).get(_INPUT_KEY) or b"").decode()
        for row in table.to_pylist():
            entries.append((rel, kind, row, input_path or row["input_path"]))
    return entries


def legacy_catalog(storage: Storage) -> tuple[pa.Table, pa.Table] | None:
    """(episodes, failures) of an old parquet catalog with its journal applied; None where there is none."""
    journal = _journal(storage)
    if not storage.exists(EPISODES_FILE) and not storage.exists(FAILURES_FILE) and not journal:
        return None
    episodes = {
        row["episode_id"]: row
        for row in (_read(storage, EPISODES_FILE, schemas.EPISODE).to_pylist() if storage.exists(EPISODES_FILE) else [])
    }
    failures: dict[str, dict[str, Any]] = {}
    if storage.exists(FAILURES_FILE):
        for row in _read(storage, FAILURES_FILE, schemas.FAILURE).to_pylist():
            failures[row["input_path"]] = row
    for _, kind, row, input_path in journal:
        if kind == "episode":
            episodes[row["episode_id"]] = row
            failures.pop(input_path, None)
        else:
            failures[row["input_path"]] = row
    return (
        pa.Table.from_pylist([episodes[k] for k in sorted(episodes)], schema=schemas.EPISODE),
        pa.Table.from_pylist(list(failures.values()), schema=schemas.FAILURE),
    )


def retire_legacy_catalog(storage: Storage, folder: str) -> None:
    """Move the old catalog files (and journal) into `folder`, so they are never read again."""
    moves = [rel for rel in (EPISODES_FILE, FAILURES_FILE) if storage.exists(rel)]
    moves += storage.glob(f"{PENDING}/*.parquet")
    for rel in moves:
        storage.move(rel, f"{folder}/{rel.removeprefix('catalog/')}")
