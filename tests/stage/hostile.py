"""Helpers of the hostile-input tests (issue 25): run an ingest, compare an episode with a clean run's."""

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from activescale.cli import main as cli
from core.workspace import Workspace
from tests.helpers import rows


def ingest(source: str, paths, ws: Path, extra=()) -> int:
    args = ["ingest", source, *map(str, paths), "--workspace", str(ws), "--workers", "1", "--no-progress"]
    return cli([*args, *map(str, extra)])


def frames(ws: Workspace, row: dict) -> bytes:
    """The frame table without its id column (ids may differ by design), as Arrow IPC bytes: equal
    bytes, equal values (NaN included, which Table.equals counts unequal)."""
    table = pq.read_table(ws.path(row["frames_path"])).drop_columns(["episode_id"]).replace_schema_metadata(None)
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, table.schema) as writer:
        writer.write_table(table.combine_chunks())
    return sink.getvalue().to_pybytes()


def media(ws: Workspace, episode_id: str) -> dict[str, bytes]:
    folder = ws.path(ws.media_relpath(episode_id))
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def same_episode(ws: Workspace, row: dict, clean: Workspace, clean_row: dict, content_hash: bool = True) -> None:
    """`row` of `ws` holds what `clean_row` of a clean run holds: frames, media bytes, content hash
    (`content_hash=False` where the source hashes file paths and the release was copied elsewhere)."""
    assert frames(ws, row) == frames(clean, clean_row)
    assert media(ws, row["episode_id"]) == media(clean, clean_row["episode_id"])
    assert not content_hash or row["content_hash"] == clean_row["content_hash"]


def same_as_clean(ws: Workspace, clean: Workspace, ids, content_hash: bool = True) -> None:
    """Episodes `ids` of `ws` equal the clean workspace's, row for row (paths and ids too)."""
    got, want = rows(ws), rows(clean)
    for eid in ids:
        assert got[eid]["frames_path"] == want[eid]["frames_path"]
        same_episode(ws, got[eid], clean, want[eid], content_hash)
