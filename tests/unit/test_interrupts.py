"""A Ctrl-C is never lost: deferred past native calls that swallow it, and an interrupted run leaves
no leaked-semaphore warning behind."""

import os
import signal
import subprocess
import sys
import textwrap

import pyarrow as pa
import pytest

from core.catalog import CatalogTable
from core.interrupts import ctrl_c_deferred
from core.storage import Storage


@pytest.fixture(autouse=True)
def python_ctrl_c_handler():
    """Python's own SIGINT handler, as in a terminal (a background job inherits SIGINT ignored)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_a_ctrl_c_inside_the_block_is_raised_when_it_ends():
    reached = []
    with pytest.raises(KeyboardInterrupt):
        with ctrl_c_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            reached.append("after the signal")  # the block goes on
    assert reached == ["after the signal"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handler is restored


def test_nested_blocks_raise_once_at_the_outermost_end():
    steps = []
    with pytest.raises(KeyboardInterrupt):
        with ctrl_c_deferred():
            with ctrl_c_deferred():
                os.kill(os.getpid(), signal.SIGINT)
            steps.append("outer block goes on")
    assert steps == ["outer block goes on"]


def test_no_ctrl_c_no_interrupt():
    with ctrl_c_deferred():
        value = 1
    assert value == 1 and signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_an_ignored_ctrl_c_stays_ignored():
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with ctrl_c_deferred():
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
        os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN


def test_a_catalog_read_interrupted_inside_delta_rs_finishes_then_raises(tmp_path, monkeypatch):
    """delta-rs lost a KeyboardInterrupt raised in its Python callbacks (the run went on, exit 0): the
    catalog's calls into it hold a Ctrl-C until they return."""
    import deltalake

    table = CatalogTable(Storage.at(tmp_path), "catalog/t", pa.schema([("id", pa.string())]), "id")
    table.append(pa.table({"id": ["a", "b"]}))
    original = deltalake.DeltaTable.to_pyarrow_dataset
    returned = []

    def interrupted_inside(self, *args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # as if Ctrl-C landed inside delta-rs
        dataset = original(self, *args, **kwargs)
        returned.append(True)
        return dataset

    monkeypatch.setattr(deltalake.DeltaTable, "to_pyarrow_dataset", interrupted_inside)
    with pytest.raises(KeyboardInterrupt):
        table.read()
    assert returned == [True]


def test_exit_now_leaves_no_leaked_semaphore_warning(tmp_path):
    """An interrupted process pool's semaphores can still be alive when the CLI ends with `os._exit`;
    the resource tracker then printed "leaked semaphore objects" on the user's terminal."""
    script = tmp_path / "held.py"
    script.write_text(
        textwrap.dedent(
            """
            from multiprocessing import get_context

            from activescale import exit_now

            if __name__ == "__main__":
                held = [get_context("spawn").Lock() for _ in range(3)]  # alive at exit
                with get_context("forkserver").Pool(1) as pool:  # makes multiprocessing's pymp-* folder
                    assert pool.apply(abs, (-2,)) == 2
                exit_now(3)
            """
        )
    )
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60, env=env)
    assert (done.returncode, done.stderr) == (3, "")
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith("pymp-")]  # removed, as at a normal exit


def test_exit_now_ends_while_a_queue_feeder_thread_is_blocked(tmp_path):
    """multiprocessing's own exit joins each queue's feeder thread, which blocks for ever on a pipe
    nobody reads (a worker that died); the CLI's exit must not run that clean-up."""
    script = tmp_path / "feeder.py"
    script.write_text(
        textwrap.dedent(
            """
            from multiprocessing import get_context

            from activescale import exit_now

            if __name__ == "__main__":
                queue = get_context("spawn").Queue()
                queue.put(b"x" * 10_000_000)  # more than a pipe holds, and no reader
                exit_now(4)
            """
        )
    )
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60)
    assert (done.returncode, done.stderr) == (4, "")


def test_exit_now_removes_the_folders_of_a_memory_workspace(tmp_path):
    """A memory:// workspace keeps its Delta catalog, and `view` its downloaded videos, in folders of the
    process's temporary space; they die with the process, also when the CLI ends through `os._exit`."""
    script = tmp_path / "memory_ws.py"
    script.write_text(
        textwrap.dedent(
            """
            import pyarrow as pa

            import schemas
            from activescale import exit_now
            from core.workspace import Workspace
            from viewer.episode import _local_video

            if __name__ == "__main__":
                ws = Workspace("memory://activescale-exit-test/ws")
                ws.catalog.episodes.append(schemas.EPISODE.empty_table())
                ws.storage.write_bytes(b"not really an mp4", "media/amp/e0/front.mp4")
                print(ws.catalog.episodes.uri, flush=True)
                print(_local_video(ws, "media/amp/e0/front.mp4").read_bytes().decode(), flush=True)
                exit_now(0)
            """
        )
    )
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr
    folder, video = done.stdout.splitlines()
    assert folder.startswith(str(tmp_path)) and "activescale-catalog-" in folder
    assert video == "not really an mp4"  # the download was made, in the process's temporary space
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(("activescale-catalog-", "activescale-view-"))]
