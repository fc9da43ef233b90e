"""Config checks in one place (issue 13 item 7): every command reads a file through the same checks, and a
typo or a renamed key is named with the key it was meant to be, in every table of both dialects (scenario
and mission files, the emulator's own file). Through the CLI: exit 2, one line, no traceback."""

from __future__ import annotations

import subprocess
import sys
import tomllib
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from cli_inprocess import mavlift_in_process
from test_fuzz_config import toml_document

from mavlift.config import ConfigError, load_mission, load_scenario
from mavlift.config.files import did_you_mean
from sim_plant.config import load_emulator_config

ROOT = Path(__file__).resolve().parents[1]
G1 = ROOT / "configs" / "paper_group1.toml"
G3 = ROOT / "configs" / "paper_group3.toml"
PX4 = ROOT / "configs" / "px4_sitl.toml"
EMU = ROOT / "configs" / "emulator.toml"
#: Tables whose keys are data (PX4 parameter names, MAVLink stream names), not a fixed set.
FREE_TABLES = {"autopilot.params", "telemetry.api", "telemetry.gcs"}


def _cli(*args: str, module: str = "mavlift", cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    """``mavlift`` in-process (``cli_inprocess``: the same exit code and stderr, without a second of imports);
    the emulator's own command line as a process."""
    if module == "mavlift":
        return mavlift_in_process(*args, cwd=cwd)
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, cwd=cwd,
                          timeout=120)  # fmt: skip


def _one_line_exit_2(p: subprocess.CompletedProcess[str]) -> str:
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert "Traceback" not in p.stderr, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    return lines[0]


def test_a_renamed_required_key_names_both_keys_through_the_cli(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    text = G1.read_text()
    assert "\nm3 = 5.0 " in text
    p.write_text(text.replace("\nm3 = 5.0 ", "\nm_3 = 5.0 ", 1))
    r = _cli("simulate", str(p), "--out", str(tmp_path / "never"))
    assert _one_line_exit_2(r) == f"mavlift: error: {p}: params.m3: missing (found unknown key m_3: did you mean m3?)"
    assert not (tmp_path / "never").exists()


def test_a_misspelt_optional_key_is_named_with_the_key_it_was_meant_to_be(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(G1.read_text().replace("duration_s = 100.0", "duraton_s = 100.0", 1))
    line = _one_line_exit_2(_cli("simulate", str(p), "--out", str(tmp_path / "never")))
    assert line == f"mavlift: error: {p}: sim.duraton_s: unknown key (did you mean duration_s?)"


def test_a_key_like_no_other_lists_the_tables_keys(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(G1.read_text().replace("\ng = 9.8 ", "\ngravity = 9.8 ", 1))
    with pytest.raises(ConfigError) as info:
        load_scenario(p)
    assert str(info.value) == (
        f"{p}: params.gravity: unknown key (typo?; known keys: m1, m2, m3, l0, l1, l2, l3, g, eps)"
    )
    assert (info.value.file, info.value.field) == (str(p), "params.gravity")


def test_a_bad_law_is_refused_the_same_by_every_command(tmp_path: Path) -> None:
    # Regression: simulate (and gains, the emulator) ignored [mission] and accepted a law mission run refuses.
    p = tmp_path / "law.toml"
    p.write_text(G1.read_text().replace("duration_s = 100.0", "duration_s = 2.0") + '\n[mission]\nlaw = "energyy"\n')
    procs = {
        "simulate": ["simulate", str(p), "--out", str(tmp_path / "sim"), "--no-plots"],
        "gains": ["gains", str(p)],
        "montecarlo": ["montecarlo", str(p), "--n", "1", "--out", str(tmp_path / "mc"), "--no-plots"],
        "mission run": ["mission", "run", str(p), "--dry-run", "--out", str(tmp_path / "run")],
    }
    runs = {
        name: subprocess.Popen([sys.executable, "-m", "mavlift", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, cwd=ROOT)
        for name, args in procs.items()
    }  # fmt: skip
    emu = subprocess.Popen([sys.executable, "-m", "sim_plant", "--scenario", str(p)], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True, cwd=ROOT)  # fmt: skip
    said = {}
    for name, proc in [*runs.items(), ("emulator", emu)]:
        out, err = proc.communicate(timeout=300)
        line = _one_line_exit_2(subprocess.CompletedProcess(proc.args, proc.returncode, out, err))
        said[name] = line.split(": error: ", 1)[1]
    want = said["mission run"]
    assert want.startswith(f"{p}: mission.law: ") and "'energyy'" in want and "did you mean 'energy'?" in want, want
    assert all(msg == want for msg in said.values()), said
    assert not (tmp_path / "sim").exists() and not (tmp_path / "mc").exists()


def test_the_emulator_config_names_a_misspelt_key_through_its_cli(tmp_path: Path) -> None:
    p = tmp_path / "emu.toml"
    p.write_text('[faults]\nfreeze_mod = "silent"\n')
    line = _one_line_exit_2(_cli("--config", str(p), module="sim_plant"))
    assert line == f"sim_plant: error: {p}: faults.freeze_mod: unknown key (did you mean freeze_mode?)"


def _tables(doc: dict[str, Any], prefix: str = "") -> Iterator[tuple[str, dict[str, Any]]]:
    """(path, table) for every table in a parsed document, arrays of tables included."""
    yield prefix, doc
    for k, v in doc.items():
        path = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            yield from _tables(v, path)
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for i, x in enumerate(v):
                yield from _tables(x, f"{path}[{i}]")


def _renames() -> Iterator[Any]:
    loaders: list[tuple[Path, Callable[[Path], Any]]] = [(G1, load_scenario), (G3, load_scenario),
                                                          (PX4, load_mission), (EMU, load_emulator_config)]  # fmt: skip
    for src, loader in loaders:
        for table, data in _tables(tomllib.loads(src.read_text())):
            if table in FREE_TABLES:
                continue
            for key in data:
                yield pytest.param(src, loader, table, key, id=f"{src.stem}:{table or '<root>'}.{key}")


@pytest.mark.parametrize(("src", "loader", "table", "key"), list(_renames()))
def test_every_key_of_every_table_renamed_is_named_with_its_right_spelling(
    tmp_path: Path, src: Path, loader: Callable[[Path], Any], table: str, key: str
) -> None:
    doc = tomllib.loads(src.read_text())
    node: Any = doc
    for part in filter(None, table.replace("]", "").replace("[", ".").split(".")):
        node = node[int(part)] if isinstance(node, list) else node[part]
    typo = f"{key}x"
    node[typo] = node.pop(key)
    p = tmp_path / src.name
    p.write_text(toml_document(doc), encoding="utf-8")
    with pytest.raises(ConfigError) as info, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loader(p)
    msg = str(info.value)
    where = f"{table}.{key}" if table else key
    where_typo = f"{table}.{typo}" if table else typo
    assert "\n" not in msg and msg.startswith(f"{p}: "), msg
    # Either the renamed key is unknown, or the key it was is missing: both are named in the one line.
    assert msg in (
        f"{p}: {where_typo}: unknown key (did you mean {key}?)",
        f"{p}: {where}: missing (found unknown key {typo}: did you mean {key}?)",
        f"{p}: {where}: missing table (found unknown key {typo}: did you mean {key}?)",
    ), msg


def test_did_you_mean_picks_the_nearest_name_or_none() -> None:
    assert did_you_mean("m_3", ["m1", "m2", "m3"]) == "m3"
    assert did_you_mean("api_bind_prot", ["bind", "api_bind_port", "api_remote_port"]) == "api_bind_port"
    assert did_you_mean("MPC_xy_p", ["MPC_XY_P", "MPC_Z_P"]) == "MPC_XY_P"
    assert did_you_mean("gravity", ["m1", "g", "eps"]) is None


@pytest.mark.parametrize(
    ("loader", "text", "want"),
    [
        # Tables the shipped configs leave out get the same treatment.
        (load_scenario, "[nominal]\nm1 = 10.0\nm2 = 10.0\nm_3 = 5.0\nl0 = 2.0\nl1 = 8.0\nl2 = 8.0\nl3 = 3.0\n",
         "nominal.m3: missing (found unknown key m_3: did you mean m3?)"),
        (load_scenario, "[[vehicle]]\nsysd = 3\n", "vehicle[0].sysd: unknown key (did you mean sysid?)"),
        (load_emulator_config, "[plant.gust]\nforce = [1.0, 0.0, 0.0, 0.0]\nperiod_s = 5.0\nduration_s = 1.0\n",
         "plant.gust.force_n: missing (found unknown key force: did you mean force_n?)"),
        (load_emulator_config, '[signing]\nkey_files = ""\n',
         "signing.key_files: unknown key (did you mean key_file?)"),
        (load_emulator_config, "[autopilot.params]\nCOM_OF_LOS_T = 2.0\n", None),  # checked by the emulator
    ],
)  # fmt: skip
def test_tables_absent_from_the_shipped_configs(
    tmp_path: Path, loader: Callable[[Path], Any], text: str, want: str | None
) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text if loader is load_emulator_config else G1.read_text() + "\n" + text)
    if want is None:
        loader(p)  # a PX4 parameter name is data here; the emulator's parameter table names it (next test)
        return
    with pytest.raises(ConfigError) as info:
        loader(p)
    assert str(info.value) == f"{p}: {want}"


def test_an_unknown_px4_parameter_is_named_with_the_nearest_one(tmp_path: Path) -> None:
    p = tmp_path / "emu.toml"
    p.write_text("[autopilot.params]\nCOM_OF_LOS_T = 2.0\n")
    line = _one_line_exit_2(_cli("--config", str(p), module="sim_plant"))
    assert "autopilot.params.COM_OF_LOS_T: unknown parameter (did you mean COM_OF_LOSS_T?)" in line, line
