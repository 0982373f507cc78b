"""Exact per-dimension statistics in LeRobot's `stats.json` shape: min, max, mean, std, count, q01…q99.

Masked values (mask False) are left out of every statistic, so a dimension a source does not have
never drags the normalization toward its placeholder zeros.
"""

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
STAT_KEYS = ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99")


def vector_stats(values: np.ndarray, mask: np.ndarray | None = None) -> dict[str, list]:
    """Per-dimension statistics of `values[N, D]` (or `[N]`), ignoring entries where `mask` is False
    (and non-finite ones). An all-masked dimension gets zeros, not NaN."""
    v = np.asarray(values, dtype=np.float64)
    scalar = v.ndim == 1
    if scalar:
        v = v[:, None]
    m = np.isfinite(v) if mask is None else np.asarray(mask, dtype=bool).reshape(v.shape) & np.isfinite(v)
    dims = v.shape[1]
    names = [f"q{int(round(q * 100)):02d}" for q in QUANTILES]
    out = {k: np.zeros(dims) for k in ("min", "max", "mean", "std", *names)}
    count = m.sum(axis=0)
    if len(v) and m.all():  # the common case: one vectorised pass, no per-dimension selection
        columns = [(slice(None), v)]
    else:
        columns = [([j], v[m[:, j], j][:, None]) for j in range(dims) if count[j]]
    for j, col in columns:
        out["min"][j] = col.min(axis=0)
        out["max"][j] = col.max(axis=0)
        out["mean"][j] = col.mean(axis=0)
        out["std"][j] = col.std(axis=0)
        for name, row in zip(names, np.quantile(col, QUANTILES, axis=0)):
            out[name][j] = row
    result = {k: a.tolist() for k, a in out.items()}
    result["count"] = [int(len(v))] if mask is None else count.astype(int).tolist()
    if mask is not None and scalar:
        result["count"] = [int(count[0])]
    return result
