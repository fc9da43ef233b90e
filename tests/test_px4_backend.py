"""The PX4 SITL launcher's parts that need no PX4: finding a build, telling a held instance lock from a stale
file (a real fcntl lock held by a real second process), busy ports, start errors named in one line."""

from __future__ import annotations

import os
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from cli_inprocess import mavlift_in_process

from mavlift.backends import px4_sitl
from mavlift.backends.px4_sitl import (
    Px4BuildError,
    Px4BusyError,
    Px4Endpoint,
    Px4Sitl,
    Px4StartError,
    find_px4_build,
    free_instance_block,
    instance_busy,
    lock_holder,
    why_no_px4_build,
)
from mavlift.errors import MavliftError
from mavlift.link.urls import parse_url


def _fake_build(root: Path, script: str = "#!/bin/sh\nexit 0\n") -> Path:
    (root / "bin").mkdir(parents=True)
    (root / "etc").mkdir()
    px4 = root / "bin" / "px4"
    px4.write_text(script)
    px4.chmod(px4.stat().st_mode | stat.S_IXUSR)
    return root


@pytest.fixture
def lock_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    # Never touch the machine-wide /tmp/px4_lock-<i>: another session's PX4 would see it.
    d = tmp_path / "locks"
    d.mkdir()
    monkeypatch.setattr(px4_sitl, "PX4_LOCK_PREFIX", str(d / "px4_lock"))
    return d


def test_find_build_explicit_env_and_reasons(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    good = _fake_build(tmp_path / "good")
    assert find_px4_build(good) == good.resolve()
    assert why_no_px4_build(good) == ""
    monkeypatch.setenv(px4_sitl.PX4_BUILD_ENV, str(good))
    assert find_px4_build() == good.resolve()
    # A given path is the only one tried, and a bad one is named with what is missing.
    (tmp_path / "noexec" / "bin").mkdir(parents=True)
    (tmp_path / "noexec" / "etc").mkdir()
    (tmp_path / "noexec" / "bin" / "px4").write_text("")
    assert find_px4_build(tmp_path / "noexec") is None
    assert "no executable bin/px4" in why_no_px4_build(tmp_path / "noexec")
    (tmp_path / "noetc" / "bin").mkdir(parents=True)
    monkeypatch.setenv(px4_sitl.PX4_BUILD_ENV, str(tmp_path / "nothing"))
    assert find_px4_build() is None
    reason = why_no_px4_build()
    assert px4_sitl.PX4_BUILD_ENV in reason and "not a directory" in reason and "\n" not in reason
    with pytest.raises(Px4BuildError):
        px4_sitl.require_px4_build()


def test_errors_are_mavlift_errors() -> None:
    for cls, std in ((Px4StartError, RuntimeError), (Px4BusyError, RuntimeError), (Px4BuildError, ValueError)):
        assert issubclass(cls, MavliftError) and issubclass(cls, std)


def test_endpoint_is_what_px4_sends_to() -> None:
    ep = Px4Endpoint.of(7)
    assert (ep.instance, ep.sysid) == (7, 8)  # rcS: MAV_SYS_ID = instance + 1
    parsed = parse_url(ep.url)  # the link layer takes it
    assert (parsed.kind, parsed.host, parsed.port) == ("udpin", "127.0.0.1", 14547)
    high = parse_url(Px4Endpoint.of(12).url)  # above 9 too: wait_ready makes PX4 send there (talks first)
    assert (Px4Endpoint.of(12).sysid, high.kind, high.port) == (13, "udpin", 14552)


HOLD_LOCK = """
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT, 0o666)
fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)   # F_SETLK with F_WRLCK, as PX4's set_server_running
print("locked", flush=True)
time.sleep(60)
"""


def test_lock_held_by_a_live_process_vs_a_stale_file(lock_dir: Path) -> None:
    path = px4_sitl.lock_path(12)
    path.write_text("")  # a stale file, as a killed PX4 leaves it: free
    assert lock_holder(12) is None
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        assert lock_holder(12) == holder.pid
        why = instance_busy(12)
        assert why is not None and f"pid {holder.pid}" in why
        assert free_instance_block(1, 12, 14) == 13
        with pytest.raises(Px4BusyError):
            free_instance_block(2, 11, 14)  # 11-12 and 12-13 both contain 12
    finally:
        holder.kill()
        holder.wait()
    assert lock_holder(12) is None  # the kernel drops the lock with its process; the file stays
    assert path.exists()


def test_a_claim_holds_the_pick_until_px4_holds_the_block(lock_dir: Path) -> None:
    """Two sweep workers on one host each picked the first free pair for their child's PX4: the second PX4
    exited "already running". A claim makes the next claimer wait, and once the first PX4 holds its locks the
    next pick passes them."""
    from mavlift.backends.px4_claim import claimed_block

    claim_lock = lock_dir / "claim"
    holders: list[subprocess.Popen[str]] = []
    try:
        with claimed_block(2, lo=20, hi=26, lock=claim_lock) as claim:
            assert claim.first == 20
            with pytest.raises(Px4BusyError, match="claim"), claimed_block(2, lo=20, hi=26, lock=claim_lock,
                                                                            timeout_s=0.2):  # fmt: skip
                pass
            assert not claim.wait_held(lambda: False), "the child exited: nothing will hold the block"
            for i in (20, 21):  # the child's PX4 takes its instance locks
                h = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(px4_sitl.lock_path(i))],
                                     stdout=subprocess.PIPE, text=True)  # fmt: skip
                holders.append(h)
            assert claim.wait_held(lambda: True, timeout_s=60.0)
        with claimed_block(2, lo=20, hi=26, lock=claim_lock) as nxt:
            assert nxt.first == 22, "the pick passes the pair a PX4 now holds"
    finally:
        for h in holders:
            h.kill()
            h.wait()


def test_busy_port_makes_the_instance_busy(lock_dir: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", 14540 + 13))  # mavlift's own listening port of instance 13
        except OSError:
            pytest.skip("UDP 14553 is in use by something else")
        why = instance_busy(13)
        assert why is not None and "UDP port 14553" in why
        with pytest.raises(Px4BusyError):
            free_instance_block(1, 13, 14)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError):
        free_instance_block(0)
    with pytest.raises(ValueError):
        free_instance_block(2, 0, 41)
    assert instance_busy(40) is not None


def test_start_error_names_the_instance_and_its_log(tmp_path: Path, lock_dir: Path) -> None:
    # A "PX4" that exits at once, as a real one does when its instance is taken.
    build = _fake_build(tmp_path / "b", "#!/bin/sh\necho 'INFO  [px4] PX4 server already running for instance 12'\n"
                                        "exit 255\n")  # fmt: skip
    sitl = Px4Sitl(build, 12, count=1, work_dir=tmp_path / "w")
    with pytest.raises(Px4StartError) as info:
        sitl.start(settle_s=0.5)
    msg = str(info.value)
    assert "\n" not in msg and "instance 12" in msg and "already running" in msg
    assert str(tmp_path / "w" / "px4-12" / "px4.log") in msg
    sitl.stop()  # idempotent after a failed start


def test_environment_clears_the_callers_px4_variables(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PX4_PARAM_COM_OF_LOSS_T", "99")
    monkeypatch.setenv("PX4_SIM_SPEED_FACTOR", "7")
    sitl = Px4Sitl(_fake_build(tmp_path / "b"), 3, work_dir=tmp_path, speed_factor=2.0,
                   params={"COM_RCL_EXCEPT": 4, "MPC_XY_P": 0.95})  # fmt: skip
    env = sitl.environment(3)
    assert "PX4_PARAM_COM_OF_LOSS_T" not in env
    assert env["PX4_SIM_SPEED_FACTOR"] == "2"
    assert env["PX4_PARAM_COM_RCL_EXCEPT"] == "4" and env["PX4_PARAM_MPC_XY_P"] == "0.95"
    assert env["PX4_SYS_AUTOSTART"] == "10040" and env["PX4_SIMULATOR"] == "sihsim"
    assert env["PATH"] == os.environ["PATH"]
    with pytest.raises(ValueError):
        Px4Sitl(tmp_path / "b", 3, work_dir=tmp_path, params={"bad name": 1})


def _mavlift(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mavlift", *args], capture_output=True, text=True, timeout=300,
                          env=env)  # fmt: skip


CONFIG = Path(__file__).resolve().parents[1] / "configs" / "px4_sitl.toml"


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--px4-sitl", "/nonexistent/px4"], "/nonexistent/px4: not a directory"),
        (["--px4-sitl", "/nonexistent/px4", "--emulator"], "not with --emulator or --url"),
        (["--px4-instance", "2", "--url", "udpin://127.0.0.1:1", "--url", "udpin://127.0.0.1:2"], "not with"),
        (["--px4-instance", "39"], "--px4-instance 39: must be in 0..38"),
    ],
)
def test_px4_flags_bad_input_is_one_line_exit_2(args: list[str], needle: str, tmp_path: Path) -> None:
    r = mavlift_in_process("mission", "run", str(CONFIG), *args, "--out", str(tmp_path / "run"))
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_px4_sitl_without_a_build_folder_names_the_variable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(px4_sitl.PX4_BUILD_ENV, raising=False)
    r = mavlift_in_process("mission", "run", str(CONFIG), "--px4-sitl", "--out", str(tmp_path / "run"))
    assert r.returncode == 2
    assert px4_sitl.PX4_BUILD_ENV in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_px4_that_exits_at_once_is_one_line_exit_2(tmp_path: Path) -> None:
    build = _fake_build(tmp_path / "b", "#!/bin/sh\necho 'ERROR [px4] Startup script returned with return value: 256'\n"
                                        "exit 1\n")  # fmt: skip
    k = free_instance_block(2, 2, 14)
    r = _mavlift("mission", "run", str(CONFIG), "--px4-sitl", str(build), "--px4-instance", str(k),
                 "--out", str(tmp_path / "run"))  # fmt: skip
    assert r.returncode == 2, r.stderr
    err = [ln for ln in r.stderr.splitlines() if ln.startswith("mavlift: error")]
    assert len(err) == 1 and f"PX4 instance {k} exited" in err[0] and "px4.log" in err[0], r.stderr
    assert "Traceback" not in r.stderr
