"""``python -m sim_plant`` as a program: ready lines, clean stop on SIGINT/SIGTERM, one-line errors (exit 2)
for bad arguments, bad configs and busy ports; and configs/emulator.toml is the documented default."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from emulator_fixtures import REPO, Client, emulator_config, start_emulator

from sim_plant.config import load_emulator_config
from sim_plant.settings import EmulatorConfig

pytestmark = pytest.mark.integration


def _run(args: list[str], timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sim_plant", *args], capture_output=True, text=True, cwd=REPO,
                          timeout=timeout)  # fmt: skip


def _one_line_error(p: subprocess.CompletedProcess[str], needle: str) -> None:
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, p.stderr
    assert "Traceback" not in p.stderr and needle in lines[0], lines[0]


def test_help_exits_zero() -> None:
    p = _run(["--help"])
    assert p.returncode == 0 and "--lockstep" in p.stdout and "udpin://0.0.0.0:14540" in p.stdout


def test_bad_arguments_config_and_scenario_are_one_line_exit_2(tmp_path: Path) -> None:
    configs = {
        "unknown_key": ("[network]\napi_bind_prot = 1\n", "network.api_bind_prot: unknown key"),
        "bad_value": ("[faults]\nloss_down = 1.5\n", "loss_down"),
        "bad_param": ("[autopilot.params]\nCOM_OF_LOSS_T = 99.0\n", "COM_OF_LOSS_T"),
        "not_toml": ("not toml [", "not valid TOML"),
    }
    cases = [(["--speed", "2", "--lockstep"], "not allowed with"), (["--speed", "-3"], "--speed"),
             (["--scenario", str(tmp_path / "missing.toml")], "file not found")]  # fmt: skip
    for name, (text, needle) in configs.items():
        (tmp_path / f"{name}.toml").write_text(text)
        cases.append((["--config", str(tmp_path / f"{name}.toml")], needle))
    # All at once: each run pays Python's and numba's start-up, not the emulator's.
    procs = [
        (subprocess.Popen([sys.executable, "-m", "sim_plant", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True, cwd=REPO), needle)
        for args, needle in cases
    ]  # fmt: skip
    for proc, needle in procs:
        out, err = proc.communicate(timeout=300)
        _one_line_error(subprocess.CompletedProcess(proc.args, proc.returncode, out, err), needle)


def test_busy_port_is_one_line_exit_2(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        cfg = tmp_path / "busy.toml"
        text = emulator_config((port + 1, port + 2))
        cfg.write_text(text.replace("api_bind_port = 0", f"api_bind_port = [{port}, 0]"))
        p = _run(["--config", str(cfg)])
    _one_line_error(p, f"cannot bind UDP 127.0.0.1:{port} for the vehicle 0 API link: address already in use")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ready_lines_then_a_clean_stop_within_one_second(tmp_path: Path, sig: int) -> None:
    emu = start_emulator(tmp_path, clock="realtime")
    try:
        vehicle_lines = [ln for ln in emu.lines if ln.startswith("vehicle ")]
        assert len(vehicle_lines) == 2 and "sysid 1" in vehicle_lines[0] and "sysid 2" in vehicle_lines[1]
        emu.connect()
        # The printed port is where vehicle i's autopilot really speaks from.
        for i, c in enumerate(emu.clients):
            assert c.peer is not None and c.peer[1] == emu.api_ports[i]
    finally:
        code, _ = emu.stop(sig)
    # Exit code 0: it ended on the signal by itself (a SIGKILL after the wait would be -9); how long that took
    # is the machine's load, not a verdict.
    assert code == 0, emu.stderr()
    assert "Traceback" not in emu.stderr()


def test_second_instance_on_the_same_ports_says_so(tmp_path: Path) -> None:
    first = start_emulator(tmp_path, clock="realtime")
    try:
        cfg = tmp_path / "second.toml"
        cfg.write_text(emulator_config((first.clients[0].port, first.clients[1].port)).replace(
            "api_bind_port = 0", f"api_bind_port = [{first.api_ports[0]}, {first.api_ports[1]}]"))  # fmt: skip
        p = _run(["--config", str(cfg)])
        _one_line_error(p, "address already in use")
    finally:
        first.stop()


def test_configs_emulator_toml_documents_the_defaults() -> None:
    cfg = load_emulator_config(REPO / "configs" / "emulator.toml")
    d = EmulatorConfig()
    assert (cfg.network, cfg.home, cfg.clock, cfg.swing_sensor, cfg.faults, cfg.plant, cfg.telemetry) == (
        d.network, d.home, d.clock, d.swing_sensor, d.faults, d.plant, d.telemetry)  # fmt: skip
    assert cfg.autopilot.control_rate_hz == d.autopilot.control_rate_hz


def test_speed_factor_runs_emulator_time_faster(tmp_path: Path) -> None:
    emu = start_emulator(tmp_path, clock=8.0)
    try:
        emu.connect()
        c: Client = emu.clients[0]
        c.drain(0.2)
        t0_wall, t0_emu = time.monotonic(), c.newest_ms
        c.drain(1.0)
        ratio = (c.newest_ms - t0_emu) / 1e3 / (time.monotonic() - t0_wall)
    finally:
        emu.stop()
    assert 5.0 < ratio < 8.8
