"""Workspace problems and Ctrl-C (issue 25): a workspace that is a file, a read-only workspace read by
the stages that only read it, and an interrupted ingest or export. Each asserts the exit code, the
one line printed, and that the outputs equal a clean run's."""

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from activescale.cli import main as cli
from core.workspace import Workspace
from samples.egoverse import EpisodeSpec, write_sample_episode
from tests.readonly import read_only


def _episodes(root: Path, count: int, frames: int = 40) -> Path:
    for i in range(count):
        spec = EpisodeSpec(f"2026-03-15-14-22-{i:02d}-000000", frames=frames, width=64, height=48, annotations=())
        write_sample_episode(root, spec)
    return root


def _digest(root: Path, hidden: bool = True) -> dict[str, str]:
    out = {}
    for folder, dirs, files in os.walk(root):
        if not hidden:
            dirs[:] = [d for d in dirs if not d.startswith(".")]
        for name in files:
            if hidden or not name.startswith("."):
                path = Path(folder, name)
                out[str(path.relative_to(root))] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    root = tmp_path_factory.mktemp("hostile-ws")
    _episodes(root / "egoverse", 2)
    ws = root / "ws"
    assert cli(["ingest", "egoverse", str(root / "egoverse"), "--workspace", str(ws), "--workers", "1",
                "--no-progress"]) == 0  # fmt: skip
    return Workspace(ws)


# -- 14. a workspace that is a file ------------------------------------------------------------------


@pytest.mark.parametrize(
    "command",
    [
        ["view", "--list"],
        ["curate", "--no-priority"],
        ["export", "lerobot", "--no-progress"],
        ["ingest", "egoverse", "{inputs}", "--workers", "1", "--no-progress"],
    ],
)
def test_a_workspace_that_is_a_file_is_one_line(workspace, tmp_path, capsys, monkeypatch, command):
    not_a_folder = tmp_path / "ws.txt"
    not_a_folder.write_text("mine")
    command = [c.replace("{inputs}", str(workspace.root.parent / "egoverse")) for c in command]
    out_args = ["--out", str(tmp_path / "export")] if command[0] == "export" else []
    assert cli([*command, "--workspace", str(not_a_folder), *out_args]) == 2
    assert capsys.readouterr().err == (
        f"activescale: error: workspace {not_a_folder} is a file, not a folder: give a workspace folder\n"
    )
    monkeypatch.setenv("ACTIVESCALE_WORKSPACE", str(not_a_folder / "ws"))
    assert cli([*command, *out_args]) == 2
    assert capsys.readouterr().err == (
        f"activescale: error: workspace {not_a_folder / 'ws'} (from $ACTIVESCALE_WORKSPACE) is under "
        f"{not_a_folder}, which is a file, not a folder: give a workspace folder\n"
    )
    assert not_a_folder.read_text() == "mine" and not (tmp_path / "export").exists()


# -- 14. a read-only workspace: export reads it -------------------------------------------------------


def test_export_of_a_read_only_workspace_equals_a_clean_export(workspace, tmp_path, capsys):
    clean, ro = tmp_path / "clean", tmp_path / "ro"
    common = ["export", "lerobot", "--workspace", str(workspace.root), "--no-progress", "--name", "mix"]
    assert cli([*common, "--out", str(clean)]) == 0
    before = _digest(workspace.root)
    with read_only(workspace.root):
        assert cli([*common, "--out", str(ro)]) == 0
        # ingest writes: one line, not a traceback
        assert cli(["ingest", "egoverse", str(workspace.root.parent / "egoverse"), "--workspace",
                    str(workspace.root), "--workers", "1", "--no-progress", "--force"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert err.startswith(f"activescale: error: workspace {workspace.root} cannot be written (")
    assert err.count("\n") == 1
    assert _digest(workspace.root) == before
    exported = _digest(ro / "mix", hidden=False)
    data = [k for k in exported if k.endswith(".parquet") or k.endswith(".mp4")]
    assert data and {k: exported[k] for k in data} == {k: _digest(clean / "mix", hidden=False)[k] for k in data}


# -- 19. Ctrl-C: one line, exit 130, a rerun resumes -------------------------------------------------


_DEFAULT_SIGINT_EXEC = (
    "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); os.execv(sys.argv[1], sys.argv[1:])"
)


def _interrupt_when(command: list[str], ready, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run `command` in its own process group and send SIGINT to the group (what Ctrl-C does) once
    `ready()` holds."""
    # with Ctrl-C's default disposition: a test run in the background inherits SIGINT ignored
    command = [sys.executable, "-c", _DEFAULT_SIGINT_EXEC, *command]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + timeout
    while not ready() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, f"finished before it could be interrupted: {proc.communicate()}"
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    return subprocess.CompletedProcess(command, proc.returncode, out, err)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "activescale.cli", *args]


def test_ctrl_c_in_ingest_prints_one_line_and_a_rerun_resumes(tmp_path):
    inputs = _episodes(tmp_path / "egoverse", 6, frames=20)
    ws, clean = tmp_path / "ws", tmp_path / "clean"
    ingest = ["ingest", "egoverse", str(inputs), "--workers", "2", "--no-progress"]
    log = ws / "catalog" / "episodes" / "_delta_log"
    recorded = lambda: log.is_dir() and any(p.suffix == ".json" and '"add"' in p.read_text() for p in log.iterdir())  # noqa: E731
    done = _interrupt_when(_cli(*ingest, "--workspace", str(ws)), recorded)  # once an episode is committed
    assert (done.returncode, done.stderr) == (130, "activescale: interrupted; rerun the same command to resume\n")
    assert done.stdout == ""
    # what was recorded is whole: the catalog and every frame table read
    assert Workspace(ws).episodes().num_rows >= 1
    for table in (ws / "frames").rglob("*.parquet"):
        pq.read_table(table)
    rerun = subprocess.run(_cli(*ingest, "--workspace", str(ws)), capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert not [p for p in ws.rglob("*.tmp") if p.is_dir()]  # the killed workers' staging folders are swept
    skipped = int(rerun.stdout.split("skipped ")[1].split()[0])
    assert skipped >= 1 and f"ingested {6 - skipped}, skipped {skipped}" in rerun.stdout
    clean_run = [*ingest[:-3], "--workers", "1", "--no-progress", "--workspace", str(clean)]
    assert cli(clean_run) == 0  # the reference, in this process
    resumed, fresh = Workspace(ws).episodes(), Workspace(clean).episodes()
    keep = [c for c in resumed.column_names if c not in ("ingested_at", "input_path")]
    assert resumed.select(keep).to_pylist() == fresh.select(keep).to_pylist()
    # frame tables and media byte for byte as a clean run's
    assert _digest(ws / "frames", False) == _digest(clean / "frames", False)
    assert _digest(ws / "media", False) == _digest(clean / "media", False)


def test_an_ingest_sweeps_the_staging_folders_killed_workers_left(tmp_path):
    """A worker killed mid-episode (Ctrl-C, SIGKILL) leaves its media staging folder and its scratch
    folder: the next ingest of the source removes them, and nothing else that is hidden there."""
    inputs, ws = _episodes(tmp_path / "egoverse", 1, frames=20), tmp_path / "ws"
    holder = (
        "import sys, time\n"
        "from pathlib import Path\n"
        "from core.storage import local_staged_dir\n"
        "from core.workspace import Workspace\n"
        "with local_staged_dir(Path(sys.argv[1]) / 'media/egoverse/killed'), Workspace(sys.argv[1]).scratch('cut'):\n"
        "    print('held', flush=True)\n"
        "    time.sleep(600)\n"
    )
    child = subprocess.Popen([sys.executable, "-c", holder, str(ws)], stdout=subprocess.PIPE, text=True)
    assert child.stdout is not None and child.stdout.readline() == "held\n"
    child.kill()
    child.wait(timeout=30)
    left = sorted(p.relative_to(ws).as_posix() for p in ws.rglob("*.tmp"))
    assert [p.split(".")[1] for p in left] == ["cut", "killed"]
    (ws / ".mine.tmp").mkdir()  # a hidden folder of another name: not ours
    assert cli(["ingest", "egoverse", str(inputs), "--workspace", str(ws), "--workers", "1", "--no-progress"]) == 0
    assert sorted(p.relative_to(ws).as_posix() for p in ws.rglob("*.tmp")) == [".mine.tmp"]


def test_ctrl_c_in_export_prints_one_line_and_a_rerun_resumes(workspace, tmp_path):
    out = tmp_path / "export"
    export = ["export", "lerobot", "--workspace", str(workspace.root), "--out", str(out), "--name", "mix",
              "--resize", "32x32", "--workers", "2", "--no-progress"]  # fmt: skip
    # interrupted while encoding: once its folder exists, before mixture.json is written
    done = _interrupt_when(_cli(*export), lambda: (out / "mix").is_dir())
    assert (done.returncode, done.stderr) == (130, "activescale: interrupted; rerun the same command to resume\n")
    assert not (out / "mix" / "mixture.json").exists()
    rerun = subprocess.run(_cli(*export), capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert not [p for p in out.rglob("*.tmp") if p.is_dir()]  # nothing the interrupted run was writing
    clean = tmp_path / "clean"
    assert cli([*export[:5], str(clean), *export[6:-3], "--workers", "1", "--no-progress"]) == 0  # the reference
    resumed, expected = _digest(out / "mix", hidden=False), _digest(clean / "mix", hidden=False)
    data = sorted(k for k in expected if k.endswith(".parquet") and "/data/" in f"/{k}")
    assert data and sorted(k for k in resumed if k in data) == data
    assert {k: resumed[k] for k in data} == {k: expected[k] for k in data}


# -- 10. failure listings quote input names escaped -----------------------------------------------------


def test_ingest_failure_listing_escapes_input_names(tmp_path, capsys):
    folder = tmp_path / "day\x1b]0;owned\x07\x1b[2J"  # a folder name with an OSC title and a clear-screen
    spec = EpisodeSpec("2026-03-15-14-22-00-000000", frames=20, width=64, height=48, faults=("corrupt_jpeg",))
    write_sample_episode(folder, spec)
    ws = tmp_path / "ws"
    assert cli(["ingest", "egoverse", str(folder), "--workspace", str(ws), "--workers", "1", "--no-progress"]) == 1
    out, err = capsys.readouterr()
    assert "FAILED " in out and "\x1b" not in out + err and "\x07" not in out + err
    assert "\\x1b]0;owned\\x07\\x1b[2J" in out
    # the failure row keeps the name as it is (escaping is for the terminal only)
    (row,) = Workspace(ws).failures().to_pylist()
    assert row["input_path"].startswith(str(folder))


def test_log_records_quoting_data_are_escaped():
    import logging

    from core.text import PrintableFormatter

    record = logging.LogRecord("x", logging.WARNING, __file__, 1, "task %s dropped", ("\x1b[2Jt",), None)
    assert PrintableFormatter("%(levelname)s %(message)s").format(record) == "WARNING task \\x1b[2Jt dropped"


def test_a_pool_workers_warnings_are_escaped():
    """A worker process configures no logging: its warnings go through logging.lastResort, escaped."""
    code = (
        "import logging; from activescale.executors import _die_with_parent; _die_with_parent(); "
        "logging.getLogger('ingest').warning('span %s dropped', '\\x1b]0;owned\\x07')"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stderr == "span \\x1b]0;owned\\x07 dropped\n"


def test_readers_write_nothing_and_an_unwritable_workspace_is_one_error(workspace, monkeypatch):
    """Reading the catalog writes no file (a read-only mount reads, whoever runs the test); a workspace
    whose catalog folder cannot be written (EROFS) is one WorkspaceError before any work."""
    import errno

    import core.workspace as module
    from core.workspace import WorkspaceError

    def listing():
        return sorted((str(p), p.stat().st_mtime_ns) for p in (workspace.root / "catalog").rglob("*"))

    before = listing()
    expected = workspace.episodes().column("episode_id").to_pylist()
    assert Workspace(workspace.root).episodes().column("episode_id").to_pylist() == expected
    workspace.failures(), workspace.known_hashes()
    assert listing() == before

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(module.tempfile, "TemporaryFile", read_only)
    with pytest.raises(WorkspaceError, match=r"cannot be written \(Read-only file system\)"):
        workspace.check_writable()
