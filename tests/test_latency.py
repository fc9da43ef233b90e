"""The loop latency statistics: percentiles to within a bin of numpy's, in constant memory."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from mavlift.offboard.latency import LatencyHistogram


@pytest.mark.parametrize("seed", [0, 1])
def test_percentiles_match_numpy_to_within_a_bin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    # A loop latency's shape: a body near 0.2 ms, a tail to a few ms, a few stalls beyond the histogram.
    xs = np.concatenate((rng.gamma(4.0, 0.05e-3, 20000), rng.uniform(1e-3, 5e-3, 200), [0.0, 0.03, 0.25]))
    rng.shuffle(xs)
    h = LatencyHistogram()
    for x in xs:
        h.add(float(x))
    for q in (0, 1, 50, 90, 99, 99.9, 100):
        assert abs(h.percentile(q) - np.percentile(xs, q)) <= h.bin_s, q
    s = h.summary_ms()
    assert s is not None and s["n"] == xs.size and s["max"] == pytest.approx(250.0)


def test_one_sample_and_none() -> None:
    h = LatencyHistogram()
    assert h.summary_ms() is None
    h.add(0.4e-3)
    assert h.percentile(50) == pytest.approx(0.4e-3, abs=h.bin_s) and h.percentile(99) <= h.max_s


def test_memory_does_not_grow_with_the_number_of_steps() -> None:
    h = LatencyHistogram()
    size = sys.getsizeof(h._counts)
    for k in range(200_000):  # 13 min of a 250 Hz loop
        h.add((k % 5000) * 1e-6)
    assert sys.getsizeof(h._counts) == size and not h._beyond
