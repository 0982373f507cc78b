"""Normalization with per-source statistics, and its inverse.

The statistics come from `transforms.sketch.StreamingStats` over every training window of a source
(masked values dropped): merged from per-episode accumulators, not an average of per-episode
quantiles (lerobot 0.6.1's aggregation), in memory that does not grow with the corpus.
"""

import numpy as np
from numpy.typing import ArrayLike, NDArray

MODES = ("quantile", "mean_std")
EPS = 1e-8


def _arrays(stats: dict, keys: tuple[str, str]) -> tuple[NDArray, NDArray]:
    return np.asarray(stats[keys[0]], dtype=np.float64), np.asarray(stats[keys[1]], dtype=np.float64)


def normalize(values: ArrayLike, mask: ArrayLike, stats: dict, mode: str = "quantile") -> NDArray[np.float64]:
    """quantile: q01 → −1, q99 → +1 (linear, not clipped); mean_std: (x − mean) / std.

    Masked entries come out as 0 and stay masked: they carry no supervision either way.
    """
    v = np.asarray(values, dtype=np.float64)
    if mode == "quantile":
        lo, hi = _arrays(stats, ("q01", "q99"))
        out = 2.0 * (v - lo) / np.maximum(hi - lo, EPS) - 1.0
    elif mode == "mean_std":
        mean, std = _arrays(stats, ("mean", "std"))
        out = (v - mean) / np.maximum(std, EPS)
    else:
        raise ValueError(f"unknown normalization {mode!r}; choose one of {MODES}")
    return np.where(np.asarray(mask, dtype=bool), out, 0.0)


def unnormalize(values: ArrayLike, stats: dict, mode: str = "quantile") -> NDArray[np.float64]:
    """The inverse of `normalize` on supervised entries."""
    v = np.asarray(values, dtype=np.float64)
    if mode == "quantile":
        lo, hi = _arrays(stats, ("q01", "q99"))
        return (v + 1.0) / 2.0 * np.maximum(hi - lo, EPS) + lo
    if mode == "mean_std":
        mean, std = _arrays(stats, ("mean", "std"))
        return v * np.maximum(std, EPS) + mean
    raise ValueError(f"unknown normalization {mode!r}; choose one of {MODES}")
