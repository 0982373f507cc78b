"""Per-dimension statistics of masked vectors in bounded memory, mergeable in any order.

count, mean, std, min and max are exact: moments merged with Chan et al.'s parallel update (float64).
Quantiles are exact while a dimension has at most `EXACT_LIMIT` rows (they are kept with their
weights, and numpy's interpolated quantiles of the values repeated by weight are reported, as
`vector_stats`); beyond, they come from one Apache
DataSketches t-digest per dimension (`tdigest_double`, compression `TDIGEST_K`), whose memory is
bounded whatever the number of values and which merges. `method()` says which one a result is; the
rank error of each reported quantile is within `RANK_ERROR[q]` of q (measured bound, see below).

Why t-digest: it is accurate in the tails, where normalization reads (q01 → −1, q99 → +1), and it is
deterministic: the same values added and merged in the same order give the same bytes, so a rerun or
a Ray run exports the same statistics. DataSketches' KLL (a proven a-priori bound) and REQ sketches
compact with random coin flips: two identical runs gave different quantiles, which would make every
export differ. Measured on 1 M values merged from 100 parts (Cauchy, Gaussian, bimodal, half zeros)
at compression 1000, the t-digest's worst rank error was 1.3e-4 at q01/q99, 9e-4 at q10/q90 and 3e-3
at the median; `RANK_ERROR` states about 3–8× that, and `tests/unit/test_sketch.py` checks it on
heavy-tailed and masked data in several merge orders.

Values may carry integer weights (a row counted that many times), as `vector_stats` allows. A t-digest
has no weighted update, so weighted values reach it as one centroid (value, weight) each: a digest in
DataSketches' own serialized form (`weighted_digest`), merged in. Feeding each value `weight` times
instead cost as many updates as training windows hold frames (≈50× the frames for action chunks).
Serialized form: one small Parquet table (`to_table`/`from_table`), deterministic bytes.
"""

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import datasketches
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from numpy.typing import ArrayLike, NDArray

TDIGEST_K = 1000
EXACT_LIMIT = 2048  # values per dimension kept as they are (exact quantiles) before a t-digest takes over
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = ("q01", "q10", "q50", "q90", "q99")
RANK_ERROR = {"q01": 1e-3, "q10": 3e-3, "q50": 1e-2, "q90": 3e-3, "q99": 1e-3}


def _digest() -> "datasketches.tdigest_double":
    return datasketches.tdigest_double(TDIGEST_K)


# DataSketches' t-digest serial format, version 1 (the same in its C++, Java and Python): preamble longs,
# serial version, sketch family 20, k, flags, 2 unused bytes; then centroid and buffer counts (uint32),
# min and max (float64) and the centroids as (mean float64, weight uint64), little-endian.
_TDIGEST_HEADER = struct.Struct("<BBBHBxxIIdd")
_CENTROID = np.dtype([("mean", "<f8"), ("weight", "<u8")])


def weighted_digest(values: NDArray[np.float64], weights: NDArray[np.int64]) -> "datasketches.tdigest_double":
    """A t-digest holding each finite value as one centroid of its (positive integer) weight: merged into
    another digest, it counts as the value added `weight` times, in one merge instead of as many updates."""
    order = np.argsort(values, kind="stable")
    centroids = np.empty(len(values), _CENTROID)
    centroids["mean"], centroids["weight"] = values[order], weights[order]
    low, high = float(centroids["mean"][0]), float(centroids["mean"][-1])
    head = _TDIGEST_HEADER.pack(2, 1, 20, TDIGEST_K, 0, len(values), 0, low, high)
    return datasketches.tdigest_double.deserialize(head + centroids.tobytes())


def _update(digest: Any, values: NDArray[np.float64], weights: NDArray[np.int64] | None) -> None:
    if weights is None or (weights == 1).all():
        digest.update(np.ascontiguousarray(values, dtype=np.float64))
    else:
        digest.merge(weighted_digest(values, weights))


def _weights_or_ones(weights: NDArray[np.int64] | None, n: int) -> NDArray[np.int64]:
    return np.ones(n, np.int64) if weights is None else np.asarray(weights, dtype=np.int64)


def repeated_quantiles(values: NDArray[np.float64], weights: NDArray[np.int64], qs: tuple[float, ...]) -> list[float]:
    """`np.quantile(np.repeat(values, weights), qs)` (numpy's default linear method) without the repeat."""
    order = np.argsort(values, kind="stable")
    ordered, ends = values[order], np.cumsum(weights[order])
    position = (int(ends[-1]) - 1) * np.asarray(qs, dtype=np.float64)
    below = np.floor(position)
    above = np.minimum(below + 1, ends[-1] - 1)
    a = ordered[np.searchsorted(ends, below, side="right")]
    b = ordered[np.searchsorted(ends, above, side="right")]
    t = position - below
    # numpy's lerp: from b downward past the midpoint, so an exact end value is returned exactly
    return [float(x) for x in np.where(t >= 0.5, b - (b - a) * (1 - t), a + (b - a) * t)]


@dataclass
class StreamingStats:
    """Accumulator of `[..., D]` values with a boolean mask of the same shape (False: left out)."""

    dim: int
    count: NDArray[np.int64] = field(init=False)
    mean: NDArray[np.float64] = field(init=False)
    m2: NDArray[np.float64] = field(init=False)  # sum of squared deviations from the mean
    low: NDArray[np.float64] = field(init=False)
    high: NDArray[np.float64] = field(init=False)
    # per dimension: the values themselves while few, else None; and how many times each counts
    held: list[NDArray[np.float64] | None] = field(init=False)
    held_weights: list[NDArray[np.int64] | None] = field(init=False)
    # per dimension: a t-digest (datasketches.tdigest_double, untyped) once the values are many
    digests: list[Any] = field(init=False)

    def __post_init__(self) -> None:
        self.count = np.zeros(self.dim, np.int64)
        self.mean, self.m2 = np.zeros(self.dim), np.zeros(self.dim)
        self.low, self.high = np.full(self.dim, np.inf), np.full(self.dim, -np.inf)
        self.held = [np.zeros(0) for _ in range(self.dim)]
        self.held_weights = [np.zeros(0, np.int64) for _ in range(self.dim)]
        self.digests = [None] * self.dim

    def add(self, values: ArrayLike, mask: ArrayLike | None = None, weights: ArrayLike | None = None) -> None:
        """Add rows of `values`; non-finite entries are left out like masked ones. `weights` (one
        non-negative integer per row) counts a row that many times."""
        v = np.asarray(values, dtype=np.float64).reshape(-1, self.dim)
        m = np.isfinite(v)
        if mask is not None:
            m &= np.asarray(mask, dtype=bool).reshape(v.shape)
        w = None
        if weights is not None:
            w = np.asarray(weights, dtype=np.int64).reshape(-1)
            if len(w) != len(v) or (w < 0).any():
                raise ValueError(f"weights must be {len(v)} non-negative integers, got shape {w.shape}")
            m &= (w > 0)[:, None]
        for j in range(self.dim):
            col = v[m[:, j], j]
            if not len(col):
                continue
            wj = None if w is None else w[m[:, j]]
            n = len(col) if wj is None else int(wj.sum())
            mean = float(col.mean() if wj is None else wj @ col / n)
            dev = col - mean
            m2 = float(dev @ dev if wj is None else wj @ (dev * dev))
            self._merge_moments(j, n, mean, m2, float(col.min()), float(col.max()))
            self._add_values(j, col, wj)

    def _add_values(self, j: int, values: NDArray[np.float64], weights: NDArray[np.int64] | None = None) -> None:
        held, held_weights = self.held[j], self.held_weights[j]
        if held is not None and held_weights is not None and len(held) + len(values) <= EXACT_LIMIT:
            self.held[j] = np.concatenate([held, values])
            ones = np.ones(len(values), np.int64)
            self.held_weights[j] = np.concatenate([held_weights, ones if weights is None else weights])
        else:
            _update(self._digest(j), values, weights)

    def _digest(self, j: int) -> Any:
        """Dimension j's t-digest, made from the values held so far the first time it is needed."""
        if self.digests[j] is None:
            self.digests[j] = _digest()
            held, held_weights = self.held[j], self.held_weights[j]
            if held is not None and len(held):
                _update(self.digests[j], held, held_weights)
            self.held[j], self.held_weights[j] = None, None
        return self.digests[j]

    def _merge_moments(self, j: int, n: int, mean: float, m2: float, low: float, high: float) -> None:
        na = int(self.count[j])
        total = na + n
        delta = mean - self.mean[j]
        self.mean[j] += delta * n / total
        self.m2[j] += m2 + delta * delta * na * n / total
        self.count[j] = total
        self.low[j], self.high[j] = min(self.low[j], low), max(self.high[j], high)

    def merge(self, other: "StreamingStats") -> "StreamingStats":
        if other.dim != self.dim:
            raise ValueError(f"cannot merge statistics of {other.dim}-D values into {self.dim}-D ones")
        for j in range(self.dim):
            if not other.count[j]:
                continue
            self._merge_moments(
                j, int(other.count[j]), float(other.mean[j]), float(other.m2[j]), other.low[j], other.high[j]
            )
            held = other.held[j]
            if other.digests[j] is None and held is not None:
                self._add_values(j, held, other.held_weights[j])
                continue
            self._digest(j).merge(other.digests[j])
        return self

    def method(self) -> str:
        """ "exact" while every dimension still holds its values, else "tdigest"."""
        return "tdigest" if any(d is not None for d in self.digests) else "exact"

    def result(self) -> dict[str, list[Any]]:
        """min, max, mean, std, count, q01, q10, q50, q90, q99 per dimension (zeros where nothing is valid)."""
        out = {k: np.zeros(self.dim) for k in ("min", "max", "mean", "std", *QUANTILE_KEYS)}
        for j in range(self.dim):
            n = int(self.count[j])
            if not n:
                continue
            out["min"][j], out["max"][j] = self.low[j], self.high[j]
            out["mean"][j], out["std"][j] = self.mean[j], np.sqrt(max(self.m2[j], 0.0) / n)
            held, held_weights = self.held[j], self.held_weights[j]
            if self.digests[j] is None and held is not None and held_weights is not None:
                qs = repeated_quantiles(held, held_weights, QUANTILES)
            else:
                qs = [self.digests[j].get_quantile(q) for q in QUANTILES]
            for key, q in zip(QUANTILE_KEYS, qs):
                out[key][j] = min(max(float(q), self.low[j]), self.high[j])
        result = {k: a.tolist() for k, a in out.items()}
        result["count"] = self.count.astype(int).tolist()
        return result

    # -- serialization ------------------------------------------------------------------------------

    def to_table(self, name: str) -> pa.Table:
        """One row per dimension: moments, the held values or the serialized t-digest."""
        return pa.table(
            {
                "name": pa.array([name] * self.dim, pa.string()),
                "dim": pa.array(np.arange(self.dim, dtype=np.int32)),
                "count": pa.array(self.count),
                "mean": pa.array(self.mean),
                "m2": pa.array(self.m2),
                "min": pa.array(self.low),
                "max": pa.array(self.high),
                "values": pa.array([None if h is None else h for h in self.held], pa.list_(pa.float64())),
                "weights": pa.array(
                    [None if w is None or (w == 1).all() else w for w in self.held_weights], pa.list_(pa.int64())
                ),
                "tdigest": pa.array([None if d is None else d.serialize() for d in self.digests], pa.binary()),
            }
        )

    @classmethod
    def from_table(cls, table: pa.Table, name: str) -> "StreamingStats":
        rows = table.filter(pc.equal(table.column("name"), name)).sort_by("dim")
        if rows.num_rows == 0:
            raise KeyError(f"no statistics named {name!r}")
        out = cls(rows.num_rows)
        out.count = rows.column("count").to_numpy().astype(np.int64)
        out.mean, out.m2 = rows.column("mean").to_numpy().copy(), rows.column("m2").to_numpy().copy()
        out.low, out.high = rows.column("min").to_numpy().copy(), rows.column("max").to_numpy().copy()
        held = _list_rows(rows.column("values"), np.float64)
        weights = _list_rows(rows.column("weights"), np.int64) if "weights" in rows.column_names else [None] * len(held)
        for j, digest in enumerate(rows.column("tdigest").to_pylist()):
            values = held[j]
            out.held[j] = values
            out.held_weights[j] = None if values is None else _weights_or_ones(weights[j], len(values))
            out.digests[j] = None if digest is None else datasketches.tdigest_double.deserialize(digest)
        return out


def _list_rows(column: pa.ChunkedArray, dtype: type) -> list[NDArray[Any] | None]:
    """A list column's rows as numpy arrays (None for a null row), sliced from its flat values rather
    than through Python floats."""
    lists = column.combine_chunks()
    offsets = lists.offsets.to_numpy()  # absolute positions in `lists.values`, slicing included
    flat = lists.values.to_numpy(zero_copy_only=False).astype(dtype, copy=False)
    valid = lists.is_valid().to_numpy(zero_copy_only=False)
    return [flat[offsets[k] : offsets[k + 1]].copy() if valid[k] else None for k in range(len(lists))]


def method_note(method: str) -> dict[str, Any]:
    """What a statistics file says about how its quantiles were computed."""
    note = {
        "quantiles": method,
        "moments": "exact (count, mean, std, min, max)",
        "exact_limit": EXACT_LIMIT,
    }
    if method == "tdigest":
        note["sketch"] = f"Apache DataSketches t-digest (tdigest_double), compression {TDIGEST_K}"
        note["rank_error"] = dict(RANK_ERROR)
        note["rank_error_meaning"] = (
            "the true rank of each reported quantile value is within this of the quantile asked for "
            "(q01: rank 0.01 ± rank_error.q01); measured bound, tests/unit/test_sketch.py"
        )
    return note


def quantiles_within_bound(
    values: ArrayLike,
    reported: dict[str, Any],
    rank_error: dict[str, float] | float,
    mask: ArrayLike | None = None,
    weights: ArrayLike | None = None,
) -> list[str]:
    """The quantile keys of `reported` (per-dimension lists) whose value does not hold its rank in
    `values[N, D]` within the rank error: q's value v passes where the fraction of values below v is
    at most q + error and the fraction at or below v at least q − error. For checking sketched
    statistics against the data they came from (exact ones: error 0 still allows interpolation
    between two neighbouring values)."""
    errors = rank_error if isinstance(rank_error, dict) else dict.fromkeys(QUANTILE_KEYS, float(rank_error))
    v = np.asarray(values, dtype=np.float64)
    v = v.reshape(len(v), -1)
    m = np.isfinite(v) if mask is None else np.asarray(mask, dtype=bool).reshape(v.shape) & np.isfinite(v)
    w = np.ones(len(v), np.int64) if weights is None else np.asarray(weights, dtype=np.int64).reshape(-1)
    bad = []
    for j in range(v.shape[1]):
        keep = m[:, j] & (w > 0)
        if not keep.any():
            continue
        order = np.argsort(v[keep, j], kind="stable")
        col, cum = v[keep, j][order], np.cumsum(w[keep][order])
        total = float(cum[-1])
        for key, q in zip(QUANTILE_KEYS, QUANTILES):
            value = float(np.asarray(reported[key]).reshape(-1)[j])
            slack = float(errors.get(key, 0.0)) + 1.0 / total + 1e-9  # one value of discreteness
            tol = 1e-9 * max(1.0, abs(value))  # float64 rounding of an interpolated value
            below = np.searchsorted(col, value - tol, side="left")
            at_or_below = np.searchsorted(col, value + tol, side="right")
            frac_below = cum[below - 1] / total if below else 0.0
            frac_at = cum[at_or_below - 1] / total if at_or_below else 0.0
            if not (frac_below <= q + slack and frac_at >= q - slack) and key not in bad:
                bad.append(key)
    return bad


def write_stats(path: str | Path, **named: StreamingStats) -> None:
    """Accumulators to one Parquet file (deterministic bytes for the same statistics)."""
    import pyarrow.parquet as pq

    pq.write_table(pa.concat_tables([acc.to_table(name) for name, acc in named.items()]), path)


def read_stats(path: str | Path, *names: str) -> tuple[StreamingStats, ...]:
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    return tuple(StreamingStats.from_table(table, name) for name in names)
