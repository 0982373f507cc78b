import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ingest.amp.kinematics import piper
from tests.unit.dh import dh_flange


@pytest.mark.parametrize("variant", ["piper-2026", "piper-2025"])
def test_urdf_fk_matches_sdk_dh_table(variant):
    kin = piper(variant)
    rng = np.random.default_rng(7)
    q = rng.uniform(kin.lower, kin.upper, size=(300, 6))
    ours = kin.flange_poses(q)
    ref = dh_flange(q, variant)
    pos_err = np.linalg.norm(ours[:, :3, 3] - ref[:, :3, 3], axis=1)
    rot_err = Rotation.from_matrix(np.swapaxes(ours[:, :3, :3], 1, 2) @ ref[:, :3, :3]).magnitude()
    assert pos_err.max() < 1e-3  # 1 mm
    assert np.rad2deg(rot_err.max()) < 0.1


def test_variants_differ_by_about_a_centimetre():
    q = np.random.default_rng(1).uniform(piper("piper-2026").lower, piper("piper-2026").upper, (50, 6))
    a = piper("piper-2026").flange_poses(q)[:, :3, 3]
    b = piper("piper-2025").flange_poses(q)[:, :3, 3]
    assert 0.005 < np.linalg.norm(a - b, axis=1).mean() < 0.02


def test_home_pose_matches_published_value():
    T = piper("piper-2026").flange_poses(np.zeros((1, 6)))[0]
    np.testing.assert_allclose(T[:3, 3], [0.05614, 0.0, 0.21318], atol=2e-5)
    np.testing.assert_allclose(Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=True), [0, 85, 0], atol=1e-3)


def test_fk_on_threads_side_by_side_equals_fk_alone():
    """Episodes may run on threads of one process (`episodes_in_flight`): FK keeps no shared state."""
    from concurrent.futures import ThreadPoolExecutor

    kin = piper("piper-2026")
    rng = np.random.default_rng(3)
    qs = [rng.uniform(kin.lower, kin.upper, (400, 6)) for _ in range(6)]
    alone = [kin.flange_poses(q) for q in qs]
    with ThreadPoolExecutor(6) as pool:
        together = list(pool.map(kin.flange_poses, qs))
    for a, b in zip(alone, together, strict=True):
        np.testing.assert_array_equal(a, b)
