"""Per-source statistics over training windows, and normalization with its inverse.

Statistics are exact over the data: values are accumulated per dimension (masked ones dropped) and
the quantiles computed on all of them at the end, so merging accumulators from many episodes or
workers gives the same numbers as one pass over everything — not an average of per-episode
quantiles (lerobot 0.6.1's aggregation). Memory is 8 bytes per supervised value.
"""

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from transforms.stats import vector_stats

MODES = ("quantile", "mean_std")
EPS = 1e-8


@dataclass
class MaskedStats:
    """Mergeable accumulator of `[..., D]` values with a boolean mask of the same shape."""

    dim: int
    _values: list[NDArray[np.float64]] = field(default_factory=list)
    _masks: list[NDArray[np.bool_]] = field(default_factory=list)
    _weights: list[NDArray[np.int64] | None] = field(default_factory=list)

    def add(self, values: ArrayLike, mask: ArrayLike | None = None, weights: ArrayLike | None = None) -> None:
        """Add rows of `values`; `weights` (one non-negative integer per row) counts a row that many
        times — exactly as if it had been added that often."""
        v = np.asarray(values, dtype=np.float64).reshape(-1, self.dim)
        m = np.ones(v.shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool).reshape(-1, self.dim)
        keep = m.any(axis=1)  # rows with nothing supervised add nothing
        w = None
        if weights is not None:
            w = np.asarray(weights, dtype=np.int64).reshape(-1)
            keep &= w > 0
            w = w[keep]
        self._values.append(v[keep])
        self._masks.append(m[keep])
        self._weights.append(w)

    def merge(self, other: "MaskedStats") -> "MaskedStats":
        if other.dim != self.dim:
            raise ValueError(f"cannot merge statistics of {other.dim}-D values into {self.dim}-D ones")
        self._values += other._values
        self._masks += other._masks
        self._weights += other._weights
        return self

    def result(self) -> dict[str, list]:
        """min, max, mean, std, count, q01, q10, q50, q90, q99 per dimension (zeros where nothing is valid)."""
        if not self._values:
            return vector_stats(np.zeros((1, self.dim)), np.zeros((1, self.dim), dtype=bool))
        values, masks = np.concatenate(self._values), np.concatenate(self._masks)
        if all(w is None for w in self._weights):
            return vector_stats(values, masks)
        weights = np.concatenate(
            [np.ones(len(v), np.int64) if w is None else w for v, w in zip(self._values, self._weights)]
        )
        return vector_stats(values, masks, weights)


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
