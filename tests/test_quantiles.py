"""``common.quantiles``: numpy's percentiles, exactly, with and without a partition."""

from __future__ import annotations

import numpy as np
import pytest

from common.quantiles import percentiles, sorted_percentiles

QS = (0, 1, 25, 33.3, 50, 75, 99, 99.9, 100)


def _samples(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(n)
    return [rng.normal(100.0, 30.0, n), rng.integers(0, 4, n).astype(float), np.full(n, 7.5),
            np.abs(rng.normal(0.1, 0.01, n))]  # fmt: skip


@pytest.mark.parametrize("n", [1, 2, 3, 10, 99, 100, 101, 1000, 4321, 19_999])
def test_percentiles_are_numpys_bit_for_bit(n: int) -> None:
    """The status's and the sweep's cheap percentiles must be the numbers ``np.percentile``
    gives, exactly; the partitioning one leaves its input alone."""
    for a in _samples(n):
        before = a.copy()
        ref = [float(v) for v in np.percentile(a, QS)]
        assert percentiles(a, QS) == ref
        assert np.array_equal(a, before)  # not sorted in place
        assert sorted_percentiles(np.sort(a), QS) == ref


@pytest.mark.parametrize("n", [1, 2, 101])
def test_nan_anywhere_gives_nan(n: int) -> None:
    a = np.random.default_rng(n).normal(size=n)
    a[n // 2] = np.nan
    assert all(np.isnan(percentiles(a, (50, 99))))
    assert all(np.isnan(sorted_percentiles(np.sort(a), (50, 99))))
    assert all(np.isnan(np.percentile(a, (50, 99))))
