"""`activescale ingest egolive`: EgoLive-like episode folders (the project's ASSUMED layout) → workspace → LeRobot.

Fixtures are written with PyAV and h5py by samples.egolive; expected values come from the
sample's analytic trajectories evaluated at the times read back from the input files, and from
independent numpy formulas (textbook quaternion → matrix, bracketing by explicit search), never
from the converter.
"""

import json
import math
import shutil

import av
import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest
from lerobot.datasets import LeRobotDataset
from scipy.spatial.transform import Rotation

import schemas
from activescale.cli import main as cli
from core.workspace import Workspace
from ingest.egolive.settings import load_layout
from samples import egolive as S
from tests.helpers import failed, ingest, quat_matrix, rows

SIZE = 64
STEP = 2  # 60 → 30 fps
POS_TOL = 1e-4  # m: linear interpolation of the analytic motion between 60 Hz samples is ~3e-5 off
ROT_TOL = 2e-4  # rotation-matrix entries
GOOD = [
    S.EpisodeSpec("episode_0001", 151, faults=("span_outside",)),  # odd count: ceil(151 / 2) = 76 frames
    S.EpisodeSpec(
        "episode_0002", 120, start_s=4.0, left_dropout=(0, 9), right_dropout=None, camera_dropout_s=(0.3, 0.42)
    ),
    S.EpisodeSpec(
        "episode_0003", 64, faults=("missing_file:subtasks.json", "missing_file:right.mp4")
    ),  # optional files
]
BAD = {
    "episode_0101": ("non_unit_quaternion", "NonUnitQuaternionError", "hands.h5"),
    "episode_0102": ("missing_file:hands.h5", "MissingFileError", "hands.h5"),
    "episode_0103": ("truncated_video", "CorruptVideoError", "left.mp4"),
    "episode_0104": ("non_monotonic", "NonMonotonicTimestampError", "camera_pose.csv"),
    "episode_0105": ("frame_count_mismatch", "FrameCountMismatchError", "frame_timestamps.csv"),
}
MAX_GAP_NS = round(load_layout().max_gap_source_frames * 1e9 / S.SOURCE_FPS)


# -- helpers ---------------------------------------------------------------------------------------


def frame_table(ws: Workspace, eid: str) -> dict[str, np.ndarray]:
    table = pq.read_table(ws.path(rows(ws)[eid]["frames_path"]))
    return {
        name: np.array(table.column(name).to_pylist(), dtype=object if "mano" in name else None)
        for name in table.column_names
        if name != "episode_id"
    }


def bracket_valid(stamps: np.ndarray, valid: np.ndarray, query: np.ndarray) -> np.ndarray:
    """The contract's rule by explicit search: the last sample at or before and the first at or after
    the query time both exist, are valid, and are at most MAX_GAP_NS apart."""
    out = []
    for q in query:
        before, after = np.flatnonzero(stamps <= q), np.flatnonzero(stamps >= q)
        if not len(before) or not len(after):
            out.append(False)
            continue
        lo, hi = before[-1], after[0]
        out.append(bool(valid[lo] and valid[hi] and stamps[hi] - stamps[lo] <= MAX_GAP_NS))
    return np.array(out)


def source_files(rel, spec):
    folder = rel / spec.name
    frame_ns = np.loadtxt(folder / "frame_timestamps.csv", dtype=np.int64, skiprows=1)
    camera_ns = np.loadtxt(folder / "camera_pose.csv", dtype=np.int64, delimiter=",", skiprows=1, usecols=0)
    with h5py.File(folder / "hands.h5") as h5:
        hands = {side: (h5["timestamp_ns"][()], h5[f"{side}/valid"][()]) for side in ("left", "right")}
    return frame_ns, camera_ns, hands


def camera_valid_fraction(rel, spec) -> float:
    frame_ns, camera_ns, _ = source_files(rel, spec)
    return float(np.mean(bracket_valid(camera_ns, np.ones(len(camera_ns), bool), frame_ns[::STEP])))


def decode(path) -> np.ndarray:
    with av.open(str(path)) as c:
        return np.stack([f.to_ndarray(format="rgb24") for f in c.decode(c.streams.video[0])]).astype(np.int16)


@pytest.fixture(scope="module")
def release(tmp_path_factory):
    root = tmp_path_factory.mktemp("egolive")
    specs = GOOD + [S.EpisodeSpec(name, 60, faults=(fault,)) for name, (fault, _, _) in BAD.items()]
    rel = S.write_sample_release(root / "release", specs, size=SIZE)
    ws = Workspace(root / "ws")
    return rel, ws, ingest("egolive", rel, ws.root, workers=2)


# -- tests -----------------------------------------------------------------------------------------


def test_bad_inputs_fail_with_their_named_error_and_the_rest_is_ingested(release):
    _, ws, rc = release
    assert rc == 1
    assert set(rows(ws)) == {f"egolive/{s.name}" for s in GOOD}
    failures = failed(ws)
    assert set(failures) == {f"egolive/{name}" for name in BAD}
    for name, (fault, error, file) in BAD.items():
        f = failures[f"egolive/{name}"]
        assert f["error"] == error, (fault, f["reason"])
        assert name in f["reason"] and file in f["reason"], f["reason"]  # names episode and file
        assert not ws.path(f"frames/egolive/{name}.parquet").exists()
        assert not ws.path(f"media/egolive/{name}").exists()
    assert f"row {S.NON_UNIT_ROW} is marked valid" in failures["egolive/episode_0101"]["reason"]
    assert "60 video frames but" in failures["egolive/episode_0105"]["reason"]


def test_60_to_30_fps_by_frame_selection_with_poses_interpolated_at_frame_times(release):
    rel, ws, _ = release
    for spec in GOOD:
        f = frame_table(ws, f"egolive/{spec.name}")
        frame_ns, camera_ns, _ = source_files(rel, spec)
        n = math.ceil(spec.frames / STEP)
        assert len(f["frame_index"]) == n and rows(ws)[f"egolive/{spec.name}"]["fps"] == 30
        np.testing.assert_array_equal(f["egolive.source_frame"], np.arange(0, spec.frames, STEP))
        np.testing.assert_array_equal(f["egolive.timestamp_ns"], frame_ns[::STEP])
        np.testing.assert_array_equal(f["timestamp"], np.round(np.arange(n) * 1e9 / 30).astype(np.int64))
        t = S.seconds(frame_ns[::STEP])
        blocks = {"left": (schemas.LEFT_EE_SLICE, S.wrist_pose("left", t)),
                  "right": (schemas.RIGHT_EE_SLICE, S.wrist_pose("right", t)),
                  "camera": (schemas.CAMERA_SLICE, S.camera_pose(t))}  # fmt: skip
        for name, (block, expected) in blocks.items():
            ok = f["state_mask"][:, block.start]
            assert ok.sum() > n // 2, name
            got = f["state"][ok][:, block]
            np.testing.assert_allclose(got[:, :3], expected[ok, :3], atol=POS_TOL, err_msg=name)
            np.testing.assert_allclose(
                quat_matrix(got[:, 3:]), quat_matrix(expected[ok, 3:]), atol=ROT_TOL, err_msg=name
            )
        # Interpolated, not the nearest camera row: that one is several ms away and visibly off.
        ok = f["state_mask"][:, 14]
        nearest = camera_ns[np.abs(camera_ns[None, :] - frame_ns[::STEP][:, None]).argmin(axis=1)]
        nearest_error = np.abs(S.camera_pose(S.seconds(nearest))[:, :3] - S.camera_pose(t)[:, :3])[ok].max()
        assert nearest_error > 5 * POS_TOL
        # Quaternions made sign-continuous along the episode where consecutive frames are valid.
        q = f["state"][:, 3:7]
        both = f["state_mask"][1:, 3] & f["state_mask"][:-1, 3]
        assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1])[both] >= 0)


def test_dropouts_are_masked_and_their_rows_never_supervise(release):
    rel, ws, _ = release
    for spec in GOOD:
        f = frame_table(ws, f"egolive/{spec.name}")
        frame_ns, camera_ns, hands = source_files(rel, spec)
        query = frame_ns[::STEP]
        expected = {
            "left": bracket_valid(*hands["left"], query),
            "right": bracket_valid(*hands["right"], query),
            "camera": bracket_valid(camera_ns, np.ones(len(camera_ns), bool), query),
        }
        for name, block in (
            ("left", schemas.LEFT_EE_SLICE),
            ("right", schemas.RIGHT_EE_SLICE),
            ("camera", schemas.CAMERA_SLICE),
        ):
            np.testing.assert_array_equal(
                f["state_mask"][:, block], np.repeat(expected[name][:, None], 7, 1), err_msg=name
            )
            assert np.all(f["state"][~expected[name]][:, block] == 0)  # masked, not faked
        assert not f["state_mask"][:, 21:].any() and not f["action_mask"][:, 21:].any()  # humans: no grippers
        np.testing.assert_array_equal(f["camera_pose_valid"], expected["camera"])
        assert not f["base_velocity_valid"].any()
        # Every supervised quaternion is a unit one: the zero rows written into dropouts never leak in.
        for block in (schemas.LEFT_EE_SLICE, schemas.RIGHT_EE_SLICE, schemas.CAMERA_SLICE):
            ok = f["state_mask"][:, block.start]
            np.testing.assert_allclose(np.linalg.norm(f["state"][ok][:, block][:, 3:], axis=1), 1.0, atol=1e-5)
        # Keypoints follow the same validity and values (world frame); MANO is null where the hand is lost.
        for side in ("left", "right"):
            ok = expected[side]
            np.testing.assert_array_equal(f[f"egolive.{side}_hand.keypoints_valid"], ok)
            kp = f[f"egolive.{side}_hand.keypoints_3d"].reshape(-1, 21, 3)
            np.testing.assert_allclose(kp[ok], S.hand_keypoints(side, S.seconds(query))[ok], atol=POS_TOL)
            assert np.all(kp[~ok] == 0)
            mano = f[f"egolive.{side}_hand.mano_global_orient"]
            assert all(m is None for m in mano[~ok]) and all(len(m) == 9 for m in mano[ok])
            # Taken from the nearest hand row, not interpolated: here row 2j (stamped 4 ms before frame 2j).
            hand_t = S.seconds(hands[side][0][::STEP])
            orient = np.array([list(m) for m in mano[ok]], dtype=float).reshape(-1, 3, 3)
            np.testing.assert_allclose(orient, quat_matrix(S.wrist_pose(side, hand_t)[ok, 3:]), atol=1e-6)
            betas = np.array([list(m) for m in f[f"egolive.{side}_hand.mano_betas"][ok]], dtype=float)
            np.testing.assert_allclose(betas, np.tile(np.linspace(-0.5, 0.5, 10), (ok.sum(), 1)), atol=1e-6)
    # The dropout windows of the first episode really are masked (source frames [40, 58) → 30 fps frames 20..28).
    f = frame_table(ws, "egolive/episode_0001")
    assert not f["state_mask"][20:29, 0].any() and f["state_mask"][30:40, 0].all()
    assert rows(ws)["egolive/episode_0002"]["camera_pose_valid_fraction"] == pytest.approx(
        camera_valid_fraction(rel, GOOD[1])
    )


def test_action_is_the_next_frames_pose(release):
    _, ws, _ = release
    f = frame_table(ws, "egolive/episode_0001")
    np.testing.assert_array_equal(f["action"][:-1, :21], f["state"][1:, :21])
    np.testing.assert_array_equal(f["action_mask"][:-1], f["state_mask"][1:])
    np.testing.assert_array_equal(f["action"][-1], f["state"][-1])


def test_camera_pose_fov_and_intrinsics_from_calib(release):
    rel, ws, _ = release
    calib = json.loads((rel / "episode_0001/calib.json").read_text())
    left = calib["left"]
    f = frame_table(ws, "egolive/episode_0001")
    fov_y = 2 * np.arctan(left["height"] / (2 * left["fy"]))
    fov_x = 2 * np.arctan(left["width"] / (2 * left["fx"]))
    ok = f["camera_pose_valid"]
    np.testing.assert_allclose(f["camera_pose"][ok][:, 7:], np.tile([fov_y, fov_x], (ok.sum(), 1)), atol=1e-6)
    np.testing.assert_array_equal(f["camera_pose"][ok][:, :7], f["state"][ok][:, 14:21])
    assert np.all(f["camera_pose"][~ok] == 0)
    cams = {c["role"]: c for c in rows(ws)["egolive/episode_0001"]["cameras"]}
    scale = SIZE / left["width"]  # intrinsics refer to the stored video's size
    front = cams["front"]
    assert (front["width"], front["height"], front["codec"]) == (SIZE, SIZE, "av1")
    assert front["fx"] == pytest.approx(left["fx"] * scale) and front["cy"] == pytest.approx(left["cy"] * scale)
    assert front["distortion_model"] == "equidistant"
    assert front["distortion"] == [left[k] for k in ("k1", "k2", "k3", "k4")]
    right = cams["stereo_right"]
    assert right["media_path"] is None and right["fx"] == pytest.approx(calib["right"]["fx"] * scale)
    assert "stereo_right" not in {c["role"] for c in rows(ws)["egolive/episode_0003"]["cameras"]}  # no right.mp4


def test_front_video_holds_every_second_source_frame(release):
    rel, ws, _ = release
    spec = GOOD[0]
    n = math.ceil(spec.frames / STEP)
    front = ws.path(f"media/egolive/{spec.name}/front.mp4")
    assert sorted(p.name for p in front.parent.iterdir()) == ["front.mp4"]  # no wrist cameras, no right camera
    out, src = decode(front), decode(rel / spec.name / "left.mp4")
    assert len(out) == n and len(src) == spec.frames
    for j in range(n):
        candidates = [k for k in (STEP * j - 1, STEP * j, STEP * j + 1) if 0 <= k < len(src)]
        diffs = [np.abs(out[j] - src[k]).mean() for k in candidates]
        assert candidates[int(np.argmin(diffs))] == STEP * j and min(diffs) < 12, (j, diffs)


def test_subtask_spans_converted_and_a_span_outside_is_dropped(release):
    rel, ws, _ = release
    spec = GOOD[0]
    written = json.loads((rel / spec.name / "subtasks.json").read_text())
    inside = [s for s in written if 0 <= s["start_frame"] < s["end_frame"] <= spec.frames]
    assert len(inside) == len(written) - 1  # the fault's span runs past the end
    ep = rows(ws)[f"egolive/{spec.name}"]
    assert [(s["start"], s["end"], s["text"]) for s in ep["subtasks"]] == [
        (math.ceil(s["start_frame"] / STEP), math.ceil(s["end_frame"] / STEP), s["text"]) for s in inside
    ]
    # Per frame: the span covering its source frame 2j, else -1.
    source_frame = np.arange(0, spec.frames, STEP)
    expected = np.full(len(source_frame), -1)
    for i, s in enumerate(inside):
        expected[(source_frame >= s["start_frame"]) & (source_frame < s["end_frame"])] = i
    np.testing.assert_array_equal(frame_table(ws, f"egolive/{spec.name}")["subtask_index"], expected)
    assert rows(ws)["egolive/episode_0003"]["subtasks"] == []  # subtasks.json is optional


def test_catalog_text_for_curation(release):
    rel, ws, _ = release
    meta = json.loads((rel / "episode_0001/meta.json").read_text())
    ep = rows(ws)["egolive/episode_0001"]
    assert ep["task"] == meta["task"] and ep["scene_text"] == f"{meta['domain']}: {meta['scene']}"
    assert (ep["embodiment"], ep["robot_type"], ep["licence"]) == ("human", "human_bimanual", meta["license"])
    assert ep["frame_count"] == math.ceil(GOOD[0].frames / STEP)


def test_export_of_a_front_only_human_source_loads_in_lerobot(release, tmp_path):
    _, ws, _ = release
    out = tmp_path / "export"
    assert (
        cli(["export", "lerobot", "--workspace", str(ws.root), "--out", str(out), "--name", "m", "--no-progress"]) == 0
    )
    mixture = json.loads((out / "m" / "mixture.json").read_text())
    shard = out / "m" / "egolive-0000"
    ds = LeRobotDataset("activescale/egolive-0000", root=shard, video_backend="pyav")
    catalog = sorted(rows(ws).values(), key=lambda e: e["episode_id"])
    assert ds.meta.total_episodes == len(GOOD)
    assert [int(x) for x in ds.meta.episodes["length"]] == [e["frame_count"] for e in catalog]
    assert "observation.images.front" in ds.meta.features and "observation.images.left_wrist" not in ds.meta.features
    for key in (
        "observation.state",
        "valid.observation.state",
        "action",
        "valid.action",
        "observation.camera_pose",
        "subtask_index",
    ):
        assert key in ds.meta.features
    assert any(s.get("group") == "human" for s in mixture["shards"])
    start = int(ds.meta.episodes["dataset_from_index"][0])
    item = ds[start + 5]
    assert tuple(item["observation.images.front"].shape) == (3, SIZE, SIZE)
    f = frame_table(ws, catalog[0]["episode_id"])
    np.testing.assert_allclose(item["observation.state"].numpy(), f["state"][5], atol=1e-7)
    assert item["task"] == GOOD[0].task


def test_unchanged_input_is_skipped_and_a_changed_layout_or_force_reingests(tmp_path, capsys):
    rel = S.write_sample_release(tmp_path / "rel", [S.EpisodeSpec("episode_0200", 40)], size=SIZE)
    ws = tmp_path / "ws"
    base = ["ingest", "egolive", str(rel), "--workspace", str(ws), "--workers", "1", "--no-progress"]
    assert cli(base) == 0
    capsys.readouterr()
    assert cli(base) == 0
    assert "ingested 0, skipped 1" in capsys.readouterr().out
    assert cli([*base, "--force"]) == 0
    assert "ingested 1, skipped 0" in capsys.readouterr().out
    override = tmp_path / "mine.toml"
    override.write_text('robot_type = "human_bimanual_joyegocam"\n')
    assert cli([*base, "--settings", str(override)]) == 0
    assert "ingested 1, skipped 0" in capsys.readouterr().out
    assert rows(Workspace(ws))["egolive/episode_0200"]["robot_type"] == "human_bimanual_joyegocam"


def test_a_user_layout_reads_other_names_tum_seconds_wxyz_and_camera_frame_hands(release, tmp_path):
    """The layout is one data file: rename files/keys, switch to a header-less TUM trajectory in seconds,
    wxyz wrist quaternions in the camera frame — and the same contract values come out."""
    rel, ws, _ = release
    spec = GOOD[1]
    folder = tmp_path / "rel" / f"rec_{spec.name}"
    shutil.copytree(rel / spec.name, folder)
    cam = np.loadtxt(folder / "camera_pose.csv", delimiter=",", skiprows=1, usecols=range(1, 8))
    cam_ns = np.loadtxt(folder / "camera_pose.csv", delimiter=",", skiprows=1, usecols=0, dtype=np.int64)
    (folder / "camera_pose.csv").unlink()
    lines = [f"{s // 10**9}.{s % 10**9:09d} " + " ".join(f"{v:.10f}" for v in p) for s, p in zip(cam_ns, cam)]
    (folder / "CameraTrajectory.txt").write_text("\n".join(lines) + "\n")
    (folder / "hands.h5").rename(folder / "hamer.h5")
    with h5py.File(folder / "hamer.h5", "r+") as h5:
        t = S.seconds(h5["timestamp_ns"][()])
        t_world_cam = S.camera_pose(t)
        for side, new in (("left", "L"), ("right", "R")):
            valid = h5[f"{side}/valid"][()]
            world = S.wrist_pose(side, t)
            r_cam = quat_matrix(t_world_cam[:, 3:])
            # T_cam_wrist = T_world_cam⁻¹ · T_world_wrist, quaternion written wxyz.
            pos = np.einsum("nji,nj->ni", r_cam, world[:, :3] - t_world_cam[:, :3])
            quat = (Rotation.from_quat(t_world_cam[:, 3:]).inv() * Rotation.from_quat(world[:, 3:])).as_quat()[
                :, [3, 0, 1, 2]
            ]
            pose = np.where(valid[:, None], np.concatenate([pos, quat], axis=1), 0.0)
            kp = np.einsum("nji,nkj->nki", r_cam, S.hand_keypoints(side, t) - t_world_cam[:, None, :3])
            h5.create_group(new)
            h5[f"{new}/pose"] = pose
            h5[f"{new}/ok"] = valid
            h5[f"{new}/joints"] = np.where(valid[:, None, None], kp, 0.0)
            del h5[side]
    layout = tmp_path / "layout.toml"
    layout.write_text(
        """
[episode]
folder_glob = "rec_*"
[files]
camera_pose = "CameraTrajectory.txt"
hands = "hamer.h5"
[camera_pose]
delimiter = "whitespace"
header = false
timestamp = 0
unit = "s"
position = [1, 2, 3]
quaternion = [4, 5, 6, 7]
[hands]
frame = "left_camera"
quat_order = "wxyz"
wrist_pose = "{side}/pose"
valid = "{side}/ok"
keypoints_3d = "{side}/joints"
[hands.sides]
left = "L"
right = "R"
"""
    )
    ws2 = Workspace(tmp_path / "ws")
    assert (
        cli(
            [
                "ingest",
                "egolive",
                str(tmp_path / "rel"),
                "--workspace",
                str(ws2.root),
                "--settings",
                str(layout),
                "--workers",
                "1",
                "--no-progress",
            ]
        )
        == 0
    )
    a, b = frame_table(ws, f"egolive/{spec.name}"), frame_table(ws2, f"egolive/rec_{spec.name}")
    # Hands in the camera frame are valid only where the camera pose is too.
    for block in (schemas.LEFT_EE_SLICE, schemas.RIGHT_EE_SLICE):
        np.testing.assert_array_equal(
            b["state_mask"][:, block.start], a["state_mask"][:, block.start] & a["camera_pose_valid"]
        )
    np.testing.assert_array_equal(b["state_mask"][:, 14], a["state_mask"][:, 14])
    for block in (schemas.LEFT_EE_SLICE, schemas.RIGHT_EE_SLICE, schemas.CAMERA_SLICE):
        ok = b["state_mask"][:, block.start]
        pa_, pb = a["state"][ok][:, block], b["state"][ok][:, block]
        np.testing.assert_allclose(pb[:, :3], pa_[:, :3], atol=POS_TOL)
        np.testing.assert_allclose(quat_matrix(pb[:, 3:]), quat_matrix(pa_[:, 3:]), atol=ROT_TOL)
    np.testing.assert_allclose(b["camera_pose"][:, 7:], a["camera_pose"][:, 7:], atol=1e-7)
    kp_ok = b["egolive.left_hand.keypoints_valid"]
    np.testing.assert_allclose(
        b["egolive.left_hand.keypoints_3d"][kp_ok], a["egolive.left_hand.keypoints_3d"][kp_ok], atol=POS_TOL
    )


@pytest.mark.parametrize("pattern", ["../*", "/tmp/*", "episodes/../../x*", ""])
def test_a_folder_pattern_that_leaves_the_root_is_refused(tmp_path, pattern, capsys):
    mine = tmp_path / "mine.toml"
    mine.write_text(f'[episode]\nfolder_glob = "{pattern}"\n')
    (tmp_path / "root").mkdir()
    assert (
        cli(["ingest", "egolive", str(tmp_path / "root"), "--settings", str(mine), "--workspace", str(tmp_path / "ws")])
        == 2
    )
    err = capsys.readouterr().err
    assert err.startswith("activescale: error: ") and "folder_glob" in err and not (tmp_path / "ws").exists()
