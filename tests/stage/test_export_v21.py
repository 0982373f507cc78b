"""`export lerobot --format v2.1` on a five-source sample export (issue 28): the layout openpi and GR00T
read, which LeRobot's own converter turns into the values of the v3.0 export of the same workspace."""

import json
import os
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
from lerobot.datasets import LeRobotDataset
from lerobot.scripts.convert_dataset_v21_to_v30 import convert_dataset

import schemas
from activescale.cli import main as cli
from export.check import check_export
from tests.helpers import export_lerobot, ingest_five_sources

VECTORS = [*schemas.EXPORT_FEATURES.values(), "timestamp", "frame_index", "episode_index", "index", "task_index"]


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    root = tmp_path_factory.mktemp("v21")
    ingest_five_sources(root, root / "ws")
    assert export_lerobot(root / "ws", root / "export", name="v30") == 0
    assert export_lerobot(root / "ws", root / "export", name="v21", format="v2.1") == 0
    return root, root / "export" / "v30", root / "export" / "v21"


@pytest.fixture(scope="module")
def converted(exports):
    """Every v2.1 shard converted by LeRobot's converter (a hard-linked copy: it moves the original aside)."""
    root, _, v21 = exports
    out = {}
    for shard in sorted(p for p in v21.iterdir() if (p / "meta" / "info.json").exists()):
        dest = root / "converted" / shard.name
        shutil.copytree(shard, dest, copy_function=os.link)
        convert_dataset(f"activescale/{shard.name}", root=dest, push_to_hub=False)
        out[shard.name] = dest
    return out


def _shards(export):
    return json.loads((export / "mixture.json").read_text())["shards"]


def _jsonl(path):
    return [json.loads(line) for line in path.read_text().splitlines() if line]


def test_the_v21_shards_are_lerobots_v21_layout(exports):
    _, v30, v21 = exports
    assert [s["name"] for s in _shards(v21)] == [s["name"] for s in _shards(v30)]
    for entry in _shards(v21):
        shard = v21 / entry["path"]
        info = json.loads((shard / "meta/info.json").read_text())
        assert info["codebase_version"] == "v2.1"
        assert info["data_path"] == "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
        assert info["video_path"] == "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
        assert (info["total_episodes"], info["total_chunks"]) == (entry["episodes"], 1)
        assert info["total_videos"] == entry["episodes"] * len(entry["cameras"])
        episodes = _jsonl(shard / "meta/episodes.jsonl")
        assert [e["episode_index"] for e in episodes] == list(range(entry["episodes"]))
        for e in episodes:
            rows = pq.read_table(shard / f"data/chunk-000/episode_{e['episode_index']:06d}.parquet")
            assert rows.num_rows == e["length"]
            assert set(rows.column("episode_index").to_pylist()) == {e["episode_index"]}
            for key in entry["cameras"]:
                assert (shard / f"videos/chunk-000/{key}/episode_{e['episode_index']:06d}.mp4").is_file()
        assert sum(e["length"] for e in episodes) == entry["frames"] == info["total_frames"]
        tasks = {t["task_index"]: t["task"] for t in _jsonl(shard / "meta/tasks.jsonl")}
        v30_tasks = pq.read_table(v30 / entry["path"] / "meta/tasks.parquet").to_pylist()
        assert all(tasks[t["task_index"]] == t["task"] for t in v30_tasks)  # the same task indices
        assert [e["tasks"] for e in episodes] == [[tasks[0]]] * len(episodes) or len(v30_tasks) > 1


def test_each_episodes_stats_line_equals_the_v30_export_per_episode_stats(exports):
    _, v30, v21 = exports
    for entry in _shards(v21):
        lines = _jsonl(v21 / entry["path"] / "meta/episodes_stats.jsonl")
        columns = pq.read_table(v30 / entry["path"] / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
        assert len(lines) == len(columns) == entry["episodes"]
        for line, row in zip(lines, columns):
            v30_keys = {c.split("/")[1] for c in row if c.startswith("stats/")}
            assert set(line["stats"]) - v30_keys <= {"annotation.human.subtask_description"}  # GR00T's, v2.1 only
            for key in v30_keys:
                for stat, got in line["stats"][key].items():
                    np.testing.assert_allclose(got, row[f"stats/{key}/{stat}"], err_msg=f"{key}/{stat}")


def test_lerobots_converter_gives_the_v30_exports_values(exports, converted):
    _, v30, _ = exports
    for name, dest in converted.items():
        ours = LeRobotDataset(f"activescale/{name}", root=v30 / name, video_backend="pyav")
        theirs = LeRobotDataset(f"activescale/{name}", root=dest, video_backend="pyav")
        assert theirs.meta.info.codebase_version == "v3.0"
        assert (theirs.num_frames, theirs.num_episodes) == (ours.num_frames, ours.num_episodes)
        a, b = ours.hf_dataset.with_format("numpy"), theirs.hf_dataset.with_format("numpy")
        for key in VECTORS:
            np.testing.assert_array_equal(np.stack(b[key]), np.stack(a[key]), err_msg=f"{name}: {key}")
        for i in sorted({0, len(ours) // 2, len(ours) - 1}):  # decoded frames: the same video bytes
            mine, converted_item = ours[i], theirs[i]
            for key in ours.meta.video_keys:
                assert torch.equal(converted_item[key], mine[key]), f"{name}: frame {i}: {key}"


def test_a_converted_shard_loads_with_a_history_window_and_an_action_chunk(exports, converted):
    fps = 30
    ds = LeRobotDataset(
        "activescale/agibot-0000",
        root=converted["agibot-0000"],
        video_backend="pyav",
        delta_timestamps={
            "observation.images.front": [k / fps for k in (-48, -32, -16, 0)],
            "action": [k / fps for k in range(50)],
        },
    )
    item = ds[30]
    assert tuple(item["action"].shape) == (50, schemas.STATE_DIM)
    assert tuple(item["observation.images.front"].shape) == (4, 3, 48, 64)
    assert item["observation.images.front_is_pad"].tolist() == [True, True, False, False]


def test_check_passes_on_both_formats_and_names_an_edited_v21_table(exports, tmp_path):
    _, v30, v21 = exports
    for export in (v30, v21):
        report = check_export(export)
        assert report.ok, report.text()
        assert len(report.shards) == 5
    # an episodes.jsonl that no longer matches its episode's file
    copy = tmp_path / "v21"
    shutil.copytree(v21, copy, copy_function=os.link)
    episodes = copy / "egoverse-0000" / "meta/episodes.jsonl"
    lines = _jsonl(episodes)
    lines[0]["length"] -= 1
    episodes.unlink()
    episodes.write_text("".join(json.dumps(line) + "\n" for line in lines))
    problems = check_export(copy).problems
    assert any("egoverse-0000: episode 0: meta/episodes.jsonl says" in p for p in problems), problems


def test_norm_stats_and_modality_in_the_v21_export(exports):
    _, _, v21 = exports
    for entry in _shards(v21):
        shard = v21 / entry["path"]
        stats = json.loads((shard / "meta/stats.json").read_text())
        norm = json.loads((v21 / "openpi" / entry["name"] / "norm_stats.json").read_text())["norm_stats"]
        np.testing.assert_array_equal(norm["state"]["q99"], stats["observation.state"]["q99"])
        spec = json.loads((shard / "meta/modality.json").read_text())
        spans = [(v["start"], v["end"]) for v in spec["state"].values()]
        assert spans == [(0, 7), (7, 14), (14, 21), (21, 22), (22, 23)]


def test_groot_splits_every_statistic_of_the_state_and_action_by_its_modality(exports):
    """GR00T N1.5 (`LeRobotSingleDataset._get_metadata`) takes stats.json as it is when every feature has
    q01/q99, then indexes every statistic of `observation.state` and `action`, `count` included, with
    `np.arange(start, end)` of each modality.json part: a `count` of shape (1,) was an IndexError."""
    _, _, v21 = exports
    for entry in _shards(v21):
        shard = v21 / entry["path"]
        stats = json.loads((shard / "meta/stats.json").read_text())
        spec = json.loads((shard / "meta/modality.json").read_text())
        frames = json.loads((shard / "meta/info.json").read_text())["total_frames"]
        for modality in ("state", "action"):
            for part in spec[modality].values():
                indices = np.arange(part["start"], part["end"])
                for name, values in stats[part["original_key"]].items():
                    assert np.array(values)[indices].shape == (len(indices),), (shard.name, modality, name)
        assert stats["observation.state"]["count"] == [frames] * schemas.STATE_DIM
        episodes_stats = _jsonl(shard / "meta/episodes_stats.jsonl")  # LeRobot's aggregate wants (1,) there
        assert all(len(e["stats"]["observation.state"]["count"]) == 1 for e in episodes_stats)


def test_groot_resolves_the_subtask_annotation_through_tasks_jsonl(exports):
    """GR00T maps every annotation column's value through meta/tasks.jsonl: in a v2.1 shard with
    subtasks, each frame's annotation names its subtask's text, or its episode's task outside a span."""
    _, _, v21 = exports
    annotated = 0
    for entry in _shards(v21):
        shard = v21 / entry["path"]
        spec = json.loads((shard / "meta/modality.json").read_text())["annotation"]
        subtasks = {s["subtask_index"]: s["subtask"] for s in _jsonl(shard / "meta/subtasks.jsonl")}
        if not subtasks:
            assert "human.subtask_description" not in spec
            continue
        column = spec["human.subtask_description"]["original_key"]
        assert column == "annotation.human.subtask_description"
        tasks = {t["task_index"]: t["task"] for t in _jsonl(shard / "meta/tasks.jsonl")}
        data = pa.concat_tables([pq.read_table(p) for p in sorted((shard / "data").rglob("*.parquet"))])
        columns = (data.column(c).to_pylist() for c in ("task_index", "subtask_index", column))
        for task, subtask, resolved in zip(*columns, strict=True):
            assert tasks[resolved] == (subtasks[subtask] if subtask >= 0 else tasks[task])
            annotated += subtask >= 0
    assert annotated > 0


def test_v21_reruns_keep_their_shards_and_refuse_concat_videos(exports, capsys):
    root, _, v21 = exports
    record = v21 / "amp-0000" / "meta" / "activescale_shard.json"
    before = record.stat().st_mtime_ns
    assert export_lerobot(root / "ws", root / "export", name="v21", format="v2.1") == 0
    assert record.stat().st_mtime_ns == before and "(unchanged, kept)" in capsys.readouterr().out
    args = ["export", "lerobot", "--workspace", str(root / "ws"), "--out", str(root / "export"), "--name", "v21"]
    assert cli([*args, "--format", "v2.1", "--concat-videos", "--no-progress"]) == 2
    assert "--concat-videos with --format v2.1" in capsys.readouterr().err


def test_the_bundled_trainer_names_a_v21_export(exports, capsys):
    root, _, v21 = exports
    args = ["--mixture", str(v21 / "mixture.json"), "--out", str(root / "run"), "--steps", "1", "--preset", "post"]
    code = cli(["train", *args])
    assert code == 2
    assert "is a LeRobot v2.1 dataset; the bundled trainer reads v3.0" in capsys.readouterr().err
