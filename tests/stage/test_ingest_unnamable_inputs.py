"""A file or folder whose name is not valid UTF-8 fails its own episode, for every source.

The catalog and LeRobot store names as UTF-8 text, so such a name cannot be recorded; it used to end a
whole run with UnicodeEncodeError after media were written. Each case writes a clean release with the
source's sample writer, ingests it, then renames one input to bytes that are not UTF-8 and ingests
again: that episode fails (named, with `\\x` escapes), the others equal the clean run's, exactly.
"""

import os
import shutil
from pathlib import Path

import pytest

from activescale.cli import main as cli
from core.workspace import Workspace
from samples import agibot, egolive, egoverse, robocoin


def rename_to_bytes(path: Path, name: bytes) -> None:
    os.rename(os.fsencode(str(path)), os.fsencode(str(path.parent)) + b"/" + name)


def robocoin_release(root: Path):
    for name in ("kitchen", "shelf"):
        robocoin.write_sample_dataset(root / name, episodes=1, frames=40, fps=10)
    return root, lambda: rename_to_bytes(root / "shelf", b"shelf_\xff"), {"robocoin/shelf-000000"}


def egolive_release(root: Path):
    egolive.write_sample_release(root, [egolive.EpisodeSpec("episode_0001"), egolive.EpisodeSpec("episode_0002")])
    return root, lambda: rename_to_bytes(root / "episode_0002", b"episode_\xff"), {"egolive/episode_0002"}


def egoverse_release(root: Path):
    hashes = ["2026-03-15-14-22-10-000000", "2026-03-15-14-30-00-000000"]
    for h in hashes:
        egoverse.write_sample_episode(root, egoverse.EpisodeSpec(h, frames=60, width=64, height=48))
    return root, lambda: rename_to_bytes(root / f"{hashes[1]}.zarr", b"2026-03-15-\xff.zarr"), {f"egoverse/{hashes[1]}"}


def agibot_release(root: Path):
    """Two episodes in shards of their own (as the Hub splits a task), so one shard can be renamed."""
    specs = [agibot.EpisodeSpec(390, 648640, 30), agibot.EpisodeSpec(390, 648641, 30)]
    agibot.write_sample_release(root, specs[:1], width=64, height=48, packed=True)
    other = agibot.write_sample_release(root.parent / "second", specs[1:], width=64, height=48, packed=True)
    for kind in ("observations", "proprio_stats", "parameters"):
        shutil.move(other / kind / "648641-648641.tar", root / kind / "648641-648641.tar")
    (root / "task_info" / "task_390.json").write_text(__import__("json").dumps(agibot.task_info(390, specs)))
    shard = root / "observations" / "648641-648641.tar"
    return root, lambda: rename_to_bytes(shard, b"648641-\xff.tar"), {"agibot/390-648641"}


RELEASES = {"robocoin": robocoin_release, "egolive": egolive_release, "egoverse": egoverse_release}
RELEASES["agibot"] = agibot_release


def ingest(source: str, root: Path, ws: Workspace) -> int:
    return cli(["ingest", source, str(root), "--workspace", str(ws.root), "--workers", "1", "--no-progress"])


@pytest.mark.parametrize("source", sorted(RELEASES))
def test_a_name_that_is_not_utf8_fails_its_episode_alone(tmp_path, source):
    root, break_name, broken_ids = RELEASES[source](tmp_path / "release" / source)
    clean = Workspace(tmp_path / "clean")
    assert ingest(source, root, clean) == 0
    clean_rows = {r["episode_id"]: r for r in clean.episodes().to_pylist()}
    assert broken_ids < set(clean_rows)

    break_name()
    ws = Workspace(tmp_path / "ws")
    for _ in range(2):  # and on the rerun: the catalog stays readable, the failure is the same
        assert ingest(source, root, ws) == 1
        rows = {r["episode_id"]: r for r in ws.episodes().to_pylist()}
        assert set(rows) == set(clean_rows) - broken_ids
        failures = ws.failures().to_pylist()
        assert len(failures) == len(broken_ids), failures
        for failure in failures:
            assert "\\xff" in failure["reason"] and "not valid UTF-8" in failure["reason"], failure["reason"]
    for eid, row in rows.items():  # the others: the clean run's frame tables and media, byte for byte
        assert ws.path(row["frames_path"]).read_bytes() == clean.path(clean_rows[eid]["frames_path"]).read_bytes()
        media = sorted(p.relative_to(ws.root) for p in ws.path(f"media/{eid}").rglob("*") if p.is_file())
        assert media and all((ws.root / m).read_bytes() == (clean.root / m).read_bytes() for m in media)
        assert row["content_hash"] == clean_rows[eid]["content_hash"]
    for eid in broken_ids:  # nothing of the failed episode is left in the workspace
        assert not ws.path(ws.frames_relpath(eid)).exists() and not ws.path(ws.media_relpath(eid)).exists()
