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

from mavlift.backends.process import die_with_parent, stop_process_group
from mavlift.config.files import plant_kind_of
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


_VEHICLE_LINE = re.compile(r"vehicle (\d): .* api udp [\d.]+:(\d+) ")
_CONTROL_LINE = re.compile(r"control: udp [\d.]+:(\d+)")


@dataclass
class EmulatorProcess:
    """A running emulator: its process (a process group of its own), config, output and sim-control socket.

    Its stdout goes to ``log_path`` (with stderr, unless ``stderr_path`` names a file of its own). The ports it
    bound are the OS's pick: they are read from its ready lines (``wait_ready``), never assumed.
    """

    proc: subprocess.Popen[str]
    config_path: Path
    log_path: Path
    stderr_path: Path | None = None  # None: stderr is in log_path
    _tmp: tempfile.TemporaryDirectory[str] | None = field(default=None, repr=False)
    _ready: list[str] | None = field(default=None, repr=False)
    stop_note: str = ""  # why the last stop needed SIGKILL (empty: it exited on its signal)

    def check_alive(self) -> None:
        if self.proc.poll() is not None:
            raise EmulatorError(f"the emulator exited with code {self.proc.returncode}: {self.last_words()}")

    def wait_ready(self, timeout_s: float = 60.0) -> list[str]:
        """The lines it printed up to and with its ``ready`` line (ports, sysids, signing), waiting for them;
        EmulatorError if it exits first or takes longer than ``timeout_s``."""
        if self._ready is not None:
            return self._ready
        deadline = time.monotonic() + timeout_s
        while True:
            with contextlib.suppress(OSError):
                lines = self.log_path.read_text(errors="replace").splitlines()
                for k, line in enumerate(lines):
                    if line.startswith("ready"):
                        self._ready = [ln.strip() for ln in lines[: k + 1]]
                        return self._ready
            self.check_alive()
            if time.monotonic() > deadline:
                raise EmulatorError(f"the emulator was not ready within {timeout_s:g} s: {self.last_words()}")
            time.sleep(0.02)

    def api_port(self, i: int, timeout_s: float = 20.0) -> int:
        """The UDP port vehicle ``i``'s API link bound (from its ready line), e.g. for a second client."""
        for line in self.wait_ready(timeout_s):
            m = _VEHICLE_LINE.match(line)
            if m and int(m.group(1)) == i:
                return int(m.group(2))
        raise EmulatorError(f"no ready line for vehicle {i}: {self.last_words()}")

    @property
    def control_port(self) -> int:
        """The sim-control socket's UDP port (from its ready lines); EmulatorError if it has none."""
        for line in self.wait_ready():
            m = _CONTROL_LINE.match(line)
            if m:
                return int(m.group(1))
        raise EmulatorError("the emulator has no sim-control socket (network.control_port = -1)")

    def control(self, req: dict[str, Any], timeout_s: float = 10.0) -> dict[str, Any]:
        """One sim-control request (JSON over UDP, docs/emulator.md) and its reply; raises OSError (a timeout
        among them) when no reply comes. The one sim-control client of the project: tests and scripts use it.

        The socket is connected to the control port, so the kernel hands it that port's datagrams only: its
        ephemeral port may be one a vehicle's link just freed, which the emulator still streams MAVLink to."""
        port = self.control_port
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(timeout_s)
            s.connect(("127.0.0.1", port))
            s.send(json.dumps(req).encode())
            reply: dict[str, Any] = json.loads(s.recv(1 << 20))
        return reply

    def stderr(self) -> str:
        """What it wrote to stderr (with its stdout when the two share the log)."""
        try:
            return (self.stderr_path or self.log_path).read_text(errors="replace")
        except OSError:
            return ""

    def last_words(self) -> str:
        lines = [ln for ln in self.stderr().splitlines() if ln.strip()]
        if not lines and self.stderr_path is not None:
            with contextlib.suppress(OSError):
                lines = [ln for ln in self.log_path.read_text(errors="replace").splitlines() if ln.strip()]
        return lines[-1] if lines else "(no output)"

    def stop(self, timeout_s: float = 5.0, sig: int = signal.SIGTERM) -> int:
        """``sig`` (SIGTERM) to the emulator's process group, SIGKILL after ``timeout_s``; its exit code.

        When SIGKILL was needed, ``stop_note`` says what the process did in the ``timeout_s`` it had: the CPU
        time it got (near zero: starved, e.g. by PX4 SITL's real-time threads on a loaded machine; a full
        share: busy) and its scheduler state then, so a failing teardown says why."""
        before = _cpu_s(self.proc.pid)
        stop_process_group(self.proc, timeout_s, sig, on_timeout=lambda: self._note_timeout(before, timeout_s))
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
        return int(self.proc.returncode)

    def _note_timeout(self, cpu_before_s: float | None, timeout_s: float) -> None:
        after = _cpu_s(self.proc.pid)
        used = "unknown" if after is None or cpu_before_s is None else f"{after - cpu_before_s:.2f} s"
        self.stop_note = (
            f"did not exit within {timeout_s:g} s of the signal (CPU time it got meanwhile: {used}; "
            f"scheduler state {_sched_state(self.proc.pid)}); killed; last output: {self.last_words()}"
        )


def _cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of process ``pid`` so far (Linux /proc), None where unknown."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def _sched_state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return "?"


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port free right now (for a client such as MAVSDK that must bind it itself)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def emulator_config_toml(api_remote: int | tuple[int, int], *, gcs_remote: int | None = None, control: bool = True,
                         extra: str = "") -> str:  # fmt: skip
    """The emulator config for a run on loopback: its own ports left to the OS (0), vehicle i's API link sent to
    ``api_remote + i`` (an int) or ``api_remote[i]`` (a pair), the GCS link off unless ``gcs_remote`` names the
    port to send it to (another emulator or a QGC on this machine must not see test vehicles), a sim-control
    socket on a port the OS picks (``control``; -1 = none). ``extra``: more TOML, e.g. a ``[faults]`` table."""
    remote = str(api_remote) if isinstance(api_remote, int) else f"[{api_remote[0]}, {api_remote[1]}]"
    return (
        "[network]\n"
        'bind = "127.0.0.1"\n'
        'remote_host = "127.0.0.1"\n'
        "api_bind_port = 0\n"
        f"api_remote_port = {remote}\n"
        f"gcs_enabled = {'false' if gcs_remote is None else 'true'}\n"
        "gcs_bind_port = 0\n"
        f"gcs_remote_port = {14550 if gcs_remote is None else gcs_remote}\n"
        f"control_port = {0 if control else -1}\n" + extra
    )


def user_emulator_config(path: Path | None, *, signing: bool) -> tuple[str, bool]:
    """(the text of the user's emulator TOML, whether its plant is the 3-D one); EmulatorError (one line) if it
    cannot be read or holds tables the run sets itself."""
    if path is None:
        return "", False
    import tomllib

    try:
        text = Path(path).read_text(encoding="utf-8")
        doc = tomllib.loads(text)
    except OSError as exc:
        raise EmulatorError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise EmulatorError(f"{path}: not valid TOML: {exc}") from None
    if "network" in doc:
        raise EmulatorError(f"{path}: network: the mission sets the emulator's ports; remove this table")
    if signing and "signing" in doc:
        raise EmulatorError(f"{path}: signing: the vehicles' signing_key_file sets the keys; remove this table")
    try:
        kind, _ = plant_kind_of(doc.get("plant"), str(path))
    except ValueError as exc:
        raise EmulatorError(str(exc)) from None
    return text, kind == "3d"


def start_emulator(scenario: Path, api_remote: int | tuple[int, int], *, lockstep: bool = True,
                   speed: float | None = None, extra_toml: str = "", log_dir: Path | None = None,
                   signing_key_files: tuple[str | None, str | None] = (None, None),
                   gcs_remote: int | None = None, control: bool = True, separate_stderr: bool = False,
                   cwd: Path | None = None, emulator_config: Path | None = None) -> EmulatorProcess:  # fmt: skip
    """Run ``python -m sim_plant`` for ``scenario`` in a process group of its own, sending vehicle i's API traffic
    to ``api_remote + i`` (or ``api_remote[i]``); the config is ``emulator_config_toml``'s.

    ``lockstep``, else ``speed`` times real time (None: real time). ``signing_key_files``: each vehicle's signing
    key file (docs/signing.md), None for none. Output goes to ``log_dir/emulator.log`` (a temporary folder's
    when None, removed by ``stop``), stderr to ``emulator.err`` beside it with ``separate_stderr``. Returns at
    once; ``wait_ready`` waits for the ready line.

    ``emulator_config``: an emulator TOML of the user's (the plant, faults, parameters...) put before the generated
    tables; its ``[network]`` is the run's to set (EmulatorError if it has one). With ``[plant] kind = "3d"`` and a
    ``log_dir``, the 3-D plant writes its truth to ``log_dir/plant_truth.csv``.
    """
    user_text, plant3d = user_emulator_config(emulator_config, signing=any(signing_key_files))
    tmp = tempfile.TemporaryDirectory(prefix="mavlift-emu-")
    cfg = Path(tmp.name) / "emulator.toml"
    generated = emulator_config_toml(api_remote, gcs_remote=gcs_remote, control=control, extra=extra_toml)
    cfg.write_text(user_text + "\n" + generated if user_text else generated)
    if any(signing_key_files):
        names = [json.dumps(str(Path(f).resolve())) if f else '""' for f in signing_key_files]
        with cfg.open("a") as fh:
            fh.write(f"\n[signing]\nkey_file = [{names[0]}, {names[1]}]\n")
    args = [sys.executable, "-m", "sim_plant", "--scenario", str(scenario), "--config", str(cfg)]
    if lockstep:
        args.append("--lockstep")
    elif speed is not None:
        args += ["--speed", f"{speed:g}"]
    if plant3d and log_dir is not None:
        args += ["--truth-log", str(log_dir / "plant_truth.csv")]
    log_path = (log_dir or Path(tmp.name)) / "emulator.log"
    err_path = log_path.with_suffix(".err") if separate_stderr else None
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}  # every line in the log as it is written
    with open(log_path, "w") as log_fh, open(err_path or os.devnull, "w") as err_fh:
        # Its own session: out of reach of the terminal's Ctrl-C, which mavlift answers by landing (module
        # docstring); and it dies with its parent.
        proc = subprocess.Popen(args, stdout=log_fh, stderr=err_fh if err_path else subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, text=True, cwd=cwd, env=env, start_new_session=True,
                                preexec_fn=die_with_parent)  # fmt: skip
    emu = EmulatorProcess(proc, cfg, log_path, err_path, tmp)
    time.sleep(0.05)
    emu.check_alive()
    return emu
