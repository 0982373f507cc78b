"""All five sources in one workspace → one export whose shards all load in LeRobot, and export's options."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from lerobot.datasets import LeRobotDataset

from activescale.cli import main as cli
from core.workspace import Workspace
from tests.helpers import export_lerobot, ingest_five_sources


@pytest.fixture(scope="module")
def mixture(tmp_path_factory):
    root = tmp_path_factory.mktemp("mixture")
    ingest_five_sources(root, root / "ws", annotations=())
    assert export_lerobot(root / "ws", root / "export", name="robots") == 0
    return Workspace(root / "ws"), root / "export" / "robots"


def test_every_shard_loads_with_its_episodes_and_groups_are_balanced(mixture):
    ws, root = mixture
    manifest = json.loads((root / "mixture.json").read_text())
    shards = {s["source"]: s for s in manifest["shards"]}
    assert set(shards) == {"amp", "agibot", "robocoin", "egoverse", "egolive"}
    assert {s["source"] for s in shards.values() if s["group"] == "human"} == {"egoverse", "egolive"}
    assert sum(s["weight"] for s in shards.values()) == pytest.approx(1.0)
    assert sum(s["weight"] for s in shards.values() if s["group"] == "human") == pytest.approx(0.5)
    catalog = ws.episodes().to_pylist()
    for source, shard in shards.items():
        eps = sorted((e for e in catalog if e["source"] == source), key=lambda e: e["episode_id"])
        ds = LeRobotDataset(f"activescale/{shard['name']}", root=root / shard["name"], video_backend="pyav")
        assert [int(n) for n in ds.meta.episodes["length"]] == [e["frame_count"] for e in eps]
        group = [s for s in shards.values() if s["group"] == shard["group"]]
        assert shard["weight"] == pytest.approx(0.5 * shard["frames"] / sum(s["frames"] for s in group))
        last = ds[len(ds) - 1]
        assert tuple(last["observation.images.front"].shape) in ((3, 48, 64), (3, 64, 64))
        frames = pq.read_table(ws.path(eps[-1]["frames_path"]))
        want = np.asarray(frames.column("action_mask").to_pylist()[-1])
        np.testing.assert_array_equal(last["valid.action"].numpy(), want)
        assert last["task"] == (eps[-1]["task"] or "")


def test_subtasks_table_maps_frame_subtask_index_to_the_span_text(mixture):
    import pandas as pd

    ws, root = mixture
    shard = root / "agibot-0000"
    table = pd.read_parquet(shard / "meta/subtasks.parquet")
    assert table.index.name == "subtask" and list(table.columns) == ["subtask_index"]
    text_of = {int(i): t for t, i in zip(table.index, table["subtask_index"])}
    data = pq.read_table(shard / "data/chunk-000/file-000.parquet").to_pandas()
    for ep in sorted((e for e in ws.episodes().to_pylist() if e["source"] == "agibot"), key=lambda e: e["episode_id"]):
        rows = data[
            data["episode_index"]
            == sorted(e["episode_id"] for e in ws.episodes().to_pylist() if e["source"] == "agibot").index(
                ep["episode_id"]
            )
        ]
        for span in ep["subtasks"]:
            inside = rows[(rows["frame_index"] >= span["start"]) & (rows["frame_index"] < span["end"])]
            assert {text_of[int(i)] for i in inside["subtask_index"]} == {span["text"]}
        covered = np.zeros(len(rows), dtype=bool)
        for span in ep["subtasks"]:
            covered[span["start"] : span["end"]] = True
        assert (rows["subtask_index"].to_numpy()[~covered] == -1).all()
    assert any(ep["subtasks"] for ep in ws.episodes().to_pylist() if ep["source"] == "agibot")


def test_check_passes_a_healthy_export_and_fails_damaged_ones(mixture, tmp_path, capsys):
    import shutil

    _, root = mixture
    assert cli(["export", "lerobot", "--check", str(root)]) == 0
    assert "checked 5 shard(s)" in capsys.readouterr().out

    stats_broken = tmp_path / "stats"
    shutil.copytree(root, stats_broken)
    stats_path = stats_broken / "amp-0000/meta/stats.json"
    stats = json.loads(stats_path.read_text())
    stats["observation.state"]["mean"][0] += 0.5
    stats_path.write_text(json.dumps(stats))
    assert cli(["export", "lerobot", "--check", str(stats_broken)]) == 1
    assert "amp-0000: stats.json observation.state.mean differs" in capsys.readouterr().out

    video_broken = tmp_path / "video"
    shutil.copytree(root, video_broken)
    video = video_broken / "robocoin-0000/videos/observation.images.front/chunk-000/file-000.mp4"
    video.write_bytes(video.read_bytes()[: video.stat().st_size // 2])
    assert cli(["export", "lerobot", "--check", str(video_broken)]) == 1
    assert "robocoin-0000" in capsys.readouterr().out

    shard_missing = tmp_path / "missing"
    shutil.copytree(root, shard_missing)
    shutil.rmtree(shard_missing / "agibot-0000")
    assert cli(["export", "lerobot", "--check", str(shard_missing)]) == 1
    assert "agibot-0000: listed in mixture.json" in capsys.readouterr().out


def test_selection_clips_and_resize_reencode_once_with_exact_frame_counts(mixture, tmp_path):
    import pyarrow as pa

    import schemas

    ws, _ = mixture
    catalog = {e["episode_id"]: e for e in ws.episodes().to_pylist()}
    agibot = sorted(e for e in catalog if e.startswith("agibot/"))[-1]
    amp = next(e for e in catalog if e.startswith("amp/"))
    (ws.root / "selections").mkdir(exist_ok=True)
    rows = [
        {"episode_id": agibot, "clip_start": 5, "clip_end": 25, "priority": 1.0, "reasons": ["test"]},
        {"episode_id": amp, "clip_start": None, "clip_end": None, "priority": 0.5, "reasons": []},
    ]
    pq.write_table(pa.Table.from_pylist(rows, schema=schemas.SELECTION), ws.root / "selections" / "clips.parquet")
    out = tmp_path / "export"
    assert export_lerobot(ws.root, out, name="sel", selection="clips", resize="32x48") == 0
    manifest = json.loads((out / "sel/mixture.json").read_text())
    assert sorted(s["source"] for s in manifest["shards"]) == ["agibot", "amp"]
    ds = LeRobotDataset("activescale/agibot-0000", root=out / "sel/agibot-0000", video_backend="pyav")
    assert [int(n) for n in ds.meta.episodes["length"]] == [20]
    source_state = np.asarray(pq.read_table(ws.path(catalog[agibot]["frames_path"])).column("state").to_pylist())
    np.testing.assert_allclose(ds[0]["observation.state"].numpy(), source_state[5], atol=1e-6)
    np.testing.assert_allclose(ds[19]["observation.state"].numpy(), source_state[24], atol=1e-6)
    assert tuple(ds[3]["observation.images.front"].shape) == (3, 32, 48)
    amp_ds = LeRobotDataset("activescale/amp-0000", root=out / "sel/amp-0000", video_backend="pyav")
    assert [int(n) for n in amp_ds.meta.episodes["length"]] == [catalog[amp]["frame_count"]]
    assert cli(["export", "lerobot", "--check", str(out / "sel")]) == 0
    assert export_lerobot(ws.root, out, selection="nope") == 2


def test_every_shard_serves_training_windows(mixture):
    _, root = mixture
    manifest = json.loads((root / "mixture.json").read_text())
    for shard in manifest["shards"]:
        fps = shard["fps"]
        ds = LeRobotDataset(
            f"activescale/{shard['name']}",
            root=root / shard["name"],
            video_backend="pyav",
            delta_timestamps={
                "observation.images.front": [k / fps for k in (-48, -32, -16, 0)],
                "action": [k / fps for k in range(50)],
            },
        )
        item = ds[len(ds) - 1]
        assert tuple(item["observation.images.front"].shape)[:2] == (4, 3)
        assert tuple(item["action"].shape) == (50, 23)
        assert bool(item["action_is_pad"][-1]) and not bool(item["action_is_pad"][0])


def test_rerun_keeps_unchanged_shards_and_an_interrupted_export_leaves_no_half_shard(
    mixture, tmp_path, capsys, monkeypatch
):
    import shutil

    import export.piece
    import export.run
    from export.ownership import MARKER, PIECES
    from schemas.names import SHARD_RECORD

    ws, root = mixture
    out = tmp_path / "export"
    shutil.copytree(root, out / "robots")
    before = {p: p.stat().st_mtime_ns for p in (out / "robots").rglob("*.mp4")}
    capsys.readouterr()
    reads = []  # a kept shard's statistics come from its stored sketches: no frame table is read
    original = export.piece._episode_columns
    monkeypatch.setattr(export.piece, "_episode_columns", lambda *a, **k: reads.append(a) or original(*a, **k))
    assert export_lerobot(ws.root, out, name="robots") == 0
    assert reads == []
    monkeypatch.undo()
    assert capsys.readouterr().out.count("(unchanged, kept)") == 5
    assert {p: p.stat().st_mtime_ns for p in (out / "robots").rglob("*.mp4")} == before
    assert json.loads((out / "robots/mixture.json").read_text()) == json.loads((root / "mixture.json").read_text())

    # A crash while writing a shard leaves the previous one whole and no stray folders that look like shards.
    record = out / "robots/amp-0000" / SHARD_RECORD
    stored = json.loads(record.read_text())
    record.write_text(json.dumps({**stored, "signature": "stale"}))  # ours, but stale: amp-0000 is rewritten

    def boom(*args, **kwargs):
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(export.run, "assemble_shard", boom)
    assert export_lerobot(ws.root, out, name="robots") == 2
    assert (out / "robots/amp-0000/meta/info.json").exists()
    # Only the finished episode pieces stay hidden beside it (each whole, with its record), for the rerun.
    hidden = sorted(p.name for p in (out / "robots").iterdir() if p.name.startswith("."))
    assert hidden == sorted([PIECES, MARKER])  # and the folder's marker: it is ours
    pieces = [p for p in (out / "robots" / PIECES).glob("*/*") if p.is_dir()]
    assert pieces and all((p / "piece.json").exists() for p in pieces)
    monkeypatch.undo()
    assert export_lerobot(ws.root, out, name="robots") == 0
    assert [p.name for p in (out / "robots").iterdir() if p.name.startswith(".")] == [MARKER]
    assert json.loads((out / "robots/mixture.json").read_text()) == json.loads((root / "mixture.json").read_text())
    assert cli(["export", "lerobot", "--check", str(out / "robots")]) == 0


def test_human_normalization_is_over_reanchored_windows_robot_over_fixed_frames(mixture):
    from transforms.window import WindowSpec, gather_windows

    ws, root = mixture
    manifest = json.loads((root / "mixture.json").read_text())
    for source, reanchor in (("egoverse", True), ("agibot", False)):
        states, masks = [], []
        for ep in (e for e in ws.episodes().to_pylist() if e["source"] == source):
            t = pq.read_table(ws.path(ep["frames_path"]))
            col = {
                c: np.asarray(t.column(c).to_pylist())
                for c in ("state", "state_mask", "action", "action_mask", "camera_pose", "camera_pose_valid")
            }
            w = gather_windows(
                col["state"],
                col["state_mask"],
                col["action"],
                col["action_mask"],
                col["camera_pose"],
                col["camera_pose_valid"],
                WindowSpec(),
                reanchor=reanchor,
            )
            states.append(w.state)
            masks.append(w.state_mask)
        s, m = np.concatenate(states), np.concatenate(masks)
        got = manifest["normalization"][source]["state"]
        for d in (0, 8, 16):
            col = s[m[:, d], d]
            assert got["count"][d] == len(col)
            np.testing.assert_allclose(got["mean"][d], col.mean(), rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(got["q99"][d], np.quantile(col, 0.99), rtol=1e-5, atol=1e-6)
    # Re-anchoring changed the human numbers: camera position at its own anchor frame is ~0.
    raw_cam_x = np.concatenate(
        [
            np.asarray(pq.read_table(ws.path(e["frames_path"])).column("state").to_pylist())[:, 14]
            for e in ws.episodes().to_pylist()
            if e["source"] == "egoverse"
        ]
    )
    assert abs(manifest["normalization"]["egoverse"]["state"]["mean"][14] - raw_cam_x.mean()) > 1e-3


def test_lower_fps_selects_frames_and_recomputes_next_frame_actions(mixture, tmp_path):
    ws, _ = mixture
    out = tmp_path / "export"
    assert export_lerobot(ws.root, out, name="f15", fps=15) == 0
    catalog = {e["episode_id"]: e for e in ws.episodes().to_pylist()}
    for source in ("amp", "agibot"):
        ds = LeRobotDataset(f"activescale/{source}-0000", root=out / f"f15/{source}-0000", video_backend="pyav")
        assert ds.meta.fps == 15
        eps = sorted(e for e in catalog if e.startswith(source + "/"))
        assert [int(n) for n in ds.meta.episodes["length"]] == [-(-catalog[e]["frame_count"] // 2) for e in eps]
        t = pq.read_table(ws.path(catalog[eps[0]]["frames_path"]))
        state, action = np.asarray(t.column("state").to_pylist()), np.asarray(t.column("action").to_pylist())
        got = ds[3]  # exported frame 3 = source frame 6
        np.testing.assert_allclose(got["observation.state"].numpy(), state[6], atol=1e-6)
        next_dims = catalog[eps[0]]["action_next_frame_dims"]
        kept = [d for d in range(23) if d not in next_dims]
        np.testing.assert_allclose(
            got["action"].numpy()[next_dims], state[8][next_dims], atol=1e-6
        )  # pose at the next kept frame
        np.testing.assert_allclose(got["action"].numpy()[kept], action[6][kept], atol=1e-6)  # commands stay as sent
        assert got["timestamp"].item() == pytest.approx(3 / 15)
    assert catalog[next(e for e in catalog if e.startswith("amp/"))]["action_next_frame_dims"] == list(range(21))
    assert cli(["export", "lerobot", "--check", str(out / "f15")]) == 0
    assert export_lerobot(ws.root, out, name="f7", fps=7) == 2


def test_default_layout_links_each_episode_video_unchanged(mixture):
    ws, root = mixture
    ds = LeRobotDataset("activescale/amp-0000", root=root / "amp-0000", video_backend="pyav")
    ep = sorted((e for e in ws.episodes().to_pylist() if e["source"] == "amp"), key=lambda e: e["episode_id"])[0]
    key = "observation.images.front"
    file = int(ds.meta.episodes[f"videos/{key}/file_index"][0])
    exported = root / f"amp-0000/videos/{key}/chunk-000/file-{file:03d}.mp4"
    source = ws.path(next(c["media_path"] for c in ep["cameras"] if c["role"] == "front"))
    assert exported.read_bytes() == source.read_bytes()


def test_export_decodes_nothing_when_ingest_measured_the_media_and_remeasures_a_changed_file(
    mixture, tmp_path, monkeypatch
):
    import shutil

    import export.videos
    from core.video import frame_grid_pts, sample_frames
    from transforms.stats import IMAGE_STAT_WIDTH, image_histogram, image_sample_indices

    ws, _ = mixture
    for ep in ws.episodes().to_pylist():  # what ingest recorded equals an independent measurement of the file
        for cam in (c for c in ep["cameras"] if c["media_path"]):
            path = ws.path(cam["media_path"])
            count, on_grid = frame_grid_pts(path, ep["fps"])
            assert cam["media_bytes"] == path.stat().st_size and count == ep["frame_count"]
            assert cam["timestamps_on_grid"] is on_grid
            samples = sample_frames(path, image_sample_indices(ep["frame_count"]), ep["fps"], IMAGE_STAT_WIDTH)
            assert cam["image_histogram"] == image_histogram(samples).reshape(-1).tolist()
            assert cam["image_histogram_frames"] == len(samples)

    copy = tmp_path / "ws"
    shutil.copytree(ws.root, copy)
    measured = []

    def spy(path, frames, fps):
        measured.append(str(path))
        return real(path, frames, fps)

    real = export.videos.media_facts
    monkeypatch.setattr(export.videos, "media_facts", spy)
    assert export_lerobot(copy, tmp_path / "a") == 0
    assert measured == []  # every stat and the link decision came from the catalog
    episode = Workspace(copy).episodes().to_pylist()[0]
    changed = copy / next(c["media_path"] for c in episode["cameras"] if c["media_path"])
    changed.write_bytes(changed.read_bytes() + b"\0" * 16)  # same frames, different file: measured again
    assert export_lerobot(copy, tmp_path / "b") == 0
    assert measured == [str(changed)]


def test_export_reads_no_video_byte_for_its_record_and_check_catches_a_same_size_edit_since_ingest(
    mixture, tmp_path, monkeypatch
):
    import hashlib
    import os
    import shutil

    import export.integrity
    from export.check import check_export
    from schemas.names import SHARD_RECORD

    ws, _ = mixture
    for ep in ws.episodes().to_pylist():  # ingest's digest equals an independent hash of the file
        for cam in (c for c in ep["cameras"] if c["media_path"]):
            assert cam["media_sha256"] == hashlib.sha256(ws.path(cam["media_path"]).read_bytes()).hexdigest()
    copy = tmp_path / "ws"
    shutil.copytree(ws.root, copy)
    hashed = []

    def spy(path):
        hashed.append(path.name)
        return real(path)

    real = export.integrity.file_sha256
    monkeypatch.setattr(export.integrity, "file_sha256", spy)
    assert export_lerobot(copy, tmp_path / "a") == 0
    assert hashed and not [name for name in hashed if name.endswith(".mp4")]  # every video linked whole
    monkeypatch.undo()
    first = tmp_path / "a" / "mixture"
    record = json.loads((first / "amp-0000" / SHARD_RECORD).read_text())
    videos = {rel: want for rel, want in record["files"].items() if rel.endswith(".mp4")}
    assert videos and all(
        want["sha256"] == hashlib.sha256((first / "amp-0000" / rel).read_bytes()).hexdigest()
        for rel, want in videos.items()
    )
    assert check_export(first).ok

    episode = min(
        (e for e in Workspace(copy).episodes().to_pylist() if e["source"] == "amp"), key=lambda e: e["episode_id"]
    )
    media = copy / next(c["media_path"] for c in episode["cameras"] if c["role"] == "front")
    os.chmod(media, 0o644)  # linked read-only by the first export: the user makes it writable
    data = bytearray(media.read_bytes())
    data[len(data) // 2] ^= 0xFF  # an edit in place, same size, since ingest
    media.write_bytes(bytes(data))
    assert export_lerobot(copy, tmp_path / "b") == 0
    problems = check_export(tmp_path / "b" / "mixture").problems
    edited = [p for p in problems if p.startswith("amp-0000: videos/observation.images.front/") and "sha256" in p]
    assert len(edited) == 1 and "edited in place" in edited[0]


def test_statistics_files_say_how_their_quantiles_were_computed(mixture):
    from transforms.sketch import RANK_ERROR

    _, root = mixture
    manifest = json.loads((root / "mixture.json").read_text())
    methods = {source: norm["method"] for source, norm in manifest["normalization"].items()}
    # human windows (every frame × 50 re-anchored chunk steps) outgrow the exact buffer: sketched
    assert methods["egoverse"]["quantiles"] == "tdigest" and methods["egoverse"]["rank_error"] == RANK_ERROR
    assert all(m["quantiles"] in ("exact", "tdigest") for m in methods.values())
    for shard in manifest["shards"]:
        notes = json.loads((root / shard["path"] / "meta" / "activescale_stats.json").read_text())
        assert notes["quantile_method"]["quantiles"] in ("exact", "tdigest")
        assert (root / shard["path"] / "meta" / "activescale_window_stats.parquet").is_file()
