"""`activescale ingest aria`: a real Aria VRS with MPS outputs → workspace → LeRobot.

No writer produces Aria's VRS layout, so every recording here is the real AEA `recording.vrs` (8 RGB
frames, its factory calibration) copied into a temporary recording folder, paired with MPS CSVs written
in MPS's documented columns (samples/aria.py) around the VRS's device times. Expected values are
computed here from projectaria_tools' calibration and the analytic trajectory with numpy matrices.
"""

import shutil

import av
import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy.spatial.transform import Rotation, Slerp

from core.workspace import Workspace
from samples import aria as S
from tests.helpers import export_lerobot, failed, ingest, rows
from tests.real_data import REAL, needs_real_data

pytestmark = needs_real_data
pytest.importorskip("projectaria_tools", reason="projectaria-tools is installed by make setup (--no-deps)")
VRS = REAL / "aria" / "gen1" / "aria_everyday_activities_test_data" / "recording.vrs"
FIRST_NS, LAST_NS = 86_385_246_037, 86_735_213_662  # the VRS's RGB frames, device time


def world_device(stamps_us):
    """The analytic trajectory: T_world_device [N, 4, 4] at device times (µs)."""
    k = (np.asarray(stamps_us, dtype=np.float64) - FIRST_NS / 1000) / 1e6
    out = np.tile(np.eye(4), (len(k), 1, 1))
    out[:, :3, :3] = Rotation.from_rotvec(np.stack([0.4 * k, 0.5 + 0 * k, 0.2 * k], 1)).as_matrix()
    out[:, :3, 3] = np.stack([0.3 * k, 0.1 * np.sin(k), 1.5 + 0 * k], 1)
    return out


def as_poses(matrices):
    return np.concatenate([matrices[:, :3, 3], Rotation.from_matrix(matrices[:, :3, :3]).as_quat()], axis=1)


DEVICE_WRIST = {
    "left": [0.2, -0.3, 0.3, 0.0, 0.0, 0.0, 1.0],
    "right": [-0.2, -0.3, 0.3, *Rotation.from_rotvec([0, 0.3, 0]).as_quat()],
}
HAND_US = np.arange(FIRST_NS // 1000 - 100_000, LAST_NS // 1000 + 100_000, 33_333)


def confidences():
    t = HAND_US - FIRST_NS // 1000
    right = np.where((t > 90_000) & (t < 320_000), 0.3, 0.95)  # below min_hand_confidence for 230 ms
    return {"left": np.full(len(HAND_US), 0.9), "right": right}


def recording(folder, *, shift_us=0, hands="results", trajectory=True, task=None, hand_shift_us=0):
    """A recording folder: the real VRS and MPS outputs (shifted in device time by shift_us)."""
    folder.mkdir(parents=True)
    shutil.copyfile(VRS, folder / "recording.vrs")
    stamps = np.arange(FIRST_NS // 1000 - 200_000, LAST_NS // 1000 + 200_000, 1000)
    if trajectory:
        S.write_trajectory(
            folder / "mps/slam/closed_loop_trajectory.csv", stamps + shift_us, as_poses(world_device(stamps))
        )
    wrists = {s: np.tile(DEVICE_WRIST[s], (len(HAND_US), 1)) for s in DEVICE_WRIST}
    if hands == "results":
        S.write_hand_tracking_results(
            folder / "mps/hand_tracking/hand_tracking_results.csv", HAND_US + hand_shift_us, wrists, confidences()
        )
    elif hands == "wrist_and_palm":
        S.write_wrist_and_palm_poses(
            folder / "mps/hand_tracking/wrist_and_palm_poses.csv", HAND_US, wrists, confidences()
        )
    if task is not None:
        (folder / "task.txt").write_text(task)
    return folder


@pytest.fixture(scope="module")
def ingested(tmp_path_factory):
    root = tmp_path_factory.mktemp("aria")
    recording(root / "kitchen_fold_towel", task="fold the towel\n")
    recording(root / "palm_only", hands="wrist_and_palm")
    recording(root / "no_mps", trajectory=False, hands=None)
    recording(root / "other_recording", shift_us=-50_000_000)  # MPS of a recording 50 s earlier
    recording(root / "hands_elsewhere", hand_shift_us=900_000_000)
    bad = root / "not_a_vrs"
    bad.mkdir()
    (bad / "recording.vrs").write_bytes(b"not a vrs file at all")
    ws = tmp_path_factory.mktemp("ws")
    rc = ingest("aria", root, ws, workers=1)
    return root, Workspace(ws), rc


def frames(ws, eid):
    table = pq.read_table(ws.path(rows(ws)[eid]["frames_path"])).to_pydict()
    return {k: np.array(v) for k, v in table.items()}


def test_bad_recordings_fail_alone_with_their_named_error(ingested):
    _, ws, rc = ingested
    assert rc == 1
    assert set(rows(ws)) == {"aria/kitchen_fold_towel", "aria/palm_only", "aria/no_mps"}
    bad = {e: (f["error"], f["reason"]) for e, f in failed(ws).items()}
    assert bad["aria/other_recording"][0] == "AriaTimeRangeError"
    assert (
        "closed_loop_trajectory.csv" in bad["aria/other_recording"][1]
        and "do not overlap" in bad["aria/other_recording"][1]
    )
    assert bad["aria/hands_elsewhere"][0] == "AriaTimeRangeError" and "hand tracking" in bad["aria/hands_elsewhere"][1]
    assert bad["aria/not_a_vrs"][0] == "VrsReadError" and "not_a_vrs/recording.vrs" in bad["aria/not_a_vrs"][1]
    assert "is too small to be a valid VRS file" in bad["aria/not_a_vrs"][1]  # projectaria_tools' own reason


def test_projectaria_tools_own_lines_go_to_the_log_not_onto_the_terminal(tmp_path):
    """Its C++ readers print coloured progress lines to stderr and counts to stdout: those stay off the
    command's output (and its progress bar), and --verbose shows them as log lines."""
    import subprocess
    import sys

    recording(tmp_path / "in" / "kitchen")
    command = [sys.executable, "-m", "activescale.cli", "ingest", "aria", str(tmp_path / "in"), "--workers", "1"]
    quiet = subprocess.run(
        [*command, "--workspace", str(tmp_path / "ws"), "--no-progress"], capture_output=True, text=True, timeout=300
    )
    assert (quiet.returncode, quiet.stdout, quiet.stderr) == (0, "ingested 1, skipped 0 (unchanged), failed 0\n", "")
    verbose = subprocess.run(
        [*command, "--workspace", str(tmp_path / "ws2"), "--no-progress", "--verbose"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert verbose.stdout == "ingested 1, skipped 0 (unchanged), failed 0\n"
    assert "INFO ingest.aria.reading: " in verbose.stderr and "Loaded #closed loop trajectory poses" in verbose.stderr
    assert "\x1b" not in verbose.stderr  # the library's colours are dropped


def test_camera_pose_is_the_trajectory_composed_with_the_rgb_calibration(ingested):
    from projectaria_tools.core import data_provider

    _, ws, _ = ingested
    f = frames(ws, "aria/kitchen_fold_towel")
    provider = data_provider.create_vrs_data_provider(str(VRS))
    camera = provider.get_device_calibration().get_camera_calib("camera-rgb")
    stamps = f["aria.capture_timestamp_ns"]
    sid = provider.get_stream_id_from_label("camera-rgb")
    assert stamps.tolist() == [provider.get_image_data_by_index(sid, i)[1].capture_timestamp_ns for i in range(8)]
    expected = world_device(stamps / 1000) @ camera.get_transform_device_camera().to_matrix()
    got = f["state"][:, 14:21]
    np.testing.assert_allclose(got[:, :3], expected[:, :3, 3], atol=1e-5)
    angle = (Rotation.from_quat(got[:, 3:]).inv() * Rotation.from_matrix(expected[:, :3, :3])).magnitude()
    assert angle.max() < 1e-4
    assert f["camera_pose_valid"].all() and f["state_mask"][:, 14:21].all()
    np.testing.assert_allclose(f["camera_pose"][:, :7], got, atol=1e-6)
    fov = 2 * np.arctan(1408 / (2 * camera.get_focal_lengths()[0]))
    np.testing.assert_allclose(f["camera_pose"][:, 7:], fov, atol=1e-5)  # fisheye focal as a pinhole
    front = rows(ws)["aria/kitchen_fold_towel"]["cameras"][0]
    assert (front["width"], front["height"], front["distortion_model"]) == (1408, 1408, "fisheye624")
    assert front["fx"] == pytest.approx(camera.get_focal_lengths()[0]) and len(front["distortion"]) == 12


def test_wrists_in_the_world_masked_where_confidence_is_low(ingested):
    _, ws, _ = ingested
    f = frames(ws, "aria/kitchen_fold_towel")
    stamps_us = f["aria.capture_timestamp_ns"] / 1000
    for side, block in (("left", slice(0, 7)), ("right", slice(7, 14))):
        local = np.eye(4)
        local[:3, :3] = Rotation.from_quat(DEVICE_WRIST[side][3:]).as_matrix()
        local[:3, 3] = DEVICE_WRIST[side][:3]
        at_rows = world_device(HAND_US) @ local  # the wrist in the world at each hand row
        hi = np.searchsorted(HAND_US, stamps_us, side="right")
        w = (stamps_us - HAND_US[hi - 1]) / (HAND_US[hi] - HAND_US[hi - 1])
        position = at_rows[hi - 1, :3, 3] * (1 - w)[:, None] + at_rows[hi, :3, 3] * w[:, None]
        ok = f["state_mask"][:, block.start]
        np.testing.assert_allclose(f["state"][ok, block][:, :3], position[ok], atol=1e-4)
        for i in np.flatnonzero(ok):  # rotations: slerp between the two rows (scipy's Slerp)
            pair = Rotation.from_matrix(at_rows[hi[i] - 1 : hi[i] + 1, :3, :3])
            expected = Slerp([0.0, 1.0], pair)([w[i]])
            assert (Rotation.from_quat(f["state"][i, block][3:]).inv() * expected).magnitude()[0] < 1e-4
    assert f["state_mask"][:, :7].all()
    # right: rows 90–320 ms after the first frame are below 0.5 -> frames 2..6 (100..300 ms) have no usable rows
    assert f["state_mask"][:, 7].tolist() == [True, True, False, False, False, False, False, True]
    assert f["aria.right.tracked"].tolist() == f["state_mask"][:, 7].tolist()
    assert not f["state_mask"][:, 21:].any()  # human grippers


def test_wrist_and_palm_poses_give_positions_with_the_orientation_masked(ingested):
    _, ws, _ = ingested
    f = frames(ws, "aria/palm_only")
    assert f["state_mask"][:, 0:3].all() and not f["state_mask"][:, 3:7].any()
    np.testing.assert_allclose(f["state"][:, 0:3], frames(ws, "aria/kitchen_fold_towel")["state"][:, 0:3], atol=1e-6)


def test_no_trajectory_is_frames_with_every_pose_masked(ingested):
    _, ws, _ = ingested
    f = frames(ws, "aria/no_mps")
    assert not f["state_mask"].any() and not f["camera_pose_valid"].any()
    assert rows(ws)["aria/no_mps"]["frame_count"] == 8


def test_task_from_the_sidecar_else_the_folder_name(ingested):
    _, ws, _ = ingested
    assert rows(ws)["aria/kitchen_fold_towel"]["task"] == "fold the towel"
    assert rows(ws)["aria/palm_only"]["task"] == "palm only"


def test_frames_equal_the_vrs_frames(ingested):
    from projectaria_tools.core import data_provider

    _, ws, _ = ingested
    media = ws.path(rows(ws)["aria/kitchen_fold_towel"]["cameras"][0]["media_path"])
    with av.open(str(media)) as c:
        decoded = [fr.to_ndarray(format="rgb24") for fr in c.decode(video=0)]
    provider = data_provider.create_vrs_data_provider(str(VRS))
    sid = provider.get_stream_id_from_label("camera-rgb")
    assert len(decoded) == 8
    for i in (0, 7):
        source = provider.get_image_data_by_index(sid, i)[0].to_numpy_array()
        assert np.abs(decoded[i].astype(int) - source.astype(int)).mean() < 6  # same picture, lossy codec


def test_exports_with_no_flags_and_passes_check(ingested, tmp_path):
    _, ws, _ = ingested
    assert export_lerobot(ws.root, tmp_path / "export", name="aria") == 0
    from activescale.cli import main as cli

    assert cli(["export", "lerobot", "--check", str(tmp_path / "export" / "aria"), "--no-progress"]) == 0


def test_missing_trajectory_fails_when_set_to(tmp_path):
    recording(tmp_path / "root" / "rec", trajectory=False, hands=None)
    (tmp_path / "strict.toml").write_text('missing_trajectory = "fail"\n')
    assert ingest("aria", tmp_path / "root", tmp_path / "ws", settings=tmp_path / "strict.toml") == 1
    assert failed(Workspace(tmp_path / "ws"))["aria/rec"]["error"] == "MpsMissingError"


def test_unreadable_mps_file_and_a_link_out_of_root_fail_alone(tmp_path):
    rec = recording(tmp_path / "root" / "rec", hands=None)
    (rec / "mps/slam/closed_loop_trajectory.csv").write_text("not,the,columns\n1,2,3\n")
    outside = recording(tmp_path / "elsewhere" / "x", hands=None)
    (tmp_path / "root" / "linked").mkdir()
    (tmp_path / "root" / "linked" / "recording.vrs").symlink_to(outside / "recording.vrs")
    assert ingest("aria", tmp_path / "root", tmp_path / "ws") == 1
    bad = failed(Workspace(tmp_path / "ws"))
    assert bad["aria/rec"]["error"] == "MpsFileError"
    assert bad["aria/linked"]["error"] == "UnsafePathError"


@pytest.mark.parametrize(
    "text",
    [
        "min_hand_confidence = 2.0",
        "hand_max_gap_s = nan",
        'fov = "undistorted"',
        'task_file = "../task.txt"',
        "codec = 3",
    ],
)
def test_bad_settings_exit_2_before_any_recording(tmp_path, text, capsys):
    (tmp_path / "s.toml").write_text(text + "\n")
    assert ingest("aria", tmp_path, tmp_path / "ws", settings=tmp_path / "s.toml") == 2
    assert "activescale: error:" in capsys.readouterr().err


def test_online_calibration_of_another_recording_fails_on_time_ranges(tmp_path):
    rec = recording(tmp_path / "root" / "rec", hands=None)
    shutil.copyfile(
        REAL / "aria/gen1/mps_sample/trajectory/online_calibration.jsonl", rec / "mps/slam/online_calibration.jsonl"
    )
    (tmp_path / "online.toml").write_text('camera_calibration = "online"\n')
    assert ingest("aria", tmp_path / "root", tmp_path / "ws", settings=tmp_path / "online.toml") == 1
    bad = failed(Workspace(tmp_path / "ws"))["aria/rec"]
    assert bad["error"] == "AriaTimeRangeError" and "online calibration" in bad["reason"]


def test_ray_executor_gives_the_local_frames(ray_session, tmp_path):
    recording(tmp_path / "root" / "rec")
    for executor, workers in (("local", 1), ("ray", 2)):
        assert ingest("aria", tmp_path / "root", tmp_path / executor, executor=executor, workers=workers) == 0
    local, on_ray = (Workspace(tmp_path / e) for e in ("local", "ray"))
    a = pq.read_table(local.path(rows(local)["aria/rec"]["frames_path"]))
    b = pq.read_table(on_ray.path(rows(on_ray)["aria/rec"]["frames_path"]))
    assert a.equals(b)


@pytest.mark.parametrize("value", ["nan", "inf", "oops"])
def test_a_trajectory_value_the_reader_cannot_parse_fails_instead_of_cutting_the_file(tmp_path, value):
    rec = recording(tmp_path / "root" / "rec", hands=None)
    path = rec / "mps/slam/closed_loop_trajectory.csv"
    lines = path.read_text().splitlines()
    cells = lines[200].split(",")
    cells[3] = value  # tx_world_device of one pose
    lines[200] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    assert ingest("aria", tmp_path / "root", tmp_path / "ws") == 1
    bad = failed(Workspace(tmp_path / "ws"))["aria/rec"]
    assert bad["error"] == "MpsFileError" and "closed_loop_trajectory.csv" in bad["reason"]
