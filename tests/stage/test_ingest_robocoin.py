"""`activescale ingest robocoin`: LeRobot v2.1 RoboCOIN folders → workspace → LeRobot v3.0 export.

Expected values are computed here, independently of the converter: poses from the sample's analytic
trajectories with rotation matrices built by hand (extrinsic x-y-z = Rz·Ry·Rx), subtask spans by a
plain walk over the written parquet and annotation jsonl.
"""

import json

import av
import numpy as np
import pyarrow.parquet as pq
import pytest
from lerobot.datasets import LeRobotDataset

import schemas
from activescale.cli import main as cli
from activescale.pipeline import export_lerobot, run_ingest
from core.workspace import Workspace
from ingest.robocoin import dataset_names, plan_jobs
from ingest.robocoin.convert import FRAME_SCHEMA
from ingest.robocoin.errors import PlatformFileError, UnknownPlatformError
from ingest.robocoin.settings import load_platforms
from samples.robocoin import (
    SCENES,
    TASKS,
    UNKNOWN_ROBOT_TYPE,
    eef_pose,
    gripper_open_scale,
    main_scene,
    write_sample_dataset,
)

FPS = 30
FRAMES = 40
GOOD = "alpha_bot_2_press_the_button"
EXTRA_CAMERA = "observation.images.cam_chest_rgb"
BAD = {
    # episode of the "faulty" dataset: (fault, error class, words in the reason)
    1: ("frame_count_mismatch", "VideoFileError", "video frames but"),
    2: ("truncated_mp4", "VideoFileError", "unreadable or truncated"),
    3: ("nan_pose", "PoseValueError", "NaN in left_eef_ori_y at frame 7"),
    4: ("missing_column", "MissingColumnError", "'eef_sim_pose_state'"),
}
NO_ACTION_EPISODE = 5


def _array(table, column) -> np.ndarray:
    return np.stack(table.column(column).to_numpy(zero_copy_only=False)).astype(np.float64)


def _frames_of(ws: Workspace, episode_id: str):
    return pq.read_table(ws.path(ws.frames_relpath(episode_id)))


def _packets(path) -> list[bytes]:
    with av.open(str(path)) as container:
        return [bytes(p) for p in container.demux(container.streams.video[0]) if p.size]


def _euler_xyz_matrix(euler: np.ndarray) -> np.ndarray:
    """Extrinsic x-y-z Euler (rotate about fixed x, then y, then z) = Rz(c)·Ry(b)·Rx(a)."""
    a, b, c = euler[:, 0], euler[:, 1], euler[:, 2]
    one, zero = np.ones_like(a), np.zeros_like(a)
    rx = np.stack([one, zero, zero, zero, np.cos(a), -np.sin(a), zero, np.sin(a), np.cos(a)], axis=1).reshape(-1, 3, 3)
    ry = np.stack([np.cos(b), zero, np.sin(b), zero, one, zero, -np.sin(b), zero, np.cos(b)], axis=1).reshape(-1, 3, 3)
    rz = np.stack([np.cos(c), -np.sin(c), zero, np.sin(c), np.cos(c), zero, zero, zero, one], axis=1).reshape(-1, 3, 3)
    return rz @ ry @ rx


def _xyzw_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - z * w),
            2 * (x * z + y * w),
            2 * (x * y + z * w),
            1 - 2 * (x * x + z * z),
            2 * (y * z - x * w),
            2 * (x * z - y * w),
            2 * (y * z + x * w),
            1 - 2 * (x * x + y * y),
        ],
        axis=1,
    ).reshape(-1, 3, 3)


@pytest.fixture(scope="module")
def ingested(tmp_path_factory):
    root = tmp_path_factory.mktemp("robocoin")
    data = root / "data"
    write_sample_dataset(data / GOOD, episodes=2, frames=FRAMES, fps=FPS, extra_cameras=(EXTRA_CAMERA,))
    faults = [f"{fault}:{ep}" for ep, (fault, _, _) in BAD.items()] + [f"no_action:{NO_ACTION_EPISODE}"]
    write_sample_dataset(data / "nested" / "faulty", episodes=6, frames=FRAMES, fps=FPS, faults=faults)
    write_sample_dataset(data / "unknown_robot", episodes=1, frames=FRAMES, fps=FPS, faults=("unknown_platform",))
    write_sample_dataset(data / "old_codec", episodes=1, frames=FRAMES, fps=FPS, codec="mpeg4")
    ws_root = root / "ws"
    rc = cli(["ingest", "robocoin", str(data), "--workspace", str(ws_root), "--workers", "2", "--no-progress"])
    ws = Workspace(ws_root)
    return rc, ws, data


@pytest.fixture(scope="module")
def exported(ingested):
    _, ws, _ = ingested
    summary = export_lerobot(ws, ws.root.parent / "export", "t", progress=False)
    shard = summary.root / "robocoin-0000"
    return ws, shard, LeRobotDataset("activescale/robocoin-0000", root=shard, video_backend="pyav")


def test_good_episodes_are_catalogued_and_the_run_reports_failure(ingested):
    rc, ws, data = ingested
    assert rc == 1
    assert sorted(ws.episodes().column("episode_id").to_pylist()) == [
        f"robocoin/{GOOD}-000000",
        f"robocoin/{GOOD}-000001",
        "robocoin/faulty-000000",
        f"robocoin/faulty-{NO_ACTION_EPISODE:06d}",
        "robocoin/old_codec-000000",
    ]
    row = {r["episode_id"]: r for r in ws.episodes().to_pylist()}[f"robocoin/{GOOD}-000001"]
    assert row["source"] == "robocoin" and row["robot_type"] == "alpha_bot_2" and row["embodiment"] == "robot"
    assert row["fps"] == FPS and row["frame_count"] == FRAMES + 2  # the sample's episode e has FRAMES + 2e frames
    assert row["input_path"] == str(data / GOOD / "data/chunk-000/episode_000001.parquet")
    assert row["licence"] == "apache-2.0" and row["reference_frame"].startswith("robocoin_unified")
    assert row["camera_pose_valid_fraction"] == 0.0


def test_state_poses_equal_an_independent_euler_conversion(ingested):
    _, ws, _ = ingested
    for episode in (0, 1):
        table = _frames_of(ws, f"robocoin/{GOOD}-{episode:06d}")
        state = _array(table, "state")
        t = np.arange(len(state)) / FPS
        for arm, block in (("left", slice(0, 7)), ("right", slice(7, 14))):
            expected = eef_pose(arm, t, episode)
            np.testing.assert_allclose(state[:, block][:, :3], expected[:, :3], atol=1e-6)
            quat = state[:, block][:, 3:]
            np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-6)
            np.testing.assert_allclose(_xyzw_matrix(quat), _euler_xyz_matrix(expected[:, 3:]), atol=2e-6)
            assert np.all(np.einsum("ij,ij->i", quat[1:], quat[:-1]) >= 0)  # sign continuous


def test_action_comes_from_the_action_columns(ingested):
    _, ws, _ = ingested
    table = _frames_of(ws, f"robocoin/{GOOD}-000000")
    action = _array(table, "action")
    t_next = (np.arange(len(action)) + 1) / FPS  # the sample's commanded pose is one frame ahead
    for arm, block, gripper in (("left", slice(0, 7), 21), ("right", slice(7, 14), 22)):
        expected = eef_pose(arm, t_next, 0)
        np.testing.assert_allclose(action[:, block][:, :3], expected[:, :3], atol=1e-6)
        np.testing.assert_allclose(_xyzw_matrix(action[:, block][:, 3:]), _euler_xyz_matrix(expected[:, 3:]), atol=2e-6)
        np.testing.assert_allclose(action[:, gripper], np.clip(gripper_open_scale(arm, t_next, 0), 0, 1), atol=1e-6)


def test_gripper_is_the_opening_fraction_clipped(ingested):
    _, ws, _ = ingested
    state = _array(_frames_of(ws, f"robocoin/{GOOD}-000001"), "state")
    t = np.arange(len(state)) / FPS
    for arm, index in (("left", 21), ("right", 22)):
        source = gripper_open_scale(arm, t, 1)  # 0 = closed, 1 = open, overshooting a little
        np.testing.assert_allclose(state[:, index], np.clip(source, 0.0, 1.0), atol=1e-6)
        assert state[:, index].min() >= 0.0 and state[:, index].max() <= 1.0
        assert np.all((state[:, index] > 0.5) == (source > 0.5))  # same polarity: 1 = open
    assert state[:, 21:].max() == 1.0 and state[:, 21:].min() == 0.0  # the overshoot was clipped


def test_masks_camera_pose_base_and_missing_action(ingested):
    _, ws, _ = ingested
    table = _frames_of(ws, f"robocoin/{GOOD}-000000")
    expected = np.ones(schemas.STATE_DIM, dtype=bool)
    expected[schemas.CAMERA_SLICE] = False
    for column in ("state_mask", "action_mask"):
        mask = np.stack(table.column(column).to_numpy(zero_copy_only=False))
        assert (mask == expected).all(), column
    assert not any(table.column("camera_pose_valid").to_pylist())
    assert not any(table.column("base_velocity_valid").to_pylist())
    assert np.all(_array(table, "state")[:, schemas.CAMERA_SLICE] == 0)

    no_action = _frames_of(ws, f"robocoin/faulty-{NO_ACTION_EPISODE:06d}")
    assert not np.stack(no_action.column("action_mask").to_numpy(zero_copy_only=False)).any()
    assert np.all(_array(no_action, "action") == 0)
    assert (np.stack(no_action.column("state_mask").to_numpy(zero_copy_only=False)) == expected).all()


def _expected_spans(dataset_root, episode: int) -> tuple[list[dict], list[set[int]], dict[int, str]]:
    """Runs of each non-"null" subtask index, by walking the frames (independent of the converter)."""
    vocab = {}
    for line in (dataset_root / "annotations/subtask_annotations.jsonl").read_text().splitlines():
        row = json.loads(line)
        vocab[row["subtask_index"]] = row["subtask"]
    source = pq.read_table(dataset_root / f"data/chunk-000/episode_{episode:06d}.parquet")
    per_frame = [{v for v in slots if vocab[v] != "null"} for slots in source.column("subtask_annotation").to_pylist()]
    spans, open_runs = [], {}
    for k, active in enumerate([*per_frame, set()]):
        for index in list(open_runs):
            if index not in active:
                spans.append({"start": open_runs.pop(index), "end": k, "text": vocab[index]})
        for index in active:
            open_runs.setdefault(index, k)
    return sorted(spans, key=lambda s: (s["start"], s["end"], s["text"])), per_frame, vocab


def test_subtask_spans_scene_and_task_from_the_annotations(ingested):
    _, ws, data = ingested
    rows = {r["episode_id"]: r for r in ws.episodes().to_pylist()}
    for episode in (0, 1):
        row = rows[f"robocoin/{GOOD}-{episode:06d}"]
        spans, per_frame, vocab = _expected_spans(data / GOOD, episode)
        got = [{k: s[k] for k in ("start", "end", "text")} for s in row["subtasks"]]
        assert got == spans
        assert sum(s["text"] == "Press the button with the right gripper" for s in got) == 2  # two separate runs
        table = _frames_of(ws, row["episode_id"])
        index = np.array(table.column("subtask_index").to_pylist())
        for k in range(len(index)):
            covering = [i for i, s in enumerate(spans) if s["start"] <= k < s["end"]]
            assert index[k] == (covering[0] if covering else -1)
        assert [set(x) for x in table.column("robocoin.subtasks").to_pylist()] == [
            {vocab[v] for v in active} for active in per_frame
        ]
        assert row["scene_text"] == SCENES[main_scene(episode)]
        assert row["task"] == TASKS[episode % len(TASKS)]


def test_raw_columns_are_kept_and_the_schema_is_the_same_everywhere(ingested):
    _, ws, data = ingested
    for row in ws.episodes().to_pylist():
        assert pq.read_schema(ws.path(row["frames_path"])) == FRAME_SCHEMA, row["episode_id"]
    table = _frames_of(ws, f"robocoin/{GOOD}-000000")
    source = pq.read_table(data / GOOD / "data/chunk-000/episode_000000.parquet")
    np.testing.assert_array_equal(_array(table, "robocoin.observation.state"), _array(source, "observation.state"))
    np.testing.assert_array_equal(table.column("robocoin.timestamp").to_numpy(), source.column("timestamp").to_numpy())
    modes = table.column("robocoin.gripper_mode_state").to_pylist()
    grip = _array(source, "gripper_open_scale_state")
    assert modes == [["open" if g >= 0.5 else "closed" for g in frame] for frame in grip]
    assert table.column("robocoin.eef_velocity_state").null_count == table.num_rows  # absent in the source


def test_workspace_mp4s_are_the_source_packets_unchanged(ingested):
    _, ws, data = ingested
    row = {r["episode_id"]: r for r in ws.episodes().to_pylist()}[f"robocoin/{GOOD}-000001"]
    keys = {"front": "cam_high_rgb", "left_wrist": "cam_left_wrist_rgb", "right_wrist": "cam_right_wrist_rgb"}
    cams = {c["role"]: c for c in row["cameras"]}
    for role, key in keys.items():
        source = data / GOOD / f"videos/chunk-000/observation.images.{key}/episode_000001.mp4"
        placed = ws.path(cams[role]["media_path"])
        assert placed.read_bytes() == source.read_bytes()
        assert _packets(placed) == _packets(source)
        assert cams[role]["codec"] == "av1" and (cams[role]["width"], cams[role]["height"]) == (64, 48)
        assert cams[role]["frame_count"] == FRAMES + 2
    chest = cams["cam_chest_rgb"]  # an unmapped stream: catalogued, not placed
    assert chest["media_path"] is None and chest["topic"].endswith(
        "observation.images.cam_chest_rgb/episode_000001.mp4"
    )
    assert not ws.path(f"media/robocoin/{GOOD}-000001/cam_chest_rgb.mp4").exists()


def test_a_codec_lerobot_cannot_read_is_reencoded_once(ingested):
    _, ws, data = ingested
    row = {r["episode_id"]: r for r in ws.episodes().to_pylist()}["robocoin/old_codec-000000"]
    front = next(c for c in row["cameras"] if c["role"] == "front")
    assert front["codec"] == "av1" and "re-encoded from mpeg4" in front["topic"]
    source = data / "old_codec/videos/chunk-000/observation.images.cam_high_rgb/episode_000000.mp4"
    with av.open(str(source)) as a, av.open(str(ws.path(front["media_path"]))) as b:
        want = np.stack([f.to_ndarray(format="rgb24") for f in a.decode(video=0)]).astype(int)
        got = np.stack([f.to_ndarray(format="rgb24") for f in b.decode(video=0)]).astype(int)
    assert got.shape == want.shape == (FRAMES, 48, 64, 3)
    assert np.abs(got - want).mean() < 20  # same pictures, lossy twice


@pytest.mark.parametrize("episode", sorted(BAD))
def test_bad_episode_gets_its_named_error(ingested, episode):
    _, ws, data = ingested
    _, error, words = BAD[episode]
    failures = {r["episode_id"]: r for r in ws.failures().to_pylist()}
    eid = f"robocoin/faulty-{episode:06d}"
    row = failures[eid]
    parquet = str(data / "nested/faulty" / f"data/chunk-000/episode_{episode:06d}.parquet")
    assert row["error"] == error, row["reason"]
    assert words in row["reason"]
    assert row["input_path"] == parquet and parquet in row["reason"] and eid in row["reason"]
    assert not ws.path(ws.frames_relpath(eid)).exists()
    assert not ws.path(ws.media_relpath(eid)).exists()


def test_unknown_platform_says_what_to_add_where(ingested):
    _, ws, data = ingested
    row = {r["episode_id"]: r for r in ws.failures().to_pylist()}["robocoin/unknown_robot-000000"]
    assert row["error"] == "UnknownPlatformError"
    for words in (
        repr(UNKNOWN_ROBOT_TYPE),
        str(data / "unknown_robot"),
        f'[robot."{UNKNOWN_ROBOT_TYPE}"]',
        'front = "observation.images.cam_high_rgb"',
        "--settings FILE",
        "ingest/robocoin/settings.toml",
    ):
        assert words in row["reason"]
    leftovers = [p for p in ws.root.rglob("*") if ".tmp" in p.name or p.name.endswith(".old") or "reencode" in p.name]
    assert leftovers == []


def test_a_user_platforms_file_adds_the_robot(tmp_path):
    data = tmp_path / "data"
    write_sample_dataset(data / "unknown_robot", episodes=1, frames=FRAMES, fps=FPS, faults=("unknown_platform",))
    user = tmp_path / "mine.toml"
    user.write_text(
        f"[platform.{UNKNOWN_ROBOT_TYPE.upper()}]\n"  # matched ignoring case
        'cameras.front = "observation.images.cam_high_rgb"\n'
        'cameras.left_wrist = "observation.images.cam_left_wrist_rgb"\n'
        'cameras.right_wrist = "observation.images.cam_right_wrist_rgb"\n'
        'licence = "cc-by-4.0"\n'
    )
    ws = tmp_path / "ws"
    assert (
        cli(
            [
                "ingest",
                "robocoin",
                str(data),
                "--workspace",
                str(ws),
                "--settings",
                str(user),
                "--workers",
                "1",
                "--no-progress",
            ]
        )
        == 0
    )
    (row,) = Workspace(ws).episodes().to_pylist()
    assert row["robot_type"] == UNKNOWN_ROBOT_TYPE and row["licence"] == "cc-by-4.0"


def test_unchanged_input_is_skipped_and_force_or_a_change_reingests(tmp_path, capsys):
    data = tmp_path / "data"
    root = write_sample_dataset(data / GOOD, episodes=1, frames=FRAMES, fps=FPS)
    args = ["ingest", "robocoin", str(data), "--workspace", str(tmp_path / "ws"), "--workers", "1", "--no-progress"]
    assert cli(args) == 0
    assert cli(args) == 0
    assert "ingested 0, skipped 1" in capsys.readouterr().out
    assert cli([*args, "--force"]) == 0
    assert "ingested 1, skipped 0" in capsys.readouterr().out
    scenes = root / "annotations/scene_annotations.jsonl"
    scenes.write_text(scenes.read_text().replace("kitchen counter", "kitchen island"))
    assert cli(args) == 0
    assert "ingested 1, skipped 0" in capsys.readouterr().out
    (row,) = Workspace(tmp_path / "ws").episodes().to_pylist()
    assert row["scene_text"] == SCENES[main_scene(0)].replace("kitchen counter", "kitchen island")


def test_single_arm_platform_masks_the_missing_arm(tmp_path):
    data = tmp_path / "data"
    write_sample_dataset(data / "piper_pick_block", robot_type="piper", episodes=1, frames=FRAMES, fps=FPS)
    ws = Workspace(tmp_path / "ws")
    summary = run_ingest("robocoin", plan_jobs([data], ws), ws, workers=1, progress=False)
    assert summary.ok, summary.report()
    (row,) = ws.episodes().to_pylist()
    assert sorted(c["role"] for c in row["cameras"]) == ["front", "right_wrist"]
    table = _frames_of(ws, row["episode_id"])
    state, mask = _array(table, "state"), np.stack(table.column("state_mask").to_numpy(zero_copy_only=False))
    assert not mask[:, 0:7].any() and not mask[:, 21].any() and mask[:, 7:14].all() and mask[:, 22].all()
    t = np.arange(len(state)) / FPS
    np.testing.assert_allclose(state[:, 7:10], eef_pose("right", t, 0)[:, :3], atol=1e-6)


def test_platform_names_match_ignoring_case_and_separators_and_bad_files_are_refused(tmp_path):
    platforms = load_platforms()
    for spelling in ("AgiBot-g1", "agibot_g1", "AGIBOT G1"):
        assert platforms.resolve(spelling, tmp_path, []).name == "AgiBot-g1"
    # No robot_type in info.json: the "<Robot>_<task>" folder name decides.
    assert platforms.resolve(None, tmp_path / "Agilex_Cobot_Magic_wipe_the_table", []).name == "Cobot_Magic"
    with pytest.raises(UnknownPlatformError, match="no robot_type"):
        platforms.resolve("None", tmp_path / "some_folder", [])
    bad = tmp_path / "bad.toml"
    bad.write_text('[platform.alpha_bot_2]\ncameras.top = "observation.images.cam_high_rgb"\n')
    with pytest.raises(PlatformFileError, match="unknown camera roles"):
        load_platforms(bad)
    bad.write_text('[platform.alpha_bot_2]\narms = ["middle"]\n')
    with pytest.raises(PlatformFileError, match="arms"):
        load_platforms(bad)


def test_unreadable_meta_and_missing_files_fail_alone(tmp_path, capsys):
    data = tmp_path / "data"
    write_sample_dataset(data / GOOD, episodes=2, frames=FRAMES, fps=FPS)
    (data / GOOD / "data/chunk-000/episode_000001.parquet").unlink()
    broken = data / "broken_meta" / "meta"
    broken.mkdir(parents=True)
    (broken / "info.json").write_text('{"codebase_version": "v2.1", "fps": ')
    newer = data / "v30_dataset" / "meta"
    newer.mkdir(parents=True)
    (newer / "info.json").write_text(json.dumps({"codebase_version": "v3.0", "fps": 30, "features": {}}))
    ws = Workspace(tmp_path / "ws")
    assert cli(["ingest", "robocoin", str(data), "--workspace", str(ws.root), "--workers", "1", "--no-progress"]) == 1
    assert ws.episodes().column("episode_id").to_pylist() == [f"robocoin/{GOOD}-000000"]
    failures = {r["episode_id"]: r for r in ws.failures().to_pylist()}
    assert failures[f"robocoin/{GOOD}-000001"]["error"] == "DatasetLayoutError"
    assert "missing episode parquet" in failures[f"robocoin/{GOOD}-000001"]["reason"]
    assert failures["robocoin/broken_meta"]["error"] == "DatasetLayoutError"
    assert "not readable JSON" in failures["robocoin/broken_meta"]["reason"]
    assert "codebase_version v3.0" in failures["robocoin/v30_dataset"]["reason"]
    capsys.readouterr()
    # nothing to ingest is a wrong argument: exit 2 with the command's one error form
    assert cli(["ingest", "robocoin", str(tmp_path / "ws"), "--workspace", str(tmp_path / "ws2"), "--no-progress"]) == 2
    assert capsys.readouterr().err.startswith("activescale: error: no RoboCOIN datasets")


def test_datasets_with_the_same_folder_name_get_distinct_ids(tmp_path):
    roots = [tmp_path / "a" / "set", tmp_path / "b" / "set", tmp_path / "c" / "other"]
    assert dataset_names(roots) == {roots[0]: "a-set", roots[1]: "b-set", roots[2]: "other"}


def test_export_loads_in_lerobot_with_features_shapes_and_lengths(exported):
    ws, _, ds = exported
    catalog = sorted(ws.episodes().to_pylist(), key=lambda e: e["episode_id"])
    assert ds.meta.total_episodes == len(catalog)
    assert [int(x) for x in ds.meta.episodes["length"]] == [e["frame_count"] for e in catalog]
    assert len(ds) == sum(e["frame_count"] for e in catalog)
    shapes = {k: tuple(v["shape"]) for k, v in ds.meta.features.items()}
    assert shapes["observation.state"] == (23,) and shapes["action"] == (23,) and shapes["valid.action"] == (23,)
    for role in schemas.CAMERA_ROLES:
        assert ds.meta.features[f"observation.images.{role}"]["dtype"] == "video"
        assert shapes[f"observation.images.{role}"] == (48, 64, 3)
    assert "observation.images.cam_chest_rgb" not in ds.meta.features
    second = catalog[1]
    start = int(ds.meta.episodes["dataset_from_index"][1])
    item = ds[start + 5]
    assert item["episode_index"].item() == 1 and item["frame_index"].item() == 5
    assert item["task"] == second["task"]
    assert tuple(item["observation.images.front"].shape) == (3, 48, 64)
    state = _array(_frames_of(ws, second["episode_id"]), "state")
    np.testing.assert_array_equal(item["observation.state"].numpy(), state[5].astype(np.float32))
    assert not bool(item["valid.observation.camera_pose"])


def test_exported_mp4_holds_the_source_packets_unchanged(exported, ingested):
    ws, shard, ds = exported
    _, _, data = ingested
    catalog = sorted(ws.episodes().to_pylist(), key=lambda e: e["episode_id"])
    assert catalog[1]["episode_id"] == f"robocoin/{GOOD}-000001"
    key = "observation.images.left_wrist"
    meta = ds.meta.episodes
    chunk, file = int(meta[f"videos/{key}/chunk_index"][1]), int(meta[f"videos/{key}/file_index"][1])
    dst = _packets(shard / f"videos/{key}/chunk-{chunk:03d}/file-{file:03d}.mp4")  # episode 1's own file
    source = _packets(data / GOOD / "videos/chunk-000/observation.images.cam_left_wrist_rgb/episode_000001.mp4")
    assert dst == source
    assert float(meta[f"videos/{key}/from_timestamp"][1]) == 0.0


@pytest.mark.parametrize("key", ["data_path", "video_path"])
@pytest.mark.parametrize("template", ["../outside/episode_{episode_index:06d}.parquet", "/etc/{episode_index}"])
def test_info_paths_outside_the_dataset_are_refused(tmp_path, key, template, capsys):
    data = tmp_path / "data"
    root = write_sample_dataset(data / "alpha_bot_2_escape", episodes=1, frames=FRAMES, fps=FPS)
    info = json.loads((root / "meta" / "info.json").read_text())
    info[key] = template
    (root / "meta" / "info.json").write_text(json.dumps(info))
    ws = Workspace(tmp_path / "ws")
    assert cli(["ingest", "robocoin", str(data), "--workspace", str(ws.root), "--workers", "1", "--no-progress"]) == 1
    (failure,) = ws.failures().to_pylist()
    assert failure["error"] == "DatasetLayoutError" and "outside the dataset folder" in failure["reason"]
    assert ws.episodes().num_rows == 0 and not list((ws.root / "media").rglob("*.mp4"))
