"""`activescale ingest agibot` on the AgiBot A2D layout: per-gripper `state|action/<side>_effector/position`
[N, 1] instead of `effector/position` [N, 2], and empty `(0,)` datasets for every sensor the robot lacks.

The real A2D proprio_stats.h5 (../shared/real-data/agibot/, see SOURCES.md) is copied into a release
folder in tmp, beside a task JSON and videos written by samples.agibot (the shared file is the h5 alone);
expected values are read from that h5 with h5py, not from the converter. Synthetic A2D files
(samples.agibot, layout="a2d") check the mapping against the sample's analytic functions and carry the
bad inputs, which fail alone.
"""

import shutil

import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest
from lerobot.datasets import LeRobotDataset

import schemas
from activescale.cli import main as cli
from core.workspace import Workspace
from ingest.agibot.errors import AgibotConfigError
from ingest.agibot.settings import load_config
from samples import agibot as S
from tests.real_data import REAL, needs_real_data

A2D_H5 = REAL / "agibot" / "a2d_proprio_stats.h5"
TASK, EPISODE = 2810137, 12055373  # ids of a published A2D episode (any will do: the h5 does not name them)
W, H, N = 64, 48, 40
GRIPPERS = [schemas.LEFT_GRIPPER, schemas.RIGHT_GRIPPER]


def ingest(path, ws: Workspace, *extra) -> int:
    return cli(["ingest", "agibot", str(path), "--workspace", str(ws.root), "--no-progress", *extra])


def export(ws: Workspace, out) -> int:
    return cli(["export", "lerobot", "--workspace", str(ws.root), "--out", str(out), "--name", "m", "--no-progress"])


def catalog(ws: Workspace) -> dict[str, dict]:
    return {r["episode_id"]: r for r in ws.episodes().to_pylist()}


def failures(ws: Workspace) -> dict[str, dict]:
    return {f["episode_id"]: f for f in ws.failures().to_pylist()}


def frame_table(ws: Workspace, eid: str) -> dict[str, np.ndarray]:
    table = pq.read_table(ws.path(catalog(ws)[eid]["frames_path"]))
    return {name: np.array(table.column(name).to_pylist()) for name in table.column_names if name != "episode_id"}


def same_rotation(q_a, q_b, tol=1e-6) -> bool:
    """The same rotation (q and −q are one), quaternion by quaternion."""
    return bool(np.all(np.abs(np.abs(np.einsum("...i,...i", q_a, q_b)) - 1) < tol))


# -- the real A2D file ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    if not A2D_H5.is_file():
        pytest.skip(f"{A2D_H5} is absent")
    root = tmp_path_factory.mktemp("a2d_real")
    rel = S.write_release_around(root / "release", A2D_H5, task_id=TASK, episode_id=EPISODE, width=W, height=H)
    ws = Workspace(root / "ws")
    rc = ingest(rel, ws)
    with h5py.File(A2D_H5, "r") as h5:
        raw = {key: h5[key][()] for key in _KEYS}
    return root, ws, rc, raw


_KEYS = (
    "timestamp",
    "state/end/position",
    "state/end/orientation",
    "action/end/position",
    "action/end/orientation",
    "action/end/index",
    "state/left_effector/position",
    "state/right_effector/position",
    "action/left_effector/position",
    "action/right_effector/position",
    "action/left_effector/index",
    "action/right_effector/index",
)


@needs_real_data
def test_the_real_a2d_file_is_one_episode_of_1990_frames(real):
    _, ws, rc, raw = real
    assert rc == 0 and failures(ws) == {}
    (row,) = catalog(ws).values()
    assert row["episode_id"] == f"agibot/{TASK}-{EPISODE}"
    assert row["frame_count"] == len(raw["timestamp"]) == 1990
    assert row["start_time_ns"] == int(raw["timestamp"][0])
    f = frame_table(ws, row["episode_id"])
    np.testing.assert_array_equal(f["agibot.timestamp_ns"], raw["timestamp"])


@needs_real_data
def test_real_a2d_poses_are_the_flange_poses_xyzw_kept(real):
    _, ws, _, raw = real
    f = frame_table(ws, f"agibot/{TASK}-{EPISODE}")
    for arm, block in ((0, schemas.LEFT_EE_SLICE), (1, schemas.RIGHT_EE_SLICE)):
        pose = f["state"][:, block]
        np.testing.assert_allclose(pose[:, :3], raw["state/end/position"][:, arm], atol=1e-12)
        assert same_rotation(pose[:, 3:], raw["state/end/orientation"][:, arm])  # xyzw: a wxyz reading fails
    assert f["state_mask"][:, :14].all()


@needs_real_data
def test_real_a2d_action_mask_is_action_end_index(real):
    _, ws, _, raw = real
    f = frame_table(ws, f"agibot/{TASK}-{EPISODE}")
    sent = np.zeros(1990, dtype=bool)
    sent[raw["action/end/index"]] = True
    assert sent.sum() == 1925
    np.testing.assert_array_equal(f["action_mask"][:, :14], np.repeat(sent[:, None], 14, axis=1))
    assert np.all(f["action"][~sent, :14] == 0)  # never commanded: masked, not filled
    for arm, block in ((0, schemas.LEFT_EE_SLICE), (1, schemas.RIGHT_EE_SLICE)):
        np.testing.assert_allclose(f["action"][sent][:, block][:, :3], raw["action/end/position"][sent, arm])
        assert same_rotation(f["action"][sent][:, block][:, 3:], raw["action/end/orientation"][sent, arm])


@needs_real_data
def test_real_a2d_grippers_are_opening_fractions_with_1_open(real):
    _, ws, _, raw = real
    f = frame_table(ws, f"agibot/{TASK}-{EPISODE}")
    mm = np.concatenate([raw["state/left_effector/position"], raw["state/right_effector/position"]], axis=1)
    assert mm.min() >= 0 and mm.max() == 120.0  # mm, the G1's 120 mm stroke, 0 = open
    np.testing.assert_allclose(f["state"][:, GRIPPERS], 1 - mm / 120.0, atol=1e-12)
    assert f["state_mask"][:, GRIPPERS].all()
    command = np.concatenate([raw["action/left_effector/position"], raw["action/right_effector/position"]], axis=1)
    for i, side in enumerate(("left", "right")):
        sent = np.zeros(1990, dtype=bool)
        sent[raw[f"action/{side}_effector/index"]] = True
        np.testing.assert_array_equal(f["action_mask"][:, GRIPPERS[i]], sent)
        np.testing.assert_allclose(f["action"][sent, GRIPPERS[i]], 1 - command[sent, i], atol=1e-12)
    # State and command agree: where the gripper was commanded closed for 30 frames, it reads closed.
    held = f["action"][30:, GRIPPERS[1]] < 0.01
    assert np.mean(f["state"][30:, GRIPPERS[1]][held] < 0.2) > 0.8
    np.testing.assert_allclose(f["agibot.state.effector.position"], mm, atol=1e-4)  # the raw readings, float32


@needs_real_data
def test_real_a2d_exports_with_no_flags_and_passes_check(real):
    root, ws, _, _ = real
    out = root / "export"
    assert export(ws, out) == 0
    shard = out / "m" / "agibot-0000"
    ds = LeRobotDataset("activescale/agibot-0000", root=shard, video_backend="pyav")
    assert ds.meta.total_episodes == 1 and ds.meta.total_frames == 1990
    assert cli(["export", "lerobot", "--check", str(out / "m")]) == 0


@needs_real_data
@pytest.mark.parametrize(
    ("edit", "error", "says"),
    [
        (lambda h5: h5.__delitem__("state/right_effector/position"), "H5LayoutError", "right_effector/position"),
        (lambda h5: _replace(h5, "state/left_effector/position", np.zeros((1990, 2))), "H5LayoutError", "[1990, 2]"),
        (lambda h5: _set(h5, "state/right_effector/position", (700, 0), np.nan), "EpisodeDataError", "frame 700"),
    ],
    ids=["one_effector_missing", "wrong_shape", "nan"],
)
def test_a_broken_copy_of_the_real_a2d_file_fails_alone(real, tmp_path, edit, error, says):
    """The real release, plus the same episode under another task id with a broken copy of the h5."""
    root = real[0]
    rel = tmp_path / "release"
    shutil.copytree(root / "release", rel)
    shutil.copytree(rel / "observations" / str(TASK), rel / "observations" / str(TASK + 1))
    broken = rel / "proprio_stats" / str(TASK + 1) / str(EPISODE) / "proprio_stats.h5"
    broken.parent.mkdir(parents=True)
    shutil.copyfile(A2D_H5, broken)
    with h5py.File(broken, "r+") as h5:
        edit(h5)
    ws = Workspace(tmp_path / "ws")
    assert ingest(rel, ws) == 1
    assert set(catalog(ws)) == {f"agibot/{TASK}-{EPISODE}"}
    (failure,) = failures(ws).values()
    assert failure["episode_id"] == f"agibot/{TASK + 1}-{EPISODE}"
    assert failure["error"] == error and says in failure["reason"] and str(broken) in failure["reason"]


def _replace(h5, key, values):
    del h5[key]
    h5[key] = values


def _set(h5, key, at, value):
    data = h5[key][()]
    data[at] = value
    h5[key][...] = data


# -- synthetic A2D files: the mapping against analytic values, and the bad inputs -------------------------

BAD = {
    800001: ("a2d_missing_right", "H5LayoutError", "/state/right_effector/position is missing or empty"),
    800002: ("a2d_wide_effector", "H5LayoutError", f"/state/left_effector/position has shape [{N}, 2]"),
    800003: ("a2d_nan_effector", "EpisodeDataError", f"/state/right_effector/position[{N // 3}, 0] is nan"),
    800004: ("a2d_nan_command", "EpisodeDataError", "/action/left_effector/position"),
}


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    root = tmp_path_factory.mktemp("a2d")
    specs = [
        S.EpisodeSpec(501, 800000, N, layout="a2d", commanded=(4, 30)),
        S.EpisodeSpec(327, 648642, N),  # an Alpha/Beta episode in the same release
        *(S.EpisodeSpec(502, eid, N, faults=(fault,), layout="a2d") for eid, (fault, _, _) in BAD.items()),
    ]
    rel = S.write_sample_release(root / "release", specs, width=W, height=H)
    ws = Workspace(root / "ws")
    return rel, ws, ingest(rel, ws, "--workers", "2")


def test_bad_a2d_files_fail_alone_with_named_errors(synthetic):
    _, ws, rc = synthetic
    assert rc == 1
    assert set(catalog(ws)) == {"agibot/501-800000", "agibot/327-648642"}
    got = failures(ws)
    assert set(got) == {f"agibot/502-{eid}" for eid in BAD}
    for eid, (fault, error, says) in BAD.items():
        f = got[f"agibot/502-{eid}"]
        assert f["error"] == error, (fault, f["reason"])
        assert says in f["reason"] and f"502/{eid}/proprio_stats.h5" in f["reason"], (fault, f["reason"])
    assert not (ws.root / "media" / "agibot" / "502-800001").exists()


def test_synthetic_a2d_grippers_and_actions_against_the_sample_functions(synthetic):
    _, ws, _ = synthetic
    f = frame_table(ws, "agibot/501-800000")
    k = np.arange(N)
    sent = (k >= 4) & (k < 30)
    for arm in (0, 1):
        np.testing.assert_allclose(f["state"][:, GRIPPERS[arm]], S.gripper_mm(arm, k) / S.GRIPPER_FULL_MM, atol=1e-9)
        np.testing.assert_allclose(f["action"][sent, GRIPPERS[arm]], 1 - S.gripper_command(arm, k[sent]), atol=1e-9)
        pos, _ = S.flange_pose(arm, k)
        np.testing.assert_allclose(f["state"][:, [schemas.LEFT_EE_SLICE, schemas.RIGHT_EE_SLICE][arm]][:, :3], pos)
    np.testing.assert_array_equal(f["action_mask"][:, GRIPPERS], np.repeat(sent[:, None], 2, axis=1))
    assert np.all(f["action"][~sent][:, GRIPPERS] == 0)
    np.testing.assert_allclose(
        f["agibot.state.effector.position"], np.stack([S.a2d_reading_mm(a, k) for a in (0, 1)], 1), atol=1e-4
    )


def test_the_alpha_beta_episode_beside_it_is_read_as_before(synthetic):
    _, ws, _ = synthetic
    f = frame_table(ws, "agibot/327-648642")
    k = np.arange(N)
    np.testing.assert_allclose(f["state"][:, 21], S.gripper_mm(0, k) / S.GRIPPER_FULL_MM, atol=1e-6)
    np.testing.assert_allclose(f["action"][:, 22], 1 - S.gripper_command(1, k), atol=1e-6)


def test_a2d_state_open_at_full_reads_the_state_as_alpha_beta(tmp_path, synthetic):
    rel, _, _ = synthetic
    settings = tmp_path / "s.toml"
    settings.write_text('[gripper]\na2d_state_open_at = "full"\n')
    only = tmp_path / "only"
    for kind in ("observations", "proprio_stats", "parameters"):
        shutil.copytree(rel / kind / "501", only / kind / "501")
    shutil.copytree(rel / "task_info", only / "task_info")
    ws = Workspace(tmp_path / "ws")
    assert ingest(only, ws, "--settings", str(settings)) == 0
    f = frame_table(ws, "agibot/501-800000")
    k = np.arange(N)
    np.testing.assert_allclose(f["state"][:, 21], S.a2d_reading_mm(0, k) / S.GRIPPER_FULL_MM, atol=1e-9)


def test_a2d_state_open_at_is_validated(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[gripper]\na2d_state_open_at = "closed"\n')
    with pytest.raises(AgibotConfigError, match=r"a2d_state_open_at must be one of \('zero', 'full'\)"):
        load_config(bad)
    bad.write_text("[gripper]\na2d_state_open_at = 1\n")
    with pytest.raises(AgibotConfigError, match="a2d_state_open_at"):
        load_config(bad)
    assert load_config().a2d_state_open_at == "zero"
