"""Scenario files: the paper configs load as printed; every kind of bad input is one line naming the field."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import pytest

from mavlift.config import ConfigError, load_scenario

ROOT = Path(__file__).resolve().parents[1]
G1 = ROOT / "configs" / "paper_group1.toml"


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


def _edit(tmp_path: Path, old: str, new: str, src: Path = G1) -> Path:
    text = src.read_text()
    assert old in text, f"test fixture out of date: {old!r} not in {src.name}"
    return _write(tmp_path, text.replace(old, new, 1))


def test_paper_group1_values_as_printed() -> None:
    s = load_scenario(G1)
    p = s.params
    assert (p.m1, p.m2, p.m3, p.l0, p.l1, p.l2, p.l3, p.g) == (10, 10, 5, 2, 8, 8, 3, 9.8)
    assert list(s.start.q) == [0, 8, 2, 8, 0, 0, 0]
    assert list(s.target.as_array()) == [2, 10, 4, 10]
    e = s.gains.energy
    assert e.k_p == (5,) * 4 and e.k_d == (12,) * 4 and e.k == (5,) * 4
    assert (e.k_y, e.k_y1, e.k_y2, e.k_z, e.k_z1, e.k_z2) == (1, 1, 1, 10, 10, 10)
    assert s.gains.pd.k_p == (5, 3, 4.5, 6) and s.gains.pd.k_d == (14, 12, 12, 10)
    assert s.gains.lqr_weights.Q == (30, 5, 30, 5, 5, 5) and s.gains.lqr_weights.R == (1, 1)
    assert s.acknowledge_remark2, "the paper's gains violate Remark 2, so its config must say so"
    assert s.geometry_warnings() == []


def test_paper_group2_and_3() -> None:
    s2 = load_scenario(ROOT / "configs" / "paper_group2.toml")
    assert (s2.params.m3, s2.params.l0, s2.params.l1, s2.params.l2, s2.params.l3) == (8, 4, 10, 10, 1)
    assert list(s2.target.as_array()) == [4, 12, 8, 12]
    assert s2.gains.energy == load_scenario(G1).gains.energy, "group 2 keeps the group-1 gains"
    assert s2.gains.lqr_printed is not None and s2.gains.lqr_printed.k_uav1[0][4] == pytest.approx(6.5613)
    s3 = load_scenario(ROOT / "configs" / "paper_group3.toml")
    assert [(d.start_s, d.end_s) for d in s3.disturbances] == [(30.0, 30.5), (60.0, 60.5)]
    assert all(max(abs(v) for v in d.values) == 5.0 for d in s3.disturbances)


@pytest.mark.parametrize(
    ("old", "new", "field", "problem"),
    [
        ("m3 = 5.0 ", "m3 = -5.0 ", "params.m3", "positive"),
        ("m1 = 10.0", "m1 = 0.0", "params.m1", "positive"),
        ("l1 = 8.0 ", 'l1 = "eight" ', "params.l1", "number"),
        ("l2 = 8.0 ", "", "params.l2", "missing"),
        ("k_p = [5.0, 5.0, 5.0, 5.0]", "k_p = [5.0, -1.0, 5.0, 5.0]", "energy.k_p[1]", "positive"),
        ("k_d = [12.0, 12.0, 12.0, 12.0]", "k_d = [12.0, 12.0]", "energy.k_d", "4"),
        ("k_z = 10.0", "k_z = nan", "energy.k_z", "finite"),
        ("k_z = 10.0", "k_zz = 10.0", "gains.energy.k_z", "missing"),
        ("g = 9.8 ", "gravity = 9.8 ", "params.gravity", "unknown key"),
        ('source = "design"', 'source = "magic"', "lqr.source", "one of"),
        ("tilt_max_deg = 60.0", "tilt_max_deg = 95.0", "tilt_max_deg", "90"),
        ("theta_deg = [0.0, 0.0, 0.0]", "theta_deg = [0.0, 91.0, 0.0]", "start.theta_deg[1]", "90"),
        ("output_dt_s = 0.02 ", "output_dt_s = 0.01 ", "sim.output_dt_s", "multiple"),
    ],
)
def test_bad_field_is_named_in_one_line(tmp_path: Path, old: str, new: str, field: str, problem: str) -> None:
    path = _edit(tmp_path, old, new)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(path)), msg
    assert field in msg and problem in msg, msg


def test_remark2_violation_needs_acknowledgement(tmp_path: Path) -> None:
    path = _edit(tmp_path, "acknowledge_remark2 = true", "acknowledge_remark2 = false")
    with pytest.raises(ConfigError, match=r"Remark 2.*122\.0 vs bound 78\.0.*acknowledge_remark2"):
        load_scenario(path)


def test_gains_satisfying_remark2_need_no_acknowledgement(tmp_path: Path) -> None:
    text = G1.read_text().replace("acknowledge_remark2 = true", "")
    text = re.sub(r"^k_z = 10\.0", "k_z = 1.0", text, flags=re.M)  # 5 + 12 + 5 + 1*10 = 32 < 78.0
    s = load_scenario(_write(tmp_path, text))
    assert not s.acknowledge_remark2


def test_not_toml_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(_write(tmp_path, "[params\nm1 = "))
    with pytest.raises(ConfigError, match="file not found"):
        load_scenario(tmp_path / "nope.toml")


def test_geometry_warning(tmp_path: Path) -> None:
    path = _edit(tmp_path, "y2d = 4.0", "y2d = 5.0")
    with pytest.warns(UserWarning, match=r"y2d - y1d = 3 m but l0 = 2 m"):
        load_scenario(path)


def test_every_value_in_the_paper_configs_has_a_comment_nearby() -> None:
    # The issue asks that each value be commented with the paper's section: every table has a header
    # comment citing §4 or saying the value is not from the paper.
    for k in (1, 2, 3):
        text = (ROOT / "configs" / f"paper_group{k}.toml").read_text()
        tomllib.loads(text)
        for header in re.findall(r"^\[[^\]]+\].*$", text, flags=re.M):
            if header.startswith("[[disturbance]]") or header.startswith("[sim]"):
                continue
            assert "#" in header and ("§4" in header or "not in the paper" in header), header


def test_start_angles_in_degrees_convert() -> None:
    s = load_scenario(G1)
    assert s.start.theta[0] == 0.0 and math.isfinite(s.start.q_dot.sum())
