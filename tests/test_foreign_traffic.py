"""Valid but unwanted traffic: a second MAVLink client on a flying vehicle's own API port.

PX4 takes a setpoint or a command from any source as long as it is addressed to it (target system and
component match or are 0; px4-facts §1.5, §2.1): without MAVLink 2 signing, a foreign client in OFFBOARD
steers the vehicle and can disarm it. The emulator does the same, so this pins down what the bridge does
then (docs/offboard.md "Foreign traffic"): it cannot tell foreign setpoints from its own, it does not take
the foreign client's ACKs, and when a foreign kill lands the mission ends with a named reason, the other
vehicle is taken out of OFFBOARD, and nothing is left armed in OFFBOARD without a setpoint stream.
"""

from __future__ import annotations

import json
import socket
import sys
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavlift.backends.emulator_process import EmulatorProcess, open_link_pair, start_emulator
from mavlift.config import load_mission
from mavlift.link import px4
from mavlift.link.clock import MonotonicClock
from mavlift.offboard.fleet import Fleet
from mavlift.offboard.mission import Mission, MissionStatus
from mavlift.offboard.vehicle import Vehicle
from mavlift.runlog.run import RunFolder
from sim_plant.settings import FAST_FIDELITY_TOML

pytestmark = pytest.mark.integration

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "paper_group1.toml"
FOREIGN_SETPOINTS = 20


def _control(emu: EmulatorProcess, **req: Any) -> dict[str, Any]:
    return emu.control(req)


def test_a_foreign_client_is_obeyed_and_its_kill_ends_the_mission_with_a_named_reason(tmp_path: Path) -> None:
    cfg = load_mission(CONFIG)
    run = RunFolder(tmp_path / "run", config_file=CONFIG)
    l1, l2 = open_link_pair(tlog=run.tlog)
    # Free-running before OFFBOARD at 1x, not 4x: a 0.1 s stall of this shared machine is then no stale link.
    emu = start_emulator(CONFIG, l1.endpoint.port, lockstep=True, log_dir=tmp_path,
                         extra_toml=FAST_FIDELITY_TOML + "[clock]\nfree_speed = 1.0\n")  # fmt: skip
    foreign = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        fleet = Fleet([Vehicle(0, 1, l1), Vehicle(1, 2, l2)], MonotonicClock())
        mission = Mission(cfg, fleet, run, out=sys.stderr)
        dest = ("127.0.0.1", emu.api_port(0))
        # Another ground station (sysid 246) on vehicle 1's API port, addressing vehicle 1 as the bridge does.
        mav = mavlink.MAVLink(None, srcSystem=246, srcComponent=190)
        done: dict[str, Any] = {"setpoints": 0}

        def intrude(m: Mission = mission) -> None:
            if m.phase != "fly" or m.steps < 50:
                return
            if done["setpoints"] < FOREIGN_SETPOINTS:  # "cut the thrust", one per pass of the bridge's loop
                foreign.sendto(bytes(mav.set_attitude_target_encode(0, 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.0)
                                     .pack(mav)), dest)  # fmt: skip
                done["setpoints"] += 1
            elif "kill_at" not in done:
                foreign.sendto(bytes(mav.command_long_encode(1, 1, px4.Cmd.COMPONENT_ARM_DISARM, 0, 0.0,
                                                             float(px4.FORCE_ARM_DISARM_MAGIC), 0, 0, 0, 0, 0)
                                     .pack(mav)), dest)  # fmt: skip
                done["kill_at"] = fleet.clock.now()

        fleet.watchdogs.append(intrude)
        result = mission.run()
        stats = _control(emu, cmd="stats")
        state = _control(emu, cmd="state")
    finally:
        foreign.close()
        l1.close()
        l2.close()
        emu.stop()
    # The kill is accepted (no signing) and the mission says why it ended, without a traceback.
    assert "kill_at" in done, f"the intruder never acted: {result.status.name}: {result.reason}"
    assert result.status is MissionStatus.OFFBOARD_LOST, result.reason
    assert "vehicle 1" in result.reason and "disarmed" in result.reason, result.reason
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["exit_status"] == "OFFBOARD_LOST"
    # The foreign setpoints were taken exactly like the bridge's (which sends both vehicles the same number).
    accepted = stats["setpoints_accepted"]
    assert accepted[0] - accepted[1] == FOREIGN_SETPOINTS, accepted
    # The kill's ACK went to the bridge's address (the link's peer) but was not taken as the bridge's own.
    ack = fleet.vehicles[0].acks.get(int(px4.Cmd.COMPONENT_ARM_DISARM))
    assert ack is not None and ack.rx_s < done["kill_at"]
    assert stats["counters"].get("ack_accepted", 0) >= 5  # arm x2, OFFBOARD x2, the kill
    # Nothing left armed in OFFBOARD without a stream: vehicle 1 is down, vehicle 2 went to Hold.
    v1, v2 = state["vehicles"]
    assert not v1["armed"] and v1["mode"] != "OFFBOARD"
    assert v2["mode"] == "AUTO.LOITER", v2
