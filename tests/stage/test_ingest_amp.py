"""`activescale ingest amp` on sample bags in every storage format, checked against independent math."""

import numpy as np
import pyarrow.parquet as pq
import pytest
from rosbags.highlevel import AnyReader
from scipy.spatial.transform import Rotation

import schemas
from activescale.cli import main as cli
from core.video import probe
from core.workspace import Workspace
from ingest.amp.settings import load_rig
from samples.amp import CAMERA_INTRINSICS, NS, TOPICS, SampleSpec, bag_path_for, joint_trajectory, write_sample_bag
from tests.unit.dh import dh_flange

DURATION = 2.5
GOOD = [("ros1", "jpeg"), ("ros2-mcap", "bgr8"), ("ros2-sqlite", "png"), ("mcap", "rgb8")]


def pose_matrix(pose):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(pose[3:]).as_matrix()
    T[:3, 3] = pose[:3]
    return T


@pytest.fixture(scope="module")
def ingested(tmp_path_factory):
    root = tmp_path_factory.mktemp("ingest")
    bags = root / "bags"
    specs = {}
    for i, (fmt, image) in enumerate(GOOD):
        spec = SampleSpec(duration_s=DURATION, image=image, seed=i, drop_probability=0.03)
        path = write_sample_bag(bag_path_for(bags, f"ep{i}_{fmt}", fmt), fmt, spec)
        specs[f"amp/ep{i}_{fmt}"] = (path, spec)
    ws = root / "ws"
    rc = cli(["ingest", "amp", str(bags), "--workspace", str(ws), "--workers", "2", "--no-progress"])
    assert rc == 0
    return Workspace(ws), specs


def episode(ws, eid):
    rows = [r for r in ws.episodes().to_pylist() if r["episode_id"] == eid]
    assert len(rows) == 1
    return rows[0]


def header_stamps(path, topic):
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        return np.array(
            [
                reader.deserialize(raw, c.msgtype).header.stamp.sec * NS
                + reader.deserialize(raw, c.msgtype).header.stamp.nanosec
                for c, _, raw in reader.messages(connections=conns)
            ],
            dtype=np.int64,
        )


def test_every_format_is_ingested(ingested):
    ws, specs = ingested
    assert sorted(ws.episodes().column("episode_id").to_pylist()) == sorted(specs)
    assert not ws.failures_path.exists() or ws.failures().num_rows == 0


@pytest.mark.parametrize("eid", [f"amp/ep{i}_{fmt}" for i, (fmt, _) in enumerate(GOOD)])
def test_frame_count_and_timestamps_on_30hz_grid(ingested, eid):
    ws, specs = ingested
    path, spec = specs[eid]
    required = ["front", "left_wrist", "right_wrist", "left_arm", "right_arm", "camera_arm"]
    stamps = {r: header_stamps(path, TOPICS[r]) for r in required}
    start = max(s[0] for s in stamps.values())
    end = min(s[-1] for s in stamps.values())
    expected = (end - start) * 30 // NS + 1
    ep = episode(ws, eid)
    frames = pq.read_table(ws.path(ep["frames_path"]))
    assert ep["frame_count"] == frames.num_rows == expected
    assert ep["start_time_ns"] == start
    ts = frames.column("timestamp").to_numpy()
    np.testing.assert_array_equal(ts, (np.arange(expected) * NS * 2 + 30) // 60)
    # Every camera mp4 has exactly one frame per grid tick and decodes.
    for cam in ep["cameras"]:
        info = probe(ws.path(cam["media_path"]), count_frames=True)
        assert info.frame_count == expected and (info.width, info.height) == (640, 480)
        assert info.codec == "av1"
    # Dropped source frames are flagged, and counted in the catalog.
    dropped = sum(int(np.sum(frames.column(f"{r}.dropped").to_numpy())) for r in schemas.CAMERA_ROLES)
    assert dropped == ep["dropped_frames"]
    # Frames the camera itself skipped: the sample's nominal count minus the messages in the bag.
    nominal = int(spec.duration_s * spec.fps) + 1
    for cam in ep["cameras"]:
        assert cam["source_missing_frames"] == nominal - len(header_stamps(path, TOPICS[cam["role"]]))


def _expected_state(ep, frames, rig, spec, frame_u_below=0.25):
    t = (ep["start_time_ns"] + frames.column("timestamp").to_numpy() - spec.start_ns) / NS
    u_from_base = np.eye(4)
    u_from_base[2, 3] = frame_u_below
    out = {}
    for arm in ("left", "right", "camera"):
        a = rig.arms[arm]
        q = joint_trajectory(arm, t)
        flange = dh_flange(q[:, :6] * rig.joint_position_scale, a.kinematics)
        tip = a.camera_pose if arm == "camera" else a.tool_pose
        out[arm] = u_from_base @ pose_matrix(a.base_pose) @ flange @ pose_matrix(tip)
        out[f"{arm}_gripper"] = np.clip(q[:, 6] / a.gripper_full_opening, 0, 1)
    return out


@pytest.mark.parametrize("eid", ["amp/ep0_ros1", "amp/ep1_ros2-mcap"])
def test_poses_match_independent_dh_kinematics_in_frame_u(ingested, eid):
    ws, specs = ingested
    _, spec = specs[eid]
    rig = load_rig()
    ep = episode(ws, eid)
    frames = pq.read_table(ws.path(ep["frames_path"]))
    state = np.stack(frames.column("state").to_numpy(zero_copy_only=False))
    expected = _expected_state(ep, frames, rig, spec)
    for arm, sl in (
        ("left", schemas.LEFT_EE_SLICE),
        ("right", schemas.RIGHT_EE_SLICE),
        ("camera", schemas.CAMERA_SLICE),
    ):
        got = state[:, sl]
        pos_err = np.linalg.norm(got[:, :3] - expected[arm][:, :3, 3], axis=1)
        rot = Rotation.from_quat(got[:, 3:]).inv() * Rotation.from_matrix(expected[arm][:, :3, :3])
        assert pos_err.max() < 1e-3, arm
        assert np.rad2deg(rot.magnitude().max()) < 0.1, arm
        # xyzw, unit norm, sign-continuous along the episode
        np.testing.assert_allclose(np.linalg.norm(got[:, 3:], axis=1), 1, atol=1e-6)
        assert np.all(np.einsum("ij,ij->i", got[1:, 3:], got[:-1, 3:]) >= 0)
    np.testing.assert_allclose(state[:, schemas.LEFT_GRIPPER], expected["left_gripper"], atol=1e-4)
    np.testing.assert_allclose(state[:, schemas.RIGHT_GRIPPER], expected["right_gripper"], atol=1e-4)
    assert state[:, 21:].min() >= 0 and state[:, 21:].max() <= 1


def test_frame_u_offset_is_applied(tmp_path, ingested):
    ws, specs = ingested
    path, spec = specs["amp/ep0_ros1"]
    rig_file = tmp_path / "rig.toml"
    rig_file.write_text("[frame_u]\nbelow_camera_arm_base = 0.0\n")
    ws0 = tmp_path / "ws0"
    assert (
        cli(
            [
                "ingest",
                "amp",
                str(path),
                "--workspace",
                str(ws0),
                "--rig",
                str(rig_file),
                "--workers",
                "1",
                "--no-progress",
            ]
        )
        == 0
    )
    a = np.stack(pq.read_table(ws.path("frames/amp/ep0_ros1.parquet")).column("state").to_numpy(zero_copy_only=False))
    b = np.stack(pq.read_table(ws0 / "frames/amp/ep0_ros1.parquet").column("state").to_numpy(zero_copy_only=False))
    for sl in (schemas.LEFT_EE_SLICE, schemas.RIGHT_EE_SLICE, schemas.CAMERA_SLICE):
        np.testing.assert_allclose(a[:, sl][:, 2] - b[:, sl][:, 2], 0.25, atol=1e-6)
        np.testing.assert_allclose(a[:, sl][:, :2], b[:, sl][:, :2], atol=1e-6)
        np.testing.assert_allclose(a[:, sl][:, 3:], b[:, sl][:, 3:], atol=1e-6)


def test_action_is_next_pose_and_commanded_gripper(ingested):
    ws, specs = ingested
    _, spec = specs["amp/ep0_ros1"]
    ep = episode(ws, "amp/ep0_ros1")
    frames = pq.read_table(ws.path(ep["frames_path"]))
    state = np.stack(frames.column("state").to_numpy(zero_copy_only=False))
    action = np.stack(frames.column("action").to_numpy(zero_copy_only=False))
    np.testing.assert_array_equal(action[:-1, :21], state[1:, :21])
    np.testing.assert_array_equal(action[-1, :21], state[-1, :21])
    t = (ep["start_time_ns"] + frames.column("timestamp").to_numpy() - spec.start_ns) / NS
    from samples.amp import COMMAND_LEAD_S

    cmd = joint_trajectory("left", t + COMMAND_LEAD_S)[:, 6] / 0.07
    np.testing.assert_allclose(action[:, schemas.LEFT_GRIPPER], np.clip(cmd, 0, 1), atol=1e-4)
    assert np.stack(frames.column("action_mask").to_numpy(zero_copy_only=False)).all()
    assert frames.column("base_velocity_valid").to_numpy().all()


def test_camera_fov_and_intrinsics_from_camera_info(ingested):
    ws, _ = ingested
    ep = episode(ws, "amp/ep2_ros2-sqlite")
    frames = pq.read_table(ws.path(ep["frames_path"]))
    cam_pose = np.stack(frames.column("camera_pose").to_numpy(zero_copy_only=False))
    fov_y = 2 * np.arctan(480 / (2 * CAMERA_INTRINSICS["fy"]))
    fov_x = 2 * np.arctan(640 / (2 * CAMERA_INTRINSICS["fx"]))
    np.testing.assert_allclose(cam_pose[:, 7], fov_y, rtol=1e-6)
    np.testing.assert_allclose(cam_pose[:, 8], fov_x, rtol=1e-6)
    state = np.stack(frames.column("state").to_numpy(zero_copy_only=False))
    np.testing.assert_array_equal(cam_pose[:, :7], state[:, schemas.CAMERA_SLICE])
    front = next(c for c in ep["cameras"] if c["role"] == "front")
    assert front["fx"] == pytest.approx(CAMERA_INTRINSICS["fx"]) and front["distortion_model"] == "plumb_bob"
    assert len(front["distortion"]) == 5


def test_rerun_skips_unchanged_and_force_reingests(ingested):
    ws, specs = ingested
    path, _ = specs["amp/ep0_ros1"]
    before = ws.path("frames/amp/ep0_ros1.parquet").stat().st_mtime_ns
    assert cli(["ingest", "amp", str(path), "--workspace", str(ws.root), "--workers", "1", "--no-progress"]) == 0
    assert ws.path("frames/amp/ep0_ros1.parquet").stat().st_mtime_ns == before
    assert (
        cli(["ingest", "amp", str(path), "--workspace", str(ws.root), "--workers", "1", "--no-progress", "--force"])
        == 0
    )
    assert ws.path("frames/amp/ep0_ros1.parquet").stat().st_mtime_ns != before
    assert ws.episodes().num_rows == len(specs)
