"""Regenerate docs/results/: the paper's three simulation groups (§4) for all four laws.

Writes per group the figures (like the paper's Figs. 2-4), ``docs/results/metrics.md`` (tables and a
verdict on each claim of the paper, decided from the numbers, not written by hand) and ``metrics.json``.

Usage: python scripts/reproduce_paper.py [--out docs/results]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from mavlift.config import load_scenario  # noqa: E402
from mavlift.control.laws import LAW_NAMES  # noqa: E402
from mavlift.sim import Disturbance, simulate  # noqa: E402
from mavlift.sim.metrics import Metrics, metrics_table, result_metrics  # noqa: E402
from mavlift.sim.result import CSV_COLUMNS  # noqa: E402
from mavlift.viz.plots import plot_runs, plots_available  # noqa: E402

REACHED_M = 0.05  # "reaches the target": final error inside the 5 cm settling band after 100 s


def run_group(path: Path, out: Path | None, overrides: dict | None = None):  # type: ignore[no-untyped-def]
    s = load_scenario(path)
    if overrides:
        s = s.with_(**overrides)
    results = {law: simulate(s, law) for law in LAW_NAMES}
    metrics = {law: result_metrics(r, s) for law, r in results.items()}
    if out is not None and plots_available():
        runs = {law: {c: r.table()[:, j] for j, c in enumerate(CSV_COLUMNS)} for law, r in results.items()}
        plot_runs(runs, out, title=s.name)
    return s, metrics


def verdicts(g: dict[int, dict[str, Metrics]]) -> list[str]:
    out = []
    finals = [(max(m.final_error_m), k, law) for k, grp in g.items() for law, m in grp.items()]
    worst, wk, wlaw = max(finals)
    reached = worst < REACHED_M
    out.append(
        f"- **All laws reach the targets** (groups 1-3, final error < {REACHED_M * 100:.0f} cm at 100 s): "
        f"{'reproduced' if reached else 'NOT reproduced'} (largest final error {worst:.1e} m: {wlaw}, group {wk})."
    )
    for k in (1, 2):
        m = g[k]
        e3, p3, l3 = (m[x].peak_theta_deg[2] for x in ("energy", "pd", "lqr"))
        ok = e3 < p3 and e3 < l3
        out.append(
            f"- **Group {k}: the improved law suppresses swing more than PD and LQR**: "
            f"{'reproduced' if ok else 'NOT reproduced'} (peak |th3| {e3:.2f} deg vs PD {p3:.2f}, LQR {l3:.2f}; "
            f"residual after 10 s {m['energy'].residual_swing_deg[2]:.2f} vs {m['pd'].residual_swing_deg[2]:.2f}, "
            f"{m['lqr'].residual_swing_deg[2]:.2f} deg)."
        )
    m2 = g[2]
    ok = all(max(m2[x].final_error_m) < REACHED_M for x in ("energy", "pd"))
    out.append(
        "- **Group 2: robustness with unchanged gains** (energy and PD keep the group-1 gains): "
        f"{'reproduced' if ok else 'NOT reproduced'}; settling (5 cm) {m2['energy'].settling_time_5cm_s:.1f} s "
        f"(energy) vs {g[1]['energy'].settling_time_5cm_s:.1f} s in group 1."
    )
    m3 = g[3]
    rec = {x: m3[x].th3_recovery_s for x in ("energy", "pd", "lqr")}

    def fmt(v: tuple[float | None, ...]) -> str:
        return "/".join("never" if x is None else f"{x:.1f}" for x in v)

    def total(v: tuple[float | None, ...]) -> float:
        return float(sum(np.inf if x is None else x for x in v))

    ok = total(rec["energy"]) < total(rec["pd"]) and total(rec["energy"]) < total(rec["lqr"])
    margin_pd = total(rec["pd"]) - total(rec["energy"])
    out.append(
        "- **Group 3: th3 recovers faster after the disturbance with the improved law** "
        f"(time until |th3| stays < 0.5 deg, per pulse, s): {'reproduced' if ok else 'NOT reproduced'} "
        f"(energy {fmt(rec['energy'])}, PD {fmt(rec['pd'])}, LQR {fmt(rec['lqr'])}; "
        f"the lead over PD is {margin_pd:.1f} s in total)."
    )
    diffs = [
        abs(g[k]["energy"].peak_theta_deg[2] - g[k]["energy-basic"].peak_theta_deg[2])
        / g[k]["energy-basic"].peak_theta_deg[2]
        for k in (1, 2, 3)
    ]
    out.append(
        "- **Improved law (13) vs basic law (12)**: the extra terms change peak |th3| by at most "
        f"{100 * max(diffs):.2f} % across the groups. The swing-rate term K atan((sum th_dot^2) e_dot) is tiny "
        "because th_dot^2 is ~1e-4 (rad/s)^2 here, and the coordination term u_c acts on the UAVs' velocity "
        "difference, which stays near zero when both start and end in formation. Nearly all of the swing "
        "suppression over PD and LQR comes from the saturated (atan) PD structure of (12)."
    )
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "docs/results"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    groups: dict[int, dict[str, Metrics]] = {}
    tables = []
    for k in (1, 2, 3):
        _, m = run_group(ROOT / f"configs/paper_group{k}.toml", out / f"group{k}")
        groups[k] = m
        tables.append(
            f"### Group {k} (`configs/paper_group{k}.toml`)\n\n" + metrics_table(m, markdown=True, title="metric")
        )
    # The other readings of the group-3 disturbance, for transparency (docs/model.md, "Group 3").
    alt = []
    for label, kind, amp in (
        ("literal: th1 and th2 kicked +5 deg, th3 left", "angle_kick", (5.0, 5.0, 0.0)),
        ("force pulse over 0.5 s, whole chain", "angle_torque", (5.0, -5.0, 5.0)),
    ):
        d = tuple(Disturbance(kind, t, t + 0.5, amp) for t in (30.0, 60.0))
        _, m = run_group(ROOT / "configs/paper_group3.toml", None, {"disturbances": d})
        alt.append(f"#### Group 3, other reading: {label}\n\n" + metrics_table(m, markdown=True, title="metric"))
    text = [
        "# Reproduction of the paper's simulations (§4)",
        "",
        "Generated by `python scripts/reproduce_paper.py`; do not edit by hand. Model: regularised 7-DOF",
        "(eps = 1e-2, docs/model.md), compiled RK4 at 4 ms, continuous-time laws, limits not binding.",
        "",
        "## Verdict on the paper's claims",
        "",
        *verdicts(groups),
        "",
        "## Metrics",
        "",
        *[t + "\n" for t in tables],
        "## Other readings of the group-3 disturbance",
        "",
        *[t + "\n" for t in alt],
    ]
    (out / "metrics.md").write_text("\n".join(text))
    (out / "metrics.json").write_text(
        json.dumps({f"group{k}": {law: mm.as_dict() for law, mm in m.items()} for k, m in groups.items()}, indent=2)
        + "\n"
    )
    print("\n".join(text))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
