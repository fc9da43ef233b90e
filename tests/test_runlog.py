"""The run folder's CSV writer: the fast per-row format must write exactly what csv.writer would."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from mavlift.runlog.run import RunFolder


def _csv_writer_text(rows: list[list[object]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    for r in rows:
        w.writerow([f"{v:.9g}" if isinstance(v, float) else v for v in r])
    return buf.getvalue()


def test_rows_are_byte_identical_to_csv_writer_and_parse_back(tmp_path: Path) -> None:
    rf = RunFolder(tmp_path / "run", tlog=False)
    cols = ["t", "a", "b", "n", "phase"]
    rf.start_csv(cols)
    rng = np.random.default_rng(1)
    rows: list[list[object]] = [
        [float(rng.normal()), float(rng.normal()) * 1e-7, np.float64(rng.normal() * 1e9), 3, "fly"] for _ in range(30)
    ]
    rows += [
        [0.1, math.inf, -0.0, True, "land"],
        [1.0, 2.0, 3.0, 4, 'needs "quoting", here'],  # falls back to csv's quoting
        [1.0, 2.0, 3.0, 4, ""],
        [1.0, 2.0, 3.0, 4, "line\nbreak"],
    ]
    rf.write_rows(rows[:10])
    rf.write_rows(rows[10:])
    rf.close()
    text = (tmp_path / "run" / "control.csv").read_bytes().decode()
    assert text == _csv_writer_text([cols, *rows])
    with (tmp_path / "run" / "control.csv").open(newline="") as fh:
        back = list(csv.reader(fh))
    assert back[0] == cols and len(back) == len(rows) + 1
    assert back[-3][-1] == 'needs "quoting", here' and back[-1][-1] == "line\nbreak"
    assert math.isclose(float(back[1][1]), float(rows[0][1]), rel_tol=1e-8)  # %.9g: 9 significant digits
