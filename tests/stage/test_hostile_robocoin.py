"""Issue 25, RoboCOIN: hostile metadata fails its dataset alone (7, 11, 21b), links out of ROOT are
refused (8a), a user's platform table keyed by an alias overrides the entry it names (27), a long task
text neither stalls ingest nor bloats the catalog (17).

Each case writes a good dataset and a bad one with the sample writer (LeRobot v2.1: pyarrow parquet,
PyAV mp4, json/jsonl meta), breaks the bad one's metadata the way the issue found, ingests both, and
checks the exit code, the bad dataset's failure row, and that the good dataset's catalog row, frame
table and media equal ingesting it alone.
"""

import json
import logging
import os
import shutil
import time

import pytest

from core.paths import PathTemplateError, check_path_template
from core.workspace import Workspace
from ingest.robocoin.settings import load_platforms
from ingest.writer import TEXT_MAX_CHARS, EpisodeMeta
from samples import robocoin
from tagging import match_words, shipped_lexicon, tag_episode
from tests.stage.hostile import ingest, rows, same_as_clean

GOOD = "alpha_bot_2_good"
BAD = "alpha_bot_2_bad"


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """A good dataset ingested alone (the clean run), and a pristine bad one to break per case."""
    root = tmp_path_factory.mktemp("robocoin")
    robocoin.write_sample_dataset(root / "pristine" / GOOD, episodes=1, frames=30, fps=10)
    robocoin.write_sample_dataset(root / "pristine" / BAD, episodes=1, frames=30, fps=10, seed=1)
    clean = Workspace(root / "clean")
    assert ingest("robocoin", [root / "pristine" / GOOD], clean.root) == 0
    return root, clean


def release(tmp_path, written):
    root, _ = written
    out = tmp_path / "release"
    shutil.copytree(root / "pristine", out, symlinks=True)
    return out


def edit_info(dataset, **changes):
    path = dataset / "meta" / "info.json"
    info = json.loads(path.read_text())
    info.update(changes)
    path.write_text(json.dumps(info))


def nested_info(dataset):
    deep = "[" * 100_000 + "]" * 100_000
    (dataset / "meta" / "info.json").write_text('{"codebase_version": "v2.1", "fps": 10, "features": ' + deep + "}")


HOSTILE = {
    # name: (how the bad dataset is broken, words of the failure reason)
    "template_traversal": (
        lambda d: edit_info(d, data_path="{episode_index.__class__.__mro__[1].__subclasses__}"),
        "only episode_chunk, episode_index may appear",
    ),
    "template_width": (lambda d: edit_info(d, data_path="{episode_index:0400000000d}"), "at most 20 digits"),
    "template_attribute": (lambda d: edit_info(d, video_path="{episode_index.x}/{video_key}.mp4"), "{episode_index.x}"),
    "template_nul": (lambda d: edit_info(d, data_path="data/\x00{episode_index}.parquet"), "holds a NUL"),
    "fps_nan": (lambda d: edit_info(d, fps=float("nan")), "fps is nan"),
    "fps_inf": (lambda d: edit_info(d, fps=float("inf")), "fps is inf"),
    "info_nested": (nested_info, "nested too deeply"),
    "episodes_empty": (lambda d: (d / "meta" / "episodes.jsonl").write_text(""), "lists no episodes"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_metadata_fails_its_dataset_alone(tmp_path, written, case):
    """7, 11, 21b: a named failure row for the bad dataset, exit 1, the good dataset as if alone."""
    _, clean = written
    rel = release(tmp_path, written)
    breaks, words = HOSTILE[case]
    breaks(rel / BAD)
    ws = Workspace(tmp_path / "ws")
    began = time.monotonic()
    assert ingest("robocoin", [rel], ws.root) == 1
    assert time.monotonic() - began < 60  # the 0400000000d width took 155 s and 16 GB
    (failure,) = ws.failures().to_pylist()
    assert failure["episode_id"] == f"robocoin/{BAD}" and failure["error"] == "DatasetLayoutError", failure
    assert words in failure["reason"] and str(rel / BAD / "meta") in failure["input_path"], failure["reason"]
    assert set(rows(ws)) == set(rows(clean))
    same_as_clean(ws, clean, rows(clean))


def test_a_dataset_linked_from_outside_root_fails_alone(tmp_path, written):
    """8a: ROOT/<link> -> a dataset outside ROOT: not read, one failure row naming the link."""
    root, clean = written
    rel = tmp_path / "release"
    shutil.copytree(root / "pristine" / GOOD, rel / GOOD)
    os.symlink(root / "pristine" / BAD, rel / BAD)
    ws = Workspace(tmp_path / "ws")
    assert ingest("robocoin", [rel], ws.root) == 1
    (failure,) = ws.failures().to_pylist()
    assert failure["episode_id"] == f"robocoin/{BAD}" and failure["input_path"] == str(rel / BAD)
    assert "outside" in failure["reason"] and str((root / "pristine" / BAD).resolve()) in failure["reason"]
    same_as_clean(ws, clean, rows(clean))
    assert set(rows(ws)) == set(rows(clean))


@pytest.mark.parametrize(
    "template, ok",
    [
        ("data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet", True),
        ("videos/{video_key}/{episode_index}.mp4", True),
        ("data/chunk-{chunk_index:03d}/file-{file_index:020d}.parquet", True),  # v3.0's fields
        ("{episode_index:021d}", False),
        ("{episode_index:>6}", False),
        ("{video_key:>6}", False),
        ("{episode_index!r}", False),
        ("{episode_index[0]}", False),
        ("{0}", False),
        ("{}", False),
        ("{episode_index:{video_key}}", False),
        ("data/{episode_index", False),
        ("{task}", False),
    ],
)
def test_the_template_rule(template, ok):
    """7: the one rule `ingest lerobot` will reuse (core.paths)."""
    if ok:
        assert check_path_template(template, "info.json data_path") == template
    else:
        with pytest.raises(PathTemplateError, match="info.json data_path"):
            check_path_template(template, "info.json data_path")


def test_a_user_table_keyed_by_a_shipped_alias_overrides_that_platform(tmp_path, written):
    """27: [platform.Unitree_G1_Inspire] (an alias of the shipped G1edu-u3) was refused with "names both
    platform"; it now overrides G1edu-u3 (here: cameras, a table replaced whole)."""
    dataset = robocoin.write_sample_dataset(
        tmp_path / "G1edu-u3_press", robot_type="Unitree_G1_Inspire", episodes=1, frames=30, fps=10
    )
    user = tmp_path / "platforms.toml"
    user.write_text('[platform.Unitree_G1_Inspire]\ncameras.front = "observation.images.cam_high_rgb"\n')
    platform = load_platforms(user).by_robot_type("Unitree_G1_Inspire")
    assert platform.name == "G1edu-u3" and platform.cameras == (("front", ("observation.images.cam_high_rgb",)),)
    assert load_platforms(user).by_robot_type("unitree_g1") == platform  # its other aliases still name it
    shipped, ws = Workspace(tmp_path / "shipped"), Workspace(tmp_path / "ws")
    assert ingest("robocoin", [dataset], shipped.root) == 0
    assert ingest("robocoin", [dataset], ws.root, ["--settings", user]) == 0
    placed = lambda w: [c["role"] for r in rows(w).values() for c in r["cameras"] if c["media_path"]]  # noqa: E731
    assert placed(shipped) == ["front", "left_wrist", "right_wrist"] and placed(ws) == ["front"]


def test_a_megabyte_task_text_ingests_quickly_and_is_kept_bounded(tmp_path, written, caplog):
    """17: tags of a 1 MB task text in a few seconds (the matcher was quadratic: 400 KB took 34 s), the
    text kept in the catalog cut to TEXT_MAX_CHARS with a warning; tags equal the matcher's on a short text."""
    rel = release(tmp_path, written)
    shutil.rmtree(rel / BAD)
    long_task = ("put the cup in the kitchen sink at the coffee shop " * 20_000)[:1_000_000]
    tasks = rel / GOOD / "meta" / "tasks.jsonl"
    lines = [json.loads(line) for line in tasks.read_text().splitlines() if line.strip()]
    tasks.write_text("".join(json.dumps({**row, "task": long_task}) + "\n" for row in lines))
    ws = Workspace(tmp_path / "ws")
    began = time.monotonic()
    assert ingest("robocoin", [rel], ws.root) == 0
    assert time.monotonic() - began < 30
    (row,) = rows(ws).values()
    assert row["task"] == long_task[:TEXT_MAX_CHARS]
    with caplog.at_level(logging.WARNING):  # the warning (said by the worker, which may be another process)
        meta = EpisodeMeta(row["episode_id"], "robocoin", "alpha_bot_2", 10, long_task, "", "", "", "", "")
    assert meta.task == row["task"]
    assert f"task text of 1000000 characters is cut to the first {TEXT_MAX_CHARS}" in caplog.text
    kept = tag_episode(row["scene_text"], row["task"], row["subtasks"])  # the tags of the text kept
    assert (row["scene_tags"], row["activity_tags"]) == (kept["scene_tags"], kept["activity_tags"])
    lexicon = shipped_lexicon()
    assert match_words(lexicon, "scene", "coffee shop kitchen shop") == {
        "restaurant": ["coffee shop"],
        "kitchen": ["kitchen"],
        "retail": ["shop"],
    }
