"""Hostile AMP bags (issue 25): gaps in time are masked, not interpolated (item 2), and zero-filled or
damaged bag files fail alone in milliseconds with bounded memory (item 13). Each run holds a good bag
too, whose outputs must equal a clean run's."""

import os
import shutil
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import schemas
from activescale.cli import main as cli
from core.workspace import Workspace
from ingest.amp.errors import BagReadError
from ingest.amp.preflight import check_bag_file
from samples.amp import NS, SampleSpec, write_sample_bag

SMALL = dict(width=160, height=120, duration_s=1.5, drop_probability=0.0)
GAP_S = 20  # the second split file was recorded this long before the first


def ingest(paths, ws: Workspace) -> int:
    args = ["ingest", "amp", *map(str, paths), "--workspace", str(ws.root), "--workers", "1", "--no-progress"]
    return cli([*args, "--codec", "h264"])


def frames(ws: Workspace, episode_id: str):
    row = {r["episode_id"]: r for r in ws.episodes().to_pylist()}[episode_id]
    return pq.read_table(ws.path(row["frames_path"])).drop_columns(["episode_id"]), row


def ingest_warnings(paths, ws: Workspace) -> list[str]:
    """`ingest` through the console script, in its own process: exit code 0 and the lines it prints
    on stderr (episodes run in child processes, whose stderr pytest's capture does not see reliably)."""
    command = [str(Path(sys.executable).with_name("activescale")), "ingest", "amp", *map(str, paths)]
    command += ["--workspace", str(ws.root), "--workers", "1", "--no-progress", "--codec", "h264"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stderr.splitlines()


def column(table, name) -> np.ndarray:
    return np.array(table.column(name).to_pylist())


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A good bag and its frames from a clean run of it alone."""
    root = tmp_path_factory.mktemp("good")
    bag = write_sample_bag(root / "bags" / "good.bag", "ros1", SampleSpec(**SMALL, seed=7))
    clean = Workspace(root / "clean")
    assert ingest([bag], clean) == 0
    return bag, frames(clean, "amp/good")[0]


def test_split_files_far_apart_in_time_are_masked_over_the_gap(tmp_path, good):
    """Item 2: rec_1 was recorded 20 s before rec_0. The episode keeps one id and one mp4 frame per
    row; the 20 s between them are masked (state, action, camera pose, commands, base) and dropped
    frames, with one warning; the rows of the earlier file equal that file ingested alone."""
    start = SampleSpec().start_ns
    early = write_sample_bag(
        tmp_path / "parts" / "early", "ros2-mcap", SampleSpec(**SMALL, start_ns=start - GAP_S * NS)
    )
    late = write_sample_bag(tmp_path / "parts" / "late", "ros2-mcap", SampleSpec(**SMALL, start_ns=start, seed=1))
    rec = tmp_path / "in" / "rec"
    rec.mkdir(parents=True)
    shutil.copy(next(late.glob("*.mcap")), rec / "rec_0.mcap")
    shutil.copy(next(early.glob("*.mcap")), rec / "rec_1.mcap")
    shutil.copy(good[0], tmp_path / "in" / "good.bag")

    alone, ws = Workspace(tmp_path / "alone"), Workspace(tmp_path / "ws")
    assert ingest([early], alone) == 0
    warnings = [w for w in ingest_warnings([tmp_path / "in"], ws) if "amp/rec" in w]
    assert len(warnings) == 1 and "every stream is silent from 1.4" in warnings[0] and "sync.max_gap_s" in warnings[0]

    table, row = frames(ws, "amp/rec")
    n = table.num_rows
    assert row["frame_count"] == n == pytest.approx((GAP_S + 1.5) * 30, abs=3)
    assert all(cam["frame_count"] == n for cam in row["cameras"])  # one mp4 frame per row
    state_mask, action_mask = column(table, "state_mask"), column(table, "action_mask")
    camera_valid = column(table, "camera_pose_valid")
    t = column(table, "timestamp") / NS
    gap = (t > 1.55) & (t < GAP_S - 0.05)  # strictly between the two files' samples
    assert gap.sum() > 500
    assert not state_mask[gap].any() and not action_mask[gap].any() and not camera_valid[gap].any()
    assert not column(table, "base_velocity_valid")[gap].any()
    assert not column(table, "amp.left_arm.joint_feedback_valid")[gap].any()
    assert (column(table, "state")[gap] == 0).all() and (column(table, "camera_pose")[gap] == 0).all()
    for cam in schemas.CAMERA_ROLES:
        assert column(table, f"{cam}.dropped")[gap].all()
    outside = (t < 1.3) | (t > GAP_S + 0.2)
    assert state_mask[outside].all() and camera_valid[outside].all()
    assert row["camera_pose_valid_fraction"] == pytest.approx(camera_valid.mean())
    assert camera_valid.mean() < 0.2

    expected, _ = frames(alone, "amp/early")
    k = expected.num_rows
    for name in ("timestamp", "state", "state_mask", "camera_pose", "camera_pose_valid", "front.sync_error_ns"):
        assert table.column(name).slice(0, k).equals(expected.column(name)), name
    assert table.column("action").slice(0, k - 1).equals(expected.column("action").slice(0, k - 1))
    assert frames(ws, "amp/good")[0].equals(good[1])  # the other bag: as in a clean run


def test_a_joint_stream_silent_inside_one_bag_masks_only_its_arm(tmp_path, good):
    """Item 2, inside one bag: /puppet/joint_left stalls for 30 % of the bag. Its arm's dimensions
    are masked over the gap (not interpolated), everything else stays valid."""
    spec = SampleSpec(**{**SMALL, "duration_s": 4.0}, faults=frozenset({"silent:left_arm"}))
    bag = write_sample_bag(tmp_path / "in" / "stall.bag", "ros1", spec)
    shutil.copy(good[0], tmp_path / "in" / "good.bag")
    ws = Workspace(tmp_path / "ws")
    warnings = [w for w in ingest_warnings([bag.parent], ws) if "amp/stall" in w]
    assert len(warnings) == 1 and "/puppet/joint_left (left arm state and action)" in warnings[0]

    table, _ = frames(ws, "amp/stall")
    t = column(table, "timestamp") / NS
    state_mask, action_mask = column(table, "state_mask"), column(table, "action_mask")
    left = [*range(0, 7), schemas.LEFT_GRIPPER]
    gap = (t > 0.4 * 4.0 + 0.01) & (t < 0.7 * 4.0 - 0.01)
    assert gap.sum() > 30
    assert not state_mask[gap][:, left].any()
    assert not action_mask[gap & np.roll(gap, -1)][:, :7].any()  # action_t is the pose at t+1
    others = [d for d in range(schemas.STATE_DIM) if d not in left]
    assert state_mask[:, others].all() and column(table, "camera_pose_valid").all()
    assert state_mask[~gap & ((t < 1.5) | (t > 2.9))].all()
    assert (column(table, "state")[gap][:, left] == 0).all()
    assert not column(table, "amp.left_arm.joint_feedback_valid")[gap].any()
    assert frames(ws, "amp/good")[0].equals(good[1])


def _sparse(path, size: int, head: bytes = b"") -> None:
    with open(path, "wb") as f:
        f.write(head)
    os.truncate(path, size)  # a sparse file: no gigabytes written


HOSTILE = {
    # name: (size, first bytes, words in the reason)
    "zeros_2g.bag": (2 << 30, b"", "not a ROS 1 bag: it starts with only zero bytes"),
    "zeros_40g.bag": (40 << 30, b"", "not a ROS 1 bag: it starts with only zero bytes"),
    "magic_then_zeros_bag.bag": (1 << 30, b"#ROSBAG V2.0\n", "the bag header record expected at byte 13, found zero"),
    "zeros_mcap.mcap": (1 << 30, b"", "not an MCAP file"),
    "magic_then_zeros_mcap.mcap": (1 << 30, b"\x89MCAP0\r\n", "the header record at byte 8 is op 0x00"),
    "zeros_db3.db3": (1 << 30, b"", "not a SQLite database"),
    "empty.bag": (0, b"", "the file is empty"),
}


def test_zero_filled_and_damaged_bags_fail_alone_quickly_with_bounded_memory(tmp_path, good):
    """Item 13: sparse zero-filled bags up to 40 GB, and a good bag whose index was zeroed, each fail
    alone with a BagReadError naming the file, in well under a second and a few KB of memory each; the
    good bag beside them ingests as in a clean run."""
    bags = tmp_path / "bags"
    bags.mkdir()
    for name, (size, head, _) in HOSTILE.items():
        _sparse(bags / name, size, head)
    data = good[0].read_bytes()
    (bags / "index_zeroed.bag").write_bytes(data[:-3000] + b"\0" * 3000)
    shutil.copy(good[0], bags / "good.bag")
    expected = {**{n: w for n, (_, _, w) in HOSTILE.items()}, "index_zeroed.bag": "found zero bytes"}

    for name, words in expected.items():  # the check alone: fast and bounded
        tracemalloc.start()
        began = time.perf_counter()
        with pytest.raises(BagReadError) as caught:
            check_bag_file(bags / name)
        elapsed, peak = time.perf_counter() - began, tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert words in str(caught.value) and str(bags / name) in str(caught.value)
        assert elapsed < 0.5 and peak < 1 << 20, (name, elapsed, peak)

    ws = Workspace(tmp_path / "ws")
    began = time.perf_counter()
    assert ingest([bags], ws) == 1
    assert time.perf_counter() - began < 60  # the good bag's ingest; the hostile ones add milliseconds
    failures = {r["episode_id"]: r for r in ws.failures().to_pylist()}
    assert len(failures) == len(expected)
    for name, words in expected.items():
        row = failures[f"amp/{Path(name).stem}"]
        assert row["error"] == "BagReadError" and words in row["reason"] and str(bags / name) in row["reason"]
    assert ws.episodes().column("episode_id").to_pylist() == ["amp/good"]
    assert frames(ws, "amp/good")[0].equals(good[1])
