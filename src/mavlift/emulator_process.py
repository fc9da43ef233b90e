"""Start the bundled emulator (``python -m sim_plant``) as a separate process for a mission or a test.

mavlift never imports sim_plant: it runs it, like any autopilot on the other end of a socket. The bridge's
two listening sockets are opened first on a consecutive free port pair (the emulator numbers vehicle i's
API port as base + i), so no port is ever assumed free and none can be taken between choosing and binding.

The emulator runs in a process group (a session) of its own: a terminal's Ctrl-C goes to the whole foreground
group, and must reach mavlift alone, which then lands both vehicles on the still-running emulator and stops it
afterwards (issue 13). Every backend mavlift starts does the same (``start_new_session=True``), and mavlift
stops it, the whole group, when it is done or exits on an error.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mavlift.errors import MavliftError
from mavlift.link.transport import LinkError, MavlinkLink
from mavlift.runlog.tlog import TlogWriter


class EmulatorError(MavliftError, RuntimeError):
    """The emulator process would not start or died; one line with its last words."""


def open_link_pair(*, host: str = "127.0.0.1", tlog: TlogWriter | None = None,
                   tries: int = 200) -> tuple[MavlinkLink, MavlinkLink]:  # fmt: skip
    """Two udpin links on ports p and p+1, both free (found by binding, not by guessing)."""
    rng = random.Random()
    for _ in range(tries):
        p = rng.randrange(20000, 60000)
        try:
            a = MavlinkLink(f"udpin://{host}:{p}", tlog=tlog)
        except LinkError:
            continue
        try:
            b = MavlinkLink(f"udpin://{host}:{p + 1}", tlog=tlog)
        except LinkError:
            a.close()
            continue
        return a, b
    raise EmulatorError("no two consecutive free UDP ports found on the loopback interface")


@dataclass
class EmulatorProcess:
    proc: subprocess.Popen[str]
    config_path: Path
    control_port: int
    log_path: Path
    _tmp: tempfile.TemporaryDirectory[str] | None = field(default=None, repr=False)

    def check_alive(self) -> None:
        if self.proc.poll() is not None:
            raise EmulatorError(f"the emulator exited with code {self.proc.returncode}: {self.last_words()}")

    def control(self, req: dict[str, Any], timeout_s: float = 2.0) -> dict[str, Any]:
        """One sim-control request (JSON over UDP, docs/emulator.md) and its reply; raises OSError (a timeout
        among them) when no reply comes."""
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(timeout_s)
            s.sendto(json.dumps(req).encode(), ("127.0.0.1", self.control_port))
            reply: dict[str, Any] = json.loads(s.recv(1 << 20))
        return reply

    def api_port(self, i: int, timeout_s: float = 20.0) -> int:
        """The UDP port vehicle ``i``'s API link bound (from its ready line), e.g. for a second client."""
        deadline = time.monotonic() + timeout_s
        while True:
            with contextlib.suppress(OSError):
                for line in self.log_path.read_text(errors="replace").splitlines():
                    m = re.match(rf"vehicle {i}: .* api udp [\d.]+:(\d+) ", line)
                    if m:
                        return int(m.group(1))
            self.check_alive()
            if time.monotonic() > deadline:
                raise EmulatorError(f"no ready line for vehicle {i} within {timeout_s:g} s: {self.last_words()}")
            time.sleep(0.02)

    def last_words(self) -> str:
        try:
            lines = [ln for ln in self.log_path.read_text(errors="replace").splitlines() if ln.strip()]
        except OSError:
            return "(no output)"
        return lines[-1] if lines else "(no output)"

    def stop(self, timeout_s: float = 5.0) -> int:
        """SIGTERM to the emulator's process group, SIGKILL after ``timeout_s``; returns its exit code."""
        stop_process_group(self.proc, timeout_s)
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
        return int(self.proc.returncode)


def stop_process_group(proc: subprocess.Popen[Any], timeout_s: float = 5.0) -> None:
    """Stop a backend started with ``start_new_session=True`` (its pid is its group's id): SIGTERM to the group,
    SIGKILL to it if the leader has not exited within ``timeout_s``."""
    if proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=timeout_s)


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent() -> None:
    """``preexec_fn`` for a backend in a session of its own: on Linux, SIGTERM when the process that started it
    dies (a SIGKILLed mavlift leaves no emulator behind, which its own session would otherwise keep alive)."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


def free_udp_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def start_emulator(scenario: Path, api_remote_base: int, *, lockstep: bool = True, speed: float | None = None,
                   extra_toml: str = "", log_dir: Path | None = None,
                   signing_key_files: tuple[str | None, str | None] = (None, None)) -> EmulatorProcess:  # fmt: skip
    """Run ``python -m sim_plant`` for ``scenario``, sending vehicle i's API traffic to api_remote_base + i.

    Its own ports are left to the OS (0), the GCS link off (another emulator or a QGC on this machine must
    not see test vehicles), and a sim-control port chosen free for fault injection. ``extra_toml`` is
    appended to the generated emulator config (e.g. a ``[faults]`` table). ``signing_key_files``: each
    vehicle's signing key file (docs/signing.md), None for none.
    """
    tmp = tempfile.TemporaryDirectory(prefix="mavlift-emu-")
    control_port = free_udp_port()
    cfg = Path(tmp.name) / "emulator.toml"
    cfg.write_text(
        "[network]\n"
        'bind = "127.0.0.1"\n'
        'remote_host = "127.0.0.1"\n'
        "api_bind_port = 0\n"
        f"api_remote_port = {api_remote_base}\n"
        "gcs_enabled = false\n"
        "gcs_bind_port = 0\n"
        f"control_port = {control_port}\n" + extra_toml
    )
    if any(signing_key_files):
        names = [json.dumps(str(Path(f).resolve())) if f else '""' for f in signing_key_files]
        with cfg.open("a") as fh:
            fh.write(f"\n[signing]\nkey_file = [{names[0]}, {names[1]}]\n")
    args = [sys.executable, "-m", "sim_plant", "--scenario", str(scenario), "--config", str(cfg)]
    if lockstep:
        args.append("--lockstep")
    elif speed is not None:
        args += ["--speed", f"{speed:g}"]
    log_path = (log_dir or Path(tmp.name)) / "emulator.log"
    log_fh = open(log_path, "w")  # noqa: SIM115 - handed to the child process
    # Its own session: out of reach of the terminal's Ctrl-C, which mavlift answers by landing (module docstring).
    proc = subprocess.Popen(args, stdout=log_fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True,
                            start_new_session=True, preexec_fn=die_with_parent)  # fmt: skip
    log_fh.close()
    emu = EmulatorProcess(proc, cfg, control_port, log_path, tmp)
    time.sleep(0.05)
    emu.check_alive()
    return emu
