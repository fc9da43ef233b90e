"""Monte Carlo over parameter uncertainty: the paper's robustness claim ("the law tolerates parameter changes
with unchanged gains", §4 group 2) made quantitative.

Each run draws the *plant's* parameters around the scenario's (uniform within +-spread). The gains never
change; whether the controller's model-based terms know the draw is a choice (``known_params``). All runs go
through ``simulate_batch`` (parallel, compiled), in chunks (``samples_of``) that ``mavlift montecarlo`` hands to
the sweep engine (``mavlift.sweep.engine.montecarlo_on_engine``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from mavlift.sim.metrics import result_metrics
from mavlift.sim.scenario import Scenario
from mavlift.sim.simulate import ProgressFn, simulate_batch

SPREADABLE: tuple[str, ...] = ("m1", "m2", "m3", "l1", "l2", "l3")
#: A run succeeds if it completes, ends within 5 cm of both targets and holds the 5 cm band before the end.
SUCCESS_FINAL_M = 0.05
#: The definition printed under the table of ``mavlift montecarlo``.
SUCCESS_NOTE = (
    f"success: the run completes (no divergence, NaN or limit), ends within {100 * SUCCESS_FINAL_M:g} cm of both "
    "targets and has settled in the 5 cm band before the end"
)


def parse_spread(text: str) -> dict[str, float]:
    """``"m3=0.3,l1=0.2"`` -> {"m3": 0.3, "l1": 0.2}; fractions in [0, 0.9]. ValueError (one line) otherwise."""
    out: dict[str, float] = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        if "=" not in item:
            raise ValueError(f"--spread: {item!r} is not NAME=FRACTION")
        name, val = (x.strip() for x in item.split("=", 1))
        if name not in SPREADABLE:
            raise ValueError(f"--spread: unknown parameter {name!r} (choose from {', '.join(SPREADABLE)})")
        try:
            f = float(val)
        except ValueError:
            raise ValueError(f"--spread: {name}={val!r} is not a number") from None
        if not (math.isfinite(f) and 0.0 <= f <= 0.9):
            raise ValueError(f"--spread: {name}={f:g} must be a fraction in [0, 0.9]")
        out[name] = f
    if not out:
        raise ValueError("--spread: give at least one NAME=FRACTION")
    return out


@dataclass(frozen=True)
class Sample:
    """One run: the drawn plant parameters and how the law did."""

    law: str
    params: dict[str, float]
    status: str
    success: bool
    settling_5cm_s: float | None
    final_error_m: float
    peak_theta3_deg: float


def draw_scenarios(s: Scenario, n: int, spread: dict[str, float], seed: int, *,
                   known_params: bool = True) -> list[Scenario]:  # fmt: skip
    """n scenarios whose plant parameters are drawn uniformly within +-spread of ``s``'s.

    ``known_params``: the controller's model-based terms (Remark 1's weight compensation, the LQR design)
    use the drawn plant, only the gains stay fixed: the paper's group-2 claim. False: the controller keeps
    ``s``'s parameters, i.e. real parameter uncertainty.
    """
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        changes = {name: getattr(s.params, name) * (1.0 + rng.uniform(-f, f)) for name, f in spread.items()}
        plant = replace(s.params, **changes)
        out.append(
            s.with_(name=f"{s.name}-mc{k}", params=plant, nominal=plant if known_params else s.controller_params)
        )
    return out


def run_montecarlo(s: Scenario, law: str, n: int, spread: dict[str, float], *, seed: int = 0,
                   known_params: bool = True, output_dt_s: float = 0.1,
                   progress: ProgressFn | bool | None = None) -> list[Sample]:  # fmt: skip
    """n runs of ``law`` on plants drawn around ``s``; the same seed draws the same plants for every law."""
    return samples_of(draw_runs(s, n, spread, seed, known_params=known_params, output_dt_s=output_dt_s), law,
                      tuple(spread), progress=progress)  # fmt: skip


def draw_runs(s: Scenario, n: int, spread: dict[str, float], seed: int, *, known_params: bool = True,
              output_dt_s: float = 0.1) -> list[Scenario]:  # fmt: skip
    """``draw_scenarios``' runs as they are simulated (output every ``output_dt_s``, or every step if coarser)."""
    drawn = draw_scenarios(s, n, spread, seed, known_params=known_params)
    return [sc.with_(output_dt_s=max(output_dt_s, sc.dt_s)) for sc in drawn]


def samples_of(scen: Sequence[Scenario], law: str, spread_keys: Sequence[str], *,
               progress: ProgressFn | bool | None = None) -> list[Sample]:  # fmt: skip
    """Simulate ``scen`` under ``law`` (one compiled batch) and judge each run: a chunk of a Monte Carlo study,
    as the sweep engine runs it (``mavlift montecarlo``) or ``run_montecarlo`` does in this process."""
    results = simulate_batch(list(scen), law, progress=progress)
    samples = []
    for sc, r in zip(scen, results, strict=True):
        m = result_metrics(r, sc)
        final = max(m.final_error_m)
        ok = m.exit_status == "COMPLETE" and final < SUCCESS_FINAL_M and m.settling_time_5cm_s is not None
        samples.append(Sample(
            law=law, params={k: getattr(sc.params, k) for k in spread_keys}, status=m.exit_status, success=ok,
            settling_5cm_s=m.settling_time_5cm_s, final_error_m=final, peak_theta3_deg=m.peak_theta_deg[2],
        ))  # fmt: skip
    return samples


def summarise(samples: list[Sample]) -> dict[str, float | int | None]:
    """Success rate and the distributions' quantiles for one law."""
    settle = np.array([x.settling_5cm_s for x in samples if x.settling_5cm_s is not None])
    peak = np.array([x.peak_theta3_deg for x in samples])

    def q(a: np.ndarray, p: float) -> float | None:
        return float(np.percentile(a, p)) if a.size else None

    return {
        "runs": len(samples),
        "success_rate": float(np.mean([x.success for x in samples])) if samples else 0.0,
        "settling_5cm_s_median": q(settle, 50),
        "settling_5cm_s_p90": q(settle, 90),
        "peak_theta3_deg_median": q(peak, 50),
        "peak_theta3_deg_p90": q(peak, 90),
        "peak_theta3_deg_max": float(peak.max()) if peak.size else None,
    }
