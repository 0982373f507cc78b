"""openpi's norm_stats.json and GR00T's modality.json on a five-source sample export (issue 28)."""

import json
import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest

import schemas
from activescale.cli import main as cli
from export.groot import modality_problems
from tests.helpers import export_lerobot, ingest_five_sources


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("openpi_groot")
    ingest_five_sources(root, root / "ws", annotations=())
    assert export_lerobot(root / "ws", root / "export", name="robots") == 0
    return root, root / "export" / "robots"


def _shards(export):
    return json.loads((export / "mixture.json").read_text())["shards"]


def test_every_norm_stats_equals_its_shards_stats_json(exported):
    _, export = exported
    shards = _shards(export)
    assert {s["source"] for s in shards} == {"amp", "agibot", "robocoin", "egoverse", "egolive"}
    assert sorted(p.name for p in (export / "openpi").iterdir()) == sorted(s["name"] for s in shards)
    for shard in shards:
        stats = json.loads((export / shard["path"] / "meta/stats.json").read_text())
        norm = json.loads((export / "openpi" / shard["name"] / "norm_stats.json").read_text())
        assert set(norm) == {"norm_stats"} and set(norm["norm_stats"]) == {"state", "actions"}
        for part, feature in (("state", "observation.state"), ("actions", "action")):
            assert set(norm["norm_stats"][part]) == {"mean", "std", "q01", "q99"}
            for key, values in norm["norm_stats"][part].items():
                assert len(values) == schemas.STATE_DIM
                np.testing.assert_array_equal(values, stats[feature][key])


def test_every_modality_partitions_the_layout_and_names_real_features_and_columns(exported):
    _, export = exported
    for shard in _shards(export):
        folder = export / shard["path"]
        spec = json.loads((folder / "meta/modality.json").read_text())
        features = json.loads((folder / "meta/info.json").read_text())["features"]
        columns = pq.read_schema(folder / "data/chunk-000/file-000.parquet").names
        for group, key in (("state", "observation.state"), ("action", "action")):
            spans = [(v["start"], v["end"]) for v in spec[group].values()]
            assert list(spec[group]) == ["left_ee", "right_ee", "camera", "left_gripper", "right_gripper"]
            assert spans == [(0, 7), (7, 14), (14, 21), (21, 22), (22, 23)]
            assert {v["original_key"] for v in spec[group].values()} == {key}
        assert {v["original_key"] for v in spec["video"].values()} == set(shard["cameras"])
        assert all(v["original_key"] in features for v in spec["video"].values())
        annotations = {k: v["original_key"] for k, v in spec["annotation"].items()}
        assert annotations["human.task_description"] == "task_index"
        assert all(column in columns and column in features for column in annotations.values())
        has_subtasks = pq.read_table(folder / "meta/subtasks.parquet").num_rows > 0
        assert ("human.subtask_description" in annotations) == has_subtasks
        assert modality_problems(spec, features, columns) == []
        assert shard["embodiment_tag"] == "new_embodiment"
    assert any(
        "human.subtask_description" in json.loads((export / s["path"] / "meta/modality.json").read_text())["annotation"]
        for s in _shards(export)
    )


def test_modality_problems_names_a_gap_an_overlap_and_a_missing_key():
    features = {"observation.state": {}, "action": {}, "observation.images.front": {}}
    spec = {
        "state": {"a": {"start": 0, "end": 7}, "b": {"start": 8, "end": 23}},
        "action": {"a": {"start": 0, "end": 12, "original_key": "action"}, "b": {"start": 7, "end": 23}},
        "video": {"wrist": {"original_key": "observation.images.wrist"}},
        "annotation": {"human.task_description": {"original_key": "task"}},
    }
    problems = modality_problems(spec, features, ["task_index"])
    assert any(p.startswith("state groups") for p in problems)
    assert any(p.startswith("action groups") for p in problems)
    assert any("observation.images.wrist" in p for p in problems)
    assert any("'task' is not a column" in p for p in problems)
    assert modality_problems([], features, []) == ["not a JSON object"]


def test_check_passes_and_catches_an_edited_norm_stats_or_modality(exported, tmp_path, capsys):
    _, export = exported
    assert cli(["export", "lerobot", "--check", str(export)]) == 0
    capsys.readouterr()
    name = _shards(export)[0]["name"]

    edited = tmp_path / "norm"
    shutil.copytree(export, edited)
    path = edited / "openpi" / name / "norm_stats.json"
    norm = json.loads(path.read_text())
    norm["norm_stats"]["actions"]["q99"][3] += 1.0
    path.write_text(json.dumps(norm))
    assert cli(["export", "lerobot", "--check", str(edited)]) == 1
    assert f"openpi/{name}/norm_stats.json: actions.q99 differs" in capsys.readouterr().out

    missing = tmp_path / "missing"
    shutil.copytree(export, missing)
    (missing / "openpi" / name / "norm_stats.json").unlink()
    assert cli(["export", "lerobot", "--check", str(missing)]) == 1
    assert f"openpi/{name}/norm_stats.json is missing" in capsys.readouterr().out

    groot = tmp_path / "groot"
    shutil.copytree(export, groot)
    path = groot / name / "meta" / "modality.json"
    spec = json.loads(path.read_text())
    spec["state"]["left_ee"]["end"] = 6
    path.write_text(json.dumps(spec))
    assert cli(["export", "lerobot", "--check", str(groot)]) == 1
    out = capsys.readouterr().out
    assert "meta/modality.json differs from what export wrote" in out
    assert "state groups do not partition" in out


def test_rerun_rewrites_norm_stats_keeps_the_users_files_and_a_folder_not_ours_is_refused(exported, tmp_path):
    root, export = exported
    out = tmp_path / "out"
    shutil.copytree(export, out / "robots")
    name = _shards(export)[0]["name"]
    (out / "robots" / "openpi" / name / "norm_stats.json").write_text("{}")
    (out / "robots" / "openpi" / name / "notes.txt").write_text("mine")
    (out / "robots" / "openpi" / "gone-0000").mkdir()
    (out / "robots" / "openpi" / "gone-0000" / "norm_stats.json").write_text("{}")
    (out / "robots" / "openpi" / "kept-0000").mkdir()
    (out / "robots" / "openpi" / "kept-0000" / "mine.json").write_text("{}")
    assert export_lerobot(root / "ws", out, name="robots") == 0  # every shard kept
    again = out / "robots" / "openpi"
    assert (again / name / "norm_stats.json").read_text() == (export / "openpi" / name / "norm_stats.json").read_text()
    assert (again / name / "notes.txt").read_text() == "mine"
    assert not (again / "gone-0000").exists() and (again / "kept-0000" / "mine.json").exists()

    theirs = tmp_path / "theirs" / "robots"
    (theirs / "openpi").mkdir(parents=True)
    (theirs / "openpi" / "norm_stats.json").write_text("{}")
    assert export_lerobot(root / "ws", tmp_path / "theirs", name="robots") == 2
    assert sorted(p.name for p in theirs.iterdir()) == ["openpi"]
