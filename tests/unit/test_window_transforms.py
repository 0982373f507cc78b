"""Training-window transforms: indexing, anchor choice, re-anchoring, statistics, normalization, balance."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import schemas
from transforms import se3
from transforms.balance import BalancedSampler, mixture_weights
from transforms.normalize import normalize, unnormalize
from transforms.sketch import RANK_ERROR, StreamingStats, quantiles_within_bound
from transforms.window import WindowSpec, gather_windows, reanchor_poses, window_index

SPEC = WindowSpec()


def random_poses(rng, n):
    return np.concatenate(
        [rng.normal(size=(n, 3)), Rotation.random(n, random_state=rng.integers(1 << 30)).as_quat()], axis=1
    )


def test_window_index_pads_outside_the_episode_and_anchors_on_the_earliest_valid_history_frame():
    n = 100
    cam = np.ones(n, dtype=bool)
    cam[50:60] = False
    idx = window_index(n, SPEC, cam, starts=[20, 40, 70, 75, 99])
    # t=20: t-48 and t-32 are before the episode → padding; the anchor is the next valid one, t-16 = 4.
    assert idx.history_valid[0].tolist() == [False, False, True, True] and idx.anchor[0] == 4
    assert idx.anchor[1] == 8  # t=40: history 8, 24, 40 inside → earliest
    assert idx.anchor[2] == 22  # t=70: 22 inside and camera valid
    assert idx.anchor[3] == 27  # t=75: 27 valid (59 is not, but it is later anyway)
    assert idx.chunk_valid[4].sum() == 1 and idx.chunk[4, -1] == 99  # last frame: chunk padded
    none = window_index(10, SPEC, np.zeros(10, dtype=bool), starts=[5])
    assert not none.anchor_found[0]


def test_reanchoring_gives_identity_at_the_anchor_and_known_relative_poses_elsewhere():
    rng = np.random.default_rng(0)
    n = 120
    anchor_world = random_poses(rng, 1)[0]
    relative = random_poses(rng, n)  # what every pose is, seen from the anchor
    relative[40, :] = [0, 0, 0, 0, 0, 0, 1]  # the anchor camera itself
    T_W_anchor = se3.pose_to_matrix(anchor_world)
    world = se3.matrix_to_pose(T_W_anchor @ se3.pose_to_matrix(relative))
    state = np.zeros((n, 23))
    mask = np.zeros((n, 23), dtype=bool)
    for block in (schemas.LEFT_EE_SLICE, schemas.RIGHT_EE_SLICE, schemas.CAMERA_SLICE):
        state[:, block] = world
        mask[:, block] = True
    camera = np.concatenate([world, np.full((n, 2), 0.9)], axis=1)
    cam_valid = np.ones(n, dtype=bool)
    cam_valid[:40] = False  # so that frame 40 is the earliest valid history frame of window t=88
    w = gather_windows(state, mask, state, mask, camera, cam_valid, SPEC, reanchor=True, starts=[88])
    # History 40, 56, 72, 88: the first is the anchor → identity.
    np.testing.assert_allclose(w.camera_history[0, 0, :7], [0, 0, 0, 0, 0, 0, 1], atol=1e-9)
    for h, frame in enumerate((40, 56, 72, 88)):
        assert np.allclose(w.camera_history[0, h, :3], relative[frame, :3])
        assert abs(abs(np.dot(w.camera_history[0, h, 3:7], relative[frame, 3:])) - 1) < 1e-9
    np.testing.assert_allclose(w.state[0, :3], relative[88, :3], atol=1e-9)
    for k in (0, 17, 31):  # chunk 88..119 valid, the rest padding
        np.testing.assert_allclose(w.action[0, k, 7:10], relative[88 + k, :3], atol=1e-9)
    assert w.action_mask[0, 31, :21].all() and not w.action_mask[0, 32:].any()
    np.testing.assert_allclose(w.camera_history[0, :, 7:], 0.9)  # fov is not a pose
    # Robot windows are untouched.
    r = gather_windows(state, mask, state, mask, camera, cam_valid, SPEC, reanchor=False, starts=[88])
    np.testing.assert_allclose(r.state[0], state[88])


def test_reanchor_poses_matches_matrix_algebra():
    rng = np.random.default_rng(3)
    a, x = random_poses(rng, 5), random_poses(rng, 5)
    got = se3.pose_to_matrix(reanchor_poses(x, a))
    want = np.linalg.inv(se3.pose_to_matrix(a)) @ se3.pose_to_matrix(x)
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_statistics_over_windows_equal_brute_force_and_skip_masked_values():
    rng = np.random.default_rng(1)
    episodes = []
    for n in (60, 85):
        v = rng.normal(size=(n, 23)) * np.arange(1, 24)
        m = rng.random((n, 23)) > 0.2
        m[:, 21:] = False  # a dimension this source lacks
        v[~m] = 1e6  # placeholder garbage must not leak into any statistic
        episodes.append((v, m))
    acc, parts = StreamingStats(23), []
    for v, m in episodes:
        part = StreamingStats(23)
        w = gather_windows(v, m, v, m, np.zeros((len(v), 9)), np.ones(len(v), bool), SPEC, reanchor=False)
        part.add(w.action, w.action_mask)
        parts.append((w.action, w.action_mask))
        acc.merge(part)
    stats = acc.result()
    values = np.concatenate([a.reshape(-1, 23) for a, _ in parts])
    masks = np.concatenate([m.reshape(-1, 23) for _, m in parts])
    for d in (0, 5, 20):
        col = values[masks[:, d], d]
        assert stats["count"][d] == len(col)
        assert stats["mean"][d] == pytest.approx(col.mean()) and stats["std"][d] == pytest.approx(col.std())
        assert stats["max"][d] < 1e5
    assert quantiles_within_bound(values, stats, RANK_ERROR, masks) == []  # sketched: within the stated bound
    assert stats["count"][21] == 0 and stats["mean"][21] == 0.0


def test_normalization_round_trips_and_keeps_masked_values_at_zero():
    rng = np.random.default_rng(2)
    v = rng.normal(3, 2, size=(500, 23))
    m = np.ones_like(v, dtype=bool)
    m[:10, 4] = False
    acc = StreamingStats(23)
    acc.add(v, m)
    stats = acc.result()
    for mode in ("quantile", "mean_std"):
        z = normalize(v, m, stats, mode)
        assert np.all(z[:10, 4] == 0)
        np.testing.assert_allclose(unnormalize(z, stats, mode)[m], v[m], atol=1e-9)
    z = normalize(v, m, stats, "quantile")
    col = v[m[:, 0], 0]
    assert normalize(np.full((1, 23), np.quantile(col, 0.01)), np.ones((1, 23), bool), stats)[0, 0] == pytest.approx(-1)


def test_balanced_sampler_draws_human_and_robot_one_to_one_whatever_their_sizes():
    shards = [
        {"name": "egoverse-0000", "group": "human", "frames": 90_000},
        {"name": "amp-0000", "group": "robot", "frames": 3_000},
        {"name": "agibot-0000", "group": "robot", "frames": 27_000},
    ]
    w = mixture_weights(shards)
    np.testing.assert_allclose(w, [0.5, 0.05, 0.45])
    shard, frame = BalancedSampler(shards, seed=7).draw(10_000)
    human = np.mean(shard == 0)
    assert abs(human - 0.5) <= 0.03 * 0.5
    assert abs(np.mean(shard == 1) / np.mean(shard >= 1) - 0.1) < 0.02  # within robots: by frames
    assert np.all(frame < np.array([s["frames"] for s in shards])[shard])
    again = BalancedSampler(shards, seed=7).draw(10_000)
    assert np.array_equal(again[0], shard) and np.array_equal(again[1], frame)
    custom = mixture_weights([{**shards[0]}, {**shards[1], "source_weight": 1}, {**shards[2], "source_weight": 1}])
    np.testing.assert_allclose(custom, [0.5, 0.25, 0.25])


def test_robot_window_statistics_are_frame_statistics_weighted_by_chunk_membership():
    from transforms.window import chunk_weights

    rng = np.random.default_rng(5)
    n, spec = 137, WindowSpec()
    state, action = rng.normal(size=(n, 23)), rng.normal(size=(n, 23))
    state_mask, action_mask = rng.random((n, 23)) > 0.1, rng.random((n, 23)) > 0.3
    cam, cam_valid = np.tile([0, 0, 0, 0, 0, 0, 1, 1, 1], (n, 1)).astype(float), np.ones(n, bool)
    for starts in (None, np.arange(0, n, 4)):
        w = gather_windows(state, state_mask, action, action_mask, cam, cam_valid, spec, reanchor=False, starts=starts)
        brute = StreamingStats(23)
        brute.add(w.action, w.action_mask)
        weighted = StreamingStats(23)
        weighted.add(action, action_mask, chunk_weights(n, spec, starts))
        want, got = brute.result(), weighted.result()
        for key in ("min", "max", "mean", "std", "count"):
            np.testing.assert_allclose(got[key], want[key], rtol=1e-12, atol=1e-12, err_msg=key)
        brute_values = w.action.reshape(-1, 23)
        assert quantiles_within_bound(brute_values, got, RANK_ERROR, w.action_mask.reshape(-1, 23)) == []
