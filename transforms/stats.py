"""Exact per-dimension statistics in LeRobot's `stats.json` shape: min, max, mean, std, count, q01…q99.

Masked values (mask False) are left out of every statistic, so a dimension a source does not have
never drags the normalization toward its placeholder zeros.

Values may carry integer weights (how many times each one occurs): the result is exactly that of the
same call on the expanded array — quantiles interpolate between order statistics of the expanded
data, as numpy's default does — without building it. Robot training windows use this: every frame's
action is in up to K chunks, so window statistics are frame statistics with weights.
"""

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
STAT_KEYS = ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99")
QUANTILE_KEYS = tuple(f"q{int(round(q * 100)):02d}" for q in QUANTILES)


def _weighted_column(col: np.ndarray, weights: np.ndarray) -> dict[str, float]:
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


def vector_stats(values: np.ndarray, mask: np.ndarray | None = None, weights: np.ndarray | None = None) -> dict[str, list]:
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
        columns = [(slice(None), v)]
    else:
        columns = [([j], v[m[:, j], j][:, None]) for j in range(dims) if count[j]]
    for j, col in columns:
        out["min"][j] = col.min(axis=0)
        out["max"][j] = col.max(axis=0)
        out["mean"][j] = col.mean(axis=0)
        out["std"][j] = col.std(axis=0)
        for name, row in zip(QUANTILE_KEYS, np.quantile(col, QUANTILES, axis=0)):
            out[name][j] = row
    result = {k: a.tolist() for k, a in out.items()}
    result["count"] = [int(len(v))] if mask is None else count.astype(int).tolist()
    if mask is not None and scalar:
        result["count"] = [int(count[0])]
    return result
