"""Workspaces on any fsspec filesystem, and ingest runs that survive being killed.

1. `Storage` on a local folder and on fsspec's `memory://` (a filesystem that is not a local path):
   atomic writes, whole-folder replacement, nothing left behind on errors, local copies of remote
   files, clear errors for unknown protocols and missing packages.
2. The same ingest into `memory://`, a local folder and a `file://` URI gives the same catalog (but
   for `ingested_at`), frame tables and media bytes. `memory://` exists in one process only, so those
   runs use `--workers 1`.
3. A real `activescale ingest` process is SIGKILLed once its first episode is recorded; the rerun with
   the same arguments skips exactly the recorded episodes, does the rest, and ends with what an
   uninterrupted run writes.
"""

import hashlib
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pyarrow as pa
import pytest

import schemas
from activescale.cli import main as cli
from core.storage import Storage, StorageError, StorageFileNotFoundError
from core.workspace import Workspace
from samples import agibot as S
from samples.amp import SampleSpec, bag_path_for, write_sample_bag

REPO = Path(__file__).resolve().parents[2]
AGIBOT_GOOD = [S.EpisodeSpec(327, 648640 + i, 40) for i in range(8)]
AGIBOT_BAD = S.EpisodeSpec(352, 700102, 40, faults=("truncated_mp4",))


def memory_uri(name: str = "ws") -> str:
    return f"memory://activescale-test-{uuid.uuid4().hex}/{name}"


@pytest.fixture(params=["local", "memory"])
def storage(request, tmp_path) -> Storage:
    return Storage.at(tmp_path / "root" if request.param == "local" else memory_uri())


# -- 1. Storage ------------------------------------------------------------------------------------


def test_storage_reads_back_what_it_writes(storage):
    table = pa.table({"x": [1, 2, 3], "y": ["a", "b", "c"]})
    storage.write_table(table, "a/b/t.parquet")
    storage.write_text("héllo", "a/note.txt")
    assert storage.read_table("a/b/t.parquet").equals(table)
    assert storage.read_table("a/b/t.parquet", columns=["y"]).column_names == ["y"]
    assert storage.read_schema("a/b/t.parquet").equals(table.schema)
    assert storage.read_text("a/note.txt") == "héllo"
    assert storage.exists("a/b/t.parquet") and storage.isdir("a/b") and not storage.exists("a/nope")
    assert storage.listdir("a") == ["b", "note.txt"] and storage.listdir("nope") == []
    assert storage.glob("a/**/*.parquet") == ["a/b/t.parquet"]
    with storage.open("a/note.txt") as f:
        assert f.read() == "héllo".encode()
    assert storage.join("a/note.txt").endswith("/a/note.txt")
    storage.remove("a/note.txt")
    storage.remove("a/note.txt")  # missing_ok
    with pytest.raises(StorageFileNotFoundError, match="note.txt"):
        storage.remove("a/note.txt", missing_ok=False)
    storage.remove("a", recursive=True)
    assert not storage.exists("a")
    with pytest.raises(StorageFileNotFoundError, match="gone.parquet"):
        storage.read_table("gone.parquet")
    with pytest.raises(StorageError, match="not a relative path"):
        storage.exists("../outside")


def test_writes_replace_whole_files_and_leave_no_temporaries(storage):
    storage.write_table(pa.table({"x": [1]}), "t.parquet")
    storage.write_table(pa.table({"x": [2, 3]}), "t.parquet")
    assert storage.read_table("t.parquet").column("x").to_pylist() == [2, 3]

    class Exploding:  # not a table: writing fails after the temporary file was opened
        pass

    with pytest.raises(AttributeError):  # pyarrow reads `.schema` of what it is given
        storage.write_table(Exploding(), "t.parquet")
    assert storage.read_table("t.parquet").column("x").to_pylist() == [2, 3]  # old bytes kept
    assert len(storage.fs.ls(storage.root, detail=False)) == 1  # and no temporary left


def test_staged_dir_replaces_a_folder_whole_and_an_error_leaves_nothing(storage, tmp_path):
    with storage.staged_dir("media/ep") as d:
        (d / "front.mp4").write_bytes(b"old-front")
        (d / "left.mp4").write_bytes(b"old-left")
    with storage.staged_dir("media/ep") as d:
        assert not any(d.iterdir())  # a fresh folder
        (d / "front.mp4").write_bytes(b"new-front")
    assert storage.listdir("media/ep") == ["front.mp4"]  # replaced whole: left.mp4 is gone
    assert storage.read_bytes("media/ep/front.mp4") == b"new-front"

    with pytest.raises(ValueError, match="encoder died"):
        with storage.staged_dir("media/ep") as d:
            (d / "front.mp4").write_bytes(b"half")
            raise ValueError("encoder died")
    assert storage.read_bytes("media/ep/front.mp4") == b"new-front"
    with pytest.raises(ValueError):
        with storage.staged_dir("media/other") as d:
            (d / "x.mp4").write_bytes(b"half")
            raise ValueError("no")
    assert not storage.exists("media/other")
    assert all(not n.startswith(".") for n in (p.rsplit("/", 1)[-1] for p in storage.fs.find(storage.root)))
    if storage.is_local:
        assert sorted(p.name for p in (storage.local_root / "media").iterdir()) == ["ep"]  # no hidden leftovers


def test_a_killed_writers_staging_folder_is_swept_and_a_live_ones_is_not(tmp_path):
    """Ctrl-C kills the workers mid-episode: their staging folders stay. The next ingest sweeps those no
    live process holds (a flock on the folder, taken before it gets its .tmp name), and nothing else."""
    from core.storage import local_staged_dir, sweep_stale_staging

    media = tmp_path / "media" / "amp"
    holder = (
        "import sys, time\n"
        "from pathlib import Path\n"
        "from core.storage import local_staged_dir\n"
        "with local_staged_dir(Path(sys.argv[1])) as tmp:\n"
        "    (tmp / 'front.mp4').write_bytes(b'half')\n"
        "    print(tmp, flush=True)\n"
        "    time.sleep(600)\n"
    )
    child = subprocess.Popen([sys.executable, "-c", holder, str(media / "ep0")], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None
        staging = Path(child.stdout.readline().strip())
        assert staging.parent == media and staging.name.startswith(".ep0.") and staging.name.endswith(".tmp")
        (media / ".notes.tmp").mkdir()  # not a name we give: never ours to delete
        (media / "ep1").mkdir()
        with local_staged_dir(media / "ep2") as mine:  # held by this process
            assert sweep_stale_staging(media) == 0  # the live writer's and this one's are held
            assert staging.is_dir() and mine.is_dir()
        child.kill()
        child.wait(timeout=30)
        assert staging.is_dir()  # killed: its folder stays ...
        assert sweep_stale_staging(media) == 1  # ... until the next sweep
        assert sorted(p.name for p in media.iterdir()) == [".notes.tmp", "ep1", "ep2"]
    finally:
        child.kill()


def test_put_file_and_local_path(storage, tmp_path):
    src = tmp_path / "clip.mp4"
    src.write_bytes(b"\x00mp4 bytes" * 100)
    storage.put_file(src, "media/clip.mp4")
    assert storage.read_bytes("media/clip.mp4") == src.read_bytes()
    assert storage.size("media/clip.mp4") == src.stat().st_size
    if storage.is_local:
        assert (storage.local_root / "media/clip.mp4").stat().st_ino == src.stat().st_ino  # hard link
    with storage.local_path("media/clip.mp4") as local:
        assert isinstance(local, Path) and local.read_bytes() == src.read_bytes()
        if storage.is_local:
            assert local == storage.local_root / "media/clip.mp4"
        kept = local
    if not storage.is_local:
        assert not kept.exists()  # the downloaded copy is removed
        with pytest.raises(StorageFileNotFoundError, match="missing.mp4"):
            with storage.local_path("missing.mp4"):
                pass


def test_locations_and_errors(tmp_path):
    local = Storage.at(tmp_path / "a")
    assert local.is_local and local.local_root == tmp_path / "a" and local.uri == str(tmp_path / "a")
    uri = Storage.at(f"file://{tmp_path}/b")
    assert uri.is_local and uri.local_root == tmp_path / "b" and uri.uri == f"file://{tmp_path}/b"
    mem = Storage.at(memory_uri())
    assert not mem.is_local and mem.process_local and mem.join("x/y").startswith("memory://")
    with pytest.raises(StorageError, match="not a local folder"):
        _ = mem.local_root
    with pytest.raises(StorageError, match=r"nosuchfs://bucket/ws: unknown filesystem protocol 'nosuchfs'"):
        Storage.at("nosuchfs://bucket/ws")
    try:
        import s3fs  # noqa: F401
    except ImportError:
        with pytest.raises(
            StorageError, match=r"s3://bucket/ws: the s3:// filesystem needs the package s3fs \(`pip install s3fs`\)"
        ):
            Storage.at("s3://bucket/ws")
    # The CLI turns it into a one-line error.
    assert cli(["view", "--list", "--workspace", "nosuchfs://bucket/ws"]) == 2


def test_workspace_on_remote_storage_has_no_local_paths():
    ws = Workspace(memory_uri())
    assert ws.uri.startswith("memory://") and not ws.is_local
    assert str(ws.episodes_path).endswith("/catalog/episodes")
    assert ws.episodes().num_rows == 0 and ws.failures().num_rows == 0
    with pytest.raises(Exception, match="not a local folder"):
        ws.path("frames/x.parquet")


# -- the catalog journal ----------------------------------------------------------------------------


def _episode_row(eid: str, content_hash: str = "sha256:1") -> dict:
    source, native = eid.split("/")
    row = dict.fromkeys(schemas.EPISODE.names)
    row.update(
        episode_id=eid, source=source, input_path=f"/in/{native}", content_hash=content_hash, cameras=[], subtasks=[]
    )
    return row


def _failure_row(eid: str, input_path: str, reason: str = "bad") -> dict:
    return {
        "source": "t",
        "input_path": input_path,
        "episode_id": eid,
        "stage": "ingest",
        "error": "E",
        "reason": reason,
        "failed_at": None,
    }


@pytest.mark.parametrize("where", ["local", "memory"])
def test_the_journal_commits_at_once_then_in_batches_and_forgets_failures(where, tmp_path):
    ws = Workspace(tmp_path / "ws" if where == "local" else memory_uri())
    ws.upsert_episodes([_episode_row("t/c")])
    ws.update_failures([_failure_row("t/a", "/in/a", "old"), _failure_row("t/z", "/in/z")], [])
    journal = ws.journal()
    journal.episode(_episode_row("t/b"), "/in/b")  # the run's first result: committed at once
    assert ws.episodes().column("episode_id").to_pylist() == ["t/b", "t/c"]
    version = ws.catalog_version()
    journal.failure(_failure_row("t/d", "/in/d"))
    journal.episode(_episode_row("t/a", "sha256:2"), "/in/a")  # a success forgets the old failure of its input
    journal.skipped("/in/z")  # so does a skip
    assert ws.catalog_version() == version  # batched: nothing committed yet
    journal.compact()
    episodes, failures = ws.episodes(), ws.failures()
    assert episodes.column("episode_id").to_pylist() == ["t/a", "t/b", "t/c"]
    assert ws.known_hashes()["t/a"] == "sha256:2"
    assert [f["episode_id"] for f in failures.to_pylist()] == ["t/d"]
    assert ws.catalog_version() == version + 1  # one commit for the batch (a replaced row: a merge)
    # an earlier version reads as it was
    assert ws.episodes(version=version).column("episode_id").to_pylist() == ["t/b", "t/c"]
    journal.compact()  # nothing left: no commit
    assert ws.catalog_version() == version + 1 and ws.episodes().equals(episodes)


def test_an_input_holding_several_episodes_keeps_a_failure_per_failed_episode(tmp_path):
    """A LeRobot v3.0 data file holds many episodes: a success of one forgets only its own failure, in
    the same batch or a later one, and a failure of the whole input (no episode) gives way to theirs."""
    ws = Workspace(tmp_path / "ws")
    ws.update_failures([_failure_row(None, "/in/f", "unreadable"), _failure_row("t/z", "/in/z")], [])
    journal = ws.journal()
    journal.failure(_failure_row("t/f1", "/in/f", "nan"))  # the run's first result: committed at once
    journal.failure(_failure_row("t/f2", "/in/f", "nan"))
    journal.episode(_episode_row("t/f0"), "/in/f")  # after its neighbours failed, in the same batch
    journal.compact()
    by_key = {(f["input_path"], f["episode_id"]): f["reason"] for f in ws.failures().to_pylist()}
    assert by_key == {("/in/f", "t/f1"): "nan", ("/in/f", "t/f2"): "nan", ("/in/z", "t/z"): "bad"}
    journal = ws.journal()  # a rerun: f0 unchanged, f1 fixed, f2 fails again
    journal.skipped("/in/f", "t/f0")
    journal.episode(_episode_row("t/f1"), "/in/f")
    journal.failure(_failure_row("t/f2", "/in/f", "still nan"))
    journal.compact()
    by_key = {(f["input_path"], f["episode_id"]): f["reason"] for f in ws.failures().to_pylist()}
    assert by_key == {("/in/f", "t/f2"): "still nan", ("/in/z", "t/z"): "bad"}
    assert sorted(ws.episodes().column("episode_id").to_pylist()) == ["t/f0", "t/f1"]


# -- 2. ingest into another filesystem ---------------------------------------------------------------


@pytest.fixture(scope="module")
def agibot_release(tmp_path_factory):
    root = tmp_path_factory.mktemp("agibot_storage")
    return S.write_sample_release(root / "release", [*AGIBOT_GOOD, AGIBOT_BAD], width=64, height=48)


def _catalog(ws: Workspace) -> tuple[list[dict], list[dict]]:
    episodes = ws.episodes().drop_columns(["ingested_at"]).to_pylist()
    failures = ws.failures().drop_columns(["failed_at"]).to_pylist()
    return episodes, failures


def _files(ws: Workspace) -> dict[str, str]:
    """Every frame table and media file (hidden temporaries aside) → sha256 of its bytes."""
    rels = [r for r in ws.storage.glob("**/*") if r.startswith(("frames/", "media/")) and not ws.storage.isdir(r)]
    return {r: hashlib.sha256(ws.storage.read_bytes(r)).hexdigest() for r in rels}


def assert_same_workspace(a: Workspace, b: Workspace) -> None:
    assert _catalog(a) == _catalog(b)
    files = _files(a)
    assert files and files == _files(b)
    for ep in a.episodes().to_pylist():
        assert a.read_table(ep["frames_path"]).equals(b.read_table(ep["frames_path"]))


def test_agibot_ingest_into_memory_local_and_file_uri_is_identical(agibot_release, tmp_path, capsys):
    args = ["ingest", "agibot", str(agibot_release), "--workers", "1", "--no-progress"]
    mem, local, file_uri = memory_uri(), tmp_path / "local", f"file://{tmp_path}/uri"
    for where in (mem, str(local), file_uri):
        assert cli([*args, "--workspace", where]) == 1  # the truncated episode fails, the rest are ingested
    err = capsys.readouterr().err
    assert f"failures recorded in {mem}/catalog/failures" in err
    ws_mem, ws_local, ws_uri = Workspace(mem), Workspace(local), Workspace(file_uri)
    assert len(ws_mem.episodes()) == len(AGIBOT_GOOD) and len(ws_mem.failures()) == 1
    assert_same_workspace(ws_mem, ws_local)
    assert_same_workspace(ws_uri, ws_local)
    assert (tmp_path / "uri" / "catalog" / "episodes" / "_delta_log").is_dir()  # file:// is the local folder
    # The viewer reads a remote workspace too (videos come as local copies for Rerun).
    from viewer import load_workspace_episode

    eid = f"agibot/{AGIBOT_GOOD[0].task_id}-{AGIBOT_GOOD[0].episode_id}"
    viewed = load_workspace_episode(ws_mem, eid)
    assert viewed.frames == AGIBOT_GOOD[0].frames and viewed.cameras
    for cam in viewed.cameras:
        assert cam.video_path.read_bytes() == ws_local.path(f"media/{eid}/{cam.role}.mp4").read_bytes()
    # A rerun skips everything, on every filesystem.
    assert cli([*args, "--workspace", mem]) == 1
    assert "ingested 0, skipped 8 (unchanged), failed 1" in capsys.readouterr().out
    # memory:// cannot be shared with worker processes: refused, not silently lost.
    assert (
        cli(["ingest", "agibot", str(agibot_release), "--workspace", memory_uri(), "--workers", "2", "--no-progress"])
        == 2
    )
    assert "use --workers 1" in capsys.readouterr().err


def test_amp_ingest_into_memory_equals_local(tmp_path):
    """AMP encodes its videos itself (its own staged write): same bytes on both filesystems. AV1 (the
    default): SVT-AV1 output is reproducible; libx264 with threads=auto is not always, run to run."""
    spec = SampleSpec(duration_s=1.2, width=160, height=120, seed=3)
    write_sample_bag(bag_path_for(tmp_path / "bags", "ep0", "ros1"), "ros1", spec)
    mem = memory_uri()
    for where in (mem, str(tmp_path / "ws")):
        assert (
            cli(["ingest", "amp", str(tmp_path / "bags"), "--workspace", where, "--workers", "1", "--no-progress"]) == 0
        )
    ws_mem = Workspace(mem)
    assert ws_mem.episodes().column("episode_id").to_pylist() == ["amp/ep0"]
    assert sorted(_files(ws_mem)) == [
        "frames/amp/ep0.parquet",
        *(f"media/amp/ep0/{r}.mp4" for r in sorted(schemas.CAMERA_ROLES)),
    ]
    assert_same_workspace(ws_mem, Workspace(tmp_path / "ws"))


# -- 3. a killed run resumes --------------------------------------------------------------------------


def test_killed_ingest_keeps_finished_episodes_and_resumes(agibot_release, tmp_path):
    from activescale.pipeline import run_ingest
    from ingest.agibot import plan_jobs
    from ingest.agibot.settings import load_config

    ws_dir = tmp_path / "killed"
    command = [
        sys.executable,
        "-m",
        "activescale.cli",
        "ingest",
        "agibot",
        str(agibot_release),
        "--workspace",
        str(ws_dir),
        "--workers",
        "1",
        "--no-progress",
    ]
    proc = subprocess.Popen(
        command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )
    log = ws_dir / "catalog" / "episodes" / "_delta_log"
    deadline = time.monotonic() + 120
    try:
        # a commit that adds a data file (not the creation of an empty table)
        while not (log.is_dir() and any(p.suffix == ".json" and '"add"' in p.read_text() for p in log.iterdir())):
            assert proc.poll() is None, f"the run ended before it could be killed: {proc.stderr.read().decode()}"
            assert time.monotonic() < deadline, "no episode was recorded in time"
            time.sleep(0.002)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver (and any worker): no cleanup runs
        proc.wait()
    assert proc.returncode == -signal.SIGKILL

    ws = Workspace(ws_dir)
    finished = set(ws.episodes().column("episode_id").to_pylist())
    everything = {f"agibot/{s.task_id}-{s.episode_id}" for s in AGIBOT_GOOD}
    assert finished and finished < everything, finished
    for eid in finished:  # a recorded episode's files are complete
        row = next(r for r in ws.episodes().to_pylist() if r["episode_id"] == eid)
        assert ws.read_table(row["frames_path"]).num_rows == row["frame_count"]
        assert all(ws.exists(c["media_path"]) for c in row["cameras"] if c["media_path"])
    mtimes = {eid: (ws_dir / ws.frames_relpath(eid)).stat().st_mtime_ns for eid in finished}

    # The rerun, with the same arguments: exactly the recorded episodes are skipped.
    jobs = plan_jobs([str(agibot_release)], ws, load_config(None))
    summary = run_ingest("agibot", jobs, ws, workers=1, progress=False)
    assert set(summary.skipped) == finished
    assert set(summary.ingested) == everything - finished
    assert [f["episode_id"] for f in summary.failed] == ["agibot/352-700102"]
    assert {eid: (ws_dir / ws.frames_relpath(eid)).stat().st_mtime_ns for eid in finished} == mtimes  # not redone

    reference = tmp_path / "uninterrupted"
    assert (
        cli(["ingest", "agibot", str(agibot_release), "--workspace", str(reference), "--workers", "1", "--no-progress"])
        == 1
    )
    assert_same_workspace(ws, Workspace(reference))
    assert ws.episodes().column("episode_id").to_pylist() == sorted(everything)  # sorted, as always
