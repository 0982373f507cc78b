"""Exact per-dimension statistics in LeRobot's `stats.json` shape: min, max, mean, std, count, q01…q99.

Masked values (mask False) are left out of every statistic, so a dimension a source does not have
never drags the normalization toward its placeholder zeros.

Values may carry integer weights (how many times each one occurs): the result is exactly that of the
same call on the expanded array — quantiles interpolate between order statistics of the expanded
data, as numpy's default does — without building it. Robot training windows use this: every frame's
action is in up to K chunks, so window statistics are frame statistics with weights.

Image statistics come from 256-bin histograms per channel of a few sampled frames per episode and
camera. A histogram is exact for uint8 pixels and merges by addition, so the workspace stores one per
camera at ingest (`image_histogram`) and export adds them up without decoding anything.
"""

from typing import Any

import numpy as np
from numpy.typing import NDArray

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
STAT_KEYS = ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99")
QUANTILE_KEYS = tuple(f"q{int(round(q * 100)):02d}" for q in QUANTILES)
# A feature's statistics as `stats.json` holds them: key (STAT_KEYS) -> one number per dimension (nested
# (3, 1, 1) for images).
Stats = dict[str, list[Any]]


def _weighted_column(col: NDArray[np.float64], weights: NDArray[np.int64]) -> dict[str, float]:
    """Statistics of one dimension's values repeated `weights` times (all weights > 0)."""
    order = np.argsort(col, kind="stable")
    v, w = col[order], weights[order]
    cum = np.cumsum(w)  # expanded position k holds v[i] for the first i with cum[i] > k
    total = int(cum[-1])
    mean = float(w @ v) / total
    out = {"min": float(v[0]), "max": float(v[-1]), "mean": mean, "std": float(np.sqrt(w @ (v - mean) ** 2 / total))}
    for key, q in zip(QUANTILE_KEYS, QUANTILES):
        h = (total - 1) * q
        lo = int(np.floor(h))
        at = np.searchsorted(cum, [lo, min(lo + 1, total - 1)], side="right")
        a, b = v[at[0]], v[at[1]]
        out[key] = float(a + (h - lo) * (b - a))
    return out


def vector_stats(
    values: NDArray[Any], mask: NDArray[np.bool_] | None = None, weights: NDArray[np.integer[Any]] | None = None
) -> Stats:
    """Per-dimension statistics of `values[N, D]` (or `[N]`), ignoring entries where `mask` is False
    (and non-finite ones). `weights[N]` (non-negative integers) counts each row that many times.
    An all-masked dimension gets zeros, not NaN."""
    v = np.asarray(values, dtype=np.float64)
    scalar = v.ndim == 1
    if scalar:
        v = v[:, None]
    m = np.isfinite(v) if mask is None else np.asarray(mask, dtype=bool).reshape(v.shape) & np.isfinite(v)
    dims = v.shape[1]
    out = {k: np.zeros(dims) for k in ("min", "max", "mean", "std", *QUANTILE_KEYS)}
    if weights is not None:
        w = np.asarray(weights, dtype=np.int64).reshape(-1)
        if len(w) != len(v) or (w < 0).any():
            raise ValueError(f"weights must be {len(v)} non-negative integers, got shape {w.shape}")
        m = m & (w > 0)[:, None]
        count = (m * w[:, None]).sum(axis=0)
        for j in range(dims):
            if count[j]:
                for key, value in _weighted_column(v[m[:, j], j], w[m[:, j]]).items():
                    out[key][j] = value
        result = {k: a.tolist() for k, a in out.items()}
        result["count"] = count.astype(int).tolist()
        return result
    count = m.sum(axis=0)
    if len(v) and m.all():  # the common case: one vectorised pass, no per-dimension selection
        columns: list[tuple[slice | list[int], NDArray[np.float64]]] = [(slice(None), v)]
    else:
        columns = [([j], v[m[:, j], j][:, None]) for j in range(dims) if count[j]]
    for at, col in columns:
        out["min"][at] = col.min(axis=0)
        out["max"][at] = col.max(axis=0)
        out["mean"][at] = col.mean(axis=0)
        out["std"][at] = col.std(axis=0)
        for name, row in zip(QUANTILE_KEYS, np.quantile(col, QUANTILES, axis=0)):
            out[name][at] = row
    result = {k: a.tolist() for k, a in out.items()}
    result["count"] = [int(len(v))] if mask is None else count.astype(int).tolist()
    if mask is not None and scalar:
        result["count"] = [int(count[0])]
    return result


IMAGE_STAT_SAMPLES = 6  # frames sampled per episode and camera for image stats
IMAGE_STAT_WIDTH = 160  # sampled frames are scaled to this width (aspect kept) before counting


def image_sample_indices(frames: int) -> NDArray[np.int64]:
    """Which frames of an episode are sampled for image statistics (evenly spread, ends included)."""
    return np.unique(np.linspace(0, frames - 1, min(frames, IMAGE_STAT_SAMPLES)).round().astype(np.int64))


def image_histogram(samples: list[NDArray[np.uint8]]) -> NDArray[np.int64]:
    """`[3, 256]` pixel counts per RGB channel of uint8 samples `[H, W, 3]`."""
    if not samples:
        return np.zeros((3, 256), dtype=np.int64)
    pixels = np.concatenate([s.reshape(-1, 3) for s in samples], axis=0)
    return np.stack([np.bincount(pixels[:, c], minlength=256) for c in range(3)]).astype(np.int64)


def histogram_stats(counts: NDArray[np.integer[Any]], samples: int) -> Stats:
    """Per-channel statistics from `[3, 256]` counts, in [0, 1], shaped (3, 1, 1) like LeRobot.

    Quantiles interpolate linearly between order statistics (numpy's default), read off the
    cumulative counts, so they equal numpy's on the pixels themselves.
    """
    per_level = np.asarray(counts, dtype=np.float64).reshape(3, 256)
    levels = np.arange(256, dtype=np.float64)
    stats: dict[str, list[float]] = {k: [] for k in ("min", "max", "mean", "std", *QUANTILE_KEYS)}
    for c in range(3):
        n = per_level[c].sum()
        if n == 0:
            for values in stats.values():
                values.append(0.0)
            continue
        present = np.flatnonzero(per_level[c])
        mean = float(per_level[c] @ levels) / n
        stats["min"].append(present[0] / 255.0)
        stats["max"].append(present[-1] / 255.0)
        stats["mean"].append(mean / 255.0)
        stats["std"].append(float(np.sqrt(per_level[c] @ (levels - mean) ** 2 / n)) / 255.0)
        cum = np.cumsum(per_level[c])
        for key, q in zip(QUANTILE_KEYS, QUANTILES):
            h = (n - 1) * q
            lo = int(np.floor(h))
            # the k-th smallest pixel (0-based) is the first level whose cumulative count exceeds k
            v_lo = float(np.searchsorted(cum, lo, side="right"))
            v_hi = float(np.searchsorted(cum, min(lo + 1, n - 1), side="right"))
            stats[key].append((v_lo + (h - lo) * (v_hi - v_lo)) / 255.0)
    out = {k: np.asarray(v).reshape(3, 1, 1).tolist() for k, v in stats.items()}
    out["count"] = [int(samples)]
    return out


def image_stats(samples: list[NDArray[np.uint8]]) -> Stats:
    """Per-channel statistics of RGB uint8 samples `[H, W, 3]` (see `histogram_stats`)."""
    return histogram_stats(image_histogram(samples), len(samples))


def feature_stats(values: NDArray[Any], valid: NDArray[np.bool_] | None = None) -> tuple[Stats, list[int] | None]:
    """One feature's statistics in the shape LeRobot writes and validates, and, for a masked feature,
    how many values of each dimension are valid.

    Masked values are left out of min … q99; `count` is LeRobot's: the number of rows, shape (1,)
    (its aggregation weights whole features by it and rejects any other shape). A `valid` of shape
    `[N]` masks whole rows of a `[N, D]` feature.
    """
    v = np.asarray(values, dtype=np.float64)
    if valid is None:
        return vector_stats(v), None
    mask = np.asarray(valid, dtype=bool)
    if mask.ndim == 1 and v.ndim == 2:
        mask = np.repeat(mask[:, None], v.shape[1], axis=1)
    stats = vector_stats(v, mask)
    valid_count = [int(c) for c in stats["count"]]
    stats["count"] = [int(len(v))]
    return stats, valid_count


def fill_unsupervised(episode: Stats, valid_count: list[int], shard: Stats) -> Stats:
    """An episode's statistics with each dimension that has no valid value in it taken from the shard.

    LeRobot merges per-episode statistics weighted by each episode's frame count, whatever its mask;
    a placeholder there (zeros) would pull every merged mean, min and max of that dimension toward it.
    The shard's own statistics of the dimension are the neutral choice LeRobot's format allows.
    """
    empty = [j for j, c in enumerate(valid_count) if c == 0]
    if not empty:
        return episode
    out = {k: list(v) for k, v in episode.items()}
    for key, values in out.items():
        if key != "count":
            for j in empty:
                values[j] = shard[key][j]
    return out
