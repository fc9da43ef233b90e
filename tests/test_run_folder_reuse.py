"""Issue 13.8: run folders that record no flight neither stay behind nor block ``--out``; a folder that holds a
flight still does; ``--dry-run --out`` says it writes nothing. The CLI as a user runs it, on loopback."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def run_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mavlift", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT)  # fmt: skip


def refused_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed again: nothing listens there


def silent_udp_ports() -> tuple[int, int]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as b:
        a.bind(("127.0.0.1", 0))
        b.bind(("127.0.0.1", 0))
        return a.getsockname()[1], b.getsockname()[1]


def short_connect(tmp: Path) -> Path:
    cfg = tmp / "c.toml"
    cfg.write_text((CONFIGS / "paper_group1.toml").read_text() + "\n[mission]\nconnect_timeout_s = 0.5\n")
    return cfg


def test_a_refused_tcp_connect_leaves_no_run_folder(tmp_path: Path) -> None:
    out = tmp_path / "o"
    url = f"tcp://127.0.0.1:{refused_tcp_port()}"
    for _ in range(2):  # the second run must meet the same error, not "already holds a run"
        r = run_cli("mission", "run", str(CONFIGS / "paper_group1.toml"), "--url", url, "--url", url, "--out", str(out))
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert "cannot connect" in r.stderr and "already holds a run" not in r.stderr, r.stderr
        assert not out.exists(), list(out.iterdir())


def test_a_folder_that_records_no_flight_may_be_flown_into_again(tmp_path: Path) -> None:
    cfg, out = short_connect(tmp_path), tmp_path / "o"
    p1, p2 = silent_udp_ports()
    urls = ["--url", f"udpin://127.0.0.1:{p1}", "--url", f"udpin://127.0.0.1:{p2}"]
    r = run_cli("mission", "run", str(cfg), *urls, "--out", str(out))
    assert r.returncode == 2 and "CONNECT_FAILED" in r.stderr, r.stderr
    assert json.loads((out / "summary.json").read_text())["exit_status"] == "CONNECT_FAILED"
    r = run_cli("mission", "run", str(cfg), *urls, "--out", str(out))
    assert r.returncode == 2 and "CONNECT_FAILED" in r.stderr and "already holds a run" not in r.stderr, r.stderr


def test_a_folder_that_holds_a_flight_is_still_refused(tmp_path: Path) -> None:
    out = tmp_path / "o"
    out.mkdir()
    # What a killed run leaves: control.csv rows and no summary.
    (out / "control.csv").write_text("t,y1,phase\n0.0,1.0,fly\n")
    r = run_cli("mission", "run", str(CONFIGS / "paper_group1.toml"), "--emulator", "--out", str(out))
    assert r.returncode == 2 and "already holds a run" in r.stderr, r.stderr
    (out / "control.csv").unlink()
    (out / "summary.json").write_text(json.dumps({"exit_status": "USER_ABORT"}))
    r = run_cli("mission", "run", str(CONFIGS / "paper_group1.toml"), "--emulator", "--out", str(out))
    assert r.returncode == 2 and "already holds a run" in r.stderr, r.stderr


def test_dry_run_says_it_writes_nothing_to_out(tmp_path: Path) -> None:
    cfg, out = short_connect(tmp_path), tmp_path / "o"
    p1, p2 = silent_udp_ports()
    r = run_cli("mission", "run", str(cfg), "--dry-run", "--url", f"udpin://127.0.0.1:{p1}",
                "--url", f"udpin://127.0.0.1:{p2}", "--out", str(out))  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert f"--dry-run writes nothing: --out {out} is not used" in r.stderr
    assert not out.exists()
