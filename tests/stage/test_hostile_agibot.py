"""Issue 25, AgiBot World: input files copied, never hard-linked (5b); a task_info nested 100,000 deep
fails its task alone (16c); a zero-filled or zero-padded `.tar` shard is named with what is wrong
(21a); links out of ROOT are refused (8a).

Releases are written in the real layout by samples.agibot (h5py, PyAV, tarfile); each bad case is
compared with a clean run of the same release.
"""

import os
import shutil
import time

import pytest

from core.workspace import Workspace
from samples import agibot
from tests.stage.hostile import ingest, rows, same_as_clean

W, H, N = 64, 48, 30
SPECS = [agibot.EpisodeSpec(390, 648640, N), agibot.EpisodeSpec(391, 648650, N)]
KEPT = "agibot/390-648640"  # the episode every case leaves alone
BROKEN = "agibot/391-648650"
SPARSE_GIB = 20


@pytest.fixture(scope="module")
def extracted(tmp_path_factory):
    root = tmp_path_factory.mktemp("agibot")
    release = agibot.write_sample_release(root / "pristine", SPECS, width=W, height=H)
    clean = Workspace(root / "clean")
    assert ingest("agibot", [release], clean.root) == 0
    return release, clean


@pytest.fixture(scope="module")
def packed(tmp_path_factory):
    """Each episode in shards of its own (as the Hub splits a release), so one shard can be broken."""
    root = tmp_path_factory.mktemp("agibot_packed")
    release = agibot.write_sample_release(root / "pristine", SPECS[:1], width=W, height=H, packed=True)
    other = agibot.write_sample_release(root / "second", SPECS[1:], width=W, height=H, packed=True)
    for kind in ("observations", "proprio_stats", "parameters"):
        shutil.move(other / kind / "648650-648650.tar", release / kind / "648650-648650.tar")
    shutil.copy(other / "task_info" / "task_391.json", release / "task_info" / "task_391.json")
    clean = Workspace(root / "clean")
    assert ingest("agibot", [release], clean.root) == 0
    return release, clean


def copied(tmp_path, release):
    out = tmp_path / "release"
    shutil.copytree(release, out, symlinks=True)
    return out


def test_input_videos_are_copied_never_hard_linked(tmp_path, extracted):
    """5b: the workspace's mp4 holds the source's bytes in a file of its own: writing it leaves the
    user's download as it was."""
    release = copied(tmp_path, extracted[0])
    ws = Workspace(tmp_path / "ws")
    assert ingest("agibot", [release], ws.root) == 0
    for eid, row in rows(ws).items():
        task, episode = eid.split("/")[1].split("-")
        for camera in (c for c in row["cameras"] if c["media_path"]):
            placed = ws.path(camera["media_path"])
            name = {"front": "head_color", "left_wrist": "hand_left_color", "right_wrist": "hand_right_color"}
            source = release / "observations" / task / episode / "videos" / f"{name[camera['role']]}.mp4"
            original = source.read_bytes()
            assert placed.read_bytes() == original
            assert not os.path.samefile(placed, source) and os.stat(source).st_nlink == 1
            with open(placed, "r+b") as f:  # a tool that edits in place
                f.write(b"\0" * 16)
            assert source.read_bytes() == original


def test_a_task_info_nested_too_deeply_fails_that_task_alone(tmp_path, extracted):
    """16c: `task_391.json` nested 100,000 deep aborted the run (RecursionError)."""
    release, clean = extracted
    release = copied(tmp_path, release)
    (release / "task_info" / "task_391.json").write_text("[" * 100_000 + "]" * 100_000)
    ws = Workspace(tmp_path / "ws")
    assert ingest("agibot", [release], ws.root) == 1
    (failure,) = ws.failures().to_pylist()
    assert failure["episode_id"] == BROKEN and failure["error"] == "ReleaseFileError"
    assert "task_391.json" in failure["reason"] and "nested too deeply" in failure["reason"]
    assert set(rows(ws)) == {KEPT}
    same_as_clean(ws, clean, [KEPT], content_hash=False)


def test_a_zero_filled_shard_is_named_with_what_is_wrong(tmp_path, packed):
    """21a: a 20 GiB zero file (sparse: nothing written) in place of a shard: a failure row for the
    shard saying its header is zeros, in seconds (never read whole); the other shards as clean."""
    release, clean = packed
    release = copied(tmp_path, release)
    shard = release / "observations" / "648650-648650.tar"
    shard.unlink()
    with open(shard, "wb") as f:
        f.truncate(SPARSE_GIB << 30)
    ws = Workspace(tmp_path / "ws")
    began = time.monotonic()
    assert ingest("agibot", [release], ws.root) == 1
    assert time.monotonic() - began < 60
    failures = {f["input_path"]: f for f in ws.failures().to_pylist()}
    row = failures[str(shard)]
    assert row["error"] == "ReleaseFileError" and "zeros where a tar header should be" in row["reason"]
    assert str(shard) in row["reason"]
    assert KEPT in rows(ws)
    same_as_clean(ws, clean, [KEPT], content_hash=False)


def test_a_shard_padded_with_zeros_is_reported_and_its_members_kept(tmp_path, packed):
    """21a: a shard whose download was preallocated and never finished (a whole tar, then zeros to
    20 GiB): its episodes that are whole are ingested, the shard gets a failure row saying where its
    archive ends."""
    release, clean = packed
    release = copied(tmp_path, release)
    shard = release / "observations" / "648650-648650.tar"
    size = shard.stat().st_size
    os.truncate(shard, SPARSE_GIB << 30)
    ws = Workspace(tmp_path / "ws")
    assert ingest("agibot", [release], ws.root) == 1
    (failure,) = ws.failures().to_pylist()
    assert failure["input_path"] == str(shard) and failure["error"] == "ReleaseFileError"
    assert "archive ends at byte" in failure["reason"] and f"of {SPARSE_GIB << 30:,}" in failure["reason"]
    assert size < SPARSE_GIB << 30
    assert set(rows(ws)) == set(rows(clean))
    same_as_clean(ws, clean, rows(clean), content_hash=False)


def test_links_out_of_root_are_refused(tmp_path, extracted):
    """8a: a task folder that is a link to outside ROOT, and an episode's video that is one: neither is
    read; each gets a failure row naming the link; the rest equals the clean run's."""
    release, clean = extracted
    outside = copied(tmp_path / "elsewhere", release)
    release = copied(tmp_path, release)
    for kind in ("observations", "proprio_stats", "parameters"):  # task 391's folders: links out
        shutil.rmtree(release / kind / "391")
        os.symlink(outside / kind / "391", release / kind / "391")
    ws = Workspace(tmp_path / "ws")
    assert ingest("agibot", [release], ws.root) == 1
    failures = ws.failures().to_pylist()
    assert {f["input_path"] for f in failures} == {
        str(release / k / "391") for k in ("observations", "parameters", "proprio_stats")
    }
    assert all("is a link to" in f["reason"] and "outside" in f["reason"] for f in failures)
    assert {f["episode_id"] for f in failures} == {
        f"agibot/unsafe-{k}-391" for k in ("observations", "parameters", "proprio_stats")
    }
    assert set(rows(ws)) == {KEPT}
    same_as_clean(ws, clean, [KEPT], content_hash=False)

    video = release / "observations" / "390" / "648640" / "videos" / "head_color.mp4"
    video.unlink()
    os.symlink(outside / "observations" / "390" / "648640" / "videos" / "head_color.mp4", video)
    ws = Workspace(tmp_path / "ws2")
    assert ingest("agibot", [release], ws.root) == 1
    by_id = {f["episode_id"]: f for f in ws.failures().to_pylist()}
    assert by_id[KEPT]["error"] == "TarMemberError" and str(video) in by_id[KEPT]["reason"]
    assert not ws.path(ws.media_relpath(KEPT)).exists()
