"""Issue 29 item 3: planning an ingest reads only the catalog rows of the ids it needs, and a commit of
new ids appends them without looking for them; a re-ingested id is still replaced (an overwrite
naming its id, which rewrites only the files holding it)."""

import logging

import pyarrow as pa
import pytest

import schemas
from core import catalog
from core.catalog import CatalogTable
from core.workspace import Workspace
from ingest import egoverse, robocoin
from ingest.egoverse.settings import load_config as egoverse_config

TEMPLATE = pa.Table.from_pylist([{}], schema=schemas.EPISODE).to_pylist()[0]


def _row(episode_id: str, input_path: str = "", content_hash: str | None = None, frame_count: int = 1) -> dict:
    source = episode_id.partition("/")[0]
    return {
        **TEMPLATE,
        "episode_id": episode_id,
        "source": source,
        "input_path": input_path or episode_id,
        "content_hash": content_hash,
        "frame_count": frame_count,
    }


class Reads:
    """Every scan of the episodes table: (what, filters)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.scans: list[list | None] = []
        scan = CatalogTable._scan

        def spy(table: CatalogTable, snapshot, columns, filters):
            if table.key == "episode_id":
                self.scans.append(filters)
            return scan(table, snapshot, columns, filters)

        monkeypatch.setattr(CatalogTable, "_scan", spy)


def _zarr(folder, name: str):
    group = folder / f"{name}.zarr"
    group.mkdir(parents=True)
    (group / "zarr.json").write_text("{}")
    return group


def test_planning_reads_the_rows_of_its_ids_only(tmp_path, monkeypatch, caplog):
    root = tmp_path / "release"
    a, b = _zarr(root, "a"), _zarr(root, "b")
    elsewhere = _zarr(tmp_path / "other", "c")  # the catalog holds egoverse/c for another input
    ws = Workspace(tmp_path / "ws")
    ws.upsert_episodes(
        [_row("egoverse/a", str(a), "sha256:a"), _row("egoverse/c", str(elsewhere))]
        + [_row(f"egoverse/x{i:03d}") for i in range(50)]
    )
    mine = _zarr(tmp_path / "new", "c")
    reads = Reads(monkeypatch)
    with caplog.at_level(logging.WARNING):
        jobs = egoverse.plan_jobs([root, mine.parent], ws, egoverse_config(None))
    by_input = {j.input_path: j for j in jobs}
    assert by_input[str(a)].known_hash == "sha256:a" and by_input[str(b)].known_hash is None
    hashed = by_input[str(mine)].episode_id  # a rival input: its own id, whose row is read on its own
    assert hashed.startswith("egoverse/c-") and f"ingested as {hashed}" in caplog.text
    assert reads.scans == [  # by id, never the whole catalog: the inputs' ids in one read
        [("episode_id", "in", ["egoverse/a", "egoverse/b", "egoverse/c"])],
        [("episode_id", "in", [hashed])],
    ]


def test_dataset_names_read_only_the_names_that_meet(tmp_path, monkeypatch):
    """RoboCOIN names a dataset, then its episodes: the catalog is asked about a name only where two
    datasets meet in it, by a key range of that name's episodes."""
    folders = [tmp_path / "r" / n for n in ("x y", "x_y", "other")]
    for folder in folders:
        (folder / "meta").mkdir(parents=True)
        (folder / "meta" / "info.json").write_text("{")  # unreadable: each dataset is one failing job
    ws = Workspace(tmp_path / "ws")
    ws.upsert_episodes(
        [_row("robocoin/x_y-000000", str(folders[0] / "data.parquet")), _row("robocoin/x_y-x-000000", "/gone")]
        + [_row(f"robocoin/z{i:03d}-000000") for i in range(20)]
    )
    reads = Reads(monkeypatch)
    jobs = robocoin.plan_jobs([tmp_path / "r"], ws)
    ids = {j.dataset_root: j.episode_id for j in jobs}
    assert ids[str(folders[0])] == "robocoin/x_y"  # the catalog holds x_y's episodes for `x y`
    assert ids[str(folders[1])].startswith("robocoin/x_y-") and ids[str(folders[2])] == "robocoin/other"
    prefix = [f for f in reads.scans if f and f[0][1] == ">="]
    assert prefix == [[("episode_id", ">=", "robocoin/x_y-"), ("episode_id", "<", "robocoin/x_y.")]]
    assert None not in reads.scans


def test_new_ids_are_appended_without_a_look_and_a_reingest_merges(tmp_path, monkeypatch):
    ws = Workspace(tmp_path / "ws")
    ws.upsert_episodes([_row(f"amp/e{i:03d}") for i in range(30)])
    reads = Reads(monkeypatch)
    assert ws.lookup_episodes(["amp/new", "amp/e003"], ["content_hash"]).column("episode_id").to_pylist() == [
        "amp/e003"
    ]
    journal = ws.journal()
    journal.episode(_row("amp/new", frame_count=2), "new.bag")
    journal.compact()
    journal.episode(_row("amp/new", frame_count=3), "new.bag")  # committed by this run: now held
    journal.compact()
    assert reads.scans[1:] == [[("episode_id", "in", ["amp/new"])]]  # the first commit did not look
    journal.episode(_row("amp/e003", frame_count=4), "e003.bag")  # a re-ingest: found, merged
    journal.compact()
    assert reads.scans[2:] == [[("episode_id", "in", ["amp/e003"])]]
    rows = ws.catalog.episodes.read(["episode_id", "frame_count"]).to_pylist()  # every row, duplicates too
    assert len(rows) == 31
    assert {r["episode_id"]: r["frame_count"] for r in rows} == {
        **{f"amp/e{i:03d}": 1 for i in range(30)},
        "amp/e003": 4,
        "amp/new": 3,
    }


def test_a_commit_of_another_writer_makes_absent_ids_looked_for_again(tmp_path, monkeypatch):
    ws, other = Workspace(tmp_path / "ws"), Workspace(tmp_path / "ws")
    ws.upsert_episodes([_row("amp/a")])
    ws.lookup_episodes(["amp/b"], ["content_hash"])  # absent now
    other.upsert_episodes([_row("amp/b", frame_count=5)])  # another ingest commits it meanwhile
    reads = Reads(monkeypatch)
    ws.upsert_episodes([_row("amp/b", frame_count=6)])
    assert reads.scans == [[("episode_id", "in", ["amp/b"])]]  # looked for: found, replaced
    rows = ws.catalog.episodes.read(["episode_id", "frame_count"]).to_pylist()
    assert sorted((r["episode_id"], r["frame_count"]) for r in rows) == [("amp/a", 1), ("amp/b", 6)]


def test_a_long_list_of_ids_is_matched_as_the_rows_stream_by(tmp_path, monkeypatch):
    """Over `IN_LIST_MAX` ids the rows are matched in Arrow, not in an IN list: the same rows, files a
    merge wrote (string_view columns) included."""
    ws = Workspace(tmp_path / "ws")
    ws.upsert_episodes([_row(f"amp/e{i:03d}") for i in range(30)])
    ws.upsert_episodes([_row("amp/e004", frame_count=9), _row("amp/e005", frame_count=9)])  # a merge
    ids = ["amp/e004", "amp/e005", "amp/e020", "amp/zzz"]
    expected = [("amp/e004", 9), ("amp/e005", 9), ("amp/e020", 1)]

    def found() -> list[tuple[str, int]]:
        rows = ws.lookup_episodes(ids, ["frame_count"]).to_pylist()
        return sorted((r["episode_id"], r["frame_count"]) for r in rows)

    assert found() == expected
    monkeypatch.setattr(catalog, "IN_LIST_MAX", 2)
    assert found() == expected
    ws.upsert_episodes([_row(i, frame_count=7) for i in ("amp/e004", "amp/e020", "amp/new")])  # looked for: merged
    rows = ws.catalog.episodes.read(["episode_id", "frame_count"]).to_pylist()
    assert len(rows) == 31 and {r["episode_id"]: r["frame_count"] for r in rows}["amp/e020"] == 7


def _files(table: CatalogTable) -> set[str]:
    from deltalake import DeltaTable

    return set(DeltaTable(table.uri).file_uris())


def test_replacing_rows_rewrites_only_the_files_that_hold_them(tmp_path, monkeypatch):
    """An upsert of ids already there is a Delta overwrite whose predicate names them: the files holding
    other ids stay as they are (their key ranges overlap, as unsorted appends do), the rows are
    replaced in place, and more ids than one IN list takes are replaced in several commits."""
    ws = Workspace(tmp_path / "ws")
    table = ws.catalog.episodes
    batches = [["amp/a", "amp/m", "amp/z"], ["amp/b", "amp/n", "amp/y"], ["amp/c", "amp/o", "amp/x"]]
    for batch in batches:
        table.append(pa.Table.from_pylist([_row(i) for i in batch], schema=schemas.EPISODE))
    before = _files(table)
    ws.upsert_episodes([_row("amp/n", frame_count=5), _row("amp/new", frame_count=6)])
    after = _files(table)
    assert len(before - after) == 1 and len(after - before) == 1  # the one file holding amp/n, rewritten
    counts = dict(
        zip(*(ws.episodes(columns=["frame_count"]).column(c).to_pylist() for c in ("episode_id", "frame_count")))
    )
    assert counts == {**{i: 1 for b in batches for i in b}, "amp/n": 5, "amp/new": 6}
    monkeypatch.setattr(catalog, "IN_LIST_MAX", 2)
    version = table.version()
    ws.upsert_episodes([_row(i, frame_count=9) for i in ("amp/a", "amp/b", "amp/c", "amp/x")])
    assert table.version() == version + 2  # two IN lists of two ids: two commits
    frames = ws.episodes(columns=["frame_count"])
    assert frames.num_rows == 10 and sum(frames.column("frame_count").to_pylist()) == 9 * 4 + 1 * 4 + 5 + 6
    ws.catalog.episodes.delete_keys(["amp/m", "amp/y", "amp/absent"])
    assert sorted(ws.episodes(columns=[]).column("episode_id").to_pylist()) == sorted(
        {i for b in batches for i in b} - {"amp/m", "amp/y"} | {"amp/new"}
    )


def test_keys_that_need_quoting_are_replaced_by_a_merge(tmp_path):
    """The failures table's key is an input path: any text. Its rows are replaced by a merge."""
    ws = Workspace(tmp_path / "ws")
    failures = ws.catalog.failures
    key = failures.key
    odd = 'it\'s a "path"; DROP TABLE x --.bag'
    full = pa.Table.from_pylist(
        [{**{f.name: None for f in failures.schema}, key: odd, "reason": "first"}], schema=failures.schema
    )
    failures.upsert(full)
    failures.upsert(full.set_column(full.schema.get_field_index("reason"), "reason", pa.array(["second"])))
    rows = failures.read().to_pylist()
    assert [(r[key], r["reason"]) for r in rows] == [(odd, "second")]
