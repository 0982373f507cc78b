"""Hostile `curate` input (issue 25): `--where` that smuggles a query, dataset text with terminal
escapes, a `--report` path that is a folder, a FIFO, a device or a workspace file, and a read-only
workspace. Each asserts the exit code, the message, and that nothing else changed."""

import hashlib
import os
import stat

import polars as pl
import pytest

from activescale.cli import main as cli
from core.workspace import Workspace
from curation.select import CURATED_COLUMNS, candidate_clips, candidate_columns
from samples.egoverse import EpisodeSpec, write_sample_episode
from tests.readonly import read_only

HOSTILE_TASK = "\x1b[31mFold\x1b]0;owned\x07 the shirt\x1b[2J"
EPISODES = ("2026-03-15-14-22-00-000000", "2026-03-15-14-22-01-000000")
SECRET = "secret-line-of-a-private-file"


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """Two EgoVerse episodes of 120 frames (one clip each); the second one's task text is hostile."""
    root = tmp_path_factory.mktemp("hostile-curate")
    for name, task in zip(EPISODES, ("Fold the towel", HOSTILE_TASK)):
        spec = EpisodeSpec(name, frames=120, width=64, height=48, annotations=(), scene={"task_description": task})
        write_sample_episode(root / "egoverse", spec)
    ws = root / "ws"
    assert cli(["ingest", "egoverse", str(root / "egoverse"), "--workspace", str(ws), "--workers", "1",
                "--no-progress"]) == 0  # fmt: skip
    (root / "private.csv").write_text(f"column_1\n{SECRET}\n")
    # a first curate brings the catalog's curation columns up to date, so later runs change nothing there
    assert cli(["curate", "--workspace", str(ws), "--no-priority", "--name", "first"]) == 0
    return Workspace(ws)


def _digest(root) -> dict[str, str]:
    """Every file of the workspace (hidden ones too) by its bytes."""
    out = {}
    for folder, _, files in os.walk(root):
        for name in files:
            path = os.path.join(folder, name)
            with open(path, "rb") as handle:
                out[os.path.relpath(path, root)] = hashlib.sha256(handle.read()).hexdigest()
    return out


def _curate(ws: Workspace, *args: str) -> int:
    return cli(["curate", "--workspace", str(ws.root), "--no-priority", *args])


# -- 9. --where is a predicate over the candidate columns, nothing else ----------------------------


@pytest.mark.parametrize(
    "where, refusal",
    [
        ("source IN (SELECT column_1 FROM read_csv('{secret}'))", "IN takes a list of values, not a subquery"),
        ("source = (SELECT column_1 FROM read_csv('{secret}'))", "subqueries are not accepted"),
        ("read_csv('{secret}') IS NOT NULL", "function read_csv() is not accepted"),
        ("source IN (read_csv('{secret}'))", "IN takes a list of numbers or quoted strings"),
        ("EXISTS (SELECT * FROM read_parquet('{secret}'))", "function EXISTS() is not accepted"),
        ("source = 'egoverse' -- ' OR 1 = 1", "comments are not accepted"),
        ("source = 'egoverse'; SELECT 1", "unexpected ';'"),
        ("CAST(source AS INT) > 0", "function CAST() is not accepted"),
        ("select * from read_csv('{secret}')", "SELECT is not accepted"),
        ("((" * 70 + "1" + "))" * 70 + " = 1", "nested more than 64 deep"),
        ("no_such_column > 1", "no column 'no_such_column'"),
    ],
)
def test_where_refuses_queries_and_table_functions_without_reading_them(workspace, capsys, monkeypatch, where,
                                                                        refusal):  # fmt: skip
    where = where.format(secret=workspace.root.parent / "private.csv")
    handed_to_polars = []
    real_sql_expr = pl.sql_expr
    monkeypatch.setattr(pl, "sql_expr", lambda text: handed_to_polars.append(text) or real_sql_expr(text))
    before = _digest(workspace.root)
    assert _curate(workspace, "--where", where, "--name", "hostile") == 2
    err = capsys.readouterr().err
    assert err.startswith("activescale: error: --where ") and refusal in err and err.count("\n") == 1
    assert SECRET not in err
    assert handed_to_polars == []  # refused before Polars SQL saw any of it
    assert _digest(workspace.root) == before  # no selection, no catalog change


def test_where_columns_are_known_before_the_catalog_is_read(workspace):
    catalog = workspace.episodes(columns=CURATED_COLUMNS)
    assert candidate_clips(catalog).columns == candidate_columns()


def test_where_type_errors_name_the_columns_not_the_values(workspace, capsys):
    before = _digest(workspace.root)
    assert _curate(workspace, "--where", "task > 5") == 2
    err = capsys.readouterr().err
    assert "--where 'task > 5': cannot compare string with numeric type" in err and "task String" in err
    assert "Fold" not in err and "egoverse/" not in err  # no row value is quoted
    assert _digest(workspace.root) == before


def test_where_predicates_still_select_as_before(workspace, capsys):
    """A predicate using every accepted form keeps exactly what Polars' own reading of it keeps."""
    where = ("source IN ('egoverse', 'amp') AND NOT (task ILIKE '%towel%') AND clip_duration_s BETWEEN 1 AND 1e3 "
             "AND array_length(scene_tags) >= 0 AND task IS NOT NULL AND -clip_frames < -.5")  # fmt: skip
    assert _curate(workspace, "--where", where, "--name", "w") == 0
    kept = pl.read_parquet(workspace.root / "selections" / "w.parquet")["episode_id"].to_list()
    assert kept == [f"egoverse/{EPISODES[1]}"]
    assert f"where: {where}" in capsys.readouterr().out


# -- 10. dataset text reaches the terminal escaped ---------------------------------------------------


def test_task_text_with_escape_sequences_is_printed_escaped(workspace, capsys):
    assert cli(["curate", "--workspace", str(workspace.root), "--prioritize", "fold the shirt", "--name", "esc"]) == 0
    out = capsys.readouterr().out
    assert "highest priority:" in out
    assert "\x1b" not in out and "\x07" not in out
    assert "\\x1b[31mFold\\x1b]0;owned\\x07 the shirt\\x1b[2J" in out
    # the selection itself keeps the text as recorded (escaping is for the terminal only)
    catalog = {e["episode_id"]: e for e in workspace.episodes().to_pylist()}
    assert catalog[f"egoverse/{EPISODES[1]}"]["task"] == HOSTILE_TASK


# -- 16b, 25, 26. --report is a regular file outside the workspace ------------------------------------


def _special(kind: str, tmp_path):
    if kind == "folder":
        path = tmp_path / "reports"
        path.mkdir()
        (path / "keep.txt").write_text("mine")
        return path, "a folder, not a regular file", lambda: sorted(os.listdir(path)) == ["keep.txt"]
    if kind == "fifo":
        path = tmp_path / "pipe"
        os.mkfifo(path)
        return path, "a FIFO (named pipe), not a regular file", lambda: stat.S_ISFIFO(os.lstat(path).st_mode)
    if kind == "device":
        if not os.path.exists("/dev/full"):
            pytest.skip("no /dev/full")
        return "/dev/full", "a character device, not a regular file", lambda: stat.S_ISCHR(os.stat("/dev/full").st_mode)
    raise ValueError(kind)


@pytest.mark.parametrize("kind", ["folder", "fifo", "device"])
def test_report_onto_a_folder_fifo_or_device_is_refused_before_any_work(workspace, tmp_path, capsys, kind):
    path, message, untouched = _special(kind, tmp_path)
    before = _digest(workspace.root)
    assert _curate(workspace, "--name", "r", "--report", str(path)) == 2
    err = capsys.readouterr().err
    assert err == f"activescale: error: --report {path}: {message}; give the path of a file to write\n"
    assert untouched()
    assert _digest(workspace.root) == before  # refused first: no selection written either


def test_report_inside_the_workspace_is_refused(workspace, tmp_path, capsys):
    before = _digest(workspace.root)
    for target in (workspace.root / "catalog" / "episodes.parquet", workspace.root / "report.html"):
        assert _curate(workspace, "--report", str(target)) == 2
        assert f"--report {target}: inside the workspace {workspace.root.resolve()}" in capsys.readouterr().err
    assert _digest(workspace.root) == before
    # a regular file elsewhere is replaced, and a link to one writes the file it points to
    mine = tmp_path / "old.html"
    mine.write_text("old")
    link = tmp_path / "link.html"
    link.symlink_to(mine)
    assert _curate(workspace, "--name", "r2", "--report", str(link)) == 0
    assert link.is_symlink() and mine.read_text().startswith("<!DOCTYPE html>")


# -- 14. a read-only workspace: reads work, the write fails in one line -------------------------------


def test_curate_of_a_read_only_workspace_fails_in_one_line(workspace, capsys):
    before = _digest(workspace.root)
    with read_only(workspace.root):
        assert _curate(workspace, "--name", "ro") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    # the catalog is up to date (the fixture curated once): the one write is the selection's
    selection = workspace.root / "selections" / "ro.parquet"
    assert err.startswith(f"activescale: error: {selection}: cannot write the selection (")
    assert _digest(workspace.root) == before
