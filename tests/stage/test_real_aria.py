"""The real Aria files in `../shared/real-data/aria/` as they are: the AEA test recording (a gen-1 VRS,
8 RGB frames, with eye gaze but no trajectory or hand tracking) and the MPS sample of another
recording (closed-loop trajectory, online calibration, hand tracking v1/v2). They are not aligned with
each other: what each yields is asserted here."""

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from core.workspace import Workspace
from tests.helpers import export_lerobot, failed, ingest, rows
from tests.real_data import REAL, needs_real_data

pytestmark = needs_real_data
pytest.importorskip("projectaria_tools", reason="projectaria-tools is installed by make setup (--no-deps)")
AEA = REAL / "aria" / "gen1" / "aria_everyday_activities_test_data"
MPS = REAL / "aria" / "gen1" / "mps_sample"


def test_aea_recording_as_it_is_gives_its_8_frames_with_every_pose_masked(tmp_path):
    from activescale.cli import main as cli

    assert ingest("aria", AEA, tmp_path / "ws") == 0
    ep = rows(Workspace(tmp_path / "ws"))["aria/aria_everyday_activities_test_data"]
    assert (ep["frame_count"], ep["fps"], ep["embodiment"]) == (8, 20, "human")
    front = ep["cameras"][0]
    assert (front["width"], front["height"], front["distortion_model"]) == (1408, 1408, "fisheye624")
    assert front["fx"] == pytest.approx(607.013, abs=1e-3) and ep["camera_pose_valid_fraction"] == 0.0
    assert ep["task"] == "aria everyday activities test data"
    assert export_lerobot(tmp_path / "ws", tmp_path / "export", name="aea") == 0
    assert cli(["export", "lerobot", "--check", str(tmp_path / "export" / "aea"), "--no-progress"]) == 0
    _view_has_no_time_series(tmp_path, ["aria/aria_everyday_activities_test_data", "--workspace", str(tmp_path / "ws")])
    _view_has_no_time_series(
        tmp_path, ["--export", str(tmp_path / "export" / "aea"), "--shard", "aria-0000", "--episode", "0"]
    )


def _view_has_no_time_series(tmp_path, target: list[str]) -> None:
    """Every state and action dim is masked on every frame: `view` writes the recording, with no plot."""
    from rerun.chunk import RrdReader

    from activescale.cli import main as cli

    rrd = tmp_path / "aea.rrd"
    rrd.unlink(missing_ok=True)
    assert cli(["view", *target, "--save", str(rrd)]) == 0
    env = {**os.environ, "CI": "1"}  # the rerun CLI skips analytics when CI is set
    done = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", str(rrd)], capture_output=True, env=env)
    assert done.returncode == 0, done.stderr
    reader = RrdReader(rrd)
    views = []
    for store in reader.blueprints():
        for chunk in reader.store(store=store).stream().to_chunks():
            views += chunk.to_record_batch().to_pydict().get("ViewBlueprint:class_identifier", [])
    kinds = {v[0] for v in views if v}
    assert {"2D", "3D", "TextDocument"} <= kinds and "TimeSeries" not in kinds, kinds


def test_aea_vrs_with_the_mps_sample_of_another_recording_fails_alone_on_time_ranges(tmp_path):
    rec = tmp_path / "root" / "paired"
    rec.mkdir(parents=True)
    shutil.copyfile(AEA / "recording.vrs", rec / "recording.vrs")
    shutil.copytree(MPS / "trajectory", rec / "trajectory")
    shutil.copytree(MPS / "hand_tracking", rec / "hand_tracking")
    shutil.copytree(AEA, tmp_path / "root" / "aea")  # a second recording in the same run: ingested
    assert ingest("aria", tmp_path / "root", tmp_path / "ws") == 1
    ws = Workspace(tmp_path / "ws")
    bad = failed(ws)["aria/paired"]
    assert bad["error"] == "AriaTimeRangeError"
    assert "trajectory/closed_loop_trajectory.csv" in bad["reason"] and "86.385–86.735 s" in bad["reason"]
    assert "149.203–160.598 s" in bad["reason"]
    assert set(rows(ws)) == {"aria/aea"}


def test_mps_sample_files_read_through_projectaria_tools():
    from ingest.aria import reading

    trajectory = reading.read_trajectory(MPS / "trajectory" / "closed_loop_trajectory.csv")
    assert len(trajectory.stamps_ns) == 11_517 and np.all(np.diff(trajectory.stamps_ns) > 0)
    np.testing.assert_allclose(np.linalg.norm(trajectory.poses[:, 3:], axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(trajectory.poses[0, :3], [0.000292, -0.006405, 0.000467])  # the CSV's first row
    stamps, extrinsics = reading.read_online_extrinsics(MPS / "trajectory" / "online_calibration.jsonl", "camera-rgb")
    assert len(stamps) == 122 and extrinsics.shape == (122, 7)
    v1 = reading.read_hands(MPS / "hand_tracking" / "wrist_and_palm_poses.csv")
    assert len(v1.stamps_ns) == 122 and not v1.has_rotation
    assert int(np.isfinite(v1.confidence["right"]).sum()) == 6 and not np.isfinite(v1.confidence["left"]).any()
    results = reading.read_hands(MPS / "hand_tracking" / "hand_tracking_results_v2.csv")
    assert len(results.stamps_ns) == 8 and results.has_rotation
    assert np.isfinite(results.confidence["left"]).sum() == 3 and np.isfinite(results.confidence["right"]).sum() == 3
