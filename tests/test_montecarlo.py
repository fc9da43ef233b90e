"""Monte Carlo over plant parameters: draws, the two controller assumptions, the CLI's files."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from mavlift.config import load_scenario
from mavlift.sim.montecarlo import draw_scenarios, parse_spread, run_montecarlo

ROOT = Path(__file__).resolve().parents[1]
G1 = load_scenario(ROOT / "configs" / "paper_group1.toml")


def test_parse_spread() -> None:
    assert parse_spread("m3=0.3, l1=0.2") == {"m3": 0.3, "l1": 0.2}
    for bad, needle in (("m3", "NAME=FRACTION"), ("mass=0.1", "unknown parameter"), ("m3=x", "not a number"),
                        ("m3=2", "[0, 0.9]"), ("", "at least one")):  # fmt: skip
        with pytest.raises(ValueError, match=needle.replace("[", r"\[")):
            parse_spread(bad)


def test_draws_stay_in_the_spread_and_the_controller_assumption_is_honoured() -> None:
    known = draw_scenarios(G1, 50, {"m3": 0.3}, seed=4)
    nominal = draw_scenarios(G1, 50, {"m3": 0.3}, seed=4, known_params=False)
    m3 = [s.params.m3 for s in known]
    assert all(3.5 - 1e-12 <= v <= 6.5 + 1e-12 for v in m3) and max(m3) - min(m3) > 2.0
    assert [s.params.m3 for s in nominal] == m3, "the same seed draws the same plants"
    assert all(s.controller_params.m3 == s.params.m3 for s in known)
    assert all(s.controller_params.m3 == G1.params.m3 for s in nominal)
    assert all(s.params.l1 == G1.params.l1 for s in known), "only the named parameters move"


def test_unknown_payload_mass_leaves_a_height_offset_known_does_not() -> None:
    # No law of the paper has integral action: a heavier payload than the controller assumes sags.
    s = G1.with_(duration_s=40.0)
    known = run_montecarlo(s, "energy", 6, {"m3": 0.3}, seed=1)
    nominal = run_montecarlo(s, "energy", 6, {"m3": 0.3}, seed=1, known_params=False)
    assert all(x.success for x in known)
    heavy = [x for x in nominal if x.params["m3"] > G1.params.m3 * 1.1]
    assert heavy and all(not x.success and x.final_error_m > 0.05 for x in heavy)


def test_cli_writes_samples_and_summary(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "mavlift", "montecarlo", str(ROOT / "configs/paper_group1.toml"),
                        "--n", "6", "--law", "all", "--out", str(tmp_path / "mc")],
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader((tmp_path / "mc" / "samples.csv").open()))
    assert len(rows) == 24 and {row["law"] for row in rows} == {"energy", "energy-basic", "pd", "lqr"}
    summary = json.loads((tmp_path / "mc" / "summary.json").read_text())
    assert set(summary["laws"]) == {"energy", "energy-basic", "pd", "lqr"}
    assert (tmp_path / "mc" / "distributions.png").read_bytes()[:4] == b"\x89PNG"
    bad = subprocess.run([sys.executable, "-m", "mavlift", "montecarlo", str(ROOT / "configs/paper_group1.toml"),
                          "--spread", "mass=0.1"], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert bad.returncode == 2 and "unknown parameter 'mass'" in bad.stderr and "Traceback" not in bad.stderr
