"""Exact per-dimension statistics in LeRobot's `stats.json` shape: min, max, mean, std, count, q01…q99.

Masked values (mask False) are left out of every statistic, so a dimension a source does not have
never drags the normalization toward its placeholder zeros.
"""

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
STAT_KEYS = ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99")


def vector_stats(values: np.ndarray, mask: np.ndarray | None = None) -> dict[str, list]:
    """Per-dimension statistics of `values[N, D]` (or `[N]`), ignoring entries where `mask` is False."""
    v = np.asarray(values, dtype=np.float64)
    scalar = v.ndim == 1
    if scalar:
        v = v[:, None]
    if mask is not None:
        m = np.asarray(mask, dtype=bool).reshape(v.shape)
        v = np.where(m, v, np.nan)
    count = np.sum(np.isfinite(v), axis=0)
    empty = count == 0
    filled = np.where(empty[None, :], 0.0, v)  # an all-masked dimension gets zeros, not NaN
    with np.errstate(all="ignore"):
        out = {
            "min": np.nanmin(filled, axis=0),
            "max": np.nanmax(filled, axis=0),
            "mean": np.nanmean(filled, axis=0),
            "std": np.nanstd(filled, axis=0),
        }
        qs = np.nanquantile(filled, QUANTILES, axis=0)
    for q, row in zip(QUANTILES, qs):
        out[f"q{int(round(q * 100)):02d}"] = row
    result = {k: a.tolist() for k, a in out.items()}
    result["count"] = [int(len(v))] if mask is None else count.astype(int).tolist()
    if mask is not None and scalar:
        result["count"] = [int(count[0])]
    return result
