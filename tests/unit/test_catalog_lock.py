"""Two ingests writing one workspace's catalog at once lose no row and read no half-deleted entry."""

import multiprocessing

import pyarrow as pa

import schemas
from core.workspace import Workspace

ROWS = 60


def write_rows(workspace: str, prefix: str) -> None:
    """One ingest driver's journal: an entry per episode, compacted after each (the worst case)."""
    ws = Workspace(workspace)
    journal = ws.journal()
    template = pa.Table.from_pylist([{}], schema=schemas.EPISODE).to_pylist()[0]
    for i in range(ROWS):
        journal.episode({**template, "episode_id": f"amp/{prefix}{i:03d}", "source": "amp"}, f"{prefix}{i}.bag")
        journal.compact()
        ws.episodes()  # a reader between the compactions of the other writer


def test_concurrent_journals_keep_every_row(tmp_path):
    context = multiprocessing.get_context("spawn")
    writers = [context.Process(target=write_rows, args=(str(tmp_path / "ws"), p)) for p in ("a", "b")]
    for w in writers:
        w.start()
    for w in writers:
        w.join(timeout=300)
    assert [w.exitcode for w in writers] == [0, 0]
    ids = Workspace(tmp_path / "ws").episodes().column("episode_id").to_pylist()
    assert ids == sorted(f"amp/{p}{i:03d}" for p in "ab" for i in range(ROWS))
