"""One contract for every law: ``update(state, target) -> ForceCommand`` (paper §3.1 and §4).

That is all a law must have (``Law``): the offline simulator and the bridge run any such object, calling
``update`` from Python. A law may also expose ``kernel_spec()`` (``CompiledLaw``): the compiled kernel id and
packed gains, which the simulator and the bridge then run instead (the fast path of the four built-in laws),
and its ``update`` runs that same kernel, so the law a test checks is the law the simulator flies.
docs/laws.md shows how to add a law; ``mavlift.control.registry`` names them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from mavlift.control.gains import EnergyGains, LQRGains, PDGains
from mavlift.control.kernels import LAW_ENERGY, LAW_LINEAR, LAW_NONE, N_GAINS, law_kernel, pack_energy, pack_linear
from mavlift.control.lqr import linear_gain_matrix
from mavlift.control.remarks import ForceCommand, min_loop_rate_hz
from mavlift.model.params import FloatArray, PlantParams, State

#: The paper's laws (``--law all`` flies these four).
LAW_NAMES: tuple[str, ...] = ("energy", "energy-basic", "pd", "lqr")
#: Built-in laws beyond the paper (``control.payload``): stateful, plain Python around a compiled kernel.
BEYOND_PAPER: tuple[str, ...] = ("payload",)


@dataclass(frozen=True)
class Target:
    """Target positions xi_1d = (y1d, z1d), xi_2d = (y2d, z2d) [m] (paper eq. (9))."""

    y1d: float
    z1d: float
    y2d: float
    z2d: float

    def as_array(self) -> FloatArray:
        return np.array([self.y1d, self.z1d, self.y2d, self.z2d], dtype=np.float64)


@dataclass(frozen=True)
class KernelSpec:
    """What the compiled simulator needs to run a law: kernel id and packed gains (N_GAINS,)."""

    law_id: int
    gains: FloatArray


class Law(Protocol):
    """A control law: a pure function of the state (paper coordinates, [m], [rad] and rates) and the target
    [m], giving u_t = (u1, u2, u3, u4) [N] of eq. (1) (the thrusts' Y and Z parts minus (m_i + m3/2) g)."""

    @property
    def name(self) -> str: ...

    def update(self, state: State, target: Target) -> ForceCommand: ...


class LawMemory(Protocol):
    """A stateful law's memory for one run (an integrator, a filter): stepped once per control sample.

    ``step(state, target, t_s, hold)`` gives the sample's command and advances the memory from the previous
    sample's time to ``t_s`` [s] (simulation time offline, vehicle time on the bridge); ``hold=True`` freezes
    the memory (the bridge outside its flight phase) but still gives the command."""

    def step(self, state: State, target: Target, t_s: float, hold: bool = False) -> ForceCommand: ...


class StatefulLaw(Law, Protocol):
    """A law with memory (docs/laws.md, "Stateful laws"): ``memory()`` is a fresh one per run, and the
    simulator and the bridge call its ``step`` once per control sample instead of ``update`` at RK4 stages.
    ``update`` stays the pure part (the command of a fresh memory)."""

    def memory(self) -> LawMemory: ...


def law_memory(law: Law) -> LawMemory | None:
    """A fresh memory of a stateful law, None for a stateless one."""
    fn = getattr(law, "memory", None)
    return None if fn is None else fn()  # type: ignore[no-any-return]


class CompiledLaw(Law, Protocol):
    """A law that also names its compiled kernel: the simulator and the bridge run that instead of ``update``."""

    def kernel_spec(self) -> KernelSpec: ...


#: The spec of a law without a kernel: LAW_NONE writes NaN, so no caller can mistake it for a command.
NO_KERNEL = KernelSpec(LAW_NONE, np.zeros(N_GAINS))


class RateBoundLaw(Law, Protocol):
    """A law that knows the slowest loop it stays stable at: ``min_loop_rate_hz(p)`` [Hz] for the controller's
    plant ``p`` (the mission refuses a slower ``rate_hz`` unless ``allow_low_rate``, and warns under twice it)."""

    def min_loop_rate_hz(self, p: PlantParams) -> float: ...


def law_min_rate_hz(law: Law, p: PlantParams) -> float | None:
    """The law's ``min_loop_rate_hz(p)`` [Hz], or None for a law that states none (PD, LQR, a plain law)."""
    fn = getattr(law, "min_loop_rate_hz", None)
    return None if fn is None else float(fn(p))


def compiled_spec(law: Law) -> KernelSpec | None:
    """The law's ``kernel_spec()``, or None for a plain-Python law (which then runs through ``update``)."""
    fn = getattr(law, "kernel_spec", None)
    return None if fn is None else fn()


#: The additive terms of every law, as slices of its packed gain vector: (energy kernel, linear kernel).
#: The energy law (13)-(14) is a sum of independent terms and the linear laws are linear, so each term is
#: the same kernel run with every other gain set to zero: no second copy of any formula.
TERM_NAMES: tuple[str, ...] = ("position", "velocity", "swing", "coordination")
_ENERGY_TERMS = {"position": slice(0, 4), "velocity": slice(4, 8), "swing": slice(8, 12), "coordination": slice(12, 18)}
_LINEAR_COLS = {"position": range(0, 4), "velocity": range(4, 8), "swing": range(8, 14), "coordination": range(0)}


def term_gains(law: Law) -> dict[str, FloatArray]:
    """Per term of ``TERM_NAMES``, the law's packed gains with every other term's gains zeroed: the law's own
    kernel run with them gives that term alone (``law_terms``). Fixed for a law, so a loop builds them once.
    A plain-Python law has no terms: its gains are zeros for ``LAW_NONE``, whose kernel gives NaN."""
    spec = compiled_spec(law) or NO_KERNEL
    out: dict[str, FloatArray] = {}
    for name in TERM_NAMES:
        g = np.zeros_like(spec.gains)
        if spec.law_id == LAW_ENERGY:
            sl = _ENERGY_TERMS[name]
            g[sl] = spec.gains[sl]
        elif spec.law_id == LAW_LINEAR:
            K, Km = spec.gains.reshape(4, 14), g.reshape(4, 14)
            for c in _LINEAR_COLS[name]:
                Km[:, c] = K[:, c]
        out[name] = g
    return out


def law_terms(law: Law, state: State, target: Target) -> dict[str, FloatArray]:
    """u_t split into its terms (each (4,) [N], summing to ``law.update``): for (13) -K_p atan(e) (position),
    -K_d atan(e_dot) (velocity), -K atan(|th_dot|^2 e_dot) (swing) and -u_c (coordination); for PD and LQR
    the parts acting on e, e_dot and the angles; NaN for a plain-Python law (no terms known)."""
    law_id = (compiled_spec(law) or NO_KERNEL).law_id
    x, tgt = state.x, target.as_array()
    out: dict[str, FloatArray] = {}
    for name, g in term_gains(law).items():
        u = np.empty(4)
        law_kernel(law_id, g, x, tgt, u)
        out[name] = u
    return out


def _run(spec: KernelSpec, state: State, target: Target) -> ForceCommand:
    out = np.empty(4)
    law_kernel(spec.law_id, spec.gains, state.x, target.as_array(), out)
    return ForceCommand(float(out[0]), float(out[1]), float(out[2]), float(out[3]))


@dataclass(frozen=True)
class EnergyLaw:
    """Improved energy-based law (13) with the coordination term (14):

    u_t = -K_p atan(e) - K_d atan(e_dot) - K atan((th1_dot^2 + th2_dot^2 + th3_dot^2) e_dot) - u_c.
    """

    gains: EnergyGains
    name: ClassVar[str] = "energy"

    def kernel_spec(self) -> KernelSpec:
        g = self.gains
        return KernelSpec(LAW_ENERGY, pack_energy(g.k_p, g.k_d, g.k, (g.k_y, g.k_y1, g.k_y2), (g.k_z, g.k_z1, g.k_z2)))

    def min_loop_rate_hz(self, p: PlantParams) -> float:
        """Half the fastest mode the coordination term (14) puts on the UAVs [Hz] (``remarks.min_loop_rate_hz``)."""
        return min_loop_rate_hz(self.gains, p)

    def update(self, state: State, target: Target) -> ForceCommand:
        return _run(self.kernel_spec(), state, target)


@dataclass(frozen=True)
class BasicEnergyLaw:
    """Basic energy-based law (12): u_t = -K_p atan(e) - K_d atan(e_dot)."""

    gains: EnergyGains
    name: ClassVar[str] = "energy-basic"

    def kernel_spec(self) -> KernelSpec:
        g = self.gains
        return KernelSpec(LAW_ENERGY, pack_energy(g.k_p, g.k_d, np.zeros(4), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))

    def min_loop_rate_hz(self, p: PlantParams) -> float:
        """Half the fastest mode k_d / m puts on the UAVs [Hz] (``remarks.min_loop_rate_hz``, basic)."""
        return min_loop_rate_hz(self.gains, p, basic=True)

    def update(self, state: State, target: Target) -> ForceCommand:
        return _run(self.kernel_spec(), state, target)


@dataclass(frozen=True)
class PDLaw:
    """PD baseline of §4: u_i = -k_pi e_i - k_di e_i_dot."""

    gains: PDGains
    name: ClassVar[str] = "pd"

    def kernel_spec(self) -> KernelSpec:
        K = np.zeros((4, 14))
        for i in range(4):
            K[i, i] = self.gains.k_p[i]
            K[i, 4 + i] = self.gains.k_d[i]
        return KernelSpec(LAW_LINEAR, pack_linear(K))

    def update(self, state: State, target: Target) -> ForceCommand:
        return _run(self.kernel_spec(), state, target)


@dataclass(frozen=True)
class LQRLaw:
    """LQR baseline of §4: per-UAV state feedback on position, velocity and its cable's swing."""

    gains: LQRGains
    name: ClassVar[str] = "lqr"

    def kernel_spec(self) -> KernelSpec:
        return KernelSpec(LAW_LINEAR, pack_linear(linear_gain_matrix(self.gains)))

    def update(self, state: State, target: Target) -> ForceCommand:
        return _run(self.kernel_spec(), state, target)
