"""SE(3) on batches: homogeneous 4×4 matrices and `[x, y, z, qx, qy, qz, qw]` pose vectors.

Quaternions are xyzw (scipy order) everywhere in activescale. All functions broadcast over leading
axes, so a whole episode is one call.
"""

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


class QuaternionError(ValueError):
    """A quaternion that is zero, non-finite or not of unit norm."""


def _rotation() -> Any:  # scipy ships no type information: its Rotation class is Any to mypy
    """scipy's `Rotation`, imported on first use: `scipy.spatial` is a third of the command line's
    start-up, and every source's settings module imports this one without rotating anything."""
    from scipy.spatial.transform import Rotation

    return Rotation


def pose_to_matrix(pose: ArrayLike) -> NDArray[np.float64]:
    """`[..., 7]` xyz+xyzw → `[..., 4, 4]`. The quaternion is normalised; zero quaternions raise."""
    pose = np.asarray(pose, dtype=np.float64)
    lead = pose.shape[:-1]
    flat = pose.reshape(-1, 7)
    norms = np.linalg.norm(flat[:, 3:], axis=1)
    if not np.all(np.isfinite(flat)) or np.any(norms < 1e-9):
        raise QuaternionError("pose contains a zero or non-finite quaternion")
    out = np.zeros((flat.shape[0], 4, 4))
    out[:, :3, :3] = _rotation().from_quat(flat[:, 3:]).as_matrix()
    out[:, :3, 3] = flat[:, :3]
    out[:, 3, 3] = 1.0
    return out.reshape(*lead, 4, 4)


def matrix_to_pose(matrix: ArrayLike) -> NDArray[np.float64]:
    """`[..., 4, 4]` → `[..., 7]` xyz+xyzw (unit quaternion, sign as scipy returns it).

    A matrix has no quaternion sign, so scipy's choice can flip between neighbouring frames: a pose
    *sequence* built from matrices goes through `continuous_poses` (or is composed with `compose_poses`,
    which keeps the signs of its inputs)."""
    matrix = np.asarray(matrix, dtype=np.float64)
    lead = matrix.shape[:-2]
    flat = matrix.reshape(-1, 4, 4)
    out = np.empty((flat.shape[0], 7))
    out[:, :3] = flat[:, :3, 3]
    out[:, 3:] = _rotation().from_matrix(flat[:, :3, :3]).as_quat()
    return out.reshape(*lead, 7)


def invert(matrix: ArrayLike) -> NDArray[np.float64]:
    """Inverse of rigid transforms `[..., 4, 4]` (uses Rᵀ, not a general inverse)."""
    matrix = np.asarray(matrix, dtype=np.float64)
    rot_t = np.swapaxes(matrix[..., :3, :3], -1, -2)
    out = np.zeros_like(matrix)
    out[..., :3, :3] = rot_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rot_t, matrix[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def compose(*matrices: ArrayLike) -> NDArray[np.float64]:
    """`T_a_b · T_b_c · …` with broadcasting over leading axes."""
    out = np.asarray(matrices[0], dtype=np.float64)
    for m in matrices[1:]:
        out = np.matmul(out, np.asarray(m, dtype=np.float64))
    return out


def translation(xyz: ArrayLike) -> NDArray[np.float64]:
    """Pure translations `[..., 3]` → `[..., 4, 4]`."""
    xyz = np.asarray(xyz, dtype=np.float64)
    out = np.zeros((*xyz.shape[:-1], 4, 4))
    out[..., :3, :3] = np.eye(3)
    out[..., :3, 3] = xyz
    out[..., 3, 3] = 1.0
    return out


def continuous_quaternions(quat: ArrayLike) -> NDArray[np.float64]:
    """Flip signs along axis 0 so that q_t · q_{t-1} ≥ 0 (q and -q are the same rotation)."""
    q = np.array(quat, dtype=np.float64, copy=True)
    if len(q) < 2:
        return q
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    signs = np.concatenate([[1.0], np.where(dots < 0, -1.0, 1.0)])
    continuous: NDArray[np.float64] = q * np.cumprod(signs)[:, None]
    return continuous


def compose_poses(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """`T_a · T_b` for `[..., 7]` xyz+xyzw poses (broadcasting), by quaternion product: the result's
    sign follows its inputs' (q_a ⊗ q_b), so composing a sign-continuous sequence with one fixed pose
    keeps it continuous, which going through matrices does not."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    lead = a.shape[:-1]
    fa, fb = a.reshape(-1, 7), b.reshape(-1, 7)
    ra, rb = _rotation().from_quat(fa[:, 3:]), _rotation().from_quat(fb[:, 3:])
    out = np.empty_like(fa)
    out[:, :3] = fa[:, :3] + ra.apply(fb[:, :3])
    out[:, 3:] = (ra * rb).as_quat()
    return out.reshape(*lead, 7)


def invert_poses(pose: ArrayLike) -> NDArray[np.float64]:
    """`T⁻¹` of `[..., 7]` poses: the conjugate quaternion (sign kept) and −Rᵀ·t."""
    p = np.asarray(pose, dtype=np.float64)
    flat = p.reshape(-1, 7)
    inv = _rotation().from_quat(flat[:, 3:]).inv()
    out = np.empty_like(flat)
    out[:, 3:] = inv.as_quat()
    out[:, :3] = -inv.apply(flat[:, :3])
    return out.reshape(p.shape)


def continuous_sequences(
    quat: ArrayLike,
    valid: ArrayLike,
    reference: ArrayLike | None = None,
    reference_valid: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """`[T, L, 4]` quaternion sequences (T of them, L long) with signs flipped along axis 1 so that
    every valid entry has a non-negative dot with the previous valid one of its sequence; the first
    valid one is compared with `reference` `[T, 4]` where `reference_valid` says it exists (an action
    chunk continues from its state). Invalid entries are left as they are."""
    q = np.array(quat, dtype=np.float64, copy=True)
    valid = np.asarray(valid, dtype=bool)
    t, length = q.shape[:2]
    if length == 0:
        return q
    # Each valid entry's predecessor: the previous valid entry of its sequence (−1: the reference).
    positions = np.where(valid, np.arange(length), -1)
    previous = np.concatenate([np.full((t, 1), -1), np.maximum.accumulate(positions, axis=1)[:, :-1]], axis=1)
    rows = np.arange(t)[:, None]
    before = q[rows, np.maximum(previous, 0)]
    has_before = previous >= 0
    if reference is not None:
        before = np.where(has_before[..., None], before, np.asarray(reference, dtype=np.float64)[:, None, :])
        has_before |= np.asarray(reference_valid, dtype=bool)[:, None]
    # q_k · q_prev < 0 flips q_k relative to its predecessor; the signs compose along the chain of
    # valid entries, so the final sign of each is a cumulative product (invalid entries contribute +1).
    step = np.where(valid & has_before & (np.einsum("tki,tki->tk", q, before) < 0), -1.0, 1.0)
    flipped: NDArray[np.float64] = q * np.where(valid, np.cumprod(step, axis=1), 1.0)[..., None]
    return flipped


def continuous_poses(pose: ArrayLike) -> NDArray[np.float64]:
    """`[N, 7]` poses with their quaternion part made sign-continuous along the episode."""
    p = np.array(pose, dtype=np.float64, copy=True)
    p[:, 3:] = continuous_quaternions(p[:, 3:])
    return p


def check_unit_quaternions(quat: ArrayLike, tolerance: float = 1e-3) -> NDArray[np.bool_]:
    """Boolean per row: finite and |‖q‖ − 1| ≤ tolerance."""
    q = np.asarray(quat, dtype=np.float64)
    norms = np.linalg.norm(q, axis=-1)
    unit: NDArray[np.bool_] = np.isfinite(norms) & (np.abs(norms - 1.0) <= tolerance)
    return unit


def rotation_angle_between(q_a: ArrayLike, q_b: ArrayLike) -> NDArray[np.float64]:
    """Geodesic angle (rad) between rotations given as xyzw quaternion batches."""
    qa = np.asarray(q_a, dtype=np.float64)
    qb = np.asarray(q_b, dtype=np.float64)
    dots = np.abs(np.einsum("...i,...i->...", qa, qb)) / (np.linalg.norm(qa, axis=-1) * np.linalg.norm(qb, axis=-1))
    angle: NDArray[np.float64] = 2.0 * np.arccos(np.clip(dots, -1.0, 1.0))
    return angle
