"""Start the bundled emulator (``python -m sim_plant``) as a separate process for a mission or a test.

mavlift never imports sim_plant: it runs it, like any autopilot on the other end of a socket. The bridge's
two listening sockets are opened first on a consecutive free port pair (the emulator numbers vehicle i's
API port as base + i), so no port is ever assumed free and none can be taken between choosing and binding.
"""

from __future__ import annotations

import contextlib
import json
import random
import re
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
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=timeout_s)
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
        return int(self.proc.returncode)


def free_udp_port(host: str = "127.0.0.1") -> int:
    import socket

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
    proc = subprocess.Popen(args, stdout=log_fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True)
    log_fh.close()
    emu = EmulatorProcess(proc, cfg, control_port, log_path, tmp)
    time.sleep(0.05)
    emu.check_alive()
    return emu
