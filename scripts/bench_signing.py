"""What MAVLink 2 signing costs per frame, as ratios against unsigned in the same run.

1. **Send**: frame one SET_ATTITUDE_TARGET (the bridge's per-step message) and one LOCAL_POSITION_NED (the
   emulator's gated stream) from a packed payload: ``wire.frame`` (unsigned) vs ``Signing.frame``.
2. **Receive**: ``wire.Decoder.datagram`` of the same frames on the fast path, without a key vs with a key
   (signature checked, stream timestamp checked).
3. **Lockstep mission** (``--mission``): group 1 through ``mavlift mission run --emulator``, unsigned vs with
   signing keys on both vehicles, wall time of each (the whole bridge + emulator, both ends signing).

Usage: python scripts/bench_signing.py [--n 50000] [--mission]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from mavlift.link import wire  # noqa: E402
from mavlift.link.signing import Signing, new_key, write_key_file  # noqa: E402


def per_call_us(fn: Callable[[], object], n: int) -> float:
    best = float("inf")
    for _ in range(5):  # best of 5: the machine is shared
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def frames_bench(n: int) -> None:
    key = new_key()
    sat = wire.spec("SET_ATTITUDE_TARGET")
    lpn = wire.spec("LOCAL_POSITION_NED")
    cases = {
        "SET_ATTITUDE_TARGET": (sat, sat.pack(1234, 0, 0, 7, [1.0, 0.01, -0.02, 0.0], 0.0, 0.0, 0.0, 0.55)),
        "LOCAL_POSITION_NED": (lpn, lpn.pack(1234, 1.0, 2.0, -8.0, 0.1, 0.2, -0.3)),
    }
    print(f"per frame, best of 5 x {n} [us]            unsigned   signed   ratio")
    for name, (s, payload) in cases.items():
        signer = Signing(key)
        u = per_call_us(lambda s=s, payload=payload: wire.frame(s, payload, 1, 1, 1), n)
        g = per_call_us(lambda s=s, payload=payload, signer=signer: signer.frame(s, payload, 1, 1, 1), n)
        print(f"  send    {name:<28} {u:8.2f} {g:8.2f}   {g / u:5.2f}x")
    for name, (s, payload) in cases.items():
        plain = wire.frame(s, payload, 1, 1, 1)
        tx = Signing(key)
        signed = [tx.frame(s, payload, 1, 1, 1) for _ in range(5 * n + 10)]
        d_plain = wire.Decoder(fast=wire.fast_decoders((name,)))
        d_signed = wire.Decoder(fast=wire.fast_decoders((name,)))
        d_signed.signing = Signing(key)
        it = iter(signed)  # each signed frame once: a repeated one would be judged a replay
        u = per_call_us(lambda d=d_plain, f=plain: d.datagram(f), n)
        g = per_call_us(lambda d=d_signed, it=it: d.datagram(next(it)), n)
        assert d_signed.signing.stats.rejected == 0
        print(f"  receive {name:<28} {u:8.2f} {g:8.2f}   {g / u:5.2f}x")


def mission_bench() -> None:
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        base = (ROOT / "configs" / "paper_group1.toml").read_text()
        write_key_file(tmp / "a.key", new_key())
        write_key_file(tmp / "b.key", new_key())
        plain = tmp / "plain.toml"
        plain.write_text(base)
        signed = tmp / "signed.toml"
        vehicles = '\n[[vehicle]]\nsigning_key_file = "a.key"\n\n[[vehicle]]\nsigning_key_file = "b.key"\n'
        signed.write_text(base + vehicles)
        walls: dict[str, float] = {}
        for label, cfg in (("unsigned", plain), ("signed", signed), ("unsigned again", plain)):
            t0 = time.monotonic()
            r = subprocess.run([sys.executable, "-m", "mavlift", "mission", "run", str(cfg), "--emulator", "--out",
                                str(tmp / label.replace(" ", "_"))], capture_output=True, text=True)  # fmt: skip
            walls[label] = time.monotonic() - t0
            status = "COMPLETE" if "COMPLETE" in r.stdout else f"FAILED ({r.returncode})"
            print(f"  mission group 1, lockstep, {label:<15} {walls[label]:6.2f} s wall  {status}")
        base_s = min(walls["unsigned"], walls["unsigned again"])
        print(f"  signed / unsigned (best unsigned): {walls['signed'] / base_s:.2f}x")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=50000, help="frames per timing (default 50000)")
    ap.add_argument("--mission", action="store_true", help="also fly group 1 unsigned and signed (~30 s)")
    args = ap.parse_args()
    frames_bench(args.n)
    if args.mission:
        mission_bench()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
