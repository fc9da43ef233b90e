"""Shared fixtures for the verification tests: the paper's scenarios, a hand-built law, helpers.

Nothing here is computed by the code under test except loading the configs; every expected number used by
the tests is derived in the tests themselves from the paper (the project's shared ``seed/paper.txt``).
"""

from __future__ import annotations

import inspect
import math
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

from mavlift.config import load_scenario
from mavlift.control.kernels import law_kernel
from mavlift.control.laws import KernelSpec, Target
from mavlift.control.remarks import ForceCommand
from mavlift.model.params import FloatArray, PlantParams, State
from mavlift.sim.scenario import Scenario

# Hypothesis profiles (HYPOTHESIS_PROFILE=...): "ci", the default, draws the same examples on every run so a
# red suite is reproducible and never flaky; "dev" draws fresh ones and keeps failures in .hypothesis/;
# "thorough" runs 25x the examples of the property tests that scale with it (tests/test_fuzz_*.py).
settings.register_profile("ci", derandomize=True, database=None, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None)
settings.register_profile("thorough", max_examples=5000, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

REPO_ROOT = Path(__file__).resolve().parents[1]
CONFIGS = REPO_ROOT / "configs"

# --- test tiers ----------------------------------------------------------------------------------------------
# Every test that starts a process (the emulator, PX4, the 3-D plant, `python -m mavlift`) is in the
# `integration` tier, so `-m "not integration and not px4"` is a fast tier for working. Modules are marked by
# this rule (what their source starts), not by hand; a test the rule missed and that starts such a process
# anyway fails at once, naming itself (``_no_unmarked_processes``), so the tier cannot silently grow slow.

_STARTS_PROCESSES = re.compile(
    r"\b(subprocess|Popen|start_emulator|Px4Sitl|start_free|Px4PlantRun|start_for_mission)\b"
)
_module_starts: dict[str, bool] = {}


def _starts_processes(item: pytest.Item) -> bool:
    mod = getattr(item, "module", None)
    if mod is None:
        return False
    name = mod.__name__
    if name not in _module_starts:
        try:
            _module_starts[name] = bool(_STARTS_PROCESSES.search(inspect.getsource(mod)))
        except (OSError, TypeError):
            _module_starts[name] = False
    return _module_starts[name]


# --- parallel workers ----------------------------------------------------------------------------------------
# The suite runs on pytest-xdist workers (`-n`, `--dist loadgroup` in pyproject.toml). Most of its time is waiting
# on processes that fly in vehicle time, not CPU: two workers on two cores cut it by a third. The
# groups keep what must not be split or doubled: every PX4 check runs on one worker, one PX4 pair at a time (PX4's
# real-time threads starve the rest of a 2-core machine; two pairs at once would double that), and each other
# module stays on one worker, so its module-scoped rig (an emulator, a flown mission) starts once.
PX4_GROUP = "px4"


def _is_px4(item: pytest.Item) -> bool:
    cs = getattr(item, "callspec", None)
    return item.get_closest_marker("px4") is not None or (cs is not None and cs.params.get("target") == "px4")


def xdist_group_of(item: pytest.Item) -> str:
    """The worker group of a test: PX4's one group, or its own module's."""
    return PX4_GROUP if _is_px4(item) else item.nodeid.split("::", 1)[0]


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("integration") is None and _starts_processes(item):
            item.add_marker(pytest.mark.integration)
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(xdist_group_of(item)))


def _is_project_process(args: object) -> str | None:
    """The executable of a Popen call if it is one of the project's processes (Python, PX4), else None."""
    argv = list(args) if isinstance(args, list | tuple) else str(args).split()
    if not argv:
        return None
    exe = str(argv[0])
    return exe if exe == sys.executable or Path(exe).name in ("python", "python3", "px4") else None


@pytest.fixture(autouse=True)
def _no_unmarked_processes(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    node = request.node
    if node.get_closest_marker("integration") is not None or node.get_closest_marker("px4") is not None:
        yield
        return
    real_init = subprocess.Popen.__init__

    def guarded(self: subprocess.Popen[bytes], args: object, *a: object, **kw: object) -> None:
        exe = _is_project_process(args)
        if exe is not None:
            why = "a process-starting test belongs to the integration tier (pytestmark = pytest.mark.integration)"
            pytest.fail(f"{node.nodeid} starts {Path(exe).name}: {why}", pytrace=False)
        real_init(self, args, *a, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(subprocess.Popen, "__init__", guarded)
    yield


# The paper's §4 numbers, typed in from paper.txt (not read from the configs).
GROUP1_PARAMS = {"m1": 10.0, "m2": 10.0, "m3": 5.0, "l0": 2.0, "l1": 8.0, "l2": 8.0, "l3": 3.0, "g": 9.8}
GROUP2_PARAMS = {"m1": 10.0, "m2": 10.0, "m3": 8.0, "l0": 4.0, "l1": 10.0, "l2": 10.0, "l3": 1.0, "g": 9.8}


def scenario_path(group: int) -> Path:
    return CONFIGS / f"paper_group{group}.toml"


@pytest.fixture(scope="session")
def group1() -> Scenario:
    return load_scenario(scenario_path(1))


@pytest.fixture(scope="session")
def group2() -> Scenario:
    return load_scenario(scenario_path(2))


@pytest.fixture(scope="session")
def group3() -> Scenario:
    return load_scenario(scenario_path(3))


@pytest.fixture(scope="session")
def params1() -> PlantParams:
    return PlantParams(**GROUP1_PARAMS)


@pytest.fixture(scope="session")
def params2() -> PlantParams:
    return PlantParams(**GROUP2_PARAMS)


@dataclass(frozen=True)
class SpecLaw:
    """A law built by hand from a kernel id and a packed gain vector (e.g. with a gain's sign flipped)."""

    name: str
    spec: KernelSpec

    def kernel_spec(self) -> KernelSpec:
        return self.spec

    def update(self, state: State, target: Target) -> ForceCommand:
        out = np.empty(4)
        law_kernel(self.spec.law_id, self.spec.gains, state.x, target.as_array(), out)
        return ForceCommand(*(float(v) for v in out))


def random_params(rng: np.random.Generator, eps: float = 1e-2) -> PlantParams:
    """A physically plausible random plant (masses 1..20 kg, lengths 0.5..12 m)."""
    return PlantParams(
        m1=float(rng.uniform(1, 20)),
        m2=float(rng.uniform(1, 20)),
        m3=float(rng.uniform(0.5, 10)),
        l0=float(rng.uniform(0.5, 5)),
        l1=float(rng.uniform(0.5, 12)),
        l2=float(rng.uniform(0.5, 12)),
        l3=float(rng.uniform(0.1, 4)),
        g=float(rng.uniform(9.0, 10.0)),
        eps=eps,
    )


def random_state(rng: np.random.Generator, shape: tuple[int, ...] = ()) -> tuple[FloatArray, FloatArray]:
    """Random (q, q_dot) of shape (*shape, 7): positions within 20 m, angles within (-1.4, 1.4) rad."""
    q = np.concatenate([rng.uniform(-20, 20, (*shape, 4)), rng.uniform(-1.4, 1.4, (*shape, 3))], axis=-1)
    q_dot = rng.uniform(-3, 3, (*shape, 7))
    return q, q_dot


def mirror_q(q: FloatArray) -> FloatArray:
    """Reflect the system about the vertical axis y = 0 and swap the UAVs' roles.

    UAV 1's cable end at y1 + l1 sin th1 becomes UAV 2's at y2' - l2 sin th2' with y2' = -y1, th2' = th1
    (cable 2 is measured the mirrored way); the payload tilt's term l3 sin th3 flips, so th3' = -th3.
    Valid as a symmetry only when m1 = m2 and l1 = l2.
    """
    q = np.asarray(q, dtype=np.float64)
    y1, z1, y2, z2, t1, t2, t3 = (q[..., i] for i in range(7))
    return np.stack([-y2, z2, -y1, z1, t2, t1, -t3], axis=-1)


def mirror_u(u: FloatArray) -> FloatArray:
    """The force components (u1..u4) under the same reflection: horizontal forces flip and swap UAVs."""
    u = np.asarray(u, dtype=np.float64)
    return np.stack([-u[..., 2], u[..., 3], -u[..., 0], u[..., 1]], axis=-1)


def hover_thrust(m_uav: float, m3: float, g: float) -> float:
    """Remark 1's vertical offset: each UAV's weight plus half the payload's (paper: (m_i + m3/2) g)."""
    return (m_uav + 0.5 * m3) * g


def deg(x: float) -> float:
    return math.radians(x)


# Laws typed in from the paper (§3.1 and §4), as references for the code's kernels.


def energy_law_paper(e: FloatArray, e_dot: FloatArray, th_dot: FloatArray, s: Scenario) -> FloatArray:
    """Law (13)-(14): u = -K_p atan e - K_d atan e_dot - K atan((sum th_dot^2) e_dot) - u_c."""
    g = s.gains.energy
    kp, kd, k = np.array(g.k_p), np.array(g.k_d), np.array(g.k)
    w = float(np.sum(np.asarray(th_dot) ** 2))
    uc = np.array([
        g.k_y * g.k_y1 * math.atan(g.k_y1 * e_dot[0] - g.k_y2 * e_dot[2]),
        g.k_z * g.k_z1 * math.atan(g.k_z1 * e_dot[1] - g.k_z2 * e_dot[3]),
        g.k_y * g.k_y2 * math.atan(g.k_y2 * e_dot[2] - g.k_y1 * e_dot[0]),
        g.k_z * g.k_z2 * math.atan(g.k_z2 * e_dot[3] - g.k_z1 * e_dot[1]),
    ])  # fmt: skip
    return -kp * np.arctan(e) - kd * np.arctan(e_dot) - k * np.arctan(w * np.asarray(e_dot)) - uc


def basic_law_paper(e: FloatArray, e_dot: FloatArray, s: Scenario) -> FloatArray:
    """Law (12): u = -K_p atan e - K_d atan e_dot."""
    g = s.gains.energy
    return -np.array(g.k_p) * np.arctan(e) - np.array(g.k_d) * np.arctan(e_dot)


def pd_law_paper(e: FloatArray, e_dot: FloatArray, s: Scenario) -> FloatArray:
    """§4's PD baseline: u_i = -k_pi e_i - k_di e_i_dot."""
    return -np.array(s.gains.pd.k_p) * np.asarray(e) - np.array(s.gains.pd.k_d) * np.asarray(e_dot)
