"""Statistics written to stats.json equal numpy's over the same values."""

import numpy as np

from transforms.stats import QUANTILES, image_stats, vector_stats


def test_image_stats_from_histograms_equal_numpy_on_the_pixels():
    rng = np.random.default_rng(7)
    samples = [rng.integers(10, 240, (31, 47, 3), dtype=np.uint8) for _ in range(4)]
    samples[1][..., 2] = 3  # a channel with a different range
    stats = image_stats(samples)
    pixels = np.concatenate([s.reshape(-1, 3) for s in samples]).astype(np.float64) / 255.0
    np.testing.assert_allclose(np.ravel(stats["mean"]), pixels.mean(0), atol=1e-12)
    np.testing.assert_allclose(np.ravel(stats["std"]), pixels.std(0), atol=1e-12)
    np.testing.assert_allclose(np.ravel(stats["min"]), pixels.min(0))
    np.testing.assert_allclose(np.ravel(stats["max"]), pixels.max(0))
    for q in QUANTILES:
        np.testing.assert_allclose(
            np.ravel(stats[f"q{round(q * 100):02d}"]), np.quantile(pixels, q, axis=0), atol=1e-12
        )
    assert np.shape(stats["mean"]) == (3, 1, 1) and stats["count"] == [4]


def test_vector_stats_leave_masked_values_out():
    values = np.array([[1.0, 5.0], [3.0, 100.0], [5.0, 7.0]])
    mask = np.array([[True, True], [True, False], [True, True]])
    stats = vector_stats(values, mask)
    assert stats["mean"] == [3.0, 6.0] and stats["max"] == [5.0, 7.0] and stats["count"] == [3, 2]


def test_weighted_statistics_equal_those_of_the_expanded_values():
    rng = np.random.default_rng(3)
    values = rng.normal(size=(300, 5))
    mask = rng.random((300, 5)) > 0.25
    weights = rng.integers(0, 7, 300)
    got = vector_stats(values, mask, weights)
    want = vector_stats(np.repeat(values, weights, axis=0), np.repeat(mask, weights, axis=0))
    for key in want:
        np.testing.assert_allclose(got[key], want[key], rtol=1e-12, atol=1e-12, err_msg=key)
    with np.testing.assert_raises(ValueError):
        vector_stats(values, mask, -weights - 1)


def test_histogram_stats_merge_by_adding_counts():
    from transforms.stats import histogram_stats, image_histogram

    rng = np.random.default_rng(11)
    a = [rng.integers(0, 256, (9, 16, 3), dtype=np.uint8) for _ in range(3)]
    b = [rng.integers(40, 90, (9, 16, 3), dtype=np.uint8) for _ in range(2)]
    merged = histogram_stats(image_histogram(a) + image_histogram(b), 5)
    assert merged == image_stats(a + b)
