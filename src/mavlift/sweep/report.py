"""The sweep's end-of-run table: per axis and value, the success rate and the metrics' medians with their
spreads (10th-90th percentile), from the store's rows; and the worst runs with their folders."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: The metrics of the table: store column, heading.
TABLE_METRICS: tuple[tuple[str, str], ...] = (
    ("peak_swing_deg", "peak swing [deg]"),
    ("rms_swing_deg", "RMS swing [deg]"),
    ("final_error_m", "final error [m]"),
)


@dataclass(frozen=True)
class Spread:
    """Median and the 10th / 90th percentiles of the finite values (None: no value)."""

    n: int
    median: float | None
    p10: float | None
    p90: float | None

    def cell(self, fmt: str = ".3g") -> str:
        if self.median is None:
            return "-"
        assert self.p10 is not None and self.p90 is not None
        return f"{self.median:{fmt}} [{self.p10:{fmt}}, {self.p90:{fmt}}]"


def spread(values: Sequence[Any]) -> Spread:
    a = np.array([float(v) for v in values if isinstance(v, int | float) and np.isfinite(v)])
    if not a.size:
        return Spread(0, None, None, None)
    return Spread(int(a.size), float(np.median(a)), float(np.percentile(a, 10)), float(np.percentile(a, 90)))


def value_key(v: Any) -> str:
    return json.dumps(v) if not isinstance(v, str) else v


@dataclass(frozen=True)
class AxisRow:
    axis: str
    value: str
    runs: int
    failed: int
    success_rate: float
    metrics: Mapping[str, Spread]


def axis_rows(rows: Sequence[Mapping[str, Any]], axes: Sequence[str]) -> list[AxisRow]:
    """One row per (axis, value) over the store's ``rows`` (every run, failed ones count against success)."""
    out = []
    for axis in axes:
        groups: dict[str, list[Mapping[str, Any]]] = {}
        for r in rows:
            groups.setdefault(value_key(r["values"].get(axis)), []).append(r)
        for val, rs in groups.items():
            done = [r for r in rs if r["status"] == "done"]
            out.append(AxisRow(axis, val, len(rs), len(rs) - len(done),
                               sum(bool(r["success"]) for r in rs) / len(rs),
                               {c: spread([r.get(c) for r in done]) for c, _ in TABLE_METRICS}))  # fmt: skip
    return out


def axis_table(rows: Sequence[Mapping[str, Any]], axes: Sequence[str]) -> str:
    """The per-axis table as text (median [p10, p90] of each metric)."""
    body = axis_rows(rows, axes)
    head = ["axis", "value", "runs", "failed", "success", *(h for _, h in TABLE_METRICS)]
    cells = [[b.axis, b.value, str(b.runs), str(b.failed), f"{b.success_rate:.0%}",
              *(b.metrics[c].cell() for c, _ in TABLE_METRICS)] for b in body]  # fmt: skip
    if not axes:
        done = [r for r in rows if r["status"] == "done"]
        n = max(len(rows), 1)
        cells = [["(all)", "", str(len(rows)), str(len(rows) - len(done)),
                  f"{sum(bool(r['success']) for r in rows) / n:.0%}",
                  *(spread([r.get(c) for r in done]).cell() for c, _ in TABLE_METRICS)]]  # fmt: skip
    widths = [max(len(x) for x in col) for col in zip(head, *cells, strict=True)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in cells]
    lines.append("metrics: median [10th, 90th percentile] over the runs that ended with a verdict; success: "
                 "COMPLETE (offline: settled within 5 cm), failed runs count as not successful")  # fmt: skip
    return "\n".join(lines)


def worst_runs(rows: Sequence[Mapping[str, Any]], n: int = 5) -> list[Mapping[str, Any]]:
    """The failed runs first, then the unsuccessful, then by peak swing, largest first."""

    def badness(r: Mapping[str, Any]) -> tuple[int, int, float]:
        sw = r.get("peak_swing_deg")
        return (r["status"] == "failed", not r["success"], float(sw) if isinstance(sw, int | float) else 0.0)

    return sorted(rows, key=badness, reverse=True)[:n]


def worst_table(rows: Sequence[Mapping[str, Any]], n: int = 5) -> str:
    lines = ["worst runs:"]
    for r in worst_runs(rows, n):
        verdict = r["exit_status"] or "FAILED"
        sw = r.get("peak_swing_deg")
        sw_s = f"{sw:.1f} deg" if isinstance(sw, int | float) else "-"
        vals = ", ".join(f"{k}={v}" for k, v in r["values"].items())
        lines.append(f"  {r['run_id']} {verdict} peak swing {sw_s} ({vals}) {r['run_dir'] or ''}"
                     + (f": {r['reason']}" if r["reason"] and not r["success"] else ""))  # fmt: skip
    return "\n".join(lines)
