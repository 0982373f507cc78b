"""`activescale ingest lerobot`: LeRobot SO-101 datasets (v3.0 by LeRobot's own writer, v2.1 in LeRobot
0.3's layout) with no settings → workspace → LeRobot v3.0 export.

Expected poses are computed here, independently of the converter: Pinocchio on the published
so101_new_calib.urdf (the real-data copy), tool frame gripper_frame_link, from the sample's joint
degrees; frames by decoding the source mp4 span and the workspace's copy with PyAV.
"""

import json
import shutil

import av
import numpy as np
import pinocchio as pin
import pyarrow.parquet as pq
import pytest
from scipy.spatial.transform import Rotation

from activescale.cli import main as cli
from core.workspace import Workspace
from samples.lerobot import CAMERA, joint_degrees, write_v21, write_v30
from tests.helpers import export_lerobot, failed, ingest, rows
from tests.real_data import REAL, needs_real_data

URDF = REAL / "urdf" / "so101_new_calib.urdf"
FRAMES, FPS = 30, 30


def reference_fk(degrees: np.ndarray) -> np.ndarray:
    """[N, 5] degrees → [N, 4, 4] gripper_frame_link in base_link, on the published URDF."""
    model = pin.buildModelFromUrdf(str(URDF))
    data, tool = model.createData(), model.getFrameId("gripper_frame_link")
    out = []
    for q in np.radians(degrees):
        pin.framesForwardKinematics(model, data, np.concatenate([q, [0.0]]))
        out.append(data.oMf[tool].homogeneous.copy())
    return np.array(out)


def decoded(path, start_s: float = 0.0, frames: int | None = None) -> np.ndarray:
    with av.open(str(path)) as c:
        stream = c.streams.video[0]
        tb = float(stream.time_base)
        images = [f.to_ndarray(format="rgb24") for f in c.decode(stream) if f.pts * tb >= start_s - 0.5 / FPS]
    return np.array(images[:frames] if frames else images)


def _array(table, column) -> np.ndarray:
    return np.stack(table.column(column).to_numpy(zero_copy_only=False)).astype(np.float64)


@pytest.fixture(scope="module")
def ingested(tmp_path_factory):
    root = tmp_path_factory.mktemp("lerobot")
    data = root / "data"
    write_v30(data / "so101_v30", episodes=2, frames=FRAMES, fps=FPS)
    write_v21(data / "so101_v21", episodes=2, frames=FRAMES, fps=FPS)
    shutil.copytree(data / "so101_v21", data / "koch")
    info = json.loads((data / "koch/meta/info.json").read_text())
    (data / "koch/meta/info.json").write_text(json.dumps({**info, "robot_type": "koch_follower"}))
    ws = root / "ws"
    rc = ingest("lerobot", data, ws, workers=1)
    return rc, Workspace(ws), data


def test_episodes_are_catalogued_and_the_unknown_robot_fails_alone(ingested):
    rc, ws, _ = ingested
    assert rc == 1
    found = rows(ws)
    assert sorted(found) == [f"lerobot/so101_{v}-{e:06d}" for v in ("v21", "v30") for e in (0, 1)]
    assert {r["frame_count"] for r in found.values()} == {FRAMES, FRAMES + 1}
    assert {r["robot_type"] for r in found.values()} == {"so101_follower"}
    failures = failed(ws)
    assert set(failures) == {"lerobot/koch-000000", "lerobot/koch-000001"}
    assert failures["lerobot/koch-000000"]["error"] == "UnknownRobotError"
    reason = failures["lerobot/koch-000000"]["reason"]
    assert "koch_follower" in reason and "activescale settings lerobot > mine.toml" in reason
    assert "[robot.koch_follower]" in reason and "shoulder_pan" in reason


@needs_real_data
@pytest.mark.parametrize("version", ["v30", "v21"])
def test_poses_equal_fk_of_the_published_urdf(ingested, version):
    _, ws, _ = ingested
    for episode in (0, 1):
        table = pq.read_table(ws.path(ws.frames_relpath(f"lerobot/so101_{version}-{episode:06d}")))
        state, action = _array(table, "state"), _array(table, "action")
        joints = joint_degrees(episode, len(state))
        for values, rows_ in ((state, joints[: len(state)]), (action, joints[1 : len(state) + 1])):
            expected = reference_fk(rows_[:, :5])
            assert np.abs(values[:, 7:10] - expected[:, :3, 3]).max() < 1e-3  # 1 mm
            got = Rotation.from_quat(values[:, 10:14])
            angle = (got.inv() * Rotation.from_matrix(expected[:, :3, :3])).magnitude()
            assert np.degrees(angle).max() < 0.1
            assert np.allclose(values[:, 21], 0) and np.allclose(values[:, 22], rows_[:, 5] / 100.0, atol=1e-6)
        assert 0.0 <= state[:, 22].min() and state[:, 22].max() <= 1.0
        mask = np.stack(table.column("state_mask").to_numpy(zero_copy_only=False))
        assert mask[:, 7:14].all() and not mask[:, 0:7].any() and not mask[:, 14:22].any() and mask[:, 22].all()


@pytest.mark.parametrize("version", ["v30", "v21"])
def test_frames_equal_the_source(ingested, version):
    _, ws, data = ingested
    for episode in (0, 1):
        row = rows(ws)[f"lerobot/so101_{version}-{episode:06d}"]
        camera = row["cameras"][0]
        assert camera["role"] == "front" and camera["frame_count"] == row["frame_count"]
        if version == "v30":
            entry = pq.read_table(next((data / "so101_v30/meta/episodes").rglob("*.parquet"))).to_pylist()[episode]
            start = entry[f"videos/{CAMERA}/from_timestamp"]
            source = decoded(data / f"so101_v30/videos/{CAMERA}/chunk-000/file-000.mp4", start, row["frame_count"])
            assert camera["topic"].endswith("(stream copy)")
        else:
            source = decoded(data / f"so101_v21/videos/chunk-000/{CAMERA}/episode_{episode:06d}.mp4")
            assert camera["topic"].endswith("(copied whole)")
        np.testing.assert_array_equal(decoded(ws.path(camera["media_path"])), source)


def test_a_span_off_a_keyframe_is_re_encoded(tmp_path):
    """A v3.0 mp4 re-encoded with one keyframe: episode 1's span no longer starts on one."""
    from core.video import VideoCodec, reencode

    root = write_v30(tmp_path / "gop", episodes=2, frames=FRAMES, fps=FPS)
    mp4 = root / f"videos/{CAMERA}/chunk-000/file-000.mp4"
    reencode(mp4, tmp_path / "long_gop.mp4", FPS, VideoCodec(name="av1", encoder="libsvtav1", g=300, crf=20, preset=12))
    shutil.move(tmp_path / "long_gop.mp4", mp4)
    assert ingest("lerobot", root, tmp_path / "ws", workers=1) == 0
    found = rows(Workspace(tmp_path / "ws"))
    assert found["lerobot/gop-000000"]["cameras"][0]["topic"].endswith("(stream copy)")
    second = found["lerobot/gop-000001"]["cameras"][0]
    assert "re-encoded to av1: span does not start on a keyframe" in second["topic"]
    got = decoded(Workspace(tmp_path / "ws").path(second["media_path"])).astype(int)
    assert len(got) == FRAMES + 1
    assert np.abs(got - decoded(mp4, FRAMES / FPS, FRAMES + 1).astype(int)).mean() < 4  # one lossy AV1 pass


def test_exports_with_no_flags_and_passes_check(ingested, tmp_path):
    _, ws, _ = ingested
    assert export_lerobot(ws.root, tmp_path / "out") == 0
    assert cli(["export", "lerobot", "--check", str(tmp_path / "out" / "mixture"), "--no-progress"]) == 0


def test_settings_override_and_bad_settings(tmp_path):
    from ingest.lerobot.errors import RobotSettingsError
    from ingest.lerobot.settings import load_robots

    (tmp_path / "arm.urdf").write_text("<robot name='x'/>")
    mine = tmp_path / "mine.toml"
    mine.write_text(
        '[robot.so101_follower]\nunits = "rad"\n[robot.so101_follower.arm.right]\nurdf = "arm.urdf"\n'
        "gripper = { index = 5, closed = -0.174533, open = 1.74533 }\n"
        '[robot.so101_follower.cameras]\nright_wrist = "observation.images.wrist"\n'
    )
    robot = load_robots(mine).find("so101_follower")
    assert robot.units == "rad" and robot.arms[0].urdf == str(tmp_path / "arm.urdf")
    assert robot.arms[0].joints[0] == "shoulder_pan" and robot.cameras == (
        ("right_wrist", ("observation.images.wrist",)),
    )
    assert robot.arms[0].gripper.closed == -0.174533
    mine.write_text('[robot.so101_follower.arm.right]\nnames = ["j0", "j1", "j2", "j3", "j4"]\n')
    assert load_robots(mine).find("so101_follower").arms[0].names == ("j0", "j1", "j2", "j3", "j4")
    bad_settings = ('units = "grad"', "gripper = { index = 5, closed = 1, open = 1 }", "colour = 3", 'names = ["j0"]')
    for bad in bad_settings:
        table = "[robot.so101_follower.arm.right]" if "gripper" in bad or "names" in bad else "[robot.so101_follower]"
        mine.write_text(f"{table}\n{bad}\n")
        with pytest.raises(RobotSettingsError):
            load_robots(mine)


def test_runs_under_ray(ray_session, ingested, tmp_path):
    _, ws, data = ingested
    assert (
        cli(
            [
                "ingest",
                "lerobot",
                str(data / "so101_v30"),
                "--workspace",
                str(tmp_path / "ws"),
                "--executor",
                "ray",
                "--workers",
                "2",
                "--no-progress",
            ]
        )
        == 0
    )
    local, remote = rows(ws), rows(Workspace(tmp_path / "ws"))
    for episode_id, row in remote.items():
        assert row["content_hash"] == local[episode_id]["content_hash"]
        a = pq.read_table(ws.path(ws.frames_relpath(episode_id)))
        b = pq.read_table(Workspace(tmp_path / "ws").path(Workspace(tmp_path / "ws").frames_relpath(episode_id)))
        assert a.equals(b)


def test_the_same_datasets_named_another_way_are_skipped(ingested, monkeypatch, capsys):
    """The content hash names files relative to the dataset, so `./data/../data` from another folder
    (or an absolute path) is the same input: nothing is ingested again."""
    _, ws, data = ingested
    monkeypatch.chdir(data.parent)
    capsys.readouterr()
    args = ["ingest", "lerobot", f"./{data.name}/../{data.name}", "--workspace", str(ws.root), "--workers", "1"]
    assert cli([*args, "--no-progress"]) == 1  # koch still fails
    assert "ingested 0, skipped 4" in capsys.readouterr().out
