"""Offline closed-loop simulation: one scenario, or a batch of many at once.

``simulate`` runs the compiled fixed-step RK4 (``integrate.py``) by default, or, for a plain-Python law
(no ``kernel_spec``, docs/laws.md), the same loop driven from Python (``pylaw.py``); ``method`` may name a scipy
``solve_ivp`` integrator ("DOP853", "Radau", ...) for reference runs, driven by the same compiled
right-hand side and law. ``simulate_batch`` runs N scenarios in one parallel compiled call per chunk and
gives the same answer as N single runs.
"""

from __future__ import annotations

import itertools
import sys
from collections.abc import Callable, Sequence

import numpy as np

from mavlift.control.laws import Law, compiled_spec, law_memory
from mavlift.control.registry import law_label
from mavlift.model.dynamics import storage_function
from mavlift.model.params import N_X, FloatArray
from mavlift.sim.disturbance import DIST_COLS, KIND_KICK, pack_disturbances
from mavlift.sim.integrate import N_CMD, actuate_kernel, command_kernel, run_batch_kernel, run_kernel
from mavlift.sim.pylaw import law_command, run_python_law
from mavlift.sim.result import ExitStatus, Result
from mavlift.sim.scenario import Scenario
from mavlift.sim.stepper import no_external_forces, not_held, plant_rhs

ProgressFn = Callable[[int, int], None]


def _ctrl_array(s: Scenario) -> FloatArray:
    return s.controller_params.nominal_array()


def _lim_array(s: Scenario) -> FloatArray:
    return s.limits.as_array()


def _make_result(s: Scenario, law_name: str, t: FloatArray, x: FloatArray, cmd: FloatArray, status: int) -> Result:
    q, q_dot = x[:, :7], x[:, 7:]
    e = q[:, :4] - s.target_state()
    V = storage_function(q, q_dot, e, np.array(s.gains.energy.k_p), s.params)
    return Result(
        scenario=s.name,
        law=law_name,
        t=t,
        q=q,
        q_dot=q_dot,
        u=cmd[:, 0:4],
        f=cmd[:, 4:6],
        phi=cmd[:, 6:8],
        clip=cmd[:, 8].astype(np.int64),
        a=cmd[:, 9:11],
        V=V,
        status=ExitStatus(status),
    )


def _n_out(s: Scenario) -> int:
    return s.n_steps // s.out_every + 1


def simulate(scenario: Scenario, law: Law | str, *, method: str = "rk4", rtol: float = 1e-10,
             atol: float = 1e-10) -> Result:  # fmt: skip
    """Fly ``law`` (a Law or its name) on ``scenario``; ``method`` "rk4" (compiled, default) or a solve_ivp name."""
    if isinstance(law, str):
        law = scenario.law(law)
    if method != "rk4":
        return _simulate_ivp(scenario, law, method, rtol, atol)
    s = scenario
    spec = compiled_spec(law)
    if spec is None:
        status, t, x, cmd = run_python_law(
            law, s.start.x, s.params.as_array(), _ctrl_array(s), s.target, _lim_array(s),
            pack_disturbances(s.disturbances, s.params), s.dt_s, s.n_steps, s.out_every, s.ctrl_every,
        )  # fmt: skip
        return _make_result(s, law_label(law), t, x, cmd, status)
    n_out = _n_out(s)
    out_t = np.zeros(n_out)
    out_x = np.zeros((n_out, N_X))
    out_cmd = np.zeros((n_out, N_CMD))
    status, n = run_kernel(
        s.start.x, s.params.as_array(), _ctrl_array(s), s.target_state(), spec.law_id, spec.gains,
        _lim_array(s), pack_disturbances(s.disturbances, s.params), s.dt_s, s.n_steps, s.out_every,
        s.ctrl_every, out_t, out_x, out_cmd,
    )  # fmt: skip
    return _make_result(s, law_label(law), out_t[:n], out_x[:n], out_cmd[:n], status)


def _simulate_ivp(s: Scenario, law: Law, method: str, rtol: float, atol: float) -> Result:
    """Reference integration with scipy, split at every disturbance edge (the right-hand side jumps there)."""
    from scipy.integrate import solve_ivp  # here, not at the top: scipy costs every CLI start 0.4 s

    if s.control_rate_hz is not None:
        raise ValueError("a sampled (control_rate_hz) law needs method='rk4'")
    if law_memory(law) is not None:
        raise ValueError(f"law {law_label(law)!r} keeps state (it is sampled): it needs method='rk4'")
    spec = compiled_spec(law)
    prm, ctrl, lim, tgt = s.params.as_array(), _ctrl_array(s), _lim_array(s), s.target_state()
    dist = pack_disturbances(s.disturbances, s.params)
    U, qdd, u4, rec, dx = np.zeros(7), np.zeros(7), np.zeros(4), np.zeros(N_CMD), np.zeros(N_X)
    held, ext = not_held(), no_external_forces()

    def command(x: FloatArray, rec: FloatArray) -> None:
        if spec is None:
            law_command(law, x, s.target, rec)
            actuate_kernel(prm, ctrl, lim, u4, rec)
        else:
            command_kernel(x, spec.law_id, spec.gains, tgt, prm, ctrl, lim, u4, rec)

    t_win = [0.0]  # the segment's midpoint: which disturbance windows are on is constant per segment

    def f(_t: float, x: FloatArray) -> FloatArray:
        command(x, rec)
        plant_rhs(t_win[0], x, u4, held, prm, dist, ext, U, qdd, dx)
        return dx.copy()

    t_eval = np.arange(_n_out(s)) * s.output_dt_s
    edges = sorted({e for row in dist for e in (row[1], row[2]) if 0 < e < s.duration_s})
    bounds = [0.0, *edges, s.duration_s]
    x = s.start.x.copy()
    ts, xs = [], []
    for a, b in itertools.pairwise(bounds):
        t_win[0] = 0.5 * (a + b)
        for row in dist:
            if row[0] == KIND_KICK and abs(row[1] - a) < 1e-12:
                x[:7] += row[3:10]
        seg = t_eval[(t_eval >= a - 1e-12) & ((t_eval < b - 1e-12) | (b == s.duration_s))]
        sol = solve_ivp(f, (a, b), x, method=method, t_eval=seg, rtol=rtol, atol=atol)
        if not sol.success:
            break
        ts.append(sol.t)
        xs.append(sol.y.T)
        x = sol.y[:, -1].copy() if sol.t.size and sol.t[-1] == b else _advance(f, a, b, x, method, rtol, atol)
    t = np.concatenate(ts) if ts else np.zeros(0)
    X = np.concatenate(xs) if xs else np.zeros((0, N_X))
    cmd = np.zeros((t.size, N_CMD))
    for i in range(t.size):
        command(X[i], cmd[i])
    status = ExitStatus.COMPLETE.value if t.size == t_eval.size else ExitStatus.NAN_STATE.value
    return _make_result(s, law_label(law), t, X, cmd, status)


def _advance(f: Callable[[float, FloatArray], FloatArray], a: float, b: float, x: FloatArray, method: str,
             rtol: float, atol: float) -> FloatArray:  # fmt: skip
    from scipy.integrate import solve_ivp

    sol = solve_ivp(f, (a, b), x, method=method, rtol=rtol, atol=atol)
    return sol.y[:, -1].copy()


def _stderr_progress(done: int, total: int) -> None:
    width = 30
    filled = width * done // max(total, 1)
    sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} runs")
    if done >= total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def simulate_batch(
    scenarios: Sequence[Scenario],
    laws: Sequence[Law | str] | Law | str,
    *,
    chunk: int = 100,
    progress: ProgressFn | bool | None = None,
) -> list[Result]:
    """Run N scenarios (same duration, step, output step and control rate) in parallel compiled chunks.

    ``laws`` is one law for all or one per scenario. ``progress=True`` draws a bar on stderr; a callable
    gets (done, total) after every chunk.
    """
    n = len(scenarios)
    if n == 0:
        return []
    law_list = list(laws) if isinstance(laws, Sequence) and not isinstance(laws, str) else [laws] * n
    if len(law_list) != n:
        raise ValueError(f"simulate_batch: {len(law_list)} laws for {n} scenarios")
    resolved = [sc.law(lw) if isinstance(lw, str) else lw for sc, lw in zip(scenarios, law_list, strict=True)]
    if any(compiled_spec(lw) is None for lw in resolved):
        # A plain-Python law cannot enter the parallel compiled call: one run after the other, same answers.
        report_py: ProgressFn | None = _stderr_progress if progress is True else (progress or None)
        out_py = []
        for i, (sc, lw) in enumerate(zip(scenarios, resolved, strict=True)):
            out_py.append(simulate(sc, lw))
            if report_py is not None and ((i + 1) % chunk == 0 or i + 1 == n):
                report_py(i + 1, n)
        return out_py
    ref = scenarios[0]
    for sc in scenarios[1:]:
        if (sc.n_steps, sc.dt_s, sc.out_every, sc.ctrl_every) != (
            ref.n_steps,
            ref.dt_s,
            ref.out_every,
            ref.ctrl_every,
        ):
            raise ValueError(f"simulate_batch: scenario {sc.name!r} has other time settings than {ref.name!r}")
    report: ProgressFn | None = _stderr_progress if progress is True else (progress or None)
    n_out = _n_out(ref)
    n_dist = max(max(len(sc.disturbances) for sc in scenarios), 1)
    results: list[Result] = []
    for lo in range(0, n, chunk):
        part = range(lo, min(lo + chunk, n))
        m = len(part)
        dist = np.zeros((m, n_dist, DIST_COLS))
        dist[:, :, 1:3] = np.inf
        for j, i in enumerate(part):
            d = pack_disturbances(scenarios[i].disturbances, scenarios[i].params)
            dist[j, : d.shape[0]] = d
        specs = [compiled_spec(resolved[i]) for i in part]
        out_t = np.zeros((m, n_out))
        out_x = np.zeros((m, n_out, N_X))
        out_cmd = np.zeros((m, n_out, N_CMD))
        status = np.zeros(m, dtype=np.int64)
        written = np.zeros(m, dtype=np.int64)
        run_batch_kernel(
            np.stack([scenarios[i].start.x for i in part]),
            np.stack([scenarios[i].params.as_array() for i in part]),
            np.stack([_ctrl_array(scenarios[i]) for i in part]),
            np.stack([scenarios[i].target_state() for i in part]),
            np.array([sp.law_id for sp in specs], dtype=np.int64),  # type: ignore[union-attr]
            np.stack([sp.gains for sp in specs]),  # type: ignore[union-attr]
            np.stack([_lim_array(scenarios[i]) for i in part]),
            dist, ref.dt_s, ref.n_steps, ref.out_every, ref.ctrl_every, out_t, out_x, out_cmd, status, written,
        )  # fmt: skip
        for j, i in enumerate(part):
            k = int(written[j])
            results.append(
                _make_result(
                    scenarios[i], law_label(resolved[i]), out_t[j, :k], out_x[j, :k], out_cmd[j, :k], int(status[j])
                )
            )
        if report is not None:
            report(len(results), n)
    return results
