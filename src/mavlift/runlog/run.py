"""A run folder: ``flight.tlog`` (all MAVLink traffic), ``control.csv`` (one row per control step),
``summary.json`` (resolved config, versions, outcome, metrics) and the scenario file as given.

Everything is written as it happens, in whole records: the CSV is written a batch of complete rows at a
time and flushed after each batch (the mission runner hands over a batch every 0.1 s of flight and at
every status line), and the tlog every ``Fleet.log_flush_s`` (50 ms) of the loop and at close
(``TlogWriter``), so a killed run leaves both valid up to their last complete record. ``summary.json`` is
written to a temporary name and renamed, so it is either the previous complete version or the new one.
"""

from __future__ import annotations

import array
import csv
import io
import json
import math
import os
import platform
import shutil
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from mavlift import __version__
from mavlift.model.params import FloatArray
from mavlift.runlog.tlog import TlogWriter


def default_run_dir(config_name: str, root: Path = Path("runs")) -> Path:
    return root / f"{time.strftime('%Y%m%d-%H%M%S')}-{config_name}"


def software_versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"mavlift": __version__, "python": platform.python_version()}
    for pkg in ("numpy", "scipy", "numba", "pymavlink", "mavsdk"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if hasattr(obj, "tolist"):
        return _jsonable(obj.tolist())
    if hasattr(obj, "name") and hasattr(obj, "value"):  # enums
        return obj.name
    return obj


class RunFolder:
    """Creates the folder and owns its files for the length of one run."""

    def __init__(self, path: Path, *, config_file: Path | None = None, tlog: bool = True) -> None:
        self.path = path
        path.mkdir(parents=True, exist_ok=True)
        self.tlog = TlogWriter(path / "flight.tlog") if tlog else None
        self._csv_fh: TextIO | None = None
        self._csv: Any = None
        self._columns: Sequence[str] = ()
        self._formats: dict[tuple[type, ...], tuple[str, tuple[int, ...]]] = {}
        self._csv_name = "control.csv"
        self.rows = 0
        if config_file is not None and config_file.is_file():
            shutil.copyfile(config_file, path / ("scenario" + config_file.suffix))

    def start_csv(self, columns: Sequence[str], name: str = "control.csv") -> None:
        self._columns = list(columns)
        self._csv_name = name
        self._csv_fh = open(self.path / name, "w", newline="", buffering=1)  # noqa: SIM115 - lives for the run
        self._csv = csv.writer(self._csv_fh)
        self._csv.writerow(self._columns)
        self._csv_fh.flush()

    def row(self, values: Sequence[float | int | str]) -> None:
        """One control step; flushed at once so a killed run keeps every complete row."""
        self.write_rows([values])

    def write_rows(self, rows: Sequence[Sequence[float | int | str]]) -> None:
        """Several control steps in one write, then flushed: whole lines only reach the file."""
        if self._csv is None or self._csv_fh is None:
            raise RuntimeError("start_csv() first")
        lines = []
        for values in rows:
            if len(values) != len(self._columns):
                raise ValueError(f"control.csv row has {len(values)} values for {len(self._columns)} columns")
            lines.append(self._line(values))
        self._csv_fh.write("".join(lines))
        self._csv_fh.flush()
        self.rows += len(lines)

    def _line(self, values: Sequence[float | int | str]) -> str:
        # One %-format per row (floats as %.9g), cached per row shape (the types of its values), costs a
        # fraction of formatting each value and csv.writer. A text value that would need CSV quoting goes
        # through csv's own quoting instead.
        key = tuple(map(type, values))
        entry = self._formats.get(key)
        if entry is None:
            fmt = ",".join("%.9g" if issubclass(t, float) else "%s" for t in key) + "\r\n"
            entry = self._formats[key] = (fmt, tuple(k for k, t in enumerate(key) if issubclass(t, str)))
        fmt, text_at = entry
        for k in text_at:
            v = values[k]
            assert isinstance(v, str)
            if not v or any(c in v for c in ',"\r\n'):
                buf = io.StringIO()
                csv.writer(buf).writerow([f"{x:.9g}" if isinstance(x, float) else x for x in values])
                return buf.getvalue()
        return fmt % tuple(values)

    def read_rows(self, n_columns: int, phase: str) -> FloatArray:
        """The first ``n_columns`` of every control.csv row whose last column is ``phase``, as an (n, n_columns)
        array: what the summary scores, read back so that a long run need not hold its history in memory."""
        if self._csv_fh is not None:
            self._csv_fh.flush()
        flat = array.array("d")
        with open(self.path / self._csv_name, newline="") as fh:
            rd = csv.reader(fh)
            next(rd, None)
            for r in rd:
                if r and r[-1] == phase:
                    flat.extend(float(x) for x in r[:n_columns])
        return np.frombuffer(flat, dtype=float).reshape(-1, n_columns).copy()

    def write_summary(self, summary: Mapping[str, Any]) -> Path:
        """summary.json, atomically (temp file + rename); non-finite floats become null."""
        return self.write_json("summary.json", summary)

    def write_json(self, name: str, data: Mapping[str, Any]) -> Path:
        final = self.path / name
        tmp = final.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(_jsonable(data), indent=2) + "\n")
        os.replace(tmp, final)
        return final

    def close(self) -> None:
        if self._csv_fh is not None:
            self._csv_fh.close()
            self._csv_fh = None
            self._csv = None
        if self.tlog is not None:
            self.tlog.close()
