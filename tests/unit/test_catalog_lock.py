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


def test_upserts_are_placed_by_id_without_copying_the_catalog(tmp_path):
    """New ids before, between and after the catalog's, and ids that replace rows: the result equals a
    plain dict merge sorted by id (the old rows are kept as slices of the table read, not copied)."""
    import pyarrow.parquet as pq

    template = pa.Table.from_pylist([{}], schema=schemas.EPISODE).to_pylist()[0]

    def _row(episode_id: str, frame_count: int = 1) -> dict:
        return {**template, "episode_id": episode_id, "source": "amp", "frame_count": frame_count}

    ws = Workspace(tmp_path / "ws")
    base = [_row(f"amp/e{i:03d}") for i in range(0, 60, 2)]
    ws.upsert_episodes(base)
    changes = [_row("amp/a", 7)] + [_row(f"amp/e{i:03d}", 7) for i in (3, 10, 11, 58, 59, 99)]
    ws.upsert_episodes(changes)
    expected = {r["episode_id"]: r for r in base} | {r["episode_id"]: r for r in changes}
    got = pq.read_table(ws.root / "catalog" / "episodes.parquet", schema=schemas.EPISODE).to_pylist()
    assert [r["episode_id"] for r in got] == sorted(expected)
    assert [r["frame_count"] for r in got] == [expected[k]["frame_count"] for k in sorted(expected)]
