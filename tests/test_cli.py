"""The `mavlift` command as a user runs it: a real subprocess, real files."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
from cli_inprocess import mavlift_in_process

ROOT = Path(__file__).resolve().parents[1]
G1 = ROOT / "configs" / "paper_group1.toml"


def run(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mavlift", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)  # fmt: skip


def main_in_process(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """``mavlift ARGS`` in this process (``cli_inprocess``: a subprocess costs a second of imports): its exit code,
    stdout, stderr. The bad-input checks run here; the commands that fly or write run folders run as a user runs
    them, in a subprocess (``run``)."""
    r = mavlift_in_process(*args)
    return r.returncode, r.stdout, r.stderr


def short_config(tmp_path: Path, duration: float = 6.0, extra: str = "") -> Path:
    text = G1.read_text().replace("duration_s = 100.0", f"duration_s = {duration}")
    p = tmp_path / "short.toml"
    p.write_text(text + extra)
    return p


def test_simulate_writes_csv_metrics_and_plots(tmp_path: Path) -> None:
    out = tmp_path / "out"
    r = run("simulate", str(short_config(tmp_path)), "--out", str(out))
    assert r.returncode == 0, r.stderr
    for law in ("energy", "energy-basic", "pd", "lqr"):
        assert law in r.stdout.splitlines()[0]
        with (out / f"{law}.csv").open() as fh:
            rows = list(csv.reader(fh))
        assert rows[0][:8] == ["t", "y1", "z1", "y2", "z2", "theta1", "theta2", "theta3"]
        assert float(rows[1][0]) == 0.0 and float(rows[-1][0]) == pytest.approx(6.0)
        assert [float(v) for v in rows[1][1:5]] == [0.0, 8.0, 2.0, 8.0]
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"energy", "energy-basic", "pd", "lqr"}
    assert {"settling_time_2pct_s", "final_error_m", "peak_theta_deg", "v_monotonic"} <= set(metrics["energy"])
    for png in ("positions", "angles", "thrust", "attitude"):
        assert (out / f"{png}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Remark 2" in r.stderr  # the acknowledged violation is still said out loud


def test_simulate_one_law_and_plot_command(tmp_path: Path) -> None:
    out = tmp_path / "one"
    r = run("simulate", str(short_config(tmp_path)), "--law", "pd", "--out", str(out), "--no-plots")
    assert r.returncode == 0, r.stderr
    # summary.json: the geometry `mavlift plot` animates with (issue 11 item 6)
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "pd.csv", "summary.json"]
    r = run("plot", str(out))
    assert r.returncode == 0, r.stderr
    assert (out / "angles.png").exists()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["simulate", "missing.toml"], "missing.toml: file not found"),
        (["simulate", "CONFIG", "--law", "mpc"], "invalid choice: 'mpc'"),
        (["simulate"], "the following arguments are required: config"),
        (["frobnicate"], "invalid choice"),
        (["plot", "/nonexistent-dir"], "not a directory"),
    ],
)
def test_bad_input_is_one_line_exit_2(args: list[str], needle: str, capsys: pytest.CaptureFixture[str]) -> None:
    args = [str(G1) if a == "CONFIG" else a for a in args]
    code, _, err = main_in_process(capsys, *args)
    assert code == 2
    assert needle in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_bad_input_is_one_line_exit_2_from_the_real_command() -> None:
    # The same, once as a user's shell runs it: the installed entry point, its own process.
    r = run("frobnicate")
    assert r.returncode == 2 and "invalid choice" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_bad_config_value_is_one_line_exit_2(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(G1.read_text().replace("m3 = 5.0 ", "m3 = -5.0 "))
    out = tmp_path / "never"
    r = mavlift_in_process("simulate", str(p), "--out", str(out))
    assert r.returncode == 2
    assert r.stderr.strip() == f"mavlift: error: {p}: params.m3: must be positive, got -5.0"
    assert not out.exists(), "a refused config must not leave a half-written run folder"


def test_gains_prints_designed_next_to_printed() -> None:
    r = mavlift_in_process("gains", str(G1))
    assert r.returncode == 0, r.stderr
    assert "printed:     5.4772   11.7566" in r.stdout
    assert "designed:    5.4772   11.75" in r.stdout
    assert "Remark 2, energy (13): VIOLATED" in r.stdout and "78.0" in r.stdout
    assert "Remark 2, energy-basic (12): satisfied" in r.stdout


def test_help_everywhere_has_examples(capsys: pytest.CaptureFixture[str]) -> None:
    for sub in ("simulate", "gains", "plot"):
        code, out, _ = main_in_process(capsys, sub, "--help")
        assert code == 0 and "examples:" in out, sub


def test_emulate_passes_its_arguments_to_the_emulator() -> None:
    r = run("emulate", "--help")
    # Named as the user called it (issue 13), not as the emulator's own program, sim_plant.
    assert r.returncode == 0 and r.stdout.startswith("usage: mavlift emulate"), r.stdout[:80]
    r = run("emulate", "--speed", "-3")
    assert r.returncode == 2 and "--speed" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_mission_run_takes_the_config_after_a_bare_emulator_flag(tmp_path: Path) -> None:
    # `--emulator` takes an optional emulator file, so `mission run --emulator CONFIG` gave argparse's "config
    # required"; with no other config the value is the scenario, flown on the default emulator.
    r = run("mission", "run", "--emulator", str(G1), "--dry-run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "DRY_RUN" in r.stdout + r.stderr
    r = run("mission", "run", "--dry-run", cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1].endswith("required: config"), r.stderr
    assert "Traceback" not in r.stderr
