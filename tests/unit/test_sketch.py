"""Streaming statistics: exact moments, KLL quantiles within their stated rank error, in any merge order."""

import datasketches
import numpy as np
import pytest

from transforms.sketch import QUANTILE_KEYS, QUANTILES, RANK_ERROR, StreamingStats
from transforms.stats import vector_stats


def true_rank_interval(column: np.ndarray, value: float) -> tuple[float, float]:
    """Fraction of values below `value` and at or below it (numpy only)."""
    return float(np.mean(column < value)), float(np.mean(column <= value))


def assert_quantiles_hold_their_rank(result: dict, values: np.ndarray, mask: np.ndarray, bound: dict) -> None:
    for j in range(values.shape[1]):
        column = values[mask[:, j], j]
        for key, q in zip(QUANTILE_KEYS, QUANTILES):
            below, at = true_rank_interval(column, result[key][j])
            assert below - bound[key] <= q <= at + bound[key], (j, key, below, at)


@pytest.fixture(scope="module")
def heavy_tailed():
    rng = np.random.default_rng(7)
    n = 400_000
    values = np.stack(
        [
            rng.standard_cauchy(n),  # heavy tails: q01/q99 far out
            np.concatenate([rng.normal(0, 1, n - n // 10), rng.normal(40, 0.1, n // 10)]),  # bimodal
            rng.exponential(2.0, n),
        ],
        axis=1,
    )
    mask = np.ones(values.shape, dtype=bool)
    mask[rng.random(n) < 0.3, 1] = False  # a dimension masked on 30 % of rows ("not tracked")
    mask[:, 2] = rng.random(n) < 0.05
    return values, mask


def test_moments_are_exact_and_quantiles_within_the_stated_bound(heavy_tailed):
    values, mask = heavy_tailed
    acc = StreamingStats(3)
    for part in np.array_split(np.arange(len(values)), 37):
        acc.add(values[part], mask[part])
    got, exact = acc.result(), vector_stats(values, mask)
    assert acc.method() == "tdigest" and RANK_ERROR["q01"] <= 1e-3
    for key in ("min", "max", "mean", "std", "count"):
        np.testing.assert_allclose(got[key], exact[key], rtol=1e-9, atol=1e-9)
    assert_quantiles_hold_their_rank(got, values, mask, RANK_ERROR)
    masked_out = values[~mask[:, 1], 1]
    assert masked_out.size and got["count"][1] == int(mask[:, 1].sum())


def test_any_merge_order_and_grouping_gives_the_same_result_within_the_bound(heavy_tailed):
    values, mask = heavy_tailed
    parts = np.array_split(np.arange(len(values)), 24)
    rng = np.random.default_rng(3)
    results = []
    for trial in range(3):
        order = rng.permutation(len(parts))
        groups = np.array_split(order, 1 + trial * 3)  # one chain, then trees of different shapes
        merged = StreamingStats(3)
        for group in groups:
            subtotal = StreamingStats(3)
            for i in group:
                piece = StreamingStats(3)
                piece.add(values[parts[i]], mask[parts[i]])
                subtotal.merge(StreamingStats.from_table(piece.to_table("p"), "p"))  # through its serialized form
            merged.merge(subtotal)
        results.append(merged.result())
    for got in results:
        for key in ("min", "max", "mean", "std", "count"):
            np.testing.assert_allclose(got[key], results[0][key], rtol=1e-9)
        assert_quantiles_hold_their_rank(got, values, mask, RANK_ERROR)


def test_small_data_is_exact_and_weights_count_rows_that_many_times():
    rng = np.random.default_rng(1)
    values, weights = rng.normal(size=(300, 4)), rng.integers(0, 5, 300)
    mask = rng.random((300, 4)) < 0.8
    acc = StreamingStats(4)
    acc.add(values, mask, weights)
    assert acc.method() == "exact"  # fewer values than the sketch holds: quantiles as numpy's
    got = acc.result()
    expected = vector_stats(np.repeat(values, weights, axis=0), np.repeat(mask, weights, axis=0))
    for key in expected:
        np.testing.assert_allclose(got[key], expected[key], rtol=1e-6, atol=1e-6)


def test_weighted_rows_past_the_exact_limit_hold_the_bound_of_the_rows_repeated(heavy_tailed):
    """Training-window weights (how many windows hold a frame) reach the t-digest as one weighted
    centroid per value: its quantiles hold the stated rank error on the values repeated by weight."""
    values, mask = heavy_tailed
    values, mask = values[:60_000], mask[:60_000]
    rng = np.random.default_rng(2)
    weights = rng.integers(0, 50, 60_000) + 40 * (values[:, 0] > 0)  # 0s included; rows of x0 > 0 weigh more
    acc = StreamingStats(3)
    for part in np.array_split(np.arange(len(values)), 9):
        acc.add(values[part], mask[part], weights[part])
    assert acc.method() == "tdigest"
    repeated, repeated_mask = np.repeat(values, weights, axis=0), np.repeat(mask, weights, axis=0)
    got, exact = acc.result(), vector_stats(repeated, repeated_mask)
    for key in ("min", "max", "mean", "std", "count"):
        np.testing.assert_allclose(got[key], exact[key], rtol=1e-9, atol=1e-9)
    assert_quantiles_hold_their_rank(got, repeated, repeated_mask, RANK_ERROR)


def test_a_weighted_digest_is_read_back_as_datasketches_wrote_it():
    """`weighted_digest` writes DataSketches' serial format by hand: its weight, bounds and quantiles
    must be the library's own reading of the centroids, and one of weight 1 each must answer as the
    library's digest of the same values does."""
    from transforms.sketch import TDIGEST_K, weighted_digest

    rng = np.random.default_rng(11)
    values = rng.normal(size=500)
    digest = weighted_digest(values, np.full(500, 3))
    assert (digest.k, digest.get_total_weight()) == (TDIGEST_K, 1500)
    assert (digest.get_min_value(), digest.get_max_value()) == (values.min(), values.max())
    own = datasketches.tdigest_double(TDIGEST_K)
    own.update(values)
    ones = weighted_digest(values, np.ones(500, np.int64))
    for q in (0.01, 0.5, 0.99):
        assert ones.get_quantile(q) == own.get_quantile(q)


def test_held_weights_survive_serialization_and_a_table_without_them_counts_each_value_once():
    """Pieces written before weights were held (no `weights` column) still merge, each value counted once."""
    rng = np.random.default_rng(4)
    values, weights = rng.normal(size=(200, 2)), rng.integers(1, 40, 200)
    acc = StreamingStats(2)
    acc.add(values, weights=weights)
    assert acc.method() == "exact"
    back = StreamingStats.from_table(acc.to_table("p"), "p")
    assert back.result() == acc.result()
    expected = vector_stats(np.repeat(values, weights, axis=0))
    for key in QUANTILE_KEYS:  # numpy's own quantiles of the repeated values, to the bit
        assert acc.result()[key] == list(expected[key]), key
    old = StreamingStats.from_table(acc.to_table("p").drop_columns(["weights"]), "p")
    np.testing.assert_allclose(old.result()["q50"], np.quantile(values, 0.5, axis=0))


def test_sketch_memory_does_not_grow_with_the_values():
    acc = StreamingStats(2)
    sizes = []
    for step in range(4):
        acc.add(np.random.default_rng(step).normal(size=(250_000, 2)))
        sizes.append(acc.to_table("s").nbytes)
    assert sizes[-1] <= 1.2 * sizes[1]  # 1 M values hold no more than 0.5 M did


def test_the_same_values_in_the_same_order_give_the_same_bytes(tmp_path):
    """Deterministic, unlike randomized sketches: a rerun or a Ray run exports the same statistics."""
    from transforms.sketch import write_stats

    rng = np.random.default_rng(5)
    values = rng.standard_cauchy((60_000, 3))
    for name in ("a", "b"):
        acc = StreamingStats(3)
        for part in np.array_split(values, 7):
            piece = StreamingStats(3)
            piece.add(part)
            acc.merge(piece)
        write_stats(tmp_path / f"{name}.parquet", s=acc)
    assert (tmp_path / "a.parquet").read_bytes() == (tmp_path / "b.parquet").read_bytes()


def test_a_file_of_two_accumulators_reads_back_each_dimension_held_or_sketched_as_written(tmp_path):
    """Held values (with and without weights), sketched dimensions and empty ones, two names in one file."""
    from transforms.sketch import EXACT_LIMIT, read_stats, write_stats

    rng = np.random.default_rng(6)
    first, second = StreamingStats(3), StreamingStats(3)
    mask = np.ones((EXACT_LIMIT + 10, 3), bool)
    mask[:, 2] = False  # dimension 2 stays empty
    mask[100:, 1] = False  # dimension 1 holds 100 values, dimension 0 is sketched
    first.add(rng.normal(size=mask.shape), mask=mask)
    second.add(rng.normal(size=(300, 3)), weights=rng.integers(1, 9, 300))
    write_stats(tmp_path / "s.parquet", first=first, second=second)
    back_first, back_second = read_stats(tmp_path / "s.parquet", "first", "second")
    for wrote, read in ((first, back_first), (second, back_second)):
        assert read.result() == wrote.result()
        assert read.method() == wrote.method()
        for j in range(3):
            assert (read.digests[j] is None) == (wrote.digests[j] is None)
            if wrote.held[j] is None:
                assert read.held[j] is None
            else:
                np.testing.assert_array_equal(read.held[j], wrote.held[j])
                np.testing.assert_array_equal(read.held_weights[j], wrote.held_weights[j])
    assert back_first.digests[0] is not None and len(back_first.held[1]) == 100 and len(back_first.held[2]) == 0
