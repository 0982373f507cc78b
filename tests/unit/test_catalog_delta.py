"""The workspace catalog as Delta Lake tables (core.catalog, issue 29): concurrent writers lose no row,
other engines read it, old versions stay readable, an old parquet catalog migrates once."""

import logging
import multiprocessing
import os
import sys

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import schemas
from core.workspace import Workspace

ROWS = 40
TEMPLATE = pa.Table.from_pylist([{}], schema=schemas.EPISODE).to_pylist()[0]


def _row(episode_id: str, frame_count: int = 1) -> dict:
    return {**TEMPLATE, "episode_id": episode_id, "source": "amp", "frame_count": frame_count, "input_path": episode_id}


def write_rows(workspace: str, prefix: str) -> None:
    """One ingest driver's journal: a commit per episode (the worst case), a read between commits."""
    ws = Workspace(workspace)
    journal = ws.journal()
    for i in range(ROWS):
        journal.episode(_row(f"amp/{prefix}{i:03d}"), f"{prefix}{i}.bag")
        journal.compact()
        ws.episodes()  # a reader between the other writer's commits
    # Ended as the CLI ends (without C++ teardown, see activescale.exit_now): pyarrow's reader threads can
    # abort the interpreter's own teardown after every commit is done (exit -6). Not exit_now itself: it
    # removes multiprocessing's temporary folder, which a spawned child shares with this test's process.
    sys.stdout.flush()
    os._exit(0)


def test_concurrent_ingests_into_one_workspace_lose_no_row(tmp_path):
    context = multiprocessing.get_context("spawn")
    writers = [context.Process(target=write_rows, args=(str(tmp_path / "ws"), p)) for p in ("a", "b")]
    for w in writers:
        w.start()
    for w in writers:
        w.join(timeout=300)
    assert [w.exitcode for w in writers] == [0, 0]
    ids = Workspace(tmp_path / "ws").episodes().column("episode_id").to_pylist()
    assert ids == sorted(f"amp/{p}{i:03d}" for p in "ab" for i in range(ROWS))


def test_upserts_replace_by_id_and_other_engines_read_the_same_rows(tmp_path):
    import duckdb
    import polars as pl
    from deltalake import DeltaTable

    ws = Workspace(tmp_path / "ws")
    base = [_row(f"amp/e{i:03d}") for i in range(0, 60, 2)]
    ws.upsert_episodes(base)
    changes = [_row("amp/a", 7)] + [_row(f"amp/e{i:03d}", 7) for i in (3, 10, 11, 58, 59, 99)]
    ws.upsert_episodes(changes)
    expected = {r["episode_id"]: r["frame_count"] for r in base} | {r["episode_id"]: r["frame_count"] for r in changes}
    got = ws.episodes(columns=["frame_count"])
    assert dict(zip(got.column("episode_id").to_pylist(), got.column("frame_count").to_pylist())) == expected
    assert got.column("episode_id").to_pylist() == sorted(expected)
    failures = pl.read_delta(str(tmp_path / "ws" / "catalog" / "failures"))  # both tables exist, even empty
    assert failures.height == 0 and failures.columns == schemas.FAILURE.names
    # a filtered read after a merge (whose files hold string_view columns) reads only those rows
    picked = ws.episodes(columns=["frame_count"], ids=["amp/e010", "amp/e011", "amp/zzz"])
    assert picked.to_pylist() == [
        {"episode_id": "amp/e010", "frame_count": 7},
        {"episode_id": "amp/e011", "frame_count": 7},
    ]
    table = str(tmp_path / "ws" / "catalog" / "episodes")
    polars = pl.scan_delta(table).filter(pl.col("frame_count") == 7).select("episode_id").collect()
    assert sorted(polars["episode_id"].to_list()) == sorted(k for k, v in expected.items() if v == 7)
    connection = duckdb.connect()  # DuckDB over delta-rs's dataset (DuckDB's own delta extension downloads)
    connection.register("episodes", DeltaTable(table).to_pyarrow_dataset())
    counted = connection.sql("select count(*), sum(frame_count) from episodes").fetchall()
    assert counted == [(len(expected), sum(expected.values()))]


def test_an_old_version_of_the_catalog_reads_as_it_was(tmp_path):
    ws = Workspace(tmp_path / "ws")
    ws.upsert_episodes([_row("amp/a"), _row("amp/b")])
    first = ws.catalog_version()
    ws.upsert_episodes([_row("amp/a", 5), _row("amp/c")])
    assert ws.catalog_version() > first
    old = ws.episodes(columns=["frame_count"], version=first)
    assert old.to_pylist() == [{"episode_id": "amp/a", "frame_count": 1}, {"episode_id": "amp/b", "frame_count": 1}]
    assert ws.episodes().column("frame_count").to_pylist() == [5, 1, 1]


def test_an_old_parquet_catalog_and_its_journal_migrate_once(tmp_path, caplog):
    root = tmp_path / "ws"
    (root / "catalog" / "pending").mkdir(parents=True)
    pq.write_table(
        pa.Table.from_pylist([_row("amp/a"), _row("amp/b")], schema=schemas.EPISODE),
        root / "catalog" / "episodes.parquet",
    )
    failure = {"source": "amp", "input_path": "amp/c", "episode_id": "amp/c", "stage": "ingest", "error": "E",
               "reason": "bad", "failed_at": None}  # fmt: skip
    pq.write_table(pa.Table.from_pylist([failure], schema=schemas.FAILURE), root / "catalog" / "failures.parquet")
    entry = pa.Table.from_pylist([_row("amp/c", 9)], schema=schemas.EPISODE)  # a journal entry of a killed run
    entry = entry.replace_schema_metadata({b"activescale.input_path": b"amp/c"})
    pq.write_table(entry, root / "catalog" / "pending" / "00000000000000000001-aaaa-000000000.episode.parquet")
    with caplog.at_level(logging.WARNING, logger="core.catalog"):
        ws = Workspace(root)
        assert ws.episodes(columns=["frame_count"]).to_pylist() == [
            {"episode_id": "amp/a", "frame_count": 1},
            {"episode_id": "amp/b", "frame_count": 1},
            {"episode_id": "amp/c", "frame_count": 9},
        ]
        assert ws.failures().num_rows == 0  # the journal's episode forgot its input's failure
    assert "catalog migrated to Delta Lake tables" in caplog.text
    assert not (root / "catalog" / "episodes.parquet").exists()
    assert (root / "catalog" / "parquet-before-delta" / "episodes.parquet").is_file()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="core.catalog"):
        assert Workspace(root).episodes().num_rows == 3
    assert "migrated" not in caplog.text  # once


def test_optimize_compacts_the_files_and_keeps_the_rows(tmp_path):
    ws = Workspace(tmp_path / "ws")
    for i in range(6):
        ws.upsert_episodes([_row(f"amp/e{i}")])
    before = ws.episodes()
    report = ws.catalog.episodes.optimize(retention_hours=0)
    assert report["files_removed"] == 6 and report["files_added"] == 1
    assert ws.episodes().equals(before)
    assert len(list((tmp_path / "ws" / "catalog" / "episodes").glob("*.parquet"))) == 1  # vacuumed


def test_an_unknown_version_is_one_error(tmp_path):
    from core.workspace import WorkspaceError

    ws = Workspace(tmp_path / "ws")
    ws.upsert_episodes([_row("amp/a")])
    with pytest.raises(WorkspaceError, match="catalog/episodes"):
        ws.episodes(version=99)


def _without_sha256(schema: pa.Schema) -> pa.Schema:
    """schemas.EPISODE as an activescale before `media_sha256` wrote it."""
    camera = schemas.CAMERA
    old_camera = pa.struct([f for f in (camera.field(i) for i in range(camera.num_fields)) if f.name != "media_sha256"])
    return pa.schema([f.with_type(pa.list_(old_camera)) if f.name == "cameras" else f for f in schema])


def test_a_catalog_written_before_a_new_field_gains_it_and_keeps_its_rows(tmp_path):
    import polars as pl
    from deltalake import DeltaTable, write_deltalake

    from core.catalog import _delta_schema

    camera = dict.fromkeys(schemas.CAMERA.names)
    old_camera = {k: v for k, v in camera.items() if k != "media_sha256"} | {"role": "front", "media_bytes": 5}
    old_rows = [_row("amp/old0") | {"cameras": [old_camera]}, _row("amp/old1") | {"cameras": [old_camera]}]
    table = tmp_path / "ws" / "catalog" / "episodes"
    old_schema = _delta_schema(_without_sha256(schemas.EPISODE))
    write_deltalake(str(table), pa.Table.from_pylist(old_rows, schema=old_schema))  # delta-rs, the old schema

    ws = Workspace(tmp_path / "ws")
    before = ws.episodes().to_pylist()  # read as the new schema: the new field null
    assert [r["cameras"][0]["media_sha256"] for r in before] == [None, None]
    assert [r["cameras"][0]["media_bytes"] for r in before] == [5, 5]
    new_camera = camera | {"role": "front", "media_bytes": 9, "media_sha256": "ab" * 32}
    ws.upsert_episodes([_row("amp/new") | {"cameras": [new_camera]}, _row("amp/old1", 3) | {"cameras": [new_camera]}])

    fields = pa.schema(DeltaTable(str(table)).schema().to_arrow()).field("cameras").type.value_type
    assert fields.get_field_index("media_sha256") >= 0  # the table's own schema gained the field
    got = {r["episode_id"]: r for r in Workspace(tmp_path / "ws").episodes().to_pylist()}
    assert sorted(got) == ["amp/new", "amp/old0", "amp/old1"]
    assert got["amp/old0"]["cameras"][0]["media_sha256"] is None and got["amp/old0"]["frame_count"] == 1
    assert got["amp/old1"]["cameras"][0]["media_sha256"] == "ab" * 32 and got["amp/old1"]["frame_count"] == 3
    read = (
        pl.read_delta(str(table))
        .sort("episode_id")
        .select(  # another engine
            pl.col("cameras").list.first().struct.field("media_sha256")
        )
    )
    assert read["media_sha256"].to_list() == ["ab" * 32, None, "ab" * 32]
