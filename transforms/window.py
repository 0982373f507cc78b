"""Training windows (ARCHITECTURE.md §4) and re-anchoring, vectorised over many windows at once.

A sample at frame t uses the front-camera history t + history_offsets (default −48, −32, −16, 0) and
the action chunk a_t … a_{t+K−1} (K = 50). Positions outside the episode are padding (invalid). The
anchor is the earliest history frame that is inside the episode and has a valid camera pose.
Re-anchoring (human sources only) re-expresses every pose of the window — camera history, state and
action chunk — in the anchor camera frame: T_anchor_X = T_W_anchor⁻¹ · T_W_X. Robot windows stay in
their fixed robot frames. The same functions serve export (statistics) and the trainer (per sample).
"""

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

import schemas
from transforms import se3

POSE_BLOCKS = (schemas.LEFT_EE_SLICE, schemas.RIGHT_EE_SLICE, schemas.CAMERA_SLICE)


@dataclass(frozen=True)
class WindowSpec:
    history_offsets: tuple[int, ...] = (-48, -32, -16, 0)
    chunk_length: int = 50

    @classmethod
    def with_spacing(cls, frames: int = 4, spacing: int = 16, chunk_length: int = 50) -> "WindowSpec":
        return cls(tuple(-spacing * i for i in range(frames - 1, -1, -1)), chunk_length)


@dataclass
class WindowIndex:
    """Indices of every window of one episode; `*_valid` is False on padding (outside the episode)."""

    history: NDArray[np.int64]  # [T, H] frame indices, clipped into the episode
    history_valid: NDArray[np.bool_]  # [T, H]
    chunk: NDArray[np.int64]  # [T, K]
    chunk_valid: NDArray[np.bool_]  # [T, K]
    anchor: NDArray[np.int64]  # [T] frame index of the anchor (clipped; meaningless where not found)
    anchor_found: NDArray[np.bool_]  # [T]


def window_index(
    n: int, spec: WindowSpec, camera_valid: ArrayLike | None = None, starts: ArrayLike | None = None
) -> WindowIndex:
    """Windows at frames `starts` (default: every frame) of an n-frame episode."""
    t = np.arange(n) if starts is None else np.asarray(starts, dtype=np.int64)
    offsets = np.asarray(spec.history_offsets, dtype=np.int64)
    hist = t[:, None] + offsets[None, :]
    hist_valid = (hist >= 0) & (hist < n)
    chunk = t[:, None] + np.arange(spec.chunk_length)[None, :]
    chunk_valid = chunk < n
    hist_c, chunk_c = np.clip(hist, 0, n - 1), np.clip(chunk, 0, n - 1)
    cam = np.ones(n, dtype=bool) if camera_valid is None else np.asarray(camera_valid, dtype=bool)
    first, found = earliest_usable(hist_valid & cam[hist_c])
    anchor = hist_c[np.arange(len(t)), first]
    return WindowIndex(hist_c, hist_valid, chunk_c, chunk_valid, anchor, found)


def earliest_usable(usable: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """The anchor rule on `[..., H]` flags (inside the episode and camera pose valid): the position of
    the earliest usable history entry (0 where there is none) and whether there is one."""
    flags = np.asarray(usable, dtype=bool)
    # (for [H] flags numpy gives a scalar of each, which indexes and tests the same)
    return np.argmax(flags, axis=-1), np.any(flags, axis=-1)


def reanchor_poses(poses: ArrayLike, anchor_pose: ArrayLike) -> NDArray[np.float64]:
    """`[..., 7]` world poses → poses in the anchor frame; `anchor_pose` broadcasts (`[..., 7]`).

    By quaternion product (T_anchor⁻¹ · T): a sign-continuous world sequence stays continuous in the
    anchor frame, and the anchor itself becomes the identity with qw = +1 whatever its stored sign."""
    return se3.compose_poses(se3.invert_poses(anchor_pose), poses)


def reanchor_vectors(vectors: ArrayLike, masks: ArrayLike, anchor_pose: ArrayLike) -> NDArray[np.float64]:
    """Re-express the three pose blocks of 23-D vectors `[..., 23]` in the anchor frame.

    `anchor_pose` is `[..., 7]` broadcastable against the vectors' leading axes. Masked blocks are
    left as they are (zeros by contract); grippers are not poses and are unchanged.
    """
    v = np.array(vectors, dtype=np.float64, copy=True)
    m = np.asarray(masks, dtype=bool)
    anchor = np.broadcast_to(np.asarray(anchor_pose, dtype=np.float64), (*v.shape[:-1], 7))
    for block in POSE_BLOCKS:
        valid = m[..., block].all(axis=-1)
        if valid.any():
            sub = v[..., block]  # a view: assigning into it writes into v
            sub[valid] = reanchor_poses(sub[valid], anchor[valid])
    return v


@dataclass
class Windows:
    """The arrays of many windows of one episode (what a trainer's sample holds)."""

    camera_history: NDArray[np.float64]  # [T, H, 9] camera pose (7) + fov (2)
    camera_history_valid: NDArray[np.bool_]  # [T, H] inside the episode and camera pose valid
    state: NDArray[np.float64]  # [T, 23]
    state_mask: NDArray[np.bool_]  # [T, 23]
    action: NDArray[np.float64]  # [T, K, 23]
    action_mask: NDArray[np.bool_]  # [T, K, 23] False on padding too
    anchor_found: NDArray[np.bool_]  # [T]


def gather_windows(
    state: ArrayLike,
    state_mask: ArrayLike,
    action: ArrayLike,
    action_mask: ArrayLike,
    camera_pose: ArrayLike,
    camera_pose_valid: ArrayLike,
    spec: WindowSpec,
    *,
    reanchor: bool,
    starts: ArrayLike | None = None,
) -> Windows:
    """Windows of one episode; with `reanchor` (human sources) every pose is in the anchor camera frame.

    A human window without any usable anchor keeps no pose supervision (its pose masks are cleared),
    because its poses could only be expressed in an arbitrary world frame.
    """
    state, action = np.asarray(state, np.float64), np.asarray(action, np.float64)
    state_mask, action_mask = np.asarray(state_mask, bool), np.asarray(action_mask, bool)
    camera_pose, camera_valid = np.asarray(camera_pose, np.float64), np.asarray(camera_pose_valid, bool)
    n = len(state)
    idx = window_index(n, spec, camera_valid, starts)
    t = np.arange(n) if starts is None else np.asarray(starts, dtype=np.int64)
    windows = Windows(
        camera_history=camera_pose[idx.history],
        camera_history_valid=idx.history_valid & camera_valid[idx.history],
        state=state[t],
        state_mask=state_mask[t],
        action=action[idx.chunk],
        action_mask=action_mask[idx.chunk] & idx.chunk_valid[:, :, None],
        anchor_found=idx.anchor_found,
    )
    # Robot windows are continuous already: ingest makes each pose block continuous along the episode
    # and puts action_t in state_t's hemisphere (so export may weight frame statistics by chunk count).
    return reanchor_windows(windows) if reanchor else _zero_masked(windows)


def reanchor_windows(windows: Windows) -> Windows:
    """Windows already gathered (by `gather_windows`, or read with LeRobot `delta_timestamps`) with
    every pose re-expressed in their anchor camera frame; the input arrays are not changed.

    `camera_history_valid` must be False outside the episode and where the camera pose is invalid: the
    anchor is its earliest True entry (`earliest_usable`), and `anchor_found` is recomputed from it. A
    window without an anchor loses its pose supervision (see `gather_windows`).
    """
    hist = np.array(windows.camera_history, dtype=np.float64, copy=True)
    hist_valid = np.array(windows.camera_history_valid, dtype=bool, copy=True)
    s, sm = np.array(windows.state, dtype=np.float64, copy=True), np.array(windows.state_mask, dtype=bool, copy=True)
    a, am = np.array(windows.action, dtype=np.float64, copy=True), np.array(windows.action_mask, dtype=bool, copy=True)
    first, ok = earliest_usable(hist_valid)
    anchor = hist[np.arange(len(hist)), first, :7]
    sm[~ok] &= ~_pose_dims()
    am[~ok] &= ~_pose_dims()
    hist_valid[~ok] = False
    if ok.any():
        s[ok] = reanchor_vectors(s[ok], sm[ok], anchor[ok])
        a[ok] = reanchor_vectors(a[ok], am[ok], anchor[ok][:, None, :])
        hv = hist_valid[ok]
        h = hist[ok]  # a copy (boolean index): written back below
        anchors = np.broadcast_to(anchor[ok][:, None, :], (*h.shape[:2], 7))
        h[..., :7][hv] = reanchor_poses(h[..., :7][hv], anchors[hv])
        hist[ok] = h
    return continuous_windows(_zero_masked(Windows(hist, hist_valid, s, sm, a, am, ok)))


def continuous_windows(windows: Windows) -> Windows:
    """The contract's sign rule inside each window (q and −q are one rotation, but a flow target or a
    statistic that mixes both is wrong): each pose block's action chunk continues from the state's
    quaternion (q_state · q_a0 ≥ 0, then q_ak · q_ak+1 ≥ 0 over valid entries), and the camera
    history is continuous along its slots. Masked entries are left as they are (zeros)."""
    a = np.array(windows.action, dtype=np.float64, copy=True)
    hist = np.array(windows.camera_history, dtype=np.float64, copy=True)
    for block in POSE_BLOCKS:
        q = slice(block.start + 3, block.stop)
        state_valid = windows.state_mask[:, block].all(axis=-1)
        chunk_valid = windows.action_mask[:, :, block].all(axis=-1)
        a[:, :, q] = se3.continuous_sequences(a[:, :, q], chunk_valid, windows.state[:, q], state_valid)
    hist[:, :, 3:7] = se3.continuous_sequences(hist[:, :, 3:7], windows.camera_history_valid)
    return Windows(
        hist,
        windows.camera_history_valid,
        windows.state,
        windows.state_mask,
        a,
        windows.action_mask,
        windows.anchor_found,
    )


def _zero_masked(w: Windows) -> Windows:
    """Masked values are zeros by contract (fresh float64 copies, so callers' arrays stay as they are)."""
    hist = np.array(w.camera_history, dtype=np.float64, copy=True)
    s, a = np.array(w.state, dtype=np.float64, copy=True), np.array(w.action, dtype=np.float64, copy=True)
    hist[~w.camera_history_valid] = 0.0
    s[~w.state_mask] = 0.0
    a[~w.action_mask] = 0.0
    return Windows(hist, w.camera_history_valid, s, w.state_mask, a, w.action_mask, w.anchor_found)


def _pose_dims() -> NDArray[np.bool_]:
    dims = np.zeros(schemas.STATE_DIM, dtype=bool)
    for block in POSE_BLOCKS:
        dims[block] = True
    return dims


def chunk_weights(n: int, spec: WindowSpec, starts: ArrayLike | None = None) -> NDArray[np.int64]:
    """How many windows' action chunks hold frame j (padding excluded), for windows at `starts`.

    Windows that are not re-anchored (robot sources) only repeat frames, so their statistics are the
    frames' statistics with these weights (state: weight 1 per start) — exact, without the K× copy.
    """
    t = np.arange(n) if starts is None else np.asarray(starts, dtype=np.int64)
    starts_up_to = np.cumsum(np.bincount(t, minlength=n)[:n])  # starts ≤ j
    j = np.arange(n)
    before = j - spec.chunk_length  # starts ≤ j − K cannot reach frame j
    weights: NDArray[np.int64] = starts_up_to - np.where(before >= 0, starts_up_to[np.clip(before, 0, None)], 0)
    return weights
