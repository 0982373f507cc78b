"""Issue 25, EgoLive: `[files]` names confined to the episode folder (6), links out refused (8a).

Fixtures are the sample writer's episode folders (PyAV, h5py); each bad case is compared with a clean
run of the same release without it.
"""

import os
from pathlib import Path

import pytest

from core.workspace import Workspace
from samples import egolive
from tests.stage.hostile import ingest, rows, same_as_clean

GOOD = ["episode_0001", "episode_0002"]


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    root = tmp_path_factory.mktemp("egolive_clean")
    release = egolive.write_sample_release(root / "release", [egolive.EpisodeSpec(n, 40) for n in GOOD])
    ws = Workspace(root / "ws")
    assert ingest("egolive", [release], ws.root) == 0
    return release, ws


def layout(tmp_path: Path, **files: str) -> Path:
    path = tmp_path / "layout.toml"
    path.write_text("[files]\n" + "".join(f"{k} = {v!r}\n" for k, v in files.items()))
    return path


@pytest.mark.parametrize(
    "key, name",
    [
        ("meta", "../../../../../../etc/passwd"),
        ("left_video", "/abs/elsewhere/episode_0002/left.mp4"),
        ("calib", "sub/../../calib.json"),
    ],
)
def test_a_files_name_outside_the_episode_folder_is_a_layout_error(tmp_path, clean, capsys, key, name):
    """6: refused when the layout is read (exit 2, naming the key), before any episode is touched."""
    release, _ = clean
    ws = Workspace(tmp_path / "ws")
    assert ingest("egolive", [release], ws.root, ["--settings", layout(tmp_path, **{key: name})]) == 2
    err = capsys.readouterr().err
    assert f"[files].{key}" in err and "inside the episode folder" in err, err
    assert "root:" not in err  # /etc/passwd was not opened and parsed
    assert not ws.root.exists() or ws.episodes().num_rows == 0


def test_a_files_link_to_another_episode_fails_that_episode_alone(tmp_path, clean):
    """6: a `[files]` file that is a link out of its folder (to another episode's video): refused for
    its episode; the other episodes equal the clean run's."""
    _, clean_ws = clean
    release = egolive.write_sample_release(
        tmp_path / "release", [egolive.EpisodeSpec(n, 40) for n in [*GOOD, "episode_0003"]]
    )
    stolen = release / "episode_0003" / "left.mp4"
    stolen.unlink()
    stolen.symlink_to(release / "episode_0001" / "left.mp4")
    ws = Workspace(tmp_path / "ws")
    assert ingest("egolive", [release], ws.root) == 1
    (failure,) = ws.failures().to_pylist()
    assert failure["episode_id"] == "egolive/episode_0003" and failure["error"] == "UnsafePathError"
    assert "[files].left_video" in failure["reason"] and "outside" in failure["reason"]
    assert set(rows(ws)) == {f"egolive/{n}" for n in GOOD}
    same_as_clean(ws, clean_ws, rows(ws))


def test_an_episode_folder_linked_from_outside_root_fails_alone(tmp_path, clean):
    """8a: ROOT/episode_0009 -> a folder outside ROOT: not followed, one failure row; the others equal
    the clean run's. A link inside ROOT to a folder inside ROOT is the same episode, read once."""
    _, clean_ws = clean
    release = egolive.write_sample_release(tmp_path / "release", [egolive.EpisodeSpec(n, 40) for n in GOOD])
    outside = egolive.write_sample_release(tmp_path / "outside", [egolive.EpisodeSpec("episode_0009", 40)])
    os.symlink(outside / "episode_0009", release / "episode_0009")
    os.symlink(release / "episode_0001", release / "episode_0001_again")
    ws = Workspace(tmp_path / "ws")
    assert ingest("egolive", [release], ws.root) == 1
    (failure,) = ws.failures().to_pylist()
    assert failure["episode_id"] == "egolive/episode_0009" and failure["error"] == "UnsafePathError"
    assert "outside" in failure["reason"] and str(outside.resolve()) in failure["reason"]
    assert set(rows(ws)) == {f"egolive/{n}" for n in GOOD}
    same_as_clean(ws, clean_ws, rows(ws))
    assert ingest("egolive", [outside], ws.root) == 0  # as a ROOT of its own it is read
