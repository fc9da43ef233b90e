"""The loop's latency statistics in constant memory.

Every control step adds one latency (telemetry taken off the socket -> both setpoints sent). Kept as samples,
that was 8 bytes a step: 72 MB over a 10-hour hold at 250 Hz. A histogram of 1 us bins up to 20 ms keeps
the percentiles to within a bin, in 160 kB whatever the length of the run; the rare latency beyond the
histogram is kept exactly.
"""

from __future__ import annotations

import array
import math


class LatencyHistogram:
    """Latencies [s] binned ``bin_s`` wide up to ``span_s``; what lies beyond is kept as samples."""

    def __init__(self, bin_s: float = 1e-6, span_s: float = 0.02) -> None:
        if not (bin_s > 0 and span_s > bin_s):
            raise ValueError(f"bin_s must be positive and below span_s, got {bin_s!r}, {span_s!r}")
        self.bin_s = bin_s
        self._counts = array.array("q", bytes(8 * math.ceil(span_s / bin_s)))
        self._beyond: list[float] = []
        self.n = 0
        self.max_s = -math.inf

    def add(self, latency_s: float) -> None:
        k = int(latency_s / self.bin_s) if latency_s > 0.0 else 0
        if k < len(self._counts):
            self._counts[k] += 1
        else:
            self._beyond.append(latency_s)
        self.n += 1
        if latency_s > self.max_s:
            self.max_s = latency_s

    def _order_statistic(self, i: int) -> float:
        """The i-th smallest latency (0-based), to within half a bin: the middle of its bin."""
        seen = 0
        for k, c in enumerate(self._counts):
            seen += c
            if seen > i:
                return (k + 0.5) * self.bin_s
        return sorted(self._beyond)[i - seen]

    def percentile(self, q: float) -> float:
        """The q-th percentile [s] as numpy's default (linear between order statistics), to within a bin."""
        if self.n == 0:
            raise ValueError("no latencies")
        r = q / 100.0 * (self.n - 1)
        i = int(r)
        lo = self._order_statistic(i)
        if i + 1 >= self.n:
            return min(lo, self.max_s)
        hi = self._order_statistic(i + 1)
        return min(lo + (r - i) * (hi - lo), self.max_s)

    def summary_ms(self) -> dict[str, float] | None:
        """p50, p99, max [ms] and the count, as summary.json's ``loop_latency_ms`` (None: no steps)."""
        if self.n == 0:
            return None
        return {"p50": self.percentile(50) * 1e3, "p99": self.percentile(99) * 1e3, "max": self.max_s * 1e3,
                "n": float(self.n)}  # fmt: skip
