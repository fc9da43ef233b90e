"""The results store of a sweep: one SQLite file (``sweep.sqlite`` in the sweep folder), one row per run.

SQLite from the standard library: no new dependency, one file to copy, readable with any SQLite client
(``sqlite3 sweep.sqlite 'select * from runs'``). The journal is WAL with ``synchronous = FULL`` and each row is
written in one transaction of its own as its run finishes, by the one process that drives the sweep (the
workers never write it): a Ctrl-C or a SIGKILL of that process leaves every row written before it whole and
none half-written.

A row holds the run's values as JSON and, flattened, one column per axis (``ax_params_m3``); its ``status``
("done": the run ended with a verdict of its own, whatever it was; "failed": it never did, ``reason`` says
why); the verdict (``exit_status``) and ``success``; the metrics (``METRIC_COLUMNS``) and every metric as JSON;
wall time, host, run folder, attempts. ``--resume`` skips the runs whose row is "done" and runs the failed
ones again.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

STORE_NAME = "sweep.sqlite"

#: Metric columns: name -> SQLite type. Units in the names; swing is the largest of |th1|, |th2|, |th3|.
METRIC_COLUMNS: dict[str, str] = {
    "final_error_m": "REAL",  # the larger of the two vehicles' final position errors [m]
    "peak_swing_deg": "REAL",  # peak of max(|th1|, |th2|, |th3|) [deg]
    "rms_swing_deg": "REAL",  # RMS over the samples of the RMS of th1..th3 [deg]
    "peak_th3_deg": "REAL",  # the payload's peak |th3| [deg]
    "settle_s": "REAL",  # settling time into the mission's band (offline: the 5 cm band) [s]
    "swing_source": "TEXT",  # "truth" (the 3-D plant's truth log), "bridge" (control.csv), "offline"
}


@dataclass(frozen=True)
class RunRow:
    """One run's record (the module docstring); ``metrics``: everything measured, as JSON-able values."""

    run_id: str
    values: Mapping[str, Any]
    status: str  # "done" | "failed"
    exit_status: str | None = None
    success: bool = False
    reason: str = ""
    metrics: Mapping[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    host: str = ""
    run_dir: str = ""
    attempts: int = 1

    def __post_init__(self) -> None:
        if self.status not in ("done", "failed"):
            raise ValueError(f"status must be 'done' or 'failed', got {self.status!r}")

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


_BASE_COLUMNS = (
    "run_id TEXT PRIMARY KEY, sweep TEXT, values_json TEXT NOT NULL, status TEXT NOT NULL, exit_status TEXT, "
    "success INTEGER, reason TEXT, metrics_json TEXT, wall_s REAL, host TEXT, run_dir TEXT, attempts INTEGER, "
    "finished_at REAL"
)


class ResultStore:
    """The store at ``path`` (created if absent), with a column for each of ``axis_columns``."""

    def __init__(self, path: Path, axis_columns: Sequence[str] = (), sweep: str = "") -> None:
        self.path = Path(path)
        self.sweep = sweep
        self.db = sqlite3.connect(self.path, isolation_level=None, timeout=30.0)
        self.db.execute("PRAGMA journal_mode = WAL")
        self.db.execute("PRAGMA synchronous = FULL")
        cols = ", ".join(f"{c} {t}" for c, t in METRIC_COLUMNS.items())
        self.db.execute(f"CREATE TABLE IF NOT EXISTS runs ({_BASE_COLUMNS}, {cols})")
        self.db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
        have = {r[1] for r in self.db.execute("PRAGMA table_info(runs)")}
        for c in axis_columns:
            if c not in have:
                self.db.execute(f'ALTER TABLE runs ADD COLUMN "{c}"')
        self.axis_columns = tuple(axis_columns)

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def set_meta(self, key: str, value: Any) -> None:
        with self._transaction():
            self.db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json.dumps(value)))

    def meta(self, key: str, default: Any = None) -> Any:
        row = self.db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return default if row is None else json.loads(row[0])

    def _transaction(self) -> _Tx:
        return _Tx(self.db)

    def write(self, row: RunRow, axis_values: Mapping[str, Any] | None = None) -> None:
        """Record ``row`` (replacing an earlier row of the same run) in one transaction. ``axis_values``: column ->
        value of the flattened axes (lists as JSON)."""
        cols: dict[str, Any] = {
            "run_id": row.run_id, "sweep": self.sweep, "values_json": json.dumps(dict(row.values), sort_keys=True),
            "status": row.status, "exit_status": row.exit_status, "success": int(row.success), "reason": row.reason,
            "metrics_json": json.dumps(dict(row.metrics), allow_nan=True), "wall_s": row.wall_s, "host": row.host,
            "run_dir": row.run_dir, "attempts": row.attempts, "finished_at": time.time(),
        }  # fmt: skip
        for c in METRIC_COLUMNS:
            v = row.metrics.get(c)
            cols[c] = v if v is None or isinstance(v, int | float | str) else json.dumps(v)
        for c, v in (axis_values or {}).items():
            cols[c] = v if v is None or isinstance(v, int | float | str) else json.dumps(v)
        names = ", ".join(f'"{c}"' for c in cols)
        marks = ", ".join("?" for _ in cols)
        with self._transaction():
            self.db.execute(f"INSERT OR REPLACE INTO runs ({names}) VALUES ({marks})", tuple(cols.values()))

    def write_many(self, rows: Iterable[tuple[RunRow, Mapping[str, Any]]]) -> None:
        for row, ax in rows:
            self.write(row, ax)

    def finished_ids(self) -> set[str]:
        """The runs recorded "done" (``--resume`` skips them)."""
        return {r[0] for r in self.db.execute("SELECT run_id FROM runs WHERE status = 'done'")}

    def rows(self) -> list[dict[str, Any]]:
        """Every row as a dict, ``values`` and ``metrics`` parsed."""
        cur = self.db.execute("SELECT * FROM runs ORDER BY finished_at")
        names = [d[0] for d in cur.description]
        out = []
        for rec in cur.fetchall():
            d = dict(zip(names, rec, strict=True))
            d["values"] = json.loads(d.pop("values_json"))
            d["metrics"] = json.loads(d.pop("metrics_json") or "{}")
            out.append(d)
        return out

    def count(self, status: str | None = None) -> int:
        if status is None:
            return int(self.db.execute("SELECT COUNT(*) FROM runs").fetchone()[0])
        return int(self.db.execute("SELECT COUNT(*) FROM runs WHERE status = ?", (status,)).fetchone()[0])


class _Tx:
    """``BEGIN IMMEDIATE`` ... ``COMMIT`` (``ROLLBACK`` on an exception, a KeyboardInterrupt too)."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self.db = db

    def __enter__(self) -> None:
        self.db.execute("BEGIN IMMEDIATE")

    def __exit__(self, exc_type: object, *rest: object) -> None:
        self.db.execute("ROLLBACK" if exc_type is not None else "COMMIT")


def open_store(path: Path) -> ResultStore:
    """An existing store, to read (``mavlift plot SWEEP_DIR``); ``FileNotFoundError`` if there is none."""
    if not Path(path).exists():
        raise FileNotFoundError(2, "no sweep results store", str(path))
    return ResultStore(path)
