"""What a mission flies on: the one interface of every backend, and the one watchdog over them.

A backend is whatever answers on the two vehicles' links: the bundled emulator (``emulator``: the paper's plant or
the 3-D plant), PX4 SITL with SIH (``px4_run``), PX4 SITL on the 3-D plant (``px4_plant``), or vehicles already
running somewhere (``VehiclesBackend``: ``--url``, real hardware, a PX4 started by hand). Its life:

1. ``configure(cfg)``: the mission config as flown, with the vehicles' URLs and system ids of what it will start
   (before the run folder is made, so a config error leaves nothing behind);
2. ``start(cfg, run_dir, tlog)``: start it, wait until the vehicles are ready, return the two links to fly
   (``BackendStartError`` with the exit code: nothing was armed);
3. ``check_alive()``, called by ``watchdog`` from the mission's waits: ``BackendLostError`` once a part has died;
4. ``stop()``, always (idempotent), after the mission has landed both; ``artefacts()`` lists what it left in
   the run folder (logs, ULogs, the plant's truth).

Adding a backend (Gazebo, a rig) is one new module with one class; ``cli.fly.select_backend`` names it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from mavlift.errors import MavliftError
from mavlift.link.transport import MavlinkLink

if TYPE_CHECKING:
    from mavlift.offboard.settings import MissionConfig
    from mavlift.runlog.tlog import TlogWriter


class BackendStartError(MavliftError):
    """The backend did not start or never became ready; nothing was armed. ``exit_code``: 2 for bad input or a
    busy resource named in one line (a config the emulator refused, a PX4 instance taken), 1 otherwise."""

    def __init__(self, why: str, exit_code: int = 2) -> None:
        super().__init__(why)
        self.exit_code = exit_code


class BackendLostError(MavliftError):
    """A part of a running backend died. ``frozen``: its world stopped with it (the emulator, the 3-D plant:
    PX4's clock is the plant's), so no landing can be flown in it and every wait must end; otherwise (one PX4
    instance of two) it is reported once, so the abort's landing of the other vehicle runs to its end."""

    def __init__(self, why: str, *, frozen: bool) -> None:
        super().__init__(why)
        self.frozen = frozen


class Backend:
    """The interface (module docstring). The base class is the do-nothing part every backend shares."""

    #: Short name for messages and summary.json ("emulator", "px4-sih", "px4-3d", "vehicles").
    name: str = "backend"
    #: How often the watchdog may call ``check_alive`` [s of wall time] (a waitpid per control step costs 3 %).
    check_every_s: float = 0.05

    def configure(self, cfg: MissionConfig) -> MissionConfig:
        """The config as flown: the vehicles' URLs and system ids of what this backend starts."""
        return cfg

    def start(self, cfg: MissionConfig, run_dir: Path | None, tlog: TlogWriter | None) -> list[MavlinkLink]:
        """Start, wait until ready, return the links to vehicle 1 and 2 (``run_dir`` None: a dry run)."""
        raise NotImplementedError

    def check_alive(self) -> None:
        """Raise ``BackendLostError`` if a part has died."""

    def stop(self) -> None:
        """Stop everything it started (idempotent); collect its logs into the run folder."""

    def artefacts(self) -> list[Path]:
        """Files it left in the run folder."""
        return []


def open_links(cfg: MissionConfig, tlog: TlogWriter | None) -> list[MavlinkLink]:
    """A link to each vehicle of ``cfg`` (its URL, signing key); none left open if one fails (e.g. a refused TCP
    connect, raised as it is)."""
    links: list[MavlinkLink] = []
    try:
        for k, v in enumerate(cfg.vehicles):
            links.append(MavlinkLink(v.url, tlog=tlog, signing_key=v.signing_key, link_id=k))
    except BaseException:
        for link in links:
            link.close()
        raise
    return links


class VehiclesBackend(Backend):
    """Vehicles that are already running (``--url``, real hardware, PX4 SITL started by ``mavlift px4 start``):
    nothing to start or stop, only the links to open."""

    name = "vehicles"

    def start(self, cfg: MissionConfig, run_dir: Path | None, tlog: TlogWriter | None) -> list[MavlinkLink]:
        return open_links(cfg, tlog)


def watchdog(backend: Backend, abort: Callable[[str], BaseException]) -> Callable[[], None]:
    """A fleet watchdog: ``abort(why)`` raised when ``backend.check_alive()`` finds a part dead, checked at most
    every ``backend.check_every_s``. A frozen world is raised at every check (every wait must end); any other
    loss once per reason, so the waits of the abort that follows (landing the survivor) run on."""
    next_check = 0.0
    reported: set[str] = set()

    def check() -> None:
        nonlocal next_check
        now = time.monotonic()
        if now < next_check:
            return
        next_check = now + backend.check_every_s
        try:
            backend.check_alive()
        except BackendLostError as exc:
            why = str(exc)
            if exc.frozen or why not in reported:
                reported.add(why)
                raise abort(why) from None

    return check
