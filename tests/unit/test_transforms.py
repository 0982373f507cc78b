import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from transforms import se3, sync


def random_poses(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.normal(size=(n, 3)), Rotation.random(n, random_state=seed).as_quat()], axis=1)


def test_pose_matrix_round_trip_and_inverse():
    poses = random_poses(50)
    T = se3.pose_to_matrix(poses)
    np.testing.assert_allclose(T[:, :3, :3], Rotation.from_quat(poses[:, 3:]).as_matrix(), atol=1e-12)
    back = se3.matrix_to_pose(T)
    same = np.abs(np.einsum("ij,ij->i", back[:, 3:], poses[:, 3:]))
    np.testing.assert_allclose(same, 1.0, atol=1e-12)
    np.testing.assert_allclose(se3.compose(T, se3.invert(T)), np.tile(np.eye(4), (50, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(se3.invert(T), np.linalg.inv(T), atol=1e-12)


def test_compose_applies_right_to_left_on_points():
    a, b = se3.pose_to_matrix(random_poses(2, 3))
    p = np.array([0.3, -0.2, 0.9, 1.0])
    np.testing.assert_allclose(se3.compose(a, b) @ p, a @ (b @ p))


def test_quaternion_sign_continuity_keeps_rotations():
    q = Rotation.from_rotvec(np.linspace(0, 1, 100)[:, None] * [0, 0, 6.0]).as_quat()
    flipped = q * np.where(np.random.default_rng(2).random(100) < 0.5, -1, 1)[:, None]
    fixed = se3.continuous_quaternions(flipped)
    assert np.all(np.einsum("ij,ij->i", fixed[1:], fixed[:-1]) >= 0)
    np.testing.assert_allclose(Rotation.from_quat(fixed).as_matrix(), Rotation.from_quat(q).as_matrix(), atol=1e-12)


def test_zero_quaternion_raises():
    with pytest.raises(se3.QuaternionError):
        se3.pose_to_matrix([0, 0, 0, 0, 0, 0, 0])


def test_grid_is_exact_at_30_hz():
    offsets = sync.grid_offsets(301, 30)
    assert offsets[30] == 1_000_000_000 and offsets[300] == 10_000_000_000
    assert offsets[1] == 33_333_333 and offsets[2] == 66_666_667
    grid = sync.make_grid(5_000, 5_000 + 2_000_000_000, 30)
    assert len(grid) == 61 and grid[0] == 5_000


def test_nearest_frames_flags_dropped_ticks():
    period = 33_333_333
    src = np.array([0, period, 3 * period, 4 * period])  # frame 2 dropped
    grid = np.arange(5) * period
    m = sync.nearest_frames(src, grid, tolerance_ns=20_000_000)
    assert m.index.tolist()[:2] == [0, 1] and m.index[3] == 2 and m.index[4] == 3
    assert m.dropped.tolist() == [False, False, True, False, False]
    assert m.error_ns[2] == period


def test_interpolation_is_exact_for_linear_signals():
    rng = np.random.default_rng(4)
    src = np.cumsum(rng.integers(4_000_000, 6_000_000, 400))
    values = np.stack([src * 1e-9 * 2.0 + 1.0, -src * 1e-9], axis=1)
    grid = np.linspace(src[0], src[-1], 97).astype(np.int64)
    out = sync.interpolate(src, values, grid)
    np.testing.assert_allclose(out[:, 0], grid * 1e-9 * 2.0 + 1.0, atol=1e-9)
    np.testing.assert_allclose(out[:, 1], -grid * 1e-9, atol=1e-9)


@pytest.mark.parametrize("stamps, word", [([1, 2, 2, 3], "duplicated"), ([1, 3, 2, 4], "non-monotonic")])
def test_bad_stamps_raise(stamps, word):
    with pytest.raises(sync.TimeSyncError, match=word):
        sync.check_monotonic(stamps, "/topic")


def test_missing_frames_counted_from_gaps():
    period = 1e9 / 30
    src = (np.array([0, 1, 2, 4, 5, 8]) * period).astype(np.int64)
    assert sync.count_missing_frames(src, 30) == 3
