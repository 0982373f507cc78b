"""Feature statistics in LeRobot's `stats.json` shape: min, max, mean, std, count, q01…q99.

Masked values (mask False) are left out of every statistic, so a dimension a source does not have
never drags the normalization toward its placeholder zeros.
"""

import numpy as np

from transforms.stats import QUANTILES, STAT_KEYS, vector_stats  # noqa: F401 (re-exported)


def image_stats(samples: list[np.ndarray]) -> dict[str, list]:
    """Per-channel statistics of RGB uint8 samples `[H, W, 3]`, in [0, 1], shaped (3, 1, 1) like LeRobot.

    Computed from a 256-bin histogram per channel, which is exact for uint8 pixels (quantiles use
    numpy's default linear interpolation between order statistics) and far cheaper than sorting them.
    """
    pixels = np.concatenate([s.reshape(-1, 3) for s in samples], axis=0)
    n = len(pixels)
    levels = np.arange(256, dtype=np.float64)
    stats: dict[str, list] = {k: [] for k in ("min", "max", "mean", "std", *(f"q{int(round(q * 100)):02d}" for q in QUANTILES))}
    for c in range(3):
        counts = np.bincount(pixels[:, c], minlength=256).astype(np.float64)
        present = np.flatnonzero(counts)
        mean = float(counts @ levels) / n
        stats["min"].append(present[0] / 255.0)
        stats["max"].append(present[-1] / 255.0)
        stats["mean"].append(mean / 255.0)
        stats["std"].append(float(np.sqrt(counts @ (levels - mean) ** 2 / n)) / 255.0)
        cum = np.cumsum(counts)
        for q in QUANTILES:
            h = (n - 1) * q
            lo = int(np.floor(h))
            # the k-th smallest pixel (0-based) is the first level whose cumulative count exceeds k
            v_lo = float(np.searchsorted(cum, lo, side="right"))
            v_hi = float(np.searchsorted(cum, min(lo + 1, n - 1), side="right"))
            stats[f"q{int(round(q * 100)):02d}"].append((v_lo + (h - lo) * (v_hi - v_lo)) / 255.0)
    out = {k: np.asarray(v).reshape(3, 1, 1).tolist() for k, v in stats.items()}
    out["count"] = [len(samples)]
    return out
