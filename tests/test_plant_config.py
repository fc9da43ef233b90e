"""The plant's own parameters (``[plant]``, docs/config.md "The plant's own parameters"): the payload and cables
each default to ``[params]`` (the controller's model), a plant that differs from it reaches the offline simulator,
the paper-plant emulator and the 3-D plant as ``Scenario.params`` with ``[params]`` as the controller's
``nominal`` (the mechanism ``[nominal]`` and ``montecarlo --controller nominal`` use), and bad values are one line
naming the key (exit 2 from the CLI)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mavlift.config import ConfigError, load_scenario
from mavlift.sim import simulate

ROOT = Path(__file__).resolve().parents[1]
G1 = ROOT / "configs" / "paper_group1.toml"
PX4 = ROOT / "configs" / "px4_payload.toml"


def _with(tmp_path: Path, src: Path, old: str, new: str, name: str = "plant.toml") -> Path:
    text = src.read_text()
    assert old in text, f"test fixture out of date: {old!r} not in {src.name}"
    p = tmp_path / name
    p.write_text(text.replace(old, new, 1))
    return p


def _g1_plant(tmp_path: Path, table: str, name: str = "plant.toml") -> Path:
    p = tmp_path / name
    p.write_text(G1.read_text() + "\n[plant]\n" + table + "\n")
    return p


def test_the_plant_takes_its_own_payload_and_cables_and_the_controller_keeps_params(tmp_path: Path) -> None:
    with pytest.warns(UserWarning, match="z2d - l2 = 1.6 m"):  # the plant's cable 2 is 0.4 m longer
        s = load_scenario(_g1_plant(tmp_path, "m3 = 6.5\nl2 = 8.4"))
    model = load_scenario(G1).params
    assert s.controller_params == model  # the controller flies on [params]
    assert s.params == dataclasses.replace(model, m3=6.5, l2=8.4)  # the plant: [params] but for its own keys
    assert s.plant3d is None  # kind = "paper": the 7-DOF plant
    # No override: one set of parameters for both, as before.
    s0 = load_scenario(_g1_plant(tmp_path, 'kind = "paper"', "same.toml"))
    assert s0.nominal is None and s0.params == model


def test_plant_overrides_and_nominal_are_one_mechanism(tmp_path: Path) -> None:
    # The same perturbed plant said two ways: [plant] m3 with [params] the model, or [params] the plant with
    # [nominal] the model. The offline simulator flies both the same, and differently from the model's own plant.
    a = load_scenario(_g1_plant(tmp_path, "m3 = 6.5", "a.toml"))
    text = G1.read_text()
    assert "m3 = 5.0 " in text
    b_path = tmp_path / "b.toml"
    params_table = text[text.index("[params]") : text.index("[start]")]
    b_path.write_text(text.replace("m3 = 5.0 ", "m3 = 6.5 ", 1) + "\n" + params_table.replace("[params]", "[nominal]"))
    b = load_scenario(b_path)
    assert (a.params, a.controller_params) == (b.params, b.controller_params)
    short = {"duration_s": 5.0}
    ra, rb = simulate(a.with_(**short), "energy"), simulate(b.with_(**short), "energy")
    r0 = simulate(load_scenario(G1).with_(**short), "energy")
    assert np.array_equal(ra.q, rb.q)
    assert not np.allclose(ra.q, r0.q, atol=1e-3)  # the heavier payload is really flown


def test_simulate_records_the_plant_and_the_controllers_model(tmp_path: Path) -> None:
    import json

    cfg = _g1_plant(tmp_path, "m3 = 6.5")
    cfg.write_text(cfg.read_text().replace("duration_s = 100.0", "duration_s = 2.0"))
    out = tmp_path / "sim"
    r = subprocess.run([sys.executable, "-m", "mavlift", "simulate", str(cfg), "--law", "pd", "--out", str(out),
                        "--no-plots"], cwd=ROOT, capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())["config"]
    assert summary["params"]["m3"] == 6.5 and summary["nominal"]["m3"] == 5.0


def test_the_paper_plant_emulator_flies_the_plants_payload(tmp_path: Path) -> None:
    from sim_plant.server import build_plant
    from sim_plant.settings import EmulatorConfig

    plant = build_plant(load_scenario(_g1_plant(tmp_path, "m3 = 6.5")), EmulatorConfig())
    assert plant.params.m3 == 6.5  # type: ignore[attr-defined]


def test_the_3d_plant_table_round_trips(tmp_path: Path) -> None:
    table = (
        'kind = "3d"\nm3 = 0.65\nl1 = 0.9\nl2 = 1.1\npayload_inertia_kg_m2 = [0.1, 0.01, 0.1]\n'
        "air_density_kg_m3 = 1.2\nvehicle_cd = 1.3\nvehicle_area_m2 = [0.06, 0.07, 0.25]\npayload_cd = 1.1\n"
        "payload_area_m2 = [0.1, 0.03, 0.2]\n"
    )
    src = PX4.read_text()
    start = src.index("\n[plant]")
    end = src.index("\n[params]")
    p = tmp_path / "p.toml"
    p.write_text(src[:start] + "\n[plant]\n" + table + src[end:])
    with pytest.warns(UserWarning, match="z2d - l2"):  # the plant's unequal cables tilt its payload
        s = load_scenario(p)
    assert (s.params.m3, s.params.l1, s.params.l2) == (0.65, 0.9, 1.1)
    assert (s.controller_params.m3, s.controller_params.l1, s.controller_params.l2) == (0.5, 1.0, 1.0)
    spec = s.plant3d
    assert spec is not None and spec.payload_inertia_kg_m2 == (0.1, 0.01, 0.1)
    d = spec.drag
    assert (d.air_density_kg_m3, d.vehicle_cd, d.vehicle_area_m2, d.payload_cd, d.payload_area_m2) == (
        1.2, 1.3, (0.06, 0.07, 0.25), 1.1, (0.1, 0.03, 0.2),
    )  # fmt: skip
    assert spec.gps_std_m is None and spec.hook_below_m == 0.05  # keys not given: their defaults


@pytest.mark.parametrize(
    ("table", "field", "problem"),
    [
        ("m3 = -0.5", "plant.m3", "must be positive, got -0.5"),
        ("l1 = 0.0", "plant.l1", "must be positive, got 0.0"),
        ("m_3 = 0.6", "plant.m_3", "unknown key (did you mean m3?)"),
        ('kind = "3D"', "plant.kind", "(did you mean '3d'?)"),
        ("vehicle_cd = 1.0", "plant.vehicle_cd", 'a key of the 3-D plant (kind = "3d")'),
        ('kind = "3d"\nvehicle_cd = -1.0', "plant.vehicle_cd", "must be >= 0"),
        ('kind = "3d"\nvehicle_area_m2 = [0.05, 0.05]', "plant.vehicle_area_m2", "must be a list of 3 numbers"),
        ('kind = "3d"\npayload_inertia_kg_m2 = [0.1, 0.01, 0.5]', "plant.payload_inertia_kg_m2", "no rigid body"),
        ('kind = "3d"\npayload_inertia_kg_m2 = [0.1, 0.0, 0.1]', "plant.payload_inertia_kg_m2[1]", "must be > 0"),
        ('kind = "3d"\ndrag_n_s_m = 0.1', "plant.drag_n_s_m", "removed: drag is quadratic in airspeed"),
        ('kind = "3d"\nmodel = "3d"', "plant.model", "the old name of plant.kind; give only kind"),
    ],
)  # fmt: skip
def test_a_bad_plant_value_is_named_in_one_line(tmp_path: Path, table: str, field: str, problem: str) -> None:
    p = _g1_plant(tmp_path, table)
    with pytest.raises(ConfigError) as err:
        load_scenario(p)
    msg = str(err.value)
    assert msg.startswith(f"{p}: {field}: ") and problem in msg and "\n" not in msg, msg


def test_the_old_name_of_kind_still_picks_the_3d_plant(tmp_path: Path) -> None:
    s = load_scenario(_with(tmp_path, PX4, 'kind = "3d"', 'model = "3d"'))
    assert s.plant3d is not None


def test_plant_overrides_with_nominal_are_refused(tmp_path: Path) -> None:
    text = G1.read_text()
    params_table = text[text.index("[params]") : text.index("[start]")]
    p = tmp_path / "both.toml"
    p.write_text(text + "\n" + params_table.replace("[params]", "[nominal]") + "\n[plant]\nm3 = 6.0\n")
    with pytest.raises(ConfigError, match=r"plant\.m3: .*not both"):
        load_scenario(p)


def test_a_bad_plant_value_exits_2_from_the_cli_and_the_px4_simulator(tmp_path: Path, capsys) -> None:
    # Both command lines in-process (a subprocess each costs seconds of start-up): exit 2, one line, no traceback.
    from mavlift.cli import main as mavlift_main
    from sim_plant.px4_sim.__main__ import main as px4_sim_main

    bad = _with(tmp_path, PX4, 'kind = "3d"', 'kind = "3d"\nm3 = -0.65')
    for run in (lambda: mavlift_main(["simulate", str(bad), "--out", str(tmp_path / "o")]),
                lambda: px4_sim_main([str(bad), "--instance", "30"])):  # fmt: skip
        assert run() == 2
        err = capsys.readouterr().err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "plant.m3: must be positive, got -0.65" in lines[0] and "Traceback" not in err


def test_the_emulators_3d_physics_keys_override_the_scenarios_and_default_to_them(tmp_path: Path) -> None:
    pytest.importorskip("mujoco", reason="the 3-D plant needs the mujoco wheel (pip install -e '.[payload3d]')")
    from sim_plant.config import load_emulator_config
    from sim_plant.server import build_plant

    scenario = load_scenario(_with(tmp_path, PX4, "wind_enu_m_s = [0.0, 0.0, 0.0]",
                                   "wind_enu_m_s = [1.0, 0.0, 0.0]\nvehicle_cd = 1.3"))  # fmt: skip
    emu = tmp_path / "emu.toml"
    emu.write_text('[plant]\nkind = "3d"\npayload_cd = 0.8\n')
    world = build_plant(scenario, load_emulator_config(emu)).world  # type: ignore[attr-defined]
    assert world.params.wind.mean_enu_m_s == (1.0, 0.0, 0.0)  # the scenario's, not given here
    assert world.params.drag.vehicle_cd == 1.3 and world.params.drag.payload_cd == 0.8  # scenario's, then this file's
    emu.write_text('[plant]\nkind = "3d"\nwind_enu_m_s = [0.0, 3.0, 0.0]\n')
    world = build_plant(scenario, load_emulator_config(emu)).world  # type: ignore[attr-defined]
    assert world.params.wind.mean_enu_m_s == (0.0, 3.0, 0.0)
