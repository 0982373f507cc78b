"""Time synchronisation of streams onto a fixed-rate grid.

Images take the nearest source frame (within a tolerance, else flagged as dropped and the nearest is
repeated, so a video always has exactly one frame per grid tick); joints and other continuous signals
are linearly interpolated. Times are int64 nanoseconds.
"""

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

NS_PER_S = 1_000_000_000


class TimeSyncError(ValueError):
    """Timestamps that cannot be put on a grid (non-monotonic, duplicated, too short, disjoint)."""


def grid_offsets(frame_count: int, fps: int) -> NDArray[np.int64]:
    """Nanoseconds from episode start of each grid tick: round(k · 1e9 / fps)."""
    k = np.arange(frame_count, dtype=np.int64)
    # Integer arithmetic: exact for any realistic episode length, unlike float k/fps.
    return (k * NS_PER_S * 2 + fps) // (2 * fps)


def make_grid(start_ns: int, end_ns: int, fps: int) -> NDArray[np.int64]:
    """Absolute tick times covering [start, end] at `fps`, starting at `start`."""
    if end_ns <= start_ns:
        raise TimeSyncError("streams do not overlap in time")
    count = (end_ns - start_ns) * fps // NS_PER_S + 1
    return start_ns + grid_offsets(int(count), fps)


def check_monotonic(stamps: ArrayLike, stream: str) -> NDArray[np.int64]:
    """Return stamps as int64, raising `TimeSyncError` if they repeat or go backwards."""
    s = np.asarray(stamps, dtype=np.int64)
    if len(s) == 0:
        raise TimeSyncError(f"{stream}: no messages")
    steps = np.diff(s)
    bad = np.flatnonzero(steps <= 0)
    if len(bad):
        i = int(bad[0])
        kind = "duplicated" if steps[i] == 0 else "non-monotonic"
        raise TimeSyncError(
            f"{stream}: {kind} timestamps ({len(bad)} times; first at message {i + 1}: {s[i + 1]} ns after {s[i]} ns)"
        )
    return s


@dataclass(frozen=True)
class NearestMatch:
    index: NDArray[np.int64]  # source frame used for each tick
    error_ns: NDArray[np.int64]  # |tick - source time|
    dropped: NDArray[np.bool_]  # error above tolerance: the source had no frame for this tick


def nearest_frames(source_ns: ArrayLike, grid_ns: ArrayLike, tolerance_ns: int) -> NearestMatch:
    """Nearest source frame for every grid tick (source must be strictly increasing)."""
    src = np.asarray(source_ns, dtype=np.int64)
    grid = np.asarray(grid_ns, dtype=np.int64)
    right = np.clip(np.searchsorted(src, grid), 1, len(src) - 1) if len(src) > 1 else np.zeros(len(grid), np.int64)
    left = np.maximum(right - 1, 0)
    pick_left = np.abs(grid - src[left]) <= np.abs(src[right] - grid)
    index = np.where(pick_left, left, right).astype(np.int64)
    error = np.abs(grid - src[index])
    return NearestMatch(index=index, error_ns=error, dropped=error > tolerance_ns)


def interpolate(source_ns: ArrayLike, values: ArrayLike, grid_ns: ArrayLike) -> NDArray[np.float64]:
    """Linear interpolation of `values[N, D]` sampled at `source_ns` onto `grid_ns`.

    Ticks outside the source range take the end value (callers decide validity with `covered`).
    """
    src = np.asarray(source_ns, dtype=np.int64)
    val = np.asarray(values, dtype=np.float64)
    grid = np.asarray(grid_ns, dtype=np.int64)
    if len(src) == 1:
        return np.repeat(val[:1], len(grid), axis=0)
    hi = np.clip(np.searchsorted(src, grid, side="right"), 1, len(src) - 1)
    lo = hi - 1
    # Work in offsets from the first stamp so float64 keeps sub-ns precision.
    span = (src[hi] - src[lo]).astype(np.float64)
    w = np.clip((grid - src[lo]).astype(np.float64) / span, 0.0, 1.0)
    return val[lo] * (1.0 - w)[:, None] + val[hi] * w[:, None]


def covered(source_ns: ArrayLike, grid_ns: ArrayLike, max_gap_ns: int) -> NDArray[np.bool_]:
    """True where a tick lies inside the source's time range with a sample within `max_gap_ns`."""
    src = np.asarray(source_ns, dtype=np.int64)
    grid = np.asarray(grid_ns, dtype=np.int64)
    nearest = nearest_frames(src, grid, max_gap_ns)
    inside = (grid >= src[0] - max_gap_ns) & (grid <= src[-1] + max_gap_ns)
    usable: NDArray[np.bool_] = inside & ~nearest.dropped
    return usable


def bridged(source_ns: ArrayLike, grid_ns: ArrayLike, max_gap_ns: int) -> NDArray[np.bool_]:
    """True where a tick has data on both sides: it lies on a sample, or between two consecutive
    samples at most `max_gap_ns` apart, or within `max_gap_ns` before the first / after the last one.

    Unlike `covered`, a tick inside a longer gap is False all the way across it, however near one end:
    interpolating across a stream that was silent (a stalled topic, split files far apart in time)
    would invent values."""
    src = np.asarray(source_ns, dtype=np.int64)
    grid = np.asarray(grid_ns, dtype=np.int64)
    hi = np.searchsorted(src, grid, side="right")  # first sample after each tick
    ok = np.zeros(len(grid), dtype=bool)
    before, after = hi == 0, hi == len(src)
    inner = ~before & ~after
    ok[before] = src[0] - grid[before] <= max_gap_ns
    ok[after] = grid[after] - src[-1] <= max_gap_ns
    lo = hi[inner] - 1
    ok[inner] = (src[hi[inner]] - src[lo] <= max_gap_ns) | (grid[inner] == src[lo])
    return ok


def gaps(source_ns: ArrayLike, max_gap_ns: int, start_ns: int, end_ns: int) -> NDArray[np.int64]:
    """[G, 2] (start, end) of every gap longer than `max_gap_ns` between consecutive samples, clipped
    to [start_ns, end_ns]; gaps outside that span are left out."""
    src = np.asarray(source_ns, dtype=np.int64)
    long = np.flatnonzero(np.diff(src) > max_gap_ns)
    spans = np.stack([np.maximum(src[long], start_ns), np.minimum(src[long + 1], end_ns)], axis=1)
    return spans[spans[:, 1] > spans[:, 0]].reshape(-1, 2)


def count_missing_frames(source_ns: ArrayLike, fps: float) -> int:
    """Frames a nominally `fps` stream skipped: each gap of ~k periods hides k − 1 frames."""
    src = np.asarray(source_ns, dtype=np.int64)
    if len(src) < 2:
        return 0
    periods = np.diff(src).astype(np.float64) * fps / NS_PER_S
    return int(np.sum(np.maximum(np.rint(periods) - 1, 0)))


def interpolate_pose_pairs(
    poses_a: NDArray[np.float64], poses_b: NDArray[np.float64], weight: NDArray[np.float64]
) -> NDArray[np.float64]:
    """[N, 7] xyz+xyzw poses between each pair a→b at `weight` [N] in [0, 1]: positions linearly,
    rotations by slerp, r_a · exp(w · log(r_a⁻¹ r_b)), the shortest arc whatever the stored signs."""
    from scipy.spatial.transform import Rotation  # here: scipy.spatial is slow to import, few callers need it

    rotation: Any = Rotation  # scipy ships no type information
    w = weight[:, None]
    out = np.empty((len(poses_a), 7))
    out[:, :3] = poses_a[:, :3] + (poses_b[:, :3] - poses_a[:, :3]) * w
    r_a, r_b = rotation.from_quat(poses_a[:, 3:]), rotation.from_quat(poses_b[:, 3:])
    out[:, 3:] = (r_a * rotation.from_rotvec((r_a.inv() * r_b).as_rotvec() * w)).as_quat()
    return out
