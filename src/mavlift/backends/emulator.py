"""The bundled emulator as a mission's backend: ``python -m sim_plant`` in lockstep with the bridge, the paper's
plant or (``[plant] kind = "3d"`` in its settings file) the 3-D plant behind it (launched by
``backends.emulator_process``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

from mavlift.backends.base import Backend, BackendLostError, BackendStartError
from mavlift.backends.emulator_process import EmulatorError, EmulatorProcess, open_link_pair, start_emulator
from mavlift.link.transport import MavlinkLink

if TYPE_CHECKING:
    from mavlift.offboard.settings import MissionConfig
    from mavlift.runlog.tlog import TlogWriter

#: Wall seconds for the emulator's ready line (its first start compiles the plant's kernels).
READY_TIMEOUT_S = 60.0


class EmulatorBackend(Backend):
    """``mission run --emulator [FILE]``: the scenario ``scenario`` flown on a fresh emulator with the settings
    file ``emulator_config`` (None: its defaults). Its log (and the 3-D plant's truth) goes into the run folder."""

    name = "emulator"
    check_every_s = 0.02

    def __init__(self, scenario: Path, emulator_config: Path | None) -> None:
        self.scenario = Path(scenario)
        self.emulator_config = emulator_config
        self.process: EmulatorProcess | None = None
        self._run_dir: Path | None = None

    def configure(self, cfg: MissionConfig) -> MissionConfig:
        # The bridge binds the ports and the emulator sends to them: the config's URLs are not used. Its vehicles
        # are system ids 1 and 2.
        vs = tuple(dataclasses.replace(v, sysid=i + 1) for i, v in enumerate(cfg.vehicles))
        return dataclasses.replace(cfg, vehicles=vs)

    def start(self, cfg: MissionConfig, run_dir: Path | None, tlog: TlogWriter | None) -> list[MavlinkLink]:
        l1, l2 = open_link_pair(tlog=tlog)
        try:
            for k, (link, v) in enumerate(zip((l1, l2), cfg.vehicles, strict=True)):
                if v.signing_key is not None:
                    link.enable_signing(v.signing_key, link_id=k)
            try:
                self.process = start_emulator(
                    self.scenario, l1.endpoint.port, lockstep=True, log_dir=run_dir,
                    signing_key_files=(cfg.vehicles[0].signing_key_file, cfg.vehicles[1].signing_key_file),
                    emulator_config=self.emulator_config,
                )  # fmt: skip
                self.process.wait_ready(READY_TIMEOUT_S)
            except EmulatorError as exc:
                if self.process is not None and self.process.proc.poll() == 2:
                    # bad input the emulator named (its config, the scenario for its plant): one line, exit 2
                    raise BackendStartError(self.process.last_words().removeprefix("sim_plant: error: ")) from None
                raise BackendStartError(str(exc), exit_code=1) from None
        except BaseException:
            l1.close()
            l2.close()
            raise
        self._run_dir = run_dir
        return [l1, l2]

    def check_alive(self) -> None:
        p = self.process
        if p is not None and p.proc.poll() is not None:
            raise BackendLostError(f"the emulator exited ({p.proc.returncode}): {p.last_words()}", frozen=True)

    def stop(self) -> None:
        if self.process is not None:
            self.process.stop()

    def artefacts(self) -> list[Path]:
        if self._run_dir is None:
            return []
        return [p for p in (self._run_dir / "emulator.log", self._run_dir / "plant_truth.csv") if p.exists()]
