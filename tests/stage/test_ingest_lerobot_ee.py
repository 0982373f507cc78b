"""`activescale ingest lerobot` on end-effector datasets: a robot entry naming pose columns (as RoboCOIN's
platforms do) instead of URDF joints.

- A v3.0 dataset written by LeRobot's own writer, its robot given in a --settings file: the exported
  poses equal its columns (checked here against the sample's own functions, not the converter), the
  gripper is the stored opening clipped to [0, 1], and an episode with a non-unit quaternion fails alone
  with PoseValueError.
- A RoboCOIN release (samples.robocoin) ingested through `ingest lerobot` (its platform is an entry of
  the lerobot table) gives the same state/action values and masks as `ingest robocoin` does, and both
  equal RoboCOIN's Euler columns turned into quaternions.
"""

import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy.spatial.transform import Rotation

from core.workspace import Workspace
from samples.lerobot import EE_CAMERA, EE_ROBOT_TYPE, ee_pose, write_v30_ee
from samples.robocoin import eef_pose, gripper_open_scale, write_sample_dataset
from tests.helpers import failed, ingest, rows

FRAMES, FPS = 20, 30
SETTINGS = f"""
[robot.{EE_ROBOT_TYPE}]
arms = ["right"]
pose_state = "observation.ee_pose"
pose_action = "action.ee_pose"
gripper_state = "observation.gripper"
gripper_action = "action.gripper"
rotation = "quat_xyzw"
reference_frame = "the sim arm's base"
licence = "cc-by-4.0"
[robot.{EE_ROBOT_TYPE}.cameras]
right_wrist = "{EE_CAMERA}"
"""


def frames_of(ws: Workspace, episode_id: str):
    table = pq.read_table(ws.path(ws.frames_relpath(episode_id)))
    column = lambda name: np.stack(table.column(name).to_numpy(zero_copy_only=False))  # noqa: E731
    return column("state").astype(np.float64), column("state_mask"), column("action").astype(np.float64)


@pytest.fixture(scope="module")
def ee(tmp_path_factory):
    root = tmp_path_factory.mktemp("ee")
    write_v30_ee(root / "data" / "ee_v30", episodes=3, frames=FRAMES, fps=FPS, bad_quaternion=2)
    (root / "mine.toml").write_text(SETTINGS)
    rc = ingest("lerobot", root / "data", root / "ws", settings=root / "mine.toml", workers=1)
    return rc, Workspace(root / "ws")


def test_end_effector_poses_equal_the_dataset_columns(ee):
    rc, ws = ee
    assert rc == 1  # the bad episode
    found = rows(ws)
    assert sorted(found) == ["lerobot/ee_v30-000000", "lerobot/ee_v30-000001"]
    for episode in (0, 1):
        row = found[f"lerobot/ee_v30-{episode:06d}"]
        assert row["robot_type"] == EE_ROBOT_TYPE and row["licence"] == "cc-by-4.0"
        assert row["reference_frame"] == "the sim arm's base"
        assert [c["role"] for c in row["cameras"]] == ["right_wrist"]
        state, mask, action = frames_of(ws, row["episode_id"])
        expected = ee_pose(episode, FRAMES).astype(np.float64)
        for got, want in ((state, expected[:FRAMES]), (action, expected[1:])):
            np.testing.assert_allclose(got[:, 7:10], want[:, :3], atol=1e-6)
            same = Rotation.from_quat(got[:, 10:14]).inv() * Rotation.from_quat(want[:, 3:7])
            assert np.degrees(same.magnitude()).max() < 1e-3
            np.testing.assert_allclose(got[:, 22], np.clip(want[:, 7], 0, 1), atol=1e-6)
        assert state[:, 22].min() == 0.0 and state[:, 22].max() == 1.0  # the overshoot is clipped
        assert mask[:, 7:14].all() and mask[:, 22].all() and not mask[:, :7].any() and not mask[:, 14:22].any()


def test_a_non_unit_quaternion_fails_its_episode_alone(ee):
    _, ws = ee
    failure = failed(ws)["lerobot/ee_v30-000002"]
    assert failure["error"] == "PoseValueError"
    assert "observation.ee_pose" in failure["reason"] and "frame 3" in failure["reason"]
    assert "norm 2.0000" in failure["reason"]


def test_a_robocoin_release_ingests_through_lerobot_as_through_robocoin(tmp_path):
    data = tmp_path / "data"
    write_sample_dataset(data / "alpha_bot_2_press", episodes=2, frames=30, fps=FPS)
    assert ingest("robocoin", data, tmp_path / "rc", workers=1) == 0
    assert ingest("lerobot", data, tmp_path / "lr", workers=1) == 0
    rc, lr = Workspace(tmp_path / "rc"), Workspace(tmp_path / "lr")
    for episode in (0, 1):
        a = frames_of(rc, f"robocoin/alpha_bot_2_press-{episode:06d}")
        b = frames_of(lr, f"lerobot/alpha_bot_2_press-{episode:06d}")
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
        state = a[0]
        t = np.arange(len(state)) / FPS
        for arm, block, grip in (("left", slice(0, 7), 21), ("right", slice(7, 14), 22)):
            six = eef_pose(arm, t, episode)
            np.testing.assert_allclose(state[:, block][:, :3], six[:, :3], atol=1e-6)
            turn = Rotation.from_quat(state[:, block][:, 3:]).inv() * Rotation.from_euler("xyz", six[:, 3:])
            assert np.degrees(turn.magnitude()).max() < 1e-3
            np.testing.assert_allclose(state[:, grip], np.clip(gripper_open_scale(arm, t, episode), 0, 1), atol=1e-6)
    row = rows(lr)["lerobot/alpha_bot_2_press-000000"]
    assert row["robot_type"] == "alpha_bot_2" and row["reference_frame"].startswith("robocoin_unified")
    assert rows(rc)["robocoin/alpha_bot_2_press-000000"]["reference_frame"] == row["reference_frame"]
