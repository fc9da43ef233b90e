"""A control law in plain Python: the paper's PD baseline (§4), u_i = -k_pi e_i - k_di e_i_dot, with no numba.

Fly it offline or on the emulator by naming the file and the class (docs/laws.md):

    mavlift simulate configs/paper_group1.toml --law docs/examples/plain_pd.py:PlainPD
    mavlift mission run configs/paper_group1.toml --emulator --law docs/examples/plain_pd.py:PlainPD

It is the built-in ``pd`` law term by term, so both fly the same trajectory (tests/test_law_contract.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from mavlift.control import ForceCommand, PDGains, Target
from mavlift.model.params import State
from mavlift.sim.scenario import Scenario


@dataclass(frozen=True)
class PlainPD:
    """PD on each UAV coordinate: e = (y1 - y1d, z1 - z1d, y2 - y2d, z2 - z2d) [m], e_dot its rate [m/s]."""

    gains: PDGains
    name: ClassVar[str] = "plain-pd"

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> PlainPD:
        """The scenario's PD gains ([gains.pd] of the config): how mavlift builds a law named file.py:Class."""
        return cls(scenario.gains.pd)

    def update(self, state: State, target: Target) -> ForceCommand:
        """u_t = (u1, u2, u3, u4) [N]: the thrusts' Y and Z parts minus (m_i + m3/2) g, as eq. (1) wants."""
        q, q_dot = state.q, state.q_dot
        goal = (target.y1d, target.z1d, target.y2d, target.z2d)
        k_p, k_d = self.gains.k_p, self.gains.k_d
        u = [-k_p[i] * (float(q[i]) - goal[i]) - k_d[i] * float(q_dot[i]) for i in range(4)]
        return ForceCommand(u[0], u[1], u[2], u[3])
