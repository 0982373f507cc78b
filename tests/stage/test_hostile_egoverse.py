"""Issue 25 item 8a, EgoVerse: a `.zarr` group linked from outside ROOT, or a group holding a link out
of itself, is not read; one failure row each; the other groups equal a clean run's.

Groups are written by samples.egoverse with the real zarr v3 library.
"""

import os
import shutil

import pytest

from core.workspace import Workspace
from samples import egoverse
from tests.stage.hostile import ingest, rows, same_as_clean

SPEC = dict(frames=40, width=64, height=48, sentinel_frames=(5, 8), zero_frames=(10, 12), annotations=())
GOOD = "2026-03-15-14-22-10-000000"
OTHER = "2026-03-15-14-30-00-000000"


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("egoverse")
    for name in (GOOD, OTHER):
        egoverse.write_sample_episode(root / "pristine", egoverse.EpisodeSpec(name, **SPEC))
    clean = Workspace(root / "clean")
    shutil.copytree(root / "pristine" / f"{GOOD}.zarr", root / "alone" / f"{GOOD}.zarr")
    assert ingest("egoverse", [root / "alone"], clean.root) == 0
    return root, clean


def test_a_group_linked_from_outside_root_fails_alone(tmp_path, written):
    root, clean = written
    release = tmp_path / "release"
    shutil.copytree(root / "pristine" / f"{GOOD}.zarr", release / f"{GOOD}.zarr")
    os.symlink(root / "pristine" / f"{OTHER}.zarr", release / f"{OTHER}.zarr")
    os.symlink(release / f"{GOOD}.zarr", release / "again.zarr")  # inside ROOT: the same group, once
    ws = Workspace(tmp_path / "ws")
    assert ingest("egoverse", [release], ws.root) == 1
    (failure,) = ws.failures().to_pylist()
    assert failure["episode_id"] == f"egoverse/{OTHER}" and failure["error"] == "UnsafePathError"
    assert "outside" in failure["reason"] and str((root / "pristine").resolve()) in failure["reason"]
    assert set(rows(ws)) == {f"egoverse/{GOOD}"}
    same_as_clean(ws, clean, rows(ws))


def test_a_group_holding_a_link_out_of_itself_fails_alone(tmp_path, written):
    root, clean = written
    release = tmp_path / "release"
    for name in (GOOD, OTHER):
        shutil.copytree(root / "pristine" / f"{name}.zarr", release / f"{name}.zarr")
    meta = release / f"{OTHER}.zarr" / "zarr.json"  # the group's metadata: a link to another group's
    meta.unlink()
    os.symlink(root / "pristine" / f"{GOOD}.zarr" / "zarr.json", meta)
    ws = Workspace(tmp_path / "ws")
    assert ingest("egoverse", [release], ws.root) == 1
    (failure,) = ws.failures().to_pylist()
    assert failure["episode_id"] == f"egoverse/{OTHER}" and failure["error"] == "UnsafePathError"
    assert str(meta) in failure["reason"] and "outside the group" in failure["reason"]
    assert set(rows(ws)) == {f"egoverse/{GOOD}"}
    same_as_clean(ws, clean, rows(ws))
