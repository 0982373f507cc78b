"""Each bad input gives its own error for that episode; the good episode next to it is ingested intact."""

import pyarrow.parquet as pq
import pytest

from activescale.cli import main as cli
from core.workspace import Workspace
from samples.amp import SampleSpec, bag_path_for, write_sample_bag

BAD = {
    # name: (format, spec changes, expected error class, words in the reason)
    "missing_topic": (
        "ros1",
        dict(faults=frozenset({"missing:right_arm"})),
        "MissingTopicError",
        "/puppet/joint_right",
    ),
    "no_camera_info": (
        "ros2-mcap",
        dict(faults=frozenset({"missing:front_info"})),
        "CameraInfoError",
        "/camera_f/color/camera_info",
    ),
    "intrinsics_of_another_size": (
        "ros1",
        dict(faults=frozenset({"intrinsics_of_another_size"})),
        "CameraInfoError",
        "/camera_f/color/camera_info: CameraInfo K: principal point",
    ),
    "nan_joint": ("ros1", dict(faults=frozenset({"nan_joint"})), "JointValueError", "NaN"),
    "out_of_limit": ("ros1", dict(faults=frozenset({"joint_out_of_limit"})), "JointValueError", "joint2"),
    "non_monotonic": ("ros1", dict(faults=frozenset({"non_monotonic"})), "TimestampError", "non-monotonic"),
    "duplicated": ("ros2-sqlite", dict(faults=frozenset({"duplicate_stamps"})), "TimestampError", "duplicated"),
    "too_short": ("ros1", dict(duration_s=0.6), "EpisodeTooShortError", "minimum 1 s"),
    "unknown_encoding": ("ros1", dict(faults=frozenset({"unknown_encoding"})), "ImageEncodingError", "bayer_rggb8"),
    # a NaN odometry twist: never stored with base_velocity_valid = True (issue: it was, and exported)
    "nan_odom": ("ros1", dict(faults=frozenset({"nan_odom"})), "EpisodeDataError", "base_velocity["),
}


@pytest.fixture(scope="module")
def outcome(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    bags = root / "bags"
    good = write_sample_bag(bag_path_for(bags, "good", "ros1"), "ros1", SampleSpec(duration_s=1.5, drop_probability=0))
    paths = {}
    for name, (fmt, changes, _, _) in BAD.items():
        paths[name] = write_sample_bag(bag_path_for(bags, name, fmt), fmt, SampleSpec(**{"duration_s": 1.5, **changes}))
    # Truncated: the first 40 % of a good bag's bytes.
    truncated = bags / "truncated.bag"
    data = good.read_bytes()
    truncated.write_bytes(data[: len(data) * 2 // 5])
    paths["truncated"] = truncated
    ws_root = root / "ws"
    # A first good run, so we can check a later failing run leaves it alone.
    assert cli(["ingest", "amp", str(good), "--workspace", str(ws_root), "--workers", "1", "--no-progress"]) == 0
    ws = Workspace(ws_root)
    good_bytes = ws.path("frames/amp/good.parquet").read_bytes()
    rc = cli(["ingest", "amp", str(bags), "--workspace", str(ws_root), "--workers", "2", "--no-progress"])
    return rc, ws, paths, good_bytes


def test_run_exits_non_zero(outcome):
    rc, *_ = outcome
    assert rc == 1


@pytest.mark.parametrize("name", [*BAD, "truncated"])
def test_bad_input_gets_its_named_error(outcome, name):
    _, ws, paths, _ = outcome
    failures = {r["episode_id"]: r for r in ws.failures().to_pylist()}
    row = failures[f"amp/{name}"]
    assert row["input_path"] == str(paths[name])
    assert str(paths[name]) in row["reason"] and f"amp/{name}" in row["reason"]
    if name == "truncated":
        assert row["error"] == "BagReadError"
        assert "truncated or corrupt" in row["reason"] or "cannot open bag" in row["reason"]
    else:
        _, _, error, words = BAD[name]
        assert row["error"] == error, row["reason"]
        assert words in row["reason"]
    assert not ws.path(f"frames/amp/{name}.parquet").exists()
    assert not ws.path(f"media/amp/{name}").exists()


def test_good_episode_survives_and_nothing_half_written(outcome):
    _, ws, _, good_bytes = outcome
    assert ws.episodes().column("episode_id").to_pylist() == ["amp/good"]
    assert ws.path("frames/amp/good.parquet").read_bytes() == good_bytes
    assert (
        pq.read_table(ws.path("frames/amp/good.parquet")).num_rows
        == ws.episodes().column("frame_count")[0].as_py()
        > 40
    )
    leftovers = [p for p in ws.root.rglob("*") if ".tmp" in p.name or p.name.endswith(".old")]
    assert leftovers == []


def test_failure_is_cleared_when_input_is_fixed(outcome):
    _, ws, paths, _ = outcome
    fixed = paths["nan_joint"]
    write_sample_bag(fixed, "ros1", SampleSpec(duration_s=1.5))
    assert cli(["ingest", "amp", str(fixed), "--workspace", str(ws.root), "--workers", "1", "--no-progress"]) == 0
    assert "amp/nan_joint" not in ws.failures().column("episode_id").to_pylist()
    assert "amp/nan_joint" in ws.episodes().column("episode_id").to_pylist()


def test_a_file_name_that_is_not_utf8_fails_alone(tmp_path):
    import os
    from pathlib import Path

    bags = tmp_path / "bags"
    write_sample_bag(bags / "good.bag", "ros1", SampleSpec(duration_s=1.5))
    bad = Path(os.fsdecode(os.fsencode(str(bags)) + b"/bad_\xff.bag"))
    write_sample_bag(bad, "ros1", SampleSpec(duration_s=1.5))
    ws = Workspace(tmp_path / "ws")
    for _ in range(2):  # the rerun too: the catalog stays readable
        assert cli(["ingest", "amp", str(bags), "--workspace", str(ws.root), "--workers", "1", "--no-progress"]) == 1
        assert ws.episodes().column("episode_id").to_pylist() == ["amp/good"]
        (failure,) = ws.failures().to_pylist()
        assert failure["input_path"].endswith("bad_\\xff.bag") and "not valid UTF-8" in failure["reason"]
    assert not ws.path("media/amp/bad").exists() and not ws.path("frames/amp/bad.parquet").exists()
