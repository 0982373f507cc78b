"""Normalization with per-source statistics, and its inverse.

The statistics come from `transforms.sketch.StreamingStats` over every training window of a source
(masked values dropped): merged from per-episode accumulators, not an average of per-episode
quantiles (lerobot 0.6.1's aggregation), in memory that does not grow with the corpus.
"""

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

MODES = ("quantile", "mean_std")
# The smallest spread a dimension is divided by: a dimension (nearly) constant in the statistics would
# otherwise map a rare value far outside [−1, 1] (to ±1e8 with a bare epsilon) and dominate the loss.
RELATIVE_FLOOR = 1e-2  # of the dimension's magnitude: 1 % of where it sits
ABSOLUTE_FLOOR = 1e-2  # in its own units: 1 cm, 0.01 of a unit quaternion or of a gripper's range, 0.6°


def spread_floor(*where: ArrayLike) -> NDArray[np.float64]:
    """Per dimension, max(RELATIVE_FLOOR · max |where|, ABSOLUTE_FLOOR): the least spread normalization
    divides by, for a dimension located at `where` (q01 and q99, or the mean)."""
    magnitude = np.max([np.abs(np.asarray(w, dtype=np.float64)) for w in where], axis=0)
    floor: NDArray[np.float64] = np.maximum(RELATIVE_FLOOR * magnitude, ABSOLUTE_FLOOR)
    return floor


def scale_of(stats: Mapping[str, Any], mode: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(offset, scale) per dimension, x_normalized = (x − offset) / scale:
    quantile: offset (q01 + q99) / 2, scale max(q99 − q01, floor) / 2, so q01 → −1 and q99 → +1;
    mean_std: offset mean, scale max(std, floor); floor = `spread_floor` of the statistics."""
    if mode == "quantile":
        lo, hi = (np.asarray(stats[k], dtype=np.float64) for k in ("q01", "q99"))
        span = np.maximum(hi - lo, spread_floor(lo, hi))
        return (lo + hi) / 2.0, span / 2.0
    if mode == "mean_std":
        mean, std = (np.asarray(stats[k], dtype=np.float64) for k in ("mean", "std"))
        return mean, np.maximum(std, spread_floor(mean))
    raise ValueError(f"unknown normalization {mode!r}; choose one of {MODES}")


def normalize(
    values: ArrayLike, mask: ArrayLike, stats: Mapping[str, Any], mode: str = "quantile"
) -> NDArray[np.float64]:
    """quantile: q01 → −1, q99 → +1 (linear, not clipped); mean_std: (x − mean) / std; a spread below
    `spread_floor` is taken as the floor (see `scale_of`): a dimension constant at c maps c to 0 and
    c ± 1 % of |c| (or ± 0.01) to ±2 in quantile mode, ±1 in mean_std.

    Masked entries come out as 0 and stay masked: they carry no supervision either way.
    """
    offset, scale = scale_of(stats, mode)
    out = (np.asarray(values, dtype=np.float64) - offset) / scale
    return np.where(np.asarray(mask, dtype=bool), out, 0.0)


def unnormalize(values: ArrayLike, stats: Mapping[str, Any], mode: str = "quantile") -> NDArray[np.float64]:
    """The inverse of `normalize` on supervised entries."""
    offset, scale = scale_of(stats, mode)
    return np.asarray(values, dtype=np.float64) * scale + offset
