"""The real SO-101 LeRobot v3.0 release (so101_rosbag2lerobot_v30: robot_type so101_follower, joints j0…j5
in radians, j5 the gripper, one concatenated AV1 wrist stream) with a settings file like the issue's:
6 episodes, 1,782 frames, poses equal to Pinocchio FK of j0…j4 on the published URDF (computed here),
frames equal to the source's, exported with no flags and checked."""

import av
import numpy as np
import pinocchio as pin
import pyarrow.parquet as pq
import pytest
from scipy.spatial.transform import Rotation

from activescale.cli import main as cli
from core.workspace import Workspace
from tests.helpers import export_lerobot, failed, ingest, rows
from tests.real_data import REAL, needs_real_data

pytestmark = needs_real_data
DATASET = REAL / "lerobot" / "so101_rosbag2lerobot_v30"
URDF = REAL / "urdf" / "so101_new_calib.urdf"
VIDEO = DATASET / "videos/observation.images.wrist/chunk-000/file-000.mp4"
CLOSED, OPEN = -0.174533, 1.74533


@pytest.fixture(scope="module")
def ingested(tmp_path_factory):
    root = tmp_path_factory.mktemp("real_lerobot")
    settings = root / "so101_rad.toml"
    settings.write_text(
        '[robot.so101_follower]\nunits = "rad"\n[robot.so101_follower.arm.right]\n'
        f'urdf = "{URDF}"\ntool_frame = "gripper_frame_link"\n'
        'joints = ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"]\n'
        'names = ["j0", "j1", "j2", "j3", "j4"]\n'
        f"gripper = {{ index = 5, closed = {CLOSED}, open = {OPEN} }}\n"
        '[robot.so101_follower.cameras]\nright_wrist = "observation.images.wrist"\n'
    )
    rc = ingest("lerobot", DATASET, root / "ws", settings=settings, workers=1)
    return rc, Workspace(root / "ws"), root


def _fk(q: np.ndarray) -> np.ndarray:
    model = pin.buildModelFromUrdf(str(URDF))
    data, tool = model.createData(), model.getFrameId("gripper_frame_link")
    out = []
    for qi in q:
        pin.framesForwardKinematics(model, data, np.concatenate([qi, [0.0]]))
        out.append(data.oMf[tool].homogeneous.copy())
    return np.array(out)


def test_six_episodes_of_1782_frames(ingested):
    rc, ws, _ = ingested
    assert rc == 0
    found = rows(ws)
    assert len(found) == 6 and sum(r["frame_count"] for r in found.values()) == 1782
    assert {r["task"] for r in found.values()} == {"pick and place"}
    assert all(r["cameras"][0]["role"] == "right_wrist" for r in found.values())


def test_poses_equal_fk_of_j0_to_j4(ingested):
    _, ws, _ = ingested
    source = pq.read_table(DATASET / "data/chunk-000/file-000.parquet")
    episode_index = np.asarray(source.column("episode_index"))
    for column, name in (("observation.state", "state"), ("action", "action")):
        joints = np.stack(source.column(column).to_numpy(zero_copy_only=False)).astype(np.float64)
        for e in range(6):
            table = pq.read_table(ws.path(ws.frames_relpath(f"lerobot/so101_rosbag2lerobot_v30-{e:06d}")))
            values = np.stack(table.column(name).to_numpy(zero_copy_only=False)).astype(np.float64)
            q = joints[episode_index == e]
            expected = _fk(q[:, :5])
            assert np.abs(values[:, 7:10] - expected[:, :3, 3]).max() < 1e-3
            angle = (Rotation.from_quat(values[:, 10:14]).inv() * Rotation.from_matrix(expected[:, :3, :3])).magnitude()
            assert np.degrees(angle).max() < 0.1
            opening = np.clip((q[:, 5] - CLOSED) / (OPEN - CLOSED), 0, 1)
            np.testing.assert_allclose(values[:, 22], opening, atol=1e-6)


def test_frames_equal_the_source(ingested):
    _, ws, _ = ingested
    row = rows(ws)["lerobot/so101_rosbag2lerobot_v30-000004"]  # frames 1530..1619 of the concatenated file
    camera = row["cameras"][0]
    assert camera["topic"].endswith("(stream copy)") and camera["frame_count"] == 90
    with av.open(str(VIDEO)) as c:
        frames = [f.to_ndarray(format="rgb24") for k, f in enumerate(c.decode(c.streams.video[0])) if 1530 <= k < 1620]
    with av.open(str(ws.path(camera["media_path"]))) as c:
        ours = [f.to_ndarray(format="rgb24") for f in c.decode(c.streams.video[0])]
    np.testing.assert_array_equal(np.array(ours), np.array(frames))


def test_exports_with_no_flags_and_passes_check(ingested):
    _, ws, root = ingested
    assert export_lerobot(ws.root, root / "out") == 0
    assert cli(["export", "lerobot", "--check", str(root / "out" / "mixture"), "--no-progress"]) == 0
    # An activescale export is a LeRobot dataset whose robot_type is the source's (so101_follower), but
    # its observation.state holds 23-D poses: read as joints, it must fail on the names, not give poses.
    assert ingest("lerobot", root / "out" / "mixture", root / "ws_again", workers=1) == 1
    failures = failed(Workspace(root / "ws_again"))
    assert len(failures) == 6 and not rows(Workspace(root / "ws_again"))
    reason = next(iter(failures.values()))["reason"]
    assert "JointNamesError" in {f["error"] for f in failures.values()}
    assert "left_ee.x" in reason and "shoulder_pan" in reason


def test_the_shipped_degrees_entry_refuses_joints_named_otherwise(tmp_path):
    """Without the settings file, the shipped so101_follower entry (LeRobot's motor names, degrees) would
    read j0…j4 (radians) as degrees: every episode fails on the names, none is catalogued."""
    assert ingest("lerobot", DATASET, tmp_path / "ws", workers=1) == 1
    ws = Workspace(tmp_path / "ws")
    failures = failed(ws)
    assert len(failures) == 6 and not rows(ws)
    for f in failures.values():
        assert f["error"] == "JointNamesError", f
        assert "['j0', 'j1', 'j2', 'j3', 'j4']" in f["reason"] and "shoulder_pan" in f["reason"]
        assert "names = ['j0', 'j1', 'j2', 'j3', 'j4']" in f["reason"]
