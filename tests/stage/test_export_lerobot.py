"""`activescale export lerobot`: the shards load in LeRobot with the right features, lengths and video."""

import json

import av
import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from lerobot.datasets import LeRobotDataset

import schemas
from activescale.cli import main as cli
from core.workspace import Workspace
from samples.amp import SampleSpec, bag_path_for, write_sample_bag
from tests.helpers import export_lerobot, ingest


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    bags = root / "bags"
    for i, fmt in enumerate(["ros1", "ros2-mcap", "ros1"]):
        write_sample_bag(bag_path_for(bags, f"ep{i}", fmt), fmt, SampleSpec(duration_s=2.0 + i * 0.5, seed=i))
    ws = root / "ws"
    assert ingest("amp", bags, ws, workers=2, task="open the drawer") == 0
    out = root / "export"
    # LeRobot's default layout (episodes re-muxed into shared files); the per-episode layout is the
    # default and is covered by tests/test_export_mixture.py.
    assert export_lerobot(ws, out, name="t", concat_videos=True) == 0
    return Workspace(ws), out / "t"


def test_shard_loads_with_features_shapes_and_lengths(exported):
    ws, root = exported
    manifest = json.loads((root / "mixture.json").read_text())
    assert [s["name"] for s in manifest["shards"]] == ["amp-0000"]
    ds = LeRobotDataset("activescale/amp-0000", root=root / "amp-0000", video_backend="pyav")
    catalog = sorted(ws.episodes().to_pylist(), key=lambda e: e["episode_id"])
    assert ds.meta.total_episodes == 3
    assert [int(x) for x in ds.meta.episodes["length"]] == [e["frame_count"] for e in catalog]
    assert len(ds) == sum(e["frame_count"] for e in catalog)
    shapes = {k: tuple(v["shape"]) for k, v in ds.meta.features.items()}
    assert shapes["observation.state"] == (23,) and shapes["action"] == (23,)
    assert shapes["observation.camera_pose"] == (9,) and shapes["observation.base_velocity"] == (2,)
    for role in schemas.CAMERA_ROLES:
        assert ds.meta.features[f"observation.images.{role}"]["dtype"] == "video"
        assert shapes[f"observation.images.{role}"] == (480, 640, 3)
    assert ds.meta.features["observation.state"]["names"] == list(schemas.STATE_NAMES)
    item = ds[catalog[0]["frame_count"] + 5]  # episode 1, frame 5
    assert item["episode_index"].item() == 1 and item["frame_index"].item() == 5
    assert item["task"] == "open the drawer"
    assert tuple(item["observation.images.front"].shape) == (3, 480, 640)
    assert item["valid.observation.state"].dtype == torch.bool


def test_values_equal_the_workspace_frame_table(exported):
    ws, root = exported
    ds = LeRobotDataset("activescale/amp-0000", root=root / "amp-0000", video_backend="pyav")
    ep = sorted(ws.episodes().to_pylist(), key=lambda e: e["episode_id"])[2]
    frames = pq.read_table(ws.path(ep["frames_path"]))
    state = np.stack(frames.column("state").to_numpy(zero_copy_only=False))
    start = int(ds.meta.episodes["dataset_from_index"][2])
    for k in (0, 17, len(state) - 1):
        np.testing.assert_array_equal(ds[start + k]["observation.state"].numpy(), state[k])


def test_video_is_copied_not_reencoded_and_frames_decode(exported):
    ws, root = exported
    ds = LeRobotDataset("activescale/amp-0000", root=root / "amp-0000", video_backend="pyav")
    ep0 = sorted(ws.episodes().to_pylist(), key=lambda e: e["episode_id"])[0]
    src = ws.path(next(c["media_path"] for c in ep0["cameras"] if c["role"] == "front"))
    dst = root / "amp-0000/videos/observation.images.front/chunk-000/file-000.mp4"
    with av.open(str(src)) as a, av.open(str(dst)) as b:
        src_packets = [bytes(p) for p in a.demux(a.streams.video[0]) if p.size]
        dst_packets = [bytes(p) for p in b.demux(b.streams.video[0]) if p.size]
    assert len(dst_packets) == len(ds)
    assert dst_packets[: len(src_packets)] == src_packets  # byte-identical packets: a stream copy
    # The frame LeRobot decodes for episode 0, frame 10 is the workspace mp4's frame 10.
    with av.open(str(src)) as a:
        want = [f.to_ndarray(format="rgb24") for _, f in zip(range(11), a.decode(video=0))][10]
    got = (ds[10]["observation.images.front"].numpy().transpose(1, 2, 0) * 255).round().astype(np.uint8)
    assert np.abs(got.astype(int) - want.astype(int)).mean() < 1.0


def test_history_window_and_action_chunk(exported):
    _, root = exported
    fps = 30
    ds = LeRobotDataset(
        "activescale/amp-0000",
        root=root / "amp-0000",
        video_backend="pyav",
        delta_timestamps={
            "observation.images.front": [k / fps for k in (-48, -32, -16, 0)],
            "action": [k / fps for k in range(50)],
        },
    )
    item = ds[20]
    assert tuple(item["observation.images.front"].shape) == (4, 3, 480, 640)
    assert item["observation.images.front_is_pad"].tolist() == [True, True, False, False]  # frames -28, -12 are outside
    assert tuple(item["action"].shape) == (50, 23)


def test_manifest_and_stats(exported):
    ws, root = exported
    manifest = json.loads((root / "mixture.json").read_text())
    shard = manifest["shards"][0]
    assert shard["source"] == "amp" and shard["group"] == "robot" and shard["weight"] == pytest.approx(1.0)
    assert shard["frames"] == sum(ws.episodes().column("frame_count").to_pylist())
    assert manifest["vector_layout"]["state_names"] == list(schemas.STATE_NAMES)
    assert manifest["window"]["history_offsets"] == [-48, -32, -16, 0] and manifest["window"]["chunk_length"] == 50
    stats = json.loads((root / "amp-0000/meta/stats.json").read_text())
    state = np.concatenate(
        [
            np.stack(pq.read_table(ws.path(e["frames_path"])).column("state").to_numpy(zero_copy_only=False))
            for e in sorted(ws.episodes().to_pylist(), key=lambda e: e["episode_id"])
        ]
    )
    np.testing.assert_allclose(
        stats["observation.state"]["mean"], state.astype(np.float64).mean(axis=0), rtol=1e-6, atol=1e-7
    )
    np.testing.assert_allclose(
        stats["observation.state"]["q99"], np.quantile(state.astype(np.float64), 0.99, axis=0), atol=1e-6
    )
    np.testing.assert_allclose(
        manifest["normalization"]["amp"]["state"]["std"], state.astype(np.float64).std(axis=0), atol=1e-6
    )
    img = np.array(stats["observation.images.front"]["mean"])
    assert img.shape == (3, 1, 1) and np.all((img > 0) & (img < 1))


def test_export_without_episodes_is_a_clear_error(tmp_path, capsys):
    assert (
        cli(
            ["export", "lerobot", "--workspace", str(tmp_path / "empty"), "--out", str(tmp_path / "o"), "--no-progress"]
        )
        == 2
    )
    assert "no episodes to export" in capsys.readouterr().err


def test_progress_shows_kept_shards_only_when_there_are_some(exported, tmp_path, capfd):
    ws, _ = exported
    args = ["export", "lerobot", "--workspace", str(ws.root), "--out", str(tmp_path), "--name", "p"]
    assert cli(args) == 0
    first = capfd.readouterr().err
    assert "export episodes" in first and "kept shards" not in first  # a fresh export keeps nothing
    assert cli(args) == 0
    assert "kept shards" in capfd.readouterr().err  # the rerun keeps the unchanged shard


def _foreign_dataset(folder):
    """A LeRobot dataset activescale did not write (no meta/activescale_shard.json)."""
    (folder / "meta").mkdir(parents=True)
    (folder / "meta" / "info.json").write_text('{"codebase_version": "v3.0"}')
    (folder / "data.bin").write_bytes(b"someone else's")
    return {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_export_never_removes_or_overwrites_a_dataset_it_did_not_write(exported, tmp_path, capsys):
    ws, _ = exported
    args = ["export", "lerobot", "--workspace", str(ws.root), "--out", str(tmp_path), "--name", "mine", "--no-progress"]
    beside = _foreign_dataset(tmp_path / "mine" / "theirs")  # not a shard name: a rerun's clean-up must keep it
    assert cli(args) == 0 and cli(args) == 0
    assert {
        p.relative_to(tmp_path / "mine" / "theirs"): p.read_bytes()
        for p in (tmp_path / "mine" / "theirs").rglob("*")
        if p.is_file()
    } == beside
    capsys.readouterr()
    in_place = _foreign_dataset(tmp_path / "other" / "amp-0000")  # exactly where a shard would go
    assert cli([*args[:-2], "other", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("activescale: error: ") and "amp-0000" in err and "not written by activescale" in err
    assert {
        p.relative_to(tmp_path / "other" / "amp-0000"): p.read_bytes()
        for p in (tmp_path / "other" / "amp-0000").rglob("*")
        if p.is_file()
    } == in_place


@pytest.mark.parametrize("name", ["../outside", "a/b", "..", ".hidden", ""])
def test_export_name_is_one_folder_under_out(exported, tmp_path, name, capsys):
    ws, _ = exported
    out = tmp_path / "out"
    out.mkdir()
    assert (
        cli(["export", "lerobot", "--workspace", str(ws.root), "--out", str(out), "--name", name, "--no-progress"]) == 2
    )
    assert "--name" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == [out] and not any(out.iterdir())
