"""Export as pieces + one writer (issue 9): same shards on any storage, and a killed export resumes.

1. A workspace and an export on fsspec's `memory://` (no local path anywhere) give the same files,
   byte for byte, as a local workspace exported to a local folder.
2. A real `activescale export lerobot` process is SIGKILLed once its first episode piece is written;
   the rerun with the same arguments reuses the finished pieces (they are not redone) and ends with
   exactly the files of an uninterrupted export.
"""

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pyarrow.parquet as pq
import pytest

import export.ownership as ownership
from activescale.cli import main as cli
from activescale.pipeline import export_lerobot
from core.storage import Storage
from samples.agibot import EpisodeSpec, write_sample_release
from tests import helpers

REPO = Path(__file__).resolve().parents[2]
EPISODES = [EpisodeSpec(390, 100 + i, 36 + 2 * i) for i in range(6)]


@pytest.fixture(scope="module")
def release(tmp_path_factory):
    return write_sample_release(tmp_path_factory.mktemp("release") / "agibot", EPISODES, width=64, height=48)


@pytest.fixture(scope="module")
def local_ws(release, tmp_path_factory):
    ws = tmp_path_factory.mktemp("local") / "ws"
    assert cli(["ingest", "agibot", str(release), "--workspace", str(ws), "--workers", "1", "--no-progress"]) == 0
    return ws


def files_of(store: Storage, prefix: str = "") -> dict[str, str]:
    """sha256 of every file under `prefix` (hidden names included), by relative path."""
    out = {}
    base = store.fs._strip_protocol(store.join(prefix)).rstrip("/")
    for path in store.fs.find(base):
        rel = path[len(base) + 1 :]
        with store.fs.open(path, "rb") as f:
            out[rel] = hashlib.sha256(f.read()).hexdigest()
    return out


def test_memory_workspace_and_export_equal_local_ones_byte_for_byte(release, local_ws, tmp_path):
    mem = f"memory://activescale-{uuid.uuid4().hex[:8]}"
    assert cli(["ingest", "agibot", str(release), "--workspace", f"{mem}/ws", "--workers", "1", "--no-progress"]) == 0
    assert helpers.export_lerobot(f"{mem}/ws", f"{mem}/export", workers=1) == 0
    assert helpers.export_lerobot(local_ws, tmp_path / "export") == 0
    remote, local = (
        files_of(Storage.at(f"{mem}/export/mixture")),
        files_of(Storage.at(str(tmp_path / "export" / "mixture"))),
    )
    assert sorted(remote) == sorted(local) and "mixture.json" in local and "agibot-0000/meta/info.json" in local
    assert remote == local
    # More than one process cannot see memory://: refused before anything runs, not silently lost.
    assert helpers.export_lerobot(f"{mem}/ws", f"{mem}/export2", workers=2) == 2


def test_killed_export_reuses_finished_pieces_and_resumes_to_the_same_files(local_ws, tmp_path):
    out = tmp_path / "killed"
    # --resize re-encodes every camera of every episode: slow enough to be killed in the middle.
    args = [
        "export",
        "lerobot",
        "--workspace",
        str(local_ws),
        "--out",
        str(out),
        "--resize",
        "32x32",
        "--workers",
        "1",
        "--no-progress",
    ]
    proc = subprocess.Popen(
        [sys.executable, "-m", "activescale.cli", *args],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    pieces = out / "mixture" / ownership.PIECES
    deadline = time.monotonic() + 120
    try:
        while not list(pieces.glob("*/*/piece.json")):
            assert proc.poll() is None, f"the export ended before it could be killed: {proc.stderr.read().decode()}"
            assert time.monotonic() < deadline, "no piece was written in time"
            time.sleep(0.002)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # no cleanup runs
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "mixture" / "mixture.json").exists() and not (out / "mixture" / "agibot-0000").exists()
    finished = {p.parent for p in pieces.glob("*/*/piece.json")}
    assert 0 < len(finished) < len(EPISODES)
    # The re-encoded videos of the finished pieces, kept by inode: the shard links a piece's video, so a
    # reused piece's video is the very file in the shard, and a redone one is a new file.
    kept = tmp_path / "kept"
    kept.mkdir()
    for piece in finished:
        os.link(piece / "front.mp4", kept / f"{piece.name}.mp4")

    assert cli(args) == 0  # (the re-encodes run in a child process: observed through the files they leave)
    assert not pieces.exists()
    shard = out / "mixture" / "agibot-0000" / "videos" / "observation.images.front" / "chunk-000"
    for piece in finished:  # reused as they were, not redone
        assert os.path.samefile(shard / f"file-{int(piece.name):03d}.mp4", kept / f"{piece.name}.mp4")

    reference = tmp_path / "uninterrupted"
    assert cli([*args[:5], str(reference), *args[6:]]) == 0
    assert files_of(Storage.at(str(out / "mixture"))) == files_of(Storage.at(str(reference / "mixture")))
    manifest = json.loads((out / "mixture" / "mixture.json").read_text())
    assert [s["episodes"] for s in manifest["shards"]] == [len(EPISODES)]


@pytest.mark.parametrize("options", [[], ["--resize", "32x32"]], ids=["linked", "reencoded"])
def test_export_on_ray_gives_the_local_files(ray_session, local_ws, tmp_path, options):
    for executor, workers in (("local", "1"), ("ray", "2")):
        argv = [
            "export",
            "lerobot",
            "--workspace",
            str(local_ws),
            "--out",
            str(tmp_path / executor),
            *options,
            "--shard-frames",
            "90",
        ]
        assert cli([*argv, "--executor", executor, "--workers", workers, "--no-progress"]) == 0
    local, on_ray = (files_of(Storage.at(str(tmp_path / e / "mixture"))) for e in ("local", "ray"))
    assert len([f for f in local if f.endswith("meta/info.json")]) > 1  # several shards, each from several pieces
    assert on_ray == local


def test_an_episode_that_fails_on_ray_is_reported_as_locally_and_only_its_shard_is_missing(
    ray_session, local_ws, tmp_path
):
    import shutil

    from core.workspace import Workspace

    broken = tmp_path / "ws"
    shutil.copytree(local_ws, broken)
    ws = Workspace(broken)
    victim = ws.episodes().to_pylist()[2]
    (broken / next(c["media_path"] for c in victim["cameras"] if c["media_path"])).unlink()
    results = {}
    for executor, workers in (("local", 1), ("ray", 2)):
        summary = export_lerobot(
            ws, tmp_path / executor, "mixture", shard_frames=90, executor=executor, workers=workers, progress=False
        )
        results[executor] = summary
        assert not summary.ok and not (tmp_path / executor / "mixture" / "mixture.json").exists()
    assert results["ray"].failed == results["local"].failed
    (failure,) = results["local"].failed
    assert failure["episode_id"] == victim["episode_id"] and "media file missing" in failure["reason"]
    written = {s["name"] for s in results["local"].shards}
    assert failure["shard"] not in written and written == {s["name"] for s in results["ray"].shards} and written
    for executor in ("local", "ray"):  # the whole shards are in place, the broken one is not; the failure is on disk
        folder = tmp_path / executor / "mixture"
        assert {p.name for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")} == written
        recorded = pq.read_table(folder / ownership.FAILURES).to_pylist()
        assert [(r["episode_id"], r["stage"], r["error"], r["reason"]) for r in recorded] == [
            (failure["episode_id"], "export", failure["error"], failure["reason"])
        ]
    # Fixed input: the rerun writes the missing shard, keeps the others, and forgets the failure.
    shutil.copyfile(
        local_ws / next(c["media_path"] for c in victim["cameras"] if c["media_path"]),
        broken / next(c["media_path"] for c in victim["cameras"] if c["media_path"]),
    )
    summary = export_lerobot(ws, tmp_path / "local", "mixture", shard_frames=90, progress=False)
    assert summary.ok and {s["name"] for s in summary.shards if s["kept"]} == written
    assert (
        not (tmp_path / "local" / "mixture" / ownership.FAILURES).exists()
        and (tmp_path / "local" / "mixture" / "mixture.json").exists()
    )
