"""The swing observer's cost per update on the bridge's hot path, against the control step's own in the same run.

One ``SwingObserver.update`` (docs/observer.md: the pulls, the compiled prediction and measurement Jacobians, the
Kalman gain) per HIGHRES_IMU sample, on configs/px4_payload.toml's pair hanging at rest under hover thrust (both
cables taut, the filter tracking: the path every flown sample takes), and the mission's control step
(``offboard.step.step_vector``, the energy law with Remark 1, the lateral hold and both setpoints) on the same
vehicles' snapshot: the baseline, measured in the same run, since the machine's load changes the absolute numbers.
Prints the median and 99th percentile [us] of each and the ratio of the medians.

Usage: python scripts/bench_observer.py [--updates 2000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from mavlift.config import load_mission  # noqa: E402
from mavlift.estimation import ObserverParams, SwingObserver, VehicleSample  # noqa: E402
from mavlift.machine import conditions as machine_conditions  # noqa: E402
from mavlift.offboard.step import N_SNAPSHOT, plan_step, step_vector  # noqa: E402


def _percentiles_us(samples_s: list[float]) -> tuple[float, float]:
    a = np.asarray(samples_s) * 1e6
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=2000)
    a = ap.parse_args()
    if a.updates < 100:
        print(f"bench_observer: --updates {a.updates}: must be at least 100", file=sys.stderr)
        return 2
    cfg = load_mission(ROOT / "configs" / "px4_payload.toml")
    s = cfg.scenario
    p = s.params
    maps = (cfg.vehicles[0].mapping, cfg.vehicles[1].mapping)
    obs = SwingObserver(ObserverParams.from_plant(p), maps)
    # the pair hanging at rest, cables plumb: each rotor holds its vehicle and half the payload
    share_n = 0.5 * p.m3 * p.g
    f = (p.m1 * p.g + share_n, p.m2 * p.g + share_n)
    rel_n = p.l0 - (float(s.start.q[2]) - float(s.start.q[0]))  # vehicle 2's NED north so that the hooks are l0 apart
    level = (1.0, 0.0, 0.0, 0.0)
    still = (0.0, 0.0, 0.0)
    samples = [
        VehicleSample(level, (0.0, 0.0, -(f[i] - share_n) / m), (rel_n * i, 0.0, -3.0), still, f[i], 3.0)
        for i, m in enumerate((p.m1, p.m2))
    ]
    dt = 0.02  # HIGHRES_IMU at 50 Hz, as the bridge requests it
    for k in range(300):  # past the lift-off and converge_s gates: tracking, as in flight
        obs.update(k * dt, samples[0], samples[1])
    if not obs._tracking:  # the benchmark must time the tracking path
        print(f"bench_observer: the observer is not tracking ({obs.last and obs.last.reason})", file=sys.stderr)
        return 1
    plan = plan_step(maps, s.law("energy"), s.target, s.controller_params, s.limits,
                     (cfg.vehicles[0].thrust_map, cfg.vehicles[1].thrust_map))  # fmt: skip
    snap = np.zeros(N_SNAPSHOT)
    step_vector(plan, snap)  # compiled (or loaded) before timing
    t_obs: list[float] = []
    t_law: list[float] = []
    for k in range(a.updates):  # interleaved: both see the same load
        t0 = time.perf_counter()
        obs.update((300 + k) * dt, samples[0], samples[1])
        t1 = time.perf_counter()
        step_vector(plan, snap)
        t2 = time.perf_counter()
        t_obs.append(t1 - t0)
        t_law.append(t2 - t1)
    print(f"machine: {machine_conditions()}")
    o50, o99 = _percentiles_us(t_obs)
    l50, l99 = _percentiles_us(t_law)
    print(f"observer update: p50 {o50:.0f} us, p99 {o99:.0f} us ({a.updates} updates)")
    print(f"control step (baseline): p50 {l50:.0f} us, p99 {l99:.0f} us")
    print(f"ratio of the medians: {o50 / l50:.1f} x the control step")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
