"""Soak: the bridge holds the payload at the target for a long time in lockstep, with a gust every minute.

The bundled emulator runs lockstep (``python -m sim_plant --lockstep``) with periodic gust pulses from its
own ``[plant.gust]`` table (a rectangular force on y1 and y2, the same every ``--gust-period-s`` of emulator
time). The bridge is the real CLI, ``mavlift mission run``, as a separate process, flying the scenario with
``mission.hold_s`` = ``--minutes``: it reaches the targets and holds them (the law keeps running) until that
much vehicle time has passed since OFFBOARD, then settles and lands as usual.

Measured, and printed as a Markdown report (``--report`` also writes it to a file):

* memory: VmRSS of the bridge and of the emulator (``/proc/<pid>/status``) just before the first gust
  (warm-up done: compiled kernels, buffers, the first minute of logging) and at the end of the hold;
* loop rate: control steps per minute of vehicle time, and per wall second, minute by minute;
* missed setpoints: steps two control periods or more apart in ``control.csv``, the emulator's lockstep
  gate timeouts and dropped setpoints, the bridge's repeated setpoints;
* peak swing and position error after each gust.

Usage: python scripts/soak.py [--minutes 30] [--config configs/paper_group1.toml] [--out DIR]
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import statistics
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from mavlift.backends.emulator_process import EmulatorProcess, open_link_pair, start_emulator  # noqa: E402
from mavlift.config import load_mission  # noqa: E402


@dataclass(frozen=True)
class Sample:
    """One look at both processes from the outside."""

    wall_s: float
    t_s: float  # emulator time
    modes: tuple[str, str]
    rss_bridge_kb: int
    rss_emulator_kb: int
    lockstep_timeouts: int
    csv_offset_s: float | None  # emulator time minus control.csv's t, read at the same moment


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError(f"no VmRSS for pid {pid}")


def last_csv_t(path: Path) -> float | None:
    """The ``t`` of the last complete row (rows are written whole and flushed, so the tail is current)."""
    try:
        with path.open("rb") as fh:
            fh.seek(0, 2)
            size = fh.tell()
            fh.seek(max(0, size - 4096))
            lines = fh.read().splitlines()
    except FileNotFoundError:
        return None
    if len(lines) < 2:
        return None
    try:
        return float(lines[-1].split(b",", 1)[0])
    except ValueError:
        return None


def wait_ready(emu: EmulatorProcess, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        emu.check_alive()
        try:
            emu.control({"cmd": "ping"})
            return
        except TimeoutError:
            continue
    raise RuntimeError("the emulator never answered on its control socket")


def monitor(emu: EmulatorProcess, bridge: subprocess.Popen[bytes], csv_path: Path, period_s: float,
            wall_limit_s: float) -> list[Sample]:  # fmt: skip
    samples: list[Sample] = []
    t0 = time.monotonic()
    while bridge.poll() is None:
        if time.monotonic() - t0 > wall_limit_s:
            bridge.terminate()  # Ctrl-C semantics: the bridge lands both vehicles
            bridge.wait(120)
            break
        try:
            t_csv = last_csv_t(csv_path)
            st = emu.control({"cmd": "state"})
            stats = emu.control({"cmd": "stats"})
            modes = (st["vehicles"][0]["mode"], st["vehicles"][1]["mode"])
            offboard = all(m == "OFFBOARD" for m in modes)
            samples.append(Sample(
                time.monotonic() - t0, st["t_s"], modes, rss_kb(bridge.pid), rss_kb(emu.proc.pid),
                stats["lockstep"]["timeouts"], st["t_s"] - t_csv if offboard and t_csv is not None else None,
            ))  # fmt: skip
        except (TimeoutError, FileNotFoundError, ProcessLookupError):
            pass  # one missed look (the process just exited, or the socket was busy): the next one counts
        time.sleep(period_s)
    return samples


def read_control(path: Path) -> tuple[list[float], list[list[float]], list[list[float]]]:
    """Flight-phase rows of control.csv: t, (th1, th2, th3) [deg], position error (4) [m]."""
    t: list[float] = []
    th: list[list[float]] = []
    err: list[list[float]] = []
    with path.open(newline="") as fh:
        rd = csv.reader(fh)
        head = next(rd)
        col = {n: k for k, n in enumerate(head)}
        ki = [col[n] for n in ("theta1", "theta2", "theta3")]
        kq = [col[n] for n in ("y1", "z1", "y2", "z2")]
        kd = [col[n] for n in ("y1d", "z1d", "y2d", "z2d")]
        kp = col["phase"]
        for r in rd:
            if r[kp] != "fly":
                continue
            t.append(float(r[0]))
            th.append([math.degrees(float(r[k])) for k in ki])
            err.append([float(r[a]) - float(r[b]) for a, b in zip(kq, kd, strict=True)])
    return t, th, err


def per_minute_rates(t: list[float]) -> list[float]:
    """Control steps per second of vehicle time in each whole minute of the flight phase."""
    if not t:
        return []
    t0 = t[0]
    counts: dict[int, int] = {}
    for x in t:
        k = int((x - t0) // 60.0)
        counts[k] = counts.get(k, 0) + 1
    whole = [k for k in counts if (k + 1) * 60.0 <= t[-1] - t0]
    return [counts[k] / 60.0 for k in sorted(whole)]


def stats3(xs: list[float]) -> str:
    if not xs:
        return "n/a"
    return f"min {min(xs):.1f}, median {statistics.median(xs):.1f}, max {max(xs):.1f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=30.0, help="hold at the target this long [emulator min]")
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper_group1.toml"))
    ap.add_argument("--out", help="folder for the run and the report (default: runs/soak-<time>)")
    ap.add_argument("--gust-force-n", type=float, default=20.0, help="gust force on y1 and on y2 [N]")
    ap.add_argument("--gust-duration-s", type=float, default=0.5)
    ap.add_argument("--gust-period-s", type=float, default=60.0)
    ap.add_argument("--first-gust-s", type=float, default=60.0, help="emulator time of the first gust [s]")
    ap.add_argument("--sample-s", type=float, default=2.0, help="wall seconds between looks at the processes")
    ap.add_argument("--report", help="also write the Markdown report here")
    args = ap.parse_args()
    if not (args.minutes > 0 and args.gust_period_s > args.gust_duration_s > 0):
        ap.error("--minutes must be positive and 0 < --gust-duration-s < --gust-period-s")

    out = Path(args.out) if args.out else ROOT / "runs" / f"soak-{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    src = Path(args.config)
    text = src.read_text()
    if "mission" in tomllib.loads(text):
        ap.error(f"{src} has its own [mission] table; the soak writes one (hold_s, timeout_s)")
    hold_s = args.minutes * 60.0
    cfg_path = out / "soak.toml"
    cfg_path.write_text(text + f"\n[mission]\nhold_s = {hold_s:g}\ntimeout_s = {hold_s + 300.0:g}\n")
    cfg = load_mission(cfg_path)
    f = args.gust_force_n
    gust_toml = (f"\n[plant.gust]\nforce_n = [{f:g}, 0.0, {f:g}, 0.0]\nperiod_s = {args.gust_period_s:g}\n"
                 f"duration_s = {args.gust_duration_s:g}\nstart_s = {args.first_gust_s:g}\n")  # fmt: skip

    l1, l2 = open_link_pair()
    port = l1.endpoint.port
    l1.close()
    l2.close()  # the bridge binds them next
    emu = start_emulator(cfg_path, port, lockstep=True, extra_toml=gust_toml, log_dir=out)
    run_dir = out / "run"
    wall0 = time.monotonic()
    try:
        wait_ready(emu)
        with (out / "bridge.log").open("wb") as log:
            bridge = subprocess.Popen(
                [sys.executable, "-m", "mavlift", "mission", "run", str(cfg_path), "--out", str(run_dir),
                 "--url", f"udpin://127.0.0.1:{port}", "--url", f"udpin://127.0.0.1:{port + 1}"],
                stdout=log, stderr=subprocess.STDOUT, cwd=ROOT,
            )  # fmt: skip
            samples = monitor(emu, bridge, run_dir / "control.csv", args.sample_s, wall_limit_s=hold_s * 2 + 600)
        final_stats = emu.control({"cmd": "stats"})
    finally:
        emu.stop()
    wall_total = time.monotonic() - wall0

    summary = json.loads((run_dir / "summary.json").read_text())
    t, th, err = read_control(run_dir / "control.csv")
    rate = cfg.mission.rate_hz
    # A missed step leaves two periods between rows; the rows' time is the newest vehicle timestamp of any
    # message, which jitters by a couple of ms around the 4 ms grid, so 1.5 periods would count jitter.
    gaps = sum(1 for a, b in itertools.pairwise(t) if b - a > 1.9 / rate)
    flying = [s for s in samples if s.modes == ("OFFBOARD", "OFFBOARD")]
    offsets = sorted(s.csv_offset_s for s in flying if s.csv_offset_s is not None)
    offset = offsets[len(offsets) // 2] if offsets else math.nan
    warm = next((s for s in flying if s.t_s >= args.first_gust_s - 5.0), flying[0] if flying else None)
    hold_end = (t[0] + offset + hold_s) if t else math.inf  # emulator time the hold is over
    end = next((s for s in reversed(flying) if s.t_s <= hold_end - 1.0), None)
    wall_rates = [
        (b.t_s - a.t_s) * rate / (b.wall_s - a.wall_s) for a, b in itertools.pairwise(flying)
        if b.wall_s > a.wall_s
    ]  # fmt: skip

    lines = [
        f"soak: {args.minutes:g} min hold of {cfg.scenario.name} at {rate:g} Hz, lockstep, gust "
        f"{f:g} N on y1 and y2 for {args.gust_duration_s:g} s every {args.gust_period_s:g} s from "
        f"{args.first_gust_s:g} s",
        f"exit status: {summary['exit_status']} ({summary['reason']}); final error "
        f"{max(abs(e) for e in summary['final_error_m'] or [math.nan]):.4f} m",
        f"wall time {wall_total:.0f} s for {final_stats['t_s']:.0f} s of emulator time "
        f"({final_stats['t_s'] / wall_total:.1f}x real time)",
        "",
        "| process | VmRSS after warm-up [MiB] | VmRSS at the end of the hold [MiB] | growth |",
        "|---|---:|---:|---:|",
    ]
    if warm is not None and end is not None:
        for name, a, b in (("bridge", warm.rss_bridge_kb, end.rss_bridge_kb),
                           ("emulator", warm.rss_emulator_kb, end.rss_emulator_kb)):  # fmt: skip
            lines.append(f"| {name} | {a / 1024:.1f} | {b / 1024:.1f} | {100.0 * (b - a) / a:+.1f} % |")
        lines.append(f"(warm-up sample at emulator t = {warm.t_s:.0f} s, end sample at t = {end.t_s:.0f} s)")
    lines += [
        "",
        f"- control steps per vehicle-second, per whole minute of the flight phase: {stats3(per_minute_rates(t))}",
        f"- control steps per wall second, between looks {args.sample_s:g} s apart: {stats3(wall_rates)}",
        f"- flight-phase steps: {len(t)}; gaps of two control periods or more: {gaps}",
        f"- emulator lockstep gate timeouts: {final_stats['lockstep']['timeouts']}; setpoints dropped: "
        f"{sum(sum(d.values()) for d in final_stats['setpoint_drops'])}; accepted: "
        f"{final_stats['setpoints_accepted']}",
        f"- bridge: repeated setpoints (no new telemetry within 2 periods): {summary['resent_setpoints']}; loop "
        f"latency p50 {summary['loop_latency_ms']['p50']:.3f} ms, p99 {summary['loop_latency_ms']['p99']:.3f} ms",
        "",
        "| gust | emulator t [s] | peak \\|th1\\| [deg] | peak \\|th2\\| [deg] | peak \\|th3\\| [deg] | peak position "
        "error [m] | error at the next gust [m] |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    n_gust = 0
    k = 0
    while t:
        g0 = args.first_gust_s + k * args.gust_period_s
        g1 = g0 + args.gust_period_s
        idx = [i for i, x in enumerate(t) if g0 <= x + offset < g1]
        if not idx:
            if g0 > t[-1] + offset:
                break
            k += 1
            continue
        if t[idx[-1]] + offset < g1 - 1.0:
            break  # the hold ended before this gust's minute was over
        peaks = [max(abs(th[i][j]) for i in idx) for j in range(3)]
        peak_err = max(max(abs(e) for e in err[i]) for i in idx)
        last_err = max(abs(e) for e in err[idx[-1]])
        lines.append(f"| {k + 1} | {g0:.0f} | {peaks[0]:.2f} | {peaks[1]:.2f} | {peaks[2]:.2f} | {peak_err:.3f} | "
                     f"{last_err:.4f} |")  # fmt: skip
        n_gust += 1
        k += 1
    lines.append(f"({n_gust} gusts; control.csv t + {offset:.3f} s = emulator time)")
    report = "\n".join(lines) + "\n"
    print(report)
    (out / "soak.json").write_text(json.dumps({"samples": [s.__dict__ for s in samples], "stats": final_stats},
                                              indent=1))  # fmt: skip
    if args.report:
        Path(args.report).write_text(report)
    return 0 if summary["exit_status"] == "COMPLETE" else 1


if __name__ == "__main__":
    sys.exit(main())
