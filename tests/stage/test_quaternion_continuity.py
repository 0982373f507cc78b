"""Quaternion signs along time and along a window's chunk (ARCHITECTURE §2: q_t · q_{t-1} ≥ 0).

A rotation about −x through 320° crosses the hemisphere boundary (qw changes sign at 180°), and a
release may store either sign on any row. After ingest (EgoVerse, real Zarr v3 store) and after
re-anchoring, consecutive quaternions must agree in sign and still be the same rotations.
"""

import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy.spatial.transform import Rotation

import schemas
from activescale.cli import main as cli
from core.workspace import Workspace
from samples import egoverse as S
from transforms import se3
from transforms.window import POSE_BLOCKS, WindowSpec, gather_windows, reanchor_poses

FRAMES = 150
SPEC = WindowSpec.with_spacing(frames=4, spacing=8, chunk_length=20)


def sweep(k: np.ndarray, offset: float) -> Rotation:
    """320° about −x over the episode (through qw = 0 at 180°), tilted a little so no axis is exact."""
    angle = np.deg2rad(320.0) * np.asarray(k, dtype=np.float64) / (FRAMES - 1)
    return Rotation.from_euler("z", offset) * Rotation.from_rotvec(angle[:, None] * np.array([-1.0, 0.0, 0.0]))


def random_signs(quat: np.ndarray, seed: int) -> np.ndarray:
    signs = np.where(np.random.default_rng(seed).random(len(quat)) < 0.5, -1.0, 1.0)
    return quat * signs[:, None]


def rotating_head(k):
    pos, _ = ORIGINAL_HEAD(k)
    return pos, random_signs(sweep(k, 0.2).as_quat(), 1)


def rotating_hand(side, kind, k):
    pos, _ = ORIGINAL_HAND(side, kind, k)
    return pos, random_signs(sweep(k, 0.5 if side == "left" else -0.4).as_quat(), 2 if side == "left" else 3)


ORIGINAL_HEAD, ORIGINAL_HAND = S.head_pose, S.hand_pose


@pytest.fixture(scope="module")
def frame_table(tmp_path_factory):
    root = tmp_path_factory.mktemp("hemisphere")
    patch = pytest.MonkeyPatch()
    patch.setattr(S, "head_pose", rotating_head)
    patch.setattr(S, "hand_pose", rotating_hand)
    try:
        spec = S.EpisodeSpec("2026-05-01-10-00-00-000000", frames=FRAMES, width=64, height=48, annotations=())
        S.write_sample_episode(root / "release", spec)
    finally:
        patch.undo()
    ws = Workspace(root / "ws")
    assert cli(["ingest", "egoverse", str(root / "release"), "--workspace", str(ws.root), "--no-progress"]) == 0
    row = ws.episodes().to_pylist()[0]
    table = pq.read_table(ws.path(row["frames_path"]))
    return {c: np.array(table.column(c).to_pylist()) for c in table.column_names if c != "episode_id"}


def consecutive_dots(quat: np.ndarray, valid: np.ndarray) -> np.ndarray:
    q = quat[valid]
    return np.einsum("ij,ij->i", q[1:], q[:-1])


def test_the_fixture_crosses_the_hemisphere_with_mixed_stored_signs():
    q = rotating_head(np.arange(FRAMES))[1]
    assert (consecutive_dots(q, np.ones(FRAMES, bool)) < 0).sum() > 20  # what a release may hold
    canonical = sweep(np.arange(FRAMES), 0.2).as_quat(canonical=True)
    assert (consecutive_dots(canonical, np.ones(FRAMES, bool)) < 0).any()  # even qw ≥ 0 flips at 180°


def test_ingest_makes_every_pose_block_continuous_and_keeps_the_rotations(frame_table):
    f = frame_table
    k = np.arange(FRAMES)
    for name, block, expected in (
        ("camera", schemas.CAMERA_SLICE, sweep(k, 0.2)),
        ("left", schemas.LEFT_EE_SLICE, sweep(k, 0.5)),
        ("right", schemas.RIGHT_EE_SLICE, sweep(k, -0.4)),
    ):
        q = slice(block.start + 3, block.stop)
        valid = f["state_mask"][:, block].all(axis=1)
        assert valid.sum() > FRAMES // 2, name
        assert np.all(consecutive_dots(f["state"][:, q], valid) > 0), name
        stored = Rotation.from_quat(f["state"][valid][:, q])
        np.testing.assert_allclose(stored.as_matrix(), expected[np.flatnonzero(valid)].as_matrix(), atol=1e-5)
        action_valid = f["action_mask"][:, block].all(axis=1)
        assert np.all(consecutive_dots(f["action"][:, q], action_valid) > 0), name
        both = valid & action_valid
        # action_t is the pose after state_t: the same hemisphere, so a chunk continues from its state
        assert np.all(np.einsum("ij,ij->i", f["action"][both][:, q], f["state"][both][:, q]) > 0), name
    assert np.all(consecutive_dots(f["camera_pose"][:, 3:7], f["camera_pose_valid"]) > 0)


def test_reanchored_windows_are_continuous_along_the_chunk_and_the_history(frame_table):
    f = frame_table
    w = gather_windows(
        f["state"],
        f["state_mask"],
        f["action"],
        f["action_mask"],
        f["camera_pose"],
        f["camera_pose_valid"],
        SPEC,
        reanchor=True,
    )
    checked = 0
    for block in POSE_BLOCKS:
        q = slice(block.start + 3, block.stop)
        state_valid = w.state_mask[:, block].all(axis=-1)
        chunk_valid = w.action_mask[:, :, block].all(axis=-1)
        for t in np.flatnonzero(state_valid & chunk_valid[:, 0]):
            seq = np.concatenate([w.state[t, None, q], w.action[t, chunk_valid[t]][:, q]])
            assert np.all(np.einsum("ij,ij->i", seq[1:], seq[:-1]) > 0), (block, t)
            checked += 1
    assert checked > 100
    for t in np.flatnonzero(w.anchor_found):
        hv = w.camera_history_valid[t]
        assert np.all(consecutive_dots(w.camera_history[t, :, 3:7], hv) > 0), t
        first = np.argmax(hv)
        np.testing.assert_allclose(w.camera_history[t, first, 3:7], [0, 0, 0, 1], atol=1e-9)  # the anchor: +identity


def test_reanchoring_by_quaternion_product_equals_the_matrix_composition():
    rng = np.random.default_rng(0)
    poses = np.concatenate([rng.normal(size=(64, 3)), Rotation.random(64, random_state=1).as_quat()], axis=1)
    anchor = np.concatenate([rng.normal(size=3), Rotation.random(random_state=2).as_quat()])
    got = reanchor_poses(poses, anchor)
    expected = se3.compose(se3.invert(se3.pose_to_matrix(anchor)), se3.pose_to_matrix(poses))
    np.testing.assert_allclose(se3.pose_to_matrix(got), expected, atol=1e-12)
    negate_q = np.r_[1, 1, 1, -1, -1, -1, -1]
    # Signs follow the inputs: a⁻¹ ⊗ (−p) = (−a)⁻¹ ⊗ p = −(a⁻¹ ⊗ p), so a continuous sequence stays so.
    np.testing.assert_allclose(reanchor_poses(poses * negate_q, anchor)[:, 3:], -got[:, 3:], atol=1e-12)
    np.testing.assert_allclose(reanchor_poses(poses, anchor * negate_q)[:, 3:], -got[:, 3:], atol=1e-12)


def test_continuous_sequences_start_from_the_reference_and_skip_invalid_entries():
    q = sweep(np.arange(FRAMES), 0.1).as_quat()[None].repeat(3, axis=0)
    q = q * np.where(np.random.default_rng(4).random(q.shape[:2]) < 0.5, -1.0, 1.0)[..., None]
    valid = np.ones(q.shape[:2], bool)
    valid[1, 40:60] = False
    reference = -sweep(np.array([0]), 0.1).as_quat().repeat(3, axis=0)
    out = se3.continuous_sequences(q, valid, reference, np.array([True, True, False]))
    for s in range(3):
        assert np.all(consecutive_dots(out[s], valid[s]) > 0)
        np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", out[s], q[s])), 1.0, atol=1e-12)  # same rotations
    assert out[0, 0] @ reference[0] > 0 and out[1, 0] @ reference[1] > 0
    np.testing.assert_array_equal(out[1, 40:60], q[1, 40:60])  # invalid entries untouched


def test_infer_output_is_continuous_from_the_state_and_grippers_stay_within_0_1():
    from trainer.infer import to_source_frame
    from transforms.normalize import normalize

    k = 20
    rot = sweep(np.arange(FRAMES), 0.3)
    action = np.zeros((k, schemas.STATE_DIM))
    for block in POSE_BLOCKS:
        action[:, block.start + 3 : block.stop] = random_signs(rot[60 : 60 + k].as_quat(), block.start)
    action[:, [schemas.LEFT_GRIPPER, schemas.RIGHT_GRIPPER]] = np.linspace(-0.3, 1.2, k)[:, None]
    state = np.zeros(schemas.STATE_DIM)
    for block in POSE_BLOCKS:
        state[block.start + 3 : block.stop] = -rot[59].as_quat()
    stats = {
        "q01": [-1.0] * schemas.STATE_DIM,
        "q99": [1.0] * schemas.STATE_DIM,
        "mean": [0.0] * schemas.STATE_DIM,
        "std": [1.0] * schemas.STATE_DIM,
        "count": [100] * schemas.STATE_DIM,
    }
    chunk = normalize(action, np.ones_like(action, bool), stats, "quantile")
    out = to_source_frame(chunk, stats, "quantile", None, state=state, state_mask=np.ones(schemas.STATE_DIM, bool))
    for block in POSE_BLOCKS:
        q = slice(block.start + 3, block.stop)
        seq = np.concatenate([state[None, q], out[:, q]])
        assert np.all(np.einsum("ij,ij->i", seq[1:], seq[:-1]) > 0)
        np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", out[:, q], action[:, q])), 1.0, atol=1e-9)
    grippers = out[:, [schemas.LEFT_GRIPPER, schemas.RIGHT_GRIPPER]]
    assert grippers.min() == 0.0 and grippers.max() == 1.0


def test_continuous_sequences_equal_the_entry_by_entry_rule():
    rng = np.random.default_rng(7)
    q = Rotation.random(40 * 12, random_state=8).as_quat().reshape(40, 12, 4)
    valid = rng.random((40, 12)) > 0.3
    reference, reference_valid = Rotation.random(40, random_state=9).as_quat(), rng.random(40) > 0.5
    expected = q.copy()
    for s in range(40):  # the rule as written in ARCHITECTURE §2, one entry at a time
        last = reference[s] if reference_valid[s] else None
        for k in np.flatnonzero(valid[s]):
            if last is not None and expected[s, k] @ last < 0:
                expected[s, k] *= -1
            last = expected[s, k]
    np.testing.assert_array_equal(se3.continuous_sequences(q, valid, reference, reference_valid), expected)
