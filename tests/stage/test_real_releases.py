"""Real releases as published: RoboCOIN robots of different camera sizes and EgoVerse vendors
(Mecka, Scale), read from ../shared/real-data/ as they are, ingested, exported with no flags, loaded
in LeRobot with delta_timestamps and passed through `--check`.

RoboCOIN datasets are built around the real metadata (robocoin_specs.json transcribes five robots'
published info.json; G1edu-u3's and realman's info.json files are used unchanged) with synthetic rows
and AV1 videos at the published sizes. The EgoVerse episodes were written by EgoVerse's own writer.
"""

import json
import logging

import numpy as np
import pyarrow.parquet as pq
import pytest
import zarr
from lerobot.datasets import LeRobotDataset

import schemas
from activescale.cli import main as cli
from core.workspace import Workspace
from ingest.robocoin.settings import load_platforms
from samples.robocoin import info_from_spec, write_dataset_from_info
from tests.real_data import REAL, needs_real_data

pytestmark = needs_real_data
ROBOTS = [  # spec name in robocoin_specs.json -> (platform, front key, wrist keys, grippers)
    ("Split_aloha_fold_the_pants", "Split_aloha", "cam_high_rgb", ("cam_left_wrist_rgb", "cam_right_wrist_rgb"), True),
    (
        "Galbot_g1_steamer_storage_baozi_f",
        "Galbot_g1",
        "cam_high_rgb",
        ("cam_left_wrist_rgb", "cam_right_wrist_rgb"),
        True,
    ),
    (
        "leju_robot_pass_the_cleaner_c",
        "leju_robot",
        "camera_head_rgb",
        ("camera_left_wrist_rgb", "camera_right_wrist_rgb"),
        False,
    ),
    (
        "R1_Lite_move_the_position_of_the_rubiks_cube",
        "R1_Lite",
        "cam_high_left_rgb",
        ("cam_left_wrist_rgb", "cam_right_wrist_rgb"),
        True,
    ),
    ("AIRBOT_MMK2_cup_storage", "AIRBOT_MMK2", "cam_high_rgb", ("cam_left_wrist_rgb", "cam_right_wrist_rgb"), False),
]
FRAMES = 20


def export(ws: Workspace, out, *extra) -> int:
    return cli(
        ["export", "lerobot", "--workspace", str(ws.root), "--out", str(out), "--name", "m", "--no-progress", *extra]
    )


def load_with_windows(shard, fps: int) -> LeRobotDataset:
    info = json.loads((shard / "meta/info.json").read_text())
    cameras = [k for k, f in info["features"].items() if f["dtype"] == "video"]
    return LeRobotDataset(
        f"activescale/{shard.name}",
        root=shard,
        video_backend="pyav",
        delta_timestamps={
            **{key: [k / fps for k in (-16, 0)] for key in cameras},
            "action": [k / fps for k in range(10)],
        },
    )


@pytest.fixture(scope="module")
def robocoin(tmp_path_factory):
    root = tmp_path_factory.mktemp("robocoin_real")
    specs = json.loads((REAL / "robocoin_meta" / "robocoin_specs.json").read_text())
    for name, *_ in ROBOTS:
        write_dataset_from_info(
            root / "release" / name, info_from_spec(specs[name]), frames=FRAMES, subtasks=specs[name]["subtasks"]
        )
    for name in ("G1edu-u3_place_plastic_bowl_ag", "realman_example_dataset_1"):
        info = json.loads((REAL / "robocoin_meta" / f"{name}.info.json").read_text())
        write_dataset_from_info(root / "release" / name, info, frames=FRAMES)
    ws = Workspace(root / "ws")
    rc = cli(
        [
            "ingest",
            "robocoin",
            str(root / "release"),
            str(REAL / "robocoin"),
            "--workspace",
            str(ws.root),
            "--workers",
            "2",
            "--no-progress",
        ]
    )
    return root, ws, rc, specs


def test_robocoin_robots_ingest_with_their_published_cameras(robocoin):
    root, ws, rc, specs = robocoin
    assert rc == 1  # the three datasets below fail alone
    rows = {r["episode_id"]: r for r in ws.episodes().to_pylist()}
    for name, platform, front, wrists, grippers in ROBOTS:
        row = rows[f"robocoin/{name}-000000"]
        assert row["robot_type"] == specs[name]["robot_type"] and row["frame_count"] == FRAMES
        assert load_platforms().resolve(specs[name]["robot_type"], root / "release" / name, []).name == platform
        cams = {c["role"]: c for c in row["cameras"] if c["media_path"]}
        assert set(cams) == set(schemas.CAMERA_ROLES)
        for role, key in zip(schemas.CAMERA_ROLES, (front, *wrists)):
            h, w = specs[name]["videos"][f"observation.images.{key}"]
            assert (cams[role]["height"], cams[role]["width"], cams[role]["frame_count"]) == (h, w, FRAMES), (
                name,
                role,
            )
        table = pq.read_table(ws.path(row["frames_path"]))
        parquet = pq.read_table(root / "release" / name / "data/chunk-000/episode_000000.parquet")
        pose = np.array(parquet.column("eef_sim_pose_state").to_pylist())
        state = np.array(table.column("state").to_pylist())
        mask = np.array(table.column("state_mask").to_pylist())
        np.testing.assert_allclose(state[:, 0:3], pose[:, 0:3], atol=1e-6)  # left xyz, right xyz as published
        np.testing.assert_allclose(state[:, 7:10], pose[:, 6:9], atol=1e-6)
        assert mask[:, 21:23].all() if grippers else not mask[:, 21:23].any()  # dexterous hands: masked
        np.testing.assert_allclose(np.diff(table.column("timestamp").to_numpy()), 1e9 / specs[name]["fps"], atol=1)

    g1 = rows["robocoin/release-G1edu-u3_place_plastic_bowl_ag-000000"]  # robot_type null, one ego_view camera
    assert g1["robot_type"] == "G1edu-u3"
    assert [c["role"] for c in g1["cameras"] if c["media_path"]] == ["front"]

    failures = {f["episode_id"]: f for f in ws.failures().to_pylist()}
    assert set(failures) == {
        "robocoin/realman_example_dataset_1-000000",
        "robocoin/G1-policy-train-000029",
        "robocoin/robocoin-G1edu-u3_place_plastic_bowl_ag",
    }, failures
    assert "no column 'eef_sim_pose_state'" in failures["robocoin/realman_example_dataset_1-000000"]["reason"]
    assert "no column 'eef_sim_pose_state'" in failures["robocoin/G1-policy-train-000029"]["reason"]
    assert "[robot.G1edu-u3]" in failures["robocoin/G1-policy-train-000029"]["reason"]  # today's spelling
    assert "Git LFS pointer" in failures["robocoin/robocoin-G1edu-u3_place_plastic_bowl_ag"]["reason"]


def test_robocoin_warnings_say_what_was_chosen_once_per_dataset(tmp_path, caplog):
    info = json.loads((REAL / "robocoin_meta" / "G1edu-u3_place_plastic_bowl_ag.info.json").read_text())
    write_dataset_from_info(tmp_path / "G1edu-u3_place_plastic_bowl_ag", info, episodes=2, frames=FRAMES)
    with caplog.at_level(logging.WARNING):
        args = [
            "ingest",
            "robocoin",
            str(tmp_path / "G1edu-u3_place_plastic_bowl_ag"),
            "--workspace",
            str(tmp_path / "ws"),
        ]
        assert cli([*args, "--workers", "1", "--no-progress"]) == 0
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert sum("has no robot_type; platform G1edu-u3 chosen by the folder name" in w for w in warnings) == 1
    assert sum("left_wrist is not exported" in w for w in warnings) == 1  # per dataset, not per episode


def test_robocoin_robots_of_different_camera_sizes_export_with_no_flags(robocoin):
    root, ws, _, specs = robocoin
    out = root / "export"
    assert export(ws, out) == 0
    manifest = json.loads((out / "m/mixture.json").read_text())
    shards = {s["name"]: s for s in manifest["shards"]}
    by_episode = {}
    for s in shards.values():
        shard = out / "m" / s["name"]
        info = json.loads((shard / "meta/info.json").read_text())
        ds = load_with_windows(shard, info["fps"])
        for e in range(ds.meta.total_episodes):
            by_episode[ds.meta.episodes[e]["tasks"][0], int(ds.meta.episodes[e]["length"])] = s["name"]
        item = ds[ds.meta.episodes[0]["dataset_from_index"] + 5]
        for key, feat in info["features"].items():
            if feat["dtype"] == "video":
                assert tuple(item[key].shape) == (2, 3, *feat["shape"][:2])
        assert tuple(item["action"].shape) == (10, 23)
    assert len(shards) == 6  # one per camera-size group: 5 robots of 4 distinct layouts + G1's front-only
    names = sorted(shards)
    assert all(n.startswith("robocoin-front") for n in names), names
    assert "robocoin-front720x1280-lwrist480x640-rwrist480x640-0000" in names  # Split_aloha
    assert "robocoin-front480x640-lwrist368x640-rwrist368x640-0000" in names  # Galbot_g1
    assert "robocoin-front480x640-0000" in names  # G1edu-u3: one camera
    assert cli(["export", "lerobot", "--check", str(out / "m")]) == 0


@pytest.fixture(scope="module")
def egoverse(tmp_path_factory):
    root = tmp_path_factory.mktemp("egoverse_real")
    ws = Workspace(root / "ws")
    rc = cli(
        ["ingest", "egoverse", str(REAL / "egoverse"), "--workspace", str(ws.root), "--workers", "2", "--no-progress"]
    )
    return root, ws, rc


def _frames(ws, eid):
    row = {r["episode_id"]: r for r in ws.episodes().to_pylist()}[eid]
    table = pq.read_table(ws.path(row["frames_path"]))
    return row, {
        c: np.array(table.column(c).to_pylist()) for c in ("state", "state_mask", "camera_pose", "camera_pose_valid")
    }


def test_mecka_intrinsics_are_rescaled_to_the_stored_jpegs(egoverse):
    _, ws, rc = egoverse
    assert rc == 0
    row, f = _frames(ws, "egoverse/mecka_ep1")
    group = zarr.open_group(str(REAL / "egoverse" / "mecka_ep1.zarr"), mode="r")
    attrs = dict(group.attrs)
    intr = attrs["intrinsics"]  # {w, h, fl_x, fl_y, cx, cy, …} for the 1920x1080 source
    (cam,) = row["cameras"]
    assert (cam["width"], cam["height"]) == (640, 360) and row["frame_count"] == attrs["total_frames"] == 120
    scale = 640 / intr["w"]
    assert (cam["fx"], cam["fy"], cam["cx"], cam["cy"]) == pytest.approx(
        (intr["fl_x"] * scale, intr["fl_y"] * scale, intr["cx"] * scale, intr["cy"] * scale)
    )
    assert f["camera_pose_valid"].all()
    fov_y, fov_x = 2 * np.arctan(intr["h"] / (2 * intr["fl_y"])), 2 * np.arctan(intr["w"] / (2 * intr["fl_x"]))
    np.testing.assert_allclose(f["camera_pose"][:, 7:], np.tile([fov_y, fov_x], (120, 1)), rtol=1e-6)
    head = np.asarray(group["obs_head_pose"][:120])  # xyz + wxyz as stored
    np.testing.assert_allclose(f["camera_pose"][:, :7], head[:, [0, 1, 2, 4, 5, 6, 3]], atol=1e-6)


def test_scale_spans_keep_their_last_frame_and_its_sentinel_rows_are_masked(egoverse):
    _, ws, _ = egoverse
    row, f = _frames(ws, "egoverse/task42_episode_000000")
    group = zarr.open_group(str(REAL / "egoverse" / "task42_episode_000000.zarr"), mode="r")
    written = [json.loads(bytes(a)) for a in group["annotations"][:]]
    assert [(s["start"], s["end"], s["text"]) for s in row["subtasks"]] == [
        (a["start_idx"], a["end_idx"] + 1, a["text"])
        for a in written  # Scale writes end_idx inclusive
    ]
    assert row["subtasks"][-1]["end"] == row["frame_count"] == 120
    right = np.asarray(group["right.obs_wrist_pose"][:120])
    untracked = np.any(np.abs(right) >= 1e8, axis=1)
    assert untracked[60:70].all() and untracked.sum() == 10
    np.testing.assert_array_equal(f["state_mask"][:, 7], ~untracked)
    (cam,) = row["cameras"]
    assert (cam["width"], cam["height"], cam["fx"]) == (640, 480, 320.0) and f["camera_pose_valid"].all()


def test_mecka_and_scale_export_with_no_flags_load_and_check(egoverse):
    root, ws, _ = egoverse
    out = root / "export"
    assert export(ws, out) == 0
    names = sorted(s["name"] for s in json.loads((out / "m/mixture.json").read_text())["shards"])
    assert names == ["egoverse-front360x640-0000", "egoverse-front480x640-0000"]
    for name, shape in zip(names, [(360, 640), (480, 640)]):
        ds = load_with_windows(out / "m" / name, 30)
        item = ds[40]
        assert tuple(item["observation.images.front"].shape) == (2, 3, *shape)
        assert tuple(item["action"].shape) == (10, 23)
    assert cli(["export", "lerobot", "--check", str(out / "m")]) == 0
