"""Offline simulator speed, each figure next to a baseline measured in the same run.

1. One 100 s group-1 run with the improved law: the compiled fixed-step RK4 (the default) against scipy's
   solve_ivp DOP853 at rtol 1e-8 on the same compiled right-hand side. Accuracy of both against a tight
   reference (DOP853, rtol 1e-12).
2. A batch of N (default 1000) such runs with perturbed parameters: ``simulate_batch`` against a
   per-scenario loop of ``simulate`` (timed on a subset and reported as a rate, since the rate is what
   the loop would keep up over all N).

Usage: python scripts/bench_sim.py [--n 1000] [--loop-n 100] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from mavlift.config import load_scenario  # noqa: E402
from mavlift.machine import conditions  # noqa: E402
from mavlift.model import coriolis_matrix, gravity_vector, regularised_mass_matrix  # noqa: E402
from mavlift.model.params import PlantParams  # noqa: E402
from mavlift.sim import simulate, simulate_batch  # noqa: E402


def best_of(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def straightforward_run(s, rtol: float):  # type: ignore[no-untyped-def]
    """The baseline a first implementation would write: numpy matrices, a dense 7x7 solve, solve_ivp DOP853."""
    from scipy.integrate import solve_ivp

    p, g = s.params, s.gains.energy
    tgt = s.target_state()
    kp, kd, k = np.array(g.k_p), np.array(g.k_d), np.array(g.k)
    mg = np.array([(p.m1 + p.m3 / 2) * p.g, (p.m2 + p.m3 / 2) * p.g])

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        q, qd = x[:7], x[7:]
        e, ed = q[:4] - tgt, qd[:4]
        uc = np.array([
            g.k_y * g.k_y1 * np.arctan(g.k_y1 * ed[0] - g.k_y2 * ed[2]),
            g.k_z * g.k_z1 * np.arctan(g.k_z1 * ed[1] - g.k_z2 * ed[3]),
            g.k_y * g.k_y2 * np.arctan(g.k_y2 * ed[2] - g.k_y1 * ed[0]),
            g.k_z * g.k_z2 * np.arctan(g.k_z2 * ed[3] - g.k_z1 * ed[1]),
        ])  # fmt: skip
        u = -kp * np.arctan(e) - kd * np.arctan(ed) - k * np.arctan(np.sum(qd[4:] ** 2) * ed) - uc
        f = np.hypot(u[[0, 2]], u[[1, 3]] + mg)  # Remark 1 (no limit binds in this run)
        phi = np.arctan2([-u[0], u[2]], u[[1, 3]] + mg)
        U = np.zeros(7)
        U[:4] = [
            -f[0] * np.sin(phi[0]),
            f[0] * np.cos(phi[0]) - mg[0],
            f[1] * np.sin(phi[1]),
            f[1] * np.cos(phi[1]) - mg[1],
        ]
        M = regularised_mass_matrix(q, p)
        qdd = np.linalg.solve(M, U - coriolis_matrix(q, qd, p) @ qd - gravity_vector(q, p))
        return np.concatenate([qd, qdd])

    t_eval = np.arange(0, s.duration_s + 1e-9, s.output_dt_s)
    return solve_ivp(rhs, (0, s.duration_s), s.start.x, method="DOP853", t_eval=t_eval, rtol=rtol, atol=rtol)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=1000, help="batch size")
    ap.add_argument("--loop-n", type=int, default=100, help="runs timed for the per-scenario loop baseline")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    s = load_scenario(ROOT / "configs/paper_group1.toml")
    duration = s.duration_s
    print(f"# bench_sim: group 1, improved law, {duration:g} s per run, dt = {s.dt_s * 1e3:g} ms; "
          f"{os.cpu_count()} CPUs")  # fmt: skip
    print(f"conditions before: {conditions().describe()}")
    simulate(s, "energy")  # compile / load the cache outside the timing

    ref = simulate(s, "energy", method="DOP853", rtol=1e-12, atol=1e-12)
    t_rk4 = best_of(lambda: simulate(s, "energy"), args.repeat)
    t0 = time.perf_counter()
    base = straightforward_run(s, 1e-8)
    t_base = time.perf_counter() - t0
    t_ivp = best_of(lambda: simulate(s, "energy", method="DOP853", rtol=1e-8, atol=1e-8), 1)
    rk4 = simulate(s, "energy")
    ivp = simulate(s, "energy", method="DOP853", rtol=1e-8, atol=1e-8)
    err_rk4 = float(np.abs(rk4.q[:, :4] - ref.q[:, :4]).max())
    err_ivp = float(np.abs(ivp.q[:, :4] - ref.q[:, :4]).max())
    err_base = float(np.abs(base.y.T[:, :4] - ref.q[:, :4]).max())
    print("\n## single run")
    print(f"{'integrator':<44} {'wall [s]':>9} {'sim s / wall s':>15} {'max |pos err| [m]':>18}")
    print(
        f"{'baseline: solve_ivp DOP853 1e-8, numpy rhs':<44} {t_base:9.3f} {duration / t_base:15.0f} {err_base:18.2e}"
    )
    print(f"{'solve_ivp DOP853 1e-8, compiled rhs':<44} {t_ivp:9.3f} {duration / t_ivp:15.0f} {err_ivp:18.2e}")
    print(f"{'compiled RK4 (default)':<44} {t_rk4:9.3f} {duration / t_rk4:15.0f} {err_rk4:18.2e}")
    print(f"speed-up vs the numpy solve_ivp baseline: {t_base / t_rk4:.0f}x; vs solve_ivp on the compiled rhs: "
          f"{t_ivp / t_rk4:.1f}x;  real-time factor: {duration / t_rk4:.0f}x")  # fmt: skip

    rng = np.random.default_rng(1)
    p = s.params
    scen = []
    for k in range(args.n):
        f = rng.uniform(0.8, 1.2, size=4)
        pp = PlantParams(p.m1, p.m2, p.m3 * f[0], p.l0, p.l1 * f[1], p.l2 * f[2], p.l3 * f[3], p.g, p.eps)
        scen.append(s.with_(name=f"mc{k}", params=pp, nominal=p, output_dt_s=0.1))
    simulate_batch(scen[:4], "energy")  # compile the parallel kernel outside the timing
    t_batch = best_of(lambda: simulate_batch(scen, "energy"), max(1, args.repeat - 1))
    m = min(args.loop_n, args.n)
    t_loop = best_of(lambda: [simulate(sc, "energy") for sc in scen[:m]], 1)
    same = simulate_batch(scen[:3], "energy")
    agree = max(float(np.abs(a.q - simulate(sc, "energy").q).max()) for a, sc in zip(same, scen[:3], strict=True))
    rate_batch = args.n * duration / t_batch
    rate_loop = m * duration / t_loop
    print(f"\n## batch of {args.n} runs (parameters +-20 %)")
    print(f"{'method':<30} {'wall [s]':>9} {'scenario-s / wall s':>20}")
    print(f"{f'per-scenario loop ({m} runs)':<30} {t_loop:9.2f} {rate_loop:20.0f}")
    print(f"{'simulate_batch (parallel)':<30} {t_batch:9.2f} {rate_batch:20.0f}")
    print(f"speed-up vs loop: {rate_batch / rate_loop:.2f}x;  {args.n} x {duration:g} s in {t_batch:.1f} s; "
          f"batch vs single runs max |diff| {agree:.1e}")  # fmt: skip
    print(f"conditions after: {conditions().describe()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
