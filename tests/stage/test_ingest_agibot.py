"""`activescale ingest agibot`: AgiBot World releases (folders and tar shards) → workspace → LeRobot.

Fixtures are written in the real layout with h5py and PyAV (samples.agibot); expected values
come from the sample's own analytic functions and independent numpy formulas, not from the converter.
"""

import json
import logging
import os

import av
import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest
from lerobot.datasets import LeRobotDataset

import schemas
from activescale.cli import main as cli
from core.workspace import Workspace
from samples import agibot as S
from tests.helpers import failed, ingest, quat_matrix, rows

W, H, N = 64, 48, 45
GOOD = [
    S.EpisodeSpec(327, 648642, N),
    S.EpisodeSpec(327, 648643, N, commanded=(5, 40)),
    S.EpisodeSpec(351, 700010, N, faults=("no_extrinsics",)),
    S.EpisodeSpec(351, 700012, N, faults=("dexhand",)),
]
BAD = {
    700101: ("action_longer_than_state", "ActionLongerThanStateError"),
    700102: ("truncated_mp4", "VideoFileError"),
    700103: ("frame_count_mismatch", "VideoFileError"),
    700104: ("non_unit_quaternion", "EpisodeDataError"),
    700105: ("missing_key", "H5LayoutError"),
    700106: ("shape_mismatch", "H5LayoutError"),
    700107: ("simulated", "SimulatedDataError"),
    700108: ("nan_velocity", "EpisodeDataError"),  # NaN base velocity on a commanded frame: never stored as valid
    700109: ("nan_position", "EpisodeDataError"),  # named by key and frame, not as a quaternion problem
    700110: ("empty_mp4", "VideoFileError"),  # "empty (0 bytes)", not FFmpeg's "[Errno 22]"
}


def frame_table(ws: Workspace, eid: str):
    table = pq.read_table(ws.path(rows(ws)[eid]["frames_path"]))
    return {name: np.array(table.column(name).to_pylist()) for name in table.column_names if name != "episode_id"}


def same_rotation(q_a, q_b, tol=1e-5) -> bool:
    return bool(np.all(np.abs(np.abs(np.einsum("...i,...i", q_a, q_b)) - 1) < tol))


def packets(path, start=0, count=None) -> list[bytes]:
    with av.open(str(path)) as c:
        data = [bytes(p) for p in c.demux(c.streams.video[0]) if p.size]
    return data[start : None if count is None else start + count]


@pytest.fixture(scope="module")
def release(tmp_path_factory):
    root = tmp_path_factory.mktemp("agibot")
    specs = GOOD + [S.EpisodeSpec(352, eid, N, faults=(fault,)) for eid, (fault, _) in BAD.items()]
    rel = S.write_sample_release(root / "release", specs, width=W, height=H)
    ws = Workspace(root / "ws")
    return rel, ws, ingest("agibot", rel, ws.root, workers=2)


def test_bad_episodes_fail_with_their_error_and_the_rest_is_ingested(release):
    rel, ws, rc = release
    assert rc == 1
    ingested = rows(ws)
    assert set(ingested) == {f"agibot/{s.task_id}-{s.episode_id}" for s in GOOD}
    failures = failed(ws)
    assert set(failures) == {f"agibot/352-{eid}" for eid in BAD}
    for eid, (fault, error) in BAD.items():
        f = failures[f"agibot/352-{eid}"]
        assert f["error"] == error, (fault, f["reason"])
        assert str(eid) in f["reason"]  # names the file / episode
    assert "not real AgiBot World" in failures["agibot/352-700107"]["reason"]
    assert "44 video frames but 45 state frames" in failures["agibot/352-700103"]["reason"]
    assert "/state/end/position[5, 1, 2] is nan" in failures["agibot/352-700109"]["reason"]
    assert "frame 5" in failures["agibot/352-700109"]["reason"]
    assert "empty (0 bytes)" in failures["agibot/352-700110"]["reason"]
    # Nothing of a failed episode is left in the workspace.
    assert not (ws.root / "media" / "agibot" / "352-700101").exists()
    assert not (ws.root / "frames" / "agibot" / "352-700104.parquet").exists()


def test_state_poses_keep_xyzw_and_grippers_are_opening_fractions(release):
    rel, ws, _ = release
    f = frame_table(ws, "agibot/327-648642")
    k = np.arange(N)
    for arm, block in ((0, schemas.LEFT_EE_SLICE), (1, schemas.RIGHT_EE_SLICE)):
        pos, quat = S.flange_pose(arm, k)
        np.testing.assert_allclose(f["state"][:, block][:, :3], pos, atol=1e-6)
        # Stored as the source's xyzw (a wxyz mix-up would fail this).
        with h5py.File(rel / "proprio_stats/327/648642/proprio_stats.h5") as h5:
            raw = h5["state/end/orientation"][:, arm]
        assert same_rotation(f["state"][:, block][:, 3:], raw) and same_rotation(raw, quat)
        np.testing.assert_allclose(quat_matrix(f["state"][:, block][:, 3:]), quat_matrix(quat), atol=1e-6)
    np.testing.assert_allclose(f["state"][:, 21], S.gripper_mm(0, k) / S.GRIPPER_FULL_MM, atol=1e-6)
    np.testing.assert_allclose(f["state"][:, 22], S.gripper_mm(1, k) / S.GRIPPER_FULL_MM, atol=1e-6)
    assert f["state_mask"].all()
    # Sign continuity along the episode.
    q = f["state"][:, 3:7]
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) >= 0)


def test_head_camera_pose_from_aligned_extrinsics_and_fov(release):
    _, ws, _ = release
    f = frame_table(ws, "agibot/327-648642")
    rot, trans = S.head_camera_pose(np.arange(N))
    cam = f["state"][:, schemas.CAMERA_SLICE]
    np.testing.assert_allclose(cam[:, :3], trans, atol=1e-6)
    np.testing.assert_allclose(quat_matrix(cam[:, 3:]), rot, atol=1e-6)
    assert f["camera_pose_valid"].all()
    intr = S.head_intrinsics(W, H)
    assert intr["fx"] == pytest.approx(S.HEAD_INTRINSICS["fx"] * W / 640)  # the 640x480 camera's, at the videos' size
    fov_y, fov_x = 2 * np.arctan(H / (2 * intr["fy"])), 2 * np.arctan(W / (2 * intr["fx"]))
    np.testing.assert_allclose(f["camera_pose"][:, 7:], np.tile([fov_y, fov_x], (N, 1)), atol=1e-6)
    np.testing.assert_allclose(f["camera_pose"][:, :3], trans, atol=1e-6)
    # Action camera = realized pose at t+1, last frame repeated.
    np.testing.assert_allclose(f["action"][:-1, 14:17], trans[1:], atol=1e-6)
    np.testing.assert_allclose(f["action"][-1, 14:17], trans[-1], atol=1e-6)
    front = next(c for c in rows(ws)["agibot/327-648642"]["cameras"] if c["role"] == "front")
    assert front["fx"] == intr["fx"] and front["cx"] == intr["ppx"]


def test_intrinsics_of_another_image_size_are_left_out_not_turned_into_a_wrong_fov(tmp_path, caplog):
    """The head camera's 640x480 intrinsics beside a 64x48 video: the principal point lies outside the
    frame, so the fov they give would be wrong. They are dropped with a warning, and the camera token
    is invalid (as without intrinsics); the poses are kept."""
    root = S.write_sample_release(tmp_path / "release", [S.EpisodeSpec(327, 700010, 30)], width=W, height=H)
    (params,) = root.rglob("head_intrinsic_params.json")
    params.write_text(json.dumps({"intrinsic": S.HEAD_INTRINSICS}))
    ws = Workspace(tmp_path / "ws")
    with caplog.at_level(logging.WARNING):
        assert cli(["ingest", "agibot", str(root), "--workspace", str(ws.root), "--workers", "1", "--no-progress"]) == 0
    assert "principal point (322.1, 241.7) lies outside the 64x48 image" in caplog.text
    f = frame_table(ws, "agibot/327-700010")
    assert not f["camera_pose_valid"].any() and f["state_mask"][:, schemas.CAMERA_SLICE].all()
    front = next(c for c in rows(ws)["agibot/327-700010"]["cameras"] if c["role"] == "front")
    assert front["fx"] is None and front["cx"] is None


def test_actions_placed_by_index_and_never_commanded_frames_masked(release):
    _, ws, _ = release
    f = frame_table(ws, "agibot/327-648643")  # commanded on frames 5..39 only
    k = np.arange(N)
    sent = (k >= 5) & (k < 40)
    for dims in (slice(0, 14), [21, 22]):
        np.testing.assert_array_equal(
            f["action_mask"][:, dims], np.repeat(sent[:, None], f["action_mask"][:, dims].shape[1], 1)
        )
    assert np.all(f["action"][~sent][:, :14] == 0) and np.all(f["action"][~sent][:, 21:] == 0)  # masked, not faked
    for arm, block in ((0, schemas.LEFT_EE_SLICE), (1, schemas.RIGHT_EE_SLICE)):
        pos, quat = S.commanded_flange_pose(arm, k)
        np.testing.assert_allclose(f["action"][sent][:, block][:, :3], pos[sent], atol=1e-6)
        assert same_rotation(f["action"][sent][:, block][:, 3:], quat[sent])
    # Gripper commands: AgiBot 0 = open / 1 = closed → contract 1 = open.
    np.testing.assert_allclose(f["action"][sent][:, 21], 1 - S.gripper_command(0, k[sent]), atol=1e-6)
    np.testing.assert_allclose(f["action"][sent][:, 22], 1 - S.gripper_command(1, k[sent]), atol=1e-6)
    np.testing.assert_array_equal(f["base_velocity_valid"], sent)
    np.testing.assert_allclose(f["base_velocity"][sent], S.base_velocity(k[sent]), atol=1e-6)
    np.testing.assert_array_equal(f["agibot.action.joint.valid"], sent)


def test_missing_extrinsics_and_dexterous_hands_are_masked(release):
    _, ws, _ = release
    f = frame_table(ws, "agibot/351-700010")
    assert not f["state_mask"][:, 14:21].any() and not f["camera_pose_valid"].any()
    assert f["state_mask"][:, :14].all() and f["state_mask"][:, 21:].all()
    assert rows(ws)["agibot/351-700010"]["camera_pose_valid_fraction"] == 0.0
    hands = frame_table(ws, "agibot/351-700012")
    assert not hands["state_mask"][:, 21:].any() and not hands["action_mask"][:, 21:].any()
    assert hands["agibot.state.effector.position"].shape == (N, 12)


def test_language_and_subtask_spans(release):
    rel, ws, _ = release
    info = {e["episode_id"]: e for e in json.loads((rel / "task_info/task_327.json").read_text())}
    ep = rows(ws)["agibot/327-648642"]
    assert ep["task"] == info[648642]["task_name"] and ep["scene_text"] == info[648642]["init_scene_text"]
    spans = info[648642]["label_info"]["action_config"]
    assert [(s["start"], s["end"], s["text"], s["skill"]) for s in ep["subtasks"]] == [
        (s["start_frame"], s["end_frame"], s["action_text"], s["skill"]) for s in spans
    ]
    index = frame_table(ws, "agibot/327-648642")["subtask_index"]
    expected = np.full(N, -1)
    for i, s in enumerate(spans):
        expected[s["start_frame"] : s["end_frame"]] = i
    np.testing.assert_array_equal(index, expected)
    assert rows(ws)["agibot/327-648643"]["subtasks"] == []  # empty action_config is fine
    # Other streams are in the catalog, not copied.
    extra = [c for c in ep["cameras"] if c["role"] == "head_center_fisheye_color"]
    assert len(extra) == 1 and extra[0]["media_path"] is None


def test_videos_pass_through_byte_identical_into_workspace_and_export(release, tmp_path):
    rel, ws, _ = release
    ep = rows(ws)["agibot/327-648642"]
    src = {"front": "head_color", "left_wrist": "hand_left_color", "right_wrist": "hand_right_color"}
    for cam in (c for c in ep["cameras"] if c["media_path"]):
        source = rel / "observations/327/648642/videos" / f"{src[cam['role']]}.mp4"
        assert ws.path(cam["media_path"]).read_bytes() == source.read_bytes()
    out = tmp_path / "export"
    assert (
        cli(["export", "lerobot", "--workspace", str(ws.root), "--out", str(out), "--name", "m", "--no-progress"]) == 0
    )
    shard = out / "m" / "agibot-0000"
    ds = LeRobotDataset("activescale/agibot-0000", root=shard, video_backend="pyav")
    catalog = sorted(rows(ws).values(), key=lambda e: e["episode_id"])
    assert ds.meta.total_episodes == len(GOOD)
    assert [int(x) for x in ds.meta.episodes["length"]] == [e["frame_count"] for e in catalog] == [N] * len(GOOD)
    position = [e["episode_id"] for e in catalog].index("agibot/327-648642")
    start = int(ds.meta.episodes["dataset_from_index"][position])
    video = shard / "videos/observation.images.front/chunk-000/file-000.mp4"
    assert packets(video, start, N) == packets(rel / "observations/327/648642/videos/head_color.mp4")
    item = ds[start + 7]
    assert tuple(item["observation.images.front"].shape) == (3, H, W)
    np.testing.assert_allclose(item["observation.state"][:3].numpy(), S.flange_pose(0, np.array([7]))[0][0], atol=1e-6)
    assert item["task"] == "Sample task 327"


def test_tar_shards_and_nested_parameters_give_the_same_episodes(release, tmp_path, capsys, monkeypatch):
    rel, ws, _ = release
    spec = [S.EpisodeSpec(327, 648642, N)]
    packed = S.write_sample_release(tmp_path / "packed", spec, width=W, height=H, nested_parameters=True, packed=True)
    assert not list(packed.rglob("*.h5"))  # everything is inside tars
    ws2 = Workspace(tmp_path / "ws")
    assert cli(["ingest", "agibot", str(packed), "--workspace", str(ws2.root), "--workers", "1", "--no-progress"]) == 0
    a, b = frame_table(ws, "agibot/327-648642"), frame_table(ws2, "agibot/327-648642")
    for key in ("state", "state_mask", "action", "action_mask", "camera_pose", "subtask_index"):
        np.testing.assert_array_equal(a[key], b[key])
    cam = next(c for c in rows(ws2)["agibot/327-648642"]["cameras"] if c["role"] == "front")
    assert packets(ws2.path(cam["media_path"])) == packets(rel / "observations/327/648642/videos/head_color.mp4")
    # Unchanged input: skipped.
    capsys.readouterr()
    assert cli(["ingest", "agibot", str(packed), "--workspace", str(ws2.root), "--workers", "1", "--no-progress"]) == 0
    assert "ingested 0, skipped 1" in capsys.readouterr().out
    # The same release named another way (relative, from another folder): the same input, skipped.
    monkeypatch.chdir(packed.parent)
    again = ["ingest", "agibot", f"./{packed.name}/../{packed.name}", "--workspace", str(ws2.root), "--workers", "1"]
    assert cli([*again, "--no-progress"]) == 0
    assert "ingested 0, skipped 1" in capsys.readouterr().out


def test_tar_members_that_escape_are_refused(tmp_path):
    specs = [S.EpisodeSpec(327, 648660, 30), S.EpisodeSpec(327, 648661, 30)]
    packed = S.write_sample_release(tmp_path / "rel", specs, width=W, height=H, packed=True)
    tar = next((packed / "observations").glob("*.tar"))
    S.add_tar_member(tar, "../648661/videos/hand_left_color.mp4", b"overwrite attempt")
    S.add_tar_member(tar, "/tmp/evil-activescale.txt", b"absolute")
    S.add_tar_member(tar, "../../escape.txt", b"climb")
    ws = Workspace(tmp_path / "ws")
    before = sorted(p for p in tmp_path.rglob("*") if p.is_file())
    assert cli(["ingest", "agibot", str(packed), "--workspace", str(ws.root), "--workers", "1", "--no-progress"]) == 1
    assert set(rows(ws)) == {"agibot/327-648660"}
    failures = failed(ws)
    assert failures["agibot/327-648661"]["error"] == "TarMemberError"
    assert "../648661/videos/hand_left_color.mp4" in failures["agibot/327-648661"]["reason"]
    unplaced = [f for eid, f in failures.items() if eid.startswith("agibot/unsafe-")]
    assert len(unplaced) == 1 and "escape.txt" in unplaced[0]["reason"] and "evil-activescale" in unplaced[0]["reason"]
    # Nothing was written outside the workspace.
    after = sorted(p for p in tmp_path.rglob("*") if p.is_file() and ws.root not in p.parents)
    assert after == before
    assert not (tmp_path / "escape.txt").exists() and not os.path.exists("/tmp/evil-activescale.txt")


@pytest.mark.parametrize("packed", [False, True])
def test_the_same_episode_id_in_two_tasks_is_two_episodes(tmp_path, packed):
    specs = [S.EpisodeSpec(327, 700001, 45), S.EpisodeSpec(390, 700001, 60)]
    root = S.write_sample_release(tmp_path / "release", specs, width=64, height=48, packed=packed)
    ws = Workspace(tmp_path / "ws")
    assert cli(["ingest", "agibot", str(root), "--workspace", str(ws.root), "--workers", "1", "--no-progress"]) == 0
    rows = {r["episode_id"]: r for r in ws.episodes().to_pylist()}
    assert sorted(rows) == ["agibot/327-700001", "agibot/390-700001"]
    assert (rows["agibot/327-700001"]["frame_count"], rows["agibot/390-700001"]["frame_count"]) == (45, 60)
    assert rows["agibot/327-700001"]["task"] != rows["agibot/390-700001"]["task"]


def test_tasks_selects_tasks_and_names_one_the_release_lacks(tmp_path, caplog, capsys):
    specs = [S.EpisodeSpec(327, 700001, 30), S.EpisodeSpec(390, 700002, 30)]
    root = S.write_sample_release(tmp_path / "release", specs, width=64, height=48)
    ws = Workspace(tmp_path / "ws")
    args = ["ingest", "agibot", str(root), "--workspace", str(ws.root), "--workers", "1", "--no-progress"]
    with caplog.at_level(logging.WARNING):
        assert cli([*args, "--tasks", "390,999"]) == 0
    assert [r["episode_id"] for r in ws.episodes().to_pylist()] == ["agibot/390-700002"]
    assert "--tasks: no episode of task 999 in the release (its tasks: 327, 390)" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        assert cli([*args, "--tasks", "999"]) == 2  # nothing to ingest: a usage error, and the reason said
    assert "no episode of task 999" in caplog.text and "no AgiBot episodes found" in capsys.readouterr().err


def test_an_unreadable_tar_shard_fails_alone(tmp_path):
    import gzip
    import tarfile

    root = S.write_sample_release(
        tmp_path / "release", [S.EpisodeSpec(390, 700001, 40)], width=64, height=48, packed=True
    )
    shards = root / "observations"
    good = next(shards.glob("*.tar"))
    (shards / "zero.tar").write_bytes(b"")
    (shards / "truncated.tar").write_bytes(good.read_bytes()[:700])
    (shards / "gzipped.tar").write_bytes(gzip.compress(good.read_bytes()))
    with tarfile.open(shards / "huge.tar", "w") as tar:  # a member declaring far more bytes than the shard holds
        info = tarfile.TarInfo("390/700002/videos/head_color.mp4")
        info.size = 4 << 30  # ustar: no extended header
        tar.addfile(info)
    huge = (shards / "huge.tar").read_bytes()
    (shards / "huge.tar").write_bytes(huge[:1024])
    ws = Workspace(tmp_path / "ws")
    assert cli(["ingest", "agibot", str(root), "--workspace", str(ws.root), "--workers", "1", "--no-progress"]) == 1
    assert [r["episode_id"] for r in ws.episodes().to_pylist()] == ["agibot/390-700001"]
    failures = {r["input_path"]: r for r in ws.failures().to_pylist()}
    for name in ("zero", "truncated", "gzipped"):
        row = failures[str(shards / f"{name}.tar")]
        assert row["error"] == "ReleaseFileError" and "not a readable uncompressed .tar shard" in row["reason"]
    assert any("past the end of the shard" in r["reason"] for r in failures.values())


def test_lable_info_is_read_and_missing_labels_are_warned_about(tmp_path, caplog):
    """A public Beta description spells the key `lable_info`: both spellings give the same spans; an
    entry without either is a warning naming the file and the episode, never a silent loss."""
    import logging

    specs = [S.EpisodeSpec(390, 648640, N), S.EpisodeSpec(390, 648642, N), S.EpisodeSpec(390, 648644, N)]
    rel = S.write_sample_release(tmp_path / "release", specs, width=W, height=H)
    task_file = rel / "task_info" / "task_390.json"
    entries = json.loads(task_file.read_text())
    expected = entries[0]["label_info"]["action_config"]
    entries[1]["lable_info"] = entries[1].pop("label_info")
    del entries[2]["label_info"]
    task_file.write_text(json.dumps(entries))
    ws = Workspace(tmp_path / "ws")
    args = ["ingest", "agibot", str(rel), "--workspace", str(ws.root), "--workers", "1", "--no-progress"]
    with caplog.at_level(logging.WARNING):
        assert cli(args) == 0
    spans = {eid: [(s["start"], s["end"], s["text"]) for s in ep["subtasks"]] for eid, ep in rows(ws).items()}
    want = [(s["start_frame"], s["end_frame"], s["action_text"]) for s in expected]
    assert spans == {"agibot/390-648640": want, "agibot/390-648642": want, "agibot/390-648644": []}
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert any(str(task_file) in w and "agibot/390-648644" in w and "no label_info" in w for w in warnings), warnings
    assert not any("648640" in w or "648642" in w for w in warnings), warnings

    # The labels fixed in task_info: that episode is ingested again, the others are unchanged.
    entries[2]["label_info"] = {"action_config": expected}
    task_file.write_text(json.dumps(entries))
    assert cli(args) == 0
    assert [(s["start"], s["end"], s["text"]) for s in rows(ws)["agibot/390-648644"]["subtasks"]] == want
